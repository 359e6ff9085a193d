//! The CPU force pass against an O(N²) brute-force sum of `pair_force` over every pair
//! of particles, for random clouds of 1–2,000 particles in one to three fluids (their
//! own Lennard-Jones functions, the global fluid–fluid function with damping, a `Pair`
//! override), uniform, clustered into a fraction of a cell, and with coincident
//! particles; both pair modes, `f32` and `f64`.
//!
//! Tolerance: the brute force sums in `f64` with the same sampled tables, so the
//! difference is the solver's rounding. For particle `i` with contributions `f_ij` it
//! must hold that `|F_i - F_i^brute| <= tol · (Σ_j |f_ij| + 1e-6) + slack_i`, with
//! `tol = 2e-5` for `f32` (a few ulps per neighbour) and `1e-12` for `f64`; `slack_i` is
//! the size of the pairs within a relative 1e-5 of their cut-off, which rounding may put
//! on either side, and, for `f32`, how much each pair's force moves when its distance
//! moves by 8 ulps (the f32 distance's rounding times the function's slope).

use crate::common;

use proptest::prelude::*;
use softsub::backend::cpu::{CpuSolver, pair_force};
use softsub::backend::solver::{PairMode, SolverOptions};
use softsub::model::forces::NO_FUNCTION;
use softsub::model::real::Real;
use softsub::scene::generate::SplitMix64;
use softsub::scene::{ForceFunctionDesc, FunctionShape, InteractionDesc, PairDesc, SceneDesc};
use softsub::world::{World, WorldOptions};

#[derive(Debug, Clone, Copy)]
enum Pattern {
    Uniform,
    Clustered,
    Coincident,
}

fn cloud(n: usize, fluids: usize, pattern: Pattern, seed: u64) -> SceneDesc {
    let mut rng = SplitMix64::new(seed);
    let mut r = || rng.next_f64();
    // ~12 neighbours within 1.6 for uniform clouds: a cube of side (n / 0.7)^(1/3)
    let side = ((n as f64) / 0.7).cbrt().max(1.0);
    let mut positions: Vec<[f64; 3]> = Vec::with_capacity(n);
    for k in 0..n {
        let p = match pattern {
            Pattern::Uniform => [r() * side, r() * side, r() * side],
            Pattern::Clustered => {
                // a few tight clusters, well inside one cell each
                let c = (k % 4) as f64 * 3.0;
                [c + r() * 0.3, r() * 0.3, r() * 0.3]
            }
            Pattern::Coincident => {
                if k > 0 && r() < 0.3 {
                    positions[(r() * k as f64) as usize]
                } else {
                    [r() * side, r() * side, r() * side]
                }
            }
        };
        positions.push(p);
    }
    let mut fl = Vec::new();
    let per = n.div_ceil(fluids);
    for (f, chunk) in positions.chunks(per.max(1)).enumerate() {
        let mut d = common::fluid(&format!("f{f}"), chunk.to_vec());
        d.function = ForceFunctionDesc {
            shape: FunctionShape::LennardJones {
                amplitude: 1.0 + f as f64,
                finite_distance: 0.8 + 0.1 * f as f64,
            },
            distance: 1.6 - 0.2 * f as f64,
            minimum_force: -2.0,
            maximum_force: 20.0,
        };
        d.viscosity = 0.25 * f as f64;
        fl.push(d);
    }
    let mut scene = common::scene([0.0, -9.81, 0.0], fl);
    scene.interactions.fluid_fluid.damping = 0.3;
    if fluids >= 3 {
        scene.interactions.pairs.push(PairDesc {
            a: "f0".into(),
            b: "f2".into(),
            interaction: InteractionDesc {
                function: ForceFunctionDesc {
                    shape: FunctionShape::Linear {
                        intercept: 3.0,
                        slope: -2.0,
                    },
                    distance: 1.2,
                    minimum_force: -1.0,
                    maximum_force: 5.0,
                },
                damping: 0.1,
            },
        });
    }
    scene
}

/// Random velocities (viscosity and damping read them), by particle id.
fn velocities(n: usize, seed: u64) -> Vec<[f64; 3]> {
    let mut rng = SplitMix64::new(seed ^ 0xABCD);
    (0..n)
        .map(|_| {
            [
                rng.next_f64() - 0.5,
                rng.next_f64() - 0.5,
                rng.next_f64() - 0.5,
            ]
        })
        .collect()
}

/// The brute-force forces by particle id, the sum of contribution magnitudes, and the
/// slack: the magnitudes of pairs within rounding of their cut-off.
type Brute = (Vec<[f64; 3]>, Vec<f64>, Vec<f64>);

