//! A pose config and its tensors → an engine graph for one frame size and a
//! number of crops: the frame `[1, H, W, 3]` (0–255) and a crop table in,
//! the crops cut and resized by `crop_resize`, normalised by a 1×1
//! convolution per channel (groups 3: the input's per-channel scale and
//! offset; its grid folds past the per-dimension limit at any crop count),
//! the layers, and the four
//! heads out (heatmap and centre through a sigmoid, as the TF.js graph has
//! them). Every crop of a frame is one submission.

use std::collections::BTreeMap;
use std::sync::Arc;

use super::config::PoseConfig;
use crate::error::{Error, Result};
use crate::graph::Graph;
use crate::io::tensor::{shape_str, Tensor};
use crate::model::cnn::Build;
use crate::ops::{Conv2d, ConvActivation, CropResize, Unary, UnaryFn, ValueId, CROP_ROW};

/// The graph and where its ends are.
pub struct PoseGraph {
    /// The ops.
    pub graph: Graph,
    /// `[1, H, W, 3]`, 0–255.
    pub frame: ValueId,
    /// `[crops, CROP_ROW]`.
    pub table: ValueId,
    /// `[crops, cells, cells, 17]`, sigmoid.
    pub heatmap: ValueId,
    /// `[crops, cells, cells, 1]`, sigmoid.
    pub center: ValueId,
    /// `[crops, cells, cells, 34]`.
    pub regress: ValueId,
    /// `[crops, cells, cells, 34]`.
    pub offset: ValueId,
    /// The centre weighting, `[cells, cells]`.
    pub center_weight: Vec<f32>,
}

/// Builds the pose graph for `crops` crops of one `frame` = `[height, width]`,
/// its convolutions' folded constants taken from (and added to) `folded`.
///
/// # Errors
/// [`Error::Tensor`] for a missing or mis-shaped tensor (naming it),
/// [`Error::Plan`] for layers or heads whose shapes do not fit.
pub fn build(
    cfg: &PoseConfig,
    tensors: &BTreeMap<String, Tensor>,
    crops: usize,
    frame: [usize; 2],
    folded: &crate::model::cnn::Folded,
) -> Result<PoseGraph> {
    let mut b = Build::new(&cfg.input.name, 1.0, tensors, crops).with_folded(folded);
    let (frame_id, table) = input(&mut b, cfg, crops, frame)?;
    b.layers(&cfg.layers)?;
    let cells = cfg.cells;
    let mut head = |name: &str, channels: usize, sigmoid: bool| -> Result<ValueId> {
        let v = b.written(name);
        if v.hwc != [cells, cells, channels] {
            return Err(Error::Plan(format!(
                "the head `{name}` is {}, {} expected",
                shape_str(&v.hwc),
                shape_str(&[cells, cells, channels])
            )));
        }
        if !sigmoid {
            return Ok(v.id);
        }
        let len = crops * cells * cells * channels;
        let y = b.graph.temp(
            format!("{name}.sigmoid"),
            vec![crops, cells, cells, channels],
        );
        b.graph.push(Unary {
            x: v.id,
            y,
            len,
            f: UnaryFn::Sigmoid,
        })
    };
    let heatmap = head(&cfg.heads.heatmap, 17, true)?;
    let center = head(&cfg.heads.center, 1, true)?;
    let regress = head(&cfg.heads.regress, 34, false)?;
    let offset = head(&cfg.heads.offset, 34, false)?;
    let center_weight = b
        .tensor_for(&cfg.center_weight, &[cells, cells])?
        .data
        .clone();
    b.check_all_used()?;
    for (name, id) in [
        ("heatmap", heatmap),
        ("center", center),
        ("regress", regress),
        ("offset", offset),
    ] {
        b.graph.mark_output(name, id);
    }
    Ok(PoseGraph {
        graph: b.graph,
        frame: frame_id,
        table,
        heatmap,
        center,
        regress,
        offset,
        center_weight,
    })
}

/// The frame and crop-table inputs, and the normalised crops as the layers' input.
fn input(
    b: &mut Build<'_>,
    cfg: &PoseConfig,
    crops: usize,
    frame: [usize; 2],
) -> Result<(ValueId, ValueId)> {
    let s = cfg.input.size;
    let frame_id = b.graph.input("frame", vec![1, frame[0], frame[1], 3]);
    let table = b.graph.input("crops", vec![crops, CROP_ROW]);
    let cut = b.graph.temp("crops.pixels", vec![crops, s, s, 3]);
    b.graph.push(CropResize {
        frames: frame_id,
        table,
        y: cut,
        frame_count: 1,
        height: frame[0],
        width: frame[1],
        crops,
        size: s,
    })?;
    // Normalised after the cut, so the zero border of a crop that leaves the
    // frame is black, as TF.js sees a zero-padded crop.
    let w = b.graph.constant(
        "input.scale",
        vec![3, 1, 1, 1],
        Arc::new(cfg.input.scale.to_vec()),
    );
    let bias = b
        .graph
        .constant("input.offset", vec![3], Arc::new(cfg.input.offset.to_vec()));
    let image = b.graph.temp("image", vec![crops, s, s, 3]);
    b.graph.push(Conv2d {
        x: cut,
        w,
        bias: Some(bias),
        y: image,
        batch: crops,
        height: s,
        width: s,
        cin: 3,
        cout: 3,
        kernel: [1, 1],
        stride: [1, 1],
        pad: [0; 4],
        groups: 3,
        act: ConvActivation::None,
    })?;
    b.set_input(image, [s, s, 3]);
    Ok((frame_id, table))
}
