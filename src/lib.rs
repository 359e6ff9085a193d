//! softsub: a simulator of soft and viscous substances (dough, mud, jelly, honey) after
//! Bonnet (2010), "Intuitive and fast simulation for soft and viscous substances".
//!
//! A substance is a cloud of particles that push and pull each other through sampled
//! force functions, with a damping "viscosity" on neighbours' relative velocity.
//!
//! Entry points:
//! - [`scene::load_scene`]: read and validate a `.scene` file into a [`scene::SceneDesc`];
//! - [`world::World::from_scene`]: resolve it into the world model every backend shares;
//! - [`solver::create_solver`]: a CPU ([`cpu_solver::CpuSolver`]) or GPU backend behind
//!   one [`solver::Solver`] interface;
//! - [`run::simulate`]: the frame loop that records `.sim`/`.pdc` frames through
//!   [`output::FrameWriter`];
//! - [`tradeoff::run_tradeoff`]: speed against accuracy over a grid of settings;
//! - [`cli::run`]: the command line.

pub mod cli;
pub mod cpu_solver;
pub mod diagnostics;
pub mod forces;
pub mod gpu;
pub mod grid;
pub mod logging;
pub mod mesh;
pub mod output;
pub mod rigid_body;
pub mod rigid_pass;
pub mod run;
pub mod scene;
pub mod solver;
pub mod stability;
pub mod surface;
pub mod tradeoff;
pub mod voxelize;
pub mod world;
