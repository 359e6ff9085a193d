//! Fields: outside forces after Maya's set (issue 26; the thesis's 6.2, "external forces
//! such as air, wind, turbulences have not been considered"): uniform, air (wind),
//! drag, radial, newton (1/r²), vortex and turbulence, each with a magnitude, a falloff
//! within a max distance, a volume shape and the entities it acts on (the scene's
//! `<Field>`, [`FieldDesc`]).
//!
//! Entry points: [`Fields::of`] (the scene's fields, resolved against its entities),
//! [`field_force`] (the force of one field on one particle, in `f64`: the formula),
//! [`Fields::apply`] (the CPU pass: adds every field's force to a backend's force
//! array, before the integration), [`curl_noise`] and [`gradient_noise`] (the
//! turbulence's noise: one function, written so that a WGSL twin gives the same values
//! to `f32` rounding).
//!
//! Units: positions length, velocities length/time, mass mass, time seconds; the
//! force is mass·length/time². Uniform, Radial, Vortex and Turbulence give a force of
//! `Magnitude` (so `Δv = Magnitude t / m`); Air and Drag a mass-weighted rate
//! (`Magnitude` in 1/time: a drag's velocity decays as `exp(-Magnitude t)`); Newton
//! `Magnitude · m / r²`. Each is scaled by `(1 - d / MaxDistance)^Falloff` at distance
//! `d` from the field's `Position` (0 beyond `MaxDistance`) and is 0 outside its
//! volume.
//!
//! Turbulence is curl noise (Bridson, Hourihan and Nordenstam 2007): the curl of a
//! vector potential `ψ = (N₀, N₁, N₂)` of three independent gradient noises, so it is
//! divergence-free by construction (to rounding: the derivatives are analytic).

use crate::model::real::Real;
use crate::scene::desc::{FieldDesc, FieldType, FieldVolume};
use crate::simd::{Kernel, Lanes, Level};
use rayon::prelude::*;

/// One scene field and the entities it acts on.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedField {
    pub desc: FieldDesc,
    /// By entity index: whether the field acts on its particles.
    pub affects: Vec<bool>,
}

/// The scene's fields, resolved.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Fields {
    pub fields: Vec<ResolvedField>,
}

impl Fields {
    /// The fields of `descs`, resolved against entity `names` (fluids then objects, the
    /// world's order): a field without `Affects` acts on every entity.
    pub fn of(descs: &[FieldDesc], names: &[&str]) -> Fields {
        let fields = descs
            .iter()
            .map(|d| ResolvedField {
                affects: names
                    .iter()
                    .map(|n| d.affects.as_ref().is_none_or(|a| a.iter().any(|x| x == n)))
                    .collect(),
                desc: d.clone(),
            })
            .collect();
        Fields { fields }
    }

    /// Whether there is no field.
    pub fn is_empty(&self) -> bool {
        self.fields.is_empty()
    }

    /// Adds every field's force at time `t` (seconds) to `force`, for each place `k`
    /// whose entity `ent[k]` a field acts on; `mass` is each entity's particle mass.
    /// In `f32` (`T = f32`) the fast pass ([`Self::apply_fast`]) runs at SIMD `level`;
    /// in `f64` the reference ([`Self::apply_reference`]). (`Vec`s: the precision is
    /// told by downcasting them.)
    #[allow(clippy::too_many_arguments, clippy::ptr_arg)] // the solver's arrays, as above
    pub fn apply<T: Real>(
        &self,
        t: f64,
        pos: &Vec<[T; 3]>,
        vel: &Vec<[T; 3]>,
        ent: &[u32],
        mass: &[f64],
        force: &mut Vec<[T; 3]>,
        level: Level,
    ) {
        use std::any::Any;
        if self.fields.is_empty() {
            return;
        }
        if let (Some(p), Some(v), Some(f)) = (
            (pos as &dyn Any).downcast_ref::<Vec<[f32; 3]>>(),
            (vel as &dyn Any).downcast_ref::<Vec<[f32; 3]>>(),
            (force as &mut dyn Any).downcast_mut::<Vec<[f32; 3]>>(),
        ) {
            return self.apply_fast(t, p, v, ent, mass, f, level);
        }
        self.apply_reference(t, pos, vel, ent, mass, force)
    }

