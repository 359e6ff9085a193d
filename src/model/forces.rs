//! Force functions between two particles, their sampled tables, and the per-entity-pair
//! interaction rules.
//!
//! Entry points: [`ForceFunction`] (the analytic function of a scene's `Fluid`,
//! `FluidFluid`, `FluidObject` or `Pair`), [`ForceTables`] (every function in use
//! sampled into one flat `f32` array a GPU storage buffer holds as it is),
//! [`InteractionRules`] (for each ordered pair of entities, which function applies and
//! with which viscosity/damping), and [`crate::backend::cpu::pair_force`] (the force on particle `i` from a
//! neighbour `j`, the one formula both backends evaluate).
//!
//! Sign convention: a function's value is positive when repulsive. With `d = x_j - x_i`,
//! `r = |d|`, `n = d / r`, the force on `i` from `j` is
//! `-f(r) n + viscosity (v_j - v_i) + damping ((v_j - v_i)·n) n`, and `j` gets the
//! exact opposite (Newton's third law).

use crate::scene::{ForceFunctionDesc, FunctionShape, InteractionDesc, SceneDesc};
use bytemuck::{Pod, Zeroable};

/// Default number of samples per force table (the thesis's "function sampling").
pub const DEFAULT_TABLE_SAMPLES: u32 = 1024;
/// Smallest allowed table size: two samples make one linear segment.
pub const MIN_TABLE_SAMPLES: u32 = 2;
/// Marks "no interaction" in [`PairRule::function`].
pub const NO_FUNCTION: u32 = u32::MAX;

/// How forces are evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ForceEval {
    /// Sampled table with this many samples over `[0, Distance]`, linear interpolation.
    Table(u32),
    /// The analytic function, evaluated in `f64` (CPU only; the reference).
    Analytic,
}

impl Default for ForceEval {
    fn default() -> Self {
        ForceEval::Table(DEFAULT_TABLE_SAMPLES)
    }
}

impl std::fmt::Display for ForceEval {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ForceEval::Table(n) => write!(f, "{n}"),
            ForceEval::Analytic => write!(f, "analytic"),
        }
    }
}

/// The most samples a force table may have (2²⁰: 4 MiB per function; the error of a
/// 4096-sample table is already far below the integration error, README "Performance").
pub const MAX_TABLE_SAMPLES: u32 = 1 << 20;

impl std::str::FromStr for ForceEval {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s.eq_ignore_ascii_case("analytic") {
            return Ok(ForceEval::Analytic);
        }
        match s.parse::<u32>() {
            Ok(n) if (MIN_TABLE_SAMPLES..=MAX_TABLE_SAMPLES).contains(&n) => {
                Ok(ForceEval::Table(n))
            }
            _ => Err(format!(
                "force table `{}`: expected `analytic` or a sample count in [{MIN_TABLE_SAMPLES}, {MAX_TABLE_SAMPLES}]",
                s.chars().take(80).collect::<String>()
            )),
        }
    }
}

/// An analytic force function: a shape clamped to `[min, max]`, zero for `r >= distance`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceFunction {
    pub desc: ForceFunctionDesc,
}

impl ForceFunction {
    pub fn new(desc: ForceFunctionDesc) -> Self {
        ForceFunction { desc }
    }

    /// The unclamped shape at distance `r` (length), in force units. Finite or `+inf`
    /// for the Lennard-Jones function at `r = 0` (never NaN).
    pub fn shape(&self, r: f64) -> f64 {
        match self.desc.shape {
            FunctionShape::Linear { intercept, slope } => intercept + slope * r,
            FunctionShape::LennardJones {
                amplitude,
                finite_distance,
            } => {
                // s6 * (s6 - 1) instead of s12 - s6: stays +inf rather than NaN at r = 0.
                let s = finite_distance / r;
                let s6 = s.powi(6);
                let v = 4.0 * amplitude * s6 * (s6 - 1.0);
                if v.is_nan() { f64::INFINITY } else { v }
            }
        }
    }

