//! `--resume` on the GPU backend (issue 26, item 4): a GPU run stopped by `kill -9`
//! mid-run, or by Ctrl-C, and resumed writes the same bytes (`.sim`, `.pdc`, the run
//! state) as an uninterrupted GPU run on the same device; a state continues only on the
//! backend and device that wrote it, and is refused elsewhere with a message naming both.
//! On lavapipe in CI (`VK_DRIVER_FILES`); skipped with a message where no adapter is
//! usable and `CI` is unset.

use crate::common::{self, assert_same_tree, tree};

use softsub::backend::cpu::CpuSolver;
use softsub::backend::gpu::solver::GpuSolver;
use softsub::backend::solver::{Snapshot, Solver, SolverOptions};
use softsub::backend::state_bytes::{StateReader, StateWriter, writer_of};
use softsub::checkpoint::{RunState, state_path};
use softsub::world::{World, WorldOptions};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// `quick.scene` (two fluids, 768 particles) with a dynamic ball and crate dropped in.
fn scene_text() -> String {
    std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/quick.scene"))
        .unwrap()
        .replace(
            "</Scene>",
            r#"  <Object Name="ball" Shape="Sphere" Radius="1.5" ParticleSize="0.5" InitialPosition="0 14 0" InitialAngularVelocity="0 1 2"/>
  <Object Name="crate" Shape="Box" Width="2" Height="2" Depth="2" ParticleSize="0.5" InitialPosition="4 14 0"/>
</Scene>"#,
        )
}

fn have_gpu(what: &str) -> bool {
    common::gpu_or_skip(what).is_some()
}

pub(crate) fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn write_scene(dir: &Path) -> PathBuf {
    let p = dir.join("q.scene");
    std::fs::write(&p, scene_text()).unwrap();
    p
}

/// `softsub run SCENE --backend BACKEND --out OUT -q EXTRA…` with `env`, killed (and
/// the test failed) after five minutes.
pub(crate) fn run_env(
    scene: &Path,
    out: &Path,
    backend: &str,
    extra: &[&str],
    env: &[(&str, &str)],
) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_softsub"));
    c.arg("run")
        .arg(scene)
        .args(["--backend", backend, "-q", "--out"])
        .arg(out)
        .args(extra)
        .env("RAYON_NUM_THREADS", "2")
        .env_remove("SOFTSUB_TEST_KILL_AT");
    for (k, v) in env {
        c.env(k, v);
    }
    finish(
        c.stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    )
}

fn run(scene: &Path, out: &Path, backend: &str, extra: &[&str]) -> Output {
    run_env(scene, out, backend, extra, &[])
}

