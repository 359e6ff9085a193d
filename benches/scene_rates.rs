//! The CPU path's throughput on every shipped scene, per particle, against the 100 k
//! resting lattice's (`benches/lattice-100k.scene`, the LAMMPS comparison's workload)
//! and a generic multi-entity case (the same lattice split into two fluids, every other
//! particle, with a fluid–fluid rule of their own): `cargo bench --bench scene_rates`
//! (`RAYON_NUM_THREADS` sets the threads, `SOFTSUB_SIMD` the level; a filter argument
//! runs only the cases whose name holds it).
//!
//! Each case is one solver (`f32`, pair-once, the default passes) run as `softsub run`
//! runs it: frame 1 untimed (the first list build, the pages faulted in), then frames
//! 2–25 timed, `ROUNDS` rounds, the cases in turn within each round so that a phase of
//! a shared machine's speed falls on all of them. Prints a markdown table naming the
//! CPU, the SIMD level and the threads: the median rate and its range, the lattice's
//! median rate over the case's, the Verlet list's builds per substep, and the particles
//! left out of the list as fast bodies' (movers, searched every substep) at the end.

mod common;
use softsub::backend::cpu::CpuSolver;
use softsub::backend::solver::{Solver, SolverOptions};
use softsub::scene::load_scene;
use softsub::world::{World, WorldOptions};
use std::path::{Path, PathBuf};
use std::time::Instant;

const ROUNDS: usize = 3;
const FRAMES: u32 = 25;

/// The lattice scene split into two fluids (every other particle), the same function
/// within each and between them.
fn two_fluid_lattice(path: &Path) -> World {
    let mut s = load_scene(path).expect("benches/lattice-100k.scene");
    let second = format!("{}-2", s.fluids[0].name);
    common::split_in_two(&mut s, &second);
    World::from_scene(s, WorldOptions::default()).expect("two-fluid lattice")
}

/// Particle-substeps/s of frames 2–25 of a fresh solver on `world`, its list builds
/// per substep and its mover particles at the end.
fn rate(world: &World) -> (f64, f64, usize) {
    let mut s = CpuSolver::<f32>::new(world.clone(), SolverOptions::default());
    s.step_frame(1).expect("frame 1");
    let before = s.list_rebuilds();
    let t = Instant::now();
    for frame in 2..=FRAMES {
        s.step_frame(frame).expect("frame");
    }
    let secs = t.elapsed().as_secs_f64();
    let substeps = (world.substeps * (FRAMES - 1)) as f64;
    let builds = (s.list_rebuilds() - before) as f64 / substeps;
    (
        world.particle_count() as f64 * substeps / secs,
        builds,
        s.mover_particles(),
    )
}

fn main() {
    let filter: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let wanted = |name: &str| filter.is_empty() || filter.iter().any(|f| name.contains(f));
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let lattice = root.join("benches/lattice-100k.scene");
    let mut cases: Vec<(String, World)> = vec![
        ("lattice-100k".into(), common::lattice_world(0.0)),
        (
            "lattice-100k, two fluids".into(),
            two_fluid_lattice(&lattice),
        ),
    ];
    let mut scenes: Vec<PathBuf> = std::fs::read_dir(root.join("scenes"))
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    scenes.retain(|p| p.extension().is_some_and(|e| e == "scene"));
    scenes.sort();
    for path in scenes {
        let name = path
            .file_stem()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        if !wanted(&name) {
            continue;
        }
        match load_scene(&path)
            .map_err(|e| e.to_string())
            .and_then(|s| World::from_scene(s, WorldOptions::default()).map_err(|e| e.to_string()))
        {
            Ok(w) => cases.push((name, w)),
            Err(e) => println!("SKIP {}: {e}", path.display()),
        }
    }
    println!(
        "CPU: {}; SIMD {}; {} threads; frames 2–{FRAMES}, {ROUNDS} rounds\n",
        softsub::cli::info::cpu_name(),
        softsub::simd::chosen(),
        rayon::current_num_threads()
    );
    let mut rates = vec![Vec::new(); cases.len()];
    let mut stats = vec![(0.0, 0); cases.len()];
    for _ in 0..ROUNDS {
        for (k, (_, world)) in cases.iter().enumerate() {
            let (r, builds, movers) = rate(world);
            rates[k].push(r);
            stats[k] = (builds, movers);
        }
    }
    let lattice_rate = common::median(&rates[0]);
    println!(
        "| case | particles | M particle-substeps/s (median, range) | lattice ÷ case | list builds a substep | mover particles |"
    );
    println!("|---|---:|---:|---:|---:|---:|");
    for (k, (name, world)) in cases.iter().enumerate() {
        let r = &rates[k];
        let lo = r.iter().cloned().fold(f64::INFINITY, f64::min);
        let hi = r.iter().cloned().fold(0.0, f64::max);
        println!(
            "| {name} | {} | {:.2} ({:.2}–{:.2}) | {:.1} | {:.2} | {} |",
            world.particle_count(),
            common::median(r) / 1e6,
            lo / 1e6,
            hi / 1e6,
            lattice_rate / common::median(r),
            stats[k].0,
            stats[k].1
        );
    }
}
