//! Hostile and careless input through the binary: every case ends with an
//! error naming the file, tensor, field or flag and a non-zero exit, never
//! a panic, a signal or a wrong answer with exit 0.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

mod common;

use common::{bbox_model, s, tmp, vitped};
use vitped::io::tensor::Tensor;
use vitped::Model;

const BBOX: &str = include_str!("../weights/configs/bbox-only.json");
const EXCERPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/jaad-excerpt");

/// `common::fails_with`, and the process ended with an error line (not a
/// signal or a panic).
fn fails_with(args: &[&str], needles: &[&str]) -> String {
    let err = common::fails_with(args, needles);
    assert!(
        err.contains("error:"),
        "vitped {args:?} died without an error line:\n{err}"
    );
    err
}

/// A copy of the JAAD excerpt with `from` replaced by `to` in one file.
fn jaad_with(tag: &str, file: &str, from: &str, to: &str) -> common::Tmp {
    let dir = tmp(&format!("jaad-{tag}"));
    for sub in [
        "annotations",
        "annotations_vehicle",
        "annotations_attributes",
        "split_ids/default",
    ] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
        for e in std::fs::read_dir(Path::new(EXCERPT).join(sub)).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), dir.join(sub).join(e.file_name())).unwrap();
        }
    }
    let p = dir.join(file);
    let text = std::fs::read_to_string(&p).unwrap();
    assert!(text.contains(from), "{file} has no `{from}`");
    std::fs::write(&p, text.replacen(from, to, 1)).unwrap();
    dir
}

fn eval_args(jaad: &Path) -> Vec<String> {
    let w = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/weights/bbox-only-jaad_all.safetensors"
    );
    [
        "eval",
        "--jaad",
        s(jaad),
        "--weights",
        w,
        "--backend",
        "cpu",
    ]
    .map(String::from)
    .to_vec()
}

fn eval_fails(jaad: &Path, needles: &[&str]) {
    let args = eval_args(jaad);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    fails_with(&args, needles);
}

const VEHICLE: &str = "annotations_vehicle/video_0092_vehicle.xml";
const ANNOTATION: &str = "annotations/video_0092.xml";

#[test]
fn jaad_sizes_past_the_limits_are_refused() {
    for (tag, id) in [
        ("u64max", "18446744073709551615"),
        ("tera", "1000000000000"),
    ] {
        let j = jaad_with(tag, VEHICLE, r#"id="5""#, &format!(r#"id="{id}""#));
        eval_fails(&j, &["video_0092_vehicle.xml", "over the limit"]);
    }
    let j = jaad_with(
        "size",
        ANNOTATION,
        "<size>180</size>",
        "<size>4294967295</size>",
    );
    eval_fails(&j, &["video_0092.xml", "<size>", "over the limit"]);
    let j = jaad_with(
        "range",
        ANNOTATION,
        r#"outside="0""#,
        r#"outside="99999999999""#,
    );
    eval_fails(&j, &["video_0092.xml", "outside", "out of range"]);
}

#[test]
fn deeply_nested_xml_is_refused_without_overflowing_the_stack() {
    let deep = format!("{}{}", "<a>".repeat(30_000), "</a>".repeat(30_000));
    let j = jaad_with(
        "deep",
        VEHICLE,
        "<vehicle_info>",
        &format!("<vehicle_info>{deep}"),
    );
    eval_fails(&j, &["video_0092_vehicle.xml", "nest 30001 deep"]);
}

#[test]
fn bad_coordinates_name_the_file_and_pedestrian() {
    for (tag, v) in [("nan", "NaN"), ("inf", "inf"), ("big", "1e39")] {
        let p = std::fs::read_to_string(Path::new(EXCERPT).join(ANNOTATION)).unwrap();
        let at = p.find("xtl=\"").unwrap() + 5;
        let old: String = p[at..].chars().take_while(|c| *c != '"').collect();
        let j = jaad_with(
            tag,
            ANNOTATION,
            &format!("xtl=\"{old}\""),
            &format!("xtl=\"{v}\""),
        );
        eval_fails(
            &j,
            &["video_0092.xml", "pedestrian `", "not a finite number"],
        );
    }
    let p = std::fs::read_to_string(Path::new(EXCERPT).join(ANNOTATION)).unwrap();
    let at = p.find("xbr=\"").unwrap() + 5;
    let old: String = p[at..].chars().take_while(|c| *c != '"').collect();
    let j = jaad_with(
        "inverted",
        ANNOTATION,
        &format!("xbr=\"{old}\""),
        "xbr=\"-5\"",
    );
    eval_fails(&j, &["video_0092.xml", "inverted"]);
}

#[test]
fn folders_and_splits_that_are_not_jaad_say_what_is_expected() {
    let empty = tmp("not-jaad");
    std::fs::create_dir_all(&empty).unwrap();
    eval_fails(&empty, &["not a JAAD folder", "annotations/"]);
    let j = jaad_with(
        "empty-split",
        "split_ids/default/test.txt",
        "video_0092\nvideo_0178\nvideo_0277",
        "",
    );
    eval_fails(&j, &["jaad_all test has no benchmark windows"]);
    let w = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/weights/bbox-only-jaad_all.safetensors"
    );
    fails_with(
        &[
            "eval",
            "--jaad",
            EXCERPT,
            "--weights",
            w,
            "--split",
            "testing",
        ],
        &["invalid value 'testing'", "train, val, test"],
    );
}

