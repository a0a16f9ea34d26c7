//! The lavapipe targets of the performance work, as ratios measured in one
//! process, round after round (these machines are noisy, so each round
//! measures everything side by side): the linear kernel at 512³ (GFLOP/s
//! from the pass timestamps), small-multimodal end to end (GFLOP/s of
//! `Session::predict`'s wall time, inputs in and probabilities out) and its
//! ratio to that linear rate, the sum of its kernels' times
//! (`Plan::profile`) against the pass, and bbox-only's dispatches at batch 1.
//! `cargo bench --bench targets` (`VITPED_ROUNDS`, default 5).

mod common;

use std::time::Instant;

use vitped::metrics::timing::{measure, profile, Runs};
use vitped::model::presets::{synthetic_inputs, PRESETS};

use vitped::rng::Rng;
use vitped::{Backend, Model, Session};

fn preset(name: &str) -> Model {
    let json = PRESETS.iter().find(|p| p.0 == name).expect("preset").1;
    Model::init(json, 0).expect("model")
}

fn main() {
    let ctx = common::gpu();
    let gpu = Backend::gpu(ctx.clone());
    let rounds = common::rounds(5);
    println!("adapter: {}", ctx.describe());

    let bbox = preset("bbox-only");
    let s = Session::new(&bbox, &gpu, 1, &[]).expect("plan");
    println!(
        "bbox-only batch 1: {} dispatches",
        s.dispatches().unwrap_or(0)
    );

    let lin = common::linear_graph(512, 512, 512);
    let out = lin.ops[0].output_id();
    let mut lin_plan = gpu.plan(&lin, &[out]).expect("plan");
    let x = Rng::new(1).vec_uniform(512 * 512, 1.0);
    lin_plan.write_input(lin.inputs[0].1, &x).expect("input");
    lin_plan.run().expect("run");
    let lin_gflop = 2.0 * 512f64.powi(3) / 1e9;

    let model = preset("small-multimodal");
    let flop = model.graph(1).expect("graph").flops();
    let batches = [1usize, 32];
    let mut sessions: Vec<(usize, Session, _)> = batches
        .iter()
        .map(|&b| {
            let s = Session::new(&model, &gpu, b, &[]).expect("plan");
            (b, s, synthetic_inputs(&model, b, 3))
        })
        .collect();
    println!(
        "{:>5} {:>14} {:>6} {:>14} {:>11} {:>9} {:>13}",
        "round", "linear 512³", "batch", "end to end", "ratio", "pass", "kernel sum"
    );
    let mut ratios: Vec<Vec<f64>> = vec![Vec::new(); batches.len()];
    for r in 0..rounds {
        let lin_s = common::median(
            (0..5)
                .map(|_| {
                    let t = Instant::now();
                    let k = lin_plan.run().expect("run").kernel_seconds;
                    k.unwrap_or_else(|| t.elapsed().as_secs_f64())
                })
                .collect(),
        );
        let lin_rate = lin_gflop / lin_s;
        for (i, (b, s, inputs)) in sessions.iter_mut().enumerate() {
            let runs = if *b == 1 { 9 } else { 3 };
            let t = measure(s, inputs, flop, Runs::exactly(runs), |_| {}).expect("run");
            let graph = model.graph(*b).expect("graph");
            let kernels: f64 = profile(&graph, &gpu, inputs, 0, 1)
                .expect("profile")
                .iter()
                .map(|o| o.seconds())
                .sum();
            let pass = t.gpu_time_share.map_or(f64::NAN, |s| s * t.ms_median);
            ratios[i].push(t.gflops / lin_rate);
            println!(
                "{r:>5} {:>8.2} GF/s {b:>6} {:>8.2} GF/s {:>10.0}% {:>6.1} ms {:>10.1} ms",
                lin_rate,
                t.gflops,
                100.0 * t.gflops / lin_rate,
                pass,
                kernels * 1e3
            );
        }
    }
    for (b, r) in batches.iter().zip(ratios) {
        println!(
            "small-multimodal batch {b}: end to end / linear 512³, median of {rounds} rounds: {:.0}%",
            100.0 * common::median(r)
        );
    }
}
