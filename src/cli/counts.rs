//! Argument parsers for counts, shared by the subcommands' clap structs (a leaf, so
//! that `cli::render` and `cli::view` use it without importing `cli`).
//!
//! Entry point: [`positive_count`].

/// A count that must be at least 1 (`--substeps` of every command, `render --every`,
/// `--cpus`, `--frames-per-task`): a whole number from 1 to 4,294,967,295.
pub fn positive_count(s: &str) -> Result<u32, String> {
    match s.trim().parse::<u64>() {
        Ok(0) => Err("must be at least 1 (0 would never advance)".into()),
        Ok(n) => u32::try_from(n).map_err(|_| format!("{n} is larger than 4294967295")),
        Err(_) => Err(format!("`{s}` is not a whole number (a count from 1 up)")),
    }
}
