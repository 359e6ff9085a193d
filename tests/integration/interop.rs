//! The USD, PLY and VTK outputs read back by the real readers: usd-core's `pxr` (what
//! Houdini, Blender and every USD application link), `plyfile`, and VTK's own
//! `vtkXMLPolyDataReader` (what ParaView uses; the `.pvd` is parsed as the XML it is,
//! since the VTK wheel has no PVD reader: that one lives in ParaView), compared with the
//! `.sim` frames and `.pdc` caches of the same run by `tests/interop/check_run.py`.
//!
//! Python: `$SOFTSUB_PYTHON`, else `/opt/softsub-venv/bin/python` (which `.ci/run`
//! creates), with `pxr`, `plyfile`, `vtk` and `numpy` importable. Without them the tests
//! print a skip message and pass, except when `CI` is set: then they fail.

use crate::common;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const VENV_PYTHON: &str = "/opt/softsub-venv/bin/python";

/// The Python that has the readers, or `None` (skip) outside CI.
fn python() -> Option<PathBuf> {
    common::find_python(
        "SOFTSUB_PYTHON",
        VENV_PYTHON,
        "pxr.Usd, plyfile, vtkmodules.vtkIOXML, numpy",
        "usd-core, plyfile, vtk and numpy",
        "interop test",
    )
}

/// Two fluids, a dynamic spinning ball, a static tilted ramp.
const SCENE: &str = r#"<Scene Name="two-fluids" FramesPerSecond="24" Frames="12" Substeps="8">
  <Environment Width="12" Height="20" Depth="12" NormalAttenuation="0.4" TangentAttenuation="0.8"/>
  <Fluid Name="honey" InteractionDistance="1.6" Amplitude="2" FiniteDistance="1" MinimumForce="-2"
         MaximumForce="20" Viscosity="0.5" ParticleSize="0.8" Colour="1 0.7 0.1">
    <Box Min="-3 1 -1" Max="-1 3 1" Spacing="1" Jitter="0.05" Seed="3"/>
  </Fluid>
  <Fluid Name="oil" InteractionDistance="1.4" Amplitude="1" FiniteDistance="1" MinimumForce="-0.5"
         MaximumForce="20" Viscosity="0.3" ParticleSize="1" Colour="0.9 0.85 0.2" InitialSpeed="0 2 0">
    <Box Min="1 1 -1" Max="3 3 1" Spacing="1" Jitter="0.05" Seed="4"/>
  </Fluid>
  <Object Name="ball" Shape="Sphere" Radius="1" ParticleSize="0.5" Mass="5" InitialPosition="0 8 0"
          InitialAngularVelocity="1 2 0.5" InitialRotation="10 20 30" IsDynamic="true" Colour="0.9 0.1 0.05"/>
  <Object Name="ramp" Shape="Box" Width="4" Height="0.5" Depth="4" ParticleSize="0.5"
          InitialPosition="0 5 0" InitialRotation="10 0 -15" IsDynamic="false"/>
</Scene>"#;

fn softsub(args: &[&str], paths: &[&Path]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_softsub"));
    c.arg("-q").args(args);
    for p in paths {
        c.arg(p);
    }
    c.output().unwrap()
}

/// `softsub -q run --backend cpu [--frames N] --format FORMATS --out OUT SCENE`.
fn run_cpu(scene: &Path, out: &Path, frames: Option<u32>, formats: &str) -> Output {
    let frames = frames.map(|n| n.to_string());
    let mut args = vec!["run", "--backend", "cpu"];
    if let Some(n) = &frames {
        args.extend(["--frames", n.as_str()]);
    }
    args.extend(["--format", formats, "--out"]);
    softsub(&args, &[out, scene])
}

fn write_scene(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// Runs the checker; returns its JSON report (stdout) or its complaint (stderr).
fn check(py: &Path, dir: &Path, fps: f64, extra: &[&str]) -> Result<String, String> {
    let fps = fps.to_string();
    let args: Vec<&str> = [fps.as_str()]
        .into_iter()
        .chain(extra.iter().copied())
        .collect();
    script(py, "check_run.py", dir, &args)
}

/// Runs `tests/interop/SCRIPT DIR ARGS...`; returns its JSON report (stdout) or its
/// complaint (stdout and stderr).
fn script(py: &Path, name: &str, dir: &Path, args: &[&str]) -> Result<String, String> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/interop")
        .join(name);
    let o = Command::new(py)
        .arg(script)
        .arg(dir)
        .args(args)
        .output()
        .unwrap();
    if o.status.success() {
        Ok(String::from_utf8_lossy(&o.stdout).into_owned())
    } else {
        Err(format!(
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        ))
    }
}

