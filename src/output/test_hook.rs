//! A test-only hook: `SOFTSUB_TEST_KILL_AT=<point>:<n>` makes the process kill itself
//! (`SIGKILL`, as `kill -9` would) at the `n`-th time it reaches `point`, so tests can
//! leave exactly the folder a hard stop at that moment leaves, without timing luck;
//! `<point>:<n>:TERM` sends it a `SIGTERM` there instead (as a user's `kill` would) and
//! goes on. Not for users: unset, it costs one environment lookup per process.
//!
//! Points: `renamed` (an output file was renamed into place:
//! [`super::writer`]), `removed` (an old frame file was removed: [`super::clean`]).
//!
//! Entry point: [`reached`].

use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};

/// The environment variable (test-only).
pub const ENV: &str = "SOFTSUB_TEST_KILL_AT";

/// The point, the count and whether to send SIGTERM (not SIGKILL) the variable names,
/// if it is set and well-formed.
fn target() -> Option<&'static (String, u64, bool)> {
    static TARGET: OnceLock<Option<(String, u64, bool)>> = OnceLock::new();
    TARGET
        .get_or_init(|| {
            let v = std::env::var(ENV).ok()?;
            let mut parts = v.split(':');
            let point = parts.next()?.to_string();
            let n = parts.next()?.parse().ok()?;
            let term = match parts.next() {
                None => false,
                Some("TERM") => true,
                Some(_) => return None,
            };
            Some((point, n, term))
        })
        .as_ref()
}

/// Counts one arrival at `point`; kills (or signals) the process at the count the
/// variable names.
pub fn reached(point: &str) {
    static COUNT: AtomicU64 = AtomicU64::new(0);
    let Some((p, n, term)) = target() else {
        return;
    };
    if p == point && COUNT.fetch_add(1, Ordering::SeqCst) + 1 == *n {
        #[cfg(unix)]
        {
            let signal = if *term { libc::SIGTERM } else { libc::SIGKILL };
            // SAFETY: signalling this process.
            unsafe {
                libc::kill(libc::getpid(), signal);
            }
            if *term {
                return;
            }
        }
        std::process::abort();
    }
}
