//! The paper's whole system as one library call: a frame source, the
//! pedestrians' tracks (given, linked from given detections, or found by the
//! detector and linked by the tracker), the streaming predictor, and a
//! probability per track and frame; every frame is handed to the caller
//! with its boxes and predictions (to draw overlays, write rows, show
//! progress), and each stage's time is counted. `vitped predict` and `vitped
//! demo` are this plus their flags and files.
//!
//! One pass over the source: a thread of its own reads (decodes) frames a
//! little ahead, the pipeline takes them in detector batches, and each is
//! tracked, predicted on and handed over in order, so no frame is held
//! long past its batch.

use std::collections::BTreeMap;
use std::time::Instant;

use crate::config::Feature;
use crate::data::context::{FrameContext, Scene};
use crate::error::{Error, Result};
use crate::media::frames::{Ahead, Frame, FrameSource, READ_AHEAD};
use crate::model::Model;
use crate::perception::detector::{as_detections, DecodeOptions, Detector, DetectorSession};
use crate::perception::orientation::{facing, Facing, Motion};
use crate::perception::pose::{Pose, PoseEstimator};
use crate::perception::scene::{scene, SceneClasses};
use crate::perception::tracker::{Tracker, TrackerOptions};
use crate::perception::tracks::{Detection, Tracks};
use crate::runtime::backend::Backend;
use crate::runtime::stream::{Observations, StreamOptions, StreamingPredictor, TrackProbability};

mod posing;
mod push;

use posing::Posing;
pub use push::{reads_pose, FrameOutput, Known, Pedestrian};

/// Where the pedestrians' tracks come from.
pub enum Tracking {
    /// Tracks from a file, boxes by 1-based frame.
    Given(Tracks),
    /// Detections from a file, linked by the tracker.
    Detections(Tracks, TrackerOptions),
    /// The detector finds the pedestrians, `batch` frames per run, and the
    /// tracker links them.
    Detect {
        /// The detector.
        detector: Box<Detector>,
        /// Which boxes it keeps.
        decode: DecodeOptions,
        /// Frames per detector run.
        batch: usize,
        /// How they are linked.
        tracker: TrackerOptions,
    },
}

/// What a pipeline is told besides its tracks; the default uses every
/// frame with the streaming predictor's defaults.
#[derive(Clone, Copy, Debug)]
pub struct PipelineOptions {
    /// Use every Nth frame of the source (the others are handed over with
    /// their boxes but not detected in or predicted on).
    pub stride: usize,
    /// Estimate each track's pose on every Nth frame it is seen (from its
    /// first), carried with its box between: 1/N of the pose estimator's
    /// work, for keypoints up to N-1 frames old. 1: every frame.
    pub pose_every: usize,
    /// The streaming predictor's options.
    pub stream: StreamOptions,
    /// What happens when the GPU fails part way.
    pub on_device_loss: DeviceLoss,
}

/// What a pipeline on a GPU does when the device fails part way (lost,
/// reset, past its timeout); docs/DECISIONS.md says why it fails by default.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum DeviceLoss {
    /// The run ends with the GPU's error; the frames handed over before it
    /// are the caller's.
    #[default]
    Fail,
    /// Every stage is planned again on the CPU backend and the frame is
    /// run again there: the tracker keeps its tracks and ids, every track's
    /// window starts again, and each frame from then on is handed over
    /// marked ([`FrameResult::fallback`]).
    Cpu,
}

/// Where a run went on on the CPU backend ([`DeviceLoss::Cpu`]).
#[derive(Clone, Debug, PartialEq)]
pub struct FallBack {
    /// The frame being run when the GPU failed: the first run on the CPU.
    pub frame: usize,
    /// The GPU's error.
    pub error: String,
}

/// What a pipeline holds now, for a caller that watches a long run
/// ([`Pipeline::stats`]): each stays bounded however long the run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PipelineStats {
    /// The tracker's live tracks (confirmed, tentative and coasting).
    pub tracks_alive: usize,
    /// Tracks whose window the streaming predictor holds.
    pub windows_held: usize,
    /// The predictor's model sessions (one per batch bucket at most).
    pub model_sessions: usize,
    /// The pose estimator's sessions (one per crop-count bucket at most).
    pub pose_sessions: usize,
    /// Tracks whose pose is carried between estimates.
    pub poses_held: usize,
}

