//! The CPU solver's Verlet list against the per-substep search: along a run of moving
//! particles (two fluids, so the per-pair rules apply, in a closed box), before every
//! substep's integration the forces through the list (`compute_forces_listed`: reused
//! until some particle moved half the skin) must equal those of a fresh sort and grid
//! search (`sort` + `compute_forces`) of the same state — the same set of pairs, summed
//! in another order: `f64` to 1e-12, `f32` to 1e-4 of the force's size (a missed pair
//! gives an error of its own force, far above both). The list must have been reused
//! (fewer builds than substeps) and rebuilt (more than one build).

use crate::common;

use softsub::backend::cpu::CpuSolver;
use softsub::backend::solver::{PairMode, SolverOptions};
use softsub::model::real::Real;
use softsub::world::{World, WorldOptions};

/// Two fluids (per-pair rules: the scalar pass), or one fluid with every 50th particle
/// doubled on the same spot (coincident pairs; the vector passes where the level has them).
fn moving_world(speed: f64, two_fluids: bool) -> World {
    let mut pts = common::lattice([0.0, 0.0, 0.0], [16, 12, 16], 1.0, 0.15, 7);
    let fluids = if two_fluids {
        let (a, b): (Vec<_>, Vec<_>) = pts.iter().enumerate().partition(|(k, _)| k % 2 == 0);
        let mut f2 = common::fluid("b", b.into_iter().map(|(_, p)| *p).collect());
        f2.function.distance = 1.3;
        let f1 = common::fluid("a", a.into_iter().map(|(_, p)| *p).collect());
        vec![f1, f2]
    } else {
        let doubles: Vec<_> = pts.iter().step_by(50).copied().collect();
        pts.extend(doubles);
        vec![common::fluid("a", pts)]
    };
    let mut scene = common::scene([0.0, -9.81, 0.0], fluids);
    let mut env = common::container(18.0, 14.0, 18.0);
    env.reflective = true;
    scene.environment = Some(env);
    let mut world = World::from_scene(scene, WorldOptions::default()).expect("world");
    let mut rng = common::Rng(11);
    for v in world.velocities.iter_mut() {
        for c in v.iter_mut() {
            *c = (rng.next() * 2.0 - 1.0) * speed;
        }
    }
    world
}

fn check<T: Real>(mode: PairMode, tol: f64) {
    check_world::<T>(mode, tol, true, true);
}

