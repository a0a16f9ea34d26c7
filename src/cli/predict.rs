//! `vitped predict`: frames and tracks in, a probability per track and frame
//! out, with overlay frames a person can check.

use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::outputs::{OutDir, RowFormat, VideoWriter};
use super::sinks::{Sinks, Wants};

use super::DeviceArgs;
use vitped::config::Feature;
use vitped::error::{Error, Result};
use vitped::io::tensor::Tensor;
use vitped::media::frames::FrameSource;
use vitped::media::live::LiveOptions;
use vitped::perception::pose::PoseEstimator;
use vitped::perception::tracker::TrackerOptions;
use vitped::perception::tracks::Tracks;
use vitped::runtime::backend::Backend;
use vitped::runtime::pipeline::{
    reads_pose, reads_scene, why_no_predictions, DeviceLoss, Pipeline, PipelineOptions, StageTimes,
    Tracking,
};
use vitped::runtime::stream::StreamOptions;

/// The ego vehicle's action, for models with a `speed` feature.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EgoAction {
    Stopped,
    MovingSlow,
    MovingFast,
    Decelerating,
    Accelerating,
}

/// What `predict` does when the GPU fails part way.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum OnDeviceLoss {
    /// End the run with the GPU's error, the rows before it written whole
    Fail,
    /// Plan every stage again on the CPU and go on: every track's window
    /// starts again, and each row after says `cpu` in a `backend` column
    Cpu,
}

/// Everything `vitped predict` is told.
#[derive(clap::Args, Clone, Debug)]
pub struct PredictArgs {
    /// A folder of frames (.jpg/.png): frame k is the k-th file in natural name order (frame_2 before frame_10)
    #[arg(long, conflicts_with = "video", required_unless_present = "video")]
    pub frames: Option<std::path::PathBuf>,
    /// A video file, decoded by the `ffmpeg` program, or a live source read as it comes: a stream URL (udp://, tcp://, rtp://, rtsp://, http://), - for standard input (MPEG-TS, MJPEG or y4m, probed), a camera (/dev/videoN) or a named pipe (docs/STREAMING.md, "Live sources")
    #[arg(long)]
    pub video: Option<std::path::PathBuf>,
    /// Read --video as a live camera: frames timed as they arrive, and the oldest waiting ones dropped (counted in OUT/run.json) when the pipeline falls behind. The default for live sources; a file is then sent at its own frame rate, as a camera would
    #[arg(long, conflicts_with = "no_realtime")]
    pub realtime: bool,
    /// A live source's reader waits for the pipeline instead of dropping frames, and frames are timed at the stream's rate (a recording piped in)
    #[arg(long)]
    pub no_realtime: bool,
    /// A live source that sends no frame for this many seconds ends the run, its outputs written whole
    #[arg(long, default_value_t = 5.0)]
    pub stall_timeout: f64,
    /// Tracks: MOTChallenge (.txt), CSV with a header naming frame, track and x1,y1,x2,y2 or left,top,width,height (docs/STREAMING.md), or JAAD annotations (.xml)
    #[arg(long, conflicts_with = "detections")]
    pub tracks: Option<std::path::PathBuf>,
    /// Detections instead of tracks (MOTChallenge `frame,-1,left,top,width,height,score`):
    /// tracked first by `vitped track`'s tracker with its defaults. With
    /// neither --tracks nor --detections, the detector finds the pedestrians
    /// (`vitped detect`) and the tracker links them; both are written to OUT
    #[arg(long)]
    pub detections: Option<std::path::PathBuf>,
    #[command(flatten)]
    pub detector: super::detect::DetectorArgs,
    /// The model; default: the shipped pixel model (weights/pixel-jaad_beh.safetensors, built into vitped: boxes, orientation from the pose estimator's keypoints, the detector's stop signs and traffic lights), the best shipped model that runs from pixels
    #[arg(long)]
    pub weights: Option<std::path::PathBuf>,
    /// Output folder (made if missing, tried for writing before the source is opened); one that holds files is refused unless --overwrite. Rows are written frame by frame: a run that ends anywhere leaves whole rows. With --format jsonl, - writes the frames' lines to standard output and no file
    #[arg(long)]
    pub out: std::path::PathBuf,
    /// Replace an earlier run's outputs in --out (predictions, summary, detections, tracks, overlay frames)
    #[arg(long)]
    pub overwrite: bool,
    /// Detect and predict on every Nth frame only (the others are drawn with no boxes): less work; windows still span the model's time, sampled from the frames used
    #[arg(long, default_value_t = 1)]
    pub stride: usize,
    /// The ego vehicle's action, for models with a `speed` feature (refused for a model that reads none); default: stopped
    #[arg(long, value_enum)]
    pub ego_action: Option<EgoAction>,
    /// When the GPU fails part way (lost, reset, past its timeout): end the run (the rows before are kept), or go on on the CPU backend, every track's window starting again and each later row marked (docs/DECISIONS.md, "A GPU lost on the road")
    #[arg(long, value_enum, default_value_t = OnDeviceLoss::Fail)]
    pub on_device_loss: OnDeviceLoss,
    /// Tracks per model submission at most (fewer where the device cannot hold that many: said once)
    #[arg(long, default_value_t = 32)]
    pub max_tracks: usize,
    /// Rows as `predictions.csv` and `summary.csv`, as JSON arrays, or as one JSON line per frame, flushed as it is done (`predictions.jsonl`, or standard output with --out -; docs/STREAMING.md)
    #[arg(long, value_enum, default_value_t = RowFormat::Csv)]
    pub format: RowFormat,
    /// Also write the model inputs of every window (the crops and features the model file declares, plus `frame` and `track`): `vitped run --inputs` gives the same probabilities
    #[arg(long)]
    pub save_inputs: Option<std::path::PathBuf>,
    /// Also encode the overlay frames into this video with ffmpeg; an MP4 is written in one-second fragments, so a run cut short (a full disk, a failure) keeps one that plays to its last whole fragment
    #[arg(long)]
    pub video_out: Option<std::path::PathBuf>,
    /// The source's frame rate: times its frames (each window spans the model's 16 frames at 30 fps, interpolated from the frames seen: docs/STREAMING.md) and --video-out. Default: a video's, a frame folder's ../seqinfo.ini, else the model's
    #[arg(long)]
    pub fps: Option<f64>,
    /// Skip the overlay frames
    #[arg(long)]
    pub no_overlay: bool,
    /// Estimate every tracked pedestrian's pose (MoveNet, docs/POSE.md): OUT/poses.csv
    /// (`frame,track,joint,x,y,score`, frame pixels) and skeletons in the overlays. On by
    /// itself when the model reads `pose` or `orientation`, which it then fills (docs/STREAMING.md,
    /// "What a camera gives")
    #[arg(long)]
    pub pose: bool,
    /// Estimate each tracked pedestrian's pose on every Nth frame it is seen, carrying it with
    /// its box between (1 to 10): 1/N of the pose work, for keypoints up to N-1 frames old
    /// (docs/STREAMING.md, "Live sources")
    #[arg(long, default_value_t = 1)]
    pub pose_every: usize,
    /// The pose estimator (a vitped-pose-1 file, docs/POSE.md); implies --pose. Default: the
    /// shipped MoveNet lightning (weights/movenet-lightning.safetensors, built into vitped)
    #[arg(long)]
    pub pose_weights: Option<std::path::PathBuf>,
    /// A video that ffmpeg decodes with errors, or that holds fewer frames than it announces, is an error (default: a warning)
    #[arg(long)]
    pub strict: bool,
}

