//! `vitped predict`: frames and tracks in, a probability per track and frame
//! out, with overlay frames a person can check.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use super::DeviceArgs;
use crate::backend::Backend;
use crate::config::{Feature, Stream};
use crate::error::{Error, Result};
use crate::tensor::Tensor;
use crate::vision::overlay;
use crate::vision::pipeline::{Pipeline, PipelineOptions, StageTimes, Tracking};
use crate::vision::stream::StreamOptions;
use crate::vision::tracks::Tracks;

/// The ego vehicle's action, for models with a `speed` feature.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EgoAction {
    Stopped,
    MovingSlow,
    MovingFast,
    Decelerating,
    Accelerating,
}

/// Everything `vitped predict` is told.
#[derive(clap::Args, Clone, Debug)]
pub struct PredictArgs {
    /// A folder of frames (.jpg/.png, name order, frame k = k-th file)
    #[arg(long, conflicts_with = "video", required_unless_present = "video")]
    pub frames: Option<std::path::PathBuf>,
    /// A video file, decoded by the `ffmpeg` program
    #[arg(long)]
    pub video: Option<std::path::PathBuf>,
    /// Tracks: MOTChallenge (.txt), CSV `frame,track,x1,y1,x2,y2` with that header, or JAAD annotations (.xml)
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
    /// The model; default: the shipped box model (weights/bbox-only-jaad_all.safetensors, built into vitped)
    #[arg(long)]
    pub weights: Option<std::path::PathBuf>,
    /// Output folder (made if missing)
    #[arg(long)]
    pub out: std::path::PathBuf,
    /// Use every Nth frame of the source (e.g. 2 for a 60 fps source and a 30 fps model)
    #[arg(long, default_value_t = 1)]
    pub stride: usize,
    /// The ego vehicle's action, for models with a `speed` feature
    #[arg(long, value_enum, default_value_t = EgoAction::Stopped)]
    pub ego_action: EgoAction,
    /// Tracks per model submission
    #[arg(long, default_value_t = 32)]
    pub max_tracks: usize,
    /// Also write the model inputs of every window (tensors by stream, plus `frame` and `track`)
    #[arg(long)]
    pub save_inputs: Option<std::path::PathBuf>,
    /// Also encode the overlay frames into this video with ffmpeg
    #[arg(long)]
    pub video_out: Option<std::path::PathBuf>,
    /// Frame rate of --video-out
    #[arg(long, default_value_t = 10.0)]
    pub fps: f64,
    /// Skip the overlay frames
    #[arg(long)]
    pub no_overlay: bool,
}

/// What one `predict` run did.
pub struct PredictSummary {
    pub frames: usize,
    pub predictions: usize,
    pub seconds: f64,
    pub stages: StageTimes,
    pub csv: PathBuf,
    pub overlay: Option<PathBuf>,
}

fn prepare_out(out: &Path) -> Result<()> {
    if out.is_file() {
        return Err(Error::data(
            out,
            "is a file; --out names a folder to write into",
        ));
    }
    std::fs::create_dir_all(out.join("overlay")).map_err(|e| Error::io(out, e))
}

pub fn predict(a: &PredictArgs, backend: &Backend) -> Result<PredictSummary> {
    if !(a.fps.is_finite() && a.fps > 0.0) {
        return Err(Error::flag("--fps", "must be a positive number"));
    }
    for p in [&a.save_inputs, &a.video_out].into_iter().flatten() {
        crate::io::check_output_path(p)?;
    }
    let model = super::load_model(a.weights.as_deref())?;
    let mut source = super::detect::open_source(a.frames.as_deref(), a.video.as_deref())?;
    prepare_out(&a.out)?;
    notice_ego_speed(&model, a.ego_action);
    let opts = PipelineOptions {
        stride: a.stride,
        stream: StreamOptions {
            max_tracks: a.max_tracks,
            ego_action: a.ego_action as u8,
            cache_slices: true,
        },
    };
    let detecting = a.tracks.is_none() && a.detections.is_none();
    let mut pipeline = Pipeline::new(&model, backend, tracking(a)?, opts)?;
    if a.save_inputs.is_some() {
        pipeline.predictor_mut().save_inputs();
    }
    let mut rows = Rows::new()?;
    let bar = indicatif::ProgressBar::new_spinner().with_style(
        indicatif::ProgressStyle::with_template("{spinner} frame {pos} {msg}")
            .expect("static template"),
    );
    let summary = pipeline.run(&mut source, |r| {
        rows.add(r.predictions)?;
        if !a.no_overlay {
            write_overlay(&a.out, r.frame, r.tracks, r.latest)?;
        }
        bar.set_position(r.frame.index as u64);
        bar.set_message(format!("{} predictions", rows.count));
        Ok(())
    })?;
    bar.finish_and_clear();
    if detecting {
        write_tracks(a, &summary)?;
    }
    let csv_path = a.out.join("predictions.csv");
    crate::io::write_atomically(&csv_path, &rows.finish()?)?;
    if let (Some(p), Some(saved)) = (&a.save_inputs, pipeline.predictor_mut().take_saved()) {
        write_saved(p, saved)?;
    }
    if let Some(v) = &a.video_out {
        encode_video(&a.out.join("overlay"), v, a.fps)?;
    }
    Ok(PredictSummary {
        frames: summary.frames,
        predictions: summary.predictions,
        seconds: summary.seconds,
        stages: summary.stages,
        csv: csv_path,
        overlay: (!a.no_overlay).then(|| a.out.join("overlay")),
    })
}