    /// The force at distance `r`: clamped shape for `r < distance`, else 0.
    pub fn eval(&self, r: f64) -> f64 {
        if super::beyond_cutoff(r, self.desc.distance) {
            return 0.0;
        }
        self.shape(r)
            .clamp(self.desc.minimum_force, self.desc.maximum_force)
    }

    /// Samples `n >= 2` values at `r_k = k * distance / (n - 1)`, `k = 0..n`. The last
    /// sample is the clamped shape at the cut-off itself (the table is zero beyond it).
    pub fn sample(&self, n: u32) -> Vec<f32> {
        let n = n.max(MIN_TABLE_SAMPLES);
        let dr = self.desc.distance / (n - 1) as f64;
        (0..n)
            .map(|k| {
                let r = k as f64 * dr;
                self.shape(r)
                    .clamp(self.desc.minimum_force, self.desc.maximum_force) as f32
            })
            .collect()
    }

    /// An upper bound of the linear-interpolation error of an `n`-sample table, in force
    /// units: `max|f''| dr² / 8` over the unclamped part plus the clamp's kink (a kink
    /// of slope jump `s` inside a segment costs at most `s dr / 4`). Estimated on a fine
    /// grid; used by tests and by `softsub check`.
    pub fn table_error_bound(&self, n: u32) -> f64 {
        let n = n.max(MIN_TABLE_SAMPLES);
        let dr = self.desc.distance / (n - 1) as f64;
        let fine = 64 * n as usize;
        let h = self.desc.distance / fine as f64;
        let mut max_f2: f64 = 0.0;
        let mut max_slope: f64 = 0.0;
        for k in 1..fine {
            let r = k as f64 * h;
            let (a, b, c) = (self.eval(r - h), self.eval(r), self.eval(r + h));
            if r + h < self.desc.distance {
                max_f2 = max_f2.max(((a - 2.0 * b + c) / (h * h)).abs());
                max_slope = max_slope.max(((c - a) / (2.0 * h)).abs());
            }
        }
        // Where the clamp cuts in, f'' is a delta: bound that segment by the slope jump.
        (max_f2 * dr * dr / 8.0).min(max_slope * dr / 2.0) + max_slope * dr / 4.0
    }
}

/// Where one function sits in [`ForceTables::values`]. Mirrored in WGSL as `TableRef`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct TableRef {
    /// Index of the first sample in the flat array.
    pub offset: u32,
    /// Number of samples, >= 2.
    pub len: u32,
    /// `(len - 1) / distance`, samples per length unit.
    pub inv_dr: f32,
    /// The cut-off distance (length).
    pub cutoff: f32,
}

/// Every function a scene uses, sampled into one flat array.
#[derive(Debug, Clone, PartialEq)]
pub struct ForceTables {
    /// All samples of all functions, concatenated (force units).
    pub values: Vec<f32>,
    /// One entry per function, same index as [`InteractionRules::functions`].
    pub refs: Vec<TableRef>,
}

impl ForceTables {
    /// Samples each function with `samples` samples.
    pub fn build(functions: &[ForceFunction], samples: u32) -> Self {
        let samples = samples.max(MIN_TABLE_SAMPLES);
        let mut values = Vec::with_capacity(functions.len() * samples as usize);
        let mut refs = Vec::with_capacity(functions.len());
        for f in functions {
            let offset = values.len() as u32;
            values.extend(f.sample(samples));
            refs.push(TableRef {
                offset,
                len: samples,
                inv_dr: ((samples - 1) as f64 / f.desc.distance) as f32,
                cutoff: f.desc.distance as f32,
            });
        }
        ForceTables { values, refs }
    }

    /// Linear interpolation of function `index` at `r` (length); 0 at and beyond the
    /// cut-off. The same arithmetic as `shaders/forces.wgsl`'s `table_force`.
    #[inline]
    pub fn lookup(&self, index: u32, r: f32) -> f32 {
        let t = self.refs[index as usize];
        table_lookup(&self.values, t, r)
    }
}

