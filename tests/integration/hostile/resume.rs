//! Hostile inputs to the resume path: frames deleted after a run, a hard stop while a new
//! run clears an old one or before its first state, an input mesh edited between run and
//! resume, a GPU run interrupted, a linked or special lock or state file, a frame rate
//! no substep count can make stable.
//!
//! Hard stops are made exactly where they matter with the test-only hook
//! `SOFTSUB_TEST_KILL_AT=<point>:<n>[:TERM]` (`softsub::output::test_hook`), never by a
//! kill after a delay.

use super::shared::TINY;
use crate::common::{self, assert_same_tree, tree};
use softsub::checkpoint::RunState;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn softsub() -> Command {
    Command::new(env!("CARGO_BIN_EXE_softsub"))
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn write(dir: &Path, name: &str, body: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, body).unwrap();
    p
}

/// `softsub run SCENE --backend cpu --out OUT -q EXTRA…` with `env`, killed (and failed)
/// if it takes more than a minute.
fn run_env(scene: &Path, out: &Path, extra: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = softsub();
    c.arg("run")
        .arg(scene)
        .args(["--backend", "cpu", "-q", "--out"])
        .arg(out)
        .args(extra)
        .env("RAYON_NUM_THREADS", "2")
        .env_remove("SOFTSUB_TEST_KILL_AT");
    for (k, v) in env {
        c.env(k, v);
    }
    finish(c)
}

fn run(scene: &Path, out: &Path, extra: &[&str]) -> Output {
    run_env(scene, out, extra, &[])
}

/// Runs `c` to its end, or kills it after a minute and fails (a run that blocks on a
/// FIFO would otherwise hang the tests).
fn finish(mut c: Command) -> Output {
    let mut child = c
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            let o = child.wait_with_output().unwrap();
            panic!("softsub hung; stderr: {}", text(&o.stderr));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    child.wait_with_output().unwrap()
}

fn state(out: &Path) -> Option<RunState> {
    RunState::read(&out.join("softsub.state"), 1 << 30).unwrap()
}

