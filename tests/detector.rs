//! The shipped detector (NanoDet-g, converted from TF.js) against TF.js
//! itself: `tests/fixtures/detector/nanodet-tfjs.json` holds what
//! `tools/tfjs/nanodet_reference.mjs` computed with tfjs-backend-cpu on three
//! real vtest frames (PNG, so both sides decode the same pixels). Raw head
//! outputs must agree to 1e-3, the boxes after NMS must be the same cells
//! with coordinates within 0.5 px, on both backends.

mod common;

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use serde_json::Value;
use vitped::io::tensor::Tensor;
use vitped::media::frames::Frame;
use vitped::ops::{Conv2d, ConvActivation};
use vitped::perception::detector::{BoxDetection, DecodeOptions, Detector, HeadOutputs, SHIPPED};
use vitped::runtime::backend::Backend;

const RAW_TOL: f32 = 1e-3;
const BOX_TOL: f64 = 0.5;

fn fixture() -> Value {
    let text = std::fs::read_to_string("tests/fixtures/detector/nanodet-tfjs.json").unwrap();
    serde_json::from_str(&text).unwrap()
}

fn floats(v: &Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect()
}

fn frames(fx: &Value) -> Vec<Frame> {
    fx["frames"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
        .map(|(i, f)| {
            // Paths from the repository root, as the fixture's maker was given them.
            Frame::read(Path::new(f["file"].as_str().unwrap()), i + 1).unwrap()
        })
        .collect()
}

fn max_diff(got: &[f32], want: &[f32], what: &str) -> f32 {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    got.iter()
        .zip(want)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max)
}

/// The decode options the fixture's maker gave TF.js.
fn decode_options(d: &Value) -> DecodeOptions {
    DecodeOptions {
        class: d["class"].as_u64().unwrap() as usize,
        score_threshold: d["score_threshold"].as_f64().unwrap() as f32,
        iou_threshold: d["iou_threshold"].as_f64().unwrap() as f32,
        max_detections: d["max_detections"].as_u64().unwrap() as usize,
    }
}

/// The largest difference of frame `b`'s raw head outputs (person scores of
/// every cell, all scores and bins of the sampled cells) from the fixture's `f`.
fn head_diff(f: &Value, b: usize, raw: &[HeadOutputs], det: &Detector, class: usize) -> f32 {
    let mut worst = 0f32;
    for (k, (h, spec)) in f["heads"]
        .as_array()
        .unwrap()
        .iter()
        .zip(&det.config.heads)
        .enumerate()
    {
        let cells = spec.cells[0] * spec.cells[1];
        let (nc, nb) = (spec.classes, 4 * (spec.reg_max + 1));
        let scores = &raw[k].scores[b * cells * nc..(b + 1) * cells * nc];
        let bins = &raw[k].bins[b * cells * nb..(b + 1) * cells * nb];
        let person: Vec<f32> = (0..cells).map(|c| scores[c * nc + class]).collect();
        let what = format!("frame {b} head {k}");
        worst = worst.max(max_diff(&person, &floats(&h["person"]), &what));
        let sampled: Vec<usize> = h["sampled_cells"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_u64().unwrap() as usize)
            .collect();
        assert!(!sampled.is_empty(), "{what}: no sampled cells");
        let got_s: Vec<f32> = sampled
            .iter()
            .flat_map(|&c| scores[c * nc..(c + 1) * nc].to_vec())
            .collect();
        let got_b: Vec<f32> = sampled
            .iter()
            .flat_map(|&c| bins[c * nb..(c + 1) * nb].to_vec())
            .collect();
        worst = worst.max(max_diff(&got_s, &floats(&h["sampled_scores"]), &what));
        worst = worst.max(max_diff(&got_b, &floats(&h["sampled_bins"]), &what));
    }
    worst
}

