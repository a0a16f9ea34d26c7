//! Graph rewrites a backend applies before planning, chosen by its
//! [`Resolved`] options: the model builder builds the spec's graph
//! (`docs/FORMAT.md`) and nothing else; how that graph is computed faster is
//! decided here, per target. Every pass keeps the ids of inputs, outputs and
//! every value it does not remove, so a caller's ids stay valid; values a
//! pass leaves unread (the LayerNorm's output it folded away, the tensors it
//! packed) stay in the graph, unplanned.

mod fold_norms;
mod fuse_blocks;

use std::borrow::Cow;

pub use fold_norms::fold_norms;
pub use fuse_blocks::fuse_blocks;

use crate::graph::{Graph, ValueKind};
use crate::ops::ValueId;
use crate::runtime::options::Resolved;

/// `graph` with the passes `options` turn on, in order: block fusion first
/// (it consumes whole blocks, LayerNorms included), then norm folding.
pub fn apply<'g>(graph: &'g Graph, options: &Resolved) -> Cow<'g, Graph> {
    let mut g = Cow::Borrowed(graph);
    if options.fused_blocks {
        if let Some(f) = fuse_blocks(&g) {
            g = Cow::Owned(f);
        }
    }
    if options.fold_norms {
        if let Some(f) = fold_norms(&g) {
            g = Cow::Owned(f);
        }
    }
    g
}

/// How many ops read each value, and whether a caller may read it back.
struct Uses {
    readers: Vec<usize>,
    output: Vec<bool>,
}

impl Uses {
    fn of(graph: &Graph) -> Self {
        let mut readers = vec![0; graph.values.len()];
        for op in &graph.ops {
            for v in op.inputs() {
                readers[v] += 1;
            }
        }
        let mut output = vec![false; graph.values.len()];
        for &id in graph.outputs.values() {
            output[id] = true;
        }
        Uses { readers, output }
    }

    /// Read by exactly one op and by no caller: a pass may remove it.
    fn private(&self, id: ValueId) -> bool {
        self.readers[id] == 1 && !self.output[id]
    }
}

/// The data of a constant.
fn constant(graph: &Graph, id: ValueId) -> Option<&[f32]> {
    match &graph.values[id].kind {
        ValueKind::Const(d) => Some(d),
        _ => None,
    }
}
