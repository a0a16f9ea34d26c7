//! Each preset at batch 1 and 32 on the GPU and the CPU backend, timed by
//! `vitped::metrics::timing::measure` (as `vitped bench` is): GPU/CPU throughput and
//! the share of GPU wall time spent in kernels. `cargo bench --bench models`.

mod common;

use vitped::metrics::timing::{measure, Runs};
use vitped::model::presets::{synthetic_inputs, PRESETS};
use vitped::{Backend, Model, Session};

fn main() {
    let ctx = common::gpu();
    let gpu = Backend::gpu(ctx.clone());
    println!("adapter: {}", ctx.describe());
    println!(
        "{:<20} {:>5} {:>11} {:>11} {:>19} {:>14}",
        "preset", "batch", "gpu ms", "cpu ms", "GPU/CPU throughput", "GPU in kernels"
    );
    let quick = std::env::var("VITPED_BENCH_QUICK").is_ok();
    for (name, json) in PRESETS {
        let model = Model::init(json, 0).unwrap();
        let flop = model.graph(1).unwrap().flops();
        for batch in [1usize, 32] {
            if quick && batch == 32 && *name != "bbox-only" {
                continue;
            }
            let inputs = synthetic_inputs(&model, batch, 3);
            let mut c = Session::new(&model, &Backend::cpu(), batch, &[]).unwrap();
            let mut g = match Session::new(&model, &gpu, batch, &[]) {
                Ok(s) => s,
                Err(e) => {
                    println!("{name:<20} {batch:>5}  GPU plan refused: {e}");
                    continue;
                }
            };
            let runs = if *name == "spatiotemporal-224" { 2 } else { 5 };
            let ct = measure(&mut c, &inputs, flop, Runs::exactly(runs), |_| {}).unwrap();
            let gt = measure(&mut g, &inputs, flop, Runs::exactly(runs), |_| {}).unwrap();
            let share = gt
                .gpu_time_share
                .map_or("n/a".into(), |s| format!("{:.1}%", 100.0 * s));
            println!(
                "{name:<20} {batch:>5} {:>11.2} {:>11.2} {:>18.2}x {:>14}",
                gt.ms_median,
                ct.ms_median,
                gt.clips_per_s / ct.clips_per_s,
                share
            );
        }
    }
}
