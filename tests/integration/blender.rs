//! The Blender add-on in real, headless Blender (`bpy` 4.5 from PyPI): the zip that
//! `softsub blender-addon` writes installs, a scene authored in code exports and passes
//! `softsub check`, simulates in the background (cancelled, then resumed), imports back
//! (PLY sequences, then the USD stage through Blender's own importer) with positions,
//! ids, velocities and object transforms equal to the `.sim` frames within 1e-5 after
//! the axis change, and each import re-exports as the same `.scene`. The steps are
//! `tests/blender/roundtrip.py`'s.
//!
//! Python: `$SOFTSUB_BLENDER_PYTHON`, else `/opt/softsub-bpy-venv/bin/python` (which
//! `.ci/run` creates, with `bpy` pinned), with `bpy` importable. Without it the tests
//! print a skip message and pass, except when `CI` is set: then they fail.

use crate::common;
use std::path::{Path, PathBuf};
use std::process::Command;

const VENV_PYTHON: &str = "/opt/softsub-bpy-venv/bin/python";

/// The Python that has `bpy`, or `None` (skip) outside CI.
fn blender_python() -> Option<PathBuf> {
    common::find_python(
        "SOFTSUB_BLENDER_PYTHON",
        VENV_PYTHON,
        "bpy, numpy",
        "bpy",
        "Blender add-on test",
    )
}

/// Runs `script` with Blender's user folders inside `dir` (so installing the add-on
/// touches nothing outside it) and returns its output; fails the test on a non-zero exit.
fn run_bpy(py: &Path, script: &Path, args: &[&Path], dir: &Path) -> String {
    let user = dir.join("blender-user");
    let out = Command::new(py)
        .arg(script)
        .args(args)
        .env("BLENDER_USER_RESOURCES", &user)
        .env("BLENDER_USER_SCRIPTS", user.join("scripts"))
        .env("BLENDER_USER_CONFIG", user.join("config"))
        .env("BLENDER_USER_EXTENSIONS", user.join("extensions"))
        .env("RAYON_NUM_THREADS", "2")
        .output()
        .expect("running Python");
    let text = format!(
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{} failed:\n{text}", script.display());
    text
}

#[test]
fn addon_zip_holds_the_package_and_the_parameters() {
    let dir = tempfile::tempdir().unwrap();
    let zip = dir.path().join("addon.zip");
    let out = Command::new(env!("CARGO_BIN_EXE_softsub"))
        .args(["blender-addon", "--out"])
        .arg(&zip)
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    let bytes = std::fs::read(&zip).unwrap();
    // Every embedded module and params.json, under the package folder.
    for (name, src) in softsub::cli::blender::ADDON_FILES {
        let path = format!("softsub_blender/{name}");
        assert!(
            bytes.windows(path.len()).any(|w| w == path.as_bytes()),
            "{path} missing"
        );
        assert!(
            bytes.windows(src.len()).any(|w| w == src.as_bytes()),
            "{path}'s text"
        );
    }
    let params = serde_json::to_string_pretty(&softsub::scene::params::json()).unwrap();
    assert!(bytes.windows(params.len()).any(|w| w == params.as_bytes()));
    // `params --json` prints the same document.
    let out = Command::new(env!("CARGO_BIN_EXE_softsub"))
        .args(["params", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success());
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim_end(), params);
}

/// `softsub blender-addon --out DIR/softsub_blender.zip`; its path.
fn addon_zip(dir: &Path) -> PathBuf {
    let zip = dir.join("softsub_blender.zip");
    let out = Command::new(env!("CARGO_BIN_EXE_softsub"))
        .args(["blender-addon", "--out"])
        .arg(&zip)
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    zip
}

#[test]
fn author_export_check_simulate_import_reexport() {
    let Some(py) = blender_python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let zip = addon_zip(dir.path());
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/blender/roundtrip.py");
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_softsub"));
    let work = dir.path().join("work");
    std::fs::create_dir_all(&work).unwrap();
    let text = run_bpy(&py, &script, &[&zip, &exe, &work], dir.path());
    eprintln!("{text}");
    for step in [
        "ok: add-on installed from",
        "softsub check accepts it",
        "ok: cancelled after frame",
        "ok: resumed from frame",
        "ok: imported (PLY sequences): positions, ids, velocities and the crate's transform equal the .sim",
        "ok: re-exported the PLY import: the same .scene and meshes",
        "ok: imported (USD stage): positions, ids, velocities and the crate's transform equal the .sim",
        "ok: re-exported the USD import: the same .scene and meshes",
    ] {
        assert!(text.contains(step), "no `{step}` in:\n{text}");
    }
}

/// Issue 26: a pouring run (`pour_outputs::DRIP`: a count that rises from none and falls
/// to none again, particles dying out of id order) imported in headless Blender through
/// the PLY sequences and through Blender's USD importer: the `id` attribute follows each
/// particle from frame to frame (it moves by its velocity), where pairing by place does
/// not; through USD, where Blender 4.5's importer reads no `ids`, the fluid's points are
/// there and it gets no `id` rather than its indices. The steps are
/// `tests/blender/pour.py`'s.
#[test]
fn a_pouring_run_imports_with_ids_that_follow_the_particles() {
    let Some(py) = blender_python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let zip = addon_zip(dir.path());
    let (_, run, _) = crate::pour_outputs::drip_run(dir.path(), "sim,pdc,usd,ply");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/blender/pour.py");
    let (fluid, fps) = (Path::new("honey"), Path::new("24"));
    let text = run_bpy(&py, &script, &[&zip, &run, fluid, fps], dir.path());
    eprintln!("{text}");
    for step in [
        "ok: imported (PLY sequences): honey's ids follow its particles",
        "ok: imported (USD stage): honey",
    ] {
        assert!(text.contains(step), "no `{step}` in:\n{text}");
    }
}
