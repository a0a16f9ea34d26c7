//! The streaming predictor: frames and their tracked boxes in, a crossing
//! probability per track and frame out. Each track keeps its last T
//! observations (boxes, and one crop per visual stream); at every frame all
//! tracks with a full window go through the model together.
//!
//! Per frame there is one queue submission for the model (tracks beyond
//! `max_tracks` take another per `max_tracks`) and, for models with visual
//! streams, one before it that uploads the frame once and cuts every
//! pedestrian's crops of every visual stream in one `crop_resize` dispatch
//! per crop size. A window is T samples `1/fps` of the model apart, ending
//! at the newest frame, blended from the frames the track was seen in
//! (`resample`); a track unseen for longer than `max_gap` starts its
//! window again, and a track that is not in the current frame is dropped.

use std::collections::{BTreeMap, VecDeque};

use crate::config::{CameraSource, Feature, Stream, VisualInput};
use crate::data::context::FrameContext;
use crate::data::features::FeatureSpec;
use crate::data::sequences::Window;
use crate::error::{Error, Result};
use crate::graph::Graph;
use crate::io::tensor::Tensor;
use crate::media::frames::Frame;
use crate::model::Model;
use crate::ops::{CropResize, CROP_ROW};
use crate::perception::crops::crop_row;
use crate::perception::tracks::Detection;
use crate::runtime::backend::{Backend, Plan};
use crate::runtime::resample::{place, Sample};
use crate::runtime::session::Session;

/// One probability of one track at one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackProbability {
    /// 1-based frame of the source.
    pub frame: usize,
    /// The track's id.
    pub track: String,
    /// p(crossing).
    pub probability: f32,
}

/// p(crossing) at or above which a pedestrian is said to cross.
pub const CROSSING_THRESHOLD: f32 = 0.5;

/// Whether `p` says "will cross".
pub fn crosses(p: f32) -> bool {
    p >= CROSSING_THRESHOLD
}

/// `p` with `decimals` digits, never rounded across the threshold (0.4996
/// is "0.49", not "0.50"), so a number shown agrees with the verdict drawn
/// or printed beside it.
pub fn probability_text(p: f32, decimals: usize) -> String {
    let s = format!("{p:.decimals$}");
    match s.parse::<f32>() {
        Ok(shown) if crosses(shown) != crosses(p) => {
            let below = CROSSING_THRESHOLD - 10f32.powi(-(decimals as i32));
            format!("{below:.decimals$}")
        }
        _ => s,
    }
}

/// A visual stream's input: which crop, at which size.
#[derive(Clone, Debug)]
struct VisualSpec {
    stream: String,
    input: VisualInput,
    size: usize,
}

/// One observation of a track: what one frame showed of it.
struct Observation {
    /// Seconds (the frame's time).
    time: f64,
    /// The push it came from: crops and slices made from it are known by it.
    step: usize,
    bbox: [f64; 4],
    /// The `pose` vector (zeros where none was given).
    pose: [f32; 36],
    /// What the camera made of its scene and orientation.
    context: FrameContext,
    /// The ego vehicle's action code.
    ego: u8,
    /// One `[S, S, 3]` crop per visual stream.
    crops: Vec<Vec<f32>>,
}

struct TrackState {
    /// Oldest first, reaching back just past the window's first sample.
    seen: VecDeque<Observation>,
    /// Per cached factorised stream: slice vectors `[d]` by the steps of
    /// the kt observations whose crops made them.
    slices: Vec<Vec<(Vec<usize>, Vec<f32>)>>,
}

impl TrackState {
    fn times(&self) -> Vec<f64> {
        self.seen.iter().map(|o| o.time).collect()
    }
}

/// A factorised ViViT stream whose spatial half runs once per slice.
struct SliceSpec {
    /// Index into `visual` of the crops it reads.
    visual: usize,
    kt: usize,
    d: usize,
    /// The main graph's input `{prefix}{name}.slices`.
    input: String,
    clip: crate::ops::ValueId,
    out: crate::ops::ValueId,
}

struct SlicePlan {
    plan: Box<dyn Plan>,
    specs: Vec<SliceSpec>,
}

/// The crop plan of one frame size: one `crop_resize` op per crop size.
struct CropPlan {
    width: usize,
    height: usize,
    plan: Box<dyn Plan>,
    frames: usize,
    /// (size, table value, output value, rows) per distinct size.
    ops: Vec<(usize, usize, usize, usize)>,
}

/// How the predictor fills what a camera does not give.
#[derive(Clone, Copy, Debug)]
pub struct StreamOptions {
    /// Tracks per model submission (the plan's batch).
    pub max_tracks: usize,
    /// The ego vehicle's action code for the `speed` feature (0 stopped ..
    /// 4 accelerating), used for every frame that does not give its own
    /// ([`Observations::ego_action`]): a camera alone does not know it.
    pub ego_action: u8,
    /// Run each time slice of a factorised ViViT stream through its spatial
    /// encoder once, when its last frame arrives, and keep the result; off:
    /// every window is recomputed whole.
    pub cache_slices: bool,
    /// Seconds a track may go unseen between two frames it is in before
    /// its window starts again: a longer gap is not bridged by
    /// interpolation (docs/STREAMING.md, "Windows").
    pub max_gap: f64,
}

