//! The pose estimator as a library: the shipped MoveNet lightning planned
//! once per crop count for one frame's size, every box of the frame in one
//! submission; prints the first pose's keypoints and, per crop count, the
//! warm rate in crops (pedestrians) per second: the median of at least
//! 20 runs and 2 s, with the fastest and the 90th percentile.
//! `cargo run --release --example pose_frame -- [cpu|gpu]`.

use std::path::Path;

use vitped::media::frames::Frame;
use vitped::perception::pose::{PoseEstimator, KEYPOINTS, SHIPPED};
use vitped::perception::tracks::Tracks;
use vitped::runtime::backend::Backend;

fn main() -> vitped::Result<()> {
    let backend = match std::env::args().nth(1).as_deref() {
        Some("gpu") => Backend::gpu(std::sync::Arc::new(vitped::gpu::GpuContext::new(
            &vitped::gpu::AdapterRequest::default(),
        )?)),
        _ => Backend::cpu(),
    };
    let frame = Frame::read(
        Path::new("tests/fixtures/vtest-excerpt/crops/frame000025.png"),
        25,
    )?;
    let tracks = Tracks::read(Path::new("tests/fixtures/vtest-excerpt/tracks.txt"))?;
    let boxes: Vec<[f32; 4]> = tracks
        .at(25)
        .iter()
        .map(|d| d.bbox.map(|v| v as f32))
        .collect();
    let est = PoseEstimator::load(Path::new(SHIPPED))?;
    println!("{} on {}", est.path.display(), backend.name());
    for n in [1, 4, 8, 16] {
        // The frame's boxes, repeated to n pedestrians.
        let some: Vec<[f32; 4]> = boxes.iter().cycle().take(n).copied().collect();
        let mut s = est.session(&backend, n, [frame.height, frame.width])?;
        let poses = s.estimate(&frame, &some)?;
        if n == 1 {
            for (name, k) in KEYPOINTS.iter().zip(&poses[0]) {
                println!(
                    "  {name:<14} x {:7.1}  y {:7.1}  score {:.2}",
                    k.x, k.y, k.score
                );
            }
        }
        // At least 20 runs and 2 s, as `vitped bench` times.
        let runs = vitped::metrics::timing::Runs {
            warmup: 1,
            runs: 20,
            min_seconds: 2.0,
        };
        let t = vitped::metrics::timing::measure_runs(
            (n, runs),
            s.flops() / n as u64,
            |_| {},
            || {
                let t0 = std::time::Instant::now();
                s.estimate(&frame, &some)?;
                Ok((t0.elapsed().as_secs_f64(), None))
            },
        )?;
        println!(
            "{n:>2} pedestrians in one submission: {:.2} ms (min {:.2}, p90 {:.2}; {} runs), \
             {:.1} pedestrians/s ({:.1} GFLOP/s)",
            t.ms_median, t.ms_min, t.ms_p90, t.runs, t.clips_per_s, t.gflops
        );
    }
    Ok(())
}