/// Frame `b`'s boxes after NMS against the fixture's `f`: the same cells in
/// the same order, coordinates within `BOX_TOL`, scores within `RAW_TOL`.
fn check_boxes(f: &Value, b: usize, got: &[BoxDetection]) {
    let want = f["boxes"].as_array().unwrap();
    assert!(!want.is_empty(), "frame {b}: the fixture has no boxes");
    assert_eq!(
        got.len(),
        want.len(),
        "frame {b}: {} boxes, TF.js kept {}: {got:?}",
        got.len(),
        want.len()
    );
    for (g, w) in got.iter().zip(want) {
        assert_eq!(
            (g.head, g.cell),
            (
                w["head"].as_u64().unwrap() as usize,
                w["cell"].as_u64().unwrap() as usize
            ),
            "frame {b}: box order"
        );
        for (a, e) in g.bbox.iter().zip(floats(&w["bbox"])) {
            assert!(
                (a - e as f64).abs() <= BOX_TOL,
                "frame {b}: box {:?} against TF.js {:?}",
                g.bbox,
                w["bbox"]
            );
        }
        assert!((g.score - w["score"].as_f64().unwrap() as f32).abs() <= RAW_TOL);
    }
}

/// Runs both frames as one batch on `backend` and checks every fixture value.
fn matches_tfjs(backend: Backend) {
    let fx = fixture();
    let frames = frames(&fx);
    let det = Detector::load(Path::new(SHIPPED)).unwrap();
    let mut s = det
        .session(&backend, frames.len(), [frames[0].height, frames[0].width])
        .unwrap();
    let refs: Vec<&Frame> = frames.iter().collect();
    let raw: Vec<HeadOutputs> = s.run_raw(&refs).unwrap();
    let opts = decode_options(&fx["decode"]);
    let boxes = s.detect(&refs, &opts).unwrap();
    let mut worst = 0f32;
    for (b, f) in fx["frames"].as_array().unwrap().iter().enumerate() {
        worst = worst.max(head_diff(f, b, &raw, &det, opts.class));
        check_boxes(f, b, &boxes[b]);
    }
    assert!(
        worst <= RAW_TOL,
        "{}: head outputs differ from TF.js by {worst:e}",
        backend.name()
    );
    eprintln!(
        "{}: largest difference from TF.js {worst:e}",
        backend.name()
    );
}

#[test]
fn detector_matches_tfjs_on_the_cpu() {
    matches_tfjs(Backend::cpu());
}

#[test]
fn detector_matches_tfjs_on_the_gpu() {
    matches_tfjs(Backend::gpu(common::gpu()));
}

/// The overlay check in numbers: the detector finds people where the
/// stand-in tracks of the excerpt (OpenCV's HOG detector) put them. Frame 25
/// has a HOG box around the pair at x ≈ 660–730; a NanoDet box overlaps it.
#[test]
fn detector_finds_the_pedestrians_the_excerpt_tracks_hold() {
    let tracks = vitped::perception::tracks::Tracks::read(Path::new(
        "tests/fixtures/vtest-excerpt/tracks.txt",
    ))
    .unwrap();
    let frame = Frame::read(
        Path::new("tests/fixtures/vtest-excerpt/crops/frame000025.png"),
        25,
    )
    .unwrap();
    let det = Detector::load(Path::new(SHIPPED)).unwrap();
    let mut s = det
        .session(&Backend::cpu(), 1, [frame.height, frame.width])
        .unwrap();
    let boxes = &s.detect(&[&frame], &DecodeOptions::default()).unwrap()[0];
    let hog = tracks.at(25);
    assert!(!hog.is_empty());
    let matched = hog
        .iter()
        .filter(|t| {
            boxes
                .iter()
                .any(|b| vitped::perception::detector::decode::iou(&b.bbox, &t.bbox) > 0.3)
        })
        .count();
    assert!(
        matched >= 1,
        "no NanoDet box overlaps a HOG box of frame 25: {boxes:?} vs {hog:?}"
    );
}

