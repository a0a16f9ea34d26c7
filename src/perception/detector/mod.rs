//! The person detector on the engine's own ops: a vitped-detector-1 file
//! (NanoDet-g converted from TF.js by `tools/convert_nanodet.py`,
//! `docs/DETECTOR.md`) built into a graph per batch and frame size, run on
//! either backend, decoded into boxes. Frames go in as 0–255 RGB; the
//! resize to the network's input is the graph's first op, so a batch of
//! frames is one submission and only the head outputs are read back.

pub mod config;
pub mod decode;
pub mod graph;
mod run;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::io::tensor::Tensor;
use crate::media::frames::Frame;
use crate::runtime::backend::{Backend, Plan};
pub use config::DetectorConfig;
pub use decode::{BoxDetection, DecodeOptions};
use graph::{DetectorGraph, HeadValues};
pub use run::{as_detections, detect_source, DetectOptions, FrameDetector};

/// The `format` metadata of a detector file.
pub const FORMAT: &str = crate::io::formats::DETECTOR_FORMAT;
/// The shipped detector.
pub const SHIPPED: &str = "weights/nanodet-g-416.safetensors";

/// A loaded detector: config and tensors (f32).
pub struct Detector {
    /// The file it came from.
    pub path: PathBuf,
    /// Its config.
    pub config: DetectorConfig,
    tensors: BTreeMap<String, Tensor>,
}

impl crate::io::formats::VitpedFile for Detector {
    const KIND: crate::io::formats::FileKind = crate::io::formats::FileKind::Detector;
    fn from_checked(file: crate::io::TensorFile, path: &Path) -> Result<Self> {
        Self::from_file(file, path)
    }
}

impl Detector {
    /// Reads and checks a detector file.
    ///
    /// # Errors
    /// The file's errors, naming it: not safetensors, not a detector file,
    /// a config field that is wrong.
    pub fn load(path: &Path) -> Result<Self> {
        crate::io::formats::load(path)
    }

    /// A detector file's bytes in memory (e.g. [`crate::io::assets::DETECTOR`]);
    /// `name` names them in errors.
    ///
    /// # Errors
    /// As [`Detector::load`].
    pub fn from_bytes(bytes: &[u8], name: &Path) -> Result<Self> {
        crate::io::formats::from_bytes(bytes, name)
    }

    /// The shipped NanoDet-g, embedded in the build (`docs/DETECTOR.md`).
    ///
    /// # Errors
    /// None in practice: the embedded file is checked by the tests.
    #[cfg(feature = "shipped")]
    pub fn shipped() -> Result<Self> {
        Self::from_bytes(
            crate::io::assets::DETECTOR,
            Path::new(crate::io::assets::DETECTOR_NAME),
        )
    }

    fn from_file(file: crate::io::TensorFile, path: &Path) -> Result<Self> {
        let json = crate::io::formats::network_config(&file, path, "the detector's layers")?;
        let config = DetectorConfig::parse(json).map_err(|reason| Error::data(path, reason))?;
        Ok(Detector {
            path: path.to_path_buf(),
            config,
            tensors: file.tensors,
        })
    }

    /// The graph for `batch` frames of `[height, width]`.
    ///
    /// # Errors
    /// See [`graph::build`].
    pub fn graph(&self, batch: usize, frame: [usize; 2]) -> Result<DetectorGraph> {
        graph::build(&self.config, &self.tensors, batch, frame)
    }

    /// The tensors, widened to f32, by name.
    pub fn tensors(&self) -> &BTreeMap<String, Tensor> {
        &self.tensors
    }

    /// Parameters.
    pub fn parameter_count(&self) -> usize {
        self.tensors.values().map(|t| t.data.len()).sum()
    }

    /// A session planned on `backend` for `batch` frames of `frame` = `[height, width]`.
    ///
    /// # Errors
    /// Frame sizes past the limits, and the graph's and the plan's errors.
    pub fn session(
        &self,
        backend: &Backend,
        batch: usize,
        frame: [usize; 2],
    ) -> Result<DetectorSession> {
        crate::media::frame::check_frame_size(frame[1], frame[0])
            .map_err(|why| Error::Plan(format!("frames: {why}")))?;
        crate::io::limits::at_most(batch, crate::io::limits::MAX_BATCH, "the detector batch")
            .map_err(Error::Plan)?;
        let batch = batch.max(1);
        let g = self.graph(batch, frame)?;
        let reads: Vec<_> = g.heads.iter().flat_map(|h| [h.scores, h.bins]).collect();
        let plan = backend.plan(&g.graph, &reads)?;
        Ok(DetectorSession {
            config: self.config.clone(),
            plan,
            frames: g.frames,
            heads: g.heads,
            batch,
            frame,
            flops: g.graph.flops(),
            input: vec![0.0; batch * frame[0] * frame[1] * 3],
            last_kernel_seconds: None,
        })
    }
}

/// A planned detector: frames in, boxes out, as often as the caller likes.
pub struct DetectorSession {
    config: DetectorConfig,
    plan: Box<dyn Plan>,
    frames: crate::ops::ValueId,
    heads: Vec<HeadValues>,
    batch: usize,
    frame: [usize; 2],
    flops: u64,
    input: Vec<f32>,
    /// Device seconds of the last run's compute pass, where the adapter
    /// has timestamps.
    pub last_kernel_seconds: Option<f64>,
}

