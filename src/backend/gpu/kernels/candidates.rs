//! The candidates of a pouring substep on the GPU (issue 26; `shaders/candidates.wgsl`):
//! the particles whose removal or whose room for an emitter's births the CPU must
//! decide, gathered so that only they are read back. `flag` marks a live particle
//! whose id is in this substep's sorted list of lifespan deaths, or whose position is
//! in a region: a sink's box ([`crate::model::removal::sink_box`]) or half-space with a
//! margin past f32 rounding ([`sink_region`]; only for entities a sink acts on), or an
//! emitter's room box ([`crate::model::emit::EmitterState::room`]; every particle),
//! each rounded outwards to f32 ([`box_region`]) so that no particle the CPU's f64
//! tests on its f32 position would take is missed; the existing scan
//! ([`super::prefix_sum`]) gives each its place and `gather` writes its
//! [`PourCandidate`] record and their count. Entry points: [`SHADER`],
//! [`CandidatesKernel`], [`add_to_plan`], [`box_region`], [`sink_region`], the CPU
//! twin [`is_candidate`].

use super::prefix_sum::Scan;
use crate::backend::error::GpuError;
use crate::backend::gpu::buffers::{BufferPlan, ParticleSet, Usage};
use crate::backend::gpu::context::GpuContext;
use crate::backend::gpu::kernel::{
    Kernel, PerElement, Prelude, SORTED_SEARCH, Shader, read, read_write, uniform,
};
use crate::backend::gpu::layout::{PourCandidate, PourRegion};
use crate::scene::desc::{SinkDesc, SinkShape};

/// `shaders/candidates.wgsl`.
pub const SHADER: Shader = Shader {
    name: "candidates",
    source: include_str!("../../../../shaders/candidates.wgsl"),
    prelude: Prelude::Common,
    constants: &[],
    bindings: &[
        uniform("P"),
        uniform("C"),
        read("pos"),
        read("ent"),
        read("id"),
        read("dying"),
        read("regions"),
        read("has_sink"),
        read_write("flags"),
        read_write("scan"),
        read_write("records"),
        read_write("count"),
    ],
    pieces: &[&SORTED_SEARCH],
    entry_points: &["flag", "gather"],
};

/// The relative margin of a half-space's test (`shaders/candidates.wgsl`'s `1e-5`):
/// far past the f32 rounding of its dot products (a few times 6e-8 of their scale).
pub const PLANE_MARGIN: f32 = 1e-5;

/// Adds the candidates' own buffers to `plan`, for `n` particles (the capacity),
/// `regions` regions and `entities` entities: `pour regions` (48 bytes × regions),
/// `pour has sink` (4 bytes × entities), `pour records` (32 bytes × particles),
/// `pour count` and `pour staging` (the read-back: the count and the records).
pub fn add_to_plan(plan: &mut BufferPlan, n: u64, regions: u64, entities: u64) {
    let region = std::mem::size_of::<PourRegion>() as u64;
    let record = std::mem::size_of::<PourCandidate>() as u64;
    plan.add(
        "pour regions",
        "48 bytes × (sinks + emitters + 1)",
        Usage::Storage,
        n,
        0,
        regions.max(1) * region,
    );
    plan.add(
        "pour has sink",
        "4 bytes × entities",
        Usage::Storage,
        n,
        0,
        entities * 4,
    );
    plan.add(
        "pour records",
        "32 bytes × particles",
        Usage::Storage,
        n,
        record,
        0,
    );
    plan.add("pour count", "4 bytes", Usage::Storage, n, 0, 4);
    plan.add(
        "pour staging",
        "32 bytes × particles + 16",
        Usage::Staging,
        n,
        record,
        16,
    );
}

/// The candidates' pipelines.
pub struct CandidatesKernel {
    pub kernel: Kernel,
    pub flag: PerElement,
    pub gather: PerElement,
}

/// What the candidates' pass binds: `P` (a `SimParams` whose `n` is the live count),
/// `C` (a [`crate::backend::gpu::layout::PourParams`]), the state, the sorted id list
/// `dying`, the regions, the per-entity sink flags, the flags and their scan, the
/// records and their count.
pub struct CandidatesBuffers<'a> {
    pub params: &'a wgpu::Buffer,
    pub pour: &'a wgpu::Buffer,
    pub set: &'a ParticleSet,
    pub dying: &'a wgpu::Buffer,
    pub regions: &'a wgpu::Buffer,
    pub has_sink: &'a wgpu::Buffer,
    pub flags: &'a wgpu::Buffer,
    pub scan: &'a wgpu::Buffer,
    pub records: &'a wgpu::Buffer,
    pub count: &'a wgpu::Buffer,
}

/// One bound candidates' pass: its bind group and its length.
pub struct BoundCandidates {
    pub bg: wgpu::BindGroup,
    /// Elements the flags cover (`C.len`).
    pub len: u32,
}

