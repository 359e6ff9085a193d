//! Emission: `<Emitter>`s pour their fluid (issue 26; the thesis's 6.2, "a default Maya
//! emitter could pour dynamically soft substances"). Backend-independent, like the rest
//! of `model`: a backend asks [`Emitters::emit`] for the births due at each substep and
//! appends them to its state.
//!
//! Rules:
//! - **Count.** An emitter of `Rate` `R` active from `Start` to `End` has, by time `t`,
//!   given birth to `floor(R · (min(t, End) − Start))` particles (0 before `Start`),
//!   as long as there is room: a birth waits (the count stays owed, and is paid at a
//!   later substep) while the fluid has `MaxParticles` live particles, or when none of
//!   [`ATTEMPTS`] candidate places is free.
//! - **Room.** A candidate place is free when no particle (of any entity, births of the
//!   same substep included) lies closer than the emitter's `MinimumDistance` (default
//!   the fluid's `FiniteDistance`, where its Lennard-Jones force turns repulsive): no
//!   birth starts inside another particle's repulsive core.
//! - **Determinism.** Birth `b`'s candidate `a` of emitter `e` is drawn from a
//!   [`SplitMix64`] seeded by `Seed`, `e`, `b` and `a` alone: the same scene gives the
//!   same particles, whatever the substep at which a birth finally finds room, and a
//!   resumed run draws what the uninterrupted one drew.
//! - **Ids.** New particles take ids from one counter, starting after every particle
//!   of the scene (fluids and objects); an id is never reused (`crate::world`).
//!
//! Entry points: [`Emitters::of`], [`Emitters::emit`], [`due`], [`sample_birth`].

use crate::model::real::Real;
use crate::scene::SceneDesc;
use crate::scene::desc::{EmitterDesc, EmitterShape};
use crate::scene::generate::SplitMix64;
use std::collections::HashMap;

/// Candidate places tried per birth and substep before the birth waits.
pub const ATTEMPTS: u64 = 16;

/// Births due by time `t` (seconds): `floor(Rate · (min(t, End) − Start))`, 0 before
/// `Start`.
pub fn due(e: &EmitterDesc, t: f64) -> u64 {
    if t <= e.start {
        return 0;
    }
    let active = t.min(e.end) - e.start;
    (e.rate * active + 1e-9).floor().max(0.0) as u64
}

/// One emitter of the scene and how many it has given birth to.
#[derive(Debug, Clone, PartialEq)]
pub struct EmitterState {
    pub desc: EmitterDesc,
    /// The fluid's entity (and fluid) index.
    pub entity: u32,
    /// Index among the scene's emitters (file order), for the seeds.
    pub index: u64,
    /// Births so far.
    pub births: u64,
}

/// A particle to append: position (length), velocity (length/time), entity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Birth {
    pub position: [f64; 3],
    pub velocity: [f64; 3],
    pub entity: u32,
}

/// Every emitter of a scene.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Emitters {
    pub list: Vec<EmitterState>,
}

fn mix(seed: u64, e: u64, b: u64, a: u64) -> u64 {
    let mut r = SplitMix64::new(seed ^ 0x5150_4f55_5200_0000);
    let x = r.next_u64() ^ e.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    let mut r = SplitMix64::new(x);
    let x = r.next_u64() ^ b.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    let mut r = SplitMix64::new(x);
    r.next_u64() ^ a.wrapping_mul(0x94d0_49bb_1331_11eb)
}

