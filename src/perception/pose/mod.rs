//! The pose estimator on the engine's own ops: a vitped-pose-1 file
//! (MoveNet single-pose converted from TF.js by `tools/convert_movenet.py`,
//! `docs/POSE.md`). Each pedestrian's box becomes a square crop cut from
//! the frame by `crop_resize` inside the graph, so all the pedestrians of a
//! frame are one submission; the heads are read back and decoded on the
//! CPU into 17 COCO keypoints in frame pixels.

pub mod config;
pub mod decode;
pub mod graph;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::io::tensor::Tensor;
use crate::media::frames::Frame;
use crate::ops::{CropRow, ValueId, CROP_ROW};
use crate::runtime::backend::{Backend, Plan};
pub use config::{PoseConfig, KEYPOINTS};
use decode::{CropHeads, DecodeConsts};

/// The `format` metadata of a pose file.
pub const FORMAT: &str = crate::io::formats::POSE_FORMAT;
/// The shipped estimator (MoveNet lightning).
pub const SHIPPED: &str = "weights/movenet-lightning.safetensors";
/// A crop's side over its box's longer side: the margin MoveNet expects
/// around a person.
pub const CROP_MARGIN: f32 = 1.25;
/// Crops per submission; more pedestrians in a frame take more submissions.
pub const MAX_CROPS: usize = 32;

/// One keypoint in frame pixels, with the heatmap's score (0–1).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Keypoint {
    /// Column, pixels.
    pub x: f32,
    /// Row, pixels.
    pub y: f32,
    /// Confidence.
    pub score: f32,
}

/// One person's 17 keypoints, in [`KEYPOINTS`] order.
pub type Pose = [Keypoint; 17];

/// A loaded pose estimator: config and tensors (f32).
pub struct PoseEstimator {
    /// The file it came from.
    pub path: PathBuf,
    /// Its config.
    pub config: PoseConfig,
    tensors: BTreeMap<String, Tensor>,
    /// The folded constants, shared by every session's graph.
    folded: crate::model::cnn::Folded,
}

impl crate::io::formats::VitpedFile for PoseEstimator {
    const KIND: crate::io::formats::FileKind = crate::io::formats::FileKind::Pose;
    fn from_checked(file: crate::io::TensorFile, path: &Path) -> Result<Self> {
        Self::from_file(file, path)
    }
}

impl PoseEstimator {
    /// Reads and checks a pose file.
    ///
    /// # Errors
    /// The file's errors, naming it: not safetensors, not a pose file, a
    /// config field that is wrong.
    pub fn load(path: &Path) -> Result<Self> {
        crate::io::formats::load(path)
    }

    /// A pose file's bytes in memory; `name` names them in errors.
    ///
    /// # Errors
    /// As [`PoseEstimator::load`].
    pub fn from_bytes(bytes: &[u8], name: &Path) -> Result<Self> {
        crate::io::formats::from_bytes(bytes, name)
    }

    /// The shipped MoveNet lightning, embedded in the build.
    ///
    /// # Errors
    /// None in practice: the embedded file is checked by the tests.
    #[cfg(feature = "shipped")]
    pub fn shipped() -> Result<Self> {
        Self::from_bytes(
            crate::io::assets::POSE,
            Path::new(crate::io::assets::POSE_NAME),
        )
    }

    fn from_file(file: crate::io::TensorFile, path: &Path) -> Result<Self> {
        let json = crate::io::formats::network_config(&file, path, "the estimator's layers")?;
        let config = PoseConfig::parse(json).map_err(|reason| Error::data(path, reason))?;
        Ok(PoseEstimator {
            path: path.to_path_buf(),
            config,
            tensors: file.tensors,
            folded: Default::default(),
        })
    }

    /// Parameters.
    pub fn parameter_count(&self) -> usize {
        self.tensors.values().map(|t| t.data.len()).sum()
    }

    /// The graph a session of `crops` crops of `frame` = `[height, width]`
    /// frames runs (`vitped profile --pose` times it op by op).
    ///
    /// # Errors
    /// As [`graph::build`].
    pub fn graph(&self, crops: usize, frame: [usize; 2]) -> Result<graph::PoseGraph> {
        graph::build(&self.config, &self.tensors, crops, frame, &self.folded)
    }

