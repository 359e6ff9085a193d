//! The hash pass on the GPU: key and atomic count per particle (`shaders/hash.wgsl`).
//! The atomic's return value is kept as the particle's slot within its bucket.

use crate::backend::error::GpuError;
use crate::backend::gpu::context::GpuContext;
use crate::backend::gpu::kernel::{Kernel, PerElement, Prelude, Shader, read, read_write, uniform};

/// `shaders/hash.wgsl`: `counts` has `bucket_count + 1` entries and must be zeroed
/// before each dispatch.
pub const SHADER: Shader = Shader {
    name: "hash",
    source: include_str!("../../../../shaders/hash.wgsl"),
    prelude: Prelude::Common,
    constants: &[],
    bindings: &[
        uniform("P"),
        read("pos"),
        read_write("keys"),
        read_write("slots"),
        read_write("counts"),
    ],
    pieces: &[],
    entry_points: &["main"],
};

/// The hash kernel: one thread per particle.
pub struct HashKernel {
    pub kernel: Kernel,
    pub main: PerElement,
}

impl HashKernel {
    pub fn new(ctx: &GpuContext) -> Result<Self, GpuError> {
        let kernel = Kernel::new(ctx, &SHADER)?;
        let main = kernel.per_element(ctx, "main", &[])?;
        Ok(HashKernel { kernel, main })
    }
}
