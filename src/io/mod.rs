//! Files: reading and writing `.safetensors` files as f32 tensors plus
//! string metadata, text files, and outputs that are never left
//! half-written; a plain [`tensor`], the documented size [`limits`] every
//! loader checks, and the shipped [`assets`].

#![warn(missing_docs)]

pub mod assets;
pub mod formats;
pub mod limits;
pub mod tensor;

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use safetensors::tensor::{Dtype, TensorView};
use safetensors::SafeTensors;

use crate::error::{Error, Result};
use crate::io::tensor::Tensor;

/// A safetensors file read whole.
pub struct TensorFile {
    /// Every tensor, widened to f32, by name.
    pub tensors: BTreeMap<String, Tensor>,
    /// The `__metadata__` strings.
    pub metadata: HashMap<String, String>,
    /// Each tensor's dtype as stored, e.g. "F16".
    pub dtypes: BTreeMap<String, String>,
}

/// Opens a regular file, saying so when `path` is a folder (the OS says
/// "No such device" or "Is a directory" depending on the call).
pub fn open_file(path: &Path) -> Result<std::fs::File> {
    if path.is_dir() {
        return Err(Error::data(path, "is a folder; a file is expected here"));
    }
    std::fs::File::open(path).map_err(|e| Error::io(path, e))
}

/// Reads a UTF-8 text file of at most `limits::MAX_TEXT_FILE_BYTES`.
pub fn read_text(path: &Path) -> Result<String> {
    use std::io::Read;
    let file = open_file(path)?;
    let max = crate::io::limits::MAX_TEXT_FILE_BYTES;
    let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    if len > max {
        return Err(Error::data(
            path,
            format!("is {len} bytes, over the limit of {max} for a text file (docs/LIMITS.md)"),
        ));
    }
    let mut bytes = Vec::with_capacity(len as usize);
    file.take(max + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io(path, e))?;
    String::from_utf8(bytes).map_err(|e| {
        Error::data(
            path,
            format!(
                "is not UTF-8 text (invalid byte at offset {})",
                e.utf8_error().valid_up_to()
            ),
        )
    })
}

/// Reads every tensor, widening f16 and bf16 to f32. The file is memory-mapped.
pub fn read(path: &Path) -> Result<TensorFile> {
    let file = open_file(path)?;
    // SAFETY: the map is read-only and dropped before this function returns;
    // a file truncated underneath us is the only hazard, as with any mmap reader.
    let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|e| Error::io(path, e))?;
    read_bytes(&map, path)
}

/// As [`read`], from bytes in memory; `path` names them in errors.
pub fn read_bytes(map: &[u8], path: &Path) -> Result<TensorFile> {
    let bad = |reason: String| Error::Safetensors {
        path: path.to_path_buf(),
        reason,
    };
    // What the file is, where it is not safetensors: only then, since a
    // header length may begin with any byte.
    let why = |e: &safetensors::SafeTensorError| match sniff(map) {
        Some(kind) => format!("is {kind}, not a model or detector file (.safetensors)"),
        None => describe(e, map),
    };
    let st = SafeTensors::deserialize(map).map_err(|e| bad(why(&e)))?;
    let (_, meta) = SafeTensors::read_metadata(map).map_err(|e| bad(describe(&e, map)))?;
    let metadata = meta.metadata().clone().unwrap_or_default();
    let mut tensors = BTreeMap::new();
    let mut dtypes = BTreeMap::new();
    for (name, view) in st.tensors() {
        let data = widen(&name, view.dtype(), view.data()).map_err(|e| bad(e.to_string()))?;
        dtypes.insert(name.clone(), format!("{:?}", view.dtype()));
        tensors.insert(name, Tensor::new(view.shape().to_vec(), data));
    }
    Ok(TensorFile {
        tensors,
        metadata,
        dtypes,
    })
}

/// What a file is by its first bytes, for the files people mistake for
/// weights: images, archives (PyTorch's `.pt`), HDF5 (Keras' `.h5`), JSON.
fn sniff(bytes: &[u8]) -> Option<&'static str> {
    let kinds: [(&[u8], &str); 6] = [
        (b"\x89PNG", "a PNG image"),
        (b"\xFF\xD8\xFF", "a JPEG image"),
        (b"GIF8", "a GIF image"),
        (
            b"PK\x03\x04",
            "a ZIP archive (a PyTorch .pt file? docs/FORMAT.md says how to convert)",
        ),
        (
            b"\x89HDF",
            "an HDF5 file (a Keras .h5 model? docs/KERAS.md says how to convert)",
        ),
        (
            b"{",
            "JSON text (a config? `Model::init` makes weights from one)",
        ),
    ];
    kinds
        .iter()
        .find(|(magic, _)| bytes.starts_with(magic))
        .map(|(_, kind)| *kind)
}

