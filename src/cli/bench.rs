//! `vitped bench`: presets (or the detector) × backends × batches, timed
//! by `vitped::bench`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::ProgressBar;

use super::{BackendArg, DeviceArgs};
use vitped::error::{Error, Result};
use vitped::media::frame::Frame;
use vitped::metrics::plots::Bar;
use vitped::metrics::timing::{measure, measure_runs, presets, Runs, Timing};
use vitped::model::presets::synthetic_inputs;
use vitped::model::Model;
use vitped::perception::detector::Detector;
use vitped::rng::Rng;
use vitped::runtime::backend::{max_abs_diff, Backend};
use vitped::runtime::session::Session;

/// What `vitped bench` times, and how.
#[derive(clap::Args, Clone, Debug)]
pub struct BenchArgs {
    /// A preset by name (repeatable; default: all): bbox-only, nonvisual, small-multimodal, spatiotemporal-224, ensemble-3, or a file stem of --configs
    #[arg(long = "preset", value_name = "NAME")]
    pub presets: Vec<String>,
    /// Folder of preset configs (*.json) to time instead of the built-in presets
    #[arg(long)]
    pub configs: Option<PathBuf>,
    /// Time this detector file (vitped-detector-1, e.g. weights/nanodet-g-416.safetensors) instead of presets: frames/s on frames of random pixels made before timing starts, the network and its heads' outputs (a clip is a frame; `vitped detect` also times decoding the frames and the boxes)
    #[arg(long, conflicts_with_all = ["presets", "configs"])]
    pub detector: Option<PathBuf>,
    /// Frame size the detector is fed, WIDTHxHEIGHT (with --detector)
    #[arg(long, default_value = "768x576", value_parser = super::profile::parse_size, requires = "detector")]
    pub frame_size: [usize; 2],
    /// Which backends to time
    #[arg(long, value_enum, default_value_t = BackendArg::Both)]
    pub backend: BackendArg,
    /// Pick the adapter whose name contains this (e.g. llvmpipe, nvidia)
    #[arg(long, env = "WGPU_ADAPTER_NAME")]
    pub adapter: Option<String>,
    /// How plans are made.
    #[command(flatten)]
    pub plan: super::PlanArgs,
    /// Samples per run (repeatable)
    #[arg(long = "batch", default_values_t = vec![1usize, 8])]
    pub batches: Vec<usize>,
    /// Timed runs per (preset, backend, batch), at least: they go on until --min-seconds have passed
    #[arg(long, default_value_t = 20)]
    pub runs: usize,
    /// Seconds of timed runs per (preset, backend, batch), at least (0: exactly --runs)
    #[arg(long, default_value_t = 1.0)]
    pub min_seconds: f64,
    /// Untimed runs first
    #[arg(long, default_value_t = 1)]
    pub warmup: usize,
    /// Print a JSON array, one object per (preset, backend, batch)
    #[arg(long)]
    pub json: bool,
    /// Draw clips/s per preset and backend as a bar chart into this PNG
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

impl BenchArgs {
    /// What each measurement times.
    fn timed(&self) -> Runs {
        Runs {
            warmup: self.warmup,
            runs: self.runs,
            min_seconds: self.min_seconds,
        }
    }

