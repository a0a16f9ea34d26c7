//! `vitped.Pipeline`: the library's pipeline one frame at a time
//! (`Pipeline::push`), for a Python loop over a live camera.

use std::sync::Mutex;

use numpy::{PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use vitped::media::frames::Frame;
use vitped::runtime::pipeline::{Pedestrian, Pipeline as Inner, PipelineOptions};
use vitped::runtime::stream::StreamOptions;

use crate::model::Model;
use crate::{InputError, OrPy};

/// An RGB frame `(height, width, 3)` of uint8, C-contiguous, as a frame;
/// anything else is an ``InputError`` naming its dtype and shape.
pub(crate) fn frame_of(frame: &Bound<'_, PyAny>) -> PyResult<Frame> {
    let describe = || -> String {
        let get = |a: &str| {
            frame
                .getattr(a)
                .and_then(|v| v.str().map(|s| s.to_string()))
        };
        match (get("dtype"), get("shape")) {
            (Ok(d), Ok(s)) => format!("dtype {d}, shape {s}"),
            _ => format!(
                "a {}",
                frame
                    .get_type()
                    .name()
                    .map_or("?".into(), |n| n.to_string())
            ),
        }
    };
    let wrong = |why: &str| InputError::new_err(format!("frame: {}: {why}", describe()));
    let Ok(array) = frame.extract::<PyReadonlyArray3<'_, u8>>() else {
        return Err(wrong("expected a uint8 array (height, width, 3) of RGB"));
    };
    let shape = array.shape().to_vec();
    if shape[2] != 3 {
        return Err(wrong("expected (height, width, 3) RGB"));
    }
    let Ok(rgb) = array.as_slice() else {
        return Err(wrong(
            "not C-contiguous: pass numpy.ascontiguousarray(frame)",
        ));
    };
    Ok(Frame::new(1, shape[1], shape[0], rgb.to_vec()))
}

/// The pipeline over a live camera, one frame at a time: the shipped
/// detector and tracker find the pedestrians, the pose estimator runs where
/// the model needs it (or ``pose=True``), and the model predicts each
/// track's crossing.
///
/// ``Pipeline(model=None, backend="auto", pose=None, stride=1,
/// max_tracks=32, options=None)``: ``model`` a ``Model`` (default: the
/// shipped pixel model); ``pose`` True or False to ask for the pose
/// estimator or not (default: where the model reads pose or orientation);
/// ``options`` plan options as for ``Session``.
#[pyclass(module = "vitped", frozen)]
pub struct Pipeline {
    inner: Mutex<Inner>,
}

/// One pedestrian as a dict.
fn record<'py>(py: Python<'py>, p: &Pedestrian) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("track", &p.track)?;
    d.set_item("box", (p.bbox[0], p.bbox[1], p.bbox[2], p.bbox[3]))?;
    d.set_item("probability", p.probability)?;
    let keypoints = p
        .pose
        .map(|k| k.iter().map(|k| (k.x, k.y, k.score)).collect::<Vec<_>>());
    d.set_item("keypoints", keypoints)?;
    d.set_item("orientation", p.orientation.map(|f| f.orientation.word()))?;
    d.set_item(
        "orientation_from",
        p.orientation.map_or("none", |f| f.from.name()),
    )?;
    Ok(d)
}

#[pymethods]
impl Pipeline {
    #[new]
    #[pyo3(signature = (model = None, backend = "auto", pose = None, stride = 1, max_tracks = 32, options = None))]
    fn new(
        model: Option<&Model>,
        backend: &str,
        pose: Option<bool>,
        stride: usize,
        max_tracks: usize,
        options: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let backend = crate::backend(backend, options)?;
        let shipped;
        let model = match model {
            Some(m) => &m.model,
            None => {
                shipped = vitped::Model::shipped_pixel().or_py()?;
                &shipped
            }
        };
        let stream = StreamOptions {
            max_tracks,
            ..StreamOptions::default()
        };
        let inner = Inner::live(
            model,
            &backend,
            PipelineOptions {
                stride,
                stream,
                ..PipelineOptions::default()
            },
            pose,
        )
        .or_py()?;
        Ok(Pipeline {
            inner: Mutex::new(inner),
        })
    }