    /// [`Self::apply`]'s reference: [`field_force`] in `f64` for every place and field,
    /// summed in field order in `f64`. Places are independent (one rayon pass).
    pub fn apply_reference<T: Real>(
        &self,
        t: f64,
        pos: &[[T; 3]],
        vel: &[[T; 3]],
        ent: &[u32],
        mass: &[f64],
        force: &mut [[T; 3]],
    ) {
        if self.fields.is_empty() {
            return;
        }
        force
            .par_iter_mut()
            .with_min_len(2048)
            .enumerate()
            .for_each(|(k, f)| {
                let e = ent[k] as usize;
                let x = pos[k].map(|c| c.f64());
                let v = vel[k].map(|c| c.f64());
                let mut sum = [0.0f64; 3];
                let mut any = false;
                for field in &self.fields {
                    if !field.affects.get(e).copied().unwrap_or(false) {
                        continue;
                    }
                    let g = field_force(&field.desc, x, v, mass[e], t);
                    for c in 0..3 {
                        sum[c] += g[c];
                    }
                    any = true;
                }
                if any {
                    for c in 0..3 {
                        f[c] = f[c] + T::of(sum[c]);
                    }
                }
            });
    }

    /// [`Self::apply`] in `f32`, [`LANES`] places at a time at SIMD `level` (the
    /// scalar build of the same code at [`Level::Scalar`]): each field's volume, max
    /// distance and entities tested first, a field skipped for a group where no place
    /// is in it, turbulence's three noise channels sharing one lattice walk
    /// ([`curl_noise_lanes`]). The same formulas as [`field_force`], in `f32`, summed
    /// in field order in `f32`: within `f32` rounding of [`Self::apply_reference`]
    /// (the noise's lattice cell taken from the `f32` point). The fields whose force
    /// is the same affine function of the velocity everywhere (uniform, air and drag
    /// with an infinite volume and no max distance, [`Affine`]) are first summed per
    /// entity, in `f64`, into one `a + b · v` a particle.
    #[allow(clippy::too_many_arguments)] // the solver's arrays, named in the doc
    pub fn apply_fast(
        &self,
        t: f64,
        pos: &[[f32; 3]],
        vel: &[[f32; 3]],
        ent: &[u32],
        mass: &[f64],
        force: &mut [[f32; 3]],
        level: Level,
    ) {
        if self.fields.is_empty() {
            return;
        }
        let affine = Affine::of(&self.fields, mass);
        let plans: Vec<Plan> = self
            .fields
            .iter()
            .filter(|f| !Affine::takes(&f.desc))
            .map(|f| Plan::of(f, t))
            .collect();
        let mass: Vec<f32> = mass.iter().map(|&m| m as f32).collect();
        force
            .par_chunks_mut(FAST_CHUNK)
            .enumerate()
            .for_each(|(c, out)| {
                let lo = c * FAST_CHUNK;
                if let Some(a) = &affine {
                    a.add(&vel[lo..lo + out.len()], &ent[lo..lo + out.len()], out);
                }
                if plans.is_empty() {
                    return;
                }
                let mut pass = FastPass {
                    plans: &plans,
                    mass: &mass,
                    pos: &pos[lo..lo + out.len()],
                    vel: &vel[lo..lo + out.len()],
                    ent: &ent[lo..lo + out.len()],
                    out,
                };
                if crate::simd::dispatch(level, &mut pass).is_none() {
                    pass.go();
                }
            });
    }
}

/// The fields of a scene whose force on a particle of entity `e` is `a[e] + b[e] · v`
/// (`v` its velocity) everywhere: uniform (`a = Direction · Magnitude`), air
/// (`a = Direction · Speed · Magnitude · m`, `b = −Magnitude · m`) and drag
/// (`b = −Magnitude · m`), with an infinite volume and no max distance. Summed per
/// entity in `f64` ([`Fields::apply_fast`]'s first part).
#[derive(Debug, Clone, PartialEq)]
pub struct Affine {
    /// By entity: `(a, b)` (force, and force per velocity), `None` where no such
    /// field acts.
    pub terms: Vec<Option<([f32; 3], f32)>>,
}

impl Affine {
    /// Whether field `f` is one [`Affine`] takes.
    pub fn takes(f: &FieldDesc) -> bool {
        matches!(
            f.kind,
            FieldType::Uniform | FieldType::Air { .. } | FieldType::Drag
        ) && matches!(f.volume, FieldVolume::Infinite)
            && f.max_distance.is_none()
    }

    /// The sum of the affine ones of `fields` over entities of particle masses `mass`
    /// (mass); `None` when none is.
    pub fn of(fields: &[ResolvedField], mass: &[f64]) -> Option<Affine> {
        let flat: Vec<&ResolvedField> = fields.iter().filter(|f| Self::takes(&f.desc)).collect();
        if flat.is_empty() {
            return None;
        }
        let terms = mass
            .iter()
            .enumerate()
            .map(|(e, &m)| {
                let (mut a, mut b, mut on) = ([0.0f64; 3], 0.0f64, false);
                for f in flat
                    .iter()
                    .filter(|f| f.affects.get(e).copied().unwrap_or(false))
                {
                    let (d, s) = (f.desc.direction, f.desc.magnitude);
                    on = true;
                    match f.desc.kind {
                        FieldType::Uniform => (0..3).for_each(|c| a[c] += d[c] * s),
                        FieldType::Air { speed } => {
                            (0..3).for_each(|c| a[c] += d[c] * speed * s * m);
                            b -= s * m;
                        }
                        _ => b -= s * m,
                    }
                }
                on.then(|| (a.map(|c| c as f32), b as f32))
            })
            .collect();
        Some(Affine { terms })
    }

