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
//!   [`ATTEMPTS`] candidate places is free; births still owed at the first substep
//!   that starts at or after `End` are dropped (an emitter pours nothing after its
//!   `End`). With `<Key>`s the `R · (…)` is the integral
//!   of the keyed rate (linear between rate keys, held outside them) over the times the
//!   emitter is active (from `Start` to `End`, switched by `Active` keys): exact, from
//!   the time alone ([`emitted`]). A speed-driven emitter (`RatePerDistance` `D`, on an
//!   `<Object>`) adds `D · s`, `s` the distance its body's centre of mass has moved while
//!   active, summed over the substeps ([`Emitters::track`]); the sum is inside one floor.
//! - **Surfaces.** A `Mesh` or `Object` emitter places a birth uniformly by area on its
//!   triangles ([`Surface`]), `Offset` out along the triangle's outward normal; its
//!   velocity is `Speed` along that normal (or `Direction`, if given) within the
//!   `Spread` cone. An `Object` emitter's surface is in its body's frame, placed where the
//!   body is at the substep ([`Pose`], given by the backend through
//!   [`Emitters::attach_body`] and [`Emitters::track`]); a birth gains `InheritVelocity`
//!   times the body's velocity `v + ω × r` at its place.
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
//! Entry points: [`Emitters::of`], [`Emitters::attach_body`], [`Emitters::track`],
//! [`Emitters::emit`], [`due`], [`most_due`], [`emitted`], [`sample_birth`],
//! [`EmitterState::sample`], [`EmitterState::room`], [`EmitterState::may_emit`],
//! [`Surface::of`].

use crate::geometry::mesh::Mesh;
use crate::model::real::Real;
use crate::model::{SCAN_BLOCK, any_in_boxes};
use crate::scene::SceneDesc;
use crate::scene::desc::{EmitterDesc, EmitterShape};
use crate::scene::generate::SplitMix64;
use glam::{DQuat, DVec3};
use std::collections::HashMap;
use std::sync::Arc;

/// Candidate places tried per birth and substep before the birth waits.
pub const ATTEMPTS: u64 = 16;

/// The rate (particles/time) at time `t` (seconds): linear between the keys that give a
/// rate, held before the first and after the last; `Rate` without such keys.
pub fn rate_at(e: &EmitterDesc, t: f64) -> f64 {
    let mut knots = e.keys.iter().filter_map(|k| k.rate.map(|r| (k.time, r)));
    let Some(mut prev) = knots.next() else {
        return e.rate;
    };
    if t <= prev.0 {
        return prev.1;
    }
    for k in knots {
        if t <= k.0 {
            let f = (t - prev.0) / (k.0 - prev.0);
            return prev.1 + f * (k.1 - prev.1);
        }
        prev = k;
    }
    prev.1
}

/// Whether the keys leave the emitter on at time `t` (seconds): the last key at or
/// before `t` that gives `Active`; on before the first.
pub fn active_at(e: &EmitterDesc, t: f64) -> bool {
    e.keys
        .iter()
        .filter(|k| k.time <= t)
        .filter_map(|k| k.active)
        .next_back()
        .unwrap_or(true)
}

/// Particles owed by the rate alone by time `t` (seconds), before the floor: the
/// integral of [`rate_at`] over `[Start, min(t, End)]` where [`active_at`]; exact (the
/// rate is linear between key times).
pub fn emitted(e: &EmitterDesc, t: f64) -> f64 {
    let (a, b) = (e.start, t.min(e.end));
    if b <= a {
        return 0.0;
    }
    if e.keys.is_empty() {
        return e.rate * (b - a);
    }
    let mut sum = 0.0;
    let mut p = a;
    let inner = e.keys.iter().map(|k| k.time).filter(|&k| k > a && k < b);
    for q in inner.chain(std::iter::once(b)) {
        if active_at(e, p) {
            sum += 0.5 * (rate_at(e, p) + rate_at(e, q)) * (q - p);
        }
        p = q;
    }
    sum
}

/// Births due by time `t` (seconds) from the rate: `floor(Rate · (min(t, End) − Start))`,
/// 0 before `Start`; with keys, the floor of [`emitted`]. A speed-driven emitter owes
/// more as its body moves ([`EmitterState::due`]).
pub fn due(e: &EmitterDesc, t: f64) -> u64 {
    if t <= e.start {
        return 0;
    }
    if e.keys.is_empty() {
        let active = t.min(e.end) - e.start;
        return (e.rate * active + 1e-9).floor().max(0.0) as u64;
    }
    (emitted(e, t) + 1e-9).floor().max(0.0) as u64
}

