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
use vitped::media::frames::Frame;
use vitped::perception::pose::{CropGeometry, PoseEstimator, SHIPPED};
use vitped::runtime::backend::Backend;

const RAW_TOL: f32 = 1e-3;
const PX_TOL: f32 = 0.5;

fn fixture() -> Value {
    let text = std::fs::read_to_string("tests/fixtures/pose/movenet-lightning-tfjs.json").unwrap();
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
    Frame::new(1, w, s, rgb)
}

/// The fixture's crop images.
fn read_crops(crops: &[Value]) -> Vec<Frame> {
    crops
        .iter()
        .map(|c| Frame::read(Path::new(c["file"].as_str().unwrap()), 1).unwrap())
        .collect()
}

/// Each of `n` crops of side `s`, side by side in [`strip`]'s frame, whole.
fn side_by_side(n: usize, s: usize) -> Vec<CropGeometry> {
    (0..n)
        .map(|k| {
            let mut g = CropGeometry::whole([s, s], s);
            g.row.src[0] = k * s;
            g
        })
        .collect()
}

fn matches_tfjs(backend: Backend) {
    let fx = fixture();
    let every = fx["sample_every"].as_u64().unwrap() as usize;
    let want = fx["crops"].as_array().unwrap();
    let crops = read_crops(want);
    let frame = strip(&crops);
    let est = PoseEstimator::load(Path::new(SHIPPED)).unwrap();
    let s = est.config.input.size;
    let mut session = est
        .session(&backend, crops.len(), [frame.height, frame.width])
        .unwrap();
    let geo = side_by_side(crops.len(), s);
    let out = session.run_raw(&frame, &geo).unwrap();
    if backend.name() == "cpu" && rayon::current_num_threads() > 1 {
        // The crops ran as parts that each read the whole frame.
        assert!(session.parts() > 1, "{} parts", session.parts());
    }
    let cells = est.config.cells * est.config.cells;
    let (mut raw, mut px) = (0f32, 0f32);
    for (k, w) in want.iter().enumerate() {
        let part = |v: &[f32], ch: usize| v[k * cells * ch..(k + 1) * cells * ch].to_vec();
        let what = format!("crop {k} ({})", w["file"]);
        raw = raw.max(max_diff(
            &part(&out.center, 1),
            &floats(&w["center"]),
            &what,
        ));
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
        assert!(
            (fx0 - (k * s) as f32 - tf[1] * s as f32).abs() < 1e-3
                && (fy0 - tf[0] * s as f32).abs() < 1e-3
        );
    }
    eprintln!(
        "{}: heads within {raw:e} of TF.js, keypoints within {px} px",
        backend.name()
    );
    assert!(
        raw <= RAW_TOL,
        "{}: heads differ from TF.js by {raw:e}",
        backend.name()
    );
    assert!(
        px <= PX_TOL,
        "{}: keypoints differ from TF.js by {px} px",
        backend.name()
    );
}

#[test]
fn pose_matches_tfjs_on_the_cpu() {
    matches_tfjs(Backend::cpu());
}

#[test]
fn pose_matches_tfjs_on_the_gpu() {
    matches_tfjs(Backend::gpu(common::gpu()));
}

/// A CPU session planned for eight crops, a crop a part, runs three as
/// three parts (`Plan::run_first`): the heads a three-crop session gives,
/// to the bit, from the parts' reads copied as each part ends.
#[test]
fn a_session_for_eight_crops_runs_three_alone() {
    let fx = fixture();
    let crops = read_crops(&fx["crops"].as_array().unwrap()[..3]);
    let frame = strip(&crops);
    let est = PoseEstimator::load(Path::new(SHIPPED)).unwrap();
    let s = est.config.input.size;
    let size = [frame.height, frame.width];
    let geo = side_by_side(3, s);
    let mut eight = est.session(&Backend::cpu(), 8, size).unwrap();
    if rayon::current_num_threads() > 1 {
        assert!(eight.runs_fewer(), "{} parts of 8 crops", eight.parts());
    }
    let mut three = est.session(&Backend::cpu(), 3, size).unwrap();
    let (a, b) = (
        eight.run_raw(&frame, &geo).unwrap(),
        three.run_raw(&frame, &geo).unwrap(),
    );
    assert!(a.heatmap == b.heatmap && a.center == b.center);
    assert!(a.regress == b.regress && a.offset == b.offset);
    // Eight crops again, then three: nothing of the eight is left over.
    let mut all = geo.clone();
    all.extend(geo.iter().rev().chain(&geo[..2]).copied());
    eight.run_raw(&frame, &all).unwrap();
    let again = eight.run_raw(&frame, &geo).unwrap();
    assert!(again.heatmap == b.heatmap && again.offset == b.offset);
}

