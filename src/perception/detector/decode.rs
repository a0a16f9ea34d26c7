//! From head outputs to boxes: the GFL decode (a box side is the expected
//! distance under its bins' softmax, in strides, from the cell's centre),
//! one class kept, then greedy non-maximum suppression with TF's
//! `tf.image.nonMaxSuppression` semantics (`docs/DETECTOR.md`).

use super::config::DetectorConfig;

/// Which boxes survive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DecodeOptions {
    /// The class kept (COCO's `person` is 0).
    pub class: usize,
    /// Boxes scoring at or below this are dropped.
    pub score_threshold: f32,
    /// A box whose IoU with a kept, higher-scoring box is at least this is suppressed.
    pub iou_threshold: f32,
    /// Boxes kept per frame, best first.
    pub max_detections: usize,
}

impl Default for DecodeOptions {
    /// Person, score > 0.35 (NanoDet's demo threshold), IoU 0.6 (NanoDet's
    /// test-time NMS), at most 100 per frame (its `max_per_img`).
    fn default() -> Self {
        DecodeOptions {
            class: 0,
            score_threshold: 0.35,
            iou_threshold: 0.6,
            max_detections: 100,
        }
    }
}

/// One detected box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoxDetection {
    /// `[x1, y1, x2, y2]` in frame pixels.
    pub bbox: [f64; 4],
    /// The class score (sigmoid).
    pub score: f32,
    /// Which head found it.
    pub head: usize,
    /// Its cell in that head, row-major.
    pub cell: usize,
}

/// One head's outputs where the plan holds them: one frame's for
/// [`decode`], or a run's (`DetectorSession::head_slices`).
#[derive(Clone, Copy, Debug)]
pub struct HeadSlices<'a> {
    /// `[cells, classes]` scores.
    pub scores: &'a [f32],
    /// `[cells, 4, reg_max + 1]` bin probabilities.
    pub bins: &'a [f32],
}

/// Every candidate of `class` above the threshold, in head then cell order,
/// boxes in frame pixels (`frame` = `[height, width]`).
pub fn candidates(
    cfg: &DetectorConfig,
    heads: &[HeadSlices],
    frame: [usize; 2],
    opts: &DecodeOptions,
) -> Vec<BoxDetection> {
    let (ih, iw) = (cfg.input.height as f64, cfg.input.width as f64);
    let (sy, sx) = (frame[0] as f64 / ih, frame[1] as f64 / iw);
    let mut out = Vec::new();
    for (k, (h, s)) in cfg.heads.iter().zip(heads).enumerate() {
        let nb = h.reg_max + 1;
        let stride = h.stride as f64;
        for cell in 0..h.cells[0] * h.cells[1] {
            let score = s.scores[cell * h.classes + opts.class];
            if score <= opts.score_threshold {
                continue;
            }
            let (row, col) = (cell / h.cells[1], cell % h.cells[1]);
            let cx = (col as f64 + cfg.center_offset as f64) * stride;
            let cy = (row as f64 + cfg.center_offset as f64) * stride;
            let mut d = [0f64; 4];
            for (side, ds) in d.iter_mut().enumerate() {
                let p = &s.bins[(cell * 4 + side) * nb..(cell * 4 + side + 1) * nb];
                *ds = p
                    .iter()
                    .enumerate()
                    .map(|(j, &v)| j as f64 * v as f64)
                    .sum::<f64>()
                    * stride;
            }
            let x1 = (cx - d[0]).clamp(0.0, iw);
            let y1 = (cy - d[1]).clamp(0.0, ih);
            let x2 = (cx + d[2]).clamp(0.0, iw);
            let y2 = (cy + d[3]).clamp(0.0, ih);
            out.push(BoxDetection {
                bbox: [x1 * sx, y1 * sy, x2 * sx, y2 * sy],
                score,
                head: k,
                cell,
            });
        }
    }
    out
}

/// Intersection over union; 0 for empty boxes.
pub fn iou(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let area = |r: &[f64; 4]| (r[2] - r[0]).max(0.0) * (r[3] - r[1]).max(0.0);
    let (aa, ab) = (area(a), area(b));
    if aa <= 0.0 || ab <= 0.0 {
        return 0.0;
    }
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = iw * ih;
    inter / (aa + ab - inter)
}

/// Greedy NMS: highest score first (ties: the earlier candidate), a box is
/// kept unless its IoU with a kept one is ≥ the threshold; at most `max`.
pub fn nms(mut boxes: Vec<BoxDetection>, iou_threshold: f32, max: usize) -> Vec<BoxDetection> {
    // A stable sort keeps equal scores in candidate order.
    boxes.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept: Vec<BoxDetection> = Vec::new();
    for b in boxes {
        if kept.len() >= max {
            break;
        }
        if kept
            .iter()
            .all(|k| iou(&k.bbox, &b.bbox) < iou_threshold as f64)
        {
            kept.push(b);
        }
    }
    kept
}

/// Candidates, then NMS.
pub fn decode(
    cfg: &DetectorConfig,
    heads: &[HeadSlices],
    frame: [usize; 2],
    opts: &DecodeOptions,
) -> Vec<BoxDetection> {
    nms(
        candidates(cfg, heads, frame, opts),
        opts.iou_threshold,
        opts.max_detections,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(bbox: [f64; 4], score: f32, cell: usize) -> BoxDetection {
        BoxDetection {
            bbox,
            score,
            head: 0,
            cell,
        }
    }

    #[test]
    fn iou_by_hand() {
        // Two 2x2 squares overlapping in a 1x2 strip: 2 / (4 + 4 - 2).
        let v = iou(&[0.0, 0.0, 2.0, 2.0], &[1.0, 0.0, 3.0, 2.0]);
        assert!((v - 2.0 / 6.0).abs() < 1e-12);
        assert_eq!(iou(&[0.0, 0.0, 0.0, 2.0], &[0.0, 0.0, 2.0, 2.0]), 0.0);
    }

    #[test]
    fn nms_keeps_the_best_of_an_overlapping_pair_and_the_far_box() {
        let boxes = vec![
            det([0.0, 0.0, 10.0, 10.0], 0.6, 0),
            det([1.0, 0.0, 11.0, 10.0], 0.9, 1), // IoU 9/11 with the first
            det([50.0, 50.0, 60.0, 60.0], 0.5, 2),
        ];
        let kept = nms(boxes, 0.6, 10);
        let cells: Vec<usize> = kept.iter().map(|d| d.cell).collect();
        assert_eq!(cells, vec![1, 2]);
        // IoU 1/3: suppressed under a 0.25 threshold, kept under 0.5, and
        // `max` caps what is kept.
        let twin = vec![
            det([0.0, 0.0, 2.0, 2.0], 0.9, 0),
            det([1.0, 0.0, 3.0, 2.0], 0.8, 1),
        ];
        assert_eq!(nms(twin.clone(), 0.25, 10).len(), 1);
        assert_eq!(nms(twin.clone(), 0.5, 10).len(), 2);
        assert_eq!(nms(twin, 0.5, 1).len(), 1);
    }
}
