//! `vitped.Detector`: the person detector on NumPy frames.

use std::path::PathBuf;
use std::sync::Mutex;

use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods};
use pyo3::prelude::*;
use vitped::media::frame::Frame;
use vitped::perception::detector::{DecodeOptions, FrameDetector};

use crate::OrPy;

/// The person detector (NanoDet-g, docs/DETECTOR.md) on the engine's kernels.
///
/// ``Detector.load(path=None, backend="auto", options=None)``: a detector file, or the
/// shipped NanoDet-g when ``path`` is None, keeping what ``vitped detect``
/// keeps (person score > 0.35, NMS IoU 0.6, at most 100 boxes). It is
/// planned for the first frame's size, and again only when the size changes.
#[pyclass(module = "vitped", frozen)]
pub struct Detector {
    detector: Mutex<FrameDetector>,
}

#[pymethods]
impl Detector {
    #[staticmethod]
    #[pyo3(signature = (path = None, backend = "auto", options = None))]
    fn load(
        path: Option<PathBuf>,
        backend: &str,
        options: Option<&Bound<'_, pyo3::types::PyDict>>,
    ) -> PyResult<Self> {
        let d = match &path {
            Some(p) => vitped::perception::detector::Detector::load(p),
            None => vitped::perception::detector::Detector::shipped(),
        }
        .or_py()?;
        let b = crate::backend(backend, options)?;
        Ok(Detector {
            detector: Mutex::new(FrameDetector::new(d, b, DecodeOptions::default())),
        })
    }

    /// The people in one RGB frame ``(height, width, 3)`` of uint8: a
    /// float32 array ``(n, 5)`` of ``x1, y1, x2, y2, score`` in frame
    /// pixels, best first.
    fn detect<'py>(
        &self,
        py: Python<'py>,
        frame: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let f = crate::live::frame_of(frame)?;
        let boxes = py.detach(|| self.lock().detect(&f)).or_py()?;
        let flat: Vec<f32> = boxes
            .iter()
            .flat_map(|b| {
                [
                    b.bbox[0] as f32,
                    b.bbox[1] as f32,
                    b.bbox[2] as f32,
                    b.bbox[3] as f32,
                    b.score,
                ]
            })
            .collect();
        PyArray1::from_vec(py, flat).reshape([boxes.len(), 5])
    }

    fn __repr__(&self) -> String {
        let path = self.lock().detector().path.display().to_string();
        format!("Detector({path:?})")
    }
}

impl Detector {
    fn lock(&self) -> std::sync::MutexGuard<'_, FrameDetector> {
        self.detector.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// An image file (PNG, JPEG) as an RGB array ``(height, width, 3)`` of
/// uint8, decoded as ``vitped predict`` and ``vitped detect`` decode frames.
#[pyfunction]
pub fn read_frame<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyArray3<u8>>> {
    let f = Frame::read(&path, 1).or_py()?;
    PyArray1::from_vec(py, f.rgb).reshape([f.height, f.width, 3])
}