    /// A session planned on `backend` for up to `crops` crops of frames of
    /// `frame` = `[height, width]`.
    ///
    /// # Errors
    /// Sizes past the limits, and the graph's and the plan's errors.
    pub fn session(
        &self,
        backend: &Backend,
        crops: usize,
        frame: [usize; 2],
    ) -> Result<PoseSession> {
        crate::media::frame::check_frame_size(frame[1], frame[0])
            .map_err(|why| Error::Plan(format!("frames: {why}")))?;
        crate::io::limits::at_most(crops, MAX_CROPS, "pose crops per submission")
            .map_err(Error::Plan)?;
        let crops = crops.max(1);
        let g = self.graph(crops, frame)?;
        let reads = [g.heatmap, g.center, g.regress, g.offset];
        // The CPU runs the crops as parts of a few crops each, side by side
        // (`cpu::split`): their intermediates stay in the cache.
        let part = |n: usize| Ok(self.graph(n, frame)?.graph);
        let plan = backend.plan_batch(&g.graph, &part, crops, &reads)?;
        Ok(PoseSession {
            config: self.config.clone(),
            plan,
            ids: [g.frame, g.table, g.heatmap, g.center, g.regress, g.offset],
            center_weight: g.center_weight,
            crops,
            frame,
            flops: g.graph.flops(),
            table: vec![0.0; crops * CROP_ROW],
        })
    }
}

/// A square crop of the frame around a box, and where its pixels landed in
/// the network's input.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CropGeometry {
    /// What the crop table holds.
    pub row: CropRow,
    /// The input's side.
    pub size: usize,
}

impl CropGeometry {
    /// The square of side `CROP_MARGIN · max(w, h)` centred on `bbox`
    /// (`[x1, y1, x2, y2]`), the part inside the frame sampled into the
    /// matching part of the input (the rest black). `None` when nothing of
    /// it is inside the frame.
    pub fn around(bbox: [f32; 4], frame: [usize; 2], size: usize) -> Option<Self> {
        let [x1, y1, x2, y2] = bbox;
        let side = ((x2 - x1).max(y2 - y1) * CROP_MARGIN).round().max(2.0);
        let left = ((x1 + x2) / 2.0 - side / 2.0).round();
        let top = ((y1 + y2) / 2.0 - side / 2.0).round();
        let k = size as f32 / side;
        let axis = |lo: f32, len: usize| -> Option<[usize; 4]> {
            let (a, b) = (lo.max(0.0), (lo + side).min(len as f32));
            let (da, db) = (((a - lo) * k).round(), ((b - lo) * k).round());
            (b > a && db > da).then_some([
                a as usize,
                (b - a) as usize,
                da as usize,
                (db - da) as usize,
            ])
        };
        let (x, y) = (axis(left, frame[1])?, axis(top, frame[0])?);
        Some(CropGeometry {
            row: CropRow {
                frame: 0,
                src: [x[0], y[0], x[1], y[1]],
                dst: [x[2], y[2], x[3], y[3]],
                grey: None,
            },
            size,
        })
    }

    /// The whole frame as the crop (a frame that is the network's input already).
    pub fn whole(frame: [usize; 2], size: usize) -> Self {
        CropGeometry {
            row: CropRow {
                frame: 0,
                src: [0, 0, frame[1], frame[0]],
                dst: [0, 0, size, size],
                grey: None,
            },
            size,
        }
    }

    /// A point of the input's unit square (`u` across, `v` down) in frame
    /// pixels, through the same mapping the crop was sampled with.
    pub fn to_frame(&self, u: f32, v: f32) -> [f32; 2] {
        let [sx, sy, sw, sh] = self.row.src.map(|v| v as f32);
        let [dx, dy, dw, dh] = self.row.dst.map(|v| v as f32);
        let s = self.size as f32;
        [sx + (u * s - dx) * sw / dw, sy + (v * s - dy) * sh / dh]
    }
}

