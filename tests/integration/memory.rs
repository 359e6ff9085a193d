//! `softsub check`'s memory figure against a real run's peak (issue 14).
//!
//! Each test writes a lattice scene, asks `softsub check` for its CPU peak estimate,
//! then runs `softsub run --backend cpu` (recording `.sim` + `.pdc`) as a child and
//! polls its `VmHWM` (peak resident set) in `/proc/<pid>/status` until it exits. The
//! estimate must be within 15 % of the measured peak, and the measured peak less the
//! fixed part `check` states within 200 bytes a particle. Linux only (`/proc`; skipped elsewhere, failing
//! under `CI`).

use crate::common;

use std::path::Path;
use std::process::Command;
use std::time::Duration;

/// A `(side + 1)³` lattice block (spacing 1, a little jitter) in a container twice its
/// size: `side = 46` gives 103 823 particles, `side = 100` 1 030 301.
fn lattice_scene(dir: &Path, side: u32) -> std::path::PathBuf {
    let h = side / 2;
    let text = format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<Scene Name="lattice{side}" FramesPerSecond="24" Frames="2" Substeps="8">
  <Environment Width="{w}" Height="{w}" Depth="{w}" NormalAttenuation="0.3" TangentAttenuation="0.95"/>
  <Fluid Name="water" InteractionDistance="1.5" Amplitude="1" FiniteDistance="1"
         MinimumForce="-0.5" MaximumForce="20" Viscosity="0.2" ParticleSize="1" Colour="0.3 0.5 1">
    <Box Min="-{h} 0.5 -{h}" Max="{h} {side}.5 {h}" Spacing="1" Jitter="0.1" Seed="4"/>
  </Fluid>
</Scene>
"#,
        w = side * 2
    );
    let path = dir.join(format!("lattice{side}.scene"));
    std::fs::write(&path, text).unwrap();
    path
}

/// `softsub check SCENE`'s report.
fn check_report(scene: &Path) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_softsub"))
        .arg("check")
        .arg(scene)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The number (MB, as printed) after `key` in the report's line containing `line_key`.
fn mb_after(report: &str, line_key: &str, key: &str) -> f64 {
    let line = report
        .lines()
        .find(|l| l.contains(line_key))
        .unwrap_or_else(|| panic!("no `{line_key}` line in: {report}"));
    let rest = &line[line
        .find(key)
        .unwrap_or_else(|| panic!("no `{key}` in `{line}`"))
        + key.len()..];
    rest.split_whitespace()
        .next()
        .and_then(|w| w.parse::<f64>().ok())
        .unwrap_or_else(|| panic!("no figure after `{key}` in `{line}`"))
        * 1e6
}

/// `check`'s figure for `backend` (`CPU` or `GPU`): (total bytes, particles).
fn check_estimate(scene: &Path, backend: &str) -> (f64, f64) {
    let out = check_report(scene);
    let line = out
        .lines()
        .find(|l| l.contains(&format!("peak on the {backend}")))
        .unwrap_or_else(|| panic!("no {backend} memory line in: {out}"));
    let mb: f64 = line
        .split_whitespace()
        .nth(2)
        .and_then(|w| w.parse().ok())
        .unwrap_or_else(|| panic!("no figure in `{line}`"));
    let particles: f64 = out
        .lines()
        .find(|l| l.contains("particles in all"))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|w| w.parse().ok())
        .unwrap_or_else(|| panic!("no particle count in: {out}"));
    (mb * 1e6, particles)
}

