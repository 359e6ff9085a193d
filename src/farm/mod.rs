//! Running many variants of a scene on a farm: `softsub wedge`.
//!
//! Entry points: [`wedge::Wedge::build`] (every combination of `--set` values),
//! [`manifest::write_wedge`] (the variant scenes, `manifest.json` and, with Slurm, the job
//! scripts of [`slurm`]); [`steps`] holds what both share (the jobs and their frame
//! steps).
//!
//! Layout of `--out DIR`:
//!
//! | path | what |
//! |---|---|
//! | `DIR/scenes/<stem>_<k>.scene` | variant `k` (the scene with its `--set` values) |
//! | `DIR/runs/<stem>_<k>/` | its output folder (`softsub run … --out`; the surface and export steps write here too) |
//! | `DIR/renders/<stem>_<k>/` | its render step's pictures |
//! | `DIR/manifest.json` | every job and every task of the steps after them: values, scene, output folder, command line |
//! | `DIR/slurm/*.sbatch`, `DIR/slurm/submit.sh` | with `--slurm` |
//!
//! Each simulation's command carries `--resume`, so a job that is preempted, cancelled
//! and requeued, or rerun by hand continues from its last complete frame. The steps
//! after the simulations ([`steps::FrameStep`]) give each variant's scene with
//! `--scene`. `DIR` must be new, empty, or this same wedge's (see [`manifest`]).

pub mod manifest;
pub mod slurm;
pub mod steps;
pub mod wedge;
