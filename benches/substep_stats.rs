//! The CPU substep of the LAMMPS comparison's lattice (`benches/lattice-100k.scene`,
//! `f32`, pair-once, the default passes) as plain timings for A/B runs of two builds on
//! a noisy machine: build this bench at each commit, then run the binaries in turns
//! (criterion's baseline compares runs, not builds). For the lattice at rest and moving
//! (`T = 0.5`), one solver each, after one substep: the minimum and median of 30
//! listed force passes (the rebuild test included), of 200 substeps (rebuilds as they
//! fall) with their rate and list builds, and the minimum of 5 forced rebuilds.
//!
//! `cargo bench --bench substep_stats` (`RAYON_NUM_THREADS` sets the threads).

mod common;
use common::lattice_world;
use softsub::backend::cpu::CpuSolver;
use softsub::backend::solver::{Solver, SolverOptions};
use std::time::Instant;

/// Each call of `f`, `times` times, in seconds, sorted.
fn timed(times: usize, mut f: impl FnMut()) -> Vec<f64> {
    let mut t: Vec<f64> = (0..times)
        .map(|_| {
            let a = Instant::now();
            f();
            a.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t
}

fn main() {
    println!("{} threads", rayon::current_num_threads());
    for temperature in [0.0, 0.5] {
        let world = lattice_world(temperature);
        let n = world.particle_count() as f64;
        let mut s = CpuSolver::<f32>::new(world, SolverOptions::default());
        s.substep().expect("substep");
        let forces = timed(30, || s.compute_forces_listed());
        let before = s.list_rebuilds();
        let steps = timed(200, || s.substep().expect("substep"));
        let builds = s.list_rebuilds() - before;
        let rebuild = timed(5, || s.rebuild_list());
        let ms = |t: f64| t * 1e3;
        println!(
            "T = {temperature}: forces min {:.2} med {:.2} ms | substep min {:.2} med {:.2} ms | \
             200 substeps {:.2} M particle-substeps/s, {builds} builds | rebuild min {:.2} ms",
            ms(forces[0]),
            ms(forces[15]),
            ms(steps[0]),
            ms(steps[100]),
            n * 200.0 / steps.iter().sum::<f64>() / 1e6,
            ms(rebuild[0]),
        );
    }
}
