//! The GPU kernels, one pair `kernels/x.rs` + `shaders/x.wgsl` each, in pass order:
//! [`bodies`] (place the dynamic bodies' particles; sum the forces per body), [`hash`]
//! (key and atomic count per particle), [`prefix_sum`] (exclusive scan of the bucket
//! counts), [`scatter`] (into bucket order), [`neighbours`] (the Verlet list: check,
//! decide, settle, copy back, build), [`forces`] (from the list, or over the 27 cells),
//! [`fields`] (the scene's `<Field>`s, issue 26), [`integrate`] (Euler and the walls);
//! a pouring substep's start (issue 26): [`candidates`] (the particles the CPU decides
//! on, gathered) and [`compact`] (removal, survivors in their order).
//!
//! Each file declares its shader ([`Shader`], `SHADER`) and owns its pipelines, built
//! with [`super::kernel`] ([`super::kernel::PerElement`] per entry point); it names
//! the layers below (context, buffers, layout), never the passes or the solver above.
//! The conformance tests (`tests/integration/gpu_conformance.rs`, `tests/integration/gpu_bodies.rs`) run each
//! alone against its CPU twin.

use super::kernel::Shader;

pub mod bodies;
pub mod candidates;
pub mod compact;
pub mod fields;
pub mod forces;
pub mod hash;
pub mod integrate;
pub mod neighbours;
pub mod prefix_sum;
pub mod scatter;

/// Every kernel's shader, in pass order.
pub const ALL_SHADERS: [&Shader; 10] = [
    &bodies::SHADER,
    &hash::SHADER,
    &prefix_sum::SHADER,
    &scatter::SHADER,
    &neighbours::SHADER,
    &forces::SHADER,
    &fields::SHADER,
    &integrate::SHADER,
    &candidates::SHADER,
    &compact::SHADER,
];
