//! The detector as a library: the shipped NanoDet-g planned once for one
//! image's size, run twice (the second run is the warm one), the person boxes
//! printed. `cargo run --release --example detect_frame -- [IMAGE [cpu|gpu]]`.

use std::path::Path;

use vitped::media::frames::Frame;
use vitped::perception::detector::{DecodeOptions, Detector, SHIPPED};
use vitped::runtime::backend::Backend;

fn main() -> vitped::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let image = args
        .get(1)
        .map(String::as_str)
        .unwrap_or("tests/fixtures/vtest-excerpt/crops/frame000025.png");
    let backend = match args.get(2).map(String::as_str) {
        Some("gpu") => Backend::gpu(std::sync::Arc::new(vitped::gpu::GpuContext::new(
            &vitped::gpu::AdapterRequest::default(),
        )?)),
        _ => Backend::cpu(),
    };
    let frame = Frame::read(Path::new(image), 1)?;
    let det = Detector::load(Path::new(SHIPPED))?;
    let mut s = det.session(&backend, 1, [frame.height, frame.width])?;
    for run in ["first", "warm"] {
        let t = std::time::Instant::now();
        let boxes = s.detect(&[&frame], &DecodeOptions::default())?;
        let dt = t.elapsed().as_secs_f64();
        println!(
            "{run} run: {} boxes in {:.3} s ({:.1} GFLOP/s)",
            boxes[0].len(),
            dt,
            s.flops() as f64 / dt / 1e9
        );
        for b in &boxes[0] {
            println!(
                "  x1 {:.1} y1 {:.1} x2 {:.1} y2 {:.1}  score {:.3}",
                b.bbox[0], b.bbox[1], b.bbox[2], b.bbox[3], b.score
            );
        }
    }
    Ok(())
}
