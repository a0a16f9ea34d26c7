//! Device faults on lavapipe: a run past its timeout and a lost device end
//! with clear errors (never a hang or a panic), `demo` falls back to the
//! CPU backend when the GPU fails, and a pipeline asked to
//! (`DeviceLoss::Cpu`, `predict --on-device-loss cpu`) goes on there.

mod common;

use std::sync::Arc;

use vitped::gpu::{AdapterRequest, GpuContext};
use vitped::graph::Graph;
use vitped::ops::Attention;
use vitped::Backend;

/// Attention over 1568 tokens: hundreds of milliseconds on lavapipe.
fn heavy_graph() -> (Graph, usize) {
    let mut g = Graph::default();
    let (tokens, d) = (1568, 192);
    let qkv = g.input("qkv", vec![1, tokens, 3 * d]);
    let y = g.temp("y", vec![1, tokens, d]);
    g.push(Attention {
        qkv,
        y,
        groups: 1,
        tokens,
        heads: 4,
        head_dim: d / 4,
        causal: false,
    })
    .unwrap();
    (g, y)
}

fn fresh_context() -> GpuContext {
    GpuContext::new(&AdapterRequest::default())
        .unwrap_or_else(|e| panic!("GPU tests need an adapter: {e}"))
}

#[test]
fn a_run_past_the_timeout_is_an_error_and_the_plan_refuses_to_run_again() {
    let ctx = fresh_context();
    let options = vitped::PlanOptions {
        gpu_timeout: std::time::Duration::from_micros(50),
        ..Default::default()
    };
    let (g, y) = heavy_graph();
    let backend = Backend::gpu(Arc::new(ctx)).with_options(options);
    let mut plan = backend.plan(&g, &[y]).unwrap();
    plan.write_input(g.inputs[0].1, &vec![0.5; 1568 * 576])
        .unwrap();
    let e = plan
        .run()
        .expect_err("a 50 µs timeout must fail")
        .to_string();
    assert!(e.contains("did not finish a run within"), "{e}");
    let again = plan
        .run()
        .expect_err("a broken plan must refuse")
        .to_string();
    assert!(again.contains("cannot run again"), "{again}");
}

#[test]
fn a_lost_device_is_an_error() {
    let ctx = Arc::new(fresh_context());
    let (g, y) = heavy_graph();
    let mut plan = Backend::gpu(ctx.clone()).plan(&g, &[y]).unwrap();
    ctx.device.destroy();
    let e = plan
        .run()
        .expect_err("a run on a destroyed device must fail");
    let e = e.to_string();
    eprintln!("{e}");
    assert!(e.contains("the device refused the run"), "{e}");
}

#[test]
fn demo_falls_back_to_the_cpu_when_the_gpu_fails() {
    // Its own output folder: the tests of this file run side by side.
    let dir = common::tmp("demo-fallback");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_vitped"))
        .args(["demo", "--backend", "gpu", "--out"])
        .arg(&*dir)
        .env("VITPED_GPU_TIMEOUT_S", "0.000001")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("the GPU failed") && err.contains("running the CPU backend instead"),
        "{err}"
    );
    assert!(stdout.contains("backend: cpu"), "{stdout}");
}

/// By default a software adapter is passed over for the CPU backend, with a
/// notice that says so; `--backend gpu` runs it.
#[test]
fn default_backend_prefers_the_cpu_over_a_software_adapter() {
    let run = |extra: &[&str]| {
        let dir = common::tmp(&format!("demo-auto{}", extra.len()));
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_vitped"))
            .arg("demo")
            .arg("--out")
            .arg(&*dir)
            .args(extra)
            .env("WGPU_ADAPTER_NAME", "llvmpipe")
            .env_remove("VITPED_BACKEND")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr).to_string();
        assert!(out.status.success(), "{err}");
        (String::from_utf8_lossy(&out.stdout).to_string(), err)
    };
    let (stdout, err) = run(&[]);
    assert!(
        err.contains("software rasteriser") && err.contains("llvmpipe"),
        "{err}"
    );
    assert!(stdout.contains("backend: cpu"), "{stdout}");
    let (stdout, err) = run(&["--backend", "gpu"]);
    assert!(!err.contains("software rasteriser"), "{err}");
    assert!(stdout.contains("llvmpipe"), "{stdout}");
}

/// The device lost half way through a stream: the pipeline's run ends with
/// an error naming the GPU (no panic, no silent wrong answer), after handing
/// over the frames before it.
#[test]
fn a_device_lost_mid_stream_ends_the_pipeline_with_an_error() {
    use vitped::media::frames::FrameSource;
    use vitped::perception::tracks::Tracks;
    use vitped::runtime::pipeline::{Pipeline, PipelineOptions, Tracking};
    use vitped::runtime::stream::StreamOptions;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let ctx = Arc::new(fresh_context());
    let model = vitped::Model::load(&root.join("weights/bbox-only-jaad_all.safetensors")).unwrap();
    let tracks = Tracks::read(&root.join("tests/fixtures/vtest-excerpt/tracks.txt")).unwrap();
    let opts = PipelineOptions {
        stride: 1,
        stream: StreamOptions {
            max_tracks: 8,
            ego_action: 0,
            cache_slices: true,
            ..StreamOptions::default()
        },
        ..PipelineOptions::default()
    };
    let mut p = Pipeline::new(
        &model,
        &Backend::gpu(ctx.clone()),
        Tracking::Given(tracks),
        opts,
    )
    .unwrap();
    let mut src = FrameSource::folder(&root.join("tests/fixtures/vtest-excerpt/img1")).unwrap();
    let (mut seen, mut predicted) = (0, 0);
    let e = p
        .run(&mut src, |r| {
            seen = r.frame.index;
            predicted += r.predictions.len();
            if r.frame.index == 20 {
                ctx.device.destroy();
            }
            Ok(())
        })
        .expect_err("a run on a destroyed device must fail");
    assert!(matches!(e, vitped::Error::Gpu(_)), "{e}");
    assert_eq!(seen, 20);
    assert!(predicted > 0);
}