impl CandidatesKernel {
    pub fn new(ctx: &GpuContext) -> Result<Self, GpuError> {
        let kernel = Kernel::new(ctx, &SHADER)?;
        let flag = kernel.per_element(ctx, "flag", &[])?;
        let gather = kernel.per_element(ctx, "gather", &[])?;
        Ok(CandidatesKernel {
            kernel,
            flag,
            gather,
        })
    }

    /// Binds the pass over `len` flags on `b` (their scan: a [`Scan`] of `b.scan` over
    /// `len`).
    pub fn bind(
        &self,
        ctx: &GpuContext,
        b: &CandidatesBuffers<'_>,
        len: u32,
    ) -> Result<BoundCandidates, GpuError> {
        let bg = self.kernel.bind(
            ctx,
            &[
                ("P", b.params),
                ("C", b.pour),
                ("pos", &b.set.pos),
                ("ent", &b.set.ent),
                ("id", &b.set.id),
                ("dying", b.dying),
                ("regions", b.regions),
                ("has_sink", b.has_sink),
                ("flags", b.flags),
                ("scan", b.scan),
                ("records", b.records),
                ("count", b.count),
            ],
        )?;
        Ok(BoundCandidates { bg, len })
    }

    /// Records the pass over the `n` live particles (`n` ≥ 1; `C`, the list and the
    /// regions written before): flag, `scan` (of the flags' copy), gather.
    pub fn record(
        &self,
        ctx: &GpuContext,
        cp: &mut wgpu::ComputePass<'_>,
        b: &BoundCandidates,
        scan: &Scan,
        n: u32,
    ) {
        self.flag.record(ctx, cp, &b.bg, b.len);
        scan.record(ctx, cp);
        self.gather.record(ctx, cp, &b.bg, n);
    }
}

/// `x` (length) rounded to an f32 at or below it.
fn down(x: f64) -> f32 {
    (x - 1e-6 * x.abs() - 1e-37) as f32
}

/// `x` (length) rounded to an f32 at or above it.
fn up(x: f64) -> f32 {
    (x + 1e-6 * x.abs() + 1e-37) as f32
}

/// The box region `[lo, hi]` (length, boundary included) rounded outwards to f32:
/// every f32 point whose f64 value is in the box is in the region. `sinks`: only for
/// entities a sink acts on.
pub fn box_region(lo: [f64; 3], hi: [f64; 3], sinks: bool) -> PourRegion {
    PourRegion {
        a: [down(lo[0]), down(lo[1]), down(lo[2]), 0.0],
        b: [up(hi[0]), up(hi[1]), up(hi[2]), 0.0],
        kind: 0,
        sinks: u32::from(sinks),
        _pad0: 0,
        _pad1: 0,
    }
}

/// The region of sink `s` (for the entities a sink acts on): the box
/// [`crate::model::removal::sink_box`] gives (a box or a sphere), or for a plane the
/// half-space `normal · x − normal · position < margin`, the margin
/// [`PLANE_MARGIN`] × `(Σ |normal_k x_k| + Σ |normal_k position_k|)`.
pub fn sink_region(s: &SinkDesc) -> PourRegion {
    if let Some([lo, hi]) = crate::model::removal::sink_box(s) {
        return box_region(lo, hi, true);
    }
    let n = match s.shape {
        SinkShape::Plane { normal } => normal,
        // `sink_box` bounds the others.
        _ => [0.0; 3],
    };
    let c: f64 = (0..3).map(|k| n[k] * s.position[k]).sum();
    let scale: f64 = (0..3).map(|k| (n[k] * s.position[k]).abs()).sum();
    PourRegion {
        a: [n[0] as f32, n[1] as f32, n[2] as f32, c as f32],
        b: [scale as f32, 0.0, 0.0, 0.0],
        kind: 1,
        sinks: 1,
        _pad0: 0,
        _pad1: 0,
    }
}

/// CPU twin of `flag` for one live particle at `pos` (length) of entity `ent` and id
/// `id`: in `dying` (ascending), or in a region (`has_sink` by entity).
pub fn is_candidate(
    pos: [f32; 3],
    ent: u32,
    id: u32,
    dying: &[u32],
    regions: &[PourRegion],
    has_sink: &[u32],
) -> bool {
    if dying.binary_search(&id).is_ok() {
        return true;
    }
    let sink = has_sink.get(ent as usize).is_some_and(|&s| s != 0);
    regions.iter().any(|g| {
        if g.sinks == 1 && !sink {
            return false;
        }
        if g.kind == 0 {
            (0..3).all(|k| pos[k] >= g.a[k] && pos[k] <= g.b[k])
        } else {
            let s: f32 = (0..3).map(|k| pos[k] * g.a[k]).sum::<f32>() - g.a[3];
            let scale: f32 = (0..3).map(|k| (pos[k] * g.a[k]).abs()).sum::<f32>() + g.b[0];
            s < PLANE_MARGIN * scale + 1e-30
        }
    })
}
