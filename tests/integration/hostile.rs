//! Hostile inputs: one test (or more) per reproducer under `shared/rel/`, grouped by the
//! path it attacks. Each runs the real `softsub` binary on a scratch folder.

use crate::common;
mod export;
mod limits;
mod resume;
mod shared;
mod wedge;
