//! The `vitped` command line: a program over the library. Its modules
//! (`cli/`) are this binary's alone; the library exports no clap type and
//! never imports them.

use clap::Parser;

mod cli;

fn main() {
    // `vitped ... | head` should end quietly, as other command-line tools do,
    // not panic on a closed stdout.
    #[cfg(unix)]
    // SAFETY: restores the default disposition of one signal before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    quiet_headless_mesa();
    let cli = cli::Cli::parse();
    if let Err(e) = cli::run(cli) {
        eprintln!("error: {}", cli::flags::in_flags(&e.to_string()));
        // 130 (143): the shell's code for a command ended by Ctrl-C (SIGTERM).
        let code = if matches!(e, vitped::Error::Interrupted) {
            cli::interrupt::exit_code()
        } else {
            1
        };
        std::process::exit(code);
    }
}

/// Mesa's device-select Vulkan layer asks Wayland for a display and prints
/// "XDG_RUNTIME_DIR is invalid" on headless machines; vitped orders the
/// adapters itself, so the layer has nothing to add. Set here, at the edge,
/// before any thread starts: the library reads and writes no environment.
fn quiet_headless_mesa() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_none()
        && std::env::var_os("NODEVICE_SELECT").is_none()
    {
        // SAFETY: no other thread exists yet.
        unsafe { std::env::set_var("NODEVICE_SELECT", "1") };
    }
}
