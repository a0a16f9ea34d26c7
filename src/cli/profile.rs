//! `vitped profile`: where a model's time goes, op by op and kernel by kernel.

use std::collections::BTreeMap;
use std::path::PathBuf;

use super::DeviceArgs;
use vitped::error::{Error, Result};
use vitped::graph::Graph;
use vitped::io::tensor::Tensor;
use vitped::metrics::timing::{presets, profile, OpProfile};
use vitped::model::presets::synthetic_inputs;
use vitped::model::Model;
use vitped::rng::Rng;
use vitped::runtime::backend::Backend;

/// What `vitped profile` times.
#[derive(clap::Args, Clone, Debug)]
pub struct ProfileArgs {
    /// A preset by name (seeded random weights): bbox-only, nonvisual, small-multimodal, spatiotemporal-224, ensemble-3, or a file stem of --configs
    #[arg(long, value_name = "NAME", conflicts_with_all = ["model", "detector", "pose"])]
    pub preset: Option<String>,
    /// A model file (.safetensors, vitped-1)
    #[arg(long, conflicts_with_all = ["detector", "pose"])]
    pub model: Option<PathBuf>,
    /// A detector file (vitped-detector-1, e.g. weights/nanodet-g-416.safetensors)
    #[arg(long, conflicts_with = "pose")]
    pub detector: Option<PathBuf>,
    /// A pose estimator file (vitped-pose-1, e.g. weights/movenet-lightning.safetensors): --batch crops of one frame, each the whole frame
    #[arg(long, value_name = "FILE")]
    pub pose: Option<PathBuf>,
    /// Frame size the detector (or the pose estimator) is fed, WIDTHxHEIGHT
    #[arg(long, default_value = "768x576", value_parser = parse_size)]
    pub frame_size: [usize; 2],
    /// Folder of preset configs (*.json) to choose from instead of the built-in presets
    #[arg(long)]
    pub configs: Option<PathBuf>,
    /// Samples (frames, or pose crops) per run
    #[arg(long, default_value_t = 1)]
    pub batch: usize,
    /// Profiled runs; each kernel's time is its median over them
    #[arg(long, default_value_t = 5)]
    pub runs: usize,
    /// Ops listed one by one, slowest first (the summaries cover all)
    #[arg(long, default_value_t = 15)]
    pub top: usize,
    /// Print JSON: one object per op, with its kernels
    #[arg(long)]
    pub json: bool,
}

pub(super) fn parse_size(s: &str) -> std::result::Result<[usize; 2], String> {
    let (w, h) = s
        .split_once('x')
        .ok_or_else(|| format!("`{s}` is not WIDTHxHEIGHT"))?;
    let dim = |v: &str| -> std::result::Result<usize, String> {
        let n: usize = v.parse().map_err(|_| format!("`{v}` is not a size"))?;
        vitped::io::limits::at_most(n, vitped::media::frames::MAX_FRAME_SIDE, "frame side")?;
        if n == 0 {
            return Err("a frame side must be at least 1".into());
        }
        Ok(n)
    };
    Ok([dim(h)?, dim(w)?])
}

/// The graph to profile, its inputs and a label.
fn target(a: &ProfileArgs) -> Result<(Graph, BTreeMap<String, Tensor>, String)> {
    let batch = super::device::check_batch(a.batch)?;
    if let Some(path) = &a.pose {
        return pose_target(path, batch, a.frame_size);
    }
    if let Some(path) = &a.detector {
        let det = vitped::perception::detector::Detector::load(path)?;
        let g = det.graph(batch, a.frame_size)?.graph;
        // Frames of random pixels in the detector's 0..255 range.
        let mut rng = Rng::new(1);
        let inputs = g
            .inputs
            .iter()
            .map(|(name, id)| {
                let v = &g.values[*id];
                let data = (0..v.len()).map(|_| 255.0 * rng.unit()).collect();
                (name.clone(), Tensor::new(v.shape.clone(), data))
            })
            .collect();
        let [h, w] = a.frame_size;
        return Ok((g, inputs, format!("{} on {w}x{h} frames", path.display())));
    }
    let (model, label) = match (&a.preset, &a.model) {
        (Some(p), _) => {
            let all = presets(a.configs.as_deref())?;
            let Some((_, json)) = all.iter().find(|(n, _)| n == p) else {
                let names: Vec<&str> = all.iter().map(|(n, _)| n.as_str()).collect();
                return Err(Error::field(
                    "--preset",
                    format!("no preset `{p}`; known: {}", names.join(", ")),
                ));
            };
            (Model::init(json, 0)?, p.clone())
        }
        (None, Some(m)) => (Model::load(m)?, m.display().to_string()),
        (None, None) => {
            return Err(Error::field(
                "--preset/--model/--detector/--pose",
                "give one of them",
            ))
        }
    };
    let inputs = synthetic_inputs(&model, batch, 1);
    Ok((model.graph(batch)?, inputs, label))
}

