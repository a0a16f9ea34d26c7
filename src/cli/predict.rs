//! `vitped predict`: frames and tracks in, a probability per track and frame
//! out, with overlay frames a person can check.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::DeviceArgs;
use crate::backend::Backend;
use crate::config::{Feature, Stream};
use crate::error::{Error, Result};
use crate::model::Model;
use crate::tensor::Tensor;
use crate::vision::overlay;
use crate::vision::stream::{StreamOptions, StreamingPredictor};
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
    /// The model
    #[arg(long)]
    pub weights: std::path::PathBuf,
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
    if a.stride == 0 {
        return Err(Error::flag("--stride", "must be at least 1"));
    }
    if !(a.fps.is_finite() && a.fps > 0.0) {
        return Err(Error::flag("--fps", "must be a positive number"));
    }
    for p in [&a.save_inputs, &a.video_out].into_iter().flatten() {
        crate::io::check_output_path(p)?;
    }
    let model = Model::load(&a.weights)?;
    let mut source = super::detect::open_source(a.frames.as_deref(), a.video.as_deref())?;
    prepare_out(&a.out)?;
    let tracks = match (&a.tracks, &a.detections) {
        (Some(t), _) => Tracks::read(t)?,
        (None, Some(d)) => crate::vision::tracker::track_all(
            &Tracks::read_detections(d)?,
            crate::vision::tracker::TrackerOptions::default(),
        ),
        (None, None) => {
            // detect → track, a first pass over the frames; the boxes are
            // read back for the tracker (it runs on the CPU) before the crops.
            let (dets, n, secs) = super::detect::detect_with_progress(
                &a.detector,
                &mut source,
                a.stride,
                backend,
                None,
            )?;
            let tracks = crate::vision::tracker::track_all(
                &dets,
                crate::vision::tracker::TrackerOptions::default(),
            );
            let (dpath, tpath) = (a.out.join("detections.txt"), a.out.join("tracks.txt"));
            crate::io::write_atomically(&dpath, dets.mot_text(false).as_bytes())?;
            crate::io::write_atomically(&tpath, tracks.mot_text(true).as_bytes())?;
            eprintln!(
                "detected {} person boxes in {n} frames ({:.1} frames/s, {}), tracked into {} tracks: {}, {}",
                dets.boxes(),
                n as f64 / secs.max(1e-9),
                a.detector.detector.display(),
                tracks.frames.values().flatten().map(|d| &d.track).collect::<std::collections::BTreeSet<_>>().len(),
                dpath.display(),
                tpath.display()
            );
            source = super::detect::open_source(a.frames.as_deref(), a.video.as_deref())?;
            tracks
        }
    };
    let uses_speed = model.config.members().iter().any(|m| {
        m.streams
            .iter()
            .any(|s| matches!(s, Stream::NonVisual(n) if n.features.contains(&Feature::Speed)))
    });
    if uses_speed {
        eprintln!(
            "notice: the model reads the ego vehicle's speed, which frames do not give: \
             every frame gets --ego-action {:?}",
            a.ego_action
        );
    }
    let opts = StreamOptions {
        max_tracks: a.max_tracks,
        ego_action: a.ego_action as u8,
        cache_slices: true,
    };
    let mut predictor = StreamingPredictor::new(&model, backend, opts)?;
    if a.save_inputs.is_some() {
        predictor.save_inputs();
    }
    let bar = indicatif::ProgressBar::new_spinner().with_style(
        indicatif::ProgressStyle::with_template("{spinner} frame {pos} {msg}")
            .expect("static template"),
    );
    let mut csv = csv::Writer::from_writer(Vec::new());
    let csv_err = |e: csv::Error| Error::Unsupported(format!("writing the CSV: {e}"));
    csv.write_record(["frame", "track", "probability"])
        .map_err(csv_err)?;
    let mut latest: BTreeMap<String, f32> = BTreeMap::new();
    let (mut frames, mut predictions) = (0usize, 0usize);
    let t0 = Instant::now();
    while let Some(frame) = source.next_frame()? {
        frames += 1;
        let dets = tracks.at(frame.index);
        if (frame.index - 1) % a.stride == 0 {
            let out = predictor.push(&frame, dets)?;
            latest.retain(|k, _| dets.iter().any(|d| &d.track == k));
            for p in out {
                csv.write_record([
                    p.frame.to_string(),
                    p.track.clone(),
                    p.probability.to_string(),
                ])
                .map_err(csv_err)?;
                latest.insert(p.track, p.probability);
                predictions += 1;
            }
        }
        if !a.no_overlay {
            write_overlay(&a.out, &frame, dets, &latest)?;
        }
        bar.set_position(frame.index as u64);
        bar.set_message(format!("{predictions} predictions"));
    }
    bar.finish_and_clear();
    let seconds = t0.elapsed().as_secs_f64();
    if frames == 0 {
        return Err(Error::Unsupported(
            "the frame source holds no frames".into(),
        ));
    }
    let csv_path = a.out.join("predictions.csv");
    let bytes = csv
        .into_inner()
        .map_err(|e| Error::Unsupported(format!("writing the CSV: {e}")))?;
    crate::io::write_atomically(&csv_path, &bytes)?;
    if let (Some(p), Some(saved)) = (&a.save_inputs, predictor.take_saved()) {
        write_saved(p, saved)?;
    }
    if let Some(v) = &a.video_out {
        encode_video(&a.out.join("overlay"), v, a.fps)?;
    }
    Ok(PredictSummary {
        frames,
        predictions,
        seconds,
        csv: csv_path,
        overlay: (!a.no_overlay).then(|| a.out.join("overlay")),
    })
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
    let backend = match device.gpu_or_notice() {
        Some(b) => b,
        None => Backend::Cpu,
    };
    let s = predict(a, &backend)?;
    println!(
        "{} frames, {} predictions in {:.2} s ({:.1} frames/s) on {}",
        s.frames,
        s.predictions,
        s.seconds,
        s.frames as f64 / s.seconds.max(1e-9),
        backend.name()
    );
    println!("predictions: {}", s.csv.display());
    if let Some(o) = s.overlay {
        println!("overlay frames: {}", o.display());
    }
    Ok(())
}

/// The demo's real footage: the vtest excerpt and its (stand-in) tracks.
pub const DEMO_FRAMES: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/vtest-excerpt/img1"
);

/// The demo's pixels part: frames and tracks through `predict`.
pub fn demo(weights: &Path, out: &Path, backend: &mut Backend) -> Result<()> {
    let args = PredictArgs {
        frames: Some(PathBuf::from(DEMO_FRAMES)),
        video: None,
        tracks: None,
        detections: None,
        detector: super::detect::DetectorArgs::default(),
        weights: weights.to_path_buf(),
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
        std::fs::read_dir(DEMO_FRAMES).map(|d| d.count()).unwrap_or(0)
    );
    let s = super::commands::with_cpu_fallback(backend, |b| predict(&args, b))?;
    println!(
        "{} frames, {} probabilities (one per tracked pedestrian and frame with a full window) \
         in {:.2} s on {}",
        s.frames,
        s.predictions,
        s.seconds,
        backend.name()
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
