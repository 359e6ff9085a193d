//! The held turbulence (issue 26; `softsub::model::fields::Held`, `Field/@Refresh`):
//! the trade it makes (a run held once a frame stays within a stated bound of the
//! every-substep run, measured against the motion the turbulence causes), the same
//! ids and positions on both backends for a stream poured through a held turbulence,
//! and `--resume` after `kill -9` byte-identical on both backends (the hold refreshes
//! at each frame's first substep, so nothing of it is saved).
//!
//! The GPU parts need an adapter (lavapipe in CI); with none they skip with a message,
//! except where `CI` is set: then they fail.

use crate::common::{self, assert_same_tree};
use crate::gpu_pour::{both, compare, world_of};
use crate::gpu_resume::{run_env, text};
use softsub::backend::cpu::CpuSolver;
use softsub::backend::solver::{Solver, SolverOptions};

fn windy() -> String {
    std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/windy.scene")).unwrap()
}

/// `windy.scene` with its turbulence's `Refresh` set (`None`: the default, once a
/// frame), or without the turbulence (`Some(0)`).
fn windy_with(refresh: Option<u32>) -> String {
    let line = r#"<Field Type="Turbulence" Magnitude="4" Frequency="0.3" Phase="0.5"/>"#;
    let w = windy();
    assert!(w.contains(line), "windy.scene's turbulence changed");
    match refresh {
        None => w,
        Some(0) => w.replace(line, ""),
        Some(r) => w.replace(
            line,
            &format!(
                r#"<Field Type="Turbulence" Magnitude="4" Frequency="0.3" Phase="0.5" Refresh="{r}"/>"#
            ),
        ),
    }
}

/// The positions by id after each of `frames` frames of `text` on the CPU (`f32`).
fn cpu_frames(text: &str, frames: u32) -> Vec<Vec<[f64; 3]>> {
    let w = world_of(text);
    let mut s = CpuSolver::<f32>::new(w, SolverOptions::default());
    (1..=frames)
        .map(|f| {
            s.step_frame(f).unwrap();
            s.snapshot_now(f).unwrap().positions
        })
        .collect()
}

/// The root mean square and the largest of the distances between `a` and `b`'s
/// positions, place by place.
fn rms_max(a: &[[f64; 3]], b: &[[f64; 3]]) -> (f64, f64) {
    assert_eq!(a.len(), b.len());
    let d: Vec<f64> = a
        .iter()
        .zip(b)
        .map(|(x, y)| (0..3).map(|k| (x[k] - y[k]).powi(2)).sum::<f64>().sqrt())
        .collect();
    let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
    (rms, d.iter().cloned().fold(0.0, f64::max))
}

/// `windy.scene` (16 substeps a frame) for 24 frames (1 s): the run held once a frame
/// stays within 10 % (root mean square) and 20 % (the largest) of the motion the
/// turbulence causes (the every-substep run against the run without it) from the
/// every-substep run; a hold of 4 substeps within half of that; and the hold changes
/// something.
#[test]
fn a_held_turbulence_stays_near_the_every_substep_run() {
    let frames = 24;
    let every = cpu_frames(&windy_with(Some(1)), frames);
    let none = cpu_frames(&windy_with(Some(0)), frames);
    let frame = cpu_frames(&windy_with(None), frames);
    let four = cpu_frames(&windy_with(Some(4)), frames);
    for f in [5, 11, 23] {
        let (motion_rms, motion_max) = rms_max(&every[f], &none[f]);
        let (rms, max) = rms_max(&frame[f], &every[f]);
        let (rms4, max4) = rms_max(&four[f], &every[f]);
        eprintln!(
            "frame {}: turbulence's motion rms {motion_rms:.4} max {motion_max:.4}; held a frame: rms {rms:.5} max {max:.5}; held 4 substeps: rms {rms4:.5} max {max4:.5}",
            f + 1
        );
        assert!(
            motion_rms > 0.05,
            "the turbulence moves the mud ({motion_rms})"
        );
        assert!(rms > 0.0, "frame {}: the hold changed nothing", f + 1);
        assert!(
            rms <= 0.10 * motion_rms && max <= 0.20 * motion_max,
            "frame {}: held a frame: rms {rms} max {max} against the turbulence's motion rms {motion_rms} max {motion_max}",
            f + 1
        );
        assert!(
            rms4 <= 0.5 * rms.max(1e-9) && max4 <= 0.5 * max.max(1e-9),
            "frame {}: held 4 substeps: rms {rms4} max {max4}, a frame: rms {rms} max {max}",
            f + 1
        );
    }
}

/// `pour.scene`'s stream poured through a turbulence held once a frame.
fn poured_through_turbulence() -> String {
    std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/pour.scene"))
        .unwrap()
        .replace(
            "</Scene>",
            r#"  <Field Type="Turbulence" Magnitude="6" Frequency="0.4" Phase="0.7"/>
</Scene>"#,
        )
}

/// Births between refreshes get their force afresh, on both backends alike: the same
/// ids, and forces, positions and velocities within `gpu_pour.rs`'s tolerances, frame
/// by frame.
#[test]
fn a_stream_through_a_held_turbulence_is_the_same_on_both_backends() {
    let Some(ctx) = common::gpu_or_skip("the held turbulence's GPU test") else {
        return;
    };
    let w = world_of(&poured_through_turbulence());
    assert!(w.fields.any_held() && w.scene.pours());
    let (mut cpu, mut gpu) = both(&ctx, &w);
    for f in 1..=6 {
        cpu.step_frame(f).unwrap();
        gpu.step_frame(f).unwrap();
        compare(&mut cpu, &mut gpu, f, "a stream through a held turbulence");
    }
    let n = cpu.snapshot_now(6).unwrap().positions.len();
    assert!(n > 20, "the stream poured ({n} particles)");
}

