//! The context features a camera gives: orientation from keypoints (on real
//! vtest crops whose orientation was read by eye), the shipped pixel-path
//! model run from pixels with those features filled, and the features only
//! an annotator knows refused with the reason.

mod common;

use std::path::Path;

use common::{s, tmp, vitped};
use vitped::media::frames::Frame;
use vitped::perception::orientation::{orientation, Orientation};
use vitped::perception::pose::{PoseEstimator, SHIPPED};
use vitped::runtime::backend::Backend;

const FRAMES: &str = "tests/fixtures/vtest-excerpt/img1";
const TRACKS: &str = "tests/fixtures/vtest-excerpt/tracks.txt";
const PIXEL: &str = "weights/pixel-jaad_beh.safetensors";

/// Two fixture crops seen by eye: `f1_t1` walks towards the camera,
/// `f1_t5` walks side-on towards the image's left. Each crop is a whole
/// frame around a box 1/1.25 of its side, so the estimator sees exactly the
/// crop's pixels. (`f1_t2`, walking away, is read as right: MoveNet puts
/// the unseen nose off the shoulders' midpoint. Accuracy is measured on the
/// 258 labels of tests/orientation.rs, where 95 % of back views are right.)
#[test]
fn orientation_of_real_pedestrians_from_the_engines_keypoints() {
    let est = PoseEstimator::load(Path::new(SHIPPED)).unwrap();
    let cases = [("f1_t1", Orientation::Front), ("f1_t5", Orientation::Left)];
    for (name, want) in cases {
        let crop = Frame::read(Path::new(&format!("tests/fixtures/pose/{name}.png")), 1).unwrap();
        let side = crop.width as f32 / 1.25;
        let m = (crop.width as f32 - side) / 2.0;
        let bbox = [m, m, m + side, m + side];
        let mut session = est
            .session(&Backend::cpu(), 1, [crop.height, crop.width])
            .unwrap();
        let pose = session.estimate(&crop, &[bbox]).unwrap().remove(0);
        assert_eq!(
            orientation(&pose, side, 0.0),
            Some(want),
            "{name}: keypoints {pose:?}"
        );
    }
}

/// The shipped pixel-path model from frames: the detector finds the
/// pedestrians, and every saved window step carries at most one orientation
/// flag, most of them one (keypoints or motion said), and 0/1 scene flags.
#[test]
fn the_pixel_model_runs_from_pixels_with_orientation_filled() {
    let (out, saved) = (tmp("out"), tmp("inputs.safetensors"));
    let extra = ["--no-overlay", "--save-inputs", s(&saved)];
    let (ok, _, err) = vitped(&predict_args(PIXEL, &extra, &out));
    assert!(ok, "{err}");
    let rows = std::fs::read_to_string(out.join("predictions.csv")).unwrap();
    assert!(rows.lines().count() > 10, "{rows}");
    let file = vitped::io::read(&saved).unwrap();
    let t = &file.tensors["nonvisual"];
    // bbox 4, center 2, orientation 4, stop_sign 1, traffic_light 2 per step.
    let width = *t.shape.last().unwrap();
    assert_eq!(width, 13);
    let steps: Vec<&[f32]> = t.data.chunks(width).collect();
    let flagged = steps
        .iter()
        .filter(|step| {
            let facing: f32 = step[6..10].iter().sum();
            assert!(
                step[6..13].iter().all(|v| *v == 0.0 || *v == 1.0),
                "{step:?}"
            );
            assert!(facing <= 1.0, "{step:?}");
            facing == 1.0
        })
        .count();
    assert!(
        flagged * 2 > steps.len(),
        "{flagged} of {} steps have an orientation",
        steps.len()
    );
}

/// `predict` on the CPU over the excerpt's frames with `weights`, `extra`
/// flags and `--out out`.
fn predict_args<'a>(weights: &'a str, extra: &[&'a str], out: &'a Path) -> Vec<&'a str> {
    let mut args = vec![
        "predict",
        "--backend",
        "cpu",
        "--frames",
        FRAMES,
        "--weights",
        weights,
    ];
    args.extend(extra);
    args.extend(["--out", s(out)]);
    args
}

/// `predict` over the excerpt's frames with `weights` and `extra` flags
/// fails naming each of `needles`, and leaves no output folder.
fn refused(weights: &str, extra: &[&str], needles: &[&str]) {
    let out = tmp("out");
    common::fails_with(&predict_args(weights, extra, &out), needles);
    assert!(!out.exists(), "a refused run leaves no folder");
}

