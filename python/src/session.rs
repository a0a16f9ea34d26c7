//! `vitped.Session`: a model planned once on a backend, fed NumPy arrays.

use std::collections::BTreeMap;
use std::sync::Mutex;

use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyDictMethods};
use vitped::io::tensor::TensorView;

use crate::model::Model;
use crate::{InputError, OrPy};

/// A model planned on a backend: buffers, pipelines and bind groups are made
/// once, here, and every ``predict`` reuses them.
///
/// ``Session(model, backend="auto", batch=32, taps=[], options=None)``:
/// ``backend`` is ``"auto"`` (a hardware GPU if there is one, else the CPU
/// backend), ``"cpu"``, ``"reference"`` (plain scalar loops, for checking),
/// ``"gpu"`` (any adapter, lavapipe included) or a wgpu backend's name;
/// ``options`` maps plan options (``vitped.plan_options()``) to values,
/// e.g. ``{"kernels": "tiled", "f16_weights": True}``; ``batch`` is the
/// samples per run (any number of samples can be given: they are fed
/// ``batch`` at a time); ``taps`` are intermediate values to read back
/// (``vitped inspect`` lists their names).
///
/// A session may be used from several threads; calls are serialised.
#[pyclass(module = "vitped", frozen)]
pub struct Session {
    session: Mutex<vitped::Session>,
    backend: String,
    taps: Vec<String>,
    config: vitped::config::Config,
    /// Range warnings said already: each once per session.
    warned: Mutex<std::collections::BTreeSet<String>>,
}

#[pymethods]
impl Session {
    #[new]
    #[pyo3(signature = (model, backend = "auto", batch = 32, taps = Vec::new(), options = None))]
    #[pyo3(text_signature = "(model, backend='auto', batch=32, taps=(), options=None)")]
    fn new(
        model: &Model,
        backend: &str,
        batch: usize,
        taps: Vec<String>,
        options: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        if batch == 0 {
            return Err(crate::ArgumentError::new_err("batch: must be at least 1"));
        }
        let b = crate::backend(backend, options)?;
        let names: Vec<&str> = taps.iter().map(String::as_str).collect();
        let session = vitped::Session::new(&model.model, &b, batch, &names).or_py()?;
        Ok(Session {
            session: Mutex::new(session),
            backend: b.name(),
            taps,
            config: model.model.config.clone(),
            warned: Mutex::new(Default::default()),
        })
    }

    /// The backend it runs on: ``"cpu"`` or ``"gpu: <adapter>"``.
    #[getter]
    fn backend(&self) -> &str {
        &self.backend
    }

    /// Samples per run.
    #[getter]
    fn batch(&self) -> usize {
        self.lock().batch()
    }

    /// The crossing probability of every sample, as a float32 array ``(N,)``.
    ///
    /// ``inputs`` maps each input name (``Model.inputs``) to an array
    /// ``(N, *shape)``; C-contiguous float32 arrays are read in place, others
    /// are converted first. Raises ``InputError`` for a missing input, a
    /// wrong shape or a non-finite value (naming the input and the sample).
    /// Values off their documented range (pixel boxes where the model reads
    /// deltas, pixels not divided by 255) give a ``UserWarning`` naming
    /// the encoding expected, once per session.
    fn predict<'py>(
        &self,
        py: Python<'py>,
        inputs: &Bound<'py, PyDict>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        Ok(self.run(py, inputs)?.0)
    }

    /// ``(probabilities, taps)``: ``predict``'s array, and a dict of each
    /// tap asked for at construction as a float32 array ``(N, values)``.
    fn predict_with_taps<'py>(
        &self,
        py: Python<'py>,
        inputs: &Bound<'py, PyDict>,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, Bound<'py, PyDict>)> {
        self.run(py, inputs)
    }

    fn __repr__(&self) -> String {
        format!(
            "Session(backend={:?}, batch={}, taps={:?})",
            self.backend,
            self.batch(),
            self.taps
        )
    }
}

impl Session {
    fn warn_off_range(&self, py: Python<'_>, views: &BTreeMap<String, TensorView>) -> PyResult<()> {
        for msg in vitped::runtime::ranges::off_range(&self.config, views) {
            let new = self
                .warned
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .insert(msg.clone());
            if new {
                let text = std::ffi::CString::new(msg).unwrap_or_default();
                let category = py.get_type::<pyo3::exceptions::PyUserWarning>();
                PyErr::warn(py, &category, &text, 1)?;
            }
        }
        Ok(())
    }

    /// The session; one that panicked in another thread is still usable
    /// (every run rewrites the plan's inputs).
    fn lock(&self) -> std::sync::MutexGuard<'_, vitped::Session> {
        self.session.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn run<'py>(
        &self,
        py: Python<'py>,
        inputs: &Bound<'py, PyDict>,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, Bound<'py, PyDict>)> {
        let np = py.import("numpy")?;
        let mut arrays: Vec<(String, PyReadonlyArrayDyn<'py, f32>)> = Vec::new();
        for (k, v) in inputs.iter() {
            let name: String = k
                .extract()
                .map_err(|_| InputError::new_err("inputs: keys must be input names (str)"))?;
            let kwargs = PyDict::new(py);
            kwargs.set_item("dtype", "float32")?;
            let a = np.call_method("ascontiguousarray", (v,), Some(&kwargs))?;
            let a = a.cast_into::<PyArrayDyn<f32>>().map_err(|_| {
                InputError::new_err(format!(
                    "input `{name}`: not convertible to a float32 array"
                ))
            })?;
            arrays.push((name, a.readonly()));
        }
        let shapes: Vec<Vec<usize>> = arrays.iter().map(|(_, a)| a.shape().to_vec()).collect();
        let names = self.lock().input_names();
        let mut views = BTreeMap::new();
        for ((name, a), shape) in arrays.iter().zip(&shapes) {
            if !names.contains(name) {
                return Err(InputError::new_err(format!(
                    "input `{name}`: not an input of this model (its inputs: {names:?})"
                )));
            }
            let data = a
                .as_slice()
                .map_err(|e| InputError::new_err(format!("input `{name}`: {e}")))?;
            views.insert(name.clone(), TensorView::new(name, shape, data).or_py()?);
        }
        self.warn_off_range(py, &views)?;
        // Other Python threads run meanwhile; the arrays stay borrowed.
        let out = py.detach(|| self.lock().predict_views(&views)).or_py()?;
        let taps = PyDict::new(py);
        for (name, t) in out.taps {
            let shape = [t.shape[0], t.shape[1]];
            taps.set_item(name, PyArray1::from_vec(py, t.data).reshape(shape)?)?;
        }
        Ok((PyArray1::from_vec(py, out.probability), taps))
    }
}
