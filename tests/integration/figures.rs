//! The thesis's figures 5.0.3 and 5.0.5, measured from the shipped scenes' own `.sim`
//! frames (read with the independent reader of `tests/integration/common/readers.rs`):
//!
//! - `fig503-wall.scene` stands through its 3 s (the 95th-percentile height of the wall's
//!   particles stays at >= 0.85 of its start in every frame), is dented where each
//!   object hits it and keeps its shape away from the hits;
//! - `fig505-stability.scene` carries its crate for the full 10 s at the scene's substeps
//!   (the crate's centre stays at >= 0.8 of its start height), and at `--substeps 4` the
//!   run stops with the divergence message within the 10 s;
//! - the wall's substance (the jelly's too: the same `<Fluid>` attributes) stands in
//!   smaller, taller and wider blocks, so it is stiff in itself and not tuned to one
//!   geometry; the issue's old substance, in a block, does slump (the measure can fail).
//!
//! Each run takes seconds to half a minute in release on two loaded cores (the wall's
//! 3 s at 64 substeps is the longest); the messages print the measured values.

use crate::common;

use common::readers::{SimRead, parse_sim};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn scene_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes")
        .join(name)
}

/// Runs `softsub run SCENE --out DIR --format sim` with `extra` arguments.
fn run(scene: &Path, out: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_softsub"))
        .arg("run")
        .arg(scene)
        .arg("--out")
        .arg(out)
        .args(["--format", "sim", "-q", "--backend", "cpu"])
        .args(extra)
        .output()
        .expect("softsub runs")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Every `.sim` frame in `dir`, in frame order.
fn frames(dir: &Path) -> Vec<SimRead> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "sim"))
        .collect();
    files.sort();
    files
        .iter()
        .map(|f| parse_sim(&std::fs::read_to_string(f).unwrap()))
        .collect()
}

/// Runs a scene to the end and returns its frames, failing with the run's output.
fn run_frames(scene: &Path, extra: &[&str]) -> Vec<SimRead> {
    let dir = tempfile::tempdir().unwrap();
    let o = run(scene, dir.path(), extra);
    assert!(
        o.status.success(),
        "{} failed: {}{}",
        scene.display(),
        text(&o.stdout),
        text(&o.stderr)
    );
    frames(dir.path())
}

/// The particles of fluid `name` in a frame, as `[x, y, z]`.
fn particles(f: &SimRead, name: &str) -> Vec<[f64; 3]> {
    let (_, _, c) = f
        .fluids
        .iter()
        .find(|(n, _, _)| n == name)
        .unwrap_or_else(|| panic!("frame {} has no fluid {name}", f.number));
    c.chunks_exact(3)
        .map(|p| [p[0] as f64, p[1] as f64, p[2] as f64])
        .collect()
}

/// The position of object `name` in a frame.
fn object(f: &SimRead, name: &str) -> [f64; 3] {
    let o = f
        .objects
        .iter()
        .find(|o| o.0 == name)
        .unwrap_or_else(|| panic!("frame {} has no object {name}", f.number));
    [o.2[0], o.2[1], o.2[2]]
}

