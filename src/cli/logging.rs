//! Logging that a progress bar does not break: `log` records go through
//! `indicatif-log-bridge`, which suspends the bars while a line prints.
//!
//! Entry point: [`init`] (once, from the CLI), returning the [`MultiProgress`] that
//! every progress bar must be added to.

use indicatif::MultiProgress;

/// Verbosity from `-q` / `-v` flags: `quiet` shows softsub's warnings and errors (a
/// warning is worth its line: a mesh that did not load, a format left out) and the
/// graphics stack's errors, each `-v` one level more than the default `info`.
pub fn init(quiet: bool, verbose: u8) -> MultiProgress {
    let level = if quiet {
        log::LevelFilter::Warn
    } else {
        match verbose {
            0 => log::LevelFilter::Info,
            1 => log::LevelFilter::Debug,
            _ => log::LevelFilter::Trace,
        }
    };
    let stack = if quiet {
        log::LevelFilter::Error
    } else {
        log::LevelFilter::Warn
    };
    let logger = env_logger::Builder::new()
        .filter_level(level)
        .filter_module("wgpu_core", stack)
        .filter_module("wgpu_hal", stack)
        .filter_module("naga", stack)
        .format_timestamp(None)
        .format_target(false)
        .parse_env("SOFTSUB_LOG")
        .build();
    let multi = MultiProgress::new();
    // A second init (tests calling the CLI twice) keeps the first logger.
    if indicatif_log_bridge::LogWrapper::new(multi.clone(), logger)
        .try_init()
        .is_ok()
    {
        log::set_max_level(level);
    }
    multi
}
