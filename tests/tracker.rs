//! `vitped track` on the real MOT ground truth of tests/fixtures/mot: fed
//! the ground-truth boxes as detections, every person keeps one track id
//! and every track follows one person; the flags are checked.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use common::{fails_with, s, tmp, vitped};

/// (frame, id, x, y, w, h) rows of a MOT file.
fn rows(path: &Path) -> Vec<(u32, i64, [f64; 4])> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let f: Vec<f64> = l.split(',').map(|v| v.trim().parse().unwrap()).collect();
            (f[0] as u32, f[1] as i64, [f[2], f[3], f[4], f[5]])
        })
        .collect()
}

/// IoU of two (x, y, w, h) boxes.
fn iou(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let w = ((a[0] + a[2]).min(b[0] + b[2]) - a[0].max(b[0])).max(0.0);
    let h = ((a[1] + a[3]).min(b[1] + b[3]) - a[1].max(b[1])).max(0.0);
    w * h / (a[2] * a[3] + b[2] * b[3] - w * h)
}

#[test]
fn ground_truth_detections_give_one_track_per_person() {
    for seq in ["TUD-Campus", "TUD-Stadtmitte"] {
        let gt_path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("tests/fixtures/mot/{seq}/gt.txt"));
        let gt = rows(&gt_path);
        let det = tmp(&format!("{seq}-det.txt"));
        let text: String = gt
            .iter()
            .map(|(f, _, b)| format!("{f},-1,{},{},{},{},1,-1,-1,-1\n", b[0], b[1], b[2], b[3]))
            .collect();
        std::fs::write(&det, text).unwrap();
        let out = tmp(&format!("{seq}-tracks.txt"));
        let (ok, stdout, err) = vitped(&["track", "--detections", s(&det), "--out", s(&out)]);
        assert!(ok, "{err}");
        assert!(stdout.contains("tracks"), "{stdout}");
        let all = rows(&out);
        // Coasted boxes (score 0) follow a track past its last detection:
        // at most one per track end here, where no detection is missed.
        let text = std::fs::read_to_string(&out).unwrap();
        let coasted: Vec<bool> = text
            .lines()
            .map(|l| l.split(',').nth(6) == Some("0.0000"))
            .collect();
        let ends: BTreeSet<i64> = all.iter().map(|r| r.1).collect();
        let n_coasted = coasted.iter().filter(|&&c| c).count();
        assert!(n_coasted <= ends.len(), "{seq}: {n_coasted} coasted boxes");
        let tracks: Vec<_> = all
            .into_iter()
            .zip(coasted)
            .filter(|(_, c)| !c)
            .map(|(r, _)| r)
            .collect();
        // Each output box (Kalman-filtered) is the person whose ground-truth
        // box of that frame it overlaps most, by IoU ≥ 0.7.
        let mut persons_of_track: BTreeMap<i64, BTreeSet<i64>> = BTreeMap::new();
        let mut tracks_of_person: BTreeMap<i64, BTreeSet<i64>> = BTreeMap::new();
        for (f, id, b) in &tracks {
            let person = gt
                .iter()
                .filter(|(gf, _, _)| gf == f)
                .max_by(|x, y| iou(&x.2, b).total_cmp(&iou(&y.2, b)))
                .filter(|(_, _, g)| iou(g, b) >= 0.7)
                .unwrap_or_else(|| panic!("{seq} frame {f}: box {b:?} is no person's"))
                .1;
            persons_of_track.entry(*id).or_default().insert(person);
            tracks_of_person.entry(person).or_default().insert(*id);
        }
        assert!(
            persons_of_track.values().all(|p| p.len() == 1),
            "{seq}: a track jumps: {persons_of_track:?}"
        );
        assert!(
            tracks_of_person.values().all(|t| t.len() == 1),
            "{seq}: a person's id switches: {tracks_of_person:?}"
        );
        let persons: BTreeSet<i64> = gt.iter().map(|r| r.1).collect();
        assert_eq!(
            tracks_of_person.len(),
            persons.len(),
            "{seq}: someone is never tracked"
        );
        assert!(
            tracks.len() * 100 >= gt.len() * 97,
            "{seq}: {} of {} boxes",
            tracks.len(),
            gt.len()
        );
    }
}

