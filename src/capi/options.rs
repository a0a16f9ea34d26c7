//! Plan options from C: a `VitpedOptions` handle set by name and text, as
//! Python's keywords and the command line's flags are, from the one table
//! (`PlanOptions::OPTIONS`).

use std::ffi::c_char;

use super::{give, guard, handle, take, text, VitpedStatus};
use crate::PlanOptions;

/// How plans are made: every field of `PlanOptions`, set by name.
pub struct VitpedOptions {
    pub(crate) options: PlanOptions,
}

/// The default options into `*out`.
///
/// # Safety
/// `out` points to storage for a pointer.
#[no_mangle]
pub unsafe extern "C" fn vitped_options_new(out: *mut *mut VitpedOptions) -> VitpedStatus {
    guard(|| {
        give(
            out,
            VitpedOptions {
                options: PlanOptions::default(),
            },
        )
    })
}

/// Sets option `name` (a `PlanOptions` field, e.g. "kernels",
/// "cpu_parts_per_thread") to `value` as text ("tiled", "2", "true",
/// "auto"); an unknown name or a value it cannot take is
/// `VITPED_STATUS_ARGUMENT`, naming the option.
///
/// # Safety
/// `options` is a live handle; `name` and `value` are NUL-terminated.
#[no_mangle]
pub unsafe extern "C" fn vitped_options_set(
    options: *mut VitpedOptions,
    name: *const c_char,
    value: *const c_char,
) -> VitpedStatus {
    guard(|| {
        let o = handle(options, "options")?;
        let (name, value) = (text(name, "name")?, text(value, "value")?);
        o.options.set(name, value)?;
        Ok(())
    })
}

/// Frees options made by `vitped_options_new`; NULL is ignored. Sessions
/// and detectors made with them keep their own copy.
///
/// # Safety
/// `options` is NULL or a live handle, not used again after.
#[no_mangle]
pub unsafe extern "C" fn vitped_options_free(options: *mut VitpedOptions) {
    take(options);
}

/// The options behind a handle, or the defaults for NULL.
///
/// # Safety
/// `options` is NULL or a live handle.
pub(crate) unsafe fn options_of(options: *const VitpedOptions) -> PlanOptions {
    options
        .as_ref()
        .map_or_else(PlanOptions::default, |o| o.options.clone())
}
