//! `vitped detect`: frames in, MOTChallenge person detections out, from the
//! shipped NanoDet-g running on the engine.

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::DeviceArgs;
use vitped::error::{Error, Result};
use vitped::media::frames::FrameSource;
use vitped::media::live::{is_live, LiveOptions};
use vitped::perception::detector::{DecodeOptions, DetectOptions, Detector};
use vitped::perception::tracks::Tracks;
use vitped::runtime::backend::Backend;

/// How the detector is run and which boxes it keeps (shared by `detect` and `predict`).
#[derive(clap::Args, Clone, Debug)]
pub struct DetectorArgs {
    /// The detector (a vitped-detector-1 file, docs/DETECTOR.md); default: the shipped NanoDet-g, built into vitped
    #[arg(long)]
    pub detector: Option<PathBuf>,
    /// Keep person boxes scoring above this
    #[arg(long, default_value_t = DecodeOptions::default().score_threshold)]
    pub min_score: f32,
    /// Non-maximum suppression: drop a box overlapping a better one by at least this IoU
    #[arg(long, default_value_t = DecodeOptions::default().iou_threshold)]
    pub nms_iou: f32,
    /// At most this many boxes per frame
    #[arg(long, default_value_t = DecodeOptions::default().max_detections)]
    pub max_per_frame: usize,
    /// Frames per detector run (default: 1 for predict, whose frames wait for no other; 4 for detect)
    #[arg(long)]
    pub detect_batch: Option<usize>,
}

impl Default for DetectorArgs {
    /// The shipped detector with its documented defaults.
    fn default() -> Self {
        let d = DecodeOptions::default();
        DetectorArgs {
            detector: None,
            min_score: d.score_threshold,
            nms_iou: d.iou_threshold,
            max_per_frame: d.max_detections,
            detect_batch: None,
        }
    }
}

impl DetectorArgs {
    /// `--detector`'s file, or the shipped one.
    ///
    /// # Errors
    /// The file's errors, naming it.
    pub fn load(&self) -> Result<Detector> {
        match &self.detector {
            Some(p) => Detector::load(p),
            None => Detector::shipped(),
        }
    }

    /// How the detector is named in messages.
    pub fn name(&self) -> String {
        match &self.detector {
            Some(p) => p.display().to_string(),
            None => vitped::io::assets::DETECTOR_NAME.to_string(),
        }
    }

    /// The options, checked.
    pub fn options(&self, stride: usize) -> Result<DetectOptions> {
        if !(self.min_score.is_finite() && (0.0..1.0).contains(&self.min_score)) {
            return Err(Error::field(
                "--min-score",
                "must be at least 0 and below 1",
            ));
        }
        if !(self.nms_iou.is_finite() && self.nms_iou > 0.0 && self.nms_iou <= 1.0) {
            return Err(Error::field("--nms-iou", "must be above 0 and at most 1"));
        }
        let max = vitped::io::limits::MAX_DETECTIONS_PER_FRAME;
        if self.max_per_frame == 0 || self.max_per_frame > max {
            return Err(Error::field(
                "--max-per-frame",
                format!("must be 1 to {max} (docs/LIMITS.md)"),
            ));
        }
        let batch = self.detect_batch.unwrap_or(4);
        if batch == 0 || batch > 64 {
            return Err(Error::field("--detect-batch", "must be 1 to 64"));
        }
        Ok(DetectOptions {
            batch,
            decode: DecodeOptions {
                score_threshold: self.min_score,
                iou_threshold: self.nms_iou,
                max_detections: self.max_per_frame,
                ..DecodeOptions::default()
            },
            stride,
        })
    }
}

/// Everything `vitped detect` is told.
#[derive(clap::Args, Clone, Debug)]
pub struct DetectArgs {
    /// A folder of frames (.jpg/.png): frame k is the k-th file in natural name order (frame_2 before frame_10)
    #[arg(long, conflicts_with = "video", required_unless_present = "video")]
    pub frames: Option<PathBuf>,
    /// A video file, decoded by the `ffmpeg` program, or a live source: a stream URL (udp://, tcp://, rtp://, rtsp://, http://), - for standard input (MPEG-TS, MJPEG or y4m), a camera (/dev/videoN) or a named pipe
    #[arg(long)]
    pub video: Option<PathBuf>,
    /// Where the detections go (MOTChallenge text)
    #[arg(long)]
    pub out: PathBuf,
    /// Also draw each frame's boxes (labelled with their scores) into this folder, as NNNNNN.png
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// A video that ffmpeg decodes with errors, or that holds fewer frames than it announces, is an error (default: a warning)
    #[arg(long)]
    pub strict: bool,
    #[command(flatten)]
    pub detector: DetectorArgs,
}

