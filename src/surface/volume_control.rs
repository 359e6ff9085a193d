//! Volume control after Desbrun and Gascuel (1995): each particle's field is lowered as its
//! neighbours crowd it, so that the blobby surface of a substance encloses the substance's
//! own volume `N × s³` instead of swelling where the particles' fields overlap.
//!
//! Entry points: [`densities`] (each particle's crowding `ρ_i`), [`weights`] (its field's
//! weight `a_i`), [`calibrate_exponent`] (the exponent that makes a flat face of the initial
//! lattice sit where the substance ends).
//!
//! # The term
//! Particle `i` adds `a_i × w(|x - x_i| / Radius)` to the field instead of `w`, with
//!
//! `ρ_i = Σ_j w(|x_i - x_j| / Radius)` (over the fluid's particles, `j = i` included, so a
//! lone particle has `ρ = 1`) and `a_i = ρ_i^(-γ)`.
//!
//! A lone particle keeps its whole field (its surface is the sphere of radius
//! `ParticleSize / 2` the spec's defaults give); a crowded one gives up a share that grows
//! with its crowding, which is the thesis's "extra value ... that decreases according to
//! their separation" (section 2.4.2): `ρ_i - 1` is the sum over neighbours of a function of
//! distance that vanishes at `Radius`. The one free number, `γ`, is not a guess: for the
//! fluid's `Radius`, `Threshold` and initial spacing `s` it is solved (by bisection) so that
//! over a flat face of a simple cubic lattice of spacing `s` the surface lies on average
//! `s / 2` beyond the outer layer of particles, where the substance's `N` cells of `s³`
//! end. A block of the initial lattice then encloses `N × s³` but for its rounded edges
//! and corners; as the substance deforms, particles that crowd lower their fields and
//! particles that spread out (a thin sheet, a drop leaving) keep more of theirs.

use rayon::prelude::*;

use super::field::{Bins, kernel};

/// `ρ_i = Σ_j w(|x_i - x_j|² / Radius²)` for every particle (dimensionless, >= 1). `bins`
/// must bin `points` with an edge >= `radius` (length). The 27 bins around each occupied
/// bin are gathered once for all of its particles, and [`DENSITY_LANES`] of its
/// particles are summed at once (`Crowding`, inside the SIMD layer's target features),
/// each over the gathered particles in order, so every `ρ_i` is the scalar sum's.
pub fn densities(points: &[[f64; 3]], bins: &Bins, radius: f64) -> Vec<f64> {
    let inv_r2 = 1.0 / (radius * radius);
    let level = crate::simd::chosen();
    let per_bin: Vec<Vec<f64>> = bins
        .occupied
        .par_iter()
        .map_init(
            || (Vec::new(), [Vec::new(), Vec::new(), Vec::new()]),
            |(scratch, q), &c| {
                scratch.clear();
                bins.gather_27(c, scratch);
                for (k, qk) in q.iter_mut().enumerate() {
                    qk.clear();
                    qk.extend(scratch.iter().map(|&j| points[j as usize][k]));
                }
                let own = bins.bin(c);
                let mut rho = Vec::with_capacity(own.len());
                for group in own.chunks(DENSITY_LANES) {
                    // Unused lanes sit at the first particle (their sums are dropped).
                    let p = std::array::from_fn(|l| points[group[l.min(group.len() - 1)] as usize]);
                    let scalar = Crowding { p, q, inv_r2 };
                    let sums = if level == crate::simd::Level::Scalar {
                        scalar.sums()
                    } else {
                        crate::simd::dispatch(level, Crowding { p, q, inv_r2 })
                            .unwrap_or_else(|| scalar.sums())
                    };
                    rho.extend(sums[..group.len()].iter().map(|r| r.max(1.0)));
                }
                rho
            },
        )
        .collect();
    let mut out = vec![1.0; points.len()];
    for (c, rho) in bins.occupied.iter().zip(&per_bin) {
        for (&i, &r) in bins.bin(*c).iter().zip(rho) {
            out[i as usize] = r;
        }
    }
    out
}