    /// Adds `a + b · v` to `out` for each place (velocities `vel`, entities `ent`).
    pub fn add(&self, vel: &[[f32; 3]], ent: &[u32], out: &mut [[f32; 3]]) {
        for ((o, v), &e) in out.iter_mut().zip(vel).zip(ent) {
            if let Some(Some((a, b))) = self.terms.get(e as usize) {
                for c in 0..3 {
                    o[c] += a[c] + b * v[c];
                }
            }
        }
    }
}

/// Places a fast-pass group holds (the lanes of [`curl_noise_lanes`]).
pub const LANES: usize = 8;
/// Places a parallel task of the fast pass takes.
const FAST_CHUNK: usize = 4096;
type L = [f32; LANES];
type B = [bool; LANES];

/// A field's constants in `f32`, for [`Fields::apply_fast`].
#[derive(Debug, Clone)]
struct Plan {
    kind: PlanKind,
    magnitude: f32,
    position: [f32; 3],
    direction: [f32; 3],
    max_distance: Option<f32>,
    falloff: f32,
    volume: PlanVolume,
    affects: Vec<bool>,
}

#[derive(Debug, Clone, Copy)]
enum PlanKind {
    Uniform,
    Air { speed: f32 },
    Drag,
    Radial,
    Newton { min_distance: f32 },
    Vortex,
    Turbulence { frequency: f32, drift: f32 },
}

#[derive(Debug, Clone, Copy)]
enum PlanVolume {
    Infinite,
    Sphere { radius2: f32 },
    Box { half: [f32; 3] },
    Cylinder { radius2: f32, half_height: f32 },
}

impl Plan {
    /// `field`'s constants at time `t` (seconds).
    fn of(field: &ResolvedField, t: f64) -> Plan {
        let f = &field.desc;
        let v = |a: [f64; 3]| a.map(|c| c as f32);
        Plan {
            kind: match f.kind {
                FieldType::Uniform => PlanKind::Uniform,
                FieldType::Air { speed } => PlanKind::Air {
                    speed: speed as f32,
                },
                FieldType::Drag => PlanKind::Drag,
                FieldType::Radial => PlanKind::Radial,
                FieldType::Newton { min_distance } => PlanKind::Newton {
                    min_distance: min_distance as f32,
                },
                FieldType::Vortex => PlanKind::Vortex,
                FieldType::Turbulence { frequency, phase } => PlanKind::Turbulence {
                    frequency: frequency as f32,
                    drift: (phase * t) as f32,
                },
            },
            magnitude: f.magnitude as f32,
            position: v(f.position),
            direction: v(f.direction),
            max_distance: f.max_distance.map(|m| m as f32),
            falloff: f.falloff as f32,
            volume: match f.volume {
                FieldVolume::Infinite => PlanVolume::Infinite,
                FieldVolume::Sphere { radius } => PlanVolume::Sphere {
                    radius2: (radius * radius) as f32,
                },
                FieldVolume::Box { size } => PlanVolume::Box {
                    half: size.map(|s| (s / 2.0) as f32),
                },
                FieldVolume::Cylinder { radius, height } => PlanVolume::Cylinder {
                    radius2: (radius * radius) as f32,
                    half_height: (height / 2.0) as f32,
                },
            },
            affects: field.affects.clone(),
        }
    }
}

#[inline(always)]
fn lanes(f: impl Fn(usize) -> f32) -> L {
    std::array::from_fn(f)
}

/// One parallel task of [`Fields::apply_fast`]: its places' state and forces.
struct FastPass<'a> {
    plans: &'a [Plan],
    /// Each entity's particle mass (mass).
    mass: &'a [f32],
    pos: &'a [[f32; 3]],
    vel: &'a [[f32; 3]],
    ent: &'a [u32],
    out: &'a mut [[f32; 3]],
}

impl Kernel for &mut FastPass<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: Lanes>(self, _simd: S) {
        self.go();
    }
}