fn inputs_file(name: &str, n: usize, value: f32) -> common::Tmp {
    let p = tmp(name);
    let t = BTreeMap::from([(
        "bbox".to_string(),
        Tensor::new(vec![n, 15, 4], vec![value; n * 60]),
    )]);
    vitped::io::write(&p, &t, HashMap::new()).unwrap();
    p
}

#[test]
fn batch_flags_are_bounded_and_plans_fit_the_samples() {
    let m = bbox_model();
    let x = inputs_file("five.safetensors", 5, 1.0);
    for b in ["9223372036854775808", "1000000000"] {
        fails_with(
            &[
                "run",
                "--weights",
                s(&m),
                "--inputs",
                s(&x),
                "--batch",
                b,
                "--backend",
                "cpu",
            ],
            &["--batch", "over the limit of 65536"],
        );
    }
    for b in ["4611686018427387904", "0"] {
        let mut args = eval_args(Path::new(EXCERPT));
        args.extend(["--batch".into(), b.into()]);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        fails_with(&args, &["--batch"]);
    }
    // The largest batch allowed plans for the five samples only.
    let (ok, out, err) = vitped(&[
        "run",
        "--weights",
        s(&m),
        "--inputs",
        s(&x),
        "--batch",
        "65536",
        "--backend",
        "cpu",
    ]);
    assert!(ok, "{err}");
    assert_eq!(out.lines().count(), 5);
    let (ok, out, _) = vitped(&["bench", "--batch", "0", "--backend", "cpu"]);
    assert!(!ok);
    assert!(out.is_empty(), "bench printed before refusing: {out}");
}

fn model_with_config(name: &str, config: &str) -> common::Tmp {
    let p = tmp(name);
    let t = BTreeMap::from([("x".to_string(), Tensor::new(vec![1], vec![0.0]))]);
    let meta = HashMap::from([(vitped::model::CONFIG_KEY.to_string(), config.to_string())]);
    vitped::io::write(&p, &t, meta).unwrap();
    p
}

/// Frame counts and a d_model too large to allocate, refused by `init`,
/// `inspect` and `run` alike.
fn huge_frames_and_d_model_are_refused() {
    let cases = [
        (
            "frames",
            r#""frames": 18446744073709551615,"#,
            "frames is 18446744073709551615",
        ),
        (
            "frames9",
            r#""frames": 1000000000,"#,
            "over the limit of 256",
        ),
        (
            "dmodel",
            r#""frames": 16,"#,
            "d_model is 9223372036854775808",
        ),
    ];
    for (tag, frames, needle) in cases {
        let mut c = BBOX.replacen("\"frames\": 16,", frames, 1);
        if tag == "dmodel" {
            c = c.replacen("\"d_model\": 64", "\"d_model\": 9223372036854775808", 1);
            assert!(c.contains("9223372036854775808"));
        }
        let cfg = tmp(&format!("{tag}.json"));
        std::fs::write(&cfg, &c).unwrap();
        let out = tmp(&format!("{tag}.safetensors"));
        fails_with(&["init", "--config", s(&cfg), "--out", s(&out)], &[needle]);
        let m = model_with_config(&format!("{tag}-model.safetensors"), &c);
        fails_with(&["inspect", s(&m)], &[needle]);
        let x = inputs_file("one.safetensors", 1, 1.0);
        fails_with(&["run", "--weights", s(&m), "--inputs", s(&x)], &[needle]);
    }
}

