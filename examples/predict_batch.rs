//! Load a shipped model, run one batch of real JAAD windows, and read an
//! intermediate (tap) back, on the GPU where there is one, else on the CPU.
//!
//! ```sh
//! cargo run --release --example predict_batch
//! ```

use std::path::Path;
use std::sync::Arc;

use vitped::data::features::{model_specs, stream_inputs};
use vitped::data::sequences::{windows, Split, Subset};
use vitped::gpu::{AdapterRequest, GpuContext};
use vitped::{Backend, Model, Session};

fn main() -> vitped::Result<()> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let model = Model::load(&root.join("weights/bbox-only-jaad_all.safetensors"))?;
    println!("{}", model.config.name().unwrap_or("model"));

    // The benchmark's windows of the JAAD excerpt shipped with the tests,
    // turned into the model's inputs (one tensor per stream).
    let ws = windows(
        &root.join("tests/fixtures/jaad-excerpt"),
        Subset::All,
        Split::Test,
    )?;
    let inputs = stream_inputs(&ws, &model_specs(&model.config)?)?;
    for (name, t) in &inputs {
        println!("input `{name}`: {:?}", t.shape);
    }

    let backend = match GpuContext::new(&AdapterRequest::default()) {
        Ok(ctx) => Backend::gpu(Arc::new(ctx)),
        Err(e) => {
            eprintln!("no GPU ({e}); using the CPU backend");
            Backend::cpu()
        }
    };
    // Planned once for 64 windows per submission; the taps are read back too.
    let tap = "streams.bbox.pooled";
    let mut session = Session::new(&model, &backend, 64, &[tap])?;
    let out = session.predict(&inputs)?;
    println!(
        "{} windows on {} in {:.1} ms",
        out.probability.len(),
        backend.name(),
        session.last_wall_seconds * 1e3
    );
    let pooled = &out.taps[tap];
    println!(
        "tap `{tap}`: {:?} (the pooled encoder output per window)",
        pooled.shape
    );
    for (w, p) in ws.iter().zip(&out.probability).step_by(40) {
        println!(
            "  {} {} from frame {}: p(cross) = {p:.3}, truth {}",
            w.video, w.pedestrian, w.start_frame, w.label
        );
    }
    Ok(())
}