/// The pose graph with `crops` crops of one frame of random pixels, each
/// crop the whole frame.
fn pose_target(
    path: &std::path::Path,
    crops: usize,
    [h, w]: [usize; 2],
) -> Result<(Graph, BTreeMap<String, Tensor>, String)> {
    use vitped::perception::pose::{CropGeometry, PoseEstimator};
    let est = PoseEstimator::load(path)?;
    let g = est.graph(crops, [h, w])?;
    let mut rng = Rng::new(1);
    let pixels = (0..h * w * 3).map(|_| 255.0 * rng.unit()).collect();
    let row = CropGeometry::whole([h, w], est.config.input.size)
        .row
        .encode();
    let table: Vec<f32> = (0..crops).flat_map(|_| row).collect();
    let inputs = BTreeMap::from([
        ("frame".to_string(), Tensor::new(vec![1, h, w, 3], pixels)),
        (
            "crops".to_string(),
            Tensor::new(vec![crops, row.len()], table),
        ),
    ]);
    let label = format!("{} on {crops} crops of {w}x{h} frames", path.display());
    Ok((g.graph, inputs, label))
}

pub fn run(a: &ProfileArgs, device: &DeviceArgs) -> Result<()> {
    if a.runs == 0 {
        return Err(Error::field("--runs", "must be at least 1"));
    }
    let (graph, inputs, label) = target(a)?;
    for backend in device.backends()? {
        let ops = profile(&graph, &backend, &inputs, 1, a.runs)?;
        if a.json {
            print_json(&ops, &backend, &label, a.batch);
        } else {
            print_tables(&ops, &backend, &label, a.batch, a.top);
        }
    }
    Ok(())
}

fn gflops(flops: u64, seconds: f64) -> String {
    if flops == 0 || seconds <= 0.0 {
        "-".into()
    } else {
        format!("{:.2}", flops as f64 / seconds / 1e9)
    }
}

fn print_tables(ops: &[OpProfile], backend: &Backend, label: &str, batch: usize, top: usize) {
    let total: f64 = ops.iter().map(OpProfile::seconds).sum();
    let flops: u64 = ops.iter().map(|o| o.flops).sum();
    let kernels: usize = ops.iter().map(|o| o.kernels.len()).sum();
    println!(
        "{label}, batch {batch}, on {}: {} ops, {kernels} kernels, {:.3} ms, {} GFLOP/s",
        backend.name(),
        ops.len(),
        total * 1e3,
        gflops(flops, total)
    );
    let share = |s: f64| 100.0 * s / total.max(f64::MIN_POSITIVE);

    let mut by_kind: BTreeMap<&str, (usize, f64, u64)> = BTreeMap::new();
    for o in ops {
        let e = by_kind.entry(o.kind).or_default();
        *e = (e.0 + 1, e.1 + o.seconds(), e.2 + o.flops);
    }
    let mut kinds: Vec<_> = by_kind.into_iter().collect();
    kinds.sort_by(|a, b| b.1 .1.total_cmp(&a.1 .1));
    println!(
        "\n{:<16} {:>5} {:>10} {:>7} {:>10}",
        "op", "count", "ms", "share", "GFLOP/s"
    );
    for (kind, (n, s, f)) in &kinds {
        println!(
            "{kind:<16} {n:>5} {:>10.3} {:>6.1}% {:>10}",
            s * 1e3,
            share(*s),
            gflops(*f, *s)
        );
    }

    let mut by_kernel: BTreeMap<&str, (usize, f64)> = BTreeMap::new();
    for (k, s) in ops.iter().flat_map(|o| o.kernels.iter()) {
        let e = by_kernel.entry(k).or_default();
        *e = (e.0 + 1, e.1 + s);
    }
    let mut rows: Vec<_> = by_kernel.into_iter().collect();
    rows.sort_by(|a, b| b.1 .1.total_cmp(&a.1 .1));
    println!(
        "\n{:<28} {:>5} {:>10} {:>7}",
        "kernel", "count", "ms", "share"
    );
    for (k, (n, s)) in &rows {
        println!("{k:<28} {n:>5} {:>10.3} {:>6.1}%", s * 1e3, share(*s));
    }

    let mut slowest: Vec<&OpProfile> = ops.iter().collect();
    slowest.sort_by(|a, b| b.seconds().total_cmp(&a.seconds()));
    println!(
        "\n{:<44} {:<14} {:>9} {:>7} {:>9}  kernels",
        "slowest ops", "op", "ms", "share", "GFLOP/s"
    );
    for o in slowest.into_iter().take(top) {
        let names: Vec<&str> = o.kernels.iter().map(|k| k.0).collect();
        println!(
            "{:<44} {:<14} {:>9.3} {:>6.1}% {:>9}  {}",
            o.name,
            o.kind,
            o.seconds() * 1e3,
            share(o.seconds()),
            gflops(o.flops, o.seconds()),
            names.join(", ")
        );
    }
    println!();
}

fn print_json(ops: &[OpProfile], backend: &Backend, label: &str, batch: usize) {
    let ops: Vec<serde_json::Value> = ops
        .iter()
        .map(|o| {
            serde_json::json!({
                "op": o.op,
                "name": o.name,
                "kind": o.kind,
                "flops": o.flops,
                "seconds": o.seconds(),
                "kernels": o.kernels.iter().map(|(k, s)| serde_json::json!({"kernel": k, "seconds": s})).collect::<Vec<_>>(),
            })
        })
        .collect();
    let doc = serde_json::json!({
        "target": label,
        "backend": backend.name(),
        "batch": batch,
        "ops": ops,
    });
    println!("{doc}");
}
