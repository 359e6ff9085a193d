//! The stability rule against reality, on both sides: scenes the rule calls stable run
//! 48 frames without diverging or gaining energy; scenes it calls unstable by a clear
//! margin (a time step at least 4× its limit) diverge or gain energy.

use softsub::analysis::energy::{Potentials, rest_spacing, total_energy};
use softsub::analysis::stability::assess_with;
use softsub::backend::solver::{Precision, Solver, SolverOptions};
use softsub::model::forces::ForceEval;
use softsub::scene::*;
use softsub::world::{Integrator, World, WorldOptions};

const FRAMES: u32 = 48;

fn world(s: &SceneDesc, substeps: u32) -> World {
    World::from_scene(
        s.clone(),
        WorldOptions {
            substeps: Some(substeps),
            force_eval: ForceEval::Analytic,
        },
    )
    .unwrap()
}

/// Ok(()) when the run stays finite and gains less than `0.05 N ε`; else why not.
fn run(s: &SceneDesc, substeps: u32, integrator: Integrator) -> Result<(), String> {
    let w = world(s, substeps);
    let pot = Potentials::of(&w);
    let unit = w.particle_count() as f64 * pot.well_depth(rest_spacing(&w));
    let opts = SolverOptions {
        integrator,
        precision: Precision::F64,
        ..Default::default()
    };
    let mut solver = softsub::backend::cpu::CpuSolver::<f64>::new(w.clone(), opts);
    let e0 = total_energy(&w, &pot, &solver.snapshot_now(0).unwrap());
    for f in 1..=FRAMES {
        solver.step_frame(f).map_err(|e| e.to_string())?;
        let snap = solver.snapshot_now(f).map_err(|e| e.to_string())?;
        let e = total_energy(&w, &pot, &snap);
        if !e.is_finite() {
            return Err(format!("frame {f}: non-finite energy"));
        }
        if e - e0 > 0.05 * unit {
            return Err(format!(
                "frame {f}: energy rose by {:.3} N eps",
                (e - e0) / unit
            ));
        }
    }
    Ok(())
}

/// (Viscosity, Amplitude, InteractionDistance) spanning the mechanisms: growth-bound
/// (low viscosity), stiffness-bound (high amplitude), viscosity-bound (high viscosity,
/// many neighbours).
const CASES: [(f64, f64, f64); 6] = [
    (0.05, 2.0, 1.6),
    (0.5, 8.0, 1.6),
    (0.5, 32.0, 1.3),
    (2.0, 2.0, 2.2),
    (8.0, 0.5, 2.2),
    (0.2, 8.0, 2.2),
];

#[test]
fn what_the_rule_calls_stable_is_stable() {
    for integrator in [Integrator::Explicit, Integrator::SemiImplicit] {
        for &(nu, amp, reach) in &CASES {
            let s = softsub::analysis::stability::calibration_scene(nu, amp, reach, false);
            let n = assess_with(&world(&s, 1), integrator).suggested_substeps;
            let w = world(&s, n);
            assert_eq!(assess_with(&w, integrator).unstable().count(), 0);
            if let Err(why) = run(&s, n, integrator) {
                panic!(
                    "{integrator}, viscosity {nu}, amplitude {amp}, reach {reach}: the rule's {n} substeps are unstable: {why}"
                );
            }
        }
    }
}

#[test]
fn what_the_rule_calls_unstable_by_a_margin_is_unstable() {
    let mut checked = 0;
    for integrator in [Integrator::Explicit, Integrator::SemiImplicit] {
        for &(nu, amp, reach) in &CASES {
            let s = softsub::analysis::stability::calibration_scene(nu, amp, reach, false);
            let n = assess_with(&world(&s, 1), integrator).suggested_substeps;
            // A clear margin: 8× the rule's largest stable dt (the rule is up to ~5×
            // conservative, see the measured map in `stability.rs`).
            let margin = 8;
            let coarse = n / margin;
            if coarse < 1 {
                continue;
            }
            let w = world(&s, coarse);
            let report = assess_with(&w, integrator);
            assert!(report.unstable().count() > 0);
            checked += 1;
            assert!(
                run(&s, coarse, integrator).is_err(),
                "{integrator}, viscosity {nu}, amplitude {amp}, reach {reach}: the rule asks for {n} substeps, yet {coarse} ran stable"
            );
        }
    }
    assert!(checked >= 5, "only {checked} cases had a clear margin");
}

#[test]
fn semi_implicit_needs_fewer_substeps_than_explicit_at_low_viscosity() {
    let s = softsub::analysis::stability::calibration_scene(0.05, 8.0, 1.6, false);
    let w = world(&s, 1);
    let e = assess_with(&w, Integrator::Explicit).suggested_substeps;
    let si = assess_with(&w, Integrator::SemiImplicit).suggested_substeps;
    assert!(e > 4 * si, "explicit {e}, semi-implicit {si}");
    // And reality agrees: semi-implicit at its count is stable where explicit is not.
    assert!(run(&s, si, Integrator::SemiImplicit).is_ok());
    assert!(run(&s, si, Integrator::Explicit).is_err());
}
