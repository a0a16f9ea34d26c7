//! A detector config and its tensors → an engine graph for one batch size
//! and frame size: frames `[batch, H, W, 3]` (0–255) resized to the
//! network's input, the layers, and per head the class scores (sigmoid) and
//! the distance-bin probabilities (softmax per side) as outputs.

use std::collections::BTreeMap;

use super::config::{DetectorConfig, InputSpec};
use crate::error::{Error, Result};
use crate::graph::Graph;
use crate::io::tensor::{shape_str, Tensor};
use crate::model::cnn::{Build, Image};
use crate::ops::{Concat, CopyPart, Resize2d, ResizeMode, Softmax, Unary, UnaryFn, ValueId};

/// One head's outputs in the graph.
#[derive(Clone, Copy, Debug)]
pub struct HeadValues {
    /// `[batch · cells, classes]` sigmoid scores.
    pub scores: ValueId,
    /// `[batch · cells · 4, reg_max + 1]` bin probabilities (left, top, right, bottom).
    pub bins: ValueId,
}

/// The graph and where its ends are.
pub struct DetectorGraph {
    /// The ops.
    pub graph: Graph,
    /// The frames input.
    pub frames: ValueId,
    /// Per head, in the config's order.
    pub heads: Vec<HeadValues>,
}

/// Builds the detector graph for `batch` frames of `frame` = `[height, width]`.
///
/// # Errors
/// [`Error::Tensor`] for a missing or mis-shaped tensor (naming it),
/// [`Error::Plan`] for layers whose shapes do not fit (naming the layer).
pub fn build(
    cfg: &DetectorConfig,
    tensors: &BTreeMap<String, Tensor>,
    batch: usize,
    frame: [usize; 2],
) -> Result<DetectorGraph> {
    let mut b = Build::new(&cfg.input.name, cfg.input.scale, tensors, batch);
    let frames = b.input(&cfg.input, frame)?;
    b.layers(&cfg.layers)?;
    let heads = (0..cfg.heads.len())
        .map(|k| b.head(cfg, k))
        .collect::<Result<Vec<_>>>()?;
    b.check_all_used()?;
    Ok(DetectorGraph {
        graph: b.graph,
        frames,
        heads,
    })
}

impl Build<'_> {
    /// The frames input, resized to the network's input where it differs.
    fn input(&mut self, inp: &InputSpec, frame: [usize; 2]) -> Result<ValueId> {
        let batch = self.batch();
        let frames = self
            .graph
            .input("frames", vec![batch, frame[0], frame[1], 3]);
        let image = if frame == [inp.height, inp.width] {
            frames
        } else {
            let y = self
                .graph
                .temp("image", vec![batch, inp.height, inp.width, 3]);
            self.graph.push(Resize2d {
                x: frames,
                y,
                batch,
                height: frame[0],
                width: frame[1],
                channels: 3,
                out: [inp.height, inp.width],
                mode: ResizeMode::Bilinear,
            })?
        };
        self.set_input(image, [inp.height, inp.width, 3]);
        Ok(frames)
    }

    /// Head `k`: its class scores (sigmoid) and distance bins (softmax per side).
    fn head(&mut self, cfg: &DetectorConfig, k: usize) -> Result<HeadValues> {
        let h = &cfg.heads[k];
        let v = self.written(&h.input);
        let want = [h.cells[0], h.cells[1], h.channels()];
        if v.hwc != want {
            return Err(Error::Plan(format!(
                "heads[{k}] reads `{}` of {}, but its cells and classes need {}",
                h.input,
                shape_str(&v.hwc),
                shape_str(&want)
            )));
        }
        let rows = self.batch() * h.cells[0] * h.cells[1];
        let nb = h.reg_max + 1;
        let logits = self.head_part(
            v,
            h.channels(),
            [0, h.classes],
            rows,
            &format!("head{k}.logits"),
        )?;
        let scores = self
            .graph
            .temp(format!("head{k}.scores"), vec![rows, h.classes]);
        self.graph.push(Unary {
            x: logits,
            y: scores,
            len: rows * h.classes,
            f: UnaryFn::Sigmoid,
        })?;
        let raw = self.head_part(
            v,
            h.channels(),
            [h.classes, 4 * nb],
            rows,
            &format!("head{k}.distance_logits"),
        )?;
        let bins = self.graph.temp(format!("head{k}.bins"), vec![rows * 4, nb]);
        self.graph.push(Softmax {
            x: raw,
            y: bins,
            rows: rows * 4,
            width: nb,
        })?;
        self.graph.mark_output(format!("head{k}.scores"), scores);
        self.graph.mark_output(format!("head{k}.bins"), bins);
        Ok(HeadValues { scores, bins })
    }

    /// Channels `[offset, offset + len)` of every cell of `v` as `[rows, len]`.
    fn head_part(
        &mut self,
        v: Image,
        channels: usize,
        [offset, len]: [usize; 2],
        rows: usize,
        name: &str,
    ) -> Result<ValueId> {
        let y = self.graph.temp(name, vec![rows, len]);
        self.graph.push(Concat {
            parts: vec![CopyPart {
                src: v.id,
                src_stride: channels,
                src_offset: offset,
                len,
                dst_offset: 0,
            }],
            y,
            groups: rows,
            out_width: len,
        })
    }
}
