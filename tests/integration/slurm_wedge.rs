//! `softsub wedge --slurm` against a real one-node Slurm (Debian's `slurm-wlm` and
//! `munge`, started by `tests/slurm/cluster.sh`): four variants run to the end through a
//! job array, one of them preempted (`scontrol requeue`) mid-run; it resumes from its
//! checkpoint and ends byte-identical to a run that was never interrupted. Then every
//! step `submit.sh` queued after the simulations (render, surface, export) runs to the
//! end and each variant's pictures, meshes and USD stage are there.
//!
//! The render step needs a GPU adapter (lavapipe is enough): without one, outside CI,
//! its job is cancelled and its files not checked (with a message).
//!
//! Skips with a message when Slurm is not installed; fails under `CI` (`.ci/run`
//! installs it).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

const CLUSTER_DIR: &str = "/tmp/softsub-slurm-test";

/// Frames every variant runs (enough that variant 0 is still running when it is
/// preempted at frame 10).
const FRAMES: &str = "60";

fn have_slurm() -> bool {
    let ok = ["sbatch", "slurmctld", "slurmd", "munged", "scontrol"]
        .iter()
        .all(|b| {
            Command::new("sh")
                .args(["-c", &format!("command -v {b} || test -x /usr/sbin/{b}")])
                .output()
                .is_ok_and(|o| o.status.success())
        });
    if !ok {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI is set but Slurm is not installed (.ci/run installs slurm-wlm and munge)"
        );
        eprintln!(
            "skipping the Slurm test: slurm-wlm/munge not installed (apt install slurm-wlm munge)"
        );
    }
    ok
}

fn conf() -> PathBuf {
    Path::new(CLUSTER_DIR).join("slurm.conf")
}

fn sh(cmd: &str) -> (bool, String) {
    let o = Command::new("bash")
        .args(["-c", cmd])
        .env("SLURM_CONF", conf())
        .output()
        .unwrap();
    (
        o.status.success(),
        format!(
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        ),
    )
}

/// Every `JobState` of a job (one a task once an array's tasks have started).
fn states(job: &str) -> Vec<String> {
    let (_, out) = sh(&format!("scontrol show job {job}"));
    out.split_whitespace()
        .filter_map(|w| w.strip_prefix("JobState="))
        .map(str::to_string)
        .collect()
}

fn job_field(job: &str, field: &str) -> String {
    let (_, out) = sh(&format!("scontrol show job {job}"));
    out.split_whitespace()
        .find_map(|w| w.strip_prefix(&format!("{field}=")))
        .unwrap_or("")
        .to_string()
}

