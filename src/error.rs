#![warn(missing_docs)]
//! One error type for the whole crate: every message names the file, tensor,
//! shape or field at fault, so the CLI can print it and exit non-zero.

use std::path::PathBuf;

/// Everything that can go wrong, each with what a person needs to fix it.
#[derive(Debug, thiserror::Error)]
#[allow(missing_docs)] // the fields are what the variant's message prints
pub enum Error {
    /// The OS refused to read or write a file.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A file that is not a (complete, vitped-1) safetensors file.
    #[error("{path}: {reason}")]
    Safetensors { path: PathBuf, reason: String },
    /// A config that does not parse, or asks for something impossible or over the limits.
    #[error("config: {0}")]
    Config(String),
    /// A model tensor that is missing, unexpected, mis-shaped or not finite.
    #[error("tensor `{name}`: {reason}")]
    Tensor { name: String, reason: String },
    /// A model input that is missing or mis-shaped.
    #[error("input `{name}`: {reason}")]
    Input { name: String, reason: String },
    /// A graph or plan that cannot be built (sizes, limits, unknown taps).
    #[error("plan: {0}")]
    Plan(String),
    /// The GPU: no adapter, a kernel that does not compile, a lost device, a timeout.
    #[error("gpu: {0}")]
    Gpu(String),
    /// A data file (JAAD XML, an output path) with something wrong in it.
    #[error("{path}: {reason}")]
    Data { path: PathBuf, reason: String },
    /// An option or argument with a value it cannot take, named by its
    /// field (`PlanOptions::kernels`, `PipelineOptions::stride`); a front
    /// end may name it in its own words where it prints it.
    #[error("{field}: {reason}")]
    Field { field: String, reason: String },
    /// The model asks for something this build or this data cannot give.
    #[error("{0}")]
    Unsupported(String),
    /// Inputs with zero samples.
    #[error("the inputs hold no samples")]
    NoSamples,
    /// Something wrong with one sample (counted from 0 in the caller's inputs).
    #[error("sample {sample}: {reason}")]
    Sample { sample: usize, reason: String },
    /// A plan that does not fit the device: a tensor or scratch over the
    /// adapter's largest storage binding, or a plan over the size limit.
    /// `hint` says what to change (a smaller batch, by default).
    #[error("{what} needs {needs_mib} MiB, more than {limit} ({limit_mib} MiB); {hint}")]
    Capacity {
        what: String,
        needs_mib: u64,
        limit: String,
        limit_mib: u64,
        hint: String,
    },
    /// The user pressed Ctrl-C; what was half written is removed.
    #[error("interrupted (Ctrl-C): stopped, and removed what was half written")]
    Interrupted,
    /// A file or folder the command needs is not there.
    #[error("{path} does not exist: {hint}")]
    Missing { path: PathBuf, hint: String },
}

/// What kind of failure an [`Error`] is: the C API's status codes and the
/// Python package's exception classes are chosen from it, in one place.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ErrorKind {
    /// A value the caller passed that cannot be taken (a flag, a name).
    Argument,
    /// A file or folder that cannot be read, or is not what it should be.
    File,
    /// Inputs or frames of the wrong shape, non-finite values, no samples,
    /// what a model needs and the data cannot give.
    Input,
    /// No adapter, a lost device, a plan the device cannot hold.
    Device,
    /// Ctrl-C.
    Interrupted,
}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// Which kind of failure this is.
    pub fn kind(&self) -> ErrorKind {
        match self {
            Error::Io { .. }
            | Error::Safetensors { .. }
            | Error::Config(_)
            | Error::Tensor { .. }
            | Error::Data { .. }
            | Error::Missing { .. } => ErrorKind::File,
            Error::Gpu(_) | Error::Capacity { .. } | Error::Plan(_) => ErrorKind::Device,
            Error::Field { .. } => ErrorKind::Argument,
            Error::Interrupted => ErrorKind::Interrupted,
            Error::Input { .. }
            | Error::Unsupported(_)
            | Error::NoSamples
            | Error::Sample { .. } => ErrorKind::Input,
        }
    }

    /// [`Error::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
    /// [`Error::Tensor`] for `name`.
    pub fn tensor(name: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Tensor {
            name: name.into(),
            reason: reason.into(),
        }
    }
    /// [`Error::Input`] for `name`.
    pub fn input(name: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Input {
            name: name.into(),
            reason: reason.into(),
        }
    }
    /// [`Error::Field`] for `field` (an option's or argument's name).
    pub fn field(field: impl Into<String>, reason: impl Into<String>) -> Self {
        let (field, reason) = (field.into(), reason.into());
        // One prefix: "batch: 100000000, over the limit", not
        // "batch: batch is 100000000, over the limit".
        let reason = match reason.strip_prefix(&format!("{field} is ")) {
            Some(rest) => rest.to_string(),
            None => reason,
        };
        Error::Field { field, reason }
    }
    /// [`Error::Data`] for `path`.
    pub fn data(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        Error::Data {
            path: path.into(),
            reason: reason.into(),
        }
    }
}
