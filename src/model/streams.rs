//! The two stream kinds of MODEL.md: non-visual tracks and ViViT clips.

use super::builder::{Builder, EncoderSpec, Seq};
use super::weights::Param;
use crate::config::{Arch, NonVisual, Tokenizer, Vivit};
use crate::error::Result;
use crate::ops::{Activation, FeatureTokens, PatchEmbed, Patchify, ValueId};

/// What a stream hands to the fusion.
pub enum StreamOut {
    /// `pool` mean / cls / last: `[B, d]`.
    Pooled(crate::ops::ValueId, usize),
    /// `pool: none`: every token of the final LayerNorm output.
    Tokens(Seq),
}

/// A non-visual stream's graph (docs/FORMAT.md).
pub fn nonvisual(b: &mut Builder, s: &NonVisual, frames: usize) -> Result<StreamOut> {
    let p = format!("streams.{}", s.name);
    let steps = s.steps(frames);
    let f = s.features_width();
    let d = s.d_model;
    let x = b.g.input(&s.name, vec![b.batch, steps, f]);
    let mut seq = match s.tokenizer {
        Tokenizer::Linear => {
            let v = b.linear(
                x,
                b.batch * steps,
                f,
                d,
                &format!("{p}.embed"),
                Activation::None,
            )?;
            Seq {
                v,
                groups: b.batch,
                tokens: steps,
                width: d,
            }
        }
        Tokenizer::Ft => {
            let kind = Param::Uniform { fan_in: d };
            let w = b.param(&format!("{p}.embed.weight"), &[f, d], kind)?;
            let bias = b.param(&format!("{p}.embed.bias"), &[f, d], kind)?;
            let y = b.temp(&format!("{p}.embed.out"), vec![b.batch * steps * f, d]);
            let v = b.g.push(FeatureTokens {
                x,
                w,
                b: bias,
                y,
                rows: b.batch * steps,
                features: f,
                width: d,
            })?;
            Seq {
                v,
                groups: b.batch,
                tokens: steps * f,
                width: d,
            }
        }
    };
    seq = b.cls_and_positions(seq, s.cls(), s.pos_encoding, &p)?;
    let spec = EncoderSpec {
        heads: s.heads,
        mlp_dim: s.mlp_dim,
        layers: s.layers,
        mlp: s.mlp,
        causal: s.causal,
    };
    let out = b.encoder(seq, &p, &spec)?;
    b.tap(&format!("{p}.tokens"), out.v);
    finish(b, out, s.pool, s.cls(), &p)
}

fn finish(
    b: &mut Builder,
    out: Seq,
    pool: crate::config::Pool,
    cls: bool,
    p: &str,
) -> Result<StreamOut> {
    Ok(match b.pool(out, pool, cls, &format!("{p}.pooled"))? {
        Some(v) => {
            b.tap(&format!("{p}.pooled"), v);
            StreamOut::Pooled(v, out.width)
        }
        None => StreamOut::Tokens(out),
    })
}

/// The tubelet embedding of `clips` clips of `frames` frames each (input `x`
/// `[clips, frames, H, W, 3]`): tokens `[clips · nt · nh · nw, d]`.
fn embed(b: &mut Builder, s: &Vivit, x: ValueId, clips: usize, frames: usize) -> Result<ValueId> {
    let p = format!("streams.{}", s.name);
    let [h, w_px] = s.image_size;
    let [kt, kh, kw] = s.tubelet;
    let [nt, nh, nw] = s.grid(frames);
    let d = s.d_model;
    let cols = 3 * kt * kh * kw;
    let rows = clips * nt * nh * nw;
    let kind = Param::Uniform { fan_in: cols };
    // Conv3d weights [d, 3, kt, kh, kw], columns reordered to the pixel
    // order of the patches, are the [d, cols] of a linear layer.
    let w = b.param_mapped(
        &format!("{p}.embed.weight"),
        &[d, 3, kt, kh, kw],
        kind,
        vec![d, cols],
        |w| Patchify::pixel_order_weight(w, d, s.tubelet),
    )?;
    let bias = b.param(&format!("{p}.embed.bias"), &[d], kind)?;
    let y = b.temp(&format!("{p}.embed.out"), vec![rows, d]);
    b.g.push(PatchEmbed {
        x,
        w,
        bias: Some(bias),
        y,
        batch: clips,
        frames,
        height: h,
        width: w_px,
        tubelet: s.tubelet,
        d,
    })
}