impl Default for StreamOptions {
    /// `vitped predict`'s: 32 tracks per submission, a stopped vehicle,
    /// slices cached, gaps up to 0.4 s bridged.
    fn default() -> Self {
        StreamOptions {
            max_tracks: 32,
            ego_action: 0,
            cache_slices: true,
            max_gap: 0.4,
        }
    }
}

/// What the camera gave about each detection of a frame beyond its box, in
/// detection order.
#[derive(Clone, Copy, Debug, Default)]
pub struct Observations<'a> {
    /// Each detection's `pose` vector (`perception::pose::pose_feature`); without
    /// them a model's `pose` feature is zeros.
    pub poses: Option<&'a [[f32; 36]]>,
    /// Each detection's orientation and the frame's detected scene
    /// (`perception::scene`): required by a model that reads `orientation`,
    /// `stop_sign` or `traffic_light`.
    pub context: Option<&'a [FrameContext]>,
    /// The ego vehicle's action at this frame (the vehicle's own bus knows
    /// it), in [`StreamOptions::ego_action`]'s codes; `None`: that option's.
    pub ego_action: Option<u8>,
}

/// The inputs of every window run so far (for `--save-inputs`).
#[derive(Default)]
pub struct SavedInputs {
    /// Inputs by stream name, every window concatenated.
    pub inputs: BTreeMap<String, Vec<f32>>,
    /// Each input's shape without the sample axis.
    pub shapes: BTreeMap<String, Vec<usize>>,
    /// Each window's frame.
    pub frames: Vec<usize>,
    /// Each window's track.
    pub tracks: Vec<String>,
}

/// Frames and detections in, per-track probabilities out (module docs).
pub struct StreamingPredictor {
    window: usize,
    specs: Vec<FeatureSpec>,
    visual: Vec<VisualSpec>,
    /// Model sessions by batch bucket (`bucket`), planned on first use.
    sessions: BTreeMap<usize, Session>,
    /// The model (its tensors shared), for the graphs of a CPU batch's parts.
    model: Model,
    /// Factorised streams read their cached slices as inputs.
    cached: bool,
    backend: Backend,
    /// Crop plans by rows bucket, for the current frame size.
    crop_plans: BTreeMap<usize, CropPlan>,
    tracks: BTreeMap<String, TrackState>,
    opts: StreamOptions,
    saved: Option<SavedInputs>,
    /// Frames pushed so far.
    step: usize,
    /// The rate the model was trained at: a window's samples are `1/fps` apart.
    fps: f64,
    /// The last pushed frame's time.
    last_time: Option<f64>,
    /// Slice plans by rows bucket, planned on first use.
    slices: BTreeMap<usize, SlicePlan>,
    slice_graphs: BTreeMap<usize, Graph>,
    /// Cached factorised streams: (visual index, kt, d, input name), the
    /// same for every bucket.
    slice_meta: Vec<(usize, usize, usize, String)>,
    /// The main graph's inputs (frames of factorised streams are not among
    /// them when slices are cached).
    input_names: Vec<String>,
    /// Queue submissions so far (crops, slices, model).
    submissions: usize,
    /// The first feature read that the camera makes beyond boxes and poses.
    camera_context: Option<Feature>,
}

impl StreamingPredictor {
    /// A predictor for `model` on `backend`. Ensembles must agree on `frames`.
    pub fn new(model: &Model, backend: &Backend, opts: StreamOptions) -> Result<Self> {
        let members = model.config.members();
        let (window, fps) = (members[0].frames, members[0].fps);
        check_stream(model, &opts)?;
        let (specs, visual) = stream_specs(members)?;
        let batch = crate::io::limits::at_most(
            opts.max_tracks,
            crate::io::limits::MAX_BATCH,
            "StreamOptions::max_tracks",
        )
        .map_err(|m| Error::field("StreamOptions::max_tracks", m))?;
        let cached = opts.cache_slices && model.has_factorised_streams();
        // The largest plans first: the batch halves until they fit the
        // device, and a model it cannot hold at all fails here.
        let (batch, (first, first_slices)) = fit_batch(batch, |b| {
            let s = session(model, cached, backend, b)?;
            let sp = match model.slice_graph(b)? {
                Some(sg) if cached => Some((sg.clone(), slice_plan(&sg, &visual, b, backend)?)),
                _ => None,
            };
            Ok((s, sp))
        })?;
        let mut slice_graphs = BTreeMap::new();
        let mut slices = BTreeMap::new();
        let mut slice_meta = Vec::new();
        if let Some((sg, sp)) = first_slices {
            slice_meta = sp
                .specs
                .iter()
                .map(|s| (s.visual, s.kt, s.d, s.input.clone()))
                .collect();
            for b in buckets(batch).into_iter().filter(|&b| b != batch) {
                slice_graphs.insert(b, model.slice_graph(b)?.expect("factorised streams"));
            }
            slice_graphs.insert(batch, sg);
            slices.insert(batch, sp);
        }
        let opts = StreamOptions {
            max_tracks: batch,
            ..opts
        };
        let input_names = first.input_names();
        let sessions = BTreeMap::from([(batch, first)]);
        Ok(StreamingPredictor {
            window,
            specs,
            visual,
            sessions,
            model: model.clone(),
            cached,
            backend: backend.clone(),
            crop_plans: BTreeMap::new(),
            tracks: BTreeMap::new(),
            opts,
            saved: None,
            step: 0,
            fps,
            last_time: None,
            slices,
            slice_graphs,
            slice_meta,
            input_names,
            submissions: 0,
            camera_context: model
                .config
                .nonvisual_features()
                .into_iter()
                .find(|f| f.is_context() && f.camera_source() != CameraSource::Annotation),
        })
    }

