//! Soak: the live pipeline at full speed for a long run, with the shipped
//! pixel model and the pose estimator, holding every resource flat.
//!
//! Two feeds of OpenCV's `vtest.avi` looped (Debian's `opencv-doc`):
//! - `library`: frames pushed through [`Pipeline::push`], timed as a
//!   10 fps camera's, with RSS, open files, threads, tracks alive, the
//!   predictor's windows and sessions and the latency p99 read every 1,000
//!   frames in this process;
//! - `cli`: `ffmpeg -stream_loop` sends MPEG-TS into `vitped predict
//!   --video - --no-realtime --format jsonl --out -`, whose lines this bench
//!   reads as a consumer would, sampling the process's RSS, open files and
//!   threads from `/proc`.
//!
//! Past the warm-up (the first 3,000 frames, when every session size is
//! planned) RSS may move by at most [`RSS_BOUND_MIB`], and files, threads
//! and sessions not at all; the bench fails otherwise.
//!
//! `cargo bench --bench soak -- [--frames N] [--feed library|cli|both]
//! [--pose-every N] [--csv FILE] [--vitped BINARY]` (default 30,000 frames,
//! both feeds), from the repository's root.

use std::io::BufRead;
use std::path::Path;
use std::time::Instant;

use vitped::media::video::Video;
use vitped::runtime::pipeline::{Pipeline, PipelineOptions};
use vitped::{Backend, Model};

const VTEST: &str = "/usr/share/doc/opencv-doc/examples/data/vtest.avi";
const EVERY: usize = 1000;
const WARM_UP: usize = 3000;
/// RSS may move past the warm-up by this much: allocator slack, not growth.
const RSS_BOUND_MIB: f64 = 24.0;

/// One sample, every [`EVERY`] frames.
#[derive(Clone, Debug, Default)]
struct Sample {
    frames: usize,
    rss_mib: f64,
    fds: usize,
    threads: usize,
    tracks: usize,
    windows: usize,
    sessions: usize,
    p99_ms: f64,
    rate: f64,
}

fn proc_status(pid: &str, key: &str) -> usize {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let line = s.lines().find(|l| l.starts_with(key)).unwrap_or("");
    line.split_whitespace()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}

fn fds(pid: &str) -> usize {
    std::fs::read_dir(format!("/proc/{pid}/fd")).map_or(0, |d| d.count())
}

fn p99(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(((v.len() as f64 * 0.99).ceil() as usize).saturating_sub(1))
        .copied()
        .unwrap_or(0.0)
}

fn arg(args: &[String], name: &str) -> Option<String> {
    let i = args.iter().position(|a| a == name)?;
    args.get(i + 1).cloned()
}

/// The library feed: `frames` frames of vtest pushed one by one.
fn library(frames: usize, pose_every: usize) -> vitped::Result<Vec<Sample>> {
    let model = Model::shipped_pixel()?;
    let opts = PipelineOptions {
        pose_every,
        ..PipelineOptions::default()
    };
    let mut p = Pipeline::live(&model, &Backend::cpu(), opts, None)?;
    let (mut samples, mut lat, mut n, mut t) = (Vec::new(), Vec::new(), 0, Instant::now());
    let mut max_id = 0u64;
    while n < frames {
        let mut video = Video::open(Path::new(VTEST), false)?;
        while let Some(frame) = video.next_frame()? {
            let out = p.push(frame, Some(n as f64 / 10.0))?;
            n += 1;
            lat.push(out.latency * 1e3);
            for ped in &out.pedestrians {
                max_id = max_id.max(ped.track.parse().unwrap_or(0));
            }
            if n % EVERY == 0 {
                let st = p.stats();
                samples.push(Sample {
                    frames: n,
                    rss_mib: proc_status("self", "VmRSS:") as f64 / 1024.0,
                    fds: fds("self"),
                    threads: proc_status("self", "Threads:"),
                    tracks: st.tracks_alive,
                    windows: st.windows_held,
                    sessions: st.model_sessions + st.pose_sessions,
                    p99_ms: p99(&mut lat),
                    rate: EVERY as f64 / t.elapsed().as_secs_f64(),
                });
                lat.clear();
                t = Instant::now();
                show("library", samples.last().expect("pushed"));
            }
            if n >= frames {
                break;
            }
        }
    }
    eprintln!("library: the largest track id after {n} frames: {max_id} (ids are u64)");
    Ok(samples)
}

