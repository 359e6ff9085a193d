//! GPU against CPU in the same run: particle-substeps per second (criterion's
//! "elements" throughput) and bytes per particle, for 10k..1M particles.
//!
//! `cargo bench --bench gpu_vs_cpu`. By default 10k and 100k particles (lavapipe is
//! slow); `SOFTSUB_BENCH_MAX=1000000` adds 1M. With no adapter only the CPU runs.
//!
//! `lattice_100k/<backend>/<rest|moving>`: the LAMMPS comparison's lattice
//! (`benches/lattice-100k.scene`, moving: T = 0.5), one solver of each backend evolving
//! across iterations (so the Verlet lists' rebuilds are amortised as in a run), one
//! frame of 8 substeps per iteration; the GPU's list rebuilds are printed. Run it twice
//! for A B A B (`-- lattice_100k`).

mod common;
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use softsub::backend::gpu::context::GpuContext;
use softsub::backend::gpu::solver::GpuSolver;
use softsub::backend::memory::memory_estimate;
use softsub::backend::solver::{Solver, SolverOptions};
use softsub::world::{World, WorldOptions};
use std::time::Duration;

/// The shared benchmark block of about `n` particles.
fn world(n: usize) -> World {
    World::from_scene(common::block_scene(n), WorldOptions::default()).expect("bench scene")
}

fn sizes() -> Vec<usize> {
    let max: usize = std::env::var("SOFTSUB_BENCH_MAX")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(100_000);
    [10_000, 100_000, 1_000_000]
        .into_iter()
        .filter(|&n| n <= max)
        .collect()
}

fn bench(c: &mut Criterion) {
    let adapter = match GpuContext::new(false) {
        Ok(ctx) => Some(ctx.adapter.clone()),
        Err(e) => {
            eprintln!("no GPU adapter ({e}); benchmarking the CPU only");
            None
        }
    };
    let mut group = c.benchmark_group("substep");
    group.sample_size(10);
    group.warm_up_time(Duration::from_secs(1));
    group.measurement_time(Duration::from_secs(4));
    for n in sizes() {
        let w = world(n);
        let n = w.particle_count();
        let opts = SolverOptions::default();
        eprintln!(
            "{n} particles: cpu {} bytes/particle, gpu {} bytes/particle",
            memory_estimate(&w, &opts).per_particle,
            softsub::backend::gpu::buffers::BufferPlan::of(&w).bytes_per_particle()
        );
        group.throughput(Throughput::Elements(n as u64));
        let cpu = common::primed_cpu::<f32>(&w, opts);
        group.bench_function(BenchmarkId::new("cpu", n), |b| {
            common::bench_cpu_substep(b, &cpu)
        });
        if let Some(a) = &adapter {
            let ctx = GpuContext::from_adapter(a.clone()).expect("device");
            let name = ctx.info.name.clone();
            let mut gpu = GpuSolver::new(ctx, w.clone(), opts).expect("gpu solver");
            let passes = gpu.profile_substep().expect("profile");
            eprintln!("{n} particles on {name}, one substep pass by pass: {passes:?}");
            group.bench_function(BenchmarkId::new(format!("gpu {name}"), n), |b| {
                common::bench_gpu_substeps(b, a, &w, opts)
            });
        }
    }
    group.finish();
}

fn lattice(c: &mut Criterion) {
    let adapter = GpuContext::new(false).ok().map(|ctx| ctx.adapter.clone());
    let mut group = c.benchmark_group("lattice_100k");
    group.sample_size(10);
    group.warm_up_time(Duration::from_secs(1));
    group.measurement_time(Duration::from_secs(6));
    for (case, temperature) in [("rest", 0.0), ("moving", 0.5)] {
        let w = common::lattice_world(temperature);
        let n = w.particle_count() as u64;
        let substeps = 8u32;
        group.throughput(Throughput::Elements(n * substeps as u64));
        let opts = SolverOptions::default();
        let mut cpu = softsub::backend::cpu::CpuSolver::<f32>::new(w.clone(), opts);
        cpu.substep().expect("substep");
        group.bench_function(BenchmarkId::new("cpu", case), |b| {
            common::bench_evolving(b, &mut cpu, |s| {
                for _ in 0..substeps {
                    s.substep().expect("substep");
                }
            })
        });
        let Some(a) = &adapter else { continue };
        let ctx = GpuContext::from_adapter(a.clone()).expect("device");
        let mut gpu = GpuSolver::new(ctx, w, opts).expect("gpu solver");
        gpu.run_substeps(1).expect("substep");
        gpu.context().wait().expect("wait");
        let mut steps = 1u64;
        group.bench_function(BenchmarkId::new("gpu", case), |b| {
            common::bench_evolving(b, &mut gpu, |s| {
                s.run_substeps(substeps).expect("substeps");
                s.context().wait().expect("wait");
                steps += substeps as u64;
            })
        });
        if let Ok(Some(st)) = gpu.list_stats() {
            eprintln!(
                "lattice_100k/gpu/{case}: {} list builds in {steps} substeps, {} slots, {} particles overflowed at the last",
                st.rebuilds, st.slots, st.overflowed
            );
        }
    }
    group.finish();
}

criterion_group!(benches, bench, lattice);
criterion_main!(benches);
