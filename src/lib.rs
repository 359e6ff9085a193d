//! softsub: a simulator of soft and viscous substances (dough, mud, jelly, honey) after
//! Bonnet (2010), "Intuitive and fast simulation for soft and viscous substances".
//!
//! A substance is a cloud of particles that push and pull each other through sampled
//! force functions, with a damping "viscosity" on neighbours' relative velocity.
//!
//! The tree follows the data, from input to output; no two modules import each other,
//! directly or around a cycle, at any depth down to single files
//! (`tests/integration/module_graph.rs` fails on one):
//!
//! | module | what it holds | entry points |
//! |---|---|---|
//! | [`scene`] | the input: `.scene` parsing, validation, parameter table, generators | [`scene::load_scene`], [`scene::params::PARAMS`] |
//! | [`geometry`] | OBJ meshes and the ray-parity voxelizer | [`geometry::mesh::load_obj`], [`geometry::voxelize::voxelize`] |
//! | [`host`] | what the host allows and how to write to it: the memory this process may still use (`MemAvailable`, `RLIMIT_AS`, cgroup limits), writing a file the user named (atomic, never replacing a symlink or a device) | [`host::memory::memory_limit`], [`host::files::write_user_file`] |
//! | [`simd`] | the portable SIMD layer: instruction-set levels, runtime dispatch, the per-level primitives the CPU kernels use | [`simd::chosen`], [`simd::dispatch`], [`simd::Lanes`] |
//! | [`model`] | what every backend shares: force functions and tables, the hashed grid, walls, the `Real` trait | [`model::forces::InteractionRules`], [`model::grid`] |
//! | [`bodies`] | rigid bodies: state and integration, inertia tensors, impulse contacts | [`bodies::body::RigidBody`] |
//! | [`world`] | a scene resolved into particles, entities, rules and bodies | [`world::World::from_scene`] |
//! | [`backend`] | the [`backend::solver::Solver`] interface, the factory, memory estimates, the CPU backend, the GPU backend, the rigid-body pass both run | [`backend::factory::create_solver`], [`backend::cpu::CpuSolver`], [`backend::gpu::solver::GpuSolver`] |
//! | [`analysis`] | measures, health (divergence), energy, stability rule, speed/accuracy trade-off | [`analysis::tradeoff::runner::run_tradeoff`], [`analysis::stability::assess`] |
//! | [`surface`] | the blobby isosurface of a fluid: soft-object field, volume control, sparse marching cubes, OBJ | [`surface::surface_points`], [`surface::SurfaceSettings::of`] |
//! | [`output`] | frame records and one writer per format (`.sim`, `.pdc`, USD, PLY, VTK, surfaces), atomic, on a background thread | [`output::FrameWriter`] |
//! | [`recorded`] | a recorded run read back: its scene, frames, `A..B` ranges | [`recorded::RecordedRun::open`] |
//! | [`export`] | USD, PLY and VTK files from a recorded run | [`export::export`] |
//! | [`render`] | previews: the impostor renderer, `softsub render`, the live viewer | [`render::job::render_simulated`], [`render::viewer::Session`] |
//! | [`checkpoint`] | the run state file: last complete frame, solver state for `--resume`, versioned and checksummed | [`checkpoint::RunState`] |
//! | [`run`] | the frame loop: solver → health check → writer | [`run::simulate`] |
//! | [`farm`] | `softsub wedge`: variant scenes, manifest, Slurm job arrays | [`farm::wedge::Wedge::build`], [`farm::manifest::write_wedge`] |
//! | `cli` | the command line (clap), logging, the viewer's window; the `cli` feature (on by default: without it the library builds without clap, indicatif, winit, anyhow) | `cli::run` |

pub mod analysis;
pub mod backend;
pub mod bodies;
pub mod checkpoint;
#[cfg(feature = "cli")]
pub mod cli;
pub mod export;
pub mod farm;
pub mod geometry;
pub mod host;
pub mod model;
pub mod output;
pub mod recorded;
pub mod render;
pub mod run;
pub mod scene;
pub mod simd;
pub mod surface;
pub mod world;
