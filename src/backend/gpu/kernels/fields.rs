//! The fields' pass on the GPU (issue 26; `shaders/fields.wgsl`): every scene
//! `<Field>`'s force added to each particle's force between the forces and the
//! integration, as the CPU's [`crate::model::fields::Fields::apply`] does, in `f32`
//! (the turbulence's curl noise is [`crate::model::fields::curl_noise_lanes`], the
//! `f32` twin of [`crate::model::fields::curl_noise`], ported line for line). A device clock (`clock[0]`, the substeps run) gives the time: the pass's
//! `tick` advances it after `main`, so that a frame's substeps, recorded at once,
//! each see their own time.
//!
//! The held turbulence ([`crate::model::fields::Held`]): the held fields of one
//! `refresh` form a group ([`held_groups`]); each particle keeps each group's summed
//! force in the state's own order, one more per-particle array of the particle sets
//! (`set {s} held`, `16 · G` bytes a particle for `G` groups, in the plan only with a
//! held field), which the sorts (`scatter.wgsl`, `neighbours.wgsl`'s `settle` and
//! `copy_back`) and the compaction (`compact.wgsl`) carry with the rest, and which
//! a birth starts with `w` 0 (no force held). Without a held field the kernels that
//! carry it compile without it ([`crate::backend::gpu::kernel::held`]).
//!
//! Entry points: [`SHADER`], [`GpuField`] (one field as uploaded), [`pack`] (the
//! world's fields, their affects table and the entities' masses), [`held_groups`],
//! [`add_to_plan`] (the pass's buffers), [`FieldsKernel`] (the pipelines,
//! [`FieldsKernel::bind`], [`FieldsKernel::record`]).

use crate::backend::error::GpuError;
use crate::backend::gpu::buffers::{BufferPlan, ParticleSet, Usage};
use crate::backend::gpu::context::GpuContext;
use crate::backend::gpu::kernel::{
    Kernel, PerElement, Prelude, Shader, held, held_constants, read, read_write, uniform,
};
use crate::model::fields::Fields;
use crate::scene::desc::{FieldType, FieldVolume};
use bytemuck::{Pod, Zeroable};

/// `shaders/fields.wgsl`: `force` added to in place (or written, without a force
/// pass); `fields`, `affects` and `mass` from [`pack`]; `clock` one `u32`; `held` (the
/// held variant only) the state's held forces ([`ParticleSet::held`]).
pub const SHADER: Shader = Shader {
    name: "fields",
    source: include_str!("../../../../shaders/fields.wgsl"),
    prelude: Prelude::Common,
    constants: &[],
    bindings: &[
        uniform("P"),
        read("pos"),
        read("vel"),
        read("ent"),
        read_write("force"),
        read("fields"),
        read("affects"),
        read("mass"),
        read_write("clock"),
        held(read_write("held")),
    ],
    pieces: &[],
    entry_points: &["main", "tick"],
};

/// One field as the shader reads it. Mirrored in WGSL as `GpuField`
/// (`shaders/fields.wgsl`), 96 bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct GpuField {
    /// Centre (length), `w` unused.
    pub position: [f32; 4],
    /// Unit direction or axis, `w` unused.
    pub direction: [f32; 4],
    /// The volume's sizes (length): sphere `[radius]`, box `[x, y, z]` edges, cylinder
    /// `[radius, height]`.
    pub volume_size: [f32; 4],
    /// 0 uniform, 1 air, 2 drag, 3 radial, 4 newton, 5 vortex, 6 turbulence.
    pub kind: u32,
    /// 0 infinite, 1 sphere, 2 box, 3 cylinder.
    pub volume: u32,
    /// 1 when `max_distance` applies.
    pub has_max: u32,
    /// Substeps between evaluations (1: every substep; more: held, see
    /// [`crate::model::fields::Held`]).
    pub refresh: u32,
    /// The type's unit (see [`crate::model::fields`]).
    pub magnitude: f32,
    /// Falloff exponent.
    pub falloff: f32,
    /// Length.
    pub max_distance: f32,
    /// Air: speed (length/time); Newton: minimum distance (length); Turbulence:
    /// frequency (1/length).
    pub a: f32,
    /// Turbulence: phase (1/time).
    pub b: f32,
    /// A held field's group (its place among [`held_groups`], its entry in each
    /// particle's `held`).
    pub slot: u32,
    /// The frame's substeps (the refresh counts from each frame's first).
    pub substeps: u32,
    /// The held groups (`vec4`s a particle in `held`).
    pub held_groups: u32,
}

