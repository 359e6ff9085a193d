//! The model every backend shares: the sampled force functions and per-entity-pair
//! rules ([`forces`]), the periodic hashed grid and its counting sort ([`grid`]), the
//! container's walls ([`walls`]), the floating-point abstraction the CPU path is
//! generic over ([`real`]), and pouring (issue 26): emitters ([`emit`]), sinks and
//! lifespans ([`removal`]) and outside force fields ([`fields`]), each a rule every
//! backend follows, in its own file.

/// Whether distance (or squared distance) `r` lies at or beyond the cut-off `cutoff`,
/// NaN included: a NaN distance counts as beyond, so that a non-finite position adds no
/// force instead of a NaN one. The one form of the cut-off test every pass uses.
#[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN-safe: `!(r < c)` is true for NaN, `r >= c` is not
#[inline(always)]
pub fn beyond_cutoff<T: PartialOrd>(r: T, cutoff: T) -> bool {
    !(r < cutoff)
}

pub mod emit;
pub mod fields;
pub mod forces;
pub mod grid;
pub mod real;
pub mod removal;
pub mod walls;
