//! The held turbulence on the GPU (issue 26; `Field/@Refresh`, `model::fields::Held`):
//! the held forces live in the particle sets, in the state's order (`set {s} held`,
//! `kernels/fields.rs`), and every reordering carries them.
//!
//! - the kernels alone: the fields' pass, the scatter and the compaction (their held
//!   variants) over substeps of a frame with two held groups (two refreshes, one of
//!   them two fields), the state permuted, compacted and given births between
//!   substeps, each substep's force place by place against the CPU's `Held` (in place order, moved as the arrays are) on
//!   the same arrays (and, away from a refresh, not the fresh force: the test sees a
//!   hold that is not kept);
//! - a whole run: a stream whose ids pass the buffers' capacity many times over
//!   (a short lifespan under `MaxParticles`), through two held turbulences, the same
//!   ids, positions and velocities on both backends frame by frame (`gpu_pour.rs`'s
//!   tolerances; not the forces: the CPU's `forces_by_id` indexes by id, for ids
//!   below the count), and the plan's GPU memory figure counting the held forces.
//!
//! Needs a GPU adapter (lavapipe in CI); with none it skips with a message, except
//! where `CI` is set: then it fails.

use crate::common::{self, Rng};
use crate::gpu_pour::{both, compare_states, world_of};
use bytemuck::{Zeroable, bytes_of, cast_slice};
use softsub::backend::gpu::buffers::{BufferPlan, ParticleSet};
use softsub::backend::gpu::context::GpuContext;
use softsub::backend::gpu::kernels::compact::{CompactBuffers, CompactKernel};
use softsub::backend::gpu::kernels::fields::{self, FieldsBuffers, FieldsKernel};
use softsub::backend::gpu::kernels::prefix_sum::{self, Scan};
use softsub::backend::gpu::kernels::scatter::ScatterKernel;
use softsub::backend::gpu::layout::{PourParams, SimParams, capacity};
use softsub::backend::solver::Solver;
use softsub::model::fields::{Fields, Held};
use softsub::scene::desc::{FieldDesc, FieldType, FieldVolume};
use softsub::simd::Level;

fn gpu() -> Option<GpuContext> {
    common::gpu_or_skip("the GPU held-turbulence test")
}

fn turbulence(frequency: f64, phase: f64, refresh: u32, affects: Option<&str>) -> FieldDesc {
    FieldDesc {
        kind: FieldType::Turbulence {
            frequency,
            phase,
            refresh: Some(refresh),
        },
        magnitude: 1.7,
        position: [0.0; 3],
        direction: [0.0, 1.0, 0.0],
        max_distance: None,
        falloff: 0.0,
        volume: FieldVolume::Infinite,
        affects: affects.map(|a| vec![a.to_string()]),
    }
}

fn read_vec4(ctx: &GpuContext, b: &wgpu::Buffer, n: usize) -> Vec<[f32; 4]> {
    let bytes = ctx.read_back(b, 16 * n as u64).unwrap();
    cast_slice(&bytes[..16 * n]).to_vec()
}

fn v4(a: &[[f32; 3]], w: f32) -> Vec<[f32; 4]> {
    a.iter().map(|p| [p[0], p[1], p[2], w]).collect()
}

/// The CPU's state between substeps (the arrays the GPU's set 0 holds).
struct Cpu {
    pos: Vec<[f32; 3]>,
    vel: Vec<[f32; 3]>,
    ent: Vec<u32>,
    id: Vec<u32>,
}

