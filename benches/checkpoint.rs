//! What checkpointing costs a recorded run: the same frames written with and without the
//! per-frame run state (`softsub run`'s default since issue 12), on the CPU backend.
//!
//! `cargo bench --bench checkpoint` — two timings of 4 recorded frames of
//! `scenes/fig504-50k.scene` (50k particles, 8 substeps a frame, `.sim` + `.pdc`); the
//! overhead is their ratio minus one (target: <= 5 %).

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use softsub::backend::cpu::CpuSolver;
use softsub::backend::solver::SolverOptions;
use softsub::checkpoint::{Fingerprint, state_path};
use softsub::output::{OutputFormats, OutputLayout};
use softsub::run::{CheckpointSpec, LongRun, RunConfig, simulate_long};
use softsub::scene::load_scene;
use softsub::world::{World, WorldOptions};
use std::path::Path;

fn recorded_frames(c: &mut Criterion) {
    let scene_path = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenes/fig504-50k.scene"
    ));
    let scene = load_scene(scene_path).expect("bench scene");
    let world = World::from_scene(scene, WorldOptions::default()).expect("world");
    let dir = tempfile::tempdir().expect("temp dir");
    let mut group = c.benchmark_group("recorded_frames");
    group.sample_size(10);
    for checkpoint in [false, true] {
        let out = dir.path().join(if checkpoint { "with" } else { "without" });
        let name = if checkpoint {
            "with_state"
        } else {
            "without_state"
        };
        group.bench_function(name, |b| {
            b.iter_batched(
                || CpuSolver::<f32>::new(world.clone(), SolverOptions::default()),
                |mut solver| {
                    let layout = OutputLayout::new(
                        scene_path,
                        "fig504-50k",
                        24.0,
                        Some(out.clone()),
                        OutputFormats::default(),
                    )
                    .expect("layout");
                    layout.prepare().expect("prepare");
                    let long = LongRun {
                        checkpoint: checkpoint.then(|| CheckpointSpec {
                            path: state_path(&out),
                            fingerprint: Fingerprint::new(b"bench", "bench"),
                            threads: rayon::current_num_threads() as u32,
                        }),
                        ..Default::default()
                    };
                    simulate_long(
                        &mut solver,
                        RunConfig {
                            frames: 4,
                            layout: Some(layout),
                            check_every: 1,
                        },
                        long,
                        |_| {},
                    )
                    .expect("run")
                },
                BatchSize::LargeInput,
            )
        });
    }
    group.finish();
}

criterion_group!(benches, recorded_frames);
criterion_main!(benches);
