//! CPU substep throughput: particle-substeps per second at 10k–100k particles
//! (interaction distance 1.6 × spacing), gather against pair-once, f32 and f64.
//!
//! `cargo bench --bench cpu_substep` — criterion reports "elem/s", which here is
//! particle-substeps per second. Target (issue 2): >= 1e7 at 100k particles on 2 cores.
//!
//! `lattice_100k`: the LAMMPS comparison's lattice (`benches/lattice-100k.scene`) at
//! rest and moving (T = 0.5), each solver evolving across iterations: `listed` is the
//! substep as run (Verlet list, rebuilt when some particle moved half the skin; the
//! AVX-512 cluster-pair pass where the machine has it), `scalar` the same with the scalar
//! force pass, `listed_frame` the listed substeps a frame at a time as a run steps them
//! (`Solver::step_frame`: one hand-over to the thread pool a frame; its throughput
//! still counts particle-substeps), `search` the per-substep sort and grid search the
//! list replaced.
//! `lattice_phases`: the substep's parts on the resting lattice (force pass through a
//! built list, integration, the rebuild test, a rebuild, a snapshot). `body_100k`: the
//! resting lattice with one small dynamic body (a sphere of 33 particles) far away,
//! through the list and through the per-substep search, against the lattice alone.
//! Set `RAYON_NUM_THREADS` for the thread count (the bench prints the count it got).

mod common;
use common::{bench_cpu_substep, bench_evolving, block_scene, lattice_world, primed_cpu};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use softsub::backend::cpu::CpuSolver;
use softsub::backend::solver::{PairMode, Solver, SolverOptions};
use softsub::scene::{ObjectDesc, ObjectShape, load_scene};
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
    eprintln!("rayon threads: {}", rayon::current_num_threads());
    let mut group = c.benchmark_group("lattice_100k");
    group.sample_size(10);
    for (case, temperature) in [("rest", 0.0), ("moving", 0.5)] {
        let world = lattice_world(temperature);
        group.throughput(Throughput::Elements(world.particle_count() as u64));
        for (name, simd) in [("listed", true), ("scalar", false)] {
            let mut listed = CpuSolver::<f32>::new(world.clone(), SolverOptions::default());
            listed.set_simd(simd);
            listed.substep().expect("substep");
            let (s0, r0) = (1u64, listed.list_rebuilds());
            let mut steps = s0;
            group.bench_function(BenchmarkId::new(name, case), |b| {
                bench_evolving(b, &mut listed, |s| {
                    s.substep().expect("substep");
                    steps += 1;
                })
            });
            eprintln!(
                "lattice_100k/{name}/{case}: {} list builds in {steps} substeps, list {} B/particle, solver {} B/particle",
                listed.list_rebuilds() - r0 + 1,
                listed.list_bytes() / world.particle_count(),
                listed.heap_bytes() / world.particle_count()
            );
            for (what, bytes) in listed.memory_breakdown() {
                eprintln!(
                    "  {what}: {:.2} B/particle",
                    bytes as f64 / world.particle_count() as f64
                );
            }
        }
        // A frame as a run steps it: its substeps from inside the thread pool
        // (`step_frame`), so the pool is handed the work once a frame, not once a pass.
        let per_frame = world.substeps as u64;
        let mut frames = CpuSolver::<f32>::new(world.clone(), SolverOptions::default());
        frames.substep().expect("substep");
        group.throughput(Throughput::Elements(
            world.particle_count() as u64 * per_frame,
        ));
        group.bench_function(BenchmarkId::new("listed_frame", case), |b| {
            bench_evolving(b, &mut frames, |s| s.step_frame(0).expect("frame"))
        });
        group.throughput(Throughput::Elements(world.particle_count() as u64));
        let mut search = CpuSolver::<f32>::new(world, SolverOptions::default());
        search.set_listed(false);
        search.substep().expect("substep");
        group.bench_function(BenchmarkId::new("search", case), |b| {
            bench_evolving(b, &mut search, |s| s.substep().expect("substep"))
        });
    }
    group.finish();
}

fn phases(c: &mut Criterion) {
    let mut group = c.benchmark_group("lattice_phases");
    group.sample_size(10);
    let world = lattice_world(0.0);
    group.throughput(Throughput::Elements(world.particle_count() as u64));
    let mut s = CpuSolver::<f32>::new(world, SolverOptions::default());
    s.substep().expect("substep");
    group.bench_function("forces_listed", |b| b.iter(|| s.compute_forces_listed()));
    group.bench_function("integrate", |b| b.iter(|| s.integrate()));
    group.bench_function("rebuild_test", |b| b.iter(|| s.max_displacement2()));
    group.bench_function("rebuild", |b| b.iter(|| s.rebuild_list()));
    group.bench_function("snapshot", |b| {
        b.iter(|| {
            s.request_snapshot(0).expect("snapshot");
            s.take_snapshots(true).expect("snapshot")
        })
    });
    group.finish();
}

/// The lattice with one small dynamic sphere far above it.
fn lattice_with_body() -> World {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/lattice-100k.scene");
    let mut scene = load_scene(&path).expect("benches/lattice-100k.scene");
    scene.objects.push(ObjectDesc {
        name: "far".into(),
        shape: ObjectShape::Sphere { radius: 1.0 },
        particle_size: 0.5,
        uniform_scale: 1.0,
        initial_position: [0.0, 70.0, 0.0],
        initial_rotation: [0.0; 3],
        initial_linear_velocity: [0.0; 3],
        initial_angular_velocity: [0.0; 3],
        normal_attenuation: 0.5,
        tangent_attenuation: 0.9,
        mass: 1.0,
        is_dynamic: true,
        colour: ObjectDesc::default_colour(),
    });
    World::from_scene(scene, WorldOptions::default()).expect("lattice world")
}

fn body(c: &mut Criterion) {
    let mut group = c.benchmark_group("body_100k");
    group.sample_size(10);
    let with_body = lattice_with_body();
    eprintln!(
        "body_100k: {} body particles",
        with_body.particle_count() - lattice_world(0.0).particle_count()
    );
    for (name, world, listed) in [
        ("fluid only/listed", lattice_world(0.0), true),
        ("one body/listed", with_body.clone(), true),
        ("fluid only/search", lattice_world(0.0), false),
        ("one body/search", with_body, false),
    ] {
        group.throughput(Throughput::Elements(world.particle_count() as u64));
        let mut s = CpuSolver::<f32>::new(world, SolverOptions::default());
        s.set_listed(listed);
        s.substep().expect("substep");
        group.bench_function(name, |b| {
            bench_evolving(b, &mut s, |s| s.substep().expect("substep"))
        });
    }
    group.finish();
}

criterion_group!(benches, substep, passes, lattice, phases, body);
criterion_main!(benches);
