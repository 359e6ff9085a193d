//! Shipped scenes on the GPU backend against the CPU backend, as `softsub run
//! --backend gpu` and `--backend cpu` run them: after a few frames the two agree on
//! centre of mass, extent and kinetic energy. Needs a GPU adapter (lavapipe in CI);
//! with none it skips with a message, except where `CI` is set: then it fails.

use crate::common;
use softsub::analysis::measures::Measures;
use softsub::backend::factory::create_solver;
use softsub::backend::solver::{Backend, SolverOptions};
use softsub::scene::load_scene;
use softsub::world::{World, WorldOptions};
use std::path::Path;
use std::process::Command;

fn gpu_available() -> bool {
    common::gpu_or_skip("GPU scene test").is_some()
}

fn scene(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes")
        .join(name)
}

/// Runs `frames` frames of a shipped scene on one backend and measures the last one.
fn measure(name: &str, backend: Backend, frames: u32) -> (World, Measures) {
    let world =
        World::from_scene(load_scene(&scene(name)).unwrap(), WorldOptions::default()).unwrap();
    let mut s = create_solver(
        world.clone(),
        SolverOptions {
            backend,
            ..Default::default()
        },
    )
    .unwrap();
    for f in 1..=frames {
        s.step_frame(f).unwrap();
    }
    let snap = s.snapshot_now(frames).unwrap();
    assert!(
        snap.positions.iter().flatten().all(|x| x.is_finite()),
        "{name} on {backend:?}: non-finite"
    );
    (world.clone(), Measures::of(&world, &snap))
}

#[test]
fn shipped_scenes_agree_between_gpu_and_cpu() {
    if !gpu_available() {
        return;
    }
    // quick: two fluids and a pair function; fig502: three fluids and static posts.
    for (name, frames) in [("quick.scene", 24), ("fig502-viscous.scene", 12)] {
        let (_, g) = measure(name, Backend::Gpu, frames);
        let (_, c) = measure(name, Backend::Cpu, frames);
        let size = c.extent().iter().cloned().fold(0.0, f64::max);
        for k in 0..3 {
            // Trajectories of a particle system decorrelate; aggregates do not. The
            // bounds: 1 % of the extent for positions, 2 % for the kinetic energy.
            assert!(
                (g.centre_of_mass[k] - c.centre_of_mass[k]).abs() <= 1e-2 * size,
                "{name}: centre of mass[{k}] gpu {} cpu {}",
                g.centre_of_mass[k],
                c.centre_of_mass[k]
            );
            assert!(
                (g.extent()[k] - c.extent()[k]).abs() <= 1e-2 * size,
                "{name}: extent[{k}] gpu {} cpu {}",
                g.extent()[k],
                c.extent()[k]
            );
        }
        assert!(
            (g.kinetic_energy - c.kinetic_energy).abs() <= 2e-2 * c.kinetic_energy.max(1e-9),
            "{name}: kinetic energy gpu {} cpu {}",
            g.kinetic_energy,
            c.kinetic_energy
        );
        assert!(c.kinetic_energy > 1.0, "{name}: nothing moved");
    }
}

#[test]
fn the_cli_runs_a_shipped_scene_on_the_gpu() {
    if !gpu_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_softsub"))
        .args(["run", "--backend", "gpu", "--frames", "4", "--out"])
        .arg(dir.path())
        .arg(scene("fig502-viscous.scene"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "stderr: {err}");
    assert!(err.contains("gpu"), "the backend is not logged: {err}");
    let sim = std::fs::read_to_string(dir.path().join("fig502-viscous.0004.sim")).unwrap();
    assert!(sim.contains("<Fluid Name=\"blue\" ParticleNumber=\"1728\">"));
    assert!(
        sim.contains("<Object Name=\"post0\""),
        "static objects are in the frames"
    );
    // Dynamic bodies run on the GPU too (their positions against the CPU's:
    // `tests/integration/gpu_bodies.rs`).
    let out = dir.path().join("bodies");
    let o = Command::new(env!("CARGO_BIN_EXE_softsub"))
        .args(["run", "--backend", "gpu", "--frames", "1", "--out"])
        .arg(&out)
        .arg(scene("fig503-wall.scene"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "stderr: {err}");
    let sim = std::fs::read_to_string(out.join("fig503-wall.0001.sim")).unwrap();
    assert!(
        sim.contains("<Object Name=\"brick\""),
        "dynamic objects are in the frames"
    );
}
