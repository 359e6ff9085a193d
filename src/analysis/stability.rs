//! Where explicit and semi-implicit Euler stay stable for these forces, as a rule the
//! program applies (`softsub check`, `softsub run`'s warnings, the divergence message).
//!
//! Entry points: [`assess_with`] (a report per substance for an [`Integrator`]: the
//! time step each mechanism allows and a substep count that would be stable),
//! [`assess`] (the same for explicit Euler), [`suggest_substeps`], [`likely_cause`].
//!
//! # Model
//!
//! Near rest a particle is a damped oscillator `x'' = -ω² x - c x'`. For
//! `x += v dt` (old `v`) then `v += a dt` (explicit Euler) the step matrix has
//! `|λ|² = 1 - c dt + ω² dt²`: an undamped mode *grows* by `sqrt(1 + ω²dt²)` per step
//! and the scheme needs `c > ω² dt`. Semi-implicit Euler (`v` first) has
//! `|λ|² = 1 - c dt`: stable while `c dt < 2` and `ω² dt² + 2 c dt < 4` (`ω dt < 2`
//! without damping). The rule turns this into four limits on the substep `dt`
//! (seconds), each with constants calibrated on the scan below:
//!
//! - **growth** (explicit only; viscous damping against dt): the bond mode of two
//!   neighbours has `ω² = 2 k₀ / m` and `c = 2 ν / m` (`k₀ = |f'(r₀)|`, `24 A / σ` for
//!   Lennard-Jones, `ν` the `Viscosity`, `m` the particle mass), so `c > ω² dt` is
//!   `dt < ν / k₀`, independent of the neighbour count. Without viscosity the growth
//!   is slow, `exp(ω² dt T)` in energy over a run of `T` seconds, and a run of finite
//!   length survives it while `dt < G m / (T k₀)`: the limit is
//!   `dt_growth = (ν + G m / T) / k₀` with [`GROWTH_ALLOWANCE`] `G`.
//! - **stiffness** (both; force stiffness against dt²): the fastest mode has
//!   `ω_max² = 1/S² · k_max / m` with `k_max` the steepest slope of the clamped force
//!   (the compressed neighbours, not the rest distance, set it: for the clamp at
//!   `10 A` it is `8 k₀`): `dt_stiffness = S sqrt(m / k_max)`, [`STIFFNESS_FACTOR`] `S`.
//! - **viscosity** (both; the neighbour count): the viscous coupling of `N` neighbours
//!   damps the fastest mode at `c_max = N ν / m`, overshooting (sign flip, growth)
//!   beyond `c_max dt = 2`: `dt_viscosity = D m / (N ν)`, [`DAMPING_LIMIT`] `D`.
//!   `N` is the lattice estimate `4/3 π (InteractionDistance / r₀)³ - 1`.
//! - **kick**: the clamp's largest force moves a particle less than [`KICK_LIMIT`] `r₀`
//!   in one step: `dt_kick = sqrt(0.1 r₀ m / (sqrt(N) F_max))`.
//!
//! # Measured map (the calibration)
//!
//! `cargo bench --bench stability_scan` (5×5×5 lattice, spacing `σ = 1`, jitter 0.1,
//! unit mass, `MinimumForce = -A`, `MaximumForce = 10 A`, no gravity or walls, 48
//! frames at 24 fps, f64, analytic forces): the smallest substep count of
//! 1, 2, 4, …, 256 that neither diverges nor gains `0.05 N ε` of energy. Excerpt (full
//! table in [`STABILITY_MAP_DOC`]):
//!
//! | integrator | ν | A | reach | N | measured | rule |
//! |---|---|---|---|---|---|---|
//! | explicit | 0 | 0.5 | 1.6 | 16 | 64 | 100 |
//! | explicit | 0 | 2 | 1.6 | 16 | 256 | 400 |
//! | explicit | 0.05 | 2 | 1.6 | 16 | 16 | 37 |
//! | explicit | 0.5 | 8 | 1.6 | 16 | 8 | 16 |
//! | explicit | 0.5 | 32 | 1.3 | 8 | 32 | 64 |
//! | explicit | 8 | 0.5 | 2.2 | 44 | 8 | 15 |
//! | semi-implicit | 0 | 0.5 | 1.3 | 8 | 2 | 3 |
//! | semi-implicit | 0.5 | 8 | 1.6 | 16 | 2 | 9 |
//! | semi-implicit | 0 | 32 | 1.6 | 16 | 16 | 17 |
//! | semi-implicit | 8 | 8 | 2.2 | 44 | 16 | 15 |
//!
//! What it shows: explicit Euler is limited by the *ratio* `ν / k₀` (doubling the
//! amplitude doubles the substeps, doubling the viscosity halves them) until the
//! viscosity itself overshoots (`ν = 8`, where more neighbours need more substeps);
//! semi-implicit Euler is limited by `sqrt(k_max)` (4× the amplitude, 2× the substeps)
//! and needs 4–30× fewer substeps than explicit at low viscosity. A short cut-off
//! (1.3, where the force jumps from `-0.66 A` to 0) injects energy at the cut-off and
//! is the least stable. Over the 137 measured rows the rule never asks for fewer
//! substeps than a measured-unstable count; in 5 rows it asks for a count between the
//! last unstable and the first stable power of two (e.g. 15 where 8 fails and 16
//! holds), so it sits at the edge there. It is conservative by up to ~9× (explicit
//! Euler at moderate viscosity, and semi-implicit with viscosity: the bond-mode and
//! undamped estimates ignore that most modes are damped by several neighbours), and
//! by about 2× typically.

