//! Emission and compaction on the GPU backend against the CPU backend (issue 26 item 4,
//! `src/backend/gpu/solver/pour.rs`): an emitting scene, a lifespan scene and a sink
//! scene give the same ids per frame on both, positions particle by particle within
//! [`POS_ABS`] + [`POS_REL`]; the GPU's count is `rate × t` (± 1); a sink removes
//! exactly the particles inside it on the GPU's own positions, and the survivors keep
//! their order on the device; a lifespan removes each particle at its age; a saved
//! pouring state restored goes on bit for bit, and `kill -9` mid-pour then `--resume`
//! writes the straight run's bytes; `softsub run scenes/pour.scene --backend gpu`
//! pours as the CPU does (the same ids in every frame).
//!
//! Needs a GPU adapter (lavapipe in CI); with none it skips with a message, except
//! where `CI` is set: then it fails.

use crate::common;
use crate::common::assert_same_tree;
use crate::gpu_resume::{run_env as run, text};
use softsub::backend::cpu::CpuSolver;
use softsub::backend::gpu::context::GpuContext;
use softsub::backend::gpu::solver::GpuSolver;
use softsub::backend::solver::{Snapshot, Solver, SolverOptions};
use softsub::model::removal::{Lifespan, Removal, in_sink};
use softsub::scene::parse_scene_str;
use softsub::world::{World, WorldOptions};
use std::path::Path;
use std::process::Output;

/// Absolute position tolerance (length) after a few frames: f32 on both backends, the
/// forces summed in another order (the conformance tests' `1e-4` relative on one
/// substep's forces, grown over the substeps).
const POS_ABS: f64 = 2e-3;
/// Relative position tolerance (of the coordinate's magnitude).
const POS_REL: f64 = 1e-4;

fn gpu() -> Option<GpuContext> {
    common::gpu_or_skip("GPU emission and compaction test")
}

fn world_of(text: &str) -> World {
    let scene = parse_scene_str(text, Path::new("t.scene")).unwrap();
    World::from_scene(scene, WorldOptions::default()).unwrap()
}

fn gpu_solver(ctx: &GpuContext, w: &World) -> GpuSolver {
    GpuSolver::new(
        GpuContext::from_adapter(ctx.adapter.clone()).unwrap(),
        w.clone(),
        SolverOptions::default(),
    )
    .unwrap()
}

fn snapshot(s: &mut dyn Solver, frame: u32) -> Snapshot {
    s.request_snapshot(frame).unwrap();
    s.take_snapshot(true).unwrap().expect("a snapshot")
}

fn ids(s: &Snapshot) -> Vec<u32> {
    s.live
        .as_ref()
        .expect("a pouring run's snapshot")
        .ids
        .clone()
}

/// A fluid that only pours: a wide disc 14 up pouring 48 a second (a 15° cone, fast
/// enough that every birth finds room) onto the container's floor.
const EMITTING: &str = r#"<Scene FramesPerSecond="24" Frames="12" Substeps="8">
  <Environment Width="30" Height="30" Depth="30" Gravity="0 -9.81 0"/>
  <Fluid Name="honey" InteractionDistance="1.6" Amplitude="2" FiniteDistance="1"
         MinimumForce="-2" MaximumForce="20" Viscosity="0.8" ParticleSize="1">
    <Emitter Shape="Disc" Position="0 14 0" Radius="6" Direction="0 -1 0" Speed="4"
             Spread="15" Rate="48" Seed="7"/>
  </Fluid>
</Scene>"#;

/// A block of 7 × 5 × 7 particles with a lifespan of 0.15 ± 0.1 s, and an emitter
/// whose births die too.
const LIFESPAN: &str = r#"<Scene FramesPerSecond="24" Frames="10" Substeps="8">
  <Environment Width="30" Height="30" Depth="30" Gravity="0 -9.81 0"/>
  <Fluid Name="mud" InteractionDistance="1.6" Amplitude="2" FiniteDistance="1"
         MinimumForce="-2" MaximumForce="20" Viscosity="0.8" ParticleSize="1"
         Lifespan="0.15" LifespanSpread="0.1" LifespanSeed="11">
    <Box Min="-3 1 -3" Max="3 5 3" Spacing="1"/>
    <Emitter Shape="Box" Position="0 12 0" Size="8 2 8" Direction="0 -1 0" Speed="2"
             Spread="30" Rate="72" Seed="5"/>
  </Fluid>
