//! The orientation estimator on the labelled vtest.avi set of
//! tests/fixtures/orientation (258 pedestrians read by eye on enlarged
//! crops to fit and hold out, 136 more on frames no fitting saw,
//! `tools/make_orientation_set.py`): the engine's keypoints and the
//! track's motion at each labelled box, held to the accuracy docs/POSE.md
//! reports ("Orientation, measured"). `--nocapture` prints the confusion
//! matrices.

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use vitped::media::frames::Frame;
use vitped::perception::orientation::{orientation, Orientation};
use vitped::perception::pose::{Pose, PoseEstimator, SHIPPED};
use vitped::runtime::backend::Backend;

const SET: &str = "tests/fixtures/orientation";
const CLASSES: [&str; 4] = ["front", "back", "left", "right"];

/// One labelled pedestrian.
struct Label {
    frame: usize,
    track: usize,
    bbox: [f32; 4],
    /// The track's box-centre motion, in box heights per frame.
    motion: [f32; 2],
    label: usize,
    /// `fit`, `held-out` (a track never fitted on) or `fresh` (frames no
    /// fitting saw, labelled after the thresholds were chosen).
    split: String,
}

fn labels() -> Vec<Label> {
    let text = std::fs::read_to_string(Path::new(SET).join("labels.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let num = |i: usize| f[i].parse::<f32>().unwrap();
            Label {
                frame: f[0].parse().unwrap(),
                track: f[1].parse().unwrap(),
                bbox: [num(2), num(3), num(4), num(5)],
                motion: [num(6), num(7)],
                label: CLASSES.iter().position(|c| *c == f[8]).unwrap(),
                split: f[9].to_string(),
            }
        })
        .collect()
}

/// Every label's pose, estimated in its frame as the pipeline does (all
/// boxes of a frame in one run).
fn poses(labels: &[Label]) -> Vec<Pose> {
    let est = PoseEstimator::load(Path::new(SHIPPED)).unwrap();
    let mut by_frame: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for (i, l) in labels.iter().enumerate() {
        by_frame.entry(l.frame).or_default().push(i);
    }
    let mut out = vec![None; labels.len()];
    let mut sessions = BTreeMap::new();
    for (frame, idx) in by_frame {
        let path = Path::new(SET).join(format!("frames/{frame:06}.jpg"));
        let image = Frame::read(&path, frame).unwrap();
        let s = sessions.entry(idx.len()).or_insert_with(|| {
            est.session(&Backend::cpu(), idx.len(), [image.height, image.width])
                .unwrap()
        });
        let boxes: Vec<[f32; 4]> = idx.iter().map(|&i| labels[i].bbox).collect();
        for (&i, p) in idx.iter().zip(s.estimate(&image, &boxes).unwrap()) {
            out[i] = Some(p);
        }
    }
    out.into_iter().map(Option::unwrap).collect()
}

/// Rows: the label; columns: front, back, left, right, none.
type Confusion = [[usize; 5]; 4];

fn confusion(labels: &[&Label], said: &[Option<Orientation>]) -> Confusion {
    let mut m = [[0; 5]; 4];
    for (l, s) in labels.iter().zip(said) {
        m[l.label][s.map_or(4, Orientation::appearance_bit)] += 1;
    }
    m
}

fn recall(m: &Confusion, class: usize) -> f64 {
    m[class][class] as f64 / m[class].iter().sum::<usize>().max(1) as f64
}

fn accuracy(m: &Confusion) -> f64 {
    let right: usize = (0..4).map(|c| m[c][c]).sum();
    right as f64 / m.iter().flatten().sum::<usize>().max(1) as f64
}

fn print(name: &str, m: &Confusion) {
    println!("{name}: accuracy {:.3}", accuracy(m));
    println!("| label \\ estimate | front | back | left | right | none | recall |");
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    for (c, row) in m.iter().enumerate() {
        let cells: Vec<String> = row.iter().map(usize::to_string).collect();
        println!(
            "| {} | {} | {:.2} |",
            CLASSES[c],
            cells.join(" | "),
            recall(m, c)
        );
    }
}

/// The keypoints beside their labels, box-relative (x from the box's
/// centre, y from its top, in box heights), for fitting rules offline.
fn dump(labels: &[Label], poses: &[Pose]) {
    let mut text = String::from("track,label,held_out,motion,motion_y,width");
    for k in 0..17 {
        text += &format!(",x{k},y{k},s{k}");
    }
    text.push('\n');
    // The fresh labels stay out of what rules are fitted on.
    for (l, p) in labels.iter().zip(poses).filter(|(l, _)| l.split != "fresh") {
        let [x1, y1, x2, y2] = l.bbox;
        let h = y2 - y1;
        let [mx, my] = l.motion;
        let (t, c) = (l.track, CLASSES[l.label]);
        let held = l.split == "held-out";
        text += &format!("{t},{c},{held},{mx},{my},{}", (x2 - x1) / h);
        for k in p {
            text += &format!(
                ",{:.4},{:.4},{:.3}",
                (k.x - (x1 + x2) / 2.0) / h,
                (k.y - y1) / h,
                k.score
            );
        }
        text.push('\n');
    }
    let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join("orientation-keypoints.csv");
    std::fs::write(&path, text).unwrap();
    println!("keypoints: {}", path.display());
}

#[test]
fn the_estimator_is_as_right_as_measured_on_the_labelled_set() {
    let labels = labels();
    assert!(labels.len() >= 200, "{} labels", labels.len());
    let poses = poses(&labels);
    dump(&labels, &poses);
    let said: Vec<Option<Orientation>> = labels
        .iter()
        .zip(&poses)
        .map(|(l, p)| orientation(p, l.bbox[3] - l.bbox[1], l.motion[0]))
        .collect();
    let part = |split: &str| -> (Vec<&Label>, Vec<Option<Orientation>>) {
        labels
            .iter()
            .zip(&said)
            .filter(|(l, _)| split == "fitted" && l.split != "fresh" || l.split == split)
            .map(|(l, s)| (l, *s))
            .unzip()
    };
    let (held_l, held_s) = part("held-out");
    let (all_l, all_s) = part("fitted");
    let (fresh_l, fresh_s) = part("fresh");
    let held = confusion(&held_l, &held_s);
    let all = confusion(&all_l, &all_s);
    let fresh = confusion(&fresh_l, &fresh_s);
    print("held-out", &held);
    print("all fitted on", &all);
    print("fresh", &fresh);
    // docs/POSE.md's figures for the shipped thresholds, less one label's
    // worth: on the labels fitted on (94 front, 97 back, 41 left, 26
    // right), on their held-out part (105), and on the fresh frames.
    let at_least = |got: f64, measured: f64, n: usize, what: &str| {
        assert!(
            got >= measured - 1.0 / n as f64,
            "{what}: {got:.3}, measured {measured}"
        );
    };
    at_least(accuracy(&all), 0.953, all_l.len(), "accuracy");
    at_least(recall(&all, 2), 0.878, 41, "left recall");
    at_least(recall(&all, 3), 0.962, 26, "right recall");
    at_least(recall(&all, 0), 0.979, 94, "front recall");
    at_least(recall(&all, 1), 0.959, 97, "back recall");
    at_least(accuracy(&held), 0.914, held_l.len(), "held-out accuracy");
    // The fresh frames (136: 58 front, 44 back, 23 left, 11 right).
    at_least(accuracy(&fresh), 0.919, fresh_l.len(), "fresh accuracy");
    at_least(recall(&fresh, 2), 0.869, 23, "fresh left recall");
    at_least(recall(&fresh, 3), 0.909, 11, "fresh right recall");
}