/// What one `predict` run did.
pub struct PredictSummary {
    /// Frames read.
    pub frames: usize,
    /// Probabilities computed (rows).
    pub predictions: usize,
    /// From the command's start to its last file, setup and encoding included.
    pub seconds: f64,
    /// Each stage's seconds.
    pub stages: StageTimes,
    /// `predictions.*` and `summary.*` (none with `--out -`).
    pub files: Option<[PathBuf; 2]>,
    /// The overlay frames' folder, where they were written.
    pub overlay: Option<PathBuf>,
    /// Tracks predicted to cross at some frame.
    pub crossing: usize,
    /// Tracks with at least one prediction.
    pub tracks: usize,
    /// `poses.csv`, where the pose estimator ran.
    pub poses: Option<PathBuf>,
    /// Per-frame latency p50, p95, p99 and max, milliseconds.
    pub latency_ms: Option<[f64; 4]>,
    /// What the source sent and how it ended.
    pub stream: StreamEnd,
}

/// Everything checked before the first frame is read.
struct Setup {
    model: vitped::model::Model,
    source: FrameSource,
    size: [usize; 2],
    tracking: Tracking,
    /// The tracks as given (to say why nothing was predicted).
    given: Option<Tracks>,
    fps: f64,
    /// The pose estimator, where it runs.
    pose: Option<PoseEstimator>,
}

