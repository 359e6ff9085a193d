//! SIGINT and SIGTERM during `softsub run`: the first asks the run to stop after the
//! frame in hand (every queued file written, the state saved, the resume command
//! printed, or, for a backend that cannot save its solver state, the command that runs
//! it again); a second one ends the process at once. The handlers are installed before
//! the run touches its folder, so a signal never cuts the clearing of old frames short.
//!
//! Entry points: [`install`] (before the run starts), [`Interrupted`] (the error `run`
//! returns after such a stop), [`resume_command`] and [`rerun_command`], [`exit_code_of`] (`main`'s exit code for it: 130 for
//! SIGINT, 143 for SIGTERM, 128 + the signal as shells report).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// The flags the handlers set.
#[derive(Debug, Clone)]
pub struct Signals {
    /// Set by the first SIGINT or SIGTERM.
    pub stop: Arc<AtomicBool>,
    /// The number of the last signal received (0: none).
    pub which: Arc<AtomicUsize>,
}

impl Signals {
    /// The signal received, if any.
    pub fn received(&self) -> Option<i32> {
        match self.which.load(Ordering::SeqCst) {
            0 => None,
            n => i32::try_from(n).ok(),
        }
    }
}

/// Registers the handlers: the first SIGINT/SIGTERM sets [`Signals::stop`], a second
/// one (of either) exits at once with 128 + its number.
pub fn install() -> std::io::Result<Signals> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let stop = Arc::new(AtomicBool::new(false));
    let which = Arc::new(AtomicUsize::new(0));
    for sig in [SIGINT, SIGTERM] {
        // Order matters: the shutdown is checked before the flag is set, so it fires
        // only on the second signal.
        signal_hook::flag::register_conditional_shutdown(sig, 128 + sig, Arc::clone(&stop))?;
        signal_hook::flag::register_usize(sig, Arc::clone(&which), sig as usize)?;
        signal_hook::flag::register(sig, Arc::clone(&stop))?;
    }
    Ok(Signals { stop, which })
}

/// A run stopped by a signal after `last_frame` (its files and the state written).
#[derive(Debug, thiserror::Error)]
#[error("interrupted by {} after frame {last_frame}", signal_name(*.signal))]
pub struct Interrupted {
    pub signal: i32,
    pub last_frame: u32,
}

/// `SIGINT`, `SIGTERM` or `signal N`.
pub fn signal_name(signal: i32) -> String {
    match signal {
        signal_hook::consts::SIGINT => "SIGINT".into(),
        signal_hook::consts::SIGTERM => "SIGTERM".into(),
        n => format!("signal {n}"),
    }
}

/// The exit code for an [`Interrupted`] error: 128 + the signal (130 SIGINT, 143 SIGTERM).
pub fn exit_code_of(e: &anyhow::Error) -> Option<u8> {
    e.downcast_ref::<Interrupted>()
        .and_then(|i| u8::try_from(128 + i.signal).ok())
}

/// The command line that resumes this run: this one, without `--overwrite`, with
/// `--resume`, quoted for a POSIX shell.
pub fn resume_command() -> String {
    command_with(std::env::args(), Some("--resume"))
}

/// The command line that runs this one again from frame 0 over its frames (a run that
/// cannot be resumed): this one without `--overwrite` and `--resume` (the same scene and
/// settings replace their own frames), quoted for a POSIX shell.
pub fn rerun_command() -> String {
    command_with(std::env::args(), None)
}

/// `args` without `--overwrite` and `--resume`, with `extra` at the end, quoted.
fn command_with(args: impl Iterator<Item = String>, extra: Option<&str>) -> String {
    let mut args: Vec<String> = args
        .filter(|a| a != "--overwrite" && a != "--resume")
        .collect();
    args.extend(extra.map(String::from));
    args.iter()
        .map(|a| crate::farm::slurm::shell_quote(a))
        .collect::<Vec<_>>()
        .join(" ")
}
