//! Whether a substance stands under its own weight or slumps: the estimate behind
//! `softsub check`'s "will it stand" line.
//!
//! Entry points: [`assess`] (a [`Standing`] per fluid of a scene), [`base_strength`]
//! (the largest load a plane through a particle cloud carries), [`remedies`] (what to
//! change so that a slumping fluid stands, with the substeps each change then needs).
//!
//! # Model
//!
//! A block of particles stands while the pair forces across its most loaded horizontal
//! plane, the one just above its bottom layer, can carry the weight of every particle
//! above that plane. Gravity compresses the block, so the forces across the plane are
//! those of the block squeezed along gravity: every pair `(i above, j below)` within the
//! cut-off, its offset's component along gravity scaled by `s`, contributes the vertical
//! part of its force, `f(r') · s·h / r'` (`h` the pair's height difference, `r'` its
//! squeezed distance, `f` positive when repulsive). The strength is the largest sum over
//! `s` in [`[MIN_SQUEEZE, 1]`](MIN_SQUEEZE): beyond that squeeze a lattice no longer
//! compresses evenly, it shears sideways, and a block of particles pair forces hold
//! together collapses. The clamp `MaximumForce` caps every pair's share, the cut-off
//! `InteractionDistance` says how many pairs share the load, and the packing says how
//! they lean: all three enter through the particles themselves, so the estimate holds
//! for any generator and any packing.
//!
//! Compression alone does not hold a block up. A free-standing block also shears: its
//! sides bulge under the weight, and a lattice whose pairs cannot resist a shear flows
//! sideways however strong they are along the vertical. So the estimate also measures
//! the *shear strength* of the same plane: the part above displaced sideways by `γ h`
//! for `γ` up to [`MAX_SHEAR`], the largest restoring force the pairs across the plane
//! give, in the weakest horizontal direction ([`Crossing::shear`]). A simple cubic
//! lattice, which `Box` and `Sphere` build by default, resists almost none (its
//! diagonal pairs pull, they do not brace); a face-centred cubic one
//! (`Packing="fcc"`) puts neighbours at a slant in every direction.
//!
//! The block stands when its compressive strength is at least [`STAND_FACTOR`] times the
//! weight it carries and its shear strength at least [`SHEAR_FACTOR`] times; below
//! [`SURE_FACTOR`] times it is marginal ([`Verdict`]). The
//! factors are what a static estimate cannot see: the overshoot of the sudden load,
//! the bulge, the shear stress that the weight of a free-standing block puts on its
//! base. They are calibrated on `cargo bench --bench stand_scan`, which runs blocks of
//! several heights, substances and packings and compares what stood with what this
//! module predicts (the table and the hit rate are in the README, "Will it stand").
//!
//! Objects resting on a fluid, other fluids and the container's walls are not counted:
//! the estimate is the substance's own.

use crate::model::forces::ForceFunction;
use crate::scene::generate::{Packing, box_lattice};
use crate::scene::{ForceFunctionDesc, FunctionShape, SceneDesc};
use crate::world::{Integrator, World};
use std::collections::HashMap;

/// The smallest squeeze `s` (the block's height under load over its height at rest,
/// dimensionless) over which the strength is taken.
pub const MIN_SQUEEZE: f64 = 0.75;
/// How many times the weight above the base plane its strength must carry to stand
/// (dimensionless; calibrated by `benches/stand_scan.rs`).
pub const STAND_FACTOR: f64 = 1.0;
/// How many times the weight above the base plane its shear strength must resist to
/// stand (dimensionless). Calibrated by `benches/stand_scan.rs`: on its 66 blocks every
/// close-packed block at 3.29 or more stood and every one at 3.18 or less slumped.
pub const SHEAR_FACTOR: f64 = 3.25;
/// At or above this many times the weight (shear strength over the weight above the
/// base plane, dimensionless) the estimate is sure the fluid stands; between
/// [`SHEAR_FACTOR`] and it the fluid is marginal: measured blocks there went both ways
/// (`benches/stand_scan.rs` and the table of scenes/README.md, "Substances that stand").
pub const SURE_FACTOR: f64 = 4.75;

/// What the estimate says of a fluid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Strong enough with room to spare: it keeps its shape.
    Stands,
    /// Strong enough by the estimate's line but within its uncertainty: it may sag.
    Marginal,
    /// Too weak: it slumps.
    Slumps,
}

