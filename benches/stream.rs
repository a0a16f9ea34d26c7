//! The streaming predictor over real frames (the vtest excerpt) with 1, 4
//! and 16 synthetic pedestrians: frames per second once every window is
//! full, on the GPU adapter and the CPU backend, for the box-only model and
//! for small-multimodal (two factorised ViViT streams at 112²) with its time
//! slices cached and recomputed whole. `cargo bench --bench stream`.

mod common;

use std::time::Instant;

use vitped::media::frames::{Frame, FrameSource};
use vitped::perception::tracks::Detection;
use vitped::runtime::stream::{StreamOptions, StreamingPredictor};
use vitped::{Backend, Model};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");
const MEASURED: usize = 8;

/// `n` pedestrians walking across the frame, each a 40×100 box.
fn pedestrians(n: usize, step: usize) -> Vec<Detection> {
    (0..n)
        .map(|i| {
            let x = 20.0 + (i % 8) as f64 * 90.0 + step as f64 * 2.0;
            let y = 60.0 + (i / 8) as f64 * 220.0 + step as f64;
            Detection {
                track: i.to_string(),
                bbox: [x, y, x + 40.0, y + 100.0],
                score: 1.0,
            }
        })
        .collect()
}

/// Seconds per frame once every track has a full window.
fn per_frame(model: &Model, backend: &Backend, n: usize, cache: bool, frames: &[Frame]) -> f64 {
    let opts = StreamOptions {
        max_tracks: 16,
        ego_action: 0,
        cache_slices: cache,
        ..StreamOptions::default()
    };
    let mut s = StreamingPredictor::new(model, backend, opts).expect("plan");
    let warm = s.window();
    let mut t0 = Instant::now();
    for step in 0..warm + MEASURED {
        if step == warm {
            t0 = Instant::now();
        }
        let mut f = frames[step % frames.len()].clone();
        f.index = step + 1;
        let out = s.push(&f, &pedestrians(n, step)).expect("push");
        if step >= warm {
            assert_eq!(out.len(), n);
        }
    }
    t0.elapsed().as_secs_f64() / MEASURED as f64
}

fn main() {
    let ctx = common::gpu();
    println!("adapter: {}", ctx.describe());
    let mut src =
        FrameSource::folder(&std::path::Path::new(ROOT).join("tests/fixtures/vtest-excerpt/img1"))
            .unwrap();
    let frames: Vec<Frame> = std::iter::from_fn(|| src.next_frame().unwrap()).collect();
    let bbox =
        Model::load(&std::path::Path::new(ROOT).join("weights/bbox-only-jaad_all.safetensors"))
            .unwrap();
    let mm = Model::init(include_str!("../weights/configs/small-multimodal.json"), 0).unwrap();
    println!(
        "{:<34} {:>11} {:>11} {:>11} {:>11}",
        "model", "pedestrians", "gpu fps", "cpu fps", "GPU/CPU"
    );
    let backends = [Backend::gpu(ctx.clone()), Backend::cpu()];
    for (name, model, cache) in [
        ("bbox-only-jaad_all", &bbox, true),
        ("small-multimodal, slices cached", &mm, true),
        ("small-multimodal, recomputed", &mm, false),
    ] {
        for n in [1usize, 4, 16] {
            let t: Vec<f64> = backends
                .iter()
                .map(|b| per_frame(model, b, n, cache, &frames))
                .collect();
            println!(
                "{name:<34} {n:>11} {:>11.1} {:>11.1} {:>10.2}x",
                1.0 / t[0],
                1.0 / t[1],
                t[1] / t[0]
            );
        }
    }
    for b in &backends {
        for n in [1usize, 16] {
            let cached = per_frame(&mm, b, n, true, &frames);
            let whole = per_frame(&mm, b, n, false, &frames);
            println!(
                "small-multimodal, {n:>2} pedestrians on {}: a new frame costs {:.0}% of recomputing every window",
                if b.is_gpu() { "gpu" } else { "cpu" },
                100.0 * cached / whole
            );
        }
    }
}
