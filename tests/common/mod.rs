//! Shared by the test files: the GPU context (a missing adapter fails the
//! test with the install hint; it never skips) and GPU-vs-CPU comparison.
#![allow(dead_code)]

use std::sync::{Arc, OnceLock};

use vitped::cpu::CpuPlan;
use vitped::gpu::{AdapterRequest, GpuContext, GpuPlan, LinearVariant};
use vitped::graph::Graph;
use vitped::ops::ValueId;

pub fn gpu() -> Arc<GpuContext> {
    static CTX: OnceLock<Arc<GpuContext>> = OnceLock::new();
    CTX.get_or_init(
        || match GpuContext::new(&AdapterRequest::default().with_env()) {
            Ok(c) => Arc::new(c),
            Err(e) => panic!("GPU tests need an adapter: {e}"),
        },
    )
    .clone()
}

/// Runs the graph's inputs (in declaration order) through both backends and
/// returns (cpu, gpu) values of `out`.
pub fn run_both(
    graph: &Graph,
    inputs: &[Vec<f32>],
    out: ValueId,
    variant: Option<LinearVariant>,
) -> (Vec<f32>, Vec<f32>) {
    let mut cpu = CpuPlan::new(graph, &[out]);
    let gpu_plan = GpuPlan::new(&gpu(), graph, &[out], variant).expect("gpu plan");
    for ((_, id), data) in graph.inputs.iter().zip(inputs) {
        cpu.write_input(*id, data);
        gpu_plan.write_input(*id, data);
    }
    cpu.run();
    let g = gpu_plan.run().expect("gpu run").values.remove(0);
    (cpu.read(out), g)
}

/// max |a - b| / max(1, |b|): the error measure every tolerance here uses.
pub fn max_rel_err(got: &[f32], want: &[f32]) -> f32 {
    assert_eq!(got.len(), want.len(), "length mismatch");
    got.iter()
        .zip(want)
        .map(|(g, w)| {
            if g.is_nan() != w.is_nan() {
                f32::INFINITY
            } else {
                (g - w).abs() / w.abs().max(1.0)
            }
        })
        .fold(0.0, f32::max)
}

pub fn assert_close(got: &[f32], want: &[f32], tol: f32, what: &str) {
    let e = max_rel_err(got, want);
    assert!(e <= tol, "{what}: max error {e:e} over tolerance {tol:e}");
}

/// The full JAAD annotations: the folder `VITPED_JAAD` names (default
/// ../shared/jaad). Missing, the test fails loudly and says how to get it.
pub fn jaad_dir() -> std::path::PathBuf {
    let dir = std::env::var("VITPED_JAAD")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| {
            std::path::PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/jaad"))
        });
    assert!(
        dir.join("annotations").is_dir(),
        "JAAD annotations not found at {} — this test did NOT run. Clone the dataset's public repository \
         (ykotseruba/JAAD) and set VITPED_JAAD to it.",
        dir.display()
    );
    dir
}

/// Runs the `vitped` binary: (success, stdout, stderr). A panic is a test failure.
pub fn vitped(args: &[&str]) -> (bool, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_vitped"))
        .args(args)
        .output()
        .expect("run vitped");
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(
        !stderr.contains("panicked"),
        "vitped {args:?} panicked:\n{stderr}"
    );
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).to_string(),
        stderr,
    )
}
