//! What the commands give a script or a person: `run --format`, `eval --json`
//! and `--plot`, `bench --json` (presets and the detector) and `--plot`,
//! `inspect`'s training record.

mod common;

use common::{tmp, vitped};

const EXCERPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/jaad-excerpt");
const MODEL: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/weights/bbox-only-jaad_all.safetensors"
);

fn ok(args: &[&str]) -> String {
    let (ok, out, err) = vitped(args);
    assert!(ok, "vitped {args:?} failed:\n{err}");
    out
}

fn dataset() -> common::Tmp {
    let p = tmp("excerpt.safetensors");
    ok(&["dataset", "--jaad", EXCERPT, "--out", p.to_str().unwrap()]);
    p
}

#[test]
fn run_prints_text_csv_and_json_with_ids() {
    let d = dataset();
    let d = d.to_str().unwrap();
    let base = ["run", "--weights", MODEL, "--inputs", d, "--backend", "cpu"];
    let text = ok(&base);
    let probs: Vec<f32> = text.lines().map(|l| l.parse().unwrap()).collect();
    assert_eq!(probs.len(), 242);
    let csv = ok(&[&base[..], &["--format", "csv"]].concat());
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("sample,id,start_frame,probability"));
    let first: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(first[0], "0");
    assert!(first[1].starts_with("video_0092/"), "{first:?}");
    assert_eq!(first[3].parse::<f32>().unwrap(), probs[0]);
    assert_eq!(csv.lines().count(), 243);
    let json: serde_json::Value =
        serde_json::from_str(&ok(&[&base[..], &["--format", "json"]].concat())).unwrap();
    let rows = json.as_array().unwrap();
    assert_eq!(rows.len(), 242);
    assert_eq!(rows[5]["sample"], 5);
    assert!(rows[5]["id"].as_str().unwrap().contains('/'));
    assert!(rows[5]["start_frame"].as_u64().is_some());
    assert!((rows[5]["probability"].as_f64().unwrap() - probs[5] as f64).abs() < 1e-6);
}

