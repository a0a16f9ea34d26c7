//! Bad input through the binary: each case gives a specific error and a
//! non-zero exit, never a panic. Plus the happy path of init → run → inspect.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

mod common;

use common::{bbox_model, fails_with, s, tmp, vitped};
use vitped::io::tensor::Tensor;
use vitped::Model;

const BBOX: &str = include_str!("../weights/configs/bbox-only.json");

fn inputs_file(name: &str, tensors: &[(&str, Tensor)]) -> common::Tmp {
    let p = tmp(name);
    let map: BTreeMap<String, Tensor> = tensors
        .iter()
        .map(|(n, t)| (n.to_string(), t.clone()))
        .collect();
    vitped::io::write(&p, &map, HashMap::new()).unwrap();
    p
}

#[test]
fn init_run_inspect() {
    let m = bbox_model();
    let x = inputs_file(
        "ok.safetensors",
        &[(
            "bbox",
            Tensor::new(vec![3, 15, 4], (0..180).map(|i| i as f32 * 0.1).collect()),
        )],
    );
    let (ok, out, err) = vitped(&[
        "run",
        "--weights",
        s(&m),
        "--inputs",
        s(&x),
        "--backend",
        "both",
    ]);
    assert!(ok, "{err}");
    let probs: Vec<f32> = out.lines().map(|l| l.parse().unwrap()).collect();
    assert_eq!(probs.len(), 3);
    assert!(probs.iter().all(|p| *p > 0.0 && *p < 1.0));
    assert!(err.contains("largest |gpu - cpu|"), "{err}");
    let y = tmp("y.safetensors");
    let (ok, _, err) = vitped(&[
        "run",
        "--weights",
        s(&m),
        "--inputs",
        s(&x),
        "--backend",
        "cpu",
        "--out",
        s(&y),
        "--batch",
        "2",
    ]);
    assert!(ok, "{err}");
    let file = vitped::io::read(&y).unwrap();
    let written = &file.tensors["probability"].data;
    for (a, b) in written.iter().zip(&probs) {
        assert!((a - b).abs() < 1e-4);
    }
    let (ok, out, _) = vitped(&["inspect", s(&m)]);
    assert!(ok);
    assert!(
        out.contains("streams.bbox.blocks.1.mlp.fc2.weight") && out.contains("FLOPs per clip"),
        "{out}"
    );
}

#[test]
fn not_a_safetensors_file() {
    let p = tmp("junk.safetensors");
    std::fs::write(&p, b"hello, not a model").unwrap();
    fails_with(
        &["inspect", s(&p)],
        &["junk.safetensors", "not a safetensors file"],
    );
}

#[test]
fn truncated_file() {
    let m = bbox_model();
    let bytes = std::fs::read(&m).unwrap();
    let p = tmp("truncated.safetensors");
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    fails_with(&["inspect", s(&p)], &["truncated.safetensors", "truncated"]);
}

#[test]
fn file_without_config() {
    let p = inputs_file(
        "noconfig.safetensors",
        &[("head.weight", Tensor::zeros(vec![1, 64]))],
    );
    fails_with(
        &["inspect", s(&p)],
        &["noconfig.safetensors", "vitped.config"],
    );
}

#[test]
fn missing_model_file() {
    fails_with(
        &["inspect", "/nonexistent/model.safetensors"],
        &["/nonexistent/model.safetensors"],
    );
}

#[test]
fn config_with_a_typo() {
    let p = tmp("typo.json");
    std::fs::write(&p, BBOX.replace("\"layers\"", "\"layrs\"")).unwrap();
    fails_with(
        &["init", "--config", s(&p), "--out", s(&tmp("x.safetensors"))],
        &["typo.json", "layrs"],
    );
    std::fs::write(&p, BBOX.replace("\"frames\"", "\"frame\"")).unwrap();
    fails_with(
        &["init", "--config", s(&p), "--out", s(&tmp("x.safetensors"))],
        &["unknown field `frame`, expected one of `format`"],
    );
}