/// The run's own files under `dir` (frames, caches, state; the steps after it add
/// surface/, usd/ and the stage meanwhile), sorted, with their bytes.
fn tree(dir: &Path) -> Vec<(String, Vec<u8>)> {
    fn walk(root: &Path, dir: &Path, out: &mut Vec<(String, Vec<u8>)>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            let rel = p.strip_prefix(root).unwrap().to_string_lossy().into_owned();
            if p.is_dir() {
                if rel == "pdc" {
                    walk(root, &p, out);
                }
            } else if rel.ends_with(".sim") || rel.ends_with(".pdc") || rel == "softsub.state" {
                out.push((rel, std::fs::read(&p).unwrap()));
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

#[test]
fn a_wedge_runs_through_slurm_with_a_preempted_job_that_resumes() {
    if !have_slurm() {
        return;
    }
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/slurm/cluster.sh");
    let (ok, out) = sh(&format!("bash {script} up {CLUSTER_DIR}"));
    assert!(ok, "starting Slurm: {out}");

    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("quick.scene");
    std::fs::copy(
        concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/quick.scene"),
        &scene,
    )
    .unwrap();
    let wedge = dir.path().join("wedge");
    let o = Command::new(env!("CARGO_BIN_EXE_softsub"))
        .args(["wedge"])
        .arg(&scene)
        .args([
            "--set",
            "Fluid[honey]/@Viscosity=0.4,0.8",
            "--set",
            "Fluid[oil]/@Viscosity=0.1,0.3",
            "--frames",
            FRAMES,
            "--frames-per-task",
            "25",
            "--slurm",
            "--out",
        ])
        .arg(&wedge)
        .args(["--", "--backend", "cpu", "--substeps", "48", "-q"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(wedge.join("manifest.json")).unwrap()).unwrap();
    let jobs = manifest["jobs"].as_array().unwrap();
    assert_eq!(jobs.len(), 4);
    let submit = wedge.join("slurm/submit.sh");
    let (ok, out) = sh(&submit.to_string_lossy());
    assert!(ok, "submit: {out}");
    let id = |step: &str| {
        out.lines()
            .find_map(|l| l.strip_prefix(&format!("{step} ")))
            .unwrap_or_else(|| panic!("no {step} job id in {out}"))
            .trim()
            .to_string()
    };
    let sim = id("simulate");
    let steps: Vec<(&str, String)> = ["render", "surface", "export"]
        .into_iter()
        .map(|s| (s, id(s)))
        .collect();
    let render = match softsub::render::renderer::open_device() {
        Ok(_) => true,
        Err(e) => {
            assert!(
                std::env::var_os("CI").is_none(),
                "CI is set, so the render step must not be skipped: {e}"
            );
            eprintln!("skipping the render step: no GPU adapter ({e})");
            let _ = sh(&format!("scancel {}", steps[0].1));
            false
        }
    };

    // Preempt variant 0 once it has written frame 10: requeue it and let it start again
    // at once (a requeued job otherwise waits 120 s).
    let out0 = PathBuf::from(jobs[0]["out"].as_str().unwrap());
    let start = Instant::now();
    while !out0.join("quick.0010.sim").exists() {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "variant 0 never reached frame 10: {}",
            sh(&format!("scontrol show job {sim}")).1
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let task0 = format!("{sim}_0");
    let (ok, out) = sh(&format!("scontrol requeue {task0}"));
    assert!(ok, "requeue: {out}");
    let start = Instant::now();
    loop {
        let state = job_field(&task0, "JobState");
        if state == "PENDING" {
            let _ = sh(&format!("scontrol update JobId={task0} StartTime=now"));
        }
        if job_field(&task0, "Restarts") != "0" && state != "REQUEUED" {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "requeue: {state}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    // Everything to the end.
    let start = Instant::now();
    loop {
        let states: Vec<String> = (0..4)
            .map(|k| job_field(&format!("{sim}_{k}"), "JobState"))
            .collect();
        if states.iter().all(|s| s == "COMPLETED") {
            break;
        }
        if states.iter().any(|s| s == "PENDING") {
            let _ = sh(&format!("scontrol update JobId={task0} StartTime=now"));
        }
        assert!(
            !states.iter().any(|s| s == "FAILED" || s == "CANCELLED"),
            "{states:?}: {}",
            sh(&format!("cat {}/slurm/logs/*", wedge.display())).1
        );
        assert!(start.elapsed() < Duration::from_secs(300), "{states:?}");
        std::thread::sleep(Duration::from_millis(200));
    }
    assert_eq!(job_field(&task0, "Restarts"), "1");
    for k in 0..4 {
        assert_eq!(job_field(&format!("{sim}_{k}"), "ExitCode"), "0:0");
    }
    let (_, logs) = sh(&format!("cat {}/slurm/logs/*sim-*_0.out", wedge.display()));
    assert!(logs.contains("SIGTERM: stopped after frame"), "{logs}");
    assert!(logs.contains("--resume"), "{logs}");

    // Variant 0, preempted and resumed, equals an uninterrupted run of its scene.
    let again = dir.path().join("again");
    let o = Command::new(env!("CARGO_BIN_EXE_softsub"))
        .arg("run")
        .arg(jobs[0]["scene"].as_str().unwrap())
        .args([
            "--frames",
            FRAMES,
            "--backend",
            "cpu",
            "--substeps",
            "48",
            "-q",
            "--out",
        ])
        .arg(&again)
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (a, b) = (tree(&out0), tree(&again));
    assert_eq!(
        a.iter().map(|x| &x.0).collect::<Vec<_>>(),
        b.iter().map(|x| &x.0).collect::<Vec<_>>()
    );
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert!(x == y, "{name} differs after the preemption");
    }
    for j in jobs {
        let out = Path::new(j["out"].as_str().unwrap());
        assert!(out.join("quick.0060.sim").exists(), "{}", out.display());
    }

    // The steps after the simulations: 4 variants × 3 frame ranges (render, surface),
    // one export a variant.
    let start = Instant::now();
    for (step, job) in &steps {
        if *step == "render" && !render {
            continue;
        }
        let tasks = if *step == "export" { 4 } else { 12 };
        loop {
            let s = states(job);
            if s.len() == tasks && s.iter().all(|x| x == "COMPLETED") {
                break;
            }
            assert!(
                !s.iter()
                    .any(|x| x == "FAILED" || x == "CANCELLED" || x == "TIMEOUT"),
                "{step}: {s:?}: {}",
                sh(&format!("cat {}/slurm/logs/*-{step}-*", wedge.display())).1
            );
            assert!(start.elapsed() < Duration::from_secs(600), "{step}: {s:?}");
            std::thread::sleep(Duration::from_millis(500));
        }
    }
    for j in jobs {
        let name = j["name"].as_str().unwrap();
        let out = Path::new(j["out"].as_str().unwrap());
        for n in [0, 24, 25, 60] {
            for fluid in ["honey", "oil"] {
                let obj = out.join(format!("surface/{fluid}.{n:04}.obj"));
                assert!(obj.is_file(), "{}", obj.display());
            }
            let clip = out.join(format!("usd/quick.{n:04}.usda"));
            assert!(clip.is_file(), "{}", clip.display());
            if render {
                let png = wedge.join(format!("renders/{name}/quick.{n:04}.png"));
                assert!(png.is_file(), "{}", png.display());
            }
        }
        let stage = std::fs::read_to_string(out.join("quick.usd")).unwrap();
        assert!(stage.contains("endTimeCode = 60"), "{stage}");
    }
}
