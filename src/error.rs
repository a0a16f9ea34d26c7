//! One error type for the whole crate: every message names the file, tensor,
//! shape or field at fault, so the CLI can print it and exit non-zero.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a readable safetensors file: {reason}")]
    Safetensors { path: PathBuf, reason: String },
    #[error("config: {0}")]
    Config(String),
    #[error("tensor `{name}`: {reason}")]
    Tensor { name: String, reason: String },
    #[error("input `{name}`: {reason}")]
    Input { name: String, reason: String },
    #[error("plan: {0}")]
    Plan(String),
    #[error("gpu: {0}")]
    Gpu(String),
    #[error("{path}: {reason}")]
    Data { path: PathBuf, reason: String },
    /// A command-line flag with a value it cannot take.
    #[error("{flag}: {reason}")]
    Flag { flag: String, reason: String },
    /// The model asks for something this build or this data cannot give.
    #[error("{0}")]
    Unsupported(String),
    #[error("the inputs hold no samples")]
    NoSamples,
    /// Something wrong with one sample (counted from 0 in the caller's inputs).
    #[error("sample {sample}: {reason}")]
    Sample { sample: usize, reason: String },
    /// A file or folder the command needs is not there.
    #[error("{path} does not exist: {hint}")]
    Missing { path: PathBuf, hint: String },
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
    pub fn tensor(name: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Tensor {
            name: name.into(),
            reason: reason.into(),
        }
    }
    pub fn input(name: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Input {
            name: name.into(),
            reason: reason.into(),
        }
    }
    pub fn flag(flag: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Flag {
            flag: flag.into(),
            reason: reason.into(),
        }
    }
    pub fn data(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        Error::Data {
            path: path.into(),
            reason: reason.into(),
        }
    }
}
