//! What each subcommand does.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use super::device::check_batch;
use super::OutputFormat;
use super::{Cli, Command, DeviceArgs};
use vitped::error::{Error, Result};
use vitped::gpu::context;
use vitped::io::tensor::{shape_str, Tensor};
use vitped::model::Model;
use vitped::runtime::backend::max_abs_diff;
use vitped::runtime::session::Session;

/// Runs a parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Info { device } => info(&device),
        Command::Run {
            weights,
            inputs,
            out,
            format,
            batch,
            device,
        } => run_model(&weights, &inputs, out.as_deref(), format, batch, &device),
        Command::Inspect { weights } => inspect(&weights),
        Command::Init { config, seed, out } => init(&config, seed, &out),
        Command::Predict { args, device } => super::predict::run(&args, &device),
        Command::Detect { args, device } => super::detect::run(&args, &device),
        Command::Profile { args, device } => super::profile::run(&args, &device),
        Command::Track { args } => track(&args),
        Command::Bench { args } => super::bench::bench(&args),
        Command::Demo {
            jaad,
            weights,
            data,
            out,
            device,
        } => demo(jaad, weights.as_deref(), data.as_deref(), &out, &device),
        Command::Dataset {
            data,
            weights,
            config,
            out,
        } => {
            use super::jaad::FeatureSource;
            // clap refuses --weights with --config.
            let source = match (&weights, &config) {
                (Some(w), _) => FeatureSource::Weights(w),
                (None, Some(c)) => FeatureSource::Config(c),
                (None, None) => FeatureSource::Default,
            };
            super::jaad::dataset(&data, source, &out)
        }
        Command::Eval {
            data,
            weights,
            predictions,
            plot,
            json,
            batch,
            allow_appearance_leak,
            orientation_noise,
            noise_draws,
            noise_seed,
            device,
        } => {
            let noise = orientation_noise
                .map(|n| super::jaad::Noise::of(&n, noise_draws, noise_seed))
                .transpose()?;
            let opts = super::jaad::EvalOptions {
                predictions: predictions.as_deref(),
                plot: plot.as_deref(),
                json,
                batch,
                allow_appearance_leak,
                noise,
            };
            super::jaad::eval(&data, &weights, &opts, &device.backends()?)
        }
    }
}

/// `vitped demo`: the JAAD part, then the pixels part, on one backend.
fn demo(
    jaad: Option<std::path::PathBuf>,
    weights: Option<&Path>,
    data: Option<&Path>,
    out: &Path,
    device: &DeviceArgs,
) -> Result<()> {
    if out.exists() && !out.is_dir() {
        return Err(Error::field(
            "--out",
            format!("{} is a file; give a folder", out.display()),
        ));
    }
    // Both parts run the same model: the shipped pixel-path one unless told.
    let model = match weights {
        Some(w) => Model::load(w)?,
        None => Model::shipped_pixel()?,
    };
    let frames = super::find_data(data, super::predict::DEMO_FRAMES)?;
    // One backend for both parts: a GPU that failed in the first is not tried again.
    let mut backend = device.gpu_or_cpu()?;
    let whole_split = match &jaad {
        Some(_) => false,
        None => {
            let windows = super::find_data(data, super::jaad::DEMO_WINDOWS)?;
            super::jaad::demo_windows(&windows, &model, &mut backend)?
        }
    };
    if !whole_split {
        let jaad = match jaad {
            Some(j) => j,
            None => super::find_data(data, super::jaad::DEMO_JAAD)?,
        };
        super::jaad::demo(&jaad, &model, &mut backend)?;
    }
    super::predict::demo(&frames, &model, out, &mut backend)
}