    /// The same model and options planned on `backend`, its windows empty
    /// (a GPU lost mid-run: every track's window starts again there).
    ///
    /// # Errors
    /// As [`StreamingPredictor::new`].
    /// Inputs saved so far move to it.
    pub fn replanned(&mut self, backend: &Backend) -> Result<StreamingPredictor> {
        let mut p = StreamingPredictor::new(&self.model, backend, self.opts)?;
        p.saved = self.saved.take();
        Ok(p)
    }

    /// Forgets every track's window and the time (a new video, a camera
    /// that reconnected); the plans stay.
    pub fn reset(&mut self) {
        self.tracks.clear();
        self.step = 0;
        self.last_time = None;
    }

    /// Tracks whose window is held (a track leaves when it is not seen
    /// for longer than a window bridges).
    pub fn tracks_held(&self) -> usize {
        self.tracks.len()
    }

    /// Model sessions planned (one per batch bucket at most).
    pub fn sessions(&self) -> usize {
        self.sessions.len()
    }

    /// Queue submissions so far: per frame one for the crops (visual models),
    /// one for new slices (cached factorised streams) and one for the model,
    /// each per `max_tracks` tracks.
    pub fn submissions(&self) -> usize {
        self.submissions
    }

    /// Tracks per model submission: `max_tracks`, or less where the device
    /// holds no plan that large (the batch halves until it fits).
    pub fn max_tracks(&self) -> usize {
        self.opts.max_tracks
    }

    /// Plans every batch size now (the model's, the cached slices' and, for
    /// `[height, width]` frames, the crops'), where they would otherwise be
    /// planned when first needed: no frame then waits for planning (a live
    /// camera's first frames, a crowd's first larger batch).
    ///
    /// # Errors
    /// A plan the device cannot hold.
    pub fn prepare(&mut self, size: [usize; 2]) -> Result<()> {
        for b in buckets(self.opts.max_tracks) {
            if !self.sessions.contains_key(&b) {
                let s = session(&self.model, self.cached, &self.backend, b)?;
                self.sessions.insert(b, s);
            }
            if let (false, Some(sg)) = (self.slices.contains_key(&b), self.slice_graphs.get(&b)) {
                let plan = slice_plan(sg, &self.visual, b, &self.backend)?;
                self.slices.insert(b, plan);
            }
            if !self.visual.is_empty() {
                self.crop_plan_for(size, b)?;
            }
        }
        Ok(())
    }

    /// Frames per window (the model's `frames`).
    pub fn window(&self) -> usize {
        self.window
    }

    /// Keeps every window's inputs, for [`StreamingPredictor::take_saved`].
    pub fn save_inputs(&mut self) {
        self.saved = Some(SavedInputs::default());
    }

    /// The inputs kept since `save_inputs`.
    pub fn take_saved(&mut self) -> Option<SavedInputs> {
        self.saved.take()
    }

    fn crop_plan(&mut self, frame: &Frame, rows: usize) -> Result<&mut CropPlan> {
        self.crop_plan_for([frame.height, frame.width], rows)
    }

    /// The crop plan for `rows` boxes of `[height, width]` frames (those of
    /// another size go).
    fn crop_plan_for(&mut self, [height, width]: [usize; 2], rows: usize) -> Result<&mut CropPlan> {
        if self
            .crop_plans
            .values()
            .any(|p| p.width != width || p.height != height)
        {
            self.crop_plans.clear();
        }
        if !self.crop_plans.contains_key(&rows) {
            let mut g = Graph::default();
            let frames = g.input("frame", vec![1, height, width, 3]);
            let mut sizes: Vec<usize> = self.visual.iter().map(|v| v.size).collect();
            sizes.sort();
            sizes.dedup();
            let mut ops = Vec::new();
            let mut reads = Vec::new();
            for s in sizes {
                let n = rows * self.visual.iter().filter(|v| v.size == s).count();
                let table = g.input(&format!("table{s}"), vec![n, CROP_ROW]);
                let y = g.temp(format!("crops{s}"), vec![n, s, s, 3]);
                g.push(CropResize {
                    frames,
                    table,
                    y,
                    frame_count: 1,
                    height,
                    width,
                    crops: n,
                    size: s,
                })?;
                ops.push((s, table, y, n));
                reads.push(y);
            }
            let plan = self.backend.plan(&g, &reads)?;
            let p = CropPlan {
                width,
                height,
                plan,
                frames,
                ops,
            };
            self.crop_plans.insert(rows, p);
        }
        Ok(self.crop_plans.get_mut(&rows).expect("made above"))
    }