const FRAMES: &str = "tests/fixtures/vtest-excerpt/img1";
const TRACKS: &str = "tests/fixtures/vtest-excerpt/tracks.txt";

/// `predict --pose` over the excerpt with its tracks: one `poses.csv` row
/// per joint of every tracked box of every frame, in the order the header
/// and the COCO names say, inside the frame; the predictions are the same
/// as without --pose (the box model does not read poses).
#[test]
fn predict_with_pose_writes_every_joint_of_every_tracked_pedestrian() {
    use common::{s, tmp, vitped};
    let (with, without) = (tmp("with"), tmp("without"));
    let run = |out: &std::path::Path, pose: bool| {
        let mut args = vec![
            "predict",
            "--weights",
            "weights/bbox-only-jaad_all.safetensors",
            "--backend",
            "cpu",
            "--frames",
            FRAMES,
            "--tracks",
            TRACKS,
            "--out",
            s(out),
            "--no-overlay",
        ];
        if pose {
            args.push("--pose");
        }
        let (ok, text, err) = vitped(&args);
        assert!(ok, "{err}");
        format!("{text}{err}")
    };
    let said = run(&with, true);
    run(&without, false);
    // Where the rows are, and the pose stage's share of the time.
    assert!(
        said.contains("poses.csv") && said.contains(", pose "),
        "{said}"
    );
    let read = |p: std::path::PathBuf| std::fs::read_to_string(p).unwrap();
    assert_eq!(
        read(with.join("predictions.csv")),
        read(without.join("predictions.csv"))
    );
    assert!(!without.join("poses.csv").exists());
    let text = read(with.join("poses.csv"));
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("frame,track,joint,x,y,score"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let tracks = vitped::perception::tracks::Tracks::read(Path::new(TRACKS)).unwrap();
    let boxes: usize = (1..=40).map(|f| tracks.at(f).len()).sum();
    assert_eq!(rows.len(), 17 * boxes);
    let mut confident = 0;
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r[2], vitped::perception::pose::KEYPOINTS[i % 17], "row {i}");
        let (x, y, score): (f32, f32, f32) = (
            r[3].parse().unwrap(),
            r[4].parse().unwrap(),
            r[5].parse().unwrap(),
        );
        assert!((0.0..=1.0).contains(&score), "row {i}: {r:?}");
        // A keypoint lies in its box's crop, a square of 1.25 × the longer
        // side, give or take the rounding of its edges and two of its 48 cells
        // (an offset may reach past the last).
        let frame: usize = r[0].parse().unwrap();
        let b = tracks
            .at(frame)
            .iter()
            .find(|d| d.track == r[1])
            .unwrap()
            .bbox;
        let side = (b[2] - b[0]).max(b[3] - b[1]) as f32 * 1.25;
        let (cx, cy) = ((b[0] + b[2]) as f32 / 2.0, (b[1] + b[3]) as f32 / 2.0);
        let reach = side / 2.0 + 1.0 + 2.0 * side / 48.0;
        assert!(
            (x - cx).abs() <= reach && (y - cy).abs() <= reach,
            "row {i}: {r:?} outside the crop of {b:?}"
        );
        confident += usize::from(score >= vitped::perception::pose::MIN_SCORE);
    }
    // People are in the crops: most keypoints are found.
    assert!(
        confident * 2 > rows.len(),
        "{confident} of {} keypoints seen",
        rows.len()
    );
}

/// A model that reads `pose` gets the estimator without --pose, and its
/// windows carry the keypoints (non-zero `pose` values in the saved inputs).
#[test]
fn a_model_reading_pose_gets_poses_from_pixels() {
    use common::{s, tmp, vitped};
    let (m, out, saved) = (tmp("m.safetensors"), tmp("out"), tmp("inputs.safetensors"));
    vitped::Model::init(include_str!("../weights/configs/nonvisual.json"), 1)
        .unwrap()
        .save(&m)
        .unwrap();
    let (ok, _, err) = vitped(&[
        "predict",
        "--backend",
        "cpu",
        "--frames",
        FRAMES,
        "--tracks",
        TRACKS,
        "--weights",
        s(&m),
        "--out",
        s(&out),
        "--no-overlay",
        "--save-inputs",
        s(&saved),
    ]);
    assert!(ok, "{err}");
    assert!(out.join("poses.csv").exists(), "{err}");
    let file = vitped::io::read(&saved).unwrap();
    let t = &file.tensors["nonvisual"];
    // bbox 4, center 2, pose 36, speed 5 per step.
    let width = *t.shape.last().unwrap();
    assert_eq!(width, 4 + 2 + 36 + 5);
    let poses: Vec<f32> = t
        .data
        .chunks(width)
        .flat_map(|step| step[6..42].to_vec())
        .collect();
    let nonzero = poses.iter().filter(|v| **v != 0.0).count();
    assert!(
        nonzero * 2 > poses.len(),
        "{nonzero} of {} pose values set",
        poses.len()
    );
    assert!(poses.iter().all(|v| (0.0..=1.0).contains(v)));
}