fn track(a: &super::TrackArgs) -> Result<()> {
    let (detections, out) = (&a.detections, &a.out);
    let opts = vitped::perception::tracker::TrackerOptions {
        max_age: a.max_age,
        min_hits: a.min_hits,
        iou: a.iou,
        min_score: a.min_score,
        high_score: a.high_score,
        low_iou: a.low_iou,
        coast: a.coast,
    };
    if !(0.0..=1.0).contains(&opts.iou) {
        return Err(Error::field("--iou", "must be within 0 and 1"));
    }
    if !(0.0..=1.0).contains(&opts.low_iou) {
        return Err(Error::field("--low-iou", "must be within 0 and 1"));
    }
    if opts.min_hits == 0 {
        return Err(Error::field("--min-hits", "must be at least 1"));
    }
    vitped::io::check_output_path(out)?;
    let dets = vitped::perception::tracks::Tracks::read_detections(detections)?;
    let last = dets.frames.keys().next_back().copied().unwrap_or(0);
    let tracks = vitped::perception::tracker::track_all(&dets, opts);
    let text = tracks.mot_text(true);
    let rows = tracks.boxes();
    let ids: std::collections::BTreeSet<&String> =
        tracks.frames.values().flatten().map(|b| &b.track).collect();
    vitped::io::write_atomically(out, text.as_bytes())?;
    println!(
        "{} detections in {last} frames -> {} tracks, {rows} boxes: {}",
        dets.frames.values().map(Vec::len).sum::<usize>(),
        ids.len(),
        out.display()
    );
    Ok(())
}

fn info(device: &DeviceArgs) -> Result<()> {
    let options = device.plan.options()?;
    let req = device.request();
    let (adapters, chosen) = context::describe_adapters(&req)?;
    if adapters.is_empty() {
        println!("--backend auto runs: the CPU backend (no GPU adapter)");
        return Err(Error::Gpu(context::INSTALL_HINT.into()));
    }
    for (i, a) in adapters.iter().enumerate() {
        let mark = if Some(i) == chosen { "  <- chosen" } else { "" };
        let yes = |b: bool| if b { "yes" } else { "no" };
        println!("[{i}] {}{mark}", a.name);
        println!(
            "    backend {}, type {}, driver {}",
            a.backend, a.device_type, a.driver
        );
        println!(
            "    max storage binding {} MiB, max buffer {} MiB, workgroup memory {} KiB, invocations/workgroup {}, workgroups/dimension {}",
            a.max_storage_binding >> 20,
            a.max_buffer >> 20,
            a.workgroup_memory >> 10,
            a.invocations_per_workgroup,
            a.workgroups_per_dimension
        );
        println!(
            "    f16 {}, subgroups {}, timestamp queries {}",
            yes(a.f16),
            yes(a.subgroups),
            yes(a.timestamps),
        );
        println!("    plans get: {}", options.resolve(&a.facts));
    }
    let Some(i) = chosen else {
        println!("--backend auto runs: the CPU backend (no adapter matches --adapter)");
        return Err(Error::Gpu(format!(
            "no adapter name contains `{}`",
            req.name.unwrap_or_default()
        )));
    };
    println!("{}", auto_runs(device.backend, i, &adapters[i]));
    Ok(())
}

/// What `--backend auto` (or the backend asked for) will run, as
/// `DeviceArgs::gpu_or_cpu` decides it.
fn auto_runs(asked: super::BackendArg, i: usize, a: &context::AdapterInfo) -> String {
    let on = format!("adapter [{i}] {}", a.name);
    match asked {
        super::BackendArg::Cpu => "--backend cpu runs: the CPU backend".into(),
        super::BackendArg::Reference => "--backend reference runs: the reference backend".into(),
        super::BackendArg::Auto if a.facts.software => format!(
            "--backend auto runs: the CPU backend, not {on}: a software rasteriser is slower \
             (`--backend gpu` runs it)"
        ),
        super::BackendArg::Auto => format!("--backend auto runs: {on}"),
        other => format!(
            "--backend {} runs: {on}",
            format!("{other:?}").to_lowercase()
        ),
    }
}

