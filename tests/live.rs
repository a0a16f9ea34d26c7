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

/// `vitped predict` on the CPU with the shipped detector and box model, no
/// overlays, into `out`, standard input and output piped.
fn spawn_predict(video: &str, out: &str, extra: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_vitped"))
        .args([
            "predict",
            "--weights",
            "weights/bbox-only-jaad_all.safetensors",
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
/// and failed past it (a live run must end by itself). Both pipes are read
/// as the run goes, so a full pipe never holds it.
fn finish(mut child: Child, limit: Duration) -> (bool, String, String) {
    use std::io::Read;
    let drain = |mut r: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut v = Vec::new();
            let _ = r.read_to_end(&mut v);
            String::from_utf8_lossy(&v).to_string()
        })
    };
    let out = child.stdout.take().map(|o| drain(Box::new(o)));
    let err = child.stderr.take().map(|e| drain(Box::new(e)));
    let t0 = Instant::now();
    let mut killed = false;
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > limit && !killed {
            child.kill().unwrap();
            killed = true;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let text = |h: Option<std::thread::JoinHandle<String>>| {
        h.map(|h| h.join().unwrap()).unwrap_or_default()
    };
    let (stdout, err) = (text(out), text(err));
    assert!(!killed, "vitped did not end within {limit:?}:\n{err}");
    assert!(!err.contains("panicked"), "vitped panicked:\n{err}");
    (status.success(), stdout, err)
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
    // Other tests' pipelines share the two cores: most, not all, are kept.
    assert!(dropped * 4 <= read, "a box model at 10 fps keeps up: {j}");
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

/// The excerpt as MPEG-TS (MPEG-2 video, a key frame every 10), scaled
/// to `size` where given.
fn mpegts(size: Option<&str>) -> Vec<u8> {
    let mut cmd = Command::new("ffmpeg");
    cmd.args(["-v", "error", "-framerate", "10", "-i"])
        .arg(frames_dir().join("%06d.jpg"));
    if let Some(wh) = size {
        cmd.args(["-vf", &format!("scale={wh}")]);
    }
    let o = cmd
        .args([
            "-c:v",
            "mpeg2video",
            "-g",
            "10",
            "-q:v",
            "3",
            "-f",
            "mpegts",
            "-",
        ])
        .output()
        .unwrap();
    assert!(o.status.success());
    o.stdout
}

/// Sends `bytes` into `child`'s standard input and closes it.
fn send(child: &mut Child, bytes: Vec<u8>) -> std::thread::JoinHandle<()> {
    let mut stdin = child.stdin.take().unwrap();
    std::thread::spawn(move || {
        let _ = stdin.write_all(&bytes);
    })
}

#[test]
fn corrupt_mpegts_packets_are_warned_of_by_frame_and_the_run_goes_on() {
    let mut ts = mpegts(None);
    // Bytes flipped in 12 packets past the first frame (188-byte packets,
    // headers left whole so the demuxer keeps its place).
    let n = ts.len() / 188;
    for k in 0..12 {
        let at = (n / 4 + k * n / 20) * 188 + 40;
        for b in &mut ts[at..at + 24] {
            *b ^= 0x5a;
        }
    }
    let out = tmp("out");
    let mut child = spawn_predict("-", s(&out), &["--no-realtime", "--tracks", TRACKS]);
    let feeder = send(&mut child, ts);
    let (ok, _, err) = finish(child, Duration::from_secs(60));
    feeder.join().unwrap();
    assert!(ok, "{err}");
    assert!(
        err.contains("near frame ") && err.contains(": ffmpeg: "),
        "{err}"
    );
    let j = run_json(&out);
    assert!(
        frames_read(&j) >= 36,
        "the run went on past the damage: {j}"
    );
    assert!(!prediction_frames(&out).is_empty());
}

const TRACKS: &str = "tests/fixtures/vtest-excerpt/tracks.txt";

/// A stream that pauses for less than the stall timeout goes on: the same
/// tracks (their ids) after the pause, their windows started again where
/// the gap is more than a window bridges (`max_gap`, 0.4 s).
#[test]
fn a_pause_shorter_than_the_stall_timeout_is_bridged_by_time() {
    let out = tmp("out");
    let mut child = spawn_predict("-", s(&out), &["--stall-timeout", "4", "--tracks", TRACKS]);
    let mut stdin = child.stdin.take().unwrap();
    let feeder = std::thread::spawn(move || {
        for (i, j) in jpegs().iter().enumerate() {
            stdin.write_all(j).unwrap();
            let pause = if i == 19 { 1500 } else { 100 };
            std::thread::sleep(Duration::from_millis(pause));
        }
    });
    let (ok, _, err) = finish(child, Duration::from_secs(60));
    feeder.join().unwrap();
    assert!(ok, "{err}");
    let j = run_json(&out);
    assert_eq!(j["stalled"], false, "{j}");
    // The MJPEG reader ends a frame at the next one's start: the last waits.
    assert!(frames_read(&j) >= 39, "{j}");
    let rows = std::fs::read_to_string(out.join("predictions.csv")).unwrap();
    let (before, after): (Vec<&str>, Vec<&str>) = rows
        .lines()
        .skip(1)
        .partition(|l| l.split(',').next().unwrap().parse::<u64>().unwrap() <= 20);
    assert!(!before.is_empty() && !after.is_empty(), "{rows}");
    let track = |l: &&str| l.split(',').nth(1).unwrap().to_string();
    let first_after = after
        .iter()
        .map(|l| l.split(',').next().unwrap().parse::<u64>().unwrap())
        .min()
        .unwrap();
    // 16 samples at 30 fps span 0.5 s: frames 21 and 22 alone cannot fill one.
    assert!(
        first_after >= 23,
        "windows start again after the 1.5 s gap: {first_after}"
    );
    assert!(
        after
            .iter()
            .map(track)
            .any(|t| before.iter().map(track).any(|b| b == t)),
        "{rows}"
    );
}

#[test]
fn a_frame_size_change_of_the_same_shape_is_scaled_and_another_shape_ends_the_run() {
    let first = mpegts(None);
    for (size, same) in [("384:288", true), ("576:576", false)] {
        let mut ts = first.clone();
        ts.extend(mpegts(Some(size)));
        let out = tmp("out");
        let mut child = spawn_predict("-", s(&out), &["--no-realtime", "--tracks", TRACKS]);
        let feeder = send(&mut child, ts);
        let (ok, _, err) = finish(child, Duration::from_secs(60));
        feeder.join().unwrap();
        if same {
            assert!(ok, "{err}");
            assert!(
                err.contains("changed its frame size from 768x576 to 384x288"),
                "{err}"
            );
            assert!(err.contains("scaled to 768x576"), "{err}");
            assert_eq!(frames_read(&run_json(&out)), 80);
        } else {
            assert!(!ok, "another shape is refused");
            assert!(
                err.contains("from 768x576 to 576x576") && err.contains("another shape"),
                "{err}"
            );
            // The rows of the frames before the change are kept, whole.
            assert!(!prediction_frames(&out).is_empty(), "{err}");
        }
    }
}

/// A camera that disappears mid-stream (its writer killed, as a V4L2
/// device unplugged ends its stream) ends the run with its rows whole.
#[test]
fn a_source_that_disappears_ends_the_run_with_its_rows_whole() {
    let fifo = tmp("camera.ts");
    assert!(Command::new("mkfifo")
        .arg(&*fifo)
        .status()
        .unwrap()
        .success());
    let out = tmp("out");
    let child = spawn_predict(s(&fifo), s(&out), &["--tracks", TRACKS]);
    let mut camera = Command::new("ffmpeg")
        .args([
            "-v",
            "error",
            "-y",
            "-re",
            "-stream_loop",
            "-1",
            "-framerate",
            "10",
            "-i",
        ])
        .arg(frames_dir().join("%06d.jpg"))
        .args(["-c:v", "mpeg2video", "-f", "mpegts"])
        .arg(&*fifo)
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(5));
    camera.kill().unwrap();
    camera.wait().unwrap();
    let (ok, _, err) = finish(child, Duration::from_secs(30));
    assert!(ok, "{err}");
    assert!(err.contains("the live source ended"), "{err}");
    let j = run_json(&out);
    assert!(frames_read(&j) >= 20, "{j}");
    assert!(!prediction_frames(&out).is_empty());
    let summary = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    assert!(summary.lines().count() > 1, "{summary}");
}

/// `--out -` into a reader that stops reading: vitped's writes wait, the
/// realtime reader drops (and counts) what the camera sends meanwhile, and
/// memory stays flat; a reader that goes away ends the run quietly.
#[test]
fn a_slow_then_gone_reader_of_standard_output_drops_counted_frames_and_ends_quietly() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_vitped"))
        .args([
            "predict",
            "--backend",
            "cpu",
            "--video",
            "-",
            "--tracks",
            TRACKS,
        ])
        // Keypoints make each line a few KiB: the pipe fills within seconds.
        .args(["--pose", "--format", "jsonl", "--out", "-"])
        .current_dir(ROOT)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (feeder, _) = feed_forever(&mut child);
    let mut lines = std::io::BufReader::new(child.stdout.take().unwrap());
    let rss = |pid: u32| {
        let s = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
        s.lines()
            .find(|l| l.starts_with("VmRSS:"))
            .and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
            .unwrap_or(0)
    };
    let mut line = String::new();
    let mut early = 0;
    // Three lines a second against the camera's ten, for fifteen seconds;
    // memory read once every session size was planned and ran (it warms
    // up over the first five seconds) and at the end.
    for i in 0..45 {
        if i == 20 {
            early = rss(child.id());
        }
        line.clear();
        std::io::BufRead::read_line(&mut lines, &mut line).unwrap();
        assert!(
            serde_json::from_str::<serde_json::Value>(&line).is_ok(),
            "{line}"
        );
        std::thread::sleep(Duration::from_millis(330));
    }
    let late = rss(child.id());
    assert!(
        late < early + 32 * 1024,
        "RSS grew from {early} to {late} KiB"
    );
    drop(lines);
    let (ok, _, err) = finish(child, Duration::from_secs(30));
    feeder.join().unwrap();
    assert!(ok, "a gone reader is a quiet end: {err}");
    assert!(!err.contains("error"), "{err}");
    assert!(
        err.contains("was stopped (standard output closed)"),
        "{err}"
    );
    assert!(number_before(&err, " dropped; the outputs") > 0, "{err}");
}
