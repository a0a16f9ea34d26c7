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
    Activation, AddPositions, Attention, Concat, CopyPart, EncoderBlock, LayerNorm, Linear,
    MeanPool, RowNorm, ValueId,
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
    /// Small encoder blocks become one [`EncoderBlock`] op. Off by default:
    /// on lavapipe the fused kernel is slower than the block's 7 dispatches
    /// (README, Performance); `VITPED_FUSED_BLOCKS=1` turns it on.
    pub fuse_blocks: bool,
    /// The LayerNorm before a block's qkv and fc1 layers is folded into that
    /// layer ([`RowNorm`]): two dispatches fewer per block on the GPU. On by
    /// default; `VITPED_FOLD_NORMS=0` turns it off.
    pub fold_norms: bool,
}

/// A LayerNorm's scale and shift, to be folded into the next linear layer.
type NormTensors = (Arc<Vec<f32>>, Arc<Vec<f32>>);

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
            fuse_blocks: std::env::var("VITPED_FUSED_BLOCKS").as_deref() == Ok("1"),
            fold_norms: std::env::var("VITPED_FOLD_NORMS").as_deref() != Ok("0"),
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

    /// Pre-norm encoder block (MODEL.md section 4), q, k, v fused into one linear.
    pub fn block(&mut self, x: Seq, p: &str, spec: &EncoderSpec) -> Result<Seq> {
        let d = x.width;
        if self.fuse_blocks && EncoderBlock::fits(x.tokens, d, spec.heads, spec.mlp_dim) {
            return self.fused_block(x, p, spec);
        }
        // norm1's tensors first, as unfused: seeded init draws in this order.
        let (h, norm1) = self.norm_before_linear(x, &format!("{p}.norm1"))?;
        let kind = Param::Uniform { fan_in: d };
        let mut wqkv = Vec::with_capacity(3 * d * d);
        let mut bqkv = Vec::with_capacity(3 * d);
        for part in ["q", "k", "v"] {
            wqkv.extend_from_slice(&self.param_data(
                &format!("{p}.attn.{part}.weight"),
                &[d, d],
                kind,
            )?);
            bqkv.extend_from_slice(&self.param_data(
                &format!("{p}.attn.{part}.bias"),
                &[d],
                kind,
            )?);
        }
        let (w, b, norm) = self.linear_consts(&format!("{p}.attn.qkv"), wqkv, bqkv, norm1);
        let qkv = self.temp(&format!("{p}.attn.qkv"), vec![h.rows(), 3 * d]);
        self.g.push(Linear {
            x: h.v,
            w,
            bias: Some(b),
            y: qkv,
            m: h.rows(),
            k: d,
            n: 3 * d,
            act: Activation::None,
            residual: None,
            norm,
        })?;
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
        let (h, norm2) = self.norm_before_linear(x, &format!("{p}.norm2"))?;
        let f = match norm2 {
            None => self.linear(
                h.v,
                h.rows(),
                d,
                spec.mlp_dim,
                &format!("{p}.mlp.fc1"),
                self.act,
            )?,
            Some(n2) => {
                let name = format!("{p}.mlp.fc1");
                let kind = Param::Uniform { fan_in: d };
                let w = self.param_data(&format!("{name}.weight"), &[spec.mlp_dim, d], kind)?;
                let b = self.param_data(&format!("{name}.bias"), &[spec.mlp_dim], kind)?;
                let (w, b, norm) = self.linear_consts(&name, w.to_vec(), b.to_vec(), Some(n2));
                let y = self.temp(&format!("{name}.out"), vec![h.rows(), spec.mlp_dim]);
                self.g.push(Linear {
                    x: h.v,
                    w,
                    bias: Some(b),
                    y,
                    m: h.rows(),
                    k: d,
                    n: spec.mlp_dim,
                    act: self.act,
                    residual: None,
                    norm,
                })?
            }
        };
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

    /// The LayerNorm `{name}` before a linear layer: with `fold_norms`, x as
    /// it is and the norm's scale and shift for [`Builder::linear_consts`]
    /// to fold; otherwise the LayerNorm op's output and nothing.
    fn norm_before_linear(&mut self, x: Seq, name: &str) -> Result<(Seq, Option<NormTensors>)> {
        if !self.fold_norms {
            return Ok((self.layernorm(x, name)?, None));
        }
        let gamma = self.param_data(&format!("{name}.weight"), &[x.width], Param::NormWeight)?;
        let beta = self.param_data(&format!("{name}.bias"), &[x.width], Param::NormBias)?;
        Ok((x, Some((gamma, beta))))
    }

    /// A linear layer's weight `[n, k]` and bias `[n]` as constants named
    /// `{name}.weight` / `.bias`, with the LayerNorm `norm` folded in (and
    /// its `{name}.colsum`) when given.
    fn linear_consts(
        &mut self,
        name: &str,
        w: Vec<f32>,
        b: Vec<f32>,
        norm: Option<NormTensors>,
    ) -> (ValueId, ValueId, Option<RowNorm>) {
        let (n, k) = (b.len(), w.len() / b.len().max(1));
        let pre = self.prefix.clone();
        let (w, b, colsum) = match norm {
            Some((gamma, beta)) => {
                let (w, b, colsum) = RowNorm::fold(&w, Some(&b), &gamma, &beta);
                (w, b, Some(colsum))
            }
            None => (w, b, None),
        };
        let w = self
            .g
            .constant(format!("{pre}{name}.weight"), vec![n, k], Arc::new(w));
        let b = self
            .g
            .constant(format!("{pre}{name}.bias"), vec![n], Arc::new(b));
        let norm = colsum.map(|c| RowNorm {
            colsum: self
                .g
                .constant(format!("{pre}{name}.colsum"), vec![n], Arc::new(c)),
            eps: self.eps,
        });
        (w, b, norm)
    }

    /// The block as one op: its tensors (asked for in the unfused order, so
    /// seeded random init gives the same weights) packed into one constant.
    fn fused_block(&mut self, x: Seq, p: &str, spec: &EncoderSpec) -> Result<Seq> {
        let (d, m) = (x.width, spec.mlp_dim);
        let mut packed = Vec::with_capacity(EncoderBlock::params_len(d, m));
        let lin = |fan_in| Param::Uniform { fan_in };
        let norm = |b: &mut Self, name: &str, out: &mut Vec<f32>| -> Result<()> {
            out.extend_from_slice(&b.param_data(
                &format!("{p}.{name}.weight"),
                &[d],
                Param::NormWeight,
            )?);
            out.extend_from_slice(&b.param_data(
                &format!("{p}.{name}.bias"),
                &[d],
                Param::NormBias,
            )?);
            Ok(())
        };
        norm(self, "norm1", &mut packed)?;
        let (mut wqkv, mut bqkv) = (Vec::with_capacity(3 * d * d), Vec::with_capacity(3 * d));
        for part in ["q", "k", "v"] {
            wqkv.extend_from_slice(&self.param_data(
                &format!("{p}.attn.{part}.weight"),
                &[d, d],
                lin(d),
            )?);
            bqkv.extend_from_slice(&self.param_data(
                &format!("{p}.attn.{part}.bias"),
                &[d],
                lin(d),
            )?);
        }
        packed.extend(wqkv);
        packed.extend(bqkv);
        packed.extend_from_slice(&self.param_data(
            &format!("{p}.attn.o.weight"),
            &[d, d],
            lin(d),
        )?);
        packed.extend_from_slice(&self.param_data(&format!("{p}.attn.o.bias"), &[d], lin(d))?);
        norm(self, "norm2", &mut packed)?;
        for (name, out, fan_in) in [("mlp.fc1", m, d), ("mlp.fc2", d, m)] {
            packed.extend_from_slice(&self.param_data(
                &format!("{p}.{name}.weight"),
                &[out, fan_in],
                lin(fan_in),
            )?);
            packed.extend_from_slice(&self.param_data(
                &format!("{p}.{name}.bias"),
                &[out],
                lin(fan_in),
            )?);
        }
        let pre = self.prefix.clone();
        let params = self.g.constant(
            format!("{pre}{p}.fused"),
            vec![packed.len()],
            Arc::new(packed),
        );
        let y = self.temp(&format!("{p}.out"), vec![x.rows(), d]);
        let v = self.g.push(EncoderBlock {
            x: x.v,
            params,
            y,
            groups: x.groups,
            tokens: x.tokens,
            d,
            heads: spec.heads,
            mlp_dim: m,
            causal: spec.causal,
            eps: self.eps,
            act: self.act,
            act2: match spec.mlp {
                Mlp::Standard => Activation::None,
                Mlp::GeluBoth => self.act,
            },
        })?;
        Ok(Seq { v, ..x })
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