impl FastPass<'_> {
    /// The pass over the task's places, [`LANES`] at a time.
    #[inline(always)]
    fn go(&mut self) {
        let n = self.out.len();
        let mut lo = 0;
        while lo < n {
            let m = (n - lo).min(LANES);
            let mut x = [[0.0f32; LANES]; 3];
            let mut v = [[0.0f32; LANES]; 3];
            let mut e = [usize::MAX; LANES];
            for l in 0..m {
                e[l] = self.ent[lo + l] as usize;
                for c in 0..3 {
                    x[c][l] = self.pos[lo + l][c];
                    v[c][l] = self.vel[lo + l][c];
                }
            }
            let mut sum = [[0.0f32; LANES]; 3];
            let mut any = [false; LANES];
            for plan in self.plans {
                let mut on = [false; LANES];
                for l in 0..m {
                    on[l] = plan.affects.get(e[l]).copied().unwrap_or(false);
                    any[l] |= on[l];
                }
                if on.iter().all(|&o| !o) {
                    continue;
                }
                let mass = lanes(|l| {
                    if on[l] {
                        self.mass.get(e[l]).copied().unwrap_or(0.0)
                    } else {
                        0.0
                    }
                });
                plan_force(plan, &x, &v, &mass, &mut on, &mut sum);
            }
            for l in 0..m {
                if any[l] {
                    for (c, s) in sum.iter().enumerate() {
                        self.out[lo + l][c] += s[l];
                    }
                }
            }
            lo += m;
        }
    }
}

/// Adds `plan`'s force on the lanes `on` (at positions `x`, velocities `v`, masses
/// `mass`; SoA) to `sum`; `on` loses the lanes outside its volume or max distance.
#[inline(always)]
fn plan_force(plan: &Plan, x: &[L; 3], v: &[L; 3], mass: &L, on: &mut B, sum: &mut [L; 3]) {
    let d: [L; 3] = std::array::from_fn(|c| lanes(|l| x[c][l] - plan.position[c]));
    let r2 = lanes(|l| d[0][l] * d[0][l] + d[1][l] * d[1][l] + d[2][l] * d[2][l]);
    let r = lanes(|l| r2[l].sqrt());
    let inside: B = match plan.volume {
        PlanVolume::Infinite => [true; LANES],
        PlanVolume::Sphere { radius2 } => std::array::from_fn(|l| r2[l] <= radius2),
        PlanVolume::Box { half } => std::array::from_fn(|l| {
            d[0][l].abs() <= half[0] && d[1][l].abs() <= half[1] && d[2][l].abs() <= half[2]
        }),
        PlanVolume::Cylinder {
            radius2,
            half_height,
        } => std::array::from_fn(|l| {
            d[0][l] * d[0][l] + d[2][l] * d[2][l] <= radius2 && d[1][l].abs() <= half_height
        }),
    };
    let mut s = [plan.magnitude; LANES];
    for l in 0..LANES {
        on[l] &= inside[l];
    }
    if let Some(max) = plan.max_distance {
        for l in 0..LANES {
            on[l] &= r[l] <= max;
        }
        if plan.falloff > 0.0 {
            let base = lanes(|l| (1.0 - r[l] / max).max(0.0));
            for l in 0..LANES {
                s[l] *= match plan.falloff {
                    1.0 => base[l],
                    2.0 => base[l] * base[l],
                    k => base[l].powf(k),
                };
            }
        }
    }
    if on.iter().all(|&o| !o) {
        return;
    }
    let dir = plan.direction;
    let f: [L; 3] = match plan.kind {
        PlanKind::Uniform => std::array::from_fn(|c| lanes(|l| dir[c] * s[l])),
        PlanKind::Air { speed } => {
            std::array::from_fn(|c| lanes(|l| (dir[c] * speed - v[c][l]) * (s[l] * mass[l])))
        }
        PlanKind::Drag => std::array::from_fn(|c| lanes(|l| v[c][l] * (-s[l] * mass[l]))),
        PlanKind::Radial => std::array::from_fn(|c| {
            lanes(|l| {
                if r[l] > 0.0 {
                    d[c][l] * (s[l] / r[l])
                } else {
                    0.0
                }
            })
        }),
        PlanKind::Newton { min_distance } => {
            let k = lanes(|l| {
                let rr = r[l].max(min_distance);
                -s[l] * mass[l] / (rr * rr * rr)
            });
            std::array::from_fn(|c| lanes(|l| d[c][l] * k[l]))
        }
        PlanKind::Vortex => {
            let cr = [
                lanes(|l| dir[1] * d[2][l] - dir[2] * d[1][l]),
                lanes(|l| dir[2] * d[0][l] - dir[0] * d[2][l]),
                lanes(|l| dir[0] * d[1][l] - dir[1] * d[0][l]),
            ];
            let k = lanes(|l| {
                let n = (cr[0][l] * cr[0][l] + cr[1][l] * cr[1][l] + cr[2][l] * cr[2][l]).sqrt();
                if n > 0.0 { s[l] / n } else { 0.0 }
            });
            std::array::from_fn(|c| lanes(|l| cr[c][l] * k[l]))
        }
        PlanKind::Turbulence { frequency, drift } => {
            let p: [L; 3] = std::array::from_fn(|c| lanes(|l| frequency * x[c][l] + drift));
            let curl = curl_noise_lanes(&p);
            std::array::from_fn(|c| lanes(|l| curl[c][l] * s[l]))
        }
    };
    for c in 0..3 {
        for l in 0..LANES {
            sum[c][l] += if on[l] { f[c][l] } else { 0.0 };
        }
    }
}

