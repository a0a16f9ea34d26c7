//! The `vitped` command line.

mod bench;
mod commands;
mod context;
mod detect;
mod device;
pub mod flags;
pub mod interrupt;
mod jaad;
mod jsonl;
mod outputs;
mod overlays;
mod predict;
mod profile;
mod rowfile;
mod sinks;

use clap::{Parser, Subcommand, ValueEnum};

pub use commands::run;
pub use device::{DeviceArgs, PlanArgs};

/// `--weights`' model, or the shipped pixel-path model (said on stderr).
///
/// # Errors
/// The file's errors, naming it.
pub fn load_model(weights: Option<&std::path::Path>) -> vitped::Result<vitped::Model> {
    match weights {
        Some(w) => vitped::Model::load(w),
        None => {
            eprintln!(
                "notice: no --weights given: using the shipped pixel model, {}: boxes, each \
                 pedestrian's orientation from MoveNet's keypoints, stop signs and traffic lights \
                 from the detector (the best shipped model that runs from pixels; \
                 --weights weights/bbox-only-jaad_all.safetensors runs the box model alone)",
                vitped::io::assets::PIXEL_MODEL_NAME
            );
            vitped::Model::shipped_pixel()
        }
    }
}

/// `rel` below the data folder: `explicit`, beside the executable, an
/// install root's share/vitped, or the checkout this binary was built from.
///
/// # Errors
/// [`vitped::Error::Missing`] naming every place it looked.
pub fn find_data(
    explicit: Option<&std::path::Path>,
    rel: &str,
) -> vitped::Result<std::path::PathBuf> {
    let exe = std::env::current_exe().ok();
    let dirs = vitped::io::assets::search_path(
        explicit,
        exe.as_deref(),
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")),
    );
    vitped::io::assets::find(&dirs, rel).map_err(|tried| vitped::Error::Missing {
        path: std::path::PathBuf::from(rel),
        hint: format!(
            "looked in {}; pass --data DIR (or VITPED_DATA) naming a folder that holds it",
            tried
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    })
}

use vitped::data::sequences::{Split, Subset};
use vitped::gpu::WgpuBackend;

/// Where `demo` writes unless told, relative to the working directory.
pub const DEFAULT_DEMO_OUT: &str = "target/demo";

#[derive(Parser)]
#[command(
    name = "vitped",
    version,
    about = "Run VIT-Ped pedestrian crossing-intention models on GPUs (WGSL) or the CPU",
    long_about = None,
    after_help = "The model format, the JAAD protocol and the input limits are documented in the \
                  repository: docs/FORMAT.md, docs/JAAD.md, docs/LIMITS.md (and docs/ARCHITECTURE.md)."
)]
/// The parsed command line.
pub struct Cli {
    /// The subcommand.
    #[command(subcommand)]
    pub command: Command,
}

/// Where a command runs its model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BackendArg {
    /// A hardware GPU if there is one, else the CPU backend (a software
    /// adapter such as lavapipe is slower than the CPU backend; ask for it with `gpu`)
    Auto,
    /// Any wgpu adapter (the best one found, software ones included)
    Gpu,
    /// The fast CPU backend (SIMD kernels on every core; needs no adapter)
    Cpu,
    /// The reference backend: plain scalar loops on one thread, the spec's
    /// graph as written; slow, for checking a result
    Reference,
    /// The GPU, then the CPU, and the largest difference between them
    Both,
    /// A Vulkan adapter only
    Vulkan,
    /// A Metal adapter only (macOS)
    Metal,
    /// A DirectX 12 adapter only (Windows)
    Dx12,
    /// An OpenGL adapter only
    Gl,
}

impl BackendArg {
    /// The one wgpu backend this names, if it names one.
    pub fn wgpu(self) -> Option<WgpuBackend> {
        match self {
            BackendArg::Vulkan => Some(WgpuBackend::Vulkan),
            BackendArg::Metal => Some(WgpuBackend::Metal),
            BackendArg::Dx12 => Some(WgpuBackend::Dx12),
            BackendArg::Gl => Some(WgpuBackend::Gl),
            _ => None,
        }
    }
}

