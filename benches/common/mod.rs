//! The benchmark scenes, shared by every bench.
#![allow(dead_code)]

use criterion::{BatchSize, Bencher};
use softsub::backend::cpu::CpuSolver;
use softsub::backend::gpu::context::GpuContext;
use softsub::backend::gpu::solver::GpuSolver;
use softsub::backend::solver::{Solver, SolverOptions};
use softsub::model::real::Real;
use softsub::scene::*;
use softsub::world::World;
use std::time::{Duration, Instant};

/// A CPU solver one substep in (the state sorted, the forces computed once).
pub fn primed_cpu<T: Real>(world: &World, options: SolverOptions) -> CpuSolver<T> {
    let mut s = CpuSolver::<T>::new(world.clone(), options);
    s.substep().expect("substep");
    s
}

/// Times one CPU substep, every iteration from the same primed state (a clone of
/// `template`, made outside the timing): the scene does not drift while measured.
pub fn bench_cpu_substep<T: Real>(b: &mut Bencher<'_>, template: &CpuSolver<T>) {
    b.iter_batched_ref(
        || template.clone(),
        |s| s.substep().expect("substep"),
        BatchSize::LargeInput,
    )
}

/// Times GPU substeps: each sample builds a fresh solver on `adapter` and primes it by
/// one substep (not timed), then runs the sample's substeps in batches of 64 and waits
/// for the device.
pub fn bench_gpu_substeps(
    b: &mut Bencher<'_>,
    adapter: &wgpu::Adapter,
    world: &World,
    options: SolverOptions,
) {
    b.iter_custom(|iters| {
        let ctx = GpuContext::from_adapter(adapter.clone()).expect("device");
        let mut s = GpuSolver::new(ctx, world.clone(), options).expect("gpu solver");
        s.run_substeps(1).expect("substep");
        s.context().wait().expect("wait");
        let start = Instant::now();
        let mut left = iters;
        while left > 0 {
            let k = left.min(64) as u32;
            s.run_substeps(k).expect("gpu substeps");
            left -= k as u64;
        }
        s.context().wait().expect("wait");
        let t: Duration = start.elapsed();
        t
    })
}

/// A jittered cubic block of about `n` particles at spacing 1 (FiniteDistance 1,
/// InteractionDistance 1.6, Viscosity 0.5) resting in a container under gravity: the
/// issue's "100 k particles, interaction distance 1.6 × spacing".
pub fn block_scene(n: usize) -> SceneDesc {
    let side = (n as f64).cbrt().round().max(1.0) as usize;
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
            surface: Default::default(),
            pour: Default::default(),
        }],
        objects: Vec::new(),
        sinks: Vec::new(),
        fields: Vec::new(),
    }
}

/// The same block split into two fluids (every other particle), each with the same
/// functions: what the pair dictionary costs.
pub fn two_fluid_block(n: usize) -> SceneDesc {
    let mut s = block_scene(n);
    split_in_two(&mut s, "dough2");
    s
}

/// Splits a scene's first fluid into two (every other particle; the second named
/// `second`), with the same function between them as within each: what the pair
/// dictionary costs.
pub fn split_in_two(s: &mut SceneDesc, second: &str) {
    let mut a = s.fluids[0].clone();
    let mut b = a.clone();
    b.name = second.into();
    b.positions.clear();
    let all = std::mem::take(&mut a.positions);
    for (k, p) in all.into_iter().enumerate() {
        if k % 2 == 0 {
            a.positions.push(p)
        } else {
            b.positions.push(p)
        }
    }
    s.interactions.fluid_fluid = InteractionDesc {
        function: a.function,
        damping: 0.0,
    };
    s.fluids = vec![a, b];
}

/// The median of `v` (the upper one of an even count); `v` must not be empty.
pub fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The LAMMPS comparison's workload (`benches/lattice-100k.scene`, a copy of
/// `shared/bench/lattice-100k.scene`): a 100,000-particle simple-cubic lattice at
/// spacing 1 in a closed box, cut-off 1.6, no gravity. With `temperature > 0` every
/// velocity component is drawn from a normal distribution of variance `temperature`
/// (unit mass: LAMMPS's `-var T`), the "moving" case.
pub fn lattice_world(temperature: f64) -> World {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/lattice-100k.scene");
    let scene = load_scene(&path).expect("benches/lattice-100k.scene");
    let mut world =
        World::from_scene(scene, softsub::world::WorldOptions::default()).expect("lattice world");
    if temperature > 0.0 {
        let mut s = 0x9E37_79B9_7F4A_7C15u64;
        let mut uniform = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let sigma = temperature.sqrt();
        for v in world.velocities.iter_mut() {
            for c in v.iter_mut() {
                let (a, b) = (uniform(), uniform());
                *c = sigma * (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos();
            }
        }
    }
    world
}

/// Times substeps of one evolving solver (no reset between iterations, so the Verlet
/// list's rebuilds are amortised as in a run): `step` advances `s` one substep.
pub fn bench_evolving<S>(b: &mut Bencher<'_>, s: &mut S, mut step: impl FnMut(&mut S)) {
    b.iter_custom(|iters| {
        let start = Instant::now();
        for _ in 0..iters {
            step(s);
        }
        start.elapsed()
    })
}
