//! `vitped dataset` and `vitped eval`: the JAAD benchmark from the command line.

use std::collections::{BTreeMap, HashMap};
use std::fmt::Write;
use std::path::Path;

use super::SplitArgs;
use vitped::config::{Config, Feature};
use vitped::data::features::{default_specs, model_specs, needs_context, stream_inputs};
use vitped::data::sequences::{windows_with, Split, Subset, OBSERVE};
use vitped::error::{Error, Result};
use vitped::io::tensor::Tensor;
use vitped::metrics::{curves, evaluate};
use vitped::model::Model;
use vitped::runtime::backend::{max_abs_diff, Backend};
use vitped::runtime::session::Session;

/// Where `vitped dataset` takes its feature list from.
pub enum FeatureSource<'a> {
    Weights(&'a Path),
    Config(&'a Path),
    Default,
}

/// JAAD windows hold `OBSERVE` frames: a model that takes another count
/// cannot read them.
fn check_frames(config: &Config, what: &Path) -> Result<()> {
    for m in config.members() {
        if m.frames != OBSERVE {
            return Err(Error::Unsupported(format!(
                "{}: the model takes {} frames, but JAAD benchmark windows hold {OBSERVE} (docs/JAAD.md)",
                what.display(),
                m.frames
            )));
        }
    }
    Ok(())
}

pub fn dataset(data: &SplitArgs, source: FeatureSource, out: &Path) -> Result<()> {
    vitped::io::check_output_path(out)?;
    let specs = match source {
        FeatureSource::Weights(p) => {
            let c = Model::load(p)?.config;
            check_frames(&c, p)?;
            model_specs(&c)?
        }
        FeatureSource::Config(p) => {
            let c = Config::from_file(p)?;
            check_frames(&c, p)?;
            model_specs(&c)?
        }
        FeatureSource::Default => default_specs(),
    };
    let ws = windows_with(&data.jaad, data.subset, data.split, needs_context(&specs))?;
    let mut t = stream_inputs(&ws, &specs)?;
    let n = ws.len();
    t.insert(
        "label".into(),
        Tensor::new(vec![n], ws.iter().map(|w| f32::from(w.label)).collect()),
    );
    t.insert(
        "start_frame".into(),
        Tensor::new(vec![n], ws.iter().map(|w| w.start_frame as f32).collect()),
    );
    // Ids as text in the metadata: safetensors holds numbers only.
    let ids: Vec<String> = ws
        .iter()
        .map(|w| format!("{}/{}", w.video, w.pedestrian))
        .collect();
    let meta = HashMap::from([
        (
            "vitped.samples".to_string(),
            serde_json::to_string(&ids).unwrap(),
        ),
        (
            "vitped.note".to_string(),
            "pose features are zeros: JAAD pose data is not available".to_string(),
        ),
    ]);
    vitped::io::write(out, &t, meta)?;
    eprintln!(
        "wrote {} windows ({} positive) to {}",
        n,
        ws.iter().filter(|w| w.label == 1).count(),
        out.display()
    );
    Ok(())
}

/// Samples per progress step: big enough that the bar costs nothing.
const PROGRESS_CHUNK: usize = 512;

/// `session.predict` in chunks, with a progress bar on stderr (drawn only on a terminal).
fn predict_with_progress(
    session: &mut Session,
    inputs: &BTreeMap<String, Tensor>,
    n: usize,
) -> Result<Vec<f32>> {
    let bar = indicatif::ProgressBar::new(n as u64).with_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} windows ({eta})")
            .expect("static template")
            .progress_chars("=> "),
    );
    bar.set_message("predicting");
    let mut out = Vec::with_capacity(n);
    let mut at = 0;
    while at < n {
        let end = (at + PROGRESS_CHUNK).min(n);
        let chunk: BTreeMap<String, Tensor> = inputs
            .iter()
            .map(|(k, t)| (k.clone(), t.rows(at, end)))
            .collect();
        let p = session.predict(&chunk).map_err(|e| match e {
            // Samples count from the chunk's start; the caller's from 0.
            Error::Sample { sample, reason } => Error::Sample {
                sample: sample + at,
                reason,
            },
            e => e,
        })?;
        out.extend(p.probability);
        bar.set_position(end as u64);
        at = end;
    }
    bar.finish_and_clear();
    Ok(out)
}

