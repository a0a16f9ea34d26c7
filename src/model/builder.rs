//! The building blocks every stream and fusion shares: linear layers,
//! LayerNorm, encoder blocks, CLS tokens, positions and pooling, each
//! emitting ops into one graph for a fixed batch size.

use std::collections::HashMap;
use std::sync::Arc;

use super::weights::{Param, WeightSource};
use crate::config::{Mlp, Pool, PosEncoding};
use crate::error::Result;
use crate::graph::Graph;
use crate::ops::{
    Activation, AddPositions, Attention, Concat, CopyPart, LayerNorm, Linear, MeanPool, ValueId,
};

/// Tokens of one sequence batch: `[groups, tokens, width]`, rows contiguous.
#[derive(Clone, Copy, Debug)]
pub struct Seq {
    /// The value.
    pub v: ValueId,
    /// Sequences.
    pub groups: usize,
    /// Tokens per sequence.
    pub tokens: usize,
    /// Token width.
    pub width: usize,
}

impl Seq {
    /// groups · tokens.
    pub fn rows(&self) -> usize {
        self.groups * self.tokens
    }
}

/// Emits a model's ops into one graph.
pub struct Builder<'w> {
    /// The graph being built.
    pub g: Graph,
    /// Samples per run.
    pub batch: usize,
    /// LayerNorm epsilon of the current member.
    pub eps: f32,
    /// GELU of the current member.
    pub act: Activation,
    weights: &'w dyn WeightSource,
    consts: HashMap<String, ValueId>,
    /// Prefixed to every tensor and intermediate name (`members.{i}.` in ensembles).
    pub prefix: String,
    /// Factorised ViViT streams read their per-slice spatial outputs as inputs
    /// (`streams::slices_input`) instead of computing them (streaming).
    pub slices_as_inputs: bool,
}

/// Everything an encoder needs to know.
#[derive(Clone, Copy, Debug)]
pub struct EncoderSpec {
    /// Heads.
    pub heads: usize,
    /// MLP width.
    pub mlp_dim: usize,
    /// Blocks.
    pub layers: usize,
    /// MLP form.
    pub mlp: Mlp,
    /// Causal mask.
    pub causal: bool,
}

impl<'w> Builder<'w> {
    /// A builder drawing tensors from `weights`.
    pub fn new(weights: &'w dyn WeightSource, batch: usize) -> Self {
        Builder {
            g: Graph::default(),
            batch,
            eps: 1e-6,
            act: Activation::GeluErf,
            weights,
            consts: HashMap::new(),
            prefix: String::new(),
            slices_as_inputs: false,
        }
    }

    /// A parameter as a graph constant (one constant per tensor name).
    pub fn param(&mut self, name: &str, shape: &[usize], kind: Param) -> Result<ValueId> {
        let full = format!("{}{name}", self.prefix);
        if let Some(&id) = self.consts.get(&full) {
            return Ok(id);
        }
        let data = self.weights.get(&full, shape, kind)?;
        let id = self.g.constant(full.clone(), shape.to_vec(), data);
        self.consts.insert(full, id);
        Ok(id)
    }

    /// A parameter rewritten once into the layout an op wants (`map`), as a
    /// constant of `shape_out` (one constant per tensor name, as [`Builder::param`]).
    pub fn param_mapped(
        &mut self,
        name: &str,
        shape: &[usize],
        kind: Param,
        shape_out: Vec<usize>,
        map: impl FnOnce(&[f32]) -> Vec<f32>,
    ) -> Result<ValueId> {
        let full = format!("{}{name}", self.prefix);
        if let Some(&id) = self.consts.get(&full) {
            return Ok(id);
        }
        let data = self.weights.get(&full, shape, kind)?;
        let id = self
            .g
            .constant(full.clone(), shape_out, Arc::new(map(&data)));
        self.consts.insert(full, id);
        Ok(id)
    }

    fn param_data(&mut self, name: &str, shape: &[usize], kind: Param) -> Result<Arc<Vec<f32>>> {
        self.weights
            .get(&format!("{}{name}", self.prefix), shape, kind)
    }

    /// An intermediate named under the prefix.
    pub fn temp(&mut self, name: &str, shape: Vec<usize>) -> ValueId {
        let full = format!("{}{name}", self.prefix);
        self.g.temp(full, shape)
    }

    /// Names an intermediate callers may read.
    pub fn tap(&mut self, name: &str, v: ValueId) {
        let full = format!("{}{name}", self.prefix);
        self.g.mark_output(full, v);
    }

    /// `Lin_{name}`: weight `[out, in]`, bias `[out]`, over `rows` rows.
    pub fn linear(
        &mut self,
        x: ValueId,
        rows: usize,
        input: usize,
        out: usize,
        name: &str,
        act: Activation,
    ) -> Result<ValueId> {
        let y = self.temp(&format!("{name}.out"), vec![rows, out]);
        self.linear_into(x, rows, input, out, name, act, None, y)
    }

