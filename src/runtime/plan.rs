//! What both backends' plans are: a graph made executable, with its inputs
//! written, run and read as often as the caller likes.

use crate::error::Result;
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
pub trait Plan: Send {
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
    /// Runs only the batch's first `samples` samples, where they are whole
    /// parts of a batch cut into parts (`cpu::split`): the other parts do
    /// not run, and the reads hold those samples only. `inputs` are the
    /// whole batch's. None where the plan cannot (then run it whole).
    fn run_first(
        &mut self,
        samples: usize,
        inputs: &[(ValueId, &[f32])],
    ) -> Option<Result<RunStats>> {
        let _ = (samples, inputs);
        None
    }
    /// A value planned for reading, as of the last run.
    fn read(&self, id: ValueId) -> Result<&[f32]>;
    /// Compute dispatches per run, for plans that have them (GPU).
    fn dispatches(&self) -> Option<usize> {
        None
    }
    /// The kernels each op of the planned graph runs, in op order (GPU:
    /// pipeline names; CPU: the op's name).
    fn kernels(&self) -> Vec<Vec<&'static str>>;
    /// How many parts a run cuts the batch into, each planned whole and
    /// taken by whichever thread is free (`cpu::split`); 1 for one plan.
    fn parts(&self) -> usize {
        1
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