    /// Every visual stream's crop of every detection (in detection order), or
    /// nothing for models without visual streams.
    fn cut(&mut self, frame: &Frame, dets: &[Detection]) -> Result<Vec<Vec<Vec<f32>>>> {
        if self.visual.is_empty() {
            return Ok(Vec::new());
        }
        let visual = self.visual.clone();
        let mut out: Vec<Vec<Vec<f32>>> = vec![Vec::with_capacity(visual.len()); dets.len()];
        let per_run = self.opts.max_tracks;
        self.submissions += dets.len().div_ceil(per_run);
        let pixels = frame.to_f32();
        for (ci, chunk) in dets.chunks(per_run).enumerate() {
            let rows = bucket(chunk.len(), per_run);
            let plan = self.crop_plan(frame, rows)?;
            plan.plan.write_input(plan.frames, &pixels)?;
            for &(s, table, _, n) in &plan.ops {
                let mut rows = vec![0f32; n * CROP_ROW];
                let mut r = 0;
                for v in visual.iter().filter(|v| v.size == s) {
                    for (i, d) in chunk.iter().enumerate() {
                        // The global context is the frame's, not the box's: cut
                        // once (row 0 of the first run) and shared by every track.
                        let shared = v.input == VisualInput::GlobalContext && (ci > 0 || i > 0);
                        if !shared {
                            let row = crop_row(v.input, d.bbox, 0, frame.width, frame.height, s);
                            rows[r * CROP_ROW..(r + 1) * CROP_ROW].copy_from_slice(&row.encode());
                        }
                        r += 1;
                    }
                }
                plan.plan.write_input(table, &rows)?;
            }
            plan.plan.run()?;
            let base = ci * per_run;
            for v in &visual {
                let &(s, _, y, _) = plan
                    .ops
                    .iter()
                    .find(|o| o.0 == v.size)
                    .expect("a plan per size");
                let all = plan.plan.read(y)?;
                let k = visual
                    .iter()
                    .filter(|o| o.size == s)
                    .position(|o| o.stream == v.stream)
                    .unwrap_or(0);
                let per = s * s * 3;
                for i in 0..chunk.len() {
                    let c = if v.input == VisualInput::GlobalContext {
                        if ci > 0 {
                            out[0][out[base + i].len()].clone()
                        } else {
                            all[k * chunk.len() * per..][..per].to_vec()
                        }
                    } else {
                        let at = (k * chunk.len() + i) * per;
                        all[at..at + per].to_vec()
                    };
                    out[base + i].push(c);
                }
            }
        }
        Ok(out)
    }

    /// Takes the next frame and its detections; returns a probability for
    /// every track whose window is full at this frame. A frame's `time`
    /// places it (without one, frames are `1/fps` of the model apart, in
    /// push order); `frame.index` is reported, so a caller may skip frames
    /// of the source.
    pub fn push(&mut self, frame: &Frame, dets: &[Detection]) -> Result<Vec<TrackProbability>> {
        self.push_posed(frame, dets, None)
    }

    /// [`StreamingPredictor::push`] with each detection's `pose` vector
    /// (`perception::pose::pose_feature`), in detection order; without them a
    /// model's `pose` feature is zeros.
    ///
    /// # Errors
    /// As `push`, and [`Error::Input`] when `poses` and `dets` differ in length.
    pub fn push_posed(
        &mut self,
        frame: &Frame,
        dets: &[Detection],
        poses: Option<&[[f32; 36]]>,
    ) -> Result<Vec<TrackProbability>> {
        let obs = Observations {
            poses,
            ..Observations::default()
        };
        self.push_observed(frame, dets, obs)
    }

    /// [`StreamingPredictor::push`] with what the camera made of each
    /// detection ([`Observations`]).
    ///
    /// # Errors
    /// As `push`; [`Error::Input`] when a list and `dets` differ in length,
    /// when the model reads a feature made from the scene or orientation
    /// and `obs.context` is missing, or when the frame's time is not after
    /// the last frame's.
    pub fn push_observed(
        &mut self,
        frame: &Frame,
        dets: &[Detection],
        obs: Observations,
    ) -> Result<Vec<TrackProbability>> {
        self.check_observations(frame, dets, &obs)?;
        let now = self.clock(frame)?;
        let crops = self.cut(frame, dets)?;
        self.observe(dets, crops, obs, now);
        let full: Vec<(String, Vec<Sample>)> = dets
            .iter()
            .filter_map(|d| {
                let times = self.tracks[&d.track].times();
                place(&times, now, self.window, self.fps).map(|s| (d.track.clone(), s))
            })
            .collect();
        self.run_slices(dets, now, &full)?;
        if full.is_empty() {
            return Ok(Vec::new());
        }
        let inputs = self.inputs(&full);
        self.submissions += full.len().div_ceil(self.opts.max_tracks);
        let b = bucket(full.len(), self.opts.max_tracks);
        if !self.sessions.contains_key(&b) {
            let s = session(&self.model, self.cached, &self.backend, b)?;
            self.sessions.insert(b, s);
        }
        let session = self.sessions.get_mut(&b).expect("planned above");
        let probs = session.predict(&inputs).map_err(|e| match e {
            Error::Sample { sample, reason } => Error::Sample {
                sample,
                reason: format!(
                    "track `{}` at frame {}: {reason}",
                    full[sample].0, frame.index
                ),
            },
            e => e,
        })?;
        self.keep_saved(&inputs, frame.index, &full);
        Ok(full
            .into_iter()
            .zip(probs.probability)
            .map(|((track, _), probability)| TrackProbability {
                frame: frame.index,
                track,
                probability,
            })
            .collect())
    }