#[test]
fn impossible_configs() {
    for (from, to, needle) in [
        ("\"heads\": 4", "\"heads\": 5", "not a multiple of heads"),
        (
            "\"pool\": \"mean\"",
            "\"pool\": \"cls\"",
            "needs `cls: true`",
        ),
        (
            "\"pool\": \"mean\"",
            "\"pool\": \"none\"",
            "needs `pool: mean`",
        ),
        (
            "\"format\": \"vitped-1\"",
            "\"format\": \"vitped-2\"",
            "vitped-2",
        ),
        (
            "\"features\": [\"bbox\"]",
            "\"features\": [\"bbox\", \"bbox\"]",
            "twice",
        ),
    ] {
        let err = Model::init(&BBOX.replace(from, to), 0)
            .err()
            .expect(needle)
            .to_string();
        assert!(err.contains(needle), "{to}: {err}");
    }
    let vivit = include_str!("../weights/configs/spatiotemporal-224.json");
    let err = Model::init(&vivit.replace("[2, 16, 16]", "[3, 16, 16]"), 0)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("does not divide"), "{err}");
    let err = Model::init(&vivit.replace("\"spatiotemporal\"", "\"factorised\""), 0)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("temporal_layers"), "{err}");
}

#[test]
fn tensors_that_do_not_match_the_config() {
    let good = Model::init(BBOX, 0).unwrap();
    let base: BTreeMap<String, Tensor> = vitped::io::read(&bbox_model()).unwrap().tensors;
    let _ = good;
    let mut missing = base.clone();
    missing.remove("streams.bbox.blocks.0.attn.k.weight");
    let e = Model::from_tensors(BBOX, missing)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("streams.bbox.blocks.0.attn.k.weight")
            && e.contains("missing")
            && e.contains("[64, 64]"),
        "{e}"
    );
    let mut wrong = base.clone();
    wrong.insert("head.weight".into(), Tensor::zeros(vec![1, 32]));
    let e = Model::from_tensors(BBOX, wrong).err().unwrap().to_string();
    assert!(
        e.contains("head.weight") && e.contains("expected shape [1, 64], found [1, 32]"),
        "{e}"
    );
    let mut extra = base;
    extra.insert(
        "streams.bbox.blocks.2.norm1.weight".into(),
        Tensor::zeros(vec![64]),
    );
    let e = Model::from_tensors(BBOX, extra).err().unwrap().to_string();
    assert!(
        e.contains("streams.bbox.blocks.2.norm1.weight") && e.contains("unexpected"),
        "{e}"
    );
}

/// `vitped run` of `model` on `inputs` must fail, naming every needle.
fn run_fails(model: &Path, inputs: &Path, backend: &str, needles: &[&str]) {
    fails_with(
        &[
            "run",
            "--weights",
            s(model),
            "--inputs",
            s(inputs),
            "--backend",
            backend,
        ],
        needles,
    );
}

#[test]
fn bad_inputs() {
    let m = bbox_model();
    let wrong = inputs_file(
        "wrong.safetensors",
        &[("bbox", Tensor::zeros(vec![2, 16, 4]))],
    );
    run_fails(
        &m,
        &wrong,
        "cpu",
        &["bbox", "expected shape [N, 15, 4], found [2, 16, 4]"],
    );
    let missing = inputs_file(
        "missing.safetensors",
        &[("boxes", Tensor::zeros(vec![2, 15, 4]))],
    );
    run_fails(&m, &missing, "cpu", &["bbox", "missing"]);
    let mut nan = Tensor::zeros(vec![2, 15, 4]);
    nan.data[70] = f32::NAN;
    let nan = inputs_file("nan.safetensors", &[("bbox", nan)]);
    run_fails(&m, &nan, "cpu", &["bbox", "sample 1", "non-finite"]);
    let mut inf = Tensor::zeros(vec![1, 15, 4]);
    inf.data[3] = f32::INFINITY;
    let inf = inputs_file("inf.safetensors", &[("bbox", inf)]);
    run_fails(&m, &inf, "gpu", &["non-finite"]);
    run_fails(
        &m,
        &wrong,
        "quantum",
        &[
            "invalid value 'quantum' for '--backend",
            "possible values: auto, gpu, cpu, reference, both, vulkan",
        ],
    );
}

#[test]
fn info_lists_an_adapter() {
    let (ok, out, err) = vitped(&["info"]);
    assert!(ok, "vitped info failed (is lavapipe installed?): {err}");
    assert!(
        out.contains("<- chosen") && out.contains("max storage binding"),
        "{out}"
    );
}

