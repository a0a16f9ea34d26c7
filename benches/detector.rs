//! The detector's frames per second on the CPU backend and the GPU adapter,
//! at batch 1 and 4, over real frames decoded up front (decoding is not
//! timed, as in TF.js's side of `tools/bench_detector.sh`).
//! `cargo bench --bench detector [-- FRAMES_DIR [SECONDS]]`; prints one JSON
//! object per row after the table.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use vitped::gpu::{AdapterRequest, GpuContext};
use vitped::media::frames::{Frame, FrameSource};
use vitped::perception::detector::{DecodeOptions, Detector, SHIPPED};
use vitped::Backend;

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let dir = PathBuf::from(
        args.first()
            .cloned()
            .unwrap_or_else(|| "tests/fixtures/vtest-excerpt/img1".into()),
    );
    let seconds: f64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(5.0);
    let mut source = FrameSource::folder(&dir).unwrap_or_else(|e| fail(e));
    let mut frames: Vec<Frame> = Vec::new();
    while let Some(f) = source.next_frame().unwrap_or_else(|e| fail(e)) {
        frames.push(f);
    }
    if frames.is_empty() {
        fail(format!("{}: no frames", dir.display()));
    }
    let det = Detector::load(Path::new(SHIPPED)).unwrap_or_else(|e| fail(e));
    let ctx = GpuContext::new(&AdapterRequest::default()).map(Arc::new);
    let mut backends = vec![Backend::cpu()];
    match ctx {
        Ok(c) => backends.push(Backend::gpu(c)),
        Err(e) => eprintln!("no GPU row: {e}"),
    }
    let size = [frames[0].height, frames[0].width];
    println!(
        "NanoDet-g 416, {} frames of {}x{} from {}, {seconds} s per row",
        frames.len(),
        size[1],
        size[0],
        dir.display()
    );
    println!(
        "{:<48} {:>5} {:>9} {:>9}",
        "backend", "batch", "frames/s", "GFLOP/s"
    );
    let mut rows = Vec::new();
    for backend in &backends {
        for batch in [1usize, 4] {
            let mut s = det
                .session(backend, batch, size)
                .unwrap_or_else(|e| fail(e));
            let opts = DecodeOptions::default();
            let chunk = |k: usize| -> Vec<&Frame> {
                (0..batch)
                    .map(|j| &frames[(k * batch + j) % frames.len()])
                    .collect()
            };
            s.detect(&chunk(0), &opts).unwrap_or_else(|e| fail(e)); // warm-up
            let mut runs = 0usize;
            let t0 = Instant::now();
            while t0.elapsed().as_secs_f64() < seconds || runs == 0 {
                s.detect(&chunk(runs), &opts).unwrap_or_else(|e| fail(e));
                runs += 1;
            }
            let dt = t0.elapsed().as_secs_f64();
            let fps = (runs * batch) as f64 / dt;
            let gflops = s.flops() as f64 * runs as f64 / dt / 1e9;
            println!("{:<48} {batch:>5} {fps:>9.2} {gflops:>9.1}", backend.name());
            rows.push(format!(
                "{{\"backend\":{:?},\"batch\":{batch},\"frames_per_second\":{fps:.3},\"gflops\":{gflops:.2}}}",
                backend.name()
            ));
        }
    }
    for r in rows {
        println!("{r}");
    }
}

fn fail(e: impl std::fmt::Display) -> ! {
    eprintln!("{e}");
    std::process::exit(1)
}
