//! The bottom of the GPU backend (it names no other file of it): the `#[repr(C)]` Pod
//! structs uploaded to the GPU, mirrored field for field in the WGSL shaders
//! (`shaders/*.wgsl`), the workgroup size and the dispatch arithmetic. Every field is
//! 4 bytes; vectors are `[f32; 4]` so that WGSL's 16-byte alignment of `vec4<f32>`
//! needs no implicit padding, and the padding that exists is written out as `_pad`
//! fields.
//!
//! The structs more than one kernel reads ([`SimParams`], [`ListParams`]) are declared
//! once in WGSL too, in the shared prelude `shaders/common.wgsl`, with
//! [`crate::model::forces::PairRule`] and [`crate::model::forces::TableRef`] (uploaded
//! as they are); the grid's [`crate::model::grid::GridParams`] is not uploaded:
//! [`SimParams`] carries its fields; [`PourParams`] is shared too. A struct one kernel reads lives with it
//! ([`ScanParams`] here, the body structs in [`super::kernels::bodies`]).
//! `tests/integration/gpu_layout.rs` checks every one of these against the size and offsets naga
//! gives its WGSL twin.

use crate::world::World;
use bytemuck::{Pod, Zeroable};

/// Threads per workgroup of every kernel (the WebGPU default limit, 256). The shaders
/// get it as the generated `const WORKGROUP_SIZE` ([`super::kernel::constants_header`]).
pub const WORKGROUP_SIZE: u32 = 256;

/// Parameters of one simulation, shared by the particle kernels. Mirrored in WGSL as
/// `SimParams` (`shaders/common.wgsl`), 112 bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct SimParams {
    /// Number of particles.
    pub n: u32,
    /// Number of entities `E` (the rules are `E × E`).
    pub entity_count: u32,
    /// Hash buckets (a power of two).
    pub bucket_count: u32,
    /// The periodic hash: see [`crate::model::grid::GridParams`].
    pub mask_x: u32,
    pub mask_y: u32,
    pub mask_z: u32,
    pub shift_y: u32,
    pub shift_z: u32,
    /// Cell side (length).
    pub cell_size: f32,
    /// `1 / cell_size`.
    pub inv_cell: f32,
    /// Substep (time).
    pub dt: f32,
    /// Largest cut-off squared (length²).
    pub max_cutoff2: f32,
    /// Gravity (length/time²), `w` unused.
    pub gravity: [f32; 4],
    /// Lower corner of the container (length), `w` unused.
    pub wall_min: [f32; 4],
    /// Upper corner of the container (length), `w` unused.
    pub wall_max: [f32; 4],
    /// Restitution of the walls.
    pub normal_attenuation: f32,
    /// Tangential velocity scale at the walls.
    pub tangent_attenuation: f32,
    pub _pad0: u32,
    pub _pad1: u32,
}

/// The Verlet list's settings ([`super::kernels::neighbours`]). Mirrored in WGSL as
/// `ListParams` (`shaders/common.wgsl`: `neighbours.wgsl` and `forces.wgsl` read it),
/// 16 bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct ListParams {
    /// Number of particles.
    pub n: u32,
    /// Slots per particle (`list[s * n + i]`, `s < slots`).
    pub slots: u32,
    /// The rebuild distance squared (length²): `(REBUILD_MARGIN · skin / 2)²`.
    pub rebuild2: f32,
    /// The list's radius squared (length²): `(cut-off + skin)²`.
    pub radius2: f32,
}

/// The [`SimParams`] of a world.
pub fn sim_params(world: &World) -> SimParams {
    let g = world.grid;
    let w4 = |a: [f64; 3]| [a[0] as f32, a[1] as f32, a[2] as f32, 0.0];
    let (wmin, wmax, na, ta) = match &world.walls {
        Some(w) => (
            w4(w.min),
            w4(w.max),
            w.normal_attenuation as f32,
            w.tangent_attenuation as f32,
        ),
        None => ([0.0; 4], [0.0; 4], 1.0, 1.0),
    };
    SimParams {
        n: world.particle_count() as u32,
        entity_count: world.rules.entity_count,
        bucket_count: g.bucket_count,
        mask_x: g.mask_x,
        mask_y: g.mask_y,
        mask_z: g.mask_z,
        shift_y: g.shift_y,
        shift_z: g.shift_z,
        cell_size: g.cell_size(),
        inv_cell: g.inv_cell(),
        dt: world.dt as f32,
        max_cutoff2: (world.rules.max_cutoff * world.rules.max_cutoff) as f32,
        gravity: w4(world.gravity),
        wall_min: wmin,
        wall_max: wmax,
        normal_attenuation: na,
        tangent_attenuation: ta,
        _pad0: 0,
        _pad1: 0,
    }
}