pub fn eval(
    data: &SplitArgs,
    weights: &Path,
    opts: &EvalOptions,
    backends: &[Backend],
) -> Result<()> {
    let subset = data.subset;
    let batch = super::device::check_batch(opts.batch)?;
    for p in [opts.predictions, opts.plot].into_iter().flatten() {
        vitped::io::check_output_path(p)?;
    }
    let model = Model::load(weights)?;
    check_frames(&model.config, weights)?;
    let specs = model_specs(&model.config)?;
    if specs.iter().any(|s| s.features.contains(&Feature::Pose)) {
        eprintln!("notice: pose features are zeros (JAAD pose data is not available)");
    }
    check_appearance_leak(&specs, subset, weights, opts.allow_appearance_leak)?;
    let ws = windows_with(&data.jaad, subset, data.split, needs_context(&specs))?;
    if ws.is_empty() {
        return Err(Error::data(
            &data.jaad,
            format!(
                "{} {} has no benchmark windows: nothing to evaluate",
                subset.name(),
                data.split.name()
            ),
        ));
    }
    let inputs = stream_inputs(&ws, &specs)?;
    let mut runs = Vec::new();
    for backend in backends {
        let mut session = Session::new(&model, backend, batch.min(ws.len()), &[])?;
        let probs = predict_with_progress(&mut session, &inputs, ws.len())
            .map_err(|e| name_window(e, &data.jaad, &ws))?;
        runs.push(probs);
    }
    let diff = match &runs[..] {
        [gpu, cpu] => {
            let d = max_abs_diff(gpu, cpu);
            eprintln!("largest |gpu - cpu| probability difference: {d:e}");
            Some(d)
        }
        _ => None,
    };
    let probs = runs.swap_remove(0);
    let labels: Vec<u8> = ws.iter().map(|w| w.label).collect();
    let m = evaluate(&labels, &probs);
    if let Some(p) = opts.predictions {
        write_predictions(p, &ws, &probs)?;
    }
    let name = format!("{} {}", subset.name(), data.split.name());
    if let Some(p) = opts.plot {
        let title = format!(
            "{} on {name} ({} windows, {} positive)",
            weights.file_name().unwrap_or_default().to_string_lossy(),
            m.samples,
            m.positives
        );
        vitped::metrics::plots::roc_pr(p, &title, &curves(&labels, &probs), &m)?;
        eprintln!("wrote {}", p.display());
    }
    let noisy = match &opts.noise {
        Some(n) => Some((
            n,
            noisy_runs(n, &ws, &specs, &model, (&backends[0], batch))?,
        )),
        None => None,
    };
    report(data, weights, &backends[0], &m, diff, opts.json, noisy);
    Ok(())
}

/// A sample's error as the JAAD window it is.
fn name_window(e: Error, jaad: &Path, ws: &[vitped::data::sequences::Window]) -> Error {
    match e {
        Error::Sample { sample, reason } => {
            let w = &ws[sample];
            Error::data(
                jaad,
                format!(
                    "video {}, pedestrian {}, window from frame {}: {reason}",
                    w.video, w.pedestrian, w.start_frame
                ),
            )
        }
        e => e,
    }
}

/// `--predictions`: one row per window.
fn write_predictions(
    p: &Path,
    ws: &[vitped::data::sequences::Window],
    probs: &[f32],
) -> Result<()> {
    let mut csv = String::from("video,pedestrian,start_frame,label,probability\n");
    for (w, pr) in ws.iter().zip(probs) {
        let _ = writeln!(
            csv,
            "{},{},{},{},{pr}",
            w.video, w.pedestrian, w.start_frame, w.label
        );
    }
    vitped::io::write_atomically(p, csv.as_bytes())
}

/// The metrics, as a table line or one JSON object.
fn report(
    data: &SplitArgs,
    weights: &Path,
    backend: &Backend,
    m: &vitped::metrics::Metrics,
    diff: Option<f32>,
    json: bool,
    noisy: Option<(&Noise, Vec<vitped::metrics::Metrics>)>,
) {
    let (subset, name) = (
        data.subset,
        format!("{} {}", data.subset.name(), data.split.name()),
    );
    if !json {
        println!("{} on {name} ({})", weights.display(), backend.name());
        println!("{}", metrics_line(m));
    }
    let noise = noisy.map(|(n, ms)| noise_report(n, &ms, json));
    if json {
        println!(
            "{}",
            serde_json::json!({
                "vitped_version": env!("CARGO_PKG_VERSION"),
                "model": weights.display().to_string(),
                "subset": subset.name(),
                "split": data.split.name(),
                "backend": backend.name(),
                "samples": m.samples,
                "positives": m.positives,
                "accuracy": m.accuracy,
                "balanced_accuracy": m.balanced_accuracy,
                "balanced_accuracy_is": "the paper's \"AUC\" (roc_auc_score on predictions rounded at 0.5)",
                "roc_auc": m.roc_auc,
                "f1": m.f1,
                "precision": m.precision,
                "recall": m.recall,
                "max_gpu_cpu_difference": diff,
                "orientation_noise": noise,
            })
        );
    }
}