/// Linear interpolation in one table; see [`ForceTables::lookup`].
#[inline(always)]
pub fn table_lookup(values: &[f32], t: TableRef, r: f32) -> f32 {
    if super::beyond_cutoff(r, t.cutoff) {
        return 0.0;
    }
    let x = r * t.inv_dr;
    let last = t.len - 2;
    let k = (x as u32).min(last);
    let frac = x - k as f32;
    let base = (t.offset + k) as usize;
    let (a, b) = (values[base], values[base + 1]);
    a + (b - a) * frac
}

/// The rule between particles of entity `a` (row) and entity `b` (column). Mirrored in
/// WGSL as `PairRule` (32 bytes, no implicit padding).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct PairRule {
    /// Index into [`InteractionRules::functions`] / [`ForceTables::refs`], or
    /// [`NO_FUNCTION`] when these two entities exert no force on each other.
    pub function: u32,
    /// Full relative-velocity damping `viscosity (v_j - v_i)` (1/time per unit mass):
    /// the fluid's `Viscosity` between particles of one fluid, else 0.
    pub viscosity: f32,
    /// Normal relative-velocity damping `damping ((v_j - v_i)·n) n` (1/time per unit
    /// mass): the interaction's `Damping` between different entities, else 0.
    pub damping: f32,
    /// Cut-off distance squared (length²); 0 when there is no function.
    pub cutoff2: f32,
    /// The table's location, copied here so the inner loop makes one read.
    pub table: TableRef,
}

/// What kind of entity a particle belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EntityKind {
    Fluid,
    Object,
}

/// The interaction dictionary of a scene, resolved: entities are the fluids in file
/// order, then the objects in file order.
#[derive(Debug, Clone, PartialEq)]
pub struct InteractionRules {
    /// Number of entities, `E`.
    pub entity_count: u32,
    /// Distinct functions in use, in first-use order.
    pub functions: Vec<ForceFunction>,
    /// `E × E` rules, row-major: `rules[a * E + b]`.
    pub rules: Vec<PairRule>,
    /// The sampled tables of [`Self::functions`].
    pub tables: ForceTables,
    /// Largest cut-off of any rule in force (length); the grid's cell size.
    pub max_cutoff: f64,
}