fn finish(mut child: std::process::Child) -> Output {
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > Duration::from_secs(300) {
            let _ = child.kill();
            let o = child.wait_with_output().unwrap();
            panic!("softsub hung; stderr: {}", text(&o.stderr));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    child.wait_with_output().unwrap()
}

/// The run state in `out`, which must be there.
fn state_of(out: &Path) -> RunState {
    RunState::read(&state_path(out), 1 << 30)
        .unwrap()
        .expect("a run state")
}

/// The inode of a file (a rewritten frame is a new file renamed over the old one).
fn inode(p: &Path) -> u64 {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(p).unwrap().ino()
}

/// The uninterrupted GPU run of `frames` frames into `dir/full`, with its checks: the
/// state is the GPU's, the ball moved.
fn straight(dir: &Path, scene: &Path, frames: u32) -> PathBuf {
    let full = dir.join("full");
    let o = run(scene, &full, "gpu", &["--frames", &frames.to_string()]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let s = state_of(&full);
    assert_eq!(s.last_frame, Some(frames));
    let blob = s.solver.expect("the GPU run saved its solver state");
    assert!(
        writer_of(&blob).starts_with("the GPU backend on "),
        "{}",
        writer_of(&blob)
    );
    let ball = |f: u32| {
        let t = std::fs::read_to_string(full.join(format!("quick.{f:04}.sim"))).unwrap();
        t.lines()
            .find(|l| l.contains("Name=\"ball\""))
            .unwrap()
            .to_string()
    };
    assert_ne!(ball(0), ball(frames), "the ball did not move");
    full
}

/// `kill -9` mid-run (the test hook's SIGKILL at the 17th output file renamed into place:
/// inside frame 5's three files), then `--resume`: every file equals the straight run's,
/// and the frames before the stop are the killed run's own (not simulated again).
#[test]
fn kill_9_mid_run_then_resume_is_byte_identical() {
    if !have_gpu("the GPU kill -9 resume test") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path());
    let frames = 12;
    let full = straight(dir.path(), &scene, frames);
    let part = dir.path().join("part");
    let o = run_env(
        &scene,
        &part,
        "gpu",
        &["--frames", &frames.to_string()],
        &[("SOFTSUB_TEST_KILL_AT", "renamed:17")],
    );
    common::assert_killed(&o);
    let s = state_of(&part);
    let last = s.last_frame.expect("a complete frame before the kill");
    assert!((1..frames).contains(&last), "stopped at {last}");
    assert!(s.solver.is_some());
    let early = inode(&part.join("quick.0001.sim"));
    let o = run(
        &scene,
        &part,
        "gpu",
        &["--frames", &frames.to_string(), "--resume"],
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert_eq!(
        inode(&part.join("quick.0001.sim")),
        early,
        "frame 1 was written again: the run did not resume"
    );
    assert_same_tree(&full, &part);
}

/// Ctrl-C (SIGINT) mid-run: the frame in hand is finished, the run exits 130 and prints
/// a resume command; that command, run, ends with the straight run's files.
#[test]
fn ctrl_c_then_the_printed_resume_command_is_byte_identical() {
    if !have_gpu("the GPU Ctrl-C resume test") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path());
    let frames = 40;
    let full = straight(dir.path(), &scene, frames);
    let part = dir.path().join("part");
    let child = Command::new(env!("CARGO_BIN_EXE_softsub"))
        .arg("run")
        .arg(&scene)
        .args(["--backend", "gpu", "--frames", &frames.to_string(), "--out"])
        .arg(&part)
        .env("RAYON_NUM_THREADS", "2")
        .env_remove("SOFTSUB_TEST_KILL_AT")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let target = part.join("quick.0003.sim");
    let start = Instant::now();
    while !target.exists() {
        assert!(start.elapsed() < Duration::from_secs(120), "no frame 3");
        std::thread::sleep(Duration::from_millis(2));
    }
    // SAFETY: signalling our own child by its pid.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let o = finish(child);
    let err = text(&o.stderr);
    if o.status.success() {
        // The run beat the signal: nothing to resume, but still the same files.
        eprintln!("the run ended before SIGINT");
        assert_same_tree(&full, &part);
        return;
    }
    assert_eq!(o.status.code(), Some(130), "{err}");
    assert!(err.contains("SIGINT: stopped after frame"), "{err}");
    let last = state_of(&part).last_frame.expect("a complete frame");
    assert!(last < frames, "{err}");
    let resume = err
        .lines()
        .find_map(|l| l.strip_prefix("resume with: "))
        .unwrap_or_else(|| panic!("no resume command in: {err}"));
    assert!(resume.contains("--resume"), "{resume}");
    let mut c = Command::new("sh");
    c.arg("-c")
        .arg(resume)
        .env("RAYON_NUM_THREADS", "2")
        .env_remove("SOFTSUB_TEST_KILL_AT");
    let o = finish(
        c.stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    assert!(o.status.success(), "{resume}: {}", text(&o.stderr));
    assert_same_tree(&full, &part);
}

/// A GPU run's state resumed on the CPU backend, and a CPU run's on the GPU: refused,
/// naming both backends and who wrote the state, the folder untouched.
#[test]
fn resuming_on_the_other_backend_is_refused_naming_both() {
    if !have_gpu("the GPU/CPU resume refusal test") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path());
    for (wrote, other, writer) in [
        ("gpu", "cpu", "the GPU backend on "),
        ("cpu", "gpu", "the CPU backend at f32 precision"),
    ] {
        let out = dir.path().join(wrote);
        let o = run(&scene, &out, wrote, &["--frames", "3"]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        let before = tree(&out);
        let o = run(&scene, &out, other, &["--frames", "6", "--resume"]);
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{wrote} → {other}: {err}");
        for want in [
            format!("`{wrote} backend` in its run, `{other} backend` in this one"),
            format!("its run state was written by {writer}"),
            format!("resume with --backend {wrote}"),
        ] {
            assert!(
                err.contains(&want),
                "{wrote} → {other}: `{want}` missing in: {err}"
            );
        }
        assert!(tree(&out) == before, "a refused resume changed the folder");
    }
}

/// A state whose device is another adapter's (the state file rewritten with another
/// device name, its checksum made good) is refused by `--resume`, naming both devices;
/// a state without a solver state (a GPU run's before the backend saved one) is refused
/// saying so.
#[test]
fn resuming_on_another_device_or_without_a_solver_state_is_refused() {
    if !have_gpu("the GPU device refusal test") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path());
    let out = dir.path().join("o");
    let o = run(&scene, &out, "gpu", &["--frames", "3"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let path = state_path(&out);
    let mut state = state_of(&out);
    let blob = state.solver.clone().unwrap();
    let here = writer_of(&blob)
        .strip_prefix("the GPU backend on ")
        .unwrap()
        .to_string();
    let elsewhere = "Imaginary GPU 9000 (Vulkan, DiscreteGpu, driver imaginary 1.0)";
    state.solver = Some(with_device(&blob, elsewhere));
    std::fs::write(&path, state.encode()).unwrap();
    let before = tree(&out);
    let o = run(&scene, &out, "gpu", &["--frames", "6", "--resume"]);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!("written by the GPU backend on {elsewhere}"))
            && err.contains(&format!("this run's GPU is {here}")),
        "{err}"
    );
    assert!(tree(&out) == before, "a refused resume changed the folder");
    state.solver = None;
    std::fs::write(&path, state.encode()).unwrap();
    let o = run(&scene, &out, "gpu", &["--frames", "6", "--resume"]);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("written by a run that saved no solver state")
            && err.contains("rerun without --resume"),
        "{err}"
    );
}