    /// The frame's time: its own, or `1/fps` after the last untimed one;
    /// times must grow from frame to frame.
    fn clock(&mut self, frame: &Frame) -> Result<f64> {
        let now = frame.time.unwrap_or(self.step as f64 / self.fps);
        if !now.is_finite() || self.last_time.is_some_and(|t| now <= t) {
            return Err(Error::input(
                "time",
                format!(
                    "frame {} is at {now} s, not after the last frame's {} s: a stream's times \
                     must grow",
                    frame.index,
                    self.last_time.unwrap_or(0.0)
                ),
            ));
        }
        self.last_time = Some(now);
        Ok(now)
    }

    fn check_observations(
        &self,
        frame: &Frame,
        dets: &[Detection],
        obs: &Observations,
    ) -> Result<()> {
        if let Some(e) = obs.ego_action.filter(|&e| e > 4) {
            return Err(Error::input(
                "ego_action",
                format!(
                    "{e} at frame {} is no action code (0 stopped .. 4 accelerating)",
                    frame.index
                ),
            ));
        }
        let lens = [
            ("poses", obs.poses.map(<[_]>::len)),
            ("context", obs.context.map(<[_]>::len)),
        ];
        for (name, len) in lens {
            if let Some(n) = len.filter(|&n| n != dets.len()) {
                return Err(Error::input(
                    name,
                    format!(
                        "{n} entries for {} boxes at frame {}",
                        dets.len(),
                        frame.index
                    ),
                ));
            }
        }
        match self.camera_context {
            Some(f) if obs.context.is_none() => Err(Error::input(
                "context",
                format!(
                    "the model reads `{}`, made from the camera's scene and keypoints: push each \
                     detection's context (runtime::pipeline::Pipeline does, with a detector and a \
                     pose estimator)",
                    f.name()
                ),
            )),
            _ => Ok(()),
        }
    }

    /// Adds this frame's observation of every detected track, starting a
    /// track's window again after a gap longer than `max_gap`, forgets the
    /// tracks not seen, and lets go of what no window reaches any more.
    fn observe(
        &mut self,
        dets: &[Detection],
        crops: Vec<Vec<Vec<f32>>>,
        obs: Observations,
        now: f64,
    ) {
        let cached = self.slice_meta.len();
        self.step += 1;
        let step = self.step;
        let span = (self.window - 1) as f64 / self.fps;
        let (max_gap, snap) = (self.opts.max_gap, 1e-3 / self.fps);
        self.tracks
            .retain(|id, _| dets.iter().any(|d| &d.track == id));
        let mut crops = crops.into_iter();
        for (i, d) in dets.iter().enumerate() {
            let st = self
                .tracks
                .entry(d.track.clone())
                .or_insert_with(|| TrackState {
                    seen: VecDeque::new(),
                    slices: vec![Vec::new(); cached],
                });
            if st.seen.back().is_some_and(|o| now - o.time > max_gap) {
                st.seen.clear();
            }
            st.seen.push_back(Observation {
                time: now,
                step,
                bbox: d.bbox,
                pose: obs.poses.map_or([0.0; 36], |p| p[i]),
                context: obs.context.map_or_else(FrameContext::default, |c| c[i]),
                ego: obs.ego_action.unwrap_or(self.opts.ego_action),
                crops: crops.next().unwrap_or_default(),
            });
            // The second oldest reaching the first sample: the oldest is not needed.
            while st.seen.len() > 1 && st.seen[1].time <= now - span + snap {
                st.seen.pop_front();
            }
            let oldest = st.seen[0].step;
            for q in &mut st.slices {
                q.retain(|(steps, _)| steps[0] >= oldest);
            }
        }
    }

    /// `save_inputs`: this run's inputs as the model file declares them
    /// (every visual stream's crops, never the cached slices that stand in
    /// for them), frame and tracks, kept.
    fn keep_saved(
        &mut self,
        inputs: &BTreeMap<String, Tensor>,
        frame: usize,
        full: &[(String, Vec<Sample>)],
    ) {
        if self.saved.is_none() {
            return;
        }
        let slices: Vec<&String> = self.slice_meta.iter().map(|m| &m.3).collect();
        let mut keep: Vec<(String, Tensor)> = inputs
            .iter()
            .filter(|(k, _)| !slices.contains(k))
            .map(|(k, t)| (k.clone(), t.clone()))
            .collect();
        for (k, v) in self.visual.iter().enumerate() {
            if !inputs.contains_key(&v.stream) {
                keep.push((v.stream.clone(), self.crops_of(full, k, v.size)));
            }
        }
        let s = self.saved.as_mut().expect("checked above");
        for (k, t) in keep {
            s.inputs
                .entry(k.clone())
                .or_default()
                .extend_from_slice(&t.data);
            s.shapes.insert(k, t.shape[1..].to_vec());
        }
        s.frames.extend(std::iter::repeat_n(frame, full.len()));
        s.tracks.extend(full.iter().map(|t| t.0.clone()));
    }

