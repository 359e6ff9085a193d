//! Analysis of runs: [`measures`] (centre of mass, extent, kinetic energy), [`energy`]
//! (pair potentials and total energy), [`health`] (divergence detection), [`stability`]
//! (the substep rule), [`standing`] (will a substance stand) and [`tradeoff`] (speed against accuracy).

pub mod energy;
pub mod health;
pub mod measures;
pub mod stability;
pub mod standing;
pub mod tradeoff;