fn brute_force(world: &World, f32_positions: bool) -> Brute {
    let n = world.particle_count();
    let rules = &world.rules;
    let mut force = vec![[0.0f64; 3]; n];
    let mut scale = vec![0.0f64; n];
    let mut slack = vec![0.0f64; n];
    let x = &world.positions;
    let v = &world.velocities;
    for i in 0..n {
        for j in 0..n {
            if i == j {
                continue;
            }
            let rule = rules.rule(world.entity_of[i], world.entity_of[j]);
            if rule.function == NO_FUNCTION {
                continue;
            }
            // positions as the solver holds them (rounded to f32 for the f32 solver),
            // differences in f64
            let held = |c: f64| if f32_positions { c as f32 as f64 } else { c };
            let xi = x[i].map(held);
            let xj = x[j].map(held);
            let d = [xj[0] - xi[0], xj[1] - xi[1], xj[2] - xi[2]];
            let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            // A pair within rounding of the cut-off may count in one sum and not the
            // other: its force goes into the slack instead of the sum.
            let cut2 = f64::from(rule.cutoff2);
            let ambiguous = (r2 - cut2).abs() <= 1e-5 * cut2;
            if !ambiguous && (r2 as f32) >= rule.cutoff2 {
                continue;
            }
            let dv = [v[j][0] - v[i][0], v[j][1] - v[i][1], v[j][2] - v[i][2]];
            let f = pair_force::<f64, true, true>(
                d,
                r2,
                dv,
                rule,
                || (i as u32, j as u32),
                &rules.tables.values,
                &rules.functions,
                false,
            );
            let size = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
            if f32_positions {
                // The f32 solver's distance carries a few ulps of rounding; where the
                // function is steep that moves the force by its slope times that: the
                // same pair at a distance 8 ulps longer measures it.
                let e = 1.0 + 8.0 * f64::from(f32::EPSILON);
                let g = pair_force::<f64, true, true>(
                    d.map(|c| c * e),
                    r2 * e * e,
                    dv,
                    rule,
                    || (i as u32, j as u32),
                    &rules.tables.values,
                    &rules.functions,
                    false,
                );
                slack[i] +=
                    ((g[0] - f[0]).powi(2) + (g[1] - f[1]).powi(2) + (g[2] - f[2]).powi(2)).sqrt();
            }
            if ambiguous {
                slack[i] += size;
                continue;
            }
            for k in 0..3 {
                force[i][k] += f[k];
            }
            scale[i] += size;
        }
    }
    (force, scale, slack)
}

fn solver_forces<T: Real>(world: &World, mode: PairMode) -> Vec<[f64; 3]> {
    let mut s = CpuSolver::<T>::new(
        world.clone(),
        SolverOptions {
            pair_mode: mode,
            ..Default::default()
        },
    );
    s.sort();
    s.compute_forces();
    s.forces_by_id()
}

fn check(n: usize, fluids: usize, pattern: Pattern, seed: u64) {
    let mut scene = cloud(n, fluids, pattern, seed);
    scene.name = format!("brute{seed}");
    let mut world = World::from_scene(scene, WorldOptions::default()).expect("world");
    world.velocities = velocities(world.particle_count(), seed);
    let brute32 = brute_force(&world, true);
    let brute64 = brute_force(&world, false);
    for (mode, prec, tol) in [
        (PairMode::PairOnce, "f32", 2e-5),
        (PairMode::Gather, "f32", 2e-5),
        (PairMode::PairOnce, "f64", 1e-12),
        (PairMode::Gather, "f64", 1e-12),
    ] {
        let (got, (brute, scale, slack)) = if prec == "f32" {
            (solver_forces::<f32>(&world, mode), &brute32)
        } else {
            (solver_forces::<f64>(&world, mode), &brute64)
        };
        for i in 0..brute.len() {
            let err = (0..3)
                .map(|k| (got[i][k] - brute[i][k]).powi(2))
                .sum::<f64>()
                .sqrt();
            let bound = tol * (scale[i] + 1e-6) + slack[i];
            assert!(
                err <= bound,
                "{n} particles, {fluids} fluids, {pattern:?}, seed {seed}, {mode:?} {prec}: \
                 particle {i} at {:?} force {:?}, brute force {:?}: error {err:e} > {bound:e} \
                 (sum of |f_ij| {:e})",
                world.positions[i],
                got[i],
                brute[i],
                scale[i]
            );
        }
    }
}

#[test]
fn odd_sizes_every_pattern() {
    for (n, fluids) in [
        (1, 1),
        (2, 1),
        (7, 2),
        (255, 3),
        (257, 1),
        (1000, 2),
        (2000, 3),
    ] {
        for pattern in [Pattern::Uniform, Pattern::Clustered, Pattern::Coincident] {
            check(n, fluids, pattern, n as u64 * 31 + fluids as u64);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]
    #[test]
    fn random_clouds(n in 1usize..=600, fluids in 1usize..=3, p in 0u8..3, seed in any::<u64>()) {
        let pattern = [Pattern::Uniform, Pattern::Clustered, Pattern::Coincident][p as usize];
        check(n, fluids, pattern, seed);
    }
}