fn set_up(a: &PredictArgs, model: Option<&vitped::model::Model>) -> Result<Setup> {
    let model = match model {
        Some(m) => m.clone(),
        None => super::load_model(a.weights.as_deref())?,
    };
    let live = LiveOptions {
        realtime: !a.no_realtime,
        stall_timeout: Duration::from_secs_f64(a.stall_timeout),
        queue: 2,
    };
    let (frames, video) = (a.frames.as_deref(), a.video.as_deref());
    let mut source = super::detect::open_source(frames, video, a.strict, (live, a.realtime))?;
    let size = source.frame_size()?;
    let tracking = tracking(a)?;
    let given = match &tracking {
        Tracking::Given(t) => {
            let path = a.tracks.as_deref().unwrap_or(Path::new("--tracks"));
            for w in t.check_against(path, size, source.len_hint())? {
                eprintln!("warning: {}", super::flags::in_flags(&w.to_string()));
            }
            Some(t.clone())
        }
        _ => None,
    };
    notice_model(&model, a.ego_action)?;
    let fps = frame_rate(a, &mut source, &model);
    let wants_pose = a.pose || a.pose_weights.is_some() || reads_pose(&model);
    let pose = match (&a.pose_weights, wants_pose) {
        (Some(p), _) => Some(PoseEstimator::load(p)?),
        (None, true) => Some(PoseEstimator::shipped()?),
        (None, false) => None,
    };
    Ok(Setup {
        model,
        source,
        size,
        tracking,
        given,
        fps,
        pose,
    })
}

/// The flags checked alone and together, before anything is opened.
fn check_args(a: &PredictArgs) -> Result<()> {
    if let Some(f) = a.fps.filter(|f| !(f.is_finite() && *f > 0.0)) {
        return Err(Error::field(
            "--fps",
            format!("must be a positive number, not {f}"),
        ));
    }
    if a.stride == 0 {
        return Err(Error::field("--stride", "must be at least 1"));
    }
    if !(a.stall_timeout.is_finite() && a.stall_timeout > 0.0 && a.stall_timeout <= 3600.0) {
        return Err(Error::field(
            "--stall-timeout",
            format!("must be seconds in (0, 3600], not {}", a.stall_timeout),
        ));
    }
    if a.frames.is_some() && (a.realtime || a.no_realtime) {
        return Err(Error::field(
            "--realtime/--no-realtime",
            "read a live source (--video); a --frames folder is read as fast as it goes",
        ));
    }
    if a.out == Path::new("-") && a.format != RowFormat::Jsonl {
        return Err(Error::field(
            "--out",
            "- (standard output) takes the frames' JSON lines: add --format jsonl",
        ));
    }
    for p in [&a.save_inputs, &a.video_out].into_iter().flatten() {
        vitped::io::check_output_path(p)?;
    }
    if a.video_out.is_some() {
        super::outputs::check_ffmpeg("--video-out")?;
    }
    Ok(())
}

/// The source's rate (`--fps`, else what it says), which times its frames
/// and `--video-out`; says once when it is unknown, or too slow for any
/// window to be bridged.
fn frame_rate(a: &PredictArgs, source: &mut FrameSource, model: &vitped::model::Model) -> f64 {
    let trained = model.config.members()[0].fps;
    if let Some(f) = a.fps {
        source.set_fps(f);
    }
    let timed_on_arrival = source.is_live() && !a.no_realtime;
    let Some(fps) = source.fps() else {
        if timed_on_arrival {
            // Its frames are timed as they come: the rate only sets --video-out's.
            return trained;
        }
        eprintln!(
            "notice: the source's frame rate is unknown: its frames are taken as {trained} fps \
             apart, the model's rate (--fps sets it)"
        );
        return trained;
    };
    let gap = a.stride as f64 / fps;
    let max_gap = StreamOptions::default().max_gap;
    if gap > max_gap {
        eprintln!(
            "notice: at {fps} fps with --stride {}, the frames used are {gap:.2} s apart: a \
             window bridges at most {max_gap} s between two frames, so no prediction can be made",
            a.stride
        );
    }
    fps
}

pub fn predict(a: &PredictArgs, backend: &Backend) -> Result<PredictSummary> {
    // From here Ctrl-C asks the run to stop at the next frame, so that it
    // can stop ffmpeg and close every output whole.
    super::interrupt::install();
    predict_model(a, None, backend, &super::interrupt::requested)
}

/// `vitped predict` with `model` in place of `--weights` (`None`: load
/// them), asking `stop` before every frame whether to end there.
fn predict_model(
    a: &PredictArgs,
    model: Option<&vitped::model::Model>,
    backend: &Backend,
    stop: &dyn Fn() -> bool,
) -> Result<PredictSummary> {
    let started = Instant::now();
    check_args(a)?;
    super::outputs::check_not_inputs(a)?;
    // Claimed (and found writable) before the source is opened: a camera
    // is not started for a run that could write nothing.
    let mut out = match a.out == Path::new("-") {
        true => OutDir::stdout(),
        false => OutDir::claim(&a.out, a.overwrite)?,
    };
    let result = set_up(a, model)
        .and_then(|setup| run_claimed(a, backend, setup, &mut out, (started, stop)));
    if result.is_err() {
        out.abandon();
    }
    result
}

