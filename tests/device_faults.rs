//! Device faults on lavapipe: a run past its timeout and a lost device end
//! with clear errors (never a hang or a panic), and `demo` falls back to the
//! CPU backend when the GPU fails.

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
