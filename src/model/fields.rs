//! Fields: outside forces after Maya's set (issue 26; the thesis's 6.2, "external forces
//! such as air, wind, turbulences have not been considered"): uniform, air (wind),
//! drag, radial, newton (1/r²), vortex and turbulence, each with a magnitude, a falloff
//! within a max distance, a volume shape and the entities it acts on (the scene's
//! `<Field>`, [`FieldDesc`]).
//!
//! Entry points: [`Fields::of`] (the scene's fields, resolved against its entities),
//! [`field_force`] (the force of one field on one particle, in `f64`: the formula),
//! [`Fields::apply`] (the CPU pass: adds every field's force to a backend's force
//! array, before the integration; [`FastFields`] its `f32` constants, built once a
//! run), [`Held`] (the held turbulence's forces, in place order), [`curl_noise`] and [`simplex_noise`] (the
//! turbulence's noise, in `f64`), [`curl_noise_lanes`] (its `f32` twin, which the
//! WGSL pass ports line for line).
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
//! vector potential `ψ = (N₀, N₁, N₂)` of three channels of 3D simplex noise (4
//! corners a point, one hash a corner whose top bits give the three channels'
//! gradients), so it is divergence-free by construction (to rounding: the derivatives
//! are analytic), scaled so that each component's root mean square is about 1.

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
    /// The frame's substeps (the run's), which a turbulence's `Refresh` counts in
    /// ([`Fields::refresh`]); [`Fields::of`] leaves 1 (nothing held).
    pub substeps: u32,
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
        Fields {
            fields,
            substeps: 1,
        }
    }

    /// These fields in a run of `substeps` substeps a frame (a turbulence's `Refresh`
    /// counts in them: [`Fields::refresh`]).
    pub fn with_substeps(self, substeps: u32) -> Fields {
        Fields {
            substeps: substeps.max(1),
            ..self
        }
    }

    /// Whether there is no field.
    pub fn is_empty(&self) -> bool {
        self.fields.is_empty()
    }

    /// Substeps between two evaluations of field `f` (1 ..= the frame's substeps,
    /// counted from each frame's first substep): a turbulence's `Refresh` (default
    /// the frame's substeps, more counting as that), 1 for every other type.
    pub fn refresh(&self, f: &FieldDesc) -> u32 {
        match f.kind {
            FieldType::Turbulence { refresh, .. } => {
                refresh.unwrap_or(self.substeps).clamp(1, self.substeps)
            }
            _ => 1,
        }
    }

    /// Whether field `f`'s force is held over substeps ([`Held`]): its refresh is
    /// more than 1. [`Fields::apply`] leaves such fields out.
    pub fn holds(&self, f: &FieldDesc) -> bool {
        self.refresh(f) > 1
    }

    /// Whether some field's force is held ([`Held`]).
    pub fn any_held(&self) -> bool {
        self.fields.iter().any(|f| self.holds(&f.desc))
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
        if self.fields.iter().all(|f| self.holds(&f.desc)) {
            return;
        }
        self.apply_with(
            &FastFields::of(self, mass),
            t,
            pos,
            vel,
            ent,
            mass,
            force,
            level,
        )
    }

    /// [`Self::apply`] with the `f32` pass's constants `fast` built once
    /// ([`FastFields::of`] of these fields): in `f32` [`FastFields::apply`], in `f64`
    /// [`Self::apply_reference`] (told by downcasting the `Vec`s). The one dispatch the
    /// solver's every-substep pass and the held fields' evaluations share.
    #[allow(clippy::too_many_arguments, clippy::ptr_arg)] // the solver's arrays, as above
    pub fn apply_with<T: Real>(
        &self,
        fast: &FastFields,
        t: f64,
        pos: &Vec<[T; 3]>,
        vel: &Vec<[T; 3]>,
        ent: &[u32],
        mass: &[f64],
        force: &mut Vec<[T; 3]>,
        level: Level,
    ) {
        use std::any::Any;
        if let (Some(p), Some(v), Some(f)) = (
            (pos as &dyn Any).downcast_ref::<Vec<[f32; 3]>>(),
            (vel as &dyn Any).downcast_ref::<Vec<[f32; 3]>>(),
            (force as &mut dyn Any).downcast_mut::<Vec<[f32; 3]>>(),
        ) {
            return fast.apply(t, p, v, ent, f, level, true);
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
                    if self.holds(&field.desc) || !field.affects.get(e).copied().unwrap_or(false) {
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
        FastFields::of(self, mass).apply(t, pos, vel, ent, force, level, true);
    }
}

/// [`Fields::apply_fast`]'s constants, built once a run (the fields and the entities'
/// masses do not change between substeps; a turbulence's drift, which does, is set at
/// each [`FastFields::apply`]): the [`Affine`] sum, the other fields' `f32` plans (the
/// held ones left out: [`Held`]), the masses in `f32`.
#[derive(Debug, Clone, Default)]
pub struct FastFields {
    affine: Option<Affine>,
    plans: Vec<Plan>,
    mass: Vec<f32>,
}

impl FastFields {
    /// `fields`' constants over entities of particle masses `mass` (mass).
    pub fn of(fields: &Fields, mass: &[f64]) -> FastFields {
        FastFields {
            affine: Affine::of(&fields.fields, mass),
            plans: fields
                .fields
                .iter()
                .filter(|f| !Affine::takes(&f.desc) && !fields.holds(&f.desc))
                .map(|f| Plan::of(f, 0.0))
                .collect(),
            mass: mass.iter().map(|&m| m as f32).collect(),
        }
    }

    /// The affine fields' sum, where some field is affine.
    pub fn affine(&self) -> Option<&Affine> {
        self.affine.as_ref()
    }

    /// Whether some field is neither affine nor held (the pass must then run).
    pub fn has_plans(&self) -> bool {
        !self.plans.is_empty()
    }

    /// [`Fields::apply_fast`] at time `t` (seconds) with these constants, the affine
    /// sum added first where `affine` (else left out: the caller adds it, in the same
    /// order, as the CPU integration folds it, `src/backend/cpu/motion.rs`'s
    /// `add_fields`).
    #[allow(clippy::too_many_arguments)] // the solver's arrays, as in `Fields::apply_fast`
    pub fn apply(
        &self,
        t: f64,
        pos: &[[f32; 3]],
        vel: &[[f32; 3]],
        ent: &[u32],
        force: &mut [[f32; 3]],
        level: Level,
        affine: bool,
    ) {
        let affine = self.affine.as_ref().filter(|_| affine);
        if affine.is_none() && self.plans.is_empty() {
            return;
        }
        let timed: Vec<Plan>;
        let plans: &[Plan] = if self.plans.iter().any(|p| p.phase.is_some()) {
            timed = self.plans.iter().map(|p| p.at(t)).collect();
            &timed
        } else {
            &self.plans
        };
        force
            .par_chunks_mut(FAST_CHUNK)
            .enumerate()
            .for_each(|(c, out)| {
                let lo = c * FAST_CHUNK;
                if let Some(a) = affine {
                    a.add(&vel[lo..lo + out.len()], &ent[lo..lo + out.len()], out);
                }
                if plans.is_empty() {
                    return;
                }
                let mut pass = FastPass {
                    plans,
                    mass: &self.mass,
                    pos: &pos[lo..lo + out.len()],
                    vel: &vel[lo..lo + out.len()],
                    ent: &ent[lo..lo + out.len()],
                    out,
                    avx: None,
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

    /// Adds `a + b · v` to `out` for each place (velocities `vel`, entities `ent`):
    /// where every place's entity has the same term (one fluid, say), in one loop
    /// without look-ups (that vectorises), else entity by entity.
    pub fn add(&self, vel: &[[f32; 3]], ent: &[u32], out: &mut [[f32; 3]]) {
        let first = ent.first().and_then(|&e| self.terms.get(e as usize));
        if let Some(Some((a, b))) = first
            && (self.terms.iter().all(|t| t == &self.terms[0]) || ent.iter().all(|&e| e == ent[0]))
        {
            let (a, b) = (*a, *b);
            for (o, v) in out.iter_mut().zip(vel) {
                for c in 0..3 {
                    o[c] += a[c] + b * v[c];
                }
            }
            return;
        }
        for ((o, v), &e) in out.iter_mut().zip(vel).zip(ent) {
            if let Some(Some((a, b))) = self.terms.get(e as usize) {
                for c in 0..3 {
                    o[c] += a[c] + b * v[c];
                }
            }
        }
    }
}

/// The held turbulence (issue 26), on the CPU: a field whose [`Fields::refresh`] is
/// `r > 1` is evaluated at the substeps `j` of a frame with `j % r == 0` (always the
/// frame's first, so a run resumed at a frame boundary needs nothing saved) at that
/// substep's positions and time, and each particle keeps that force until the next
/// refresh, whatever reorders the arrays (sorts, removal, births). A particle without
/// one (born since the refresh) gets the force evaluated afresh, at its own position
/// and the substep's time, each substep until then. These are the semantics both
/// backends keep (the GPU's is `src/backend/gpu/kernels/fields.rs`).
///
/// Kept in place order, as the solver's state is: each held field's forces (force,
/// in the run's precision `T`) and which places are fresh (born since its refresh),
/// moved with the state wherever the state moves ([`Held::permute`] for a sort,
/// [`Held::move_place`] and [`Held::truncate`] for removal's compaction, [`Held::born`]
/// for births; [`Held::reset`] for a restored state, which refreshes at the next
/// substep). A refresh costs one evaluation of every place; a substep between, one
/// evaluation of the fresh places alone ([`Held::update`]); the forces are then added
/// to each place's force by the integration (`src/backend/cpu/motion.rs`'s
/// `add_fields`, after the fields evaluated every substep, in field order), or by
/// [`Held::add_to`].
#[derive(Debug, Clone, Default)]
pub struct Held<T> {
    /// One a held field, in scene order.
    fields: Vec<HeldField<T>>,
    /// The frame's substeps ([`Fields::substeps`]).
    substeps: u32,
    /// Each entity's particle mass (mass).
    mass: Vec<f64>,
    /// [`Held::permute`]'s scratch.
    scratch: Vec<[T; 3]>,
}

/// One held field.
#[derive(Debug, Clone)]
struct HeldField<T> {
    /// The field alone (evaluated every time it is asked: not held).
    one: Fields,
    /// Its `f32` pass's constants.
    fast: FastFields,
    /// Substeps between refreshes.
    refresh: u32,
    /// By place: its force (force) at the last refresh, or this substep's for a fresh
    /// place.
    force: Vec<[T; 3]>,
    /// By place: born since the last refresh.
    fresh: Vec<bool>,
    /// The fresh places, ascending.
    fresh_places: Vec<u32>,
    /// The substep (the run's count) of the last refresh; `None` before the first (and
    /// after [`Held::reset`]): the arrays are then empty and follow nothing.
    at: Option<u64>,
}

impl<T: Real> Held<T> {
    /// The held ones of `fields` (none: [`Held::is_empty`]) over entities of particle
    /// masses `mass` (mass).
    pub fn of(fields: &Fields, mass: &[f64]) -> Held<T> {
        let held = fields
            .fields
            .iter()
            .filter(|f| fields.holds(&f.desc))
            .map(|f| {
                let one = Fields {
                    fields: vec![f.clone()],
                    substeps: 1,
                };
                HeldField {
                    fast: FastFields::of(&one, mass),
                    one,
                    refresh: fields.refresh(&f.desc),
                    force: Vec::new(),
                    fresh: Vec::new(),
                    fresh_places: Vec::new(),
                    at: None,
                }
            })
            .collect();
        Held {
            fields: held,
            substeps: fields.substeps.max(1),
            mass: mass.to_vec(),
            scratch: Vec::new(),
        }
    }

    /// Whether no field is held.
    pub fn is_empty(&self) -> bool {
        self.fields.is_empty()
    }

    /// Readies the held forces of substep `step` (the run's count from 0, whose time is
    /// `t` seconds) for the places' state `pos`, `vel`, `ent`: refreshes the fields due
    /// (every place evaluated), else evaluates the fresh places alone; `level` the
    /// SIMD level of the `f32` pass. [`Held::forces`] then gives them.
    #[allow(clippy::ptr_arg)] // the solver's arrays (`Vec`s: the precision is told by them)
    pub fn update(
        &mut self,
        step: u64,
        t: f64,
        pos: &Vec<[T; 3]>,
        vel: &Vec<[T; 3]>,
        ent: &[u32],
        level: Level,
    ) {
        let in_frame = step % self.substeps as u64;
        let n = pos.len();
        for h in &mut self.fields {
            if h.at.is_none() || in_frame.is_multiple_of(h.refresh as u64) {
                h.force.clear();
                h.force.resize(n, [T::of(0.0); 3]);
                eval_into(h, t, pos, vel, ent, &self.mass, level);
                h.fresh.clear();
                h.fresh.resize(n, false);
                h.fresh_places.clear();
                h.at = Some(step);
                continue;
            }
            assert!(
                h.force.len() == n && h.fresh.len() == n,
                "the held forces follow the state's places"
            );
            if h.fresh_places.is_empty() {
                continue;
            }
            let gather = |a: &[[T; 3]]| -> Vec<[T; 3]> {
                h.fresh_places.iter().map(|&k| a[k as usize]).collect()
            };
            let (p, v) = (gather(pos), gather(vel));
            let e: Vec<u32> = h.fresh_places.iter().map(|&k| ent[k as usize]).collect();
            let mut now = vec![[T::of(0.0); 3]; p.len()];
            h.one
                .apply_with(&h.fast, t, &p, &v, &e, &self.mass, &mut now, level);
            for (&k, f) in h.fresh_places.iter().zip(now) {
                h.force[k as usize] = f;
            }
        }
    }

    /// The held fields' forces by place (force), in scene order, as the last
    /// [`Held::update`] left them: each to be added to the force in turn.
    pub fn forces(&self) -> Vec<&[[T; 3]]> {
        self.fields
            .iter()
            .filter(|h| h.at.is_some())
            .map(|h| &h.force[..])
            .collect()
    }

    /// Adds [`Held::forces`] to `force`, place by place, field after field.
    pub fn add_to(&self, force: &mut [[T; 3]]) {
        let held = self.forces();
        if held.is_empty() {
            return;
        }
        force
            .par_iter_mut()
            .with_min_len(4096)
            .enumerate()
            .for_each(|(k, f)| {
                for h in &held {
                    for c in 0..3 {
                        f[c] = f[c] + h[k][c];
                    }
                }
            });
    }

    /// The state was put in `order` (`order[s]`: the place before of the particle now
    /// at place `s`; the places after `order`'s length stayed): the held forces follow.
    pub fn permute(&mut self, order: &[u32]) {
        for h in self.fields.iter_mut().filter(|h| h.at.is_some()) {
            let n = h.force.len();
            self.scratch.clear();
            self.scratch.par_extend(
                order
                    .par_iter()
                    .with_min_len(4096)
                    .map(|&o| h.force[o as usize]),
            );
            self.scratch
                .extend_from_slice(&h.force[order.len().min(n)..]);
            std::mem::swap(&mut h.force, &mut self.scratch);
            if h.fresh_places.is_empty() {
                continue;
            }
            let fresh: Vec<bool> = order
                .iter()
                .map(|&o| h.fresh[o as usize])
                .chain(h.fresh[order.len().min(n)..].iter().copied())
                .collect();
            h.fresh = fresh;
            h.fresh_places = (0..h.fresh.len() as u32)
                .filter(|&k| h.fresh[k as usize])
                .collect();
        }
    }

    /// Removal's compaction moved the particle at place `from` to place `to` (`to <
    /// from`, places ascending): its held forces follow.
    #[inline]
    pub fn move_place(&mut self, to: usize, from: usize) {
        for h in self.fields.iter_mut().filter(|h| h.at.is_some()) {
            h.force[to] = h.force[from];
            h.fresh[to] = h.fresh[from];
        }
    }

    /// Removal's compaction kept `len` places, those before `first` where they were
    /// (after [`Held::move_place`] for each survivor from `first` on).
    pub fn truncate(&mut self, first: usize, len: usize) {
        for h in self.fields.iter_mut().filter(|h| h.at.is_some()) {
            h.force.truncate(len);
            h.fresh.truncate(len);
            let keep = h.fresh_places.partition_point(|&k| (k as usize) < first);
            h.fresh_places.truncate(keep);
            let from = first.min(len);
            h.fresh_places
                .extend((from..len).filter(|&k| h.fresh[k]).map(|k| k as u32));
        }
    }

    /// `count` particles were born, appended after the places: fresh for every held
    /// field until its next refresh.
    pub fn born(&mut self, count: usize) {
        for h in self.fields.iter_mut().filter(|h| h.at.is_some()) {
            let n = h.force.len();
            h.force.resize(n + count, [T::of(0.0); 3]);
            h.fresh.resize(n + count, true);
            h.fresh_places.extend((n..n + count).map(|k| k as u32));
        }
    }

    /// Forgets the held forces (a restored state): every held field refreshes at the
    /// next [`Held::update`], as in a run started from that state.
    pub fn reset(&mut self) {
        for h in &mut self.fields {
            h.at = None;
            h.force = Vec::new();
            h.fresh = Vec::new();
            h.fresh_places = Vec::new();
        }
    }

    /// Bytes held (capacities).
    pub fn heap_bytes(&self) -> usize {
        let v3 = std::mem::size_of::<[T; 3]>();
        self.scratch.capacity() * v3
            + self
                .fields
                .iter()
                .map(|h| {
                    h.force.capacity() * v3 + h.fresh.capacity() + 4 * h.fresh_places.capacity()
                })
                .sum::<usize>()
    }
}

/// Field `h`'s force at time `t` on every place into `h.force` (zeros).
#[allow(clippy::ptr_arg)] // `Held::update`'s arrays
fn eval_into<T: Real>(
    h: &mut HeldField<T>,
    t: f64,
    pos: &Vec<[T; 3]>,
    vel: &Vec<[T; 3]>,
    ent: &[u32],
    mass: &[f64],
    level: Level,
) {
    let mut out = std::mem::take(&mut h.force);
    h.one
        .apply_with(&h.fast, t, pos, vel, ent, mass, &mut out, level);
    h.force = out;
}

/// Places a fast-pass group holds (the lanes of [`curl_noise_lanes`]).
pub const LANES: usize = 8;
/// Places a parallel task of the fast pass takes.
const FAST_CHUNK: usize = 4096;
type L = [f32; LANES];
/// A lane mask: all ones (on) or 0 a lane (`u32`s vectorise; `bool`s do not).
type B = [u32; LANES];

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
    /// Whether it acts on every entity (no look-up a place).
    all: bool,
    /// A turbulence's `Phase` (1/time), whose drift [`Plan::at`] sets.
    phase: Option<f64>,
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
                FieldType::Turbulence {
                    frequency, phase, ..
                } => PlanKind::Turbulence {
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
            all: field.affects.iter().all(|&a| a),
            phase: match f.kind {
                FieldType::Turbulence { phase, .. } => Some(phase),
                _ => None,
            },
        }
    }

    /// This plan at time `t` (seconds): a turbulence's drift `Phase · t` (as
    /// [`Plan::of`] at `t` sets it).
    fn at(&self, t: f64) -> Plan {
        let mut p = self.clone();
        if let (PlanKind::Turbulence { drift, .. }, Some(phase)) = (&mut p.kind, p.phase) {
            *drift = (phase * t) as f32;
        }
        p
    }
}

impl Plan {
    /// Whether the force, the volume or the max distance reads the offset from
    /// `Position`.
    fn reads_offset(&self) -> bool {
        !matches!(self.volume, PlanVolume::Infinite)
            || self.max_distance.is_some()
            || matches!(
                self.kind,
                PlanKind::Radial | PlanKind::Newton { .. } | PlanKind::Vortex
            )
    }
}

impl PlanKind {
    /// Whether the force reads the particle's velocity.
    fn uses_velocity(&self) -> bool {
        matches!(self, PlanKind::Air { .. } | PlanKind::Drag)
    }

    /// Whether the force reads the particle's mass.
    fn uses_mass(&self) -> bool {
        matches!(
            self,
            PlanKind::Air { .. } | PlanKind::Drag | PlanKind::Newton { .. }
        )
    }
}

/// `[f(0), …, f(LANES - 1)]`, in a plain loop (inlined into the SIMD level's code:
/// `std::array::from_fn` is not, and its closures then run one lane at a time).
#[inline(always)]
fn lanes(f: impl Fn(usize) -> f32) -> L {
    let mut o = [0.0f32; LANES];
    for (l, v) in o.iter_mut().enumerate() {
        *v = f(l);
    }
    o
}

/// `[lanes(|l| f(0, l)), lanes(|l| f(1, l)), lanes(|l| f(2, l))]`.
#[inline(always)]
fn lanes3(f: impl Fn(usize, usize) -> f32) -> [L; 3] {
    [lanes(|l| f(0, l)), lanes(|l| f(1, l)), lanes(|l| f(2, l))]
}

/// `[f(0), …, f(LANES - 1)]` for masks.
#[inline(always)]
fn mask(f: impl Fn(usize) -> bool) -> B {
    let mut o = [0u32; LANES];
    for (l, v) in o.iter_mut().enumerate() {
        *v = 0u32.wrapping_sub(f(l) as u32);
    }
    o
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
    /// The AVX2 noise's token, where the pass runs at that level or above.
    avx: Option<Avx>,
}

/// What [`noise`] needs to run [`avx2::curl_noise`] (nothing elsewhere than x86-64).
#[cfg(target_arch = "x86_64")]
type Avx = pulp::x86::V3;
#[cfg(not(target_arch = "x86_64"))]
type Avx = ();

/// [`curl_noise_lanes`], in AVX2 where `avx` is given.
#[inline(always)]
fn noise(avx: Option<Avx>, p: &[L; 3]) -> [L; 3] {
    #[cfg(target_arch = "x86_64")]
    if let Some(s) = avx {
        return avx2::curl_noise(s, p);
    }
    let _ = avx;
    curl_noise_lanes(p)
}

impl Kernel for &mut FastPass<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: Lanes>(self, _simd: S) {
        #[cfg(target_arch = "x86_64")]
        if matches!(S::LEVEL, Level::Avx2 | Level::Avx512) {
            self.avx = pulp::x86::V3::try_new();
        }
        self.go();
    }
}

impl FastPass<'_> {
    /// The pass over the task's places, [`LANES`] at a time (full groups apart, so that
    /// their loops have a constant length).
    #[inline(always)]
    fn go(&mut self) {
        let n = self.out.len();
        let mut lo = 0;
        while lo + LANES <= n {
            self.group(lo, LANES);
            lo += LANES;
        }
        if lo < n {
            self.group(lo, n - lo);
        }
    }

    /// The places `lo..lo + m` (`m <= LANES`; lanes from `m` on are left out).
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // lanes and axes, as in the SoA arrays
    fn group(&mut self, lo: usize, m: usize) {
        let mut x = [[0.0f32; LANES]; 3];
        let mut v = [[0.0f32; LANES]; 3];
        let mut e = [usize::MAX; LANES];
        for l in 0..m {
            for c in 0..3 {
                x[c][l] = self.pos[lo + l][c];
            }
        }
        if self.plans.iter().any(|p| !p.all || p.kind.uses_mass()) {
            for l in 0..m {
                e[l] = self.ent[lo + l] as usize;
            }
        }
        if self.plans.iter().any(|p| p.kind.uses_velocity()) {
            for l in 0..m {
                for c in 0..3 {
                    v[c][l] = self.vel[lo + l][c];
                }
            }
        }
        let mut sum = [[0.0f32; LANES]; 3];
        let mut any = [0u32; LANES];
        for plan in self.plans {
            let mut on = if plan.all {
                mask(|l| l < m)
            } else {
                mask(|l| l < m && plan.affects.get(e[l]).copied().unwrap_or(false))
            };
            for l in 0..LANES {
                any[l] |= on[l];
            }
            if on.iter().all(|&o| o == 0) {
                continue;
            }
            let mass = if plan.kind.uses_mass() {
                lanes(|l| {
                    if on[l] != 0 {
                        self.mass.get(e[l]).copied().unwrap_or(0.0)
                    } else {
                        0.0
                    }
                })
            } else {
                [0.0; LANES]
            };
            plan_force(plan, &x, &v, &mass, &mut on, &mut sum, self.avx);
        }
        for l in 0..m {
            let o = &mut self.out[lo + l];
            for c in 0..3 {
                o[c] = if any[l] != 0 { o[c] + sum[c][l] } else { o[c] };
            }
        }
    }
}

/// Adds `plan`'s force on the lanes `on` (at positions `x`, velocities `v`, masses
/// `mass`; SoA) to `sum`; `on` loses the lanes outside its volume or max distance.
#[inline(always)]
fn plan_force(
    plan: &Plan,
    x: &[L; 3],
    v: &[L; 3],
    mass: &L,
    on: &mut B,
    sum: &mut [L; 3],
    avx: Option<Avx>,
) {
    // The offset from the field's place and its length, where a volume, a max
    // distance or the force reads them.
    let (d, r2, r) = if plan.reads_offset() {
        let d: [L; 3] = lanes3(|c, l| x[c][l] - plan.position[c]);
        let r2 = lanes(|l| d[0][l] * d[0][l] + d[1][l] * d[1][l] + d[2][l] * d[2][l]);
        let r = lanes(|l| r2[l].sqrt());
        (d, r2, r)
    } else {
        ([[0.0; LANES]; 3], [0.0; LANES], [0.0; LANES])
    };
    let inside: B = match plan.volume {
        PlanVolume::Infinite => [!0; LANES],
        PlanVolume::Sphere { radius2 } => mask(|l| r2[l] <= radius2),
        PlanVolume::Box { half } => mask(|l| {
            d[0][l].abs() <= half[0] && d[1][l].abs() <= half[1] && d[2][l].abs() <= half[2]
        }),
        PlanVolume::Cylinder {
            radius2,
            half_height,
        } => mask(|l| {
            d[0][l] * d[0][l] + d[2][l] * d[2][l] <= radius2 && d[1][l].abs() <= half_height
        }),
    };
    let mut s = [plan.magnitude; LANES];
    for l in 0..LANES {
        on[l] &= inside[l];
    }
    if let Some(max) = plan.max_distance {
        for l in 0..LANES {
            on[l] &= 0u32.wrapping_sub((r[l] <= max) as u32);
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
    if on.iter().all(|&o| o == 0) {
        return;
    }
    let dir = plan.direction;
    let f: [L; 3] = match plan.kind {
        PlanKind::Uniform => lanes3(|c, l| dir[c] * s[l]),
        PlanKind::Air { speed } => lanes3(|c, l| (dir[c] * speed - v[c][l]) * (s[l] * mass[l])),
        PlanKind::Drag => lanes3(|c, l| v[c][l] * (-s[l] * mass[l])),
        PlanKind::Radial => lanes3(|c, l| {
            if r[l] > 0.0 {
                d[c][l] * (s[l] / r[l])
            } else {
                0.0
            }
        }),
        PlanKind::Newton { min_distance } => {
            let k = lanes(|l| {
                let rr = r[l].max(min_distance);
                -s[l] * mass[l] / (rr * rr * rr)
            });
            lanes3(|c, l| d[c][l] * k[l])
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
            lanes3(|c, l| cr[c][l] * k[l])
        }
        PlanKind::Turbulence { frequency, drift } => {
            let p: [L; 3] = lanes3(|c, l| frequency * x[c][l] + drift);
            let curl = noise(avx, &p);
            lanes3(|c, l| curl[c][l] * s[l])
        }
    };
    for c in 0..3 {
        for l in 0..LANES {
            // f where on, +0.0 elsewhere.
            sum[c][l] += f32::from_bits(f[c][l].to_bits() & on[l]);
        }
    }
}

/// [`curl_noise`] at [`LANES`] points (SoA, `f32`), branch-free over `u32` and `f32`
/// lanes, each step one loop over the lanes (so that each is one vector instruction at
/// the level it runs at). The simplex is found from `p`'s floor and fraction (exact in
/// `f32`), `Σ⌊p⌋ = 3k + j` and the small remainder `(j + Σ(p - ⌊p⌋)) / 3` of the
/// skew, so that the offsets from the corners keep `f32` precision however far `p` is
/// from the origin; each corner's gradients are sign flips of `d` and `t⁴` by its
/// hash's top bits. Valid for `|p| < 2²²`.
#[inline(always)]
pub fn curl_noise_lanes(p: &[L; 3]) -> [L; 3] {
    let (f3, g3, r2) = (F3 as f32, G3 as f32, KERNEL_R2 as f32);
    let fl = lanes3(|c, l| p[c][l].floor());
    let r = lanes3(|c, l| p[c][l] - fl[c][l]);
    let sum = lanes(|l| fl[0][l] + fl[1][l] + fl[2][l]);
    let k = lanes(|l| (sum[l] * f3).floor());
    let j = lanes(|l| sum[l] - 3.0 * k[l]);
    let sigma = lanes(|l| (r[0][l] + r[1][l] + r[2][l] + j[l]) * f3);
    let c = lanes3(|a, l| (r[a][l] + sigma[l]).floor());
    let t = lanes(|l| (j[l] + c[0][l] + c[1][l] + c[2][l]) * g3);
    let x0 = lanes3(|a, l| r[a][l] - c[a][l] + t[l]);
    let cell_of = |a: usize| ulanes(|l| lattice_u32(fl[a][l] + k[l] + c[a][l]));
    let cell = [cell_of(0), cell_of(1), cell_of(2)];
    // The axes' order (all ones or zeros a lane), then the corners of one and two axes.
    let ge = |a: usize, b: usize| ulanes(|l| 0u32.wrapping_sub((x0[a][l] >= x0[b][l]) as u32));
    let (xy, yz, xz) = (ge(0, 1), ge(1, 2), ge(0, 2));
    let o1 = [
        ulanes(|l| xy[l] & xz[l]),
        ulanes(|l| !xy[l] & yz[l]),
        ulanes(|l| !xz[l] & !yz[l]),
    ];
    let o2 = [
        ulanes(|l| xy[l] | xz[l]),
        ulanes(|l| !xy[l] | yz[l]),
        ulanes(|l| !xz[l] | !yz[l]),
    ];
    let mut curl = [[0.0f32; LANES]; 3];
    for corner in 0..4 {
        let o = match corner {
            0 => [[0u32; LANES]; 3],
            1 => o1,
            2 => o2,
            _ => [[!0u32; LANES]; 3],
        };
        let shift = corner as f32 * g3;
        let d = lanes3(|a, l| x0[a][l] - f32::from_bits(o[a][l] & 1f32.to_bits()) + shift);
        let t =
            lanes(|l| (r2 - (d[0][l] * d[0][l] + d[1][l] * d[1][l] + d[2][l] * d[2][l])).max(0.0));
        let t2 = lanes(|l| t[l] * t[l]);
        let m = lanes(|l| -8.0 * t2[l] * t[l]);
        let t4 = lanes(|l| t2[l] * t2[l]);
        let at =
            |a: usize, mul: u32| ulanes(|l| cell[a][l].wrapping_sub(o[a][l]).wrapping_mul(mul));
        let (hx, hy, hz) = (at(0, 0x8da6_b343), at(1, 0xd816_3841), at(2, 0xcb1a_b31f));
        let h = ulanes(|l| hx[l] ^ hy[l] ^ hz[l]);
        let h = ulanes(|l| h[l] ^ (h[l] >> 16));
        let h = ulanes(|l| h[l].wrapping_mul(0x7feb_352d));
        let h = ulanes(|l| h[l] ^ (h[l] >> 15));
        let h = ulanes(|l| h[l].wrapping_mul(0x846c_a68b));
        // Bit 31 - s of `h` at bit 31, and `v` with it as its sign: channel c's
        // gradient component a is the sign of bit 31 - (3 c + a).
        let bit = |s: u32| ulanes(|l| (h[l] << s) & 0x8000_0000);
        let flip = |v: &L, s: &[u32; LANES]| lanes(|l| f32::from_bits(v[l].to_bits() ^ s[l]));
        let sb: [[u32; LANES]; 9] = [
            bit(0),
            bit(1),
            bit(2),
            bit(3),
            bit(4),
            bit(5),
            bit(6),
            bit(7),
            bit(8),
        ];
        let gd = |ch: usize| {
            let (u, v, w) = (
                flip(&d[0], &sb[3 * ch]),
                flip(&d[1], &sb[3 * ch + 1]),
                flip(&d[2], &sb[3 * ch + 2]),
            );
            lanes(|l| u[l] + v[l] + w[l])
        };
        let q = [gd(0), gd(1), gd(2)];
        let ta = |s: usize, u: usize| {
            let (a, b) = (flip(&t4, &sb[s]), flip(&t4, &sb[u]));
            lanes(|l| a[l] - b[l])
        };
        let ta = [ta(7, 5), ta(2, 6), ta(3, 1)];
        let b = [
            lanes(|l| d[1][l] * q[2][l] - d[2][l] * q[1][l]),
            lanes(|l| d[2][l] * q[0][l] - d[0][l] * q[2][l]),
            lanes(|l| d[0][l] * q[1][l] - d[1][l] * q[0][l]),
        ];
        for a in 0..3 {
            curl[a] = lanes(|l| curl[a][l] + (ta[a][l] + m[l] * b[a][l]));
        }
    }
    let s = CURL_SCALE as f32;
    lanes3(|a, l| curl[a][l] * s)
}

/// `[f(0), …, f(LANES - 1)]` for `u32` lanes.
#[inline(always)]
fn ulanes(f: impl Fn(usize) -> u32) -> [u32; LANES] {
    let mut o = [0u32; LANES];
    for (l, v) in o.iter_mut().enumerate() {
        *v = f(l);
    }
    o
}

/// [`curl_noise_lanes`] in AVX2 and FMA (x86-64 at [`Level::Avx2`] and above): the
/// same steps on eight `f32` lanes held in registers (the plain-array version is left
/// to the compiler, which keeps its arrays in memory), products summed by fused
/// multiply-adds: within `f32` rounding of it. Helpers are functions, not closures:
/// an outlined closure would run the intrinsics without the target's features.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{CURL_SCALE, F3, G3, KERNEL_R2, L, LANES};
    use bytemuck::cast;
    use pulp::x86::V3;
    use std::arch::x86_64::{__m256, __m256i};

    #[inline(always)]
    fn splat(s: V3, v: f32) -> __m256 {
        s.avx._mm256_set1_ps(v)
    }
    #[inline(always)]
    fn usplat(s: V3, v: u32) -> __m256i {
        s.avx._mm256_set1_epi32(v as i32)
    }
    #[inline(always)]
    fn add(s: V3, a: __m256, b: __m256) -> __m256 {
        s.avx._mm256_add_ps(a, b)
    }
    #[inline(always)]
    fn sub(s: V3, a: __m256, b: __m256) -> __m256 {
        s.avx._mm256_sub_ps(a, b)
    }
    #[inline(always)]
    fn mul(s: V3, a: __m256, b: __m256) -> __m256 {
        s.avx._mm256_mul_ps(a, b)
    }
    #[inline(always)]
    fn floor(s: V3, a: __m256) -> __m256 {
        s.avx._mm256_floor_ps(a)
    }
    #[inline(always)]
    fn bits(s: V3, a: __m256) -> __m256i {
        s.avx._mm256_castps_si256(a)
    }
    #[inline(always)]
    fn float(s: V3, a: __m256i) -> __m256 {
        s.avx._mm256_castsi256_ps(a)
    }
    #[inline(always)]
    fn and(s: V3, a: __m256i, b: __m256i) -> __m256i {
        s.avx2._mm256_and_si256(a, b)
    }
    #[inline(always)]
    fn or(s: V3, a: __m256i, b: __m256i) -> __m256i {
        s.avx2._mm256_or_si256(a, b)
    }
    #[inline(always)]
    fn xor(s: V3, a: __m256i, b: __m256i) -> __m256i {
        s.avx2._mm256_xor_si256(a, b)
    }
    /// `!a & b`.
    #[inline(always)]
    fn andnot(s: V3, a: __m256i, b: __m256i) -> __m256i {
        s.avx2._mm256_andnot_si256(a, b)
    }
    #[inline(always)]
    fn not(s: V3, a: __m256i) -> __m256i {
        xor(s, a, usplat(s, !0))
    }
    /// All ones where `a >= b`.
    #[inline(always)]
    fn ge(s: V3, a: __m256, b: __m256) -> __m256i {
        bits(s, s.avx._mm256_cmp_ps::<29>(a, b)) // _CMP_GE_OQ
    }
    #[inline(always)]
    fn mul32(s: V3, a: __m256i, b: u32) -> __m256i {
        s.avx2._mm256_mullo_epi32(a, usplat(s, b))
    }
    /// `v` with bit 31 of `sign` as its sign flipped.
    #[inline(always)]
    fn flip(s: V3, v: __m256, sign: __m256i) -> __m256 {
        float(s, xor(s, bits(s, v), sign))
    }
    /// Bit `31 - K` of `h` alone, at bit 31.
    #[inline(always)]
    fn bit<const K: i32>(s: V3, h: __m256i) -> __m256i {
        and(s, s.avx2._mm256_slli_epi32::<K>(h), usplat(s, 0x8000_0000))
    }

    #[inline(always)]
    pub fn curl_noise(s: V3, p: &[L; 3]) -> [L; 3] {
        let fma = s.fma;
        let p: [__m256; 3] = [cast(p[0]), cast(p[1]), cast(p[2])];
        let (f3, g3) = (splat(s, F3 as f32), splat(s, G3 as f32));
        let fl = [floor(s, p[0]), floor(s, p[1]), floor(s, p[2])];
        let r = [
            sub(s, p[0], fl[0]),
            sub(s, p[1], fl[1]),
            sub(s, p[2], fl[2]),
        ];
        let sum = add(s, add(s, fl[0], fl[1]), fl[2]);
        let k = floor(s, mul(s, sum, f3));
        let j = fma._mm256_fnmadd_ps(splat(s, 3.0), k, sum);
        let sigma = mul(s, add(s, add(s, add(s, r[0], r[1]), r[2]), j), f3);
        let c = [
            floor(s, add(s, r[0], sigma)),
            floor(s, add(s, r[1], sigma)),
            floor(s, add(s, r[2], sigma)),
        ];
        let t = mul(s, add(s, add(s, add(s, j, c[0]), c[1]), c[2]), g3);
        let x0 = [
            add(s, sub(s, r[0], c[0]), t),
            add(s, sub(s, r[1], c[1]), t),
            add(s, sub(s, r[2], c[2]), t),
        ];
        let (magic, magic_bits) = (splat(s, 12_582_912.0), usplat(s, 0x4b40_0000));
        let mut cell = [usplat(s, 0); 3];
        for a in 0..3 {
            let x = add(s, add(s, add(s, fl[a], k), c[a]), magic);
            cell[a] = s.avx2._mm256_sub_epi32(bits(s, x), magic_bits);
        }
        let (xy, yz, xz) = (
            ge(s, x0[0], x0[1]),
            ge(s, x0[1], x0[2]),
            ge(s, x0[0], x0[2]),
        );
        let o1 = [and(s, xy, xz), andnot(s, xy, yz), andnot(s, xz, not(s, yz))];
        let o2 = [or(s, xy, xz), or(s, not(s, xy), yz), not(s, and(s, xz, yz))];
        let (zero, ones, one_f) = (usplat(s, 0), usplat(s, !0), usplat(s, 1f32.to_bits()));
        let (r2, m8) = (splat(s, KERNEL_R2 as f32), splat(s, -8.0));
        let mul_by = [0x8da6_b343u32, 0xd816_3841, 0xcb1a_b31f];
        let mut curl = [s.avx._mm256_setzero_ps(); 3];
        for corner in 0..4 {
            let o = match corner {
                0 => [zero; 3],
                1 => o1,
                2 => o2,
                _ => [ones; 3],
            };
            let shift = splat(s, corner as f32 * G3 as f32);
            let mut d = [shift; 3];
            let mut h = usplat(s, 0);
            for a in 0..3 {
                d[a] = add(s, sub(s, x0[a], float(s, and(s, o[a], one_f))), shift);
                let at = s.avx2._mm256_sub_epi32(cell[a], o[a]);
                h = xor(s, h, mul32(s, at, mul_by[a]));
            }
            let dd = fma._mm256_fmadd_ps(
                d[2],
                d[2],
                fma._mm256_fmadd_ps(d[1], d[1], mul(s, d[0], d[0])),
            );
            let t = s
                .avx
                ._mm256_max_ps(sub(s, r2, dd), s.avx._mm256_setzero_ps());
            let t2 = mul(s, t, t);
            let m = mul(s, mul(s, m8, t2), t);
            let t4 = mul(s, t2, t2);
            h = xor(s, h, s.avx2._mm256_srli_epi32::<16>(h));
            h = mul32(s, h, 0x7feb_352d);
            h = xor(s, h, s.avx2._mm256_srli_epi32::<15>(h));
            h = mul32(s, h, 0x846c_a68b);
            let sb = [
                bit::<0>(s, h),
                bit::<1>(s, h),
                bit::<2>(s, h),
                bit::<3>(s, h),
                bit::<4>(s, h),
                bit::<5>(s, h),
                bit::<6>(s, h),
                bit::<7>(s, h),
                bit::<8>(s, h),
            ];
            let mut q = [shift; 3];
            for (ch, q) in q.iter_mut().enumerate() {
                let (u, v, w) = (
                    flip(s, d[0], sb[3 * ch]),
                    flip(s, d[1], sb[3 * ch + 1]),
                    flip(s, d[2], sb[3 * ch + 2]),
                );
                *q = add(s, add(s, u, v), w);
            }
            let ta = [
                sub(s, flip(s, t4, sb[7]), flip(s, t4, sb[5])),
                sub(s, flip(s, t4, sb[2]), flip(s, t4, sb[6])),
                sub(s, flip(s, t4, sb[3]), flip(s, t4, sb[1])),
            ];
            let b = [
                fma._mm256_fmsub_ps(d[1], q[2], mul(s, d[2], q[1])),
                fma._mm256_fmsub_ps(d[2], q[0], mul(s, d[0], q[2])),
                fma._mm256_fmsub_ps(d[0], q[1], mul(s, d[1], q[0])),
            ];
            for a in 0..3 {
                curl[a] = add(s, curl[a], fma._mm256_fmadd_ps(m, b[a], ta[a]));
            }
        }
        let sc = splat(s, CURL_SCALE as f32);
        let out: [[f32; LANES]; 3] = [
            cast(mul(s, curl[0], sc)),
            cast(mul(s, curl[1], sc)),
            cast(mul(s, curl[2], sc)),
        ];
        out
    }
}

/// The lattice coordinate `x` (an integer in `f32`, `|x| < 2²²`) as [`hash3`] takes it
/// (`x as i32 as u32`), branch-free: `x + 1.5 · 2²³` holds `x` in its low mantissa bits.
#[inline(always)]
fn lattice_u32(x: f32) -> u32 {
    (x + 12_582_912.0).to_bits().wrapping_sub(0x4b40_0000)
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
        FieldType::Turbulence {
            frequency, phase, ..
        } => {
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

/// The simplex lattice's skew (`F₃ = 1/3`: lattice coordinates `p + F₃ Σp`) and
/// unskew (`G₃ = 1/6`) factors.
const F3: f64 = 1.0 / 3.0;
const G3: f64 = 1.0 / 6.0;
/// The squared radius (noise units²) of a lattice corner's kernel
/// `max(0, R² - |d|²)⁴`: 1/2, so that a corner's kernel is 0 outside the simplices it
/// is a corner of (Gustavson's 0.6 reaches past them: the noise would jump there).
const KERNEL_R2: f64 = 0.5;
/// The curl's scale: each component's root mean square over space is then about 1
/// (0.99 measured on 150 000 random points), as the Perlin curl it replaced.
const CURL_SCALE: f64 = 25.0;

/// A 32-bit integer hash of a lattice corner (Jarzynski and Olano 2020's PCG3D-style
/// mix, one lane): the same in WGSL (`u32` arithmetic wraps in both). Only its top 9
/// bits are used ([`corner_gradients`]), which the last `h ^= h >> 16` leaves as they
/// are, so the fast versions skip it.
#[inline]
pub fn hash3(ix: i32, iy: i32, iz: i32) -> u32 {
    let mut h = (ix as u32).wrapping_mul(0x8da6_b343)
        ^ (iy as u32).wrapping_mul(0xd816_3841)
        ^ (iz as u32).wrapping_mul(0xcb1a_b31f);
    h ^= h >> 16;
    h = h.wrapping_mul(0x7feb_352d);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846c_a68b);
    h ^= h >> 16;
    h
}

/// The three channels' gradients at a corner of hash `h`: component `a` of channel
/// `c`'s is `-1` where bit `31 - (3 c + a)` of `h` is set, else `+1` (the cube's 8
/// diagonals; one hash a corner for all three channels).
#[inline]
pub fn corner_gradients(h: u32) -> [[f64; 3]; 3] {
    std::array::from_fn(|c| {
        std::array::from_fn(|a| {
            if (h >> (31 - (3 * c + a))) & 1 == 1 {
                -1.0
            } else {
                1.0
            }
        })
    })
}

/// The simplex of the lattice that holds `p` (noise units): its base corner (lattice
/// coordinates), `p`'s offset from that corner's unskewed place, and the offsets of its
/// four corners from the base corner (`0`, then one, two and three axes: the axes in
/// the order of the offset's components, ties to the lower axis).
fn simplex_of(p: [f64; 3]) -> ([i32; 3], [f64; 3], [[i32; 3]; 4]) {
    let s = (p[0] + p[1] + p[2]) * F3;
    let i = p.map(|c| (c + s).floor());
    let t = (i[0] + i[1] + i[2]) * G3;
    let x0 = [p[0] - i[0] + t, p[1] - i[1] + t, p[2] - i[2] + t];
    let (xy, yz, xz) = (x0[0] >= x0[1], x0[1] >= x0[2], x0[0] >= x0[2]);
    // rank_a: how many axes x0[a] is ahead of; the corner of k axes adds those of rank > 2 - k.
    let rank = [
        xy as i32 + xz as i32,
        !xy as i32 + yz as i32,
        !xz as i32 + !yz as i32,
    ];
    let corners = [
        [0; 3],
        rank.map(|r| (r >= 2) as i32),
        rank.map(|r| (r >= 1) as i32),
        [1; 3],
    ];
    (i.map(|c| c as i32), x0, corners)
}

/// Three channels of 3D simplex noise (Perlin 2001, Gustavson 2005; kernel
/// `max(0, 1/2 - |d|²)⁴`, the gradients of [`corner_gradients`]) at `p` (noise units):
/// each channel's value and analytic gradient, `([N₀, N₁, N₂], [∇N₀, ∇N₁, ∇N₂])`
/// (not scaled by the curl's scale).
pub fn simplex_noise(p: [f64; 3]) -> ([f64; 3], [[f64; 3]; 3]) {
    let (base, x0, corners) = simplex_of(p);
    let mut value = [0.0; 3];
    let mut grad = [[0.0; 3]; 3];
    for (k, o) in corners.iter().enumerate() {
        let d: [f64; 3] = std::array::from_fn(|a| x0[a] - o[a] as f64 + k as f64 * G3);
        let t = (KERNEL_R2 - dot(d, d)).max(0.0);
        let (t3, t4) = (t * t * t, t * t * t * t);
        let g = corner_gradients(hash3(
            base[0].wrapping_add(o[0]),
            base[1].wrapping_add(o[1]),
            base[2].wrapping_add(o[2]),
        ));
        for c in 0..3 {
            let gd = dot(g[c], d);
            value[c] += t4 * gd;
            for a in 0..3 {
                grad[c][a] += t4 * g[c][a] - 8.0 * t3 * gd * d[a];
            }
        }
    }
    (value, grad)
}

/// The turbulence's noise at `p` (noise units): the curl of `ψ = (N₀, N₁, N₂)`, the
/// three channels of [`simplex_noise`], times the curl's scale (each component's root
/// mean square about 1): a divergence-free vector field (analytic derivatives of a
/// `C²` potential), continuous with its first derivatives. Per corner it adds
/// `t⁴ (g₂ᵧ - g₁₂, g₀₂ - g₂ₓ, g₁ₓ - g₀ᵧ) - 8 t³ d × (g₀·d, g₁·d, g₂·d)`
/// (`t = max(0, 1/2 - |d|²)`, `d` the offset from the corner, `g_c` channel `c`'s
/// gradient there), which [`curl_noise_lanes`] and the WGSL twin compute alike.
pub fn curl_noise(p: [f64; 3]) -> [f64; 3] {
    let (base, x0, corners) = simplex_of(p);
    let mut curl = [0.0; 3];
    for (k, o) in corners.iter().enumerate() {
        let d: [f64; 3] = std::array::from_fn(|a| x0[a] - o[a] as f64 + k as f64 * G3);
        let t = (KERNEL_R2 - dot(d, d)).max(0.0);
        let (m, t4) = (-8.0 * t * t * t, t * t * t * t);
        let g = corner_gradients(hash3(
            base[0].wrapping_add(o[0]),
            base[1].wrapping_add(o[1]),
            base[2].wrapping_add(o[2]),
        ));
        let a = [g[2][1] - g[1][2], g[0][2] - g[2][0], g[1][0] - g[0][1]];
        let b = cross(d, [dot(g[0], d), dot(g[1], d), dot(g[2], d)]);
        for c in 0..3 {
            curl[c] += t4 * a[c] + m * b[c];
        }
    }
    scale(curl, CURL_SCALE)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// [`simplex_noise`]'s analytic gradients against central differences of its
    /// values, for each channel, at points inside simplices and on and beside the
    /// lattice's planes and the simplices' diagonal faces.
    #[test]
    fn noise_gradient_matches_finite_differences() {
        let h = 1e-6;
        let mut rng = Rng(3);
        let mut points = vec![[0.3, 1.7, -2.2], [5.01, -0.49, 0.0], [-3.3, 2.9, 7.77]];
        for _ in 0..300 {
            points.push([0, 1, 2].map(|_| rng.next(-30.0, 30.0)));
        }
        // On a skewed lattice plane (x + s integral) and on a diagonal face (x0 = y0).
        points.push([1.0 - 0.8 / 3.0, 0.3, 0.5]);
        points.push([0.25, 0.25, 0.9]);
        let mut largest = 0.0f64;
        for p in points {
            let (_, g) = simplex_noise(p);
            for a in 0..3 {
                let (mut hi, mut lo) = (p, p);
                hi[a] += h;
                lo[a] -= h;
                let (vh, vl) = (simplex_noise(hi).0, simplex_noise(lo).0);
                for c in 0..3 {
                    let fd = (vh[c] - vl[c]) / (2.0 * h);
                    largest = largest.max(g[c][a].abs());
                    assert!(
                        (fd - g[c][a]).abs() < 1e-7,
                        "p {p:?} channel {c} axis {a}: differences {fd} vs analytic {}",
                        g[c][a]
                    );
                }
            }
        }
        assert!(
            largest > 0.01,
            "the noise varies (largest derivative {largest})"
        );
    }

    /// [`curl_noise`] is the curl of [`simplex_noise`]'s three channels (times its
    /// scale), and its components have a root mean square about 1 and a mean about 0.
    #[test]
    fn curl_noise_is_the_curl_of_the_noise() {
        let mut rng = Rng(5);
        let n = 20_000;
        let (mut sq, mut mean) = ([0.0f64; 3], [0.0f64; 3]);
        for _ in 0..n {
            let p = [0, 1, 2].map(|_| rng.next(-200.0, 200.0));
            let (_, g) = simplex_noise(p);
            let want =
                [g[2][1] - g[1][2], g[0][2] - g[2][0], g[1][0] - g[0][1]].map(|c| c * CURL_SCALE);
            let got = curl_noise(p);
            for c in 0..3 {
                assert!(
                    (got[c] - want[c]).abs() <= 1e-12 * (1.0 + want[c].abs()),
                    "p {p:?} component {c}: {} vs the curl {}",
                    got[c],
                    want[c]
                );
                sq[c] += got[c] * got[c] / n as f64;
                mean[c] += got[c] / n as f64;
            }
        }
        for c in 0..3 {
            let rms = sq[c].sqrt();
            assert!((0.9..1.1).contains(&rms), "component {c}: rms {rms}");
            assert!(mean[c].abs() < 0.05, "component {c}: mean {}", mean[c]);
        }
    }

    /// [`curl_noise`] is continuous: across the simplices' faces and the kernels'
    /// edges, points 1e-9 apart differ by no more than its derivatives allow.
    #[test]
    fn curl_noise_is_continuous() {
        let mut rng = Rng(9);
        let eps = 1e-9;
        for _ in 0..50_000 {
            let p = [0, 1, 2].map(|_| rng.next(-20.0, 20.0));
            let dir = [0, 1, 2].map(|_| rng.next(-1.0, 1.0));
            let q = [0, 1, 2].map(|a| p[a] + eps * dir[a]);
            let (a, b) = (curl_noise(p), curl_noise(q));
            for c in 0..3 {
                assert!(
                    (a[c] - b[c]).abs() < 1e-6,
                    "p {p:?} q {q:?} component {c}: {} vs {}",
                    a[c],
                    b[c]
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

    /// The lanes' curl (branch-free `f32`, the skew split into exact parts) against
    /// [`curl_noise`] in `f64` at the same (`f32`) points: far from the origin, on and
    /// beside the integer planes, and on the simplices' diagonal faces (`x = y`,
    /// `x = y = z`, where the corners' order is a tie).
    #[test]
    fn curl_noise_lanes_is_curl_noise() {
        let mut rng = Rng(7);
        let mut worst = 0.0f64;
        for round in 0..4000 {
            let mut p: [L; 3] = std::array::from_fn(|_| {
                std::array::from_fn(|l| {
                    if round % 10 == 0 && l < 3 {
                        // On and beside the lattice's planes.
                        (rng.next(-40.0, 40.0).round() + [0.0, 1e-6, -1e-6][l]) as f32
                    } else {
                        rng.next(-300.0, 300.0) as f32
                    }
                })
            });
            p[1][5] = p[0][5];
            (p[1][6], p[2][6]) = (p[0][6], p[0][6]);
            p[2][7] = p[1][7] + 1e-6;
            let mut versions = vec![("lanes", curl_noise_lanes(&p))];
            #[cfg(target_arch = "x86_64")]
            if let Some(s) = pulp::x86::V3::try_new() {
                versions.push(("avx2", s.vectorize(|| avx2::curl_noise(s, &p))));
            }
            for (name, fast) in versions {
                for l in 0..LANES {
                    let q = [p[0][l] as f64, p[1][l] as f64, p[2][l] as f64];
                    let want = curl_noise(q);
                    for c in 0..3 {
                        let err = (fast[c][l] as f64 - want[c]).abs();
                        worst = worst.max(err);
                        assert!(
                            err <= 2e-5 * (1.0 + want[c].abs()),
                            "p {q:?} component {c}: {name} {} vs {}",
                            fast[c][l],
                            want[c]
                        );
                    }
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
                refresh: None,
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

    /// [`Held`] over 3 frames of 4 substeps (refresh 2 and the default, once a frame),
    /// both precisions: each substep's force on each particle is the field's force at
    /// the last refresh's positions and time, by id, however the arrays are shuffled
    /// (whole or in part), compacted by removals and appended to by births between
    /// substeps; a particle born since gets it afresh at its own position and time;
    /// refresh 1 holds nothing.
    #[test]
    fn held_turbulence_follows_ids_through_shuffles_removals_and_births() {
        fn run<T: Real>(refresh: Option<u32>) {
            let turbulence = FieldType::Turbulence {
                frequency: 0.7,
                phase: 0.9,
                refresh,
            };
            let descs = vec![
                desc(FieldType::Uniform, FieldVolume::Infinite, None, 0.0),
                desc(turbulence, FieldVolume::Infinite, None, 0.0),
            ];
            let (substeps, dt) = (4u32, 0.01);
            let fields = Fields::of(&descs, &["a"]).with_substeps(substeps);
            let every = refresh.unwrap_or(substeps);
            assert_eq!(fields.refresh(&descs[1]), every);
            let turb_only = Fields::of(&descs[1..], &["a"]);
            let uniform = Fields::of(&descs[..1], &["a"]);
            let mut rng = Rng(5);
            let point = |r: &mut Rng| [r.next(-3.0, 3.0), r.next(-2.0, 4.0), r.next(-1.0, 5.0)];
            let mut pos: Vec<[T; 3]> = (0..101).map(|_| point(&mut rng).map(T::of)).collect();
            let mut id: Vec<u32> = (0..pos.len() as u32).collect();
            let mass = [1.0];
            let mut held = Held::<T>::of(&fields, &mass);
            let mut next_id = id.len() as u32;
            // The force each id got at its last refresh (f64), and its refresh time.
            let mut expect: std::collections::HashMap<u32, [f64; 3]> = Default::default();
            for step in 0..3 * substeps as u64 {
                let t = step as f64 * dt;
                // Move; shuffle (a rotation and a swap, of all places or all but the
                // last one or two); at every third substep a removal (the ids whose
                // remainder by 7 is the substep's, from place 3 on); at odd substeps a
                // birth.
                for x in pos.iter_mut() {
                    x[0] = x[0] + T::of(0.05);
                }
                let m = pos.len() - (step as usize % 3);
                let mut order: Vec<u32> = (0..m as u32).collect();
                order.rotate_left((step as usize * 7) % m);
                order.swap(1, 5);
                let tail = |a: &[u32]| a[m..].to_vec();
                id = order
                    .iter()
                    .map(|&o| id[o as usize])
                    .chain(tail(&id))
                    .collect();
                pos = order
                    .iter()
                    .map(|&o| pos[o as usize])
                    .chain(pos[m..].iter().copied())
                    .collect();
                held.permute(&order);
                if step % 3 == 2 {
                    let (first, mut w) = (3, 3);
                    for k in first..pos.len() {
                        if id[k] % 7 == step as u32 % 7 {
                            continue;
                        }
                        (pos[w], id[w]) = (pos[k], id[k]);
                        if w != k {
                            held.move_place(w, k);
                        }
                        w += 1;
                    }
                    assert!(w < pos.len(), "step {step}: something removed");
                    pos.truncate(w);
                    id.truncate(w);
                    held.truncate(first, w);
                }
                if step % 2 == 1 {
                    pos.push(point(&mut rng).map(T::of));
                    id.push(next_id);
                    next_id += 1;
                    held.born(1);
                }
                let n = pos.len();
                let (vel, ent) = (vec![[T::of(0.0); 3]; n], vec![0u32; n]);
                let mut force = vec![[T::of(0.0); 3]; n];
                fields.apply(t, &pos, &vel, &ent, &mass, &mut force, Level::Scalar);
                held.update(step, t, &pos, &vel, &ent, Level::Scalar);
                held.add_to(&mut force);
                let mut now = vec![[T::of(0.0); 3]; n];
                turb_only.apply(t, &pos, &vel, &ent, &mass, &mut now, Level::Scalar);
                let mut base = vec![[T::of(0.0); 3]; n];
                uniform.apply(t, &pos, &vel, &ent, &mass, &mut base, Level::Scalar);
                let due = (step % substeps as u64).is_multiple_of(every as u64);
                if due {
                    expect.clear();
                }
                for k in 0..n {
                    let fresh = now[k].map(|c| c.f64());
                    let want = match expect.get(&id[k]) {
                        Some(h) if !due => *h,
                        _ => {
                            if due {
                                expect.insert(id[k], fresh);
                            }
                            fresh
                        }
                    };
                    for c in 0..3 {
                        let got = force[k][c].f64() - base[k][c].f64();
                        assert!(
                            (got - want[c]).abs() <= 1e-5 * (1.0 + want[c].abs()),
                            "refresh {refresh:?}, step {step}, id {}, axis {c}: {got} != {}",
                            id[k],
                            want[c]
                        );
                    }
                }
                // The held force is not the fresh one away from a refresh (the test
                // would compare nothing otherwise).
                if every > 1 && !due {
                    let moved = (0..n).any(|k| {
                        expect.contains_key(&id[k])
                            && (force[k][0].f64() - base[k][0].f64() - now[k][0].f64()).abs() > 1e-4
                    });
                    assert!(moved, "refresh {refresh:?}, step {step}: nothing held");
                }
            }
        }
        for refresh in [None, Some(2)] {
            run::<f32>(refresh);
            run::<f64>(refresh);
        }
        // Refresh 1: nothing held, the every-substep pass.
        let one = FieldType::Turbulence {
            frequency: 0.7,
            phase: 0.9,
            refresh: Some(1),
        };
        let d = desc(one, FieldVolume::Infinite, None, 0.0);
        let fields = Fields::of(std::slice::from_ref(&d), &["a"]).with_substeps(4);
        assert!(!fields.holds(&d) && !fields.any_held());
    }
}
