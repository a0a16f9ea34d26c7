//! What a run does when its outputs fail it, and when it is signalled
//! twice: a file past `ulimit -f` (a full disk's write error) is named and
//! ends the run non-zero, every file keeping its whole rows and the MP4
//! playing up to its last whole fragment; an OUT that cannot be written is
//! refused before any frame; a second Ctrl-C ends the run at once, saying
//! what was not written.

mod common;

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{s, tmp};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");
const FRAMES: &str = "tests/fixtures/vtest-excerpt/img1";
const TRACKS: &str = "tests/fixtures/vtest-excerpt/tracks.txt";

/// `vitped predict` from the repository root with `args`, its files limited
/// to `limit` bytes where given (`ulimit -f`).
fn predict(args: &[&str], limit: Option<u64>) -> (Option<i32>, String) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_vitped"));
    cmd.args(["predict", "--backend", "cpu"])
        .args(args)
        .current_dir(ROOT);
    if let Some(bytes) = limit {
        // SAFETY: setrlimit is async-signal-safe; nothing else runs here.
        unsafe {
            cmd.pre_exec(move || {
                let r = libc::rlimit {
                    rlim_cur: bytes,
                    rlim_max: bytes,
                };
                match libc::setrlimit(libc::RLIMIT_FSIZE, &r) {
                    0 => Ok(()),
                    _ => Err(std::io::Error::last_os_error()),
                }
            });
        }
    }
    let o = cmd.output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(!err.contains("panicked"), "{err}");
    (o.status.code(), err)
}

/// Every line of `path` has `fields` comma-separated fields and ends whole.
fn whole_rows(path: &Path, fields: usize) -> usize {
    let text = std::fs::read_to_string(path).unwrap();
    assert!(
        text.is_empty() || text.ends_with('\n'),
        "{}: a row cut short",
        path.display()
    );
    for l in text.lines() {
        assert_eq!(l.split(',').count(), fields, "{}: {l}", path.display());
    }
    text.lines().count()
}

fn video_frames(v: &Path) -> usize {
    let o = Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-select_streams", "v:0"])
        .args(["-show_entries", "stream=nb_read_frames", "-of", "csv=p=0"])
        .arg(v)
        .output()
        .unwrap();
    String::from_utf8_lossy(&o.stdout)
        .trim()
        .parse()
        .unwrap_or(0)
}

#[test]
fn a_video_past_the_size_limit_is_named_and_keeps_its_whole_fragments() {
    let (out, video) = (tmp("out"), tmp("v.mp4"));
    let (code, err) = predict(
        &[
            "--frames",
            FRAMES,
            "--tracks",
            TRACKS,
            "--no-overlay",
            "--out",
            s(&out),
            "--video-out",
            s(&video),
        ],
        Some(160 * 1024),
    );
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains(s(&video)) && err.contains("size limit"),
        "{err}"
    );
    let rows = whole_rows(&out.join("predictions.csv"), 3);
    assert!(rows > 1, "the rows before the failure are kept: {err}");
    let n = video_frames(&video);
    assert!(
        n > 0 && n < 40,
        "the video plays its whole fragments: {n} frames\n{err}"
    );
    assert!(!video.with_file_name(".v.mp4.partial").exists());
}

#[test]
fn rows_past_the_size_limit_are_named_and_cut_back_to_whole_rows() {
    let out = tmp("out");
    let (code, err) = predict(
        &[
            "--frames",
            FRAMES,
            "--tracks",
            TRACKS,
            "--pose",
            "--no-overlay",
            "--out",
            s(&out),
        ],
        Some(48 * 1024),
    );
    assert_eq!(code, Some(1), "{err}");
    let poses = out.join("poses.csv");
    assert!(
        err.contains(s(&poses)) && err.contains("size limit"),
        "{err}"
    );
    assert!(whole_rows(&poses, 6) > 17, "{err}");
    whole_rows(&out.join("predictions.csv"), 3);
    assert!(out.join("summary.csv").exists(), "{err}");
}

/// Drops root's power to write where the permissions say no (from the
/// bounding set, so the exec keeps it dropped).
fn as_user(cmd: &mut Command) {
    // SAFETY: prctl is async-signal-safe; nothing else runs here.
    unsafe {
        cmd.pre_exec(|| {
            for cap in [1, 2] {
                // CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH
                libc::prctl(libc::PR_CAPBSET_DROP, cap, 0, 0, 0);
            }
            Ok(())
        });
    }
}

#[test]
fn a_read_only_out_is_refused_before_the_first_frame() {
    let out = tmp("out");
    std::fs::create_dir_all(&*out).unwrap();
    let mut perms = std::fs::metadata(&*out).unwrap().permissions();
    std::os::unix::fs::PermissionsExt::set_mode(&mut perms, 0o555);
    std::fs::set_permissions(&*out, perms).unwrap();
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_vitped"));
    cmd.args([
        "predict",
        "--backend",
        "cpu",
        "--frames",
        FRAMES,
        "--tracks",
        TRACKS,
    ])
    .args(["--out", s(&out)])
    .current_dir(ROOT);
    as_user(&mut cmd);
    let o = cmd.output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains(s(&out)) && err.contains("cannot be written"),
        "{err}"
    );
    assert!(!err.contains("frames,"), "refused before any frame: {err}");
}

fn many_frames(n: usize) -> common::Tmp {
    let dir = tmp("long");
    std::fs::create_dir_all(&*dir).unwrap();
    for i in 0..n {
        let src: PathBuf = Path::new(ROOT)
            .join(FRAMES)
            .join(format!("{:06}.jpg", i % 40 + 1));
        std::fs::copy(src, dir.join(format!("{}.jpg", i + 1))).unwrap();
    }
    dir
}

#[test]
fn a_second_ctrl_c_exits_at_once_saying_what_was_not_written() {
    let frames = many_frames(400);
    let (out, video) = (tmp("out"), tmp("v.mp4"));
    let child = Command::new(env!("CARGO_BIN_EXE_vitped"))
        .args([
            "predict",
            "--backend",
            "cpu",
            "--frames",
            s(&frames),
            "--tracks",
            TRACKS,
        ])
        .args(["--out", s(&out), "--video-out", s(&video)])
        .current_dir(ROOT)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let rows = out.join("predictions.csv");
    let t0 = Instant::now();
    while whole_rows_or_none(&rows) < 20 && t0.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let pid = child.id() as i32;
    let mut child = child;
    // SAFETY (each kill): a signal to a child this test started and has
    // not reaped (`try_wait` reaps it only once it has exited).
    unsafe { libc::kill(pid, libc::SIGINT) };
    // The second signal again every millisecond until the child is gone:
    // one sent before the first is delivered merges with it, and one sent
    // a fixed time after may come when a quick stop has already ended.
    for _ in 0..5000 {
        std::thread::sleep(Duration::from_millis(1));
        if child.try_wait().unwrap().is_some() {
            break;
        }
        unsafe { libc::kill(pid, libc::SIGINT) };
    }
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{err}");
    assert!(
        err.contains("stopped at once by a second signal") && err.contains("run.json"),
        "{err}"
    );
    whole_rows(&rows, 3);
}

fn whole_rows_or_none(p: &Path) -> usize {
    std::fs::read_to_string(p).map_or(0, |t| t.lines().count())
}
