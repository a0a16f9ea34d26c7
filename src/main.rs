use clap::Parser;

fn main() {
    // Mesa's device-select Vulkan layer asks Wayland for a display and prints
    // "XDG_RUNTIME_DIR is invalid" on headless machines; vitped orders the
    // adapters itself, so the layer has nothing to add. Set before any thread starts.
    if std::env::var_os("XDG_RUNTIME_DIR").is_none()
        && std::env::var_os("NODEVICE_SELECT").is_none()
    {
        std::env::set_var("NODEVICE_SELECT", "1");
    }
    // `vitped ... | head` should end quietly, as other command-line tools do,
    // not panic on a closed stdout.
    #[cfg(unix)]
    // SAFETY: restores the default disposition of one signal before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = vitped::cli::Cli::parse();
    if let Err(e) = vitped::cli::run(cli) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
