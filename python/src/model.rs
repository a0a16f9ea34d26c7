//! `vitped.Model`: a model file, its config and its inputs.

use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::OrPy;

/// A vitped-1 model: config plus tensors (docs/FORMAT.md).
///
/// Load one with ``Model.load(path)``, or the shipped box model with
/// ``Model.shipped()``; plan it for running with ``vitped.Session``.
#[pyclass(module = "vitped", frozen)]
pub struct Model {
    pub(crate) model: vitped::Model,
}

#[pymethods]
impl Model {
    /// Reads and checks a model file (``.safetensors`` with a vitped.config).
    ///
    /// Raises ``FileError`` naming the file when it is missing, not a
    /// vitped-1 file, or its config or tensors are wrong.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        Ok(Model {
            model: vitped::Model::load(&path).or_py()?,
        })
    }

    /// The shipped box model (``weights/bbox-only-jaad_all.safetensors``).
    #[staticmethod]
    fn shipped() -> PyResult<Self> {
        Ok(Model {
            model: vitped::Model::shipped_bbox().or_py()?,
        })
    }

    /// The model's config, as a dict (the JSON of docs/FORMAT.md).
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let json = self.model.config_json.as_str();
        py.import("json")?.call_method1("loads", (json,))
    }

    /// Each input's name and per-sample shape: ``{"bbox": (15, 4)}``; a
    /// batch of N samples is ``(N, *shape)``.
    #[getter]
    fn inputs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (name, shape) in self.model.inputs() {
            d.set_item(name, pyo3::types::PyTuple::new(py, shape)?)?;
        }
        Ok(d)
    }

    /// Parameters.
    #[getter]
    fn parameters(&self) -> usize {
        self.model.parameter_count()
    }

    fn __repr__(&self) -> String {
        let name = self.model.config.name().unwrap_or("model");
        format!("Model({name:?}, inputs={:?})", self.model.inputs())
    }
}