/// Squeezes tried between [`MIN_SQUEEZE`] and 1.
const SQUEEZE_STEPS: usize = 32;

/// The estimate for one fluid.
#[derive(Debug, Clone, PartialEq)]
pub struct Standing {
    /// The fluid's name.
    pub fluid: String,
    /// Its index among the scene's fluids (`SceneDesc::fluids`), as [`remedies`] takes it.
    pub index: usize,
    /// Its extent along gravity (length).
    pub height: f64,
    /// Its particles' typical nearest-neighbour distance (length).
    pub spacing: f64,
    /// The weight the base plane carries: the particles above it times mass times
    /// gravity (force).
    pub weight: f64,
    /// The largest load the base plane carries (force, see the module docs; negative when
    /// the pairs across it only pull).
    pub strength: f64,
    /// The largest shear force the base plane resists (force, [`Crossing::shear`]).
    pub shear: f64,
}

impl Standing {
    /// Strength over weight (dimensionless): at least [`STAND_FACTOR`] stands.
    pub fn ratio(&self) -> f64 {
        if self.weight > 0.0 {
            self.strength / self.weight
        } else {
            f64::INFINITY
        }
    }
    /// Shear strength over weight (dimensionless).
    pub fn shear_ratio(&self) -> f64 {
        if self.weight > 0.0 {
            self.shear / self.weight
        } else {
            f64::INFINITY
        }
    }
    /// True when the estimate says the fluid keeps its shape under its own weight.
    pub fn stands(&self) -> bool {
        self.ratio() >= STAND_FACTOR && self.shear_ratio() >= SHEAR_FACTOR
    }
    /// What the estimate says: [`Verdict::Slumps`] unless [`Standing::stands`],
    /// [`Verdict::Marginal`] below [`SURE_FACTOR`], else [`Verdict::Stands`].
    pub fn verdict(&self) -> Verdict {
        if !self.stands() {
            Verdict::Slumps
        } else if self.shear_ratio() < SURE_FACTOR {
            Verdict::Marginal
        } else {
            Verdict::Stands
        }
    }
    /// The tallest block of this cross-section the substance carries (length): the
    /// weight grows with the height, the strengths do not.
    pub fn tallest(&self) -> f64 {
        let by = (self.ratio() / STAND_FACTOR).min(self.shear_ratio() / SHEAR_FACTOR);
        (self.height * by).max(0.0)
    }
}

/// The estimate for every fluid of `world` with at least two particles under non-zero
/// gravity, in scene order (none without gravity: nothing slumps). Reads the world's
/// initial positions: call it before a backend releases them.
pub fn assess(world: &World) -> Vec<Standing> {
    let Some((up, g)) = up_of(&world.scene) else {
        return Vec::new();
    };
    (0..world.scene.fluids.len())
        .filter_map(|i| {
            let s = Substance::of(world, i)?;
            (s.positions.len() >= 2).then(|| s.standing(up, g))
        })
        .collect()
}

/// What the estimate reads of one fluid.
#[derive(Clone, Copy)]
struct Substance<'a> {
    name: &'a str,
    /// The fluid's index among the scene's fluids.
    index: usize,
    positions: &'a [[f64; 3]],
    function: ForceFunctionDesc,
    /// Mass of one particle (mass).
    mass: f64,
    /// The generators' common spacing (length), when there is one.
    spacing: Option<f64>,
}