/// resume-ignores-missing-frames: frames the state claims are checked; a hole (a
/// missing, empty or linked file of any format) refuses the resume, naming the frames,
/// and the advice given (a rerun without --resume) works.
#[test]
fn missing_frames_refuse_the_resume_naming_them() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write(dir.path(), "tiny.scene", TINY);
    let out = dir.path().join("tinySim");
    let o = run(&scene, &out, &["--frames", "10", "--format", "sim,pdc,ply"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    for f in [
        "tiny.0004.sim",
        "tiny.0009.sim",
        "tiny.0010.sim",
        "pdc/goo.1500.pdc",
    ] {
        std::fs::remove_file(out.join(f)).unwrap();
    }
    std::fs::write(out.join("ply/goo.0002.ply"), "").unwrap();
    std::fs::remove_file(out.join("tiny.0001.sim")).unwrap();
    std::os::unix::fs::symlink("tiny.0000.sim", out.join("tiny.0001.sim")).unwrap();
    let before = tree(&out);
    for frames in ["10", "14"] {
        let o = run(
            &scene,
            &out,
            &["--frames", frames, "--format", "sim,pdc,ply", "--resume"],
        );
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "--frames {frames}: {err}");
        assert!(!text(&o.stdout).contains("nothing to do"));
        for want in [
            "frames 0..=10 are complete, but 6 of them are not",
            "frame 1 (",
            "tiny.0001.sim not a regular file",
            "frame 2 (",
            "goo.0002.ply empty",
            "frame 4 (",
            "tiny.0004.sim missing",
            "frame 6 (",
            "goo.1500.pdc missing",
            "frame 9 (",
            "1 more",
            "rerun without --resume",
        ] {
            assert!(err.contains(want), "`{want}` missing in: {err}");
        }
        assert!(tree(&out) == before, "a refused resume changed the folder");
    }
    // What the message says to do works.
    let o = run(&scene, &out, &["--frames", "10", "--format", "sim,pdc,ply"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let full = dir.path().join("full");
    let o = run(
        &scene,
        &full,
        &["--frames", "10", "--format", "sim,pdc,ply"],
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert_same_tree(&full, &out);
}

/// kill-during-clear-state-lies: a new run over an old one replaces the old state
/// before it removes a frame, so a hard stop while it clears leaves no state claiming
/// frames that are gone; --resume then runs from frame 0 to the same files as a clean
/// run. A SIGTERM while it clears is handled (the handlers come first): the run stops
/// after frame 0, with a state that says so.
#[test]
fn a_stop_while_a_new_run_clears_the_old_one_leaves_no_lying_state() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write(dir.path(), "tiny.scene", TINY);
    let full = dir.path().join("full");
    assert!(run(&scene, &full, &["--frames", "30"]).status.success());
    let out = dir.path().join("out");
    assert!(run(&scene, &out, &["--frames", "30"]).status.success());
    let o = run_env(
        &scene,
        &out,
        &["--frames", "30"],
        &[("SOFTSUB_TEST_KILL_AT", "removed:5")],
    );
    common::assert_killed(&o);
    assert!(
        out.join("tiny.0030.sim").exists(),
        "the stop came before the clearing ended"
    );
    let s = state(&out).expect("a state");
    assert_eq!(s.last_frame, None, "the state claims old frames");
    let o = run(&scene, &out, &["--frames", "30", "--resume"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        !text(&o.stdout).contains("nothing to do"),
        "{}",
        text(&o.stdout)
    );
    assert_same_tree(&full, &out);

    // SIGTERM in the middle of the clearing: handled, not fatal.
    let o = run_env(
        &scene,
        &out,
        &["--frames", "30"],
        &[("SOFTSUB_TEST_KILL_AT", "removed:5:TERM")],
    );
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(143), "{err}");
    assert!(err.contains("SIGTERM: stopped after frame 0"), "{err}");
    assert!(err.contains("resume with: "), "{err}");
    assert_eq!(state(&out).and_then(|s| s.last_frame), Some(0));
    assert!(out.join("tiny.0000.sim").exists());
    assert!(!out.join("tiny.0001.sim").exists(), "old frames left");
    let o = run(&scene, &out, &["--frames", "30", "--resume"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert_same_tree(&full, &out);
}

/// early-kill-blocks-resume: a hard stop after frame 0's first file is renamed and
/// before its state: the folder's state names this run with no complete frame, and
/// --resume starts at frame 0.
#[test]
fn a_hard_stop_before_the_first_frame_is_complete_resumes_from_frame_0() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write(dir.path(), "tiny.scene", TINY);
    let full = dir.path().join("full");
    assert!(run(&scene, &full, &["--frames", "6"]).status.success());
    let out = dir.path().join("out");
    let o = run_env(
        &scene,
        &out,
        &["--frames", "6"],
        &[("SOFTSUB_TEST_KILL_AT", "renamed:1")],
    );
    common::assert_killed(&o);
    assert!(out.join("pdc/goo.0.pdc").exists());
    assert!(!out.join("tiny.0000.sim").exists());
    assert_eq!(state(&out).expect("a state").last_frame, None);
    let o = run(&scene, &out, &["--frames", "6", "--resume"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert_same_tree(&full, &out);
}

const MESH_SCENE: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<Scene Name="m" Frames="20" Substeps="8">
  <Environment Width="12" Height="12" Depth="12"/>
  <Fluid Name="goo"><Mesh Filename="blob.obj" Spacing="0.5"/></Fluid>
  <Object Name="post" Filename="post.obj" ParticleSize="0.25" InitialPosition="0 1 0" UniformScale="2" IsDynamic="true" Mass="5"/>
</Scene>
"#;

/// A unit cube from `(x, y, z)`.
fn cube(x: f64, y: f64, z: f64) -> String {
    let mut s = String::new();
    for (dx, dy, dz) in [
        (0., 0., 0.),
        (1., 0., 0.),
        (1., 1., 0.),
        (0., 1., 0.),
        (0., 0., 1.),
        (1., 0., 1.),
        (1., 1., 1.),
        (0., 1., 1.),
    ] {
        s.push_str(&format!("v {} {} {}\n", x + dx, y + dy, z + dz));
    }
    s + "f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n"
}

/// resume-ignores-mesh-edit: the fingerprint covers the input files the scene names
/// (an object's OBJ, a fluid's `<Mesh>`); a resume after one was edited is refused,
/// naming that file and only it.
#[test]
fn an_edited_input_mesh_refuses_the_resume_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write(dir.path(), "m.scene", MESH_SCENE);
    write(dir.path(), "post.obj", &cube(0.0, 0.0, 0.0));
    write(dir.path(), "blob.obj", &cube(-3.0, 5.0, -3.0));
    let out = dir.path().join("w");
    assert!(run(&scene, &out, &["--frames", "3"]).status.success());
    // Unchanged inputs resume.
    let o = run(&scene, &out, &["--frames", "5", "--resume"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    // The same particle count, moved by 0.1.
    write(dir.path(), "post.obj", &cube(0.1, 0.0, 0.0));
    let before = tree(&out);
    let o = run(&scene, &out, &["--frames", "10", "--resume"]);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("the input file `post.obj` the scene names has changed since its run"),
        "{err}"
    );
    assert!(!err.contains("blob.obj"), "{err}");
    assert!(!err.contains("the scene file has changed"), "{err}");
    assert!(tree(&out) == before, "a refused resume changed the folder");
    // A fluid's mesh too.
    write(dir.path(), "post.obj", &cube(0.0, 0.0, 0.0));
    write(dir.path(), "blob.obj", &cube(-3.0, 5.5, -3.0));
    let err = text(&run(&scene, &out, &["--frames", "10", "--resume"]).stderr);
    assert!(
        err.contains("`blob.obj`") && !err.contains("post.obj"),
        "{err}"
    );
}

/// Whether a GPU adapter is usable (skips with a message, fails under CI).
fn have_gpu() -> bool {
    super::common::gpu_or_skip("the GPU interrupt test").is_some()
}

/// gpu-interrupt-resume-command-fails: an interrupted GPU run prints a command that
/// works. The GPU backend saves its solver state (issue 26), so that command resumes
/// (`gpu_resume.rs` checks the bytes).
#[test]
fn an_interrupted_gpu_run_prints_a_command_that_works() {
    if !have_gpu() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let scene = write(dir.path(), "tiny.scene", TINY);
    let out = dir.path().join("o");
    let mut c = softsub();
    c.arg("run")
        .arg(&scene)
        .args(["--backend", "gpu", "--frames", "8", "--out"])
        .arg(&out)
        .env("SOFTSUB_TEST_KILL_AT", "renamed:5:TERM");
    // SIGTERM once frame 2's files are in (2 files a frame): the run stops after a frame.
    let o = finish(c);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(143), "{err}");
    assert!(!err.contains("this run cannot be resumed"), "{err}");
    let resume = err
        .lines()
        .find_map(|l| l.strip_prefix("resume with: "))
        .unwrap_or_else(|| panic!("no resume command in: {err}"));
    assert!(resume.contains("--resume"), "{resume}");
    assert!(!out.join("tiny.0008.sim").exists());
    // The printed command works.
    let mut c = Command::new("sh");
    c.arg("-c").arg(resume).env_remove("SOFTSUB_TEST_KILL_AT");
    let o = finish(c);
    assert!(o.status.success(), "{resume}: {}", text(&o.stderr));
    assert!(out.join("tiny.0008.sim").exists());
}

/// Makes a hostile file at a path.
type Make<'a> = dyn Fn(&Path) + 'a;

/// Issue 24, item 6: the lock and the state are used only as regular files of bounded
/// size, never through a link: a link, a FIFO, a folder or an oversized file there is
/// refused with a message naming it, and the link's target is left alone.
#[test]
fn a_linked_special_or_oversized_lock_or_state_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write(dir.path(), "tiny.scene", TINY);
    let target = write(dir.path(), "precious.txt", "keep me");
    let fifo = |p: &Path| {
        let c = std::ffi::CString::new(p.as_os_str().as_encoded_bytes()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0);
    };
    for name in ["softsub.lock", "softsub.state"] {
        let cases: [(&str, &Make<'_>); 4] = [
            ("symbolic link", &|p| {
                std::os::unix::fs::symlink(&target, p).unwrap();
            }),
            ("FIFO", &|p| fifo(p)),
            ("folder", &|p| std::fs::create_dir(p).unwrap()),
            ("more than", &|p| {
                let f = std::fs::File::create(p).unwrap();
                f.set_len(4 << 30).unwrap();
            }),
        ];
        for (want, make) in cases {
            let out = dir
                .path()
                .join(format!("out-{name}-{}", want.replace(' ', "-")));
            std::fs::create_dir_all(&out).unwrap();
            make(&out.join(name));
            for extra in [&[][..], &["--resume"][..]] {
                let mut args = vec!["--frames", "2"];
                args.extend_from_slice(extra);
                let o = run(&scene, &out, &args);
                let err = text(&o.stderr);
                assert_eq!(o.status.code(), Some(1), "{name} {want} {extra:?}: {err}");
                assert!(
                    err.contains(want) && err.contains(name),
                    "{name} {want} {extra:?}: {err}"
                );
                assert!(!out.join("tiny.0000.sim").exists(), "{name} {want}: ran");
            }
            assert_eq!(std::fs::read_to_string(&target).unwrap(), "keep me");
        }
    }
}

const FAR_TOO_SLOW: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<Scene Name="slow" FramesPerSecond="1e-9" Frames="5" Substeps="4">
  <Environment Width="10" Height="10" Depth="10"/>
  <Fluid Name="goo" ParticleSize="1">
    <Box Min="-1 1 -1" Max="0 2 0" Spacing="1"/>
  </Fluid>
</Scene>
"#;

/// misc-messages, FramesPerSecond="1e-9": no substep count the advice could name is
/// stable, so the advice names the frame rate instead of `--substeps 1000000` (which,
/// followed, gave the same advice again).
#[test]
fn a_frame_too_long_for_any_substep_count_blames_the_frame_rate() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write(dir.path(), "slow.scene", FAR_TOO_SLOW);
    let out = dir.path().join("out");
    for substeps in ["4", "1000000"] {
        let mut c = softsub();
        c.arg("run")
            .arg(&scene)
            .args([
                "--backend",
                "cpu",
                "--frames",
                "1",
                "--substeps",
                substeps,
                "--out",
            ])
            .arg(&out)
            .arg("--overwrite");
        let o = finish(c);
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(err.contains("diverged"), "{err}");
        assert!(
            err.contains("no substep count fixes it")
                && err.contains("FramesPerSecond=0.000000001")
                && err.contains("raise the scene's FramesPerSecond"),
            "{err}"
        );
        assert!(!err.contains("--substeps 1000000`"), "{err}");
    }
    let mut c = softsub();
    c.arg("check").arg(&scene).args(["--backend", "cpu"]);
    let o = finish(c);
    let said = text(&o.stdout);
    assert!(
        said.contains("no substep count fixes it") && !said.contains("use at least --substeps"),
        "{said}"
    );
}

/// A shorter rerun of the same scene and settings leaves none of the longer run's later
/// frames behind, in any format: `.sim` and `.pdc` as before, and the PLY, VTP,
/// surface OBJ and USD clip files too (which used to stay, so the folder mixed runs).
#[test]
fn a_shorter_rerun_removes_every_formats_later_frames() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write(dir.path(), "tiny.scene", TINY);
    let out = dir.path().join("o");
    let formats = ["--format", "sim,pdc,ply,vtk,usd,surface"];
    let long = run(&scene, &out, &[&["--frames", "5"][..], &formats].concat());
    assert!(long.status.success(), "{}", text(&long.stderr));
    for later in [
        "ply/goo.0005.ply",
        "vtk/goo.0005.vtp",
        "surface/goo.0005.obj",
        "usd/tiny.0005.usda",
    ] {
        assert!(
            out.join(later).is_file(),
            "the 5-frame run wrote no {later}"
        );
    }
    let short = run(&scene, &out, &[&["--frames", "2"][..], &formats].concat());
    assert!(short.status.success(), "{}", text(&short.stderr));
    let left: Vec<String> = tree(&out)
        .into_keys()
        .filter(|name| {
            ["0003", "0004", "0005", ".750.", ".1000.", ".1250."]
                .iter()
                .any(|n| name.contains(n))
        })
        .collect();
    assert!(
        left.is_empty(),
        "the 2-frame rerun left the 5-frame run's later frames: {left:?}"
    );
    for kept in [
        "ply/goo.0002.ply",
        "vtk/goo.0002.vtp",
        "surface/goo.0002.obj",
        "usd/tiny.0002.usda",
    ] {
        assert!(out.join(kept).is_file(), "the 2-frame rerun has no {kept}");
    }
}

/// Issue 26: a pour (an emitter, a sink, a lifespan) killed by `kill -9` mid-pour and
/// resumed writes the files of one uninterrupted run, byte for byte: the emitters'
/// births, the ids given, the ages and the substep clock are in the run state.
#[test]
fn a_pour_killed_mid_pour_resumes_to_the_same_files() {
    const POUR: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<Scene Name="pour" Frames="30" Substeps="8">
  <Environment Width="12" Height="12" Depth="12"/>
  <Fluid Name="goo" Lifespan="0.8" LifespanSpread="0.3">
    <Box Min="-1 1 -1" Max="1 2 1" Spacing="1"/>
    <Emitter Shape="Disc" Position="0 9 0" Radius="1.5" Speed="2" Spread="15" Rate="40" Seed="3"/>
  </Fluid>
  <Sink Shape="Box" Position="5 0.5 0" Size="2 1 12"/>
</Scene>
"#;
    // Two files a frame (.sim, .pdc): the 33rd rename is inside frame 16.
    killed_pour_resumes(POUR, 33);
}

/// Issue 26 (emitters in motion): a pour from a thrown body's surface, speed-driven and
/// keyed, inheriting the body's velocity, killed mid-pour: the distance the body has
/// moved is in the run state, and the resumed run writes the same files.
#[test]
fn a_moving_object_pour_killed_mid_pour_resumes_to_the_same_files() {
    const POUR: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<Scene Name="pour" Frames="30" Substeps="8">
  <Environment Width="16" Height="12" Depth="12"/>
  <Fluid Name="goo" MaxParticles="300">
    <Emitter Shape="Object" Object="ball" RatePerDistance="8" InheritVelocity="0.5"
             Speed="1" Spread="20" Seed="4">
      <Key Time="0" Rate="0"/>
      <Key Time="0.5" Rate="30"/>
      <Key Time="0.9" Active="false"/>
    </Emitter>
  </Fluid>
  <Object Name="ball" Shape="Sphere" Radius="1" ParticleSize="0.5"
          InitialPosition="-5 6 0" InitialLinearVelocity="6 3 0"/>
</Scene>
"#;
    // One .sim and one .pdc a frame, plus the ball's geometry: inside frame 15 or so.
    killed_pour_resumes(POUR, 31);
}

/// Runs `scene` uninterrupted, then killed (`kill -9`) at the `kill_at`-th rename and
/// resumed: the same files, byte for byte, and the last frame holds births.
fn killed_pour_resumes(body: &str, kill_at: u32) {
    let dir = tempfile::tempdir().unwrap();
    let scene = write(dir.path(), "pour.scene", body);
    let full = dir.path().join("full");
    assert!(run(&scene, &full, &["--frames", "30"]).status.success());
    let out = dir.path().join("out");
    let o = run_env(
        &scene,
        &out,
        &["--frames", "30"],
        &[("SOFTSUB_TEST_KILL_AT", &format!("renamed:{kill_at}"))],
    );
    common::assert_killed(&o);
    let last = state(&out).expect("a state").last_frame;
    assert!(last.is_some_and(|f| f > 5 && f < 30), "{last:?}");
    let o = run(&scene, &out, &["--frames", "30", "--resume"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert_same_tree(&full, &out);
    // It poured: the last frame holds births.
    let sim = std::fs::read_to_string(out.join("pour.0030.sim")).unwrap();
    assert!(sim.contains("<Ids>"), "{}", &sim[..300.min(sim.len())]);
}
