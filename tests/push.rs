//! The pipeline one frame at a time (`Pipeline::push`): the same
//! probabilities, boxes and poses as a run over the same frames, owned
//! results per frame, and a frame of another size refused without ending
//! the pipeline.

use std::path::Path;

use vitped::media::frames::{Frame, FrameSource};
use vitped::perception::detector::{DecodeOptions, Detector};
use vitped::perception::pose::PoseEstimator;
use vitped::perception::tracker::TrackerOptions;
use vitped::runtime::pipeline::{Pipeline, PipelineOptions, Tracking};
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
