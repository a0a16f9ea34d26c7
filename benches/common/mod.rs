//! What several benches share (each compiles this file as `mod common;`,
//! so a bench that uses only some of it leaves the rest unused).
#![allow(dead_code)]

use std::sync::Arc;

use vitped::gpu::{AdapterRequest, GpuContext};
use vitped::graph::Graph;
use vitped::ops::{Activation, Linear};
use vitped::rng::Rng;

/// The adapter whose name contains `WGPU_ADAPTER_NAME` (any, without it);
/// without one the bench ends with the install hint.
pub fn gpu() -> Arc<GpuContext> {
    let request = AdapterRequest {
        name: std::env::var("WGPU_ADAPTER_NAME").ok(),
        ..Default::default()
    };
    Arc::new(GpuContext::new(&request).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(1)
    }))
}

/// `VITPED_ROUNDS`, else `default`.
pub fn rounds(default: usize) -> usize {
    std::env::var("VITPED_ROUNDS")
        .ok()
        .and_then(|r| r.parse().ok())
        .unwrap_or(default)
}

/// The middle value (the upper one of an even count).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// One linear layer `[m, k] → [m, n]` with a bias, seeded weights.
pub fn linear_graph(m: usize, k: usize, n: usize) -> Graph {
    let mut g = Graph::default();
    let mut rng = Rng::new(2);
    let x = g.input("x", vec![m, k]);
    let w = g.constant("w", vec![n, k], Arc::new(rng.vec_uniform(n * k, 0.1)));
    let b = g.constant("b", vec![n], Arc::new(rng.vec_uniform(n, 0.1)));
    let y = g.temp("y", vec![m, n]);
    g.push(Linear {
        x,
        w,
        bias: Some(b),
        y,
        m,
        k,
        n,
        act: Activation::None,
        residual: None,
        norm: None,
    })
    .expect("graph");
    g
}