/// With `DeviceLoss::Cpu` the same loss is not the end: the pipeline plans
/// every stage again on the CPU at the frame that failed and goes on, each
/// frame from there marked, the windows started again (no prediction for a
/// window's span), the track ids kept, and the summary names the frame.
#[test]
fn a_device_lost_mid_stream_goes_on_on_the_cpu_when_asked() {
    use vitped::media::frames::FrameSource;
    use vitped::perception::tracks::Tracks;
    use vitped::runtime::pipeline::{DeviceLoss, Pipeline, PipelineOptions, Tracking};
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let ctx = Arc::new(fresh_context());
    let model = vitped::Model::load(&root.join("weights/bbox-only-jaad_all.safetensors")).unwrap();
    let tracks = Tracks::read(&root.join("tests/fixtures/vtest-excerpt/tracks.txt")).unwrap();
    let opts = PipelineOptions {
        on_device_loss: DeviceLoss::Cpu,
        ..PipelineOptions::default()
    };
    let backend = Backend::gpu(ctx.clone());
    let mut p = Pipeline::new(&model, &backend, Tracking::Given(tracks), opts).unwrap();
    let mut src = FrameSource::folder(&root.join("tests/fixtures/vtest-excerpt/img1")).unwrap();
    let mut rows: Vec<(usize, String, bool)> = Vec::new();
    let summary = p
        .run(&mut src, |r| {
            for q in r.predictions {
                rows.push((r.frame.index, q.track.clone(), r.fallback));
            }
            if r.frame.index == 20 {
                ctx.device.destroy();
            }
            Ok(())
        })
        .expect("the run goes on on the CPU");
    assert_eq!(summary.frames, 40);
    let fell = summary.fell_back.expect("the switch is recorded");
    assert_eq!(fell.frame, 21, "{fell:?}");
    assert!(
        rows.iter().all(|(f, _, cpu)| *cpu == (*f >= 21)),
        "rows marked from frame 21"
    );
    let first_cpu = rows.iter().find(|r| r.2).map(|r| r.0).expect("CPU rows");
    // 16 samples at the model's 30 fps span 0.5 s: 5 frames of the 10 fps excerpt.
    assert!(
        first_cpu >= 25,
        "every window starts again on the CPU: {first_cpu}"
    );
    let before: std::collections::BTreeSet<&String> =
        rows.iter().filter(|r| !r.2).map(|r| &r.1).collect();
    assert!(
        rows.iter().filter(|r| r.2).any(|r| before.contains(&r.1)),
        "ids kept"
    );
}

/// `predict --on-device-loss cpu` on a GPU that fails at its first run (the
/// timeout hook): the run goes on on the CPU, every row says so in its
/// `backend` column, and run.json names the frame.
#[test]
fn predict_goes_on_on_the_cpu_after_a_gpu_failure_when_asked() {
    let dir = common::tmp("fallback");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_vitped"))
        .args([
            "predict",
            "--backend",
            "gpu",
            "--on-device-loss",
            "cpu",
            "--no-overlay",
        ])
        .args(["--frames", "tests/fixtures/vtest-excerpt/img1"])
        .args([
            "--tracks",
            "tests/fixtures/vtest-excerpt/tracks.txt",
            "--out",
        ])
        .arg(&*dir)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("VITPED_GPU_TIMEOUT_S", "0.000001")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("the GPU failed at frame") && err.contains("on the CPU"),
        "{err}"
    );
    let rows = std::fs::read_to_string(dir.join("predictions.csv")).unwrap();
    let mut lines = rows.lines();
    assert_eq!(lines.next(), Some("frame,track,probability,backend"));
    assert!(
        lines.clone().count() > 0 && lines.all(|l| l.ends_with(",cpu")),
        "{rows}"
    );
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run.json")).unwrap()).unwrap();
    assert!(run["device_lost"]["frame"].as_u64().is_some(), "{run}");
    assert_eq!(run["device_lost"]["continued_on"], "cpu");
    // Without the flag the same failure ends the run, as documented.
    let failed = std::process::Command::new(env!("CARGO_BIN_EXE_vitped"))
        .args(["predict", "--backend", "gpu", "--no-overlay"])
        .args(["--frames", "tests/fixtures/vtest-excerpt/img1"])
        .args([
            "--tracks",
            "tests/fixtures/vtest-excerpt/tracks.txt",
            "--out",
        ])
        .arg(dir.with_file_name("failed"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("VITPED_GPU_TIMEOUT_S", "0.000001")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&failed.stderr);
    assert!(
        !failed.status.success() && err.contains("--on-device-loss cpu"),
        "{err}"
    );
}
