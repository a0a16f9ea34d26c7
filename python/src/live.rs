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
    d.set_item(
        "orientation",
        p.orientation.map(|o| format!("{o:?}").to_lowercase()),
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
}

impl Pipeline {
    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }
}
