//! What pouring costs (issue 26, item 8): one CPU substep of the shared 100 k block
//! (`common::block_scene`) plain and with each pouring pass:
//! - `fields`: three fields on every particle (uniform, drag, turbulence); `simple-fields`
//!   the uniform and the drag alone; `turbulence` alone (the dearest: three noise
//!   gradients a particle);
//! - `removal`: a sink and a lifespan that remove nothing (the removal scan);
//! - `emitting`: a nozzle (a disc of radius 4) pouring one particle every substep at
//!   2 length/s straight down onto the block from 3 above it, as `scenes/pour.scene`
//!   pours;
//! - `jet`: a point emitter pouring one particle every substep sideways at 200 length/s
//!   far above the block: every newborn crosses half the Verlet skin in its first
//!   substep after it joins the list, so the list is rebuilt every substep (the cost a
//!   fast stream puts on the whole run);
//! - `all`: the nozzle, the three fields, the sink and the lifespan: what item 8 bounds.
//!
//! The fields pass alone is also timed on the block's 100 k places: the fast `f32`
//! pass at the chosen SIMD level and at its scalar build, and the `f64` reference it
//! replaced.
//!
//! `cargo bench --bench pour`. Criterion's "elem/s" is particle-substeps per second.
//!
//! For instruction counts (the machine is shared: callgrind counts what times cannot),
//! `POUR_SUBSTEPS=k POUR_SCENE=name` runs `k` substeps of one scene (after one untimed)
//! and exits without criterion, e.g.
//! `POUR_SUBSTEPS=17 POUR_SCENE=fields valgrind --tool=callgrind target/release/deps/pour-*`
//! against `POUR_SUBSTEPS=1`: the difference over 16 is a substep's count, averaged over
//! the list's rebuilds (`benches/pour-callgrind.sh` runs every scene so).
//! `POUR_REFRESH=r` evaluates the turbulence every `r` substeps instead of once a frame
//! (its `Refresh`; `POUR_REFRESH=1`: every substep, the cost before the hold).

mod common;
use common::block_scene;
use criterion::{Criterion, Throughput, criterion_group};
use softsub::backend::cpu::CpuSolver;
use softsub::backend::solver::{Solver, SolverOptions};
use softsub::scene::desc::*;
use softsub::simd;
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

/// The bench's scenes by name: plain, fields, simple-fields, turbulence, removal,
/// emitting, jet and all.
fn scenes() -> Vec<(&'static str, SceneDesc)> {
    let base = block_scene(100_000);
    let top = base.environment.as_ref().map_or(100.0, |e| e.height);
    // The block's top face (its particles' highest rows).
    let block_top = base
        .fluids
        .first()
        .and_then(|f| f.positions.iter().map(|p| p[1]).reduce(f64::max))
        .unwrap_or(0.0);
    let with_fields = |kinds: Vec<FieldType>| {
        let mut s = base.clone();
        s.fields = kinds.into_iter().map(field).collect();
        s
    };
    // Held once a frame (the default), or every `POUR_REFRESH` substeps.
    let refresh = std::env::var("POUR_REFRESH").ok().map(|r| {
        r.parse()
            .expect("POUR_REFRESH: substeps between the turbulence's evaluations")
    });
    let turbulence = FieldType::Turbulence {
        frequency: 0.2,
        phase: 0.5,
        refresh,
    };
    let fields = with_fields(vec![FieldType::Uniform, FieldType::Drag, turbulence]);
    let simple = with_fields(vec![FieldType::Uniform, FieldType::Drag]);
    let turbulent = with_fields(vec![turbulence]);
    let mut removal = base.clone();
    removal.sinks = vec![SinkDesc {
        shape: SinkShape::Sphere { radius: 1.0 },
        position: [0.0, top - 2.0, 0.0],
        fluids: vec![0],
    }];
    removal.fluids[0].pour.lifespan = Some(1e6);
    let emitter = |shape, position, direction, speed| EmitterDesc {
        shape,
        position,
        direction,
        speed,
        spread: 0.0,
        rate: 192.0,
        start: 0.0,
        end: f64::INFINITY,
        seed: 1,
        minimum_distance: 1.0,
        ..EmitterDesc::default()
    };
    let mut emitting = base.clone();
    emitting.fluids[0].pour.emitters = vec![emitter(
        EmitterShape::Disc { radius: 4.0 },
        [0.0, block_top + 3.0, 0.0],
        [0.0, -1.0, 0.0],
        2.0,
    )];
    let mut jet = base.clone();
    jet.fluids[0].pour.emitters = vec![emitter(
        EmitterShape::Point,
        [0.0, top - 2.0, 0.0],
        [1.0, 0.0, 0.0],
        200.0,
    )];
    let mut all = emitting.clone();
    all.fields = fields.fields.clone();
    all.sinks = removal.sinks.clone();
    all.fluids[0].pour.lifespan = removal.fluids[0].pour.lifespan;
    vec![
        ("plain", base),
        ("fields", fields),
        ("simple-fields", simple),
        ("turbulence", turbulent),
        ("removal", removal),
        ("emitting", emitting),
        ("jet", jet),
        ("all", all),
    ]
}

