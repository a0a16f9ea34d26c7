//! vitped's Python package (`python/`, docs/BINDINGS.md): thin classes over
//! the Rust library, which stays the single implementation. Arrays are read
//! in place where they are C-contiguous float32; every vitped error becomes
//! a Python exception carrying its message, and no panic crosses over (PyO3
//! turns one into `PanicException`).

mod detector;
mod model;
mod pipeline;
mod session;

use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyKeyboardInterrupt};
use pyo3::prelude::*;
use vitped::error::ErrorKind;

create_exception!(
    vitped,
    VitpedError,
    PyException,
    "Any vitped error; the message says what and where."
);
create_exception!(
    vitped,
    ArgumentError,
    VitpedError,
    "A value vitped cannot take (a backend name, a flag)."
);
create_exception!(
    vitped,
    FileError,
    VitpedError,
    "A file that cannot be read, or is not what it should be."
);
create_exception!(
    vitped,
    InputError,
    VitpedError,
    "Inputs of the wrong shape, non-finite values, no samples."
);
create_exception!(
    vitped,
    DeviceError,
    VitpedError,
    "No adapter, a lost device, a plan the device cannot hold."
);

/// A vitped error as the exception of its kind (Ctrl-C as KeyboardInterrupt).
pub(crate) fn to_py(e: vitped::Error) -> PyErr {
    let message = e.to_string();
    match e.kind() {
        ErrorKind::Argument => ArgumentError::new_err(message),
        ErrorKind::File => FileError::new_err(message),
        ErrorKind::Input => InputError::new_err(message),
        ErrorKind::Device => DeviceError::new_err(message),
        ErrorKind::Interrupted => PyKeyboardInterrupt::new_err(message),
    }
}

/// Results of the library, as Python results.
pub(crate) trait OrPy<T> {
    fn or_py(self) -> PyResult<T>;
}

impl<T> OrPy<T> for vitped::Result<T> {
    fn or_py(self) -> PyResult<T> {
        self.map_err(to_py)
    }
}

/// `"auto"`, `"cpu"` or `"gpu"` as a backend.
pub(crate) fn backend(name: &str) -> PyResult<vitped::Backend> {
    let options = vitped::PlanOptions::default();
    let req = vitped::gpu::AdapterRequest::default();
    match name {
        "auto" => Ok(vitped::Backend::auto(&req, options).0),
        "cpu" => Ok(vitped::Backend::cpu().with_options(options)),
        "gpu" => {
            let ctx = vitped::gpu::GpuContext::new(&req).or_py()?;
            Ok(vitped::Backend::gpu(std::sync::Arc::new(ctx)).with_options(options))
        }
        other => Err(ArgumentError::new_err(format!(
            "backend: {other:?} is not one of \"auto\", \"cpu\", \"gpu\""
        ))),
    }
}

#[pymodule]
fn _vitped(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("VitpedError", py.get_type::<VitpedError>())?;
    m.add("ArgumentError", py.get_type::<ArgumentError>())?;
    m.add("FileError", py.get_type::<FileError>())?;
    m.add("InputError", py.get_type::<InputError>())?;
    m.add("DeviceError", py.get_type::<DeviceError>())?;
    m.add_class::<model::Model>()?;
    m.add_class::<session::Session>()?;
    m.add_class::<detector::Detector>()?;
    m.add_function(wrap_pyfunction!(pipeline::predict_video, m)?)?;
    m.add_function(wrap_pyfunction!(detector::read_frame, m)?)?;
    Ok(())
}