/// The most births emitter `e` can owe by time `t` (seconds), known before the run:
/// [`due`], or `u64::MAX` for a speed-driven emitter (its fluid's `MaxParticles`
/// bounds it; the parser requires one).
pub fn most_due(e: &EmitterDesc, t: f64) -> u64 {
    if e.rate_per_distance > 0.0 {
        u64::MAX
    } else {
        due(e, t)
    }
}

/// A rigid body's pose and velocity at a substep, for the emitters on its surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Centre of mass (length).
    pub position: DVec3,
    /// Body to world.
    pub orientation: DQuat,
    /// Velocity of the centre of mass (length/time).
    pub linear_velocity: DVec3,
    /// Angular velocity (radians/time, world space).
    pub angular_velocity: DVec3,
}

impl Pose {
    /// World place of a body-space point (length, relative to the centre of mass).
    fn place(&self, local: [f64; 3]) -> [f64; 3] {
        (self.position + self.orientation * DVec3::from_array(local)).to_array()
    }
    /// The body's velocity (length/time) at world point `p`: `v + ω × (p − x)`.
    fn velocity_at(&self, p: [f64; 3]) -> [f64; 3] {
        let r = DVec3::from_array(p) - self.position;
        (self.linear_velocity + self.angular_velocity.cross(r)).to_array()
    }
}

/// A triangle surface to emit from, sampled uniformly by area: each triangle's corners
/// (length), unit outward normal (from its counter-clockwise winding) and the running
/// sum of the areas (length²). Zero-area triangles are never drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct Surface {
    triangles: Vec<[[f64; 3]; 3]>,
    normals: Vec<[f64; 3]>,
    cumulative: Vec<f64>,
    area: f64,
}

impl Surface {
    /// The surface of `mesh` with each vertex mapped by `place` (a placement in the
    /// world or a body's frame); `None` when it has no area.
    pub fn of(mesh: &Mesh, place: impl Fn([f64; 3]) -> [f64; 3]) -> Option<Surface> {
        let v: Vec<[f64; 3]> = mesh.vertices.iter().map(|&p| place(p)).collect();
        let mut s = Surface {
            triangles: Vec::with_capacity(mesh.triangles.len()),
            normals: Vec::with_capacity(mesh.triangles.len()),
            cumulative: Vec::with_capacity(mesh.triangles.len()),
            area: 0.0,
        };
        for t in &mesh.triangles {
            let [a, b, c] = t.map(|i| v.get(i as usize).copied().unwrap_or([0.0; 3]));
            let n = cross(sub(b, a), sub(c, a));
            let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            if !(l > 0.0 && l.is_finite()) {
                continue;
            }
            s.area += 0.5 * l;
            s.triangles.push([a, b, c]);
            s.normals.push(n.map(|x| x / l));
            s.cumulative.push(s.area);
        }
        (s.area > 0.0).then_some(s)
    }

    /// Total area (length²).
    pub fn area(&self) -> f64 {
        self.area
    }

    /// Distance (length) from `p` to the nearest triangle (tests, checks).
    pub fn distance(&self, p: [f64; 3]) -> f64 {
        self.triangles
            .iter()
            .map(|t| point_triangle_distance(p, t))
            .fold(f64::INFINITY, f64::min)
    }

    /// A point uniform by area and its triangle's normal: three draws of `r`.
    fn sample(&self, r: &mut SplitMix64) -> ([f64; 3], [f64; 3]) {
        let u = r.next_f64() * self.area;
        let k = self
            .cumulative
            .partition_point(|&c| c <= u)
            .min(self.triangles.len() - 1);
        let [a, b, c] = self.triangles[k];
        let s = r.next_f64().sqrt();
        let t = r.next_f64();
        let p = [0, 1, 2].map(|i| a[i] * (1.0 - s) + b[i] * (s * (1.0 - t)) + c[i] * (s * t));
        (p, self.normals[k])
    }