fn run_model(
    weights: &Path,
    inputs: &Path,
    out: Option<&Path>,
    format: OutputFormat,
    batch: usize,
    device: &DeviceArgs,
) -> Result<()> {
    let batch = check_batch(batch)?;
    if let Some(o) = out {
        vitped::io::check_output_path(o)?;
    }
    let model = Model::load(weights)?;
    let file = vitped::io::read(inputs)?;
    let samples = file
        .tensors
        .values()
        .map(|t| t.shape.first().copied().unwrap_or(0))
        .max();
    // A plan for more samples than there are would only allocate emptiness.
    let batch = batch.min(samples.unwrap_or(1).max(1));
    let views: std::collections::BTreeMap<String, vitped::io::tensor::TensorView> = file
        .tensors
        .iter()
        .map(|(k, t)| (k.clone(), t.view()))
        .collect();
    for w in vitped::runtime::ranges::off_range(&model.config, &views) {
        eprintln!("warning: {}: {w}", inputs.display());
    }
    let mut results = Vec::new();
    for backend in device.backends()? {
        let mut s = Session::new(&model, &backend, batch, &[])?;
        let p = s.predict(&file.tensors).map_err(|e| match e {
            Error::Input { name, reason } => Error::Input {
                name: format!("{name}` in `{}", inputs.display()),
                reason,
            },
            Error::Sample { sample, reason } => {
                Error::data(inputs, format!("sample {sample}: {reason}"))
            }
            e => e,
        })?;
        eprintln!(
            "{}: {} samples in {:.3} s",
            backend.name(),
            p.probability.len(),
            s.last_wall_seconds
        );
        results.push(p.probability);
    }
    if let [gpu, cpu] = &results[..] {
        let diff = max_abs_diff(gpu, cpu);
        eprintln!("largest |gpu - cpu| probability difference: {diff:e}");
    }
    let probs = &results[0];
    match out {
        Some(path) => {
            let t = BTreeMap::from([(
                "probability".to_string(),
                Tensor::new(vec![probs.len()], probs.clone()),
            )]);
            vitped::io::write(path, &t, HashMap::new())?;
            eprintln!("wrote {}", path.display());
        }
        None => print_probabilities(probs, &file, format)?,
    }
    Ok(())
}

/// The ids of each sample where the inputs carry them (`vitped dataset`
/// writes `vitped.samples` and `start_frame`).
fn sample_ids(file: &vitped::io::TensorFile, n: usize) -> (Option<Vec<String>>, Option<Vec<f32>>) {
    let ids = file
        .metadata
        .get("vitped.samples")
        .and_then(|s| serde_json::from_str::<Vec<String>>(s).ok())
        .filter(|v| v.len() == n);
    let starts = file
        .tensors
        .get("start_frame")
        .filter(|t| t.shape == [n])
        .map(|t| t.data.clone());
    (ids, starts)
}

fn print_probabilities(
    probs: &[f32],
    file: &vitped::io::TensorFile,
    format: OutputFormat,
) -> Result<()> {
    let (ids, starts) = sample_ids(file, probs.len());
    let stdout = |e: std::io::Error| Error::io("<stdout>", e);
    match format {
        OutputFormat::Text => {
            for p in probs {
                println!("{p}");
            }
        }
        OutputFormat::Csv => {
            let mut w = csv::Writer::from_writer(std::io::stdout().lock());
            let csv_err = |e: csv::Error| Error::io("<stdout>", e.into());
            let mut header = vec!["sample"];
            header.extend(ids.as_ref().map(|_| "id"));
            header.extend(starts.as_ref().map(|_| "start_frame"));
            header.push("probability");
            w.write_record(&header).map_err(csv_err)?;
            for (i, p) in probs.iter().enumerate() {
                let mut row = vec![i.to_string()];
                row.extend(ids.as_ref().map(|v| v[i].clone()));
                row.extend(starts.as_ref().map(|v| v[i].to_string()));
                row.push(p.to_string());
                w.write_record(&row).map_err(csv_err)?;
            }
            w.flush().map_err(stdout)?;
        }
        OutputFormat::Json => {
            let rows: Vec<serde_json::Value> = probs
                .iter()
                .enumerate()
                .map(|(i, p)| {
                    let mut o = serde_json::json!({ "sample": i, "probability": p });
                    if let Some(v) = &ids {
                        o["id"] = v[i].clone().into();
                    }
                    if let Some(v) = &starts {
                        // Frame numbers are stored as f32 (safetensors holds numbers only).
                        o["start_frame"] = (v[i] as u64).into();
                    }
                    o
                })
                .collect();
            println!("{}", serde_json::Value::Array(rows));
        }
    }
    Ok(())
}

fn human(n: u64) -> String {
    match n {
        n if n >= 1_000_000_000 => format!("{:.2} G", n as f64 / 1e9),
        n if n >= 1_000_000 => format!("{:.2} M", n as f64 / 1e6),
        n if n >= 1_000 => format!("{:.1} k", n as f64 / 1e3),
        n => n.to_string(),
    }
}

