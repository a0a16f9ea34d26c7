//! The CPU backend: reference kernels simple enough to trust by reading
//! (rows in parallel with rayon), one file per op, and a plan that runs a
//! graph with them.

pub mod add;
pub mod add_positions;
pub mod attention;
pub mod concat;
pub mod crop_resize;
pub mod feature_tokens;
pub mod layer_norm;
pub mod linear;
pub mod lstm_recurrent;
pub mod mean_pool;
pub mod patchify;
pub mod unary;

use std::collections::BTreeMap;

use crate::backend::{Plan, RunStats};
use crate::error::{Error, Result};
use crate::graph::{Graph, ValueKind};
use crate::ops::*;

/// What each op implements on the CPU: its output from the values it reads.
pub trait CpuOp {
    /// Writes the op's output into `y` (already sized, see `OpInfo::output`).
    fn run_cpu(&self, v: &Values, y: &mut [f32]);
}

macro_rules! cpu_dispatch {
    ($($variant:ident($ty:ident)),* $(,)?) => {
        impl CpuOp for Op {
            fn run_cpu(&self, v: &Values, y: &mut [f32]) {
                match self { $(Op::$variant(o) => o.run_cpu(v, y)),* }
            }
        }
    };
}
crate::for_each_op!(cpu_dispatch);

/// Read access to a plan's values while one op runs.
pub struct Values<'a> {
    plan: &'a CpuPlan,
}

impl Values<'_> {
    /// The data of value `id`.
    pub fn get(&self, id: ValueId) -> &[f32] {
        self.plan.get(id)
    }
}

/// A graph made ready for the CPU: every intermediate has a slot, allocated once.
pub struct CpuPlan {
    graph: Graph,
    slot_of: Vec<Option<usize>>,
    slots: Vec<Vec<f32>>,
    inputs: BTreeMap<ValueId, Vec<f32>>,
    reads: Vec<ValueId>,
}

impl CpuPlan {
    /// Plans `graph`; `reads` are the values `read` may return after a run.
    pub fn new(graph: &Graph, reads: &[ValueId]) -> Result<Self> {
        let alloc = graph.allocate(reads);
        graph.check_plan_size(&alloc)?;
        let slots = alloc.slot_len.iter().map(|&n| vec![0.0; n]).collect();
        let inputs = graph
            .inputs
            .iter()
            .map(|(_, id)| (*id, vec![0.0; graph.values[*id].len()]))
            .collect();
        Ok(CpuPlan {
            graph: graph.clone(),
            slot_of: alloc.slot_of,
            slots,
            inputs,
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
}

impl Plan for CpuPlan {
    fn write_input(&mut self, id: ValueId, data: &[f32]) -> Result<()> {
        let name = &self.graph.values.get(id).map_or("?", |v| v.name.as_str());
        let Some(buf) = self.inputs.get_mut(&id) else {
            return Err(Error::Plan(format!(
                "value {id} (`{name}`) is not an input"
            )));
        };
        if buf.len() != data.len() {
            return Err(Error::input(
                *name,
                format!(
                    "the plan holds {} values, {} were given",
                    buf.len(),
                    data.len()
                ),
            ));
        }
        buf.copy_from_slice(data);
        Ok(())
    }

    fn run(&mut self) -> Result<RunStats> {
        for i in 0..self.graph.ops.len() {
            let y_id = self.graph.ops[i].output_id();
            let slot = self.slot_of[y_id].expect("op output must be an intermediate");
            let len = self.graph.values[y_id].len();
            // The output slot never holds an input of the same op (see Graph::allocate).
            let mut out = std::mem::take(&mut self.slots[slot]);
            self.graph.ops[i].run_cpu(&Values { plan: self }, &mut out[..len]);
            self.slots[slot] = out;
        }
        Ok(RunStats::default())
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