/// The largest [`PipelineOptions::pose_every`]: a pose carried longer
/// than this many frames no longer says how the pedestrian stands.
pub const MAX_POSE_EVERY: usize = 10;

impl Default for PipelineOptions {
    fn default() -> Self {
        PipelineOptions {
            stride: 1,
            pose_every: 1,
            stream: StreamOptions::default(),
            on_device_loss: DeviceLoss::Fail,
        }
    }
}

/// One frame as the pipeline hands it over.
pub struct FrameResult<'a> {
    /// The frame.
    pub frame: &'a Frame,
    /// The tracked boxes at this frame (ids as track names).
    pub tracks: &'a [Detection],
    /// The detector's boxes at this frame, when the detector runs.
    pub detections: &'a [Detection],
    /// Each tracked box's pose, in `tracks` order, when the pose estimator
    /// runs (empty otherwise, and off the stride).
    pub poses: &'a [Pose],
    /// Each tracked box's orientation and the cue that told it, in
    /// `tracks` order, where the model reads it (empty otherwise, and off
    /// the stride); `None` where neither keypoints nor motion say.
    pub orientations: &'a [Option<Facing>],
    /// The probabilities computed at this frame (tracks whose window is full).
    pub predictions: &'a [TrackProbability],
    /// Each visible track's latest probability, for drawing.
    pub latest: &'a BTreeMap<String, f32>,
    /// The scene the detector saw in this frame (its stop sign and traffic
    /// light), where the model reads them; `None` otherwise, and off the
    /// stride.
    pub scene: Option<Scene>,
    /// Run on the CPU backend after the GPU failed ([`DeviceLoss::Cpu`]).
    pub fallback: bool,
}

/// Seconds spent in each stage of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimes {
    /// Waiting for the next frame (read and decoded on a thread of its own).
    pub decode: f64,
    /// The detector.
    pub detect: f64,
    /// The tracker.
    pub track: f64,
    /// The pose estimator.
    pub pose: f64,
    /// Crops, windows and the model.
    pub predict: f64,
    /// The caller's handling of each frame (rows, progress, handing over
    /// overlays).
    pub sink: f64,
}