/// One head's outputs for a run, all frames of the batch.
#[derive(Clone, Debug)]
pub struct HeadOutputs {
    /// `[frames, cells, classes]`.
    pub scores: Vec<f32>,
    /// `[frames, cells, 4, reg_max + 1]`.
    pub bins: Vec<f32>,
}

impl DetectorSession {
    /// `[height, width]` of the frames it was planned for.
    pub fn frame_size(&self) -> [usize; 2] {
        self.frame
    }

    /// Frames per run.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// FLOPs per run (all frames of a batch).
    pub fn flops(&self) -> u64 {
        self.flops
    }

    /// GPU dispatches per run, on the GPU.
    pub fn dispatches(&self) -> Option<usize> {
        self.plan.dispatches()
    }

    /// Runs up to `batch` frames; the head outputs of those frames.
    ///
    /// # Errors
    /// [`Error::Input`] for too many frames or a frame of another size, and
    /// the backend's errors.
    pub fn run_raw(&mut self, frames: &[&Frame]) -> Result<Vec<HeadOutputs>> {
        let n = self.run_frames(frames)?;
        Ok(self
            .head_slices(n)?
            .into_iter()
            .map(|h| HeadOutputs {
                scores: h.scores.to_vec(),
                bins: h.bins.to_vec(),
            })
            .collect())
    }

    /// Runs up to `batch` frames, leaving their head outputs in the plan
    /// ([`DetectorSession::head_slices`]); how many frames ran.
    ///
    /// # Errors
    /// As [`DetectorSession::run_raw`].
    pub fn run_frames(&mut self, frames: &[&Frame]) -> Result<usize> {
        if frames.is_empty() || frames.len() > self.batch {
            return Err(Error::input(
                "frames",
                format!("{} frames given; 1 to {} per run", frames.len(), self.batch),
            ));
        }
        let per = self.frame[0] * self.frame[1] * 3;
        for (k, f) in frames.iter().enumerate() {
            if [f.height, f.width] != self.frame || f.rgb.len() != per {
                return Err(Error::input(
                    "frames",
                    format!(
                        "frame {} is {}x{}, the session was planned for {}x{}",
                        f.index, f.width, f.height, self.frame[1], self.frame[0]
                    ),
                ));
            }
            for (d, &s) in self.input[k * per..(k + 1) * per].iter_mut().zip(&f.rgb) {
                *d = s as f32;
            }
        }
        self.input[frames.len() * per..].fill(0.0);
        self.last_kernel_seconds = self
            .plan
            .run_with(&[(self.frames, &self.input)])?
            .kernel_seconds;
        Ok(frames.len())
    }

    /// Each head's outputs for the first `n` frames of the last run, read
    /// where the plan holds them: no copy (a frame's heads are megabytes, and
    /// fresh buffers for them fault in their pages on every run).
    ///
    /// # Errors
    /// The backend's read errors.
    pub fn head_slices(&self, n: usize) -> Result<Vec<decode::HeadSlices<'_>>> {
        let n = n.min(self.batch);
        let mut out = Vec::new();
        for (h, spec) in self.heads.iter().zip(&self.config.heads) {
            let cells = spec.cells[0] * spec.cells[1];
            out.push(decode::HeadSlices {
                scores: &self.plan.read(h.scores)?[..n * cells * spec.classes],
                bins: &self.plan.read(h.bins)?[..n * cells * 4 * (spec.reg_max + 1)],
            });
        }
        Ok(out)
    }

    /// Detects in up to `batch` frames: per frame, the boxes kept.
    ///
    /// # Errors
    /// As [`DetectorSession::run_raw`].
    pub fn detect(
        &mut self,
        frames: &[&Frame],
        opts: &DecodeOptions,
    ) -> Result<Vec<Vec<BoxDetection>>> {
        let per_class = self.detect_classes(frames, opts, &[opts.class])?;
        Ok(per_class.into_iter().map(|mut c| c.remove(0)).collect())
    }

    /// [`DetectorSession::detect`] for several classes from one run: per
    /// frame, per class of `classes` (which replace `opts.class`), the boxes kept.
    ///
    /// # Errors
    /// As [`DetectorSession::run_raw`].
    pub fn detect_classes(
        &mut self,
        frames: &[&Frame],
        opts: &DecodeOptions,
        classes: &[usize],
    ) -> Result<Vec<Vec<Vec<BoxDetection>>>> {
        let n = self.run_frames(frames)?;
        let raw = self.head_slices(n)?;
        Ok((0..n)
            .map(|b| {
                let slices: Vec<decode::HeadSlices> = raw
                    .iter()
                    .zip(&self.config.heads)
                    .map(|(o, spec)| {
                        let cells = spec.cells[0] * spec.cells[1];
                        let (ns, nb) = (cells * spec.classes, cells * 4 * (spec.reg_max + 1));
                        decode::HeadSlices {
                            scores: &o.scores[b * ns..(b + 1) * ns],
                            bins: &o.bins[b * nb..(b + 1) * nb],
                        }
                    })
                    .collect();
                classes
                    .iter()
                    .map(|&class| {
                        let o = DecodeOptions { class, ..*opts };
                        decode::decode(&self.config, &slices, self.frame, &o)
                    })
                    .collect()
            })
            .collect())
    }
}
