//! The shipped, trained models: the engine reproduces Keras's own predictions
//! for them (fixtures written by tools/train.py --fixture), the fixtures' inputs
//! are exactly the engine's JAAD features, and `vitped eval` / `vitped demo`
//! give the same numbers on the GPU and the CPU backends over the excerpt.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use common::gpu;
use vitped::data::features::{model_specs, needs_context};
use vitped::data::sequences::{features, windows_with, Split, Subset};
use vitped::{Backend, Model, Session};

const SHIPPED: [&str; 9] = [
    "bbox-only-jaad_all",
    "bbox-only-jaad_beh",
    "nonvisual-jaad_all",
    "nonvisual-jaad_beh",
    "scene-jaad_all",
    "context-jaad_beh",
    "pixel-jaad_beh",
    "ours7-jaad_all",
    "ours7-jaad_beh",
];

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn weights(name: &str) -> PathBuf {
    root().join("weights").join(format!("{name}.safetensors"))
}

fn fixture(name: &str) -> vitped::io::TensorFile {
    let p = root().join(format!(
        "tests/fixtures/keras_predictions/{name}.safetensors"
    ));
    vitped::io::read(&p).unwrap_or_else(|e| panic!("{e}"))
}

fn matches_keras(backend: &Backend) {
    for name in SHIPPED {
        let model = Model::load(&weights(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let f = fixture(name);
        let inputs: BTreeMap<_, _> = f
            .tensors
            .iter()
            .filter_map(|(k, t)| k.strip_prefix("input.").map(|s| (s.to_string(), t.clone())))
            .collect();
        let want = &f.tensors["probability"].data;
        assert!(
            want.len() >= 200,
            "{name}: fixture has {} samples",
            want.len()
        );
        let mut s = Session::new(&model, backend, 64, &[]).unwrap();
        let got = s.predict(&inputs).unwrap().probability;
        let err = vitped::runtime::backend::max_abs_diff(&got, want);
        eprintln!(
            "{name} on {}: {} samples within {err:.1e} of Keras",
            backend.name(),
            want.len()
        );
        assert!(
            err <= 1e-4,
            "{name} on {}: {err:e} from Keras's predictions",
            backend.name()
        );
    }
}

#[test]
fn cpu_reproduces_keras_predictions() {
    matches_keras(&Backend::cpu());
}

#[test]
fn the_reference_reproduces_keras_predictions() {
    matches_keras(&Backend::reference());
}

#[test]
fn gpu_reproduces_keras_predictions() {
    matches_keras(&Backend::gpu(gpu()));
}

/// The fixtures' inputs are what the engine computes from JAAD for the same
/// windows, so Keras was trained and checked on the engine's own features.
#[test]
fn fixture_inputs_are_the_engines_jaad_features() {
    let jaad = common::jaad_dir();
    for name in SHIPPED {
        let subset = if name.ends_with("beh") {
            Subset::Beh
        } else {
            Subset::All
        };
        let model = Model::load(&weights(name)).unwrap();
        let specs = model_specs(&model.config).unwrap();
        let ws = windows_with(&jaad, subset, Split::Test, needs_context(&specs)).unwrap();
        let f = fixture(name);
        let index = &f.tensors["index"].data;
        for spec in &specs {
            let want = &f.tensors[&format!("input.{}", spec.stream)];
            let row = want.len() / index.len();
            for (k, &i) in index.iter().enumerate() {
                let got = features(&ws[i as usize], &spec.features, spec.normalize, spec.speed);
                assert_eq!(got, want.data[k * row..(k + 1) * row], "{name}: window {i}");
            }
        }
    }
}

/// stdout of a `vitped` run that must succeed.
fn vitped_ok(args: &[&str]) -> String {
    let (ok, out, err) = common::vitped(args);
    assert!(ok, "vitped {args:?} failed: {err}");
    out
}

#[test]
fn eval_on_the_excerpt_is_the_same_on_gpu_and_cpu() {
    let excerpt = root().join("tests/fixtures/jaad-excerpt");
    for name in SHIPPED {
        let w = weights(name);
        let run = |backend: &str| {
            let text = vitped_ok(&[
                "eval",
                "--jaad",
                excerpt.to_str().unwrap(),
                "--subset",
                if name.ends_with("beh") { "beh" } else { "all" },
                "--weights",
                w.to_str().unwrap(),
                "--json",
                "--backend",
                backend,
            ]);
            let v: serde_json::Value = serde_json::from_str(text.trim()).unwrap();
            v
        };
        let (g, c) = (run("gpu"), run("cpu"));
        assert!(
            g["samples"].as_u64().unwrap() > 0,
            "{name}: no samples in the excerpt"
        );
        for key in [
            "samples",
            "positives",
            "accuracy",
            "f1",
            "precision",
            "recall",
            "balanced_accuracy",
        ] {
            assert_eq!(g[key], c[key], "{name}: {key} differs between GPU and CPU");
        }
        let auc = (g["roc_auc"].as_f64().unwrap() - c["roc_auc"].as_f64().unwrap()).abs();
        assert!(auc < 1e-3, "{name}: ROC AUC differs by {auc}");
    }
}

/// The demo scores the shipped pixel model on the whole jaad_beh test
/// split (its shipped windows file): the figures are README's row.
#[test]
fn demo_runs_the_shipped_model_over_the_whole_test_split() {
    let out = common::tmp("demo");
    let text = vitped_ok(&["demo", "--backend", "gpu", "--out", out.to_str().unwrap()]);
    let readme = std::fs::read_to_string("README.md").unwrap();
    let row = readme
        .lines()
        .find(|l| l.starts_with("| **ours** `pixel-jaad_beh`"))
        .unwrap();
    let cells: Vec<&str> = row.split('|').map(str::trim).collect();
    let (acc, bal, auc, f1) = (cells[4], cells[5], cells[6], cells[7]);
    for want in [
        "windows 1881  positives 1177".to_string(),
        format!("accuracy {acc}  balanced accuracy (paper \"AUC\") {bal}  ROC AUC {auc}  F1 {f1}"),
    ] {
        assert!(text.contains(&want), "{want}: demo output:\n{text}");
    }
    assert!(
        text.contains("max |GPU - CPU|"),
        "demo did not compare with the CPU:\n{text}"
    );
}

/// Over a JAAD folder of a few videos the demo says that they cannot
/// measure accuracy.
#[test]
fn demo_over_an_excerpt_says_it_measures_nothing() {
    let out = common::tmp("demo-excerpt");
    let jaad = "tests/fixtures/jaad-excerpt";
    let args = [
        "demo",
        "--backend",
        "cpu",
        "--jaad",
        jaad,
        "--out",
        out.to_str().unwrap(),
    ];
    let text = vitped_ok(&args);
    for want in [
        "windows 99  positives 88",
        "video_0178",
        "99 windows of 3 videos cannot measure accuracy",
    ] {
        assert!(text.contains(want), "{want}: demo output:\n{text}");
    }
}
