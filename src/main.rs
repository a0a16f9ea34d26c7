use clap::Parser;

fn main() {
    let cli = vitped::cli::Cli::parse();
    if let Err(e) = vitped::cli::run(cli) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