#[test]
fn a_model_file_is_not_a_detector() {
    let e = Detector::load(&common::bbox_model())
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("intention model") && e.contains("vitped-detector-1"),
        "{e}"
    );
}

#[test]
fn bad_detector_configs_are_refused_by_field() {
    use vitped::perception::detector::DetectorConfig;
    let good = {
        let f = vitped::io::read(Path::new(SHIPPED)).unwrap();
        f.metadata["config"].clone()
    };
    assert!(DetectorConfig::parse(&good).is_ok());
    let mut v: Value = serde_json::from_str(&good).unwrap();
    v["layers"][3]["input"] = "nowhere".into();
    let e = DetectorConfig::parse(&v.to_string()).unwrap_err();
    assert!(e.contains("layers[3] reads `nowhere`"), "{e}");
    let mut v: Value = serde_json::from_str(&good).unwrap();
    v["input"]["height"] = 1_000_000.into();
    let e = DetectorConfig::parse(&v.to_string()).unwrap_err();
    assert!(e.contains("input.height") && e.contains("limit"), "{e}");
    let mut v: Value = serde_json::from_str(&good).unwrap();
    v["heads"][0]["classes"] = 3.into();
    let e = DetectorConfig::parse(&v.to_string()).unwrap_err();
    assert!(e.contains("heads[0] has 3 classes"), "{e}");
    let mut v: Value = serde_json::from_str(&good).unwrap();
    v["layers"][0]["op"] = "deformable_conv".into();
    let e = DetectorConfig::parse(&v.to_string()).unwrap_err();
    assert!(e.contains("deformable_conv"), "{e}");
}

/// `vitped detect` writes MOTChallenge detections: ten fields, 1-based
/// frames, id -1, boxes inside the frame, scores above the threshold.
#[test]
fn the_detect_command_writes_mot_detections() {
    let dir = common::tmp("detect");
    let out = dir.join("det.txt");
    std::fs::create_dir_all(out.parent().unwrap()).unwrap();
    let overlay = dir.join("overlay");
    let (ok, text, err) = common::vitped(&[
        "detect",
        "--frames",
        "tests/fixtures/vtest-excerpt/img1",
        "--out",
        common::s(&out),
        "--overlay",
        common::s(&overlay),
        "--backend",
        "cpu",
        "--min-score",
        "0.4",
    ]);
    assert!(ok, "{err}");
    assert!(text.contains("person boxes in 40 frames"), "{text}");
    let rows = std::fs::read_to_string(&out).unwrap();
    let mut frames = std::collections::BTreeSet::new();
    for line in rows.lines() {
        let f: Vec<f64> = line.split(',').map(|v| v.parse().unwrap()).collect();
        assert_eq!(f.len(), 10, "{line}");
        assert!(f[0] >= 1.0 && f[0] <= 40.0 && f[1] == -1.0, "{line}");
        assert!(
            f[2] >= 0.0 && f[3] >= 0.0 && f[2] + f[4] <= 768.01 && f[3] + f[5] <= 576.01,
            "{line}"
        );
        assert!(f[6] > 0.4 && f[6] <= 1.0, "{line}");
        frames.insert(f[0] as usize);
    }
    assert!(
        frames.len() >= 35,
        "boxes in only {} of 40 frames",
        frames.len()
    );
    // One overlay frame per source frame, at the source's size.
    let first = image::open(overlay.join("000001.png")).unwrap();
    assert_eq!((first.width(), first.height()), (768, 576));
    assert_eq!(std::fs::read_dir(&overlay).unwrap().count(), 40);
    // What `vitped track` reads.
    let dets = vitped::perception::tracks::Tracks::read_detections(&out).unwrap();
    assert_eq!(dets.boxes(), rows.lines().count());
}

