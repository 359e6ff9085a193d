//! Hostile inputs to the wedge path (and the folder lock `export` takes, which the
//! wedge's export step relies on).

use super::shared::{softsub, text};
use std::path::{Path, PathBuf};
use std::process::Command;

const QUICK: &str = include_str!("../../../scenes/quick.scene");

/// The reproducers' scene at 3 frames.
fn tiny() -> String {
    super::shared::TINY.replace(r#"Frames="5""#, r#"Frames="3""#)
}

fn scratch(scene: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("quick.scene"), scene).unwrap();
    let p = dir.path().to_path_buf();
    (dir, p)
}

/// The `--array=0-K` of a job script: its task count.
fn array_tasks(script: &str) -> u32 {
    let range = script
        .lines()
        .find_map(|l| l.strip_prefix("#SBATCH --array=0-"))
        .unwrap_or_else(|| panic!("no --array in\n{script}"));
    range.trim().parse::<u32>().unwrap() + 1
}

/// A GPU adapter for `render` (lavapipe is enough); outside CI its absence skips the
/// render step's checks, with `CI` set it fails.
fn can_render() -> bool {
    match softsub::render::renderer::open_device() {
        Ok(_) => true,
        Err(e) => {
            assert!(
                std::env::var_os("CI").is_none(),
                "CI is set, so the wedge's render step must not be skipped: {e}"
            );
            eprintln!("skipping the wedge's render step: no GPU adapter ({e})");
            false
        }
    }
}

/// Runs every task of `slurm/<step>.sbatch` as Slurm would (`SLURM_ARRAY_TASK_ID`),
/// without Slurm.
fn run_every_task(wedge: &Path, step: &str) {
    let script = wedge.join("slurm").join(format!("{step}.sbatch"));
    let text_of = std::fs::read_to_string(&script).unwrap();
    for i in 0..array_tasks(&text_of) {
        let o = Command::new("bash")
            .arg(&script)
            .env("SLURM_ARRAY_TASK_ID", i.to_string())
            .output()
            .unwrap();
        assert!(o.status.success(), "{step} task {i}: {}", text(&o));
    }
}

