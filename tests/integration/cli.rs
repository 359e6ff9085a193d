//! The command line end to end, as a new user runs it.

use std::path::Path;
use std::process::Command;

fn softsub() -> Command {
    Command::new(env!("CARGO_BIN_EXE_softsub"))
}

fn scene_path(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes")
        .join(name)
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn run_writes_every_frame_in_both_formats() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("frames");
    let o = softsub()
        .args(["run", "--backend", "cpu", "--frames", "3", "--out"])
        .arg(&out)
        .arg(scene_path("quick.scene"))
        .output()
        .unwrap();
    assert!(o.status.success(), "stderr: {}", text(&o.stderr));
    let stdout = text(&o.stdout);
    assert!(
        stdout.contains("768 particles, 3 frames × 8 substeps"),
        "closing line: {stdout}"
    );
    assert!(
        stdout.contains("particle-substeps/s"),
        "closing line: {stdout}"
    );
    for f in 0..=3u32 {
        let sim = out.join(format!("quick.{f:04}.sim"));
        let body =
            std::fs::read_to_string(&sim).unwrap_or_else(|e| panic!("{}: {e}", sim.display()));
        assert!(
            body.contains(&format!("<Frame Number=\"{f}\"")),
            "{body:.200}"
        );
        assert!(body.contains("<Fluid Name=\"honey\" ParticleNumber=\"512\">"));
        assert!(body.contains("<Fluid Name=\"oil\" ParticleNumber=\"256\">"));
        for fluid in ["honey", "oil"] {
            let pdc = out.join("pdc").join(format!("{fluid}.{}.pdc", f * 250));
            let bytes = std::fs::read(&pdc).unwrap_or_else(|e| panic!("{}: {e}", pdc.display()));
            assert_eq!(&bytes[..4], b"PDC ");
        }
    }
    // Nothing half-written or temporary left behind.
    let names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        names.iter().all(|n| !n.starts_with('.')),
        "leftovers: {names:?}"
    );
    assert_eq!(names.iter().filter(|n| n.ends_with(".sim")).count(), 4);
}

#[test]
fn default_output_folder_is_beside_the_scene_and_format_selects_files() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("drop.scene");
    std::fs::write(
        &scene,
        r#"<Scene Frames="2"><Fluid Name="goo"><Particles>0 5 0  1 5 0</Particles></Fluid></Scene>"#,
    )
    .unwrap();
    let o = softsub()
        .args(["run", "--backend", "cpu", "--format", "sim", "-q"])
        .arg(&scene)
        .output()
        .unwrap();
    assert!(o.status.success(), "stderr: {}", text(&o.stderr));
    let sim_dir = dir.path().join("dropSim");
    assert!(sim_dir.join("drop.0002.sim").is_file());
    assert!(
        !sim_dir.join("pdc").exists(),
        "--format sim wrote pdc files"
    );
}

#[test]
fn no_record_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never");
    let o = softsub()
        .args([
            "run",
            "--backend",
            "cpu",
            "--frames",
            "2",
            "--no-record",
            "--out",
        ])
        .arg(&out)
        .arg(scene_path("quick.scene"))
        .output()
        .unwrap();
    assert!(o.status.success(), "stderr: {}", text(&o.stderr));
    assert!(text(&o.stdout).contains("nothing written"));
    assert!(!out.exists());
}

#[test]
fn a_bad_scene_is_refused_with_its_line_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("bad.scene");
    std::fs::write(
        &scene,
        "<Scene Name=\"bad\">\n  <Fluid Name=\"honey\"\n         Viscocity=\"0.5\">\n    <Particles>0 0 0</Particles>\n  </Fluid>\n</Scene>\n",
    )
    .unwrap();
    let o = softsub()
        .args(["run", "--backend", "cpu"])
        .arg(&scene)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert!(err.contains("bad.scene:3:"), "no file:line in: {err}");
    assert!(err.contains("Viscocity"), "bad attribute not named: {err}");
    assert!(
        !dir.path().join("badSim").exists(),
        "output written for a rejected scene"
    );
    // `check` refuses it the same way.
    let o = softsub().arg("check").arg(&scene).output().unwrap();
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("bad.scene:3:"));
}

#[test]
fn check_prints_a_summary() {
    let o = softsub()
        .arg("check")
        .arg(scene_path("fig501-interactions.scene"))
        .output()
        .unwrap();
    assert!(o.status.success(), "stderr: {}", text(&o.stderr));
    let s = text(&o.stdout);
    for want in [
        "fluid `jam`: 250 particles",
        "object `ball` (dynamic)",
        "1648 particles in all",
        "jam ↔ cream: Lennard-Jones (Amplitude 1, FiniteDistance 1) up to 1.5",
        "jam ↔ oil: linear (Intercept 28, Slope -20) up to 1.4",
        "memory:",
        "stability",
    ] {
        assert!(s.contains(want), "missing `{want}` in:\n{s}");
    }
    // The scene's words, not Rust's debug text.
    assert!(
        !s.contains("LennardJones {") && !s.contains("finite_distance"),
        "{s}"
    );
}

