//! CPU substep throughput: particle-substeps per second at 10k–100k particles
//! (interaction distance 1.6 × spacing), gather against pair-once, f32 and f64.
//!
//! `cargo bench --bench cpu_substep` — criterion reports "elem/s", which here is
//! particle-substeps per second. Target (issue 2): >= 1e7 at 100k particles on 2 cores.

mod common;
use common::{bench_cpu_substep, block_scene, primed_cpu};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use softsub::backend::cpu::CpuSolver;
use softsub::backend::solver::{PairMode, Solver, SolverOptions};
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
            let f32s = primed_cpu::<f32>(&world, opts);
            group.bench_function(BenchmarkId::new(format!("f32/{mode:?}"), count), |b| {
                bench_cpu_substep(b, &f32s)
            });
        }
        let f64s = primed_cpu::<f64>(&world, SolverOptions::default());
        group.bench_function(BenchmarkId::new("f64/PairOnce", count), |b| {
            bench_cpu_substep(b, &f64s)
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
