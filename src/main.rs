//! The `evomotion` binary: parses the command line and dispatches to `evomotion::cli`.
fn main() -> std::process::ExitCode {
    let cli = evomotion::cli::Cli::parse_args();
    match evomotion::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // each cause once, outermost first
            let chain = evomotion::telemetry::error_chain(&*e);
            // not eprintln!, which panics (exit 101, no message) when stderr cannot be written
            evomotion::telemetry::eprintln_lossy(&format!("error: {chain}"));
            std::process::ExitCode::FAILURE
        }
    }
}
