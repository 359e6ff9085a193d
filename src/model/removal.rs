//! Removal: `<Sink>`s and lifespans take particles out of a run (issue 26).
//! Backend-independent: a backend asks [`Removal::removes`] about each of its particles
//! at the start of a substep and compacts its arrays, survivors in their order.
//!
//! - A **sink** removes the particles of its fluids that are in it at the start of a
//!   substep: behind a plane (`(x − Position) · Normal < 0`), or inside a box or a
//!   sphere (boundary included).
//! - A **lifespan** removes a particle at the first substep that starts at or after
//!   its birth plus its lifespan: `Lifespan + LifespanSpread · (2u − 1)`, `u` in
//!   `[0, 1)` drawn by [`SplitMix64`] from `LifespanSeed` and the particle's id, so
//!   the same particle always lives as long (resumed runs too). The scene's own
//!   particles are born at time 0.
//!
//! Entry points: [`Removal::of`], [`Removal::removes`], [`Removal::lifespan`],
//! [`in_sink`].

use crate::scene::SceneDesc;
use crate::scene::desc::{SinkDesc, SinkShape};
use crate::scene::generate::SplitMix64;

/// Whether `x` (length) is in sink `s`.
pub fn in_sink(s: &SinkDesc, x: [f64; 3]) -> bool {
    let d = [
        x[0] - s.position[0],
        x[1] - s.position[1],
        x[2] - s.position[2],
    ];
    match s.shape {
        SinkShape::Plane { normal } => d[0] * normal[0] + d[1] * normal[1] + d[2] * normal[2] < 0.0,
        SinkShape::Box { size } => (0..3).all(|k| d[k].abs() <= size[k] / 2.0),
        SinkShape::Sphere { radius } => d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= radius * radius,
    }
}

/// A fluid's lifespan rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lifespan {
    /// Seconds.
    pub mean: f64,
    /// Seconds.
    pub spread: f64,
    pub seed: u64,
}

/// The scene's sinks and lifespans.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Removal {
    /// By entity (fluids first): the sinks that act on it.
    pub sinks: Vec<Vec<SinkDesc>>,
    /// By entity: its lifespan rule, if any.
    pub lifespans: Vec<Option<Lifespan>>,
}

impl Removal {
    /// The rules of `scene`, over `entities` entities (fluids first; objects have none).
    pub fn of(scene: &SceneDesc, entities: usize) -> Removal {
        let mut sinks = vec![Vec::new(); entities];
        for s in &scene.sinks {
            for &f in &s.fluids {
                if let Some(list) = sinks.get_mut(f) {
                    list.push(s.clone());
                }
            }
        }
        let mut lifespans = vec![None; entities];
        for (f, fluid) in scene.fluids.iter().enumerate() {
            if let Some(mean) = fluid.pour.lifespan {
                lifespans[f] = Some(Lifespan {
                    mean,
                    spread: fluid.pour.lifespan_spread,
                    seed: fluid.pour.lifespan_seed,
                });
            }
        }
        Removal { sinks, lifespans }
    }

    /// Whether nothing is ever removed.
    pub fn is_empty(&self) -> bool {
        self.sinks.iter().all(Vec::is_empty) && self.lifespans.iter().all(Option::is_none)
    }

    /// The lifespan (seconds) of particle `id` under `l`.
    pub fn lifespan(l: &Lifespan, id: u32) -> f64 {
        if l.spread == 0.0 {
            return l.mean;
        }
        let mut r = SplitMix64::new(l.seed ^ (id as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
        r.next_u64();
        l.mean + l.spread * (2.0 * r.next_f64() - 1.0)
    }

    /// Whether the particle `id` of entity `entity`, at `x` (length), born at `birth`
    /// (seconds), is removed at the start of the substep at time `t` (seconds).
    pub fn removes(&self, entity: u32, id: u32, x: [f64; 3], birth: f64, t: f64) -> bool {
        let e = entity as usize;
        if let Some(Some(l)) = self.lifespans.get(e)
            && t - birth >= Self::lifespan(l, id)
        {
            return true;
        }
        self.sinks
            .get(e)
            .is_some_and(|list| list.iter().any(|s| in_sink(s, x)))
    }
}