/// `blob` (a GPU solver state) with its device name replaced by `device`.
fn with_device(blob: &[u8], device: &str) -> Vec<u8> {
    let mut r = StateReader::new(blob);
    let tag = r.str("tag").unwrap();
    let old = r.str("device").unwrap();
    let head = 8 + tag.len() + 8 + old.len();
    let mut w = StateWriter::default();
    w.str(&tag);
    w.str(device);
    w.bytes.extend_from_slice(&blob[head..]);
    w.bytes
}

fn world() -> World {
    let dir = tempfile::tempdir().unwrap();
    let scene = softsub::scene::load_scene(&write_scene(dir.path())).unwrap();
    World::from_scene(scene, WorldOptions::default()).unwrap()
}

fn gpu_solver(world: World) -> Option<GpuSolver> {
    let ctx = common::gpu_or_skip("the GPU state round trip")?;
    Some(GpuSolver::new(ctx, world, SolverOptions::default()).unwrap())
}

fn bits(s: &Snapshot) -> Vec<u64> {
    s.positions
        .iter()
        .chain(&s.velocities)
        .flatten()
        .map(|x| x.to_bits())
        .collect()
}

/// The library path, with and without forces and bodies: a state saved after 3 frames
/// and restored into a new solver goes on bit for bit as the solver that saved it (its
/// snapshots, the list's counters, the substeps done, its next state); two saves give
/// the same bytes; a damaged or foreign state is refused, leaving the solver as it was.
#[test]
fn a_restored_solver_goes_on_bit_for_bit() {
    let from = |text: &str| {
        let s = softsub::scene::parse_scene_str(text, Path::new("t.scene")).unwrap();
        World::from_scene(s, WorldOptions::default()).unwrap()
    };
    let quick = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/quick.scene"))
        .unwrap();
    // A dropped ball and nothing else: no forces, so no list.
    let drop = r#"<Scene Name="drop" FramesPerSecond="24">
  <Environment Width="20" Height="30" Depth="20"/>
  <Object Name="ball" Shape="Sphere" Radius="1" ParticleSize="0.5" InitialPosition="0 6 0"
          InitialAngularVelocity="0 1 2" Mass="2"/>
</Scene>"#;
    let scenes = [
        ("quick + bodies", world()),
        ("quick", from(&quick)),
        ("a ball, no forces", from(drop)),
    ];
    for (name, w) in scenes {
        let (Some(mut a), Some(mut b)) = (gpu_solver(w.clone()), gpu_solver(w.clone())) else {
            return;
        };
        for f in 1..=3 {
            a.step_frame(f).unwrap();
        }
        let saved = a.save_state().unwrap().expect("the GPU saves its state");
        assert_eq!(
            a.save_state().unwrap().as_ref(),
            Some(&saved),
            "{name}: two saves differ"
        );
        let fresh = b.snapshot_now(0).unwrap();
        // Refusals first: each leaves `b` where it was.
        let mut cut = saved.clone();
        cut.pop();
        let mut bad_id = saved.clone();
        let n = w.particle_count();
        // Place 0 given place 1's id and entity: a repeated id.
        for at in [ids_offset(&saved, n) - 4 * n, ids_offset(&saved, n)] {
            let second: [u8; 4] = saved[at + 4..at + 8].try_into().unwrap();
            bad_id[at..at + 4].copy_from_slice(&second);
        }
        let mut cpu = CpuSolver::<f32>::new(w.clone(), SolverOptions::default());
        let cpu_state = cpu.save_state().unwrap().unwrap();
        for (what, blob, want) in [
            ("a cut state", &cut, "ends inside"),
            ("a repeated id", &bad_id, "appears twice"),
            (
                "another device's",
                &with_device(&saved, "Other GPU"),
                "on Other GPU; this run's GPU is",
            ),
            (
                "the CPU's",
                &cpu_state,
                "written by the CPU backend at f32 precision; this run is on the GPU backend",
            ),
        ] {
            let e = b.restore_state(blob).unwrap_err().to_string();
            assert!(e.contains(want), "{name}, {what}: {e}");
            assert_eq!(
                bits(&b.snapshot_now(0).unwrap()),
                bits(&fresh),
                "{name}, {what}: changed"
            );
        }
        let e = cpu.restore_state(&saved).unwrap_err().to_string();
        assert!(
            e.contains("written by the GPU backend on ")
                && e.contains("this run is on the CPU backend"),
            "{name}: {e}"
        );
        b.restore_state(&saved).unwrap();
        assert_eq!(b.substeps_done(), a.substeps_done(), "{name}");
        assert_eq!(
            b.save_state().unwrap().as_ref(),
            Some(&saved),
            "{name}: restored ≠ saved"
        );
        for f in 4..=6 {
            a.step_frame(f).unwrap();
            b.step_frame(f).unwrap();
            let (sa, sb) = (a.snapshot_now(f).unwrap(), b.snapshot_now(f).unwrap());
            assert_eq!(bits(&sa), bits(&sb), "{name}: frame {f} differs");
            assert_eq!(sa.bodies, sb.bodies, "{name}: frame {f}'s bodies differ");
        }
        assert_eq!(a.list_stats().unwrap(), b.list_stats().unwrap(), "{name}");
        assert_eq!(a.substeps_done(), 6 * w.substeps as u64, "{name}");
        assert_eq!(
            a.save_state().unwrap(),
            b.save_state().unwrap(),
            "{name}: states differ"
        );
        // The state moved on (the test would compare nothing otherwise).
        assert_ne!(bits(&a.snapshot_now(6).unwrap()), bits(&fresh), "{name}");
    }
}

