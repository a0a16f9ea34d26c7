#![warn(missing_docs)]
//! The two backends behind one trait: a graph is planned once on a backend,
//! then its inputs are written, it is run and its outputs are read, as often
//! as the caller likes.

use std::sync::Arc;

use crate::cpu::CpuPlan;
use crate::error::Result;
use crate::gpu::{GpuContext, GpuPlan, LinearVariant};
use crate::graph::Graph;
use crate::ops::ValueId;

/// What one run reports.
#[derive(Clone, Copy, Debug, Default)]
pub struct RunStats {
    /// Seconds the device spent in the compute pass, where the adapter has timestamps.
    pub kernel_seconds: Option<f64>,
}

/// One kernel's time in a profiled run ([`Plan::profile`]).
#[derive(Clone, Debug, PartialEq)]
pub struct KernelTime {
    /// Index of the op in `Graph::ops`.
    pub op: usize,
    /// The kernel (GPU: its pipeline name; CPU: the op's name).
    pub kernel: &'static str,
    /// Seconds it took.
    pub seconds: f64,
}

/// A graph made executable: every buffer allocated, every kernel chosen.
pub trait Plan {
    /// Sets input `id` for the next run; the length must be the input's.
    fn write_input(&mut self, id: ValueId, data: &[f32]) -> Result<()>;
    /// Runs every op once (on a GPU: one queue submission).
    fn run(&mut self) -> Result<RunStats>;
    /// Writes every input from `inputs` and runs. A plan that can read the
    /// caller's memory in place (the CPU's) does so instead of copying it:
    /// the inputs are then not held twice.
    fn run_with(&mut self, inputs: &[(ValueId, &[f32])]) -> Result<RunStats> {
        for (id, data) in inputs {
            self.write_input(*id, data)?;
        }
        self.run()
    }
    /// A value planned for reading, as of the last run.
    fn read(&self, id: ValueId) -> Result<&[f32]>;
    /// Compute dispatches per run, for plans that have them (GPU).
    fn dispatches(&self) -> Option<usize> {
        None
    }
    /// Runs every op once on the inputs last written, timing each kernel
    /// apart (a GPU plan puts each dispatch in its own timed pass, so the
    /// total is a little above a plain run's). For finding what to speed up;
    /// plain runs are what benchmarks time.
    ///
    /// # Errors
    /// [`crate::Error::Plan`] where the plan cannot time its kernels (a GPU
    /// without timestamp queries, a CPU batch cut into parts), and the run's errors.
    fn profile(&mut self) -> Result<Vec<KernelTime>> {
        Err(crate::Error::Plan(
            "this plan cannot time its kernels one by one".into(),
        ))
    }
}

/// Where a graph runs.
#[derive(Clone)]
pub enum Backend {
    /// The CPU reference backend.
    Cpu,
    /// A wgpu adapter.
    Gpu(Arc<GpuContext>),
}

impl Backend {
    /// `cpu`, or `gpu: ` and the adapter.
    pub fn name(&self) -> String {
        match self {
            Backend::Cpu => "cpu".into(),
            Backend::Gpu(c) => format!("gpu: {}", c.describe()),
        }
    }

    /// True for a wgpu adapter.
    pub fn is_gpu(&self) -> bool {
        matches!(self, Backend::Gpu(_))
    }

    /// Plans `graph` here; `reads` are the values `Plan::read` may return.
    /// `variant` overrides the GPU's linear kernel choice (ignored on the CPU).
    ///
    /// # Errors
    /// [`crate::Error::Plan`] when the plan is over the limits or the device's
    /// (the message names the tensor and the sizes), [`crate::Error::Gpu`] when
    /// a kernel does not compile.
    pub fn plan(
        &self,
        graph: &Graph,
        reads: &[ValueId],
        variant: Option<LinearVariant>,
    ) -> Result<Box<dyn Plan>> {
        Ok(match self {
            Backend::Cpu => Box::new(CpuPlan::new(graph, reads)?),
            Backend::Gpu(ctx) => Box::new(GpuPlan::new(ctx, graph, reads, variant)?),
        })
    }
}

/// The largest |a - b| over two equally long outputs (GPU against CPU).
pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max)
}
