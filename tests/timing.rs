//! Windows in time, not in frames: the same pedestrians seen at 10 fps, and
//! at every 2nd and every 3rd of those frames with their timestamps, give
//! probabilities that agree (docs/STREAMING.md, "Windows"), where windows
//! counted in frames do not.

use std::collections::BTreeMap;
use std::path::Path;

use vitped::data::context::FrameContext;
use vitped::media::frames::Frame;
use vitped::perception::tracks::Tracks;
use vitped::runtime::stream::{Observations, StreamOptions, StreamingPredictor};
use vitped::{Backend, Model};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Tracks, the rate they were recorded at, and their frame size.
struct Recording {
    tracks: Tracks,
    fps: f64,
    size: [usize; 2],
}

/// p(crossing) by (frame, track), pushing every `every`-th frame, timed
/// at the recording's rate when `timed` (else untimed: each push one model
/// frame later).
fn probabilities(
    model: &Model,
    rec: &Recording,
    every: usize,
    timed: bool,
) -> BTreeMap<(usize, String), f32> {
    let mut s = StreamingPredictor::new(model, &Backend::cpu(), StreamOptions::default()).unwrap();
    let mut out = BTreeMap::new();
    let [w, h] = rec.size;
    let last = *rec.tracks.frames.keys().last().unwrap();
    for k in (1..=last).step_by(every) {
        let mut f = Frame::new(k, w, h, vec![0; w * h * 3]);
        if timed {
            f = f.at((k - 1) as f64 / rec.fps);
        }
        let tracks = &rec.tracks;
        let dets = tracks.at(k);
        if dets.is_empty() {
            continue;
        }
        let context = vec![FrameContext::default(); dets.len()];
        let obs = Observations {
            context: Some(&context),
            ..Observations::default()
        };
        for p in s.push_observed(&f, dets, obs).unwrap() {
            out.insert((p.frame, p.track), p.probability);
        }
    }
    out
}

/// At the (frame, track)s both give: the mean |Δp|, the share of them
/// whose verdicts (p ≥ 0.5) differ, and how many there are.
fn compare(
    a: &BTreeMap<(usize, String), f32>,
    b: &BTreeMap<(usize, String), f32>,
) -> (f32, f32, usize) {
    let both: Vec<(f32, f32)> = a
        .iter()
        .filter_map(|(k, p)| b.get(k).map(|q| (*p, *q)))
        .collect();
    let n = both.len().max(1) as f32;
    let mean = both.iter().map(|(p, q)| (p - q).abs()).sum::<f32>() / n;
    let flips = both
        .iter()
        .filter(|(p, q)| (*p >= 0.5) != (*q >= 0.5))
        .count() as f32
        / n;
    (mean, flips, both.len())
}

fn recording(name: &str) -> Recording {
    match name {
        "vtest" => Recording {
            tracks: Tracks::read(&root().join("tests/fixtures/vtest-excerpt/tracks.txt")).unwrap(),
            fps: 10.0,
            size: [768, 576],
        },
        _ => Recording {
            tracks: Tracks::read(&root().join(format!(
                "tests/fixtures/jaad-excerpt/annotations/{name}.xml"
            )))
            .unwrap(),
            fps: 30.0,
            size: [1920, 1080],
        },
    }
}

/// Every 2nd and every 3rd frame of `rec` with their times against all of
/// them: (mean |Δp|, share of verdicts that differ) timed, and the same
/// counted in frames, per decimation.
fn decimations(model: &Model, rec: &Recording) -> Vec<[(f32, f32); 2]> {
    let all = probabilities(model, rec, 1, true);
    assert!(all.len() > 100, "{} windows", all.len());
    [2, 3]
        .into_iter()
        .map(|every| {
            let (dt, ft, n) = compare(&all, &probabilities(model, rec, every, true));
            let (du, fu, _) = compare(&all, &probabilities(model, rec, every, false));
            assert!(
                n * every * 2 > all.len(),
                "{n} of {} windows kept",
                all.len()
            );
            [(dt, ft), (du, fu)]
        })
        .collect()
}

#[test]
fn decimated_frames_with_their_times_give_the_same_probabilities() {
    // JAAD's tracks are annotated at 30 fps (smooth, as the models learned
    // them): every 3rd frame is a 10 fps camera. Blending the samples
    // between frames 0.1 s apart moved p by 0.014 to 0.045 on average, and
    // turned 1 to 6 % of the verdicts (where p sits near 0.5), over these
    // three videos; windows counted in frames moved it 0.14 to 0.32 and
    // turned 10 to 53 %.
    for video in ["video_0092", "video_0178", "video_0277"] {
        let rec = recording(video);
        for name in ["bbox-only-jaad_all", "pixel-jaad_beh"] {
            let model = Model::load(&root().join(format!("weights/{name}.safetensors"))).unwrap();
            for (every, [(dt, ft), (du, fu)]) in [2, 3].into_iter().zip(decimations(&model, &rec)) {
                let at = format!("{video}, {name}, every {every}th frame");
                eprintln!("{at}: timed |Δp| {dt:.4}, {ft:.3} turned; in frames {du:.4}, {fu:.3}");
                assert!(
                    dt < 0.06 && ft < 0.08,
                    "{at}: timed windows differ: {dt}, {ft}"
                );
                assert!(
                    du > 3.0 * dt && fu > ft,
                    "{at}: in frames {du} {fu}, timed {dt} {ft}"
                );
            }
        }
    }
}

#[test]
fn the_vtest_excerpt_decimated_agrees_with_its_10_fps() {
    // The detector's boxes jitter by a few pixels from frame to frame, which
    // the blend between frames 0.2 or 0.3 s apart smooths: the shipped
    // camera model moved 0.044 and 0.054 on average (docs/STREAMING.md).
    let model = Model::load(&root().join("weights/pixel-jaad_beh.safetensors")).unwrap();
    let rec = recording("vtest");
    for (every, [(dt, ft), _]) in [2, 3].into_iter().zip(decimations(&model, &rec)) {
        eprintln!("vtest, every {every}th frame: timed |Δp| {dt:.4}, {ft:.3} turned");
        assert!(dt < 0.08 && ft < 0.05, "every {every}th: {dt}, {ft}");
    }
}