/// What the pass uploads: `(fields, affects, masses)`, `affects[k · E + e]` 1 where
/// field `k` acts on entity `e` of the `E = masses.len()` entities; `masses` each
/// entity's particle mass (mass).
pub fn pack(fields: &Fields, masses: &[f64]) -> (Vec<GpuField>, Vec<u32>, Vec<f32>) {
    let e = masses.len();
    let v4 = |a: [f64; 3]| [a[0] as f32, a[1] as f32, a[2] as f32, 0.0];
    let mut out = Vec::with_capacity(fields.fields.len());
    let mut affects = Vec::with_capacity(fields.fields.len() * e);
    let groups = held_groups(fields);
    for f in &fields.fields {
        let d = &f.desc;
        let (kind, a, b) = match d.kind {
            FieldType::Uniform => (0, 0.0, 0.0),
            FieldType::Air { speed } => (1, speed, 0.0),
            FieldType::Drag => (2, 0.0, 0.0),
            FieldType::Radial => (3, 0.0, 0.0),
            FieldType::Newton { min_distance } => (4, min_distance, 0.0),
            FieldType::Vortex => (5, 0.0, 0.0),
            FieldType::Turbulence {
                frequency, phase, ..
            } => (6, frequency, phase),
        };
        let (volume, size) = match d.volume {
            FieldVolume::Infinite => (0, [0.0; 3]),
            FieldVolume::Sphere { radius } => (1, [radius, 0.0, 0.0]),
            FieldVolume::Box { size } => (2, size),
            FieldVolume::Cylinder { radius, height } => (3, [radius, height, 0.0]),
        };
        out.push(GpuField {
            position: v4(d.position),
            direction: v4(d.direction),
            volume_size: v4(size),
            kind,
            volume,
            has_max: d.max_distance.is_some() as u32,
            refresh: fields.refresh(d),
            magnitude: d.magnitude as f32,
            falloff: d.falloff as f32,
            max_distance: d.max_distance.unwrap_or(0.0) as f32,
            a: a as f32,
            b: b as f32,
            slot: groups
                .iter()
                .position(|&r| fields.holds(d) && r == fields.refresh(d))
                .unwrap_or(0) as u32,
            substeps: fields.substeps,
            held_groups: groups.len() as u32,
        });
        affects.extend((0..e).map(|k| f.affects.get(k).copied().unwrap_or(false) as u32));
    }
    (out, affects, masses.iter().map(|&m| m as f32).collect())
}

/// The held fields' groups: the distinct refreshes ([`Fields::refresh`]) of the fields
/// whose force is held ([`Fields::holds`]), in file order. The fields of one group are
/// refreshed at the same substeps, so a particle keeps their forces' sum and one
/// flag; fields of another refresh need their own entry.
pub fn held_groups(fields: &Fields) -> Vec<u32> {
    let mut out = Vec::new();
    for f in &fields.fields {
        let r = fields.refresh(&f.desc);
        if fields.holds(&f.desc) && !out.contains(&r) {
            out.push(r);
        }
    }
    out
}

/// Adds the pass's buffers to `plan` (`n` particles, `fields` fields, `entities`
/// entities): `fields`, `field affects`, `field masses`, `field clock` (the held
/// forces are the particle sets': `plan.rs`).
pub fn add_to_plan(plan: &mut BufferPlan, n: u64, fields: u64, entities: u64) {
    let field = std::mem::size_of::<GpuField>() as u64;
    plan.add(
        "fields",
        "96 bytes × fields",
        Usage::Storage,
        n,
        0,
        fields * field,
    );
    plan.add(
        "field affects",
        "4 bytes × fields × entities",
        Usage::Storage,
        n,
        0,
        fields * entities * 4,
    );
    plan.add(
        "field masses",
        "4 bytes × entities",
        Usage::Storage,
        n,
        0,
        entities * 4,
    );
    plan.add("field clock", "4 bytes", Usage::Storage, n, 0, 4);
}

/// The fields' pipelines.
pub struct FieldsKernel {
    pub kernel: Kernel,
    pub main: PerElement,
    pub tick: PerElement,
}

/// The buffers [`FieldsKernel::bind`] binds, by their WGSL names (`pos`, `vel`, `ent`
/// and `held` the state's: `set`).
pub struct FieldsBuffers<'a> {
    pub params: &'a wgpu::Buffer,
    pub set: &'a ParticleSet,
    pub force: &'a wgpu::Buffer,
    pub fields: &'a wgpu::Buffer,
    pub affects: &'a wgpu::Buffer,
    pub mass: &'a wgpu::Buffer,
    pub clock: &'a wgpu::Buffer,
}

