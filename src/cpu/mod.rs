//! The CPU backend: reference kernels simple enough to trust by reading
//! (rows in parallel with rayon), and a plan that runs a graph with them.

pub mod activation;
pub mod attention;
pub mod embed;
pub mod linear;
pub mod lstm;
pub mod norm;
pub mod pool;

use std::collections::BTreeMap;

use crate::graph::{Graph, ValueKind};
use crate::ops::{Op, ValueId};

/// A graph made ready for the CPU: every intermediate has a slot, allocated once.
pub struct CpuPlan {
    graph: Graph,
    slot_of: Vec<Option<usize>>,
    slots: Vec<Vec<f32>>,
    inputs: BTreeMap<ValueId, Vec<f32>>,
}

impl CpuPlan {
    pub fn new(graph: &Graph, keep: &[ValueId]) -> Self {
        let alloc = graph.allocate(keep);
        let slots = alloc.slot_len.iter().map(|&n| vec![0.0; n]).collect();
        let inputs = graph
            .inputs
            .iter()
            .map(|(_, id)| (*id, vec![0.0; graph.values[*id].len()]))
            .collect();
        CpuPlan {
            graph: graph.clone(),
            slot_of: alloc.slot_of,
            slots,
            inputs,
        }
    }

    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// Copies an input in; the caller has checked its length.
    pub fn write_input(&mut self, id: ValueId, data: &[f32]) {
        self.inputs
            .get_mut(&id)
            .expect("not an input")
            .copy_from_slice(data);
    }

    pub fn read(&self, id: ValueId) -> Vec<f32> {
        self.get(id).to_vec()
    }

    fn get(&self, id: ValueId) -> &[f32] {
        let len = self.graph.values[id].len();
        match &self.graph.values[id].kind {
            ValueKind::Const(d) => d,
            ValueKind::Input => &self.inputs[&id],
            ValueKind::Temp => &self.slots[self.slot_of[id].expect("unallocated value")][..len],
        }
    }

    pub fn run(&mut self) {
        for i in 0..self.graph.ops.len() {
            let op = &self.graph.ops[i];
            let y_id = op.output();
            let slot = self.slot_of[y_id].expect("op output must be an intermediate");
            let len = self.graph.values[y_id].len();
            // The output slot never holds an input of the same op (see Graph::allocate).
            let mut out = std::mem::take(&mut self.slots[slot]);
            self.run_op(op, &mut out[..len]);
            self.slots[slot] = out;
        }
    }

    fn run_op(&self, op: &Op, y: &mut [f32]) {
        match *op {
            Op::Linear {
                x,
                w,
                bias,
                batch,
                m,
                k,
                n,
                w_shared,
                act,
                ..
            } => linear::linear_batched(
                self.get(x),
                self.get(w),
                bias.map(|b| self.get(b)),
                y,
                batch,
                m,
                k,
                n,
                w_shared,
                act,
            ),
            Op::Attention {
                qkv,
                tokens,
                heads,
                head_dim,
                causal,
                ..
            } => attention::attention(self.get(qkv), y, tokens, heads, head_dim, causal),
            Op::LayerNorm {
                x,
                gamma,
                beta,
                width,
                eps,
                ..
            } => norm::layernorm(self.get(x), self.get(gamma), self.get(beta), y, width, eps),
            Op::Gelu { x, tanh, .. } => activation::gelu(self.get(x), y, tanh),
            Op::Add { a, b, .. } => activation::add(self.get(a), self.get(b), y),
            Op::Sigmoid { x, .. } => activation::sigmoid_all(self.get(x), y),
            Op::AddPositions {
                x,
                table,
                tokens,
                width,
                ..
            } => embed::add_positions(self.get(x), table.map(|t| self.get(t)), y, tokens, width),
            Op::Patchify {
                x,
                batch,
                frames,
                height,
                width,
                tubelet,
                ..
            } => embed::patchify(self.get(x), y, batch, [frames, height, width], tubelet),
            Op::FeatureTokens {
                x,
                w,
                b,
                features,
                width,
                ..
            } => embed::feature_tokens(self.get(x), self.get(w), self.get(b), y, features, width),
            Op::MeanPool {
                x,
                tokens,
                width,
                skip_first,
                ..
            } => pool::mean_pool(self.get(x), y, tokens, width, skip_first),
            Op::Concat {
                ref parts,
                groups,
                out_width,
                ..
            } => {
                for p in parts {
                    pool::copy_part(self.get(p.src), p, y, groups, out_width);
                }
            }
            Op::LstmRecurrent {
                xproj,
                w_hh,
                steps,
                hidden,
                ..
            } => lstm::lstm_recurrent(self.get(xproj), self.get(w_hh), y, steps, hidden),
        }
    }
}
