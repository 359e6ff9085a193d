//! Speed against accuracy: run one scene under a grid of settings and measure, for each,
//! the wall time and the error against a reference run.
//!
//! Entry points: [`settings::TradeoffGrid`] (the settings; [`settings::TradeoffGrid::default`] is the full
//! grid), [`runner::run_tradeoff`] / [`runner::run_tradeoff_scene`] (run every setting and the
//! reference), and [`report::TradeoffReport`] with [`report::TradeoffReport::write_csv`],
//! [`report::TradeoffReport::plot_svg`], [`report::TradeoffReport::pareto_front`] and
//! [`report::TradeoffReport::table`]. `softsub tradeoff` is the command line around them.
//!
//! # What "error" means here
//!
//! (The text of [`ERROR_DEFINITION_DOC`], which the README can include.)
//!
//! A cloud of particles pushing and pulling each other is chaotic: two runs that differ
//! by one rounding error follow trajectories that separate exponentially, and after a
//! few dozen frames every particle of any two runs is somewhere else, however accurate
//! both are. A position error measured at the end of a long run therefore measures the
//! chaos (it saturates at the size of the blob for every setting), not the accuracy of
//! the setting. So the error has three parts:
//!
//! - **`error`** — the RMS position error against the reference over a *short horizon*
//!   (frames `1..=H`, default [`DEFAULT_HORIZON_FRAMES`], before trajectories
//!   decorrelate): `sqrt(mean over those frames and all particles of |x - x_ref|²)`,
//!   in units of the scene's rest spacing `r₀` (the fluids' smallest `FiniteDistance`,
//!   where the Lennard-Jones force is zero). It is the truncation error of the
//!   integrator and the tables, before the chaos amplifies it; `0.01` means particles
//!   are a hundredth of a spacing away from where they should be.
//! - **`energy_drift`** — `max over all frames |E(t) - E_ref(t)| / (N ε)`: the total
//!   energy (kinetic + pair potential `U(r) = ∫_r^cutoff f` + gravity) against the
//!   reference's at the same time, per particle, in units of the pair-potential well
//!   depth `ε` (see [`crate::analysis::energy::energy_scale`]). Energy is a statistical quantity that does *not*
//!   decorrelate, so it is meaningful over the whole run; comparing with the reference
//!   (rather than with `E(0)`) keeps the physical losses of viscosity and walls out.
//! - **`com_drift`** — `max over all frames |c(t) - c_ref(t)| / r₀`: the centre of
//!   mass against the reference's. Pair forces cancel exactly, so it moves only under
//!   gravity and the walls: a cheap whole-run check of the momentum balance.
//!
//! The reference is CPU, `f64`, analytic forces, semi-implicit Euler, at twice the
//! finest substep count of the grid (128 for the full grid). Semi-implicit because it
//! is symplectic: an undamped mode does not gain energy (explicit Euler's amplitude
//! grows by `sqrt(1 + ω²dt²)` per step and needs damping `c > ω² dt` to stay stable),
//! so the reference is stable in every scene where the fastest oscillation is
//! resolved (`ω dt < 2`), including scenes without viscosity. Both integrators are first
//! order and converge to the same trajectory as `dt → 0`, so an explicit row's error is
//! its own truncation error plus the reference's (which is `1/2` of the finest row's).
//!
//! A row whose run diverges (a non-finite value, a speed beyond
//! [`crate::analysis::health::HealthBounds`], or an energy gain above
//! [`ENERGY_BLOWUP`] `N ε`) is reported as unstable with the reason; a setting the
//! build cannot run (the GPU backend not there, `f64` or analytic forces on the GPU) as
//! unavailable with the reason. Neither stops the measurement.
//!
//! `seconds` is the wall time (seconds) of the solver's work for all frames: the
//! substeps plus one snapshot per frame (what `run` does when recording), excluding the
//! error measurement itself.

/// The error definition, as text the README can include.
pub const ERROR_DEFINITION_DOC: &str = "\
Error of a setting (softsub tradeoff). A particle cloud is chaotic: two runs that differ \
by one rounding error separate exponentially, so a position error at the end of a long run \
measures the chaos, not the setting. `error` is therefore the RMS position error against the \
reference over a short horizon (the first H frames, default 3, before trajectories \
decorrelate), in units of the rest spacing r0 (the fluids' smallest FiniteDistance). \
`energy_drift` is max over all frames of |E(t) - E_ref(t)| / (N eps): total energy \
(kinetic + pair potential + gravity) against the reference at the same time, per particle, \
in units of the pair-potential well depth eps; energy does not decorrelate, and comparing \
with the reference keeps viscous and wall losses out. `com_drift` is max over all frames of \
|c(t) - c_ref(t)| / r0 for the centre of mass. The reference is CPU, f64, analytic forces, \
semi-implicit (symplectic) Euler at twice the finest substep count: symplectic so that \
undamped modes do not gain energy (explicit Euler needs damping c > w^2 dt), and both \
integrators converge to the same trajectory as dt -> 0. `seconds` is the solver's wall \
time for all frames including one snapshot per frame.";

/// Default short horizon of the position error (frames).
pub const DEFAULT_HORIZON_FRAMES: u32 = 3;
/// A run whose energy exceeds the reference's by more than this many `N ε` is unstable.
pub const ENERGY_BLOWUP: f64 = 100.0;

pub mod report;
pub mod runner;
pub mod settings;