/// An mlp_dim or a layer count too large to allocate, refused by `init`.
fn huge_mlp_and_layers_are_refused() {
    for (from, to, needle) in [
        (
            "\"mlp_dim\": 128",
            "\"mlp_dim\": 18446744073709551615",
            "mlp_dim is",
        ),
        (
            "\"mlp_dim\": 128",
            "\"mlp_dim\": 100000",
            "over the limit of 16384",
        ),
        (
            "\"layers\": 2",
            "\"layers\": 1000000000",
            "layers is 1000000000",
        ),
    ] {
        let c = BBOX.replacen(from, to, 1);
        assert!(c.contains(to), "bbox-only.json has no {from}");
        let cfg = tmp("big.json");
        std::fs::write(&cfg, &c).unwrap();
        fails_with(
            &[
                "init",
                "--config",
                s(&cfg),
                "--out",
                s(&tmp("big.safetensors")),
            ],
            &[needle],
        );
    }
}

/// A ViViT image size too large to allocate, refused by `init`.
fn huge_image_size_is_refused() {
    let vivit = include_str!("../weights/configs/spatiotemporal-224.json").replacen(
        "[224, 224]",
        "[65536, 65536]",
        1,
    );
    let cfg = tmp("wide.json");
    std::fs::write(&cfg, vivit).unwrap();
    fails_with(
        &[
            "init",
            "--config",
            s(&cfg),
            "--out",
            s(&tmp("wide.safetensors")),
        ],
        &["image_size is 65536"],
    );
}

#[test]
fn huge_configs_are_refused_before_allocating() {
    huge_frames_and_d_model_are_refused();
    huge_mlp_and_layers_are_refused();
    huge_image_size_is_refused();
}

#[test]
fn non_finite_weights_and_results_are_refused() {
    let model = Model::init(BBOX, 1).unwrap();
    let mut tensors = BTreeMap::new();
    for (name, shape) in model.tensors() {
        let n: usize = shape.iter().product();
        tensors.insert(name.clone(), Tensor::new(shape.clone(), vec![0.01; n]));
    }
    let name = "head.weight".to_string();
    tensors.get_mut(&name).unwrap().data[3] = f32::NAN;
    let p = tmp("nan.safetensors");
    let meta = HashMap::from([(vitped::model::CONFIG_KEY.to_string(), BBOX.to_string())]);
    vitped::io::write(&p, &tensors, meta).unwrap();
    let x = inputs_file("ones.safetensors", 2, 1.0);
    fails_with(
        &[
            "run",
            "--weights",
            s(&p),
            "--inputs",
            s(&x),
            "--backend",
            "cpu",
        ],
        &["head.weight", "non-finite", "index 3"],
    );
    let huge = inputs_file("huge.safetensors", 3, 3e38);
    fails_with(
        &[
            "run",
            "--weights",
            s(&bbox_model()),
            "--inputs",
            s(&huge),
            "--backend",
            "cpu",
        ],
        &["huge.safetensors", "sample 0", "non-finite probability"],
    );
}

#[test]
fn dataset_refuses_models_that_cannot_read_jaad_windows() {
    let c = BBOX.replacen("\"streams\"", "\"frames\": 8, \"streams\"", 1);
    let cfg = tmp("eight.json");
    std::fs::write(&cfg, c).unwrap();
    let out = tmp("eight.safetensors");
    fails_with(
        &[
            "dataset",
            "--jaad",
            EXCERPT,
            "--config",
            s(&cfg),
            "--out",
            s(&out),
        ],
        &["eight.json", "8 frames", "hold 16"],
    );
    assert!(!out.exists());
}

#[test]
fn broken_safetensors_files_are_explained_in_words() {
    let cases: [(&str, Vec<u8>, &str); 4] = [
        ("short", vec![1, 2, 3, 4], "fewer than the 8"),
        (
            "long",
            {
                let mut b = 1_000_000u64.to_le_bytes().to_vec();
                b.extend(b"{}");
                b
            },
            "header of 1000000 bytes, but the file has 10 bytes",
        ),
        (
            "json",
            {
                let mut b = 4u64.to_le_bytes().to_vec();
                b.extend(b"{ab}");
                b
            },
            "not valid JSON of tensor names",
        ),
        (
            "offsets",
            {
                let h = br#"{"x":{"dtype":"F32","shape":[2],"data_offsets":[0,4]}}"#;
                let mut b = (h.len() as u64).to_le_bytes().to_vec();
                b.extend(h);
                b.extend([0u8; 4]);
                b
            },
            "shape and dtype do not match its data offsets",
        ),
    ];
    for (tag, bytes, needle) in cases {
        let p = tmp(&format!("{tag}.safetensors"));
        std::fs::write(&p, bytes).unwrap();
        let err = fails_with(
            &["inspect", s(&p)],
            &[&format!("{tag}.safetensors"), needle],
        );
        assert!(
            !err.contains("HeaderTooLarge") && !err.contains("InvalidOffset"),
            "{err}"
        );
    }
}