#[test]
fn the_specs_example_scene_runs() {
    // The spec's own example (`common::SPEC_EXAMPLE`, its elided parts filled in), its
    // objects left out, written to a fresh folder as a user would.
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("honey.scene");
    std::fs::write(&scene, crate::common::spec_example_without_objects()).unwrap();
    let o = softsub()
        .args(["run", "--backend", "cpu", "--frames", "4", "-q"])
        .arg(&scene)
        .output()
        .unwrap();
    assert!(o.status.success(), "stderr: {}", text(&o.stderr));
    let sim = std::fs::read_to_string(dir.path().join("honeySim/honey.0004.sim")).unwrap();
    assert!(sim.contains("<Fluid Name=\"honey\" ParticleNumber=\"3\">"));
    assert!(sim.contains("<Fluid Name=\"oil\" ParticleNumber=\"1331\">"));
    assert!(dir.path().join("honeySim/pdc/oil.1000.pdc").is_file());
}

#[test]
fn voxelize_prints_the_particle_count() {
    let dir = tempfile::tempdir().unwrap();
    let obj = dir.path().join("cube.obj");
    std::fs::write(
        &obj,
        "v 0 0 0\nv 2 0 0\nv 2 2 0\nv 0 2 0\nv 0 0 2\nv 2 0 2\nv 2 2 2\nv 0 2 2\n\
         f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n",
    )
    .unwrap();
    let ply = dir.path().join("cube.ply");
    let o = softsub()
        .args(["voxelize", "--spacing", "0.25", "--out"])
        .arg(&ply)
        .arg(&obj)
        .output()
        .unwrap();
    assert!(o.status.success(), "stderr: {}", text(&o.stderr));
    assert!(
        text(&o.stdout).contains("particles: 512"),
        "{}",
        text(&o.stdout)
    );
    assert!(
        std::fs::read_to_string(&ply)
            .unwrap()
            .contains("element vertex 512")
    );
    let o = softsub()
        .args(["voxelize", "--spacing", "0.25"])
        .arg(dir.path().join("missing.obj"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("missing.obj"));
}

/// A missing scene names the file and its cause once (the message carries its source,
/// so the chain does not repeat it).
#[test]
fn a_missing_scene_gives_its_cause_once() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nothere.scene");
    let o = softsub().arg("run").arg(&missing).output().unwrap();
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert!(err.contains("nothere.scene"), "{err}");
    let cause = "No such file or directory";
    assert_eq!(err.matches(cause).count(), 1, "{err}");
    assert!(!dir.path().join("nothereSim").exists());
}

/// `-q` keeps warnings: an export whose object mesh is gone says so, and still writes
/// the stage (the object as a transform).
#[test]
fn quiet_still_prints_warnings() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let o = softsub()
        .args(["-q", "run", "--backend", "cpu", "--frames", "1", "--out"])
        .arg(&out)
        .arg(scene_path("fig501-interactions.scene"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    std::fs::remove_file(out.join("fig501-interactionsGeo/ramp.obj")).unwrap();
    let o = softsub()
        .args(["-q", "export", "--format", "usd", "--scene"])
        .arg(scene_path("fig501-interactions.scene"))
        .arg(&out)
        .output()
        .unwrap();
    let err = text(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("object \"ramp\": no mesh for USD") && !err.contains("\"ball\""),
        "{err}"
    );
}

/// `run --frames` is a count; a range (what `render`, `surface` and `export` take) is
/// refused with what to use instead, before anything is written.
#[test]
fn a_range_given_to_run_frames_is_explained() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o = softsub()
        .args(["run", "--frames", "10..2", "--out"])
        .arg(&out)
        .arg(scene_path("quick.scene"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert!(
        err.contains("how many frames to simulate") && err.contains("--resume"),
        "{err}"
    );
    assert!(!err.contains("invalid digit"), "{err}");
    assert!(!out.exists());
}

/// `check`'s "will it stand" line: silent on the figures' stiff close-packed wall,
/// a warning naming what to change on the same wall of the old, soft, cubic substance
/// (after an empty fluid, which has no estimate: the remedies are the wall's).
#[test]
fn check_says_whether_a_substance_will_stand() {
    let standing = softsub()
        .arg("check")
        .arg(scene_path("fig503-wall.scene"))
        .output()
        .unwrap();
    assert!(
        standing.status.success(),
        "stderr: {}",
        text(&standing.stderr)
    );
    let s = text(&standing.stdout);
    assert!(s.contains("standing `wall`"), "no standing line in:\n{s}");
    assert!(
        !s.contains("will slump"),
        "the standing wall is warned about:\n{s}"
    );

    let dir = tempfile::tempdir().unwrap();
    let soft = dir.path().join("soft-wall.scene");
    std::fs::write(
        &soft,
        r#"<Scene Name="soft" FramesPerSecond="24" Frames="72" Substeps="8">
  <Environment Width="80" Height="40" Depth="60"/>
  <Fluid Name="unused"/>
  <Fluid Name="wall" InteractionDistance="1.8" Amplitude="3" FiniteDistance="1"
         MinimumForce="-3" MaximumForce="25" Viscosity="1.2" ParticleSize="1">
    <Box Min="-10 0.5 -2" Max="10 19.5 2" Spacing="1"/>
  </Fluid>
</Scene>"#,
    )
    .unwrap();
    let slumping = softsub().arg("check").arg(&soft).output().unwrap();
    assert!(
        slumping.status.success(),
        "stderr: {}",
        text(&slumping.stderr)
    );
    let s = text(&slumping.stdout);
    for want in [
        "warning: `wall` will slump under its own weight",
        "its packing resists a shear of 0.00×",
        "Packing=\"fcc\"",
        "then --substeps",
    ] {
        assert!(s.contains(want), "missing `{want}` in:\n{s}");
    }
}