#[test]
fn eval_json_names_what_was_evaluated_and_both_aucs() {
    let out = ok(&[
        "eval",
        "--jaad",
        EXCERPT,
        "--weights",
        MODEL,
        "--backend",
        "cpu",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["model"], MODEL);
    assert_eq!(v["subset"], "jaad_all");
    assert_eq!(v["split"], "test");
    assert_eq!(v["backend"], "cpu");
    assert_eq!(v["vitped_version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(v["samples"], 242);
    for k in ["roc_auc", "balanced_accuracy", "accuracy", "f1"] {
        let x = v[k].as_f64().unwrap_or(-1.0);
        assert!((0.0..=1.0).contains(&x), "{k} = {x}");
    }
    assert!(v.get("auc").is_none(), "the ambiguous `auc` key is gone");
    let text = ok(&[
        "eval",
        "--jaad",
        EXCERPT,
        "--weights",
        MODEL,
        "--backend",
        "cpu",
    ]);
    assert!(
        text.contains("balanced accuracy (paper \"AUC\")") && text.contains("ROC AUC"),
        "{text}"
    );
}

/// A PNG of the given size that is not blank: some pixels are strongly blue.
fn check_png(p: &std::path::Path, size: (u32, u32)) {
    let img = image::open(p)
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        .to_rgb8();
    assert_eq!(img.dimensions(), size);
    let blue = img
        .pixels()
        .filter(|px| px[2] > 200 && px[0] < 60 && px[1] < 60)
        .count();
    assert!(blue > 500, "{}: only {blue} blue pixels", p.display());
}

#[test]
fn eval_and_bench_draw_their_charts() {
    let roc = tmp("roc.png");
    ok(&[
        "eval",
        "--jaad",
        EXCERPT,
        "--weights",
        MODEL,
        "--backend",
        "cpu",
        "--plot",
        roc.to_str().unwrap(),
    ]);
    check_png(&roc, (1200, 620));
    let bars = tmp("bench.png");
    ok(&[
        "bench",
        "--preset",
        "bbox-only",
        "--batch",
        "1",
        "--batch",
        "4",
        "--runs",
        "2",
        "--min-seconds",
        "0",
        "--plot",
        bars.to_str().unwrap(),
    ]);
    check_png(&bars, (640, 560));
}

#[test]
fn bench_json_has_one_object_per_preset_backend_and_batch() {
    let out = ok(&[
        "bench",
        "--preset",
        "bbox-only",
        "--preset",
        "nonvisual",
        "--batch",
        "2",
        "--runs",
        "3",
        "--min-seconds",
        "0",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let rows = v.as_array().unwrap();
    assert_eq!(rows.len(), 4, "{v}");
    for r in rows {
        assert!(r["clips_per_s"].as_f64().unwrap() > 0.0, "{r}");
        assert!(r["ms_min"].as_f64().unwrap() <= r["ms_median"].as_f64().unwrap());
        assert!(r["ms_median"].as_f64().unwrap() <= r["ms_p90"].as_f64().unwrap());
        assert_eq!(r["runs"], 3);
        if r["backend"] == "gpu" {
            assert!(r["gpu_cpu_throughput"].as_f64().unwrap() > 0.0);
            assert!(r["max_gpu_cpu_difference"].as_f64().unwrap() < 1e-4);
            assert!(r["adapter"].is_string());
            // One dispatch per op, the residual sums and the LayerNorms
            // before qkv and fc1 fused into the linear layers (a fusion that
            // saves a dispatch changes these).
            let want = if r["preset"] == "bbox-only" { 16 } else { 17 };
            assert_eq!(r["dispatches"], want, "{r}");
        } else {
            assert_eq!(r["cpu_parts"], 2, "batch 2 on two threads: {r}");
            assert!(r["dispatches"].is_null());
        }
    }
    let (ok, _, err) = vitped(&["bench", "--preset", "nope"]);
    assert!(
        !ok && err.contains("no preset `nope`") && err.contains("bbox-only"),
        "{err}"
    );
}

#[test]
fn bench_times_the_detector_on_frames_made_before() {
    let det = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/weights/nanodet-g-416.safetensors"
    );
    let out = ok(&[
        "bench",
        "--detector",
        det,
        "--frame-size",
        "96x64",
        "--batch",
        "1",
        "--runs",
        "1",
        "--min-seconds",
        "0",
        "--warmup",
        "0",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let rows = v.as_array().unwrap();
    assert_eq!(rows.len(), 2, "a GPU row and a CPU row: {v}");
    for r in rows {
        assert_eq!(r["preset"], "nanodet-g-416 96x64", "{r}");
        assert!(r["clips_per_s"].as_f64().unwrap() > 0.0, "{r}");
        // The network runs at 416 × 416 whatever the frame: 4.2 GFLOP.
        let gflop = r["gflop_per_clip"].as_f64().unwrap();
        assert!((4.0..4.5).contains(&gflop), "{r}");
        if r["backend"] == "gpu" {
            assert!(r["max_gpu_cpu_difference"].as_f64().unwrap() < 1e-3, "{r}");
        }
    }
    let (ok, _, err) = vitped(&["bench", "--frame-size", "96x64"]);
    assert!(!ok && err.contains("--detector"), "{err}");
    let (ok, _, err) = vitped(&["bench", "--detector", "no-such.safetensors"]);
    assert!(!ok && err.contains("no-such.safetensors"), "{err}");
}

#[test]
fn inspect_shows_the_training_record() {
    let out = ok(&["inspect", MODEL]);
    assert!(out.contains("training record (vitped.trained)"), "{out}");
    assert!(out.contains("\"best_epoch\""), "{out}");
}

/// A bench times for at least --min-seconds, however few --runs say: a
/// 1 ms plan is timed hundreds of times, not twice.
#[test]
fn bench_times_for_at_least_the_minimum_seconds() {
    let out = ok(&[
        "bench",
        "--preset",
        "bbox-only",
        "--batch",
        "1",
        "--backend",
        "cpu",
        "--runs",
        "2",
        "--min-seconds",
        "0.5",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let r = &v.as_array().unwrap()[0];
    let (runs, median) = (
        r["runs"].as_f64().unwrap(),
        r["ms_median"].as_f64().unwrap(),
    );
    assert!(runs > 2.0 && runs * median >= 0.3 * 1e3, "{r}");
    assert!(
        r["ms_min"].as_f64().unwrap() <= median && median <= r["ms_p90"].as_f64().unwrap(),
        "{r}"
    );
    let err = common::fails_with(&["bench", "--min-seconds=-1"], &["--min-seconds"]);
    assert!(err.contains("[0, 3600]"), "{err}");
}