/// The metrics on one line, with both AUCs named unambiguously.
fn metrics_line(m: &vitped::metrics::Metrics) -> String {
    format!(
        "windows {}  positives {}  accuracy {:.3}  balanced accuracy (paper \"AUC\") {:.3}  ROC AUC {:.3}  \
         F1 {:.3}  precision {:.3}  recall {:.3}",
        m.samples, m.positives, m.accuracy, m.balanced_accuracy, m.roc_auc, m.f1, m.precision, m.recall
    )
}

/// What `vitped eval` writes besides its table.
pub struct EvalOptions<'a> {
    pub predictions: Option<&'a Path>,
    pub plot: Option<&'a Path>,
    pub json: bool,
    pub batch: usize,
    /// Evaluate an appearance-feature model on jaad_all anyway.
    pub allow_appearance_leak: bool,
    /// Score it again with orientation drawn as a camera gives it.
    pub noise: Option<Noise>,
}

/// `--orientation-noise`: the confusion, the draws and the first seed.
pub struct Noise {
    confusion: vitped::data::noise::Confusion,
    name: String,
    draws: usize,
    seed: u64,
}

impl Noise {
    /// `vtest` or a confusion file, checked.
    pub fn of(source: &str, draws: usize, seed: u64) -> Result<Self> {
        if draws < 2 {
            return Err(Error::field("--noise-draws", "needs at least 2 (a spread)"));
        }
        let confusion = match source {
            "vtest" => vitped::data::noise::Confusion::vtest(),
            path => vitped::data::noise::Confusion::read(Path::new(path))?,
        };
        Ok(Noise {
            confusion,
            name: source.to_string(),
            draws,
            seed,
        })
    }
}

/// Each draw's metrics: `ws`' orientation redrawn from `noise`, predicted
/// on the first backend.
fn noisy_runs(
    noise: &Noise,
    ws: &[vitped::data::sequences::Window],
    specs: &[vitped::data::features::FeatureSpec],
    model: &Model,
    (backend, batch): (&Backend, usize),
) -> Result<Vec<vitped::metrics::Metrics>> {
    let reads = |f| specs.iter().any(|s| s.features.contains(&f));
    if !reads(Feature::Orientation) {
        return Err(Error::field(
            "--orientation-noise",
            "the model reads no `orientation` feature",
        ));
    }
    let session = &mut Session::new(model, backend, ws.len().min(batch), &[])?;
    let labels: Vec<u8> = ws.iter().map(|w| w.label).collect();
    (0..noise.draws)
        .map(|d| {
            let mut drawn = ws.to_vec();
            noise.confusion.redraw(&mut drawn, noise.seed + d as u64);
            let inputs = stream_inputs(&drawn, specs)?;
            let probs = predict_with_progress(session, &inputs, drawn.len())?;
            Ok(evaluate(&labels, &probs))
        })
        .collect()
}

/// Mean and standard deviation (n − 1) of one metric over the draws.
fn spread(
    ms: &[vitped::metrics::Metrics],
    f: impl Fn(&vitped::metrics::Metrics) -> f64,
) -> (f64, f64) {
    let v: Vec<f64> = ms.iter().map(f).collect();
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (v.len() - 1).max(1) as f64;
    (mean, var.sqrt())
}