/// `vitped profile` on both backends, as JSON: one entry per op of the
/// graph the backend runs, every GPU dispatch timed, each time
/// positive; the text form names the slowest ops; bad flags are refused.
#[test]
fn profile_times_every_op_and_kernel() {
    let m = Model::init(BBOX, 0).unwrap();
    // Profiles name the ops each backend runs: the graph after its passes.
    let ops = vitped::Backend::cpu()
        .rewrite(&m.graph(2).unwrap())
        .ops
        .len();
    let (ok, out, err) = vitped(&[
        "profile",
        "--preset",
        "bbox-only",
        "--batch",
        "2",
        "--runs",
        "2",
        "--backend",
        "both",
        "--json",
    ]);
    assert!(ok, "{err}");
    let docs: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).expect("one JSON object per backend"))
        .collect();
    assert_eq!(docs.len(), 2, "{out}");
    for d in &docs {
        let backend = d["backend"].as_str().unwrap();
        let entries = d["ops"].as_array().unwrap();
        assert_eq!(entries.len(), ops, "{backend}");
        let kernels: Vec<f64> = entries
            .iter()
            .flat_map(|o| o["kernels"].as_array().unwrap().iter())
            .map(|k| k["seconds"].as_f64().unwrap())
            .collect();
        assert!(kernels.len() >= ops, "{backend}: {} kernels", kernels.len());
        assert!(
            kernels.iter().all(|&t| t > 0.0 && t < 10.0),
            "{backend}: {kernels:?}"
        );
    }
    assert!(docs[0]["backend"].as_str().unwrap().starts_with("gpu"));
    let (ok, out, err) = vitped(&[
        "profile",
        "--preset",
        "bbox-only",
        "--runs",
        "1",
        "--backend",
        "cpu",
        "--top",
        "3",
    ]);
    assert!(ok, "{err}");
    assert!(
        out.contains("slowest ops") && out.contains("linear"),
        "{out}"
    );
    fails_with(
        &["profile", "--backend", "cpu"],
        &["--preset/--model/--detector"],
    );
    fails_with(
        &["profile", "--preset", "nope", "--backend", "cpu"],
        &["no preset `nope`", "bbox-only"],
    );
    fails_with(
        &[
            "profile",
            "--preset",
            "bbox-only",
            "--runs",
            "0",
            "--backend",
            "cpu",
        ],
        &["--runs"],
    );
}

/// `vitped profile --pose`: a pose estimator's crops of one frame, cut and
/// run op by op; a detector file is refused by name.
#[test]
fn profile_times_a_pose_estimator() {
    let pose = "weights/movenet-lightning.safetensors";
    let (ok, out, err) = vitped(&[
        "profile",
        "--pose",
        pose,
        "--frame-size",
        "200x150",
        "--batch",
        "2",
        "--runs",
        "1",
        "--backend",
        "cpu",
    ]);
    assert!(ok, "{err}");
    assert!(
        out.contains("2 crops of 200x150 frames")
            && out.contains("crop_resize")
            && out.contains("conv2d"),
        "{out}"
    );
    fails_with(
        &[
            "profile",
            "--pose",
            "weights/nanodet-g-416.safetensors",
            "--backend",
            "cpu",
        ],
        &[
            "nanodet-g-416.safetensors",
            "not a pose estimator",
            "--detector",
        ],
    );
}

/// `vitped run --backend reference`, how a user checks a result: the
/// reference's probabilities on the JAAD excerpt's windows, within 1e-5 of
/// the fast CPU backend's.
#[test]
fn run_on_the_reference_backend_agrees_with_the_cpu() {
    let data = common::tmp("reference-inputs.safetensors");
    let (ok, _, err) = common::vitped(&[
        "dataset",
        "--jaad",
        "tests/fixtures/jaad-excerpt",
        "--out",
        data.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let run = |backend: &str| -> Vec<f32> {
        let args = ["run", "--weights", "weights/bbox-only-jaad_all.safetensors"];
        let mut all = args.to_vec();
        all.extend(["--inputs", data.to_str().unwrap(), "--backend", backend]);
        let (ok, out, err) = common::vitped(&all);
        assert!(ok, "{backend}: {err}");
        out.lines().map(|l| l.trim().parse().unwrap()).collect()
    };
    let (reference, cpu) = (run("reference"), run("cpu"));
    assert!(reference.len() > 100, "{} windows", reference.len());
    let off = reference
        .iter()
        .zip(&cpu)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    assert!(
        reference.len() == cpu.len() && off <= 1e-5,
        "the reference is {off} from the CPU"
    );
}
