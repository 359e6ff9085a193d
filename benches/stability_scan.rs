//! Maps where explicit and semi-implicit Euler break for the Lennard-Jones jelly:
//! for each (Viscosity, Amplitude, InteractionDistance, integrator), the smallest
//! substep count per frame (24 fps) that runs `FRAMES` frames without diverging or
//! gaining energy, next to what `softsub::stability` predicts.
//!
//! `cargo bench --bench stability_scan [-- --pair]` (`--pair`: two particles instead of a
//! 5×5×5 lattice). No gravity, no walls: total energy can only fall, so a rise of more
//! than `0.05 N ε` is the integrator's doing.

use softsub::scene::*;
use softsub::solver::{Precision, Solver, SolverOptions};
use softsub::tradeoff::{Potentials, rest_spacing, total_energy};
use softsub::world::{Integrator, World, WorldOptions};

const FRAMES: u32 = 48;

fn scene(nu: f64, amp: f64, reach: f64, pair: bool) -> SceneDesc {
    let mut positions = Vec::new();
    if pair {
        positions.push([0.0, 0.0, 0.0]);
        positions.push([0.9, 0.0, 0.0]);
    } else {
        let mut rng = generate::SplitMix64::new(5);
        for k in 0..5 {
            for j in 0..5 {
                for i in 0..5 {
                    let mut p = [i as f64, j as f64, k as f64];
                    for c in p.iter_mut() {
                        *c += (rng.next_f64() * 2.0 - 1.0) * 0.1;
                    }
                    positions.push(p);
                }
            }
        }
    }
    SceneDesc {
        name: "scan".into(),
        frames_per_second: 24.0,
        frames: FRAMES,
        substeps: 1,
        camera: None,
        environment: None,
        gravity: [0.0; 3],
        interactions: InteractionsDesc::default(),
        fluids: vec![FluidDesc {
            name: "jelly".into(),
            function: ForceFunctionDesc {
                shape: FunctionShape::LennardJones {
                    amplitude: amp,
                    finite_distance: 1.0,
                },
                distance: reach,
                minimum_force: -amp,
                maximum_force: 10.0 * amp,
            },
            viscosity: nu,
            initial_speed: [0.0; 3],
            particle_size: 1.0,
            colour: [1.0; 3],
            particle_mass: 1.0,
            positions,
        }],
        objects: Vec::new(),
    }
}

/// True when the run stays finite and gains no energy.
fn stable(s: &SceneDesc, substeps: u32, integrator: Integrator) -> bool {
    let world = match World::from_scene(
        s.clone(),
        WorldOptions {
            substeps: Some(substeps),
            force_eval: softsub::forces::ForceEval::Analytic,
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
    let mut solver = softsub::cpu_solver::CpuSolver::<f64>::new(world.clone(), opts);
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
                    let s = scene(nu, amp, reach, pair);
                    let found = steps.iter().copied().find(|&n| stable(&s, n, integrator));
                    let world = World::from_scene(s.clone(), WorldOptions::default());
                    let (nb, rule) = match world {
                        Ok(w) => {
                            let r = softsub::stability::assess_with(&w, integrator);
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
