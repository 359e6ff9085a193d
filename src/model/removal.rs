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
//! A backend scanning every particle at every substep pays for the lifespans' random
//! draws whether or not anyone dies: [`Deaths`] queues each particle's death time so
//! that a substep asks only the particles due then (the same rule decides), and
//! [`Removal::in_sinks`] is the sinks' part of the rule alone, behind a test against
//! the sinks' bounding boxes ([`Removal::near_sinks`]).
//!
//! Entry points: [`Removal::of`], [`Removal::removes`], [`Removal::in_sinks`],
//! [`Removal::near_sinks`],
//! [`Removal::lifespan`], [`in_sink`], [`sink_box`], [`Deaths`].

use crate::scene::SceneDesc;
use crate::scene::desc::{SinkDesc, SinkShape};
use crate::scene::generate::SplitMix64;
use std::cmp::{Ordering, Reverse};
use std::collections::BinaryHeap;

/// Whether `x` (length) is in sink `s`.
#[inline]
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
    /// Boxes (lower and upper corner, length) holding every sink, a little grown, for
    /// [`Self::near_sinks`]; `None` when a plane sink (unbounded) acts.
    pub reach: Option<Vec<[[f64; 3]; 2]>>,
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
        let reach = reach_of(&scene.sinks);
        Removal {
            sinks,
            lifespans,
            reach,
        }
    }

    /// Whether `x` (length) may be in a sink: `false` only where [`Self::in_sinks`] is
    /// `false` for every entity (outside every sink's box in [`Self::reach`]), a few
    /// comparisons against that test's sums.
    #[inline]
    pub fn near_sinks(&self, x: [f64; 3]) -> bool {
        match &self.reach {
            None => true,
            Some(boxes) => boxes
                .iter()
                .any(|[lo, hi]| (0..3).all(|c| x[c] >= lo[c] && x[c] <= hi[c])),
        }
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
        self.in_sinks(entity, x)
    }

    /// Whether a particle of entity `entity` at `x` (length) is in one of the sinks
    /// acting on that entity: [`Self::removes`] without the lifespans.
    #[inline]
    pub fn in_sinks(&self, entity: u32, x: [f64; 3]) -> bool {
        self.sinks
            .get(entity as usize)
            .is_some_and(|list| list.iter().any(|s| in_sink(s, x)))
    }

    /// Whether a sink acts on entity `entity`.
    pub fn has_sinks(&self, entity: u32) -> bool {
        self.sinks
            .get(entity as usize)
            .is_some_and(|l| !l.is_empty())
    }

    /// Whether any sink acts on any entity.
    pub fn any_sinks(&self) -> bool {
        self.sinks.iter().any(|l| !l.is_empty())
    }
}

/// [`Removal::reach`] of `sinks`.
fn reach_of(sinks: &[SinkDesc]) -> Option<Vec<[[f64; 3]; 2]>> {
    sinks
        .iter()
        .filter(|s| !s.fluids.is_empty())
        .map(sink_box)
        .collect()
}

/// The box (lower and upper corner, length) holding every point [`in_sink`] takes for
/// sink `s`, a little grown (one of [`Removal::reach`]'s); `None` for a plane.
pub fn sink_box(s: &SinkDesc) -> Option<[[f64; 3]; 2]> {
    let half = match s.shape {
        SinkShape::Plane { .. } => return None,
        SinkShape::Box { size } => size.map(|h| h / 2.0),
        SinkShape::Sphere { radius } => [radius; 3],
    };
    // Grown past the rounding of `in_sink`'s differences and sums.
    let grow = |c: usize| half[c] * (1.0 + 1e-9) + 1e-9 * (1.0 + s.position[c].abs());
    Some([
        std::array::from_fn(|c| s.position[c] - grow(c)),
        std::array::from_fn(|c| s.position[c] + grow(c)),
    ])
}

/// One particle's death to come in [`Deaths`].
#[derive(Debug, Clone, Copy)]
struct Due {
    /// `birth + lifespan` (seconds): the order, and when to ask the rule.
    at: f64,
    id: u32,
    entity: u32,
    /// Seconds.
    birth: f64,
}