#[test]
fn held_forces_follow_particles_through_the_scatter_and_the_compaction_like_the_cpu() {
    let Some(ctx) = gpu() else { return };
    // Refresh 2 (two fields, one acting on `b` only) and refresh 4: two groups.
    let descs = vec![
        turbulence(0.7, 0.9, 2, None),
        turbulence(1.3, -0.4, 4, None),
        turbulence(0.4, 0.2, 2, Some("b")),
    ];
    let (substeps, dt) = (4u32, 0.01);
    let f = Fields::of(&descs, &["a", "b"]).with_substeps(substeps);
    assert_eq!(fields::held_groups(&f), [2, 4]);
    let groups = 2u32;
    let masses = [1.0, 2.5];
    // The same fields evaluated every substep (nothing held): the fresh force.
    let fresh_fields = Fields::of(&descs, &["a", "b"]);
    let (gf, affects, mass) = fields::pack(&f, &masses);
    let fbuf = ctx.storage_init("fields", cast_slice(&gf));
    let abuf = ctx.storage_init("affects", cast_slice(&affects));
    let mbuf = ctx.storage_init("masses", cast_slice(&mass));
    let clock = ctx.storage_init("clock", bytes_of(&0u32));
    let kernel = FieldsKernel::new(&ctx, false, groups).unwrap();
    let scatter = ScatterKernel::with_held(&ctx, groups).unwrap();
    let compact = CompactKernel::with_held(&ctx, groups).unwrap();
    for (s, n0) in [1usize, 255, 1000].into_iter().enumerate() {
        let mut r = Rng(40 + s as u64);
        let len = n0 + n0 / 2 + 16;
        let sets = [
            ParticleSet::with_held(&ctx, "a", len, groups),
            ParticleSet::with_held(&ctx, "b", len, groups),
        ];
        let force = ctx.storage("force", 16 * len as u64);
        let mut plan = BufferPlan::default();
        prefix_sum::add_levels(&mut plan, "scan", len as u32);
        let levels = plan.allocate(&ctx);
        let flags = ctx.storage("flags", 4 * len as u64);
        let scan_buf = ctx.storage("scan", 4 * len as u64);
        let scan = Scan::new(&ctx, &scan_buf, len as u32, &levels, "scan").unwrap();
        let point = |r: &mut Rng| [0, 1, 2].map(|_| (r.next() * 8.0 - 4.0) as f32);
        let mut c = Cpu {
            pos: (0..n0).map(|_| point(&mut r)).collect(),
            vel: (0..n0).map(|_| point(&mut r)).collect(),
            ent: (0..n0).map(|i| (i % 2) as u32).collect(),
            id: (0..n0).map(|i| 3 * i as u32 + 1).collect(),
        };
        let mut next_id = 3 * n0 as u32 + 1;
        sets[0].write(&ctx, &v4(&c.pos, 0.0), &v4(&c.vel, 0.0), &c.ent, &c.id);
        // The CPU's hold, in place order: moved as the arrays are.
        let mut held = Held::<f32>::of(&f, &masses);
        let mut held_somewhere = false;
        for step in 0..2 * substeps as u64 {
            let n = c.id.len();
            if step > 0 && n > 0 {
                // A permutation (the scatter of set 0 into set 1, one bucket).
                let mut to: Vec<u32> = (0..n as u32).collect();
                for k in (1..n).rev() {
                    to.swap(k, (r.next() * (k + 1) as f64) as usize);
                }
                let perm = |a: &mut Vec<[f32; 3]>| {
                    let mut out = a.clone();
                    for i in 0..n {
                        out[to[i] as usize] = a[i];
                    }
                    *a = out;
                };
                perm(&mut c.pos);
                perm(&mut c.vel);
                let (e0, i0) = (c.ent.clone(), c.id.clone());
                let mut order = vec![0u32; n];
                for i in 0..n {
                    c.ent[to[i] as usize] = e0[i];
                    c.id[to[i] as usize] = i0[i];
                    order[to[i] as usize] = i as u32;
                }
                held.permute(&order);
                let sim = SimParams {
                    n: n as u32,
                    ..SimParams::zeroed()
                };
                let sim = ctx.uniform("sim", bytes_of(&sim));
                let keys = ctx.storage_init("keys", cast_slice(&vec![0u32; n]));
                let slots = ctx.storage_init("slots", cast_slice(&to));
                let starts = ctx.storage_init("starts", cast_slice(&[0u32, n as u32]));
                let sorting = [
                    ("P", &sim),
                    ("keys", &keys),
                    ("slots", &slots),
                    ("starts", &starts),
                ];
                let bg = scatter.bind(&ctx, sorting, &sets[0], &sets[1]).unwrap();
                scatter.main.run_alone(&ctx, &bg, n as u32).unwrap();
                // A compaction of set 1 back into set 0 (about a fifth dropped).
                let drops: Vec<u32> = (0..n as u32).filter(|_| r.next() < 0.2).collect();
                let keep: Vec<bool> = (0..n as u32)
                    .map(|i| drops.binary_search(&i).is_err())
                    .collect();
                let kept = |a: &[[f32; 3]]| -> Vec<[f32; 3]> {
                    a.iter()
                        .zip(&keep)
                        .filter(|(_, k)| **k)
                        .map(|(x, _)| *x)
                        .collect()
                };
                let keptu = |a: &[u32]| -> Vec<u32> {
                    a.iter()
                        .zip(&keep)
                        .filter(|(_, k)| **k)
                        .map(|(x, _)| *x)
                        .collect()
                };
                let mut w = 0;
                for (k, _) in keep.iter().enumerate().filter(|(_, k)| **k) {
                    held.move_place(w, k);
                    w += 1;
                }
                held.truncate(0, w);
                c.pos = kept(&c.pos);
                c.vel = kept(&c.vel);
                c.ent = keptu(&c.ent);
                c.id = keptu(&c.id);
                let pour = PourParams {
                    len: len as u32,
                    list: drops.len() as u32,
                    regions: 0,
                    _pad0: 0,
                };
                let pour = ctx.uniform("pour", bytes_of(&pour));
                let list =
                    ctx.storage_init("drops", cast_slice(&[drops.clone(), vec![0]].concat()));
                let b = CompactBuffers {
                    params: &sim,
                    pour: &pour,
                    drops: &list,
                    flags: &flags,
                    scan: &scan_buf,
                    src: &sets[1],
                    dst: &sets[0],
                };
                let bound = compact.bind(&ctx, &b, len as u32).unwrap();
                ctx.submit_pass(|cp| compact.record(&ctx, cp, &bound, &scan, n as u32));
                ctx.wait().unwrap();
                let m = c.id.len();
                assert_eq!(
                    ctx.read_u32(&sets[0].id, m).unwrap(),
                    c.id,
                    "n {n0} step {step}: the ids after the scatter and the compaction"
                );
            }
            // Births (no force held: `w` 0), then every particle moved (so that a
            // force evaluated afresh differs from the one held).
            let kept = c.id.len();
            let births = (r.next() * 4.0) as usize;
            for _ in 0..births {
                c.pos.push(point(&mut r));
                c.vel.push(point(&mut r));
                c.ent.push(next_id % 2);
                c.id.push(next_id);
                next_id += 1;
            }
            for p in c.pos.iter_mut() {
                p[0] += 0.07;
                p[2] -= 0.03;
            }
            held.born(births);
            let n = c.id.len();
            sets[0].write(&ctx, &v4(&c.pos, 0.0), &v4(&c.vel, 0.0), &c.ent, &c.id);
            if births > 0
                && let Some(h) = &sets[0].held
            {
                let zeros = vec![0u8; 16 * groups as usize * births];
                ctx.queue
                    .write_buffer(h, 16 * groups as u64 * kept as u64, &zeros);
            }
            // The fields' pass at this substep.
            let sim = SimParams {
                n: n as u32,
                entity_count: 2,
                dt: dt as f32,
                ..SimParams::zeroed()
            };
            let sim = ctx.uniform("sim", bytes_of(&sim));
            ctx.queue.write_buffer(&clock, 0, bytes_of(&(step as u32)));
            let bg = kernel
                .bind(
                    &ctx,
                    &FieldsBuffers {
                        params: &sim,
                        set: &sets[0],
                        force: &force,
                        fields: &fbuf,
                        affects: &abuf,
                        mass: &mbuf,
                        clock: &clock,
                    },
                )
                .unwrap();
            ctx.submit_pass(|cp| kernel.record(&ctx, cp, &bg, n as u32));
            ctx.wait().unwrap();
            let got = read_vec4(&ctx, &force, n);
            // The CPU's hold on the same arrays, and the fresh force.
            let t = step as f64 * dt;
            let mut want = vec![[0.0f32; 3]; n];
            held.update(step, t, &c.pos, &c.vel, &c.ent, Level::Scalar);
            held.add_to(&mut want);
            let mut fresh = vec![[0.0f32; 3]; n];
            fresh_fields.apply(
                t,
                &c.pos,
                &c.vel,
                &c.ent,
                &masses,
                &mut fresh,
                Level::Scalar,
            );
            let due4 = step % substeps as u64 == 0;
            for k in 0..n {
                let scale: f32 = want[k].iter().map(|x| x.abs()).sum();
                let tol = 2e-4 * (scale + 1.0);
                for a in 0..3 {
                    let d = (got[k][a] - want[k][a]).abs();
                    assert!(
                        d <= tol,
                        "n {n0} step {step} place {k} (id {}, entity {}, born {}) axis {a}: \
                         gpu {} cpu {} (|d| {d:e} > {tol:e})",
                        c.id[k],
                        c.ent[k],
                        k >= kept,
                        got[k][a],
                        want[k][a]
                    );
                }
                let off: f32 = (0..3).map(|a| (want[k][a] - fresh[k][a]).abs()).sum();
                if !due4 && k < kept && off > 1e-2 {
                    held_somewhere = true;
                }
            }
        }
        assert!(
            held_somewhere || n0 < 2,
            "n {n0}: the held force never differed from the fresh one (nothing held?)"
        );
    }
}