impl InteractionRules {
    /// Resolves the scene's dictionary: a fluid's own Lennard-Jones function within the
    /// fluid (or a `Pair A=B` override), `FluidFluid` between fluids, `FluidObject`
    /// between a fluid and an object, a `Pair` overriding either. Particles of objects
    /// exert no forces on each other (objects collide by impulses). Only functions some
    /// pair of non-empty entities uses are kept (a scene pays only for what it uses).
    pub fn from_scene(scene: &SceneDesc, entity_counts: &[usize], samples: u32) -> Self {
        let fluids = scene.fluids.len();
        let e = fluids + scene.objects.len();
        let name = |i: usize| -> &str {
            if i < fluids {
                &scene.fluids[i].name
            } else {
                &scene.objects[i - fluids].name
            }
        };
        let pair_override = |a: usize, b: usize| -> Option<InteractionDesc> {
            scene
                .interactions
                .pairs
                .iter()
                .find(|p| (p.a == name(a) && p.b == name(b)) || (p.a == name(b) && p.b == name(a)))
                .map(|p| p.interaction)
        };
        let mut functions: Vec<ForceFunction> = Vec::new();
        let mut intern = |d: ForceFunctionDesc| -> u32 {
            if let Some(k) = functions.iter().position(|f| f.desc == d) {
                return k as u32;
            }
            functions.push(ForceFunction::new(d));
            (functions.len() - 1) as u32
        };
        let none = PairRule {
            function: NO_FUNCTION,
            viscosity: 0.0,
            damping: 0.0,
            cutoff2: 0.0,
            table: TableRef::zeroed(),
        };
        let mut rules = vec![none; e * e];
        let mut max_cutoff: f64 = 0.0;
        for a in 0..e {
            for b in 0..e {
                if entity_counts.get(a).copied().unwrap_or(0) == 0
                    || entity_counts.get(b).copied().unwrap_or(0) == 0
                {
                    continue;
                }
                let (a_fluid, b_fluid) = (a < fluids, b < fluids);
                let resolved: Option<(ForceFunctionDesc, f64, f64)> = if a == b && a_fluid {
                    let fl = &scene.fluids[a];
                    match pair_override(a, a) {
                        Some(p) => Some((p.function, fl.viscosity, p.damping)),
                        None => Some((fl.function, fl.viscosity, 0.0)),
                    }
                } else if !a_fluid && !b_fluid {
                    None
                } else {
                    let global = if a_fluid && b_fluid {
                        scene.interactions.fluid_fluid
                    } else {
                        scene.interactions.fluid_object
                    };
                    let i = pair_override(a, b).unwrap_or(global);
                    Some((i.function, 0.0, i.damping))
                };
                if let Some((func, visc, damp)) = resolved {
                    let k = intern(func);
                    rules[a * e + b] = PairRule {
                        function: k,
                        viscosity: visc as f32,
                        damping: damp as f32,
                        cutoff2: (func.distance * func.distance) as f32,
                        table: TableRef::zeroed(),
                    };
                    max_cutoff = max_cutoff.max(func.distance);
                }
            }
        }
        let tables = ForceTables::build(&functions, samples);
        for r in rules.iter_mut() {
            if r.function != NO_FUNCTION {
                r.table = tables.refs[r.function as usize];
            }
        }
        InteractionRules {
            entity_count: e as u32,
            functions,
            rules,
            tables,
            max_cutoff,
        }
    }

    /// The rule between entities `a` and `b`.
    #[inline(always)]
    pub fn rule(&self, a: u32, b: u32) -> &PairRule {
        &self.rules[(a * self.entity_count + b) as usize]
    }

    /// True when any rule has a non-zero viscosity.
    pub fn any_viscosity(&self) -> bool {
        self.rules.iter().any(|r| r.viscosity != 0.0)
    }
    /// True when any rule has a non-zero damping.
    pub fn any_damping(&self) -> bool {
        self.rules.iter().any(|r| r.damping != 0.0)
    }
    /// True when more than one (ordered) entity pair has a rule in force.
    pub fn pair_count(&self) -> usize {
        self.rules
            .iter()
            .filter(|r| r.function != NO_FUNCTION)
            .count()
    }
}

/// A unit direction for two particles exactly on top of each other (`r = 0`), where the
/// line between them is undefined: a fixed pseudo-random direction from the pair's ids,
/// pointing one way for `id_i < id_j` and the other way otherwise, so the two forces
/// stay equal and opposite. Mirrored in `shaders/forces.wgsl`.
#[inline]
pub fn coincident_direction(id_i: u32, id_j: u32) -> [f32; 3] {
    let (lo, hi) = if id_i < id_j {
        (id_i, id_j)
    } else {
        (id_j, id_i)
    };
    let mut h = lo.wrapping_mul(0x9E37_79B9) ^ hi.wrapping_mul(0x85EB_CA6B);
    h ^= h >> 16;
    h = h.wrapping_mul(0x7FEB_352D);
    h ^= h >> 15;
    // Spherical Fibonacci-like mapping of the hash to a unit vector.
    let u = (h & 0xFFFF) as f32 / 65535.0; // [0, 1]
    let v = (h >> 16) as f32 / 65535.0;
    let z = 2.0 * u - 1.0;
    let s = (1.0 - z * z).max(0.0).sqrt();
    let phi = v * std::f32::consts::TAU;
    let d = [s * phi.cos(), s * phi.sin(), z];
    if id_i < id_j {
        d
    } else {
        [-d[0], -d[1], -d[2]]
    }
}