fn inspect(path: &Path) -> Result<()> {
    let file = vitped::io::read(path)?;
    if file.metadata.get("format").map(String::as_str) == Some(vitped::perception::detector::FORMAT)
    {
        return inspect_detector(path);
    }
    let model = Model::load(path)?;
    println!(
        "{}: {}",
        path.display(),
        model.config.name().unwrap_or("(unnamed)")
    );
    let pretty = serde_json::from_str::<serde_json::Value>(&model.config_json)
        .and_then(|v| serde_json::to_string_pretty(&v))
        .unwrap_or_else(|_| model.config_json.clone());
    println!("config:\n{pretty}");
    println!("inputs:");
    for (name, shape) in model.inputs() {
        println!(
            "  {name}: [N, {}]",
            shape_str(&shape).trim_matches(|c| c == '[' || c == ']')
        );
    }
    let mut groups: BTreeMap<String, usize> = BTreeMap::new();
    for (name, shape) in model.tensors() {
        let parts: Vec<&str> = name.split('.').collect();
        let key = match parts.as_slice() {
            ["members", i, "streams", s, ..] => format!("members.{i}.streams.{s}"),
            ["members", i, rest, ..] => format!("members.{i}.{rest}"),
            ["streams", s, ..] => format!("streams.{s}"),
            [first, ..] => first.to_string(),
            [] => String::new(),
        };
        *groups.entry(key).or_default() += shape.iter().product::<usize>();
    }
    println!(
        "parameters: {} in all",
        human(model.parameter_count() as u64)
    );
    for (k, n) in &groups {
        println!("  {k}: {}", human(*n as u64));
    }
    let g = model.graph(1)?;
    println!("FLOPs per clip: {} ({} ops)", human(g.flops()), g.ops.len());
    match model.metadata.get(vitped::model::TRAINED_KEY) {
        Some(t) => {
            let pretty = serde_json::from_str::<serde_json::Value>(t)
                .and_then(|v| serde_json::to_string_pretty(&v))
                .unwrap_or_else(|_| t.clone());
            println!(
                "training record ({}):\n{pretty}",
                vitped::model::TRAINED_KEY
            );
        }
        None => println!("training record: none (random or externally made weights)"),
    }
    for (k, v) in &model.metadata {
        if k != vitped::model::TRAINED_KEY {
            println!("metadata {k}: {v}");
        }
    }
    println!("tensors:");
    for (name, shape) in model.tensors() {
        let dt = model.dtypes.get(name).map(String::as_str).unwrap_or("F32");
        println!("  {name:<48} {dt:<5} {}", shape_str(shape));
    }
    Ok(())
}

/// `vitped inspect` of a detector file (docs/DETECTOR.md).
fn inspect_detector(path: &Path) -> Result<()> {
    let d = vitped::perception::detector::Detector::load(path)?;
    let c = &d.config;
    println!(
        "{}: detector ({}, {})",
        path.display(),
        vitped::perception::detector::FORMAT,
        c.kind
    );
    if !c.source.is_empty() {
        println!("source: {}", c.source);
    }
    println!(
        "input: `{}` {}x{}x{}, pixels x {}, frames resized {}",
        c.input.name,
        c.input.height,
        c.input.width,
        c.input.channels,
        c.input.scale,
        c.input.resize
    );
    println!("classes: {} ({})", c.classes.len(), c.classes.join(", "));
    println!("heads (finest first):");
    for h in &c.heads {
        println!(
            "  `{}`: stride {}, {}x{} cells, {} classes, reg_max {}",
            h.input, h.stride, h.cells[0], h.cells[1], h.classes, h.reg_max
        );
    }
    println!("layers: {}", c.layers.len());
    println!("parameters: {} in all", human(d.parameter_count() as u64));
    let g = d.graph(1, [c.input.height, c.input.width])?;
    println!(
        "FLOPs per frame: {} ({} ops)",
        human(g.graph.flops()),
        g.graph.ops.len()
    );
    println!("tensors:");
    for (name, t) in d.tensors() {
        println!("  {name:<48} {}", shape_str(&t.shape));
    }
    Ok(())
}

fn init(config: &Path, seed: u64, out: &Path) -> Result<()> {
    vitped::io::check_output_path(out)?;
    let text = vitped::io::read_text(config)?;
    let model = Model::init(&text, seed).map_err(|e| match e {
        Error::Config(m) => Error::Config(format!("{}: {m}", config.display())),
        e => e,
    })?;
    model.save(out)?;
    println!(
        "wrote {} ({} parameters, seed {seed})",
        out.display(),
        human(model.parameter_count() as u64)
    );
    Ok(())
}