    /// Bounding box (length) of the corners, each placed by `place`.
    fn bounds(&self, place: impl Fn([f64; 3]) -> [f64; 3]) -> ([f64; 3], [f64; 3]) {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in self.triangles.iter().flatten() {
            let p = place(*p);
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        (lo, hi)
    }
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Distance (length) from `p` to the triangle `t` (Ericson, Real-Time Collision
/// Detection, 5.1.5: the closest point by Voronoi region).
fn point_triangle_distance(p: [f64; 3], t: &[[f64; 3]; 3]) -> f64 {
    let [a, b, c] = *t;
    let (ab, ac, ap) = (sub(b, a), sub(c, a), sub(p, a));
    let at = |u: f64, v: f64| [0, 1, 2].map(|k| a[k] + u * ab[k] + v * ac[k]);
    let dist = |q: [f64; 3]| dot(sub(p, q), sub(p, q)).sqrt();
    let (d1, d2) = (dot(ab, ap), dot(ac, ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return dist(a);
    }
    let bp = sub(p, b);
    let (d3, d4) = (dot(ab, bp), dot(ac, bp));
    if d3 >= 0.0 && d4 <= d3 {
        return dist(b);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return dist(at(d1 / (d1 - d3), 0.0));
    }
    let cp = sub(p, c);
    let (d5, d6) = (dot(ab, cp), dot(ac, cp));
    if d6 >= 0.0 && d5 <= d6 {
        return dist(c);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return dist(at(0.0, d2 / (d2 - d6)));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return dist([0, 1, 2].map(|k| b[k] + w * (c[k] - b[k])));
    }
    let denom = 1.0 / (va + vb + vc);
    dist(at(vb * denom, vc * denom))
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
    /// `Mesh` (world space) and `Object` (body space, from [`Emitters::attach_body`])
    /// shapes: the surface; `None` for the other shapes, and for an `Object` emitter
    /// no body was attached to (it does not emit).
    pub surface: Option<Arc<Surface>>,
    /// `Object` shape: the body at the current substep ([`Emitters::track`]).
    pub pose: Option<Pose>,
    /// `Object` shape: distance (length) its body's centre of mass has moved while the
    /// emitter was active, summed over the substeps (saved with the solver's state).
    pub distance: f64,
    /// `Object` shape: the centre of mass (length) at the last [`Emitters::track`]
    /// (saved with the solver's state).
    pub last: [f64; 3],
}

impl EmitterState {
    /// Whether the emitter follows a body (`Object` shape): its [`Self::distance`] and
    /// [`Self::last`] are state a resumed run needs.
    pub fn tracks(&self) -> bool {
        matches!(self.desc.shape, EmitterShape::Object { .. })
    }

    /// Births due by time `t` (seconds): [`due`]'s count, plus `RatePerDistance` times
    /// the distance moved, inside one floor.
    pub fn due(&self, t: f64) -> u64 {
        if self.desc.rate_per_distance == 0.0 {
            return due(&self.desc, t);
        }
        if t <= self.desc.start {
            return 0;
        }
        let n = emitted(&self.desc, t) + self.desc.rate_per_distance * self.distance;
        (n + 1e-9).floor().max(0.0) as u64
    }

    /// Candidate `attempt` of birth `birth`: its place (length) and velocity
    /// (length/time), from the seed, the surface and the body's pose alone.
    pub fn sample(&self, birth: u64, attempt: u64) -> ([f64; 3], [f64; 3]) {
        sample(
            &self.desc,
            self.surface.as_deref(),
            self.pose.as_ref(),
            self.index,
            birth,
            attempt,
        )
    }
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
    /// The substep (seconds): an emitter gives no birth at a substep that starts at or
    /// after its `End`. [`Self::of`] takes the scene's; a run whose substeps the
    /// command line changes sets its own (`World::dt`).
    pub dt: f64,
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
/// velocity, from the seed alone. A `Mesh` emitter's surface is built for the call (use
/// [`EmitterState::sample`] in a loop); an `Object` emitter needs its body
/// ([`EmitterState::sample`]): here it is placed as if its surface were a point at
/// `Position`.
pub fn sample_birth(e: &EmitterDesc, index: u64, birth: u64, attempt: u64) -> ([f64; 3], [f64; 3]) {
    let surface = match &e.shape {
        EmitterShape::Mesh { mesh, .. } => Surface::of(mesh, |p| p),
        _ => None,
    };
    sample(e, surface.as_ref(), None, index, birth, attempt)
}

fn sample(
    e: &EmitterDesc,
    surface: Option<&Surface>,
    pose: Option<&Pose>,
    index: u64,
    birth: u64,
    attempt: u64,
) -> ([f64; 3], [f64; 3]) {
    let mut r = SplitMix64::new(mix(e.seed, index, birth, attempt));
    let tau = std::f64::consts::TAU;
    let (position, n) = match (&e.shape, surface) {
        (EmitterShape::Mesh { .. } | EmitterShape::Object { .. }, Some(s)) => {
            let (p, n) = s.sample(&mut r);
            let (p, n) = match pose {
                Some(q) => (
                    q.place(p),
                    (q.orientation * DVec3::from_array(n)).to_array(),
                ),
                None => (p, n),
            };
            let p = [0, 1, 2].map(|k| p[k] + e.offset * n[k]);
            (p, if e.along_normal { n } else { e.direction })
        }
        _ => {
            let n = e.direction;
            let (u, w) = basis(n);
            let offset = match e.shape {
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
                _ => [0.0; 3],
            };
            ([0, 1, 2].map(|k| e.position[k] + offset[k]), n)
        }
    };
    let (u, w) = basis(n);
    // Uniform on the spherical cap of half-angle Spread about the direction.
    let cos_max = e.spread.to_radians().cos();
    let cos_t = 1.0 - r.next_f64() * (1.0 - cos_max);
    let sin_t = (1.0 - cos_t * cos_t).max(0.0).sqrt();
    let phi = tau * r.next_f64();
    let (s, c) = phi.sin_cos();
    let dir = [0, 1, 2].map(|k| cos_t * n[k] + sin_t * (c * u[k] + s * w[k]));
    let mut v = dir.map(|d| d * e.speed);
    if let Some(q) = pose.filter(|_| e.inherit_velocity != 0.0) {
        let b = q.velocity_at(position);
        v = [0, 1, 2].map(|k| v[k] + e.inherit_velocity * b[k]);
    }
    (position, v)
}

impl EmitterState {
    /// The box (lower and upper corner, length) outside which no particle bears on
    /// this emitter's room test ([`Emitters::emit`] looks only at the positions in it,
    /// boundary included): where it places particles, grown by `MinimumDistance`; for
    /// an `Object` emitter, at its body's current pose.
    pub fn room(&self) -> ([f64; 3], [f64; 3]) {
        reach(self)
    }

    /// Whether [`Emitters::emit`] at time `t` (seconds) may give this emitter a birth,
    /// its fluid's limit aside: it owes one and `t` is within its `End` (`dt`: the
    /// substep, seconds). Where this is false, `emit` reads no position for it.
    pub fn may_emit(&self, t: f64, dt: f64) -> bool {
        if self.tracks() && (self.surface.is_none() || self.pose.is_none()) {
            // An Object emitter no backend gave a body to.
            return false;
        }
        // After `End`, births still owed (they found no room) are dropped.
        let end = self.desc.end;
        if end.is_finite() && t - dt >= end - 1e-9 * (1.0 + end.abs()) {
            return false;
        }
        self.due(t) > self.births
    }
}

/// The bounding box (length) of where emitter `e` places particles.
fn reach(e: &EmitterState) -> ([f64; 3], [f64; 3]) {
    let d = &e.desc;
    let pad = d.minimum_distance;
    let (lo, hi) = match (&e.surface, &d.shape) {
        (Some(s), _) => {
            let (lo, hi) = match &e.pose {
                Some(q) => s.bounds(|p| q.place(p)),
                None => s.bounds(|p| p),
            };
            let o = d.offset;
            (lo.map(|c| c - o), hi.map(|c| c + o))
        }
        (None, shape) => {
            let h = match *shape {
                EmitterShape::Disc { radius } | EmitterShape::Sphere { radius } => [radius; 3],
                EmitterShape::Box { size } => size.map(|s| s / 2.0),
                _ => [0.0; 3],
            };
            (
                [0, 1, 2].map(|k| d.position[k] - h[k]),
                [0, 1, 2].map(|k| d.position[k] + h[k]),
            )
        }
    };
    (lo.map(|c| c - pad), hi.map(|c| c + pad))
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
                let surface = match &e.shape {
                    EmitterShape::Mesh { mesh, .. } => Surface::of(mesh, |p| p).map(Arc::new),
                    _ => None,
                };
                list.push(EmitterState {
                    desc: e.clone(),
                    entity: f as u32,
                    index: list.len() as u64,
                    births: 0,
                    surface,
                    pose: None,
                    distance: 0.0,
                    last: [0.0; 3],
                });
            }
        }
        Emitters {
            list,
            dt: 1.0 / (scene.frames_per_second * scene.substeps.max(1) as f64),
        }
    }

    /// Whether there is no emitter.
    pub fn is_empty(&self) -> bool {
        self.list.is_empty()
    }

    /// Whether an emitter follows a body ([`EmitterState::tracks`]): the backend then
    /// calls [`Self::track`] at each substep.
    pub fn tracks(&self) -> bool {
        self.list.iter().any(EmitterState::tracks)
    }

    /// The boxes (lower and upper corners, length) outside which [`Self::emit`] needs
    /// no particle, one an emitter: where its births may land, grown by its
    /// `MinimumDistance`. `None` where one moves with a body ([`Self::tracks`]): its
    /// box moves too.
    pub fn reaches(&self) -> Option<Vec<[[f64; 3]; 2]>> {
        if self.tracks() {
            return None;
        }
        Some(
            self.list
                .iter()
                .map(|e| {
                    let (lo, hi) = e.room();
                    [lo, hi]
                })
                .collect(),
        )
    }

    /// Gives the emitters on `<Object>` number `object` (scene order) its surface:
    /// `mesh` (object space, unscaled) scaled by `scale` and moved by `origin_offset`
    /// (length: the object's origin relative to its centre of mass, body frame), and
    /// its pose as the run starts.
    pub fn attach_body(
        &mut self,
        object: usize,
        mesh: &Mesh,
        scale: f64,
        origin_offset: [f64; 3],
        pose: Pose,
    ) {
        let on_it = |e: &EmitterState| matches!(e.desc.shape, EmitterShape::Object { object: o, .. } if o == object);
        if !self.list.iter().any(on_it) {
            return;
        }
        let place = |v: [f64; 3]| [0, 1, 2].map(|k| v[k] * scale + origin_offset[k]);
        let surface = Surface::of(mesh, place).map(Arc::new);
        for e in self.list.iter_mut().filter(|e| on_it(e)) {
            e.surface = surface.clone();
            e.pose = Some(pose);
            e.last = pose.position.to_array();
        }
    }

    /// The bodies where they are at the start of the substep that ends at time `t`
    /// (seconds), `poses[k]` for `<Object>` `k`: each `Object` emitter takes its body's
    /// pose and, while active over the substep (at `t`), adds the distance its centre of
    /// mass moved since the last call.
    pub fn track(&mut self, t: f64, poses: &[Pose]) {
        for e in &mut self.list {
            let EmitterShape::Object { object, .. } = e.desc.shape else {
                continue;
            };
            let Some(q) = poses.get(object) else {
                continue;
            };
            let x = q.position.to_array();
            let d = &e.desc;
            if t > d.start && t <= d.end && active_at(d, t) {
                let step = sub(x, e.last);
                e.distance += dot(step, step).sqrt();
            }
            e.last = x;
            e.pose = Some(*q);
        }
    }

    /// The births due by time `t` (seconds), appended to `out`, given the current
    /// particles `pos` (length, any order; those outside every box of
    /// [`Self::reaches`] may be left out) and each fluid's live count `live` (updated)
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
            if !e.may_emit(t, self.dt) {
                continue;
            }
            let owed = e.due(t).saturating_sub(e.births);
            let f = e.entity as usize;
            let full = |live: &[u32], out: &Vec<Birth>| {
                max[f].is_some_and(|m| live[f] >= m) || out.len() as u64 >= budget
            };
            if owed == 0 || full(live, out) {
                // Nothing to give this substep: no neighbours to gather.
                continue;
            }
            let md = e.desc.minimum_distance;
            let mut near = Near {
                cell: md,
                min2: md * md,
                cells: HashMap::new(),
            };
            // The particles within the births' reach: whole blocks tested at once,
            // then the places of the blocks that hold one.
            let (lo, hi) = reach(e);
            for block in pos.chunks(SCAN_BLOCK) {
                if !any_in_boxes(&[[lo, hi]], block) {
                    continue;
                }
                for p in block {
                    let p = p.map(|c| c.f64());
                    if (0..3).all(|k| p[k] >= lo[k] && p[k] <= hi[k]) {
                        near.insert(p);
                    }
                }
            }
            for b in &out[..] {
                near.insert(b.position);
            }
            'births: for _ in 0..owed {
                if full(live, out) {
                    break;
                }
                for a in 0..ATTEMPTS {
                    let (p, v) = e.sample(e.births, a);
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