#[test]
fn track_flags_and_files_are_checked() {
    let det = tmp("flags-det.txt");
    std::fs::write(&det, "1,-1,10,10,20,40,0.9,-1,-1,-1\n").unwrap();
    let out = tmp("flags-tracks.txt");
    fails_with(
        &[
            "track",
            "--detections",
            s(&det),
            "--out",
            s(&out),
            "--iou",
            "1.5",
        ],
        &["--iou"],
    );
    fails_with(
        &[
            "track",
            "--detections",
            s(&det),
            "--out",
            s(&out),
            "--min-hits",
            "0",
        ],
        &["--min-hits"],
    );
    fails_with(
        &[
            "track",
            "--detections",
            "/nonexistent/det.txt",
            "--out",
            s(&out),
        ],
        &["/nonexistent/det.txt"],
    );
    let bad = tmp("flags-bad.txt");
    std::fs::write(&bad, "1,-1,10,10,twenty,40,0.9\n").unwrap();
    fails_with(
        &["track", "--detections", s(&bad), "--out", s(&out)],
        &["line 1"],
    );
}

/// `predict --detections` links the boxes itself: the vtest excerpt's track
/// file with its ids removed gives predictions again.
#[test]
fn predict_from_detections_tracks_them_first() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let tracks = rows(&root.join("tests/fixtures/vtest-excerpt/tracks.txt"));
    let det = tmp("vtest-det.txt");
    let text: String = tracks
        .iter()
        .map(|(f, _, b)| format!("{f},-1,{},{},{},{},0.9,-1,-1,-1\n", b[0], b[1], b[2], b[3]))
        .collect();
    std::fs::write(&det, text).unwrap();
    let out = tmp("vtest-from-det");
    let (ok, _, err) = vitped(&[
        "predict",
        "--frames",
        s(&root.join("tests/fixtures/vtest-excerpt/img1")),
        "--detections",
        s(&det),
        "--weights",
        s(&root.join("weights/bbox-only-jaad_all.safetensors")),
        "--out",
        s(&out),
        "--backend",
        "cpu",
    ]);
    assert!(ok, "{err}");
    let csv = std::fs::read_to_string(out.join("predictions.csv")).unwrap();
    let n = csv.lines().skip(1).count();
    assert!(n > 40, "{n} predictions");
    // Neither tracks nor detections: the engine's detector and tracker make
    // them, and both are written beside the predictions.
    let out = tmp("predict-detected");
    let (ok, _, err) = vitped(&[
        "predict",
        "--frames",
        s(&root.join("tests/fixtures/vtest-excerpt/img1")),
        "--weights",
        s(&root.join("weights/bbox-only-jaad_all.safetensors")),
        "--out",
        s(&out),
        "--backend",
        "cpu",
    ]);
    assert!(ok, "{err}");
    assert!(err.contains("detected") && err.contains("tracks"), "{err}");
    let tracks = vitped::perception::tracks::Tracks::read(&out.join("tracks.txt")).unwrap();
    let ids: std::collections::BTreeSet<&String> =
        tracks.frames.values().flatten().map(|d| &d.track).collect();
    assert!(ids.len() >= 3, "{} tracks", ids.len());
    let dets =
        vitped::perception::tracks::Tracks::read_detections(&out.join("detections.txt")).unwrap();
    assert!(
        dets.boxes() >= 100,
        "{} detections in 40 frames",
        dets.boxes()
    );
    let csv = std::fs::read_to_string(out.join("predictions.csv")).unwrap();
    assert!(csv.lines().skip(1).count() > 20, "{csv}");
}

/// vtest.avi frame 400: a walker near x = 270, detected at 0.62 and 0.52
/// in frames 399 and 401, scores 0.30 at 400 (below the detector's 0.35).
/// The second association keeps his box; SORT on the strong boxes alone
/// (the tracker before it) loses it for that frame.
#[test]
fn a_weak_detection_keeps_the_frame_400_walker_boxed() {
    let det = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/vtest-excerpt/detections-380-410.txt");
    let walker = |tracks: &[(u32, i64, [f64; 4])], frame: u32| {
        tracks
            .iter()
            .find(|(f, _, b)| *f == frame && (255.0..285.0).contains(&b[0]) && b[3] > 60.0)
            .map(|r| r.1)
    };
    let run = |name: &str, extra: &[&str]| {
        let out = tmp(name);
        let mut args = vec!["track", "--detections", s(&det), "--out", s(&out)];
        args.extend(extra);
        let (ok, _, err) = vitped(&args);
        assert!(ok, "{err}");
        rows(&out)
    };
    let byte = run("frame400-byte.txt", &[]);
    let id = walker(&byte, 399).expect("the walker is tracked at frame 399");
    assert_eq!(walker(&byte, 400), Some(id), "frame 400");
    assert_eq!(walker(&byte, 401), Some(id), "frame 401");
    let sort = run(
        "frame400-sort.txt",
        &["--min-score", "0.35", "--high-score", "0", "--coast", "0"],
    );
    assert!(walker(&sort, 399).is_some() && walker(&sort, 401).is_some());
    assert_eq!(
        walker(&sort, 400),
        None,
        "SORT on strong boxes misses frame 400"
    );
}