impl<'a> Substance<'a> {
    fn of(world: &'a World, i: usize) -> Option<Substance<'a>> {
        let desc = world.scene.fluids.get(i)?;
        Some(Substance {
            name: &desc.name,
            index: i,
            positions: world.fluid_positions(i),
            function: desc.function,
            mass: desc.particle_mass,
            spacing: desc.surface.lattice_spacing,
        })
    }

    fn standing(&self, up: [f64; 3], g: f64) -> Standing {
        let base = self.base(up);
        let crossing = self.crossing(&base, up, self.function.distance);
        self.standing_with(&base, &crossing, g, self.function)
    }

    /// What the estimate reads of the particles, whatever the function: the base plane,
    /// the window, the spacing, the height and the particles above the plane.
    fn base(&self, up: [f64; 3]) -> Base {
        // Without a generators' spacing, the particles' own (a cloud with no neighbour
        // within its cut-off has no pair across any plane, whatever the spacing).
        let spacing = self.spacing.unwrap_or_else(|| {
            let cutoff = self.function.distance;
            crate::surface::median_nearest_distance(self.positions, cutoff).unwrap_or(cutoff)
        });
        let heights = self.positions.iter().map(|p| dot(*p, up));
        let lo = heights.clone().fold(f64::INFINITY, f64::min);
        let hi = heights.fold(f64::NEG_INFINITY, f64::max);
        let plane = lo + 0.5 * spacing;
        let window = Window::of(self.positions, up, spacing);
        let above = self
            .positions
            .iter()
            .filter(|p| dot(**p, up) > plane && window.holds(**p))
            .count();
        Base {
            plane,
            window,
            spacing,
            height: hi - lo,
            above,
        }
    }

    /// The pairs across the base plane for functions of cut-off up to `cutoff`.
    fn crossing(&self, base: &Base, up: [f64; 3], cutoff: f64) -> Crossing {
        Crossing::of_window(self.positions, up, base.plane, cutoff, &base.window)
    }

    /// The estimate with `function` over the pairs `crossing` (built for a cut-off at
    /// least `function`'s) of the particles read as `base`, under gravity `g`.
    fn standing_with(
        &self,
        base: &Base,
        crossing: &Crossing,
        g: f64,
        function: ForceFunctionDesc,
    ) -> Standing {
        let force = ForceFunction::new(function);
        Standing {
            fluid: self.name.to_string(),
            index: self.index,
            height: base.height,
            spacing: base.spacing,
            weight: base.above as f64 * self.mass * g,
            strength: crossing.compression(&force),
            shear: crossing.shear(&force),
        }
    }
}

/// The particles' part of the estimate ([`Substance::base`]), the same for every force
/// function a remedy tries.
struct Base {
    /// The base plane's height along `up` (length): half a spacing above the lowest
    /// particle.
    plane: f64,
    window: Window,
    /// The particles' spacing (length).
    spacing: f64,
    /// The extent along `up` (length).
    height: f64,
    /// The particles above the plane within the window.
    above: usize,
}

/// Half the width of the horizontal window the estimate reads, in spacings: a larger
/// fluid is read over a window of its base about its centre (the columns above it and
/// the pairs under them), so that its cost does not grow with its footprint.
const WINDOW_HALF_WIDTH: f64 = 8.0;

/// A horizontal window: the points whose coordinates along `e1` and `e2` lie within
/// `half` of `centre`.
#[derive(Debug, Clone, Copy)]
struct Window {
    e1: [f64; 3],
    e2: [f64; 3],
    centre: [f64; 2],
    half: f64,
}

impl Window {
    fn of(points: &[[f64; 3]], up: [f64; 3], spacing: f64) -> Window {
        let (e1, e2) = horizontal_axes(up);
        let range = |e: [f64; 3]| {
            let v = points.iter().map(|p| dot(*p, e));
            let lo = v.clone().fold(f64::INFINITY, f64::min);
            let hi = v.fold(f64::NEG_INFINITY, f64::max);
            0.5 * (lo + hi)
        };
        Window {
            e1,
            e2,
            centre: [range(e1), range(e2)],
            half: WINDOW_HALF_WIDTH * spacing,
        }
    }
    fn holds(&self, p: [f64; 3]) -> bool {
        (dot(p, self.e1) - self.centre[0]).abs() <= self.half
            && (dot(p, self.e2) - self.centre[1]).abs() <= self.half
    }
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The unit vector against gravity and gravity's magnitude (length/time²); `None`
/// without gravity.
fn up_of(scene: &SceneDesc) -> Option<([f64; 3], f64)> {
    let g = scene.gravity;
    let g_len = dot(g, g).sqrt();
    if g_len.is_nan() || g_len <= 0.0 {
        return None;
    }
    Some(([-g[0] / g_len, -g[1] / g_len, -g[2] / g_len], g_len))
}

/// The pairs of a cloud across a plane `height = plane` (heights along a unit vector
/// `up`): each pair `(i above, j below)` within reach of the squeezes and shears the
/// estimate applies, as the offset `x_i - x_j` in the plane's frame `(e1, e2, up)`.
#[derive(Debug, Clone)]
pub struct Crossing {
    pairs: Vec<[f64; 3]>,
}

/// The largest shear `γ` (horizontal displacement over height, dimensionless) over
/// which the shear strength is taken.
pub const MAX_SHEAR: f64 = 0.3;
/// Shears tried between 0 and [`MAX_SHEAR`].
const SHEAR_STEPS: usize = 30;

impl Crossing {
    /// The pairs of `points` across the plane, for a function of cut-off `cutoff`
    /// (length).
    pub fn of(points: &[[f64; 3]], up: [f64; 3], plane: f64, cutoff: f64) -> Crossing {
        let everywhere = Window {
            e1: [0.0; 3],
            e2: [0.0; 3],
            centre: [0.0; 2],
            half: f64::INFINITY,
        };
        Crossing::of_window(points, up, plane, cutoff, &everywhere)
    }

