//! CPU substep throughput: particle-substeps per second at 10k–100k particles
//! (interaction distance 1.6 × spacing), gather against pair-once, f32 and f64.
//!
//! `cargo bench --bench cpu_substep` — criterion reports "elem/s", which here is
//! particle-substeps per second. Target (issue 2): >= 1e7 at 100k particles on 2 cores.

mod common;
use common::block_scene;
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use softsub::cpu_solver::CpuSolver;
use softsub::solver::{PairMode, Solver, SolverOptions};
use softsub::world::{World, WorldOptions};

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