use crate::backend::error::{MAX_SUGGESTED_SUBSTEPS, SubstepAdvice};
use crate::model::forces::{EntityKind, ForceFunction};
use crate::scene::generate::SplitMix64;
use crate::scene::{FluidDesc, ForceFunctionDesc, FunctionShape, InteractionsDesc, SceneDesc};
use crate::world::{Entity, Integrator, World};

/// `G`: the energy-growth exponent `ω² dt T` a finite run of explicit Euler tolerates
/// without viscosity (dimensionless).
pub const GROWTH_ALLOWANCE: f64 = 0.01;
/// `S` in `dt_stiffness = S sqrt(m / k_max)`.
pub const STIFFNESS_FACTOR: f64 = 0.2;
/// `D`: the largest allowed `N ν dt / m`.
pub const DAMPING_LIMIT: f64 = 1.0;
/// Largest allowed clamp-force displacement per step, in rest distances.
pub const KICK_LIMIT: f64 = 0.1;

/// The scan behind the constants, as text a README can include.
pub const STABILITY_MAP_DOC: &str = include_str!("stability_map.md");

/// The limits of one substance (every `dt_*` in seconds, infinite where the mechanism
/// does not apply).
#[derive(Debug, Clone, PartialEq)]
pub struct SubstanceLimits {
    pub name: String,
    /// Estimated neighbours within the interaction distance.
    pub neighbours: f64,
    /// Fastest oscillation resolved (force stiffness against dt²).
    pub dt_stiffness: f64,
    /// Viscous coupling of all neighbours does not overshoot.
    pub dt_viscosity: f64,
    /// The clamp's largest force moves a particle less than a tenth of the rest distance.
    pub dt_kick: f64,
    /// Explicit Euler only: its energy growth is damped (viscosity against stiffness·dt).
    pub dt_growth: f64,
}

