//! The `evomotion` binary: parses the command line and dispatches to `evomotion::cli`.
use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = evomotion::cli::Cli::parse();
    match evomotion::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