fn encoder_spec(s: &Vivit, layers: usize) -> EncoderSpec {
    EncoderSpec {
        heads: s.heads,
        mlp_dim: s.mlp_dim,
        layers,
        mlp: s.mlp,
        causal: false,
    }
}

/// A factorised stream's spatial half: each time slice's nh·nw tokens
/// through the spatial encoder, one vector per slice (its CLS output, or the
/// mean of its tokens): `[clips · nt, d]` for `clips` clips of `frames`.
fn spatial_slices(
    b: &mut Builder,
    s: &Vivit,
    x: ValueId,
    clips: usize,
    frames: usize,
) -> Result<ValueId> {
    let sp = format!("streams.{}.spatial", s.name);
    let [nt, nh, nw] = s.grid(frames);
    let v = embed(b, s, x, clips, frames)?;
    let mut seq = Seq {
        v,
        groups: clips * nt,
        tokens: nh * nw,
        width: s.d_model,
    };
    seq = b.cls_and_positions(seq, s.cls, s.pos_encoding, &sp)?;
    let spatial = b.encoder(seq, &sp, &encoder_spec(s, s.layers))?;
    let frame_vecs = if s.cls {
        b.select(spatial, 0, &format!("{sp}.frames"))?
    } else {
        b.mean(spatial, false, &format!("{sp}.frames"))?
    };
    b.tap(&format!("{sp}.frames"), frame_vecs);
    Ok(frame_vecs)
}

/// The name of the input that replaces a factorised stream's spatial half
/// when slices are computed apart (`Model::graph_from_slices`): `[B, nt, d]`.
pub fn slices_input(prefix: &str, stream: &str) -> String {
    format!("{prefix}{stream}.slices")
}

/// The name of a slice graph's input clip, `[B, kt, H, W, 3]`.
pub fn clip_input(prefix: &str, stream: &str) -> String {
    format!("{prefix}{stream}.clip")
}

/// One time slice (kt frames) per sample through a factorised stream's
/// spatial half; the output is tapped as `slices_input(prefix, name)`, `[B, d]`.
pub fn slice_of(b: &mut Builder, s: &Vivit) -> Result<()> {
    let [h, w] = s.image_size;
    let kt = s.tubelet[0];
    let x =
        b.g.input(&clip_input(&b.prefix, &s.name), vec![b.batch, kt, h, w, 3]);
    let v = spatial_slices(b, s, x, b.batch, kt)?;
    let name = slices_input(&b.prefix, &s.name);
    b.g.mark_output(name, v);
    Ok(())
}

/// A ViViT stream's graph (docs/FORMAT.md).
pub fn vivit(b: &mut Builder, s: &Vivit, frames: usize) -> Result<StreamOut> {
    let p = format!("streams.{}", s.name);
    let [h, w] = s.image_size;
    let [nt, nh, nw] = s.grid(frames);
    let d = s.d_model;
    let ntok = nt * nh * nw;
    let out = match s.arch {
        Arch::Spatiotemporal => {
            let x = b.g.input(&s.name, vec![b.batch, frames, h, w, 3]);
            let v = embed(b, s, x, b.batch, frames)?;
            let mut seq = Seq {
                v,
                groups: b.batch,
                tokens: ntok,
                width: d,
            };
            seq = b.cls_and_positions(seq, s.cls, s.pos_encoding, &p)?;
            b.encoder(seq, &p, &encoder_spec(s, s.layers))?
        }
        Arch::Factorised => {
            // Slices computed apart arrive as an input; else each t' is its
            // own group of nh·nw tokens for the spatial encoder here.
            let frame_vecs = if b.slices_as_inputs {
                b.g.input(&slices_input(&b.prefix, &s.name), vec![b.batch, nt, d])
            } else {
                let x = b.g.input(&s.name, vec![b.batch, frames, h, w, 3]);
                spatial_slices(b, s, x, b.batch, frames)?
            };
            let tp = format!("{p}.temporal");
            let mut seq = Seq {
                v: frame_vecs,
                groups: b.batch,
                tokens: nt,
                width: d,
            };
            seq = b.cls_and_positions(seq, s.cls, s.pos_encoding, &tp)?;
            b.encoder(seq, &tp, &encoder_spec(s, s.temporal_layers.unwrap_or(0)))?
        }
    };
    b.tap(&format!("{p}.tokens"), out.v);
    finish(b, out, s.pool, s.cls, &p)
}