#[test]
fn a_detector_file_is_not_a_pose_estimator() {
    let e = PoseEstimator::load(Path::new("weights/nanodet-g-416.safetensors"))
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("vitped-detector-1") && e.contains("vitped-pose-1"),
        "{e}"
    );
    common::fails_with(
        &[
            "predict",
            "--frames",
            FRAMES,
            "--tracks",
            TRACKS,
            "--out",
            "/tmp/vitped-never",
            "--pose-weights",
            "weights/nanodet-g-416.safetensors",
        ],
        &["nanodet-g-416.safetensors", "vitped-pose-1"],
    );
    assert!(!Path::new("/tmp/vitped-never").exists());
    // And the other way round: a pose file is not a model.
    common::fails_with(
        &["inspect", "weights/movenet-lightning.safetensors"],
        &["pose estimator", "--pose-weights"],
    );
}

/// JAAD annotates the appearance of every behaviour-annotated pedestrian
/// but of only some others: on jaad_all an orientation model is refused
/// with the reason, unless the flag says the user knows.
#[test]
fn eval_refuses_appearance_models_on_jaad_all_unless_told() {
    let excerpt = "tests/fixtures/jaad-excerpt";
    let w = "weights/context-jaad_beh.safetensors";
    let base = [
        "eval",
        "--jaad",
        excerpt,
        "--weights",
        w,
        "--backend",
        "cpu",
    ];
    let mut all = base.to_vec();
    all.extend(["--subset", "all"]);
    common::fails_with(
        &all,
        &[
            "orientation",
            "jaad_all",
            "--allow-appearance-leak",
            "--subset beh",
        ],
    );
    all.push("--allow-appearance-leak");
    let (ok, _, err) = common::vitped(&all);
    assert!(ok && err.contains("overstate"), "{err}");
    let mut beh = base.to_vec();
    beh.extend(["--subset", "beh"]);
    let (ok, _, err) = common::vitped(&beh);
    assert!(ok, "{err}");
}

/// The largest submission plans within the GPU's dispatch limits (a grid
/// past 65,535 workgroups per dimension is refused at plan time).
#[test]
fn the_largest_pose_submission_plans_on_the_gpu() {
    let est = PoseEstimator::load(Path::new(SHIPPED)).unwrap();
    let gpu = Backend::gpu(common::gpu());
    let s = est
        .session(&gpu, vitped::perception::pose::MAX_CROPS, [576, 768])
        .unwrap();
    assert_eq!(s.capacity(), vitped::perception::pose::MAX_CROPS);
    let e = est
        .session(&gpu, vitped::perception::pose::MAX_CROPS + 1, [576, 768])
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("pose crops per submission"), "{e}");
}

/// vtest.avi frame 754: a woman seen from behind (box x 201–232) with a man
/// walking in front of her to her right. Her crop, wider than her box,
/// holds him, and MoveNet puts most of her keypoints on his body (x
/// 232–258): they are dropped, so nothing is read from them, while his
/// own box keeps his keypoints. A keypoint outside a box by more than the
/// margin is dropped whatever the rest.
#[test]
fn keypoints_of_the_neighbour_are_dropped() {
    use vitped::perception::pose::{isolate, Keypoint, MIN_SCORE, OUTSIDE_MARGIN};
    let est = PoseEstimator::load(Path::new(SHIPPED)).unwrap();
    let frame = Frame::read(
        Path::new("tests/fixtures/orientation/frames/000754.jpg"),
        754,
    )
    .unwrap();
    let her = [201.58, 203.63, 231.99, 273.47];
    let him = [227.98, 219.25, 267.0, 309.58];
    let mut s = est
        .session(&Backend::cpu(), 2, [frame.height, frame.width])
        .unwrap();
    let poses = s.estimate(&frame, &[her, him]).unwrap();
    let seen = |p: &[Keypoint; 17]| p.iter().filter(|k| k.score >= MIN_SCORE).count();
    assert_eq!(seen(&poses[0]), 0, "her keypoints are his: {:?}", poses[0]);
    assert!(seen(&poses[1]) >= 10, "his own: {:?}", poses[1]);
    // One stray keypoint among many of its own body: only it goes.
    let k = |x, y| Keypoint { x, y, score: 0.9 };
    let mut p = [k(215.0, 240.0); 17];
    let m = OUTSIDE_MARGIN * (her[3] - her[1]);
    p[3] = k(her[2] + m + 1.0, 240.0);
    p[4] = k(her[2] + m - 1.0, 240.0);
    assert!(!isolate(&mut p, her));
    assert_eq!((p[3].score, p[4].score, seen(&p)), (0.0, 0.9, 16));
}