/// How `vitped run` prints its results.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum OutputFormat {
    /// One probability per line
    Text,
    /// `sample,id,start_frame,probability` with a header (ids where the inputs carry them)
    Csv,
    /// A JSON array of objects with the same fields
    Json,
}

/// Which JAAD windows a command reads.
#[derive(clap::Args, Clone, Debug)]
pub struct SplitArgs {
    /// The JAAD folder (annotations/, annotations_vehicle/, annotations_attributes/, split_ids/)
    #[arg(long)]
    pub jaad: std::path::PathBuf,
    /// all (jaad_all) or beh (jaad_beh)
    #[arg(long, default_value = "all", value_parser = subset_parser())]
    pub subset: Subset,
    /// Which split list of split_ids/default/
    #[arg(long, default_value = "test", value_parser = split_parser())]
    pub split: Split,
}

/// `--subset`: the library's names, listed in `--help`.
fn subset_parser() -> impl clap::builder::TypedValueParser<Value = Subset> {
    use clap::builder::PossibleValue;
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new([
        PossibleValue::new("all").help("jaad_all: every pedestrian track"),
        PossibleValue::new("beh")
            .help("jaad_beh: tracks with behaviour annotations (ids ending in `b`)"),
    ])
    .map(|s| Subset::parse(&s).unwrap_or(Subset::All))
}

/// `--split`: the library's names, listed in `--help`.
fn split_parser() -> impl clap::builder::TypedValueParser<Value = Split> {
    use clap::builder::PossibleValue;
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new([
        PossibleValue::new("train").help("`train.txt`"),
        PossibleValue::new("val").help("`val.txt`"),
        PossibleValue::new("test").help("`test.txt`"),
    ])
    .map(|s| Split::parse(&s).unwrap_or(Split::Test))
}

