//! A whole pre-norm encoder block (LayerNorm, qkv, attention, projection
//! with the residual, LayerNorm, fc1, fc2 with the residual: seven ops) as
//! one [`EncoderBlock`], where the block fits the fused kernel
//! ([`EncoderBlock::fits`]). Its tensors are packed into one constant in
//! [`EncoderBlock::parts`] order.

use std::sync::Arc;

use super::{constant, Uses};
use crate::graph::Graph;
use crate::ops::{Activation, Attention, EncoderBlock, LayerNorm, Linear, Op, ValueId};

/// The graph with every fusable block fused; None where there is none.
pub fn fuse_blocks(graph: &Graph) -> Option<Graph> {
    let uses = Uses::of(graph);
    let mut g = graph.clone();
    let mut ops = Vec::with_capacity(graph.ops.len());
    let mut i = 0;
    let mut fused = 0;
    while i < graph.ops.len() {
        match Block::at(graph, &uses, i).and_then(|b| b.fuse(&mut g)) {
            Some(op) => {
                ops.push(Op::EncoderBlock(op));
                i += 7;
                fused += 1;
            }
            None => {
                ops.push(graph.ops[i].clone());
                i += 1;
            }
        }
    }
    if fused == 0 {
        return None;
    }
    g.ops = ops;
    Some(g)
}

/// The seven ops of one block, in the order the builder emits them.
struct Block<'g> {
    ln1: &'g LayerNorm,
    qkv: &'g Linear,
    att: &'g Attention,
    proj: &'g Linear,
    ln2: &'g LayerNorm,
    fc1: &'g Linear,
    fc2: &'g Linear,
}

/// Op `i` as a LayerNorm / Linear / Attention.
fn ln(g: &Graph, i: usize) -> Option<&LayerNorm> {
    match g.ops.get(i)? {
        Op::LayerNorm(o) => Some(o),
        _ => None,
    }
}
fn lin(g: &Graph, i: usize) -> Option<&Linear> {
    match g.ops.get(i)? {
        Op::Linear(o) if o.norm.is_none() && o.bias.is_some() => Some(o),
        _ => None,
    }
}
fn attention(g: &Graph, i: usize) -> Option<&Attention> {
    match g.ops.get(i)? {
        Op::Attention(o) => Some(o),
        _ => None,
    }
}

impl<'g> Block<'g> {
    /// The block starting at op `i`, if the seven ops there form one whose
    /// intermediates nothing else reads.
    fn at(g: &'g Graph, uses: &Uses, i: usize) -> Option<Self> {
        let b = Block {
            ln1: ln(g, i)?,
            qkv: lin(g, i + 1)?,
            att: attention(g, i + 2)?,
            proj: lin(g, i + 3)?,
            ln2: ln(g, i + 4)?,
            fc1: lin(g, i + 5)?,
            fc2: lin(g, i + 6)?,
        };
        let x = b.ln1.x;
        let chained = b.qkv.x == b.ln1.y
            && b.qkv.residual.is_none()
            && b.qkv.act == Activation::None
            && b.att.qkv == b.qkv.y
            && b.proj.x == b.att.y
            && b.proj.residual == Some(x)
            && b.proj.act == Activation::None
            && b.ln2.x == b.proj.y
            && b.fc1.x == b.ln2.y
            && b.fc1.residual.is_none()
            && b.fc2.x == b.fc1.y
            && b.fc2.residual == Some(b.proj.y);
        let private = [b.ln1.y, b.qkv.y, b.att.y, b.ln2.y, b.fc1.y]
            .iter()
            .all(|&v| uses.private(v))
            && uses.readers[b.proj.y] == 2
            && !uses.output[b.proj.y];
        let (d, heads) = (b.ln1.width, b.att.heads);
        let shapes = b.att.tokens * b.att.groups == b.ln1.rows
            && b.ln2.width == d
            && b.ln1.eps == b.ln2.eps
            && EncoderBlock::fits(b.att.tokens, d, heads, b.fc1.n);
        (chained && private && shapes).then_some(b)
    }

    /// The fused op, its packed tensors added to `g`; None where a tensor
    /// is not a constant.
    fn fuse(&self, g: &mut Graph) -> Option<EncoderBlock> {
        let tensors: [ValueId; 12] = [
            self.ln1.gamma,
            self.ln1.beta,
            self.qkv.w,
            self.qkv.bias?,
            self.proj.w,
            self.proj.bias?,
            self.ln2.gamma,
            self.ln2.beta,
            self.fc1.w,
            self.fc1.bias?,
            self.fc2.w,
            self.fc2.bias?,
        ];
        let (d, m) = (self.ln1.width, self.fc1.n);
        let mut packed = Vec::with_capacity(EncoderBlock::params_len(d, m));
        for (id, (_, len)) in tensors.iter().zip(EncoderBlock::parts(d, m)) {
            let data = constant(g, *id)?;
            if data.len() != len {
                return None;
            }
            packed.extend_from_slice(data);
        }
        let stem = g.values[self.ln1.gamma]
            .name
            .trim_end_matches(".norm1.weight");
        let name = format!("{stem}.fused");
        let params = g.constant(name, vec![packed.len()], Arc::new(packed));
        Some(EncoderBlock {
            x: self.ln1.x,
            params,
            y: self.fc2.y,
            groups: self.att.groups,
            tokens: self.att.tokens,
            d,
            heads: self.att.heads,
            mlp_dim: m,
            causal: self.att.causal,
            eps: self.ln1.eps,
            act: self.fc1.act,
            act2: self.fc2.act,
        })
    }
}