/// Where the tracks come from: `--tracks`, `--detections` through the
/// tracker, or the detector and the tracker.
fn tracking(a: &PredictArgs) -> Result<Tracking> {
    let tracker = crate::vision::tracker::TrackerOptions::default();
    Ok(match (&a.tracks, &a.detections) {
        (Some(t), _) => Tracking::Given(Tracks::read(t)?),
        (None, Some(d)) => Tracking::Detections(Tracks::read_detections(d)?, tracker),
        (None, None) => {
            let o = a.detector.options(a.stride)?;
            Tracking::Detect {
                detector: Box::new(a.detector.load()?),
                decode: o.decode,
                batch: o.batch,
                tracker,
            }
        }
    })
}

/// Models that read the ego vehicle's speed get `--ego-action` for every
/// frame: said once.
fn notice_ego_speed(model: &crate::model::Model, ego: EgoAction) {
    let uses_speed = model.config.members().iter().any(|m| {
        m.streams
            .iter()
            .any(|s| matches!(s, Stream::NonVisual(n) if n.features.contains(&Feature::Speed)))
    });
    if uses_speed {
        eprintln!(
            "notice: the model reads the ego vehicle's speed, which frames do not give: \
             every frame gets --ego-action {ego:?}"
        );
    }
}

/// `OUT/detections.txt` and `OUT/tracks.txt` of a run whose detector found
/// the pedestrians.
fn write_tracks(a: &PredictArgs, s: &crate::vision::pipeline::PipelineSummary) -> Result<()> {
    let (dpath, tpath) = (a.out.join("detections.txt"), a.out.join("tracks.txt"));
    crate::io::write_atomically(&dpath, s.detections.mot_text(false).as_bytes())?;
    crate::io::write_atomically(&tpath, s.tracks.mot_text(true).as_bytes())?;
    let ids: std::collections::BTreeSet<&String> = s
        .tracks
        .frames
        .values()
        .flatten()
        .map(|d| &d.track)
        .collect();
    eprintln!(
        "detected {} person boxes in {} frames ({:.1} frames/s of detection, {}), tracked into {} tracks: {}, {}",
        s.detections.boxes(),
        s.frames,
        s.frames as f64 / s.stages.detect.max(1e-9),
        a.detector.name(),
        ids.len(),
        dpath.display(),
        tpath.display()
    );
    Ok(())
}

/// `predictions.csv`'s rows as they come.
struct Rows {
    csv: csv::Writer<Vec<u8>>,
    count: usize,
}

impl Rows {
    fn new() -> Result<Self> {
        let mut csv = csv::Writer::from_writer(Vec::new());
        csv.write_record(["frame", "track", "probability"])
            .map_err(csv_err)?;
        Ok(Rows { csv, count: 0 })
    }

    fn add(&mut self, predictions: &[crate::vision::stream::TrackProbability]) -> Result<()> {
        for p in predictions {
            let row = [
                p.frame.to_string(),
                p.track.clone(),
                p.probability.to_string(),
            ];
            self.csv.write_record(row).map_err(csv_err)?;
            self.count += 1;
        }
        Ok(())
    }

    fn finish(self) -> Result<Vec<u8>> {
        self.csv
            .into_inner()
            .map_err(|e| Error::Unsupported(format!("writing the CSV: {e}")))
    }
}