    /// Runs one RGB frame ``(height, width, 3)`` uint8, taken at ``t``
    /// seconds (the camera's timestamp; None: when the call came), through
    /// every stage: a list with a dict per tracked pedestrian, ``track``, ``box``
    /// ``(x1, y1, x2, y2)``, ``probability`` (None while its window fills),
    /// ``keypoints`` (17 ``(x, y, score)`` or None) and ``orientation``.
    #[pyo3(signature = (frame, t=None))]
    fn push<'py>(
        &self,
        py: Python<'py>,
        frame: &Bound<'py, PyAny>,
        t: Option<f64>,
    ) -> PyResult<Bound<'py, PyList>> {
        let f = frame_of(frame)?;
        let out = py.detach(|| self.lock().push(f, t)).or_py()?;
        let records = out
            .pedestrians
            .iter()
            .map(|p| record(py, p))
            .collect::<PyResult<Vec<_>>>()?;
        PyList::new(py, records)
    }

    /// Runs over a whole video file or frame folder (decoded by ffmpeg on a
    /// thread of its own), from a fresh state: every track, window and
    /// frame count of earlier frames is forgotten, the plans are kept.
    /// ``fps`` times the frames (default: the video's rate). Returns a dict
    /// of columns with a row per tracked pedestrian per frame: ``frame``,
    /// ``track``, ``x1``, ``y1``, ``x2``, ``y2``, ``orientation`` ("" where
    /// none) and ``probability`` (NaN while its window fills), and
    /// ``frames`` and ``seconds``.
    #[pyo3(signature = (source, fps=None))]
    fn run<'py>(
        &self,
        py: Python<'py>,
        source: std::path::PathBuf,
        fps: Option<f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (cols, summary) = py
            .detach(|| {
                let mut src = match source.is_dir() {
                    true => vitped::media::frames::FrameSource::folder(&source),
                    false => vitped::media::frames::FrameSource::video(&source, false),
                }?;
                if let Some(f) = fps {
                    src.set_fps(f);
                }
                let mut inner = self.lock();
                inner.reset();
                let mut cols = Columns::default();
                let summary = inner.run(&mut src, |r| {
                    cols.add(r);
                    Ok(())
                })?;
                Ok::<_, vitped::Error>((cols, summary))
            })
            .or_py()?;
        let d = cols.into_dict(py)?;
        d.set_item("frames", summary.frames)?;
        d.set_item("seconds", summary.seconds)?;
        Ok(d)
    }
}

/// A run's rows, column by column.
#[derive(Default)]
struct Columns {
    frame: Vec<i64>,
    track: Vec<String>,
    boxes: [Vec<f64>; 4],
    orientation: Vec<String>,
    probability: Vec<f32>,
}

impl Columns {
    fn add(&mut self, r: &vitped::runtime::pipeline::FrameResult) {
        for (i, d) in r.tracks.iter().enumerate() {
            self.frame.push(r.frame.index as i64);
            self.track.push(d.track.clone());
            for (c, v) in self.boxes.iter_mut().zip(d.bbox) {
                c.push(v);
            }
            let facing = r.orientations.get(i).copied().flatten();
            self.orientation
                .push(facing.map_or(String::new(), |f| f.orientation.word().into()));
            let p = r.predictions.iter().find(|p| p.track == d.track);
            self.probability.push(p.map_or(f32::NAN, |p| p.probability));
        }
    }

    fn into_dict(self, py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
        use numpy::PyArray1;
        let d = PyDict::new(py);
        d.set_item("frame", PyArray1::from_vec(py, self.frame))?;
        d.set_item("track", self.track)?;
        let [x1, y1, x2, y2] = self.boxes;
        for (name, c) in [("x1", x1), ("y1", y1), ("x2", x2), ("y2", y2)] {
            d.set_item(name, PyArray1::from_vec(py, c))?;
        }
        d.set_item("orientation", self.orientation)?;
        d.set_item("probability", PyArray1::from_vec(py, self.probability))?;
        Ok(d)
    }
}

impl Pipeline {
    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }
}
