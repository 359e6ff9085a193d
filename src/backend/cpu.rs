//! The CPU backend: the reference path, parallel with rayon, `f32` or `f64`.
//!
//! Entry point: [`CpuSolver`] (implements [`Solver`]); [`CpuSolver::substep`] is the whole
//! substep, top to bottom:
//!
//! 1. **neighbours** — through the Verlet list ([`crate::backend::verlet`], the default):
//!    reused while no particle it holds has moved half the skin since its build; a
//!    rebuild sorts the state by the list's grid ([`crate::model::grid`]'s passes; the
//!    GPU runs the same four; the state stays in that order while the list lives), then
//!    lists the pairs. A dynamic body fast enough to end the list's life within
//!    `MOVER_LIFE` substeps (a mover, judged at each build) is left out of the list:
//!    its particles' pairs with the listed particles are searched every substep in the
//!    list grid's buckets (`solver/force_pass.rs`), so a thrown body no longer rebuilds the
//!    list for every particle; so are, without dynamic bodies, the fast fluid particles
//!    (a stream's; at most 128, the fastest, where that costs less than the builds they
//!    would force; [`CpuSolver::set_fast_unlisted`]), placed after the sorted ones at
//!    the build and searched every substep as the births since it are. Without the list ([`CpuSolver::set_listed`]) every
//!    substep sorts and searches the 27 cells around each particle;
//! 2. **forces** — each pair is evaluated once and applied to both
//!    ([`PairMode::PairOnce`]), or every particle sums the forces of its neighbours
//!    ([`PairMode::Gather`]); [`pair_force`] is the formula, `pair.rs` the scalar pass
//!    (the reference). In `f32` with sampled tables, at a vector SIMD level
//!    ([`crate::simd`]: AVX-512, AVX2 or NEON, the best the machine has unless
//!    `SOFTSUB_SIMD` forces a lower one; [`CpuSolver::set_level`]), the listed pass runs
//!    the vector kernels written once for every level (each pair's force bit for bit the
//!    scalar one): pair-once over cluster pairs ([`cluster`]: up to four sorted
//!    neighbours of one entity a cluster, a cluster pair's 16 pairs in one to four
//!    vectors with the rule of its two entities, the list built as clusters and their
//!    partners; [`clusters_apply`]; any number of entities), gather over a particle's
//!    listed candidates, a vector at a time (`vector.rs`; one entity);
//! 3. **integrate** — `a = F / m + g`, explicit or semi-implicit Euler, then the walls
//!    ([`integrate_particle`], `motion.rs`; the phase `solver/integrate.rs`), for fluid particles; object particles
//!    move with their bodies. In `f32` at a vector level it runs a vector of particles
//!    at a time (`vector.rs`, bit for bit the scalar pass).
//!
//! With dynamic rigid bodies ([`World::has_dynamic_bodies`]), [`crate::backend::rigid_pass`] adds:
//! before the forces, each body's particles are placed from its transform (their motion
//! counts in the list's rebuild test like any particle's); after the integration, the
//! forces on each body's particles become the body's force and torque, the bodies
//! integrate, then collide with each other (candidates from a grid of the body particles
//! alone, or the world's sort without the list) and with the walls. Those passes visit
//! only the bodies' places ([`RigidPass::refresh_slots`] after every reordering). A scene
//! without dynamic bodies runs none of this.
//!
//! State is kept in sorted order as structure of arrays; `id` maps a sorted place back to
//! the particle's scene order, so outputs never change order.
//!
//! The files import in one direction, each only from the layers below it (checked by
//! `tests/integration/module_graph.rs`, down to single files):
//!
//! | layer | files | what |
//! |---|---|---|
//! | 0 | `types.rs` | the 3-vector type, the shared constants ([`MOVER_LIFE`]) |
//! | 1 | `motion.rs`, `pair.rs`, `pour_state.rs` | the per-particle integration and the walls ([`integrate_particle`]); the pair force ([`pair_force`]) and the scalar force passes; what the pouring passes carry |
//! | 2 | `vector.rs` | the vector kernels (gather rows, integration), over [`crate::simd::Lanes`] |
//! | 3 | [`cluster`] | the cluster-pair list and its force pass |
//! | 4 | `solver.rs` | [`CpuSolver`]: state, construction, sort, snapshots, [`Solver`] |
//! | 5 | `solver/force_pass.rs`, `solver/pour.rs`, `solver/integrate.rs` | the substep's phases, `impl CpuSolver` blocks |
//! | 6 | this file | the module's declarations and re-exports |

#[cfg(doc)]
use crate::backend::rigid_pass::RigidPass;
#[cfg(doc)]
use crate::backend::solver::{PairMode, Solver};
#[cfg(doc)]
use crate::world::World;

pub mod cluster;
mod motion;
mod pair;
pub(crate) mod pour_state;
mod solver;
mod types;
mod vector;

pub use motion::{WallsT, apply_walls, integrate_particle};
pub use pair::pair_force;
pub use solver::{CpuSolver, clusters_apply};
pub use types::MOVER_LIFE;