    /// Visual stream `k`'s window of crops for each of `full` (each sample's
    /// nearest observation's): `[N, T, size, size, 3]`.
    fn crops_of(&self, full: &[(String, Vec<Sample>)], k: usize, size: usize) -> Tensor {
        let mut data = Vec::with_capacity(full.len() * self.window * size * size * 3);
        for (id, samples) in full {
            let seen = &self.tracks[id].seen;
            for s in samples {
                data.extend_from_slice(&seen[s.nearest()].crops[k]);
            }
        }
        Tensor::new(vec![full.len(), self.window, size, size, 3], data)
    }

    /// The slices each cached stream needs and has not made yet: the newest
    /// (the kt samples ending now) of every track that reaches back that
    /// far, and every slice of the full tracks' windows.
    fn slices_needed(
        &self,
        si: usize,
        dets: &[Detection],
        now: f64,
        full: &[(String, Vec<Sample>)],
    ) -> Vec<SliceWork> {
        let (vi, kt, _, _) = self.slice_meta[si];
        let global = self.visual[vi].input == VisualInput::GlobalContext;
        let mut work: Vec<SliceWork> = Vec::new();
        let mut want = |id: &String, samples: &[Sample]| {
            let st = &self.tracks[id];
            let steps: Vec<usize> = samples.iter().map(|s| st.seen[s.nearest()].step).collect();
            if st.slices[si].iter().any(|(k, _)| *k == steps) {
                return;
            }
            // Every track's global-context slice of the same frames is one.
            match work
                .iter_mut()
                .find(|w| (w.tracks[0] == *id || global) && w.steps == steps)
            {
                Some(w) if !w.tracks.contains(id) => w.tracks.push(id.clone()),
                Some(_) => {}
                None => work.push(SliceWork {
                    steps,
                    tracks: vec![id.clone()],
                }),
            }
        };
        for d in dets {
            let times = self.tracks[&d.track].times();
            if let Some(s) = place(&times, now, kt, self.fps) {
                want(&d.track, &s);
            }
        }
        for (id, samples) in full {
            for slice in samples.chunks(kt) {
                want(id, slice);
            }
        }
        work
    }

    /// Runs every needed slice through its cached stream's spatial encoder
    /// (`max_tracks` slices per submission) and keeps the results.
    fn run_slices(
        &mut self,
        dets: &[Detection],
        now: f64,
        full: &[(String, Vec<Sample>)],
    ) -> Result<()> {
        let m = self.opts.max_tracks;
        for si in 0..self.slice_meta.len() {
            let (vi, kt, d, _) = self.slice_meta[si].clone();
            let work = self.slices_needed(si, dets, now, full);
            let size = self.visual[vi].size;
            let per_clip = kt * size * size * 3;
            for chunk in work.chunks(m) {
                let rows = bucket(chunk.len(), m);
                if !self.slices.contains_key(&rows) {
                    let sg = &self.slice_graphs[&rows];
                    let plan = slice_plan(sg, &self.visual, rows, &self.backend)?;
                    self.slices.insert(rows, plan);
                }
                let sp = self.slices.get_mut(&rows).expect("planned above");
                let spec = &sp.specs[si];
                let mut clip = vec![0f32; rows * per_clip];
                for (i, w) in chunk.iter().enumerate() {
                    let seen = &self.tracks[&w.tracks[0]].seen;
                    for (j, step) in w.steps.iter().enumerate() {
                        let o = seen.iter().find(|o| o.step == *step).expect("a kept step");
                        let at = i * per_clip + j * size * size * 3;
                        clip[at..at + o.crops[vi].len()].copy_from_slice(&o.crops[vi]);
                    }
                }
                sp.plan.write_input(spec.clip, &clip)?;
                sp.plan.run()?;
                self.submissions += 1;
                let out = sp.plan.read(spec.out)?.to_vec();
                for (i, w) in chunk.iter().enumerate() {
                    for id in &w.tracks {
                        let q = &mut self.tracks.get_mut(id).expect("a tracked id").slices[si];
                        q.push((w.steps.clone(), out[i * d..(i + 1) * d].to_vec()));
                    }
                }
            }
        }
        Ok(())
    }

    /// The window of one full track: its samples blended from the
    /// observations around them (boxes and seen keypoints linearly, the
    /// scene and orientation from the nearest).
    fn window_of(&self, id: &str, samples: &[Sample]) -> Window {
        let seen = &self.tracks[id].seen;
        let blend = |s: &Sample, a: f32, b: f32| s.blend(a as f64, b as f64) as f32;
        let boxes = samples
            .iter()
            .map(|s| {
                let (a, b) = (seen[s.before].bbox, seen[s.after].bbox);
                std::array::from_fn(|k| s.blend(a[k], b[k]) as f32)
            })
            .collect();
        let poses = samples
            .iter()
            .map(|s| {
                let (a, b) = (&seen[s.before].pose, &seen[s.after].pose);
                let near = &seen[s.nearest()].pose;
                let mut p = [0f32; 36];
                for j in 0..18 {
                    // A keypoint missing on either side is not blended with (0, 0).
                    let both = a[2 * j..2 * j + 2] != [0.0; 2] && b[2 * j..2 * j + 2] != [0.0; 2];
                    for c in [2 * j, 2 * j + 1] {
                        p[c] = if both { blend(s, a[c], b[c]) } else { near[c] };
                    }
                }
                p
            })
            .collect();
        Window {
            video: String::new(),
            pedestrian: id.to_string(),
            start_frame: 0,
            label: 0,
            boxes,
            actions: samples.iter().map(|s| seen[s.nearest()].ego).collect(),
            context: samples.iter().map(|s| seen[s.nearest()].context).collect(),
            poses,
        }
    }