    /// [`Crossing::of`] for the pairs whose upper particle lies in `window`.
    fn of_window(
        points: &[[f64; 3]],
        up: [f64; 3],
        plane: f64,
        cutoff: f64,
        window: &Window,
    ) -> Crossing {
        // Everything a squeeze to MIN_SQUEEZE or a shear to MAX_SHEAR brings within the
        // cut-off of the plane.
        let reach = cutoff / MIN_SQUEEZE.min(1.0 / (1.0 + MAX_SHEAR));
        let (e1, e2) = horizontal_axes(up);
        let near: Vec<([f64; 3], bool)> = points
            .iter()
            .map(|p| ([dot(*p, e1), dot(*p, e2), dot(*p, up)], window.holds(*p)))
            .filter(|(q, _)| (q[2] - plane).abs() < reach)
            .collect();
        let cell = |q: [f64; 3]| [(q[0] / reach).floor() as i64, (q[1] / reach).floor() as i64];
        let mut below: HashMap<[i64; 2], Vec<[f64; 3]>> = HashMap::new();
        for (q, _) in near.iter().filter(|(q, _)| q[2] <= plane) {
            below.entry(cell(*q)).or_default().push(*q);
        }
        let mut pairs = Vec::new();
        for (q, _) in near.iter().filter(|(q, inside)| q[2] > plane && *inside) {
            let c = cell(*q);
            for da in -1..=1 {
                for db in -1..=1 {
                    let Some(js) = below.get(&[c[0] + da, c[1] + db]) else {
                        continue;
                    };
                    for j in js {
                        let d = [q[0] - j[0], q[1] - j[1], q[2] - j[2]];
                        if d[0] * d[0] + d[1] * d[1] < reach * reach && d[2] < reach {
                            pairs.push(d);
                        }
                    }
                }
            }
        }
        Crossing { pairs }
    }

    /// The largest load (force) along `up` the pairs carry as the cloud is squeezed along
    /// `up` by every `s` in `[MIN_SQUEEZE, 1]`: the maximum over `s` of
    /// `Σ f(r') · s·h / r'`, `f` the clamped function (positive when repulsive).
    pub fn compression(&self, force: &ForceFunction) -> f64 {
        let best = (0..=SQUEEZE_STEPS)
            .map(|k| {
                let s = 1.0 - (1.0 - MIN_SQUEEZE) * k as f64 / SQUEEZE_STEPS as f64;
                self.traction(force, |d| [d[0], d[1], s * d[2]], 2)
            })
            .fold(f64::NEG_INFINITY, f64::max);
        if best.is_finite() { best } else { 0.0 }
    }

    /// The largest horizontal force the pairs resist a shear with (force): for each of
    /// the four horizontal directions, the largest restoring force over shears
    /// `γ` in `(0, MAX_SHEAR]` (the part above displaced by `γ h` along it); the
    /// weakest direction's.
    pub fn shear(&self, force: &ForceFunction) -> f64 {
        let mut weakest = f64::INFINITY;
        for (axis, sign) in [(0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0)] {
            let best = (1..=SHEAR_STEPS)
                .map(|k| {
                    let g = sign * MAX_SHEAR * k as f64 / SHEAR_STEPS as f64;
                    let sheared = |d: [f64; 3]| {
                        let mut e = d;
                        e[axis] += g * d[2];
                        e
                    };
                    // The force on the part above along the shear, against it.
                    -sign * self.traction(force, sheared, axis)
                })
                .fold(f64::NEG_INFINITY, f64::max);
            weakest = weakest.min(best);
        }
        if weakest.is_finite() { weakest } else { 0.0 }
    }