/// One submission's head outputs, `[crops, cells, cells, channels]` each.
#[derive(Clone, Debug)]
pub struct PoseHeadOutputs {
    /// 17 sigmoid scores per cell.
    pub heatmap: Vec<f32>,
    /// 1 sigmoid score per cell.
    pub center: Vec<f32>,
    /// 34 per cell.
    pub regress: Vec<f32>,
    /// 34 per cell.
    pub offset: Vec<f32>,
}

/// A planned pose estimator: a frame and its boxes in, keypoints out.
pub struct PoseSession {
    config: PoseConfig,
    plan: Box<dyn Plan>,
    /// frame, table, heatmap, center, regress, offset.
    ids: [ValueId; 6],
    center_weight: Vec<f32>,
    crops: usize,
    frame: [usize; 2],
    flops: u64,
    table: Vec<f32>,
}

impl PoseSession {
    /// Crops per submission.
    pub fn capacity(&self) -> usize {
        self.crops
    }

    /// The frame size it was planned for, `[height, width]`.
    pub fn frame_size(&self) -> [usize; 2] {
        self.frame
    }

    /// How many parts a submission runs as, side by side (`cpu::split`:
    /// crops of a CPU session; 1 elsewhere).
    pub fn parts(&self) -> usize {
        self.plan.parts()
    }

    /// Whether a run of fewer crops than [`PoseSession::capacity`] costs
    /// only those crops (a CPU session of a crop a part): one such session
    /// serves every count up to it.
    pub fn runs_fewer(&self) -> bool {
        self.parts() == self.crops
    }

    /// FLOPs per submission (all crops).
    pub fn flops(&self) -> u64 {
        self.flops
    }

    /// The network's input side.
    pub fn input_size(&self) -> usize {
        self.config.input.size
    }

    /// Runs up to `capacity` crops of `frame` in one submission.
    ///
    /// # Errors
    /// [`Error::Input`] for a frame of another size or too many crops, and
    /// the backend's errors.
    pub fn run_raw(&mut self, frame: &Frame, crops: &[CropGeometry]) -> Result<PoseHeadOutputs> {
        if crops.is_empty() || crops.len() > self.crops {
            return Err(Error::input(
                "pose crops",
                format!("{} crops given; 1 to {} per run", crops.len(), self.crops),
            ));
        }
        let frame_len = self.frame[0] * self.frame[1] * 3;
        if [frame.height, frame.width] != self.frame || frame.rgb.len() != frame_len {
            return Err(Error::input(
                "frames",
                format!(
                    "frame {} is {}x{}, the pose session was planned for {}x{}",
                    frame.index, frame.width, frame.height, self.frame[1], self.frame[0]
                ),
            ));
        }
        // Only the crops' source rectangles: the crop op reads nothing
        // else (`ops::CropResize`), and a whole 768×576 frame as f32 is
        // 5.3 MB written, and pushed through the cache, on every run. The
        // buffer is the scratch pool's, shared by every session size.
        let mut pixels = crate::cpu::scratch::take(frame_len);
        let width = frame.width;
        for c in crops {
            let [x, y, w, h] = c.row.src;
            for row in y..y + h {
                let span = (row * width + x) * 3..(row * width + x + w) * 3;
                let (to, from) = (&mut pixels[span.clone()], &frame.rgb[span]);
                to.iter_mut()
                    .zip(from)
                    .for_each(|(d, &s)| *d = f32::from(s));
            }
        }
        self.table.fill(0.0);
        for (k, c) in crops.iter().enumerate() {
            self.table[k * CROP_ROW..(k + 1) * CROP_ROW].copy_from_slice(&c.row.encode());
        }
        // Unused rows copy nothing: a 0×0 target rectangle.
        let [fr, tb] = [self.ids[0], self.ids[1]];
        let n = crops.len();
        let inputs = [(fr, &pixels[..frame_len]), (tb, &self.table[..])];
        // A CPU session of a crop a part runs only the crops given.
        let ran = match self.plan.run_first(n, &inputs) {
            Some(ran) => ran,
            None => self.plan.run_with(&inputs),
        };
        crate::cpu::scratch::give(pixels);
        ran?;
        let cells = self.config.cells * self.config.cells;
        let read = |id: ValueId, ch: usize| -> Result<Vec<f32>> {
            Ok(self.plan.read(id)?[..n * cells * ch].to_vec())
        };
        Ok(PoseHeadOutputs {
            heatmap: read(self.ids[2], 17)?,
            center: read(self.ids[3], 1)?,
            regress: read(self.ids[4], 34)?,
            offset: read(self.ids[5], 34)?,
        })
    }