impl StageTimes {
    /// Every stage's seconds with its name, in pipeline order.
    pub fn named(&self) -> [(&'static str, f64); 6] {
        [
            ("decode", self.decode),
            ("detect", self.detect),
            ("track", self.track),
            ("pose", self.pose),
            ("predict", self.predict),
            ("output", self.sink),
        ]
    }
}

/// What a run did.
#[derive(Clone, Debug, Default)]
pub struct PipelineSummary {
    /// Frames read.
    pub frames: usize,
    /// Probabilities computed.
    pub predictions: usize,
    /// Wall-clock seconds of the whole run.
    pub seconds: f64,
    /// Each stage's share of them.
    pub stages: StageTimes,
    /// Each frame's latency in seconds, in frame order: from the moment the
    /// pipeline took it (from its reader, or from `push`) to its results
    /// handed over, waiting for its detector batch included. Four bytes a
    /// frame are all a run keeps: boxes and tracks are handed over with
    /// each frame ([`FrameResult`]), not gathered.
    pub latencies: Vec<f32>,
    /// Where the run went on on the CPU after the GPU failed.
    pub fell_back: Option<FallBack>,
}

/// The detector's state across a run: the session, planned for the first
/// frame's size.
struct Detecting {
    detector: Box<Detector>,
    decode: DecodeOptions,
    /// `decode` down to the tracker's weakest detection, for its second
    /// association; the scene and the reported boxes keep `decode`'s.
    weak: DecodeOptions,
    batch: usize,
    session: Option<DetectorSession>,
    tracker: Tracker,
    /// The scene's classes, where the model reads `stop_sign` or `traffic_light`.
    scene: Option<SceneClasses>,
}

/// What the model reads that the camera makes beyond boxes and poses: each
/// track's orientation (from its keypoints and motion) and the frame's scene
/// (from the detector's other classes).
struct Seeing {
    orientation: bool,
    motion: Motion,
}

impl Seeing {
    /// Each track's orientation (where the model reads it) and context at
    /// this frame, in `tracks` order.
    fn context(
        &mut self,
        tracks: &[Detection],
        poses: &[Pose],
        scene: Scene,
    ) -> (Vec<Option<Facing>>, Vec<FrameContext>) {
        let motion = self.motion.update(tracks);
        let facing: Vec<Option<Facing>> = if self.orientation {
            tracks
                .iter()
                .zip(poses)
                .zip(&motion)
                .map(|((d, p), &m)| facing(p, (d.bbox[3] - d.bbox[1]) as f32, m))
                .collect()
        } else {
            Vec::new()
        };
        let context = (0..tracks.len())
            .map(|i| FrameContext {
                scene,
                appearance: facing
                    .get(i)
                    .copied()
                    .flatten()
                    .map_or(0, |f| 1 << f.orientation.appearance_bit()),
                ..FrameContext::default()
            })
            .collect();
        (facing, context)
    }
}

/// The first of `features` that a non-visual stream of `model` reads.
/// The features made from the detector's scene classes.
const SCENE: [Feature; 2] = [Feature::StopSign, Feature::TrafficLight];

/// Whether `model` reads the scene (`stop_sign`, `traffic_light`), which
/// the detector gives: on given tracks it must run beside them
/// ([`Pipeline::with_pedestrians`]).
pub fn reads_scene(model: &Model) -> bool {
    reads(model, &SCENE).is_some()
}

fn reads(model: &Model, features: &[Feature]) -> Option<Feature> {
    model
        .config
        .nonvisual_features()
        .into_iter()
        .find(|f| features.contains(f))
}

/// The streaming predictor planned on `backend`, or on the CPU where the
/// GPU fails while planning and `on_device_loss` says so.
fn plan_predictor(
    model: &Model,
    backend: &Backend,
    opts: &PipelineOptions,
) -> Result<(StreamingPredictor, Backend, Option<FallBack>)> {
    match StreamingPredictor::new(model, backend, opts.stream) {
        Err(Error::Gpu(error)) if opts.on_device_loss == DeviceLoss::Cpu && backend.is_gpu() => {
            let cpu = Backend::cpu().with_options(backend.options.clone());
            let p = StreamingPredictor::new(model, &cpu, opts.stream)?;
            Ok((p, cpu, Some(FallBack { frame: 1, error })))
        }
        r => Ok((r?, backend.clone(), None)),
    }
}

/// A model and its tracks, ready to run over a frame source.
pub struct Pipeline {
    /// The pose estimator, where it runs.
    posing: Option<Posing>,
    predictor: StreamingPredictor,
    backend: Backend,
    /// The tracks, where they are given (or linked from given detections).
    given: Tracks,
    /// The detector and tracker, where they find the tracks.
    detecting: Option<Detecting>,
    /// Where the model reads orientation or the scene.
    seeing: Option<Seeing>,
    opts: PipelineOptions,
    /// What the frames given to `push` did so far.
    pushed: RunState,
    /// Pedestrians taken instead of the detector's, by frame: tracks
    /// (`true`) or detections for the tracker (`false`)
    /// ([`Pipeline::with_pedestrians`]).
    beside: Option<(Tracks, bool)>,
    /// Where the GPU failed and the run went on on the CPU.
    fell_back: Option<FallBack>,
}

impl Pipeline {
    /// Plans `model` on `backend` for the streaming predictor.
    ///
    /// # Errors
    /// A stride of 0, and the predictor's errors (a model the device cannot
    /// hold, one whose windows differ between ensemble members).
    pub fn new(
        model: &Model,
        backend: &Backend,
        tracking: Tracking,
        opts: PipelineOptions,
    ) -> Result<Self> {
        if opts.stride == 0 {
            return Err(Error::field(
                "PipelineOptions::stride",
                "must be at least 1",
            ));
        }
        if !(1..=MAX_POSE_EVERY).contains(&opts.pose_every) {
            return Err(Error::field(
                "PipelineOptions::pose_every",
                format!("must be 1 to {MAX_POSE_EVERY}"),
            ));
        }
        let (predictor, backend, fell_back) = plan_predictor(model, backend, &opts)?;
        let scene_feature = reads(model, &SCENE);
        let (given, detecting) = match tracking {
            Tracking::Detect {
                detector,
                decode,
                batch,
                tracker,
            } => {
                let scene = match scene_feature {
                    Some(_) => Some(SceneClasses::of(&detector.config)?),
                    None => None,
                };
                let weak = DecodeOptions {
                    score_threshold: decode.score_threshold.min(tracker.min_score as f32),
                    ..decode
                };
                let d = Detecting {
                    detector,
                    decode,
                    weak,
                    batch: batch.max(1),
                    session: None,
                    tracker: Tracker::new(tracker),
                    scene,
                };
                (Tracks::default(), Some(d))
            }
            _ if scene_feature.is_some() => {
                return Err(Error::Unsupported(format!(
                    "the model reads `{}`, which comes from the detector's COCO classes: let the \
                     detector run beside given tracks or detections (Tracking::Detect with \
                     Pipeline::with_pedestrians)",
                    scene_feature.map_or("", Feature::name)
                )))
            }
            Tracking::Detections(dets, o) => {
                (crate::perception::tracker::track_all(&dets, o), None)
            }
            Tracking::Given(t) => (t, None),
        };
        let orientation = reads(model, &[Feature::Orientation]).is_some();
        let seeing = (orientation || scene_feature.is_some()).then(|| Seeing {
            orientation,
            motion: Motion::default(),
        });
        Ok(Pipeline {
            posing: None,
            predictor,
            backend,
            given,
            detecting,
            seeing,
            opts,
            pushed: RunState::default(),
            beside: None,
            fell_back,
        })
    }