/// The command-line feed: MPEG-TS on standard input, JSON lines out.
fn cli(frames: usize, pose_every: usize, exe: &str) -> Vec<Sample> {
    use std::process::{Command, Stdio};
    let loops = frames / 795 + 1;
    let mut ffmpeg = Command::new("ffmpeg")
        .args([
            "-v",
            "error",
            "-stream_loop",
            &loops.to_string(),
            "-i",
            VTEST,
        ])
        .args(["-c:v", "mpeg2video", "-q:v", "3", "-f", "mpegts", "-"])
        .stdout(Stdio::piped())
        .spawn()
        .expect("ffmpeg");
    let mut vitped = Command::new(exe)
        .args([
            "predict",
            "--backend",
            "cpu",
            "--video",
            "-",
            "--no-realtime",
        ])
        .args(["--weights", "weights/pixel-jaad_beh.safetensors"])
        .args(["--pose-every", &pose_every.to_string()])
        .args(["--format", "jsonl", "--out", "-"])
        .stdin(ffmpeg.stdout.take().expect("piped"))
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("vitped");
    let pid = vitped.id().to_string();
    let lines = std::io::BufReader::new(vitped.stdout.take().expect("piped"));
    let (mut samples, mut lat, mut n, mut t) = (Vec::new(), Vec::new(), 0, Instant::now());
    let mut tracks = 0;
    for line in lines.lines().map_while(|l| l.ok()) {
        let v: serde_json::Value = serde_json::from_str(&line).expect("a JSON line");
        lat.push(v["latency_ms"].as_f64().unwrap_or(0.0));
        tracks = v["pedestrians"].as_array().map_or(0, Vec::len);
        n += 1;
        if n % EVERY == 0 {
            samples.push(Sample {
                frames: n,
                rss_mib: proc_status(&pid, "VmRSS:") as f64 / 1024.0,
                fds: fds(&pid),
                threads: proc_status(&pid, "Threads:"),
                tracks,
                p99_ms: p99(&mut lat),
                rate: EVERY as f64 / t.elapsed().as_secs_f64(),
                ..Sample::default()
            });
            lat.clear();
            t = Instant::now();
            show("cli", samples.last().expect("pushed"));
        }
        if n >= frames {
            break;
        }
    }
    let _ = vitped.kill();
    let _ = ffmpeg.kill();
    let _ = (vitped.wait(), ffmpeg.wait());
    let _ = tracks;
    samples
}

fn show(feed: &str, s: &Sample) {
    eprintln!(
        "{feed} {:>6} frames: RSS {:.1} MiB, {} files, {} threads, {} tracks, {} windows, {} \
         sessions, p99 {:.0} ms, {:.1} frames/s",
        s.frames, s.rss_mib, s.fds, s.threads, s.tracks, s.windows, s.sessions, s.p99_ms, s.rate
    );
}

/// Past the warm-up: RSS within its bound, files, threads and sessions
/// unchanged. The failures, in words.
fn check(feed: &str, samples: &[Sample]) -> Vec<String> {
    let after: Vec<&Sample> = samples.iter().filter(|s| s.frames > WARM_UP).collect();
    let Some(first) = after.first() else {
        return vec![format!(
            "{feed}: too few frames to judge ({} samples)",
            samples.len()
        )];
    };
    let mut bad = Vec::new();
    let (lo, hi) = after.iter().fold((f64::MAX, 0f64), |(l, h), s| {
        (l.min(s.rss_mib), h.max(s.rss_mib))
    });
    if hi - lo > RSS_BOUND_MIB {
        bad.push(format!(
            "{feed}: RSS moved {:.1} MiB past the warm-up",
            hi - lo
        ));
    }
    for s in &after {
        if (s.fds, s.threads, s.sessions) != (first.fds, first.threads, first.sessions) {
            bad.push(format!(
                "{feed}: files/threads/sessions changed at frame {}",
                s.frames
            ));
        }
    }
    bad
}

fn table(feed: &str, samples: &[Sample]) -> String {
    let mut t = format!(
        "{feed}\n| frames | RSS MiB | files | threads | tracks | windows | sessions | p99 ms | frames/s |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n"
    );
    for s in samples {
        t.push_str(&format!(
            "| {} | {:.1} | {} | {} | {} | {} | {} | {:.0} | {:.1} |\n",
            s.frames,
            s.rss_mib,
            s.fds,
            s.threads,
            s.tracks,
            s.windows,
            s.sessions,
            s.p99_ms,
            s.rate
        ));
    }
    t
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    let frames: usize = arg(&args, "--frames")
        .and_then(|f| f.parse().ok())
        .unwrap_or(30_000);
    let pose_every: usize = arg(&args, "--pose-every")
        .and_then(|f| f.parse().ok())
        .unwrap_or(1);
    let feed = arg(&args, "--feed").unwrap_or_else(|| "both".into());
    if !Path::new(VTEST).exists() {
        eprintln!("{VTEST} does not exist: apt-get install opencv-doc");
        std::process::exit(1);
    }
    let mut report = String::new();
    let mut bad = Vec::new();
    if feed == "library" || feed == "both" {
        let s = library(frames, pose_every).unwrap_or_else(|e| {
            eprintln!("library feed: {e}");
            std::process::exit(1)
        });
        report += &table("library (Pipeline::push)", &s);
        bad.extend(check("library", &s));
    }
    if feed == "cli" || feed == "both" {
        let exe = arg(&args, "--vitped").unwrap_or_else(|| env!("CARGO_BIN_EXE_vitped").into());
        let s = cli(frames, pose_every, &exe);
        report += &table("cli (--video - from ffmpeg, --format jsonl --out -)", &s);
        bad.extend(check("cli", &s));
    }
    println!("{report}");
    if let Some(p) = arg(&args, "--csv") {
        let _ = std::fs::write(p, &report);
    }
    if !bad.is_empty() {
        eprintln!("NOT FLAT:\n{}", bad.join("\n"));
        std::process::exit(1);
    }
    println!("flat past the warm-up ({WARM_UP} frames): RSS within {RSS_BOUND_MIB} MiB, files, threads and sessions unchanged");
}
