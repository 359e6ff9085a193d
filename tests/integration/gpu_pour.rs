//! Pouring on the GPU backend against the CPU backend (issue 26 item 4): the fields'
//! pass (`shaders/fields.wgsl`). Every field type with its volume, falloff, max
//! distance and affects-list, turbulence included, on particles far apart (no pair
//! forces: each particle's path depends on the fields alone, so positions compare
//! particle by particle over many substeps), with and without a force pass before it;
//! the divergence of the GPU's turbulence; `scenes/windy.scene` (fields only) on both
//! backends: one substep's forces particle by particle, then frames in aggregate (the
//! tolerances of `gpu_conformance.rs` and `gpu_scenes.rs`). Emitters, sinks and
//! lifespans run on the GPU backend beside a dynamic body too (no refusal, tested
//! here; what they do there: `gpu_count.rs`).
//!
//! Needs a GPU adapter (lavapipe in CI); with none it skips with a message, except
//! where `CI` is set: then it fails.

use crate::common;
use softsub::analysis::measures::Measures;
use softsub::backend::cpu::CpuSolver;
use softsub::backend::factory::create_solver;
use softsub::backend::gpu::context::GpuContext;
use softsub::backend::gpu::solver::GpuSolver;
use softsub::backend::solver::{Backend, Solver, SolverOptions};
use softsub::scene::{load_scene, parse_scene_str};
use softsub::world::{World, WorldOptions};
use std::path::Path;

/// Relative force tolerance (`gpu_conformance.rs`'s).
const FORCE_REL: f64 = 1e-4;

fn gpu() -> Option<GpuContext> {
    common::gpu_or_skip("GPU pouring test")
}

pub(crate) fn world_of(text: &str) -> World {
    let scene = parse_scene_str(text, Path::new("t.scene")).unwrap();
    World::from_scene(scene, WorldOptions::default()).unwrap()
}

fn shipped(name: &str) -> World {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes")
        .join(name);
    World::from_scene(load_scene(&path).unwrap(), WorldOptions::default()).unwrap()
}

pub(crate) fn both(ctx: &GpuContext, w: &World) -> (CpuSolver<f32>, GpuSolver) {
    let opts = SolverOptions::default();
    let cpu = CpuSolver::<f32>::new(w.clone(), opts);
    let gpu = GpuSolver::new(
        GpuContext::from_adapter(ctx.adapter.clone()).unwrap(),
        w.clone(),
        opts,
    )
    .unwrap();
    (cpu, gpu)
}

