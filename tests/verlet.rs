//! The CPU solver's Verlet list against the per-substep search: along a run of moving
//! particles (two fluids, so the per-pair rules apply, in a closed box), before every
//! substep's integration the forces through the list (`compute_forces_listed`: reused
//! until some particle moved half the skin) must equal those of a fresh sort and grid
//! search (`sort` + `compute_forces`) of the same state — the same set of pairs, summed
//! in another order: `f64` to 1e-12, `f32` to 1e-4 of the force's size (a missed pair
//! gives an error of its own force, far above both). The list must have been reused
//! (fewer builds than substeps) and rebuilt (more than one build).

mod common;

use softsub::backend::cpu::CpuSolver;
use softsub::backend::solver::{PairMode, SolverOptions};
use softsub::model::real::Real;
use softsub::world::{World, WorldOptions};

fn moving_world(speed: f64) -> World {
    let pts = common::lattice([0.0, 0.0, 0.0], [16, 12, 16], 1.0, 0.15, 7);
    let (a, b): (Vec<_>, Vec<_>) = pts.iter().enumerate().partition(|(k, _)| k % 2 == 0);
    let mut f2 = common::fluid("b", b.into_iter().map(|(_, p)| *p).collect());
    f2.function.distance = 1.3;
    let f1 = common::fluid("a", a.into_iter().map(|(_, p)| *p).collect());
    let mut scene = common::scene([0.0, -9.81, 0.0], vec![f1, f2]);
    let mut env = common::container(18.0, 14.0, 18.0);
    env.reflective = true;
    scene.environment = Some(env);
    let mut world = World::from_scene(scene, WorldOptions::default()).expect("world");
    let mut rng = common::Rng(11);
    for v in world.velocities.iter_mut() {
        for c in v.iter_mut() {
            *c = (rng.next() * 2.0 - 1.0) * speed;
        }
    }
    world
}

fn check<T: Real>(mode: PairMode, tol: f64) {
    let world = moving_world(1.5);
    let mut s = CpuSolver::<T>::new(
        world,
        SolverOptions {
            pair_mode: mode,
            ..Default::default()
        },
    );
    let steps = 150;
    let mut worst = 0.0f64;
    for step in 0..steps {
        s.compute_forces_listed();
        let listed = s.forces_by_id();
        let mut fresh = s.clone();
        fresh.sort();
        fresh.compute_forces();
        let search = fresh.forces_by_id();
        let mean = search
            .iter()
            .map(|f| (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt())
            .sum::<f64>()
            / search.len() as f64;
        for (i, (a, b)) in listed.iter().zip(&search).enumerate() {
            let err =
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
            let size = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt() + mean;
            worst = worst.max(err / size);
            assert!(
                err <= tol * size,
                "{mode:?}/{}: substep {step}, particle {i}: listed {a:?} vs search {b:?}",
                T::NAME
            );
        }
        s.integrate();
    }
    let builds = s.list_rebuilds();
    assert!(
        builds > 1 && builds < steps / 2,
        "{mode:?}/{}: {builds} list builds in {steps} substeps",
        T::NAME
    );
    eprintln!(
        "{mode:?}/{}: {builds} builds in {steps} substeps, worst relative difference {worst:.2e}",
        T::NAME
    );
}

#[test]
fn listed_forces_are_the_searched_ones_f64() {
    check::<f64>(PairMode::PairOnce, 1e-12);
    check::<f64>(PairMode::Gather, 1e-12);
}

#[test]
fn listed_forces_are_the_searched_ones_f32() {
    check::<f32>(PairMode::PairOnce, 1e-4);
    check::<f32>(PairMode::Gather, 1e-4);
}