fn run_claimed(
    a: &PredictArgs,
    backend: &Backend,
    setup: Setup,
    out: &mut OutDir,
    (started, stop): (Instant, &dyn Fn() -> bool),
) -> Result<PredictSummary> {
    let Setup {
        model,
        mut source,
        size,
        tracking,
        given,
        fps,
        pose,
    } = setup;
    let detecting = matches!(tracking, Tracking::Detect { .. });
    let mut pipeline = make_pipeline(a, backend, &model, tracking, pose)?;
    prepare_live(a, &mut pipeline, &source, size)?;
    let video = a
        .video_out
        .as_ref()
        .map(|v| VideoWriter::start(v, size, fps))
        .transpose()?;
    let wants = Wants {
        poses: pipeline.estimates_poses(),
        detecting,
        context: pipeline.sees_context(),
        video,
        total: source.len_hint(),
        backend_column: backend_column(a, backend),
    };
    if a.overwrite {
        out.replace_earlier()?;
    }
    let mut sinks = Sinks::start(a, out, wants)?;
    let run = pipeline.run_until(&mut source, stop, |r| sinks.take(r));
    let stream = StreamEnd::of(&mut source, &sinks);
    for w in source.warnings() {
        eprintln!("warning: {}", super::flags::in_flags(&w.to_string()));
    }
    // A live source's ffmpeg stops here, before the files are written.
    drop(source);
    let (summary, video) = match (run, sinks.finish_frames()) {
        (Ok(s), Ok(v)) => (s, v),
        (Err(e), v) => {
            // The video the failed run drew so far is kept, not dropped.
            sinks.keep_video(v.ok().flatten());
            return Err(keep_rows(e, &mut sinks, out, a.format));
        }
        (_, Err(e)) => return Err(keep_rows(e, &mut sinks, out, a.format)),
    };
    stream.say(a);
    let files = write_files(a, out, &mut pipeline, &mut sinks, video, fps)
        .map_err(|e| keep_rows(e, &mut sinks, out, a.format))?;
    if summary.predictions == 0 {
        say_why_none(
            a,
            given.as_ref().or(sinks.early.as_ref()),
            &summary,
            &mut pipeline,
        );
    }
    say_fell_back(&summary);
    let s = predict_summary(a, &summary, &sinks, files, (out, stream), started);
    if out.writes_files() {
        write_run_json(
            &out.path,
            model_label(a, &model),
            (backend, &model),
            &s,
            &summary,
        )?;
    }
    Ok(s)
}

fn say_fell_back(summary: &vitped::runtime::pipeline::PipelineSummary) {
    if let Some(f) = &summary.fell_back {
        eprintln!(
            "notice: the GPU failed at frame {} ({}): the run went on on the CPU, every track's \
             window starting again there",
            f.frame, f.error
        );
    }
}

/// A live source's stages planned at its first frame, before the next:
/// none waits for planning later.
fn prepare_live(
    a: &PredictArgs,
    pipeline: &mut Pipeline,
    source: &FrameSource,
    size: [usize; 2],
) -> Result<()> {
    if !source.is_live() {
        return Ok(());
    }
    let t = Instant::now();
    pipeline.prepare([size[1], size[0]])?;
    eprintln!(
        "reading {} live ({}x{}); every stage planned in {:.1} s",
        a.video.as_deref().unwrap_or(Path::new("-")).display(),
        size[0],
        size[1],
        t.elapsed().as_secs_f64()
    );
    Ok(())
}

/// Rows name their backend where a GPU run may go on on the CPU.
fn backend_column(a: &PredictArgs, backend: &Backend) -> Option<&'static str> {
    let name = if backend.is_gpu() { "gpu" } else { "cpu" };
    (a.on_device_loss == OnDeviceLoss::Cpu).then_some(name)
}

fn say_why_none(
    a: &PredictArgs,
    tracks: Option<&Tracks>,
    summary: &vitped::runtime::pipeline::PipelineSummary,
    pipeline: &mut Pipeline,
) {
    let empty = Tracks::default();
    let window = pipeline.predictor_mut().window();
    let why = why_no_predictions(tracks.unwrap_or(&empty), summary.frames, a.stride, window);
    eprintln!("notice: no prediction: {}", super::flags::in_flags(&why));
}

/// How a source ended: what it sent, and whether it stalled or was stopped.
#[derive(Clone, Copy, Debug)]
pub struct StreamEnd {
    pub live: bool,
    /// Frames the source sent (for a file: those read).
    pub read: usize,
    /// Of them, not processed: dropped while the pipeline was behind, or
    /// waiting at the stop.
    pub dropped: usize,
    pub stalled: bool,
    /// Frames handed over.
    pub processed: usize,
    /// Ended by a signal or a closed standard output (its name).
    pub stopped: Option<&'static str>,
    last: usize,
}

