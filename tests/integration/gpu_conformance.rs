//! GPU kernels against their CPU twins (`softsub::model::grid`, `softsub::backend::cpu`).
//!
//! Run on lavapipe: `VK_DRIVER_FILES=/usr/share/vulkan/icd.d/lvp_icd.x86_64.json cargo
//! test --test integration gpu_conformance::`. With no adapter the tests print a skip
//! message and pass, except when `CI` is set: then they fail (CI must never skip them).
//!
//! Tolerances: keys, counts, prefix sums and the per-bucket sets of the scatter are
//! exact. Forces are compared on the CPU's own sorted state (same neighbour order),
//! so they differ only by the device's rounding (fused multiply-adds, `sqrt`, `cos`,
//! `sin`): `|F_gpu - F_cpu| <= FORCE_REL * (|F_cpu| + mean |F_cpu|) + 1e-6`.
use crate::common;
use common::*;
use softsub::analysis::measures::Measures;
use softsub::backend::cpu::{CpuSolver, WallsT, integrate_particle};
use softsub::backend::gpu::context::GpuContext;
use softsub::backend::gpu::kernels::forces::ForceSpec;
use softsub::backend::gpu::layout::sim_params;
use softsub::backend::gpu::solver::GpuSolver;
use softsub::backend::solver::{Solver, SolverOptions};
use softsub::model::forces::PairRule;
use softsub::model::grid;
use softsub::scene::{InteractionDesc, SceneDesc};
use softsub::world::{Integrator, World, WorldOptions};

/// Relative force tolerance (see the module docs).
const FORCE_REL: f64 = 1e-4;
const SIZES: [usize; 5] = [1, 255, 256, 257, 100_003];

fn gpu() -> Option<GpuContext> {
    common::gpu_or_skip("GPU conformance test")
}

#[derive(Debug, Clone, Copy)]
enum Dist {
    /// Uniform at about one particle per unit volume (cut-off 1.6: ~17 neighbours).
    Uniform,
    /// All in one cell, a few exact duplicates (the coincident-direction fallback).
    OneCell,
    /// Far apart (spacing 10, around negative coordinates too): no neighbours.
    Sparse,
    /// Dense Gaussian-ish clusters with empty space between.
    Clustered,
}
const DISTS: [Dist; 4] = [Dist::Uniform, Dist::OneCell, Dist::Sparse, Dist::Clustered];

fn cloud(d: Dist, n: usize, seed: u64) -> Vec<[f64; 3]> {
    let mut r = Rng(seed.wrapping_mul(0x2545F4914F6CDD1D) ^ n as u64);
    let side = (n as f64).cbrt().max(1.0);
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        let p = match d {
            Dist::Uniform => [r.next() * side, r.next() * side, r.next() * side],
            Dist::OneCell => {
                if k % 17 == 16 {
                    out[k - 1]
                } else {
                    [
                        0.1 + r.next() * 0.5,
                        0.1 + r.next() * 0.5,
                        0.1 + r.next() * 0.5,
                    ]
                }
            }
            Dist::Sparse => [
                (r.next() - 0.5) * 10.0 * side * 2.0,
                (r.next() - 0.5) * 10.0 * side * 2.0,
                (r.next() - 0.5) * 10.0 * side * 2.0,
            ],
            Dist::Clustered => {
                // About 200 particles per cluster, clusters 13 apart on a line of
                // planes (negative coordinates included).
                let clusters = (n / 200).max(1);
                let c = (k % clusters) as f64;
                let centre = [
                    (c % 8.0) * 13.0 - 40.0,
                    ((c / 8.0).floor() % 8.0) * 13.0,
                    -(c / 64.0).floor() * 13.0,
                ];
                let g = |r: &mut Rng| (r.next() + r.next() + r.next() - 1.5) * 1.5;
                [
                    centre[0] + g(&mut r),
                    centre[1] + g(&mut r),
                    centre[2] + g(&mut r),
                ]
            }
        };
        out.push(p);
    }
    out
}

fn world_of(scene: SceneDesc) -> World {
    World::from_scene(scene, WorldOptions::default()).unwrap()
}

/// One fluid, random velocities (so the viscosity term is exercised).
fn one_fluid_world(d: Dist, n: usize) -> World {
    let mut w = world_of(scene([0.0, -9.81, 0.0], vec![fluid("a", cloud(d, n, 1))]));
    randomise_velocities(&mut w);
    w
}