/// The subcommands; each one's doc comment is its `--help`.
#[derive(Subcommand)]
#[allow(missing_docs)] // flattened flag groups (`device`, `data`, `args`) document their own flags
pub enum Command {
    /// List every GPU adapter wgpu finds, its limits and features, and which one would be used
    Info {
        #[command(flatten)]
        device: DeviceArgs,
    },
    /// Run a model over inputs from a .safetensors file (tensors keyed by stream name)
    Run {
        /// The model (.safetensors with a vitped.config)
        #[arg(long)]
        weights: std::path::PathBuf,
        /// Inputs: one tensor per stream, [N, ...] as in MODEL.md section 2
        #[arg(long)]
        inputs: std::path::PathBuf,
        /// Write `probability [N]` here (.safetensors) instead of printing
        #[arg(long)]
        out: Option<std::path::PathBuf>,
        /// How to print the probabilities: one per line, CSV or JSON (with the
        /// sample index, and the ids and start frames of `vitped dataset` files)
        #[arg(long, value_enum, default_value_t = OutputFormat::Text)]
        format: OutputFormat,
        /// Samples per GPU submission
        #[arg(long, default_value_t = 32)]
        batch: usize,
        #[command(flatten)]
        device: DeviceArgs,
    },
    /// Show a model's or a detector's config, parameters, FLOPs and tensors
    Inspect {
        /// A model file (vitped-1) or a detector file (vitped-detector-1)
        weights: std::path::PathBuf,
    },
    /// Write a model with seeded random weights (PyTorch-like init) from a config
    Init {
        /// A vitped-1 config (JSON), e.g. weights/configs/bbox-only.json
        #[arg(long)]
        config: std::path::PathBuf,
        /// Seed of the random weights
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Where to write the model (.safetensors)
        #[arg(long)]
        out: std::path::PathBuf,
    },
    /// Export the benchmark's sequences of a JAAD split as tensors (inputs keyed by stream name, labels, ids)
    Dataset {
        #[command(flatten)]
        data: SplitArgs,
        /// The features are made for this model's non-visual streams (default: `bbox` = bbox, and `nonvisual` = bbox, center, speed one-hot)
        #[arg(long)]
        weights: Option<std::path::PathBuf>,
        /// As --weights, from a config (JSON) before there are weights, e.g. for training
        #[arg(long, conflicts_with = "weights")]
        config: Option<std::path::PathBuf>,
        /// Where to write the windows (.safetensors)
        #[arg(long)]
        out: std::path::PathBuf,
    },
    /// Evaluate a model on a JAAD split: windows, positives, accuracy, balanced
    /// accuracy, ROC AUC, F1, precision, recall (docs/JAAD.md)
    ///
    /// Two AUCs are reported and named apart: "balanced accuracy" is what the
    /// VIT-Ped paper's tables and the benchmark's code call "AUC"
    /// (roc_auc_score on predictions rounded at 0.5, i.e. (TPR + TNR) / 2);
    /// "ROC AUC" is the area under the ROC curve of the probabilities.
    Eval {
        #[command(flatten)]
        data: SplitArgs,
        /// The model
        #[arg(long)]
        weights: std::path::PathBuf,
        /// Write one row per sample: video,pedestrian,start_frame,label,probability
        #[arg(long)]
        predictions: Option<std::path::PathBuf>,
        /// Draw the ROC and precision-recall curves, with the operating point at 0.5, into this PNG
        #[arg(long)]
        plot: Option<std::path::PathBuf>,
        /// Print one JSON object (model, subset, split, backend, version, metrics) instead of a table
        #[arg(long)]
        json: bool,
        /// Samples per submission
        #[arg(long, default_value_t = 64)]
        batch: usize,
        /// Evaluate a model that reads appearance features (`orientation`, `carrying`) on
        /// jaad_all anyway: JAAD annotates the appearance of every behaviour-annotated
        /// pedestrian but of only some others, so there the presence of an annotation gives
        /// the label away (docs/JAAD.md)
        #[arg(long)]
        allow_appearance_leak: bool,
        /// Also score the model with its `orientation` as a camera gives it: each annotated
        /// orientation replaced, frame by frame, by a draw from the estimator's confusion
        /// matrix: `vtest` (measured on labelled vtest.avi pedestrians, docs/POSE.md) or a
        /// CSV of counts (header `label,front,back,left,right,none`). Prints the mean and
        /// standard deviation over --noise-draws seeded draws (docs/JAAD.md, "From a camera")
        #[arg(long, value_name = "vtest|FILE")]
        orientation_noise: Option<String>,
        /// Draws of --orientation-noise
        #[arg(long, default_value_t = 5, requires = "orientation_noise")]
        noise_draws: usize,
        /// The first draw's seed (the others follow it)
        #[arg(long, default_value_t = 0, requires = "orientation_noise")]
        noise_seed: u64,
        #[command(flatten)]
        device: DeviceArgs,
    },
    /// The main job: the shipped pixel-path model scored on all jaad_beh test
    /// windows (tests/fixtures/jaad-windows: README's row), then over real
    /// footage (the vtest excerpt: the detector, the tracker, the pose
    /// estimator and each pedestrian's orientation → a probability per
    /// pedestrian and frame, drawn on overlay frames, and what the camera told
    /// the model in context.csv) (a hardware GPU if there is one, else the CPU
    /// backend; `--backend gpu` takes lavapipe too)
    Demo {
        /// A JAAD folder to score the model on instead, all its jaad_beh test windows
        /// (default: the shipped windows; for another model, whose features they do not
        /// hold, the excerpt tests/fixtures/jaad-excerpt of the data folder, which
        /// measures nothing)
        #[arg(long)]
        jaad: Option<std::path::PathBuf>,
        /// The model (default: the shipped weights/pixel-jaad_beh.safetensors, built into vitped)
        #[arg(long)]
        weights: Option<std::path::PathBuf>,
        /// The folder holding tests/fixtures/ (the demo's footage and JAAD windows); default: the
        /// checkout beside the executable, INSTALL_ROOT/share/vitped, or the checkout it was built from
        #[arg(long, env = "VITPED_DATA")]
        data: Option<std::path::PathBuf>,
        /// Where the real-footage part writes its CSV and overlay frames (each run replaces the last run's)
        #[arg(long, default_value = DEFAULT_DEMO_OUT)]
        out: std::path::PathBuf,
        #[command(flatten)]
        device: DeviceArgs,
    },
    /// Frames and tracks in, a crossing probability per track and frame out:
    /// OUT/predictions.csv (frame,track,probability) and OUT/overlay/NNNNNN.png
    /// (boxes red when p ≥ 0.5, green below, grey while a window fills)
    ///
    /// Each window is the model's `frames` samples at the rate it was trained
    /// at (its config's `fps`, 30 for the shipped models), placed by time
    /// among the frames a track was seen in and blended between them, so any
    /// camera rate, a jittery or a dropping one, gives the windows the model
    /// learned (docs/STREAMING.md, "Windows"). Live sources (a stream URL, -,
    /// a camera) are read as they come (docs/STREAMING.md, "Live sources").
    /// Frames do not give the ego vehicle's speed: models that read it get
    /// --ego-action for every frame.
    Predict {
        #[command(flatten)]
        args: predict::PredictArgs,
        #[command(flatten)]
        device: DeviceArgs,
    },
    /// Frames in, person detections out: the shipped NanoDet-g (converted
    /// from TF.js, docs/DETECTOR.md) on the engine, written as MOTChallenge
    /// detections (`frame,-1,left,top,width,height,score,-1,-1,-1`, 1-based
    /// frames) that `vitped track` links into tracks
    Detect {
        #[command(flatten)]
        args: detect::DetectArgs,
        #[command(flatten)]
        device: DeviceArgs,
    },
    /// Detections in, tracks out: SORT (a constant-velocity Kalman filter per
    /// track, Hungarian matching on IoU) with ByteTrack's second matching of
    /// weak detections and one coasted frame (docs/TRACKER.md) over
    /// MOTChallenge detections
    /// (`frame,-1,left,top,width,height,score,...`, 1-based frames), written
    /// as MOTChallenge tracks (`frame,id,left,top,width,height,score,-1,-1,-1`)
    /// that `vitped predict --tracks` reads
    Track {
        #[command(flatten)]
        args: TrackArgs,
    },
    /// Time presets (seeded random weights, synthetic inputs) per backend and
    /// batch: warm-up, then timed runs; median and spread, clips/s, GFLOP/s,
    /// GPU time share, and GPU/CPU throughput with the largest difference
    Bench {
        #[command(flatten)]
        args: bench::BenchArgs,
    },
    /// Where a model's time goes: every op run once per profiled run, each
    /// kernel timed apart (GPU: a timed compute pass per dispatch; CPU: the
    /// op's wall time, the batch as one plan). Prints the time per op kind,
    /// per kernel, and the slowest ops; medians over --runs. GFLOP/s counts
    /// each op's direct arithmetic, so a convolution that runs by Winograd
    /// (fewer multiplies) can read above the CPU's peak
    Profile {
        #[command(flatten)]
        args: profile::ProfileArgs,
        #[command(flatten)]
        device: DeviceArgs,
    },
}

