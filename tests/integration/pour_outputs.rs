//! Issue 26 item 5: the commands that read a recorded pouring run back (`export`,
//! `surface`, `render`) on a run whose counts change (births, then deaths out of id
//! order, frames with no particle of a fluid), and `check`'s and `run`'s counts.
//!
//! An export of a pouring run's frames equals, byte for byte, the PLY, VTK, USD and
//! surface files `run` wrote itself (ids included); so does a range; damaged pouring
//! frames (ids out of order, a `.pdc` of other particles, more particles than the
//! emitters can have given) are refused naming the file; `check` sizes memory and
//! output at the peak count; `run`'s closing line gives the start's, the peak and the
//! final count.

use crate::common;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A pouring fluid first (a disc emitter for 0.5 s, each particle living 0.5 ± 0.25 s,
/// so the count rises from 0, particles die out of id order, and the last frames have
/// none), then a fluid whose count cannot change (its ids after the pouring one's
/// initial none).
pub const DRIP: &str = r#"<Scene Name="drip" FramesPerSecond="24" Frames="32" Substeps="16">
  <Environment Width="16" Height="16" Depth="12" NormalAttenuation="0.3" TangentAttenuation="0.8" Gravity="0 -9.81 0"/>
  <Fluid Name="honey" InteractionDistance="1.6" Amplitude="2" FiniteDistance="1" MinimumForce="-2"
         MaximumForce="20" Viscosity="0.8" ParticleSize="1" Colour="1 0.7 0.1"
         Lifespan="0.5" LifespanSpread="0.25" LifespanSeed="7">
    <Emitter Shape="Disc" Position="-3 8 0" Radius="3" Direction="0 -1 0" Speed="2"
             Spread="10" Rate="60" Start="0" End="0.5" Seed="26"/>
  </Fluid>
  <Fluid Name="oil" InteractionDistance="1.4" Amplitude="1" FiniteDistance="1" MinimumForce="-0.5"
         MaximumForce="20" Viscosity="0.3" ParticleSize="1" Colour="0.9 0.85 0.2">
    <Box Min="3 1 -1" Max="5 3 1" Spacing="1"/>
  </Fluid>
</Scene>"#;

/// Frames of [`DRIP`].
pub const DRIP_FRAMES: u32 = 32;

pub fn softsub(args: &[&str], paths: &[&Path]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_softsub"));
    c.arg("-q").args(args);
    for p in paths {
        c.arg(p);
    }
    c.output().unwrap()
}

pub fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "stdout: {}\nstderr: {}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// `dir/drip.scene` run on the CPU into `dir/run` with `formats`; returns the scene,
/// the run folder and `run`'s stdout.
pub fn drip_run(dir: &Path, formats: &str) -> (PathBuf, PathBuf, String) {
    let scene = dir.join("drip.scene");
    std::fs::write(&scene, DRIP).unwrap();
    let out = dir.join("run");
    let stdout = ok(&softsub(
        &["run", "--backend", "cpu", "--format", formats, "--out"],
        &[&out, &scene],
    ));
    (scene, out, stdout)
}

/// Each fluid's `(name, ids)` in a `.sim` frame (ids `None` without `<Ids>`).
pub fn sim_fluids(path: &Path) -> Vec<(String, usize, Option<Vec<u32>>)> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut out = Vec::new();
    for part in text.split("<Fluid Name=\"").skip(1) {
        let name = part.split('"').next().unwrap().to_string();
        let count: usize = part
            .split("ParticleNumber=\"")
            .nth(1)
            .unwrap()
            .split('"')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        let body = part.split("</Fluid>").next().unwrap();
        let ids = body.split("<Ids>").nth(1).map(|s| {
            s.split("</Ids>")
                .next()
                .unwrap()
                .split_whitespace()
                .map(|x| x.parse().unwrap())
                .collect()
        });
        out.push((name, count, ids));
    }
    out
}

