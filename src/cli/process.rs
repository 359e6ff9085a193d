//! Process-wide setup `main` does before anything else runs: a private runtime folder for
//! the GPU driver and quiet endings when standard output or error cannot be written.
//!
//! Entry points: [`prepare_environment`] (call first, while the process has one thread),
//! [`install_output_failure_hook`].
//!
//! - Mesa's Vulkan drivers (lavapipe included) print `error: XDG_RUNTIME_DIR is invalid
//!   or not set in the environment.` when the variable is missing (a plain ssh or
//!   container shell), though nothing fails. [`prepare_environment`] then points it at a
//!   private folder, `<temp>/softsub-runtime-<uid>` (mode 0700, created if needed, used
//!   only if it is ours and private), so the driver finds one and stays quiet.
//! - `softsub check … | head -1` closes the pipe; `> /dev/full` fails every write. Rust's
//!   `println!` panics then (exit 101). The hook turns those panics into a quiet exit:
//!   a broken pipe ends with 141 (128 + SIGPIPE, what a shell reports for a C tool killed
//!   by the signal) and no message; any other failure (disk full) with 1 and one line on
//!   standard error (if that still works).

use std::io::Write;

/// Sets `XDG_RUNTIME_DIR` to a private folder when it is unset or not a folder (module
/// docs). Call at the very start of `main`, before any thread exists (the environment
/// is process-wide).
pub fn prepare_environment() {
    #[cfg(unix)]
    {
        let usable = std::env::var_os("XDG_RUNTIME_DIR")
            .map(std::path::PathBuf::from)
            .is_some_and(|p| p.is_absolute() && p.is_dir());
        if usable {
            return;
        }
        if let Some(dir) = private_runtime_dir() {
            // SAFETY: called first thing in `main`, while the process has one thread,
            // so nothing reads the environment concurrently.
            unsafe { std::env::set_var("XDG_RUNTIME_DIR", dir) };
        }
    }
}

#[cfg(unix)]
fn private_runtime_dir() -> Option<std::path::PathBuf> {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
    // SAFETY: getuid has no preconditions and cannot fail.
    let uid = unsafe { libc::getuid() };
    let dir = std::env::temp_dir().join(format!("softsub-runtime-{uid}"));
    let _ = std::fs::DirBuilder::new().mode(0o700).create(&dir);
    let meta = std::fs::symlink_metadata(&dir).ok()?;
    let private = meta.is_dir() && meta.uid() == uid && meta.permissions().mode() & 0o077 == 0;
    private.then_some(dir)
}

/// Turns the panic of `println!`/`eprintln!` on a closed or full stream into a quiet exit
/// (module docs); every other panic keeps the default report.
pub fn install_output_failure_hook() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let message = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| info.payload().downcast_ref::<&str>().copied())
            .unwrap_or("");
        if let Some(rest) = message
            .strip_prefix("failed printing to stdout: ")
            .or_else(|| message.strip_prefix("failed printing to stderr: "))
        {
            let broken = rest.contains("Broken pipe") || rest.contains("os error 32");
            if broken {
                std::process::exit(141);
            }
            let _ = writeln!(std::io::stderr(), "error: {message}");
            std::process::exit(1);
        }
        default(info);
    }));
}
