//! The CPU path against LAMMPS, and the shipped scenes' throughput, at every SIMD
//! level this machine runs (`cargo bench --bench cpu_vs_lammps`).
//!
//! 1. The shared bench's workload (`../shared/bench/README.md`): the 100 k resting
//!    lattice, `softsub run … --frames 25` minus `--frames 1` (the rate is
//!    particles × substeps × 24 / the difference), alternated with LAMMPS's `lmp` on
//!    the same lattice (`Loop time`), one thread against one process and two threads
//!    against two MPI ranks (`mpirun`, where installed), `ROUNDS` rounds.
//! 2. Every shipped scene, frames 1–25 (the same difference), `--no-record`, two
//!    threads, each right after a lattice run: the per-particle rate of the small
//!    scenes against the lattice's in the same phase of the machine.
//!
//! Prints markdown tables naming the CPU. Without LAMMPS (`apt-get install lammps`) or
//! the shared bench folder it says so and measures what it can.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

const ROUNDS: usize = 3;

/// Wall seconds of `cmd`, and what it printed.
fn timed(cmd: &mut Command) -> Option<(f64, String)> {
    let t = Instant::now();
    let out = cmd.output().ok()?;
    let secs = t.elapsed().as_secs_f64();
    if !out.status.success() {
        eprintln!(
            "failed: {cmd:?}: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
        return None;
    }
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    Some((secs, text))
}

/// `(particles, substeps a frame)` from a run's closing line
/// ("N particles, F frames × S substeps in …").
fn counts(text: &str) -> Option<(f64, f64)> {
    let line = text.lines().find(|l| l.contains(" substeps in "))?;
    let n = line.split_whitespace().next()?.parse().ok()?;
    let s = line
        .split('×')
        .nth(1)?
        .split_whitespace()
        .next()?
        .parse()
        .ok()?;
    Some((n, s))
}

/// Particle-substeps/s of `scene` at `level` on `threads` threads (frames 25 minus 1).
fn softsub(scene: &Path, level: &str, threads: usize) -> Option<f64> {
    let run = |frames: u32| {
        let out = std::env::temp_dir().join(format!("softsub-bench-{}", std::process::id()));
        timed(
            Command::new(env!("CARGO_BIN_EXE_softsub"))
                .args(["run", "--backend", "cpu", "--no-record", "--frames"])
                .arg(frames.to_string())
                .arg("--out")
                .arg(out)
                .arg(scene)
                .env("SOFTSUB_SIMD", level)
                .env("RAYON_NUM_THREADS", threads.to_string()),
        )
    };
    let (t1, _) = run(1)?;
    let (t25, text) = run(25)?;
    let (n, s) = counts(&text)?;
    Some(n * s * 24.0 / (t25 - t1).max(1e-9))
}

/// LAMMPS's atom-steps/s on the shared lattice, on `ranks` processes.
fn lammps(dir: &Path, ranks: usize) -> Option<f64> {
    let mut cmd = if ranks > 1 {
        let mut c = Command::new("mpirun");
        c.args(["--allow-run-as-root", "--oversubscribe", "-np"])
            .arg(ranks.to_string())
            .arg("lmp");
        c
    } else {
        Command::new("lmp")
    };
    cmd.arg("-in").arg(dir.join("lammps-lattice.in")).args([
        "-var",
        "nsteps",
        "200",
        "-var",
        "sig",
        "0.8908987181403393",
        "-var",
        "bw",
        "40",
        "-var",
        "bh",
        "80",
        "-var",
        "rx",
        "25",
        "-var",
        "ry",
        "40",
        "-var",
        "ox",
        "0.5",
        "-log",
        "none",
    ]);
    cmd.env("OMP_NUM_THREADS", "1");
    let (_, text) = timed(&mut cmd)?;
    let line = text.lines().find(|l| l.starts_with("Loop time of"))?;
    let secs: f64 = line.split_whitespace().nth(3)?.parse().ok()?;
    let atoms: f64 = line.split_whitespace().rev().nth(1)?.parse().ok()?;
    Some(atoms * 200.0 / secs)
}

fn have(program: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {program}")])
        .output()
        .is_ok_and(|o| o.status.success())
}

fn range(v: &[f64]) -> String {
    let lo = v.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = v.iter().cloned().fold(0.0, f64::max);
    format!("{:.2}–{:.2}", lo / 1e6, hi / 1e6)
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    // `cargo bench` passes --bench; a filter argument runs only the matching part.
    let filter: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let wanted = |part: &str| filter.is_empty() || filter.iter().any(|f| part.contains(f));
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let levels: Vec<&str> = softsub::simd::supported()
        .iter()
        .map(|l| l.name())
        .collect();
    println!(
        "CPU: {}; SIMD levels: {}",
        softsub::cli::info::cpu_name(),
        levels.join(", ")
    );
    let bench = root.join("../shared/bench");
    if wanted("lattice") {
        if !bench.join("lattice-100k.scene").is_file() {
            println!(
                "SKIP lattice: no shared bench folder at {}",
                bench.display()
            );
        } else {
            let lmp = have("lmp");
            let mpi = lmp && have("mpirun");
            if !lmp {
                println!("no LAMMPS (`lmp`; Debian's `lammps`): softsub alone");
            }
            println!("\n| threads | softsub level | softsub M/s | LAMMPS M/s | ratio (medians) |");
            println!("|---:|---|---:|---:|---:|");
            for threads in [1usize, 2] {
                for &level in &levels {
                    let (mut ours, mut theirs) = (Vec::new(), Vec::new());
                    for _ in 0..ROUNDS {
                        if lmp && (threads == 1 || mpi) {
                            theirs.extend(lammps(&bench, threads));
                        }
                        ours.extend(softsub(&bench.join("lattice-100k.scene"), level, threads));
                    }
                    if ours.is_empty() {
                        continue;
                    }
                    let (l, ratio) = if theirs.is_empty() {
                        ("—".to_string(), "—".to_string())
                    } else {
                        (
                            range(&theirs),
                            format!("{:.2}", median(&ours) / median(&theirs)),
                        )
                    };
                    println!("| {threads} | {level} | {} | {l} | {ratio} |", range(&ours));
                }
            }
        }
    }
    if wanted("scenes") {
        let mut scenes: Vec<PathBuf> = std::fs::read_dir(root.join("scenes"))
            .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
            .unwrap_or_default();
        scenes.retain(|p| p.extension().is_some_and(|e| e == "scene"));
        scenes.sort();
        let best = levels.last().copied().unwrap_or("scalar");
        // Each scene right after a lattice run, so that the ratio is of one phase of
        // the machine's speed.
        let lattice = bench.join("lattice-100k.scene");
        let lattice = lattice.is_file().then_some(lattice);
        println!(
            "\nShipped scenes, frames 1–25, 2 threads, SIMD {best}, each after a lattice run:\n"
        );
        println!("| scene | M particle-substeps/s | lattice M/s just before | lattice ÷ scene |");
        println!("|---|---:|---:|---:|");
        for scene in scenes {
            let before = lattice.as_deref().and_then(|l| softsub(l, best, 2));
            if let Some(rate) = softsub(&scene, best, 2) {
                let name = scene.file_name().map(|n| n.to_string_lossy().into_owned());
                let (l, ratio) = match before {
                    Some(l) => (format!("{:.2}", l / 1e6), format!("{:.1}", l / rate)),
                    None => ("—".into(), "—".into()),
                };
                println!(
                    "| {} | {:.2} | {l} | {ratio} |",
                    name.unwrap_or_default(),
                    rate / 1e6
                );
            }
        }
    }
}