/// A safetensors error in words, with the numbers that explain it.
fn describe(e: &safetensors::SafeTensorError, bytes: &[u8]) -> String {
    use safetensors::SafeTensorError as E;
    let header = bytes
        .get(..8)
        .map(|b| u64::from_le_bytes(b.try_into().unwrap_or([0; 8])));
    let len = bytes.len();
    match e {
        E::HeaderTooSmall => format!(
            "not a safetensors file: it has {len} bytes, fewer than the 8 that give the header size"
        ),
        E::HeaderTooLarge => format!(
            "not a safetensors file: its first 8 bytes give a header of {} bytes, over the format's 100 MB",
            header.unwrap_or(0)
        ),
        E::InvalidHeaderLength => format!(
            "not a safetensors file, or a truncated one: its first 8 bytes give a header of {} bytes, \
             but the file has {len} bytes",
            header.unwrap_or(0)
        ),
        E::InvalidHeader | E::InvalidHeaderStart => {
            "not a safetensors file: the header is not UTF-8 text".into()
        }
        E::InvalidHeaderDeserialization => {
            "not a safetensors file: the header is not valid JSON of tensor names, dtypes, shapes and data offsets"
                .into()
        }
        E::MetadataIncompleteBuffer => format!(
            "truncated or padded: the header's data offsets do not end where the file's {len} bytes end"
        ),
        E::InvalidOffset(name) => format!(
            "tensor `{name}`'s data offsets do not line up with the previous tensor or the end of the file"
        ),
        E::InvalidTensorView(dtype, shape, n) => format!(
            "a tensor's {n} bytes do not fit its dtype {dtype:?} and shape {shape:?}"
        ),
        E::TensorInvalidInfo => "a tensor's shape and dtype do not match its data offsets".into(),
        E::TensorNotFound(name) => format!("no tensor `{name}`"),
        E::ValidationOverflow => "a tensor's shape overflows when multiplied out".into(),
        E::JsonError(j) => format!("the header is not valid JSON: {j}"),
        E::IoError(io) => io.to_string(),
    }
}

fn widen(name: &str, dtype: Dtype, bytes: &[u8]) -> Result<Vec<f32>> {
    let f = match dtype {
        Dtype::F32 => bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
            .collect(),
        Dtype::F16 => bytes
            .chunks_exact(2)
            .map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32())
            .collect(),
        Dtype::BF16 => bytes
            .chunks_exact(2)
            .map(|b| half::bf16::from_le_bytes([b[0], b[1]]).to_f32())
            .collect(),
        other => {
            return Err(Error::tensor(
                name,
                format!("dtype {other:?} is not supported (f32, f16 or bf16)"),
            ));
        }
    };
    Ok(f)
}

/// Writes f32 tensors (sorted by name) with metadata, atomically (see
/// [`write_atomically`]).
pub fn write(
    path: &Path,
    tensors: &BTreeMap<String, Tensor>,
    metadata: HashMap<String, String>,
) -> Result<()> {
    let bytes: Vec<(String, Vec<u8>, Vec<usize>)> = tensors
        .iter()
        .map(|(n, t)| {
            (
                n.clone(),
                bytemuck::cast_slice::<f32, u8>(&t.data).to_vec(),
                t.shape.clone(),
            )
        })
        .collect();
    let views: Vec<(String, TensorView)> = bytes
        .iter()
        .map(|(n, b, s)| {
            Ok((
                n.clone(),
                TensorView::new(Dtype::F32, s.clone(), b)
                    .map_err(|e| Error::tensor(n, e.to_string()))?,
            ))
        })
        .collect::<Result<_>>()?;
    let meta = (!metadata.is_empty()).then_some(metadata);
    let out = safetensors::serialize(views, &meta)
        .map_err(|e| Error::data(path, format!("cannot serialize the tensors: {e}")))?;
    write_atomically(path, &out)
}

/// Refuses an output path that cannot be a new or replaced file: a folder,
/// or a file in a folder that does not exist. Commands call it before
/// their work, so a bad `--out` costs nothing.
pub fn check_output_path(path: &Path) -> Result<()> {
    if path.is_dir() || path.as_os_str().to_string_lossy().ends_with('/') {
        return Err(Error::data(path, "is a folder; give a file name to write"));
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !parent.is_dir() {
        return Err(Error::data(
            path,
            format!(
                "cannot be written: the folder {} does not exist",
                parent.display()
            ),
        ));
    }
    Ok(())
}

/// Writes `bytes` to a hidden file beside `path`, then renames it over
/// `path`: an existing output is replaced only by a complete one, and a
/// failed write leaves nothing behind.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    check_output_path(path)?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.partial"));
    let result = std::fs::write(&tmp, bytes)
        .map_err(|e| Error::io(&tmp, e))
        .and_then(|_| std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e)));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}
