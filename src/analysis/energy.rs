//! Energy of a snapshot: the pair potentials `U(r) = ∫_r^cutoff f` of a world's force
//! functions ([`Potentials`]), the scene's rest spacing and energy scale, and the total
//! energy (kinetic + pair potential + gravity, [`total_energy`]).

use crate::backend::solver::Snapshot;
use crate::model::forces::NO_FUNCTION;
use crate::model::forces::{EntityKind, ForceFunction};
use crate::model::grid::{CountingSort, NeighbourRanges, for_each_candidate_range};
use crate::world::World;

/// Pair potentials `U(r) = ∫_r^cutoff f(s) ds` of a world's functions, tabulated finely.
pub struct Potentials {
    tables: Vec<Vec<f64>>,
    cutoffs: Vec<f64>,
}

const POTENTIAL_SAMPLES: usize = 8192;

impl Potentials {
    /// Integrates every function of the world (analytic, clamped) by the midpoint rule
    /// on `POTENTIAL_SAMPLES` (8192) segments.
    pub fn of(world: &World) -> Self {
        let mut tables = Vec::new();
        let mut cutoffs = Vec::new();
        for f in &world.rules.functions {
            tables.push(integrate_potential(f));
            cutoffs.push(f.desc.distance);
        }
        Potentials { tables, cutoffs }
    }

    /// `U(r)` of function `k` (energy); 0 beyond the cut-off.
    pub fn eval(&self, k: usize, r: f64) -> f64 {
        let c = self.cutoffs[k];
        if crate::model::beyond_cutoff(r, c) {
            return 0.0;
        }
        let t = &self.tables[k];
        let x = (r.max(0.0) / c) * (t.len() - 1) as f64;
        let i = (x as usize).min(t.len() - 2);
        let frac = x - i as f64;
        t[i] + (t[i + 1] - t[i]) * frac
    }

    /// Depth of the deepest well `-min U` over all functions, or `max |U|` at
    /// `0.9 r₀` and beyond for purely repulsive ones; at least `1e-12`.
    pub fn well_depth(&self, rest_spacing: f64) -> f64 {
        let mut depth: f64 = 0.0;
        for (k, t) in self.tables.iter().enumerate() {
            let min = t.iter().copied().fold(0.0, f64::min);
            depth = depth.max(-min);
            if min >= 0.0 {
                depth = depth.max(self.eval(k, 0.9 * rest_spacing).abs());
            }
        }
        depth.max(1e-12)
    }
}

fn integrate_potential(f: &ForceFunction) -> Vec<f64> {
    let n = POTENTIAL_SAMPLES;
    let h = f.desc.distance / n as f64;
    let mut u = vec![0.0; n + 1];
    for k in (0..n).rev() {
        let mid = (k as f64 + 0.5) * h;
        u[k] = u[k + 1] + f.eval(mid) * h;
    }
    u
}

/// The rest spacing `r₀` (length): the smallest equilibrium distance of the fluids'
/// own functions (`FiniteDistance` for Lennard-Jones, the zero of a linear function),
/// else the largest cut-off, else 1.
pub fn rest_spacing(world: &World) -> f64 {
    let mut r0 = f64::INFINITY;
    for e in &world.entities {
        if e.kind != EntityKind::Fluid || e.count == 0 {
            continue;
        }
        let i = (e.first as usize).min(world.entity_of.len().saturating_sub(1));
        let ent = world.entity_of.get(i).copied().unwrap_or(0);
        let rule = world.rules.rule(ent, ent);
        if rule.function == NO_FUNCTION {
            continue;
        }
        let r = world.rules.functions[rule.function as usize]
            .desc
            .rest_distance();
        if r > 0.0 {
            r0 = r0.min(r);
        }
    }
    if r0.is_finite() {
        r0
    } else if world.rules.max_cutoff > 0.0 {
        world.rules.max_cutoff
    } else {
        1.0
    }
}

/// The energy unit `N ε` (energy): particle count times the pair-potential well depth
/// (see [`Potentials::well_depth`]) at the world's [`rest_spacing`].
pub fn energy_scale(world: &World, pot: &Potentials) -> f64 {
    world.particle_count().max(1) as f64 * pot.well_depth(rest_spacing(world))
}

/// Total energy of a snapshot (energy): kinetic + pair potential + gravity
/// (`-m g·x`).
pub fn total_energy(world: &World, pot: &Potentials, s: &Snapshot) -> f64 {
    let mass = |i: usize| world.entities[s.entity(world, i) as usize].particle_mass;
    let g = world.gravity;
    let mut e = 0.0;
    for (i, (p, v)) in s.positions.iter().zip(&s.velocities).enumerate() {
        let m = mass(i);
        e += 0.5 * m * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        e -= m * (g[0] * p[0] + g[1] * p[1] + g[2] * p[2]);
    }
    let cut = world.rules.max_cutoff;
    if cut <= 0.0 || pot.tables.is_empty() {
        return e;
    }
    if s.positions.iter().flatten().any(|x| !x.is_finite()) {
        return f64::NAN;
    }
    // The world's grid and counting sort; each unordered pair once (`HALF`).
    let grid = world.grid;
    let f32x3 = |p: &[f64; 3]| [p[0] as f32, p[1] as f32, p[2] as f32];
    let mut sort = CountingSort::default();
    sort.sort(&grid, s.positions.len(), |i| f32x3(&s.positions[i]));
    let pos = sort.permute(&s.positions);
    let ent: Vec<u32> = sort
        .order()
        .iter()
        .map(|&o| s.entity(world, o as usize))
        .collect();
    let mut cache = NeighbourRanges::empty();
    let cut2 = cut * cut;
    for (i, p) in pos.iter().enumerate() {
        let cell = grid.cell_of(f32x3(p));
        for_each_candidate_range::<true>(&grid, sort.starts(), &mut cache, i, cell, |a, b| {
            for (j, q) in pos.iter().enumerate().take(b).skip(a) {
                let r2 = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2);
                if crate::model::beyond_cutoff(r2, cut2) {
                    continue;
                }
                let rule = world.rules.rule(ent[i], ent[j]);
                if rule.function != NO_FUNCTION {
                    e += pot.eval(rule.function as usize, r2.sqrt());
                }
            }
        });
    }
    e
}

pub fn centre_of_mass(world: &World, s: &Snapshot) -> [f64; 3] {
    crate::analysis::measures::Measures::of(world, s).centre_of_mass
}