    /// Takes the pedestrians of every frame from `given` instead of the
    /// detector, which then runs beside for the scene only (a model reading
    /// `stop_sign` or `traffic_light` on an integrator's tracks): `given`
    /// holds tracks (`tracked`) or detections the tracker links.
    ///
    /// # Errors
    /// A pipeline without the detector (not [`Tracking::Detect`]).
    pub fn with_pedestrians(mut self, given: Tracks, tracked: bool) -> Result<Self> {
        if self.detecting.is_none() {
            return Err(Error::field(
                "Pipeline::with_pedestrians",
                "needs a pipeline with the detector (Tracking::Detect): it runs beside for the scene",
            ));
        }
        self.beside = Some((given, tracked));
        Ok(self)
    }

    /// What is known of `frame`: `known`, or the pedestrians taken beside
    /// the detector ([`Pipeline::with_pedestrians`]).
    fn known_for(&self, frame: &Frame, known: &Known) -> Known {
        let mut k = known.clone();
        if let (None, None, Some((given, tracked))) = (&k.tracks, &k.detections, &self.beside) {
            let at = Some(given.at(frame.index).to_vec());
            (k.tracks, k.detections) = if *tracked { (at, None) } else { (None, at) };
        }
        k
    }

    /// Runs `estimator` on every tracked pedestrian of every used frame: the
    /// poses are handed over with each frame and fill the model's `pose`
    /// feature (without it, `pose` is zeros).
    #[must_use]
    pub fn with_pose(mut self, estimator: PoseEstimator) -> Self {
        self.posing = Some(Posing::new(estimator, self.opts.pose_every));
        self
    }

    /// Plans every stage now for `[height, width]` frames: the detector's
    /// batch, the pose estimator's and the predictor's every batch size.
    /// Without it each is planned when first needed, and the frames behind
    /// wait: a live camera's are then dropped.
    ///
    /// # Errors
    /// A plan the device cannot hold.
    pub fn prepare(&mut self, size: [usize; 2]) -> Result<()> {
        self.on_device(1, |p| p.prepare_on_backend(size))
    }

    fn prepare_on_backend(&mut self, size: [usize; 2]) -> Result<()> {
        if let Some(d) = &mut self.detecting {
            if d.session.is_none() {
                d.session = Some(d.detector.session(&self.backend, d.batch, size)?);
            }
        }
        if let Some(p) = &mut self.posing {
            p.prepare(&self.backend, size)?;
        }
        self.predictor.prepare(size)
    }

    /// Whether the pipeline computes orientation or the scene for the
    /// model ([`FrameResult::orientations`], [`FrameResult::scene`]).
    pub fn sees_context(&self) -> bool {
        self.seeing.is_some()
    }

    /// Whether the pose estimator runs.
    pub fn estimates_poses(&self) -> bool {
        self.posing.is_some()
    }

    /// The streaming predictor (e.g. to keep every window's inputs).
    pub fn predictor_mut(&mut self) -> &mut StreamingPredictor {
        &mut self.predictor
    }

    /// Runs over every frame of `source`, handing each to `sink` in order.
    ///
    /// # Errors
    /// The source's, the detector's, the predictor's and the sink's errors;
    /// a frame whose size differs from the first's; a source with no frames.
    pub fn run(
        &mut self,
        source: &mut FrameSource,
        sink: impl FnMut(&FrameResult) -> Result<()>,
    ) -> Result<PipelineSummary> {
        self.run_until(source, &|| false, sink)
    }