    /// Crop `k`'s keypoints as `[y, x, score]` in the input's unit square.
    pub fn decode_crop(&self, out: &PoseHeadOutputs, k: usize) -> [[f32; 3]; 17] {
        let cells = self.config.cells * self.config.cells;
        fn part(v: &[f32], k: usize, len: usize) -> &[f32] {
            &v[k * len..(k + 1) * len]
        }
        decode::decode(
            &CropHeads {
                heatmap: part(&out.heatmap, k, cells * 17),
                center: part(&out.center, k, cells),
                regress: part(&out.regress, k, cells * 34),
                offset: part(&out.offset, k, cells * 34),
            },
            &DecodeConsts {
                cells: self.config.cells,
                center_weight: &self.center_weight,
                distance_bias: self.config.distance_bias,
                output_scale: self.config.output_scale,
            },
        )
    }

    /// The pose of each box (`[x1, y1, x2, y2]` in frame pixels) of
    /// `frame`, `capacity` boxes per submission; a box with nothing inside
    /// the frame gets keypoints of score 0.
    ///
    /// # Errors
    /// As [`PoseSession::run_raw`].
    pub fn estimate(&mut self, frame: &Frame, boxes: &[[f32; 4]]) -> Result<Vec<Pose>> {
        let size = self.config.input.size;
        let geo: Vec<Option<CropGeometry>> = boxes
            .iter()
            .map(|b| CropGeometry::around(*b, self.frame, size))
            .collect();
        let inside: Vec<(usize, CropGeometry)> = geo
            .iter()
            .enumerate()
            .filter_map(|(i, g)| g.map(|g| (i, g)))
            .collect();
        let mut poses = vec![[Keypoint::default(); 17]; boxes.len()];
        for chunk in inside.chunks(self.crops) {
            let crops: Vec<CropGeometry> = chunk.iter().map(|c| c.1).collect();
            let out = self.run_raw(frame, &crops)?;
            for (k, (i, g)) in chunk.iter().enumerate() {
                for (kp, [v, u, score]) in poses[*i].iter_mut().zip(self.decode_crop(&out, k)) {
                    let [x, y] = g.to_frame(u, v);
                    *kp = Keypoint { x, y, score };
                }
                isolate(&mut poses[*i], boxes[*i]);
            }
        }
        Ok(poses)
    }
}

/// A keypoint further than this outside its box, in box heights on each
/// side, lies on another body (the crop is wider than the box): dropped.
pub const OUTSIDE_MARGIN: f32 = 0.1;

/// Drops (scores 0) the keypoints of `pose` that lie outside `bbox` grown
/// by [`OUTSIDE_MARGIN`]; where most of the keypoints seen (score ≥
/// [`MIN_SCORE`]) lay outside, MoveNet took the neighbour for the box's
/// pedestrian and every keypoint is dropped. Whether the whole pose was.
pub fn isolate(pose: &mut Pose, bbox: [f32; 4]) -> bool {
    let m = OUTSIDE_MARGIN * (bbox[3] - bbox[1]).max(0.0);
    let inside = |k: &Keypoint| {
        (bbox[0] - m..=bbox[2] + m).contains(&k.x) && (bbox[1] - m..=bbox[3] + m).contains(&k.y)
    };
    let seen = pose.iter().filter(|k| k.score >= MIN_SCORE).count();
    let outside = pose
        .iter()
        .filter(|k| k.score >= MIN_SCORE && !inside(k))
        .count();
    let whole = outside * 2 > seen;
    for k in pose.iter_mut() {
        if whole || !inside(k) {
            k.score = 0.0;
        }
    }
    whole
}

/// A keypoint below this score is missing: zeros in the `pose` feature, not
/// drawn (MoveNet's own demos use 0.3).
pub const MIN_SCORE: f32 = 0.3;