/// Scene features come from the detector: with given tracks it runs beside
/// them for the scene, and the given tracks are the pedestrians predicted.
#[test]
fn the_pixel_model_runs_on_given_tracks_with_the_detector_beside() {
    let out = tmp("out");
    let extra = ["--tracks", TRACKS, "--no-overlay"];
    let (ok, _, err) = vitped(&predict_args(PIXEL, &extra, &out));
    assert!(ok, "{err}");
    let given: std::collections::BTreeSet<String> = std::fs::read_to_string(TRACKS)
        .unwrap()
        .lines()
        .map(|l| l.split(',').nth(1).unwrap().to_string())
        .collect();
    let rows = std::fs::read_to_string(out.join("predictions.csv")).unwrap();
    let tracks: Vec<&str> = rows
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap())
        .collect();
    assert!(tracks.len() > 30, "{} rows", tracks.len());
    assert!(
        tracks.iter().all(|t| given.contains(*t)),
        "only the given tracks"
    );
    assert!(
        !out.join("detections.txt").exists(),
        "the detector found no pedestrians here"
    );
}

/// A model reading what only an annotator knows is refused, naming it.
#[test]
fn predict_refuses_features_a_camera_cannot_give() {
    refused(
        "weights/context-jaad_beh.safetensors",
        &[],
        &["ped_crossing", "only a person annotating", "vitped eval"],
    );
}

/// `poses.csv`'s keypoints of `dets` at `frame`.
fn poses_at(
    path: &Path,
    frame: usize,
    dets: &[vitped::perception::tracks::Detection],
) -> Vec<vitped::perception::pose::Pose> {
    use vitped::perception::pose::Keypoint;
    let text = std::fs::read_to_string(path).unwrap();
    let rows: Vec<Vec<&str>> = text.lines().map(|l| l.split(',').collect()).collect();
    dets.iter()
        .map(|d| {
            let mut p = [Keypoint {
                x: 0.0,
                y: 0.0,
                score: 0.0,
            }; 17];
            let joints = rows
                .iter()
                .filter(|f| f[0] == frame.to_string() && f[1] == d.track);
            for (k, f) in joints.enumerate() {
                let v = |i: usize| f[i].parse().unwrap();
                p[k] = Keypoint {
                    x: v(3),
                    y: v(4),
                    score: v(5),
                };
            }
            p
        })
        .collect()
}

/// `context.csv` says what the overlays draw: frame 3's overlay (drawn
/// before any window is full, so its labels hold the track and the
/// orientation only) is redrawn from the file's boxes and orientations and
/// `poses.csv`'s keypoints. It matches that redrawing, to the pixels the
/// files' two decimals move, and not the one with every orientation
/// turned; every row's cue is one of the three and empty orientations say
/// `none`.
#[test]
fn context_csv_says_what_the_overlay_draws() {
    use vitped::media::overlay::draw_posed;
    use vitped::perception::tracks::Detection;
    let out = tmp("out");
    let (ok, _, err) = vitped(&predict_args(PIXEL, &[], &out));
    assert!(ok, "{err}");
    let text = std::fs::read_to_string(out.join("context.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("frame,track,x1,y1,x2,y2,orientation,orientation_from,stop_sign,traffic_light")
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    for r in &rows {
        assert!(["keypoints", "motion", "none"].contains(&r[7]), "{r:?}");
        assert_eq!(r[6].is_empty(), r[7] == "none", "{r:?}");
        assert!(
            ["0", "1"].contains(&r[8]) && ["", "red", "green"].contains(&r[9]),
            "{r:?}"
        );
    }
    let at3: Vec<&Vec<&str>> = rows.iter().filter(|r| r[0] == "3").collect();
    assert!(at3.len() >= 3, "{at3:?}");
    let dets: Vec<Detection> = at3
        .iter()
        .map(|r| Detection {
            track: r[1].into(),
            bbox: [2, 3, 4, 5].map(|i| r[i].parse().unwrap()),
            score: 1.0,
        })
        .collect();
    let word = |w: &str| {
        ["front", "back", "left", "right"]
            .iter()
            .position(|o| *o == w)
    };
    let said: Vec<Option<usize>> = at3.iter().map(|r| word(r[6])).collect();
    assert!(said.iter().filter(|s| s.is_some()).count() >= 2, "{at3:?}");
    let poses = poses_at(&out.join("poses.csv"), 3, &dets);
    let frame = Frame::read(Path::new(&format!("{FRAMES}/000003.jpg")), 3).unwrap();
    let drawn = image::open(out.join("overlay/000003.png"))
        .unwrap()
        .to_rgb8();
    let redraw = |turn: usize| {
        let facing: Vec<Option<Orientation>> = said
            .iter()
            .map(|s| {
                s.map(|k| {
                    [
                        Orientation::Front,
                        Orientation::Back,
                        Orientation::Left,
                        Orientation::Right,
                    ][(k + turn) % 4]
                })
            })
            .collect();
        let img = draw_posed(&frame, &dets, &poses, &facing, &Default::default()).unwrap();
        img.pixels()
            .zip(drawn.pixels())
            .filter(|(a, b)| a != b)
            .count()
    };
    let (same, turned) = (redraw(0), redraw(1));
    println!("{same} pixels differ from the file's redrawing, {turned} from the turned one");
    assert!(
        same * 20 < turned.max(1),
        "{same} pixels differ from the file's, {turned} turned"
    );
}
