//! A LayerNorm whose output only one linear layer reads is folded into that
//! layer: `w' = w·diag(γ)`, `b' = b + w·β` (f64, rounded once) and the
//! layer standardises its rows itself ([`RowNorm`]). On a GPU that is one
//! dispatch and one intermediate fewer per fold, two per encoder block.

use std::sync::Arc;

use super::{constant, Uses};
use crate::graph::Graph;
use crate::ops::{LayerNorm, Linear, Op, RowNorm};

/// The graph with every foldable LayerNorm folded; None where there is none.
pub fn fold_norms(graph: &Graph) -> Option<Graph> {
    let uses = Uses::of(graph);
    let mut g = graph.clone();
    let mut removed = vec![false; graph.ops.len()];
    let mut folded = 0;
    for (i, op) in graph.ops.iter().enumerate() {
        let Op::LayerNorm(ln) = op else { continue };
        if !uses.private(ln.y) {
            continue;
        }
        let Some(j) = graph.ops[i + 1..]
            .iter()
            .position(|o| o.inputs().contains(&ln.y))
            .map(|p| p + i + 1)
        else {
            continue;
        };
        let Op::Linear(lin) = &graph.ops[j] else {
            continue;
        };
        if let Some(new) = fold(&mut g, ln, lin) {
            g.ops[j] = Op::Linear(new);
            removed[i] = true;
            folded += 1;
        }
    }
    if folded == 0 {
        return None;
    }
    let mut keep = removed.iter().map(|r| !r);
    g.ops.retain(|_| keep.next().unwrap_or(true));
    Some(g)
}

/// `lin` reading `ln`'s input with `ln` folded in, its new constants added
/// to `g`; None where the pair does not fold (the norm's output is the
/// residual, the layer already folds one, or a tensor is not a constant).
fn fold(g: &mut Graph, ln: &LayerNorm, lin: &Linear) -> Option<Linear> {
    let shapes = lin.k == ln.width && lin.m == ln.rows;
    if lin.x != ln.y || lin.residual.is_some() || lin.norm.is_some() || !shapes {
        return None;
    }
    let gamma = constant(g, ln.gamma)?.to_vec();
    let beta = constant(g, ln.beta)?.to_vec();
    let w = constant(g, lin.w)?.to_vec();
    let bias = match lin.bias {
        Some(b) => Some(constant(g, b)?.to_vec()),
        None => None,
    };
    let (wf, bf, colsum) = RowNorm::fold(&w, bias.as_deref(), &gamma, &beta);
    let name = |id: usize| g.values[id].name.clone();
    let (wn, stem) = (
        name(lin.w),
        name(lin.w).trim_end_matches(".weight").to_string(),
    );
    let bn = lin.bias.map_or_else(|| format!("{stem}.bias"), name);
    let shape = g.values[lin.w].shape.clone();
    let w = g.constant(wn, shape, Arc::new(wf));
    let b = g.constant(bn, vec![lin.n], Arc::new(bf));
    let colsum = g.constant(format!("{stem}.colsum"), vec![lin.n], Arc::new(colsum));
    Some(Linear {
        x: ln.x,
        w,
        bias: Some(b),
        norm: Some(RowNorm {
            colsum,
            eps: ln.eps,
        }),
        ..lin.clone()
    })
}