/// Particles the GPU's buffers of `world` hold: its own, or for a scene whose count
/// changes (emitters, sinks, lifespans; issue 26) the peak over the scene's frames that
/// `softsub check` prints ([`World::peak_particle_count`]: the emitters' births, capped by
/// `MaxParticles`). The live count is `SimParams::n`, at most this.
pub fn capacity(world: &World) -> usize {
    let n = world.particle_count();
    if world.scene.pours() {
        n.max(world.peak_particle_count(world.scene.frames))
    } else {
        n
    }
}

/// Pads `[x, y, z]` to `[x, y, z, 0]` (the GPU's `vec4<f32>`).
pub fn to_vec4(v: &[[f32; 3]]) -> Vec<[f32; 4]> {
    v.iter().map(|a| [a[0], a[1], a[2], 0.0]).collect()
}

/// Parameters of one level of the prefix sum. Mirrored in WGSL as `ScanParams`
/// (`shaders/prefix_sum.wgsl`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct ScanParams {
    /// Elements in this level.
    pub n: u32,
    pub _pad0: u32,
    pub _pad1: u32,
    pub _pad2: u32,
}

/// Parameters of a pouring substep's device passes (`shaders/compact.wgsl`,
/// `shaders/candidates.wgsl`; issue 26). Mirrored in WGSL as `PourParams`
/// (`shaders/common.wgsl`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct PourParams {
    /// Elements the flags and their scan cover (the buffers' capacity, at least the
    /// live count, [`SimParams::n`]).
    pub len: u32,
    /// Entries of the sorted list the pass searches (compaction: the dropped indices;
    /// candidates: this substep's lifespan deaths, by id).
    pub list: u32,
    /// Regions of the candidates' pass ([`PourRegion`]).
    pub regions: u32,
    pub _pad0: u32,
}

/// One region of the candidates' pass (`shaders/candidates.wgsl`): a particle in it is
/// read back for the CPU to decide. Mirrored in WGSL as `PourRegion`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct PourRegion {
    /// Box (`kind` 0): the lower corner (length); half-space (`kind` 1): the normal in
    /// `xyz`, `w` = `normal · position` (length).
    pub a: [f32; 4],
    /// Box: the upper corner (length); half-space: `x` = `Σ |normal_k · position_k|`
    /// (length), the scale of its rounding margin.
    pub b: [f32; 4],
    /// 0: box (boundary included), 1: half-space `normal · x − w < margin`.
    pub kind: u32,
    /// 1: only particles of entities a sink acts on; 0: every particle.
    pub sinks: u32,
    pub _pad0: u32,
    pub _pad1: u32,
}

/// One particle the candidates' pass read back (`shaders/candidates.wgsl`):
/// mirrored in WGSL as `PourCandidate`, 32 bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct PourCandidate {
    /// Position (length), `w` as the state holds it.
    pub pos: [f32; 4],
    /// Its place in the state (the live order).
    pub index: u32,
    pub ent: u32,
    pub id: u32,
    pub _pad0: u32,
}

/// A dispatch of `groups` workgroups, split into `(x, y)` so neither exceeds
/// `max_per_dim`; shaders rebuild the linear index as `y * x_count + x`.
pub fn dispatch_size(groups: u32, max_per_dim: u32) -> (u32, u32) {
    let groups = groups.max(1);
    let max = max_per_dim.max(1);
    if groups <= max {
        (groups, 1)
    } else {
        let y = groups.div_ceil(max);
        (groups.div_ceil(y), y)
    }
}

/// Workgroups covering `n` items, one per thread.
pub fn groups_for(n: u32) -> u32 {
    n.div_ceil(WORKGROUP_SIZE).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_have_no_implicit_padding() {
        assert_eq!(std::mem::size_of::<SimParams>(), 112);
        assert_eq!(std::mem::size_of::<ScanParams>(), 16);
        assert_eq!(std::mem::size_of::<ListParams>(), 16);
        assert_eq!(std::mem::size_of::<crate::model::forces::PairRule>(), 32);
        assert_eq!(std::mem::size_of::<crate::model::grid::GridParams>(), 32);
    }

    #[test]
    fn dispatch_split() {
        assert_eq!(dispatch_size(1, 65535), (1, 1));
        assert_eq!(dispatch_size(65535, 65535), (65535, 1));
        let (x, y) = dispatch_size(70000, 65535);
        assert!(x * y >= 70000 && x <= 65535 && y == 2);
    }
}
