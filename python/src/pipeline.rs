//! `vitped.predict_video`: the library's `Pipeline` over a video or a
//! folder of frames, from Python.

use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::types::PyDict;
use vitped::media::frames::FrameSource;
use vitped::perception::detector::{DecodeOptions, Detector};
use vitped::perception::pose::PoseEstimator;
use vitped::perception::tracker::TrackerOptions;
use vitped::perception::tracks::Tracks;
use vitped::runtime::pipeline::{reads_pose, Pipeline, PipelineOptions, Tracking};
use vitped::runtime::stream::StreamOptions;

use crate::OrPy;

/// What `predict_video` is asked, beyond its source.
struct Asked {
    weights: Option<PathBuf>,
    tracks: Option<PathBuf>,
    stride: usize,
    max_tracks: usize,
    pose: bool,
}

/// The tracks given, or the shipped detector and the tracker to find them.
fn tracking(tracks: Option<&PathBuf>) -> vitped::Result<Tracking> {
    Ok(match tracks {
        Some(t) => Tracking::Given(Tracks::read(t)?),
        None => Tracking::Detect {
            detector: Box::new(Detector::shipped()?),
            decode: DecodeOptions::default(),
            batch: 4,
            tracker: TrackerOptions::default(),
        },
    })
}

/// Every prediction of the run over `source`, as `vitped predict` makes them.
fn run(
    source: &std::path::Path,
    a: &Asked,
    backend: &vitped::Backend,
    stop: &dyn Fn() -> vitped::Result<()>,
) -> vitped::Result<Vec<(usize, String, f32)>> {
    let mut frames = match source.is_dir() {
        true => FrameSource::folder(source)?,
        false => FrameSource::video(source, false)?,
    };
    let model = match &a.weights {
        Some(w) => vitped::Model::load(w)?,
        None => vitped::Model::shipped_bbox()?,
    };
    let stream = StreamOptions {
        max_tracks: a.max_tracks,
        ..StreamOptions::default()
    };
    let opts = PipelineOptions {
        stride: a.stride,
        stream,
        ..PipelineOptions::default()
    };
    let mut pipeline = Pipeline::new(&model, backend, tracking(a.tracks.as_ref())?, opts)?;
    if a.pose || reads_pose(&model) {
        pipeline = pipeline.with_pose(PoseEstimator::shipped()?);
    }
    let mut rows = Vec::new();
    pipeline.run(&mut frames, |r| {
        stop()?;
        rows.extend(
            r.predictions
                .iter()
                .map(|p| (p.frame, p.track.clone(), p.probability)),
        );
        Ok(())
    })?;
    Ok(rows)
}

/// The rows ``(frame, track, probability)`` of the library's pipeline over
/// ``source`` (a video file or a folder of frames): the tracks of
/// ``tracks`` (a track file), else those the shipped detector and tracker
/// find; ``weights`` a model file (default: the shipped box model);
/// ``stride`` uses every Nth frame; ``max_tracks`` tracks per model run;
/// ``pose`` runs the shipped pose estimator (on by itself for a model that
/// reads poses); ``options`` plan options as for ``Session``. Ctrl-C
/// raises KeyboardInterrupt at the next frame.
#[pyfunction]
#[pyo3(signature = (source, weights = None, tracks = None, backend = "auto", stride = 1, max_tracks = 32, pose = false, options = None))]
#[allow(clippy::too_many_arguments)] // Python's keywords
pub fn predict_video(
    py: Python<'_>,
    source: PathBuf,
    weights: Option<PathBuf>,
    tracks: Option<PathBuf>,
    backend: &str,
    stride: usize,
    max_tracks: usize,
    pose: bool,
    options: Option<&Bound<'_, PyDict>>,
) -> PyResult<Vec<(usize, String, f32)>> {
    let backend = crate::backend(backend, options)?;
    let asked = Asked {
        weights,
        tracks,
        stride,
        max_tracks,
        pose,
    };
    let stop = || Python::attach(|py| py.check_signals()).map_err(|_| vitped::Error::Interrupted);
    py.detach(|| run(&source, &asked, &backend, &stop)).or_py()
}
