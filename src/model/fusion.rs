//! The four fusions of MODEL.md and the head.

use super::builder::{Builder, EncoderSpec, Seq};
use super::streams::StreamOut;
use super::weights::Param;
use crate::config::{Fusion, Mlp, PosEncoding, Stream};
use crate::error::Result;
use crate::ops::{Activation, CopyPart, Linear, LstmRecurrent, Unary, UnaryFn, ValueId};

/// Returns the fused feature vector `[B, width]` and its width.
pub fn fuse(
    b: &mut Builder,
    fusion: &Fusion,
    streams: &[Stream],
    outs: Vec<StreamOut>,
) -> Result<(ValueId, usize)> {
    match fusion {
        Fusion::ConcatFfn { hidden } => {
            let (mut x, mut width) = concat_pooled(b, outs)?;
            for (j, &h) in hidden.iter().enumerate() {
                x = b.linear(x, b.batch, width, h, &format!("fusion.mlp.{j}"), b.act)?;
                width = h;
            }
            Ok((x, width))
        }
        Fusion::Gap {} => concat_pooled(b, outs),
        Fusion::Transformer {
            d_model,
            heads,
            layers,
            mlp_dim,
        } => {
            let joint = project_and_join(b, streams, outs, *d_model)?;
            let joint = b.positions(joint, PosEncoding::Sinusoidal, "fusion")?;
            let spec = EncoderSpec {
                heads: *heads,
                mlp_dim: *mlp_dim,
                layers: *layers,
                mlp: Mlp::Standard,
                causal: false,
            };
            let enc = b.encoder(joint, "fusion", &spec)?;
            Ok((b.mean(enc, false, "fusion.pooled")?, *d_model))
        }
        Fusion::Lstm {
            proj_dim,
            hidden_size,
        } => {
            let joint = project_and_join(b, streams, outs, *proj_dim)?;
            let h = *hidden_size;
            let kind = Param::Uniform { fan_in: h };
            let w_ih = b.param("fusion.lstm.weight_ih", &[4 * h, *proj_dim], kind)?;
            let w_hh = b.param("fusion.lstm.weight_hh", &[4 * h, h], kind)?;
            let bias = b.param("fusion.lstm.bias", &[4 * h], kind)?;
            let xproj = b.temp("fusion.lstm.xproj", vec![joint.rows(), 4 * h]);
            b.g.push(Linear {
                x: joint.v,
                w: w_ih,
                bias: Some(bias),
                y: xproj,
                m: joint.rows(),
                k: *proj_dim,
                n: 4 * h,
                act: Activation::None,
                residual: None,
                norm: None,
            })?;
            let y = b.temp("fusion.lstm.out", vec![b.batch, h]);
            b.g.push(LstmRecurrent {
                xproj,
                w_hh,
                y,
                batch: b.batch,
                steps: joint.tokens,
                hidden: h,
            })?;
            Ok((y, h))
        }
    }
}

fn concat_pooled(b: &mut Builder, outs: Vec<StreamOut>) -> Result<(ValueId, usize)> {
    let pooled: Vec<(ValueId, usize)> = outs
        .into_iter()
        .map(|o| match o {
            StreamOut::Pooled(v, w) => (v, w),
            StreamOut::Tokens(_) => unreachable!("config validation requires pooled streams here"),
        })
        .collect();
    if let [single] = pooled[..] {
        return Ok(single);
    }
    let total: usize = pooled.iter().map(|p| p.1).sum();
    let mut parts = Vec::new();
    let mut at = 0;
    for (v, w) in pooled {
        parts.push(CopyPart {
            src: v,
            src_stride: w,
            src_offset: 0,
            len: w,
            dst_offset: at,
        });
        at += w;
    }
    Ok((b.concat(parts, b.batch, total, "fusion.concat")?, total))
}

/// Projects each stream's tokens with `fusion.proj.{name}` and joins them along the token axis.
fn project_and_join(
    b: &mut Builder,
    streams: &[Stream],
    outs: Vec<StreamOut>,
    width: usize,
) -> Result<Seq> {
    let mut projected = Vec::new();
    for (s, o) in streams.iter().zip(outs) {
        let StreamOut::Tokens(seq) = o else {
            unreachable!("config validation requires `pool: none` here")
        };
        projected.push(b.linear_seq(
            seq,
            width,
            &format!("fusion.proj.{}", s.name()),
            Activation::None,
        )?);
    }
    let tokens: usize = projected.iter().map(|s| s.tokens).sum();
    let mut parts = Vec::new();
    let mut at = 0;
    for s in &projected {
        let n = s.tokens * width;
        parts.push(CopyPart {
            src: s.v,
            src_stride: n,
            src_offset: 0,
            len: n,
            dst_offset: at,
        });
        at += n;
    }
    let v = b.concat(parts, b.batch, tokens * width, "fusion.tokens")?;
    Ok(Seq {
        v,
        groups: b.batch,
        tokens,
        width,
    })
}

/// `head`: Linear(in, 1), then the sigmoid. Returns (logit, probability), both `[B]`.
pub fn head(b: &mut Builder, x: ValueId, width: usize, name: &str) -> Result<(ValueId, ValueId)> {
    let logit = b.linear(x, b.batch, width, 1, name, Activation::None)?;
    let y = b.temp("probability", vec![b.batch]);
    let prob = b.g.push(Unary {
        x: logit,
        y,
        len: b.batch,
        f: UnaryFn::Sigmoid,
    })?;
    Ok((logit, prob))
}
