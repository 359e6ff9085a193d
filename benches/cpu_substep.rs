//! CPU substep throughput: particle-substeps per second at 10k–100k particles
//! (interaction distance 1.6 × spacing), gather against pair-once, f32 and f64.
//!
//! `cargo bench --bench cpu_substep` — criterion reports "elem/s", which here is
//! particle-substeps per second. Target (issue 2): >= 1e7 at 100k particles on 2 cores.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use softsub::cpu_solver::CpuSolver;
use softsub::scene::*;
use softsub::solver::{PairMode, Solver, SolverOptions};
use softsub::world::{World, WorldOptions};

/// A jittered cubic block of about `n` particles at spacing 1 (FiniteDistance 1,
/// InteractionDistance 1.6) resting in a container under gravity.
pub fn block_scene(n: usize) -> SceneDesc {
    let side = (n as f64).cbrt().round() as usize;
    let mut positions = Vec::with_capacity(side * side * side);
    let mut s = 12345u64;
    let mut jitter = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 0.2
    };
    for k in 0..side {
        for j in 0..side {
            for i in 0..side {
                positions.push([
                    i as f64 - side as f64 / 2.0 + jitter(),
                    j as f64 + 0.5 + jitter(),
                    k as f64 - side as f64 / 2.0 + jitter(),
                ]);
            }
        }
    }
    SceneDesc {
        name: "bench".into(),
        frames_per_second: 24.0,
        frames: 1,
        substeps: 8,
        camera: None,
        environment: Some(EnvironmentDesc {
            width: side as f64 * 3.0,
            height: side as f64 * 3.0,
            depth: side as f64 * 3.0,
            reflective: true,
            normal_attenuation: 0.5,
            tangent_attenuation: 0.9,
        }),
        gravity: [0.0, -9.81, 0.0],
        interactions: InteractionsDesc::default(),
        fluids: vec![FluidDesc {
            name: "dough".into(),
            function: ForceFunctionDesc {
                shape: FunctionShape::LennardJones {
                    amplitude: 2.0,
                    finite_distance: 1.0,
                },
                distance: 1.6,
                minimum_force: -2.0,
                maximum_force: 20.0,
            },
            viscosity: 0.5,
            initial_speed: [0.0; 3],
            particle_size: 1.0,
            colour: [1.0; 3],
            particle_mass: 1.0,
            positions,
        }],
        objects: Vec::new(),
    }
}

pub fn substep(c: &mut Criterion) {
    let mut group = c.benchmark_group("cpu_substep");
    group.sample_size(10);
    for n in [10_000usize, 100_000] {
        let world =
            World::from_scene(block_scene(n), WorldOptions::default()).expect("bench scene");
        let count = world.particle_count();
        group.throughput(Throughput::Elements(count as u64));
        for mode in [PairMode::Gather, PairMode::PairOnce] {
            let opts = SolverOptions {
                pair_mode: mode,
                ..Default::default()
            };
            let mut f32s = CpuSolver::<f32>::new(world.clone(), opts);
            group.bench_function(BenchmarkId::new(format!("f32/{mode:?}"), count), |b| {
                b.iter(|| f32s.substep().expect("substep"))
            });
        }
        let mut f64s = CpuSolver::<f64>::new(world.clone(), SolverOptions::default());
        group.bench_function(BenchmarkId::new("f64/Gather", count), |b| {
            b.iter(|| f64s.substep().expect("substep"))
        });
    }
    group.finish();
}

fn passes(c: &mut Criterion) {
    let mut group = c.benchmark_group("cpu_pass_100k");
    group.sample_size(10);
    let world =
        World::from_scene(block_scene(100_000), WorldOptions::default()).expect("bench scene");
    group.throughput(Throughput::Elements(world.particle_count() as u64));
    let mut s = CpuSolver::<f32>::new(world, SolverOptions::default());
    s.substep().expect("substep");
    group.bench_function("sort", |b| b.iter(|| s.sort()));
    group.bench_function("forces", |b| b.iter(|| s.compute_forces()));
    group.bench_function("integrate", |b| b.iter(|| s.integrate()));
    group.finish();
}

criterion_group!(benches, substep, passes);
criterion_main!(benches);