#[test]
fn the_detect_command_refuses_bad_flags_and_files_by_name() {
    let dir = common::tmp("detect-bad");
    let out = dir.join("det.txt");
    std::fs::create_dir_all(out.parent().unwrap()).unwrap();
    let frames = "tests/fixtures/vtest-excerpt/img1";
    common::fails_with(
        &[
            "detect",
            "--frames",
            frames,
            "--out",
            common::s(&out),
            "--min-score",
            "1.5",
        ],
        &["--min-score"],
    );
    common::fails_with(
        &[
            "detect",
            "--frames",
            frames,
            "--out",
            common::s(&out),
            "--max-per-frame",
            "0",
        ],
        &["--max-per-frame"],
    );
    let model = common::bbox_model();
    common::fails_with(
        &[
            "detect",
            "--frames",
            frames,
            "--out",
            common::s(&out),
            "--detector",
            common::s(&model),
        ],
        &["intention model", "vitped-detector-1"],
    );
    common::fails_with(
        &[
            "detect",
            "--frames",
            "tests/fixtures/no-such-folder",
            "--out",
            common::s(&out),
        ],
        &["no-such-folder"],
    );
}

/// The seeded weights of the batch-norm test's one convolution and its BN.
struct BnConv {
    weight: Vec<f32>,
    bias: Vec<f32>,
    mean: Vec<f32>,
    var: Vec<f32>,
    gamma: Vec<f32>,
    beta: Vec<f32>,
    eps: f32,
}

impl BnConv {
    /// Draws every parameter from one seeded stream, in a fixed order.
    fn seeded(cin: usize, cout: usize) -> Self {
        let mut rng = vitped::rng::Rng::new(3);
        let weight = rng.vec_uniform(cout * 3 * 3 * cin, 0.5);
        let bias = rng.vec_uniform(cout, 0.5);
        let mean = rng.vec_uniform(cout, 0.5);
        let var: Vec<f32> = rng
            .vec_uniform(cout, 0.5)
            .iter()
            .map(|v| v.abs() + 0.1)
            .collect();
        let gamma = rng.vec_uniform(cout, 1.0);
        let beta = rng.vec_uniform(cout, 0.5);
        let eps = 1e-3f32;
        BnConv {
            weight,
            bias,
            mean,
            var,
            gamma,
            beta,
            eps,
        }
    }

    /// A one-layer detector of `h` × `w` frames: this conv with its BN, read as the only head.
    fn config(&self, h: usize, w: usize) -> Value {
        let eps = self.eps;
        serde_json::json!({
            "kind": "nanodet-gfl",
            "input": {"name": "image", "height": h, "width": w, "channels": 3, "scale": 1.0,
                      "resize": "bilinear-half-pixel"},
            "layers": [{"op": "conv2d", "input": "image", "output": "c", "weight": "c.w", "bias": "c.b",
                        "stride": [1, 1], "pad": [1, 1, 1, 1], "groups": 1, "activation": "none",
                        "batch_norm": {"mean": "bn.m", "variance": "bn.v", "scale": "bn.g",
                                       "offset": "bn.b", "epsilon": eps}}],
            "heads": [{"input": "c", "stride": 1, "cells": [h, w], "classes": 1, "reg_max": 1}],
            "classes": ["person"],
            "center_offset": 0.5
        })
    }

    /// The detector file's tensors, under the names `config` gives them.
    fn tensors(&self, cin: usize, cout: usize) -> BTreeMap<String, Tensor> {
        let mut tensors = BTreeMap::new();
        tensors.insert(
            "c.w".to_string(),
            Tensor::new(vec![cout, 3, 3, cin], self.weight.clone()),
        );
        for (n, v) in [
            ("c.b", &self.bias),
            ("bn.m", &self.mean),
            ("bn.v", &self.var),
            ("bn.g", &self.gamma),
            ("bn.b", &self.beta),
        ] {
            tensors.insert(n.to_string(), Tensor::new(vec![cout], v.clone()));
        }
        tensors
    }

