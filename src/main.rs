//! The `softsub` binary: parses the command line and turns [`softsub::cli::run`]'s result
//! into an exit code, printing the whole error chain.

use clap::Parser;

fn main() -> std::process::ExitCode {
    softsub::cli::process::prepare_environment();
    softsub::cli::process::install_output_failure_hook();
    let cli = softsub::cli::Cli::parse();
    match softsub::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            if let Some(code) = softsub::cli::interrupt::exit_code_of(&e) {
                return std::process::ExitCode::from(code);
            }
            eprintln!("error: {e}");
            for cause in e.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            std::process::ExitCode::FAILURE
        }
    }
}