/// Issue 24 item 2 (reproducer wedge-frame-steps-broken): every step a wedge writes
/// runs, each variant's steps read that variant's scene and write its own folders (two
/// variants with one Scene Name do not overwrite each other's pictures).
#[test]
fn every_generated_step_runs_and_writes_its_variants_own_files() {
    let (_keep, dir) = scratch(QUICK);
    let o = softsub(
        &dir,
        &[
            "wedge",
            "quick.scene",
            "--set",
            "Fluid[honey]/@Viscosity=0.2,0.5",
            "--out",
            "w",
            "--slurm",
            "--frames",
            "4",
            "--frames-per-task",
            "2",
            "--",
            "--backend",
            "cpu",
            "-q",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    let w = dir.join("w");
    run_every_task(&w, "simulate");
    let render = can_render();
    let mut steps = vec!["surface", "export"];
    if render {
        steps.push("render");
    }
    for step in steps {
        run_every_task(&w, step);
    }
    for v in ["quick_000", "quick_001"] {
        let run = w.join("runs").join(v);
        for n in 0..=4 {
            for fluid in ["honey", "oil"] {
                let obj = run.join(format!("surface/{fluid}.{n:04}.obj"));
                assert!(obj.is_file(), "{}", obj.display());
            }
            let usd = run.join(format!("usd/quick.{n:04}.usda"));
            assert!(usd.is_file(), "{}", usd.display());
        }
        let stage = std::fs::read_to_string(run.join("quick.usd")).unwrap();
        assert!(stage.contains("endTimeCode = 4"), "{stage}");
        assert!(
            !run.join("softsub.lock").exists(),
            "the export left its lock"
        );
    }
    if render {
        let pictures = |v: &str| -> Vec<Vec<u8>> {
            (0..=4)
                .map(|n| std::fs::read(w.join(format!("renders/{v}/quick.{n:04}.png"))).unwrap())
                .collect()
        };
        // Different viscosities: the last frames differ, so each folder holds its own.
        assert_ne!(pictures("quick_000")[4], pictures("quick_001")[4]);
    }
    // The manifest lists the same commands, one task per range (render, surface) or
    // per variant (export, which takes the run folder's lock).
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(w.join("manifest.json")).unwrap()).unwrap();
    let tasks = |name: &str| {
        m["frame_steps"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["name"] == name)
            .unwrap()["tasks"]
            .as_array()
            .unwrap()
            .clone()
    };
    assert_eq!(tasks("render").len(), 2 * 3);
    assert_eq!(tasks("export").len(), 2);
    let exports = tasks("export");
    let export: Vec<&str> = exports[1]["command"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_str().unwrap())
        .collect();
    assert!(
        export.contains(&"--format") && export.contains(&"--scene"),
        "{export:?}"
    );
    assert!(
        export.iter().any(|a| a.ends_with("scenes/quick_001.scene")),
        "{export:?}"
    );
}

/// Issue 24 (reproducer export-takes-no-lock): `export` into a run folder takes its
/// `softsub.lock`, so it is refused while a run holds the folder (and writes nothing),
/// and runs once the folder is free.
#[test]
fn export_refuses_a_folder_a_run_holds() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.scene"), tiny()).unwrap();
    let o = softsub(
        dir.path(),
        &["run", "tiny.scene", "--backend", "cpu", "-q", "--out", "o"],
    );
    assert!(o.status.success(), "{}", text(&o));
    let run = dir.path().join("o");
    let held = softsub::output::lock::OutputLock::acquire(&run).unwrap();
    let o = softsub(
        dir.path(),
        &[
            "export",
            "o",
            "--scene",
            "tiny.scene",
            "--format",
            "usd,vtk",
        ],
    );
    assert!(!o.status.success());
    let msg = text(&o);
    assert!(
        msg.contains("another softsub run is writing into this folder"),
        "{msg}"
    );
    assert!(
        msg.contains(&format!("pid {}", std::process::id())),
        "{msg}"
    );
    assert!(
        !run.join("usd").exists() && !run.join("vtk").exists() && !run.join("tiny.usd").exists()
    );
    drop(held);
    let o = softsub(
        dir.path(),
        &[
            "export",
            "o",
            "--scene",
            "tiny.scene",
            "--format",
            "usd,vtk",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    assert!(run.join("tiny.usd").is_file());
    assert!(!run.join("softsub.lock").exists());
}

/// Reproducer wedge-duplicate-path: one attribute given twice (by the same path, or by
/// another that picks the same element) is refused, and nothing is written.
#[test]
fn the_same_attribute_twice_is_refused() {
    let (_keep, dir) = scratch(QUICK);
    for second in ["Fluid[honey]/@Viscosity=0.8,0.9", "Fluid[1]/@Viscosity=0.8"] {
        let o = softsub(
            &dir,
            &[
                "wedge",
                "quick.scene",
                "--set",
                "Fluid[honey]/@Viscosity=0.1,0.2",
                "--set",
                second,
                "--out",
                "w",
            ],
        );
        assert!(!o.status.success());
        let msg = text(&o);
        assert!(
            msg.contains("sets the same attribute as --set `Fluid[honey]/@Viscosity`"),
            "{msg}"
        );
        assert!(!dir.join("w").exists());
    }
    // Two attributes of one element are two axes.
    let o = softsub(
        &dir,
        &[
            "wedge",
            "quick.scene",
            "--set",
            "Fluid[honey]/@Viscosity=0.1,0.2",
            "--set",
            "Fluid[1]/@Amplitude=1,3",
            "--out",
            "w",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(std::fs::read_dir(dir.join("w/scenes")).unwrap().count(), 4);
}

/// Reproducer wedge-edits-inside-name: the attribute itself is edited, never text
/// inside another attribute's value that looks like it.
#[test]
fn the_attribute_is_edited_not_text_inside_a_name() {
    let trick = r#"<?xml version="1.0" encoding="UTF-8"?>
<Scene Name="trick" Frames="2" Substeps="4">
  <Environment Width="10" Height="10" Depth="10"/>
  <Fluid Name="a Viscosity='5'" Viscosity="0.5">
    <Box Min="-1 1 -1" Max="0 2 0" Spacing="1"/>
  </Fluid>
</Scene>
"#;
    let (_keep, dir) = scratch(trick);
    let o = softsub(
        &dir,
        &[
            "wedge",
            "quick.scene",
            "--set",
            "Fluid[1]/@Viscosity=0.1,0.9",
            "--out",
            "w",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    for (k, v) in [(0, "0.1"), (1, "0.9")] {
        let t = std::fs::read_to_string(dir.join(format!("w/scenes/quick_00{k}.scene"))).unwrap();
        assert!(
            t.contains(&format!(
                r#"<Fluid Name="a Viscosity='5'" Viscosity="{v}">"#
            )),
            "{t}"
        );
    }
}

/// Reproducer wedge-reused-out-stale: another wedge's `--out` (or any non-empty folder
/// that is not a wedge's) is refused and left as it was; the same wedge again is
/// written again (its runs resume).
#[test]
fn a_reused_out_of_another_wedge_is_refused() {
    let (_keep, dir) = scratch(QUICK);
    let first = [
        "wedge",
        "quick.scene",
        "--set",
        "Fluid[honey]/@Viscosity=0.1,0.2,0.3",
        "--out",
        "w",
        "--slurm",
    ];
    let o = softsub(&dir, &first);
    assert!(o.status.success(), "{}", text(&o));
    let before = std::fs::read(dir.join("w/slurm/simulate.sbatch")).unwrap();
    let o = softsub(
        &dir,
        &[
            "wedge",
            "quick.scene",
            "--set",
            "Fluid[oil]/@Viscosity=0.7,0.8",
            "--out",
            "w",
            "--slurm",
        ],
    );
    assert!(!o.status.success());
    let msg = text(&o);
    assert!(
        msg.contains("it holds another wedge") && msg.contains("sets"),
        "{msg}"
    );
    assert_eq!(std::fs::read_dir(dir.join("w/scenes")).unwrap().count(), 3);
    assert_eq!(
        std::fs::read(dir.join("w/slurm/simulate.sbatch")).unwrap(),
        before
    );
    // The same wedge again.
    let o = softsub(&dir, &first);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("written again"), "{}", text(&o));
    // A folder that is no wedge's.
    std::fs::create_dir(dir.join("other")).unwrap();
    std::fs::write(dir.join("other/notes.txt"), "mine").unwrap();
    let o = softsub(
        &dir,
        &[
            "wedge",
            "quick.scene",
            "--set",
            "Fluid[oil]/@Viscosity=0.7",
            "--out",
            "other",
        ],
    );
    assert!(!o.status.success());
    assert!(text(&o).contains("holds no manifest.json"), "{}", text(&o));
    assert_eq!(std::fs::read_dir(dir.join("other")).unwrap().count(), 1);
}

/// Reproducer wedge-run-args-unchecked: the run arguments after `--` are parsed at
/// wedge time as `softsub run` parses them; those that every simulation task would
/// refuse, or that the wedge sets itself, fail the wedge before anything is written.
#[test]
fn run_arguments_are_checked_at_wedge_time() {
    let (_keep, dir) = scratch(QUICK);
    for (args, says) in [
        (&["--frames", "3"][..], "--frames"),
        (&["--overwrite"][..], "--overwrite"),
        (&["--bogus"][..], "unexpected argument '--bogus'"),
        (
            &["--backend", "cpu", "--backend", "gpu"][..],
            "cannot be used multiple times",
        ),
        (&["--substeps", "0"][..], "--substeps"),
        (&["--format", "usd"][..], "no `sim`"),
        (&["extra.scene"][..], "unexpected argument 'extra.scene'"),
    ] {
        let mut argv = vec![
            "wedge",
            "quick.scene",
            "--set",
            "Fluid[honey]/@Viscosity=0.2",
            "--out",
            "w",
            "--slurm",
            "--",
        ];
        argv.extend_from_slice(args);
        let o = softsub(&dir, &argv);
        assert!(!o.status.success(), "{args:?}");
        let msg = text(&o);
        assert!(
            msg.contains("the run arguments after `--`") && msg.contains(says),
            "{args:?}: {msg}"
        );
        assert!(!dir.join("w").exists(), "{args:?}");
    }
    let o = softsub(
        &dir,
        &[
            "wedge",
            "quick.scene",
            "--set",
            "Fluid[honey]/@Viscosity=0.2",
            "--out",
            "w",
            "--",
            "--backend",
            "cpu",
            "-q",
            "--format",
            "sim,usd",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
}

/// misc-messages: a fluid whose Name holds `=` (or `@`) is reached by its name.
#[test]
fn a_name_with_equals_is_a_path_step() {
    let scene = QUICK.replace(r#"Name="honey""#, r#"Name="a=b@c""#);
    let (_keep, dir) = scratch(&scene);
    let o = softsub(
        &dir,
        &[
            "wedge",
            "quick.scene",
            "--set",
            "Fluid[a=b@c]/@Viscosity=1,2",
            "--out",
            "w",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    let t = std::fs::read_to_string(dir.join("w/scenes/quick_001.scene")).unwrap();
    assert!(t.contains(r#"Viscosity="2""#), "{t}");
}

/// Counts from user numbers are checked: a product of value counts past `u128` and a
/// frame step of 2^32 tasks are refused with the numbers, not wrapped or allocated.
#[test]
fn counts_from_user_numbers_are_checked() {
    let (_keep, dir) = scratch(QUICK);
    let ten = "Fluid[honey]/@Viscosity=1,2,3,4,5,6,7,8,9,10";
    let mut argv = vec!["wedge", "quick.scene", "--out", "w"];
    for _ in 0..40 {
        argv.extend(["--set", ten]);
    }
    let o = softsub(&dir, &argv);
    assert!(!o.status.success());
    let msg = text(&o);
    assert!(
        msg.contains(&format!("more than {} variants", u128::MAX)),
        "{msg}"
    );
    let o = softsub(
        &dir,
        &[
            "wedge",
            "quick.scene",
            "--set",
            "Fluid[honey]/@Viscosity=1,2",
            "--out",
            "w",
            "--slurm",
            "--frames",
            "4294967295",
            "--frames-per-task",
            "1",
        ],
    );
    assert!(!o.status.success());
    let msg = text(&o);
    assert!(
        msg.contains("2 variants × 4294967296 tasks each")
            && msg.contains("raise --frames-per-task"),
        "{msg}"
    );
    assert!(!dir.join("w").exists());
}