    /// [`Pipeline::run`] that also ends, as at the source's end, once
    /// `stop` says so (asked before each frame is taken): the frames taken
    /// are handed over, the summary is whole, the rest are not read.
    ///
    /// # Errors
    /// As [`Pipeline::run`].
    pub fn run_until(
        &mut self,
        source: &mut FrameSource,
        stop: &dyn Fn() -> bool,
        mut sink: impl FnMut(&FrameResult) -> Result<()>,
    ) -> Result<PipelineSummary> {
        self.check_stages()?;
        let t0 = Instant::now();
        let batch = self.detecting.as_ref().map_or(1, |d| d.batch);
        let mut run = source.read_ahead(batch + READ_AHEAD, |frames| {
            self.run_frames(frames, (batch, stop), &mut sink)
        })?;
        if run.summary.frames == 0 && !stop() {
            return Err(Error::Unsupported(
                "the frame source holds no frames".into(),
            ));
        }
        run.summary.seconds = t0.elapsed().as_secs_f64();
        run.summary.fell_back = self.fell_back.clone();
        Ok(run.summary)
    }

    /// The stages the model needs are there: orientation needs keypoints.
    fn check_stages(&self) -> Result<()> {
        if self.seeing.as_ref().is_some_and(|s| s.orientation) && self.posing.is_none() {
            return Err(Error::Unsupported(
                "the model reads `orientation`, made from keypoints: add the pose estimator \
                 (Pipeline::with_pose)"
                    .into(),
            ));
        }
        Ok(())
    }

    /// The run over the frames read ahead: each kept until its detector
    /// batch is whole, then handed over in order.
    fn run_frames(
        &mut self,
        frames: &mut Ahead,
        (batch, stop): (usize, &dyn Fn() -> bool),
        sink: &mut impl FnMut(&FrameResult) -> Result<()>,
    ) -> Result<RunState> {
        let mut run = RunState::default();
        let mut pending: Vec<Frame> = Vec::with_capacity(batch);
        while !stop() {
            let t = Instant::now();
            let next = frames.next_frame()?;
            run.summary.stages.decode += t.elapsed().as_secs_f64();
            let Some(frame) = next else { break };
            frame.check_same_size(&mut run.size)?;
            let on_stride = self.on_stride(&frame);
            // A frame off the stride waits for its batch, so frames stay in order.
            run.arrivals
                .push_back(frame.arrived.unwrap_or_else(Instant::now));
            pending.push(frame);
            if on_stride && self.batch_ready(&pending, batch) {
                self.flush(&mut pending, &mut run, &Known::default(), sink)?;
            }
        }
        self.flush(&mut pending, &mut run, &Known::default(), sink)?;
        Ok(run)
    }

    /// Whether `pending` holds a whole detector batch of stride frames.
    fn batch_ready(&self, pending: &[Frame], batch: usize) -> bool {
        pending.iter().filter(|f| self.on_stride(f)).count() >= batch
    }

    /// Whether the stride keeps `frame` (frames are 1-based).
    fn on_stride(&self, frame: &Frame) -> bool {
        (frame.index - 1).is_multiple_of(self.opts.stride)
    }

    /// Detects in the stride frames of `pending` (where the detector runs
    /// and `known` leaves it work), then tracks, predicts and hands over
    /// each frame in order. `known` is what the caller gave of the frames
    /// (one frame's, from a push; nothing, from a run).
    fn flush(
        &mut self,
        pending: &mut Vec<Frame>,
        run: &mut RunState,
        known: &Known,
        sink: &mut impl FnMut(&FrameResult) -> Result<()>,
    ) -> Result<()> {
        let first = pending.first().map_or(0, |f| f.index);
        let stages = &mut run.summary.stages;
        let detected = match self.detector_needed(known) {
            true => self.on_device(first, |p| p.detect(pending, stages))?,
            false => vec![(Vec::new(), Scene::default()); pending.len()],
        };
        for (frame, (dets, scene)) in pending.drain(..).zip(detected) {
            self.frame_stages(&frame, (&dets, scene), known, run, sink)?;
            if let Some(arrived) = run.arrivals.pop_front() {
                run.summary.latencies.push(arrived.elapsed().as_secs_f32());
            }
        }
        Ok(())
    }