    /// The model inputs of the given full tracks, keyed by stream name.
    fn inputs(&self, full: &[(String, Vec<Sample>)]) -> BTreeMap<String, Tensor> {
        let mut out = BTreeMap::new();
        let windows: Vec<Window> = full.iter().map(|(id, s)| self.window_of(id, s)).collect();
        for s in &self.specs {
            // Every window carries a context per observation, so `stack` cannot fail.
            let t = s.stack(&windows).expect("a context per observation");
            out.insert(s.stream.clone(), t);
        }
        for (si, (_, kt, d, input)) in self.slice_meta.iter().enumerate() {
            let nt = self.window / kt;
            let mut data = Vec::with_capacity(full.len() * nt * d);
            for (id, samples) in full {
                let st = &self.tracks[id];
                for slice in samples.chunks(*kt) {
                    let steps: Vec<usize> =
                        slice.iter().map(|s| st.seen[s.nearest()].step).collect();
                    let (_, v) = st.slices[si]
                        .iter()
                        .find(|(k, _)| *k == steps)
                        .expect("run_slices made every slice of a full window");
                    data.extend_from_slice(v);
                }
            }
            out.insert(input.clone(), Tensor::new(vec![full.len(), nt, *d], data));
        }
        for (k, v) in self.visual.iter().enumerate() {
            if self.input_names.contains(&v.stream) {
                out.insert(v.stream.clone(), self.crops_of(full, k, v.size));
            }
        }
        out
    }
}

/// One slice to make: the steps of its kt crops, and the tracks it is for
/// (several only for a global-context stream, whose crops are the frame's).
struct SliceWork {
    steps: Vec<usize>,
    tracks: Vec<String>,
}

/// The largest batch up to `max` that `plan` can make, halving it while
/// the plan does not fit the device ([`Error::Capacity`]); any other error
/// ends the search. At one track it fails with the CPU backend as the hint.
pub(crate) fn fit_batch<T>(
    max: usize,
    mut plan: impl FnMut(usize) -> Result<T>,
) -> Result<(usize, T)> {
    let mut b = max;
    loop {
        match plan(b) {
            Ok(t) => return Ok((b, t)),
            Err(Error::Capacity { .. }) if b > 1 => b /= 2,
            Err(Error::Capacity {
                what,
                needs_mib,
                limit,
                limit_mib,
                ..
            }) => {
                return Err(Error::Capacity {
                    what,
                    needs_mib,
                    limit,
                    limit_mib,
                    hint: "even one track per submission does not fit: run the CPU backend \
                           (`Backend::cpu`)"
                        .into(),
                })
            }
            Err(e) => return Err(e),
        }
    }
}

/// Plans for a few batch sizes, so that a frame with few tracks does not pay
/// for `max_tracks`: powers of two below `max`, and `max`.
fn buckets(max: usize) -> Vec<usize> {
    let mut v: Vec<usize> = (0..)
        .map(|i| 1usize << i)
        .take_while(|&b| b < max)
        .collect();
    v.push(max);
    v
}

/// What one stream of windows needs: ensemble members that agree on
/// `frames` and `fps`, a positive `max_gap` and at least one track.
fn check_stream(model: &Model, opts: &StreamOptions) -> Result<()> {
    let members = model.config.members();
    let (window, fps) = (members[0].frames, members[0].fps);
    if members.iter().any(|m| m.frames != window || m.fps != fps) {
        return Err(Error::Unsupported(
            "ensemble members with different `frames` or `fps` cannot share one stream of windows"
                .into(),
        ));
    }
    if !(opts.max_gap.is_finite() && opts.max_gap > 0.0) {
        return Err(Error::field(
            "StreamOptions::max_gap",
            format!("must be a positive number of seconds, not {}", opts.max_gap),
        ));
    }
    if opts.max_tracks == 0 {
        return Err(Error::field(
            "StreamOptions::max_tracks",
            "must be at least 1",
        ));
    }
    Ok(())
}

/// The smallest bucket that holds `n` (`max` beyond it: the work is split).
fn bucket(n: usize, max: usize) -> usize {
    buckets(max).into_iter().find(|&b| b >= n).unwrap_or(max)
}

/// Which of a slice graph's inputs and outputs belong to which visual stream.
fn slice_specs(sg: &Graph, visual: &[VisualSpec], batch: usize) -> Result<Vec<SliceSpec>> {
    let mut specs = Vec::new();
    for (name, &out) in &sg.outputs {
        let Some(stream) = name.strip_suffix(".slices") else {
            continue;
        };
        // `members.{i}.{stream}` in ensembles, `{stream}` otherwise.
        let (prefix, stream_name) = match stream.strip_prefix("members.") {
            Some(rest) => match rest.split_once('.') {
                Some((i, n)) => (format!("members.{i}."), n.to_string()),
                None => continue,
            },
            None => (String::new(), stream.to_string()),
        };
        let clip_name = crate::model::streams::clip_input(&prefix, &stream_name);
        let Some(&(_, clip)) = sg.inputs.iter().find(|(n, _)| *n == clip_name) else {
            continue;
        };
        let vi = visual
            .iter()
            .position(|v| v.stream == stream_name)
            .ok_or_else(|| Error::Plan(format!("no visual stream `{stream_name}`")))?;
        specs.push(SliceSpec {
            visual: vi,
            kt: sg.values[clip].shape[1],
            d: sg.values[out].len() / batch,
            input: name.clone(),
            clip,
            out,
        });
    }
    Ok(specs)
}

