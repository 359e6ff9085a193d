//! Hostile inputs to the export path, and to the frame readers that `export`, `render`
//! and `surface` share (`softsub::recorded`): damaged, truncated, misnumbered or
//! non-regular frame files, missing caches, an edited scene, a folder of several scenes.

use super::shared::{TINY, softsub};
use std::path::{Path, PathBuf};
use std::process::Output;

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A scratch folder with `tiny.scene` (named `name` inside) run on the CPU: returns the
/// folder and its `tinySim`.
fn tiny_run(scene: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::write(dir.path().join("tiny.scene"), scene).expect("write scene");
    let o = softsub(dir.path(), &["run", "tiny.scene", "--backend", "cpu", "-q"]);
    assert!(o.status.success(), "run: {}", stderr(&o));
    let sim = dir.path().join("tinySim");
    (dir, sim)
}

fn refused(o: &Output, wants: &[&str]) -> String {
    let e = stderr(o);
    assert!(!o.status.success(), "accepted; stderr: {e}");
    for w in wants {
        assert!(e.contains(w), "no {w:?} in: {e}");
    }
    e
}

fn absent(p: &Path) {
    assert!(
        !p.exists(),
        "{} was written by a refused command",
        p.display()
    );
}

/// Offset of particle `k`'s `attribute` (0 position, 1 velocity) component `c` in a
/// `.pdc` of `n` particles as softsub writes it.
fn pdc_offset(n: usize, attribute: usize, k: usize, c: usize) -> usize {
    28 + 16 + attribute * (24 * n + 16) + 24 * k + 8 * c
}

