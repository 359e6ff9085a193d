//! Pass 4 on the GPU: move the particle state into bucket order
//! (`shaders/scatter.wgsl`), the id with it.

use super::GpuError;
use super::buffers::Buffers;
use super::context::GpuContext;
use super::kernel::{Kernel, Prelude, Shader, read, read_write, uniform};
use super::layout::SimParams;
use bytemuck::cast_slice;

/// `shaders/scatter.wgsl`: from the `_in` set into the `_out` set.
pub const SHADER: Shader = Shader {
    name: "scatter",
    source: include_str!("../../../shaders/scatter.wgsl"),
    prelude: Prelude::Common,
    constants: &[],
    bindings: &[
        uniform("P"),
        read("keys"),
        read("slots"),
        read("starts"),
        read("pos_in"),
        read("vel_in"),
        read("ent_in"),
        read("id_in"),
        read_write("pos_out"),
        read_write("vel_out"),
        read_write("ent_out"),
        read_write("id_out"),
    ],
    entry_points: &["main"],
};

/// One set of particle arrays (the state is double-buffered: two sets).
#[derive(Clone)]
pub struct ParticleSet {
    pub pos: wgpu::Buffer,
    pub vel: wgpu::Buffer,
    pub ent: wgpu::Buffer,
    pub id: wgpu::Buffer,
}

impl ParticleSet {
    /// Zeroed arrays for `n` particles (tests).
    pub fn new(ctx: &GpuContext, label: &str, n: usize) -> ParticleSet {
        let n = n as u64;
        ParticleSet {
            pos: ctx.storage(&format!("{label} pos"), n * 16),
            vel: ctx.storage(&format!("{label} vel"), n * 16),
            ent: ctx.storage(&format!("{label} ent"), n * 4),
            id: ctx.storage(&format!("{label} id"), n * 4),
        }
    }

    /// The set `name` of a buffer plan (`{name} pos`, `{name} vel`, …).
    pub fn of(buffers: &Buffers, name: &str) -> Result<ParticleSet, GpuError> {
        let get = |a: &str| buffers.get(&format!("{name} {a}")).cloned();
        Ok(ParticleSet {
            pos: get("pos")?,
            vel: get("vel")?,
            ent: get("ent")?,
            id: get("id")?,
        })
    }

    /// The four arrays bound as the WGSL variables `names` (pos, vel, ent, id).
    pub fn bindings(&self, names: [&'static str; 4]) -> [(&'static str, &wgpu::Buffer); 4] {
        [
            (names[0], &self.pos),
            (names[1], &self.vel),
            (names[2], &self.ent),
            (names[3], &self.id),
        ]
    }

    /// The names most kernels bind a set under.
    pub const NAMES: [&'static str; 4] = ["pos", "vel", "ent", "id"];

    /// Uploads a state.
    pub fn write(
        &self,
        ctx: &GpuContext,
        pos: &[[f32; 4]],
        vel: &[[f32; 4]],
        ent: &[u32],
        id: &[u32],
    ) {
        // In pieces, each submitted and waited for: wgpu stages a write in memory of
        // its own until the submission that uses it is done, so one write of the
        // whole state would hold a second copy of it (40 bytes a particle).
        let w = |b: &wgpu::Buffer, d: &[u8]| {
            for (k, piece) in d.chunks(UPLOAD_PIECE).enumerate() {
                ctx.queue.write_buffer(b, (k * UPLOAD_PIECE) as u64, piece);
                ctx.queue.submit([]);
                let _ = ctx.device.poll(wgpu::PollType::wait_indefinitely());
            }
        };
        w(&self.pos, cast_slice(pos));
        w(&self.vel, cast_slice(vel));
        w(&self.ent, cast_slice(ent));
        w(&self.id, cast_slice(id));
    }
}

/// Bytes of the initial state written to the device at once (a multiple of 4): 4 MiB.
const UPLOAD_PIECE: usize = 4 << 20;

/// The scatter kernel.
pub struct ScatterKernel {
    pub kernel: Kernel,
    pipeline: wgpu::ComputePipeline,
}

impl ScatterKernel {
    pub fn new(ctx: &GpuContext) -> Result<Self, GpuError> {
        let kernel = Kernel::new(ctx, &SHADER)?;
        let pipeline = kernel.pipeline(ctx, "main", &[])?;
        Ok(ScatterKernel { kernel, pipeline })
    }

    /// Binds a scatter from `src` into `dst`; `sorting` names the other four
    /// bindings (`P`, `keys`, `slots`, `starts`).
    pub fn bind(
        &self,
        ctx: &GpuContext,
        sorting: [(&'static str, &wgpu::Buffer); 4],
        src: &ParticleSet,
        dst: &ParticleSet,
    ) -> Result<wgpu::BindGroup, GpuError> {
        let mut b = sorting.to_vec();
        b.extend(src.bindings(["pos_in", "vel_in", "ent_in", "id_in"]));
        b.extend(dst.bindings(["pos_out", "vel_out", "ent_out", "id_out"]));
        self.kernel.bind(ctx, &b)
    }

    pub fn record(
        &self,
        ctx: &GpuContext,
        pass: &mut wgpu::ComputePass<'_>,
        bg: &wgpu::BindGroup,
        n: u32,
    ) {
        self.record_with(ctx, pass, bg, n, &mut super::context::Direct);
    }

    /// [`Self::record`] through the dispatcher `d`.
    pub fn record_with(
        &self,
        ctx: &GpuContext,
        pass: &mut wgpu::ComputePass<'_>,
        bg: &wgpu::BindGroup,
        n: u32,
        d: &mut impl super::context::Dispatch,
    ) {
        ctx.record_per_element_with(pass, &self.pipeline, bg, n, d);
    }

    /// For conformance tests: scatters ids `0..n` (with keys, slots and the bucket
    /// starts given) and returns the ids in sorted order.
    pub fn run_alone(
        ctx: &GpuContext,
        params: &SimParams,
        keys: &[u32],
        slots: &[u32],
        starts: &[u32],
    ) -> Result<Vec<u32>, GpuError> {
        let k = ScatterKernel::new(ctx)?;
        let n = keys.len();
        let pb = ctx.uniform("params", bytemuck::bytes_of(params));
        let kb = ctx.storage_init("keys", cast_slice(keys));
        let sb = ctx.storage_init("slots", cast_slice(slots));
        let stb = ctx.storage_init("starts", cast_slice(starts));
        let src = ParticleSet::new(ctx, "src", n);
        let dst = ParticleSet::new(ctx, "dst", n);
        let ids: Vec<u32> = (0..n as u32).collect();
        let zeros = vec![[0f32; 4]; n];
        src.write(ctx, &zeros, &zeros, &ids, &ids);
        let sorting = [("P", &pb), ("keys", &kb), ("slots", &sb), ("starts", &stb)];
        let bg = k.bind(ctx, sorting, &src, &dst)?;
        ctx.submit_pass(|pass| k.record(ctx, pass, &bg, n as u32));
        super::read_u32(ctx, &dst.id, n)
    }
}
