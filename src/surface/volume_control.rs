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
/// bin are gathered once for all of its particles.
pub fn densities(points: &[[f64; 3]], bins: &Bins, radius: f64) -> Vec<f64> {
    let inv_r2 = 1.0 / (radius * radius);
    let per_bin: Vec<Vec<f64>> = bins
        .occupied
        .par_iter()
        .map_init(Vec::new, |scratch, &c| {
            scratch.clear();
            bins.gather_27(c, scratch);
            (bins.bin(c).iter())
                .map(|&i| {
                    let p = &points[i as usize];
                    let mut rho = 0.0;
                    for &j in scratch.iter() {
                        let q = &points[j as usize];
                        let d2 =
                            (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
                        rho += kernel(d2 * inv_r2);
                    }
                    rho.max(1.0)
                })
                .collect()
        })
        .collect();
    let mut out = vec![1.0; points.len()];
    for (c, rho) in bins.occupied.iter().zip(&per_bin) {
        for (&i, &r) in bins.bin(*c).iter().zip(rho) {
            out[i as usize] = r;
        }
    }
    out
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

    #[test]
    fn lone_particle_density_is_one() {
        let pts = [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]];
        let bins = Bins::new(&pts, 1.5).unwrap();
        let rho = densities(&pts, &bins, 1.5);
        assert_eq!(rho, vec![1.0, 1.0]);
        assert_eq!(weights(&rho, 2.0), vec![1.0, 1.0]);
    }
}
