//! The `#[repr(C)]` Pod structs uploaded to the GPU, mirrored field for field in the
//! WGSL shaders (`shaders/*.wgsl`). Every field is 4 bytes; vectors are `[f32; 4]` so
//! that WGSL's 16-byte alignment of `vec4<f32>` needs no implicit padding, and the
//! padding that exists is written out as `_pad` fields.
//!
//! [`crate::model::forces::PairRule`] and [`crate::model::forces::TableRef`] are
//! uploaded as they are (mirrored in `shaders/forces.wgsl`); the grid's
//! [`crate::model::grid::GridParams`] is not uploaded: [`SimParams`] carries its fields.
//! The body structs live with their kernel ([`super::bodies`]). `tests/integration/gpu_layout.rs`
//! checks every one of these against the size and offsets naga gives its WGSL twin.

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