impl StreamEnd {
    fn of(source: &mut FrameSource, sinks: &Sinks) -> Self {
        StreamEnd {
            live: source.is_live(),
            read: source.live_read().unwrap_or(sinks.taken),
            dropped: source.dropped(),
            stalled: source.as_live().is_some_and(|l| l.stalled()),
            processed: sinks.taken,
            stopped: super::interrupt::requested().then(super::interrupt::name),
            last: sinks.last,
        }
    }

    /// Says why a live source ended, and what it dropped, or where a
    /// recording was stopped.
    fn say(&self, a: &PredictArgs) {
        let why = match (self.stopped, self.stalled) {
            (Some(s), _) => format!("was stopped ({s})"),
            (None, true) => format!("sent no frame for {} s (--stall-timeout)", a.stall_timeout),
            (None, false) if self.live => "ended".to_string(),
            (None, false) => return,
        };
        if !self.live {
            eprintln!(
                "notice: the run {why} after frame {}: every output holds the frames before, whole",
                self.last
            );
            return;
        }
        eprintln!(
            "notice: the live source {why} after frame {}: {} frames read, {} processed, {} \
             dropped; the outputs are whole",
            self.last, self.read, self.processed, self.dropped
        );
    }

    /// A recording stopped by a signal ends with the shell's code for it;
    /// a live source's stop is how it ends (0), as is a closed standard output.
    pub fn exit_code(&self) -> Option<i32> {
        let signalled = self.stopped.is_some() && super::interrupt::signalled();
        (!self.live && signalled).then(super::interrupt::exit_code)
    }
}

/// The rows, the summary, the poses, the saved inputs and the video, each
/// closed whole; the rows' and the summary's paths (none for `--out -`),
/// and the poses'.
fn write_files(
    a: &PredictArgs,
    out: &OutDir,
    pipeline: &mut Pipeline,
    sinks: &mut Sinks,
    video: Option<VideoWriter>,
    fps: f64,
) -> Result<(Option<[PathBuf; 2]>, Option<PathBuf>)> {
    if let (Some(p), Some(saved)) = (&a.save_inputs, pipeline.predictor_mut().take_saved()) {
        write_saved(p, saved)?;
    }
    if let (Some(v), Some(path)) = (video, &a.video_out) {
        let n = v.finish()?;
        eprintln!("wrote {} ({n} frames at {fps:.3} fps)", path.display());
    }
    if !out.writes_files() {
        return Ok((None, None));
    }
    if let Some((boxes, tracked)) = sinks.mot_counts() {
        eprintln!(
            "detected {boxes} person boxes ({}), tracked into {tracked} boxes of {} tracks: {}, {}",
            a.detector.name(),
            sinks.rows.summaries().len(),
            out.path.join("detections.txt").display(),
            out.path.join("tracks.txt").display()
        );
    }
    let (files, poses) = sinks.finish_files(&out.path)?;
    Ok((Some(files), poses))
}

fn predict_summary(
    a: &PredictArgs,
    summary: &vitped::runtime::pipeline::PipelineSummary,
    sinks: &Sinks,
    (files, poses): (Option<[PathBuf; 2]>, Option<PathBuf>),
    (out, stream): (&OutDir, StreamEnd),
    started: Instant,
) -> PredictSummary {
    let summaries = sinks.rows.summaries();
    let overlay = !a.no_overlay && out.writes_files() && summary.frames > 0;
    PredictSummary {
        frames: summary.frames,
        predictions: summary.predictions,
        seconds: started.elapsed().as_secs_f64(),
        stages: summary.stages,
        files,
        overlay: overlay.then(|| out.path.join("overlay")),
        crossing: summaries
            .iter()
            .filter(|s| s.first_crossing_frame.is_some())
            .count(),
        tracks: summaries.iter().filter(|s| s.predictions > 0).count(),
        poses,
        latency_ms: super::outputs::latency_ms(&summary.latencies),
        stream,
    }
}

/// A run that failed part way (a GPU lost or timed out, a full disk, a bad
/// frame): every file keeps the whole rows written before it, the video its
/// whole fragments, and the summary is written where it can be; said where.
fn keep_rows(e: Error, sinks: &mut Sinks, out: &OutDir, format: RowFormat) -> Error {
    if let Some((path, n)) = sinks.salvage() {
        eprintln!(
            "notice: {} keeps what was encoded of the {n} frames sent (whole fragments play)",
            path.display()
        );
    }
    if matches!(e, Error::Gpu(_)) {
        eprintln!(
            "notice: the GPU failed: `--backend cpu` runs the source on the CPU, and \
             `--on-device-loss cpu` goes on there when the GPU fails"
        );
    }
    if !out.writes_files() {
        return e;
    }
    let summary = sinks.rows.write_summary(&out.path);
    if sinks.rows.count() == 0 {
        return e;
    }
    eprintln!(
        "notice: the run stopped after frame {}: the {} predictions made before it are in {}{}",
        sinks.last,
        sinks.rows.count(),
        out.path.join(format.rows_file()).display(),
        match summary {
            Ok(p) => format!(", summed up in {}", p.display()),
            Err(w) => format!("; the summary could not be written: {w}"),
        }
    );
    e
}