/// Particles of one bin whose crowding [`densities`] sums at once.
pub const DENSITY_LANES: usize = 4;

/// The crowding sums of up to [`DENSITY_LANES`] particles `p` over the particles at
/// `q` (coordinates by axis), in `q`'s order.
struct Crowding<'a> {
    p: [[f64; 3]; DENSITY_LANES],
    q: &'a [Vec<f64>; 3],
    inv_r2: f64,
}

impl crate::simd::Kernel for Crowding<'_> {
    type Output = [f64; DENSITY_LANES];
    #[inline(always)]
    fn run<S: crate::simd::Lanes>(self, _simd: S) -> [f64; DENSITY_LANES] {
        // Plain code inside the level's target features: the lanes vectorise, each
        // lane's operations those of the scalar sum, in its order (nothing fused).
        self.sums()
    }
}

impl Crowding<'_> {
    #[inline(always)]
    fn sums(&self) -> [f64; DENSITY_LANES] {
        let [qx, qy, qz] = self.q;
        let mut rho = [0.0f64; DENSITY_LANES];
        let px: [f64; DENSITY_LANES] = std::array::from_fn(|l| self.p[l][0]);
        let py: [f64; DENSITY_LANES] = std::array::from_fn(|l| self.p[l][1]);
        let pz: [f64; DENSITY_LANES] = std::array::from_fn(|l| self.p[l][2]);
        for ((&x, &y), &z) in qx.iter().zip(qy).zip(qz) {
            let mut term = [0.0f64; DENSITY_LANES];
            for l in 0..DENSITY_LANES {
                let (dx, dy, dz) = (px[l] - x, py[l] - y, pz[l] - z);
                let u = (dx * dx + dy * dy + dz * dz) * self.inv_r2;
                // `kernel(u)` without the branch.
                let w = 1.0 + u * (-22.0 / 9.0 + u * (17.0 / 9.0 - 4.0 / 9.0 * u));
                term[l] = if u >= 1.0 { 0.0 } else { w };
            }
            for l in 0..DENSITY_LANES {
                rho[l] += term[l];
            }
        }
        rho
    }
}

/// `a_i = ρ_i^(-γ)`.
pub fn weights(densities: &[f64], exponent: f64) -> Vec<f64> {
    densities.par_iter().map(|&r| r.powf(-exponent)).collect()
}

