//! Scene builders shared by the integration tests.
#![allow(dead_code)]

pub mod readers;

use softsub::scene::generate::SplitMix64;
use softsub::scene::*;

/// A fluid with the spec's example parameters at the given positions.
pub fn fluid(name: &str, positions: Vec<[f64; 3]>) -> FluidDesc {
    FluidDesc {
        name: name.into(),
        function: ForceFunctionDesc {
            shape: FunctionShape::LennardJones {
                amplitude: 2.0,
                finite_distance: 1.0,
            },
            distance: 1.6,
            minimum_force: -2.0,
            maximum_force: 20.0,
        },
        viscosity: 0.5,
        initial_speed: [0.0; 3],
        particle_size: 1.0,
        colour: [1.0; 3],
        particle_mass: 1.0,
        positions,
        surface: Default::default(),
        pour: Default::default(),
    }
}

/// A scene with no container, the given gravity and fluids.
pub fn scene(gravity: [f64; 3], fluids: Vec<FluidDesc>) -> SceneDesc {
    SceneDesc {
        name: "test".into(),
        frames_per_second: 24.0,
        frames: 24,
        substeps: 8,
        camera: None,
        environment: None,
        gravity,
        interactions: InteractionsDesc::default(),
        fluids,
        objects: Vec::new(),
        sinks: Vec::new(),
        fields: Vec::new(),
    }
}

/// A container of the given size.
pub fn container(width: f64, height: f64, depth: f64) -> EnvironmentDesc {
    EnvironmentDesc {
        width,
        height,
        depth,
        reflective: true,
        normal_attenuation: 0.5,
        tangent_attenuation: 0.9,
    }
}

/// A jittered cubic lattice of `nx × ny × nz` points at `spacing`, from `origin`.
pub fn lattice(
    origin: [f64; 3],
    n: [usize; 3],
    spacing: f64,
    jitter: f64,
    seed: u64,
) -> Vec<[f64; 3]> {
    let mut rng = SplitMix64::new(
        seed.wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407),
    );
    let mut out = Vec::new();
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                let mut p = [
                    origin[0] + i as f64 * spacing,
                    origin[1] + j as f64 * spacing,
                    origin[2] + k as f64 * spacing,
                ];
                for c in p.iter_mut() {
                    *c += (rng.next_f64() * 2.0 - 1.0) * jitter * spacing;
                }
                out.push(p);
            }
        }
    }
    out
}

/// The generator's own SplitMix64 (`softsub::scene::generate`), for reproducible test
/// clouds: `Rng(seed).next()` is uniform in [0, 1).
pub struct Rng(pub u64);
impl Rng {
    /// Uniform in [0, 1): [`SplitMix64::next_f64`] on this state.
    pub fn next(&mut self) -> f64 {
        let mut g = SplitMix64::new(self.0);
        let x = g.next_f64();
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        x
    }
}

/// A GPU context for a GPU test, or `None` with a message when there is no adapter;
/// with `CI` set a missing adapter is a failure (CI installs lavapipe and must never
/// skip the GPU tests).
pub fn gpu_or_skip(what: &str) -> Option<softsub::backend::gpu::context::GpuContext> {
    match softsub::backend::gpu::context::GpuContext::new(false) {
        Ok(ctx) => Some(ctx),
        Err(e) => {
            skip_unless_ci(what, format!("no GPU adapter is usable ({e})"));
            None
        }
    }
}

/// The one skip rule for tests that need something optional (a GPU adapter, a display,
/// a Python package): outside CI print why `what` is skipped; with `CI` set, fail.
pub fn skip_unless_ci(what: &str, why: impl std::fmt::Display) {
    if std::env::var_os("CI").is_some() {
        panic!("CI is set, so {what} must not be skipped: {why}");
    }
    eprintln!("skipping {what}: {why}");
}
