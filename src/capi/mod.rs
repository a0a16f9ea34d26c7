//! The C API: `include/vitped.h` (generated from these files by cbindgen,
//! checked by `tests/capi.rs`), documented in `docs/BINDINGS.md`.
//!
//! Every function returns a [`VitpedStatus`]; on failure the message is
//! kept per thread for [`vitped_last_error`]. No panic crosses into C:
//! each body runs under `catch_unwind` and a panic becomes
//! [`VitpedStatus::Panic`]. Handles are boxes handed to C as pointers and
//! taken back by their `_free` function; a NULL where a handle or string is
//! needed is [`VitpedStatus::Argument`], never a crash.

mod detector;
mod inputs;
mod model;
mod options;
mod pipeline;
mod session;

use std::cell::RefCell;
use std::ffi::{c_char, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};

use crate::error::{Error, ErrorKind};

pub use detector::*;
pub use inputs::*;
pub use model::*;
pub use options::*;
pub use pipeline::*;
pub use session::*;

/// What a call did: `VITPED_STATUS_OK`, or which kind of failure
/// (`vitped_last_error()` has the message).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VitpedStatus {
    /// Success.
    Ok = 0,
    /// A NULL pointer, a string that is not UTF-8, an unknown name or value.
    Argument = 1,
    /// A file that cannot be read, or is not what it should be.
    File = 2,
    /// Inputs of the wrong shape, non-finite values, no samples.
    Input = 3,
    /// No adapter, a lost device, a plan the device cannot hold.
    Device = 4,
    /// A bug in vitped (a Rust panic, caught at the boundary).
    Panic = 5,
}

/// Where a call should have gone (`VITPED_BACKEND_*`, passed as `int32_t`).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VitpedBackend {
    /// A hardware GPU if there is one, else the CPU backend.
    Auto = 0,
    /// The CPU backend.
    Cpu = 1,
    /// Any wgpu adapter, software ones included; an error when there is none.
    Gpu = 2,
    /// The reference backend: plain scalar loops, for checking a result.
    Reference = 3,
}

/// A failed call: its status and message.
pub(crate) struct Failure {
    status: VitpedStatus,
    message: String,
}

impl Failure {
    pub(crate) fn argument(what: &str, why: impl std::fmt::Display) -> Self {
        Failure {
            status: VitpedStatus::Argument,
            message: format!("{what}: {why}"),
        }
    }
}

impl From<Error> for Failure {
    fn from(e: Error) -> Self {
        let status = match e.kind() {
            ErrorKind::File => VitpedStatus::File,
            ErrorKind::Device => VitpedStatus::Device,
            ErrorKind::Argument => VitpedStatus::Argument,
            ErrorKind::Input | ErrorKind::Interrupted => VitpedStatus::Input,
        };
        Failure {
            status,
            message: e.to_string(),
        }
    }
}

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

fn set_last_error(message: &str) {
    let text = CString::new(message.replace('\0', " ")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = text);
}

/// Runs one call's body: its failure or panic becomes a status and the
/// thread's last error.
pub(crate) fn guard(body: impl FnOnce() -> Result<(), Failure>) -> VitpedStatus {
    let failure = match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => return VitpedStatus::Ok,
        Ok(Err(f)) => f,
        Err(panic) => {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_default();
            Failure {
                status: VitpedStatus::Panic,
                message: format!("internal error in vitped (please report it): {what}"),
            }
        }
    };
    set_last_error(&failure.message);
    failure.status
}

/// A C string argument as `&str`.
///
/// # Safety
/// `p` is NULL or points to a NUL-terminated string that outlives the call.
pub(crate) unsafe fn text<'a>(p: *const c_char, what: &str) -> Result<&'a str, Failure> {
    if p.is_null() {
        return Err(Failure::argument(what, "is NULL"));
    }
    CStr::from_ptr(p)
        .to_str()
        .map_err(|e| Failure::argument(what, format!("is not UTF-8 ({e})")))
}

/// A handle argument as a reference.
///
/// # Safety
/// `p` is NULL or a live handle of this type made by this library.
pub(crate) unsafe fn handle<'a, T>(p: *mut T, what: &str) -> Result<&'a mut T, Failure> {
    p.as_mut()
        .ok_or_else(|| Failure::argument(what, "is NULL (a handle was expected)"))
}

/// Stores a new handle in `*out`.
///
/// # Safety
/// `out` is NULL or points to writable storage for one pointer.
pub(crate) unsafe fn give<T>(out: *mut *mut T, value: T) -> Result<(), Failure> {
    if out.is_null() {
        return Err(Failure::argument("out", "is NULL"));
    }
    *out = Box::into_raw(Box::new(value));
    Ok(())
}

/// Takes back a handle made by this library; NULL is ignored.
///
/// # Safety
/// `p` is NULL or a live handle of this type, not used again after.
pub(crate) unsafe fn take<T>(p: *mut T) {
    if !p.is_null() {
        drop(Box::from_raw(p));
    }
}

/// The message of the last call on this thread that failed ("" when none
/// has). Valid until the next failing call on this thread; do not free it.
#[no_mangle]
pub extern "C" fn vitped_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

/// This library's version, e.g. "0.1.0". Static; do not free it.
#[no_mangle]
pub extern "C" fn vitped_version() -> *const c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
}

/// The backend a `VITPED_BACKEND_*` value asks for, with `options`: the
/// code named, then mapped by `Backend::named`.
pub(crate) fn backend_of(
    code: i32,
    options: crate::PlanOptions,
) -> Result<crate::Backend, Failure> {
    let name = match code {
        c if c == VitpedBackend::Auto as i32 => "auto",
        c if c == VitpedBackend::Cpu as i32 => "cpu",
        c if c == VitpedBackend::Gpu as i32 => "gpu",
        c if c == VitpedBackend::Reference as i32 => "reference",
        other => {
            return Err(Failure::argument(
                "backend",
                format!(
                    "{other} is not a VITPED_BACKEND_* value (0 auto, 1 cpu, 2 gpu, 3 reference)"
                ),
            ))
        }
    };
    Ok(crate::Backend::named(name, None, options)?.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_is_a_status_and_a_message_not_an_unwind() {
        let status = guard(|| panic!("index 3 out of range"));
        assert_eq!(status, VitpedStatus::Panic);
        let text = unsafe { CStr::from_ptr(vitped_last_error()) }
            .to_str()
            .unwrap();
        assert!(text.contains("index 3 out of range"), "{text}");
        assert!(text.starts_with("internal error in vitped"), "{text}");
    }

    #[test]
    fn errors_keep_their_kind_and_message() {
        let status = guard(|| Err(Error::input("bbox", "expected shape [N, 15, 4]").into()));
        assert_eq!(status, VitpedStatus::Input);
        let text = unsafe { CStr::from_ptr(vitped_last_error()) }
            .to_str()
            .unwrap();
        assert_eq!(text, "input `bbox`: expected shape [N, 15, 4]");
        assert_eq!(guard(|| Ok(())), VitpedStatus::Ok);
        let still = unsafe { CStr::from_ptr(vitped_last_error()) }
            .to_str()
            .unwrap();
        assert_eq!(still, text, "a success leaves the last error as it was");
    }
}