/// [`curl_noise`] at [`LANES`] points (SoA, `f32`), the three channels sharing one
/// lattice walk: each corner's fade weights and the hash's position part once, each
/// channel's gradient from [`hash3`]'s index `h % 12` into `GRADIENTS` by its bits
/// (`h % 12 = 4 ((h >> 2) % 3) + (h & 3)`: the group of three, then two signs) instead
/// of a table, and only the two derivatives of each channel the curl takes.
#[inline(always)]
pub fn curl_noise_lanes(p: &[L; 3]) -> [L; 3] {
    let i: [L; 3] = std::array::from_fn(|c| lanes(|l| p[c][l].floor()));
    let u: [L; 3] = std::array::from_fn(|c| lanes(|l| p[c][l] - i[c][l]));
    let w: [L; 3] = std::array::from_fn(|c| {
        lanes(|l| {
            let t = u[c][l];
            t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
        })
    });
    let dw: [L; 3] = std::array::from_fn(|c| {
        lanes(|l| {
            let t = u[c][l];
            30.0 * t * t * (t * (t - 2.0) + 1.0)
        })
    });
    let ii: [[u32; LANES]; 3] =
        std::array::from_fn(|c| std::array::from_fn(|l| i[c][l] as i32 as u32));
    // The curl's six derivatives: ∂N₀/∂y, ∂N₀/∂z, ∂N₁/∂x, ∂N₁/∂z, ∂N₂/∂x, ∂N₂/∂y.
    let mut g = [[0.0f32; LANES]; 6];
    for corner in 0..8u32 {
        let c = [corner & 1, (corner >> 1) & 1, (corner >> 2) & 1];
        let mut base = [0u32; LANES];
        let mut dd = [[0.0f32; LANES]; 3];
        let mut wk = [[0.0f32; LANES]; 3];
        let mut dwk = [[0.0f32; LANES]; 3];
        for l in 0..LANES {
            base[l] = ii[0][l].wrapping_add(c[0]).wrapping_mul(0x8da6_b343)
                ^ ii[1][l].wrapping_add(c[1]).wrapping_mul(0xd816_3841)
                ^ ii[2][l].wrapping_add(c[2]).wrapping_mul(0xcb1a_b31f);
            for k in 0..3 {
                let one = c[k] == 1;
                dd[k][l] = u[k][l] - c[k] as f32;
                wk[k][l] = if one { w[k][l] } else { 1.0 - w[k][l] };
                dwk[k][l] = if one { dw[k][l] } else { -dw[k][l] };
            }
        }
        let weight = lanes(|l| wk[0][l] * wk[1][l] * wk[2][l]);
        let dweight = [
            lanes(|l| dwk[0][l] * wk[1][l] * wk[2][l]),
            lanes(|l| wk[0][l] * dwk[1][l] * wk[2][l]),
            lanes(|l| wk[0][l] * wk[1][l] * dwk[2][l]),
        ];
        for channel in 0..3u32 {
            // The two axes of this channel's derivatives the curl takes.
            let (a0, a1) = [(1, 2), (0, 2), (0, 1)][channel as usize];
            for l in 0..LANES {
                let mut h = base[l] ^ channel.wrapping_mul(0x1656_67b1);
                h ^= h >> 16;
                h = h.wrapping_mul(0x7feb_352d);
                h ^= h >> 15;
                h = h.wrapping_mul(0x846c_a68b);
                h ^= h >> 16;
                let group = mod3(h >> 2);
                let sa = 1.0 - (h & 1) as f32 * 2.0;
                let sb = 1.0 - (h & 2) as f32;
                // GRADIENTS[4 group + (h & 3)]: (sa, sb, 0), (sa, 0, sb) or (0, sa, sb).
                let gv = [
                    if group == 2 { 0.0 } else { sa },
                    if group == 0 {
                        sb
                    } else if group == 2 {
                        sa
                    } else {
                        0.0
                    },
                    if group == 0 { 0.0 } else { sb },
                ];
                let gd = gv[0] * dd[0][l] + gv[1] * dd[1][l] + gv[2] * dd[2][l];
                let o = 2 * channel as usize;
                g[o][l] += weight[l] * gv[a0] + gd * dweight[a0][l];
                g[o + 1][l] += weight[l] * gv[a1] + gd * dweight[a1][l];
            }
        }
    }
    [
        lanes(|l| g[5][l] - g[3][l]),
        lanes(|l| g[1][l] - g[4][l]),
        lanes(|l| g[2][l] - g[0][l]),
    ]
}

