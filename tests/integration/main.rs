//! The integration tests, one binary: each module beside this file
//! was a test binary of its own, each linking the whole crate. One binary links it once;
//! a part runs on its own with a filter, `cargo test --release --test integration cli::`.
//! `common` holds the scene builders, the skip rule and the independent readers they
//! share.
//!
//! The tests run in one process, in parallel: none sets an environment variable or
//! changes the current directory (a child `Command` gets its own), and each writes
//! into its own temporary folder.

mod common;

mod blender;
mod bodies_in_scenes;
mod cli;
mod extremes;
mod figures;
mod forces_brute_force;
mod fuzz_scenes;
mod gpu_bodies;
mod gpu_compact;
mod gpu_conformance;
mod gpu_count;
mod gpu_held;
mod gpu_layout;
mod gpu_neighbours;
mod gpu_pour;
mod gpu_resume;
mod gpu_scenes;
mod grid;
mod held;
mod hostile;
mod interop;
mod long_runs;
mod memory;
mod module_graph;
mod output_formats;
mod physics;
mod pour;
mod pour_outputs;
mod pour_shapes;
mod readme;
mod recorded;
mod render;
mod rigid_bodies;
mod scene_validation;
mod slurm_wedge;
mod stability;
mod surface;
mod tradeoff;
mod verlet;
mod viewer;
