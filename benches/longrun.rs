//! A long run's memory: `vitped predict --video` over the whole of OpenCV's
//! `vtest.avi` (795 frames, Debian's `opencv-doc`), the detector and tracker
//! finding the pedestrians, with the process's resident memory sampled
//! every 100 ms. Prints the peak in the first and the last quarter of the
//! run: a stream that holds nothing past its window keeps them level.
//!
//! `cargo bench --bench longrun [-- VIDEO [--backend B]]`; the video
//! defaults to `/usr/share/doc/opencv-doc/examples/data/vtest.avi`
//! (`apt-get install opencv-doc`).

use std::time::{Duration, Instant};

const VTEST: &str = "/usr/share/doc/opencv-doc/examples/data/vtest.avi";

/// Resident memory of `pid` in KiB (Linux `/proc`), or None once it is gone.
fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    let video = args.first().cloned().unwrap_or_else(|| VTEST.to_string());
    let backend = args
        .iter()
        .position(|a| a == "--backend")
        .and_then(|i| args.get(i + 1))
        .map_or("cpu", String::as_str);
    if !std::path::Path::new(&video).exists() {
        eprintln!("{video} does not exist: apt-get install opencv-doc, or pass a video");
        std::process::exit(1);
    }
    let out = std::env::temp_dir().join(format!("vitped-longrun-{}", std::process::id()));
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_vitped"))
        .args([
            "predict",
            "--video",
            &video,
            "--backend",
            backend,
            "--no-overlay",
            "--out",
        ])
        .arg(&out)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("run vitped");
    let start = Instant::now();
    let mut samples: Vec<(f64, u64)> = Vec::new();
    while child.try_wait().expect("wait").is_none() {
        if let Some(k) = rss_kib(child.id()) {
            samples.push((start.elapsed().as_secs_f64(), k));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let o = child.wait_with_output().expect("output");
    let _ = std::fs::remove_dir_all(&out);
    let wall = start.elapsed().as_secs_f64();
    if !o.status.success() || samples.len() < 8 {
        eprintln!(
            "vitped predict failed or ended too soon ({} samples)",
            samples.len()
        );
        std::process::exit(1);
    }
    let peak = |from: f64, to: f64| {
        samples
            .iter()
            .filter(|(t, _)| *t >= from * wall && *t < to * wall)
            .map(|s| s.1)
            .max()
            .unwrap_or(0)
    };
    let (first, last) = (peak(0.0, 0.25), peak(0.75, 1.0));
    print!("{}", String::from_utf8_lossy(&o.stdout));
    println!(
        "{video} on {backend}: {wall:.1} s; peak resident memory {:.1} MiB in the first quarter, \
         {:.1} MiB in the last ({:+.1} %)",
        first as f64 / 1024.0,
        last as f64 / 1024.0,
        100.0 * (last as f64 / first.max(1) as f64 - 1.0)
    );
}