impl SubstanceLimits {
    /// The smallest of the limits (seconds).
    pub fn dt_max(&self) -> f64 {
        self.dt_stiffness
            .min(self.dt_viscosity)
            .min(self.dt_kick)
            .min(self.dt_growth)
    }
    /// Which limit binds.
    pub fn binding(&self) -> &'static str {
        let m = self.dt_max();
        if m == self.dt_growth {
            "explicit Euler gains energy faster than the viscosity removes it (viscosity too low for the stiffness at this dt; semi-implicit or more substeps)"
        } else if m == self.dt_viscosity {
            "viscosity too high for the time step (viscous damping of the neighbours against dt)"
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
    /// The integrator assessed.
    pub integrator: Integrator,
    /// The world's substep time step (seconds).
    pub dt: f64,
    /// Smallest substep count per frame that satisfies every limit, at most
    /// [`MAX_SUGGESTED_SUBSTEPS`] (see [`Self::advice`] for when that is not enough).
    pub suggested_substeps: u32,
    /// A frame's duration, `1 / FramesPerSecond` (seconds).
    pub frame_seconds: f64,
    /// The smallest of every substance's limits (seconds; infinite without one).
    pub dt_max: f64,
}

impl StabilityReport {
    /// What to tell a run at `current` substeps a frame that is unstable (or has
    /// diverged: then `at_least` is twice `current`): the suggested count, at least
    /// `at_least`; or, when the rule needs more than [`MAX_SUGGESTED_SUBSTEPS`] (and
    /// more than `current`), that the frame is too long and the frame rate is what to
    /// change, so the advice never repeats itself after it is followed.
    pub fn advice(&self, current: u32, at_least: u32) -> SubstepAdvice {
        let needed = self.frame_seconds / self.dt_max;
        if needed.is_finite()
            && needed > f64::from(MAX_SUGGESTED_SUBSTEPS)
            && f64::from(current) < needed
        {
            return SubstepAdvice::FrameTooLong {
                frame_seconds: self.frame_seconds,
                fps: 1.0 / self.frame_seconds,
                dt_max: self.dt_max,
            };
        }
        SubstepAdvice::Substeps(self.suggested_substeps.max(at_least))
    }

