//! The pipeline one frame at a time, for a caller with its own loop (a
//! live camera, a robot's frame callback): [`Pipeline::push`] takes a frame
//! and gives back its results, owned; [`Pipeline::finish`] the summary.
//! It runs the same stages as [`Pipeline::run`], frame by frame, so the
//! two give the same probabilities.

use std::time::Instant;

use super::{FrameResult, Pipeline, PipelineSummary};
use crate::error::{Error, Result};
use crate::media::frames::Frame;
use crate::perception::orientation::Facing;
use crate::perception::pose::Pose;
use crate::perception::tracks::Detection;

/// One tracked pedestrian at one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Pedestrian {
    /// The track's id.
    pub track: String,
    /// `[x1, y1, x2, y2]` in frame pixels.
    pub bbox: [f64; 4],
    /// Its 17 keypoints, where the pose estimator runs.
    pub pose: Option<Pose>,
    /// Which way it faces and what said so, where the model reads
    /// orientation and the keypoints or the motion say.
    pub orientation: Option<Facing>,
    /// p(crossing) at this frame; `None` while its window is filling (or on
    /// a frame off the stride).
    pub probability: Option<f32>,
}

/// What the caller knows of a frame besides its pixels, for
/// [`Pipeline::push_with`]; each part is optional, and what it gives the
/// pipeline does not compute.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Known {
    /// The frame's tracked pedestrians, from the caller's own tracker:
    /// used as they are (the pipeline's tracker does not run).
    pub tracks: Option<Vec<Detection>>,
    /// The frame's person boxes, from the caller's own detector: tracked by
    /// the pipeline's tracker instead of the detector's boxes.
    pub detections: Option<Vec<Detection>>,
    /// The scene (stop sign, traffic light) for a model that reads it,
    /// instead of the detector's. With `tracks` or `detections` too, the
    /// detector does not run at all.
    pub scene: Option<crate::data::context::Scene>,
    /// The ego vehicle's action at this frame, for a model that reads
    /// `speed` (codes as `StreamOptions::ego_action`).
    pub ego_action: Option<u8>,
}

/// What [`Pipeline::push`] gives back for one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameOutput {
    /// The frame's 1-based number, in push order.
    pub frame: usize,
    /// Every tracked pedestrian at this frame.
    pub pedestrians: Vec<Pedestrian>,
    /// The detector's boxes at this frame, where it runs.
    pub detections: Vec<Detection>,
    /// The scene flags the detector saw (stop sign, traffic light), where
    /// the model reads them.
    pub scene: Option<crate::data::context::Scene>,
    /// Seconds from the call to its results.
    pub latency: f64,
    /// Run on the CPU backend after the GPU failed
    /// ([`super::DeviceLoss::Cpu`]).
    pub fallback: bool,
}

impl FrameOutput {
    /// The owned results of one frame the pipeline handed over.
    fn of(r: &FrameResult) -> Self {
        let pedestrians = r
            .tracks
            .iter()
            .enumerate()
            .map(|(i, d)| Pedestrian {
                track: d.track.clone(),
                bbox: d.bbox,
                pose: r.poses.get(i).copied(),
                orientation: r.orientations.get(i).copied().flatten(),
                probability: r
                    .predictions
                    .iter()
                    .find(|p| p.track == d.track)
                    .map(|p| p.probability),
            })
            .collect();
        FrameOutput {
            frame: r.frame.index,
            pedestrians,
            detections: r.detections.to_vec(),
            scene: r.scene,
            latency: 0.0,
            fallback: r.fallback,
        }
    }
}

impl Pipeline {
    /// Runs one frame through every stage and returns its results. Frames
    /// are numbered from 1 in push order (`frame.index` is set here), and
    /// each must be the size of the first. `time` is when it was taken, in
    /// seconds (a camera's timestamp); `None`: the frame's own `time`, else
    /// when this call came, from the first push. Windows are sampled in
    /// time ([`crate::runtime::stream`]), so the camera's rate need not be
    /// the model's.
    ///
    /// # Errors
    /// A frame of another size; a model that reads orientation without the
    /// pose estimator; a time not after the last frame's; the detector's,
    /// the pose estimator's and the predictor's errors. After an error the
    /// pipeline may take further frames.
    pub fn push(&mut self, frame: Frame, time: Option<f64>) -> Result<FrameOutput> {
        self.push_with(frame, time, &Known::default())
    }

