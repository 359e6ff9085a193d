//! CPU substep throughput: particle-substeps per second at 10k–100k particles
//! (interaction distance 1.6 × spacing), gather against pair-once, f32 and f64.
//!
//! `cargo bench --bench cpu_substep` — criterion reports "elem/s", which here is
//! particle-substeps per second. Target (issue 2): >= 1e7 at 100k particles on 2 cores.
//!
//! `lattice_100k`: the LAMMPS comparison's lattice (`benches/lattice-100k.scene`) at
//! rest and moving (T = 0.5), each solver evolving across iterations: `listed` is the
//! substep as run (Verlet list, rebuilt when some particle moved half the skin),
//! `search` the per-substep sort and grid search it replaced. Set `RAYON_NUM_THREADS`
//! for the thread count.

mod common;
use common::{bench_cpu_substep, bench_evolving, block_scene, lattice_world, primed_cpu};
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
    // The lattice at rest: the force pass alone, through the list (built once) and
    // through the per-substep grid search.
    let lattice = lattice_world(0.0);
    let mut l = CpuSolver::<f32>::new(lattice, SolverOptions::default());
    l.compute_forces_listed();
    group.bench_function("lattice_forces_listed", |b| {
        b.iter(|| l.compute_forces_listed())
    });
    group.bench_function("lattice_forces_search", |b| b.iter(|| l.compute_forces()));
    group.finish();
}

fn lattice(c: &mut Criterion) {
    let mut group = c.benchmark_group("lattice_100k");
    group.sample_size(10);
    for (case, temperature) in [("rest", 0.0), ("moving", 0.5)] {
        let world = lattice_world(temperature);
        group.throughput(Throughput::Elements(world.particle_count() as u64));
        let mut listed = CpuSolver::<f32>::new(world.clone(), SolverOptions::default());
        listed.substep().expect("substep");
        let (s0, r0) = (1u64, listed.list_rebuilds());
        let mut steps = s0;
        group.bench_function(BenchmarkId::new("listed", case), |b| {
            bench_evolving(b, &mut listed, |s| {
                s.substep().expect("substep");
                steps += 1;
            })
        });
        eprintln!(
            "lattice_100k/listed/{case}: {} list builds in {steps} substeps, list {} B/particle",
            listed.list_rebuilds() - r0 + 1,
            listed.list_bytes() / world.particle_count()
        );
        let mut search = CpuSolver::<f32>::new(world, SolverOptions::default());
        search.sort();
        group.bench_function(BenchmarkId::new("search", case), |b| {
            bench_evolving(b, &mut search, |s| {
                s.sort();
                s.compute_forces();
                s.integrate();
            })
        });
    }
    group.finish();
}

criterion_group!(benches, substep, passes, lattice);
criterion_main!(benches);