/// Two fluids with a damped fluid-fluid interaction (rule lookup, viscosity, damping).
fn two_fluid_world(d: Dist, n: usize) -> World {
    let pts = cloud(d, n, 2);
    let (a, b) = pts.split_at(n / 2);
    let mut s = scene(
        [0.0, -9.81, 0.0],
        vec![fluid("a", a.to_vec()), fluid("b", b.to_vec())],
    );
    s.fluids[1].viscosity = 0.2;
    s.fluids[1].particle_mass = 2.0;
    s.interactions.fluid_fluid = InteractionDesc {
        damping: 0.3,
        ..s.interactions.fluid_fluid
    };
    let mut w = world_of(s);
    randomise_velocities(&mut w);
    w
}

fn randomise_velocities(w: &mut World) {
    let mut r = Rng(99);
    for v in w.velocities.iter_mut() {
        *v = [r.next() - 0.5, r.next() - 0.5, r.next() - 0.5];
    }
}

fn f32s(v: &[[f64; 3]]) -> Vec<[f32; 3]> {
    v.iter()
        .map(|a| [a[0] as f32, a[1] as f32, a[2] as f32])
        .collect()
}

#[test]
fn keys_counts_prefix_and_scatter_match_the_cpu() {
    let Some(ctx) = gpu() else { return };
    for &n in &SIZES {
        for d in DISTS {
            let w = one_fluid_world(d, n);
            let params = sim_params(&w);
            let pos = f32s(&w.positions);
            let (keys, counts, slots) = alone::hash(&ctx, &params, &pos).unwrap();
            let mut ck = Vec::new();
            grid::compute_keys(&w.grid, &pos, &mut ck);
            assert_eq!(keys, ck, "keys, n={n}, {d:?}");
            let mut cc = Vec::new();
            grid::count_buckets(&w.grid, &ck, &mut cc);
            assert_eq!(counts, cc, "counts, n={n}, {d:?}");
            // Slots: within each bucket, a permutation of 0..count.
            let mut seen = vec![Vec::new(); counts.len()];
            for (i, &k) in keys.iter().enumerate() {
                seen[k as usize].push(slots[i]);
            }
            for (b, s) in seen.iter_mut().enumerate() {
                s.sort_unstable();
                assert!(
                    s.iter().enumerate().all(|(k, &v)| v == k as u32),
                    "slots of bucket {b}, n={n}, {d:?}"
                );
            }
            // Prefix sum over bucket_count + 1 entries (the last is the total).
            let mut with_total = cc.clone();
            with_total.push(0);
            let gs = alone::prefix_sum(&ctx, &with_total).unwrap();
            let mut cs = with_total.clone();
            grid::exclusive_prefix_sum(&mut cs);
            assert_eq!(gs, cs, "prefix sum, n={n}, {d:?}");
            assert_eq!(*gs.last().unwrap() as usize, n);
            // Scatter: the same set of particles per bucket.
            let sorted = alone::scatter(&ctx, &params, &keys, &slots, &gs).unwrap();
            let mut order = Vec::new();
            let mut cursor = Vec::new();
            grid::scatter_order(&ck, &cs[..cs.len() - 1], &mut cursor, &mut order);
            for b in 0..cc.len() {
                let r = cs[b] as usize..cs[b + 1] as usize;
                let mut g = sorted[r.clone()].to_vec();
                let mut c = order[r].to_vec();
                g.sort_unstable();
                c.sort_unstable();
                assert_eq!(g, c, "scatter bucket {b}, n={n}, {d:?}");
            }
        }
    }
}

#[test]
fn prefix_sum_any_size() {
    let Some(ctx) = gpu() else { return };
    let mut r = Rng(7);
    for &n in &[
        1usize,
        2,
        255,
        256,
        257,
        511,
        4_095,
        4_096,
        4_097,
        12_289,
        65_536,
        65_537,
        100_003,
        (1 << 20) + 1,
        // Three levels: more than 4096² elements.
        (1 << 24) + 4_097,
    ] {
        let v: Vec<u32> = (0..n).map(|_| (r.next() * 1000.0) as u32).collect();
        let g = alone::prefix_sum(&ctx, &v).unwrap();
        let mut c = v.clone();
        grid::exclusive_prefix_sum(&mut c);
        assert_eq!(g, c, "n={n}");
    }
    // Wrapping like the CPU.
    let v = vec![u32::MAX, 5, u32::MAX, 7];
    let g = alone::prefix_sum(&ctx, &v).unwrap();
    let mut c = v.clone();
    grid::exclusive_prefix_sum(&mut c);
    assert_eq!(g, c);
}

