//! The GPU Verlet neighbour list (`src/backend/gpu/kernels/neighbours.rs`,
//! `shaders/neighbours.wgsl`, `forces.wgsl`'s `listed`) against CPU functions it must
//! agree with.
//!
//! - the list as built holds, per particle, exactly the candidates a brute-force CPU
//!   search finds (every `j != i` within cut-off + skin at the build with a rule),
//!   with its count exact also when it overflows its slots (uniform, one-cell with
//!   coincident duplicates, clustered, sparse; odd sizes);
//! - the forces through the list (slots as chosen, too few: overflow, none at all)
//!   equal `CpuSolver<f32>`'s within `tests/integration/gpu_conformance.rs`'s tolerance;
//! - the device rebuilds exactly on the substeps where the CPU rule (some particle
//!   moved more than `REBUILD_MARGIN × skin / 2` since the last build) says so;
//! - two runs of a scene end bit for bit the same (each rebuild's buckets in id order).
//!
//! Run on lavapipe: `VK_DRIVER_FILES=/usr/share/vulkan/icd.d/lvp_icd.x86_64.json
//! CI=true cargo test --release --test integration gpu_neighbours::`. Without an adapter
//! the tests skip with a message, except with `CI` set: then they fail.
use crate::common;
use common::*;
use softsub::backend::cpu::CpuSolver;
use softsub::backend::gpu::context::GpuContext;
use softsub::backend::gpu::kernels::neighbours::{self, list_params};
use softsub::backend::gpu::solver::GpuSolver;
use softsub::backend::solver::{Solver, SolverOptions};
use softsub::backend::verlet;
use softsub::world::{World, WorldOptions};

/// `tests/integration/gpu_conformance.rs`'s relative force tolerance.
const FORCE_REL: f64 = 1e-4;

fn gpu() -> Option<GpuContext> {
    gpu_or_skip("GPU neighbour-list test")
}

#[derive(Debug, Clone, Copy)]
enum Dist {
    Uniform,
    /// All within half a unit, every 17th an exact duplicate (coincident pairs).
    OneCell,
    Sparse,
    /// Dense clusters (more candidates than the chosen slots for many).
    Clustered,
}
const DISTS: [Dist; 4] = [Dist::Uniform, Dist::OneCell, Dist::Sparse, Dist::Clustered];

fn cloud(d: Dist, n: usize, seed: u64) -> Vec<[f64; 3]> {
    let mut r = Rng(seed.wrapping_mul(0x2545F4914F6CDD1D) ^ n as u64);
    let side = (n as f64).cbrt().max(1.0);
    let mut out: Vec<[f64; 3]> = Vec::with_capacity(n);
    for k in 0..n {
        let p = match d {
            Dist::Uniform => [r.next() * side, r.next() * side, r.next() * side],
            Dist::OneCell if k % 17 == 16 => out[k - 1],
            Dist::OneCell => [r.next() * 0.5, r.next() * 0.5, r.next() * 0.5],
            Dist::Sparse => [
                (r.next() - 0.5) * 20.0 * side,
                (r.next() - 0.5) * 20.0 * side,
                (r.next() - 0.5) * 20.0 * side,
            ],
            Dist::Clustered => {
                let clusters = (n / 150).max(1);
                let c = (k % clusters) as f64;
                let g = |r: &mut Rng| (r.next() + r.next() + r.next() - 1.5) * 1.2;
                [
                    (c % 8.0) * 11.0 - 30.0 + g(&mut r),
                    (c / 8.0).floor() * 11.0 + g(&mut r),
                    g(&mut r),
                ]
            }
        };
        out.push(p);
    }
    out
}

/// One fluid (viscosity), or two with a damped fluid-fluid rule (rule lookup), random
/// velocities, no gravity.
fn world(d: Dist, n: usize, two: bool) -> World {
    let pts = cloud(d, n, 7);
    let fluids = if two {
        let (a, b) = pts.split_at(n / 2);
        vec![fluid("a", a.to_vec()), fluid("b", b.to_vec())]
    } else {
        vec![fluid("a", pts)]
    };
    let mut s = scene([0.0, 0.0, 0.0], fluids);
    if two {
        s.interactions.fluid_fluid.damping = 0.3;
    }
    let mut w = World::from_scene(s, WorldOptions::default()).unwrap();
    let mut r = Rng(99);
    for v in w.velocities.iter_mut() {
        *v = [r.next() - 0.5, r.next() - 0.5, r.next() - 0.5];
    }
    w
}

fn solver(ctx: &GpuContext, w: &World, slots: Option<u32>) -> GpuSolver {
    let ctx = GpuContext::from_adapter(ctx.adapter.clone()).unwrap();
    let opts = SolverOptions::default();
    match slots {
        Some(k) => GpuSolver::with_list_slots(ctx, w.clone(), opts, k).unwrap(),
        None => GpuSolver::new(ctx, w.clone(), opts).unwrap(),
    }
}

