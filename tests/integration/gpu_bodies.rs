//! Dynamic rigid bodies on the GPU backend against the CPU backend: the per-body
//! force/torque reduction kernel against a CPU sum, a sphere dropped on the floor, a
//! fluid pushing a box, and the shipped `fig503-wall.scene` through the CLI.
//!
//! Needs a GPU adapter (lavapipe in CI: `VK_DRIVER_FILES=/usr/share/vulkan/icd.d/
//! lvp_icd.x86_64.json`); with none the tests print a skip message and pass, except
//! where `CI` is set: then they fail.
//!
//! Tolerances (stated per test): the reduction is in f32 against an f64 sum; the
//! bodies themselves integrate in f64 on the CPU on both backends, so the scenes differ
//! only through the f32 forces (and the GPU's order of summation).

use crate::common;
use common::*;
use glam::{DQuat, DVec3};
use softsub::backend::factory::create_solver;
use softsub::backend::gpu::context::GpuContext;
use softsub::backend::gpu::kernels::bodies::{BodiesKernel, BodyRange, BodyTransform};
use softsub::backend::rigid_pass::BodyState;
use softsub::backend::solver::{Backend, Solver, SolverOptions};
use softsub::scene::{ObjectDesc, ObjectShape, SceneDesc, parse_scene_str};
use softsub::world::{World, WorldOptions};
use std::path::Path;
use std::process::Command;

fn gpu() -> Option<GpuContext> {
    common::gpu_or_skip("GPU bodies test")
}

fn solver(scene: SceneDesc, substeps: u32, backend: Backend) -> Box<dyn Solver> {
    let world = World::from_scene(
        scene,
        WorldOptions {
            substeps: Some(substeps),
            ..Default::default()
        },
    )
    .unwrap();
    create_solver(
        world,
        SolverOptions {
            backend,
            ..Default::default()
        },
    )
    .unwrap()
}

/// The body states after each frame `1..=frames`.
fn trajectory(scene: SceneDesc, substeps: u32, backend: Backend, frames: u32) -> Vec<BodyState> {
    let mut s = solver(scene, substeps, backend);
    (1..=frames)
        .map(|f| {
            s.step_frame(f).unwrap();
            s.snapshot_now(f).unwrap().bodies[0]
        })
        .collect()
}

