//! The pipeline one frame at a time (`Pipeline::push`): the same
//! probabilities, boxes and poses as a run over the same frames, owned
//! results per frame, and a frame of another size refused without ending
//! the pipeline.

use std::path::Path;

use vitped::media::frames::{Frame, FrameSource};
use vitped::perception::detector::{DecodeOptions, Detector};
use vitped::perception::pose::PoseEstimator;
use vitped::perception::tracker::TrackerOptions;
use vitped::runtime::pipeline::{Known, Pipeline, PipelineOptions, Tracking};
use vitped::{Backend, Model};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The shipped pixel model with the shipped detector, tracker and pose
/// estimator, on the CPU.
fn pipeline() -> Pipeline {
    let model = Model::shipped_pixel().unwrap();
    let tracking = Tracking::Detect {
        detector: Box::new(Detector::shipped().unwrap()),
        decode: DecodeOptions::default(),
        batch: 4,
        tracker: TrackerOptions::default(),
    };
    Pipeline::new(
        &model,
        &Backend::cpu(),
        tracking,
        PipelineOptions::default(),
    )
    .unwrap()
    .with_pose(PoseEstimator::shipped().unwrap())
}

fn source() -> FrameSource {
    FrameSource::folder(&root().join("tests/fixtures/vtest-excerpt/img1")).unwrap()
}

/// Every (frame, track, probability) of a run over the excerpt.
fn run_rows() -> Vec<(usize, String, f32)> {
    let mut rows = Vec::new();
    pipeline()
        .run(&mut source(), |r| {
            rows.extend(
                r.predictions
                    .iter()
                    .map(|p| (p.frame, p.track.clone(), p.probability)),
            );
            Ok(())
        })
        .unwrap();
    rows
}

#[test]
fn pushing_frames_gives_what_a_run_gives() {
    let want = run_rows();
    assert!(want.len() > 30, "{} predictions", want.len());
    let (mut p, mut src) = (pipeline(), source());
    let mut got = Vec::new();
    let mut posed = 0;
    while let Some(frame) = src.next_frame().unwrap() {
        let index = frame.index;
        let out = p.push(frame, None).unwrap();
        assert_eq!(out.frame, index, "frames are numbered in push order");
        assert!(out.latency > 0.0);
        for ped in &out.pedestrians {
            posed += usize::from(ped.pose.is_some());
            if let Some(prob) = ped.probability {
                got.push((out.frame, ped.track.clone(), prob));
            }
        }
    }
    assert_eq!(got, want, "push and run differ");
    assert!(posed > 100, "{posed} pedestrians with keypoints");
    let summary = p.finish();
    assert_eq!((summary.frames, summary.predictions), (40, want.len()));
    assert_eq!(summary.latencies.len(), 40, "a latency per frame");
}

#[test]
fn a_frame_of_another_size_is_refused_and_the_next_is_taken() {
    let mut p = pipeline();
    let mut src = source();
    let first = src.next_frame().unwrap().unwrap();
    p.push(first.clone(), None).unwrap();
    let small = Frame::new(2, 8, 8, vec![0; 8 * 8 * 3]);
    let e = p.push(small, None).unwrap_err().to_string();
    assert!(
        e.contains("8") && e.contains(&first.width.to_string()),
        "{e}"
    );
    let out = p.push(first.at(1.0), None).unwrap();
    assert_eq!(out.frame, 2, "the refused frame is not counted");
}

/// The excerpt's tracks (MOTChallenge ground truth).
fn given_tracks() -> vitped::perception::tracks::Tracks {
    vitped::perception::tracks::Tracks::read(
        &root().join("tests/fixtures/vtest-excerpt/tracks.txt"),
    )
    .unwrap()
}

#[test]
fn the_pixel_model_runs_on_the_callers_tracks_with_the_scene_from_the_detector_or_the_caller() {
    let tracks = given_tracks();
    let (mut beside, mut told, mut src) = (pipeline(), pipeline(), source());
    let (mut from_detector, mut from_caller) = (Vec::new(), Vec::new());
    while let Some(frame) = src.next_frame().unwrap() {
        let mine = tracks.at(frame.index).to_vec();
        let known = Known {
            tracks: Some(mine.clone()),
            ..Known::default()
        };
        let out = beside.push_with(frame.clone(), None, &known).unwrap();
        // The caller's boxes are the frame's pedestrians; the detector ran for the scene.
        let ids: Vec<&str> = out.pedestrians.iter().map(|p| p.track.as_str()).collect();
        assert_eq!(
            ids,
            mine.iter().map(|d| d.track.as_str()).collect::<Vec<_>>()
        );
        assert!(out.scene.is_some() && !out.detections.is_empty());
        from_detector.extend(out.pedestrians.iter().filter_map(|p| p.probability));
        let scene = Some(vitped::data::context::Scene::default());
        let known = Known { scene, ..known };
        let out = told.push_with(frame, None, &known).unwrap();
        assert!(
            out.detections.is_empty(),
            "tracks and scene given: no detector run"
        );
        assert_eq!(out.scene, scene);
        from_caller.extend(out.pedestrians.iter().filter_map(|p| p.probability));
    }
    assert!(
        from_detector.len() > 30,
        "{} probabilities",
        from_detector.len()
    );
    // vtest shows no stop sign or lit light: the detector's scene is the empty one too.
    assert_eq!(from_detector, from_caller);
}

#[test]
fn the_ego_action_is_taken_per_push() {
    let model = Model::load(&root().join("weights/nonvisual-jaad_all.safetensors")).unwrap();
    let pipe = || {
        let given = Tracking::Given(given_tracks());
        Pipeline::new(&model, &Backend::cpu(), given, PipelineOptions::default()).unwrap()
    };
    let p = |ego: Option<u8>| {
        let mut pipe = pipe();
        let mut src = source();
        let mut probs = Vec::new();
        while let Some(frame) = src.next_frame().unwrap() {
            let known = Known {
                ego_action: ego,
                ..Known::default()
            };
            let out = pipe.push_with(frame, None, &known).unwrap();
            probs.extend(out.pedestrians.iter().filter_map(|p| p.probability));
        }
        probs
    };
    let (stopped, default, fast) = (p(Some(0)), p(None), p(Some(2)));
    assert!(!stopped.is_empty());
    assert_eq!(stopped, default, "StreamOptions::ego_action is 0, stopped");
    assert_ne!(stopped, fast, "the model reads `speed`");
    let mut pipe = pipe();
    let frame = source().next_frame().unwrap().unwrap();
    let bad = Known {
        ego_action: Some(7),
        ..Known::default()
    };
    let e = pipe.push_with(frame, None, &bad).unwrap_err().to_string();
    assert!(e.contains("ego_action") && e.contains('7'), "{e}");
}