/// Opens `--frames` or `--video` (`strict`: a damaged or short video is an
/// error, not a warning): a live source (a URL, `-`, a camera, a named
/// pipe) with `live`'s options, as is a file when `live.realtime` is asked
/// for (`force_live`). Ctrl-C ends a live source's wait for its next frame.
pub fn open_source(
    frames: Option<&Path>,
    video: Option<&Path>,
    strict: bool,
    (live, force_live): (LiveOptions, bool),
) -> Result<FrameSource> {
    match (frames, video) {
        (Some(d), None) => FrameSource::folder(d),
        (None, Some(v)) => {
            let name = v.to_string_lossy();
            if !(is_live(&name) || force_live) {
                return FrameSource::video(v, strict);
            }
            let mut source = FrameSource::live(&name, live)?;
            if let Some(l) = source.as_live() {
                l.set_cancel(Box::new(super::interrupt::requested));
            }
            Ok(source)
        }
        _ => Err(Error::field("--frames/--video", "give exactly one of them")),
    }
}

/// How long a detection run took.
pub struct DetectTiming {
    /// Frames detected in.
    pub frames: usize,
    /// Seconds of the whole run, planning the session included.
    pub seconds: f64,
    /// Frames/s after the first batch (the session then planned), where
    /// more than one batch ran: the rate a long video runs at.
    pub planned_rate: Option<f64>,
}

/// Runs the detector over a source with a progress line, drawing overlay
/// frames into `overlay` if given; the detections.
pub fn detect_with_progress(
    det_args: &DetectorArgs,
    source: &mut FrameSource,
    stride: usize,
    backend: &Backend,
    overlay: Option<&Path>,
) -> Result<(Tracks, DetectTiming)> {
    let opts = det_args.options(stride)?;
    let det = det_args.load()?;
    let bar = indicatif::ProgressBar::new_spinner().with_style(
        indicatif::ProgressStyle::with_template("{spinner} detecting: frame {pos} ({per_sec})")
            .expect("static template"),
    );
    let t0 = Instant::now();
    let mut frames = 0usize;
    // When the first batch was handed over: planning is behind it.
    let mut planned: Option<Instant> = None;
    let dets =
        vitped::perception::detector::detect_source(&det, backend, source, &opts, |f, dets| {
            frames += 1;
            planned.get_or_insert_with(Instant::now);
            bar.set_position(f.index as u64);
            if let Some(dir) = overlay {
                let labelled: Vec<_> = dets
                    .iter()
                    .map(|d| vitped::perception::tracks::Detection {
                        track: format!("person {:.2}", d.score),
                        ..d.clone()
                    })
                    .collect();
                let img = vitped::media::overlay::draw_detections(f, &labelled)?;
                let p = dir.join(format!("{:06}.png", f.index));
                img.save(&p)
                    .map_err(|e| Error::data(&p, format!("cannot write the overlay frame: {e}")))?;
            }
            Ok(())
        })?;
    bar.finish_and_clear();
    let after = frames.saturating_sub(opts.batch.max(1));
    let planned_rate = planned
        .filter(|_| after > 0)
        .map(|t| after as f64 / t.elapsed().as_secs_f64().max(1e-9));
    let timing = DetectTiming {
        frames,
        seconds: t0.elapsed().as_secs_f64(),
        planned_rate,
    };
    Ok((dets, timing))
}

/// `vitped detect`.
pub fn run(a: &DetectArgs, device: &DeviceArgs) -> Result<()> {
    vitped::io::check_output_path(&a.out)?;
    a.detector.options(1)?;
    let backend = device.gpu_or_cpu()?;
    if let Some(dir) = &a.overlay {
        if dir.is_file() {
            return Err(Error::data(dir, "is a file; --overlay names a folder"));
        }
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let live = (LiveOptions::default(), false);
    let mut source = open_source(a.frames.as_deref(), a.video.as_deref(), a.strict, live)?;
    let (dets, t) =
        detect_with_progress(&a.detector, &mut source, 1, &backend, a.overlay.as_deref())?;
    for w in source.warnings() {
        eprintln!("warning: {}", super::flags::in_flags(&w.to_string()));
    }
    vitped::io::write_atomically(&a.out, dets.mot_text(false).as_bytes())?;
    let planned = t
        .planned_rate
        .map_or(String::new(), |r| format!("; {r:.1} after planning"));
    println!(
        "{} person boxes in {} frames ({:.1} frames/s on {}{planned}): {}",
        dets.boxes(),
        t.frames,
        t.frames as f64 / t.seconds.max(1e-9),
        backend.name(),
        a.out.display()
    );
    Ok(())
}
