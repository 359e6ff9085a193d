//! The model every backend shares: the sampled force functions and per-entity-pair
//! rules ([`forces`]), the periodic hashed grid and its counting sort ([`grid`]), the
//! container's walls ([`walls`]) and the floating-point abstraction the CPU path is
//! generic over ([`real`]).

pub mod forces;
pub mod grid;
pub mod real;
pub mod walls;
