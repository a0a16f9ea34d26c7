//! The reference backend: every op of [`for_each_op!`](crate::for_each_op)
//! written plainly, one file per op, so that each can be checked by
//! reading it against the formula in its doc comment. Scalar loops on one
//! thread, sums in the order the formula writes them, libm's `exp`, `tanh`
//! and `sqrt`; no SIMD, no `unsafe`, no tiling, no packing, no threads.
//!
//! It is the oracle the other two backends are tested against
//! (`tests/kernels.rs`, `tests/reference.rs`, `tests/models.rs`): the fast
//! CPU backend (`crate::cpu`) and the GPU kernels (`crate::gpu`) must each
//! agree with it at shapes that fit none of their tiles. It is slow (a
//! detector frame takes seconds) and is meant for tests and for checking
//! a model, not for serving one.
//!
//! The dispatch below is generated from the one list of ops, so an op
//! without a [`ReferenceOp`] impl does not compile.
#![forbid(unsafe_code)]

pub mod add;
pub mod add_positions;
pub mod attention;
pub mod concat;
pub mod conv2d;
pub mod crop_resize;
pub mod encoder_block;
pub mod feature_tokens;
pub mod layer_norm;
pub mod linear;
pub mod lstm_recurrent;
pub mod mean_pool;
pub mod patch_embed;
pub mod patchify;
pub mod pool_resize;
pub mod softmax;
pub mod unary;

use std::collections::BTreeMap;

use crate::error::{Error, Result};
use crate::graph::{Graph, ValueKind};
use crate::ops::*;
use crate::runtime::plan::{KernelTime, Plan, RunStats};

/// What each op implements in the reference backend.
pub trait ReferenceOp {
    /// Writes the op's output into `y` (already sized, see `OpInfo::output`,
    /// and zeroed).
    fn run_reference(&self, v: &Values, y: &mut [f32]);
}

macro_rules! reference_dispatch {
    ($($variant:ident($ty:ident)),* $(,)?) => {
        impl ReferenceOp for Op {
            fn run_reference(&self, v: &Values, y: &mut [f32]) {
                match self { $(Op::$variant(o) => o.run_reference(v, y)),* }
            }
        }
    };
}
crate::for_each_op!(reference_dispatch);

/// Read access to a plan's values while one op runs.
pub struct Values<'a> {
    plan: &'a ReferencePlan,
    /// Inputs read in place from the caller's memory (`Plan::run_with`).
    borrowed: &'a [(ValueId, &'a [f32])],
}

impl Values<'_> {
    /// The data of value `id`.
    pub fn get(&self, id: ValueId) -> &[f32] {
        match self.borrowed.iter().find(|(i, _)| *i == id) {
            Some((_, d)) => d,
            None => self.plan.get(id),
        }
    }
}

/// A graph made ready for the reference backend: every intermediate has a
/// slot (from `Graph::allocate`, as the CPU's plan), and nothing else is
/// prepared.
pub struct ReferencePlan {
    graph: Graph,
    slot_of: Vec<Option<usize>>,
    slots: Vec<Vec<f32>>,
    inputs: BTreeMap<ValueId, Vec<f32>>,
    reads: Vec<ValueId>,
}

impl ReferencePlan {
    /// Plans `graph`; `reads` are the values `read` may return after a run.
    ///
    /// # Errors
    /// [`Error::Capacity`] when the plan is over the size limit.
    pub fn new(graph: &Graph, reads: &[ValueId]) -> Result<Self> {
        let alloc = graph.allocate(reads);
        graph.check_plan_size(&alloc)?;
        Ok(ReferencePlan {
            graph: graph.clone(),
            slots: alloc.slot_len.iter().map(|&n| vec![0.0; n]).collect(),
            slot_of: alloc.slot_of,
            inputs: BTreeMap::new(),
            reads: reads.to_vec(),
        })
    }

    fn get(&self, id: ValueId) -> &[f32] {
        let len = self.graph.values[id].len();
        match &self.graph.values[id].kind {
            ValueKind::Const(d) => d,
            ValueKind::Input => &self.inputs[&id],
            ValueKind::Temp => &self.slots[self.slot_of[id].expect("unallocated value")][..len],
        }
    }

    /// Op `i` into its output slot. The output is zeroed first, so a value
    /// left over in a reused slot never shows through.
    fn run_op(&mut self, i: usize, borrowed: &[(ValueId, &[f32])]) {
        let y_id = self.graph.ops[i].output_id();
        let slot = self.slot_of[y_id].expect("op output must be an intermediate");
        let len = self.graph.values[y_id].len();
        // The output slot never holds an input of the same op (Graph::allocate).
        let mut out = std::mem::take(&mut self.slots[slot]);
        out[..len].fill(0.0);
        let values = Values {
            plan: self,
            borrowed,
        };
        self.graph.ops[i].run_reference(&values, &mut out[..len]);
        self.slots[slot] = out;
    }

    fn execute(&mut self, borrowed: &[(ValueId, &[f32])]) {
        for i in 0..self.graph.ops.len() {
            self.run_op(i, borrowed);
        }
    }
}

impl Plan for ReferencePlan {
    fn kernels(&self) -> Vec<Vec<&'static str>> {
        self.graph.ops.iter().map(|op| vec![op.name()]).collect()
    }

    fn write_input(&mut self, id: ValueId, data: &[f32]) -> Result<()> {
        self.graph.check_input(id, data.len())?;
        self.inputs.insert(id, data.to_vec());
        Ok(())
    }

    fn run(&mut self) -> Result<RunStats> {
        self.graph.zero_unwritten_inputs(&mut self.inputs);
        self.execute(&[]);
        Ok(RunStats::default())
    }

    fn run_with(&mut self, inputs: &[(ValueId, &[f32])]) -> Result<RunStats> {
        for (id, data) in inputs {
            self.graph.check_input(*id, data.len())?;
        }
        self.graph.zero_unwritten_inputs(&mut self.inputs);
        self.execute(inputs);
        Ok(RunStats::default())
    }

    fn profile(&mut self) -> Result<Vec<KernelTime>> {
        self.graph.zero_unwritten_inputs(&mut self.inputs);
        let mut times = Vec::with_capacity(self.graph.ops.len());
        for i in 0..self.graph.ops.len() {
            let t0 = std::time::Instant::now();
            self.run_op(i, &[]);
            times.push(KernelTime {
                op: i,
                kernel: self.graph.ops[i].name(),
                seconds: t0.elapsed().as_secs_f64(),
            });
        }
        Ok(times)
    }

    fn read(&self, id: ValueId) -> Result<&[f32]> {
        if !self.reads.contains(&id) {
            return Err(Error::Plan(format!(
                "value {id} was not planned for reading"
            )));
        }
        Ok(self.get(id))
    }
}