    /// `Σ f(r) · d_k / r` over the pairs, each offset moved by `map` first.
    fn traction(&self, force: &ForceFunction, map: impl Fn([f64; 3]) -> [f64; 3], k: usize) -> f64 {
        let cutoff = force.desc.distance;
        self.pairs
            .iter()
            .map(|&d| {
                let e = map(d);
                let r = dot(e, e).sqrt();
                if r > 0.0 && r < cutoff {
                    force.eval(r) * e[k] / r
                } else {
                    0.0
                }
            })
            .sum()
    }
}

/// Two unit vectors perpendicular to the unit vector `up` and to each other.
fn horizontal_axes(up: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    // The world axis least aligned with `up`, made perpendicular to it.
    let k = (0..3)
        .min_by(|&a, &b| up[a].abs().total_cmp(&up[b].abs()))
        .unwrap_or(0);
    let mut a = [0.0; 3];
    a[k] = 1.0;
    let t = dot(a, up);
    let e1 = [a[0] - t * up[0], a[1] - t * up[1], a[2] - t * up[2]];
    let n = dot(e1, e1).sqrt();
    let e1 = [e1[0] / n, e1[1] / n, e1[2] / n];
    let e2 = [
        up[1] * e1[2] - up[2] * e1[1],
        up[2] * e1[0] - up[0] * e1[2],
        up[0] * e1[1] - up[1] * e1[0],
    ];
    (e1, e2)
}

/// The largest load (force) the pairs across the plane `height = plane` carry along the
/// unit vector `up` ([`Crossing::compression`]).
pub fn base_strength(points: &[[f64; 3]], up: [f64; 3], plane: f64, force: &ForceFunction) -> f64 {
    Crossing::of(points, up, plane, force.desc.distance).compression(force)
}

/// One change to a fluid's function that makes it stand, and the substeps a frame the
/// stability rule ([`crate::analysis::stability`]) then asks for.
#[derive(Debug, Clone, PartialEq)]
pub struct Remedy {
    /// The change, in the scene's words (`MaximumForce="81"`).
    pub change: String,
    /// The substeps a frame the changed substance needs.
    pub substeps: u32,
}

/// The largest factor a remedy scales a parameter by: beyond it the change is no longer
/// a tuning but another substance.
pub const MAX_REMEDY_FACTOR: f64 = 64.0;

/// What makes fluid `fluid` (an index into `world.scene.fluids`) stand, one change at a
/// time: a larger `MaximumForce` alone; the whole function scaled (`Amplitude` or
/// `Intercept`/`Slope`, with both clamps); a longer `InteractionDistance`. Each with
/// the substeps it then needs under `integrator`. A change that would need more than
/// [`MAX_REMEDY_FACTOR`] times today's value is left out; empty when nothing would do
/// or when the fluid stands already.
pub fn remedies(world: &World, fluid: usize, integrator: Integrator) -> Vec<Remedy> {
    let Some((up, g)) = up_of(&world.scene) else {
        return Vec::new();
    };
    let Some(substance) = Substance::of(world, fluid) else {
        return Vec::new();
    };
    let now = substance.standing(up, g);
    if now.stands() {
        return Vec::new();
    }
    let substeps_with = |f: ForceFunctionDesc| {
        let mut w = world.clone();
        w.scene.fluids[fluid].function = f;
        crate::analysis::stability::assess_with(&w, integrator).suggested_substeps
    };
    // A packing that resists no shear at all (a simple cubic lattice) stands with no
    // force function: only its packing can change that, to a close-packed block (over
    // the estimate's window only, when gravity is along an axis), with the same
    // function or a changed one.
    if now.shear_ratio() >= 0.01 * SHEAR_FACTOR {
        return function_remedies(substance, up, g, "", &substeps_with);
    }
    let mut out = Vec::new();
    let (mut lo, mut hi) = crate::world::bounding_box(substance.positions);
    // A cubic lattice's nearest neighbours are its spacing apart.
    let spacing = now.spacing;
    if let Some(k) = (0..3).find(|&k| up[k].abs() > 0.999) {
        let margin = (WINDOW_HALF_WIDTH + 4.0) * spacing;
        for a in (0..3).filter(|&a| a != k) {
            let c = 0.5 * (lo[a] + hi[a]);
            lo[a] = lo[a].max(c - margin);
            hi[a] = hi[a].min(c + margin);
        }
    }
    let limit = 4 * substance.positions.len() + 1000;
    if let Ok(points) = box_lattice(lo, hi, spacing, 0.0, 0, Packing::Fcc, limit) {
        let fcc = Substance {
            positions: &points,
            spacing: Some(Packing::Fcc.volume_edge(spacing)),
            ..substance
        };
        if fcc.standing(up, g).stands() {
            out.push(Remedy {
                change: "Packing=\"fcc\" on its generators".to_string(),
                substeps: substeps_with(substance.function),
            });
        } else {
            out.extend(function_remedies(
                fcc,
                up,
                g,
                "Packing=\"fcc\" and ",
                &substeps_with,
            ));
        }
    }
    out
}

/// The changes of the force function alone that make `substance` stand, each prefixed
/// by `prefix` (another change made with it), with `substeps_with`'s count for the
/// changed function.
fn function_remedies(
    substance: Substance<'_>,
    up: [f64; 3],
    g: f64,
    prefix: &str,
    substeps_with: &dyn Fn(ForceFunctionDesc) -> u32,
) -> Vec<Remedy> {
    let base = substance.function;
    let particles = substance.base(up);
    let spacing = particles.spacing;
    let longest = base.distance.max(3.0 * spacing);
    // One set of pairs serves every variant: the longest reach tried.
    let crossing = substance.crossing(&particles, up, longest);
    let stands_with = |function: ForceFunctionDesc| {
        substance
            .standing_with(&particles, &crossing, g, function)
            .stands()
    };
    let mut out = Vec::new();
    // MaximumForce alone: the smallest that stands, by bisection on a doubling bracket.
    let with_max = |m: f64| ForceFunctionDesc {
        maximum_force: m,
        ..base
    };
    let start = base.maximum_force.max(1e-6);
    if let Some(m) = smallest_factor(|k| stands_with(with_max(start * k))) {
        let f = with_max(round_up(start * m));
        out.push(Remedy {
            change: format!("{prefix}MaximumForce=\"{}\"", f.maximum_force),
            substeps: substeps_with(f),
        });
    }
    // The whole function scaled: every force grows by the same factor.
    let scaled = |k: f64| ForceFunctionDesc {
        shape: match base.shape {
            FunctionShape::LennardJones {
                amplitude,
                finite_distance,
            } => FunctionShape::LennardJones {
                amplitude: amplitude * k,
                finite_distance,
            },
            FunctionShape::Linear { intercept, slope } => FunctionShape::Linear {
                intercept: intercept * k,
                slope: slope * k,
            },
        },
        minimum_force: base.minimum_force * k,
        maximum_force: base.maximum_force * k,
        ..base
    };
    if let Some(k) = smallest_factor(|k| stands_with(scaled(k))) {
        let k = round_up(k);
        let f = scaled(k);
        let words = match f.shape {
            FunctionShape::LennardJones { amplitude, .. } => {
                format!("Amplitude=\"{}\"", round_up(amplitude))
            }
            FunctionShape::Linear { .. } => format!("Intercept and Slope ×{k}"),
        };
        out.push(Remedy {
            change: format!(
                "{prefix}{words}, MinimumForce=\"{}\", MaximumForce=\"{}\" (every force ×{k})",
                round_up(f.minimum_force),
                round_up(f.maximum_force)
            ),
            substeps: substeps_with(f),
        });
    }
    // A longer reach: more neighbours share the load.
    let with_reach = |d: f64| ForceFunctionDesc {
        distance: d,
        ..base
    };
    let step = 0.05 * spacing;
    let mut d = base.distance + step;
    while d <= longest {
        if stands_with(with_reach(d)) {
            let f = with_reach(round_up(d));
            out.push(Remedy {
                change: format!("{prefix}InteractionDistance=\"{}\"", f.distance),
                substeps: substeps_with(f),
            });
            break;
        }
        d += step;
    }
    out
}

/// The smallest factor in `(1, MAX_REMEDY_FACTOR]` for which `ok` holds, to about 1 %,
/// assuming `ok` stays true above it; `None` when it fails at the largest.
fn smallest_factor(ok: impl Fn(f64) -> bool) -> Option<f64> {
    if !ok(MAX_REMEDY_FACTOR) {
        return None;
    }
    let (mut lo, mut hi) = (1.0f64, MAX_REMEDY_FACTOR);
    while hi / lo > 1.01 {
        let mid = (lo * hi).sqrt();
        if ok(mid) { hi = mid } else { lo = mid }
    }
    Some(hi)
}

/// `x` rounded up to two significant digits (a value a user can type).
fn round_up(x: f64) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    let e = 10f64.powf(x.abs().log10().floor() - 1.0);
    let r = (x / e).ceil() * e;
    // Two digits, printed without float noise.
    format!("{r:.*}", (-(e.log10().round()) as i64).max(0) as usize)
        .parse()
        .unwrap_or(r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::forces::ForceFunction;

    fn lj(amplitude: f64, distance: f64, max: f64) -> ForceFunction {
        ForceFunction::new(ForceFunctionDesc {
            shape: FunctionShape::LennardJones {
                amplitude,
                finite_distance: 1.0,
            },
            distance,
            minimum_force: -amplitude,
            maximum_force: max,
        })
    }

    /// A cubic block `nx × ny × nz` at spacing 1, its lowest layer at height 0.
    fn block(nx: usize, ny: usize, nz: usize) -> Vec<[f64; 3]> {
        let mut v = Vec::new();
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    v.push([i as f64, j as f64, k as f64]);
                }
            }
        }
        v
    }

    #[test]
    fn a_column_carries_its_clamp() {
        // One vertical column of a linear repulsion reaching only the next particle:
        // the squeeze at MIN_SQUEEZE brings that particle to 0.75, where the function
        // is at its clamp, so the strength is the clamp itself.
        let f = ForceFunction::new(ForceFunctionDesc {
            shape: FunctionShape::Linear {
                intercept: 100.0,
                slope: -80.0,
            },
            distance: 1.2,
            minimum_force: 0.0,
            maximum_force: 25.0,
        });
        let column = block(1, 10, 1);
        let s = base_strength(&column, [0.0, 1.0, 0.0], 0.5, &f);
        assert!(
            (s - 25.0).abs() < 1e-9,
            "strength {s}, expected the clamp 25"
        );
    }

    #[test]
    fn a_higher_clamp_carries_more() {
        let pts = block(6, 8, 6);
        let up = [0.0, 1.0, 0.0];
        let a = base_strength(&pts, up, 0.5, &lj(3.0, 1.8, 25.0));
        let b = base_strength(&pts, up, 0.5, &lj(3.0, 1.8, 100.0));
        assert!(b > a, "clamp 100 carries {b}, clamp 25 {a}");
    }

    #[test]
    fn gravity_along_any_axis_gives_the_same_answer() {
        let pts = block(5, 7, 4);
        let f = lj(3.0, 1.8, 25.0);
        let y = base_strength(&pts, [0.0, 1.0, 0.0], 0.5, &f);
        let swapped: Vec<[f64; 3]> = pts.iter().map(|p| [p[1], p[2], p[0]]).collect();
        let x = base_strength(&swapped, [1.0, 0.0, 0.0], 0.5, &f);
        assert!(
            (x - y).abs() <= 1e-9 * y.abs().max(1.0),
            "along x {x}, along y {y}"
        );
    }

    /// A face-centred cubic block with nearest neighbours 1 apart, `n` cells a side.
    fn fcc(n: usize) -> Vec<[f64; 3]> {
        let a = std::f64::consts::SQRT_2;
        let mut v = Vec::new();
        for p in block(n, n, n) {
            for b in [
                [0.0, 0.0, 0.0],
                [0.5, 0.5, 0.0],
                [0.5, 0.0, 0.5],
                [0.0, 0.5, 0.5],
            ] {
                v.push([(p[0] + b[0]) * a, (p[1] + b[1]) * a, (p[2] + b[2]) * a]);
            }
        }
        v
    }

    #[test]
    fn a_cubic_lattice_has_no_shear_strength_and_a_close_packed_one_has() {
        // Central forces hold a simple cubic lattice against shear only through its
        // diagonals, which pull (the lattice is in tension at Spacing = FiniteDistance):
        // it resists no shear. Close packing puts neighbours at a slant in every
        // direction.
        let f = lj(30.0, 1.8, 300.0);
        let up = [0.0, 1.0, 0.0];
        let cubic = Crossing::of(&block(8, 8, 8), up, 0.5, 1.8).shear(&f);
        let close = Crossing::of(&fcc(5), up, 0.35, 1.8).shear(&f);
        assert!(cubic <= 0.01 * close, "cubic resists {cubic}, fcc {close}");
        assert!(close > 0.0, "fcc resists {close}");
    }

    #[test]
    fn round_up_keeps_two_digits() {
        assert_eq!(round_up(80.01), 81.0);
        assert_eq!(round_up(0.1234), 0.13);
        assert_eq!(round_up(1234.0), 1300.0);
        assert_eq!(round_up(2.0), 2.0);
    }
}