    /// Tracks, poses, sees and predicts one frame whose detections are
    /// `dets`, and hands it to `sink`.
    fn frame_stages(
        &mut self,
        frame: &Frame,
        (dets, scene): (&[Detection], Scene),
        known: &Known,
        run: &mut RunState,
        sink: &mut impl FnMut(&FrameResult) -> Result<()>,
    ) -> Result<()> {
        let on_stride = self.on_stride(frame);
        let sees_scene = self.detecting.as_ref().is_some_and(|d| d.scene.is_some());
        let scene = known.scene.unwrap_or(scene);
        let seen = ((sees_scene || known.scene.is_some()) && on_stride).then_some(scene);
        let (stages, i) = (&mut run.summary.stages, frame.index);
        let t = Instant::now();
        let known = &self.known_for(frame, known);
        let tracks = self.tracks_at(frame, dets, known, on_stride)?;
        stages.track += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let poses = match on_stride && self.posing.is_some() {
            true => self.on_device(i, |p| {
                let posing = p.posing.as_mut().expect("checked above");
                posing.estimate(&p.backend, frame, &tracks)
            })?,
            false => Vec::new(),
        };
        let (facing, context) = match &mut self.seeing {
            Some(s) if on_stride => {
                let (f, c) = s.context(&tracks, &poses, scene);
                (f, Some(c))
            }
            _ => (Vec::new(), None),
        };
        stages.pose += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let latest = &mut run.latest;
        let predictions = match on_stride {
            true => self.on_device(i, |p| {
                let seen = (&poses[..], context.as_deref(), known.ego_action);
                p.predict_frame(frame, &tracks, seen, latest)
            })?,
            false => Vec::new(),
        };
        stages.predict += t.elapsed().as_secs_f64();
        run.summary.frames += 1;
        run.summary.predictions += predictions.len();
        let t = Instant::now();
        let reported: Vec<Detection> = match &self.detecting {
            Some(d) => {
                let floor = f64::from(d.decode.score_threshold);
                dets.iter().filter(|b| b.score > floor).cloned().collect()
            }
            None => dets.to_vec(),
        };
        sink(&FrameResult {
            frame,
            tracks: &tracks,
            detections: &reported,
            poses: &poses,
            orientations: &facing,
            predictions: &predictions,
            latest: &run.latest,
            scene: seen,
            fallback: self.fell_back.is_some(),
        })?;
        run.summary.stages.sink += t.elapsed().as_secs_f64();
        Ok(())
    }

    /// `stage` on the pipeline's backend; where the GPU fails and
    /// [`PipelineOptions::on_device_loss`] says so, once more after every
    /// stage is planned again on the CPU backend.
    fn on_device<T>(
        &mut self,
        frame: usize,
        mut stage: impl FnMut(&mut Self) -> Result<T>,
    ) -> Result<T> {
        match stage(self) {
            Err(Error::Gpu(why))
                if self.opts.on_device_loss == DeviceLoss::Cpu && self.backend.is_gpu() =>
            {
                self.fall_back(frame, why)?;
                stage(self)
            }
            r => r,
        }
    }

    /// Plans every stage again on the CPU backend (the same plan options):
    /// the tracker and the carried poses stay, the windows start again.
    fn fall_back(&mut self, frame: usize, error: String) -> Result<()> {
        let cpu = Backend::cpu().with_options(self.backend.options.clone());
        self.predictor = self.predictor.replanned(&cpu)?;
        if let Some(d) = &mut self.detecting {
            d.session = None;
        }
        if let Some(p) = &mut self.posing {
            p.forget_sessions();
        }
        self.backend = cpu;
        self.fell_back = Some(FallBack { frame, error });
        Ok(())
    }

    /// Forgets everything a source left (tracks and their ids, windows,
    /// carried poses, motion, the frame count of pushes) and keeps every
    /// plan: the next run or push starts as on a new pipeline, without
    /// planning again (one pipeline over many videos, a camera that
    /// reconnected). A switch to the CPU after a GPU failure stays.
    pub fn reset(&mut self) {
        self.predictor.reset();
        if let Some(d) = &mut self.detecting {
            d.tracker = Tracker::new(d.tracker.options());
        }
        if let Some(p) = &mut self.posing {
            p.forget_poses();
        }
        if let Some(s) = &mut self.seeing {
            s.motion = Motion::default();
        }
        self.pushed = RunState::default();
    }