/// Where the saved ids begin in a GPU state of `n` particles (after the tag, the device,
/// the version, the substeps, the count, and positions, velocities and entities).
fn ids_offset(state: &[u8], n: usize) -> usize {
    let mut r = StateReader::new(state);
    let tag = r.str("tag").unwrap();
    let device = r.str("device").unwrap();
    8 + tag.len() + 8 + device.len() + 4 + 8 + 8 + 36 * n
}

/// A GPU run with fields (`windy.scene`: air and turbulence, whose time is the device's
/// field clock) killed mid-run and resumed: the clock is restored with the substeps,
/// so every file equals the straight run's.
#[test]
fn kill_9_mid_run_with_fields_then_resume_is_byte_identical() {
    if !have_gpu("the GPU fields resume test") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("windy.scene");
    std::fs::copy(
        concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/windy.scene"),
        &scene,
    )
    .unwrap();
    let frames = "10";
    let full = dir.path().join("full");
    let o = run(&scene, &full, "gpu", &["--frames", frames]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let part = dir.path().join("part");
    let o = run_env(
        &scene,
        &part,
        "gpu",
        &["--frames", frames],
        &[("SOFTSUB_TEST_KILL_AT", "renamed:9")],
    );
    common::assert_killed(&o);
    let last = state_of(&part)
        .last_frame
        .expect("a complete frame before the kill");
    assert!((1..10).contains(&last), "stopped at {last}");
    let o = run(&scene, &part, "gpu", &["--frames", frames, "--resume"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert_same_tree(&full, &part);
}
