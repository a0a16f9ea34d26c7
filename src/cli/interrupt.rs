//! Ctrl-C, SIGTERM and SIGHUP as requests: the first asks the running
//! command to stop at its next frame (so it can stop its children and close
//! every output whole); a second one ends the process at once, saying what
//! was not written. A reader of standard output that has gone (`--out -`
//! into `head`) ends the run the same way, quietly.

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

/// The signal that asked, 0 for none.
static REQUESTED: AtomicI32 = AtomicI32::new(0);
/// Standard output's reader has gone.
static STDOUT_CLOSED: AtomicBool = AtomicBool::new(false);

/// Said by a second signal: the rows of every finished frame are on disk
/// already, but not what is written at the end.
const AT_ONCE: &[u8] = b"\nvitped: stopped at once by a second signal: not written are summary.*, \
run.json and the frame in progress (every earlier frame's rows are whole on disk); a --video-out \
is left as its hidden .partial file\n";

#[cfg(unix)]
extern "C" fn on_signal(sig: libc::c_int) {
    if REQUESTED.swap(sig, Ordering::SeqCst) != 0 {
        // SAFETY: write and _exit are async-signal-safe.
        unsafe {
            libc::write(2, AT_ONCE.as_ptr().cast(), AT_ONCE.len());
            libc::_exit(128 + sig);
        }
    }
}

/// Installs the handler for SIGINT, SIGTERM and SIGHUP (again is
/// harmless), and turns SIGPIPE and SIGXFSZ into write errors (a gone
/// reader, a file past `ulimit -f`) that the run reports; the commands
/// that check [`requested`] at every step call it, the others
/// keep the defaults.
pub fn install() {
    #[cfg(unix)]
    // SAFETY: the handler only touches an atomic, writes and calls _exit.
    unsafe {
        for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
            libc::signal(sig, on_signal as *const () as libc::sighandler_t);
        }
        libc::signal(libc::SIGPIPE, libc::SIG_IGN);
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
}

/// Standard output's reader has gone: the run ends quietly.
pub fn stdout_closed() {
    STDOUT_CLOSED.store(true, Ordering::SeqCst);
}

/// Whether a stop was asked for (a signal, or standard output closed).
pub fn requested() -> bool {
    REQUESTED.load(Ordering::SeqCst) != 0 || STDOUT_CLOSED.load(Ordering::SeqCst)
}

/// Whether the stop came from a signal (not a closed standard output).
pub fn signalled() -> bool {
    REQUESTED.load(Ordering::SeqCst) != 0
}

/// The shell's exit code for the signal that asked (130 for Ctrl-C, 143
/// for SIGTERM, 129 for SIGHUP).
pub fn exit_code() -> i32 {
    match REQUESTED.load(Ordering::SeqCst) {
        0 => 130,
        sig => 128 + sig,
    }
}

/// What asked, as a user knows it.
pub fn name() -> &'static str {
    #[cfg(unix)]
    match REQUESTED.load(Ordering::SeqCst) {
        libc::SIGTERM => return "SIGTERM",
        libc::SIGHUP => return "SIGHUP",
        0 if STDOUT_CLOSED.load(Ordering::SeqCst) => return "standard output closed",
        _ => {}
    }
    "Ctrl-C"
}