/// `q % 3` for `q < 2³⁰` in shifts, masks, adds and one multiply (no division: it
/// vectorises): `2¹⁶ ≡ 2⁸ ≡ 1 (mod 3)` folds `q` below 768, then `⌊683 q / 2¹¹⌋`
/// is `⌊q / 3⌋` there.
#[inline(always)]
fn mod3(q: u32) -> u32 {
    let a = (q >> 16) + (q & 0xffff);
    let b = (a >> 8) + (a & 0xff);
    b - 3 * ((b * 683) >> 11)
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// Whether `d = x - Position` (length) lies in the volume.
pub fn inside(volume: &FieldVolume, d: [f64; 3]) -> bool {
    match *volume {
        FieldVolume::Infinite => true,
        FieldVolume::Sphere { radius } => dot(d, d) <= radius * radius,
        FieldVolume::Box { size } => (0..3).all(|k| d[k].abs() <= size[k] / 2.0),
        FieldVolume::Cylinder { radius, height } => {
            d[0] * d[0] + d[2] * d[2] <= radius * radius && d[1].abs() <= height / 2.0
        }
    }
}

/// The force (mass·length/time²) of field `f` at time `t` (seconds) on a particle at
/// `x` (length) with velocity `v` (length/time) and mass `m` (mass). See the module
/// documentation for each type's formula.
pub fn field_force(f: &FieldDesc, x: [f64; 3], v: [f64; 3], m: f64, t: f64) -> [f64; 3] {
    let d = sub(x, f.position);
    if !inside(&f.volume, d) {
        return [0.0; 3];
    }
    let r = norm(d);
    let mut s = f.magnitude;
    if let Some(max) = f.max_distance {
        if crate::model::beyond_cutoff(r, max) && r != max {
            return [0.0; 3];
        }
        if f.falloff > 0.0 {
            s *= (1.0 - r / max).powf(f.falloff);
        }
    }
    match f.kind {
        FieldType::Uniform => scale(f.direction, s),
        FieldType::Air { speed } => scale(sub(scale(f.direction, speed), v), s * m),
        FieldType::Drag => scale(v, -s * m),
        FieldType::Radial => {
            if r > 0.0 {
                scale(d, s / r)
            } else {
                [0.0; 3]
            }
        }
        FieldType::Newton { min_distance } => {
            let rr = r.max(min_distance);
            scale(d, -s * m / (rr * rr * rr))
        }
        FieldType::Vortex => {
            let c = cross(f.direction, d);
            let n = norm(c);
            if n > 0.0 { scale(c, s / n) } else { [0.0; 3] }
        }
        FieldType::Turbulence { frequency, phase } => {
            let drift = phase * t;
            let p = [
                frequency * x[0] + drift,
                frequency * x[1] + drift,
                frequency * x[2] + drift,
            ];
            scale(curl_noise(p), s)
        }
    }
}

/// A 32-bit integer hash (Jarzynski and Olano 2020's PCG3D-style mix, one lane): the
/// same in WGSL (`u32` arithmetic wraps in both).
#[inline]
pub fn hash3(ix: i32, iy: i32, iz: i32, channel: u32) -> u32 {
    let mut h = (ix as u32).wrapping_mul(0x8da6_b343)
        ^ (iy as u32).wrapping_mul(0xd816_3841)
        ^ (iz as u32).wrapping_mul(0xcb1a_b31f)
        ^ channel.wrapping_mul(0x1656_67b1);
    h ^= h >> 16;
    h = h.wrapping_mul(0x7feb_352d);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846c_a68b);
    h ^= h >> 16;
    h
}

/// The 12 gradient directions of improved Perlin noise (the cube's edge midpoints).
const GRADIENTS: [[f64; 3]; 12] = [
    [1.0, 1.0, 0.0],
    [-1.0, 1.0, 0.0],
    [1.0, -1.0, 0.0],
    [-1.0, -1.0, 0.0],
    [1.0, 0.0, 1.0],
    [-1.0, 0.0, 1.0],
    [1.0, 0.0, -1.0],
    [-1.0, 0.0, -1.0],
    [0.0, 1.0, 1.0],
    [0.0, -1.0, 1.0],
    [0.0, 1.0, -1.0],
    [0.0, -1.0, -1.0],
];

