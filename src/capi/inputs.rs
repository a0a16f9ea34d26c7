//! Input handles: the JAAD benchmark's windows (docs/JAAD.md) as a model's
//! inputs, the same tensors `vitped dataset` writes, for C callers that
//! want real data without a tensor reader.

use std::ffi::{c_char, CString};
use std::path::Path;

use super::{give, guard, handle, take, text, Failure, VitpedModel, VitpedStatus, VitpedTensor};
use crate::data::features::{model_specs, stream_inputs};
use crate::data::sequences::{windows, Split, Subset};
use crate::io::tensor::Tensor;

/// A model's inputs for some samples (opaque): `vitped_inputs_jaad`,
/// `vitped_inputs_free`.
pub struct VitpedInputs {
    tensors: Vec<(CString, Tensor)>,
    samples: usize,
}

/// The windows of a JAAD split (`subset` "all" or "beh", `split` "train",
/// "val" or "test") of the annotations at `jaad`, as `model`'s inputs.
///
/// # Safety
/// `model` is a live model handle; the strings are NUL-terminated; `out`
/// points to storage for a pointer.
#[no_mangle]
pub unsafe extern "C" fn vitped_inputs_jaad(
    model: *const VitpedModel,
    jaad: *const c_char,
    subset: *const c_char,
    split: *const c_char,
    out: *mut *mut VitpedInputs,
) -> VitpedStatus {
    guard(|| {
        let m = handle(model.cast_mut(), "model")?;
        let dir = text(jaad, "jaad")?;
        let subset = Subset::parse(text(subset, "subset")?)
            .ok_or_else(|| Failure::argument("subset", "must be \"all\" or \"beh\""))?;
        let split = Split::parse(text(split, "split")?)
            .ok_or_else(|| Failure::argument("split", "must be \"train\", \"val\" or \"test\""))?;
        let ws = windows(Path::new(dir), subset, split)?;
        let inputs = stream_inputs(&ws, &model_specs(&m.model.config)?)?;
        let tensors = inputs
            .into_iter()
            .map(|(name, t)| {
                Ok((
                    CString::new(name).map_err(|e| Failure::argument("name", e))?,
                    t,
                ))
            })
            .collect::<Result<_, Failure>>()?;
        give(
            out,
            VitpedInputs {
                tensors,
                samples: ws.len(),
            },
        )
    })
}

/// How many samples the inputs hold; 0 for NULL.
///
/// # Safety
/// `inputs` is NULL or a live inputs handle.
#[no_mangle]
pub unsafe extern "C" fn vitped_inputs_samples(inputs: *const VitpedInputs) -> usize {
    inputs.as_ref().map_or(0, |i| i.samples)
}

/// How many tensors (one per model input) the inputs hold; 0 for NULL.
///
/// # Safety
/// `inputs` is NULL or a live inputs handle.
#[no_mangle]
pub unsafe extern "C" fn vitped_inputs_count(inputs: *const VitpedInputs) -> usize {
    inputs.as_ref().map_or(0, |i| i.tensors.len())
}

/// Tensor `index` into `*out`, ready for `vitped_session_predict`; its
/// pointers stay valid while the inputs live.
///
/// # Safety
/// `inputs` is a live inputs handle; `out` points to a writable tensor.
#[no_mangle]
pub unsafe extern "C" fn vitped_inputs_tensor(
    inputs: *const VitpedInputs,
    index: usize,
    out: *mut VitpedTensor,
) -> VitpedStatus {
    guard(|| {
        let i = handle(inputs.cast_mut(), "inputs")?;
        let Some((name, t)) = i.tensors.get(index) else {
            let why = format!("{index} is past the {} tensors", i.tensors.len());
            return Err(Failure::argument("index", why));
        };
        let out = out
            .as_mut()
            .ok_or_else(|| Failure::argument("out", "is NULL"))?;
        *out = VitpedTensor {
            name: name.as_ptr(),
            data: t.data.as_ptr(),
            len: t.data.len(),
        };
        Ok(())
    })
}

/// Frees inputs (NULL is ignored).
///
/// # Safety
/// `inputs` is NULL or a live inputs handle, not used after this call.
#[no_mangle]
pub unsafe extern "C" fn vitped_inputs_free(inputs: *mut VitpedInputs) {
    take(inputs);
}