fn run_two_fluids(dir: &Path, frames: u32) -> PathBuf {
    let scene = write_scene(dir, "two-fluids.scene", SCENE);
    let out = dir.join("out");
    let o = run_cpu(&scene, &out, Some(frames), "sim,pdc,usd,ply,vtk");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

#[test]
fn a_run_reads_back_equal_to_its_sim_frames_in_usd_plyfile_and_vtk() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = run_two_fluids(dir.path(), 12);
    // Every frame, 0 and the last included.
    let report = check(
        &py,
        &out,
        24.0,
        &["--expect-start", "0", "--expect-end", "12"],
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert!(
        report.contains(r#""usd_prims": ["ball", "honey", "oil", "ramp"]"#),
        "{report}"
    );
    // Each object's Colour is its mesh's displayColor; the ramp gives none: the default.
    assert!(
        report.contains(
            r#""usd_object_colours": {"ball": [0.9, 0.1, 0.05], "ramp": [0.62, 0.64, 0.7]}"#
        ),
        "{report}"
    );
    assert!(report.contains(r#""pvd_timesteps": 13"#), "{report}");
    assert!(
        report.contains(r#""frames": [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]"#),
        "{report}"
    );
    // The transforms compared mean something: the ball moved and turned.
    let last = std::fs::read_to_string(out.join("two-fluids.0012.sim")).unwrap();
    let ball = last.lines().find(|l| l.contains("Name=\"ball\"")).unwrap();
    assert!(!ball.contains("Rotation=\"0 0 0 1\""), "{ball}");
    assert!(!ball.contains("Position=\"0 8 0\""), "{ball}");
}

#[test]
fn the_checker_sees_a_wrong_frame_in_each_format() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = run_two_fluids(dir.path(), 4);
    check(&py, &out, 24.0, &[]).unwrap_or_else(|e| panic!("{e}"));
    // Frame 4's file replaced by frame 3's, one format at a time.
    for (format, a, b) in [
        ("ply", "ply/oil.0003.ply", "ply/oil.0004.ply"),
        ("vtk", "vtk/honey.0003.vtp", "vtk/honey.0004.vtp"),
    ] {
        let saved = std::fs::read(out.join(b)).unwrap();
        std::fs::copy(out.join(a), out.join(b)).unwrap();
        let e = check(&py, &out, 24.0, &["--formats", format]).unwrap_err();
        assert!(e.contains("MISMATCH"), "{format}: {e}");
        std::fs::write(out.join(b), saved).unwrap();
    }
    // A clip whose time sample is at the wrong time: USD no longer finds frame 4's values.
    let clip = out.join("usd/two-fluids.0004.usda");
    let text = std::fs::read_to_string(&clip).unwrap();
    let three = std::fs::read_to_string(out.join("usd/two-fluids.0003.usda")).unwrap();
    std::fs::write(&clip, three.replace("3: ", "4: ")).unwrap();
    let e = check(&py, &out, 24.0, &["--formats", "usd"]).unwrap_err();
    assert!(e.contains("MISMATCH"), "usd: {e}");
    std::fs::write(&clip, text).unwrap();
    check(&py, &out, 24.0, &[]).unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn a_stopped_run_leaves_a_stage_and_collection_ending_at_its_last_complete_frame() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    // Explicit Euler, no viscosity, very stiff at 1 substep: diverges after a few frames
    // and the run stops (tests/integration/extremes.rs), keeping the frames before.
    let mut particles = String::new();
    for k in 0..4 {
        for j in 0..4 {
            for i in 0..4 {
                particles.push_str(&format!(
                    "{} {} {}  ",
                    i as f64 * 1.02,
                    500.0 + j as f64 * 1.02,
                    k as f64 * 1.02
                ));
            }
        }
    }
    let scene = write_scene(
        dir.path(),
        "boom.scene",
        &format!(
            r#"<Scene Name="boom" Frames="200" Substeps="1"><Environment Gravity="0 0 0" Width="1000" Height="1000" Depth="1000"/>
            <Fluid Name="calm" Viscosity="0.5"><Box Min="-20 500 0" Max="-18 502 2" Spacing="1"/></Fluid>
            <Fluid Name="nitro" Amplitude="200" MinimumForce="-1000" MaximumForce="100000" Viscosity="0">
              <Particles>{particles}</Particles></Fluid>
            <Object Name="ball" Shape="Sphere" Radius="1" ParticleSize="0.5" InitialPosition="20 500 0"
                    InitialLinearVelocity="1 0 0" IsDynamic="true"/></Scene>"#
        ),
    );
    let out = dir.path().join("out");
    let o = run_cpu(&scene, &out, None, "sim,pdc,usd,ply,vtk");
    assert!(!o.status.success(), "the run did not stop");
    let last = std::fs::read_dir(&out)
        .unwrap()
        .filter_map(|e| {
            let name = e.unwrap().file_name().into_string().unwrap();
            name.strip_suffix(".sim")?
                .strip_prefix("boom.")?
                .parse::<u32>()
                .ok()
        })
        .max()
        .unwrap();
    assert!((1..200).contains(&last), "last frame {last}");
    let end = last.to_string();
    let report = check(
        &py,
        &out,
        24.0,
        &["--expect-start", "0", "--expect-end", &end],
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert!(
        report.contains(&format!(r#""pvd_timesteps": {}"#, last + 1)),
        "{report}"
    );
}

#[test]
fn the_shipped_fig501_scene_reads_back_equal_to_its_sim_frames() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/fig501-interactions.scene");
    let out = dir.path().join("fig501");
    // The issue's command (no .pdc, so velocities are not compared here; the tests above
    // compare them with the .pdc caches).
    let o = run_cpu(&scene, &out, None, "sim,usd,ply,vtk");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report = check(
        &py,
        &out,
        24.0,
        &[
            "--velocities",
            "unchecked",
            "--expect-start",
            "0",
            "--expect-end",
            "72",
        ],
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert!(report.contains(r#""pvd_timesteps": 73"#), "{report}");
    assert!(
        report.contains(r#""usd_prims": ["ball", "cream", "jam", "mud", "oil", "ramp"]"#),
        "{report}"
    );
}

/// Every file under `dir`, relative, sorted.
fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p.strip_prefix(dir).unwrap().to_path_buf());
            }
        }
    }
    out.sort();
    out
}

fn export(run: &Path, out: &Path, scene: &Path, extra: &[&str]) {
    let mut args = vec!["export", "--format", "usd,ply,vtk", "--scene"];
    let scene = scene.to_str().unwrap();
    args.push(scene);
    args.extend_from_slice(extra);
    args.push("--out");
    let o = softsub(&args, &[out, run]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn an_export_equals_the_run_and_a_range_equals_those_frames_of_a_full_export() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let run = run_two_fluids(dir.path(), 12);
    let scene = dir.path().join("two-fluids.scene");
    let full = dir.path().join("full");
    export(&run, &full, &scene, &[]);
    // The export writes exactly the files the run wrote with --format usd,ply,vtk
    // (but the topology layer: the export's object meshes are read back from the OBJ
    // files in `<SceneName>Geo/`, same shapes with the OBJ reader's vertex order).
    let exported = files_under(&full);
    assert_eq!(
        exported.len(),
        1 + 2 + 13 + 2 * 13 + 2 * 13 + 1,
        "{exported:?}"
    );
    for f in exported
        .iter()
        .filter(|f| !f.ends_with("two-fluids.topology.usda"))
    {
        assert!(
            std::fs::read(full.join(f)).unwrap() == std::fs::read(run.join(f)).unwrap(),
            "{} differs between the run and its export",
            f.display()
        );
    }
    // ... and the objects are meshes there as in the run's (the meshes are found in the
    // sim folder's `<SceneName>Geo/`).
    let topology = std::fs::read_to_string(full.join("usd/two-fluids.topology.usda")).unwrap();
    for object in ["ball", "ramp"] {
        assert!(
            topology.contains(&format!("def Mesh \"{object}\"")),
            "the export's {object} is not a mesh:\n{topology}"
        );
    }
    // A range: each frame's files equal the full export's; the stage covers the range.
    let part = dir.path().join("part");
    export(&run, &part, &scene, &["--frames", "4..8"]);
    for f in files_under(&part) {
        let name = f.to_string_lossy();
        let per_frame = ["0004", "0005", "0006", "0007", "0008"]
            .iter()
            .any(|n| name.contains(n));
        if per_frame || name.contains("topology") || name.contains("manifest") {
            assert!(
                std::fs::read(part.join(&f)).unwrap() == std::fs::read(full.join(&f)).unwrap(),
                "{name} differs between the range and the full export"
            );
        }
    }
    let sim = run.to_str().unwrap();
    let r = check(
        &py,
        &part,
        24.0,
        &[
            "--sim-dir",
            sim,
            "--frames",
            "4,6,8",
            "--expect-start",
            "4",
            "--expect-end",
            "8",
        ],
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert!(r.contains(r#""pvd_timesteps": 5"#), "{r}");
    // Two ranges in order into one folder join into one stage and one collection.
    let joined = dir.path().join("joined");
    export(&run, &joined, &scene, &["--frames", "0..5"]);
    export(&run, &joined, &scene, &["--frames", "6..12"]);
    let r = check(
        &py,
        &joined,
        24.0,
        &[
            "--sim-dir",
            sim,
            "--expect-start",
            "0",
            "--expect-end",
            "12",
        ],
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert!(r.contains(r#""pvd_timesteps": 13"#), "{r}");
    for f in ["two-fluids.usd", "vtk/two-fluids.pvd"] {
        assert!(
            std::fs::read(joined.join(f)).unwrap() == std::fs::read(full.join(f)).unwrap(),
            "{f}: joined ranges differ from the full export"
        );
    }
}

#[test]
fn an_export_without_pdc_caches_has_no_velocities() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path(), "two-fluids.scene", SCENE);
    let run = dir.path().join("run");
    let o = run_cpu(&scene, &run, Some(3), "sim");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // No --out: the files land beside the .sim.
    let o = softsub(
        &[
            "export",
            "--format",
            "usd,ply,vtk",
            "--scene",
            scene.to_str().unwrap(),
        ],
        &[&run],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    check(
        &py,
        &run,
        24.0,
        &["--velocities", "none", "--expect-end", "3"],
    )
    .unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn a_failed_write_names_the_file_and_keeps_the_frames_before() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path(), "two-fluids.scene", SCENE);
    let out = dir.path().join("out");
    // A non-empty folder where frame 3's PLY of `oil` goes: its rename must fail.
    let blocker = out.join("ply/oil.0003.ply");
    std::fs::create_dir_all(&blocker).unwrap();
    std::fs::write(blocker.join("keep"), "x").unwrap();
    let o = run_cpu(&scene, &out, Some(6), "sim,pdc,usd,ply,vtk");
    assert!(!o.status.success(), "the run did not fail");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("oil.0003.ply") && err.contains("frame 3"),
        "{err}"
    );
    // Frames 0..2 complete, the stage and the collection end at frame 2, no temp file.
    let stage = std::fs::read_to_string(out.join("two-fluids.usd")).unwrap();
    assert!(stage.contains("endTimeCode = 2\n"), "{stage}");
    let pvd = std::fs::read_to_string(out.join("vtk/two-fluids.pvd")).unwrap();
    assert_eq!(pvd.matches("<DataSet").count(), 2 * 3, "{pvd}");
    assert!(!out.join("two-fluids.0003.sim").exists());
    for f in files_under(&out) {
        assert!(
            !f.to_string_lossy().contains(".tmp-"),
            "{} left behind",
            f.display()
        );
    }
    if let Some(py) = python() {
        check(&py, &out, 24.0, &["--frames", "0,1,2", "--expect-end", "2"])
            .unwrap_or_else(|e| panic!("{e}"));
    }
}

#[test]
fn surfaces_are_meshes_in_the_usd_stage_equal_to_the_obj_files() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path(), "two-fluids.scene", SCENE);
    let out = dir.path().join("out");
    // pdc: the export takes the velocities from the caches.
    let o = run_cpu(&scene, &out, Some(3), "sim,pdc,usd,surface");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let args = [
        "--surfaces",
        "--formats",
        "usd",
        "--velocities",
        "unchecked",
        "--expect-start",
        "0",
        "--expect-end",
        "3",
    ];
    let report = check(&py, &out, 24.0, &args).unwrap_or_else(|e| panic!("{e}"));
    assert!(
        report.contains(
            r#""usd_prims": ["ball", "honey", "honey_surface", "oil", "oil_surface", "ramp"]"#
        ),
        "{report}"
    );
    // Two fluids of 27 particles, 4 frames: hundreds of triangles each at least.
    let triangles: usize = report
        .split(r#""usd_surface_triangles": "#)
        .nth(1)
        .and_then(|r| r.split([',', '}']).next())
        .and_then(|n| n.trim().parse().ok())
        .unwrap_or_else(|| panic!("no triangle count: {report}"));
    assert!(triangles > 8 * 100, "{report}");
    // The checker sees a stage whose frame-2 mesh is frame 1's.
    let obj = out.join("surface/honey.0002.obj");
    let saved = std::fs::read(&obj).unwrap();
    std::fs::copy(out.join("surface/honey.0001.obj"), &obj).unwrap();
    let e = check(&py, &out, 24.0, &args).unwrap_err();
    assert!(e.contains("MISMATCH") && e.contains("honey_surface"), "{e}");
    std::fs::write(&obj, saved).unwrap();
    // An export of the recorded frames writes the same surfaces and clips.
    let exported = dir.path().join("exported");
    let o = softsub(
        &[
            "export",
            "--format",
            "usd,surface",
            "--frames",
            "1..3",
            "--scene",
            scene.to_str().unwrap(),
            "--out",
        ],
        &[&exported, &out],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["surface/oil.0002.obj", "usd/two-fluids.0003.usda"] {
        assert!(
            std::fs::read(exported.join(f)).unwrap() == std::fs::read(out.join(f)).unwrap(),
            "{f} differs between the run and its export"
        );
    }
}

/// Issue 26: the shipped pouring scene (a count that grows every frame, ids after the
/// box's particles) reads back in USD, PLY and VTK equal to its `.sim` frames, ids
/// (the `.sim`'s `<Ids>`, the `.pdc`'s `particleId`, USD's `ids`, PLY's and VTK's
/// `id`) included, at every frame.
#[test]
fn the_shipped_pour_scene_reads_back_with_its_ids_in_every_format() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/pour.scene");
    let out = dir.path().join("pour");
    let o = run_cpu(&scene, &out, Some(36), "sim,pdc,usd,ply,vtk");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report = check(
        &py,
        &out,
        24.0,
        &["--expect-start", "0", "--expect-end", "36"],
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert!(report.contains(r#""pvd_timesteps": 37"#), "{report}");
    // The count changed: frame 0 has no honey, frame 36 some, with ids after the box's.
    let first = std::fs::read_to_string(out.join("pour.0000.sim")).unwrap();
    assert!(
        first.contains(r#"<Fluid Name="honey" ParticleNumber="0">"#),
        "{first}"
    );
    let last = std::fs::read_to_string(out.join("pour.0036.sim")).unwrap();
    assert!(
        !last.contains(r#"ParticleNumber="0""#) && last.contains("<Ids>1152 "),
        "{}",
        &last[..400]
    );
    // Each reader follows the honey by id: from frame to frame it moves by its velocity.
    let report = follow(&py, &out, "pour", 24.0, "honey").unwrap_or_else(|e| panic!("{e}"));
    assert!(report.contains(r#""honey_births": "#), "{report}");
}

/// Runs `tests/interop/follow_ids.py` on the run in `dir` (scene `name`, `fluids`
/// comma-separated); returns its JSON report or its complaint.
fn follow(py: &Path, dir: &Path, name: &str, fps: f64, fluids: &str) -> Result<String, String> {
    script(py, "follow_ids.py", dir, &[name, &fps.to_string(), fluids])
}

/// Issue 26: a run whose count rises from none and falls to none again, particles dying
/// out of id order (`pour_outputs::DRIP`), read by USD, PLY, VTK and a PDC reader:
/// every frame equal to its `.sim` (ids included), and every reader sees each id follow
/// its particle (it moves by its velocity from frame to frame, where pairing by place
/// does not); then its export, read the same way.
#[test]
fn readers_follow_the_ids_of_a_count_that_rises_and_falls() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let (scene, out, _) = crate::pour_outputs::drip_run(dir.path(), "sim,pdc,usd,ply,vtk");
    let frames = crate::pour_outputs::DRIP_FRAMES;
    let end = frames.to_string();
    check(
        &py,
        &out,
        24.0,
        &["--expect-start", "0", "--expect-end", &end],
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let report = follow(&py, &out, "drip", 24.0, "honey,oil").unwrap_or_else(|e| panic!("{e}"));
    assert!(
        report.contains(r#""honey_usd_index_pairing_fails": true"#)
            && report.contains(r#""oil_counts": [27, 27, 27]"#),
        "{report}"
    );
    // Its export (with the run's .sim and .pdc beside it) reads the same.
    let exported = dir.path().join("exported");
    let o = softsub(
        &[
            "export",
            "--format",
            "usd,ply,vtk",
            "--scene",
            scene.to_str().unwrap(),
            "--out",
        ],
        &[&exported, &out],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    copy_dir(&out.join("pdc"), &exported.join("pdc"));
    for f in 0..=frames {
        let name = format!("drip.{f:04}.sim");
        std::fs::copy(out.join(&name), exported.join(&name)).unwrap();
    }
    let again = follow(&py, &exported, "drip", 24.0, "honey,oil").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(again, report, "the export reads as the run");
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
}