/// Forces on the CPU's sorted state, GPU vs `CpuSolver<f32>`. Returns the largest
/// error relative to the tolerance's scale.
fn compare_forces(ctx: &GpuContext, w: &World, what: &str) -> f64 {
    let t0 = std::time::Instant::now();
    let mut cpu = CpuSolver::<f32>::new(w.clone(), SolverOptions::default());
    cpu.sort();
    cpu.compute_forces();
    let t_cpu = t0.elapsed();
    let cf = cpu.forces_by_id();
    let (pos, vel, id, starts) = cpu.sorted_state();
    let ent: Vec<u32> = id.iter().map(|&i| w.entity_of[i as usize]).collect();
    let rules: &[PairRule] = &w.rules.rules;
    let gf = alone::forces(
        ctx,
        ForceSpec::of(&w.rules),
        &sim_params(w),
        pos,
        vel,
        &ent,
        id,
        starts,
        rules,
        &w.rules.tables.values,
    )
    .unwrap();
    if pos.len() > 10_000 {
        eprintln!("{what}: cpu {t_cpu:?}, gpu {:?}", t0.elapsed() - t_cpu);
    }
    let n = pos.len();
    let mean: f64 = cf.iter().map(|f| norm(*f)).sum::<f64>() / n.max(1) as f64;
    let mut worst: f64 = 0.0;
    for k in 0..n {
        let c = cf[id[k] as usize];
        let g = gf[k];
        let err = norm([g[0] as f64 - c[0], g[1] as f64 - c[1], g[2] as f64 - c[2]]);
        let scale = FORCE_REL * (norm(c) + mean) + 1e-6;
        worst = worst.max(err / scale);
        assert!(
            err <= scale,
            "{what}: particle {}: gpu {g:?} cpu {c:?} (|err| {err:e} > {scale:e})",
            id[k]
        );
    }
    worst
}