</Scene>"#;

/// A block falling into a sink box below it (no pair forces to speak of).
const SINK: &str = r#"<Scene FramesPerSecond="24" Frames="12" Substeps="8">
  <Environment Width="1000" Height="1000" Depth="1000" Gravity="0 -9.81 0"/>
  <Fluid Name="f" Amplitude="0" Viscosity="0" ParticleSize="0.5">
    <Box Min="-2 2 -2" Max="2 6 2" Spacing="0.5"/>
  </Fluid>
  <Sink Shape="Box" Position="0.6 1.2 0" Size="2.5 1.2 9"/>
</Scene>"#;

/// `frames` frames of `text` on both backends: each frame's ids equal, positions within
/// the tolerances. Returns the GPU's snapshots.
fn compare(ctx: &GpuContext, text: &str, frames: u32) -> Vec<Snapshot> {
    let w = world_of(text);
    let mut cpu = CpuSolver::<f32>::new(w.clone(), SolverOptions::default());
    let mut gpu = gpu_solver(ctx, &w);
    let mut out = Vec::new();
    let mut worst: f64 = 0.0;
    for f in 1..=frames {
        cpu.step_frame(f).unwrap();
        gpu.step_frame(f).unwrap();
        let (c, g) = (snapshot(&mut cpu, f), snapshot(&mut gpu, f));
        assert_eq!(ids(&c), ids(&g), "frame {f}: the live ids differ");
        assert_eq!(
            c.live.as_ref().unwrap().entities,
            g.live.as_ref().unwrap().entities,
            "frame {f}: the entities differ"
        );
        for (k, (a, b)) in c.positions.iter().zip(&g.positions).enumerate() {
            for d in 0..3 {
                let err = (a[d] - b[d]).abs();
                worst = worst.max(err);
                assert!(
                    err <= POS_ABS + POS_REL * a[d].abs(),
                    "frame {f}, particle id {}: cpu {a:?}, gpu {b:?}",
                    ids(&c)[k]
                );
            }
        }
        out.push(g);
    }
    eprintln!("largest position difference over {frames} frames: {worst:.2e}");
    out
}

#[test]
fn an_emitting_scene_gives_the_cpus_ids_and_positions_and_rate_times_t() {
    let Some(ctx) = gpu() else { return };
    let frames = compare(&ctx, EMITTING, 12);
    // 48 a second from t = 0: floor(48 t) by the end of frame f (t = f / 24), ± 1.
    for (k, s) in frames.iter().enumerate() {
        let f = k as f64 + 1.0;
        let want = (48.0 * f / 24.0).floor();
        let n = ids(s).len() as f64;
        assert!(
            (n - want).abs() <= 1.0,
            "frame {f}: {n} particles, want {want}"
        );
    }
    assert_eq!(ids(frames.last().unwrap()).len(), 24);
}

#[test]
fn a_lifespan_scene_gives_the_cpus_ids_and_removes_each_particle_at_its_age() {
    let Some(ctx) = gpu() else { return };
    let w = world_of(LIFESPAN);
    let initial = w.particle_count() as u32;
    let frames = compare(&ctx, LIFESPAN, 10);
    let l = Lifespan {
        mean: 0.15,
        spread: 0.1,
        seed: 11,
    };
    let s = w.substeps as u64;
    let mut died = 0;
    for (k, snap) in frames.iter().enumerate() {
        let f = k as u64 + 1;
        // The last removal of frame f is at the start of its last substep.
        let t = (f * s - 1) as f64 * w.dt;
        let live = ids(snap);
        for id in 0..initial {
            let want = t < Removal::lifespan(&l, id);
            assert_eq!(
                live.binary_search(&id).is_ok(),
                want,
                "frame {f}: scene particle {id} (lifespan {}) at t = {t}",
                Removal::lifespan(&l, id)
            );
            died += usize::from(!want);
        }
    }
    assert!(died > 0, "no lifespan ended");
    // Births died too (ids past the scene's that came and went).
    let born_last = ids(frames.last().unwrap())
        .into_iter()
        .filter(|&i| i >= initial)
        .min();
    assert!(born_last.is_some_and(|i| i > initial), "{born_last:?}");
}

