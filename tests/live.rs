//! Live sources end to end, over loopback only: the vtest excerpt streamed
//! by `ffmpeg -re` as MPEG-TS over UDP, MJPEG and y4m on standard input
//! and through a named pipe, a stream that stalls, SIGTERM in the middle
//! of one, and a `kill -9` that leaves no ffmpeg behind. Every frame the
//! source hands over is processed or counted as dropped, and the outputs
//! are whole.

mod common;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::{s, tmp};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn frames_dir() -> PathBuf {
    Path::new(ROOT).join("tests/fixtures/vtest-excerpt/img1")
}

/// The excerpt's 40 JPEG files, in order: concatenated, an MJPEG stream.
fn jpegs() -> Vec<Vec<u8>> {
    let mut names: Vec<PathBuf> = std::fs::read_dir(frames_dir())
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    names.sort();
    names.iter().map(|p| std::fs::read(p).unwrap()).collect()
}

/// `vitped predict` on the CPU with the shipped models, no overlays, into
/// `out`, standard input and output piped.
fn spawn_predict(video: &str, out: &str, extra: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_vitped"))
        .args([
            "predict",
            "--backend",
            "cpu",
            "--no-overlay",
            "--video",
            video,
        ])
        .args(["--out", out])
        .args(extra)
        .current_dir(ROOT)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run vitped")
}

