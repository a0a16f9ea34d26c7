use clap::Parser;

fn main() {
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
