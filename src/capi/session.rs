//! Session handles: a model planned once on a backend, then fed any number
//! of samples from the caller's buffers (read in place, not copied).

use std::collections::BTreeMap;
use std::ffi::c_char;

use super::options::{options_of, VitpedOptions};
use super::{backend_of, give, guard, handle, take, text, Failure, VitpedModel, VitpedStatus};
use crate::io::tensor::TensorView;
use crate::runtime::session::Session;

/// A planned model (opaque): `vitped_session_new`, `vitped_session_free`.
/// One thread at a time (docs/BINDINGS.md).
pub struct VitpedSession {
    session: Session,
    /// Input names and per-sample shapes.
    inputs: Vec<(String, Vec<usize>)>,
}

/// One input stream: its name, and `len` floats holding `[N, shape...]`
/// row-major for N samples.
#[repr(C)]
pub struct VitpedTensor {
    /// The input's name (`vitped_model_input`).
    pub name: *const c_char,
    /// The values, row-major.
    pub data: *const f32,
    /// How many floats `data` holds.
    pub len: usize,
}

/// Plans `model` for `batch` samples per run on `backend`
/// (`VITPED_BACKEND_*`) into `*out`.
///
/// # Safety
/// `model` is a live model handle; `out` points to storage for a pointer.
#[no_mangle]
pub unsafe extern "C" fn vitped_session_new(
    model: *const VitpedModel,
    backend: i32,
    batch: usize,
    out: *mut *mut VitpedSession,
) -> VitpedStatus {
    vitped_session_new_with(model, backend, batch, std::ptr::null(), out)
}

/// `vitped_session_new` with plan `options` (NULL: the defaults).
///
/// # Safety
/// As `vitped_session_new`; `options` is NULL or a live options handle.
#[no_mangle]
pub unsafe extern "C" fn vitped_session_new_with(
    model: *const VitpedModel,
    backend: i32,
    batch: usize,
    options: *const VitpedOptions,
    out: *mut *mut VitpedSession,
) -> VitpedStatus {
    guard(|| {
        let m = handle(model.cast_mut(), "model")?;
        if batch == 0 {
            return Err(Failure::argument("batch", "must be at least 1"));
        }
        crate::io::limits::at_most(batch, crate::io::limits::MAX_BATCH, "batch")
            .map_err(|why| Failure::argument("batch", why))?;
        let b = backend_of(backend, options_of(options))?;
        let session = Session::new(&m.model, &b, batch, &[])?;
        give(
            out,
            VitpedSession {
                session,
                inputs: m.model.inputs(),
            },
        )
    })
}

/// The crossing probability of each of `samples` samples into
/// `probabilities` (room for `samples` floats), `batch` samples per run.
/// `inputs` holds `count` tensors, one per model input, in any order.
///
/// # Safety
/// `session` is a live session handle; `inputs` points to `count` tensors
/// whose `data` hold `len` floats each; `probabilities` has room for
/// `samples` floats.
#[no_mangle]
pub unsafe extern "C" fn vitped_session_predict(
    session: *mut VitpedSession,
    inputs: *const VitpedTensor,
    count: usize,
    samples: usize,
    probabilities: *mut f32,
) -> VitpedStatus {
    guard(|| {
        let s = handle(session, "session")?;
        if (inputs.is_null() && count > 0) || probabilities.is_null() {
            return Err(Failure::argument("inputs, probabilities", "NULL"));
        }
        let given = if count == 0 {
            &[][..]
        } else {
            std::slice::from_raw_parts(inputs, count)
        };
        let shapes: Vec<(String, Vec<usize>)> = s
            .inputs
            .iter()
            .map(|(n, shape)| (n.clone(), [&[samples][..], shape].concat()))
            .collect();
        let mut views = BTreeMap::new();
        for t in given {
            let name = text(t.name, "input name")?;
            let Some((_, shape)) = shapes.iter().find(|(n, _)| n == name) else {
                let known: Vec<&str> = shapes.iter().map(|(n, _)| n.as_str()).collect();
                let why = format!("not an input of this model (its inputs: {known:?})");
                return Err(crate::Error::input(name, why).into());
            };
            if t.data.is_null() {
                return Err(Failure::argument(name, "data is NULL"));
            }
            let data = std::slice::from_raw_parts(t.data, t.len);
            views.insert(name.to_string(), TensorView::new(name, shape, data)?);
        }
        let p = s.session.predict_views(&views)?.probability;
        std::slice::from_raw_parts_mut(probabilities, samples).copy_from_slice(&p);
        Ok(())
    })
}

/// Frees a session (NULL is ignored).
///
/// # Safety
/// `session` is NULL or a live session handle, not used after this call.
#[no_mangle]
pub unsafe extern "C" fn vitped_session_free(session: *mut VitpedSession) {
    take(session);
}