/// Waits at most `limit` for `child`: (success, stdout, stderr); killed
/// and failed past it (a live run must end by itself).
fn finish(mut child: Child, limit: Duration) -> (bool, String, String) {
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > limit {
            child.kill().unwrap();
            let out = child.wait_with_output().unwrap();
            panic!(
                "vitped did not end within {limit:?}:\n{}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!err.contains("panicked"), "vitped panicked:\n{err}");
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    (out.status.success(), stdout, err)
}

fn run_json(out: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(out.join("run.json")).expect("OUT/run.json");
    serde_json::from_str(&text).expect("run.json parses")
}

fn count(j: &serde_json::Value, key: &str) -> u64 {
    j[key]
        .as_u64()
        .unwrap_or_else(|| panic!("run.json {key}: {j}"))
}

/// run.json's frames read, after checking that each was processed or
/// dropped: counted apart (the reader counts what it takes and drops, the
/// run what it finished), so a frame lost between them shows.
fn frames_read(j: &serde_json::Value) -> u64 {
    let read = count(j, "frames_read");
    let (done, dropped) = (count(j, "frames_processed"), count(j, "frames_dropped"));
    assert_eq!(read, done + dropped, "{j}");
    read
}

/// The frame numbers of `predictions.csv`, each row's probability in [0, 1].
fn prediction_frames(out: &Path) -> Vec<u64> {
    let text = std::fs::read_to_string(out.join("predictions.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("frame,track,probability"));
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let p: f32 = f[2].parse().unwrap();
            assert!((0.0..=1.0).contains(&p), "{l}");
            f[0].parse().unwrap()
        })
        .collect()
}

/// A UDP port on 127.0.0.1 that was free a moment ago.
fn free_udp_port() -> u16 {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    s.local_addr().unwrap().port()
}

#[test]
fn an_mpegts_stream_over_udp_is_read_live_and_ends_by_the_stall_timeout() {
    let out = tmp("out");
    let url = format!("udp://127.0.0.1:{}", free_udp_port());
    let child = spawn_predict(&url, s(&out), &["--stall-timeout", "2"]);
    // vitped's ffmpeg listens first; the camera then sends the excerpt
    // twice (80 frames, 8 s) at its 10 fps.
    std::thread::sleep(Duration::from_secs(2));
    let sent = Command::new("ffmpeg")
        .args([
            "-v",
            "error",
            "-re",
            "-stream_loop",
            "1",
            "-framerate",
            "10",
            "-i",
        ])
        .arg(frames_dir().join("%06d.jpg"))
        .args(["-c:v", "mpeg2video", "-q:v", "3", "-f", "mpegts"])
        .arg(format!("{url}?pkt_size=1316"))
        .status()
        .unwrap();
    assert!(sent.success());
    let (ok, _, err) = finish(child, Duration::from_secs(40));
    assert!(ok, "{err}");
    assert!(err.contains("sent no frame for 2 s"), "{err}");
    let j = run_json(&out);
    assert_eq!(j["live"], true);
    assert_eq!(j["stalled"], true);
    let (read, dropped) = (frames_read(&j), count(&j, "frames_dropped"));
    // ffmpeg keeps a stream's newest few frames until more data comes, and
    // this stream stops: at most 6 of the 80 stay there.
    assert!((74..=80).contains(&read), "{j}");
    assert!(dropped <= 10, "a box model at 10 fps keeps up: {j}");
    let frames = prediction_frames(&out);
    assert!(!frames.is_empty() && frames.iter().all(|&f| f <= read));
    assert!(j["latency_ms"]["p99"].as_f64().unwrap() > 0.0);
    assert!(out.join("summary.csv").is_file() && out.join("tracks.txt").is_file());
}

#[test]
fn mjpeg_on_standard_input_gives_one_json_line_per_frame_on_standard_output() {
    let mut child = spawn_predict("-", "-", &["--format", "jsonl"]);
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || {
        for j in jpegs() {
            stdin.write_all(&j).unwrap();
            std::thread::sleep(Duration::from_millis(100));
        }
    });
    let (ok, stdout, err) = finish(child, Duration::from_secs(60));
    writer.join().unwrap();
    assert!(ok, "{err}");
    let lines: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    let dropped: usize = number_before(&err, " dropped; the outputs are whole");
    assert_eq!(lines.len() + dropped, 40, "{err}");
    assert!(dropped <= 8, "{err}");
    let mut predicted = 0;
    for w in lines.windows(2) {
        assert!(w[1]["frame"].as_u64() > w[0]["frame"].as_u64());
        assert!(w[1]["time"].as_f64() > w[0]["time"].as_f64());
    }
    for l in &lines {
        for p in l["pedestrians"].as_array().unwrap() {
            assert_eq!(p["box"].as_array().unwrap().len(), 4);
            if let Some(v) = p["probability"].as_f64() {
                assert!((0.0..=1.0).contains(&v));
                assert_eq!(p["crossing"].as_bool(), Some(v >= 0.5));
                predicted += 1;
            }
        }
    }
    assert!(predicted > 0, "windows fill within 4 s of frames: {stdout}");
}

/// The number just before `tail` in `text`.
fn number_before(text: &str, tail: &str) -> usize {
    let head = &text[..text.find(tail).unwrap_or_else(|| panic!("{tail}: {text}"))];
    let word = head.rsplit(' ').next().unwrap();
    word.parse().unwrap()
}

#[test]
fn a_source_that_stalls_ends_the_run_with_its_outputs_whole() {
    let out = tmp("out");
    let mut child = spawn_predict("-", s(&out), &["--stall-timeout", "1"]);
    let mut stdin = child.stdin.take().unwrap();
    for j in jpegs().iter().take(12) {
        stdin.write_all(j).unwrap();
        std::thread::sleep(Duration::from_millis(100));
    }
    // The pipe stays open and silent: only the stall timeout ends the run.
    let t0 = Instant::now();
    let (ok, _, err) = finish(child, Duration::from_secs(30));
    assert!(t0.elapsed() < Duration::from_secs(25));
    drop(stdin);
    assert!(ok, "{err}");
    assert!(err.contains("sent no frame for 1 s"), "{err}");
    let j = run_json(&out);
    assert_eq!(j["stalled"], true);
    let read = frames_read(&j);
    // The MJPEG reader ends a frame at the next one's start: the last of
    // the 12 waits for a 13th that never comes.
    assert!((10..=12).contains(&read), "{j}");
    assert!(out.join("summary.csv").is_file() && out.join("predictions.csv").is_file());
}

/// The `ffmpeg` children of `pid` (from /proc).
fn children(pid: u32) -> Vec<u32> {
    let mut v = Vec::new();
    for t in std::fs::read_dir(format!("/proc/{pid}/task"))
        .into_iter()
        .flatten()
    {
        let p = t.unwrap().path().join("children");
        let text = std::fs::read_to_string(p).unwrap_or_default();
        v.extend(
            text.split_whitespace()
                .filter_map(|c| c.parse::<u32>().ok()),
        );
    }
    v
}

/// Whether `pid` still runs (a zombie waiting to be reaped does not).
fn running(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => stat
            .rsplit(')')
            .next()
            .is_some_and(|rest| !rest.trim_start().starts_with('Z')),
        Err(_) => false,
    }
}

