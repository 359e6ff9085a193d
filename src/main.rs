//! The `softsub` binary: parses the command line and turns [`softsub::cli::run`]'s result
//! into an exit code, printing the whole error chain.

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = softsub::cli::Cli::parse();
    match softsub::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            for cause in e.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            std::process::ExitCode::FAILURE
        }
    }
}