/// The noisy draws' line (or JSON object).
fn noise_report(noise: &Noise, ms: &[vitped::metrics::Metrics], json: bool) -> serde_json::Value {
    type Metric = fn(&vitped::metrics::Metrics) -> f64;
    let named: [(&str, Metric); 6] = [
        ("accuracy", |m| m.accuracy),
        ("balanced_accuracy", |m| m.balanced_accuracy),
        ("roc_auc", |m| m.roc_auc),
        ("f1", |m| m.f1),
        ("precision", |m| m.precision),
        ("recall", |m| m.recall),
    ];
    let mut o =
        serde_json::json!({"confusion": noise.name, "draws": noise.draws, "seed": noise.seed});
    let mut line = Vec::new();
    for (name, f) in named {
        let (mean, sd) = spread(ms, f);
        o[name] = serde_json::json!({"mean": mean, "sd": sd});
        line.push(format!("{} {mean:.3} ± {sd:.3}", name.replace('_', " ")));
    }
    if !json {
        println!(
            "orientation from a camera ({} confusion, {} draws from seed {}): {}",
            noise.name,
            noise.draws,
            noise.seed,
            line.join("  ")
        );
    }
    o
}

/// An appearance-feature model on jaad_all is refused unless `allowed`:
/// JAAD annotates the appearance of every behaviour-annotated pedestrian but
/// of only some others, so whether the annotation is there tells the label.
fn check_appearance_leak(
    specs: &[vitped::data::features::FeatureSpec],
    subset: Subset,
    weights: &Path,
    allowed: bool,
) -> Result<()> {
    let reads = |f: Feature| specs.iter().any(|s| s.features.contains(&f));
    let read: Vec<&str> = [Feature::Orientation, Feature::Carrying]
        .into_iter()
        .filter(|&f| reads(f))
        .map(Feature::name)
        .collect();
    if subset != Subset::All || read.is_empty() {
        return Ok(());
    }
    if allowed {
        eprintln!(
            "notice: --allow-appearance-leak: the model reads {} on jaad_all, where the presence \
             of an appearance annotation gives the label away; its metrics overstate it",
            read.join(" and ")
        );
        return Ok(());
    }
    Err(Error::Unsupported(format!(
        "{}: the model reads {}, and on jaad_all JAAD annotates the appearance of every \
         behaviour-annotated pedestrian but of only some others, so the presence of an \
         annotation gives the label away (docs/JAAD.md). Evaluate it on --subset beh, or pass \
         --allow-appearance-leak to evaluate it anyway",
        weights.display(),
        read.join(" and ")
    )))
}

/// Where `vitped demo` finds its JAAD part, below a data folder.
pub const DEMO_JAAD: &str = "tests/fixtures/jaad-excerpt";

/// The shipped pixel model's inputs for every jaad_beh test window, as
/// `vitped dataset` writes them, below a data folder.
pub const DEMO_WINDOWS: &str = "tests/fixtures/jaad-windows/pixel-jaad_beh-test.safetensors";

/// The demo's JAAD part on the whole jaad_beh test split, from the windows
/// file at `path`, where it holds every input `model` reads (else
/// `Ok(false)`: another model's features are not in it).
pub fn demo_windows(path: &Path, model: &Model, backend: &mut Backend) -> Result<bool> {
    let file = vitped::io::read(path)?;
    let n = file.tensors.get("label").map_or(0, |t| t.data.len());
    let mut inputs = BTreeMap::new();
    for (name, shape) in model.inputs() {
        match file.tensors.get(&name) {
            Some(t) if t.shape[0] == n && t.shape[1..] == shape[..] => {
                inputs.insert(name, t.clone())
            }
            _ => return Ok(false),
        };
    }
    let labels: Vec<u8> = file.tensors["label"]
        .data
        .iter()
        .map(|&l| l as u8)
        .collect();
    let run = |backend: &Backend| -> Result<(Vec<f32>, f64)> {
        let mut session = Session::new(model, backend, n.min(256), &[])?;
        let probs = session.predict(&inputs)?.probability;
        Ok((probs, session.last_wall_seconds))
    };
    let (probs, seconds) = super::device::with_cpu_fallback(backend, run)?;
    let videos = file.metadata.get("vitped.samples");
    let videos = videos.and_then(|s| serde_json::from_str::<Vec<String>>(s).ok());
    println!(
        "{} on all {n} jaad_beh test windows of JAAD's {} test videos (their annotations, as \
         `vitped dataset` writes them: {})",
        model.config.name().unwrap_or("model"),
        videos.map_or(0, |ids| distinct_videos(&ids)),
        path.display(),
    );
    println!("backend: {}", backend.name());
    println!("{}", metrics_line(&evaluate(&labels, &probs)));
    println!(
        "(README's row for the model: the same windows, `vitped eval --subset beh --split test`)"
    );
    timings(model, backend, &inputs, (&probs, seconds))?;
    Ok(true)
}