fn norm(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

#[test]
fn forces_match_the_cpu() {
    let Some(ctx) = gpu() else { return };
    let mut worst: f64 = 0.0;
    for &n in &SIZES[..4] {
        for d in DISTS {
            worst = worst.max(compare_forces(
                &ctx,
                &one_fluid_world(d, n),
                &format!("one fluid n={n} {d:?}"),
            ));
            if n > 1 {
                worst = worst.max(compare_forces(
                    &ctx,
                    &two_fluid_world(d, n),
                    &format!("two fluids n={n} {d:?}"),
                ));
            }
        }
    }
    eprintln!("forces: worst error / tolerance = {worst:.3}");
}

#[test]
fn forces_match_the_cpu_large() {
    let Some(ctx) = gpu() else { return };
    let n = SIZES[4];
    for d in [Dist::Uniform, Dist::Sparse, Dist::Clustered] {
        let w = two_fluid_world(d, n);
        compare_forces(&ctx, &w, &format!("two fluids n={n} {d:?}"));
    }
}

#[test]
fn integrate_matches_the_cpu() {
    let Some(ctx) = gpu() else { return };
    let mut s = scene(
        [0.0, -9.81, 0.0],
        vec![fluid("a", cloud(Dist::Uniform, 1000, 3))],
    );
    s.environment = Some(container(8.0, 8.0, 8.0));
    let mut w = world_of(s);
    randomise_velocities(&mut w);
    let walls = w.walls.unwrap();
    let mut r = Rng(5);
    // Some particles start outside the box, some fast, so every wall branch runs.
    let pos: Vec<[f32; 3]> = (0..1000)
        .map(|_| {
            let f = |r: &mut Rng, k: usize| {
                (walls.min[k] - 1.0 + r.next() * (walls.max[k] - walls.min[k] + 2.0)) as f32
            };
            [f(&mut r, 0), f(&mut r, 1), f(&mut r, 2)]
        })
        .collect();
    let vel: Vec<[f32; 3]> = (0..1000)
        .map(|_| {
            [
                (r.next() as f32 - 0.5) * 20.0,
                (r.next() as f32 - 0.5) * 20.0,
                (r.next() as f32 - 0.5) * 20.0,
            ]
        })
        .collect();
    let force: Vec<[f32; 3]> = (0..1000)
        .map(|_| {
            [
                (r.next() as f32 - 0.5) * 40.0,
                (r.next() as f32 - 0.5) * 40.0,
                (r.next() as f32 - 0.5) * 40.0,
            ]
        })
        .collect();
    let ent = vec![0u32; 1000];
    let inv_mass = [1.0f32 / w.entities[0].particle_mass as f32];
    let wt = WallsT::<f32>::new(&walls);
    for integ in [Integrator::Explicit, Integrator::SemiImplicit] {
        let semi = integ == Integrator::SemiImplicit;
        let params = sim_params(&w);
        let (gp, gv) = alone::integrate(
            &ctx, &params, semi, true, &pos, &vel, &ent, &force, &inv_mass,
        )
        .unwrap();
        let g = [
            w.gravity[0] as f32,
            w.gravity[1] as f32,
            w.gravity[2] as f32,
        ];
        for i in 0..1000 {
            let (mut x, mut v) = (pos[i], vel[i]);
            integrate_particle(
                &mut x,
                &mut v,
                force[i],
                inv_mass[0],
                g,
                w.dt as f32,
                integ,
                Some(&wt),
            );
            for k in 0..3 {
                assert!(
                    (gp[i][k] - x[k]).abs() <= 1e-5 * (1.0 + x[k].abs()),
                    "{integ}: pos {i}: {:?} vs {x:?}",
                    gp[i]
                );
                assert!(
                    (gv[i][k] - v[k]).abs() <= 1e-5 * (1.0 + v[k].abs()),
                    "{integ}: vel {i}: {:?} vs {v:?}",
                    gv[i]
                );
            }
        }
    }
}

fn container_world(n: usize, integ_seed: u64) -> World {
    let h = n as f64 / 2.0;
    let pts = lattice([0.5 - h, 0.5, 0.5 - h], [n, n, n], 1.0, 0.1, integ_seed);
    let half = pts.len() / 2;
    let mut s = scene(
        [0.0, -9.81, 0.0],
        vec![
            fluid("a", pts[..half].to_vec()),
            fluid("b", pts[half..].to_vec()),
        ],
    );
    s.environment = Some(container(n as f64 + 1.0, n as f64 + 2.0, n as f64 + 1.0));
    s.interactions.fluid_fluid.damping = 0.2;
    world_of(s)
}

#[test]
fn one_substep_matches_the_cpu() {
    let Some(ctx) = gpu() else { return };
    for integ in [Integrator::Explicit, Integrator::SemiImplicit] {
        let mut w = container_world(9, 4);
        randomise_velocities(&mut w);
        let opts = SolverOptions {
            integrator: integ,
            ..SolverOptions::default()
        };
        let mut cpu = CpuSolver::<f32>::new(w.clone(), opts);
        let mut gpu = GpuSolver::new(
            GpuContext::from_adapter(ctx.adapter.clone()).unwrap(),
            w.clone(),
            opts,
        )
        .unwrap();
        cpu.substep().unwrap();
        gpu.substep().unwrap();
        let cf = cpu.forces_by_id();
        let gf = gpu.forces_by_id().unwrap();
        let mean: f64 = cf.iter().map(|f| norm(*f)).sum::<f64>() / cf.len() as f64;
        for i in 0..cf.len() {
            let err = norm([
                gf[i][0] - cf[i][0],
                gf[i][1] - cf[i][1],
                gf[i][2] - cf[i][2],
            ]);
            assert!(
                err <= FORCE_REL * (norm(cf[i]) + mean) + 1e-6,
                "{integ}: force {i}: {:?} vs {:?}",
                gf[i],
                cf[i]
            );
        }
        let (gids, gstarts) = gpu.sorted_ids_and_starts().unwrap();
        let (_, _, cids, cstarts) = cpu.sorted_state();
        assert_eq!(gstarts, cstarts, "bucket starts");
        let mut a = gids.clone();
        a.sort_unstable();
        assert_eq!(
            a,
            (0..cids.len() as u32).collect::<Vec<_>>(),
            "ids survive the sort"
        );
        let cs = cpu.snapshot_now(0).unwrap();
        let gs = gpu.snapshot_now(0).unwrap();
        for i in 0..cs.positions.len() {
            for k in 0..3 {
                let (x, y) = (gs.positions[i][k], cs.positions[i][k]);
                assert!(
                    (x - y).abs() <= 1e-5 * (1.0 + y.abs()),
                    "{integ}: pos {i}: {x} vs {y}"
                );
                let (x, y) = (gs.velocities[i][k], cs.velocities[i][k]);
                assert!(
                    (x - y).abs() <= 1e-4 * (1.0 + y.abs()),
                    "{integ}: vel {i}: {x} vs {y}"
                );
            }
        }
    }
}

#[test]
fn multi_frame_run_matches_the_cpu_in_aggregate() {
    let Some(ctx) = gpu() else { return };
    let w = container_world(12, 8);
    let opts = SolverOptions::default();
    let mut cpu = CpuSolver::<f32>::new(w.clone(), opts);
    let mut gpu = GpuSolver::new(
        GpuContext::from_adapter(ctx.adapter.clone()).unwrap(),
        w.clone(),
        opts,
    )
    .unwrap();
    let frames = 12;
    // Snapshots requested every frame, collected without waiting, then all at the end.
    let mut got = Vec::new();
    for f in 1..=frames {
        cpu.step_frame(f).unwrap();
        gpu.step_frame(f).unwrap();
        gpu.request_snapshot(f).unwrap();
        got.extend(gpu.take_snapshots(false).unwrap());
    }
    got.extend(gpu.take_snapshots(true).unwrap());
    assert_eq!(
        got.iter().map(|s| s.frame).collect::<Vec<_>>(),
        (1..=frames).collect::<Vec<_>>()
    );
    let gs = got.pop().unwrap();
    let cs = cpu.snapshot_now(frames).unwrap();
    let (gm, cm) = (Measures::of(&w, &gs), Measures::of(&w, &cs));
    let ext = cm.extent();
    let size = ext.iter().cloned().fold(0.0, f64::max);
    eprintln!("gpu {gm:?}\ncpu {cm:?}");
    for (k, e) in ext.iter().enumerate() {
        assert!(
            (gm.centre_of_mass[k] - cm.centre_of_mass[k]).abs() <= 1e-3 * size,
            "centre of mass"
        );
        assert!((gm.extent()[k] - e).abs() <= 1e-2 * size, "extent");
    }
    let ke = cm.kinetic_energy.max(1e-9);
    assert!(
        (gm.kinetic_energy - cm.kinetic_energy).abs() <= 2e-2 * ke,
        "kinetic energy {} vs {}",
        gm.kinetic_energy,
        cm.kinetic_energy
    );
}

#[test]
fn too_big_a_scene_is_refused_naming_the_limit() {
    let Some(ctx) = gpu() else { return };
    let w = one_fluid_world(Dist::Sparse, 1000);
    let mut limits = ctx.limits.clone();
    limits.max_storage_buffer_binding_size = 1000 * 16 - 4;
    let e = softsub::backend::gpu::buffers::BufferPlan::of(&w)
        .check_limits(&limits)
        .unwrap_err()
        .to_string();
    assert!(e.contains("max_storage_buffer_binding_size"), "{e}");
    limits.max_buffer_size = 1000;
    let e = softsub::backend::gpu::buffers::BufferPlan::of(&w)
        .check_limits(&limits)
        .unwrap_err()
        .to_string();
    assert!(e.contains("max_buffer_size"), "{e}");
}

#[test]
fn backend_gpu_uses_the_gpu_and_auto_refuses_software_adapters() {
    let Some(ctx) = gpu() else { return };
    use softsub::backend::factory::create_solver;
    use softsub::backend::solver::Backend;
    let w = one_fluid_world(Dist::Uniform, 300);
    let opts = |backend| SolverOptions {
        backend,
        ..SolverOptions::default()
    };
    let s = create_solver(w.clone(), opts(Backend::Gpu)).unwrap();
    assert!(s.describe().starts_with("gpu"), "{}", s.describe());
    let hardware = softsub::backend::gpu::context::is_hardware(&ctx.info);
    let s = create_solver(w.clone(), opts(Backend::Auto)).unwrap();
    let want = if hardware { "gpu" } else { "cpu" };
    assert!(s.describe().starts_with(want), "{}", s.describe());
    // f64 is CPU only: `--backend gpu` refuses it with a GPU error.
    let f64_opts = SolverOptions {
        precision: softsub::backend::solver::Precision::F64,
        ..opts(Backend::Gpu)
    };
    assert!(create_solver(w, f64_opts).is_err());
}

#[test]
fn the_run_loop_drives_the_gpu_solver() {
    let Some(ctx) = gpu() else { return };
    let w = container_world(10, 11);
    let mut gpu = GpuSolver::new(
        GpuContext::from_adapter(ctx.adapter.clone()).unwrap(),
        w.clone(),
        SolverOptions::default(),
    )
    .unwrap();
    let config = softsub::run::RunConfig {
        frames: 10,
        layout: None,
        check_every: 1,
    };
    let summary = softsub::run::simulate(&mut gpu, config, |_| {}).unwrap();
    assert_eq!(summary.frames, 10);
    eprintln!(
        "run loop on {}: {} particles, {:.3e} particle-substeps/s",
        ctx.info.name, summary.particles, summary.particle_substeps_per_second
    );
    // Same final state as the CPU, in aggregate.
    let mut cpu = CpuSolver::<f32>::new(w.clone(), SolverOptions::default());
    for f in 1..=10 {
        cpu.step_frame(f).unwrap();
    }
    let (gm, cm) = (
        Measures::of(&w, &gpu.snapshot_now(10).unwrap()),
        Measures::of(&w, &cpu.snapshot_now(10).unwrap()),
    );
    for k in 0..3 {
        assert!((gm.centre_of_mass[k] - cm.centre_of_mass[k]).abs() <= 1e-2);
    }
}

/// Each kernel run alone on uploaded inputs ([`softsub::backend::gpu::kernel::PerElement::run_alone`]),
/// its outputs read back: what the tests above compare against the CPU.
mod alone {
    use bytemuck::cast_slice;
    use softsub::backend::error::GpuError;
    use softsub::backend::gpu::buffers::{BufferPlan, ParticleSet};
    use softsub::backend::gpu::context::GpuContext;
    use softsub::backend::gpu::kernels::forces::{ForceSpec, ForcesKernel, ListBindings};
    use softsub::backend::gpu::kernels::hash::HashKernel;
    use softsub::backend::gpu::kernels::integrate::IntegrateKernel;
    use softsub::backend::gpu::kernels::prefix_sum::{self, PrefixSum};
    use softsub::backend::gpu::kernels::scatter::ScatterKernel;
    use softsub::backend::gpu::layout::{SimParams, to_vec4};
    use softsub::model::forces::PairRule;

    /// What [`hash`] returns: `(keys, counts, slots)`.
    pub type KeysCountsSlots = (Vec<u32>, Vec<u32>, Vec<u32>);

    /// `(keys, counts, slots)` of `positions`; `counts` has `bucket_count` entries.
    pub fn hash(
        ctx: &GpuContext,
        params: &SimParams,
        positions: &[[f32; 3]],
    ) -> Result<KeysCountsSlots, GpuError> {
        let k = HashKernel::new(ctx)?;
        let n = positions.len();
        let buckets = params.bucket_count as usize;
        let pb = ctx.uniform("params", bytemuck::bytes_of(params));
        let pos = ctx.storage_init("pos", cast_slice(&to_vec4(positions)));
        let keys = ctx.storage("keys", n as u64 * 4);
        let slots = ctx.storage("slots", n as u64 * 4);
        let counts = ctx.storage("counts", (buckets as u64 + 1) * 4);
        let bg = k.kernel.bind(
            ctx,
            &[
                ("P", &pb),
                ("pos", &pos),
                ("keys", &keys),
                ("slots", &slots),
                ("counts", &counts),
            ],
        )?;
        k.main.run_alone(ctx, &bg, n as u32)?;
        let keys = ctx.read_u32(&keys, n)?;
        let counts = ctx.read_u32(&counts, buckets)?;
        let slots = ctx.read_u32(&slots, n)?;
        Ok((keys, counts, slots))
    }

    /// The exclusive prefix sum of `values`.
    pub fn prefix_sum(ctx: &GpuContext, values: &[u32]) -> Result<Vec<u32>, GpuError> {
        let k = PrefixSum::new(ctx)?;
        let data = ctx.storage_init("scan data", cast_slice(values));
        let n = values.len() as u32;
        let mut levels = BufferPlan::default();
        prefix_sum::add_levels(&mut levels, "scan", n);
        let buffers = levels.allocate(ctx);
        let plan = k.plan(ctx, &data, n, &buffers, "scan")?;
        ctx.submit_pass(|pass| k.record(ctx, pass, &plan));
        ctx.read_u32(&data, values.len())
    }

    /// Scatters ids `0..n` (with keys, slots and the bucket starts given) and returns
    /// the ids in sorted order.
    pub fn scatter(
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
        k.main.run_alone(ctx, &bg, n as u32)?;
        ctx.read_u32(&dst.id, n)
    }

    /// The forces of the cell walk (`main`) on an already sorted state (`starts` has
    /// `bucket_count + 1` entries), in sorted order.
    #[allow(clippy::too_many_arguments)]
    pub fn forces(
        ctx: &GpuContext,
        spec: ForceSpec,
        params: &SimParams,
        pos: &[[f32; 3]],
        vel: &[[f32; 3]],
        ent: &[u32],
        id: &[u32],
        starts: &[u32],
        rules: &[PairRule],
        tables: &[f32],
    ) -> Result<Vec<[f32; 3]>, GpuError> {
        let k = ForcesKernel::new(ctx, spec)?;
        let n = pos.len();
        let pb = ctx.uniform("params", bytemuck::bytes_of(params));
        let set = ParticleSet::new(ctx, "sorted", n);
        set.write(ctx, &to_vec4(pos), &to_vec4(vel), ent, id);
        let sb = ctx.storage_init("starts", cast_slice(starts));
        let rb = ctx.storage_init("rules", cast_slice(rules));
        let tb = ctx.storage_init("tables", cast_slice(tables));
        let fb = ctx.storage("force", n as u64 * 16);
        let lp = ctx.uniform("list params", bytemuck::bytes_of(params));
        let lq = ctx.uniform("list settings", &[0u8; 16]);
        let ph = ctx.storage("list placeholder", 4);
        let list = ListBindings::placeholders(&lp, &lq, &ph);
        let bg = k.bind(ctx, &pb, &set, &sb, &rb, &tb, &fb, list)?;
        k.main.run_alone(ctx, &bg, n as u32)?;
        let bytes = ctx.read_back(&fb, n as u64 * 16)?;
        let v: &[[f32; 4]] = cast_slice(&bytes[..n * 16]);
        Ok(v.iter().map(|a| [a[0], a[1], a[2]]).collect())
    }

    /// What [`integrate`] returns: `(positions, velocities)`.
    pub type PosVel = (Vec<[f32; 3]>, Vec<[f32; 3]>);

    /// One integration step of `(pos, vel)`.
    #[allow(clippy::too_many_arguments)]
    pub fn integrate(
        ctx: &GpuContext,
        params: &SimParams,
        semi_implicit: bool,
        walls: bool,
        pos: &[[f32; 3]],
        vel: &[[f32; 3]],
        ent: &[u32],
        force: &[[f32; 3]],
        inv_mass: &[f32],
    ) -> Result<PosVel, GpuError> {
        let k = IntegrateKernel::new(ctx, semi_implicit, walls)?;
        let n = pos.len();
        let pb = ctx.uniform("params", bytemuck::bytes_of(params));
        let p = ctx.storage_init("pos", cast_slice(&to_vec4(pos)));
        let v = ctx.storage_init("vel", cast_slice(&to_vec4(vel)));
        let eb = ctx.storage_init("ent", cast_slice(ent));
        let fb = ctx.storage_init("force", cast_slice(&to_vec4(force)));
        let mb = ctx.storage_init("inv mass", cast_slice(inv_mass));
        let bg = k.bind(ctx, &pb, &p, &v, &eb, &fb, &mb)?;
        k.main.run_alone(ctx, &bg, n as u32)?;
        let conv = |b: Vec<u8>| -> Vec<[f32; 3]> {
            let v: &[[f32; 4]] = cast_slice(&b[..n * 16]);
            v.iter().map(|a| [a[0], a[1], a[2]]).collect()
        };
        Ok((
            conv(ctx.read_back(&p, n as u64 * 16)?),
            conv(ctx.read_back(&v, n as u64 * 16)?),
        ))
    }
}
