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

/// Places a box scan ([`any_in_boxes`]) tests at once before it asks them one by one.
pub const SCAN_BLOCK: usize = 256;

/// Whether a place of `block` (length) lies in one of `boxes` (lower and upper corners,
/// length, both included), compared in `f64`: every place compared, without branches,
/// so that it vectorises. The sinks' scan and the emitters' neighbour gathering test
/// [`SCAN_BLOCK`] places at a time so, then ask only the blocks it finds.
pub fn any_in_boxes<T: real::Real>(boxes: &[[[f64; 3]; 2]], block: &[[T; 3]]) -> bool {
    boxes.iter().any(|[lo, hi]| {
        block.iter().fold(false, |a, x| {
            let (x0, x1, x2) = (x[0].f64(), x[1].f64(), x[2].f64());
            a | ((x0 >= lo[0])
                & (x0 <= hi[0])
                & (x1 >= lo[1])
                & (x1 <= hi[1])
                & (x2 >= lo[2])
                & (x2 <= hi[2]))
        })
    })
}

pub mod emit;
pub mod fields;
pub mod forces;
pub mod grid;
pub mod real;
pub mod removal;
pub mod walls;
