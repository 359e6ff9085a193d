//! Hostile inputs to the limits path: user-named outputs that are symlinks or FIFOs,
//! memory limits (`RLIMIT_AS`), contact sheets and windows too large, `check` against
//! `run`, and the small messages of `misc-messages/`.

use super::common::skip_unless_ci;
use super::shared::{TINY, softsub, softsub_within, text};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn ok(o: Output) -> Output {
    assert!(o.status.success(), "{}", text(&o));
    o
}

/// Refused cleanly: exit status 1 (an error, not a panic's 101 or an abort's 134) with
/// every one of `wanted` in the message.
fn refused(o: &Output, wanted: &[&str]) {
    assert_eq!(o.status.code(), Some(1), "{}", text(o));
    let err = String::from_utf8_lossy(&o.stderr);
    for w in wanted {
        assert!(err.contains(w), "`{w}` missing from: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
}

/// A scratch folder with `tiny.scene` in it, and `tinySim/` recorded when `record`.
fn scratch(record: bool) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.scene"), TINY).unwrap();
    if record {
        ok(softsub(
            dir.path(),
            &["run", "tiny.scene", "--backend", "cpu", "-q"],
        ));
    }
    dir
}

fn has(tool: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {tool}")])
        .output()
        .is_ok_and(|o| o.status.success())
}

// ---- atomic-write-replaces-device-and-symlink ----

#[test]
fn a_symlinked_output_stays_a_link_and_its_target_is_written() {
    let dir = scratch(true);
    let d = dir.path();
    std::fs::write(d.join("real.csv"), "old").unwrap();
    std::os::unix::fs::symlink("real.csv", d.join("link.csv")).unwrap();
    ok(softsub(
        d,
        &[
            "surface", "tinySim", "--frames", "0..1", "--out", "s", "--csv", "link.csv", "-q",
        ],
    ));
    let link = std::fs::symlink_metadata(d.join("link.csv")).unwrap();
    assert!(link.file_type().is_symlink(), "the link was replaced");
    let csv = std::fs::read_to_string(d.join("real.csv")).unwrap();
    assert!(csv.starts_with("frame,fluid,volume"), "{csv}");
    // voxelize --out through a link too.
    std::fs::write(d.join("cube.obj"), CUBE).unwrap();
    std::os::unix::fs::symlink("points.ply", d.join("out.ply")).unwrap();
    ok(softsub(
        d,
        &[
            "voxelize",
            "cube.obj",
            "--spacing",
            "0.5",
            "--out",
            "out.ply",
        ],
    ));
    assert!(
        std::fs::symlink_metadata(d.join("out.ply"))
            .unwrap()
            .file_type()
            .is_symlink()
    );
    let ply = std::fs::read_to_string(d.join("points.ply")).unwrap();
    assert!(ply.starts_with("ply"), "{ply}");
    // No temporary is left beside either.
    for e in std::fs::read_dir(d).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.contains(".tmp-"), "temporary left: {name}");
    }
}