/// Along the run, the listed forces against the search's; with `simd` the listed pass
/// may take the vector kernels at the chosen level.
fn check_world<T: Real>(mode: PairMode, tol: f64, two_fluids: bool, simd: bool) {
    let world = moving_world(1.5, two_fluids);
    let mut s = CpuSolver::<T>::new(
        world,
        SolverOptions {
            pair_mode: mode,
            ..Default::default()
        },
    );
    s.set_simd(simd);
    let steps = 150;
    let mut worst = 0.0f64;
    for step in 0..steps {
        s.compute_forces_listed();
        let listed = s.forces_by_id();
        let mut fresh = s.clone();
        fresh.sort();
        fresh.compute_forces();
        let search = fresh.forces_by_id();
        let mean = search
            .iter()
            .map(|f| (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt())
            .sum::<f64>()
            / search.len() as f64;
        for (i, (a, b)) in listed.iter().zip(&search).enumerate() {
            let err =
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
            let size = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt() + mean;
            worst = worst.max(err / size);
            assert!(
                err <= tol * size,
                "{mode:?}/{}: substep {step}, particle {i}: listed {a:?} vs search {b:?}",
                T::NAME
            );
        }
        s.integrate();
    }
    let builds = s.list_rebuilds();
    assert!(
        builds > 1 && builds < steps / 2,
        "{mode:?}/{}: {builds} list builds in {steps} substeps",
        T::NAME
    );
    eprintln!(
        "{mode:?}/{}: {builds} builds in {steps} substeps, worst relative difference {worst:.2e}",
        T::NAME
    );
}

#[test]
fn listed_forces_are_the_searched_ones_f64() {
    check::<f64>(PairMode::PairOnce, 1e-12);
    check::<f64>(PairMode::Gather, 1e-12);
}

#[test]
fn listed_forces_are_the_searched_ones_f32() {
    check::<f32>(PairMode::PairOnce, 1e-4);
    check::<f32>(PairMode::Gather, 1e-4);
}

/// One fluid (the vector passes at the chosen SIMD level, else the scalar one) with
/// coincident pairs: the same pairs as the search, in both pair modes, and the vector
/// passes at every level this machine runs against the scalar listed pass.
#[test]
fn listed_forces_one_fluid_f32() {
    check_world::<f32>(PairMode::PairOnce, 1e-4, false, true);
    check_world::<f32>(PairMode::Gather, 1e-4, false, true);
    check_world::<f32>(PairMode::PairOnce, 1e-4, false, false);
    let world = moving_world(1.5, false);
    let levels = softsub::simd::vector_levels_for_test("listed_forces_one_fluid_f32");
    for (mode, level) in [PairMode::PairOnce, PairMode::Gather]
        .into_iter()
        .flat_map(|m| levels.iter().map(move |l| (m, *l)))
    {
        let opts = SolverOptions {
            pair_mode: mode,
            ..Default::default()
        };
        let mut fast = CpuSolver::<f32>::new(world.clone(), opts);
        fast.set_level(level);
        for _ in 0..20 {
            fast.compute_forces_listed();
            // The same state and list through the scalar pass.
            let mut scalar = fast.clone();
            scalar.set_simd(false);
            scalar.compute_forces_listed();
            let (a, b) = (fast.forces_by_id(), scalar.forces_by_id());
            for (i, (a, b)) in a.iter().zip(&b).enumerate() {
                let err =
                    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
                let size = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt() + 1.0;
                assert!(
                    err <= 1e-4 * size && a.iter().all(|x| x.is_finite()),
                    "{mode:?} at {level}: particle {i}: {a:?} vs {b:?}"
                );
            }
            fast.integrate();
        }
    }
}

#[test]
fn listed_forces_one_fluid_f64() {
    check_world::<f64>(PairMode::PairOnce, 1e-12, false, true);
}

/// One pair at a time (distances from 0, coincident, to beyond the cut-off, random
/// velocities), within one fluid and between two (their own rule, another cut-off):
/// the vector passes' force, at every level this machine runs, is bit for bit the
/// scalar pass's, in both pair modes (a row's sum of one force is that force).
#[test]
fn one_pair_bit_for_bit_f32() {
    let levels = softsub::simd::vector_levels_for_test("one_pair_bit_for_bit_f32");
    let mut rng = common::Rng(5);
    for k in 0..400 {
        let r = if k == 0 { 0.0 } else { rng.next() * 1.8 };
        let dir = [rng.next() - 0.5, rng.next() - 0.5, rng.next() - 0.5];
        let len = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
        let a = [rng.next() * 3.0, rng.next() * 3.0 + 1.0, rng.next() * 3.0];
        let b = [
            a[0] + r * dir[0] / len,
            a[1] + r * dir[1] / len,
            a[2] + r * dir[2] / len,
        ];
        let fluids = if k % 2 == 0 {
            vec![common::fluid("a", vec![a, b])]
        } else {
            let mut f2 = common::fluid("b", vec![b]);
            f2.function.distance = 1.3;
            vec![common::fluid("a", vec![a]), f2]
        };
        let mut scene = common::scene([0.0, 0.0, 0.0], fluids);
        scene.environment = Some(common::container(10.0, 10.0, 10.0));
        let mut world = World::from_scene(scene, WorldOptions::default()).expect("world");
        for v in world.velocities.iter_mut() {
            *v = [rng.next() - 0.5, rng.next() - 0.5, rng.next() - 0.5];
        }
        for (mode, level) in [PairMode::PairOnce, PairMode::Gather]
            .into_iter()
            .flat_map(|m| levels.iter().map(move |l| (m, *l)))
        {
            let opts = SolverOptions {
                pair_mode: mode,
                ..Default::default()
            };
            let mut fast = CpuSolver::<f32>::new(world.clone(), opts);
            fast.set_level(level);
            fast.compute_forces_listed();
            let mut scalar = fast.clone();
            scalar.set_simd(false);
            scalar.compute_forces_listed();
            let (f, g) = (fast.forces_by_id(), scalar.forces_by_id());
            for (x, y) in f.iter().flatten().zip(g.iter().flatten()) {
                assert_eq!(
                    x.to_bits(),
                    y.to_bits(),
                    "{mode:?} at {level}, r = {r}: {f:?} vs {g:?}"
                );
            }
        }
    }
}

/// The integration's on-the-way measure of the displacement since the build is the
/// rebuild test's own (`max_displacement2` of the state it leaves), after every
/// substep of a moving run with rebuilds, `f32` and `f64`; NaN counts as infinite.
#[test]
fn integration_measures_the_rebuild_test_exactly() {
    use softsub::backend::solver::Solver;
    fn run<T: Real>() {
        let mut s = CpuSolver::<T>::new(moving_world(1.5, false), SolverOptions::default());
        for k in 0..120 {
            s.substep().expect("substep");
            assert_eq!(
                s.measured_displacement2(),
                Some(s.max_displacement2()),
                "substep {k}"
            );
        }
        assert!(s.list_rebuilds() > 2, "{} builds", s.list_rebuilds());
    }
    run::<f32>();
    run::<f64>();
}

/// The cluster-pair pass is taken exactly where it applies: `f32`, pair-once, a vector
/// SIMD level, one fluid or several; never `f64`, the gather mode or the scalar level.
#[test]
fn cluster_pass_where_it_applies() {
    let wide = softsub::simd::chosen() != softsub::simd::Level::Scalar;
    let one = moving_world(0.5, false);
    let two = moving_world(0.5, true);
    let opts = |mode| SolverOptions {
        pair_mode: mode,
        ..Default::default()
    };
    let f32_one = CpuSolver::<f32>::new(one.clone(), opts(PairMode::PairOnce));
    assert_eq!(f32_one.clustered(), wide, "f32, one fluid, pair-once");
    let mut off = f32_one.clone();
    off.set_simd(false);
    assert!(!off.clustered(), "vector kernels off");
    assert!(!CpuSolver::<f64>::new(one.clone(), opts(PairMode::PairOnce)).clustered());
    assert!(!CpuSolver::<f32>::new(one, opts(PairMode::Gather)).clustered());
    assert_eq!(
        CpuSolver::<f32>::new(two.clone(), opts(PairMode::PairOnce)).clustered(),
        wide,
        "f32, two fluids, pair-once"
    );
    assert!(!CpuSolver::<f32>::new(two, opts(PairMode::Gather)).clustered());
}

/// A frame's end keeps the cluster pass's packed positions and velocities and frees
/// its packed forces (`request_snapshot`), frame after frame: the pass's scratch is two
/// blocks a cluster after a snapshot and two plus one a part (a thread) during the
/// substeps, and what is kept is about what `backend::memory` counts for it
/// (`CpuParts::kept`, from an estimate of the cluster count). Without the cluster pass
/// there is no such scratch, and the model keeps nothing.
#[test]
fn a_frame_end_keeps_the_packed_state_the_model_counts() {
    use softsub::backend::solver::Solver;
    let world = moving_world(0.0, false);
    let n = world.particle_count() as f64;
    let opts = SolverOptions::default();
    let parts = softsub::backend::memory::cpu_parts(&world, &opts);
    let threads = rayon::current_num_threads().max(1);
    let mut s = CpuSolver::<f32>::new(world, opts);
    let scratch = |s: &CpuSolver<f32>| {
        s.memory_breakdown()
            .into_iter()
            .find(|(what, _)| what.starts_with("cluster pass scratch"))
            .map(|(_, bytes)| bytes)
    };
    for frame in 0..3 {
        s.step_frame(frame).expect("frame");
        let during = scratch(&s).expect("the breakdown names the pass's scratch");
        s.request_snapshot(frame + 1).expect("snapshot");
        let kept = scratch(&s).expect("the breakdown names the pass's scratch");
        if !s.clustered() {
            assert_eq!(
                (during, kept, parts.kept),
                (0, 0, 0),
                "no cluster pass: {parts:?}"
            );
            continue;
        }
        // Two blocks a cluster kept, (2 + threads) during the substeps.
        assert!(
            kept > 0 && kept % 128 == 0,
            "frame {frame}: {kept} bytes kept"
        );
        let clusters = kept / 128;
        assert_eq!(
            during,
            64 * clusters * (2 + threads),
            "frame {frame}: {clusters} clusters, {threads} threads"
        );
        let model = parts.kept as f64;
        assert!(
            (kept as f64 / n - model).abs() <= 0.25 * model,
            "frame {frame}: {:.1} B/particle kept, the model {model} ({parts:?})",
            kept as f64 / n
        );
    }
}

/// A fluid at rest and a dynamic sphere thrown into it fast (a mover: left out of the
/// list, its particles' pairs searched every substep), along whole substeps: each
/// substep's forces through the list equal those of the search (`set_listed(false)`)
/// from the same state, `f64` to 1e-12 and `f32` to 1e-4 of the force's size; the
/// sphere was a mover, met the fluid (forces on its particles), and the list outlived
/// substeps.
#[test]
fn movers_take_the_searched_pairs() {
    use softsub::scene::{ObjectDesc, ObjectShape};
    fn run<T: Real>(tol: f64) {
        let f = common::fluid("pool", common::lattice([0.0; 3], [12, 5, 12], 1.0, 0.1, 3));
        let mut scene = common::scene([0.0, 0.0, 0.0], vec![f]);
        let mut env = common::container(14.0, 14.0, 14.0);
        env.reflective = true;
        scene.environment = Some(env);
        scene.objects = vec![ObjectDesc {
            name: "ball".into(),
            shape: ObjectShape::Sphere { radius: 1.5 },
            particle_size: 0.5,
            uniform_scale: 1.0,
            initial_position: [5.5, 9.0, 5.5],
            initial_rotation: [0.0; 3],
            initial_linear_velocity: [0.0, -15.0, 0.0],
            initial_angular_velocity: [0.0, 3.0, 0.0],
            normal_attenuation: 0.5,
            tangent_attenuation: 0.8,
            colour: ObjectDesc::default_colour(),
            mass: 40.0,
            is_dynamic: true,
        }];
        let world = World::from_scene(scene, WorldOptions::default()).expect("world");
        let fluid = world.fluid_count;
        let first_body = world.entity_of.iter().position(|&e| e as usize >= fluid);
        let first_body = first_body.expect("the ball's particles");
        let n = world.particle_count();
        let mut s = CpuSolver::<T>::new(world, SolverOptions::default());
        let steps = 120;
        let mover_count = |s: &CpuSolver<T>| s.mover_particles();
        let (builds, movers, touched) =
            against_search(&mut s, steps, tol, first_body..n, "ball", mover_count);
        assert!(movers > 0, "{}: the ball was never a mover", T::NAME);
        assert!(
            touched > 5,
            "{}: the ball met the fluid in {touched} substeps",
            T::NAME
        );
        assert!(
            (builds as usize) < steps / 2,
            "{}: {builds} builds in {steps} substeps",
            T::NAME
        );
        eprintln!(
            "{}: {builds} builds in {steps} substeps, {movers} mover particles, {touched} substeps in contact",
            T::NAME
        );
    }
    run::<f64>(1e-12);
    run::<f32>(1e-4);
}

/// A pool at rest (odd sizes) and a streak of 13 fast particles fired through it
/// along `x` (the same fluid, or a second one with its own cut-off: the per-pair rules),
/// no dynamic body: the fast ones are left out of the list at each build and searched
/// every substep.
fn streak_world(two_fluids: bool) -> World {
    let pool = common::lattice([-5.0, 0.5, -4.0], [11, 5, 9], 1.0, 0.1, 3);
    let streak: Vec<[f64; 3]> = (0..13)
        .map(|k| {
            [
                -7.5 + 0.1 * k as f64,
                2.4 + 0.05 * k as f64,
                -7.2 + 1.2 * k as f64,
            ]
        })
        .collect();
    let fluids = if two_fluids {
        let mut b = common::fluid("b", streak);
        b.function.distance = 1.3;
        vec![common::fluid("a", pool), b]
    } else {
        let mut all = pool;
        all.extend(streak);
        vec![common::fluid("a", all)]
    };
    let mut scene = common::scene([0.0, -9.81, 0.0], fluids);
    scene.environment = Some(common::container(16.0, 14.0, 16.0));
    let mut world = World::from_scene(scene, WorldOptions::default()).expect("world");
    let n = world.particle_count();
    for (k, v) in world.velocities[n - 13..].iter_mut().enumerate() {
        *v = [35.0 + k as f64, 0.5 - 0.1 * k as f64, 0.3];
    }
    world
}

/// How many fast fluid particles `s`'s last build left out.
fn fast_count<T: Real>(s: &CpuSolver<T>) -> usize {
    s.fast_particles()
}

/// Along `steps` whole substeps of `s`: each substep's forces through the list equal
/// those of the search (`set_listed(false)`) from the same state, to `tol` of the
/// force's size plus the mean. Returns (builds, the most `count` gave after a
/// substep, substeps in which a particle of ids `watched` felt a force).
fn against_search<T: Real>(
    s: &mut CpuSolver<T>,
    steps: usize,
    tol: f64,
    watched: std::ops::Range<usize>,
    what: &str,
    count: impl Fn(&CpuSolver<T>) -> usize,
) -> (u64, usize, usize) {
    use softsub::backend::solver::Solver;
    let norm = |f: &[f64; 3]| (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
    let (mut fast, mut touched) = (0, 0);
    for step in 0..steps {
        let mut search = s.clone();
        search.set_listed(false);
        search.substep().expect("substep");
        s.substep().expect("substep");
        fast = fast.max(count(s));
        let (a, b) = (s.forces_by_id(), search.forces_by_id());
        assert_eq!(a.len(), b.len(), "{what}: substep {step}");
        let mean = b.iter().map(norm).sum::<f64>() / b.len() as f64;
        let seen = watched.start.min(b.len())..watched.end.min(b.len());
        touched += b[seen].iter().any(|f| norm(f) > 0.0) as usize;
        for (i, (x, y)) in a.iter().zip(&b).enumerate() {
            let err = norm(&[x[0] - y[0], x[1] - y[1], x[2] - y[2]]);
            assert!(
                err <= tol * (norm(y) + mean) && x.iter().all(|c| c.is_finite()),
                "{what}/{}: substep {step}, particle {i}: listed {x:?} vs search {y:?}",
                T::NAME
            );
        }
    }
    (s.list_rebuilds(), fast, touched)
}

/// The streak through the pool, whole substeps: the forces through the list with the
/// fast particles left out equal the search's (`f64` to 1e-12, `f32` to 1e-4; both
/// pair modes; the scalar pass, and in `f32` the vector passes at every level this
/// machine runs; one fluid and two), the streak was left out and met the pool, and
/// the list outlived substeps where, with the fast particles listed
/// (`set_fast_unlisted(false)`), the same run rebuilds it nearly every substep.
#[test]
fn fast_fluid_particles_take_the_searched_pairs() {
    const STEPS: usize = 60;
    fn case<T: Real>(two: bool, mode: PairMode, level: Option<softsub::simd::Level>, tol: f64) {
        let world = streak_world(two);
        let n = world.particle_count();
        let opts = SolverOptions {
            pair_mode: mode,
            ..Default::default()
        };
        let what = format!("two fluids {two}, {mode:?}, level {level:?}");
        let mut s = CpuSolver::<T>::new(world, opts);
        match level {
            Some(l) => s.set_level(l),
            None => s.set_simd(false),
        }
        let mut listed = s.clone();
        listed.set_fast_unlisted(false);
        let (builds, fast, touched) =
            against_search(&mut s, STEPS, tol, n - 13..n, &what, fast_count);
        let (all_listed, none, _) =
            against_search(&mut listed, STEPS, tol, n - 13..n, &what, fast_count);
        eprintln!(
            "{what}/{}: {builds} builds in {STEPS} substeps ({all_listed} with the fast listed), at most {fast} fast left out, streak felt forces in {touched}",
            T::NAME
        );
        assert_eq!(none, 0, "{what}: set_fast_unlisted(false) left some out");
        assert!(fast >= 13, "{what}: at most {fast} fast particles left out");
        assert!(
            touched > STEPS / 2,
            "{what}: the streak met the pool in {touched} substeps"
        );
        assert!(
            all_listed as usize >= STEPS * 3 / 4 && builds * 4 <= all_listed,
            "{what}/{}: {builds} builds with the fast left out, {all_listed} listed, in {STEPS} substeps",
            T::NAME
        );
    }
    for two in [false, true] {
        for mode in [PairMode::PairOnce, PairMode::Gather] {
            case::<f64>(two, mode, None, 1e-12);
            case::<f32>(two, mode, None, 1e-4);
        }
    }
    let levels =
        softsub::simd::vector_levels_for_test("fast_fluid_particles_take_the_searched_pairs");
    for level in levels {
        for mode in [PairMode::PairOnce, PairMode::Gather] {
            case::<f32>(false, mode, Some(level), 1e-4);
            case::<f32>(true, mode, Some(level), 1e-4);
        }
    }
}

/// A jet (issue 26, item 8): a point emitter firing one particle a substep at
/// 60 length/s across the pool and on into the walls, whole substeps in `f32`
/// (pair-once, the cluster pass where the level has it) and `f64`: each newborn joins
/// the list's places after its own (searched), is left out at the next build while
/// fast, and the forces stay the search's; the list lives where, with the fast
/// particles listed, every newborn's first substep after its build ends the list's
/// life (about a build a substep).
#[test]
fn a_jet_keeps_the_list() {
    use softsub::scene::{EmitterDesc, EmitterShape};
    const STEPS: usize = 70;
    fn run<T: Real>(tol: f64) {
        let pool = common::lattice([-5.0, 0.5, -4.0], [11, 5, 9], 1.0, 0.1, 5);
        let mut f = common::fluid("a", pool);
        f.pour.emitters = vec![EmitterDesc {
            shape: EmitterShape::Point,
            position: [-7.5, 2.5, 0.5],
            direction: [1.0, 0.0, 0.0],
            speed: 60.0,
            spread: 5.0,
            rate: 192.0,
            start: 0.0,
            end: f64::INFINITY,
            seed: 3,
            minimum_distance: 0.2,
            ..EmitterDesc::default()
        }];
        let mut scene = common::scene([0.0, -9.81, 0.0], vec![f]);
        scene.environment = Some(common::container(16.0, 14.0, 16.0));
        let world = World::from_scene(scene, WorldOptions::default()).expect("world");
        let n = world.particle_count();
        let mut s = CpuSolver::<T>::new(world, SolverOptions::default());
        let mut listed = s.clone();
        listed.set_fast_unlisted(false);
        let (builds, fast, touched) =
            against_search(&mut s, STEPS, tol, n..usize::MAX, "jet", fast_count);
        let (all_listed, _, _) =
            against_search(&mut listed, STEPS, tol, n..usize::MAX, "jet", fast_count);
        eprintln!(
            "jet/{}: {builds} builds in {STEPS} substeps ({all_listed} with the fast listed), at most {fast} fast left out, the jet felt forces in {touched}",
            T::NAME
        );
        assert!(fast > 0, "jet/{}: no fast particle left out", T::NAME);
        assert!(
            touched > STEPS / 2,
            "jet/{}: the jet met the pool in {touched} substeps",
            T::NAME
        );
        assert!(
            all_listed as usize >= STEPS * 3 / 4 && builds * 4 <= all_listed,
            "jet/{}: {builds} builds with the fast left out, {all_listed} listed, in {STEPS} substeps",
            T::NAME
        );
    }
    run::<f32>(1e-4);
    run::<f64>(1e-12);
}

/// The pool of [`streak_world`] alone, with (`stream`) a nozzle over it (issue 26,
/// item 8; as `benches/pour.rs`'s `emitting`): a disc of radius 2 pouring one particle a
/// substep at 2 length/s straight down from 2 above the pool.
fn nozzle_world(stream: bool) -> World {
    use softsub::scene::{EmitterDesc, EmitterShape};
    let pool = common::lattice([-5.0, 0.5, -4.0], [11, 5, 9], 1.0, 0.1, 3);
    let top = pool.iter().map(|p| p[1]).fold(f64::MIN, f64::max);
    let mut f = common::fluid("a", pool);
    if stream {
        f.pour.emitters = vec![EmitterDesc {
            shape: EmitterShape::Disc { radius: 2.0 },
            position: [0.0, top + 2.0, 0.5],
            direction: [0.0, -1.0, 0.0],
            speed: 2.0,
            spread: 0.0,
            rate: 192.0,
            start: 0.0,
            end: f64::INFINITY,
            seed: 5,
            minimum_distance: 0.5,
            ..EmitterDesc::default()
        }];
    }
    let mut scene = common::scene([0.0, -9.81, 0.0], vec![f]);
    scene.environment = Some(common::container(16.0, 14.0, 16.0));
    World::from_scene(scene, WorldOptions::default()).expect("world")
}

/// A nozzle's stream falling onto a pool, whole substeps in `f32` and `f64`: each
/// newborn is poured slowly (2 length/s) and would then fall under gravity through
/// half the skin within the list's life, ending it; the build's look-ahead (the
/// particle's acceleration counted, not only its speed) leaves the falling ones out
/// instead. Until the stream lands, the run builds the list at most twice more than
/// the pool alone does (a newborn listed at a build that expects a short life, the
/// pool settling, is judged by its speed from then on), and at least 3 times fewer
/// than with the fast particles listed (`set_fast_unlisted(false)`), where the stream
/// ends lists of its own. The forces stay the search's throughout, landing included.
#[test]
fn a_falling_stream_stays_out_of_the_list() {
    // The stream lands after about 90 substeps.
    const FALL: usize = 80;
    const STEPS: usize = 130;
    fn run<T: Real>(tol: f64) {
        let n = nozzle_world(false).particle_count();
        let opts = SolverOptions::default();
        let mut pool = CpuSolver::<T>::new(nozzle_world(false), opts);
        let mut s = CpuSolver::<T>::new(nozzle_world(true), opts);
        let mut listed = s.clone();
        listed.set_fast_unlisted(false);
        let (pool_builds, _, _) = against_search(&mut pool, FALL, tol, 0..0, "pool", fast_count);
        let (falling, fast, _) =
            against_search(&mut s, FALL, tol, n..usize::MAX, "stream", fast_count);
        let (all_listed, _, _) =
            against_search(&mut listed, FALL, tol, n..usize::MAX, "stream", fast_count);
        let (builds, _, touched) = against_search(
            &mut s,
            STEPS - FALL,
            tol,
            n..usize::MAX,
            "landing stream",
            fast_count,
        );
        eprintln!(
            "stream/{}: {falling} builds in {FALL} substeps falling (the pool alone {pool_builds}, the stream listed {all_listed}), {builds} in all in {STEPS}, at most {fast} left out, the stream felt forces in {touched}",
            T::NAME
        );
        assert!(fast > 0, "stream/{}: no falling particle left out", T::NAME);
        assert!(
            falling <= pool_builds + 2 && falling + 3 <= all_listed,
            "stream/{}: {falling} builds in {FALL} substeps, the pool alone {pool_builds}, the stream listed {all_listed}",
            T::NAME
        );
        assert!(
            touched > 10,
            "stream/{}: the stream met the pool in {touched} substeps",
            T::NAME
        );
    }
    run::<f32>(1e-4);
    run::<f64>(1e-12);
}

/// A pool left to settle, then built again: no particle at rest is left out of the
/// list (the particles a list held are judged by their speed, never by a substep's
/// forces).
#[test]
fn a_pool_at_rest_keeps_every_particle_listed() {
    use softsub::backend::solver::Solver;
    let mut s = CpuSolver::<f32>::new(nozzle_world(false), SolverOptions::default());
    let speed = |v: &[f32; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    // About 12 s: the pool has stopped sloshing (the fastest particle under
    // 0.5 length/s).
    for _ in 0..2400 {
        s.substep().expect("substep");
    }
    let fastest = s.sorted_state().1.iter().map(speed).fold(0.0f32, f32::max);
    s.rebuild_list();
    let (_, vel, _, _) = s.sorted_state();
    let out: Vec<f32> = vel[vel.len() - s.fast_particles()..]
        .iter()
        .map(speed)
        .collect();
    eprintln!("pool at rest: fastest {fastest} length/s, left out at {out:?}");
    assert!(fastest < 0.5, "the pool still moves at {fastest} length/s");
    assert_eq!(s.fast_particles(), 0, "a particle at rest left out");
}

/// A block falling into a box sink under it, whole substeps: each substep removes
/// exactly the particles that are in the sink at its start (the model's
/// [`softsub::model::removal::in_sink`] of their places), though between builds the
/// removal scan asks only the places the list held near the sink at its build.
#[test]
fn a_sink_removes_what_it_holds_between_builds() {
    use softsub::backend::solver::Solver;
    use softsub::scene::desc::{SinkDesc, SinkShape};
    const STEPS: usize = 150;
    let pool = common::lattice([-3.0, 4.0, -3.0], [7, 4, 7], 1.0, 0.1, 9);
    let mut scene = common::scene([0.0, -9.81, 0.0], vec![common::fluid("a", pool)]);
    scene.environment = Some(common::container(16.0, 14.0, 16.0));
    let sink = SinkDesc {
        shape: SinkShape::Box {
            size: [5.0, 2.0, 5.0],
        },
        position: [0.5, 1.5, 0.0],
        fluids: vec![0],
    };
    scene.sinks = vec![sink.clone()];
    let world = World::from_scene(scene, WorldOptions::default()).expect("world");
    let mut s = CpuSolver::<f32>::new(world, SolverOptions::default());
    let live = |s: &CpuSolver<f32>| {
        let (pos, _, id, _) = s.sorted_state();
        let mut v: Vec<(u32, [f64; 3])> = id
            .iter()
            .zip(pos)
            .map(|(&i, p)| (i, p.map(|c| c as f64)))
            .collect();
        v.sort_by_key(|x| x.0);
        v
    };
    let (mut removals, mut kept) = (0, 0);
    for step in 0..STEPS {
        let before = live(&s);
        let builds = s.list_rebuilds();
        s.substep().expect("substep");
        let want: Vec<u32> = before
            .iter()
            .filter(|(_, p)| !softsub::model::removal::in_sink(&sink, *p))
            .map(|x| x.0)
            .collect();
        let got: Vec<u32> = live(&s).iter().map(|x| x.0).collect();
        assert_eq!(got, want, "substep {step}");
        removals += (got.len() < before.len()) as usize;
        kept += (s.list_rebuilds() == builds) as usize;
    }
    eprintln!(
        "sink: removals in {removals} of {STEPS} substeps, the list kept in {kept}, {} left",
        live(&s).len()
    );
    assert!(removals >= 5, "removals in only {removals} substeps");
    assert!(kept >= 20, "the list kept in only {kept} substeps");
}

/// A nozzle pouring fast onto a pool just under it, whole substeps: every substep's
/// births are those the model's [`softsub::model::emit::Emitters::emit`] gives from
/// every particle at the substep's start, though between builds the solver hands the
/// emitters only the places the list held near their reach at its build and those
/// after the list's (the list is kept through 10 of the 50 substeps with births). The
/// neighbours matter: in some substeps an emitter that saw no particle would have
/// placed its births elsewhere.
#[test]
fn a_nozzle_births_between_builds_as_if_it_saw_every_particle() {
    use softsub::backend::solver::Solver;
    use softsub::model::emit::{Birth, Emitters};
    use softsub::scene::{EmitterDesc, EmitterShape};
    const STEPS: usize = 120;
    let pool = common::lattice([-5.0, 0.5, -4.0], [11, 5, 9], 1.0, 0.1, 3);
    let top = pool.iter().map(|p| p[1]).fold(f64::MIN, f64::max);
    let mut f = common::fluid("a", pool);
    f.pour.emitters = vec![EmitterDesc {
        shape: EmitterShape::Disc { radius: 2.0 },
        // Its births' reach (its disc, grown by the minimum distance) takes in the
        // pool's top row.
        position: [0.0, top + 0.4, 0.5],
        direction: [0.0, -1.0, 0.0],
        speed: 1.0,
        spread: 0.3,
        rate: 960.0,
        start: 0.0,
        end: f64::INFINITY,
        seed: 11,
        minimum_distance: 0.6,
        ..EmitterDesc::default()
    }];
    let mut scene = common::scene([0.0, -9.81, 0.0], vec![f]);
    scene.environment = Some(common::container(16.0, 14.0, 16.0));
    let mut oracle = Emitters::of(&scene);
    let world = World::from_scene(scene, WorldOptions::default()).expect("world");
    oracle.dt = world.dt;
    let dt = world.dt;
    let mut s = CpuSolver::<f32>::new(world, SolverOptions::default());
    let (mut kept, mut blind_differs, mut births) = (0, 0, 0);
    for step in 0..STEPS {
        let (pos, _, id, _) = s.sorted_state();
        let pos: Vec<[f32; 3]> = pos.to_vec();
        let next = id.iter().copied().max().map_or(0, |m| m + 1);
        let mut live = vec![pos.len() as u32];
        let t = (step + 1) as f64 * dt;
        let mut blind = oracle.clone();
        let (mut want, mut unseen) = (Vec::<Birth>::new(), Vec::<Birth>::new());
        oracle.emit(t, &pos, &mut live, &[None], u64::MAX, &mut want);
        blind.emit(
            t,
            &[] as &[[f32; 3]],
            &mut [pos.len() as u32],
            &[None],
            u64::MAX,
            &mut unseen,
        );
        let builds = s.list_rebuilds();
        s.substep().expect("substep");
        let (pos, _, id, _) = s.sorted_state();
        let mut got: Vec<(u32, [f32; 3])> = id
            .iter()
            .zip(pos)
            .filter(|(i, _)| **i >= next)
            .map(|(&i, &p)| (i, p))
            .collect();
        got.sort_by_key(|x| x.0);
        let want_at: Vec<[f32; 3]> = want.iter().map(|b| b.position.map(|c| c as f32)).collect();
        // The births have moved through one substep: compare where they were born.
        let born_at: Vec<[f32; 3]> = got
            .iter()
            .zip(&want)
            .map(|((_, p), b)| std::array::from_fn(|c| p[c] - (b.velocity[c] * dt) as f32))
            .collect();
        assert_eq!(got.len(), want.len(), "substep {step}: births");
        for (k, (a, b)) in born_at.iter().zip(&want_at).enumerate() {
            let d = (0..3).map(|c| (a[c] - b[c]).abs()).fold(0.0f32, f32::max);
            assert!(
                d < 1e-4,
                "substep {step}, birth {k}: born at {a:?}, the model's at {b:?}"
            );
        }
        kept += (s.list_rebuilds() == builds && !want.is_empty()) as usize;
        blind_differs += (!want.is_empty() && unseen != want) as usize;
        births += want.len();
    }
    eprintln!(
        "nozzle over a pool: {births} births in {STEPS} substeps; the list kept through {kept} substeps with births; a blind emitter differs in {blind_differs}"
    );
    assert!(
        kept >= 8,
        "the list kept in only {kept} substeps with births"
    );
    assert!(
        blind_differs >= 5,
        "the neighbours changed the births in only {blind_differs} substeps"
    );
}