fn csv_err(e: csv::Error) -> Error {
    Error::Unsupported(format!("writing the CSV: {e}"))
}

/// `OUT/overlay/NNNNNN.png` of one frame, with each track's latest probability.
fn write_overlay(
    out: &Path,
    frame: &crate::vision::frames::Frame,
    dets: &[crate::vision::tracks::Detection],
    latest: &BTreeMap<String, f32>,
) -> Result<()> {
    let probs: BTreeMap<&str, f32> = latest.iter().map(|(k, v)| (k.as_str(), *v)).collect();
    let img = overlay::draw(frame, dets, &probs)?;
    let path = out.join("overlay").join(format!("{:06}.png", frame.index));
    let mut png = std::io::Cursor::new(Vec::new());
    img.write_to(&mut png, image::ImageFormat::Png)
        .map_err(|e| Error::data(&path, format!("cannot encode: {e}")))?;
    crate::io::write_atomically(&path, png.get_ref())
}

/// `--save-inputs`: every window's inputs, `frame` and `track`, and the ids.
fn write_saved(p: &Path, saved: crate::vision::stream::SavedInputs) -> Result<()> {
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
    crate::io::write(p, &t, meta)?;
    eprintln!("wrote the inputs of {n} windows to {}", p.display());
    Ok(())
}

fn encode_video(frames: &Path, out: &Path, fps: f64) -> Result<()> {
    let status = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-framerate", &fps.to_string(), "-i"])
        .arg(frames.join("%06d.png"))
        .args(["-c:v", "libx264", "-pix_fmt", "yuv420p"])
        .arg(out)
        .status()
        .map_err(|e| {
            Error::Unsupported(format!(
                "--video-out needs the `ffmpeg` program (Debian/Ubuntu: apt-get install ffmpeg): {e}"
            ))
        })?;
    if !status.success() {
        return Err(Error::data(
            out,
            format!("ffmpeg could not encode the overlay frames ({status})"),
        ));
    }
    eprintln!("wrote {}", out.display());
    Ok(())
}

/// The CLI's entry: runs, then says where everything is.
pub fn run(a: &PredictArgs, device: &DeviceArgs) -> Result<()> {
    let backend = device.gpu_or_cpu()?;
    let s = predict(a, &backend)?;
    println!(
        "{} frames, {} predictions in {:.2} s end to end ({:.1} frames/s) on {}; {}",
        s.frames,
        s.predictions,
        s.seconds,
        s.frames as f64 / s.seconds.max(1e-9),
        backend.name(),
        stage_shares(&s.stages, s.seconds)
    );
    println!("predictions: {}", s.csv.display());
    if let Some(o) = s.overlay {
        println!("overlay frames: {}", o.display());
    }
    Ok(())
}

/// "decode 12 %, detect 70 %, ...": each stage's share of `seconds`.
pub fn stage_shares(st: &StageTimes, seconds: f64) -> String {
    st.named()
        .iter()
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
    weights: Option<&Path>,
    out: &Path,
    backend: &mut Backend,
) -> Result<()> {
    let args = PredictArgs {
        frames: Some(frames.to_path_buf()),
        video: None,
        tracks: None,
        detections: None,
        detector: super::detect::DetectorArgs::default(),
        weights: weights.map(Path::to_path_buf),
        out: out.to_path_buf(),
        stride: 1,
        ego_action: EgoAction::Stopped,
        max_tracks: 32,
        save_inputs: None,
        video_out: None,
        fps: 10.0,
        no_overlay: false,
    };
    println!();
    println!(
        "real footage: {} frames of OpenCV's vtest.avi (10 fps): the engine's detector (NanoDet-g) \
         finds the pedestrians, its tracker (SORT) links them, the model predicts",
        std::fs::read_dir(frames).map(|d| d.count()).unwrap_or(0)
    );
    let s = super::device::with_cpu_fallback(backend, |b| predict(&args, b))?;
    println!(
        "{} frames, {} probabilities (one per tracked pedestrian and frame with a full window) \
         in {:.2} s end to end on {}; {}",
        s.frames,
        s.predictions,
        s.seconds,
        backend.name(),
        stage_shares(&s.stages, s.seconds)
    );
    println!("predictions (frame,track,probability): {}", s.csv.display());
    if let Some(o) = s.overlay {
        println!(
            "overlay frames (red: will cross, p >= 0.5; green: will not; grey: window filling): {}",
            o.display()
        );
    }
    Ok(())
}
