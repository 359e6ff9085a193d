//! Long runs you can trust (issue 12): `check` refuses what `run` refuses, with a
//! location; no panic on closed or full output streams; interrupts finish the frame and
//! say how to resume; `--resume` ends byte-identical to an uninterrupted run (dynamic
//! bodies included); one run per folder; stale temporaries and frames removed.

use crate::common::{self, assert_same_tree, tree};

use softsub::backend::cpu::CpuSolver;
use softsub::backend::solver::{Solver, SolverOptions};
use softsub::cli::runfolder::{self, Existing};
use softsub::output::{OutputFormats, OutputLayout};
use softsub::run::{RunConfig, simulate_long};
use softsub::scene::load_scene;
use softsub::world::{World, WorldOptions};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

fn softsub() -> Command {
    Command::new(env!("CARGO_BIN_EXE_softsub"))
}

fn quick() -> String {
    std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/quick.scene")).unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// `quick.scene` with two dynamic bodies dropped into it.
fn bodies_scene() -> String {
    quick().replace(
        "</Scene>",
        r#"  <Object Name="ball" Shape="Sphere" Radius="1.5" ParticleSize="0.5" InitialPosition="0 14 0" InitialAngularVelocity="0 1 2"/>
  <Object Name="crate" Shape="Box" Width="2" Height="2" Depth="2" ParticleSize="0.5" InitialPosition="4 14 0"/>
</Scene>"#,
    )
}

// ------------------------------------------------------------- check refuses

/// `check` and `run` both refuse `scene_text` with a message containing every `want`;
/// `run` writes nothing.
fn refused(scene_text: &str, extra: &[&str], want: &[&str]) -> String {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("s.scene");
    std::fs::write(&scene, scene_text).unwrap();
    let mut last = String::new();
    for cmd in ["check", "run"] {
        let out = dir.path().join("out");
        let mut c = softsub();
        c.arg(cmd)
            .arg(&scene)
            .args(["--backend", "cpu"])
            .args(extra);
        if cmd == "run" {
            c.arg("--out").arg(&out);
        }
        let o = c.output().unwrap();
        let err = text(&o.stderr);
        assert!(
            !o.status.success(),
            "{cmd} accepted it: {}",
            text(&o.stdout)
        );
        assert_ne!(o.status.code(), Some(101), "{cmd} panicked: {err}");
        for w in want {
            assert!(err.contains(w), "{cmd}: `{w}` missing in: {err}");
        }
        assert!(err.len() < 4000, "{cmd}: {} bytes of stderr", err.len());
        assert!(!out.exists(), "{cmd} wrote {}", out.display());
        let stray: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n != "s.scene" && !n.ends_with(".obj"))
            .collect();
        assert!(stray.is_empty(), "{cmd} wrote {stray:?}");
        last = err;
    }
    last
}

