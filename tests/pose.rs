//! The shipped pose estimator (MoveNet lightning, converted from TF.js)
//! against TF.js itself: `tests/fixtures/pose/movenet-lightning-tfjs.json`
//! holds what `tools/tfjs/movenet_reference.mjs` computed with
//! tfjs-backend-cpu on four real vtest person crops (PNG, so both sides read
//! the same pixels). Raw head outputs must agree to 1e-3 and the decoded
//! keypoints to 0.5 px, on both backends, with all four crops in one
//! submission.

mod common;

use std::path::Path;

use serde_json::Value;
use vitped::backend::Backend;
use vitped::vision::frames::Frame;
use vitped::vision::pose::{CropGeometry, PoseEstimator, SHIPPED};

const RAW_TOL: f32 = 1e-3;
const PX_TOL: f32 = 0.5;

fn fixture() -> Value {
    let text =
        std::fs::read_to_string("tests/fixtures/pose/movenet-lightning-tfjs.json").unwrap();
    serde_json::from_str(&text).unwrap()
}

fn floats(v: &Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect()
}

fn max_diff(got: &[f32], want: &[f32], what: &str) -> f32 {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    got.iter()
        .zip(want)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max)
}

/// Every `every`-th cell's channels, as the fixture samples them.
fn sampled(v: &[f32], channels: usize, every: usize) -> Vec<f32> {
    (0..v.len() / channels)
        .step_by(every)
        .flat_map(|c| v[c * channels..(c + 1) * channels].to_vec())
        .collect()
}

/// The crops side by side in one frame, so one submission cuts all four.
fn strip(crops: &[Frame]) -> Frame {
    let s = crops[0].width;
    let w = s * crops.len();
    let mut rgb = vec![0u8; s * w * 3];
    for (k, c) in crops.iter().enumerate() {
        assert_eq!((c.width, c.height), (s, s));
        for y in 0..s {
            let dst = (y * w + k * s) * 3;
            rgb[dst..dst + s * 3].copy_from_slice(&c.rgb[y * s * 3..(y + 1) * s * 3]);
        }
    }
    Frame {
        index: 1,
        width: w,
        height: s,
        rgb,
    }
}

fn matches_tfjs(backend: Backend) {
    let fx = fixture();
    let every = fx["sample_every"].as_u64().unwrap() as usize;
    let want = fx["crops"].as_array().unwrap();
    let crops: Vec<Frame> = want
        .iter()
        .map(|c| Frame::read(Path::new(c["file"].as_str().unwrap()), 1).unwrap())
        .collect();
    let frame = strip(&crops);
    let est = PoseEstimator::load(Path::new(SHIPPED)).unwrap();
    let s = est.config.input.size;
    let mut session = est
        .session(&backend, crops.len(), [frame.height, frame.width])
        .unwrap();
    let geo: Vec<CropGeometry> = (0..crops.len())
        .map(|k| {
            let mut g = CropGeometry::whole([s, s], s);
            g.row.src[0] = k * s;
            g
        })
        .collect();
    let out = session.run_raw(&frame, &geo).unwrap();
    let cells = est.config.cells * est.config.cells;
    let (mut raw, mut px) = (0f32, 0f32);
    for (k, w) in want.iter().enumerate() {
        let part = |v: &[f32], ch: usize| v[k * cells * ch..(k + 1) * cells * ch].to_vec();
        let what = format!("crop {k} ({})", w["file"]);
        raw = raw.max(max_diff(&part(&out.center, 1), &floats(&w["center"]), &what));
        for (name, v, ch) in [
            ("heatmap", &out.heatmap, 17),
            ("regress", &out.regress, 34),
            ("offset", &out.offset, 34),
        ] {
            let got = sampled(&part(v, ch), ch, every);
            raw = raw.max(max_diff(&got, &floats(&w[name]), &format!("{what} {name}")));
        }
        let kps = session.decode_crop(&out, k);
        let tf = floats(&w["keypoints"]);
        for (j, [y, x, score]) in kps.iter().enumerate() {
            let (ty, tx, ts) = (tf[3 * j], tf[3 * j + 1], tf[3 * j + 2]);
            px = px.max((y - ty).abs().max((x - tx).abs()) * s as f32);
            assert!(
                (score - ts).abs() <= RAW_TOL,
                "{what} keypoint {j}: score {score} against TF.js {ts}"
            );
        }
        // The geometry maps the unit square back onto the crop's own pixels.
        let [fx0, fy0] = geo[k].to_frame(tf[1], tf[0]);
        assert!((fx0 - (k * s) as f32 - tf[1] * s as f32).abs() < 1e-3 && (fy0 - tf[0] * s as f32).abs() < 1e-3);
    }
    eprintln!(
        "{}: heads within {raw:e} of TF.js, keypoints within {px} px",
        backend.name()
    );
    assert!(raw <= RAW_TOL, "{}: heads differ from TF.js by {raw:e}", backend.name());
    assert!(px <= PX_TOL, "{}: keypoints differ from TF.js by {px} px", backend.name());
}

#[test]
fn pose_matches_tfjs_on_the_cpu() {
    matches_tfjs(Backend::cpu());
}

#[test]
fn pose_matches_tfjs_on_the_gpu() {
    matches_tfjs(Backend::gpu(common::gpu()));
}
