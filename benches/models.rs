//! Each preset at batch 1 and 32: one inference on the GPU and the CPU
//! backend, their ratio, and the share of GPU wall time spent outside the
//! kernels (input upload, submission, readback). `cargo bench --bench models`.

use std::sync::Arc;

use vitped::gpu::{AdapterRequest, GpuContext};
use vitped::model::presets::{synthetic_inputs, PRESETS};
use vitped::{Backend, Model, Session};

fn main() {
    let ctx = Arc::new(
        GpuContext::new(&AdapterRequest::default().with_env()).unwrap_or_else(|e| {
            eprintln!("{e}");
            std::process::exit(1)
        }),
    );
    let gpu = Backend::Gpu(ctx.clone());
    println!("adapter: {}", ctx.describe());
    println!(
        "{:<20} {:>5} {:>11} {:>11} {:>8} {:>14}",
        "preset", "batch", "gpu ms", "cpu ms", "cpu/gpu", "outside kernels"
    );
    let quick = std::env::var("VITPED_BENCH_QUICK").is_ok();
    for (name, json) in PRESETS {
        let model = Model::init(json, 0).unwrap();
        for batch in [1usize, 32] {
            if *name == "spatiotemporal-224" && batch == 32 {
                // 32 clips of 224×224×16 need 308 MiB of input: over a 128 MiB binding.
                println!("{name:<20} {batch:>5}  (over the adapter's storage binding; run as 32 × batch 1 by Session)");
                continue;
            }
            if quick && batch == 32 && *name != "bbox-only" {
                continue;
            }
            let inputs = synthetic_inputs(&model, batch, 3);
            let mut c = Session::new(&model, &Backend::Cpu, batch, &[]).unwrap();
            let mut g = match Session::new(&model, &gpu, batch, &[]) {
                Ok(s) => s,
                Err(e) => {
                    println!("{name:<20} {batch:>5}  GPU plan refused: {e}");
                    continue;
                }
            };
            let reps = if *name == "spatiotemporal-224" { 2 } else { 5 };
            let (mut cb, mut gb, mut kb) = (f64::MAX, f64::MAX, None);
            g.predict(&inputs).unwrap();
            for _ in 0..reps {
                c.predict(&inputs).unwrap();
                cb = cb.min(c.last_wall_seconds);
                g.predict(&inputs).unwrap();
                if g.last_wall_seconds < gb {
                    gb = g.last_wall_seconds;
                    kb = g.last_kernel_seconds;
                }
            }
            let outside = kb
                .map(|k| format!("{:.1}%", 100.0 * (1.0 - k / gb).max(0.0)))
                .unwrap_or_else(|| "n/a".into());
            println!(
                "{name:<20} {batch:>5} {:>11.2} {:>11.2} {:>8.2} {:>14}",
                gb * 1e3,
                cb * 1e3,
                cb / gb,
                outside
            );
        }
    }
}