#[test]
fn a_sink_removes_exactly_the_particles_inside_it_and_keeps_the_survivors_order() {
    let Some(ctx) = gpu() else { return };
    let w = world_of(SINK);
    let sink = w.scene.sinks[0].clone();
    let mut gpu = gpu_solver(&ctx, &w);
    let mut removed = 0;
    for step in 0..(12 * w.substeps) {
        let before = snapshot(&mut gpu, step);
        let (order, _) = gpu.sorted_ids_and_starts().unwrap();
        // The removal alone (the list's rebuild then sorts the state).
        gpu.pour_begin().unwrap();
        let (now, _) = gpu.sorted_ids_and_starts().unwrap();
        gpu.substep().unwrap();
        let after = snapshot(&mut gpu, step + 1);
        let inside: Vec<u32> = ids(&before)
            .into_iter()
            .zip(&before.positions)
            .filter(|(_, x)| in_sink(&sink, **x))
            .map(|(i, _)| i)
            .collect();
        let gone: Vec<u32> = ids(&before)
            .into_iter()
            .filter(|i| ids(&after).binary_search(i).is_err())
            .collect();
        assert_eq!(gone, inside, "substep {step}: removed ≠ inside the sink");
        let kept: Vec<u32> = order.into_iter().filter(|i| !gone.contains(i)).collect();
        assert_eq!(now, kept, "substep {step}: the survivors' order changed");
        removed += gone.len();
    }
    let n = w.particle_count();
    assert!(removed > 0 && removed < n, "{removed} of {n} removed");
    // The CPU agrees, frame by frame.
    compare(&ctx, SINK, 12);
}

#[test]
fn a_restored_pouring_state_goes_on_bit_for_bit() {
    let Some(ctx) = gpu() else { return };
    let w = world_of(LIFESPAN);
    let mut a = gpu_solver(&ctx, &w);
    for f in 1..=4 {
        a.step_frame(f).unwrap();
    }
    let blob = a.save_state().unwrap().expect("a GPU state");
    let mut b = gpu_solver(&ctx, &w);
    b.restore_state(&blob).unwrap();
    assert_eq!(b.live_count(), a.live_count());
    for f in 5..=9 {
        a.step_frame(f).unwrap();
        b.step_frame(f).unwrap();
        let (x, y) = (snapshot(&mut a, f), snapshot(&mut b, f));
        assert_eq!(x, y, "frame {f}");
    }
    // A state of another count is refused, naming the rule.
    let other = world_of(EMITTING);
    let mut c = gpu_solver(&ctx, &other);
    let e = c.restore_state(&blob).unwrap_err().to_string();
    assert!(e.contains("cannot restore the GPU state"), "{e}");
}

/// Every file under `dir` (name → bytes), the lock left out.
fn files(dir: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    let mut out = std::collections::BTreeMap::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        if p.is_file() && name != "softsub.lock" {
            out.insert(name, std::fs::read(&p).unwrap());
        }
    }
    out
}

fn pour_scene(dir: &Path) -> std::path::PathBuf {
    let scene = dir.join("pour.scene");
    std::fs::copy(
        concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/pour.scene"),
        &scene,
    )
    .unwrap();
    scene
}

#[test]
fn kill_9_mid_pour_then_resume_is_byte_identical() {
    if gpu().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let scene = pour_scene(dir.path());
    kill_9_then_resume(&scene, dir.path(), "renamed:9");
}