/// Gradient noise (Perlin 2002, quintic fade, hashed gradients of [`hash3`] on
/// `channel`) at `p`, and its analytic gradient: `(value, [∂/∂x, ∂/∂y, ∂/∂z])`.
pub fn gradient_noise(p: [f64; 3], channel: u32) -> (f64, [f64; 3]) {
    let i = p.map(|c| c.floor());
    let u = [p[0] - i[0], p[1] - i[1], p[2] - i[2]];
    let fade = |t: f64| t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
    let dfade = |t: f64| 30.0 * t * t * (t * (t - 2.0) + 1.0);
    let w = u.map(fade);
    let dw = u.map(dfade);
    let (ix, iy, iz) = (i[0] as i32, i[1] as i32, i[2] as i32);
    let mut value = 0.0;
    let mut grad = [0.0; 3];
    for corner in 0..8u32 {
        let c = [corner & 1, (corner >> 1) & 1, (corner >> 2) & 1];
        let g = GRADIENTS[(hash3(
            ix.wrapping_add(c[0] as i32),
            iy.wrapping_add(c[1] as i32),
            iz.wrapping_add(c[2] as i32),
            channel,
        ) % 12) as usize];
        let d = [u[0] - c[0] as f64, u[1] - c[1] as f64, u[2] - c[2] as f64];
        let gd = dot(g, d);
        // Trilinear weight of the corner and its derivative along each axis.
        let wk = |k: usize| if c[k] == 1 { w[k] } else { 1.0 - w[k] };
        let dwk = |k: usize| if c[k] == 1 { dw[k] } else { -dw[k] };
        let weight = wk(0) * wk(1) * wk(2);
        value += weight * gd;
        let dweight = [
            dwk(0) * wk(1) * wk(2),
            wk(0) * dwk(1) * wk(2),
            wk(0) * wk(1) * dwk(2),
        ];
        for k in 0..3 {
            grad[k] += weight * g[k] + gd * dweight[k];
        }
    }
    (value, grad)
}