fn len(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Several bodies with odd particle counts (1, 3, 255, 257, 1001), a static body
/// (count 0) and fluid particles between them, in a shuffled sorted order: the
/// kernel's force and torque sums against f64 sums, within
/// `2e-5 · Σ|f| (· max |r| for torques) + 1e-6`.
#[test]
fn reduce_kernel_matches_a_cpu_sum() {
    let Some(ctx) = gpu() else {
        return;
    };
    let mut rng = Rng(7);
    let mut r = || rng.next() * 2.0 - 1.0;
    let counts = [257u32, 1, 0, 255, 1001, 3];
    let mut ranges = Vec::new();
    let mut next = 11u32; // 11 fluid particles first
    for &c in &counts {
        ranges.push(BodyRange {
            first: next,
            count: c,
            _pad0: 0,
            _pad1: 0,
        });
        next += c + 5; // 5 fluid particles after each body
    }
    let n = next as usize;
    let offsets: Vec<[f32; 3]> = (0..n)
        .map(|_| [r() as f32 * 2.0, r() as f32 * 2.0, r() as f32 * 2.0])
        .collect();
    let force: Vec<[f32; 3]> = (0..n)
        .map(|_| [r() as f32 * 10.0, r() as f32 * 10.0, r() as f32 * 10.0])
        .collect();
    let transforms: Vec<BodyTransform> = counts
        .iter()
        .map(|_| {
            let q = DQuat::from_xyzw(r(), r(), r(), r() + 1.5).normalize();
            let m = glam::DMat3::from_quat(q);
            let c = |v: DVec3| [v.x as f32, v.y as f32, v.z as f32, 0.0];
            BodyTransform {
                r0: c(m.x_axis),
                r1: c(m.y_axis),
                r2: c(m.z_axis),
                com: c(DVec3::new(r(), r(), r()) * 10.0),
                v: [0.0; 4],
                w: [0.0; 4],
            }
        })
        .collect();
    // A shuffled sorted order: `id[s]` is the particle at sorted place `s`; the
    // force array is by sorted place.
    let mut id: Vec<u32> = (0..n as u32).collect();
    for i in (1..n).rev() {
        let j = (rng_index(i as u64 * 31 + 5) % (i as u64 + 1)) as usize;
        id.swap(i, j);
    }
    let sorted_force: Vec<[f32; 3]> = id.iter().map(|&i| force[i as usize]).collect();
    let got = body_sums_alone(&ctx, &sorted_force, &id, &offsets, &ranges, &transforms).unwrap();
    assert_eq!(got.len(), counts.len());
    let d = |a: [f32; 3]| DVec3::new(a[0] as f64, a[1] as f64, a[2] as f64);
    for (b, (range, t)) in ranges.iter().zip(&transforms).enumerate() {
        let m = glam::DMat3::from_cols(
            d([t.r0[0], t.r0[1], t.r0[2]]),
            d([t.r1[0], t.r1[1], t.r1[2]]),
            d([t.r2[0], t.r2[1], t.r2[2]]),
        );
        let (mut f, mut tq, mut mag, mut reach) = (DVec3::ZERO, DVec3::ZERO, 0.0, 0.0f64);
        for p in range.first..range.first + range.count {
            let fk = d(force[p as usize]);
            let rk = m * d(offsets[p as usize]);
            f += fk;
            tq += rk.cross(fk);
            mag += fk.length();
            reach = reach.max(rk.length());
        }
        let (gf, gt) = (d(got[b][0]), d(got[b][1]));
        assert!(
            (gf - f).length() <= 2e-5 * mag + 1e-6,
            "body {b} ({} particles): force gpu {gf} cpu {f}",
            range.count
        );
        assert!(
            (gt - tq).length() <= 2e-5 * mag * reach.max(1.0) + 1e-6,
            "body {b} ({} particles): torque gpu {gt} cpu {tq}",
            range.count
        );
        if range.count == 0 {
            assert_eq!((gf, gt), (DVec3::ZERO, DVec3::ZERO));
        }
    }
}

fn rng_index(seed: u64) -> u64 {
    (Rng(seed).next() * (1u64 << 52) as f64) as u64
}

/// The CPU test `dropped_sphere_rebounds_to_e_squared` on both backends, 50 substeps
/// a frame: the height at frames 6, 12, …, 48 (falling, bouncing, rising) agrees
/// within 1e-3 (no fluid: both integrate the same f64 bodies).
#[test]
fn dropped_sphere_rebounds_like_on_the_cpu() {
    if gpu().is_none() {
        return;
    }
    let text = r#"<Scene Name="drop" FramesPerSecond="24">
  <Environment Width="20" Height="30" Depth="20" NormalAttenuation="0.9" TangentAttenuation="1"/>
  <Object Name="ball" Shape="Sphere" Radius="1" ParticleSize="0.5" InitialPosition="0 6 0"
          NormalAttenuation="0.8" TangentAttenuation="1" Mass="2"/>
</Scene>"#;
    let scene = parse_scene_str(text, Path::new("drop.scene")).unwrap();
    let g = trajectory(scene.clone(), 50, Backend::Gpu, 48);
    let c = trajectory(scene, 50, Backend::Cpu, 48);
    let mut bounced = false;
    for f in (5..48).step_by(6) {
        let (yg, yc) = (g[f].centre_of_mass[1], c[f].centre_of_mass[1]);
        eprintln!("frame {}: height gpu {yg} cpu {yc}", f + 1);
        assert!(
            (yg - yc).abs() <= 1e-3,
            "frame {}: height gpu {yg} cpu {yc}",
            f + 1
        );
        bounced |= c[f].linear_velocity[1] > 0.0;
    }
    assert!(bounced, "the sphere never bounced within 48 frames");
}

/// A 4×4×4 jet of fluid at 3 m/s towards a dynamic 2 m box of mass 20 at rest.
fn jet_and_box() -> SceneDesc {
    let mut f = fluid("jet", lattice([-6.0, -1.5, -1.5], [4, 4, 4], 1.0, 0.0, 3));
    f.initial_speed = [3.0, 0.0, 0.0];
    let mut sc = scene([0.0; 3], vec![f]);
    sc.objects = vec![ObjectDesc {
        name: "crate".into(),
        shape: ObjectShape::Box {
            width: 2.0,
            height: 2.0,
            depth: 2.0,
        },
        particle_size: 0.5,
        uniform_scale: 1.0,
        initial_position: [0.0; 3],
        initial_rotation: [0.0; 3],
        initial_linear_velocity: [0.0; 3],
        initial_angular_velocity: [0.0; 3],
        normal_attenuation: 1.0,
        tangent_attenuation: 1.0,
        mass: 20.0,
        is_dynamic: true,
        colour: ObjectDesc::default_colour(),
    }];
    sc
}

/// The CPU test `moving_fluid_pushes_a_dynamic_box` on both backends: after 48
/// frames the box's velocity agrees within 5 % of its speed, and it moved; the box's
/// particles in the snapshots agree within 1e-3.
#[test]
fn moving_fluid_pushes_a_box_like_on_the_cpu() {
    if gpu().is_none() {
        return;
    }
    let sc = jet_and_box();
    let run = |backend| {
        let mut s = solver(sc.clone(), 32, backend);
        for f in 1..=48 {
            s.step_frame(f).unwrap();
        }
        s.snapshot_now(48).unwrap()
    };
    let (g, c) = (run(Backend::Gpu), run(Backend::Cpu));
    // The snapshots put the box's particles where the box is now, on both backends.
    for i in 64..g.positions.len() {
        let (pg, pc) = (g.positions[i], c.positions[i]);
        let d = [pg[0] - pc[0], pg[1] - pc[1], pg[2] - pc[2]];
        assert!(len(d) <= 1e-3, "box particle {i}: gpu {pg:?} cpu {pc:?}");
    }
    let (vg, vc) = (g.bodies[0].linear_velocity, c.bodies[0].linear_velocity);
    assert!(
        vc[0] * 20.0 > 0.1 * 64.0 * 3.0,
        "the box barely moved: {vc:?}"
    );
    let diff = [vg[0] - vc[0], vg[1] - vc[1], vg[2] - vc[2]];
    eprintln!("box velocity gpu {vg:?} cpu {vc:?}");
    assert!(
        len(diff) <= 0.05 * len(vc),
        "box velocity gpu {vg:?} cpu {vc:?}"
    );
}

fn attr(line: &str, name: &str) -> String {
    let key = format!(" {name}=\"");
    let start = line.find(&key).unwrap() + key.len();
    let end = start + line[start..].find('"').unwrap();
    line[start..end].to_string()
}

/// `(name, position)` of each object in a `.sim` frame.
fn objects(sim: &str) -> Vec<(String, [f64; 3])> {
    sim.lines()
        .filter(|l| l.trim_start().starts_with("<Object "))
        .map(|l| {
            let p: Vec<f64> = attr(l, "Position")
                .split_whitespace()
                .map(|x| x.parse().unwrap())
                .collect();
            (attr(l, "Name"), [p[0], p[1], p[2]])
        })
        .collect()
}

/// `scenes/fig503-wall.scene` (three heavy bodies thrown into a viscous wall) run by
/// the CLI for 24 frames on each backend: each body's position agrees within 0.05
/// (a tenth of its particle size) at frames 12 and 24 (they reach the wall at ~20).
#[test]
fn fig503_bodies_agree_between_gpu_and_cpu() {
    if gpu().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/fig503-wall.scene");
    for backend in ["gpu", "cpu"] {
        let o = Command::new(env!("CARGO_BIN_EXE_softsub"))
            .args(["run", "--backend", backend, "--frames", "24", "--out"])
            .arg(dir.path().join(backend))
            .arg(&scene)
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "{backend}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    for frame in ["0012", "0024"] {
        let read = |b: &str| {
            objects(
                &std::fs::read_to_string(
                    dir.path().join(b).join(format!("fig503-wall.{frame}.sim")),
                )
                .unwrap(),
            )
        };
        let (g, c) = (read("gpu"), read("cpu"));
        assert_eq!(g.len(), 3, "frame {frame}: objects {g:?}");
        for ((ng, pg), (nc, pc)) in g.iter().zip(&c) {
            assert_eq!(ng, nc);
            let d = [pg[0] - pc[0], pg[1] - pc[1], pg[2] - pc[2]];
            eprintln!("frame {frame}, {ng}: |gpu - cpu| = {:.3e}", len(d));
            assert!(len(d) <= 0.05, "frame {frame}, {ng}: gpu {pg:?} cpu {pc:?}");
        }
    }
}

/// Body–body contacts on the GPU backend (the CPU contact search over the body
/// particles alone): two equal spheres, restitution 1, one hit head on and one hit
/// off centre (0.8 radii above), 50 substeps a frame for 3 s, on both backends: each
/// body's velocity agrees within 1 % of the incoming speed, and linear momentum is
/// conserved on the GPU within 1e-9.
#[test]
fn colliding_spheres_like_on_the_cpu() {
    if gpu().is_none() {
        return;
    }
    for dy in [0.0, 0.8] {
        let ball = |name: &str, at: [f64; 3], v: [f64; 3]| ObjectDesc {
            name: name.into(),
            shape: ObjectShape::Sphere { radius: 1.0 },
            particle_size: 0.5,
            uniform_scale: 1.0,
            initial_position: at,
            initial_rotation: [0.0; 3],
            initial_linear_velocity: v,
            initial_angular_velocity: [0.0; 3],
            normal_attenuation: 1.0,
            tangent_attenuation: 1.0,
            mass: 1.0,
            is_dynamic: true,
            colour: ObjectDesc::default_colour(),
        };
        let mut sc = scene([0.0; 3], vec![]);
        sc.objects = vec![
            ball("a", [-3.0, 0.0, 0.0], [2.0, 0.0, 0.0]),
            ball("b", [3.0, dy, 0.0], [0.0; 3]),
        ];
        let run = |backend| {
            let mut s = solver(sc.clone(), 50, backend);
            for f in 1..=72 {
                s.step_frame(f).unwrap();
            }
            s.snapshot_now(72).unwrap().bodies
        };
        let (g, c) = (run(Backend::Gpu), run(Backend::Cpu));
        let p: Vec<f64> = (0..3)
            .map(|k| g[0].linear_velocity[k] + g[1].linear_velocity[k])
            .collect();
        assert!(
            (p[0] - 2.0).abs() + p[1].abs() + p[2].abs() < 1e-9,
            "dy {dy}: momentum {p:?}"
        );
        for (bg, bc) in g.iter().zip(&c) {
            let d = [
                bg.linear_velocity[0] - bc.linear_velocity[0],
                bg.linear_velocity[1] - bc.linear_velocity[1],
                bg.linear_velocity[2] - bc.linear_velocity[2],
            ];
            eprintln!(
                "dy {dy}: gpu {:?} cpu {:?}",
                bg.linear_velocity, bc.linear_velocity
            );
            assert!(
                len(d) <= 0.02,
                "dy {dy}: velocity gpu {:?} cpu {:?}",
                bg.linear_velocity,
                bc.linear_velocity
            );
        }
        assert!(len(c[1].linear_velocity) > 0.5, "dy {dy}: b was never hit");
    }
}

/// A scene without dynamic bodies runs none of the body passes on the GPU (static
/// objects only: `fig502-viscous.scene`); one with dynamic bodies does.
#[test]
fn body_passes_run_only_with_dynamic_bodies() {
    let Some(ctx) = gpu() else {
        return;
    };
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let world = |name: &str| {
        let scene = softsub::scene::load_scene(&dir.join(name)).unwrap();
        World::from_scene(scene, WorldOptions::default()).unwrap()
    };
    let w = world("fig502-viscous.scene");
    assert!(!w.bodies.is_empty() && !w.has_dynamic_bodies());
    let s =
        softsub::backend::gpu::solver::GpuSolver::new(ctx, w, SolverOptions::default()).unwrap();
    assert!(!s.runs_body_passes());
    let Some(ctx) = gpu() else {
        return;
    };
    let w = world("fig503-wall.scene");
    let s =
        softsub::backend::gpu::solver::GpuSolver::new(ctx, w, SolverOptions::default()).unwrap();
    assert!(s.runs_body_passes());
}

/// The buffer plan is exactly what the GPU solver allocates (names and bytes, in
/// order, over a run with snapshots), each shader source is compiled once, and the
/// pass list has the body passes only with dynamic bodies.
#[test]
fn the_buffer_plan_is_what_the_solver_allocates() {
    use softsub::backend::gpu::buffers::BufferPlan;
    use softsub::backend::gpu::solver::{GpuSolver, Pass};
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    for name in ["fig502-viscous.scene", "fig503-wall.scene"] {
        let Some(ctx) = gpu() else {
            return;
        };
        let scene = softsub::scene::load_scene(&dir.join(name)).unwrap();
        let w = World::from_scene(scene, WorldOptions::default()).unwrap();
        let dynamic = w.has_dynamic_bodies();
        let plan = BufferPlan::of(&w);
        let before = ctx.allocations().len();
        let mut s = GpuSolver::new(ctx, w, SolverOptions::default()).unwrap();
        s.step_frame(1).unwrap();
        s.request_snapshot(1).unwrap();
        s.take_snapshots(true).unwrap();
        let made = s.context().allocations()[before..].to_vec();
        let planned: Vec<(String, u64)> = plan
            .buffers
            .iter()
            .map(|b| (b.name.clone(), b.size))
            .collect();
        assert_eq!(made, planned, "{name}");
        assert_eq!(
            made.iter().map(|m| m.1).sum::<u64>(),
            plan.total_bytes(),
            "{name}"
        );
        let modules = s.context().compiled_modules();
        let mut want = vec!["forces", "integrate"];
        if dynamic {
            want.push("bodies");
        }
        // The list's own kernels, its counting sort's among them.
        want.extend(["neighbours", "hash", "prefix_sum", "scatter"]);
        assert_eq!(modules, want, "{name}: one module per source");
        assert_eq!(
            s.passes(),
            Pass::list(dynamic, true, false).as_slice(),
            "{name}"
        );
        assert_eq!(s.passes().contains(&Pass::BodiesReduce), dynamic);
    }
    // Without forces nothing sorts: no list, so none of its kernels is compiled.
    let Some(ctx) = gpu() else {
        return;
    };
    let text = r#"<Scene Name="drop" FramesPerSecond="24">
  <Environment Width="20" Height="30" Depth="20"/>
  <Object Name="ball" Shape="Sphere" Radius="1" ParticleSize="0.5" InitialPosition="0 6 0"
          Mass="2"/>
</Scene>"#;
    let scene = parse_scene_str(text, Path::new("drop.scene")).unwrap();
    let w = World::from_scene(scene, WorldOptions::default()).unwrap();
    let s = GpuSolver::new(ctx, w, SolverOptions::default()).unwrap();
    assert_eq!(
        s.context().compiled_modules(),
        ["integrate", "bodies"],
        "a scene without forces: one module per source"
    );
    assert_eq!(s.passes(), Pass::list(true, false, false).as_slice());
}

/// A substep with dynamic bodies gives the same result, bit for bit, whether its
/// read-back of the bodies' sums overlaps the integration (two submissions) or not
/// (one): the jet pushing the box, 48 frames of 32 substeps through the Verlet list.
/// (GPU runs repeat bit for bit: `tests/integration/gpu_neighbours.rs::gpu_runs_repeat_bit_for_bit`;
/// a read of stale or missing sums would change the box.)
#[test]
fn overlapped_read_back_changes_nothing() {
    use softsub::backend::gpu::solver::GpuSolver;
    let run = |overlap: bool| {
        let ctx = gpu()?;
        let w = World::from_scene(
            jet_and_box(),
            WorldOptions {
                substeps: Some(32),
                ..Default::default()
            },
        )
        .unwrap();
        let mut s = GpuSolver::new(ctx, w, SolverOptions::default()).unwrap();
        assert!(s.runs_body_passes() && s.list_stats().unwrap().is_some());
        s.set_overlap(overlap);
        for f in 1..=48 {
            s.step_frame(f).unwrap();
        }
        Some(s.snapshot_now(48).unwrap())
    };
    let (Some(on), Some(off)) = (run(true), run(false)) else {
        return;
    };
    let b = off.bodies[0].linear_velocity;
    assert!(
        b[0] * 20.0 > 0.1 * 64.0 * 3.0,
        "the box barely moved: {b:?}"
    );
    let (x, y) = (on.bodies[0], off.bodies[0]);
    assert_eq!(
        (x.linear_velocity, x.centre_of_mass, x.angular_velocity),
        (y.linear_velocity, y.centre_of_mass, y.angular_velocity),
        "the box, overlapped against not"
    );
    assert!(
        on.positions == off.positions && on.velocities == off.velocities,
        "the particles, overlapped against not"
    );
}

/// The bodies' kernel run alone (`invert` then `reduce`): the per-body
/// `(force, torque)` sums of `force` (by sorted place, whose particle ids are `id`),
/// for bodies with the given ranges and transforms; `offsets` by particle id.
fn body_sums_alone(
    ctx: &GpuContext,
    force: &[[f32; 3]],
    id: &[u32],
    offsets: &[[f32; 3]],
    ranges: &[BodyRange],
    transforms: &[BodyTransform],
) -> Result<Vec<[[f32; 3]; 2]>, softsub::backend::error::GpuError> {
    use bytemuck::cast_slice;
    use softsub::backend::gpu::buffers::ParticleSet;
    use softsub::backend::gpu::kernels::bodies::{BODY_SUM_BYTES, NOT_A_BODY};
    use softsub::backend::gpu::layout::{SimParams, to_vec4};
    let k = BodiesKernel::new(ctx)?;
    let n = id.len();
    let nb = ranges.len();
    let params = SimParams {
        n: n as u32,
        ..bytemuck::Zeroable::zeroed()
    };
    let pb = ctx.uniform("params", bytemuck::bytes_of(&params));
    let set = ParticleSet::new(ctx, "set", n);
    let zeros = vec![[0f32; 4]; n];
    // Entity 1 (a body) for the bodies' particles, 0 (a fluid) between them: only a
    // body's particles get their places (`invert`).
    let in_body = |i: u32| ranges.iter().any(|r| i >= r.first && i < r.first + r.count);
    let ent: Vec<u32> = id.iter().map(|&i| u32::from(in_body(i))).collect();
    set.write(ctx, &zeros, &zeros, &ent, id);
    let boe = ctx.storage_init("body of entity", cast_slice(&[NOT_A_BODY, 0]));
    let tb = ctx.storage_init("transforms", cast_slice(transforms));
    let ob = ctx.storage_init("offsets", cast_slice(&to_vec4(offsets)));
    let place_of = ctx.storage("place of", n as u64 * 4);
    let fb = ctx.storage_init("force", cast_slice(&to_vec4(force)));
    let rb = ctx.storage_init("ranges", cast_slice(ranges));
    let sb = ctx.storage("sums", nb as u64 * BODY_SUM_BYTES);
    let bg = k.bind(
        ctx,
        &set,
        &[
            ("P", &pb),
            ("body_of_entity", &boe),
            ("transforms", &tb),
            ("offsets", &ob),
            ("place_of", &place_of),
            ("force", &fb),
            ("ranges", &rb),
            ("sums", &sb),
        ],
    )?;
    ctx.submit_pass(|pass| k.record_reduce(ctx, pass, &bg, n as u32, nb as u32));
    let bytes = ctx.read_back(&sb, nb as u64 * BODY_SUM_BYTES)?;
    let v: &[[f32; 4]] = cast_slice(&bytes[..nb * 32]);
    Ok((0..nb)
        .map(|b| {
            let (f, t) = (v[2 * b], v[2 * b + 1]);
            [[f[0], f[1], f[2]], [t[0], t[1], t[2]]]
        })
        .collect())
}