/// `scene` run for 10 frames on the GPU into `dir/full`, and into `dir/part` killed
/// (`kill -9`) at `kill_at` then resumed: the same bytes.
fn kill_9_then_resume(scene: &Path, dir: &Path, kill_at: &str) {
    let frames = ["--frames", "10"];
    let full = dir.join("full");
    let o = run(scene, &full, "gpu", &frames, &[]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let part = dir.join("part");
    let o = run(
        scene,
        &part,
        "gpu",
        &frames,
        &[("SOFTSUB_TEST_KILL_AT", kill_at)],
    );
    common::assert_killed(&o);
    let o = run(scene, &part, "gpu", &["--frames", "10", "--resume"], &[]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert_same_tree(&full, &part);
}

/// Each frame's `<Ids>` lines of the `.sim` files in `dir`.
fn sim_ids(dir: &Path) -> Vec<(String, Vec<String>)> {
    files(dir)
        .into_iter()
        .filter(|(k, _)| k.ends_with(".sim"))
        .map(|(k, v)| {
            let t = text(&v);
            let ids = t
                .lines()
                .filter(|l| l.contains("<Ids>"))
                .map(str::to_string)
                .collect();
            (k, ids)
        })
        .collect()
}

#[test]
fn softsub_run_pours_pour_scene_on_the_gpu_with_the_cpus_ids() {
    if gpu().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let scene = pour_scene(dir.path());
    let (g, c) = (dir.path().join("gpu"), dir.path().join("cpu"));
    let frames = ["--frames", "24", "--format", "sim"];
    let og = run(&scene, &g, "gpu", &frames, &[]);
    assert!(og.status.success(), "{}", text(&og.stderr));
    let oc = run(&scene, &c, "cpu", &frames, &[]);
    assert!(oc.status.success(), "{}", text(&oc.stderr));
    // "N particles at the start, at most M, K at the end, …"
    let counts = |o: &Output| {
        let all = text(&o.stdout) + &text(&o.stderr);
        all.lines()
            .find(|l| l.contains("particles at the start"))
            .unwrap_or_default()
            .to_string()
    };
    let (cg, cc) = (counts(&og), counts(&oc));
    assert!(cg.contains("at the start"), "{cg}");
    let n = |s: &str, what: &str| -> u64 {
        s.split(", ")
            .find(|p| p.contains(what))
            .and_then(|p| p.split_whitespace().find_map(|w| w.parse().ok()))
            .unwrap_or(0)
    };
    assert_eq!(n(&cg, "at the end"), n(&cc, "at the end"), "{cg} / {cc}");
    assert!(
        n(&cg, "at the end") > n(&cg, "at the start"),
        "nothing poured: {cg}"
    );
    let (ig, ic) = (sim_ids(&g), sim_ids(&c));
    assert_eq!(ig.len(), 25);
    assert_eq!(ig, ic, "the frames' ids differ between the backends");
}

/// What the pouring passes move: a substep with nothing near the sink and no death
/// reads back the count alone (4 bytes), and over the runs of the sink scene and of
/// `scenes/pour.scene` a read-back averages far below the 40 bytes a live particle
/// the old path read.
#[test]
fn a_substep_reads_back_only_the_candidates() {
    let Some(ctx) = gpu() else { return };
    let w = world_of(SINK);
    let n = w.particle_count() as u64;
    let mut gpu = gpu_solver(&ctx, &w);
    gpu.step_frame(1).unwrap();
    let s = gpu.pour_stats().expect("a pouring run");
    // The block is still above the sink: every substep asks (a sink acts), none finds.
    assert_eq!(s.read_backs, w.substeps as u64, "{s:?}");
    assert_eq!(s.bytes_read, 4 * s.read_backs, "{s:?}");
    assert_eq!((s.candidates, s.changes), (0, 0), "{s:?}");
    for f in 2..=12 {
        gpu.step_frame(f).unwrap();
    }
    let s = gpu.pour_stats().unwrap();
    assert!(s.candidates > 0 && s.changes > 0, "{s:?}");
    assert!(
        s.bytes_read * 10 < 40 * n * s.read_backs,
        "{s:?}: more than a tenth of the old read-back"
    );
    eprintln!("sink scene, 12 frames of {n} particles: {s:?}");

    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/pour.scene")).unwrap();
    let w = world_of(&text);
    let mut gpu = gpu_solver(&ctx, &w);
    for f in 1..=24 {
        gpu.step_frame(f).unwrap();
    }
    let s = gpu.pour_stats().unwrap();
    let live = gpu.live_count() as u64;
    let per = s.bytes_read as f64 / s.read_backs.max(1) as f64;
    eprintln!(
        "pour.scene, 24 frames: {s:?}; {per:.1} bytes a read-back ({live} live at the end: the old path read {} bytes a substep)",
        40 * live
    );
    assert!(s.read_backs > 0 && per * 10.0 < (40 * live) as f64, "{s:?}");
}

/// `scenes/pour.scene` with its block dynamic and the nozzle lower (the honey lands
/// on the block from the sixth frame on), 16 frames.
fn dynamic_pour() -> String {
    std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/pour.scene"))
        .unwrap()
        .replace(r#"IsDynamic="false""#, r#"IsDynamic="true""#)
        .replace(r#"Position="-1 8 0""#, r#"Position="-1 5.5 0""#)
        .replace(r#"Frames="120""#, r#"Frames="16""#)
}

/// Pouring onto a dynamic body: the same ids (and entities) per frame on both
/// backends, positions within [`POS_ABS`] + [`POS_REL`], and the body where the CPU
/// has it (centre of mass and orientation within 1e-3, its velocity within 5 % of
/// the CPU's speed plus 1e-3, as `gpu_bodies`' box); the honey did push it.
#[test]
fn pouring_onto_a_dynamic_body_agrees_with_the_cpu() {
    let Some(ctx) = gpu() else { return };
    let text = dynamic_pour();
    let w = world_of(&text);
    assert!(w.scene.pours() && w.has_dynamic_bodies());
    let frames = compare(&ctx, &text, 16);
    let mut cpu = CpuSolver::<f32>::new(w.clone(), SolverOptions::default());
    let mut gpu = gpu_solver(&ctx, &w);
    let (mut worst_x, mut worst_q) = (0.0f64, 0.0f64);
    for f in 1..=16 {
        cpu.step_frame(f).unwrap();
        gpu.step_frame(f).unwrap();
        let (c, g) = (snapshot(&mut cpu, f), snapshot(&mut gpu, f));
        let (bc, bg) = (&c.bodies[0], &g.bodies[0]);
        for k in 0..3 {
            worst_x = worst_x.max((bc.centre_of_mass[k] - bg.centre_of_mass[k]).abs());
        }
        for k in 0..4 {
            worst_q = worst_q.max((bc.rotation[k] - bg.rotation[k]).abs());
        }
        assert!(
            worst_x <= 1e-3 && worst_q <= 1e-3,
            "frame {f}: the body: cpu {bc:?}, gpu {bg:?}"
        );
        let speed = bc.linear_velocity.iter().map(|v| v * v).sum::<f64>().sqrt();
        let dv = (0..3)
            .map(|k| (bc.linear_velocity[k] - bg.linear_velocity[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(
            dv <= 0.05 * speed + 1e-3,
            "frame {f}: the body's velocity: cpu {bc:?}, gpu {bg:?}"
        );
    }
    eprintln!("the body: centre of mass within {worst_x:.2e}, rotation within {worst_q:.2e}");
    let last = frames.last().unwrap();
    let initial = w.particle_count() as u32;
    assert!(
        ids(last).iter().filter(|&&i| i >= initial).count() > 20,
        "too few births"
    );
    // The honey landed on the block and pushed it (it was at rest on the floor).
    let c = snapshot(&mut cpu, 16);
    let moved = c.bodies[0].linear_velocity.iter().any(|v| v.abs() > 1e-4)
        || c.bodies[0].angular_velocity.iter().any(|v| v.abs() > 1e-4);
    assert!(moved, "the body never moved: {:?}", c.bodies[0]);
}

#[test]
fn kill_9_mid_pour_onto_a_dynamic_body_then_resume_is_byte_identical() {
    if gpu().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("dynamic-pour.scene");
    std::fs::write(&scene, dynamic_pour()).unwrap();
    kill_9_then_resume(&scene, dir.path(), "renamed:7");
}
