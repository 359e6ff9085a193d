//! GPU against CPU in the same run: particle-substeps per second (criterion's
//! "elements" throughput) and bytes per particle, for 10k..1M particles.
//!
//! `cargo bench --bench gpu_vs_cpu`. By default 10k and 100k particles (lavapipe is
//! slow); `SOFTSUB_BENCH_MAX=1000000` adds 1M. With no adapter only the CPU runs.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use softsub::cpu_solver::CpuSolver;
use softsub::gpu::context::GpuContext;
use softsub::gpu::solver::GpuSolver;
use softsub::scene::*;
use softsub::solver::{Solver, SolverOptions, memory_estimate};
use softsub::world::{World, WorldOptions};
use std::time::{Duration, Instant};

/// A jittered cubic block of about `n` particles at spacing 1 in a container, under
/// gravity, with the spec's example fluid.
fn world(n: usize) -> World {
    let side = (n as f64).cbrt().ceil() as usize;
    let mut seed = 0x9E37_79B9_7F4A_7C15u64;
    let mut rnd = || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let h = side as f64 / 2.0;
    let mut positions = Vec::with_capacity(n);
    'outer: for k in 0..side {
        for j in 0..side {
            for i in 0..side {
                if positions.len() == n {
                    break 'outer;
                }
                positions.push([
                    i as f64 - h + 0.1 * (rnd() - 0.5),
                    j as f64 + 0.5 + 0.1 * (rnd() - 0.5),
                    k as f64 - h + 0.1 * (rnd() - 0.5),
                ]);
            }
        }
    }
    let fluid = FluidDesc {
        name: "bench".into(),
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
    };
    let scene = SceneDesc {
        name: "bench".into(),
        frames_per_second: 24.0,
        frames: 1,
        substeps: 8,
        camera: None,
        environment: Some(EnvironmentDesc {
            width: side as f64 + 2.0,
            height: side as f64 * 2.0,
            depth: side as f64 + 2.0,
            reflective: true,
            normal_attenuation: 0.5,
            tangent_attenuation: 0.9,
        }),
        gravity: [0.0, -9.81, 0.0],
        interactions: InteractionsDesc::default(),
        fluids: vec![fluid],
        objects: Vec::new(),
    };
    World::from_scene(scene, WorldOptions::default()).expect("bench scene")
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
        let opts = SolverOptions::default();
        eprintln!(
            "{n} particles: cpu {} bytes/particle, gpu {} bytes/particle",
            memory_estimate(&w, &opts).per_particle,
            softsub::gpu::gpu_bytes_per_particle(&w)
        );
        group.throughput(Throughput::Elements(n as u64));
        let mut cpu = CpuSolver::<f32>::new(w.clone(), opts);
        group.bench_function(BenchmarkId::new("cpu", n), |b| {
            b.iter(|| cpu.substep().expect("cpu substep"))
        });
        if let Some(a) = &adapter {
            let ctx = GpuContext::from_adapter(a.clone()).expect("device");
            let name = ctx.info.name.clone();
            let mut gpu = GpuSolver::new(ctx, w.clone(), opts).expect("gpu solver");
            let passes = gpu.profile_substep().expect("profile");
            eprintln!("{n} particles on {name}, one substep pass by pass: {passes:?}");
            group.bench_function(BenchmarkId::new(format!("gpu {name}"), n), |b| {
                b.iter_custom(|iters| {
                    let start = Instant::now();
                    let mut left = iters;
                    while left > 0 {
                        let k = left.min(64) as u32;
                        gpu.run_substeps(k).expect("gpu substeps");
                        left -= k as u64;
                    }
                    gpu.context().wait().expect("gpu wait");
                    start.elapsed()
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
