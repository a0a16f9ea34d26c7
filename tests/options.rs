//! Every command that runs a model takes the same device flags and honours
//! each of them: `--show-plan` prints every plan a command makes (backend,
//! the options it was made with, each op's kernels), so a flag that does not
//! reach the plan fails here. Plus `vitped info`, which prints the options
//! plans get from the same function that gives them, and the `VITPED_*`
//! variables, read only at the command line and refused when unknown.

mod common;

use std::collections::{BTreeMap, HashMap};

use common::{tmp, vitped_env};
use vitped::io::tensor::Tensor;

const BBOX: &str = "weights/bbox-only-jaad_all.safetensors";

/// The stderr of a successful `vitped args --show-plan`.
fn plans_of(args: &[&str]) -> String {
    let mut all = args.to_vec();
    all.push("--show-plan");
    let (ok, out, err) = vitped_env(&all, &[]);
    assert!(ok, "vitped {all:?} failed:\n{err}\n{out}");
    assert!(
        err.contains("plan on "),
        "vitped {all:?} printed no plan:\n{err}"
    );
    err
}

/// `--fused-blocks` on the CPU: the plan says so and runs the fused op, and
/// without the flag it does neither.
fn assert_fuses(args: &[&str]) {
    let mut fused = args.to_vec();
    fused.extend(["--backend", "cpu", "--fused-blocks"]);
    let err = plans_of(&fused);
    assert!(err.contains("fused blocks on"), "{args:?}:\n{err}");
    assert!(err.contains("encoder_block"), "{args:?}:\n{err}");
    let mut plain = args.to_vec();
    plain.extend(["--backend", "cpu"]);
    let err = plans_of(&plain);
    assert!(err.contains("fused blocks off"), "{args:?}:\n{err}");
    assert!(!err.contains("encoder_block"), "{args:?}:\n{err}");
}

fn bbox_inputs() -> common::Tmp {
    let p = tmp("options-inputs.safetensors");
    let deltas: Vec<f32> = (0..2 * 15 * 4).map(|i| (i % 7) as f32).collect();
    let map = BTreeMap::from([("bbox".to_string(), Tensor::new(vec![2, 15, 4], deltas))]);
    vitped::io::write(&p, &map, HashMap::new()).unwrap();
    p
}

#[test]
fn run_honours_the_plan_flags() {
    let inputs = bbox_inputs();
    assert_fuses(&[
        "run",
        "--weights",
        BBOX,
        "--inputs",
        inputs.to_str().unwrap(),
    ]);
}

#[test]
fn eval_honours_the_plan_flags() {
    assert_fuses(&[
        "eval",
        "--jaad",
        "tests/fixtures/jaad-excerpt",
        "--weights",
        BBOX,
    ]);
}

#[test]
fn predict_honours_the_plan_flags() {
    let out = tmp("options-predict");
    assert_fuses(&[
        "predict",
        "--frames",
        "tests/fixtures/vtest-excerpt/img1",
        "--tracks",
        "tests/fixtures/vtest-excerpt/tracks.txt",
        "--weights",
        BBOX,
        "--out",
        out.to_str().unwrap(),
        "--no-overlay",
        "--overwrite",
    ]);
}

#[test]
fn demo_honours_the_plan_flags() {
    let out = tmp("options-demo");
    assert_fuses(&["demo", "--out", out.to_str().unwrap()]);
}

#[test]
fn bench_and_profile_honour_the_plan_flags() {
    assert_fuses(&[
        "bench",
        "--preset",
        "bbox-only",
        "--batch",
        "1",
        "--runs",
        "1",
        "--min-seconds",
        "0",
    ]);
    assert_fuses(&["profile", "--preset", "bbox-only", "--runs", "1"]);
}