    /// What the pipeline holds now (see [`PipelineStats`]).
    pub fn stats(&self) -> PipelineStats {
        let (pose_sessions, poses_held) = self.posing.as_ref().map_or((0, 0), Posing::held);
        PipelineStats {
            tracks_alive: self.detecting.as_ref().map_or(0, |d| d.tracker.alive()),
            windows_held: self.predictor.tracks_held(),
            model_sessions: self.predictor.sessions(),
            pose_sessions,
            poses_held,
        }
    }

    /// Whether the detector must run: it is there, and the caller did not
    /// give both the pedestrians and (where the model reads it) the scene.
    fn detector_needed(&self, known: &Known) -> bool {
        let Some(d) = &self.detecting else {
            return false;
        };
        let people = known.tracks.is_some() || known.detections.is_some() || self.beside.is_some();
        !people || (d.scene.is_some() && known.scene.is_none())
    }

    /// The streaming predictor's probabilities at `frame` from what was
    /// seen of it (poses, context, the ego action), `latest` kept for
    /// drawing.
    fn predict_frame(
        &mut self,
        frame: &Frame,
        tracks: &[Detection],
        (poses, context, ego_action): (&[Pose], Option<&[FrameContext]>, Option<u8>),
        latest: &mut BTreeMap<String, f32>,
    ) -> Result<Vec<TrackProbability>> {
        let features: Option<Vec<[f32; 36]>> = self.posing.as_ref().map(|_| {
            let size = [frame.height, frame.width];
            poses
                .iter()
                .map(|p| crate::perception::pose::pose_feature(p, size))
                .collect()
        });
        let obs = Observations {
            poses: features.as_deref(),
            context,
            ego_action,
        };
        let out = self.predictor.push_observed(frame, tracks, obs)?;
        latest.retain(|k, _| tracks.iter().any(|d| &d.track == k));
        for p in &out {
            latest.insert(p.track.clone(), p.probability);
        }
        Ok(out)
    }

    /// The detector's boxes and the scene it sees for each frame of
    /// `frames` (none off the stride, or without a detector).
    fn detect(
        &mut self,
        frames: &[Frame],
        stages: &mut StageTimes,
    ) -> Result<Vec<(Vec<Detection>, Scene)>> {
        let mut out = vec![(Vec::new(), Scene::default()); frames.len()];
        let Some(d) = &mut self.detecting else {
            return Ok(out);
        };
        let stride = self.opts.stride;
        let picked: Vec<usize> = (0..frames.len())
            .filter(|&i| (frames[i].index - 1).is_multiple_of(stride))
            .collect();
        if picked.is_empty() {
            return Ok(out);
        }
        let t = Instant::now();
        let f0 = &frames[picked[0]];
        // Planned again for frames of another size (the next video of a fleet).
        if d.session
            .as_ref()
            .is_some_and(|s| s.frame_size() != [f0.height, f0.width])
        {
            d.session = None;
        }
        let s = match &mut d.session {
            Some(s) => s,
            None => d.session.insert(d.detector.session(
                &self.backend,
                d.batch,
                [f0.height, f0.width],
            )?),
        };
        let refs: Vec<&Frame> = picked.iter().map(|&i| &frames[i]).collect();
        let mut classes = vec![d.decode.class];
        if let Some(c) = d.scene {
            classes.extend([c.stop_sign, c.traffic_light]);
        }
        let floor = d.decode.score_threshold;
        for (&i, found) in picked
            .iter()
            .zip(s.detect_classes(&refs, &d.weak, &classes)?)
        {
            let strong = |c: &[crate::perception::detector::BoxDetection]| {
                c.iter()
                    .filter(|b| b.score > floor)
                    .cloned()
                    .collect::<Vec<_>>()
            };
            let seen = match found.get(1..) {
                Some([stops, lights]) => scene(&frames[i], &strong(stops), &strong(lights)),
                _ => Scene::default(),
            };
            out[i] = (as_detections(&found[0]), seen);
        }
        stages.detect += t.elapsed().as_secs_f64();
        Ok(out)
    }

