//! The `softsub` binary: parses the command line and turns [`softsub::cli::run`]'s result
//! into an exit code, printing the whole error chain.

use clap::Parser;

/// glibc's `M_MMAP_THRESHOLD` (`malloc.h`).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const M_MMAP_THRESHOLD: std::os::raw::c_int = -3;

#[cfg(all(target_os = "linux", target_env = "gnu"))]
unsafe extern "C" {
    fn mallopt(param: std::os::raw::c_int, value: std::os::raw::c_int) -> std::os::raw::c_int;
}

/// Large arrays (over 1 MiB: particle state, snapshots, frames) always get their own
/// mapping, so freeing one returns its memory to the system at once. glibc otherwise
/// raises its threshold after the first such free and serves later ones from the heap,
/// which keeps freed scratch resident and adds a frame's worth to a run's peak.
fn tune_allocator() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets an allocator parameter; called before any thread starts.
    unsafe {
        mallopt(M_MMAP_THRESHOLD, 1 << 20);
    }
}

fn main() -> std::process::ExitCode {
    tune_allocator();
    softsub::cli::process::prepare_environment();
    softsub::cli::process::install_output_failure_hook();
    let cli = softsub::cli::Cli::parse();
    match softsub::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            if let Some(code) = softsub::cli::interrupt::exit_code_of(&e) {
                return std::process::ExitCode::from(code);
            }
            eprintln!("{}", softsub::cli::error_report(&e));
            std::process::ExitCode::FAILURE
        }
    }
}
