//! Feed frames and tracks to the streaming predictor and get a crossing
//! probability per track and frame: the library side of `vitped predict`.
//!
//! ```sh
//! cargo run --release --example stream
//! ```

use std::path::Path;

use vitped::vision::frames::FrameSource;
use vitped::vision::stream::{StreamOptions, StreamingPredictor};
use vitped::vision::tracks::Tracks;
use vitped::{Backend, Model};

fn main() -> vitped::Result<()> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let model = Model::load(&root.join("weights/bbox-only-jaad_all.safetensors"))?;
    // Real frames (OpenCV's vtest.avi) and their tracks (MOTChallenge format).
    let excerpt = root.join("tests/fixtures/vtest-excerpt");
    let tracks = Tracks::read(&excerpt.join("tracks.txt"))?;
    let mut frames = FrameSource::folder(&excerpt.join("img1"))?;

    let opts = StreamOptions {
        max_tracks: 32,
        ego_action: 0, // a fixed camera: the "vehicle" is stopped
        cache_slices: true,
    };
    // The CPU backend needs no adapter; Backend::Gpu(...) runs the same on a GPU.
    let mut predictor = StreamingPredictor::new(&model, &Backend::Cpu, opts)?;
    println!("windows of {} frames", predictor.window());
    while let Some(frame) = frames.next_frame()? {
        let out = predictor.push(&frame, tracks.at(frame.index))?;
        for p in out {
            let verdict = if p.probability >= 0.5 {
                "will cross"
            } else {
                "will not cross"
            };
            println!(
                "frame {:>2}  track {:>2}  p = {:.2}  {verdict}",
                p.frame, p.track, p.probability
            );
        }
    }
    Ok(())
}