/// Reads everything written into the FIFO at `path` until `done` is set and the
/// writer has closed it, without blocking: the FIFO is opened non-blocking, so a
/// program that never opens it (it replaced the FIFO instead) leaves this thread free.
fn drain_fifo(
    path: PathBuf,
    done: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> std::thread::JoinHandle<Vec<u8>> {
    use std::io::Read;
    use std::os::unix::fs::OpenOptionsExt;
    let mut f = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(&path)
        .unwrap();
    std::thread::spawn(move || {
        let mut out = Vec::new();
        let mut buf = [0u8; 65536];
        loop {
            match f.read(&mut buf) {
                Ok(0) if done.load(std::sync::atomic::Ordering::SeqCst) => return out,
                Ok(n) => out.extend_from_slice(&buf[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
                Err(e) => panic!("reading the FIFO: {e}"),
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
    })
}

#[test]
fn a_fifo_output_is_written_through_not_replaced() {
    use std::os::unix::fs::FileTypeExt;
    let dir = scratch(true);
    let d = dir.path();
    let fifo = d.join("pipe.csv");
    let made = Command::new("mkfifo").arg(&fifo).status().unwrap();
    assert!(made.success(), "mkfifo failed");
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let reader = drain_fifo(fifo.clone(), done.clone());
    let o = softsub(
        d,
        &[
            "surface", "tinySim", "--frames", "0..1", "--out", "s", "--csv", "pipe.csv", "-q",
        ],
    );
    done.store(true, std::sync::atomic::Ordering::SeqCst);
    let got = reader.join().unwrap();
    let kind = std::fs::symlink_metadata(&fifo).unwrap().file_type();
    assert!(kind.is_fifo(), "the FIFO was replaced by a {kind:?}");
    ok(o);
    let got = String::from_utf8_lossy(&got);
    assert!(
        got.starts_with("frame,fluid,volume"),
        "read from the FIFO: {got:?}"
    );
}

// ---- memory-check-ignores-limits ----

/// 3 375 000 particles: a world that builds in well under 0.7 GB but whose run (about
/// 0.66 GB at its peak, 0.55 GB at its start) does not fit in what a 0.7 GB address
/// space leaves.
const BIG: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<Scene Name="big" FramesPerSecond="24" Frames="2" Substeps="8">
  <Environment Width="1000" Height="1000" Depth="1000"/>
  <Fluid Name="goo"><Box Min="0 1 0" Max="149 150 149" Spacing="1"/></Fluid>
</Scene>
"#;

#[test]
fn check_and_run_refuse_what_the_address_space_limit_cannot_hold() {
    if !has("prlimit") {
        skip_unless_ci(
            "the RLIMIT_AS test",
            "prlimit (util-linux) is not installed",
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("big.scene"), BIG).unwrap();
    for cmd in [
        &["check", "big.scene", "--backend", "cpu"][..],
        &["run", "big.scene", "--backend", "cpu"][..],
    ] {
        let mut args = vec!["--as=700000000", "--", env!("CARGO_BIN_EXE_softsub")];
        args.extend_from_slice(cmd);
        let o = Command::new("prlimit")
            .current_dir(d)
            .args(&args)
            .output()
            .unwrap();
        refused(&o, &["RLIMIT_AS", "3375000 particles", "more than the"]);
        assert!(!d.join("bigSim").exists(), "a refused run wrote its folder");
    }
}

/// `check`'s output sizes above 100 000 particles come from two samples of frame 0
/// (no copy of the whole frame): they still match what a run writes (the `.pdc`
/// exactly, the text `.sim` within 2 %).
#[test]
fn check_sizes_a_large_frame_from_samples_that_match_the_files() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // 51³ = 132 651 particles.
    std::fs::write(
        d.join("mid.scene"),
        BIG.replace(r#"Name="big""#, r#"Name="mid""#)
            .replace("149 150 149", "50 51 50"),
    )
    .unwrap();
    let o = ok(softsub(d, &["check", "mid.scene", "--backend", "cpu"]));
    let report = String::from_utf8_lossy(&o.stdout).into_owned();
    let said = |key: &str| -> f64 {
        let line = report.lines().find(|l| l.contains("output (")).unwrap();
        let rest = &line[line.find(key).unwrap() + key.len()..];
        rest.split_whitespace()
            .next()
            .unwrap()
            .parse::<f64>()
            .unwrap()
            * 1e6
    };
    ok(softsub(
        d,
        &[
            "run",
            "mid.scene",
            "--backend",
            "cpu",
            "--frames",
            "0",
            "-q",
        ],
    ));
    let size = |p: &str| std::fs::metadata(d.join(p)).unwrap().len() as f64;
    let pdc = std::fs::read_dir(d.join("midSim/pdc"))
        .unwrap()
        .map(|e| e.unwrap().metadata().unwrap().len() as f64)
        .sum::<f64>();
    // check prints MB with 2 decimals: 5 kB of rounding.
    assert!((said("pdc ") - pdc).abs() <= 5e3, "pdc {pdc}: {report}");
    let sim = size("midSim/mid.0000.sim");
    assert!(
        (said("sim ") - sim).abs() <= 0.02 * sim + 5e3,
        "sim {sim}: {report}"
    );
}

// ---- render-sheet-memory-abort ----

#[test]
fn a_contact_sheet_beyond_the_memory_is_refused_before_anything_is_drawn() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Four million frames: a sheet of 2000 × 2000 thumbnails, terabytes.
    std::fs::write(
        d.join("long.scene"),
        TINY.replace(r#"Frames="5""#, r#"Frames="4000000""#),
    )
    .unwrap();
    let o = softsub_within(
        d,
        &[
            "render",
            "long.scene",
            "--backend",
            "cpu",
            "--out",
            "r",
            "--sheet",
            "sheet.png",
        ],
        60,
    );
    refused(
        &o,
        &["--sheet", "4000001 frames", "GB of memory", "--every"],
    );
    assert!(!d.join("r").exists() && !d.join("sheet.png").exists());
}

// ---- view-size-16384-panic, view-display-message ----

#[test]
fn a_window_larger_than_the_device_draws_is_refused_naming_its_maximum() {
    let Ok(ctx) = softsub::render::renderer::open_device() else {
        skip_unless_ci("the window size test", "no GPU adapter is usable");
        return;
    };
    let max = ctx.limits.max_texture_dimension_2d;
    let e = softsub::render::viewer::check_window_size((max + 1, 16)).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("too large for this device") && msg.contains(&format!("max {max}x{max}")),
        "{msg}"
    );
    softsub::render::viewer::check_window_size((64, 36)).unwrap();
}

#[test]
fn view_16384_squared_under_a_4_gb_cap_is_refused_not_a_panic() {
    if !has("xvfb-run") || !has("prlimit") {
        skip_unless_ci(
            "the large window test",
            "xvfb-run or prlimit is not installed",
        );
        return;
    }
    let Ok(ctx) = softsub::render::renderer::open_device() else {
        skip_unless_ci("the large window test", "no GPU adapter is usable");
        return;
    };
    // The memory rule is for adapters whose device memory is host memory (lavapipe);
    // a hardware adapter is held to its texture limit (the test above).
    if ctx.info.device_type != wgpu::DeviceType::Cpu {
        eprintln!("the adapter is not a CPU one: its window memory is not checked");
        return;
    }
    let dir = scratch(false);
    let view = |size: &str, cap: Option<&str>| {
        let mut c = Command::new("xvfb-run");
        c.current_dir(dir.path())
            .args(["-a", "-s", "-screen 0 1280x1024x24"]);
        if let Some(cap) = cap {
            c.args(["prlimit", cap, "--"]);
        }
        c.arg(env!("CARGO_BIN_EXE_softsub"))
            .args([
                "view",
                "tiny.scene",
                "--backend",
                "cpu",
                "--exit-after",
                "2",
            ])
            .args(["--size", size])
            .env_remove("WAYLAND_DISPLAY")
            .output()
            .unwrap()
    };
    // The reproducer: it panicked in wgpu after an out-of-memory.
    let o = view("16384x16384", Some("--as=4000000000"));
    refused(&o, &["--size 16384x16384", "too large for this device"]);
    // A 4× MSAA target the device allocates, but windows' memory beyond what the cap
    // leaves.
    let o = view("11000x11000", Some("--as=4000000000"));
    refused(
        &o,
        &[
            "--size 11000x11000",
            "too large for this device",
            "RLIMIT_AS",
        ],
    );
    // Without the cap: a 4× MSAA target beyond what the device allocates at once (it
    // flooded GPU errors and exited 0).
    let o = view("12000x12000", None);
    refused(&o, &["--size 12000x12000", "too large for this device"]);
}

#[test]
fn render_16384_squared_is_refused_before_anything_is_created() {
    if !has("prlimit") {
        skip_unless_ci(
            "the large image test",
            "prlimit (util-linux) is not installed",
        );
        return;
    }
    let Ok(ctx) = softsub::render::renderer::open_device() else {
        skip_unless_ci("the large image test", "no GPU adapter is usable");
        return;
    };
    // A hardware adapter draws this size in its own memory (its limits are the
    // texture test above); lavapipe cannot allocate its 4× MSAA target.
    if ctx.info.device_type != wgpu::DeviceType::Cpu {
        eprintln!("the adapter is not a CPU one: a 16384x16384 image fits it");
        return;
    }
    let dir = scratch(true);
    let d = dir.path();
    // Beyond what lavapipe allocates at once and what the 4 GB cap leaves. It logged
    // GPU out-of-memory and validation errors before failing.
    let o = Command::new("prlimit")
        .current_dir(d)
        .args(["--as=4000000000", "--"])
        .arg(env!("CARGO_BIN_EXE_softsub"))
        .args([
            "render",
            "tinySim",
            "--size",
            "16384x16384",
            "--frames",
            "0",
            "--out",
            "r",
        ])
        .output()
        .unwrap();
    refused(&o, &["--size 16384x16384", "too large for this device"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("Validation Error"), "{err}");
    assert!(!d.join("r").exists());
}

#[test]
fn a_display_with_no_x_server_is_named_not_called_unset() {
    // A display number no X server listens on.
    let n = (42..100)
        .find(|n| !Path::new(&format!("/tmp/.X11-unix/X{n}")).exists())
        .unwrap();
    let dir = scratch(false);
    let o = Command::new(env!("CARGO_BIN_EXE_softsub"))
        .current_dir(dir.path())
        .args([
            "view",
            "tiny.scene",
            "--backend",
            "cpu",
            "--exit-after",
            "2",
        ])
        .env("DISPLAY", format!(":{n}"))
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    refused(&o, &[&format!("cannot connect to X display :{n}")]);
    assert!(!String::from_utf8_lossy(&o.stderr).contains("DISPLAY is not set"));
}

// ---- check-accepts-surface-run-refuses ----

#[test]
fn check_refuses_the_surface_run_refuses() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("surf.scene"),
        TINY.replace(r#"<Box Min"#, r#"<Surface CellSize="1e-5"/><Box Min"#),
    )
    .unwrap();
    for cmd in ["check", "run"] {
        let o = softsub(
            d,
            &[
                cmd,
                "surf.scene",
                "--backend",
                "cpu",
                "--format",
                "sim,surface",
            ],
        );
        refused(
            &o,
            &[
                "CellSize 0.00001 would need about",
                "use a larger cell size",
            ],
        );
    }
    assert!(!d.join("tinySim").exists());
}

#[test]
fn substeps_0_is_refused_by_every_command() {
    let dir = scratch(true);
    for args in [
        &["run", "tiny.scene", "--substeps", "0"][..],
        &["check", "tiny.scene", "--substeps", "0"][..],
        &["render", "tiny.scene", "--substeps", "0"][..],
        &["view", "tiny.scene", "--substeps", "0"][..],
        &["tradeoff", "tiny.scene", "--substeps", "1,0,4"][..],
        &["tradeoff", "tiny.scene", "--reference-substeps", "0"][..],
    ] {
        let o = softsub(dir.path(), args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("must be at least 1"), "{args:?}: {err}");
    }
}

// ---- misc-messages ----

#[test]
fn render_size_and_every_say_what_is_wrong() {
    let dir = scratch(true);
    let d = dir.path();
    let o = softsub(d, &["render", "tinySim", "--size", "4294967296x10"]);
    refused(
        &o,
        &["width 4294967296 is too large", "at most 16384 pixels"],
    );
    let o = softsub(d, &["render", "tinySim", "--size", "10x0"]);
    refused(&o, &["height must be at least 1 pixel"]);
    for every in ["--every=-1", "--every=0"] {
        let o = softsub(d, &["render", "tinySim", every]);
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains("a count from 1 up") || err.contains("must be at least 1"),
            "{every}: {err}"
        );
        assert!(!err.contains("0..=4294967295"), "{err}");
    }
    assert!(!d.join("tinyRender").exists());
}

#[test]
fn a_cell_larger_than_the_blob_radius_is_refused() {
    let dir = scratch(true);
    let d = dir.path();
    let o = softsub(
        d,
        &["surface", "tinySim", "--cell-size", "1e30", "--out", "s"],
    );
    refused(
        &o,
        &[
            "CellSize 1000000000000000000000000000000",
            "blob Radius 1.5",
            "at most the Radius",
        ],
    );
    assert!(!d.join("s").exists(), "a refused surface wrote its folder");
}

#[test]
fn coincident_particles_still_have_a_target_volume() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let points = "0 1 0  ".repeat(50);
    std::fs::write(
        d.join("coinc.scene"),
        format!(
            r#"<?xml version="1.0" encoding="UTF-8"?>
<Scene Name="coinc" FramesPerSecond="24" Frames="2" Substeps="4">
  <Environment Width="10" Height="10" Depth="10"/>
  <Fluid Name="goo" ParticleSize="1" NumberOfParticles="50"><Particles>{points}</Particles></Fluid>
</Scene>
"#
        ),
    )
    .unwrap();
    ok(softsub(
        d,
        &["run", "coinc.scene", "--backend", "cpu", "-q"],
    ));
    let o = ok(softsub(d, &["surface", "coincSim", "--csv", "c.csv"]));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(!out.contains("volume n/a"), "{out}");
    let csv = std::fs::read_to_string(d.join("c.csv")).unwrap();
    let first = csv.lines().nth(1).unwrap();
    let target: f64 = first.rsplit(',').next().unwrap().parse().unwrap();
    // 50 particles of ParticleSize 1: the lattice spacing falls back to it.
    assert_eq!(target, 50.0, "{csv}");
}

const CUBE: &str = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n\
f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n";

#[test]
fn an_obj_vertex_beyond_f32_is_refused_with_file_line_and_value() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("big.obj"), CUBE.replace("v 1 1 1\n", "v 1 1e39 1\n")).unwrap();
    let o = softsub(d, &["voxelize", "big.obj", "--spacing", "0.5"]);
    refused(&o, &["big.obj", "line 7", "`1e39`", "out of range"]);
    std::fs::write(d.join("inf.obj"), CUBE.replace("v 0 1 1\n", "v 0 inf 1\n")).unwrap();
    let o = softsub(d, &["voxelize", "inf.obj", "--spacing", "0.5"]);
    refused(&o, &["inf.obj", "line 8", "`inf`", "not finite"]);
}

/// Issue 24, item 6: every tick is checked. Frame 2000 at 1e-9 frames per second is
/// tick 1.2e16, past 2^53, where neighbouring frames' ticks (their `.pdc` names) would
/// round to one number: `check` and `run` refuse before anything is written, and a run
/// without `.pdc` files is not refused for it.
#[test]
fn a_pdc_tick_beyond_exact_integers_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let scene = TINY.replace(
        r#"FramesPerSecond="24" Frames="5""#,
        r#"FramesPerSecond="1e-9" Frames="2000""#,
    );
    std::fs::write(dir.path().join("tiny.scene"), scene).unwrap();
    for args in [
        &["check", "tiny.scene"][..],
        &["run", "tiny.scene", "--backend", "cpu"][..],
    ] {
        let o = softsub(dir.path(), args);
        refused(&o, &["frame 2000", "2^53", "FramesPerSecond"]);
    }
    assert!(!dir.path().join("tinySim").exists(), "a refused run wrote");
    let o = softsub(
        dir.path(),
        &[
            "run",
            "tiny.scene",
            "--backend",
            "cpu",
            "--format",
            "sim",
            "--frames",
            "1",
            "-q",
        ],
    );
    assert!(!text(&o).contains("2^53"), "{}", text(&o));
}