fn substeps(c: &mut Criterion) {
    let mut g = c.benchmark_group("pour");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4));
    for (name, scene) in scenes() {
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

/// The fields pass alone over the block's places: fast (`f32`, chosen level and
/// scalar) and the `f64` reference.
fn fields_pass(c: &mut Criterion) {
    let mut g = c.benchmark_group("pour");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    let (_, scene) = scenes().swap_remove(1);
    let w = World::from_scene(scene, WorldOptions::default()).expect("bench scene");
    let n = w.particle_count();
    g.throughput(Throughput::Elements(n as u64));
    let pos: Vec<[f32; 3]> = w.positions.iter().map(|p| p.map(|c| c as f32)).collect();
    let vel: Vec<[f32; 3]> = w.velocities.iter().map(|p| p.map(|c| c as f32)).collect();
    let mass: Vec<f64> = w.entities.iter().map(|e| e.particle_mass).collect();
    let ent = w.entity_of.clone();
    let mut force = vec![[0.0f32; 3]; n];
    for level in [simd::chosen(), simd::Level::Scalar] {
        g.bench_function(format!("fields-pass/fast-{}/100k", level.name()), |b| {
            b.iter(|| {
                w.fields
                    .apply_fast(0.5, &pos, &vel, &ent, &mass, &mut force, level)
            })
        });
    }
    g.bench_function("fields-pass/reference-f64/100k", |b| {
        b.iter(|| {
            w.fields
                .apply_reference(0.5, &pos, &vel, &ent, &mass, &mut force)
        })
    });
    g.finish();
}

/// `POUR_SUBSTEPS` substeps of `POUR_SCENE` (after one), for instruction counts.
fn count(k: &str) {
    let k: u32 = k.parse().expect("POUR_SUBSTEPS: a count of substeps");
    let want = std::env::var("POUR_SCENE").unwrap_or_else(|_| "plain".into());
    let (_, scene) = scenes().into_iter().find(|(n, _)| *n == want).expect(
        "POUR_SCENE: plain, fields, simple-fields, turbulence, removal, emitting, jet or all",
    );
    let w = World::from_scene(scene, WorldOptions::default()).expect("bench scene");
    let mut s = CpuSolver::<f32>::new(w, SolverOptions::default());
    s.substep().expect("substep");
    for _ in 0..k {
        s.substep().expect("substep");
    }
    println!(
        "{want}: {k} substeps after one, {} list builds",
        s.list_rebuilds()
    );
}

criterion_group!(benches, substeps, fields_pass);

fn main() {
    if let Ok(k) = std::env::var("POUR_SUBSTEPS") {
        return count(&k);
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