/// The skeleton's bones as [`KEYPOINTS`] index pairs (MoveNet's drawing).
pub const SKELETON: [(usize, usize); 16] = [
    (0, 1),
    (0, 2),
    (1, 3),
    (2, 4),
    (5, 6),
    (5, 7),
    (7, 9),
    (6, 8),
    (8, 10),
    (5, 11),
    (6, 12),
    (11, 12),
    (11, 13),
    (13, 15),
    (12, 14),
    (14, 16),
];

/// The 18 OpenPose (COCO-18) joints of the `pose` feature as COCO-17
/// indices; `None` is the neck, the shoulders' midpoint.
const OPENPOSE_18: [Option<usize>; 18] = [
    Some(0),  // nose
    None,     // neck
    Some(6),  // right shoulder
    Some(8),  // right elbow
    Some(10), // right wrist
    Some(5),  // left shoulder
    Some(7),  // left elbow
    Some(9),  // left wrist
    Some(12), // right hip
    Some(14), // right knee
    Some(16), // right ankle
    Some(11), // left hip
    Some(13), // left knee
    Some(15), // left ankle
    Some(2),  // right eye
    Some(1),  // left eye
    Some(4),  // right ear
    Some(3),  // left ear
];

/// The `pose` feature of one pose (`docs/FORMAT.md`): 18 OpenPose joints,
/// x then y each, divided by the frame's width and height; a joint below
/// [`MIN_SCORE`] (the neck: either shoulder) is zeros.
pub fn pose_feature(pose: &Pose, frame: [usize; 2]) -> [f32; 36] {
    let (w, h) = (frame[1] as f32, frame[0] as f32);
    let seen = |k: &Keypoint| k.score >= MIN_SCORE;
    let mut out = [0f32; 36];
    for (j, src) in OPENPOSE_18.iter().enumerate() {
        let point = match src {
            Some(i) => seen(&pose[*i]).then(|| [pose[*i].x, pose[*i].y]),
            None => (seen(&pose[5]) && seen(&pose[6]))
                .then(|| [(pose[5].x + pose[6].x) / 2.0, (pose[5].y + pose[6].y) / 2.0]),
        };
        if let Some([x, y]) = point {
            out[2 * j] = (x / w).clamp(0.0, 1.0);
            out[2 * j + 1] = (y / h).clamp(0.0, 1.0);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pose_feature_maps_coco_to_openpose_with_the_neck_between_the_shoulders() {
        let mut pose = [Keypoint::default(); 17];
        for (i, k) in pose.iter_mut().enumerate() {
            *k = Keypoint {
                x: 10.0 * i as f32,
                y: 5.0 * i as f32,
                score: 0.9,
            };
        }
        pose[16].score = 0.1; // right ankle unseen
        let f = pose_feature(&pose, [100, 200]);
        assert_eq!([f[0], f[1]], [0.0, 0.0]); // the nose is at the origin
        assert_eq!([f[2], f[3]], [55.0 / 200.0, 27.5 / 100.0]); // neck: (5+6)/2
        assert_eq!([f[4], f[5]], [60.0 / 200.0, 30.0 / 100.0]); // right shoulder = COCO 6
        assert_eq!([f[20], f[21]], [0.0, 0.0]); // right ankle: missing
        assert_eq!([f[34], f[35]], [30.0 / 200.0, 15.0 / 100.0]); // left ear = COCO 3
        pose[5].score = 0.0;
        let f = pose_feature(&pose, [100, 200]);
        assert_eq!([f[2], f[3], f[10], f[11]], [0.0; 4]); // no left shoulder, no neck
    }

    #[test]
    fn a_crop_maps_back_onto_the_frame_and_clips_at_its_edges() {
        // A box at the left edge: its square leaves the frame, the rest is black.
        let g = CropGeometry::around([0.0, 100.0, 40.0, 180.0], [576, 768], 192).unwrap();
        assert_eq!(g.row.src[0], 0);
        assert!(g.row.dst[0] > 0 && g.row.dst[2] < 192);
        // The crop's centre is the box's centre.
        let [x, y] = g.to_frame(0.5, 0.5);
        assert!((x - 20.0).abs() < 1.0 && (y - 140.0).abs() < 1.0, "{x} {y}");
        assert!(CropGeometry::around([900.0, 0.0, 950.0, 50.0], [576, 768], 192).is_none());
    }
}