impl FieldsKernel {
    /// The pipelines; `accumulate`: add to the forces a force pass wrote (else write
    /// them: a scene without force functions has no force pass); `groups` held groups
    /// ([`held_groups`]; 0: the variant without `held`).
    pub fn new(ctx: &GpuContext, accumulate: bool, groups: u32) -> Result<Self, GpuError> {
        let kernel = Kernel::new_for(ctx, &SHADER, groups > 0)?;
        let mut constants = vec![("ACCUMULATE", if accumulate { 1.0 } else { 0.0 })];
        constants.extend(held_constants(groups));
        let main = kernel.per_element(ctx, "main", &constants)?;
        let tick = kernel.per_element(ctx, "tick", &[])?;
        Ok(FieldsKernel { kernel, main, tick })
    }

    /// The bind group of `b`.
    pub fn bind(
        &self,
        ctx: &GpuContext,
        b: &FieldsBuffers<'_>,
    ) -> Result<wgpu::BindGroup, GpuError> {
        let mut list = vec![
            ("P", b.params),
            ("pos", &b.set.pos),
            ("vel", &b.set.vel),
            ("ent", &b.set.ent),
            ("force", b.force),
            ("fields", b.fields),
            ("affects", b.affects),
            ("mass", b.mass),
            ("clock", b.clock),
        ];
        list.extend(b.set.held_binding("held"));
        self.kernel.bind(ctx, &list)
    }

    /// Records the pass over `n` particles: the fields, then the clock's tick.
    pub fn record(
        &self,
        ctx: &GpuContext,
        cp: &mut wgpu::ComputePass<'_>,
        bg: &wgpu::BindGroup,
        n: u32,
    ) {
        self.main.record(ctx, cp, bg, n);
        self.tick.record_groups(cp, bg, 1);
    }
}

#[cfg(test)]
mod tests {
    //! The pass against [`crate::model::fields::field_force`] (f64), alone on random
    //! states; skipped with a message where no adapter is usable, unless `CI` is set.
    use super::*;
    use crate::backend::gpu::layout::{SimParams, to_vec4};
    use crate::model::fields::{ResolvedField, field_force};
    use crate::scene::desc::FieldDesc;
    use crate::scene::generate::SplitMix64;
    use bytemuck::{bytes_of, cast_slice};

    fn gpu() -> Option<GpuContext> {
        match GpuContext::new(false) {
            Ok(c) => Some(c),
            Err(e) => {
                assert!(
                    std::env::var_os("CI").is_none(),
                    "CI is set, so the fields kernel test must not be skipped: no adapter ({e})"
                );
                eprintln!("skipping the fields kernel test: no GPU adapter is usable ({e})");
                None
            }
        }
    }

    fn desc(kind: FieldType, volume: FieldVolume, max: Option<f64>, falloff: f64) -> FieldDesc {
        FieldDesc {
            kind,
            magnitude: 1.7,
            position: [0.5, -0.25, 1.0],
            direction: [0.0, 0.6, 0.8],
            max_distance: max,
            falloff,
            volume,
            affects: None,
        }
    }

    /// Every type, every volume shape, a falloff and max distance on some.
    fn every_field() -> Vec<FieldDesc> {
        vec![
            desc(FieldType::Uniform, FieldVolume::Infinite, None, 0.0),
            desc(
                FieldType::Air { speed: 6.0 },
                FieldVolume::Sphere { radius: 3.0 },
                Some(4.0),
                1.5,
            ),
            desc(
                FieldType::Drag,
                FieldVolume::Box {
                    size: [4.0, 2.0, 6.0],
                },
                None,
                0.0,
            ),
            desc(
                FieldType::Radial,
                FieldVolume::Cylinder {
                    radius: 2.5,
                    height: 3.0,
                },
                Some(3.5),
                2.0,
            ),
            desc(
                FieldType::Newton { min_distance: 0.3 },
                FieldVolume::Infinite,
                Some(5.0),
                0.0,
            ),
            desc(
                FieldType::Vortex,
                FieldVolume::Sphere { radius: 4.0 },
                None,
                0.0,
            ),
            desc(
                FieldType::Turbulence {
                    frequency: 0.7,
                    phase: 0.5,
                    refresh: None,
                },
                FieldVolume::Infinite,
                None,
                0.0,
            ),
        ]
    }