/// A stream under `MaxParticles` whose particles live 0.05 s: the ids pass the
/// buffers' capacity many times over; two held turbulences (once a frame, every 4
/// substeps).
fn short_lived_stream() -> String {
    r#"<Scene Name="held-ids" FramesPerSecond="24" Frames="48" Substeps="16">
  <Environment Width="16" Height="14" Depth="10" Reflective="true"
               NormalAttenuation="0.3" TangentAttenuation="0.8" Gravity="0 -9.81 0"/>
  <Fluid Name="honey" InteractionDistance="1.6" Amplitude="2" FiniteDistance="1"
         MinimumForce="-2" MaximumForce="20" Viscosity="0.8" ParticleSize="1"
         MaxParticles="40" Lifespan="0.05">
    <Emitter Shape="Disc" Position="0 8 0" Radius="4" Direction="0 -1 0" Speed="2"
             Spread="10" Rate="400" Start="0" End="2" Seed="7"/>
  </Fluid>
  <Field Type="Turbulence" Magnitude="6" Frequency="0.4" Phase="0.7"/>
  <Field Type="Turbulence" Magnitude="3" Frequency="0.9" Phase="-0.3" Refresh="4"/>
</Scene>"#
        .to_string()
}

#[test]
fn ids_past_the_capacity_many_times_keep_their_held_force_alike_on_both_backends() {
    let Some(ctx) = gpu() else { return };
    let w = world_of(&short_lived_stream());
    assert_eq!(fields::held_groups(&w.fields), [16, 4]);
    let cap = capacity(&w);
    // The plan counts the held forces: 16 bytes a group a particle, in both sets.
    let plan = BufferPlan::of(&w);
    let held: Vec<_> = plan
        .buffers
        .iter()
        .filter(|b| b.name.ends_with(" held"))
        .collect();
    assert_eq!(held.len(), 2, "set 0 held, set 1 held: {held:?}");
    for b in &held {
        assert_eq!(b.per_particle, 32, "{}", b.name);
        assert!(b.size >= 32 * cap as u64, "{}: {} bytes", b.name, b.size);
    }
    let (mut cpu, mut gpu) = both(&ctx, &w);
    for f in 1..=w.scene.frames {
        cpu.step_frame(f).unwrap();
        gpu.step_frame(f).unwrap();
        compare_states(
            &mut cpu,
            &mut gpu,
            f,
            "a short-lived stream through held turbulences",
        );
    }
    let s = gpu.snapshot_now(w.scene.frames).unwrap();
    let top = s
        .live
        .as_ref()
        .and_then(|l| l.ids.iter().max().copied())
        .unwrap_or(0);
    assert!(
        top as usize > 8 * cap,
        "the ids pass the capacity {cap} many times over (the highest live id: {top})"
    );
}