fn vm_hwm(pid: u32) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = text.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Runs the scene (`backend` `cpu` or `gpu`, recording) and returns its peak resident
/// bytes.
fn measured_peak(scene: &Path, out: &Path, backend: &str) -> u64 {
    let mut child = Command::new(env!("CARGO_BIN_EXE_softsub"))
        .args(["run", "--backend", backend, "--frames", "2", "-q", "--out"])
        .arg(out)
        .arg(scene)
        .spawn()
        .unwrap();
    let mut peak = 0;
    loop {
        // VmHWM is the high-water mark: the last reading before exit is the peak.
        if let Some(h) = vm_hwm(child.id()) {
            peak = peak.max(h);
        }
        if let Some(status) = child.try_wait().unwrap() {
            assert!(status.success(), "run failed: {status}");
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    peak
}

fn compare(side: u32, backend: &str) {
    if !Path::new("/proc/self/status").exists() {
        assert!(std::env::var_os("CI").is_none(), "CI needs /proc");
        eprintln!("SKIP: no /proc/<pid>/status on this system");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let scene = lattice_scene(dir.path(), side);
    let (estimate, particles) = check_estimate(&scene, &backend.to_uppercase());
    let peak = measured_peak(&scene, &dir.path().join("out"), backend) as f64;
    let ratio = estimate / peak;
    eprintln!(
        "{backend}, {particles} particles: check says {:.1} MB, measured VmHWM {:.1} MB ({:.0} B/particle), ratio {ratio:.3}",
        estimate / 1e6,
        peak / 1e6,
        peak / particles
    );
    assert!(
        (0.85..=1.15).contains(&ratio),
        "check's {estimate} bytes is not within 15 % of the measured peak {peak}"
    );
    // The issue's bound is for large runs (1 M and 4 M particles), where the fixed part
    // is small beside the particles' share.
    if backend != "cpu" || particles < 1e6 {
        return;
    }
    // The fixed part `check` states: the grid's buckets and tables
    // (`World::fixed_bytes`, set by the container's size, not the particle count) and
    // the runtime's 8 MiB.
    let report = check_report(&scene);
    let fixed = mb_after(&report, "peak on the CPU", "per particle + ");
    assert!(
        fixed < 0.2 * peak,
        "the fixed part {fixed} is most of the peak {peak}: the test measures nothing"
    );
    let per = (peak - fixed) / particles;
    eprintln!("  peak less the fixed part: {per:.0} B/particle");
    assert!(
        per <= 200.0,
        "peak {peak} bytes less {fixed} fixed is {per:.0} B/particle, over 200"
    );
}

#[test]
fn check_matches_peak_at_100k() {
    compare(46, "cpu");
}

/// On lavapipe device memory is host memory: `check`'s GPU figure (buffer plan + host
/// side + driver) against the run's peak. About 5 s on lavapipe.
#[test]
fn check_matches_gpu_peak_at_100k() {
    if common::gpu_or_skip("the GPU memory comparison").is_none() {
        return;
    }
    compare(46, "gpu");
}

/// lavapipe at 1 030 301 particles (its 128 MiB binding limit allows up to about 3.7 M:
/// the snapshot staging buffer is 36 bytes a particle). About 20 s.
#[test]
fn check_matches_gpu_peak_at_1m() {
    if common::gpu_or_skip("the GPU memory comparison at 1 M particles").is_none() {
        return;
    }
    compare(100, "gpu");
}

/// The largest lattice lavapipe's 128 MiB binding limit takes in this family,
/// 3 442 951 particles (the snapshot staging buffer, 36 B/particle, is 124 MB; the list
/// gets 8 slots and most particles walk their cells). About 100 s.
#[test]
fn check_matches_gpu_peak_at_the_largest_lavapipe_count() {
    if common::gpu_or_skip("the GPU memory comparison at 3.4 M particles").is_none() {
        return;
    }
    compare(150, "gpu");
}

/// About 20 s on the 2-core development container.
#[test]
fn check_matches_peak_at_1m() {
    compare(100, "cpu");
}

/// 4 044 960 particles, about 1 GB and a minute on the 2-core development container.
#[test]
fn check_matches_peak_at_4m() {
    compare(159, "cpu");
}

/// `check`'s output figures against what a run writes: the `.sim` + `.pdc` files of a
/// frame (the `.pdc` exact, the text `.sim` within 2 %) and the run state file.
#[test]
fn check_gives_the_output_size_a_frame_and_the_run_state() {
    let dir = tempfile::tempdir().unwrap();
    let scene = lattice_scene(dir.path(), 20);
    let report = check_report(&scene);
    let sim = mb_after(&report, "output (", "sim ");
    let pdc = mb_after(&report, "output (", "pdc ");
    let state = mb_after(&report, "run state", ": ");
    let out = dir.path().join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_softsub"))
        .args(["run", "--backend", "cpu", "--frames", "1", "-q", "--out"])
        .arg(&out)
        .arg(&scene)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let size = |p: std::path::PathBuf| {
        std::fs::metadata(&p)
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
            .len() as f64
    };
    let sim_file = size(out.join("lattice20.0001.sim"));
    let pdc_file = size(out.join("pdc").join("water.250.pdc"));
    let state_file = size(out.join("softsub.state"));
    let near = |what: &str, said: f64, found: f64, tol: f64| {
        // `check` prints MB with 2 decimals: 5 kB of rounding.
        assert!(
            (said - found).abs() <= tol * found + 5e3,
            "{what}: check says {said} bytes, the run wrote {found}\n{report}"
        );
    };
    near("sim", sim, sim_file, 0.02);
    near("pdc", pdc, pdc_file, 0.0);
    near("run state", state, state_file, 0.01);
}

/// `check`'s run state figure for a pouring run is the state at the run's peak: the
/// live particles at the peak and every birth's record, on each backend (the GPU saves
/// the same pouring state as the CPU beside its own arrays). A nozzle pours 20,000
/// particles a second (room for all: a wide disc, fast births, no gravity) up to
/// `MaxParticles` 4,000, reached in frame 5 of 6; the state file the run writes after its last frame
/// must match what `check` says (within 1 % and the 2-decimal rounding), where frame
/// 0's count (none) would give 0.
#[test]
fn check_gives_a_pouring_run_s_state_at_its_peak() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("nozzle.scene");
    std::fs::write(
        &scene,
        r#"<Scene Name="nozzle" FramesPerSecond="24" Frames="6" Substeps="8">
  <Environment Width="4000" Height="4000" Depth="4000" Gravity="0 0 0"/>
  <Fluid Name="f" MaxParticles="4000">
    <Emitter Shape="Disc" Position="0 0 0" Radius="60" Direction="0 1 0" Speed="200"
             Rate="20000" Seed="5" Start="0" End="1"/>
  </Fluid>
</Scene>"#,
    )
    .unwrap();
    let report = check_report(&scene);
    let line = report
        .lines()
        .find(|l| l.contains("run state"))
        .unwrap_or_else(|| panic!("no run state line in: {report}"));
    let gpu = common::gpu_or_skip("the GPU run state's size against check").is_some();
    for backend in ["cpu", "gpu"] {
        if backend == "gpu" && !gpu {
            continue;
        }
        // `<figure> MB (--backend <backend>`.
        let tag = format!(" MB (--backend {backend}");
        let at = line
            .find(&tag)
            .unwrap_or_else(|| panic!("no `{tag}` in `{line}`"));
        let state: f64 = line[..at]
            .rsplit(' ')
            .next()
            .and_then(|w| w.parse().ok())
            .unwrap_or_else(|| panic!("no figure before `{tag}` in `{line}`"));
        let state = state * 1e6;
        let out = dir.path().join(format!("out-{backend}"));
        let o = Command::new(env!("CARGO_BIN_EXE_softsub"))
            .args(["run", "--backend", backend, "-q", "--out"])
            .arg(&out)
            .arg(&scene)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let found = std::fs::metadata(out.join("softsub.state")).unwrap().len() as f64;
        assert!(
            found > 1.5e5 && (state - found).abs() <= 0.01 * found + 5e3,
            "--backend {backend}: check says {state} bytes of run state, the run wrote {found}\n{report}"
        );
    }
}

/// A slow disk: the writer thread waits 150 ms per frame, the queue holds 1 frame. The
/// producer (the run loop's place) must be held back: submit `i` cannot return before
/// the writer has taken frame `i - 1`, i.e. before `(i - 1 - queue) × 150 ms`, so at
/// most `queue + 2` frames are ever alive (queued, being written, being handed over).
#[test]
fn slow_writer_holds_the_producer_back() {
    use softsub::output::{FluidFrame, FrameRecord, FrameWriter, OutputFormats, OutputLayout};
    use std::time::Instant;
    let dir = tempfile::tempdir().unwrap();
    let layout = OutputLayout::new(
        &dir.path().join("slow.scene"),
        "slow",
        24.0,
        Some(dir.path().join("out")),
        OutputFormats::default(),
    )
    .unwrap();
    let (queue, throttle) = (1usize, Duration::from_millis(150));
    let writer = FrameWriter::start_throttled(layout, queue, throttle).unwrap();
    let start = Instant::now();
    let mut returned = Vec::new();
    for n in 0..6u32 {
        let record = FrameRecord {
            number: n,
            time: n as f64 / 24.0,
            fluids: vec![FluidFrame {
                name: "water".into(),
                positions: vec![[n as f32, 0.0, 0.0]; 1000],
                velocities: vec![[0.0; 3]; 1000],
                first_id: 0,
                ids: Vec::new(),
            }],
            objects: Vec::new(),
        };
        writer.submit(record).unwrap();
        returned.push(start.elapsed());
    }
    let stats = writer.finish().unwrap();
    assert_eq!(stats.frames, 6);
    for (i, t) in returned.iter().enumerate() {
        let must_wait = i.saturating_sub(queue + 1) as u32;
        assert!(
            *t >= throttle * must_wait * 9 / 10,
            "submit {i} returned after {t:?}: the producer did not wait for the writer ({returned:?})"
        );
    }
}