    /// The device flags among these.
    pub fn device(&self) -> DeviceArgs {
        DeviceArgs {
            backend: self.backend,
            adapter: self.adapter.clone(),
            plan: self.plan.clone(),
        }
    }
}

/// One (preset, backend, batch): its timing, or why it could not run.
struct Row {
    preset: String,
    backend: String,
    batch: usize,
    gflop_per_clip: f64,
    result: std::result::Result<Timing, String>,
    probs: Vec<f32>,
}

impl Row {
    /// A row from one timed (preset, backend, batch): its timing and
    /// outputs, or why it could not run.
    fn new(
        preset: &str,
        backend: String,
        batch: usize,
        flop_per_clip: u64,
        run: Result<(Timing, Vec<f32>)>,
    ) -> Row {
        let (result, probs) = match run {
            Ok((t, probs)) => (Ok(t), probs),
            Err(e) => (Err(e.to_string()), Vec::new()),
        };
        Row {
            preset: preset.to_string(),
            backend,
            batch,
            gflop_per_clip: flop_per_clip as f64 / 1e9,
            result,
            probs,
        }
    }
}

fn backends(device: &DeviceArgs) -> Result<Vec<Backend>> {
    match device.backend {
        BackendArg::Both => {
            let mut out = Vec::new();
            match device.gpu() {
                Ok(g) => out.push(g),
                Err(e) => eprintln!(
                    "notice: {}\nnotice: timing the CPU backend only",
                    super::flags::in_flags(&e.to_string())
                ),
            }
            out.push(device.cpu()?);
            Ok(out)
        }
        BackendArg::Cpu | BackendArg::Reference => device.backends(),
        _ => Ok(vec![device.gpu()?]),
    }
}

/// The presets `--preset` names (all without it), refusing unknown names.
fn selected(opts: &BenchArgs) -> Result<Vec<(String, String)>> {
    let mut all = presets(opts.configs.as_deref())?;
    if opts.presets.is_empty() {
        return Ok(all);
    }
    if let Some(p) = opts
        .presets
        .iter()
        .find(|p| !all.iter().any(|(n, _)| n == *p))
    {
        let names: Vec<&str> = all.iter().map(|(n, _)| n.as_str()).collect();
        let place = opts
            .configs
            .as_ref()
            .map_or("the built-in presets".into(), |c| c.display().to_string());
        return Err(Error::field(
            "--preset",
            format!("no preset `{p}` in {place}; known: {}", names.join(", ")),
        ));
    }
    all.retain(|(n, _)| opts.presets.contains(n));
    Ok(all)
}

/// What one `vitped bench` times.
enum Target<'a> {
    /// (name, config JSON) of each preset.
    Presets(Vec<(String, String)>),
    /// A detector and the file it came from.
    Detector(Box<Detector>, &'a Path),
}

pub fn bench(opts: &BenchArgs) -> Result<()> {
    let device = &opts.device();
    for &b in &opts.batches {
        super::device::check_batch(b)?;
    }
    if opts.runs == 0 {
        return Err(Error::field("--runs", "must be at least 1"));
    }
    if !(opts.min_seconds.is_finite() && (0.0..=3600.0).contains(&opts.min_seconds)) {
        return Err(Error::field(
            "--min-seconds",
            format!("must be seconds in [0, 3600], not {}", opts.min_seconds),
        ));
    }
    if let Some(p) = &opts.plot {
        vitped::io::check_output_path(p)?;
    }
    // What to time is read (and refused) before any adapter is opened.
    let target = match &opts.detector {
        Some(path) => Target::Detector(Box::new(Detector::load(path)?), path),
        None => Target::Presets(selected(opts)?),
    };
    let backends = backends(device)?;
    let progress = ProgressBar::new_spinner();
    let rows = match target {
        Target::Presets(all) => preset_rows(&all, opts, &backends, &progress)?,
        Target::Detector(det, path) => detector_rows(&det, path, opts, &backends, &progress),
    };
    progress.finish_and_clear();
    let adapter = backends
        .iter()
        .find_map(|b| b.gpu_context().map(|c| c.describe()));
    if opts.json {
        print_json(&rows, adapter.as_deref());
    } else {
        if let Some(a) = &adapter {
            println!("gpu: {a}");
        }
        print_table(&rows, opts.detector.is_some());
    }
    if let Some(p) = &opts.plot {
        let bars: Vec<Bar> = rows
            .iter()
            .filter_map(|r| {
                Some(Bar {
                    group: format!("{} b{}", r.preset, r.batch),
                    series: r.backend.clone(),
                    value: r.result.as_ref().ok()?.clips_per_s,
                })
            })
            .collect();
        let title = match &adapter {
            Some(a) => format!("vitped bench: clips per second (log scale); gpu = {a}"),
            None => "vitped bench: clips per second (log scale)".into(),
        };
        vitped::metrics::plots::bars(p, &title, "clips / s", &bars)?;
        eprintln!("wrote {}", p.display());
    }
    Ok(())
}

/// Every (preset, batch, backend) of `all`, timed.
fn preset_rows(
    all: &[(String, String)],
    opts: &BenchArgs,
    backends: &[Backend],
    progress: &ProgressBar,
) -> Result<Vec<Row>> {
    let mut rows = Vec::new();
    for (name, json) in all {
        let model = Model::init(json, 0)?;
        let flop = model.graph(1)?.flops();
        for &batch in &opts.batches {
            let inputs = synthetic_inputs(&model, batch, 1);
            for backend in backends {
                let label = backend_label(backend);
                let run = Session::new(&model, backend, batch, &[]).and_then(|mut s| {
                    let t = measure(&mut s, &inputs, flop, opts.timed(), |i| {
                        tick(progress, name, batch, &label, i, opts.runs)
                    })?;
                    Ok((t, s.predict(&inputs)?.probability))
                });
                rows.push(Row::new(name, label, batch, flop, run));
            }
        }
    }
    Ok(rows)
}

/// The detector at every (batch, backend): a run and its heads' outputs
/// (read in place, as detection reads them) on frames made before the
/// timing starts, so the rate is the network's, as a runtime peer times
/// it; its first head's scores kept for the GPU/CPU difference.
fn detector_rows(
    det: &Detector,
    path: &Path,
    opts: &BenchArgs,
    backends: &[Backend],
    progress: &ProgressBar,
) -> Vec<Row> {
    let [h, w] = opts.frame_size;
    let stem = path.file_stem().unwrap_or_default().to_string_lossy();
    let name = format!("{stem} {w}x{h}");
    let mut rows = Vec::new();
    for &batch in &opts.batches {
        for backend in backends {
            let label = backend_label(backend);
            let mut flop = 0;
            let run = det.session(backend, batch, [h, w]).and_then(|mut s| {
                flop = s.flops() / batch as u64;
                let frames = random_frames(batch, [h, w]);
                let refs: Vec<&Frame> = frames.iter().collect();
                let runs = (batch, opts.timed());
                let tick = |i| tick(progress, &name, batch, &label, i, opts.runs);
                let mut t = measure_runs(runs, flop, tick, || {
                    let t0 = Instant::now();
                    let n = s.run_frames(&refs)?;
                    s.head_slices(n)?;
                    Ok((t0.elapsed().as_secs_f64(), s.last_kernel_seconds))
                })?;
                t.dispatches = s.dispatches();
                Ok((t, s.run_raw(&refs)?.swap_remove(0).scores))
            });
            rows.push(Row::new(&name, label, batch, flop, run));
        }
    }
    rows
}

/// `batch` frames of random pixels (seeded), `[height, width]` each.
fn random_frames(batch: usize, [h, w]: [usize; 2]) -> Vec<Frame> {
    let mut rng = Rng::new(1);
    (0..batch)
        .map(|k| {
            Frame::new(
                k + 1,
                w,
                h,
                (0..h * w * 3).map(|_| (255.0 * rng.unit()) as u8).collect(),
            )
        })
        .collect()
}

fn backend_label(backend: &Backend) -> String {
    if backend.is_gpu() { "gpu" } else { "cpu" }.to_string()
}

fn tick(progress: &ProgressBar, name: &str, batch: usize, label: &str, i: usize, runs: usize) {
    progress.set_message(format!(
        "{name} batch {batch} on {label}: run {}/{runs}",
        i + 1
    ));
    progress.tick();
}

/// GPU/CPU throughput and the largest probability difference of a row's
/// (preset, batch), where both backends ran.
fn versus_cpu(rows: &[Row], r: &Row) -> Option<(f64, f32)> {
    if r.backend == "cpu" {
        return None;
    }
    let cpu = rows
        .iter()
        .find(|c| c.backend == "cpu" && c.preset == r.preset && c.batch == r.batch)?;
    let (g, c) = (r.result.as_ref().ok()?, cpu.result.as_ref().ok()?);
    Some((
        g.clips_per_s / c.clips_per_s,
        max_abs_diff(&r.probs, &cpu.probs),
    ))
}

fn print_table(rows: &[Row], detector: bool) {
    println!(
        "{:<22} {:<7} {:>5} {:>10} {:>22} {:>10} {:>9} {:>8} {:>9} {:>9} {:>10}",
        "preset",
        "backend",
        "batch",
        "GFLOP/clip",
        "ms median (min-p90)",
        "clips/s",
        "GFLOP/s",
        "GPU time",
        "GPU/CPU",
        "max diff",
        "plan"
    );
    for r in rows {
        match &r.result {
            Ok(t) => {
                let share = t
                    .gpu_time_share
                    .map_or("-".into(), |s| format!("{:.0}%", s * 100.0));
                let (ratio, diff) = versus_cpu(rows, r)
                    .map_or(("-".into(), "-".into()), |(x, d)| {
                        (format!("{x:.2}x"), format!("{d:.1e}"))
                    });
                let plan = match t.dispatches {
                    Some(d) => format!("{d} disp."),
                    None => format!("{} part{}", t.parts, if t.parts == 1 { "" } else { "s" }),
                };
                println!(
                    "{:<22} {:<7} {:>5} {:>10.4} {:>22} {:>10.1} {:>9.2} {:>8} {:>9} {:>9} {:>10}",
                    r.preset,
                    r.backend,
                    r.batch,
                    r.gflop_per_clip,
                    format!("{:.2} ({:.2}-{:.2})", t.ms_median, t.ms_min, t.ms_p90),
                    t.clips_per_s,
                    t.gflops,
                    share,
                    ratio,
                    diff,
                    plan
                );
            }
            Err(e) => println!(
                "{:<22} {:<7} {:>5}  not run: {e}",
                r.preset, r.backend, r.batch
            ),
        }
    }
    let what = if detector {
        "frames of random pixels, a clip a frame"
    } else {
        "seeded random weights, synthetic inputs"
    };
    println!(
        "({what}; GPU/CPU = GPU throughput over CPU throughput; \
         plan: compute dispatches per run on the GPU, batch parts run side by side on the CPU)",
    );
}

fn print_json(rows: &[Row], adapter: Option<&str>) {
    let v: Vec<serde_json::Value> = rows
        .iter()
        .map(|r| {
            let mut o = serde_json::json!({
                "preset": r.preset,
                "backend": r.backend,
                "batch": r.batch,
                "gflop_per_clip": r.gflop_per_clip,
            });
            if r.backend == "gpu" {
                o["adapter"] = adapter.into();
            }
            match &r.result {
                Ok(t) => {
                    o["clips_per_s"] = t.clips_per_s.into();
                    o["ms_median"] = t.ms_median.into();
                    o["ms_min"] = t.ms_min.into();
                    o["ms_p90"] = t.ms_p90.into();
                    o["ms_max"] = t.ms_max.into();
                    o["runs"] = t.runs.into();
                    o["gflops"] = t.gflops.into();
                    o["gpu_time_share"] = t.gpu_time_share.into();
                    o["dispatches"] = t.dispatches.into();
                    o["cpu_parts"] = t.parts.into();
                    if let Some((x, d)) = versus_cpu(rows, r) {
                        o["gpu_cpu_throughput"] = x.into();
                        o["max_gpu_cpu_difference"] = d.into();
                    }
                }
                Err(e) => o["error"] = e.clone().into(),
            }
            o
        })
        .collect();
    println!("{}", serde_json::Value::Array(v));
}