impl PartialEq for Due {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for Due {}
impl PartialOrd for Due {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Due {
    fn cmp(&self, o: &Self) -> Ordering {
        self.at.total_cmp(&o.at).then(self.id.cmp(&o.id))
    }
}

/// The lifespans' deaths to come, earliest first: every particle with a lifespan is
/// pushed once ([`Self::push`], at its birth or the run's start), and
/// [`Self::due`] hands out, at each substep, the ids the lifespan rule
/// ([`Removal::removes`]'s, exactly) removes then, so that a backend scans its
/// particles for lifespans only at substeps where one dies. A particle that a sink
/// took first stays queued until its time and is then named in vain (the backend finds
/// no such particle): its death is harmless, and a queue rebuilt from the live
/// particles ([`Self::of_live`], a resumed run) names the same survivors.
#[derive(Debug, Clone, Default)]
pub struct Deaths {
    heap: BinaryHeap<Reverse<Due>>,
    retry: Vec<Due>,
}

impl Deaths {
    /// The queue of `live` particles (id, entity, birth time in seconds).
    pub fn of_live(removal: &Removal, live: impl IntoIterator<Item = (u32, u32, f64)>) -> Deaths {
        let mut d = Deaths::default();
        for (id, entity, birth) in live {
            d.push(removal, id, entity, birth);
        }
        d
    }

    /// Queues particle `id` of `entity`, born at `birth` (seconds), if its entity has
    /// a lifespan.
    pub fn push(&mut self, removal: &Removal, id: u32, entity: u32, birth: f64) {
        if let Some(Some(l)) = removal.lifespans.get(entity as usize) {
            let at = birth + Removal::lifespan(l, id);
            self.heap.push(Reverse(Due {
                at,
                id,
                entity,
                birth,
            }));
        }
    }

    /// Particles queued (the live ones with a lifespan, and the ones sinks took early).
    pub fn len(&self) -> usize {
        self.heap.len()
    }

    /// Whether none is queued.
    pub fn is_empty(&self) -> bool {
        self.heap.is_empty()
    }

