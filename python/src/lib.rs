//! vitped's Python package (`python/`, docs/BINDINGS.md): thin classes over
//! the Rust library, which stays the single implementation. Arrays are read
//! in place where they are C-contiguous float32; every vitped error becomes
//! a Python exception carrying its message, and no panic crosses over (PyO3
//! turns one into `PanicException`).

mod detector;
mod live;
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

/// The backend `name` (`Backend::named`: auto, cpu, gpu, reference, vulkan,
/// ...) with `options` as plan options: each key a `PlanOptions` field
/// (`vitped.PLAN_OPTIONS`), each value its text (`str(value)`).
pub(crate) fn backend(
    name: &str,
    options: Option<&Bound<'_, pyo3::types::PyDict>>,
) -> PyResult<vitped::Backend> {
    let mut plan = vitped::PlanOptions::default();
    for (key, value) in options.into_iter().flatten() {
        let key: String = key.extract()?;
        let text = match value.extract::<bool>() {
            Ok(b) => b.to_string(),
            Err(_) => value.str()?.to_string(),
        };
        plan.set(&key, &text).or_py()?;
    }
    Ok(vitped::Backend::named(name, None, plan).or_py()?.0)
}

/// Every plan option: ``(name, accepted values, help)``.
#[pyfunction]
fn plan_options() -> Vec<(&'static str, &'static str, &'static str)> {
    vitped::PlanOptions::OPTIONS
        .iter()
        .map(|o| (o.name, o.accepts, o.help))
        .collect()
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
    m.add_class::<live::Pipeline>()?;
    m.add_function(wrap_pyfunction!(pipeline::predict_video, m)?)?;
    m.add_function(wrap_pyfunction!(detector::read_frame, m)?)?;
    m.add_function(wrap_pyfunction!(plan_options, m)?)?;
    Ok(())
}
