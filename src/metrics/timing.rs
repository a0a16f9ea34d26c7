//! Timing models the way `vitped bench` and `cargo bench --bench models`
//! report them: warm-up runs, then N timed runs, median and spread, clips
//! per second, achieved GFLOP/s and the share of wall time the GPU spent in
//! kernels. Ratios between backends are always GPU/CPU throughput.
#![warn(missing_docs)]

use std::collections::BTreeMap;
use std::path::Path;

use crate::error::{Error, Result};
use crate::io::tensor::Tensor;
use crate::ops::OpInfo;
use crate::runtime::session::Session;

/// The presets of a folder of configs, read at run time, or without one
/// those built in ([`crate::model::presets::PRESETS`], `weights/configs/`);
/// sorted by name: (name = file stem, JSON text).
pub fn presets(dir: Option<&Path>) -> Result<Vec<(String, String)>> {
    let Some(dir) = dir else {
        let mut out: Vec<(String, String)> = crate::model::presets::PRESETS
            .iter()
            .map(|(n, j)| (n.to_string(), j.to_string()))
            .collect();
        out.sort();
        return Ok(out);
    };
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut out = Vec::new();
    for e in entries {
        let p = e.map_err(|e| Error::io(dir, e))?.path();
        if p.extension().is_some_and(|x| x == "json") {
            let name = p
                .file_stem()
                .unwrap_or_default()
                .to_string_lossy()
                .to_string();
            out.push((name, crate::io::read_text(&p)?));
        }
    }
    out.sort();
    if out.is_empty() {
        return Err(Error::data(dir, "holds no preset configs (*.json)"));
    }
    Ok(out)
}

/// The timings of one (model, backend, batch).
#[derive(Clone, Debug, PartialEq)]
pub struct Timing {
    /// Samples per run.
    pub batch: usize,
    /// Timed runs.
    pub runs: usize,
    /// Median wall time of a run, ms.
    pub ms_median: f64,
    /// Fastest run, ms.
    pub ms_min: f64,
    /// The 90th percentile run (nearest rank), ms.
    pub ms_p90: f64,
    /// Slowest run, ms.
    pub ms_max: f64,
    /// Samples per second at the median.
    pub clips_per_s: f64,
    /// Achieved GFLOP/s of the model's FLOPs.
    pub gflops: f64,
    /// Kernel time / wall time on GPUs with timestamp queries.
    pub gpu_time_share: Option<f64>,
    /// Compute dispatches per run (GPU).
    pub dispatches: Option<usize>,
    /// Parts the batch is cut into (CPU; 1: whole).
    pub parts: usize,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// How long a measurement times: `warmup` untimed runs, then at least
/// `runs` timed ones and until they add up to `min_seconds` (a 3 ms plan
/// timed five times says nothing a second run would repeat).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Runs {
    /// Untimed runs first.
    pub warmup: usize,
    /// Timed runs, at least.
    pub runs: usize,
    /// Seconds of timed runs, at least.
    pub min_seconds: f64,
}

impl Runs {
    /// Exactly `runs` timed runs after one untimed.
    pub fn exactly(runs: usize) -> Self {
        Runs {
            warmup: 1,
            runs,
            min_seconds: 0.0,
        }
    }
}

/// Times predictions of `inputs` (one batch: as many samples as the
/// session's batch) as `runs` says; `on_run(i)` is called before each
/// timed run (progress).
pub fn measure(
    session: &mut Session,
    inputs: &BTreeMap<String, Tensor>,
    flop_per_clip: u64,
    runs: Runs,
    on_run: impl FnMut(usize),
) -> Result<Timing> {
    let batch = session.batch();
    let mut t = measure_runs((batch, runs), flop_per_clip, on_run, || {
        session.predict(inputs)?;
        Ok((session.last_wall_seconds, session.last_kernel_seconds))
    })?;
    t.dispatches = session.dispatches();
    t.parts = session.parts();
    Ok(t)
}