#[test]
fn folders_and_non_text_files_are_named() {
    let dir = tmp("a-folder");
    std::fs::create_dir_all(&dir).unwrap();
    fails_with(&["inspect", s(&dir)], &["a-folder", "is a folder"]);
    let cfg = tmp("latin1.json");
    std::fs::write(&cfg, b"{ \"name\": \"caf\xe9\" }").unwrap();
    fails_with(
        &[
            "init",
            "--config",
            s(&cfg),
            "--out",
            s(&tmp("l.safetensors")),
        ],
        &["latin1.json", "not UTF-8"],
    );
    fails_with(
        &["info", "--backend", "metal"],
        &["Metal backend does not exist on this platform"],
    );
}

#[test]
fn failed_writes_leave_nothing_and_keep_existing_outputs() {
    let m = bbox_model();
    let x = inputs_file("two.safetensors", 2, 1.0);
    let dir = tmp("outdir");
    std::fs::create_dir_all(&dir).unwrap();
    let slash = format!("{}/", s(&dir));
    fails_with(
        &[
            "run",
            "--weights",
            s(&m),
            "--inputs",
            s(&x),
            "--out",
            &slash,
            "--backend",
            "cpu",
        ],
        &["is a folder"],
    );
    fails_with(
        &["dataset", "--jaad", EXCERPT, "--out", s(&dir)],
        &["is a folder"],
    );
    let scratch = tmp("no-such-folder");
    let missing = scratch.join("x.safetensors");
    fails_with(
        &["dataset", "--jaad", EXCERPT, "--out", s(&missing)],
        &["no-such-folder", "does not exist"],
    );
    let leftovers: Vec<_> = std::fs::read_dir(dir.parent().unwrap())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".partial"))
        .collect();
    assert!(leftovers.is_empty(), "stray partial files: {leftovers:?}");
    // A failing run never touches an output that is already there.
    let keep = tmp("keep.safetensors");
    std::fs::write(&keep, b"precious").unwrap();
    let bad = inputs_file("bad.safetensors", 2, f32::NAN);
    fails_with(
        &[
            "run",
            "--weights",
            s(&m),
            "--inputs",
            s(&bad),
            "--out",
            s(&keep),
            "--backend",
            "cpu",
        ],
        &["non-finite"],
    );
    assert_eq!(std::fs::read(&keep).unwrap(), b"precious");
}

#[test]
fn eval_backend_both_runs_and_compares_both() {
    let mut args = eval_args(Path::new(EXCERPT));
    let n = args.len();
    args[n - 1] = "both".into();
    args.push("--json".into());
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (ok, out, err) = vitped(&args);
    assert!(ok, "{err}");
    assert!(err.contains("largest |gpu - cpu|"), "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let d = v["max_gpu_cpu_difference"].as_f64().expect("a difference");
    assert!(d < 1e-4, "{d}");
}

#[test]
fn eval_names_the_window_whose_result_is_not_finite() {
    // Finite but enormous weights: the embedding overflows to inf, LayerNorm
    // turns it into NaN, and the window must be named, not scored.
    let model = Model::init(BBOX, 1).unwrap();
    let mut tensors = BTreeMap::new();
    for (name, shape) in model.tensors() {
        let n: usize = shape.iter().product();
        tensors.insert(name.clone(), Tensor::new(shape.clone(), vec![3e38; n]));
    }
    let p = tmp("overflow.safetensors");
    let meta = HashMap::from([(vitped::model::CONFIG_KEY.to_string(), BBOX.to_string())]);
    vitped::io::write(&p, &tensors, meta).unwrap();
    fails_with(
        &[
            "eval",
            "--jaad",
            EXCERPT,
            "--weights",
            s(&p),
            "--backend",
            "cpu",
        ],
        &[
            "video video_0092, pedestrian",
            "window from frame",
            "non-finite probability",
        ],
    );
}