#[test]
fn names_that_cannot_be_file_names_are_refused_with_their_location() {
    let q = quick();
    for name in [".", ".."] {
        refused(
            &q.replace(r#"Name="quick""#, &format!(r#"Name="{name}""#)),
            &[],
            &["s.scene:6:8", "`Name`", "must not be `.` or `..`"],
        );
        refused(
            &q.replace(r#"Name="oil""#, &format!(r#"Name="{name}""#)),
            &[],
            &["s.scene:19:", "`Name`"],
        );
    }
    // 201 bytes: too long once suffixes and temporary names are added.
    refused(
        &q.replace(r#"Name="quick""#, &format!(r#"Name="{}""#, "q".repeat(201))),
        &[],
        &["s.scene:6:8", "too long: 201 bytes, at most 200"],
    );
    refused(
        &q.replace(r#"Name="honey""#, &format!(r#"Name="{}""#, "h".repeat(240))),
        &[],
        &["s.scene:14:", "too long: 240 bytes"],
    );
    // A 50 MB name is neither accepted nor echoed in full.
    let err = refused(
        &q.replace(
            r#"Name="quick""#,
            &format!(r#"Name="{}""#, "x".repeat(50_000_000)),
        ),
        &[],
        &["too long: 50000000 bytes", "…"],
    );
    assert!(err.len() < 1000, "{err}");
}

#[test]
fn frame_rate_and_values_beyond_f32_are_refused_where_they_are() {
    let q = quick();
    for fps in ["7000", "6000.5", "1e300"] {
        refused(
            &q.replace(
                r#"FramesPerSecond="24""#,
                &format!(r#"FramesPerSecond="{fps}""#),
            ),
            &[],
            &["s.scene:6:21", "`FramesPerSecond`"],
        );
    }
    refused(
        &q.replace(r#"InitialSpeed="1 0 0""#, r#"InitialSpeed="1e39 0 0""#),
        &[],
        &["s.scene:15:", "`InitialSpeed`", "beyond the f32 range"],
    );
    refused(
        &q.replace(r#"Min="-8 2 -2""#, r#"Min="-1e39 2 -2""#),
        &[],
        &["s.scene:17:", "`Min`", "f32"],
    );
    refused(
        &q.replace(r#"Gravity="0 -9.81 0""#, r#"Gravity="0 -1e30 0""#),
        &[],
        &["s.scene:9:", "`Gravity`", "magnitude <= 1000000"],
    );
    let body = |attrs: &str| {
        q.replace(
            "</Scene>",
            &format!("  <Object Name=\"b\" ParticleSize=\"0.5\" {attrs}/>\n</Scene>"),
        )
    };
    refused(
        &body(r#"Shape="Sphere" Radius="1e308""#),
        &[],
        &["s.scene:24:", "`Radius`", "f32"],
    );
    refused(
        &body(r#"Shape="Sphere" Radius="1" Mass="1e300""#),
        &[],
        &["`Mass`", "f32"],
    );
}

#[test]
fn malformed_xml_is_refused_with_the_cause() {
    let q = quick();
    refused(
        &q.replace(r#"Name="quick""#, r#"Name="a<b""#),
        &[],
        &["s.scene:6:", "must not contain `<`", "not well-formed"],
    );
    refused(
        &q.replace(r#"Name="honey""#, r#"Name="honey" Name="again""#),
        &[],
        &["s.scene:14:", "duplicate attribute `Name`"],
    );
    refused(
        &format!("\u{feff}\u{feff}{q}"),
        &[],
        &["s.scene:1:", "second byte order mark"],
    );
}

#[test]
fn object_meshes_are_read_during_check_and_their_errors_located() {
    let dir = tempfile::tempdir().unwrap();
    let hole = dir.path().join("hole.obj");
    std::fs::write(
        &hole,
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\n",
    )
    .unwrap();
    let nan = dir.path().join("nan.obj");
    std::fs::write(
        &nan,
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv nan 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n",
    )
    .unwrap();
    let binary = dir.path().join("binary.obj");
    std::fs::write(&binary, [0u8, 159, 146, 150, 255, 0, 1, 2]).unwrap();
    let q = quick();
    let object = |file: &str| {
        q.replace(
            "</Scene>",
            &format!("  <Object Name=\"m\" Filename=\"{file}\" ParticleSize=\"0.5\"/>\n</Scene>"),
        )
    };
    let at = "s.scene:24:";
    for (file, want) in [
        ("/dev/zero", "not a regular file"),
        ("/tmp", "a directory"),
        ("missing.obj", "cannot open"),
        (hole.to_str().unwrap(), "not closed"),
        (nan.to_str().unwrap(), "not finite"),
        (binary.to_str().unwrap(), "binary.obj"),
    ] {
        refused(&object(file), &[], &[at, "`Filename`", want, file]);
    }
    // A fluid's <Mesh> and `voxelize` refuse /dev/zero before reading it.
    refused(
        &q.replace(
            r#"<Box Min="2 2 -2" Max="9 5 5" Spacing="1" Jitter="0.05" Seed="2"/>"#,
            r#"<Mesh Filename="/dev/zero" Spacing="1"/>"#,
        ),
        &[],
        &["s.scene:22:", "not a regular file"],
    );
    let o = softsub()
        .args(["voxelize", "/dev/zero", "--spacing", "1"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o.stderr).contains("not a regular file"));
}

#[test]
fn bad_flags_are_refused() {
    let q = quick();
    refused(
        &q,
        &["--substeps", "0"],
        &["--substeps", "must be at least 1"],
    );
    refused(
        &q,
        &["--table", "1000000000"],
        &["1000000000", "sample count in [2, 1048576]"],
    );
}

#[test]
fn check_with_backend_gpu_fails_without_an_adapter() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("s.scene");
    std::fs::write(&scene, quick()).unwrap();
    let o = softsub()
        .args(["check", "--backend", "gpu"])
        .arg(&scene)
        .env("VK_DRIVER_FILES", "/nonexistent/none.json")
        .env("VK_ICD_FILENAMES", "/nonexistent/none.json")
        .env("WGPU_BACKEND", "vulkan")
        .output()
        .unwrap();
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("--backend gpu") && err.contains("no GPU adapter"),
        "{err}"
    );
}

/// Whether a GPU adapter is usable (skips with a message, fails under CI). Not from
/// `softsub info`'s output: it prints the CPU's SIMD levels on any machine.
fn have_gpu() -> bool {
    common::gpu_or_skip("a GPU test of long runs").is_some()
}

#[test]
fn no_xdg_runtime_dir_noise_from_the_driver() {
    if !have_gpu() {
        return;
    }
    for args in [&["info"][..], &["check", "--backend", "gpu"][..]] {
        let mut c = softsub();
        c.args(args);
        if args.len() > 1 {
            c.arg(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/quick.scene"));
        }
        let o = c.env_remove("XDG_RUNTIME_DIR").output().unwrap();
        let err = text(&o.stderr);
        assert!(o.status.success(), "{args:?}: {err}");
        assert!(!err.contains("XDG_RUNTIME_DIR"), "{args:?}: {err}");
    }
}

// ------------------------------------------------------------- output streams

#[test]
fn closed_or_full_stdout_ends_quietly() {
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/quick.scene");
    // `| head -0`: the reader is gone before the first line.
    let mut child = softsub()
        .args(["check", scene])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(141), "{err}");
    assert!(
        !err.contains("panicked") && !err.contains("Broken pipe"),
        "{err}"
    );

    let full = std::fs::OpenOptions::new().write(true).open("/dev/full");
    if let Ok(full) = full {
        let o = softsub()
            .args(["check", scene])
            .stdout(full)
            .output()
            .unwrap();
        let err = text(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(!err.contains("panicked"), "{err}");
        assert!(err.contains("No space left"), "{err}");
    }
}

// ------------------------------------------------------------- the output folder

fn write_scene(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn run(scene: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    softsub()
        .arg("run")
        .arg(scene)
        .args(["--backend", "cpu", "--out"])
        .arg(out)
        .args(extra)
        .env("RAYON_NUM_THREADS", "2")
        .output()
        .unwrap()
}

#[test]
fn geo_meshes_go_inside_the_output_folder() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path(), "b.scene", &bodies_scene());
    let out = dir.path().join("nested").join("out");
    let o = run(&scene, &out, &["--frames", "2"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(out.join("quickGeo/ball.obj").is_file());
    assert!(out.join("quickGeo/crate.obj").is_file());
    // Nothing outside --out.
    let beside: Vec<_> = std::fs::read_dir(dir.path().join("nested"))
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(beside, vec![std::ffi::OsString::from("out")]);
    let sim = std::fs::read_to_string(out.join("quick.0001.sim")).unwrap();
    assert!(
        sim.contains(r#"Filename="quickGeo/ball.obj""#),
        "{sim:.400}"
    );
}

#[test]
fn a_second_run_into_a_locked_folder_is_refused_naming_the_holder() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path(), "q.scene", &quick());
    let out = dir.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    let held = softsub::output::lock::OutputLock::acquire(&out).unwrap();
    let o = run(&scene, &out, &["--frames", "2"]);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("another softsub run"), "{err}");
    assert!(
        err.contains(&format!("pid {}", std::process::id())),
        "{err}"
    );
    // The holder's start as a date and time (UTC), not seconds since the epoch.
    let started = err
        .split("started ")
        .nth(1)
        .and_then(|s| s.get(..20))
        .unwrap_or_else(|| panic!("no start time in: {err}"));
    assert!(
        started.len() == 20
            && started.as_bytes()[4] == b'-'
            && started.as_bytes()[10] == b'T'
            && started.ends_with('Z'),
        "start time `{started}` in: {err}"
    );
    assert!(!out.join("quick.0000.sim").exists());
    drop(held);
    assert!(
        !out.join("softsub.lock").exists(),
        "the lock file is removed"
    );
    let o = run(&scene, &out, &["--frames", "2"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        !out.join("softsub.lock").exists(),
        "the run removes its lock"
    );
}

#[test]
fn foreign_frames_refused_overwrite_replaces_shorter_rerun_leaves_nothing_stale() {
    let dir = tempfile::tempdir().unwrap();
    let a = write_scene(dir.path(), "a.scene", &quick());
    // Another scene with the same fluid names.
    let b = write_scene(
        dir.path(),
        "b.scene",
        &quick().replace(r#"Name="quick""#, r#"Name="other""#),
    );
    let out = dir.path().join("out");
    assert!(run(&a, &out, &["--frames", "6"]).status.success());
    let o = run(&b, &out, &["--frames", "3"]);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("another scene or other settings"), "{err}");
    assert!(
        out.join("quick.0006.sim").exists(),
        "refused run removed frames"
    );
    // Other settings of the same scene are refused too, naming the one that differs, and
    // the refused run leaves no folder of its own formats behind.
    let o = run(
        &a,
        &out,
        &["--frames", "3", "--substeps", "4", "--format", "sim,ply"],
    );
    let err = text(&o.stderr);
    assert!(
        err.contains("another scene or other settings")
            && err.contains("`8 substeps` in its run, `4 substeps` in this one"),
        "{err}"
    );
    assert!(!out.join("ply").exists(), "a refused run left ply/");
    // Frames not written by a run (no state) are refused.
    let loose = dir.path().join("loose");
    std::fs::create_dir_all(&loose).unwrap();
    std::fs::write(loose.join("x.0001.sim"), "<Frame/>").unwrap();
    let o = run(&a, &loose, &["--frames", "1"]);
    assert!(
        text(&o.stderr).contains("without a run state"),
        "{}",
        text(&o.stderr)
    );

    let o = run(&b, &out, &["--frames", "3", "--overwrite"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let names: Vec<String> = tree(&out).into_keys().collect();
    assert!(names.iter().all(|n| !n.starts_with("quick.")), "{names:?}");
    assert!(out.join("other.0003.sim").exists());
    assert!(!out.join("pdc/honey.1000.pdc").exists(), "{names:?}");
    // A shorter rerun of the same scene: no later frames remain.
    assert!(run(&b, &out, &["--frames", "1"]).status.success());
    let sims: Vec<String> = tree(&out)
        .into_keys()
        .filter(|n| n.ends_with(".sim") || n.ends_with(".pdc"))
        .collect();
    assert_eq!(
        sims,
        vec![
            "other.0000.sim",
            "other.0001.sim",
            "pdc/honey.0.pdc",
            "pdc/honey.250.pdc",
            "pdc/oil.0.pdc",
            "pdc/oil.250.pdc"
        ]
    );
}

#[test]
fn damaged_or_foreign_state_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let a = write_scene(dir.path(), "a.scene", &quick());
    let out = dir.path().join("out");
    assert!(run(&a, &out, &["--frames", "3"]).status.success());
    let state = out.join("softsub.state");
    let mut bytes = std::fs::read(&state).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 1;
    std::fs::write(&state, &bytes).unwrap();
    let o = run(&a, &out, &["--frames", "5", "--resume"]);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("damaged") && err.contains("checksum"), "{err}");
    std::fs::write(&state, "not a state file at all").unwrap();
    let err = text(&run(&a, &out, &["--frames", "5", "--resume"]).stderr);
    assert!(err.contains("not a softsub run state file"), "{err}");
    // --overwrite starts again.
    assert!(
        run(&a, &out, &["--frames", "2", "--overwrite"])
            .status
            .success()
    );
}

// ------------------------------------------------------------- interrupts and resume

/// Starts a run of `frames` frames, waits until frame `after` exists, sends `signal`.
fn interrupted_run(
    scene: &Path,
    out: &Path,
    frames: u32,
    after: u32,
    signal: i32,
) -> std::process::Output {
    let child = softsub()
        .arg("run")
        .arg(scene)
        .args(["--backend", "cpu", "--frames", &frames.to_string(), "--out"])
        .arg(out)
        .env("RAYON_NUM_THREADS", "2")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let target = out.join(format!("quick.{after:04}.sim"));
    let start = Instant::now();
    while !target.exists() {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "no frame {after}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    // SAFETY: signalling our own child by its pid.
    unsafe { libc::kill(child.id() as i32, signal) };
    child.wait_with_output().unwrap()
}

#[test]
fn sigint_and_sigterm_finish_the_frame_and_resume_is_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path(), "q.scene", &quick());
    let frames = 600;
    let full = dir.path().join("full");
    let o = run(&scene, &full, &["--frames", &frames.to_string()]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    for (signal, code, name) in [
        (libc::SIGINT, 130, "SIGINT"),
        (libc::SIGTERM, 143, "SIGTERM"),
    ] {
        let part = dir.path().join(format!("part-{name}"));
        let o = interrupted_run(&scene, &part, frames, 5, signal);
        let err = text(&o.stderr);
        if o.status.success() {
            // The run beat the signal: nothing to resume, but still a valid run.
            eprintln!("{name}: the run ended before the signal");
            assert_same_tree(&full, &part);
            continue;
        }
        assert_eq!(o.status.code(), Some(code), "{err}");
        assert!(
            err.contains(&format!("{name}: stopped after frame")),
            "{err}"
        );
        assert!(
            err.contains("resume with: ") && err.contains("--resume"),
            "{err}"
        );
        // Only complete frames: every .sim has its two .pdc files.
        let t = tree(&part);
        let sims = t.keys().filter(|k| k.ends_with(".sim")).count();
        let pdcs = t.keys().filter(|k| k.ends_with(".pdc")).count();
        assert_eq!(pdcs, 2 * sims, "{:?}", t.keys().collect::<Vec<_>>());
        assert!(!t.keys().any(|k| k.contains(".tmp-")));
        assert!(sims < frames as usize + 1, "stopped early");
        // Stale temporaries, whoever left them, are removed by the next run.
        std::fs::write(part.join(".quick.0099.sim.tmp-4242"), "x").unwrap();
        std::fs::write(part.join("pdc/.honey.9.pdc.tmp-77"), "x").unwrap();
        let o = run(
            &scene,
            &part,
            &["--frames", &frames.to_string(), "--resume"],
        );
        assert!(o.status.success(), "{}", text(&o.stderr));
        assert_same_tree(&full, &part);
    }
}

#[test]
fn kill_9_leaves_complete_frames_and_resume_is_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path(), "q.scene", &quick());
    let frames = 400;
    let full = dir.path().join("full");
    assert!(
        run(&scene, &full, &["--frames", &frames.to_string()])
            .status
            .success()
    );
    let part = dir.path().join("part");
    let o = interrupted_run(&scene, &part, frames, 20, libc::SIGKILL);
    if o.status.success() {
        eprintln!("the run ended before SIGKILL");
    }
    let o = run(
        &scene,
        &part,
        &["--frames", &frames.to_string(), "--resume"],
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert_same_tree(&full, &part);
}

/// The library path with dynamic bodies: stop after frame 7 (as a signal would), resume
/// in a new solver, compare every file with an uninterrupted run.
#[test]
fn resume_with_dynamic_bodies_is_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    let scene_path = write_scene(dir.path(), "b.scene", &bodies_scene());
    let frames = 20;
    let settings = "test settings";
    let go = |out: &Path, stop_after: Option<u32>, existing: Existing| {
        let scene = load_scene(&scene_path).unwrap();
        let world = World::from_scene(scene, WorldOptions::default()).unwrap();
        assert!(world.has_dynamic_bodies());
        let mut solver = CpuSolver::<f32>::new(world, SolverOptions::default());
        let layout = OutputLayout::new(
            &scene_path,
            "quick",
            24.0,
            Some(out.to_path_buf()),
            OutputFormats::default(),
        )
        .unwrap();
        layout.prepare().unwrap();
        let fp = runfolder::fingerprint(&scene_path, settings).unwrap();
        let folder = runfolder::open(&layout, fp, existing, &mut solver).unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let summary = simulate_long(
            &mut solver as &mut dyn Solver,
            RunConfig {
                frames,
                layout: Some(layout),
                check_every: 1,
            },
            folder.long_run(Some(stop)),
            |f| {
                if Some(f) == stop_after {
                    flag.store(true, Ordering::SeqCst);
                }
            },
        )
        .unwrap();
        (summary, folder.resumed_from)
    };
    let full = dir.path().join("full");
    let (s, _) = go(&full, None, Existing::Refuse);
    assert!(!s.interrupted && s.last_frame == frames);
    let part = dir.path().join("part");
    let (s, _) = go(&part, Some(7), Existing::Refuse);
    assert!(s.interrupted && s.last_frame == 7, "{s:?}");
    assert!(!part.join("quick.0008.sim").exists());
    let (s, from) = go(&part, None, Existing::Resume);
    assert_eq!(from, Some(7));
    assert_eq!((s.frames, s.last_frame), (frames - 7, frames));
    assert_same_tree(&full, &part);
    // The bodies moved (the test would be empty otherwise).
    let a = std::fs::read_to_string(full.join("quick.0000.sim")).unwrap();
    let b = std::fs::read_to_string(full.join("quick.0020.sim")).unwrap();
    let pos = |t: &str| {
        t.lines()
            .find(|l| l.contains("Name=\"ball\""))
            .unwrap()
            .to_string()
    };
    assert_ne!(pos(&a), pos(&b));
}

#[test]
fn a_second_ctrl_c_stops_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path(), "q.scene", &quick());
    let out = dir.path().join("out");
    // Frames of 8000 substeps: a second or more each, so the signals land mid-frame.
    let child = softsub()
        .arg("run")
        .arg(&scene)
        .args([
            "--backend",
            "cpu",
            "--substeps",
            "8000",
            "--frames",
            "50",
            "--out",
        ])
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !out.join("quick.0000.sim").exists() {
        assert!(start.elapsed() < Duration::from_secs(60));
        std::thread::sleep(Duration::from_millis(5));
    }
    // Frame 0's file is written by the writer thread while the run still captures
    // frame 0's state: a signal then would stop the run before frame 1 (a clean stop,
    // not the one under test). Frame 1 has begun well within this wait.
    std::thread::sleep(Duration::from_millis(250));
    let pid = child.id() as i32;
    // SAFETY: signalling our own child.
    unsafe { libc::kill(pid, libc::SIGINT) };
    std::thread::sleep(Duration::from_millis(100));
    let second = Instant::now();
    unsafe { libc::kill(pid, libc::SIGINT) };
    let o = child.wait_with_output().unwrap();
    let waited = second.elapsed();
    assert_eq!(o.status.code(), Some(130), "{}", text(&o.stderr));
    assert!(
        waited < Duration::from_millis(500),
        "took {waited:?} after the second"
    );
    assert!(
        !text(&o.stderr).contains("resume with"),
        "{}",
        text(&o.stderr)
    );
}

/// Formats are not settings: the same scene and settings with more formats runs again
/// (pointing at `export`), while a resume with other formats is refused (its earlier
/// frames would lack them).
#[test]
fn other_formats_of_the_same_run_are_not_other_settings() {
    let dir = tempfile::tempdir().unwrap();
    let a = write_scene(dir.path(), "a.scene", &quick());
    let out = dir.path().join("out");
    assert!(run(&a, &out, &["--frames", "3"]).status.success());
    let o = run(&a, &out, &["--frames", "3", "--format", "sim,pdc,ply"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(out.join("ply/honey.0003.ply").exists());
    // Writer temporaries in any format's folder, whoever left them, go at the next run,
    // whatever its formats.
    let stale = [
        out.join("ply/.honey.0009.ply.tmp-4242"),
        out.join("usd/.quick.0001.usda.tmp-77"),
        out.join("surface/.honey.0002.obj.tmp-5"),
    ];
    for s in &stale {
        std::fs::create_dir_all(s.parent().unwrap()).unwrap();
        std::fs::write(s, "x").unwrap();
    }
    let o = run(&a, &out, &["--frames", "3", "--format", "sim,pdc,ply"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    for s in &stale {
        assert!(!s.exists(), "{} left", s.display());
    }
    let o = run(&a, &out, &["--frames", "5", "--format", "sim", "--resume"]);
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("written as formats sim,pdc,ply") && err.contains("softsub export"),
        "{err}"
    );
    assert!(!out.join("quick.0004.sim").exists());
}