    /// The tracked boxes at `frame`: the caller's (`known`), given, or the
    /// tracker's update with `dets` (or the caller's detections) on stride
    /// frames (it sees only the frames detected in, so a stride does not
    /// age its tracks).
    fn tracks_at(
        &mut self,
        frame: &Frame,
        dets: &[Detection],
        known: &Known,
        on_stride: bool,
    ) -> Result<Vec<Detection>> {
        if let Some(t) = &known.tracks {
            return Ok(t.clone());
        }
        let Some(d) = &mut self.detecting else {
            if known.detections.is_some() {
                return Err(Error::field(
                    "Known::detections",
                    "need the pipeline's tracker (Tracking::Detect); give Known::tracks instead",
                ));
            }
            return Ok(self.given.at(frame.index).to_vec());
        };
        if !on_stride {
            return Ok(Vec::new());
        }
        let dets = known.detections.as_deref().unwrap_or(dets);
        let input: Vec<([f64; 4], f64)> = dets.iter().map(|d| (d.bbox, d.score)).collect();
        Ok(d.tracker
            .update(&input)
            .into_iter()
            .map(crate::perception::tracker::TrackedBox::detection)
            .collect())
    }
}

/// Why a run over `frames` frames with `stride` gave no prediction, in
/// words a user can act on: too few frames for a `window`, no track at
/// all, or no track seen in `window` consecutive used frames. `tracks` are
/// the tracks the run used (given, or the tracker's).
pub fn why_no_predictions(tracks: &Tracks, frames: usize, stride: usize, window: usize) -> String {
    let used = frames.div_ceil(stride.max(1));
    if used < window {
        return format!(
            "with PipelineOptions::stride {stride}, {used} of the {frames} frames were used, and a window needs \
             {window} consecutive ones"
        );
    }
    let mut runs: BTreeMap<&str, (usize, usize, usize)> = BTreeMap::new();
    for (&f, dets) in tracks.frames.range(1..=frames) {
        if !(f - 1).is_multiple_of(stride.max(1)) {
            continue;
        }
        for d in dets {
            let (last, run, best) = runs.entry(&d.track).or_insert((0, 0, 0));
            *run = if *last + stride == f { *run + 1 } else { 1 };
            *last = f;
            *best = (*best).max(*run);
        }
    }
    match runs.values().map(|r| r.2).max() {
        None if tracks.frames.is_empty() => "no pedestrian was tracked in any frame".into(),
        None => {
            let (a, b) = (tracks.frames.keys().next(), tracks.frames.keys().last());
            format!(
                "the tracks are at frames {}..={}, outside the source's {frames} frames \
                 (or off PipelineOptions::stride {stride})",
                a.unwrap_or(&0),
                b.unwrap_or(&0)
            )
        }
        Some(best) => format!(
            "no track was seen in {window} consecutive used frames (the longest run is {best}): \
             a window needs {window}"
        ),
    }
}

/// What a run carries from frame to frame.
#[derive(Default)]
struct RunState {
    summary: PipelineSummary,
    latest: BTreeMap<String, f32>,
    size: Option<[usize; 2]>,
    /// When each frame waiting in a batch was taken, oldest first.
    arrivals: std::collections::VecDeque<Instant>,
    /// When the first frame was pushed: untimed pushes are timed from it.
    first_push: Option<Instant>,
}

#[cfg(test)]
mod tests {
    use super::why_no_predictions;
    use crate::perception::tracks::{Detection, Tracks};

    fn seen(frames: &[usize]) -> Tracks {
        let mut t = Tracks::default();
        for &f in frames {
            t.frames.entry(f).or_default().push(Detection {
                track: "7".into(),
                bbox: [0.0, 0.0, 10.0, 20.0],
                score: 1.0,
            });
        }
        t
    }

    #[test]
    fn no_prediction_is_explained() {
        let all: Vec<usize> = (1..=40).collect();
        let why = why_no_predictions(&seen(&all), 40, 1_000_000, 16);
        assert!(
            why.contains("PipelineOptions::stride 1000000") && why.contains("1 of the 40"),
            "{why}"
        );
        let late: Vec<usize> = (100..140).collect();
        let why = why_no_predictions(&seen(&late), 40, 1, 16);
        assert!(
            why.contains("100..=139") && why.contains("40 frames"),
            "{why}"
        );
        let gappy: Vec<usize> = (1..=40).filter(|f| f % 10 != 0).collect();
        let why = why_no_predictions(&seen(&gappy), 40, 1, 16);
        assert!(why.contains("longest run is 9"), "{why}");
        let why = why_no_predictions(&Tracks::default(), 40, 1, 16);
        assert!(why.contains("no pedestrian"), "{why}");
    }
}
