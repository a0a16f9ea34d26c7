//! Reading and writing `.safetensors` files as f32 tensors plus string metadata.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use safetensors::tensor::{Dtype, TensorView};
use safetensors::SafeTensors;

use crate::error::{Error, Result};
use crate::tensor::Tensor;

pub struct TensorFile {
    pub tensors: BTreeMap<String, Tensor>,
    pub metadata: HashMap<String, String>,
    /// Each tensor's dtype as stored, e.g. "F16".
    pub dtypes: BTreeMap<String, String>,
}

/// Reads every tensor, widening f16 and bf16 to f32. The file is memory-mapped.
pub fn read(path: &Path) -> Result<TensorFile> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    // SAFETY: the map is read-only and dropped before this function returns;
    // a file truncated underneath us is the only hazard, as with any mmap reader.
    let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|e| Error::io(path, e))?;
    let bad = |reason: String| Error::Safetensors {
        path: path.to_path_buf(),
        reason,
    };
    let st = SafeTensors::deserialize(&map).map_err(|e| bad(e.to_string()))?;
    let (_, meta) = SafeTensors::read_metadata(&map).map_err(|e| bad(e.to_string()))?;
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

/// Writes f32 tensors (sorted by name) with metadata.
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
    // Write beside the target and rename, so an interrupted write loses nothing.
    let tmp = path.with_extension("safetensors.partial");
    std::fs::write(&tmp, out).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}