/// The pipeline `a` asks for, its batch fitted to the device (said once).
fn make_pipeline(
    a: &PredictArgs,
    backend: &Backend,
    model: &vitped::model::Model,
    tracking: Tracking,
    pose: Option<PoseEstimator>,
) -> Result<Pipeline> {
    let opts = PipelineOptions {
        stride: a.stride,
        pose_every: a.pose_every,
        stream: StreamOptions {
            max_tracks: a.max_tracks,
            ego_action: a.ego_action.unwrap_or(EgoAction::Stopped) as u8,
            cache_slices: true,
            ..StreamOptions::default()
        },
        on_device_loss: match a.on_device_loss {
            OnDeviceLoss::Fail => DeviceLoss::Fail,
            OnDeviceLoss::Cpu => DeviceLoss::Cpu,
        },
    };
    let (tracking, beside) = scene_beside(a, model, tracking)?;
    let mut pipeline = Pipeline::new(model, backend, tracking, opts)
        .map_err(|e| name_batch_flag(e, "--max-tracks"))?;
    if let Some((given, tracked)) = beside {
        pipeline = pipeline.with_pedestrians(given, tracked)?;
    }
    if let Some(p) = pose {
        pipeline = pipeline.with_pose(p);
    }
    let fitted = pipeline.predictor_mut().max_tracks();
    if fitted < a.max_tracks {
        eprintln!(
            "notice: {} tracks per submission do not fit {}: running {fitted} per submission (--max-tracks {fitted})",
            a.max_tracks,
            backend.name()
        );
    }
    if a.save_inputs.is_some() {
        pipeline.predictor_mut().save_inputs();
    }
    Ok(pipeline)
}

/// A plan too large for the device, its hint naming this command's flag.
fn name_batch_flag(e: Error, flag: &str) -> Error {
    match e {
        Error::Capacity {
            what,
            needs_mib,
            limit,
            limit_mib,
            hint,
        } => Error::Capacity {
            what,
            needs_mib,
            limit,
            limit_mib,
            hint: hint.replace("a smaller batch", &format!("a smaller {flag}")),
        },
        e => e,
    }
}

/// Where the tracks come from: `--tracks`, `--detections` through the
/// tracker, or the detector and the tracker (one frame a run unless
/// --detect-batch says: a frame then waits for no other; on vtest.avi
/// with pose, the frames/s of 4-frame batches at under half the latency
/// and 20 % less memory, docs/PERFORMANCE.md).
fn tracking(a: &PredictArgs) -> Result<Tracking> {
    let tracker = TrackerOptions::default();
    Ok(match (&a.tracks, &a.detections) {
        (Some(t), _) => Tracking::Given(Tracks::read(t)?),
        (None, Some(d)) => Tracking::Detections(Tracks::read_detections(d)?, tracker),
        (None, None) => {
            let o = a.detector.options(a.stride)?;
            Tracking::Detect {
                detector: Box::new(a.detector.load()?),
                decode: o.decode,
                batch: a.detector.detect_batch.map_or(1, |_| o.batch),
                // A box --min-score keeps is one that may start a track.
                tracker: TrackerOptions {
                    high_score: f64::from(o.decode.score_threshold),
                    ..tracker
                },
            }
        }
    })
}

/// A model that reads the scene (`stop_sign`, `traffic_light`) on given
/// tracks or detections: the detector runs beside them for the scene
/// only, and they are taken as the frames' pedestrians.
fn scene_beside(
    a: &PredictArgs,
    model: &vitped::model::Model,
    tracking: Tracking,
) -> Result<(Tracking, Option<(Tracks, bool)>)> {
    let reads_scene = reads_scene(model);
    let given = match tracking {
        Tracking::Given(t) if reads_scene => (t, true),
        Tracking::Detections(d, _) if reads_scene => (d, false),
        other => return Ok((other, None)),
    };
    let o = a.detector.options(a.stride)?;
    let detect = Tracking::Detect {
        detector: Box::new(a.detector.load()?),
        decode: o.decode,
        batch: o.batch,
        tracker: TrackerOptions::default(),
    };
    Ok((detect, Some(given)))
}