fn norm(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

/// Every field type, every volume shape, falloffs and max distances, one field
/// acting on fluid `b` only, on particles 4 apart (beyond the pair forces' reach: the
/// force pass runs and adds nothing).
fn every_field_scene() -> String {
    let mut a = Vec::new();
    let mut b = Vec::new();
    for i in 0..7 {
        for j in 0..5 {
            for k in 0..3 {
                let p = format!("{} {} {}", -12 + 4 * i, 2 + 4 * j, -4 + 4 * k);
                if (i + j + k) % 2 == 0 {
                    a.push(p);
                } else {
                    b.push(p);
                }
            }
        }
    }
    format!(
        r#"<Scene FramesPerSecond="24" Substeps="8">
  <Environment Width="1000" Height="1000" Depth="1000" Gravity="0 -9.81 0"/>
  <Fluid Name="a" ParticleMass="0.8" InitialSpeed="1 0 -0.5"><Particles>{}</Particles></Fluid>
  <Fluid Name="b" ParticleMass="2"><Particles>{}</Particles></Fluid>
  <Field Type="Uniform" Magnitude="1.5" Direction="0 0 1" Affects="b"/>
  <Field Type="Air" Magnitude="0.8" Direction="1 0 0" Speed="6" Position="0 10 0" Volume="Sphere" Radius="9" MaxDistance="10" Falloff="1.5"/>
  <Field Type="Drag" Magnitude="0.4" Position="4 6 0" Volume="Box" Size="10 8 6"/>
  <Field Type="Radial" Magnitude="2" Position="-4 8 0" Volume="Cylinder" Radius="7" Size="1 9 1" MaxDistance="8" Falloff="2"/>
  <Field Type="Newton" Magnitude="20" Position="0 30 0" MinDistance="0.5"/>
  <Field Type="Vortex" Magnitude="3" Position="0 0 0" Direction="0 1 0" MaxDistance="40"/>
  <Field Type="Turbulence" Magnitude="4" Frequency="0.3" Phase="0.5"/>
</Scene>"#,
        a.join("  "),
        b.join("  ")
    )
}

/// Compares the last substep's forces particle by particle (`FORCE_REL`), and the
/// snapshots' ids, positions and velocities.
pub(crate) fn compare(cpu: &mut CpuSolver<f32>, gpu: &mut GpuSolver, frame: u32, what: &str) {
    let cf = cpu.forces_by_id();
    let gf = gpu.forces_by_id().unwrap();
    assert_eq!(cf.len(), gf.len(), "{what}: particle counts");
    let mean: f64 = cf.iter().map(|f| norm(*f)).sum::<f64>() / cf.len().max(1) as f64;
    for i in 0..cf.len() {
        let err = norm([0, 1, 2].map(|k| gf[i][k] - cf[i][k]));
        assert!(
            err <= FORCE_REL * (norm(cf[i]) + mean) + 1e-6,
            "{what}, frame {frame}: force on {i}: gpu {:?} cpu {:?}",
            gf[i],
            cf[i]
        );
    }
    compare_states(cpu, gpu, frame, what);
}

/// Compares the snapshots' ids, positions and velocities (`compare`'s tolerances).
pub(crate) fn compare_states(
    cpu: &mut CpuSolver<f32>,
    gpu: &mut GpuSolver,
    frame: u32,
    what: &str,
) {
    let cs = cpu.snapshot_now(frame).unwrap();
    let gs = gpu.snapshot_now(frame).unwrap();
    assert_eq!(
        cs.live.as_ref().map(|l| &l.ids),
        gs.live.as_ref().map(|l| &l.ids),
        "{what}: ids"
    );
    assert_eq!(cs.positions.len(), gs.positions.len(), "{what}: counts");
    for i in 0..cs.positions.len() {
        for k in 0..3 {
            let (x, y) = (gs.positions[i][k], cs.positions[i][k]);
            assert!(
                (x - y).abs() <= 1e-5 * (1.0 + y.abs()),
                "{what}, frame {frame}: position of {i}[{k}]: gpu {x} cpu {y}"
            );
            let (x, y) = (gs.velocities[i][k], cs.velocities[i][k]);
            assert!(
                (x - y).abs() <= 1e-4 * (1.0 + y.abs()),
                "{what}, frame {frame}: velocity of {i}[{k}]: gpu {x} cpu {y}"
            );
        }
    }
}

#[test]
fn every_field_is_the_same_on_both_backends() {
    let Some(ctx) = gpu() else { return };
    let w = world_of(&every_field_scene());
    assert_eq!(w.fields.fields.len(), 7);
    let (mut cpu, mut gpu) = both(&ctx, &w);
    let start = cpu.snapshot_now(0).unwrap();
    for f in 1..=6 {
        cpu.step_frame(f).unwrap();
        gpu.step_frame(f).unwrap();
        compare(&mut cpu, &mut gpu, f, "every field");
    }
    // The fields' clock counts the substeps (the turbulence's drift reads it).
    assert_eq!(gpu.field_clock().unwrap(), Some(6 * 8));
    // The fields moved the particles (gravity alone would not move them along z
    // other than at their initial speed).
    let end = cpu.snapshot_now(6).unwrap();
    let sideways = start
        .positions
        .iter()
        .zip(&end.positions)
        .zip(&start.velocities)
        .map(|((a, b), v)| (b[2] - a[2] - v[2] * 0.25).abs())
        .fold(0.0, f64::max);
    assert!(sideways > 0.05, "the fields did nothing ({sideways})");
}

#[test]
fn fields_push_a_dynamic_body_alike_on_both_backends() {
    let Some(ctx) = gpu() else { return };
    // Objects alone: no force functions, so no force pass; the fields' pass writes the
    // forces the bodies' sums read (the CPU adds the fields to its zeroed forces).
    let w = world_of(
        r#"<Scene FramesPerSecond="24" Substeps="8">
  <Environment Width="100" Height="100" Depth="100" Gravity="0 0 0"/>
  <Object Name="ball" Shape="Sphere" Radius="1.5" ParticleSize="0.5" InitialPosition="0 50 0" Mass="3"/>
  <Field Type="Uniform" Magnitude="0.02" Direction="1 0 0"/>
  <Field Type="Vortex" Magnitude="0.01" Position="0 50 0.5" Direction="0 0 1" Volume="Sphere" Radius="1"/>
  <Field Type="Turbulence" Magnitude="0.05" Frequency="0.8" Phase="2"/>
</Scene>"#,
    );
    assert!(w.rules.functions.is_empty() && w.has_dynamic_bodies());
    let (mut cpu, mut gpu) = both(&ctx, &w);
    cpu.substep().unwrap();
    gpu.substep().unwrap();
    let cf = cpu.forces_by_id();
    let gf = gpu.forces_by_id().unwrap();
    let mean: f64 = cf.iter().map(|f| norm(*f)).sum::<f64>() / cf.len() as f64;
    assert!(mean > 0.01, "the fields push the ball's particles ({mean})");
    for i in 0..cf.len() {
        let err = norm([0, 1, 2].map(|k| gf[i][k] - cf[i][k]));
        assert!(
            err <= FORCE_REL * (norm(cf[i]) + mean) + 1e-6,
            "ball particle {i}: force gpu {:?} cpu {:?}",
            gf[i],
            cf[i]
        );
    }
    for f in 1..=12 {
        cpu.step_frame(f).unwrap();
        gpu.step_frame(f).unwrap();
    }
    let (c, g) = (cpu.snapshot_now(12).unwrap(), gpu.snapshot_now(12).unwrap());
    let (pc, pg) = (c.bodies[0].centre_of_mass, g.bodies[0].centre_of_mass);
    let moved = pc[0];
    assert!(
        moved > 0.01,
        "the uniform field moved the ball along x ({pc:?})"
    );
    let d = norm([0, 1, 2].map(|k| pg[k] - pc[k]));
    assert!(d <= 1e-3, "ball position gpu {pg:?} cpu {pc:?}");
    for i in 0..c.positions.len() {
        let d = norm([0, 1, 2].map(|k| g.positions[i][k] - c.positions[i][k]));
        assert!(
            d <= 1e-3,
            "ball particle {i}: gpu {:?} cpu {:?}",
            g.positions[i],
            c.positions[i]
        );
    }
}

#[test]
fn turbulence_is_the_same_on_both_backends_and_divergence_free_on_the_gpu() {
    let Some(ctx) = gpu() else { return };
    // A stencil of six particles about each of 40 centres, 2h apart along each axis;
    // no pair forces (Amplitude 0, Viscosity 0: the stencil's particles are well
    // inside each other's repulsive core), no gravity: each particle's force after one substep is the
    // turbulence at its place (at t = 0: no drift yet).
    let h = 1e-2;
    let mut r = softsub::scene::generate::SplitMix64::new(21);
    let mut pts = Vec::new();
    let mut centres = Vec::new();
    for _ in 0..40 {
        // Inside the container (x and z in [-500, 500], y in [0, 1000]).
        let c = [0.0, 500.0, 0.0].map(|o| o + 30.0 * r.next_f64() - 15.0);
        centres.push(c);
        for a in 0..3 {
            for s in [-1.0, 1.0] {
                let mut p = c;
                p[a] += s * h;
                pts.push(format!("{} {} {}", p[0], p[1], p[2]));
            }
        }
    }
    let text = format!(
        r#"<Scene FramesPerSecond="24" Substeps="8">
  <Environment Width="1000" Height="1000" Depth="1000" Gravity="0 0 0"/>
  <Fluid Name="f" Amplitude="0" Viscosity="0"><Particles>{}</Particles></Fluid>
  <Field Type="Turbulence" Magnitude="1" Frequency="0.3" Phase="0.5"/>
</Scene>"#,
        pts.join("  ")
    );
    let w = world_of(&text);
    let (mut cpu, mut gpu) = both(&ctx, &w);
    cpu.substep().unwrap();
    gpu.substep().unwrap();
    let gf = gpu.forces_by_id().unwrap();
    let mut worst: f64 = 0.0;
    let mut scale: f64 = 0.0;
    for c in 0..centres.len() {
        let mut div = 0.0;
        for a in 0..3 {
            let lo = gf[6 * c + 2 * a][a];
            let hi = gf[6 * c + 2 * a + 1][a];
            let d = (hi - lo) / (2.0 * h);
            div += d;
            scale = scale.max(d.abs());
        }
        worst = worst.max(div.abs());
    }
    // Central differences of f32 forces: an O(h²) truncation (derivatives of order
    // 1–10 at frequency 0.3) and rounding of ~1e-7 · |F| / h.
    assert!(scale > 0.05, "the field varies (largest ∂F/∂x {scale})");
    assert!(
        worst < 1e-2 * scale.max(0.1),
        "GPU turbulence: divergence up to {worst}, derivatives up to {scale}"
    );
    // And many substeps on: the drift (phase · t) read from the device clock.
    for f in 1..=4 {
        cpu.step_frame(f).unwrap();
        gpu.step_frame(f).unwrap();
        compare(&mut cpu, &mut gpu, f, "turbulence");
    }
}

#[test]
fn windy_scene_agrees_between_gpu_and_cpu() {
    let Some(ctx) = gpu() else { return };
    let w = shipped("windy.scene");
    assert!(!w.fields.is_empty() && !w.scene.pours());
    let (mut cpu, mut gpu) = both(&ctx, &w);
    // One substep: the forces (pairs and fields) particle by particle.
    cpu.substep().unwrap();
    gpu.substep().unwrap();
    let cf = cpu.forces_by_id();
    let gf = gpu.forces_by_id().unwrap();
    let mean: f64 = cf.iter().map(|f| norm(*f)).sum::<f64>() / cf.len() as f64;
    for i in 0..cf.len() {
        let err = norm([0, 1, 2].map(|k| gf[i][k] - cf[i][k]));
        assert!(
            err <= FORCE_REL * (norm(cf[i]) + mean) + 1e-6,
            "windy: force on {i}: gpu {:?} cpu {:?}",
            gf[i],
            cf[i]
        );
    }
    // Then whole frames through the factory (the refusal lifted): in aggregate, as
    // `gpu_scenes.rs` compares shipped scenes.
    let frames = 12;
    let run = |backend: Backend| {
        let mut s = create_solver(
            w.clone(),
            SolverOptions {
                backend,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(
            s.describe().starts_with(if backend == Backend::Gpu {
                "gpu"
            } else {
                "cpu"
            }),
            "{}",
            s.describe()
        );
        let mut out = Vec::new();
        for f in 1..=frames {
            s.step_frame(f).unwrap();
            let snap = s.snapshot_now(f).unwrap();
            assert_eq!(snap.positions.len(), 200, "{backend:?}: frame {f}: count");
            assert!(snap.live.is_none(), "a fields-only run keeps every id");
            out.push(Measures::of(&w, &snap));
        }
        out
    };
    let g = run(Backend::Gpu);
    let c = run(Backend::Cpu);
    for (f, (g, c)) in g.iter().zip(&c).enumerate() {
        let size = c.extent().iter().cloned().fold(0.0, f64::max);
        for k in 0..3 {
            assert!(
                (g.centre_of_mass[k] - c.centre_of_mass[k]).abs() <= 1e-2 * size,
                "windy frame {}: centre of mass[{k}] gpu {} cpu {}",
                f + 1,
                g.centre_of_mass[k],
                c.centre_of_mass[k]
            );
            assert!(
                (g.extent()[k] - c.extent()[k]).abs() <= 1e-2 * size,
                "windy frame {}: extent[{k}] gpu {} cpu {}",
                f + 1,
                g.extent()[k],
                c.extent()[k]
            );
        }
        assert!(
            (g.kinetic_energy - c.kinetic_energy).abs() <= 2e-2 * c.kinetic_energy.max(1e-9),
            "windy frame {}: kinetic energy gpu {} cpu {}",
            f + 1,
            g.kinetic_energy,
            c.kinetic_energy
        );
    }
    // The wind blew it towards +x on both.
    let last = &c[c.len() - 1];
    assert!(
        last.centre_of_mass[0] > c[0].centre_of_mass[0] + 0.1,
        "the mud moved {} → {}",
        c[0].centre_of_mass[0],
        last.centre_of_mass[0]
    );
}

#[test]
fn the_gpu_backend_runs_emitters_sinks_and_lifespans_beside_a_dynamic_body() {
    // No adapter needed to ask: the old refusal came before any device was.
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/pour.scene"))
        .unwrap()
        .replace(r#"IsDynamic="false""#, r#"IsDynamic="true""#);
    let w = world_of(&text);
    assert!(w.scene.pours() && w.has_dynamic_bodies());
    let made = create_solver(
        w,
        SolverOptions {
            backend: Backend::Gpu,
            ..Default::default()
        },
    );
    if let Err(e) = made {
        let m = e.to_string();
        assert!(
            !m.contains("beside a dynamic body") && !m.contains("static bodies"),
            "refused: {m}"
        );
        // Refused for want of a device only (then `gpu_count` skips too).
        common::skip_unless_ci("the GPU pour beside a dynamic body", m);
    }
}

#[test]
fn check_says_what_the_gpu_backend_runs() {
    for (scene, line) in [
        (
            "windy.scene",
            "gpu backend: runs this scene, its fields included",
        ),
        (
            "pour.scene",
            "gpu backend: runs this scene, its emitters, sinks and lifespans included",
        ),
    ] {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_softsub"))
            .arg("check")
            .arg(
                Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join("scenes")
                    .join(scene),
            )
            .output()
            .unwrap();
        let out = String::from_utf8_lossy(&o.stdout);
        assert!(
            o.status.success(),
            "{scene}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(out.contains(line), "{scene}: no `{line}` in\n{out}");
    }
}
