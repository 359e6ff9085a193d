//! Physics that could fail: equilibrium distance, momentum conservation, table accuracy,
//! walls, both integrators, both pair modes, both precisions.

use crate::common;
use common::*;
use softsub::analysis::measures::Measures;
use softsub::backend::cpu::CpuSolver;
use softsub::backend::solver::{PairMode, Precision, Solver, SolverOptions};
use softsub::model::forces::{ForceEval, ForceFunction};
use softsub::scene::{ForceFunctionDesc, FunctionShape};
use softsub::world::{Integrator, World, WorldOptions};

fn run_frames(solver: &mut dyn Solver, frames: u32) -> softsub::backend::solver::Snapshot {
    for f in 1..=frames {
        solver.step_frame(f).unwrap();
    }
    solver.snapshot_now(frames).unwrap()
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[test]
fn two_particles_settle_at_finite_distance() {
    for integrator in [Integrator::Explicit, Integrator::SemiImplicit] {
        for start in [0.85, 1.3, 1.55] {
            let mut f = fluid("honey", vec![[0.0, 0.0, 0.0], [start, 0.0, 0.0]]);
            f.viscosity = 5.0;
            let world =
                World::from_scene(scene([0.0; 3], vec![f]), WorldOptions::default()).unwrap();
            let opts = SolverOptions {
                integrator,
                ..Default::default()
            };
            let mut s = CpuSolver::<f32>::new(world, opts);
            let snap = run_frames(&mut s, 240);
            let d = dist(snap.positions[0], snap.positions[1]);
            assert!(
                (d - 1.0).abs() < 2e-3,
                "{integrator}: started {start} apart, settled at {d}, expected FiniteDistance 1.0 within 2e-3"
            );
        }
    }
}

/// A random cloud of two fluids moving at different speeds, no gravity, no walls.
fn moving_cloud() -> softsub::scene::SceneDesc {
    let mut a = fluid("a", lattice([0.0; 3], [6, 5, 4], 1.05, 0.2, 1));
    a.initial_speed = [0.5, 0.0, -0.25];
    let mut b = fluid("b", lattice([0.3, 5.5, 0.2], [5, 4, 5], 1.0, 0.2, 2));
    b.initial_speed = [-0.3, 0.2, 0.1];
    b.viscosity = 1.0;
    b.particle_mass = 2.0;
    let mut s = scene([0.0; 3], vec![a, b]);
    s.interactions.fluid_fluid.damping = 0.3;
    s
}

#[test]
fn momentum_is_conserved_and_centre_of_mass_moves_at_initial_speed() {
    for pair_mode in [PairMode::Gather, PairMode::PairOnce] {
        for precision in [Precision::F32, Precision::F64] {
            let world = World::from_scene(moving_cloud(), WorldOptions::default()).unwrap();
            let opts = SolverOptions {
                pair_mode,
                precision,
                ..Default::default()
            };
            let mut s: Box<dyn Solver> = match precision {
                Precision::F32 => Box::new(CpuSolver::<f32>::new(world.clone(), opts)),
                Precision::F64 => Box::new(CpuSolver::<f64>::new(world.clone(), opts)),
            };
            let m0 = Measures::of(&world, &s.snapshot_now(0).unwrap());
            let frames = 48;
            let m1 = Measures::of(&world, &run_frames(s.as_mut(), frames));
            let t = frames as f64 / 24.0;
            let tol = if precision == Precision::F32 {
                2e-3
            } else {
                1e-9
            };
            for k in 0..3 {
                let dp = (m1.momentum[k] - m0.momentum[k]).abs();
                assert!(
                    dp <= tol * (1.0 + m0.momentum[k].abs()),
                    "{pair_mode:?}/{precision}: momentum[{k}] {} -> {}",
                    m0.momentum[k],
                    m1.momentum[k]
                );
                let expected = m0.centre_of_mass[k] + m0.momentum[k] / m0.mass * t;
                assert!(
                    (m1.centre_of_mass[k] - expected).abs() < 10.0 * tol,
                    "{pair_mode:?}/{precision}: centre of mass[{k}] {} expected {expected}",
                    m1.centre_of_mass[k]
                );
            }
            // The forces did something: the cloud is not just translating.
            assert!(
                (m1.kinetic_energy - m0.kinetic_energy).abs() > 1e-3,
                "no interaction happened"
            );
        }
    }
}

#[test]
fn pair_once_and_gather_agree() {
    let world = World::from_scene(moving_cloud(), WorldOptions::default()).unwrap();
    let mut a = CpuSolver::<f64>::new(
        world.clone(),
        SolverOptions {
            pair_mode: PairMode::Gather,
            ..Default::default()
        },
    );
    let mut b = CpuSolver::<f64>::new(
        world,
        SolverOptions {
            pair_mode: PairMode::PairOnce,
            ..Default::default()
        },
    );
    a.substep().unwrap();
    b.substep().unwrap();
    let (fa, fb) = (a.forces_by_id(), b.forces_by_id());
    let mut nonzero = 0;
    for (i, (x, y)) in fa.iter().zip(&fb).enumerate() {
        for k in 0..3 {
            assert!(
                (x[k] - y[k]).abs() <= 1e-9 * (1.0 + x[k].abs()),
                "particle {i}: {x:?} vs {y:?}"
            );
        }
        if x.iter().any(|v| v.abs() > 1e-6) {
            nonzero += 1;
        }
    }
    assert!(
        nonzero > fa.len() / 2,
        "only {nonzero} of {} particles felt a force",
        fa.len()
    );
}

#[test]
fn sampled_table_matches_analytic_within_its_bound() {
    let lj = ForceFunction::new(ForceFunctionDesc {
        shape: FunctionShape::LennardJones {
            amplitude: 2.0,
            finite_distance: 1.0,
        },
        distance: 1.6,
        minimum_force: -2.0,
        maximum_force: 20.0,
    });
    let lin = ForceFunction::new(ForceFunctionDesc {
        shape: FunctionShape::Linear {
            intercept: 10.0,
            slope: -10.0,
        },
        distance: 1.0,
        minimum_force: 0.0,
        maximum_force: 5.0,
    });
    for f in [lj, lin] {
        let mut previous = f64::INFINITY;
        for n in [64u32, 256, 1024, 4096] {
            let tables = softsub::model::forces::ForceTables::build(&[f], n);
            let bound = f.table_error_bound(n);
            let mut worst: f64 = 0.0;
            for k in 0..20_000 {
                let r = (k as f64 + 0.5) / 20_000.0 * f.desc.distance;
                let e = (tables.lookup(0, r as f32) as f64 - f.eval(r)).abs();
                worst = worst.max(e);
            }
            // f32 storage adds up to ~1e-6 relative of the largest value.
            let slack = 2e-6 * f.desc.maximum_force.abs();
            assert!(
                worst <= bound + slack,
                "{:?} n={n}: max error {worst} > bound {bound}",
                f.desc.shape
            );
            assert!(worst <= previous, "error grew with table size");
            previous = worst;
        }
        // A fine table is accurate in absolute terms (force units).
        let tables = softsub::model::forces::ForceTables::build(&[f], 4096);
        let r = 1.1;
        assert!((tables.lookup(0, r as f32) as f64 - f.eval(r)).abs() < 1e-3);
    }
    // At the cut-off and beyond: exactly zero; at r = 0: the clamp.
    let tables = softsub::model::forces::ForceTables::build(&[lj], 256);
    assert_eq!(tables.lookup(0, 1.6), 0.0);
    assert_eq!(tables.lookup(0, 7.0), 0.0);
    assert_eq!(tables.lookup(0, 0.0), 20.0);
    assert_eq!(lj.eval(0.0), 20.0);
}

#[test]
fn analytic_and_table_trajectories_agree_closely() {
    let mk = |e| {
        World::from_scene(
            moving_cloud(),
            WorldOptions {
                substeps: None,
                force_eval: e,
            },
        )
        .unwrap()
    };
    let mut a = CpuSolver::<f64>::new(mk(ForceEval::Analytic), SolverOptions::default());
    let mut b = CpuSolver::<f64>::new(mk(ForceEval::Table(4096)), SolverOptions::default());
    let (sa, sb) = (run_frames(&mut a, 6), run_frames(&mut b, 6));
    let worst = sa
        .positions
        .iter()
        .zip(&sb.positions)
        .map(|(p, q)| dist(*p, *q))
        .fold(0.0, f64::max);
    assert!(
        worst < 1e-3,
        "4096-sample table drifted {worst} from analytic in 6 frames"
    );
}

#[test]
fn walls_keep_particles_inside_and_reflect() {
    let mut f = fluid("mud", lattice([-2.0, 1.0, -2.0], [5, 5, 5], 1.0, 0.1, 3));
    f.initial_speed = [8.0, -3.0, 5.0];
    let mut s = scene([0.0, -9.81, 0.0], vec![f]);
    s.environment = Some(container(8.0, 10.0, 8.0));
    let world = World::from_scene(s, WorldOptions::default()).unwrap();
    let mut solver = CpuSolver::<f32>::new(world.clone(), SolverOptions::default());
    for frame in 1..=72 {
        solver.step_frame(frame).unwrap();
        let snap = solver.snapshot_now(frame).unwrap();
        for p in &snap.positions {
            assert!(
                p[0] >= -4.0
                    && p[0] <= 4.0
                    && p[1] >= 0.0
                    && p[1] <= 10.0
                    && p[2] >= -4.0
                    && p[2] <= 4.0,
                "frame {frame}: particle outside the box at {p:?}"
            );
        }
    }
    // Gravity and the floor: the substance ends up resting low in the box.
    let m = Measures::of(&world, &solver.snapshot_now(72).unwrap());
    assert!(
        m.centre_of_mass[1] < 3.5,
        "centre of mass at y {}",
        m.centre_of_mass[1]
    );
}

#[test]
fn one_particle_bounces_on_the_floor_with_restitution() {
    // A single particle dropped from rest: no neighbours, gravity and the floor only.
    let f = fluid("drop", vec![[0.0, 2.0, 0.0]]);
    let mut s = scene([0.0, -9.81, 0.0], vec![f]);
    s.environment = Some(container(10.0, 10.0, 10.0));
    let world = World::from_scene(
        s,
        WorldOptions {
            substeps: Some(200),
            force_eval: ForceEval::default(),
        },
    )
    .unwrap();
    let mut solver = CpuSolver::<f64>::new(world, SolverOptions::default());
    let mut peak_after = 0.0f64;
    let mut bounced = false;
    let mut last_vy = 0.0;
    for frame in 1..=48 {
        solver.step_frame(frame).unwrap();
        let snap = solver.snapshot_now(frame).unwrap();
        let (y, vy) = (snap.positions[0][1], snap.velocities[0][1]);
        if last_vy < 0.0 && vy > 0.0 {
            bounced = true;
        }
        if bounced {
            peak_after = peak_after.max(y);
        }
        last_vy = vy;
    }
    assert!(bounced, "the particle never bounced");
    // Restitution 0.5: rebound height e² h = 0.5 m (within the time-step error).
    assert!(
        (peak_after - 0.5).abs() < 0.05,
        "rebound peak {peak_after}, expected 0.5"
    );
}