    /// [`Pipeline::push`] with what the caller knows of the frame: its own
    /// tracks or detections (an integrator's tracker), the scene, the ego
    /// vehicle's action. A model reading the scene then runs on the
    /// caller's tracks with the scene from the detector beside (a pipeline
    /// made with [`Pipeline::live`]) or from `known`.
    ///
    /// # Errors
    /// As [`Pipeline::push`]; `known.detections` without the pipeline's
    /// tracker; an ego action that is no code.
    pub fn push_with(
        &mut self,
        mut frame: Frame,
        time: Option<f64>,
        known: &Known,
    ) -> Result<FrameOutput> {
        let t0 = frame.arrived.unwrap_or_else(Instant::now);
        self.check_stages()?;
        let mut state = std::mem::take(&mut self.pushed);
        frame.index = state.summary.frames + 1;
        let first = *state.first_push.get_or_insert(t0);
        frame.time = time
            .or(frame.time)
            .or_else(|| Some(t0.duration_since(first).as_secs_f64()));
        let mut out = None;
        let done = match frame.check_same_size(&mut state.size) {
            Ok(()) => {
                state.arrivals.push_back(t0);
                self.flush(
                    &mut vec![frame],
                    &mut state,
                    known,
                    &mut |r: &FrameResult| {
                        out = Some(FrameOutput::of(r));
                        Ok(())
                    },
                )
            }
            Err(e) => Err(e),
        };
        if done.is_err() {
            state.arrivals.clear();
        }
        state.summary.seconds += t0.elapsed().as_secs_f64();
        self.pushed = state;
        done?;
        let mut out = out.ok_or_else(|| Error::Plan("the pipeline handed no frame back".into()))?;
        out.latency = t0.elapsed().as_secs_f64();
        Ok(out)
    }

    /// `model`'s pipeline for a live camera: `detector` (one frame per
    /// run) and the tracker find the pedestrians, and `estimator`, where
    /// given, estimates their poses (see [`reads_pose`]).
    ///
    /// # Errors
    /// As [`Pipeline::new`].
    pub fn live_with(
        model: &crate::Model,
        backend: &crate::Backend,
        opts: super::PipelineOptions,
        detector: crate::perception::detector::Detector,
        estimator: Option<crate::perception::pose::PoseEstimator>,
    ) -> Result<Self> {
        let tracking = super::Tracking::Detect {
            detector: Box::new(detector),
            decode: crate::perception::detector::DecodeOptions::default(),
            batch: 1,
            tracker: crate::perception::tracker::TrackerOptions::default(),
        };
        let pipeline = Pipeline::new(model, backend, tracking, opts)?;
        Ok(match estimator {
            Some(e) => pipeline.with_pose(e),
            None => pipeline,
        })
    }

    /// [`Pipeline::live_with`] the shipped detector, and the shipped pose
    /// estimator where the model reads pose or orientation (`pose` `Some`
    /// asks for it or not).
    ///
    /// # Errors
    /// As [`Pipeline::new`].
    #[cfg(feature = "shipped")]
    pub fn live(
        model: &crate::Model,
        backend: &crate::Backend,
        opts: super::PipelineOptions,
        pose: Option<bool>,
    ) -> Result<Self> {
        use crate::perception::pose::PoseEstimator;
        let estimator = match pose.unwrap_or(reads_pose(model)) {
            true => Some(PoseEstimator::shipped()?),
            false => None,
        };
        let detector = crate::perception::detector::Detector::shipped()?;
        Self::live_with(model, backend, opts, detector, estimator)
    }

    /// What the pushed frames did (frames, predictions, stage times, the
    /// detector's boxes and tracks); the next push starts a new count.
    pub fn finish(&mut self) -> PipelineSummary {
        let mut s = std::mem::take(&mut self.pushed).summary;
        s.fell_back = self.fell_back.clone();
        s
    }
}

/// Whether `model` reads a feature made from keypoints (pose or
/// orientation), so that its pipeline needs the pose estimator.
pub fn reads_pose(model: &crate::Model) -> bool {
    use crate::config::CameraSource;
    model
        .config
        .nonvisual_features()
        .iter()
        .any(|f| f.camera_source() == CameraSource::Pose)
}