/// A stream poured through a held turbulence, killed (`kill -9`) mid-run and resumed:
/// every file equals the straight run's, on the CPU and (with an adapter) the GPU.
#[test]
fn kill_9_through_a_held_turbulence_then_resume_is_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("turbulent-pour.scene");
    std::fs::write(&scene, poured_through_turbulence()).unwrap();
    let gpu = common::gpu_or_skip("the held turbulence's GPU resume test").is_some();
    for backend in ["cpu", "gpu"] {
        if backend == "gpu" && !gpu {
            continue;
        }
        let frames = ["--frames", "10"];
        let full = dir.path().join(format!("{backend}-full"));
        let o = run_env(&scene, &full, backend, &frames, &[]);
        assert!(o.status.success(), "{backend}: {}", text(&o.stderr));
        let part = dir.path().join(format!("{backend}-part"));
        let o = run_env(
            &scene,
            &part,
            backend,
            &frames,
            &[("SOFTSUB_TEST_KILL_AT", "renamed:6")],
        );
        common::assert_killed(&o);
        let mut again = frames.to_vec();
        again.push("--resume");
        let o = run_env(&scene, &part, backend, &again, &[]);
        assert!(o.status.success(), "{backend}: {}", text(&o.stderr));
        assert_same_tree(&full, &part);
    }
}

/// `pour.scene` poured fast (400 particles/s) through a turbulence held once a frame,
/// each particle living 0.06 to 0.1 s: births, removals and the Verlet list's sorts
/// between refreshes.
fn short_lived_stream() -> String {
    poured_through_turbulence()
        .replace(r#"Rate="50""#, r#"Rate="400""#)
        .replace(
            r#"MaxParticles="400""#,
            r#"MaxParticles="400" Lifespan="0.08" LifespanSpread="0.02""#,
        )
}

/// The CPU's held forces, kept in place order, follow their particles: substep by
/// substep through sorts, removals and births, each particle's held force is the
/// turbulence's at its place and time at the frame's first substep (the refresh), the
/// same bits until the next, and a particle born since gets the force at its own place
/// and the substep's time; after the refresh the hold differs from the fresh force.
#[test]
fn the_cpu_held_forces_follow_particles_through_sorts_removals_and_births() {
    use softsub::model::fields::Fields;
    use std::collections::HashMap;
    let w = world_of(&short_lived_stream());
    assert!(w.fields.any_held() && w.scene.pours());
    let turbulence = Fields {
        fields: w.fields.fields.clone(),
        substeps: 1,
    };
    let mass: Vec<f64> = w.entities.iter().map(|e| e.particle_mass).collect();
    let (substeps, dt) = (w.substeps as u64, w.dt);
    let mut s = CpuSolver::<f32>::new(w, SolverOptions::default());
    // The force each id got at the last refresh.
    let mut held_at: HashMap<u32, [f64; 3]> = HashMap::new();
    let (mut refreshed, mut kept, mut fresh, mut moved) = (0, 0, 0, 0);
    let (mut removals, mut births, mut unsorted) = (0, 0, 0);
    for step in 0..5 * substeps {
        // The state the substep starts from, by id (survivors keep these places' state
        // until the fields are evaluated).
        let (pos, vel, id, _) = s.sorted_state();
        let before: HashMap<u32, usize> = id.iter().enumerate().map(|(k, &i)| (i, k)).collect();
        let (pos, vel, n0) = (pos.to_vec(), vel.to_vec(), id.len());
        let t = step as f64 * dt;
        let mut now = vec![[0.0f32; 3]; pos.len()];
        turbulence.apply_fast(
            t,
            &pos,
            &vel,
            &vec![0; pos.len()],
            &mass,
            &mut now,
            s.level(),
        );
        s.substep().unwrap();
        let held = s.held_forces();
        let (_, _, id, _) = s.sorted_state();
        removals += (id.iter().filter(|i| before.contains_key(i)).count() < n0) as u32;
        births += id.iter().any(|i| !before.contains_key(i)) as u32;
        unsorted += (!id.is_sorted()) as u32;
        let due = step % substeps == 0;
        if due {
            held_at.clear();
        }
        let close = |a: [f64; 3], b: [f32; 3]| {
            (0..3).all(|c| (a[c] - b[c] as f64).abs() <= 1e-6 * (1.0 + a[c].abs()))
        };
        for (k, &i) in id.iter().enumerate() {
            let h = held[k];
            let start = before.get(&i).map(|&b| now[b]);
            if due {
                held_at.insert(i, h);
                if let Some(f) = start {
                    assert!(close(h, f), "step {step}, id {i}: refreshed {h:?} != {f:?}");
                    refreshed += 1;
                }
            } else if let Some(&at) = held_at.get(&i) {
                assert_eq!(at, h, "step {step}, id {i}: the hold changed");
                kept += 1;
                moved += start.is_some_and(|f| !close(h, f)) as u32;
            } else if let Some(f) = start {
                assert!(
                    close(h, f),
                    "step {step}, id {i} (born since the refresh): {h:?} != {f:?}"
                );
                fresh += 1;
            }
        }
    }
    eprintln!(
        "refreshed {refreshed}, kept {kept} ({moved} unlike the fresh force), fresh {fresh}; \
         {removals} substeps removed, {births} gave births, {unsorted} left ids out of order; {} list builds",
        s.list_rebuilds()
    );
    assert!(refreshed > 0 && kept > 0 && fresh > 0 && moved > 0);
    assert!(removals > 0 && births > 0 && unsorted > 0 && s.list_rebuilds() > 1);
}