/// Feeds the excerpt to `child`'s standard input at 10 fps, over and over,
/// until the pipe closes; returns ffmpeg's pid once frames flow.
fn feed_forever(child: &mut Child) -> (std::thread::JoinHandle<()>, u32) {
    let mut stdin = child.stdin.take().unwrap();
    let feeder = std::thread::spawn(move || {
        for j in jpegs().iter().cycle() {
            if stdin.write_all(j).is_err() {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    });
    let t0 = Instant::now();
    let ffmpeg = loop {
        if let Some(&c) = children(child.id()).first() {
            break c;
        }
        assert!(t0.elapsed() < Duration::from_secs(20), "no ffmpeg child");
        std::thread::sleep(Duration::from_millis(50));
    };
    (feeder, ffmpeg)
}

#[test]
fn sigterm_in_the_middle_of_a_stream_ends_it_with_the_outputs_whole() {
    let out = tmp("out");
    let mut child = spawn_predict("-", s(&out), &[]);
    let (feeder, ffmpeg) = feed_forever(&mut child);
    std::thread::sleep(Duration::from_secs(4));
    let pid = child.id().to_string();
    assert!(Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap()
        .success());
    let (ok, _, err) = finish(child, Duration::from_secs(20));
    feeder.join().unwrap();
    assert!(ok, "a stopped live run is a clean end: {err}");
    assert!(err.contains("was stopped (SIGTERM)"), "{err}");
    let j = run_json(&out);
    assert_eq!(j["stalled"], false);
    assert!(frames_read(&j) >= 5, "{j}");
    prediction_frames(&out);
    assert!(!running(ffmpeg), "ffmpeg {ffmpeg} outlived the run");
}

#[test]
fn a_killed_run_leaves_no_ffmpeg_behind() {
    let out = tmp("out");
    let mut child = spawn_predict("-", s(&out), &[]);
    let (feeder, ffmpeg) = feed_forever(&mut child);
    std::thread::sleep(Duration::from_secs(2));
    child.kill().unwrap();
    child.wait().unwrap();
    feeder.join().unwrap();
    let t0 = Instant::now();
    while running(ffmpeg) && t0.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(!running(ffmpeg), "ffmpeg {ffmpeg} outlived a killed vitped");
}

#[test]
fn a_named_pipe_is_read_as_it_comes_without_hanging() {
    let fifo = tmp("camera.y4m");
    let made = Command::new("mkfifo").arg(&*fifo).status().unwrap();
    assert!(made.success());
    let out = tmp("out");
    // --no-realtime: the reader waits for the pipeline, so nothing drops,
    // and frames are timed at the stream's 10 fps.
    let child = spawn_predict(s(&fifo), s(&out), &["--no-realtime"]);
    let wrote = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-framerate", "10", "-i"])
        .arg(frames_dir().join("%06d.jpg"))
        .args(["-pix_fmt", "yuv420p", "-f", "yuv4mpegpipe"])
        .arg(&*fifo)
        .status()
        .unwrap();
    assert!(wrote.success());
    let (ok, _, err) = finish(child, Duration::from_secs(60));
    assert!(ok, "{err}");
    let j = run_json(&out);
    assert_eq!(
        (count(&j, "frames_read"), count(&j, "frames_processed")),
        (40, 40),
        "{j}"
    );
    assert_eq!(count(&j, "frames_dropped"), 0);
    assert!(!prediction_frames(&out).is_empty());
}