/// `vitped track`'s flags.
#[derive(clap::Args, Debug)]
pub struct TrackArgs {
    /// The detections (MOTChallenge text; the id column is ignored)
    #[arg(long)]
    pub detections: std::path::PathBuf,
    /// Where the tracks go
    #[arg(long)]
    pub out: std::path::PathBuf,
    /// Frames a track may go unmatched before it ends
    #[arg(long, default_value_t = 3)]
    pub max_age: usize,
    /// Consecutive matches before a track is reported
    #[arg(long, default_value_t = 3)]
    pub min_hits: usize,
    /// Least IoU between a track's predicted box and its detection
    #[arg(long, default_value_t = 0.3)]
    pub iou: f64,
    /// Detections scoring below this are ignored
    #[arg(long, default_value_t = 0.1)]
    pub min_score: f64,
    /// Detections scoring at least this are matched first and start
    /// tracks; weaker ones only extend a track the strong ones left
    /// (ByteTrack). --high-score 0 matches every detection at once (SORT)
    #[arg(long, default_value_t = 0.35)]
    pub high_score: f64,
    /// Least IoU of a weak detection's match
    #[arg(long, default_value_t = 0.5)]
    pub low_iou: f64,
    /// Frames a confirmed track that missed its detection is still
    /// written, on its predicted box with score 0 (0: never)
    #[arg(long, default_value_t = 1)]
    pub coast: usize,
}
