//! The three kinds of vitped file, how each says what it is, and the one
//! loader shape they share: the file read whole (from a path or from
//! bytes), its kind checked, then the kind's own checks
//! ([`VitpedFile::from_checked`]). An intention model carries its config
//! under [`MODEL_CONFIG_KEY`] (`docs/FORMAT.md`); a detector
//! (`docs/DETECTOR.md`) and a pose estimator (`docs/POSE.md`) carry a
//! `format` and a `config`.

use std::collections::HashMap;
use std::path::Path;

use super::TensorFile;
use crate::error::{Error, Result};

/// The metadata key of an intention model's config.
pub const MODEL_CONFIG_KEY: &str = "vitped.config";
/// The `format` metadata of a detector file.
pub const DETECTOR_FORMAT: &str = "vitped-detector-1";
/// The `format` metadata of a pose estimator file.
pub const POSE_FORMAT: &str = "vitped-pose-1";

/// What a vitped file holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FileKind {
    /// An intention model (`Model`).
    Model,
    /// A person detector (`Detector`).
    Detector,
    /// A pose estimator (`PoseEstimator`).
    Pose,
}

impl FileKind {
    /// What `metadata` says its file is, if it says.
    pub fn of(metadata: &HashMap<String, String>) -> Option<FileKind> {
        if metadata.contains_key(MODEL_CONFIG_KEY) {
            return Some(FileKind::Model);
        }
        match metadata.get("format").map(String::as_str) {
            Some(DETECTOR_FORMAT) => Some(FileKind::Detector),
            Some(POSE_FORMAT) => Some(FileKind::Pose),
            _ => None,
        }
    }

    /// The kind in words, for messages.
    pub fn described(self) -> &'static str {
        match self {
            FileKind::Model => "a vitped-1 intention model",
            FileKind::Detector => "a detector (vitped-detector-1)",
            FileKind::Pose => "a pose estimator (vitped-pose-1)",
        }
    }

    /// The call that loads this kind.
    pub fn loader(self) -> &'static str {
        match self {
            FileKind::Model => "`Model::load`",
            FileKind::Detector => "`Detector::load`",
            FileKind::Pose => "`PoseEstimator::load`",
        }
    }

    /// The error for a file that is not of this kind, in the error kind
    /// each loader has always given (a model's is a safetensors error).
    fn refuse(self, path: &Path, reason: String) -> Error {
        match self {
            FileKind::Model => Error::Safetensors {
                path: path.to_path_buf(),
                reason,
            },
            FileKind::Detector | FileKind::Pose => Error::data(path, reason),
        }
    }
}

/// A kind of vitped file, made from the file read whole.
pub trait VitpedFile: Sized {
    /// The kind.
    const KIND: FileKind;

    /// The kind's own checks and parsing, on a file of this kind.
    ///
    /// # Errors
    /// What is wrong with the file, naming it.
    fn from_checked(file: TensorFile, path: &Path) -> Result<Self>;
}

/// Reads and checks a file of kind `T`.
///
/// # Errors
/// [`Error::Io`], a file that is not safetensors or of another kind (saying
/// which call loads it), and `T`'s own checks.
pub fn load<T: VitpedFile>(path: &Path) -> Result<T> {
    from_file(super::read(path)?, path)
}

/// A file of kind `T` from its bytes; `name` names them in errors.
///
/// # Errors
/// As [`load`].
pub fn from_bytes<T: VitpedFile>(bytes: &[u8], name: &Path) -> Result<T> {
    from_file(super::read_bytes(bytes, name)?, name)
}

/// `file` as kind `T`, once its metadata says it is one.
///
/// # Errors
/// As [`load`].
pub fn from_file<T: VitpedFile>(file: TensorFile, path: &Path) -> Result<T> {
    let want = T::KIND;
    let reason = match (FileKind::of(&file.metadata), want) {
        (Some(k), _) if k == want => return T::from_checked(file, path),
        (Some(other), _) => format!(
            "is {}, not {}: load it with {}",
            other.described(),
            want.described(),
            other.loader()
        ),
        (None, FileKind::Model) => {
            format!(
                "no `{MODEL_CONFIG_KEY}` in the metadata: not a vitped-1 model (docs/FORMAT.md)"
            )
        }
        (None, _) => {
            let format = if want == FileKind::Detector {
                DETECTOR_FORMAT
            } else {
                POSE_FORMAT
            };
            match file.metadata.get("format") {
                Some(other) => format!("has format `{other}`; {} is expected", want.described()),
                None => format!("has no `format` metadata; a {format} file is expected"),
            }
        }
    };
    Err(want.refuse(path, reason))
}

/// What a detector and a pose file are checked for alike: their `config`
/// metadata (`holding` says what it holds, for the message) and tensors
/// within `limits::MAX_PARAMETERS`.
///
/// # Errors
/// [`Error::Data`] naming the file.
pub fn network_config<'f>(file: &'f TensorFile, path: &Path, holding: &str) -> Result<&'f str> {
    let Some(json) = file.metadata.get("config") else {
        return Err(Error::data(
            path,
            format!("has no `config` metadata ({holding})"),
        ));
    };
    let params: u64 = file.tensors.values().map(|t| t.data.len() as u64).sum();
    let limit = super::limits::MAX_PARAMETERS;
    if params > limit {
        return Err(Error::data(
            path,
            format!("holds {params} parameters, over the limit of {limit} (docs/LIMITS.md)"),
        ));
    }
    Ok(json)
}
