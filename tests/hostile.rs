//! Hostile inputs: one test (or more) per reproducer under `shared/rel/`, grouped by the
//! path it attacks. Each runs the real `softsub` binary on a scratch folder.

#[path = "common/mod.rs"]
mod common;
#[path = "hostile/export.rs"]
mod export;
#[path = "hostile/limits.rs"]
mod limits;
#[path = "hostile/resume.rs"]
mod resume;
#[path = "hostile/shared.rs"]
mod shared;
#[path = "hostile/wedge.rs"]
mod wedge;
