//! What pouring costs (issue 26, item 8): one CPU substep of the shared 100 k block
//! (`common::block_scene`) plain, with three fields on every particle (uniform, drag,
//! turbulence: the turbulence is the dearest, three noise gradients a particle), with a
//! sink and a lifespan that remove nothing (the removal scan), and with an emitter
//! pouring one particle every substep far from the block (a birth invalidates the
//! Verlet list: the next force pass rebuilds it).
//!
//! `cargo bench --bench pour`. Criterion's "elem/s" is particle-substeps per second.

mod common;
use common::block_scene;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use softsub::backend::cpu::CpuSolver;
use softsub::backend::solver::{Solver, SolverOptions};
use softsub::scene::desc::*;
use softsub::world::{World, WorldOptions};
use std::time::Duration;

fn field(kind: FieldType) -> FieldDesc {
    FieldDesc {
        kind,
        magnitude: 0.1,
        position: [0.0; 3],
        direction: [0.0, 1.0, 0.0],
        max_distance: None,
        falloff: 0.0,
        volume: FieldVolume::Infinite,
        affects: None,
    }
}

fn substeps(c: &mut Criterion) {
    let mut g = c.benchmark_group("pour");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4));
    let base = block_scene(100_000);
    let top = base.environment.as_ref().map_or(100.0, |e| e.height);
    let mut fields = base.clone();
    fields.fields = vec![
        field(FieldType::Uniform),
        field(FieldType::Drag),
        field(FieldType::Turbulence {
            frequency: 0.2,
            phase: 0.5,
        }),
    ];
    let mut removal = base.clone();
    removal.sinks = vec![SinkDesc {
        shape: SinkShape::Sphere { radius: 1.0 },
        position: [0.0, top - 2.0, 0.0],
        fluids: vec![0],
    }];
    removal.fluids[0].pour.lifespan = Some(1e6);
    let mut emitting = base.clone();
    emitting.fluids[0].pour.emitters = vec![EmitterDesc {
        shape: EmitterShape::Point,
        position: [0.0, top - 2.0, 0.0],
        direction: [1.0, 0.0, 0.0],
        speed: 200.0,
        spread: 0.0,
        rate: 192.0,
        start: 0.0,
        end: f64::INFINITY,
        seed: 1,
        minimum_distance: 1.0,
        ..EmitterDesc::default()
    }];
    for (name, scene) in [
        ("plain", base),
        ("fields", fields),
        ("removal", removal),
        ("emitting", emitting),
    ] {
        let w = World::from_scene(scene, WorldOptions::default()).expect("bench scene");
        g.throughput(Throughput::Elements(w.particle_count() as u64));
        let mut s = CpuSolver::<f32>::new(w, SolverOptions::default());
        s.substep().expect("substep");
        g.bench_function(format!("substep/{name}/100k"), |b| {
            b.iter(|| s.substep().expect("substep"))
        });
    }
    g.finish();
}

criterion_group!(benches, substeps);
criterion_main!(benches);