    /// Substances whose limit the world's time step exceeds.
    pub fn unstable(&self) -> impl Iterator<Item = &SubstanceLimits> {
        self.substances.iter().filter(move |s| self.dt > s.dt_max())
    }
}

/// The steepest slope `max |f'(r)|` of a clamped function (force/length), by central
/// differences on a fine grid, away from the cut-off's jump.
pub fn steepest_slope(f: &ForceFunction) -> f64 {
    let n = 4096;
    let h = f.desc.distance / n as f64;
    let mut s: f64 = 0.0;
    for k in 1..n - 1 {
        let r = k as f64 * h;
        let d = (f.eval(r + h) - f.eval(r - h)) / (2.0 * h);
        if d.is_finite() {
            s = s.max(d.abs());
        }
    }
    s
}

fn limits(world: &World, e: &Entity, integrator: Integrator) -> Option<SubstanceLimits> {
    if e.kind != EntityKind::Fluid {
        return None;
    }
    let fluid = world.scene.fluids.iter().find(|f| f.name == e.name)?;
    let f = fluid.function;
    let m = e.particle_mass;
    // Rest distance and slope there.
    let r0 = f.rest_distance();
    let k0 = match f.shape {
        FunctionShape::LennardJones {
            amplitude,
            finite_distance,
        } => 24.0 * amplitude.abs() / finite_distance,
        FunctionShape::Linear { slope, .. } => slope.abs(),
    };
    let r0 = r0.max(1e-12);
    let k_max = steepest_slope(&ForceFunction::new(f)).max(k0);
    let ratio = f.distance / r0;
    let neighbours = (4.0 / 3.0 * std::f64::consts::PI * ratio.powi(3) - 1.0).max(1.0);
    let nu = fluid.viscosity.abs();
    let dt_stiffness = if k_max > 0.0 {
        STIFFNESS_FACTOR * (m / k_max).sqrt()
    } else {
        f64::INFINITY
    };
    let dt_viscosity = if nu > 0.0 {
        DAMPING_LIMIT * m / (neighbours * nu)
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
    let run = (world.scene.frames.max(1) as f64 * world.frame_time()).max(world.frame_time());
    let dt_growth = match integrator {
        Integrator::Explicit if k0 > 0.0 => (nu + GROWTH_ALLOWANCE * m / run) / k0,
        _ => f64::INFINITY,
    };
    Some(SubstanceLimits {
        name: e.name.clone(),
        neighbours,
        dt_stiffness,
        dt_viscosity,
        dt_kick,
        dt_growth,
    })
}

/// The stability report of a world under explicit Euler (the thesis's integrator).
pub fn assess(world: &World) -> StabilityReport {
    assess_with(world, Integrator::Explicit)
}

/// The stability report of a world under `integrator`.
pub fn assess_with(world: &World, integrator: Integrator) -> StabilityReport {
    let substances: Vec<SubstanceLimits> = world
        .entities
        .iter()
        .filter(|e| e.count > 0)
        .filter_map(|e| limits(world, e, integrator))
        .collect();
    let dt_max = substances
        .iter()
        .map(|s| s.dt_max())
        .fold(f64::INFINITY, f64::min);
    let frame = world.frame_time();
    let suggested = if dt_max.is_finite() && dt_max > 0.0 {
        (frame / dt_max)
            .ceil()
            .clamp(1.0, f64::from(MAX_SUGGESTED_SUBSTEPS)) as u32
    } else {
        1
    };
    StabilityReport {
        substances,
        integrator,
        dt: world.dt,
        suggested_substeps: suggested,
        frame_seconds: frame,
        dt_max,
    }
}

/// A substep count per frame that the rule deems stable under explicit Euler.
pub fn suggest_substeps(world: &World) -> u32 {
    assess(world).suggested_substeps
}

/// A substep count per frame that the rule deems stable under `integrator`.
pub fn suggest_substeps_with(world: &World, integrator: Integrator) -> u32 {
    assess_with(world, integrator).suggested_substeps
}

/// The likeliest cause of a divergence of entity `e` (under explicit Euler, the
/// stricter of the two).
pub fn likely_cause(world: &World, e: &Entity) -> String {
    match limits(world, e, Integrator::Explicit) {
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

/// The calibration scene of the stability map (`src/analysis/stability_map.md`): a
/// jittered 5×5×5 Lennard-Jones lattice at rest spacing 1 (or, with `pair`, two
/// particles 0.9 apart), unit mass, `MinimumForce = -amplitude`, `MaximumForce = 10
/// amplitude`, no gravity and no walls, so total energy can only fall and a rise is the
/// integrator's.
pub fn calibration_scene(viscosity: f64, amplitude: f64, reach: f64, pair: bool) -> SceneDesc {
    let mut positions = Vec::new();
    if pair {
        positions.push([0.0, 0.0, 0.0]);
        positions.push([0.9, 0.0, 0.0]);
    } else {
        let mut rng = SplitMix64::new(5);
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
        name: "calibration".into(),
        frames_per_second: 24.0,
        frames: 48,
        substeps: 1,
        camera: None,
        environment: None,
        gravity: [0.0; 3],
        interactions: InteractionsDesc::default(),
        fluids: vec![FluidDesc {
            name: "jelly".into(),
            function: ForceFunctionDesc {
                shape: FunctionShape::LennardJones {
                    amplitude,
                    finite_distance: 1.0,
                },
                distance: reach,
                minimum_force: -amplitude,
                maximum_force: 10.0 * amplitude,
            },
            viscosity,
            initial_speed: [0.0; 3],
            particle_size: 1.0,
            colour: [1.0; 3],
            particle_mass: 1.0,
            positions,
            surface: Default::default(),
            pour: Default::default(),
        }],
        objects: Vec::new(),
        sinks: Vec::new(),
        fields: Vec::new(),
    }
}
