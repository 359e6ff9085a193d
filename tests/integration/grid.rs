//! The counting-sort hashed grid against brute force: property tests over random clouds,
//! odd sizes, everything in one cell, sparse far-apart points, clusters, and tiny
//! bucket tables that force hash collisions.

use proptest::prelude::*;
use softsub::model::grid::{
    self, CountingSort, GridParams, NeighbourRanges, for_each_candidate_range, for_each_neighbour,
};

/// Sorts `points` with the production counting sort; returns the sorted points, the
/// order and the bucket starts (bucket_count + 1 entries).
fn sort(g: &GridParams, points: &[[f32; 3]]) -> (Vec<[f32; 3]>, Vec<u32>, Vec<u32>) {
    let mut sort = CountingSort::default();
    sort.sort(g, points.len(), |i| points[i]);
    let starts = sort.starts().to_vec();
    assert_eq!(starts.len(), g.bucket_count as usize + 1);
    assert_eq!(*starts.last().expect("starts") as usize, points.len());
    (sort.permute(points), sort.order().to_vec(), starts)
}

fn check_against_brute_force(points: &[[f32; 3]], cutoff: f32, buckets_hint: usize) {
    // Half the time the grid covers the cloud, half the time a tiny box (the cloud then
    // wraps around the periodic hash many times: collisions everywhere).
    let p64: Vec<[f64; 3]> = points
        .iter()
        .map(|p| [p[0] as f64, p[1] as f64, p[2] as f64])
        .collect();
    let (lo, hi) = softsub::world::bounding_box(&p64);
    let (lo, hi) = if buckets_hint.is_multiple_of(2) {
        (lo, hi)
    } else {
        ([0.0; 3], [0.1; 3])
    };
    let g = GridParams::new(cutoff as f64, buckets_hint, lo, hi);
    let (sorted, order, starts) = sort(&g, points);
    // The order is a permutation and the keys are sorted.
    let mut seen = vec![false; points.len()];
    for &o in &order {
        assert!(!seen[o as usize], "particle {o} placed twice");
        seen[o as usize] = true;
    }
    for w in sorted.windows(2) {
        assert!(
            g.key_of(w[0]) <= g.key_of(w[1]),
            "keys not sorted: {:?} {:?}",
            w[0],
            w[1]
        );
    }
    let c2 = cutoff * cutoff;
    for i in 0..sorted.len() {
        let mut found = Vec::new();
        for_each_neighbour(&g, &starts, &sorted, i, c2, |j, _| found.push(order[j]));
        found.sort_unstable();
        let dup = found.windows(2).any(|w| w[0] == w[1]);
        assert!(
            !dup,
            "particle {} found a neighbour twice: {found:?}",
            order[i]
        );
        let p = sorted[i];
        let mut brute: Vec<u32> = (0..points.len())
            .filter(|&j| j != order[i] as usize)
            .filter(|&j| {
                let q = points[j];
                let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
                d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < c2
            })
            .map(|j| j as u32)
            .collect();
        brute.sort_unstable();
        assert_eq!(
            found, brute,
            "neighbours of particle {} at {p:?} (cutoff {cutoff}, {} buckets)",
            order[i], g.bucket_count
        );
    }
    // The half iterator (pair-once) visits every unordered pair within the cut-off
    // exactly once.
    let mut half = Vec::new();
    let mut cache = NeighbourRanges::empty();
    for (i, p) in sorted.iter().enumerate() {
        for_each_candidate_range::<true>(&g, &starts, &mut cache, i, g.cell_of(*p), |s, e| {
            for (j, q) in sorted.iter().enumerate().take(e).skip(s) {
                assert!(j > i, "half iterator gave {j} <= {i}");
                let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
                if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < c2 {
                    let (a, b) = (order[i].min(order[j]), order[i].max(order[j]));
                    half.push((a, b));
                }
            }
        });
    }
    half.sort_unstable();
    let n_half = half.len();
    half.dedup();
    assert_eq!(
        n_half,
        half.len(),
        "a pair visited twice by the half iterator"
    );
    let mut brute_pairs = 0;
    for a in 0..points.len() {
        for b in a + 1..points.len() {
            let (p, q) = (points[a], points[b]);
            let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
            if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < c2 {
                brute_pairs += 1;
            }
        }
    }
    assert_eq!(
        half.len(),
        brute_pairs,
        "pairs within the cut-off (half iterator)"
    );
}

fn cloud(seed: u64, n: usize, spread: f32) -> Vec<[f32; 3]> {
    let mut s = seed.wrapping_add(0x9E3779B97F4A7C15);
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 40) as f32 / (1u64 << 24) as f32
    };
    (0..n)
        .map(|_| {
            [
                (next() - 0.5) * spread,
                (next() - 0.5) * spread,
                (next() - 0.5) * spread,
            ]
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn random_clouds_match_brute_force(seed in any::<u64>(), n in 0usize..400, spread in 0.5f32..40.0, cutoff in 0.3f32..3.0) {
        check_against_brute_force(&cloud(seed, n, spread), cutoff, n);
    }

    #[test]
    fn hash_collisions_never_double_count(seed in any::<u64>(), n in 1usize..300) {
        // A tiny bucket table (the minimum) for many cells: collisions everywhere.
        check_against_brute_force(&cloud(seed, n, 30.0), 1.0, 1);
    }
}

#[test]
fn odd_sizes_and_patterns() {
    for n in [1usize, 2, 3, 255, 256, 257, 1001] {
        check_against_brute_force(&cloud(n as u64, n, 12.0), 1.6, n);
    }
    // Everything in one cell.
    let one: Vec<[f32; 3]> = cloud(5, 333, 0.9)
        .iter()
        .map(|p| [p[0] + 0.5, p[1] + 0.5, p[2] + 0.5])
        .collect();
    check_against_brute_force(&one, 1.0, one.len());
    // Everything at the same point.
    check_against_brute_force(&vec![[3.0, -2.0, 7.0]; 50], 1.0, 50);
    // Sparse and far apart (beyond the clamped cell range too).
    let far: Vec<[f32; 3]> = (0..100)
        .map(|i| [i as f32 * 1.0e5, -(i as f32) * 3.0e6, 1.0e7])
        .collect();
    check_against_brute_force(&far, 1.0, far.len());
    // Clusters: tight blobs far apart.
    let mut clusters = Vec::new();
    for c in 0..5 {
        for p in cloud(c, 80, 2.0) {
            clusters.push([p[0] + c as f32 * 50.0, p[1], p[2] - c as f32 * 20.0]);
        }
    }
    check_against_brute_force(&clusters, 1.2, clusters.len());
    // Points exactly on cell boundaries and negative coordinates.
    let lattice: Vec<[f32; 3]> = (0..216)
        .map(|i| {
            [
                (i % 6) as f32 - 3.0,
                ((i / 6) % 6) as f32 - 3.0,
                (i / 36) as f32 - 3.0,
            ]
        })
        .collect();
    check_against_brute_force(&lattice, 1.0, lattice.len());
}

#[test]
fn prefix_sum_is_exclusive() {
    let mut v = vec![3u32, 0, 2, 5, 0, 1];
    let total = grid::exclusive_prefix_sum(&mut v);
    assert_eq!(v, vec![0, 3, 3, 5, 10, 10]);
    assert_eq!(total, 11);
    let mut empty: Vec<u32> = vec![];
    assert_eq!(grid::exclusive_prefix_sum(&mut empty), 0);
}