/// The curl of `ψ = (N₀, N₁, N₂)` at `p`, `N_c` the [`gradient_noise`] of channel `c`:
/// a divergence-free vector field of magnitude of order 1.
pub fn curl_noise(p: [f64; 3]) -> [f64; 3] {
    let (_, g0) = gradient_noise(p, 0);
    let (_, g1) = gradient_noise(p, 1);
    let (_, g2) = gradient_noise(p, 2);
    [g2[1] - g1[2], g0[2] - g2[0], g1[0] - g0[1]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_gradient_matches_finite_differences() {
        let h = 1e-6;
        for (k, p) in [[0.3, 1.7, -2.2], [5.01, -0.49, 0.0], [-3.3, 2.9, 7.77]]
            .into_iter()
            .enumerate()
        {
            let (_, g) = gradient_noise(p, k as u32);
            for a in 0..3 {
                let mut hi = p;
                let mut lo = p;
                hi[a] += h;
                lo[a] -= h;
                let fd =
                    (gradient_noise(hi, k as u32).0 - gradient_noise(lo, k as u32).0) / (2.0 * h);
                assert!(
                    (fd - g[a]).abs() < 1e-6,
                    "p {p:?} axis {a}: {fd} vs {}",
                    g[a]
                );
            }
        }
    }

    /// A small deterministic generator (splitmix64) in `[lo, hi)`.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self, lo: f64, hi: f64) -> f64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^= z >> 31;
            lo + (hi - lo) * (z >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    fn desc(kind: FieldType, volume: FieldVolume, max: Option<f64>, falloff: f64) -> FieldDesc {
        FieldDesc {
            kind,
            magnitude: 2.5,
            position: [1.0, -0.5, 2.0],
            direction: [0.0, 0.6, 0.8],
            max_distance: max,
            falloff,
            volume,
            affects: None,
        }
    }

    #[test]
    fn mod3_is_the_remainder() {
        let mut q = 0u32;
        while q < (1 << 30) {
            for k in q..q + 70_000 {
                assert_eq!(mod3(k), k % 3, "{k}");
            }
            q = q.wrapping_mul(3).wrapping_add(1_000_003) & ((1 << 30) - 1);
            if q < 70_000 {
                break;
            }
        }
        for k in ((1u32 << 30) - 70_000)..(1 << 30) {
            assert_eq!(mod3(k), k % 3, "{k}");
        }
    }

    /// The lanes' curl (one shared lattice walk, gradients by bits) against
    /// [`curl_noise`] in `f64` at the same (`f32`) points, cells' edges included.
    #[test]
    fn curl_noise_lanes_is_curl_noise() {
        let mut rng = Rng(7);
        let mut worst = 0.0f64;
        for round in 0..4000 {
            let p: [L; 3] = std::array::from_fn(|_| {
                std::array::from_fn(|l| {
                    if round % 10 == 0 && l < 3 {
                        // On and beside the lattice's planes.
                        (rng.next(-40.0, 40.0).round() + [0.0, 1e-6, -1e-6][l]) as f32
                    } else {
                        rng.next(-300.0, 300.0) as f32
                    }
                })
            });
            let fast = curl_noise_lanes(&p);
            for l in 0..LANES {
                let q = [p[0][l] as f64, p[1][l] as f64, p[2][l] as f64];
                let want = curl_noise(q);
                for c in 0..3 {
                    let err = (fast[c][l] as f64 - want[c]).abs();
                    worst = worst.max(err);
                    assert!(
                        err <= 2e-5 * (1.0 + want[c].abs()),
                        "p {q:?} component {c}: lanes {} vs {}",
                        fast[c][l],
                        want[c]
                    );
                }
            }
        }
        eprintln!("curl lanes vs f64: largest difference {worst:e}");
    }

    /// [`Fields::apply_fast`] at every level this machine runs (and its scalar build)
    /// against [`Fields::apply_reference`]: every type, every volume (points inside and
    /// outside each), with and without a max distance and falloffs, two entities one
    /// field leaves out, odd counts (a partial group of lanes).
    #[test]
    fn fast_fields_agree_with_the_reference() {
        let kinds = [
            FieldType::Uniform,
            FieldType::Air { speed: 3.0 },
            FieldType::Drag,
            FieldType::Radial,
            FieldType::Newton { min_distance: 0.5 },
            FieldType::Vortex,
            FieldType::Turbulence {
                frequency: 0.7,
                phase: 0.3,
            },
        ];
        let volumes = [
            FieldVolume::Infinite,
            FieldVolume::Sphere { radius: 3.0 },
            FieldVolume::Box {
                size: [4.0, 2.0, 6.0],
            },
            FieldVolume::Cylinder {
                radius: 2.5,
                height: 3.0,
            },
        ];
        let limits = [
            (None, 0.0),
            (Some(3.5), 0.0),
            (Some(3.5), 1.0),
            (Some(4.0), 2.0),
            (Some(4.0), 1.7),
        ];
        let mut levels =
            crate::simd::vector_levels_for_test("fast_fields_agree_with_the_reference");
        levels.insert(0, Level::Scalar);
        let mut rng = Rng(11);
        for kind in kinds {
            for volume in volumes {
                for (max, falloff) in limits {
                    let mut one = desc(kind, volume, max, falloff);
                    one.affects = Some(vec!["a".into()]);
                    let both = desc(FieldType::Uniform, FieldVolume::Infinite, None, 0.0);
                    for descs in [vec![desc(kind, volume, max, falloff)], vec![one, both]] {
                        let fields = Fields::of(&descs, &["a", "b"]);
                        let n = 203;
                        let pos: Vec<[f32; 3]> = (0..n)
                            .map(|_| {
                                [
                                    rng.next(-4.0, 6.0) as f32,
                                    rng.next(-5.0, 4.0) as f32,
                                    rng.next(-3.0, 7.0) as f32,
                                ]
                            })
                            .collect();
                        let vel: Vec<[f32; 3]> = (0..n)
                            .map(|_| [0, 1, 2].map(|_| rng.next(-2.0, 2.0) as f32))
                            .collect();
                        let ent: Vec<u32> = (0..n).map(|k| (k % 3 == 0) as u32).collect();
                        let mass = [0.8, 1.3];
                        let start: Vec<[f32; 3]> =
                            (0..n).map(|k| [k as f32 * 0.01, -1.0, 0.5]).collect();
                        let mut want = start.clone();
                        fields.apply_reference(1.25, &pos, &vel, &ent, &mass, &mut want);
                        assert_ne!(want, start, "{descs:?}: the fields act on some place");
                        for &level in &levels {
                            let mut got = start.clone();
                            fields.apply_fast(1.25, &pos, &vel, &ent, &mass, &mut got, level);
                            for k in 0..n {
                                for c in 0..3 {
                                    let (g, w) = (got[k][c] as f64, want[k][c] as f64);
                                    assert!(
                                        (g - w).abs() <= 2e-5 + 2e-5 * w.abs(),
                                        "{level:?} {descs:?} at {:?} v {:?} entity {}: \
                                         component {c} fast {g} vs reference {w}",
                                        pos[k],
                                        vel[k],
                                        ent[k]
                                    );
                                }
                            }
                        }
                    }
                }
            }
        }
    }
}