/// The detector's convolutions on lavapipe: `--conv direct` turns the
/// subgroup kernels lavapipe gets by default into the direct one.
#[test]
fn detect_honours_the_conv_flag() {
    let frames = tmp("options-detect-frames");
    std::fs::create_dir_all(&frames).unwrap();
    std::fs::copy(
        "tests/fixtures/detector/frame000040.png",
        frames.join("000001.png"),
    )
    .unwrap();
    let out = tmp("options-detections.txt");
    let args = |conv: &'static str| {
        let mut a = vec![
            "detect".to_string(),
            "--frames".into(),
            frames.to_str().unwrap().into(),
            "--out".into(),
            out.to_str().unwrap().into(),
            "--backend".into(),
            "gpu".into(),
        ];
        if !conv.is_empty() {
            a.extend(["--conv".into(), conv.into()]);
        }
        a
    };
    let default = args("");
    let err = plans_of(&default.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(err.contains("conv subgroup"), "{err}");
    assert!(err.contains("conv2d_subgroup"), "{err}");
    let direct = args("direct");
    let err = plans_of(&direct.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(err.contains("conv direct"), "{err}");
    assert!(
        !err.contains("conv2d_subgroup") && !err.contains("conv2d_blocked"),
        "{err}"
    );
}

/// The detector on the CPU: its 3×3 convolutions run by Winograd by
/// default (F(4×4) on the large maps, F(2×2) on the small ones), and
/// `--cpu-winograd false` runs them all on the indirect GEMM; the two
/// write the same boxes, to the rounding of the file's two decimals.
#[test]
fn detect_honours_the_winograd_flag() {
    let frames = tmp("options-winograd-frames");
    std::fs::create_dir_all(&frames).unwrap();
    std::fs::copy(
        "tests/fixtures/detector/frame000040.png",
        frames.join("000001.png"),
    )
    .unwrap();
    let run = |winograd: &str| {
        let out = tmp(&format!("options-winograd-{winograd}.txt"));
        let args = [
            "detect",
            "--frames",
            frames.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--backend",
            "cpu",
            "--cpu-winograd",
            winograd,
        ];
        let err = plans_of(&args);
        let text = std::fs::read_to_string(&out).unwrap();
        (err, text)
    };
    let (err, on) = run("true");
    assert!(err.contains("CPU Winograd on"), "{err}");
    assert!(err.contains("conv2d_winograd_f4"), "{err}");
    assert!(err.contains("conv2d_winograd_f2"), "{err}");
    let (err, off) = run("false");
    assert!(err.contains("CPU Winograd off"), "{err}");
    assert!(!err.contains("winograd_f"), "{err}");
    let fields = |t: &str| -> Vec<f64> {
        t.lines()
            .flat_map(|l| l.split(',').map(|f| f.trim().parse::<f64>().unwrap()))
            .collect()
    };
    let (a, b) = (fields(&on), fields(&off));
    assert!(!a.is_empty() && a.len() == b.len(), "{on}\n---\n{off}");
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() <= 0.011, "{on}\n---\n{off}");
    }
}

/// `--kernels` (and its old name `--linear`) picks the GPU's linear kernels.
#[test]
fn the_kernel_family_reaches_the_gpu_plan() {
    let inputs = bbox_inputs();
    let inputs = inputs.to_str().unwrap();
    for flag in ["--kernels", "--linear"] {
        let err = plans_of(&[
            "run",
            "--weights",
            BBOX,
            "--inputs",
            inputs,
            "--backend",
            "gpu",
            flag,
            "tiled",
        ]);
        assert!(err.contains("kernels tiled"), "{err}");
        assert!(
            err.contains("linear_tiled") || err.contains("linear_small"),
            "{err}"
        );
        assert!(!err.contains("linear_blocked"), "{err}");
    }
}

/// `vitped info` says what plans get on each adapter, from the same
/// resolution the plans use: mapping inputs off by flag or variable says off.
#[test]
fn info_prints_the_options_plans_get() {
    let (ok, out, err) = vitped_env(&["info"], &[]);
    assert!(ok, "{err}");
    assert!(out.contains("plans get: kernels "), "{out}");
    assert!(
        out.contains("mapped inputs on"),
        "lavapipe maps inputs:\n{out}"
    );
    for (args, env) in [
        (vec!["info", "--mapped-inputs", "false"], vec![]),
        (vec!["info"], vec![("VITPED_MAPPED_INPUTS", "0")]),
    ] {
        let (ok, out, err) = vitped_env(&args, &env);
        assert!(ok, "{err}");
        assert!(
            out.contains("mapped inputs off"),
            "{args:?} {env:?}:\n{out}"
        );
    }
    let (ok, out, _) = vitped_env(&["info", "--kernels", "blocked", "--fused-blocks"], &[]);
    assert!(ok);
    assert!(
        out.contains("kernels blocked") && out.contains("fused blocks on"),
        "{out}"
    );
}

/// An unknown value of a variable is an error naming the accepted ones,
/// never the default in silence.
#[test]
fn unknown_values_of_variables_are_refused() {
    for (var, value, needles) in [
        (
            "VITPED_KERNELS",
            "fast",
            vec!["blocked", "tiled", "subgroup"],
        ),
        (
            "VITPED_CONV",
            "winograd",
            vec!["blocked", "subgroup", "direct"],
        ),
        ("VITPED_FUSED_BLOCKS", "maybe", vec!["maybe"]),
        ("VITPED_GPU_TIMEOUT_S", "soon", vec!["soon"]),
    ] {
        let (ok, _, err) = vitped_env(&["info"], &[(var, value)]);
        assert!(!ok, "{var}={value} was accepted");
        for n in needles {
            assert!(err.contains(n), "{var}={value}: {err}");
        }
    }
    let (ok, _, err) = vitped_env(&["info", "--gpu-timeout", "0"], &[]);
    assert!(!ok && err.contains("--gpu-timeout"), "{err}");
}