/// The timing of calls of `run` as `runs` says, `batch` samples a call;
/// `run` returns its wall seconds and, where the device timed it, its
/// kernel seconds. The [`Timing`]'s plan fields are left for the caller
/// (no dispatch count, one part).
pub fn measure_runs(
    (batch, runs): (usize, Runs),
    flop_per_clip: u64,
    mut on_run: impl FnMut(usize),
    mut run: impl FnMut() -> Result<(f64, Option<f64>)>,
) -> Result<Timing> {
    for _ in 0..runs.warmup {
        run()?;
    }
    let least = runs.runs.max(1);
    let mut wall = Vec::with_capacity(least);
    let mut share = Vec::new();
    let started = std::time::Instant::now();
    while wall.len() < least || started.elapsed().as_secs_f64() < runs.min_seconds {
        on_run(wall.len());
        let (w, kernel) = run()?;
        wall.push(w);
        if let Some(k) = kernel {
            share.push((k / w).min(1.0));
        }
    }
    let (ms_min, ms_max) = wall
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &w| (a.min(w), b.max(w)));
    let med = median(&mut wall);
    // `median` sorted the runs.
    let p90 = wall[((wall.len() as f64 * 0.9).ceil() as usize).clamp(1, wall.len()) - 1];
    Ok(Timing {
        batch,
        runs: wall.len(),
        ms_median: med * 1e3,
        ms_min: ms_min * 1e3,
        ms_p90: p90 * 1e3,
        ms_max: ms_max * 1e3,
        clips_per_s: batch as f64 / med,
        gflops: flop_per_clip as f64 * batch as f64 / med / 1e9,
        gpu_time_share: (!share.is_empty()).then(|| median(&mut share)),
        dispatches: None,
        parts: 1,
    })
}

/// One op's time in [`profile`]: the median over the profiled runs.
#[derive(Clone, Debug, PartialEq)]
pub struct OpProfile {
    /// Index in `Graph::ops`.
    pub op: usize,
    /// The name of the op's output value (e.g. `streams.bbox.block0.mlp1`).
    pub name: String,
    /// The op's kind (`linear`, `attention`, ...).
    pub kind: &'static str,
    /// Its kernels in order, with each one's median seconds.
    pub kernels: Vec<(&'static str, f64)>,
    /// Floating-point operations of the op.
    pub flops: u64,
}

impl OpProfile {
    /// Median seconds of all its kernels together.
    pub fn seconds(&self) -> f64 {
        self.kernels.iter().map(|k| k.1).sum()
    }
}

/// Times every op of `graph` on `backend`, kernel by kernel
/// ([`crate::runtime::backend::Plan::profile`]), after `warmup` plain runs; each
/// kernel's time is its median over `runs` profiled runs. On the CPU the
/// graph runs as one plan (a batch is not cut into parts), so the figures
/// are per op, not the throughput of `bench`.
///
/// # Errors
/// A missing input, the plan's errors, and [`Error::Plan`] where the backend
/// cannot time kernels (a GPU without timestamp queries).
pub fn profile(
    graph: &crate::graph::Graph,
    backend: &crate::runtime::backend::Backend,
    inputs: &BTreeMap<String, Tensor>,
    warmup: usize,
    runs: usize,
) -> Result<Vec<OpProfile>> {
    // Profiles name the ops the backend runs: the graph after its passes.
    let graph = &*backend.rewrite(graph);
    let reads: Vec<_> = graph
        .outputs
        .get("probability")
        .into_iter()
        .copied()
        .collect();
    let mut plan = backend.plan(graph, &reads)?;
    for (name, id) in &graph.inputs {
        let t = inputs
            .get(name)
            .ok_or_else(|| Error::input(name.as_str(), "missing"))?;
        plan.write_input(*id, &t.data)?;
    }
    for _ in 0..warmup {
        plan.run()?;
    }
    let mut samples: Vec<KernelSample> = Vec::new();
    for _ in 0..runs.max(1) {
        let times = plan.profile()?;
        if samples.is_empty() {
            samples = times.iter().map(|t| (t.op, t.kernel, Vec::new())).collect();
        }
        for (s, t) in samples.iter_mut().zip(times) {
            s.2.push(t.seconds);
        }
    }
    let mut out: Vec<OpProfile> = Vec::new();
    for (op, kernel, mut secs) in samples {
        let s = median(&mut secs);
        match out.last_mut() {
            Some(p) if p.op == op => p.kernels.push((kernel, s)),
            _ => {
                let o = &graph.ops[op];
                out.push(OpProfile {
                    op,
                    name: graph.values[o.output_id()].name.clone(),
                    kind: o.name(),
                    kernels: vec![(kernel, s)],
                    flops: o.flops(),
                });
            }
        }
    }
    Ok(out)
}

/// (op, kernel, seconds of each profiled run).
type KernelSample = (usize, &'static str, Vec<f64>);