/// Two unit vectors completing `n` (unit) to an orthonormal basis.
fn basis(n: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let a = if n[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let u = cross(n, a);
    let l = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
    let u = [u[0] / l, u[1] / l, u[2] / l];
    (u, cross(n, u))
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Candidate `attempt` of birth `birth` of emitter `index` (file order): its place and
/// velocity, from the seed alone.
pub fn sample_birth(e: &EmitterDesc, index: u64, birth: u64, attempt: u64) -> ([f64; 3], [f64; 3]) {
    let mut r = SplitMix64::new(mix(e.seed, index, birth, attempt));
    let n = e.direction;
    let (u, w) = basis(n);
    let tau = std::f64::consts::TAU;
    let offset = match e.shape {
        EmitterShape::Point => [0.0; 3],
        EmitterShape::Disc { radius } => {
            let rr = radius * r.next_f64().sqrt();
            let phi = tau * r.next_f64();
            let (s, c) = phi.sin_cos();
            [0, 1, 2].map(|k| rr * (c * u[k] + s * w[k]))
        }
        EmitterShape::Box { size } => [0, 1, 2].map(|k| (r.next_f64() - 0.5) * size[k]),
        EmitterShape::Sphere { radius } => loop {
            let p = [0, 1, 2].map(|_| 2.0 * r.next_f64() - 1.0);
            if p[0] * p[0] + p[1] * p[1] + p[2] * p[2] <= 1.0 {
                break p.map(|c| c * radius);
            }
        },
    };
    let position = [0, 1, 2].map(|k| e.position[k] + offset[k]);
    // Uniform on the spherical cap of half-angle Spread about the direction.
    let cos_max = e.spread.to_radians().cos();
    let cos_t = 1.0 - r.next_f64() * (1.0 - cos_max);
    let sin_t = (1.0 - cos_t * cos_t).max(0.0).sqrt();
    let phi = tau * r.next_f64();
    let (s, c) = phi.sin_cos();
    let dir = [0, 1, 2].map(|k| cos_t * n[k] + sin_t * (c * u[k] + s * w[k]));
    (position, dir.map(|d| d * e.speed))
}

/// The bounding box (length) of where emitter `e` places particles.
fn reach(e: &EmitterDesc) -> ([f64; 3], [f64; 3]) {
    let h = match e.shape {
        EmitterShape::Point => [0.0; 3],
        EmitterShape::Disc { radius } | EmitterShape::Sphere { radius } => [radius; 3],
        EmitterShape::Box { size } => size.map(|s| s / 2.0),
    };
    let pad = e.minimum_distance;
    (
        [0, 1, 2].map(|k| e.position[k] - h[k] - pad),
        [0, 1, 2].map(|k| e.position[k] + h[k] + pad),
    )
}

/// The particles near one emitter, in a hashed grid of cells `MinimumDistance` wide.
struct Near {
    cell: f64,
    min2: f64,
    cells: HashMap<[i64; 3], Vec<[f64; 3]>>,
}

impl Near {
    fn key(&self, p: [f64; 3]) -> [i64; 3] {
        p.map(|c| (c / self.cell).floor() as i64)
    }
    fn insert(&mut self, p: [f64; 3]) {
        let k = self.key(p);
        self.cells.entry(k).or_default().push(p);
    }
    fn free(&self, p: [f64; 3]) -> bool {
        let k = self.key(p);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(list) = self.cells.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) {
                        for q in list {
                            let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
                            if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < self.min2 {
                                return false;
                            }
                        }
                    }
                }
            }
        }
        true
    }
}

impl Emitters {
    /// The scene's emitters, in file order (fluid by fluid); fluid `i` is entity `i`.
    pub fn of(scene: &SceneDesc) -> Emitters {
        let mut list = Vec::new();
        for (f, fluid) in scene.fluids.iter().enumerate() {
            for e in &fluid.pour.emitters {
                list.push(EmitterState {
                    desc: e.clone(),
                    entity: f as u32,
                    index: list.len() as u64,
                    births: 0,
                });
            }
        }
        Emitters { list }
    }

    /// Whether there is no emitter.
    pub fn is_empty(&self) -> bool {
        self.list.is_empty()
    }

    /// The births due by time `t` (seconds), appended to `out`, given the current
    /// particles `pos` (length, any order) and each fluid's live count `live` (updated)
    /// and limit `max` (`None`: none), at most `budget` births in all (the ids left to
    /// give). See the module documentation for the rules.
    pub fn emit<T: Real>(
        &mut self,
        t: f64,
        pos: &[[T; 3]],
        live: &mut [u32],
        max: &[Option<u32>],
        budget: u64,
        out: &mut Vec<Birth>,
    ) {
        for e in &mut self.list {
            let owed = due(&e.desc, t).saturating_sub(e.births);
            if owed == 0 {
                continue;
            }
            let f = e.entity as usize;
            let md = e.desc.minimum_distance;
            let mut near = Near {
                cell: md,
                min2: md * md,
                cells: HashMap::new(),
            };
            let (lo, hi) = reach(&e.desc);
            for p in pos {
                let p = p.map(|c| c.f64());
                if (0..3).all(|k| p[k] >= lo[k] && p[k] <= hi[k]) {
                    near.insert(p);
                }
            }
            for b in &out[..] {
                near.insert(b.position);
            }
            'births: for _ in 0..owed {
                if max[f].is_some_and(|m| live[f] >= m) || out.len() as u64 >= budget {
                    break;
                }
                for a in 0..ATTEMPTS {
                    let (p, v) = sample_birth(&e.desc, e.index, e.births, a);
                    if near.free(p) {
                        near.insert(p);
                        out.push(Birth {
                            position: p,
                            velocity: v,
                            entity: e.entity,
                        });
                        e.births += 1;
                        live[f] += 1;
                        continue 'births;
                    }
                }
                // No room this substep: the birth waits.
                break;
            }
        }
    }
}
