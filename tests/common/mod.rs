//! Scene builders shared by the integration tests.
#![allow(dead_code)]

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
    let mut rng = Rng(seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407));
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
                    *c += (rng.next() * 2.0 - 1.0) * jitter * spacing;
                }
                out.push(p);
            }
        }
    }
    out
}

/// SplitMix64, for reproducible test clouds.
pub struct Rng(pub u64);
impl Rng {
    /// Uniform in [0, 1).
    pub fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}