/// Each pedestrian's windows' probabilities on one line.
fn print_windows(ws: &[vitped::data::sequences::Window], probs: &[f32]) {
    println!("probability of crossing per window (! = wrong side of 0.5), oldest window first");
    println!(
        "{:<11} {:<11} {:>5}  windows",
        "video", "pedestrian", "truth"
    );
    let mut i = 0;
    while i < ws.len() {
        let (v, ped, label) = (&ws[i].video, &ws[i].pedestrian, ws[i].label);
        let mut cells = Vec::new();
        while i < ws.len() && ws[i].video == *v && ws[i].pedestrian == *ped {
            let p = probs[i];
            let wrong = (p >= 0.5) != (label == 1);
            cells.push(format!("{p:.2}{}", if wrong { "!" } else { " " }));
            i += 1;
        }
        println!("{v:<11} {ped:<11} {label:>5}  {}", cells.join(" "));
    }
}

fn distinct_videos(ids: &[String]) -> usize {
    let videos: std::collections::BTreeSet<&str> =
        ids.iter().filter_map(|i| i.split('/').next()).collect();
    videos.len()
}

/// The main job: a trained model over real JAAD tracks, per pedestrian and
/// window, then the metrics; on a GPU where there is one, checked against the CPU.
pub fn demo(jaad: &Path, model: &Model, backend: &mut Backend) -> Result<()> {
    if !jaad.exists() {
        return Err(Error::Missing {
            path: jaad.to_path_buf(),
            hint: "pass --jaad DIR".into(),
        });
    }
    let specs = model_specs(&model.config)?;
    // jaad_beh: its pedestrians all carry appearance records, so a model
    // reading orientation learns nothing from their presence (docs/JAAD.md).
    let ws = windows_with(jaad, Subset::Beh, Split::Test, needs_context(&specs))?;
    if ws.is_empty() {
        return Err(Error::data(jaad, "no benchmark windows in the test split"));
    }
    let inputs = stream_inputs(&ws, &specs)?;
    let batch = ws.len().min(256);
    let run = |backend: &Backend| -> Result<(Vec<f32>, f64)> {
        let mut session = Session::new(model, backend, batch, &[])?;
        let probs = session.predict(&inputs)?.probability;
        Ok((probs, session.last_wall_seconds))
    };
    let (probs, seconds) = super::device::with_cpu_fallback(backend, run)?;
    let backend = &*backend;

    println!(
        "{} ({} parameters) on {} jaad_beh windows of JAAD test videos in {}",
        model.config.name().unwrap_or("model"),
        model.parameter_count(),
        ws.len(),
        jaad.display()
    );
    println!("backend: {}", backend.name());
    print_windows(&ws, &probs);
    let labels: Vec<u8> = ws.iter().map(|w| w.label).collect();
    let m = evaluate(&labels, &probs);
    println!("{}", metrics_line(&m));
    println!(
        "note: {} windows of {} cannot measure accuracy (they show the model running); its \
         accuracy is `vitped eval` on a whole test split",
        ws.len(),
        match distinct_videos(&ws.iter().map(|w| w.video.clone()).collect::<Vec<_>>()) {
            1 => "one video".to_string(),
            v => format!("{v} videos"),
        }
    );
    timings(model, backend, &inputs, (&probs, seconds))
}

/// The run's time, and on a GPU the CPU backend's beside it with the
/// largest difference.
fn timings(
    model: &Model,
    backend: &Backend,
    inputs: &BTreeMap<String, Tensor>,
    (probs, seconds): (&[f32], f64),
) -> Result<()> {
    let n = probs.len();
    if backend.is_gpu() {
        let cpu_backend = Backend::cpu().with_options(backend.options.clone());
        let mut cpu = Session::new(model, &cpu_backend, n.min(256), &[])?;
        let c = cpu.predict(inputs)?.probability;
        let diff = max_abs_diff(&c, probs);
        println!(
            "GPU {:.1} ms, CPU backend {:.1} ms for all {n} windows; max |GPU - CPU| {diff:.1e}",
            seconds * 1e3,
            cpu.last_wall_seconds * 1e3,
        );
    } else {
        println!("CPU backend {:.1} ms for all {n} windows", seconds * 1e3);
    }
    Ok(())
}