fn norm(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

/// After one substep (the build is on the initial state): every row's candidates are
/// the brute-force set, in `f32` as the device computes them (a pair within 1e-5
/// relative of the radius may fall either way: the device may fuse the distance).
#[test]
fn the_list_holds_exactly_the_candidates_of_a_brute_force_search() {
    let Some(ctx) = gpu() else { return };
    for n in [1usize, 7, 333, 2001] {
        for d in DISTS {
            for two in [false, true] {
                let w = world(d, n, two);
                for slots in [None, Some(4)] {
                    let mut g = solver(&ctx, &w, slots);
                    g.substep().unwrap();
                    let (k, list, count) = g.read_list().unwrap().expect("the list runs");
                    let (ids, _) = g.sorted_ids_and_starts().unwrap();
                    let what = format!("n={n} {d:?} two={two} slots={k}");
                    let q = list_params(&w, k);
                    let p: Vec<[f32; 3]> = ids
                        .iter()
                        .map(|&i| {
                            let a = w.positions[i as usize];
                            [a[0] as f32, a[1] as f32, a[2] as f32]
                        })
                        .collect();
                    let mut overflowed = 0;
                    for r in 0..n {
                        let mut sure = Vec::new();
                        let mut either = Vec::new();
                        for s in 0..n {
                            let (ei, ej) = (
                                w.entity_of[ids[r] as usize] as usize,
                                w.entity_of[ids[s] as usize] as usize,
                            );
                            let e = w.rules.entity_count as usize;
                            if s == r
                                || w.rules.rules[ei * e + ej].function
                                    == softsub::model::forces::NO_FUNCTION
                            {
                                continue;
                            }
                            let dd = [p[s][0] - p[r][0], p[s][1] - p[r][1], p[s][2] - p[r][2]];
                            let d2 = dd[0] * dd[0] + dd[1] * dd[1] + dd[2] * dd[2];
                            if (d2 - q.radius2).abs() <= 1e-5 * q.radius2 {
                                either.push(s as u32);
                            } else if d2 < q.radius2 {
                                sure.push(s as u32);
                            }
                        }
                        let c = count[r] as usize;
                        assert!(
                            c >= sure.len() && c <= sure.len() + either.len(),
                            "{what}: row {r}: count {c}, brute force {} (+{} at the radius)",
                            sure.len(),
                            either.len()
                        );
                        let got: Vec<u32> =
                            (0..c.min(k as usize)).map(|s| list[s * n + r]).collect();
                        let mut uniq = got.clone();
                        uniq.sort_unstable();
                        uniq.dedup();
                        assert_eq!(uniq.len(), got.len(), "{what}: row {r}: a duplicate");
                        for j in &got {
                            assert!(
                                sure.contains(j) || either.contains(j),
                                "{what}: row {r}: {j} listed, not a candidate"
                            );
                        }
                        if c <= k as usize {
                            for j in &sure {
                                assert!(got.contains(j), "{what}: row {r}: {j} missing");
                            }
                        } else {
                            overflowed += 1;
                        }
                    }
                    let stats = g.list_stats().unwrap().unwrap();
                    assert_eq!(stats.overflowed, overflowed, "{what}: overflow count");
                    assert_eq!(stats.rebuilds, 1, "{what}");
                }
            }
        }
    }
}

/// Forces of one substep through the list equal the CPU's, with the slots as chosen,
/// with 4 (many particles overflow and walk the list grid) and with none (all walk).
#[test]
fn listed_forces_match_the_cpu_also_when_the_list_overflows() {
    let Some(ctx) = gpu() else { return };
    let mut overflow_seen = false;
    for n in [1usize, 255, 257, 3001] {
        for d in DISTS {
            for two in [false, true] {
                let w = world(d, n, two);
                let mut cpu = CpuSolver::<f32>::new(w.clone(), SolverOptions::default());
                cpu.substep().unwrap();
                let cf = cpu.forces_by_id();
                let mean = cf.iter().map(|f| norm(*f)).sum::<f64>() / n as f64;
                for slots in [None, Some(4), Some(0)] {
                    let mut g = solver(&ctx, &w, slots);
                    g.substep().unwrap();
                    let gf = g.forces_by_id().unwrap();
                    let stats = g.list_stats().unwrap().unwrap();
                    overflow_seen |= stats.overflowed > 0;
                    for i in 0..n {
                        let e = [
                            gf[i][0] - cf[i][0],
                            gf[i][1] - cf[i][1],
                            gf[i][2] - cf[i][2],
                        ];
                        assert!(
                            norm(e) <= FORCE_REL * (norm(cf[i]) + mean) + 1e-6,
                            "n={n} {d:?} two={two} {stats:?}: force {i}: {:?} vs {:?}",
                            gf[i],
                            cf[i]
                        );
                    }
                }
            }
        }
    }
    assert!(overflow_seen, "no case overflowed the list");
}

/// Particles far apart (no pair in range), one of them moving at a constant speed
/// along x: the device rebuilds on the first substep and then exactly when that one
/// has moved more than the rebuild distance since the last build (the CPU rule,
/// counted here); a state at rest never rebuilds again.
#[test]
fn the_device_rebuilds_when_a_particle_moved_half_the_skin() {
    let Some(ctx) = gpu() else { return };
    let pts: Vec<[f64; 3]> = (0..37).map(|k| [k as f64 * 5.0, 0.0, 0.0]).collect();
    let s = scene([0.0, 0.0, 0.0], vec![fluid("a", pts)]);
    let mut w = World::from_scene(s, WorldOptions::default()).unwrap();
    assert!(neighbours::uses_list(&w));
    let rc = w.rules.max_cutoff;
    let limit = verlet::REBUILD_MARGIN * verlet::skin_of(rc) / 2.0;
    // 3.5 substeps to cross the rebuild distance: never near a boundary.
    let speed = limit / 3.5 / w.dt;
    let substeps = 40;
    for (moving, expected) in [(false, 1u32), (true, 0)] {
        let mut w = w.clone();
        if moving {
            w.velocities[17] = [speed, 0.0, 0.0];
        }
        let mut g = solver(&ctx, &w, None);
        let mut rebuilds = 0u32;
        let mut built_at = 0.0f64;
        for step in 0..substeps {
            let x = w.positions[17][0] + w.velocities[17][0] * w.dt * step as f64;
            if step == 0 || (x - built_at).abs() > limit {
                rebuilds += 1;
                built_at = x;
            }
            g.substep().unwrap();
        }
        let got = g.list_stats().unwrap().unwrap().rebuilds;
        if moving {
            assert!(rebuilds > 5, "the test moves too little");
            assert_eq!(got, rebuilds, "moving: rebuilds");
        } else {
            assert_eq!(got, expected, "at rest: rebuilds");
        }
    }
    // A forced rebuild is one more.
    w.velocities[0] = [0.0; 3];
    let mut g = solver(&ctx, &w, None);
    g.substep().unwrap();
    g.force_rebuild();
    g.substep().unwrap();
    assert_eq!(g.list_stats().unwrap().unwrap().rebuilds, 2);
}

/// Two runs of the same scene from fresh solvers end bit for bit the same: each rebuild
/// puts every list-grid bucket in id order (`settle`), so the state's order, and with
/// it every sum's rounding, does not follow the sort's atomics. Clustered moving
/// particles, one fluid and two (rule lookup), many rebuilds.
#[test]
fn gpu_runs_repeat_bit_for_bit() {
    let Some(ctx) = gpu() else { return };
    for two in [false, true] {
        let mut w = world(Dist::Clustered, 3001, two);
        for v in w.velocities.iter_mut() {
            *v = v.map(|x| 40.0 * x);
        }
        let run = || {
            let mut g = solver(&ctx, &w, None);
            for _ in 0..60 {
                g.substep().unwrap();
            }
            let rebuilds = g.list_stats().unwrap().unwrap().rebuilds;
            (g.snapshot_now(0).unwrap(), rebuilds)
        };
        let (a, ra) = run();
        let (b, rb) = run();
        assert!(ra > 10, "two={two}: the run rebuilds too rarely ({ra})");
        assert_eq!(ra, rb, "two={two}: rebuilds");
        let bits = |s: &softsub::backend::solver::Snapshot| -> Vec<u64> {
            s.positions
                .iter()
                .chain(&s.velocities)
                .flatten()
                .map(|x| x.to_bits())
                .collect()
        };
        let (x, y) = (bits(&a), bits(&b));
        let differ = x.iter().zip(&y).filter(|(p, q)| p != q).count();
        assert_eq!(
            differ,
            0,
            "two={two}: {differ} of {} values differ",
            x.len()
        );
    }
}

/// The plan holds the list's buffers, each within a 128 MiB binding, with the slots
/// the solver uses; scenes with dynamic bodies plan none.
#[test]
fn the_plan_sizes_the_list_within_a_binding() {
    use softsub::backend::gpu::buffers::BufferPlan;
    let w = world(Dist::Uniform, 5000, false);
    let k = neighbours::list_slots(&w, neighbours::LIST_BINDING_BYTES);
    // A smaller binding caps the slots (0: every particle walks its cells).
    assert_eq!(neighbours::list_slots(&w, 4 * 5000 * 10), k.min(10));
    assert_eq!(neighbours::list_slots(&w, 4 * 5000 - 1), 0);
    assert!(
        (neighbours::MIN_SLOTS..=neighbours::MAX_SLOTS).contains(&k),
        "{k}"
    );
    let plan = BufferPlan::of(&w);
    let list = plan.buffers.iter().find(|b| b.name == "list").unwrap();
    assert_eq!(list.size, 4 * k as u64 * 5000);
    assert_eq!(list.per_particle, 4 * k as u64);
    for b in &plan.buffers {
        assert!(b.size <= neighbours::LIST_BINDING_BYTES, "{}", b.name);
    }
}
