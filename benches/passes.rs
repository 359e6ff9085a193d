//! What each pass costs, how the whole substep grows with N, and what a scene pays for
//! what it does not use (issue 5).
//!
//! `cargo bench --bench passes`. Groups:
//! - `cpu_pass/<pass>/100k`: sort (hash + count + prefix sum + scatter), forces,
//!   integrate, readback (a snapshot by id);
//! - `gpu_pass` (printed): the GPU substep pass by pass, one submission each, and the
//!   readback of a frame (request + wait), on the first adapter, for the shared block
//!   and the LAMMPS comparison's lattice (`benches/lattice-100k.scene`); a substep
//!   without a rebuild of the Verlet list and one with (forced);
//! - `scaling/<backend>/N`: one whole substep for N = 10k … 2M (GPU up to
//!   `SOFTSUB_BENCH_MAX`, default 100k: lavapipe is slow);
//! - `specialise/<case>`: the forces pass at 100k with and without viscosity, one fluid
//!   against the same particles as two fluids (the pair dictionary), and the substep
//!   without objects against one with a dynamic body far away (the rigid passes).
//!
//! Criterion's "elem/s" is particle-substeps (or particle-passes) per second.

mod common;
use common::{bench_cpu_substep, bench_gpu_substeps, block_scene, primed_cpu, two_fluid_block};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use softsub::backend::cpu::CpuSolver;
use softsub::backend::gpu::context::GpuContext;
use softsub::backend::gpu::solver::GpuSolver;
use softsub::backend::solver::{Solver, SolverOptions};
use softsub::scene::{ObjectDesc, ObjectShape, SceneDesc};
use softsub::world::{World, WorldOptions};
use std::time::{Duration, Instant};

fn world(scene: SceneDesc) -> World {
    World::from_scene(scene, WorldOptions::default()).expect("bench scene")
}

fn gpu_max() -> usize {
    std::env::var("SOFTSUB_BENCH_MAX")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(100_000)
}

fn cpu_passes(c: &mut Criterion) {
    let mut g = c.benchmark_group("cpu_pass");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    let w = world(block_scene(100_000));
    g.throughput(Throughput::Elements(w.particle_count() as u64));
    let mut s = CpuSolver::<f32>::new(w, SolverOptions::default());
    s.substep().expect("substep");
    g.bench_function("sort/100k", |b| b.iter(|| s.sort()));
    g.bench_function("forces/100k", |b| b.iter(|| s.compute_forces()));
    g.bench_function("integrate/100k", |b| b.iter(|| s.integrate()));
    g.bench_function("readback/100k", |b| {
        b.iter(|| s.snapshot_now(1).expect("snapshot"))
    });
    g.finish();
}

fn gpu_passes(_c: &mut Criterion) {
    let Ok(ctx) = GpuContext::new(false) else {
        eprintln!("gpu_pass: no GPU adapter, skipped");
        return;
    };
    let adapter = ctx.adapter.clone();
    drop(ctx);
    for (what, w) in [
        ("block", world(block_scene(100_000))),
        ("lattice", common::lattice_world(0.0)),
    ] {
        gpu_profile(&adapter, what, w);
    }
}