/// What the model's predictions rest on that a user should know, said
/// once: random weights, features filled with zeros, and the ego speed
/// that frames do not give. An ego action for a model that reads none is
/// refused: it would change nothing.
fn notice_model(model: &vitped::model::Model, ego: Option<EgoAction>) -> Result<()> {
    if model.is_untrained() {
        eprintln!(
            "notice: the weights are untrained (made by `vitped init`, {}): the probabilities are noise",
            model.metadata[vitped::model::INIT_KEY]
        );
    }
    let features = model.config.nonvisual_features();
    let reads_speed = features.contains(&Feature::Speed);
    match (reads_speed, ego) {
        (false, Some(e)) => {
            Err(Error::field(
                "--ego-action",
                format!(
                "{e:?}: the model reads no `speed` feature (it reads {}), so the ego action would \
                 change nothing; leave the flag out",
                features.iter().map(|f| f.name()).collect::<Vec<_>>().join(", ")
            ),
            ))
        }
        (true, ego) => {
            eprintln!(
                "notice: the model reads the ego vehicle's speed, which frames do not give: \
                 every frame gets --ego-action {:?}",
                ego.unwrap_or(EgoAction::Stopped)
            );
            Ok(())
        }
        (false, None) => Ok(()),
    }
}

/// `--save-inputs`: every window's inputs, `frame` and `track`, and the ids.
fn write_saved(p: &Path, saved: vitped::runtime::stream::SavedInputs) -> Result<()> {
    let n = saved.frames.len();
    let mut t: BTreeMap<String, Tensor> = BTreeMap::new();
    for (k, data) in saved.inputs {
        let mut shape = vec![n];
        shape.extend(&saved.shapes[&k]);
        t.insert(k, Tensor::new(shape, data));
    }
    t.insert(
        "frame".into(),
        Tensor::new(vec![n], saved.frames.iter().map(|&f| f as f32).collect()),
    );
    let numeric = saved
        .tracks
        .iter()
        .map(|s| s.parse::<f32>().unwrap_or(-1.0))
        .collect();
    t.insert("track".into(), Tensor::new(vec![n], numeric));
    let ids: Vec<String> = saved
        .frames
        .iter()
        .zip(&saved.tracks)
        .map(|(f, k)| format!("{f}/{k}"))
        .collect();
    let meta = HashMap::from([
        (
            "vitped.samples".to_string(),
            serde_json::to_string(&ids).unwrap_or_default(),
        ),
        (
            "vitped.note".to_string(),
            "model inputs of every window of `vitped predict`, sample ids frame/track".to_string(),
        ),
    ]);
    vitped::io::write(p, &t, meta)?;
    eprintln!("wrote the inputs of {n} windows to {}", p.display());
    Ok(())
}

/// The model as `run.json` names it: its file, else its config's name.
fn model_label(a: &PredictArgs, model: &vitped::model::Model) -> String {
    let label = a.weights.as_ref().map(|w| w.display().to_string());
    let label = label.or_else(|| model.config.name().map(String::from));
    label.unwrap_or_else(|| vitped::io::assets::PIXEL_MODEL_NAME.into())
}

/// `OUT/run.json`: what the run read and did, its latency and its stages,
/// for a program to read (docs/STREAMING.md, "Live sources").
fn write_run_json(
    dir: &Path,
    label: String,
    (backend, model): (&Backend, &vitped::model::Model),
    s: &PredictSummary,
    run: &vitped::runtime::pipeline::PipelineSummary,
) -> Result<()> {
    let stages: serde_json::Map<String, serde_json::Value> = s
        .stages
        .named()
        .iter()
        .map(|(n, t)| (n.to_string(), serde_json::json!(t)))
        .collect();
    let latency = s.latency_ms.map(
        |[p50, p95, p99, max]| serde_json::json!({"p50": p50, "p95": p95, "p99": p99, "max": max}),
    );
    let member = &model.config.members()[0];
    let json = serde_json::json!({
        "frames_read": s.stream.read,
        "frames_processed": s.frames,
        "frames_dropped": s.stream.dropped,
        "live": s.stream.live,
        "stalled": s.stream.stalled,
        "stopped_by": s.stream.stopped,
        "device_lost": run.fell_back.as_ref().map(|f| serde_json::json!({
            "frame": f.frame,
            "error": f.error,
            "continued_on": "cpu",
        })),
        "predictions": s.predictions,
        "seconds": s.seconds,
        "fps": s.frames as f64 / s.seconds.max(1e-9),
        "latency_ms": latency,
        "stage_seconds": stages,
        "backend": backend.name(),
        "model": label,
        "model_window": {"frames": member.frames, "fps": member.fps},
    });
    let text = serde_json::to_string_pretty(&json).unwrap_or_default() + "\n";
    vitped::io::write_atomically(&dir.join("run.json"), text.as_bytes())
}

