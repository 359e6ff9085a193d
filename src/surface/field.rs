//! The soft-object field of Wyvill, McPheeters and Wyvill (1986) and a particle grid to
//! sum it quickly.
//!
//! Entry points: [`kernel`] and [`kernel_du`] (the field of one particle as a function of
//! `u = (r / Radius)²`), [`Bins`] (particles sorted into cubic bins of one edge, at least
//! the field's radius, so that a point's contributions all come from its 27 neighbouring
//! bins).
//!
//! `w(s) = 1 - 4/9 s⁶ + 17/9 s⁴ - 22/9 s²` for `s = r / Radius < 1`, else 0: 1 at the
//! particle, 0 with zero slope at `Radius`, decreasing in between.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// `w` as a function of `u = s²` (dimensionless); 0 for `u >= 1`. Always inlined, so
/// that it compiles inside the mesher's vector kernels.
#[inline(always)]
pub fn kernel(u: f64) -> f64 {
    if u >= 1.0 {
        0.0
    } else {
        1.0 + u * (-22.0 / 9.0 + u * (17.0 / 9.0 - 4.0 / 9.0 * u))
    }
}

/// `dw/du` (dimensionless); 0 for `u >= 1`. The gradient of one particle's field at `x`
/// is `kernel_du(u) × 2 (x - x_i) / Radius²`.
#[inline]
pub fn kernel_du(u: f64) -> f64 {
    if u >= 1.0 {
        0.0
    } else {
        -22.0 / 9.0 + u * (34.0 / 9.0 - 12.0 / 9.0 * u)
    }
}

/// Largest bin coordinate magnitude the packed keys hold (21 bits, signed).
pub const MAX_BIN_COORD: i64 = (1 << 20) - 1;

/// A bin's integer coordinates packed in 63 bits.
#[inline]
pub fn pack(c: [i64; 3]) -> u64 {
    let b = |v: i64| ((v + (1 << 20)) as u64) & 0x1F_FFFF;
    b(c[0]) | (b(c[1]) << 21) | (b(c[2]) << 42)
}

/// A cheap, deterministic hasher for packed keys (Fibonacci hashing).
#[derive(Default)]
pub struct KeyHasher(u64);

impl Hasher for KeyHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(0x100_0000_01b3);
        }
    }
    fn write_u64(&mut self, v: u64) {
        self.0 = (v ^ (v >> 29)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    }
}

/// A `HashMap` keyed by packed coordinates.
pub type KeyMap<V> = HashMap<u64, V, BuildHasherDefault<KeyHasher>>;

/// Particles sorted into cubic bins of edge `edge` (length): bin `floor(x / edge)`.
#[derive(Debug)]
pub struct Bins {
    /// Bin edge (length).
    pub edge: f64,
    /// Particle indices, grouped by bin, ascending within a bin.
    pub order: Vec<u32>,
    /// Packed bin key → range in `order`.
    pub ranges: KeyMap<(u32, u32)>,
    /// Occupied bins' coordinates, in ascending packed-key order.
    pub occupied: Vec<[i64; 3]>,
}

/// The bin of `p` for bins of edge `edge`; `None` beyond [`MAX_BIN_COORD`].
#[inline]
pub fn bin_of(p: &[f64; 3], edge: f64) -> Option<[i64; 3]> {
    let mut c = [0i64; 3];
    for k in 0..3 {
        let v = (p[k] / edge).floor();
        if v.is_nan() || v.abs() > MAX_BIN_COORD as f64 - 2.0 {
            return None;
        }
        c[k] = v as i64;
    }
    Some(c)
}

impl Bins {
    /// Sorts `points` into bins of edge `edge`. `Err(i)`: point `i` lies too far from the
    /// origin (more than about a million bins) or is not finite.
    pub fn new(points: &[[f64; 3]], edge: f64) -> Result<Bins, usize> {
        let mut keyed: Vec<(u64, u32)> = Vec::with_capacity(points.len());
        for (i, p) in points.iter().enumerate() {
            let c = bin_of(p, edge).ok_or(i)?;
            keyed.push((pack(c), i as u32));
        }
        // Keys unique (bin, index): the order is the sorted one whoever sorts.
        rayon::slice::ParallelSliceMut::par_sort_unstable(&mut keyed[..]);
        let mut ranges = KeyMap::default();
        let mut occupied = Vec::new();
        let mut start = 0usize;
        while start < keyed.len() {
            let key = keyed[start].0;
            let mut end = start + 1;
            while end < keyed.len() && keyed[end].0 == key {
                end += 1;
            }
            ranges.insert(key, (start as u32, end as u32));
            let i = keyed[start].1 as usize;
            occupied.push(bin_of(&points[i], edge).unwrap_or([0; 3]));
            start = end;
        }
        Ok(Bins {
            edge,
            order: keyed.into_iter().map(|(_, i)| i).collect(),
            ranges,
            occupied,
        })
    }

    /// The particles in bin `c` (ascending indices).
    #[inline]
    pub fn bin(&self, c: [i64; 3]) -> &[u32] {
        match self.ranges.get(&pack(c)) {
            Some(&(a, b)) => &self.order[a as usize..b as usize],
            None => &[],
        }
    }

    /// Pushes the indices of every particle in the 27 bins around bin `c` onto `out`.
    pub fn gather_27(&self, c: [i64; 3], out: &mut Vec<u32>) {
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    out.extend_from_slice(self.bin([c[0] + dx, c[1] + dy, c[2] + dz]));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_ends_and_slope() {
        assert_eq!(kernel(0.0), 1.0);
        assert!(kernel(1.0 - 1e-12).abs() < 1e-10);
        assert_eq!(kernel(1.5), 0.0);
        let mut last = 1.0;
        for k in 1..100 {
            let u = k as f64 / 100.0;
            assert!(kernel(u) < last);
            last = kernel(u);
            let h = 1e-6;
            let fd = (kernel(u + h) - kernel(u - h)) / (2.0 * h);
            assert!((fd - kernel_du(u)).abs() < 1e-6, "{u}");
        }
        // The spec's default: a lone particle's surface at 1/3 of the radius.
        assert!((kernel(1.0 / 9.0) - 0.75).abs() < 2e-3);
    }

    #[test]
    fn bins_group_points() {
        let pts = [
            [0.1, 0.1, 0.1],
            [5.0, 0.0, 0.0],
            [0.2, 0.3, 0.4],
            [-0.1, 0.0, 0.0],
        ];
        let b = Bins::new(&pts, 1.0).unwrap();
        assert_eq!(b.bin([0, 0, 0]), &[0, 2]);
        assert_eq!(b.bin([-1, 0, 0]), &[3]);
        let mut g = Vec::new();
        b.gather_27([0, 0, 0], &mut g);
        g.sort();
        assert_eq!(g, vec![0, 2, 3]);
        assert!(Bins::new(&[[1e30, 0.0, 0.0]], 1.0).is_err());
    }
}
