//! Maps where explicit and semi-implicit Euler break for the Lennard-Jones jelly:
//! for each (Viscosity, Amplitude, InteractionDistance, integrator), the smallest
//! substep count per frame (24 fps) that runs `FRAMES` frames without diverging or
//! gaining energy, next to what `softsub::analysis::stability` predicts.
//!
//! `cargo bench --bench stability_scan [-- --pair]` (`--pair`: two particles instead of a
//! 5×5×5 lattice). No gravity, no walls: total energy can only fall, so a rise of more
//! than `0.05 N ε` is the integrator's doing.

use softsub::analysis::energy::{Potentials, rest_spacing, total_energy};
use softsub::backend::solver::{Precision, Solver, SolverOptions};
use softsub::scene::*;
use softsub::world::{Integrator, World, WorldOptions};

const FRAMES: u32 = 48;

/// True when the run stays finite and gains no energy.
fn stable(s: &SceneDesc, substeps: u32, integrator: Integrator) -> bool {
    let world = match World::from_scene(
        s.clone(),
        WorldOptions {
            substeps: Some(substeps),
            force_eval: softsub::model::forces::ForceEval::Analytic,
        },
    ) {
        Ok(w) => w,
        Err(_) => return false,
    };
    let pot = Potentials::of(&world);
    let unit = world.particle_count() as f64 * pot.well_depth(rest_spacing(&world));
    let opts = SolverOptions {
        integrator,
        precision: Precision::F64,
        ..Default::default()
    };
    let mut solver = softsub::backend::cpu::CpuSolver::<f64>::new(world.clone(), opts);
    let Ok(s0) = solver.snapshot_now(0) else {
        return false;
    };
    let e0 = total_energy(&world, &pot, &s0);
    for f in 1..=FRAMES {
        if solver.step_frame(f).is_err() {
            return false;
        }
        let Ok(snap) = solver.snapshot_now(f) else {
            return false;
        };
        let e = total_energy(&world, &pot, &snap);
        if !e.is_finite() || e - e0 > 0.05 * unit {
            return false;
        }
    }
    true
}

fn main() {
    let pair = std::env::args().any(|a| a == "--pair");
    let steps = [1u32, 2, 4, 8, 16, 32, 64, 128, 256];
    println!(
        "| integrator | Viscosity | Amplitude | InteractionDistance | neighbours | measured min substeps | rule's substeps |"
    );
    println!("|---|---|---|---|---|---|---|");
    for integrator in [Integrator::Explicit, Integrator::SemiImplicit] {
        for &reach in &[1.3, 1.6, 2.2] {
            for &amp in &[0.5, 2.0, 8.0, 32.0] {
                for &nu in &[0.0, 0.05, 0.2, 0.5, 2.0, 8.0] {
                    let s = softsub::analysis::stability::calibration_scene(nu, amp, reach, pair);
                    let found = steps.iter().copied().find(|&n| stable(&s, n, integrator));
                    let world = World::from_scene(s.clone(), WorldOptions::default());
                    let (nb, rule) = match world {
                        Ok(w) => {
                            let r = softsub::analysis::stability::assess_with(&w, integrator);
                            let nb = r.substances.first().map(|x| x.neighbours).unwrap_or(0.0);
                            (nb, r.suggested_substeps)
                        }
                        Err(_) => (0.0, 0),
                    };
                    println!(
                        "| {integrator} | {nu} | {amp} | {reach} | {nb:.0} | {} | {rule} |",
                        found
                            .map(|n| n.to_string())
                            .unwrap_or_else(|| ">256".into())
                    );
                }
            }
        }
    }
}