/// The CLI's entry: runs, then says where everything is (on standard
/// error when standard output carries the JSON lines).
pub fn run(a: &PredictArgs, device: &DeviceArgs) -> Result<()> {
    let backend = device.gpu_or_cpu()?;
    let s = predict(a, &backend)?;
    let latency = s.latency_ms.map_or(String::new(), |[p50, p95, p99, max]| {
        format!("; latency p50 {p50:.1} ms, p95 {p95:.1}, p99 {p99:.1}, max {max:.1}")
    });
    let dropped = (s.stream.dropped > 0).then(|| format!(" ({} dropped)", s.stream.dropped));
    let line = format!(
        "{} frames{}, {} predictions in {:.2} s end to end ({:.1} frames/s) on {}; {}{latency}",
        s.frames,
        dropped.unwrap_or_default(),
        s.predictions,
        s.seconds,
        s.frames as f64 / s.seconds.max(1e-9),
        backend.name(),
        stage_shares(&s.stages, s.seconds)
    );
    if s.files.is_none() {
        eprintln!("{line}");
    } else {
        // A closed standard output (`| head`) loses these lines, not the run.
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "{line}").and_then(|_| say_where(&mut out, &s));
    }
    if let Some(code) = s.stream.exit_code() {
        std::process::exit(code);
    }
    Ok(())
}

fn say_where(out: &mut impl std::io::Write, s: &PredictSummary) -> std::io::Result<()> {
    let Some([rows, summary]) = &s.files else {
        return Ok(());
    };
    writeln!(out, "predictions: {}", rows.display())?;
    writeln!(
        out,
        "per track ({} tracks with predictions, {} of them predicted to cross; when each was seen, predicted on and first predicted to cross): {}",
        s.tracks,
        s.crossing,
        summary.display()
    )?;
    if let Some(p) = &s.poses {
        writeln!(
            out,
            "poses (frame, track, joint, x, y, score): {}",
            p.display()
        )?;
    }
    if let Some(o) = &s.overlay {
        writeln!(
            out,
            "overlay frames (red: will cross, p >= 0.5; green: will not; grey: window filling): {}",
            o.display()
        )?;
    }
    Ok(())
}

/// "decode 12 %, detect 70 %, ..., setup and files 5 %": each stage's
/// share of the `seconds` the command took, the rest being loading,
/// planning and writing.
pub fn stage_shares(st: &StageTimes, seconds: f64) -> String {
    let named = st.named();
    let staged: f64 = named.iter().map(|(_, t)| t).sum();
    let rest = (seconds - staged).max(0.0);
    named
        .iter()
        .copied()
        .chain([("setup and files", rest)])
        .filter(|(_, t)| *t > 0.0)
        .map(|(n, t)| format!("{n} {:.0} %", 100.0 * t / seconds.max(1e-9)))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The demo's real footage, below a data folder: the vtest excerpt.
pub const DEMO_FRAMES: &str = "tests/fixtures/vtest-excerpt/img1";

/// The demo's pixels part: `frames` through `predict`.
pub fn demo(
    frames: &Path,
    model: &vitped::model::Model,
    out: &Path,
    backend: &mut Backend,
) -> Result<()> {
    let args = PredictArgs {
        frames: Some(frames.to_path_buf()),
        video: None,
        realtime: false,
        no_realtime: false,
        stall_timeout: 5.0,
        tracks: None,
        detections: None,
        detector: super::detect::DetectorArgs::default(),
        weights: None,
        out: out.to_path_buf(),
        // The demo's folder is its own: each run replaces the last.
        overwrite: true,
        stride: 1,
        ego_action: None,
        on_device_loss: OnDeviceLoss::Fail,
        max_tracks: 32,
        format: RowFormat::Csv,
        save_inputs: None,
        video_out: None,
        fps: None,
        no_overlay: false,
        strict: false,
        pose: true,
        pose_every: 1,
        pose_weights: None,
    };
    println!();
    println!(
        "real footage: {} frames of OpenCV's vtest.avi (10 fps): the engine's detector (NanoDet-g) \
         finds the pedestrians, its tracker (SORT with ByteTrack's second association) links them, the model predicts",
        std::fs::read_dir(frames).map(|d| d.count()).unwrap_or(0)
    );
    super::interrupt::install();
    let stop = &super::interrupt::requested;
    let s =
        super::device::with_cpu_fallback(backend, |b| predict_model(&args, Some(model), b, stop))?;
    println!(
        "{} frames, {} probabilities (one per tracked pedestrian and frame with a full window) \
         in {:.2} s end to end on {}; {}",
        s.frames,
        s.predictions,
        s.seconds,
        backend.name(),
        stage_shares(&s.stages, s.seconds)
    );
    let _ = say_where(&mut std::io::stdout().lock(), &s);
    Ok(())
}