    /// `residual + act(Lin_{name}(x))`, one op, into a value named
    /// `out_name`: the residual sums of an encoder block.
    pub fn linear_residual(
        &mut self,
        x: ValueId,
        residual: Seq,
        input: usize,
        name: &str,
        act: Activation,
        out_name: &str,
    ) -> Result<Seq> {
        let (rows, out) = (residual.rows(), residual.width);
        let y = self.temp(out_name, vec![rows, out]);
        let v = self.linear_into(x, rows, input, out, name, act, Some(residual.v), y)?;
        Ok(Seq { v, ..residual })
    }

    #[allow(clippy::too_many_arguments)]
    fn linear_into(
        &mut self,
        x: ValueId,
        rows: usize,
        input: usize,
        out: usize,
        name: &str,
        act: Activation,
        residual: Option<ValueId>,
        y: ValueId,
    ) -> Result<ValueId> {
        let kind = Param::Uniform { fan_in: input };
        let w = self.param(&format!("{name}.weight"), &[out, input], kind)?;
        let b = self.param(&format!("{name}.bias"), &[out], kind)?;
        self.g.push(Linear {
            x,
            w,
            bias: Some(b),
            y,
            m: rows,
            k: input,
            n: out,
            act,
            residual,
            norm: None,
        })
    }

    /// A linear layer over a sequence's tokens.
    pub fn linear_seq(&mut self, s: Seq, out: usize, name: &str, act: Activation) -> Result<Seq> {
        let v = self.linear(s.v, s.rows(), s.width, out, name, act)?;
        Ok(Seq { v, width: out, ..s })
    }

    /// LayerNorm `{name}` over a sequence.
    pub fn layernorm(&mut self, s: Seq, name: &str) -> Result<Seq> {
        let gamma = self.param(&format!("{name}.weight"), &[s.width], Param::NormWeight)?;
        let beta = self.param(&format!("{name}.bias"), &[s.width], Param::NormBias)?;
        let y = self.temp(&format!("{name}.out"), vec![s.rows(), s.width]);
        let v = self.g.push(LayerNorm {
            x: s.v,
            gamma,
            beta,
            y,
            rows: s.rows(),
            width: s.width,
            eps: self.eps,
        })?;
        Ok(Seq { v, ..s })
    }

    /// Pre-norm encoder block (`docs/FORMAT.md`), q, k, v as one linear
    /// layer over their concatenated weights. Folding its LayerNorms and
    /// fusing it whole are the backend's choice (`passes`).
    pub fn block(&mut self, x: Seq, p: &str, spec: &EncoderSpec) -> Result<Seq> {
        let d = x.width;
        let h = self.layernorm(x, &format!("{p}.norm1"))?;
        let qkv = self.qkv(h, p)?;
        let att = self.temp(&format!("{p}.attn.heads"), vec![h.rows(), d]);
        self.g.push(Attention {
            qkv,
            y: att,
            groups: x.groups,
            tokens: x.tokens,
            heads: spec.heads,
            head_dim: d / spec.heads,
            causal: spec.causal,
        })?;
        let x = self.linear_residual(
            att,
            x,
            d,
            &format!("{p}.attn.o"),
            Activation::None,
            &format!("{p}.attn_residual"),
        )?;
        let h = self.layernorm(x, &format!("{p}.norm2"))?;
        let fc1 = format!("{p}.mlp.fc1");
        let f = self.linear(h.v, h.rows(), d, spec.mlp_dim, &fc1, self.act)?;
        let act2 = match spec.mlp {
            Mlp::Standard => Activation::None,
            Mlp::GeluBoth => self.act,
        };
        self.linear_residual(
            f,
            x,
            spec.mlp_dim,
            &format!("{p}.mlp.fc2"),
            act2,
            &format!("{p}.mlp_residual"),
        )
    }

    /// The block's q, k and v projections as one linear layer `{p}.attn.qkv`.
    fn qkv(&mut self, h: Seq, p: &str) -> Result<ValueId> {
        let d = h.width;
        let kind = Param::Uniform { fan_in: d };
        let mut w = Vec::with_capacity(3 * d * d);
        let mut b = Vec::with_capacity(3 * d);
        for part in ["q", "k", "v"] {
            let name = format!("{p}.attn.{part}");
            w.extend_from_slice(&self.param_data(&format!("{name}.weight"), &[d, d], kind)?);
            b.extend_from_slice(&self.param_data(&format!("{name}.bias"), &[d], kind)?);
        }
        let pre = self.prefix.clone();
        let name = format!("{pre}{p}.attn.qkv");
        let w = self
            .g
            .constant(format!("{name}.weight"), vec![3 * d, d], Arc::new(w));
        let b = self
            .g
            .constant(format!("{name}.bias"), vec![3 * d], Arc::new(b));
        let y = self.temp(&format!("{p}.attn.qkv"), vec![h.rows(), 3 * d]);
        self.g.push(Linear {
            x: h.v,
            w,
            bias: Some(b),
            y,
            m: h.rows(),
            k: d,
            n: 3 * d,
            act: Activation::None,
            residual: None,
            norm: None,
        })
    }

