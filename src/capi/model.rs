//! Model handles: load a model file (or the shipped box model) and read its
//! inputs' names and per-sample shapes.

use std::ffi::{c_char, CString};
use std::path::Path;

use super::{give, guard, handle, take, text, Failure, VitpedStatus};
use crate::model::Model;

/// A loaded model (opaque): `vitped_model_load`, `vitped_model_free`.
pub struct VitpedModel {
    pub(crate) model: Model,
    /// Input names as C strings and per-sample shapes, in the model's order.
    inputs: Vec<(CString, Vec<usize>)>,
}

impl VitpedModel {
    fn new(model: Model) -> Result<Self, Failure> {
        let inputs = model
            .inputs()
            .into_iter()
            .map(|(name, shape)| {
                let c = CString::new(name).map_err(|e| Failure::argument("input name", e))?;
                Ok((c, shape))
            })
            .collect::<Result<_, Failure>>()?;
        Ok(VitpedModel { model, inputs })
    }
}

/// Loads a vitped-1 model file (docs/FORMAT.md) into `*out`.
///
/// # Safety
/// `path` is a NUL-terminated string; `out` points to storage for a pointer.
#[no_mangle]
pub unsafe extern "C" fn vitped_model_load(
    path: *const c_char,
    out: *mut *mut VitpedModel,
) -> VitpedStatus {
    guard(|| {
        let path = text(path, "path")?;
        give(out, VitpedModel::new(Model::load(Path::new(path))?)?)
    })
}

/// The shipped box model (`weights/bbox-only-jaad_all.safetensors`, built
/// into the library) into `*out`.
///
/// # Safety
/// `out` points to storage for a pointer.
#[no_mangle]
pub unsafe extern "C" fn vitped_model_shipped(out: *mut *mut VitpedModel) -> VitpedStatus {
    guard(|| give(out, VitpedModel::new(shipped()?)?))
}

#[cfg(feature = "shipped")]
fn shipped() -> crate::Result<Model> {
    Model::shipped_bbox()
}

#[cfg(not(feature = "shipped"))]
fn shipped() -> crate::Result<Model> {
    Err(crate::Error::Unsupported(
        "this build of vitped has no shipped model (built without the `shipped` feature): \
         load a file with vitped_model_load"
            .into(),
    ))
}

/// How many inputs (streams) the model reads; 0 for NULL.
///
/// # Safety
/// `model` is NULL or a live model handle.
#[no_mangle]
pub unsafe extern "C" fn vitped_model_input_count(model: *const VitpedModel) -> usize {
    model.as_ref().map_or(0, |m| m.inputs.len())
}

/// Input `index`: its name, and its per-sample shape (`rank` sizes; a
/// batch of N samples is `[N, shape...]`). The pointers stay valid while
/// the model lives.
///
/// # Safety
/// `model` is a live model handle; `name`, `shape` and `rank` point to
/// writable storage.
#[no_mangle]
pub unsafe extern "C" fn vitped_model_input(
    model: *const VitpedModel,
    index: usize,
    name: *mut *const c_char,
    shape: *mut *const usize,
    rank: *mut usize,
) -> VitpedStatus {
    guard(|| {
        let m = handle(model.cast_mut(), "model")?;
        let Some((n, s)) = m.inputs.get(index) else {
            let why = format!("{index} is past the model's {} inputs", m.inputs.len());
            return Err(Failure::argument("index", why));
        };
        if name.is_null() || shape.is_null() || rank.is_null() {
            return Err(Failure::argument(
                "name, shape, rank",
                "one of them is NULL",
            ));
        }
        *name = n.as_ptr();
        *shape = s.as_ptr();
        *rank = s.len();
        Ok(())
    })
}

/// Frees a model (NULL is ignored). Sessions made from it stay usable.
///
/// # Safety
/// `model` is NULL or a live model handle, not used after this call.
#[no_mangle]
pub unsafe extern "C" fn vitped_model_free(model: *mut VitpedModel) {
    take(model);
}