    /// Appends to `out`, ascending, the ids the lifespan rule removes at the start of
    /// the substep at time `t` (seconds), and forgets them.
    pub fn due(&mut self, removal: &Removal, t: f64, out: &mut Vec<u32>) {
        let from = out.len();
        // `at` is `birth + lifespan` rounded: every death the rule gives by `t` has an
        // `at` within rounding of `t` or before; the rule decides those asked.
        let reach = t + 1e-9 * (1.0 + t.abs());
        while let Some(Reverse(d)) = self.heap.peek().copied() {
            if d.at
                .partial_cmp(&reach)
                .is_none_or(|o| o == std::cmp::Ordering::Greater)
            {
                break;
            }
            self.heap.pop();
            let dies = removal
                .lifespans
                .get(d.entity as usize)
                .and_then(|l| l.as_ref())
                .is_some_and(|l| t - d.birth >= Removal::lifespan(l, d.id));
            if dies {
                out.push(d.id);
            } else {
                self.retry.push(d);
            }
        }
        for d in self.retry.drain(..) {
            self.heap.push(Reverse(d));
        }
        out[from..].sort_unstable();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn removal(mean: f64, spread: f64) -> Removal {
        Removal {
            sinks: vec![Vec::new(); 2],
            lifespans: vec![
                Some(Lifespan {
                    mean,
                    spread,
                    seed: 7,
                }),
                None,
            ],
            reach: Some(Vec::new()),
        }
    }

    /// The queue names, at every substep, exactly the particles `removes` gives,
    /// each once: births at odd times, lifespans with and without spread, a second
    /// entity without a lifespan, a substep that lands on a death exactly.
    #[test]
    fn the_queue_gives_the_rule_s_deaths() {
        for (mean, spread, dt) in [
            (0.5, 0.0, 1.0 / 192.0),
            (0.37, 0.3, 1.0 / 96.0),
            (0.25, 0.0, 0.125),
        ] {
            let r = removal(mean, spread);
            let mut q = Deaths::default();
            let mut live: Vec<(u32, u32, f64)> = Vec::new();
            let mut next = 0u32;
            for step in 0..400u32 {
                let t = step as f64 * dt;
                let mut got = Vec::new();
                q.due(&r, t, &mut got);
                let mut want: Vec<u32> = live
                    .iter()
                    .filter(|&&(id, e, b)| r.removes(e, id, [0.0; 3], b, t))
                    .map(|&(id, ..)| id)
                    .collect();
                want.sort_unstable();
                assert_eq!(
                    got, want,
                    "mean {mean} spread {spread} dt {dt} at step {step}"
                );
                live.retain(|&(id, ..)| want.binary_search(&id).is_err());
                // Two births of the first entity and one of the second, some substeps.
                if step % 3 != 2 && step < 300 {
                    for e in [0, 0, 1] {
                        q.push(&r, next, e, t + dt);
                        live.push((next, e, t + dt));
                        next += 1;
                    }
                }
            }
            assert!(
                live.iter().all(|&(_, e, _)| e == 1),
                "every mortal died: {live:?}"
            );
            assert!(q.is_empty(), "{} left in the queue", q.len());
        }
    }

    #[test]
    fn a_queue_rebuilt_from_the_live_gives_the_same_deaths() {
        let r = removal(0.3, 0.2);
        let live: Vec<(u32, u32, f64)> = (0..50).map(|i| (i, 0, i as f64 * 0.01)).collect();
        let mut a = Deaths::of_live(&r, live.iter().copied());
        // The same particles and a few a sink took (queued in vain).
        let mut b = Deaths::of_live(
            &r,
            live.iter().copied().chain((50..55).map(|i| (i, 0, 0.0))),
        );
        for step in 0..200 {
            let t = step as f64 * 0.005;
            let (mut x, mut y) = (Vec::new(), Vec::new());
            a.due(&r, t, &mut x);
            b.due(&r, t, &mut y);
            y.retain(|&i| i < 50);
            assert_eq!(x, y, "at {t}");
        }
    }

    /// `near_sinks` never says no where a sink takes the point: points on and about
    /// the boundaries of a box and a sphere sink (far from the origin, where rounding
    /// is coarse), and a plane sink (unbounded: always near).
    #[test]
    fn near_sinks_holds_every_point_a_sink_takes() {
        let sink = |shape, position| SinkDesc {
            shape,
            position,
            fluids: vec![0],
        };
        let bounded = vec![
            sink(
                SinkShape::Box {
                    size: [1.0, 0.3, 7.0],
                },
                [1000.1, -3.7, 0.25],
            ),
            sink(SinkShape::Sphere { radius: 0.7 }, [-2.0, 5e4, 1.0 / 3.0]),
        ];
        let removal = |sinks: &[SinkDesc]| Removal {
            sinks: vec![sinks.to_vec()],
            lifespans: vec![None],
            reach: reach_of(sinks),
        };
        let r = removal(&bounded);
        let mut taken = 0;
        let mut u = SplitMix64::new(9);
        for s in &bounded {
            let half = match s.shape {
                SinkShape::Box { size } => size.map(|h| h / 2.0),
                SinkShape::Sphere { radius } => [radius; 3],
                SinkShape::Plane { .. } => unreachable!(),
            };
            for _ in 0..20_000 {
                let x: [f64; 3] = std::array::from_fn(|c| {
                    // On a face, a corner or the sphere's poles, give or take an ulp.
                    let k = (u.next_u64() % 3) as f64 - 1.0;
                    let j = (u.next_f64() - 0.5) * 1e-12 * (1.0 + s.position[c].abs());
                    let far = if u.next_u64().is_multiple_of(4) {
                        u.next_f64() * 2.0 - 1.0
                    } else {
                        k
                    };
                    s.position[c] + far * half[c] + j
                });
                if in_sink(s, x) {
                    taken += 1;
                    assert!(r.near_sinks(x), "{x:?} is in {s:?} but not near it");
                }
            }
        }
        assert!(taken > 1000, "only {taken} points in the sinks");
        assert!(!r.near_sinks([0.0, 0.0, 0.0]));
        let mut with_plane = bounded;
        with_plane.push(sink(
            SinkShape::Plane {
                normal: [0.0, 1.0, 0.0],
            },
            [0.0; 3],
        ));
        assert!(removal(&with_plane).near_sinks([0.0, 1e9, 0.0]));
    }
}