/// `export --format surface` with the others: it surfaces (rather than failing after
/// writing the other formats); `sim`/`pdc` are refused before anything is written.
#[test]
fn export_with_surface_writes_every_format_and_the_run_formats_are_refused_up_front() {
    let (dir, _) = tiny_run(TINY);
    let o = softsub(
        dir.path(),
        &[
            "export",
            "tinySim",
            "--format",
            "usd,ply,vtk,surface",
            "--out",
            "o",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let out = dir.path().join("o");
    for f in [
        "surface/goo.0000.obj",
        "surface/goo.0005.obj",
        "ply/goo.0005.ply",
        "vtk/tiny.pvd",
        "tiny.usd",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let topology = std::fs::read_to_string(out.join("usd/tiny.topology.usda")).expect("topology");
    assert!(topology.contains("goo_surface"), "{topology:.400}");
    for format in ["sim,ply", "ply,pdc"] {
        let o = softsub(
            dir.path(),
            &["export", "tinySim", "--format", format, "--out", "r"],
        );
        refused(&o, &["export writes usd, ply, vtk and surface"]);
        absent(&dir.path().join("r"));
    }
}

#[test]
fn a_non_finite_number_in_a_pdc_is_refused_naming_file_particle_and_value() {
    let (dir, sim) = tiny_run(TINY);
    let pdc = sim.join("pdc/goo.500.pdc");
    let original = std::fs::read(&pdc).expect("pdc");
    for (attribute, k, c, value, shown, name) in [
        (1, 3, 0, f64::NAN, "NaN", "velocity"),
        (0, 1, 1, f64::INFINITY, "inf", "position"),
    ] {
        let mut bytes = original.clone();
        let at = pdc_offset(8, attribute, k, c);
        bytes[at..at + 8].copy_from_slice(&value.to_be_bytes());
        std::fs::write(&pdc, &bytes).expect("write");
        let o = softsub(
            dir.path(),
            &[
                "export",
                "tinySim",
                "--format",
                "ply,vtk,usd",
                "--frames",
                "2",
                "--out",
                "o",
            ],
        );
        refused(
            &o,
            &[
                "goo.500.pdc",
                &format!("`{name}` of particle {k} is {shown}"),
                "must be finite",
                &format!("byte {at}"),
            ],
        );
        absent(&dir.path().join("o"));
    }
}

#[test]
fn a_missing_pdc_is_refused_and_a_range_without_it_keeps_its_velocities() {
    let (dir, sim) = tiny_run(TINY);
    std::fs::remove_file(sim.join("pdc/goo.500.pdc")).expect("remove");
    let o = softsub(
        dir.path(),
        &["export", "tinySim", "--format", "ply", "--out", "o1"],
    );
    refused(&o, &["goo.500.pdc", "1 of the 6 .pdc caches", "--frames"]);
    absent(&dir.path().join("o1"));
    let o = softsub(
        dir.path(),
        &[
            "export", "tinySim", "--format", "ply", "--frames", "3..5", "--out", "o2",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    for f in 3..=5 {
        let ply = std::fs::read(dir.path().join(format!("o2/ply/goo.{f:04}.ply"))).expect("ply");
        let text = String::from_utf8_lossy(&ply);
        assert!(text.contains("property float vx"), "frame {f}: {text:.300}");
    }
}

#[test]
fn a_run_without_caches_exports_positions_only_with_a_warning() {
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::write(dir.path().join("tiny.scene"), TINY).expect("write scene");
    let o = softsub(
        dir.path(),
        &[
            "run",
            "tiny.scene",
            "--backend",
            "cpu",
            "--format",
            "sim",
            "-q",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let o = softsub(
        dir.path(),
        &["export", "tinySim", "--format", "ply", "--out", "o"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("no velocities"), "{}", stderr(&o));
    let ply = std::fs::read(dir.path().join("o/ply/goo.0003.ply")).expect("ply");
    assert!(!String::from_utf8_lossy(&ply).contains("property float vx"));
}

#[test]
fn an_edited_frame_rate_keeps_the_runs_rate_and_its_velocities() {
    let (dir, _) = tiny_run(TINY);
    std::fs::write(
        dir.path().join("tiny.scene"),
        TINY.replace("FramesPerSecond=\"24\"", "FramesPerSecond=\"30\""),
    )
    .expect("edit scene");
    let o = softsub(
        dir.path(),
        &["export", "tinySim", "--format", "ply,usd", "--out", "o"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("FramesPerSecond=\"30\"") && e.contains("recorded at 24"),
        "{e}"
    );
    let stage = std::fs::read_to_string(dir.path().join("o/tiny.usd")).expect("stage");
    assert!(stage.contains("timeCodesPerSecond = 24"), "{stage}");
    for f in 0..=5 {
        let ply = std::fs::read(dir.path().join(format!("o/ply/goo.{f:04}.ply"))).expect("ply");
        let text = String::from_utf8_lossy(&ply);
        assert!(text.contains("property float vx"), "frame {f}: {text:.300}");
    }
}

#[test]
fn a_truncated_sim_is_reported_as_truncated_by_every_reader() {
    let (dir, sim) = tiny_run(TINY);
    let file = sim.join("tiny.0002.sim");
    let text = std::fs::read_to_string(&file).expect("sim");
    let inside = text.find("<Particles>").expect("particles") + 30;
    let before_close = text.rfind("</Frame>").expect("close");
    for (cut, wants) in [
        (
            inside,
            vec![
                "tiny.0002.sim".to_string(),
                format!("truncated: the file ends at byte {inside}"),
                "inside <Particles> of <Fluid Name=\"goo\">".into(),
                "expected </Particles></Fluid></Frame>".into(),
            ],
        ),
        (
            before_close,
            vec![
                "tiny.0002.sim".to_string(),
                format!("truncated: the file ends at byte {before_close}"),
                "expected </Frame>".into(),
            ],
        ),
    ] {
        std::fs::write(&file, &text[..cut]).expect("cut");
        let wants: Vec<&str> = wants.iter().map(String::as_str).collect();
        for (args, out) in [
            (
                vec!["export", "tinySim", "--format", "ply", "--out", "o"],
                "o",
            ),
            (
                vec!["render", "tinySim", "--size", "32x32", "--out", "r"],
                "r",
            ),
            (vec!["surface", "tinySim", "--out", "s"], "s"),
        ] {
            let e = refused(&softsub(dir.path(), &args), &wants);
            assert!(!e.contains("fluids, but"), "{e}");
            absent(&dir.path().join(out));
        }
    }
}

#[test]
fn a_sim_numbered_unlike_its_name_is_refused_by_every_reader() {
    let (dir, sim) = tiny_run(TINY);
    let file = sim.join("tiny.0002.sim");
    let text = std::fs::read_to_string(&file).expect("sim");
    std::fs::write(
        &file,
        text.replace("<Frame Number=\"2\"", "<Frame Number=\"4\""),
    )
    .expect("write");
    for (args, out) in [
        (
            vec!["export", "tinySim", "--format", "ply", "--out", "o"],
            "o",
        ),
        (
            vec!["render", "tinySim", "--size", "32x32", "--out", "r"],
            "r",
        ),
        (vec!["surface", "tinySim", "--out", "s"], "s"),
    ] {
        refused(
            &softsub(dir.path(), &args),
            &[
                "tiny.0002.sim",
                "<Frame Number=\"4\">",
                "file name (frame 2)",
            ],
        );
        absent(&dir.path().join(out));
    }
}

#[test]
fn the_scene_flag_picks_the_frames_of_a_folder_of_several_scenes() {
    let (dir, sim) = tiny_run(TINY);
    std::fs::write(
        dir.path().join("other.scene"),
        TINY.replace("Name=\"tiny\"", "Name=\"other\"")
            .replace("Frames=\"5\"", "Frames=\"3\""),
    )
    .expect("other scene");
    let o = softsub(
        dir.path(),
        &[
            "run",
            "other.scene",
            "--backend",
            "cpu",
            "-q",
            "--format",
            "sim",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    for f in 0..=3 {
        let name = format!("other.{f:04}.sim");
        std::fs::copy(dir.path().join("otherSim").join(&name), sim.join(&name)).expect("copy");
    }
    let o = softsub(
        dir.path(),
        &["export", "tinySim", "--format", "ply", "--out", "n"],
    );
    refused(&o, &["several scenes (other, tiny)", "--scene"]);
    let o = softsub(
        dir.path(),
        &[
            "export",
            "tinySim",
            "--scene",
            "tiny.scene",
            "--format",
            "ply",
            "--out",
            "e",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("exported 6 frames (0..5)"));
    let o = softsub(
        dir.path(),
        &["surface", "tinySim", "--scene", "other.scene", "--out", "s"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let meshes = std::fs::read_dir(dir.path().join("s/surface"))
        .expect("meshes")
        .count();
    assert_eq!(meshes, 4, "other's 4 frames");
    let o = softsub(
        dir.path(),
        &[
            "render",
            "tinySim",
            "--scene",
            "other.scene",
            "--size",
            "32x32",
            "--out",
            "r",
        ],
    );
    let e = stderr(&o);
    assert!(!e.contains("several scenes"), "{e}");
    if super::common::gpu_or_skip("the render half of --scene").is_some() {
        assert!(o.status.success(), "render with --scene failed: {e}");
        assert!(dir.path().join("r/other.0003.png").is_file());
        absent(&dir.path().join("r/tiny.0004.png"));
    }
}

#[test]
fn an_empty_format_item_and_damaged_caches_say_what_is_wrong() {
    let (dir, sim) = tiny_run(TINY);
    let o = softsub(
        dir.path(),
        &["export", "tinySim", "--format", "ply,", "--out", "o"],
    );
    let e = refused(&o, &["`ply,`", "item 2", "empty"]);
    assert!(!e.contains("empty output format list"), "{e}");

    let pdc = sim.join("pdc/goo.250.pdc");
    let original = std::fs::read(&pdc).expect("pdc");
    std::fs::write(&pdc, &original[..300]).expect("cut");
    let o = softsub(
        dir.path(),
        &["export", "tinySim", "--format", "ply", "--out", "o"],
    );
    let e = refused(
        &o,
        &["goo.250.pdc", "truncated", "`velocity`", "ends at byte 300"],
    );
    assert!(!e.contains("fill whole buffer"), "{e}");

    let mut one_short = original.clone();
    one_short[20..24].copy_from_slice(&7i32.to_be_bytes());
    std::fs::write(&pdc, &one_short).expect("write");
    let o = softsub(
        dir.path(),
        &["export", "tinySim", "--format", "ply", "--out", "o"],
    );
    refused(
        &o,
        &[
            "goo.250.pdc",
            "particle count (7)",
            "layout for 8 particles",
        ],
    );
    absent(&dir.path().join("o"));
}

#[cfg(unix)]
#[test]
fn frame_files_are_not_followed_through_links_nor_read_unless_regular_and_bounded() {
    let (dir, sim) = tiny_run(TINY);
    let frame = sim.join("tiny.0002.sim");
    let moved = dir.path().join("elsewhere.sim");
    std::fs::rename(&frame, &moved).expect("move");
    std::os::unix::fs::symlink(&moved, &frame).expect("link");
    let commands: [(Vec<&str>, &str); 3] = [
        (
            vec!["export", "tinySim", "--format", "ply", "--out", "o"],
            "o",
        ),
        (
            vec!["render", "tinySim", "--size", "32x32", "--out", "r"],
            "r",
        ),
        (vec!["surface", "tinySim", "--out", "s"], "s"),
    ];
    for (args, out) in &commands {
        refused(
            &softsub(dir.path(), args),
            &["tiny.0002.sim", "symbolic link"],
        );
        absent(&dir.path().join(out));
    }
    std::fs::remove_file(&frame).expect("unlink");

    // A FIFO: refused without blocking on it (nobody ever writes to it).
    let path = std::ffi::CString::new(frame.to_str().expect("utf-8")).expect("path");
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(path.as_ptr(), 0o600) }, 0, "mkfifo");
    for (args, out) in &commands {
        refused(
            &softsub(dir.path(), args),
            &["tiny.0002.sim", "a FIFO, not a regular file"],
        );
        absent(&dir.path().join(out));
    }
    std::fs::remove_file(&frame).expect("remove fifo");

    // Larger than the bound for 8 particles (64 KiB + 256 B each + 64 KiB a fluid).
    let mut big = std::fs::read(&moved).expect("frame");
    big.extend(std::iter::repeat_n(b' ', 200 << 10));
    std::fs::write(&frame, &big).expect("big frame");
    for (args, out) in &commands {
        refused(
            &softsub(dir.path(), args),
            &["tiny.0002.sim", "more than the", "8 particles"],
        );
        absent(&dir.path().join(out));
    }
    std::fs::rename(&moved, &frame).expect("restore");

    // A cache through a link.
    let cache = sim.join("pdc/goo.500.pdc");
    let cache_moved = dir.path().join("elsewhere.pdc");
    std::fs::rename(&cache, &cache_moved).expect("move cache");
    std::os::unix::fs::symlink(&cache_moved, &cache).expect("link cache");
    let o = softsub(
        dir.path(),
        &["export", "tinySim", "--format", "ply", "--out", "o"],
    );
    refused(&o, &["goo.500.pdc", "symbolic link"]);
    absent(&dir.path().join("o"));
}