/// Prints the best of 5 of each pass of one substep of `w` (and of the readback).
fn gpu_profile(adapter: &wgpu::Adapter, what: &str, w: World) {
    let Ok(ctx) = GpuContext::from_adapter(adapter.clone()) else {
        return;
    };
    let name = ctx.info.name.clone();
    let n = w.particle_count();
    let Ok(mut gpu) = GpuSolver::new(ctx, w, SolverOptions::default()) else {
        return;
    };
    // The first substep builds the list (where it runs): the best of 5 later ones
    // times the substep without a rebuild, the best of 3 forced ones with it.
    gpu.profile_substep().expect("profile");
    let best_of = |gpu: &mut GpuSolver, k: usize, rebuild: bool| {
        let mut best: Vec<(&'static str, Duration)> = Vec::new();
        for _ in 0..k {
            if rebuild {
                gpu.force_rebuild();
            }
            let passes = gpu.profile_substep().expect("profile");
            if best.is_empty() {
                best = passes;
            } else {
                for (b, p) in best.iter_mut().zip(passes) {
                    b.1 = b.1.min(p.1);
                }
            }
        }
        best
    };
    let best = best_of(&mut gpu, 5, false);
    let rebuilt = best_of(&mut gpu, 3, true);
    let mut readback = Duration::MAX;
    for f in 0..5 {
        let t = Instant::now();
        gpu.snapshot_now(f).expect("snapshot");
        readback = readback.min(t.elapsed());
    }
    eprintln!("gpu_pass on {name}, {what}, {n} particles, best of 5, one submission per pass:");
    eprintln!("  {:>12}  {:>9}  {:>12}", "pass", "substep", "with rebuild");
    for ((pass, t), (_, r)) in best.iter().zip(&rebuilt) {
        eprintln!(
            "  {pass:>12}: {:>9.3}  {:>9.3} ms",
            t.as_secs_f64() * 1e3,
            r.as_secs_f64() * 1e3
        );
    }
    eprintln!(
        "  {:>12}: {:>9.3} ms",
        "readback",
        readback.as_secs_f64() * 1e3
    );
}

fn scaling(c: &mut Criterion) {
    let mut g = c.benchmark_group("scaling");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    let gpu = GpuContext::new(false).ok().map(|c| c.adapter.clone());
    for n in [10_000usize, 100_000, 500_000, 2_000_000] {
        let w = world(block_scene(n));
        let count = w.particle_count();
        g.throughput(Throughput::Elements(count as u64));
        let s = primed_cpu::<f32>(&w, SolverOptions::default());
        g.bench_function(BenchmarkId::new("cpu", count), |b| bench_cpu_substep(b, &s));
        if let Some(a) = gpu.as_ref().filter(|_| n <= gpu_max()) {
            g.bench_function(BenchmarkId::new("gpu", count), |b| {
                bench_gpu_substeps(b, a, &w, SolverOptions::default())
            });
        }
    }
    g.finish();
}

fn specialise(c: &mut Criterion) {
    let mut g = c.benchmark_group("specialise");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    let base = block_scene(100_000);
    let mut no_visc = base.clone();
    no_visc.fluids[0].viscosity = 0.0;
    let mut with_body = base.clone();
    with_body.objects.push(ObjectDesc {
        name: "far".into(),
        shape: ObjectShape::Sphere { radius: 1.0 },
        particle_size: 0.5,
        uniform_scale: 1.0,
        initial_position: [0.0, 120.0, 0.0],
        initial_rotation: [0.0; 3],
        initial_linear_velocity: [0.0; 3],
        initial_angular_velocity: [0.0; 3],
        normal_attenuation: 0.5,
        tangent_attenuation: 0.9,
        mass: 1.0,
        is_dynamic: true,
        colour: ObjectDesc::default_colour(),
    });
    for (name, scene) in [
        ("forces/one fluid, viscosity", base.clone()),
        ("forces/one fluid, no viscosity", no_visc),
        (
            "forces/two fluids (pair dictionary)",
            two_fluid_block(100_000),
        ),
    ] {
        let w = world(scene);
        g.throughput(Throughput::Elements(w.particle_count() as u64));
        let mut s = CpuSolver::<f32>::new(w, SolverOptions::default());
        s.substep().expect("substep");
        g.bench_function(name, |b| b.iter(|| s.compute_forces()));
    }
    for (name, scene) in [
        ("substep/no objects", base),
        ("substep/one dynamic body", with_body),
    ] {
        let w = world(scene);
        g.throughput(Throughput::Elements(w.particle_count() as u64));
        let s = primed_cpu::<f32>(&w, SolverOptions::default());
        g.bench_function(name, |b| bench_cpu_substep(b, &s));
    }
    g.finish();
}

criterion_group!(benches, cpu_passes, gpu_passes, scaling, specialise);
criterion_main!(benches);