/// Every file under `dir` (relative paths, sorted).
fn tree(dir: &Path) -> Vec<PathBuf> {
    fn walk(root: &Path, dir: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.push(p.strip_prefix(root).unwrap().to_path_buf());
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

/// The files of `sub` (a folder of the run: `ply`, `vtk`, `usd`, `surface`) and the
/// stage, in `run` and `exported`: the same names, byte for byte the same. `frames`:
/// only those frames' per-frame files (all when `None`; with a range, the stage and
/// `.pvd` index differ by design and are left out).
fn same_files(run: &Path, exported: &Path, subs: &[&str], frames: Option<(u32, u32)>) -> usize {
    let in_range = |p: &Path| match frames {
        None => true,
        Some((a, b)) => {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (a..=b).any(|f| name.contains(&format!(".{f:04}.")))
        }
    };
    let mut compared = 0;
    for sub in subs {
        let want: Vec<PathBuf> = tree(&run.join(sub))
            .into_iter()
            .filter(|p| in_range(p))
            .collect();
        let got: Vec<PathBuf> = tree(&exported.join(sub))
            .into_iter()
            .filter(|p| in_range(p))
            .collect();
        assert_eq!(got, want, "{sub}: the export's files are not the run's");
        assert!(!want.is_empty(), "{sub}: no files");
        for p in &want {
            let (a, b) = (run.join(sub).join(p), exported.join(sub).join(p));
            assert!(
                std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap(),
                "{}: the export differs from what run wrote",
                b.display()
            );
            compared += 1;
        }
    }
    if frames.is_none() {
        assert_eq!(
            std::fs::read(run.join("drip.usd")).unwrap(),
            std::fs::read(exported.join("drip.usd")).unwrap(),
            "the stage"
        );
        compared += 1;
    }
    compared
}

#[test]
fn an_export_of_a_pouring_run_is_what_run_wrote_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let (scene, out, _) = drip_run(dir.path(), "sim,pdc,usd,ply,vtk,surface");
    // The counts change both ways: none at frame 0 and at the end, ids out of order
    // gone in between, the other fluid's count and ids fixed.
    let counts: Vec<usize> = (0..=DRIP_FRAMES)
        .map(|f| sim_fluids(&out.join(format!("drip.{f:04}.sim")))[0].1)
        .collect();
    assert_eq!(counts[0], 0, "{counts:?}");
    assert_eq!(counts[DRIP_FRAMES as usize], 0, "{counts:?}");
    let peak = *counts.iter().max().unwrap();
    assert!(peak >= 20, "{counts:?}");
    let holes = (0..=DRIP_FRAMES).any(|f| {
        let fl = sim_fluids(&out.join(format!("drip.{f:04}.sim")));
        let ids = fl[0].2.clone().unwrap_or_default();
        ids.windows(2).any(|w| w[1] != w[0] + 1) && ids.len() > 2
    });
    assert!(
        holes,
        "no frame lost a particle out of id order: {counts:?}"
    );
    for f in [0, 10, DRIP_FRAMES] {
        let fl = sim_fluids(&out.join(format!("drip.{f:04}.sim")));
        assert_eq!(fl[1].1, 27, "oil's count at frame {f}");
    }
    // The whole run.
    let exported = dir.path().join("exported");
    ok(&softsub(
        &["export", "--format", "usd,ply,vtk,surface", "--out"],
        &[&exported, &out],
    ));
    let n = same_files(&out, &exported, &["ply", "vtk", "usd", "surface"], None);
    assert!(n > 4 * DRIP_FRAMES as usize, "{n} files compared");
    // A range that starts at a frame with particles and ends at one without.
    let last_full = counts.iter().rposition(|&c| c > 0).unwrap() as u32;
    let range = (3, last_full + 1);
    let part = dir.path().join("part");
    ok(&softsub(
        &[
            "export",
            "--format",
            "ply,vtk,surface",
            "--frames",
            &format!("{}..{}", range.0, range.1),
            "--scene",
            scene.to_str().unwrap(),
            "--out",
        ],
        &[&part, &out],
    ));
    same_files(&out, &part, &["ply", "surface"], Some(range));
    // `softsub surface` on the recorded frames writes the run's meshes too.
    let surfaced = dir.path().join("surfaced");
    ok(&softsub(&["surface", "--out"], &[&surfaced, &out]));
    same_files(&out, &surfaced, &["surface"], Some((0, DRIP_FRAMES)));
}

/// Frame `f`'s `.sim` of the run in `out`, rewritten by `edit`.
fn edit_sim(out: &Path, f: u32, edit: impl FnOnce(String) -> String) {
    let p = out.join(format!("drip.{f:04}.sim"));
    let text = std::fs::read_to_string(&p).unwrap();
    let new = edit(text.clone());
    assert_ne!(new, text, "the edit changed nothing");
    std::fs::write(&p, new).unwrap();
}

fn export_err(out: &Path, frames: &str) -> String {
    let o = softsub(
        &["export", "--format", "ply", "--frames", frames, "--out"],
        &[&out.join("x"), out],
    );
    assert!(!o.status.success(), "the export of frames {frames} passed");
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn damaged_pouring_frames_are_refused_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let (_, out, _) = drip_run(dir.path(), "sim,pdc");
    let counts: Vec<usize> = (0..=DRIP_FRAMES)
        .map(|f| sim_fluids(&out.join(format!("drip.{f:04}.sim")))[0].1)
        .collect();
    let full: Vec<u32> = (0..=DRIP_FRAMES)
        .filter(|&f| counts[f as usize] >= 3)
        .collect();
    let (a, b) = (full[0], full[full.len() - 1]);
    // The reads pass before the damage.
    ok(&softsub(
        &[
            "export",
            "--format",
            "ply",
            "--frames",
            &format!("{a}..{b}"),
            "--out",
        ],
        &[&dir.path().join("fine"), &out],
    ));
    // Ids swapped: not ascending.
    edit_sim(&out, a, |t| {
        let ids = sim_fluids(&out.join(format!("drip.{a:04}.sim")))[0]
            .2
            .clone()
            .unwrap();
        let list = |v: &[u32]| {
            v.iter()
                .map(|i| i.to_string())
                .collect::<Vec<_>>()
                .join(" ")
        };
        let mut swapped = ids.clone();
        swapped.swap(0, 1);
        t.replacen(&list(&ids), &list(&swapped), 1)
    });
    let e = export_err(&out, &a.to_string());
    assert!(
        e.contains(&format!("drip.{a:04}.sim")) && e.contains("not strictly ascending"),
        "{e}"
    );
    // Another frame's cache: other particles.
    let (p, q) = (full[1], full[2]);
    assert_ne!(counts[p as usize], 0);
    std::fs::copy(
        out.join(format!("pdc/honey.{}.pdc", p * 250)),
        out.join(format!("pdc/honey.{}.pdc", q * 250)),
    )
    .unwrap();
    let e = export_err(&out, &q.to_string());
    assert!(
        e.contains(&format!("honey.{}.pdc", q * 250)) && e.contains("do not match"),
        "{e}"
    );
    // The fixed fluid's count changed: refused, it has no emitter, lifespan or sink.
    edit_sim(&out, b, |t| {
        t.replacen(
            r#"<Fluid Name="oil" ParticleNumber="27">"#,
            r#"<Fluid Name="oil" ParticleNumber="26">"#,
            1,
        )
    });
    let e = export_err(&out, &b.to_string());
    assert!(e.contains(&format!("drip.{b:04}.sim")), "{e}");
}

#[test]
fn check_sizes_a_pouring_scene_at_its_peak_and_run_prints_its_counts() {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/pour.scene");
    let text = ok(&softsub(
        &["check", "--backend", "cpu", "--format", "sim,pdc,ply"],
        &[&scene],
    ));
    // 1152 box particles, none of honey at frame 0, then 50 a second for 4 s (below
    // MaxParticles).
    assert!(text.contains("at most 1352 particles at once"), "{text}");
    let mem = text
        .lines()
        .find(|l| l.contains("peak on the CPU"))
        .unwrap_or_else(|| panic!("{text}"));
    let number_after = |l: &str, key: &str| -> f64 {
        l.split(key)
            .nth(1)
            .unwrap()
            .split_whitespace()
            .next()
            .unwrap()
            .trim_start_matches('(')
            .parse()
            .unwrap()
    };
    let total_mb = number_after(mem, "about");
    let per = number_after(mem, "recording (");
    let fixed_mb = number_after(mem, "particle + ");
    let at_peak = (per * 1352.0) / 1e6 + fixed_mb;
    assert!(
        (total_mb - at_peak).abs() <= 0.15,
        "the CPU figure {total_mb} MB is not {per} B × 1352 + {fixed_mb} MB: {mem}"
    );
    // The output at the peak: a PLY of 200 honey particles is 200 × 7 × 4 bytes and more.
    let out = text
        .lines()
        .find(|l| l.contains("output ("))
        .unwrap_or_else(|| panic!("{text}"));
    assert!(out.contains("at the peak of 200 fluid particles"), "{out}");
    let ply_mb: f64 = out
        .split("ply ")
        .nth(1)
        .unwrap()
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(ply_mb >= 200.0 * 28.0 / 1e6 - 0.005, "{out}");

    // run's closing line: the start's count, the most and the last, as the frames say.
    let dir = tempfile::tempdir().unwrap();
    let (_, out, stdout) = drip_run(dir.path(), "sim");
    let totals: Vec<usize> = (0..=DRIP_FRAMES)
        .map(|f| {
            sim_fluids(&out.join(format!("drip.{f:04}.sim")))
                .iter()
                .map(|x| x.1)
                .sum()
        })
        .collect();
    let line = format!(
        "{} particles at the start, at most {}, {} at the end, {DRIP_FRAMES} frames",
        totals[0],
        totals.iter().max().unwrap(),
        totals[DRIP_FRAMES as usize]
    );
    assert!(stdout.contains(&line), "no `{line}` in:\n{stdout}");
}

#[test]
fn a_recorded_pouring_run_renders_as_the_live_one() {
    if common::gpu_or_skip("rendering a recorded pouring run").is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (scene, out, _) = drip_run(dir.path(), "sim");
    let recorded = dir.path().join("recorded");
    let live = dir.path().join("live");
    let args = |first: &[&'static str]| {
        let mut a = first.to_vec();
        a.extend(["--size", "96x64", "--frames", "0..14", "--out"]);
        a
    };
    ok(&softsub(&args(&["render"]), &[&recorded, &out]));
    ok(&softsub(
        &args(&["render", "--backend", "cpu"]),
        &[&live, &scene],
    ));
    let names = tree(&recorded);
    assert_eq!(names.len(), 15, "{names:?}");
    assert_eq!(names, tree(&live));
    for n in &names {
        assert!(
            std::fs::read(recorded.join(n)).unwrap() == std::fs::read(live.join(n)).unwrap(),
            "{}: recorded vs live",
            n.display()
        );
    }
    assert_ne!(
        std::fs::read(recorded.join(&names[0])).unwrap(),
        std::fs::read(recorded.join(&names[10])).unwrap(),
        "the pour shows"
    );
}