/// The `q`-quantile (0..=1) of `values`, by the nearest rank.
fn quantile(values: impl Iterator<Item = f64>, q: f64) -> f64 {
    let mut v: Vec<f64> = values.collect();
    assert!(!v.is_empty());
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// The 95th-percentile height of `points` (the measure of issue 23).
fn height(points: &[[f64; 3]]) -> f64 {
    quantile(points.iter().map(|p| p[1]), 0.95)
}

/// The height of `fluid` in every frame relative to frame 0: (lowest ratio, its frame).
fn lowest_height(frames: &[SimRead], fluid: &str) -> (f64, u32) {
    let start = height(&particles(&frames[0], fluid));
    frames
        .iter()
        .map(|f| (height(&particles(f, fluid)) / start, f.number))
        .fold((f64::INFINITY, 0), |a, b| if b.0 < a.0 { b } else { a })
}

/// The opening tag of the scene's first `<Fluid ...>` (its substance), without `>`.
fn fluid_tag(scene: &str) -> String {
    let text = std::fs::read_to_string(scene_path(scene)).unwrap();
    let start = text.find("<Fluid ").expect("a <Fluid>");
    let end = start + text[start..].find('>').unwrap();
    text[start..end].trim_end_matches('/').to_string()
}

/// The value of attribute `name` in an opening tag.
fn attr(tag: &str, name: &str) -> String {
    let key = format!(" {name}=\"");
    let at = tag
        .find(&key)
        .unwrap_or_else(|| panic!("no {name} in {tag}"))
        + key.len();
    tag[at..at + tag[at..].find('"').unwrap()].to_string()
}

const SUBSTANCE: [&str; 7] = [
    "InteractionDistance",
    "Amplitude",
    "FiniteDistance",
    "MinimumForce",
    "MaximumForce",
    "Viscosity",
    "ParticleMass",
];

#[test]
fn fig503_the_wall_stands_is_dented_where_hit_and_keeps_its_shape_elsewhere() {
    let frames = run_frames(&scene_path("fig503-wall.scene"), &[]);
    assert_eq!(frames.len(), 73, "frames 0..=72");
    let (lowest, at) = lowest_height(&frames, "wall");
    eprintln!("fig503: lowest height {lowest:.3} of the start, at frame {at}");
    assert!(
        lowest >= 0.85,
        "the wall's height (95th-percentile y) falls to {lowest:.3} of its start at frame {at}"
    );
    let start = particles(&frames[0], "wall");
    let dz = |f: &SimRead| -> Vec<f64> {
        particles(f, "wall")
            .iter()
            .zip(&start)
            .map(|(p, q)| p[2] - q[2])
            .collect()
    };
    // Each object, at the frame it comes nearest the wall (the objects fly along -z): the
    // wall's front particles within 2 of its line, pushed back more than the wall as a
    // whole (its median), is the dent.
    for name in ["left", "right", "brick"] {
        let (nearest, _) = frames
            .iter()
            .enumerate()
            .map(|(i, f)| (i, object(f, name)[2]))
            .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
        let hit = object(&frames[nearest], name);
        let d = dz(&frames[nearest]);
        let median = quantile(d.iter().copied(), 0.5);
        let near: Vec<f64> = start
            .iter()
            .zip(&d)
            .filter(|(q, _)| {
                (q[0] - hit[0]).abs() < 2.0 && (q[1] - hit[1]).abs() < 2.0 && q[2] > 1.0
            })
            .map(|(_, d)| d - median)
            .collect();
        assert!(
            !near.is_empty(),
            "{name}: no wall particle in front of {hit:?}"
        );
        let dent = near.iter().sum::<f64>() / near.len() as f64;
        eprintln!("fig503: {name} at frame {nearest}: dent {dent:+.3} (wall median {median:+.3})");
        assert!(
            dent < -0.15,
            "{name} at frame {nearest} ({hit:?}): the wall's front moved {dent:+.3} along z \
             relative to the wall's median ({median:+.3}), not dented"
        );
    }
    // Away from the hits (|x| > 18; the objects fly at x = -12, 0 and 10): the height is
    // kept in every frame and the shape moves as one piece (RMS of the displacement less
    // its mean, which includes the first settling onto the floor).
    let far: Vec<usize> = (0..start.len())
        .filter(|&i| start[i][0].abs() > 18.0)
        .collect();
    let far_start: Vec<[f64; 3]> = far.iter().map(|&i| start[i]).collect();
    for f in &frames {
        let p = particles(f, "wall");
        let q: Vec<[f64; 3]> = far.iter().map(|&i| p[i]).collect();
        let ratio = height(&q) / height(&far_start);
        assert!(
            ratio >= 0.85,
            "frame {}: the wall away from the hits is at {ratio:.3} of its height",
            f.number
        );
        let mut mean = [0.0; 3];
        for (a, b) in q.iter().zip(&far_start) {
            for k in 0..3 {
                mean[k] += (a[k] - b[k]) / q.len() as f64;
            }
        }
        let rms = (q
            .iter()
            .zip(&far_start)
            .map(|(a, b)| (0..3).map(|k| (a[k] - b[k] - mean[k]).powi(2)).sum::<f64>())
            .sum::<f64>()
            / q.len() as f64)
            .sqrt();
        assert!(
            rms < 1.0,
            "frame {}: the wall away from the hits deformed (RMS {rms:.3} beyond its mean motion)",
            f.number
        );
    }
}

#[test]
fn fig505_the_jelly_carries_the_crate_for_10_s() {
    let frames = run_frames(&scene_path("fig505-stability.scene"), &[]);
    assert_eq!(frames.len(), 241, "frames 0..=240 (10 s)");
    let start = object(&frames[0], "crate")[1];
    let (lowest, at) = frames
        .iter()
        .map(|f| (object(f, "crate")[1] / start, f.number))
        .fold((f64::INFINITY, 0), |a, b| if b.0 < a.0 { b } else { a });
    let end = object(frames.last().unwrap(), "crate")[1] / start;
    eprintln!("fig505: crate at {end:.3} of its start at 10 s, lowest {lowest:.3} at frame {at}");
    assert!(
        end >= 0.8 && lowest >= 0.8,
        "the crate starts at y {start:.2}; it is at {end:.3} of that at 10 s and at {lowest:.3} \
         at frame {at}"
    );
}

#[test]
fn fig505_at_4_substeps_the_jelly_goes_wrong_within_10_s() {
    let dir = tempfile::tempdir().unwrap();
    let o = run(
        &scene_path("fig505-stability.scene"),
        dir.path(),
        &["--substeps", "4"],
    );
    let err = text(&o.stderr);
    assert!(
        !o.status.success(),
        "the run at 4 substeps finished: {}{err}",
        text(&o.stdout)
    );
    assert!(err.contains("jelly diverged"), "{err}");
    let frame: u32 = err
        .split("frame ")
        .nth(1)
        .and_then(|s| s.split(':').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no frame in {err}"));
    eprintln!("fig505 at 4 substeps: diverged at frame {frame}");
    assert!(frame <= 240, "diverged at frame {frame}, after the 10 s");
}

/// A block `size` (x, y, z) of `fluid_tag`'s substance on the floor for `frames` frames at
/// `substeps`, in a container wide enough for it: the lowest height ratio and its frame.
fn block(fluid_tag: &str, packing: &str, size: [f64; 3], frames: u32, substeps: u32) -> (f64, u32) {
    let dir = tempfile::tempdir().unwrap();
    let [w, h, d] = size;
    let text = format!(
        r#"<Scene Name="block" FramesPerSecond="24" Frames="{frames}" Substeps="{substeps}">
  <Environment Width="{ew}" Height="{eh}" Depth="{ed}" NormalAttenuation="0.3" TangentAttenuation="0.8"/>
  {fluid_tag}>
    <Box Min="{x0} 0.5 {z0}" Max="{x1} {y1} {z1}" Spacing="1" Jitter="0.02" Seed="7" Packing="{packing}"/>
  </Fluid>
</Scene>
"#,
        ew = 3.0 * w + 20.0,
        eh = 2.0 * h + 10.0,
        ed = 3.0 * d + 20.0,
        x0 = -w / 2.0,
        x1 = w / 2.0,
        y1 = 0.5 + h,
        z0 = -d / 2.0,
        z1 = d / 2.0,
    );
    let scene = dir.path().join("block.scene");
    std::fs::write(&scene, text).unwrap();
    let name = attr(fluid_tag, "Name");
    lowest_height(&run_frames(&scene, &[]), &name)
}

#[test]
fn the_figures_substance_stands_in_smaller_taller_and_wider_blocks() {
    let wall = fluid_tag("fig503-wall.scene");
    let jelly = fluid_tag("fig505-stability.scene");
    for a in SUBSTANCE {
        if wall.contains(&format!(" {a}=")) || jelly.contains(&format!(" {a}=")) {
            assert_eq!(
                attr(&wall, a),
                attr(&jelly, a),
                "{a}: the wall and the jelly differ"
            );
        }
    }
    let substeps: u32 = {
        let text = std::fs::read_to_string(scene_path("fig503-wall.scene")).unwrap();
        attr(&text[text.find("<Scene ").unwrap()..], "Substeps")
            .parse()
            .unwrap()
    };
    // The wall is 45 × 19 × 4; these are a small cube, a taller and thicker block and a
    // wider, lower slab (2 s each). (A slender 8 × 28 × 6 column of it does not stand:
    // 0.78 at 2 s, scenes/README.md "Substances that stand".)
    for size in [[6.0, 6.0, 6.0], [10.0, 25.0, 10.0], [30.0, 10.0, 10.0]] {
        let (lowest, at) = block(&wall, "fcc", size, 48, substeps);
        eprintln!("block {size:?}: lowest height {lowest:.3} at frame {at}");
        assert!(
            lowest >= 0.85,
            "a {size:?} block of the wall's substance falls to {lowest:.3} of its height at frame {at}"
        );
    }
}

#[test]
fn the_old_wall_substance_slumps_in_a_block() {
    // fig503's substance before issue 23 (Amplitude 3, MaximumForce 25, cubic): the issue
    // measured its wall at 0.18 of its height; a 10-tall cube of it slumps too.
    let old = r#"<Fluid Name="wall" InteractionDistance="1.8" Amplitude="3" FiniteDistance="1"
         MinimumForce="-3" MaximumForce="25" Viscosity="1.2" ParticleSize="1""#;
    let (lowest, at) = block(old, "cubic", [10.0, 10.0, 10.0], 48, 8);
    eprintln!("old substance: lowest height {lowest:.3} at frame {at}");
    assert!(
        lowest < 0.85,
        "the old substance kept {lowest:.3} of its height (lowest at frame {at})"
    );
}
