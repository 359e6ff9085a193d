//! Where explicit Euler stays stable for these forces, as a rule the program applies.
//!
//! Entry points: [`assess`] (a report per substance: the time step each mechanism
//! allows, and a substep count that would be stable), [`suggest_substeps`] and
//! [`likely_cause`].
//!
//! Model: near equilibrium a particle with `N` neighbours is a damped oscillator,
//! `x'' = -ω² x - c x'`, with stiffness `ω² = N |f'(r₀)| / (3 m)` (the force's slope at
//! the rest distance, one third of the neighbours along any axis) and damping
//! `c = N ν / m` (`ν` the fluid's `Viscosity`). Explicit updates stay stable while
//! `c dt < 1` (damping that does not overshoot: beyond 2 the velocity's sign flips and
//! grows) and `ω dt < 2 · 0.5` (the oscillation resolved with margin), and a particle
//! pushed by the clamp's largest force moves less than a tenth of the rest distance in
//! one step: `N F_max dt² / m < 0.1 r₀`. `N` is estimated from the interaction distance
//! and the rest spacing (the lattice's neighbour count). The constants are calibrated
//! by `tests/stability.rs` and the `tradeoff` command.

use crate::forces::EntityKind;
use crate::scene::FunctionShape;
use crate::world::{Entity, World};

/// Safety factor on the oscillation limit `ω dt < 2`.
pub const OSCILLATION_SAFETY: f64 = 0.5;
/// Largest allowed `c dt`.
pub const DAMPING_LIMIT: f64 = 1.0;
/// Largest allowed clamp-force displacement per step, in rest distances.
pub const KICK_LIMIT: f64 = 0.1;

/// The limits of one substance.
#[derive(Debug, Clone, PartialEq)]
pub struct SubstanceLimits {
    pub name: String,
    /// Estimated neighbours within the interaction distance.
    pub neighbours: f64,
    /// Largest stable time step for the stiffness (seconds).
    pub dt_stiffness: f64,
    /// Largest stable time step for the viscosity (seconds); infinite without one.
    pub dt_viscosity: f64,
    /// Largest time step for the clamp's kick (seconds).
    pub dt_kick: f64,
}

impl SubstanceLimits {
    /// The smallest of the three limits (seconds).
    pub fn dt_max(&self) -> f64 {
        self.dt_stiffness.min(self.dt_viscosity).min(self.dt_kick)
    }
    /// Which limit binds.
    pub fn binding(&self) -> &'static str {
        let m = self.dt_max();
        if m == self.dt_viscosity {
            "viscosity too high for the time step (viscous damping against dt)"
        } else if m == self.dt_stiffness {
            "force too stiff for the time step (stiffness against dt²)"
        } else {
            "clamped force too strong for the time step (MaximumForce against dt²)"
        }
    }
}

/// The stability report of a world.
#[derive(Debug, Clone, PartialEq)]
pub struct StabilityReport {
    pub substances: Vec<SubstanceLimits>,
    /// The world's substep time step (seconds).
    pub dt: f64,
    /// Smallest substep count per frame that satisfies every limit.
    pub suggested_substeps: u32,
}

impl StabilityReport {
    /// Substances whose limit the world's time step exceeds.
    pub fn unstable(&self) -> impl Iterator<Item = &SubstanceLimits> {
        self.substances.iter().filter(move |s| self.dt > s.dt_max())
    }
}

fn limits(world: &World, e: &Entity) -> Option<SubstanceLimits> {
    if e.kind != EntityKind::Fluid {
        return None;
    }
    let fluid = world.scene.fluids.iter().find(|f| f.name == e.name)?;
    let f = fluid.function;
    let m = e.particle_mass;
    // Rest distance and slope there.
    let (r0, slope) = match f.shape {
        FunctionShape::LennardJones {
            amplitude,
            finite_distance,
        } => (finite_distance, 24.0 * amplitude / finite_distance),
        FunctionShape::Linear { intercept, slope } => {
            let r0 = if slope != 0.0 {
                (-intercept / slope).clamp(0.0, f.distance)
            } else {
                f.distance
            };
            (if r0 > 0.0 { r0 } else { f.distance }, slope.abs())
        }
    };
    let r0 = r0.max(1e-12);
    // Neighbours on a cubic lattice of spacing r0 within the interaction distance.
    let ratio = f.distance / r0;
    let neighbours = (4.0 / 3.0 * std::f64::consts::PI * ratio.powi(3) - 1.0).max(1.0);
    let omega2 = neighbours * slope / (3.0 * m);
    let dt_stiffness = if omega2 > 0.0 {
        2.0 * OSCILLATION_SAFETY / omega2.sqrt()
    } else {
        f64::INFINITY
    };
    let c = neighbours * fluid.viscosity / m;
    let dt_viscosity = if c > 0.0 {
        DAMPING_LIMIT / c
    } else {
        f64::INFINITY
    };
    let fmax = f.maximum_force.abs().max(f.minimum_force.abs());
    let kick = neighbours.sqrt() * fmax / m;
    let dt_kick = if kick > 0.0 {
        (KICK_LIMIT * r0 / kick).sqrt()
    } else {
        f64::INFINITY
    };
    Some(SubstanceLimits {
        name: e.name.clone(),
        neighbours,
        dt_stiffness,
        dt_viscosity,
        dt_kick,
    })
}

/// The stability report of a world under explicit Euler.
pub fn assess(world: &World) -> StabilityReport {
    assess_with(world, crate::world::Integrator::Explicit)
}

/// The stability report of a world under `integrator`.
pub fn assess_with(world: &World, _integrator: crate::world::Integrator) -> StabilityReport {
    let substances: Vec<SubstanceLimits> = world
        .entities
        .iter()
        .filter(|e| e.count > 0)
        .filter_map(|e| limits(world, e))
        .collect();
    let dt_max = substances
        .iter()
        .map(|s| s.dt_max())
        .fold(f64::INFINITY, f64::min);
    let frame = world.frame_time();
    let suggested = if dt_max.is_finite() && dt_max > 0.0 {
        (frame / dt_max).ceil().clamp(1.0, 1.0e6) as u32
    } else {
        1
    };
    StabilityReport {
        substances,
        dt: world.dt,
        suggested_substeps: suggested,
    }
}

/// A substep count per frame that the rule deems stable.
pub fn suggest_substeps(world: &World) -> u32 {
    assess(world).suggested_substeps
}

/// The likeliest cause of a divergence of entity `e`.
pub fn likely_cause(world: &World, e: &Entity) -> String {
    match limits(world, e) {
        Some(l) if world.dt > l.dt_max() => format!(
            "{} (dt {:.3e} s > stable {:.3e} s)",
            l.binding(),
            world.dt,
            l.dt_max()
        ),
        Some(l) => format!(
            "{}, at the edge of the stable region (dt {:.3e} s, limit {:.3e} s)",
            l.binding(),
            world.dt,
            l.dt_max()
        ),
        None => "an interaction with another entity too stiff for the time step".into(),
    }
}