/// Mean thickness (length) of the inside of the level set `Σ a w = threshold` above the
/// plane half a spacing below the outer layer of a half-space simple cubic lattice
/// (`z = 0, -s, -2s, …`), every particle weighted `ρ^(-γ)` from its own crowding. The
/// substance's own thickness there is `s`.
fn face_thickness(radius: f64, threshold: f64, spacing: f64, exponent: f64) -> f64 {
    let s = spacing;
    let m = (radius / s).ceil() as i64 + 1;
    let inv_r2 = 1.0 / (radius * radius);
    // Crowding of a particle `k` layers deep.
    let rho = |k: i64| -> f64 {
        let mut sum = 0.0;
        for dz in -m..=m {
            if dz > k {
                continue;
            }
            for dy in -m..=m {
                for dx in -m..=m {
                    let d2 = ((dx * dx + dy * dy + dz * dz) as f64) * s * s;
                    sum += kernel(d2 * inv_r2);
                }
            }
        }
        sum
    };
    let layers = m + 1;
    let weight: Vec<f64> = (0..=layers).map(|k| rho(k).powf(-exponent)).collect();
    let mut particles = Vec::new();
    for k in 0..=layers {
        for j in -m - 1..=m + 1 {
            for i in -m - 1..=m + 1 {
                particles.push((
                    [i as f64 * s, j as f64 * s, -(k as f64) * s],
                    weight[k as usize],
                ));
            }
        }
    }
    // Columns over a quarter of the lattice's unit cell (the face is symmetric), each with
    // the particles within `radius` of it; below the outer layer the inside is sampled,
    // above it the field falls monotonically and the crossing is bisected.
    let columns = 4;
    let steps = 64;
    let mut total = 0.0;
    for cy in 0..columns {
        for cx in 0..columns {
            let x = (cx as f64 + 0.5) / (2 * columns) as f64 * s;
            let y = (cy as f64 + 0.5) / (2 * columns) as f64 * s;
            let near: Vec<&([f64; 3], f64)> = particles
                .iter()
                .filter(|(p, _)| (x - p[0]).powi(2) + (y - p[1]).powi(2) < radius * radius)
                .collect();
            let field = |z: f64| -> f64 {
                let mut f = 0.0;
                for (p, a) in &near {
                    let d2 = (x - p[0]).powi(2) + (y - p[1]).powi(2) + (z - p[2]).powi(2);
                    f += a * kernel(d2 * inv_r2);
                }
                f
            };
            let dz = 0.5 * s / steps as f64;
            for st in 0..steps {
                if field(-0.5 * s + (st as f64 + 0.5) * dz) > threshold {
                    total += dz;
                }
            }
            if field(0.0) > threshold {
                let (mut lo, mut hi) = (0.0, radius);
                for _ in 0..40 {
                    let mid = 0.5 * (lo + hi);
                    if field(mid) > threshold {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                total += 0.5 * (lo + hi);
            }
        }
    }
    total / (columns * columns) as f64
}

/// Largest exponent [`calibrate_exponent`] returns.
pub const MAX_EXPONENT: f64 = 6.0;

/// The exponent `γ` in `[0, MAX_EXPONENT]` that puts the surface over a flat face of the
/// simple cubic lattice of spacing `spacing` (length) half a spacing beyond its outer
/// layer, for the field's `radius` (length) and `threshold`. 0 when even the uncontrolled
/// field does not swell there (fields too short to overlap much).
pub fn calibrate_exponent(radius: f64, threshold: f64, spacing: f64) -> f64 {
    let target = spacing;
    if face_thickness(radius, threshold, spacing, 0.0) <= target {
        return 0.0;
    }
    let (mut lo, mut hi) = (0.0, MAX_EXPONENT);
    if face_thickness(radius, threshold, spacing, hi) > target {
        return hi;
    }
    for _ in 0..22 {
        let mid = 0.5 * (lo + hi);
        if face_thickness(radius, threshold, spacing, mid) > target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uncontrolled_face_swells_and_calibration_fixes_it() {
        let t0 = face_thickness(1.5, 0.75, 1.0, 0.0);
        assert!(t0 > 1.1, "uncontrolled thickness {t0}");
        let g = calibrate_exponent(1.5, 0.75, 1.0);
        assert!(g > 0.0 && g < MAX_EXPONENT, "{g}");
        let t = face_thickness(1.5, 0.75, 1.0, g);
        assert!((t - 1.0).abs() < 0.01, "{t}");
    }

    /// The lanes' sums are the plain scalar loop's, to the bit, at every SIMD level.
    #[test]
    fn densities_are_the_scalar_sums() {
        let mut pts = Vec::new();
        let mut state = 99u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..3000 {
            pts.push([rnd() * 9.0 - 4.0, rnd() * 7.0, rnd() * 5.0 - 1.0]);
        }
        let r = 1.5;
        let bins = Bins::new(&pts, r).unwrap();
        let got = densities(&pts, &bins, r);
        for (i, p) in pts.iter().enumerate() {
            let mut near = Vec::new();
            bins.gather_27(super::super::field::bin_of(p, r).unwrap(), &mut near);
            let mut rho = 0.0;
            for &j in &near {
                let q = &pts[j as usize];
                let d2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
                rho += kernel(d2 * (1.0 / (r * r)));
            }
            assert_eq!(
                got[i].to_bits(),
                rho.max(1.0).to_bits(),
                "particle {i} at {p:?}"
            );
        }
    }

    #[test]
    fn lone_particle_density_is_one() {
        let pts = [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]];
        let bins = Bins::new(&pts, 1.5).unwrap();
        let rho = densities(&pts, &bins, 1.5);
        assert_eq!(rho, vec![1.0, 1.0]);
        assert_eq!(weights(&rho, 2.0), vec![1.0, 1.0]);
    }
}