    /// Runs the pass once (clock at `steps`) on `pos`/`vel`/`ent` with `prior` forces;
    /// returns the forces.
    #[allow(clippy::too_many_arguments)]
    fn run_pass(
        ctx: &GpuContext,
        fields: &Fields,
        masses: &[f64],
        dt: f64,
        steps: u32,
        pos: &[[f32; 3]],
        vel: &[[f32; 3]],
        ent: &[u32],
        prior: &[[f32; 4]],
        accumulate: bool,
    ) -> Vec<[f32; 4]> {
        let n = pos.len();
        let set = ParticleSet::new(ctx, "fields test", n);
        let ids: Vec<u32> = (0..n as u32).collect();
        set.write(ctx, &to_vec4(pos), &to_vec4(vel), ent, &ids);
        let params = SimParams {
            n: n as u32,
            entity_count: masses.len() as u32,
            dt: dt as f32,
            ..SimParams::zeroed()
        };
        let (gf, affects, mass) = pack(fields, masses);
        let params = ctx.uniform("fields test params", bytes_of(&params));
        let force = ctx.storage_init("fields test force", cast_slice(prior));
        let fbuf = ctx.storage_init("fields test fields", cast_slice(&gf));
        let abuf = ctx.storage_init("fields test affects", cast_slice(&affects));
        let mbuf = ctx.storage_init("fields test masses", cast_slice(&mass));
        let clock = ctx.storage_init("fields test clock", bytes_of(&steps));
        let k = FieldsKernel::new(ctx, accumulate, set.held_groups).unwrap();
        let bg = k
            .bind(
                ctx,
                &FieldsBuffers {
                    params: &params,
                    set: &set,
                    force: &force,
                    fields: &fbuf,
                    affects: &abuf,
                    mass: &mbuf,
                    clock: &clock,
                },
            )
            .unwrap();
        ctx.submit_pass(|cp| k.record(ctx, cp, &bg, n as u32));
        ctx.wait().unwrap();
        let after = ctx.read_u32(&clock, 1).unwrap();
        assert_eq!(after, [steps + 1], "the tick advances the clock by one");
        let out = ctx.read_back(&force, n as u64 * 16).unwrap();
        cast_slice::<u8, [f32; 4]>(&out[..n * 16]).to_vec()
    }

    #[derive(Debug, Clone, Copy)]
    enum Pattern {
        /// Spread over the fields' volumes and beyond.
        Spread,
        /// On and about the fields' centre and their volumes' edges (r = 0 included).
        Edges,
        /// Far away (negative coordinates, large noise cells).
        Far,
    }

    fn state(p: Pattern, n: usize, seed: u64) -> (Vec<[f32; 3]>, Vec<[f32; 3]>, Vec<u32>) {
        let mut r = SplitMix64::new(seed ^ n as u64);
        let mut u = move || r.next_f64();
        let mut pos = Vec::with_capacity(n);
        let mut vel = Vec::with_capacity(n);
        let mut ent = Vec::with_capacity(n);
        for k in 0..n {
            let x = match p {
                Pattern::Spread => [0, 1, 2].map(|_| (u() - 0.5) * 12.0),
                Pattern::Edges => {
                    let c = [0.5, -0.25, 1.0];
                    match k % 4 {
                        0 => c,
                        1 => [c[0] + 2.0 + (u() - 0.5) * 1e-3, c[1], c[2]],
                        2 => [c[0], c[1] + 1.5 + (u() - 0.5) * 1e-3, c[2]],
                        _ => [0, 1, 2].map(|a| c[a] + (u() - 0.5) * 8.0),
                    }
                }
                Pattern::Far => [0, 1, 2].map(|_| -300.0 + (u() - 0.5) * 50.0),
            };
            pos.push(x.map(|c| c as f32));
            vel.push([0, 1, 2].map(|_| ((u() - 0.5) * 10.0) as f32));
            ent.push((k % 3) as u32);
        }
        (pos, vel, ent)
    }

