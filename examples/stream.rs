//! The paper's whole system as a library call: frames in, the shipped
//! detector finds the pedestrians, the tracker links them, and the model
//! gives a crossing probability per track and frame; each stage timed. The
//! library side of `vitped predict`.
//!
//! ```sh
//! cargo run --release --example stream
//! ```

use std::path::Path;

use vitped::media::frames::FrameSource;
use vitped::perception::detector::{DecodeOptions, Detector};
use vitped::perception::tracker::TrackerOptions;
use vitped::runtime::pipeline::{Pipeline, PipelineOptions, Tracking};
use vitped::runtime::stream::{crosses, probability_text, StreamOptions};
use vitped::{Backend, Model};

fn main() -> vitped::Result<()> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let model = Model::load(&root.join("weights/bbox-only-jaad_all.safetensors"))?;
    // Real frames: 40 of OpenCV's vtest.avi.
    let mut frames = FrameSource::folder(&root.join("tests/fixtures/vtest-excerpt/img1"))?;
    let tracking = Tracking::Detect {
        detector: Box::new(Detector::load(
            &root.join("weights/nanodet-g-416.safetensors"),
        )?),
        decode: DecodeOptions::default(),
        batch: 4,
        tracker: TrackerOptions::default(),
    };
    let opts = PipelineOptions {
        stride: 1,
        stream: StreamOptions {
            max_tracks: 32,
            ego_action: 0, // a fixed camera: the "vehicle" is stopped
            cache_slices: true,
            ..StreamOptions::default()
        },
        ..PipelineOptions::default()
    };
    // The CPU backend needs no adapter; Backend::gpu(...) runs the same on a GPU.
    let mut pipeline = Pipeline::new(&model, &Backend::cpu(), tracking, opts)?;
    let summary = pipeline.run(&mut frames, |r| {
        for p in r.predictions {
            let verdict = if crosses(p.probability) {
                "will cross"
            } else {
                "will not cross"
            };
            println!(
                "frame {:>2}  track {:>2}  p = {}  {verdict}",
                p.frame,
                p.track,
                probability_text(p.probability, 3)
            );
        }
        Ok(())
    })?;
    println!(
        "{} frames, {} probabilities in {:.2} s",
        summary.frames, summary.predictions, summary.seconds
    );
    for (stage, seconds) in summary.stages.named() {
        println!("  {stage:<8} {:>6.1} ms", seconds * 1e3);
    }
    Ok(())
}
