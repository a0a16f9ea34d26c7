//! Ctrl-C and SIGTERM as requests: the first asks the running command to
//! stop at its next frame (so it can stop its children, write what it made
//! whole and remove what it had half written); a second one ends the
//! process at once.

use std::sync::atomic::{AtomicI32, Ordering};

use vitped::error::{Error, Result};

/// The signal that asked, 0 for none.
static REQUESTED: AtomicI32 = AtomicI32::new(0);

#[cfg(unix)]
extern "C" fn on_signal(sig: libc::c_int) {
    if REQUESTED.swap(sig, Ordering::SeqCst) != 0 {
        // SAFETY: _exit is async-signal-safe.
        unsafe { libc::_exit(128 + sig) };
    }
}

/// Installs the handler for SIGINT and SIGTERM (again is harmless); the
/// commands that check [`check`] at every step call it, the others keep the
/// default.
pub fn install() {
    #[cfg(unix)]
    // SAFETY: the handler only touches an atomic and calls _exit.
    unsafe {
        for sig in [libc::SIGINT, libc::SIGTERM] {
            libc::signal(sig, on_signal as *const () as libc::sighandler_t);
        }
    }
}

/// Whether a stop was asked for.
pub fn requested() -> bool {
    REQUESTED.load(Ordering::SeqCst) != 0
}

/// The shell's exit code for the signal that asked (130 for Ctrl-C, 143
/// for SIGTERM).
pub fn exit_code() -> i32 {
    match REQUESTED.load(Ordering::SeqCst) {
        0 => 130,
        sig => 128 + sig,
    }
}

/// The signal that asked, as a user knows it.
pub fn name() -> &'static str {
    #[cfg(unix)]
    if REQUESTED.load(Ordering::SeqCst) == libc::SIGTERM {
        return "SIGTERM";
    }
    "Ctrl-C"
}

/// [`Error::Interrupted`] once a stop was asked for.
pub fn check() -> Result<()> {
    if requested() {
        Err(Error::Interrupted)
    } else {
        Ok(())
    }
}