    /// Blocks `{p}.blocks.{i}`, then the final LayerNorm `{p}.norm`.
    pub fn encoder(&mut self, mut x: Seq, p: &str, spec: &EncoderSpec) -> Result<Seq> {
        for i in 0..spec.layers {
            x = self.block(x, &format!("{p}.blocks.{i}"), spec)?;
        }
        self.layernorm(x, &format!("{p}.norm"))
    }

    /// Strided copies into a fresh `[groups, out_width]` value.
    pub fn concat(
        &mut self,
        parts: Vec<CopyPart>,
        groups: usize,
        out_width: usize,
        name: &str,
    ) -> Result<ValueId> {
        let y = self.temp(name, vec![groups, out_width]);
        self.g.push(Concat {
            parts,
            y,
            groups,
            out_width,
        })
    }

    /// Prepends the learned `{p}.cls_token [d]` to every group.
    pub fn prepend_cls(&mut self, s: Seq, p: &str) -> Result<Seq> {
        let d = s.width;
        let cls = self.param(&format!("{p}.cls_token"), &[d], Param::Embedding)?;
        let n = s.tokens * d;
        let v = self.concat(
            vec![
                CopyPart {
                    src: cls,
                    src_stride: 0,
                    src_offset: 0,
                    len: d,
                    dst_offset: 0,
                },
                CopyPart {
                    src: s.v,
                    src_stride: n,
                    src_offset: 0,
                    len: n,
                    dst_offset: d,
                },
            ],
            s.groups,
            n + d,
            &format!("{p}.with_cls"),
        )?;
        Ok(Seq {
            v,
            tokens: s.tokens + 1,
            ..s
        })
    }

    /// Adds positions of `kind` (tensors under `p`).
    pub fn positions(&mut self, s: Seq, kind: PosEncoding, p: &str) -> Result<Seq> {
        let table = match kind {
            PosEncoding::None => return Ok(s),
            // Made once here, not per run: a constant of the graph.
            PosEncoding::Sinusoidal => Some(self.g.constant(
                format!("{}{p}.sinusoidal_positions", self.prefix),
                vec![s.tokens, s.width],
                Arc::new(crate::ops::sinusoidal_table(s.tokens, s.width)),
            )),
            PosEncoding::Learned => Some(self.param(
                &format!("{p}.pos_embedding"),
                &[s.tokens, s.width],
                Param::Embedding,
            )?),
        };
        let y = self.temp(&format!("{p}.with_positions"), vec![s.rows(), s.width]);
        let v = self.g.push(AddPositions {
            x: s.v,
            table,
            y,
            groups: s.groups,
            tokens: s.tokens,
            width: s.width,
        })?;
        Ok(Seq { v, ..s })
    }

    /// What every encoder input gets first: the optional CLS, then positions.
    pub fn cls_and_positions(
        &mut self,
        mut s: Seq,
        cls: bool,
        pos: PosEncoding,
        p: &str,
    ) -> Result<Seq> {
        if cls {
            s = self.prepend_cls(s, p)?;
        }
        self.positions(s, pos, p)
    }

    /// Mean over tokens (skipping the CLS if there is one).
    pub fn mean(&mut self, s: Seq, skip_first: bool, name: &str) -> Result<ValueId> {
        let y = self.temp(name, vec![s.groups, s.width]);
        self.g.push(MeanPool {
            x: s.v,
            y,
            groups: s.groups,
            tokens: s.tokens,
            width: s.width,
            skip_first,
        })
    }

    /// One token of every group, as `[groups, width]`.
    pub fn select(&mut self, s: Seq, token: usize, name: &str) -> Result<ValueId> {
        let n = s.tokens * s.width;
        self.concat(
            vec![CopyPart {
                src: s.v,
                src_stride: n,
                src_offset: token * s.width,
                len: s.width,
                dst_offset: 0,
            }],
            s.groups,
            s.width,
            name,
        )
    }

    /// A stream's pooling; `None` for `pool: none` (tokens are kept).
    pub fn pool(
        &mut self,
        s: Seq,
        pool: Pool,
        has_cls: bool,
        name: &str,
    ) -> Result<Option<ValueId>> {
        Ok(match pool {
            Pool::Mean => Some(self.mean(s, has_cls, name)?),
            Pool::Cls => Some(self.select(s, 0, name)?),
            Pool::Last => Some(self.select(s, s.tokens - 1, name)?),
            Pool::None => None,
        })
    }
}
