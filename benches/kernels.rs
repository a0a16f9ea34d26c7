//! Per-kernel throughput, GPU (the chosen adapter) beside the CPU reference,
//! at the sizes the models use. `cargo bench --bench kernels`.
//! GPU time is the compute pass measured with timestamp queries where the
//! adapter has them (else wall time of a whole run).

mod common;

use std::sync::Arc;
use std::time::Instant;

use vitped::gpu::{GpuContext, KernelFamily};
use vitped::graph::Graph;
use vitped::ops::{Attention, LayerNorm, Unary, UnaryFn};
use vitped::rng::Rng;
use vitped::Backend;

/// (cpu seconds, gpu seconds) per run of the graph's single output.
fn time(
    ctx: &Arc<GpuContext>,
    g: &Graph,
    variant: Option<KernelFamily>,
    reps: usize,
) -> (f64, f64) {
    let out = g.ops.last().unwrap().output_id();
    let mut rng = Rng::new(1);
    let mut cpu = Backend::cpu().plan(g, &[out]).expect("plan");
    let options = vitped::PlanOptions {
        kernels: variant,
        fold_norms: false,
        ..Default::default()
    };
    let mut gpu = Backend::gpu(ctx.clone())
        .with_options(options)
        .plan(g, &[out])
        .expect("plan");
    for (_, id) in &g.inputs {
        let data = rng.vec_uniform(g.values[*id].len(), 1.0);
        cpu.write_input(*id, &data).unwrap();
        gpu.write_input(*id, &data).unwrap();
    }
    cpu.run().unwrap();
    gpu.run().unwrap();
    let c = common::median(
        (0..reps)
            .map(|_| {
                let t = Instant::now();
                cpu.run().unwrap();
                t.elapsed().as_secs_f64()
            })
            .collect(),
    );
    let gt = common::median(
        (0..reps)
            .map(|_| {
                let t = Instant::now();
                let r = gpu.run().unwrap();
                r.kernel_seconds
                    .unwrap_or_else(|| t.elapsed().as_secs_f64())
            })
            .collect(),
    );
    (c, gt)
}

fn attention(groups: usize, tokens: usize, heads: usize, d: usize) -> Graph {
    let mut g = Graph::default();
    let qkv = g.input("qkv", vec![groups, tokens, 3 * d]);
    let y = g.temp("y", vec![groups, tokens, d]);
    g.push(Attention {
        qkv,
        y,
        groups,
        tokens,
        heads,
        head_dim: d / heads,
        causal: false,
    })
    .expect("graph");
    g
}

fn layernorm(rows: usize, width: usize) -> Graph {
    let mut g = Graph::default();
    let x = g.input("x", vec![rows, width]);
    let gamma = g.constant("g", vec![width], Arc::new(vec![1.0; width]));
    let beta = g.constant("b", vec![width], Arc::new(vec![0.0; width]));
    let y = g.temp("y", vec![rows, width]);
    g.push(LayerNorm {
        x,
        gamma,
        beta,
        y,
        rows,
        width,
        eps: 1e-6,
    })
    .expect("graph");
    g
}

fn gelu(len: usize) -> Graph {
    let mut g = Graph::default();
    let x = g.input("x", vec![len]);
    let y = g.temp("y", vec![len]);
    g.push(Unary {
        x,
        y,
        len,
        f: UnaryFn::GeluErf,
    })
    .expect("graph");
    g
}

fn main() {
    let ctx = common::gpu();
    println!(
        "adapter: {}  (timestamps: {})",
        ctx.describe(),
        ctx.device
            .features()
            .contains(wgpu::Features::TIMESTAMP_QUERY)
    );
    println!(
        "{:<34} {:>10} {:>12} {:>12} {:>9}",
        "kernel", "work", "gpu", "cpu", "GPU/CPU throughput"
    );
    let report = |name: String, work: f64, unit: &str, (c, g): (f64, f64)| {
        println!(
            "{name:<34} {:>8.2} {unit:<2} {:>9.2} {unit:<2}/s {:>7.2} {unit:<2}/s {:>8.2}x",
            work,
            work / g,
            work / c,
            c / g
        );
    };
    for &(m, k, n) in &[
        (512, 512, 512),
        (392, 128, 384),
        (1568, 192, 768),
        (1568, 768, 192),
    ] {
        let flops = 2.0 * (m * k * n) as f64 / 1e9;
        for v in [
            KernelFamily::Blocked,
            KernelFamily::Tiled,
            KernelFamily::Subgroup,
        ] {
            report(
                format!("linear {m}x{k}->{n} {v:?}"),
                flops,
                "GF",
                time(&ctx, &common::linear_graph(m, k, n), Some(v), 5),
            );
        }
    }
    for &(tokens, heads, d) in &[(392, 4, 128), (1568, 4, 192)] {
        let flops = 4.0 * (tokens * tokens * d) as f64 / 1e9;
        // The blocked family runs the plain kernel, the subgroup family the
        // shared-key one (where the adapter has 8-lane subgroups).
        for v in [KernelFamily::Blocked, KernelFamily::Subgroup] {
            report(
                format!("attention {tokens} tok {heads} heads d{d} {v:?}"),
                flops,
                "GF",
                time(&ctx, &attention(1, tokens, heads, d), Some(v), 3),
            );
        }
    }
    let gb = |n: usize| (n * 8) as f64 / 1e6; // read + write f32, in MB
    report(
        "layernorm 1568x192".into(),
        gb(1568 * 192),
        "MB",
        time(&ctx, &layernorm(1568, 192), Some(KernelFamily::Blocked), 9),
    );
    report(
        "layernorm 1568x192 wg/row".into(),
        gb(1568 * 192),
        "MB",
        time(&ctx, &layernorm(1568, 192), Some(KernelFamily::Tiled), 9),
    );
    report(
        "gelu 1568x768".into(),
        gb(1568 * 768),
        "MB",
        time(&ctx, &gelu(1568 * 768), None, 9),
    );
}