/// The plan of a slice graph for `batch` rows.
/// The features of every non-visual stream and the crops of every visual
/// one, each stream once; models that read what frames do not give (JAAD's
/// annotations of the road, crossings, signs and what is carried) and
/// non-square crops are refused.
fn stream_specs(
    members: &[crate::config::ModelConfig],
) -> Result<(Vec<FeatureSpec>, Vec<VisualSpec>)> {
    let mut specs: Vec<FeatureSpec> = Vec::new();
    let mut visual: Vec<VisualSpec> = Vec::new();
    for m in members {
        for s in &m.streams {
            if let Stream::NonVisual(n) = s {
                let annotated = n
                    .features
                    .iter()
                    .find(|f| f.camera_source() == CameraSource::Annotation);
                if let Some(f) = annotated {
                    return Err(Error::Unsupported(format!(
                        "stream `{}` reads `{}`, which only a person annotating the scene knows \
                         (a camera gives boxes, poses, orientation, stop signs and traffic lights: \
                         docs/STREAMING.md): such models run on JAAD windows (`vitped eval`) only",
                        n.name,
                        f.name()
                    )));
                }
            }
            match s {
                Stream::NonVisual(n) if !specs.iter().any(|o| o.stream == n.name) => {
                    specs.push(FeatureSpec::of(n))
                }
                Stream::Vivit(v) if !visual.iter().any(|o| o.stream == v.name) => {
                    if v.image_size[0] != v.image_size[1] {
                        return Err(Error::Unsupported(format!(
                            "stream `{}`: crops are square (docs/FORMAT.md), its image_size is {:?}",
                            v.name, v.image_size
                        )));
                    }
                    visual.push(VisualSpec {
                        stream: v.name.clone(),
                        input: v.input,
                        size: v.image_size[0],
                    })
                }
                _ => {}
            }
        }
    }
    Ok((specs, visual))
}

/// The model's session for `batch` windows, its graph reading cached
/// slices where `cached` (a CPU batch cut per thread, as `Session::new`).
fn session(model: &Model, cached: bool, backend: &Backend, batch: usize) -> Result<Session> {
    let graph_for = |b| {
        if cached {
            model.graph_from_slices(b)
        } else {
            model.graph(b)
        }
    };
    Session::from_builder(graph_for, backend, batch, &[])
}

fn slice_plan(
    sg: &Graph,
    visual: &[VisualSpec],
    batch: usize,
    backend: &Backend,
) -> Result<SlicePlan> {
    let specs = slice_specs(sg, visual, batch)?;
    let reads: Vec<_> = specs.iter().map(|s| s.out).collect();
    let plan = backend.plan(sg, &reads)?;
    Ok(SlicePlan { plan, specs })
}

#[cfg(test)]
mod tests {
    use super::{crosses, probability_text};

    #[test]
    fn the_batch_halves_until_the_plan_fits() {
        use crate::error::Error;
        let too_big = |b: usize| Error::Capacity {
            what: format!("batch {b}"),
            needs_mib: b as u64 * 20,
            limit: "the test's limit".into(),
            limit_mib: 128,
            hint: "use a smaller batch".into(),
        };
        let mut tried = Vec::new();
        let (b, got) = super::fit_batch(32, |b| {
            tried.push(b);
            if b > 6 {
                Err(too_big(b))
            } else {
                Ok(b * 10)
            }
        })
        .unwrap();
        assert_eq!((b, got, tried), (4, 40, vec![32, 16, 8, 4]));
        let e = super::fit_batch(8, |b| -> crate::error::Result<()> { Err(too_big(b)) })
            .unwrap_err()
            .to_string();
        assert!(e.contains("`Backend::cpu`") && e.contains("batch 1"), "{e}");
        let other = super::fit_batch(8, |_| -> crate::error::Result<()> {
            Err(Error::Plan("x".into()))
        });
        assert!(matches!(other, Err(Error::Plan(_))));
    }

    #[test]
    fn the_number_shown_agrees_with_the_verdict() {
        for (p, two, three) in [
            (0.4976, "0.49", "0.498"),
            (0.4996, "0.49", "0.499"),
            (0.5, "0.50", "0.500"),
            (0.5004, "0.50", "0.500"),
            (0.12345, "0.12", "0.123"),
            (0.999, "1.00", "0.999"),
        ] {
            assert_eq!(probability_text(p, 2), two, "{p}");
            assert_eq!(probability_text(p, 3), three, "{p}");
            for d in [1, 2, 3] {
                let shown: f32 = probability_text(p, d).parse().unwrap();
                assert_eq!(crosses(shown), crosses(p), "{p} shown as {shown}");
            }
        }
    }
}