    /// The expectation: the conv by the reference loop over `rgb`, then BN apart.
    fn expected(&self, rgb: &[u8], [h, w, cin, cout]: [usize; 4]) -> Vec<f32> {
        let op = Conv2d {
            x: 0,
            w: 0,
            bias: None,
            y: 0,
            batch: 1,
            height: h,
            width: w,
            cin,
            cout,
            kernel: [3, 3],
            stride: [1, 1],
            pad: [1, 1, 1, 1],
            groups: 1,
            act: ConvActivation::None,
        };
        let x: Vec<f32> = rgb.iter().map(|&v| v as f32).collect();
        let mut z = vec![0.0; h * w * cout];
        vitped::reference::conv2d::conv2d(&op, &x, &self.weight, Some(&self.bias), &mut z);
        for (i, v) in z.iter_mut().enumerate() {
            let c = i % cout;
            *v = (*v - self.mean[c]) / (self.var[c] + self.eps).sqrt() * self.gamma[c]
                + self.beta[c];
        }
        z
    }
}

/// Writes `tensors` as a detector file whose config is `config`.
fn write_detector(path: &Path, tensors: &BTreeMap<String, Tensor>, config: &Value) {
    let mut meta = HashMap::new();
    meta.insert("format".to_string(), "vitped-detector-1".to_string());
    meta.insert("config".to_string(), config.to_string());
    vitped::io::write(path, tensors, meta).unwrap();
}

/// Every cell's score and each side's first bin from `raw` against the
/// sigmoid and two-bin softmax of the expected conv output `z`.
fn check_bn_head(backend: &Backend, raw: &HeadOutputs, z: &[f32], cells: usize, cout: usize) {
    for cell in 0..cells {
        let zc = &z[cell * cout..(cell + 1) * cout];
        let score = 1.0 / (1.0 + (-zc[0]).exp());
        let got = raw.scores[cell];
        assert!(
            (got - score).abs() <= 1e-4 * score.max(1.0),
            "{} cell {cell}: {got} vs {score}",
            backend.name()
        );
        for side in 0..4 {
            let (a, b) = (zc[1 + 2 * side], zc[2 + 2 * side]);
            let p0 = 1.0 / (1.0 + (b - a).exp());
            let g = raw.bins[cell * 8 + side * 2];
            assert!(
                (g - p0).abs() <= 1e-4,
                "{} cell {cell} side {side}: {g} vs {p0}",
                backend.name()
            );
        }
    }
}

/// Batch norm after a convolution is folded into its weight and bias when
/// the graph is built: a one-layer detector with BN gives, on both
/// backends, what the conv (the reference loop) then BN computed apart give.
#[test]
fn batch_norm_is_folded_into_the_convolution() {
    let (h, w, cin, cout) = (7usize, 9usize, 3usize, 9usize); // 1 class + 4 × 2 bins
    let bn = BnConv::seeded(cin, cout);
    let config = bn.config(h, w);
    let mut tensors = bn.tensors(cin, cout);
    let path = common::tmp("bn-detector.safetensors");
    write_detector(&path, &tensors, &config);
    let det = Detector::load(&path).unwrap();
    let rgb: Vec<u8> = (0..h * w * 3).map(|i| (i * 37 % 251) as u8).collect();
    let frame = Frame::new(1, w, h, rgb.clone());
    // The expectation: the conv by the reference loop, then BN, sigmoid and softmax.
    let z = bn.expected(&rgb, [h, w, cin, cout]);
    for backend in [Backend::cpu(), Backend::gpu(common::gpu())] {
        let mut s = det.session(&backend, 1, [h, w]).unwrap();
        let raw = s.run_raw(&[&frame]).unwrap();
        check_bn_head(&backend, &raw[0], &z, h * w, cout);
    }
    // A non-positive variance + epsilon is refused, naming the tensor.
    tensors.insert(
        "bn.v".to_string(),
        Tensor::new(vec![cout], vec![-1.0; cout]),
    );
    write_detector(&path, &tensors, &config);
    let e = Detector::load(&path)
        .unwrap()
        .session(&Backend::cpu(), 1, [h, w])
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("bn.v") && e.contains("variance"), "{e}");
}