    #[test]
    fn fields_match_the_cpu_formula() {
        let Some(ctx) = gpu() else {
            return;
        };
        let names = ["a", "b", "c"];
        let masses = [1.0, 0.5, 3.0];
        let mut descs = every_field();
        // One that acts on entity "b" only.
        descs[0].affects = Some(vec!["b".into()]);
        let fields = Fields::of(&descs, &names);
        assert!(fields.fields[0].affects == [false, true, false]);
        let (dt, steps) = (1.0 / 384.0, 77u32);
        let t = steps as f64 * dt;
        for pattern in [Pattern::Spread, Pattern::Edges, Pattern::Far] {
            for (s, n) in [1usize, 255, 257, 4099].into_iter().enumerate() {
                let (pos, vel, ent) = state(pattern, n, 11 + s as u64);
                let prior: Vec<[f32; 4]> =
                    (0..n).map(|k| [k as f32 * 0.01, -1.0, 2.5, 7.0]).collect();
                for accumulate in [true, false] {
                    let got = run_pass(
                        &ctx, &fields, &masses, dt, steps, &pos, &vel, &ent, &prior, accumulate,
                    );
                    for k in 0..n {
                        let x = pos[k].map(|c| c as f64);
                        let v = vel[k].map(|c| c as f64);
                        let e = ent[k] as usize;
                        let mut want = if accumulate {
                            [0, 1, 2].map(|c| prior[k][c] as f64)
                        } else {
                            [0.0; 3]
                        };
                        let mut scale = 0.0f64;
                        for f in &fields.fields {
                            if f.affects[e] {
                                let g = field_force(&f.desc, x, v, masses[e], t);
                                for c in 0..3 {
                                    want[c] += g[c];
                                }
                                scale += g.iter().map(|c| c.abs()).sum::<f64>();
                            }
                        }
                        // The turbulence's argument `p = Frequency x + Phase t` is
                        // rounded to f32 (|p| · ε) before the noise, whose second
                        // derivatives stay below ~20: far from the origin that, not the
                        // formula, bounds the agreement.
                        let p = 0.7 * x.iter().fold(0.0f64, |m, c| m.max(c.abs())) + 0.5 * t;
                        let arg = 20.0 * 1.7 * p * f32::EPSILON as f64;
                        let tol = 1e-4 * (scale + 1.0) + 1e-5 + arg;
                        for c in 0..3 {
                            let d = (got[k][c] as f64 - want[c]).abs();
                            assert!(
                                d <= tol,
                                "{pattern:?} n {n} place {k} axis {c} (accumulate {accumulate}): \
                                 gpu {} cpu {} (|d| {d:e} > {tol:e}); x {x:?} v {v:?} entity {e} t {t}",
                                got[k][c],
                                want[c]
                            );
                        }
                        let w = if accumulate { prior[k][3] } else { 0.0 };
                        assert_eq!(got[k][3], w, "place {k}: the w lane is kept");
                    }
                }
            }
        }
    }

    #[test]
    fn turbulence_is_the_cpu_curl_noise() {
        let Some(ctx) = gpu() else {
            return;
        };
        // Turbulence alone, unit magnitude, frequency 1, no drift: the pass's force is
        // `curl_noise(x)` itself; points on and about integer lattice planes included.
        let d = FieldDesc {
            kind: FieldType::Turbulence {
                frequency: 1.0,
                phase: 0.0,
                refresh: None,
            },
            magnitude: 1.0,
            position: [0.0; 3],
            direction: [0.0, 1.0, 0.0],
            max_distance: None,
            falloff: 0.0,
            volume: FieldVolume::Infinite,
            affects: None,
        };
        let fields = Fields {
            fields: vec![ResolvedField {
                desc: d,
                affects: vec![true],
            }],
            substeps: 1,
        };
        let mut r = SplitMix64::new(5);
        let n = 1001;
        let pos: Vec<[f32; 3]> = (0..n)
            .map(|k| {
                let p = [0, 1, 2].map(|_| ((r.next_f64() - 0.5) * 40.0) as f32);
                if k % 5 == 0 { p.map(f32::round) } else { p }
            })
            .collect();
        let vel = vec![[0.0f32; 3]; n];
        let ent = vec![0u32; n];
        let prior = vec![[0.0f32; 4]; n];
        let got = run_pass(
            &ctx,
            &fields,
            &[1.0],
            0.01,
            0,
            &pos,
            &vel,
            &ent,
            &prior,
            false,
        );
        for k in 0..n {
            let x = pos[k].map(|c| c as f64);
            let want = crate::model::fields::curl_noise(x);
            for c in 0..3 {
                let d = (got[k][c] as f64 - want[c]).abs();
                assert!(
                    d <= 1e-4 * (want[c].abs() + 1.0),
                    "x {x:?} axis {c}: gpu {} cpu {} (|d| {d:e})",
                    got[k][c],
                    want[c]
                );
            }
        }
    }
}
