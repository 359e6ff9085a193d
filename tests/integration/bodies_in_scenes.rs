//! Rigid bodies inside whole scenes, through `World` and the CPU solver: rebounds,
//! collisions between bodies, static bodies, the fluid pushing a body, spin from an
//! off-centre hit, objects in `.sim` frames, and the fluid `<Mesh>` generator.

use crate::common;
use common::*;
use softsub::analysis::measures::Measures;
use softsub::backend::cpu::CpuSolver;
use softsub::backend::solver::{Solver, SolverOptions};
use softsub::geometry::mesh::{Mesh, load_obj, write_obj};
use softsub::model::forces::EntityKind;
use softsub::output::{OutputFormats, OutputLayout};
use softsub::run::{RunConfig, simulate};
use softsub::scene::{ObjectDesc, ObjectShape, SceneDesc, parse_scene_str};
use softsub::world::{World, WorldOptions};
use std::path::Path;

/// A dynamic object with restitution 1, no friction, mass 1, at `at`.
fn object(name: &str, shape: ObjectShape, at: [f64; 3]) -> ObjectDesc {
    ObjectDesc {
        name: name.into(),
        shape,
        particle_size: 0.5,
        uniform_scale: 1.0,
        initial_position: at,
        initial_rotation: [0.0; 3],
        initial_linear_velocity: [0.0; 3],
        initial_angular_velocity: [0.0; 3],
        normal_attenuation: 1.0,
        tangent_attenuation: 1.0,
        mass: 1.0,
        is_dynamic: true,
        colour: ObjectDesc::default_colour(),
    }
}

fn solver(scene: SceneDesc, substeps: u32) -> CpuSolver<f64> {
    let world = World::from_scene(
        scene,
        WorldOptions {
            substeps: Some(substeps),
            ..Default::default()
        },
    )
    .unwrap();
    CpuSolver::<f64>::new(world, SolverOptions::default())
}

fn len(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

#[test]
fn world_appends_object_particles_after_the_fluids() {
    let mut s = scene(
        [0.0; 3],
        vec![fluid("honey", lattice([0.0; 3], [3; 3], 1.0, 0.0, 1))],
    );
    let mut ball = object("ball", ObjectShape::Sphere { radius: 1.0 }, [5.0, 0.0, 0.0]);
    ball.mass = 6.0;
    let mut post = object(
        "post",
        ObjectShape::Box {
            width: 1.0,
            height: 2.0,
            depth: 1.0,
        },
        [9.0, 0.0, 0.0],
    );
    post.is_dynamic = false;
    s.objects = vec![ball, post];
    let fluid_positions = s.fluids[0].positions.clone();
    let w = World::from_scene(s, WorldOptions::default()).unwrap();
    assert_eq!(w.positions[..27], fluid_positions[..]);
    assert_eq!(w.entities.len(), 3);
    assert_eq!(w.fluid_count, 1);
    let (b, p) = (&w.entities[1], &w.entities[2]);
    assert_eq!((b.kind, p.kind), (EntityKind::Object, EntityKind::Object));
    assert_eq!(b.first, 27);
    assert_eq!(p.first, b.first + b.count);
    assert_eq!(w.particle_count(), (p.first + p.count) as usize);
    assert!((b.particle_mass * b.count as f64 - 6.0).abs() < 1e-12);
    // The box 1 × 2 × 1 at ParticleSize 0.5: 2 × 4 × 2 voxels.
    assert_eq!(p.count, 16);
    assert!(w.has_dynamic_bodies());
    assert!(w.contact_distance() >= 0.5);
    assert!(w.grid.cell_size() as f64 >= w.contact_distance());
    for k in 0..b.count as usize {
        let q = w.positions[27 + k];
        assert!(len([q[0] - 5.0, q[1], q[2]]) < 1.0);
    }
}

#[test]
fn only_static_objects_means_no_dynamic_bodies() {
    let mut s = scene([0.0; 3], vec![]);
    let mut post = object("post", ObjectShape::Sphere { radius: 1.0 }, [0.0; 3]);
    post.is_dynamic = false;
    s.objects = vec![post];
    let w = World::from_scene(s, WorldOptions::default()).unwrap();
    assert!(!w.has_dynamic_bodies());
    assert_eq!(w.contact_distance(), 0.0);
}

/// A sphere dropped on the floor of a container rebounds to about `e²` of its drop
/// height, `e` = object NormalAttenuation × environment NormalAttenuation.
#[test]
fn dropped_sphere_rebounds_to_e_squared() {
    let text = r#"<Scene Name="drop" FramesPerSecond="24">
  <Environment Width="20" Height="30" Depth="20" NormalAttenuation="0.9" TangentAttenuation="1"/>
  <Object Name="ball" Shape="Sphere" Radius="1" ParticleSize="0.5" InitialPosition="0 6 0"
          NormalAttenuation="0.8" TangentAttenuation="1" Mass="2"/>
</Scene>"#;
    let scene = parse_scene_str(text, Path::new("drop.scene")).unwrap();
    let mut s = solver(scene, 200);
    let e: f64 = 0.8 * 0.9;
    let contact = -s.bodies()[0]
        .points
        .iter()
        .map(|p| p.y)
        .fold(f64::INFINITY, f64::min);
    let y0 = s.bodies()[0].position.y;
    let mut bounced = false;
    let mut apex = f64::NEG_INFINITY;
    for _ in 0..200 * 24 * 4 {
        s.substep().unwrap();
        let b = &s.bodies()[0];
        if !bounced && b.linear_velocity.y > 0.0 {
            bounced = true;
        }
        if bounced {
            apex = apex.max(b.position.y);
            if b.linear_velocity.y < 0.0 {
                break;
            }
        }
    }
    assert!(bounced, "never reached the floor");
    let ratio = (apex - contact) / (y0 - contact);
    assert!(
        (ratio - e * e).abs() < 0.03 * e * e + 0.005,
        "rebound ratio {ratio}, expected e² = {}",
        e * e
    );
    assert!(s.bodies()[0].angular_velocity.length() < 1e-9);
}

/// Two equal spheres, restitution 1: the moving one stops, the other takes its
/// velocity; momentum is conserved.
#[test]
fn equal_spheres_head_on_exchange_velocities() {
    let mut sc = scene([0.0; 3], vec![]);
    let mut a = object("a", ObjectShape::Sphere { radius: 1.0 }, [-3.0, 0.0, 0.0]);
    a.initial_linear_velocity = [2.0, 0.0, 0.0];
    let b = object("b", ObjectShape::Sphere { radius: 1.0 }, [3.0, 0.0, 0.0]);
    sc.objects = vec![a, b];
    let mut s = solver(sc, 50);
    let before = s.bodies()[0].linear_momentum() + s.bodies()[1].linear_momentum();
    for f in 1..=3 * 24 {
        s.step_frame(f).unwrap();
    }
    let (a, b) = (&s.bodies()[0], &s.bodies()[1]);
    let after = a.linear_momentum() + b.linear_momentum();
    assert!((after - before).length() < 1e-9, "{before} -> {after}");
    assert!(
        a.linear_velocity.length() < 0.02,
        "a: {}",
        a.linear_velocity
    );
    assert!(
        (b.linear_velocity.x - 2.0).abs() < 0.02,
        "b: {}",
        b.linear_velocity
    );
    assert!(b.linear_velocity.y.abs() + b.linear_velocity.z.abs() < 1e-9);
    assert!(
        a.position.x < b.position.x - 1.9,
        "they passed through each other"
    );
}

/// A static object under falling fluid never moves, and it holds the fluid up.
#[test]
fn static_object_never_moves_under_falling_fluid() {
    let text = r#"<Scene Name="pour">
  <Environment Width="16" Height="20" Depth="16" NormalAttenuation="0.5" TangentAttenuation="0.9"/>
  <Fluid Name="mud" InteractionDistance="1.6" Amplitude="2" FiniteDistance="1"
         MinimumForce="-2" MaximumForce="20" Viscosity="0.5">
    <Box Min="-1.5 6 -1.5" Max="1.5 9 1.5" Spacing="1"/>
  </Fluid>
  <Interactions>
    <FluidObject Function="Linear" Distance="1.5" Intercept="60" Slope="-40" MinimumForce="0" MaximumForce="60"/>
  </Interactions>
  <Object Name="slab" Shape="Box" Width="8" Height="1" Depth="8" ParticleSize="0.5"
          InitialPosition="0 3 0" IsDynamic="false"/>
</Scene>"#;
    let scene = parse_scene_str(text, Path::new("pour.scene")).unwrap();
    let mut s = solver(scene, 16);
    let start = s.snapshot_now(0).unwrap();
    let w = s.world().clone();
    let slab = &w.entities[1];
    let r = slab.first as usize..(slab.first + slab.count) as usize;
    for f in 1..=48 {
        s.step_frame(f).unwrap();
    }
    let end = s.snapshot_now(48).unwrap();
    assert_eq!(end.bodies, start.bodies, "the static body moved");
    assert_eq!(end.positions[r.clone()], start.positions[r.clone()]);
    assert!(end.velocities[r].iter().all(|v| *v == [0.0; 3]));
    // The fluid rests on the slab (top at y = 3.5), not on the floor.
    let fluid = &w.entities[0];
    let ys: Vec<f64> = end.positions[..fluid.count as usize]
        .iter()
        .map(|p| p[1])
        .collect();
    let mean = ys.iter().sum::<f64>() / ys.len() as f64;
    assert!(
        mean > 3.5,
        "mean fluid height {mean}: it went through the slab"
    );
}

/// A moving blob of fluid pushes a box: the box gains momentum along the fluid's
/// motion, and fluid + box momentum is conserved (no gravity, no walls).
#[test]
fn moving_fluid_pushes_a_dynamic_box() {
    let mut f = fluid("jet", lattice([-6.0, -1.5, -1.5], [4, 4, 4], 1.0, 0.0, 3));
    f.initial_speed = [3.0, 0.0, 0.0];
    let mut sc = scene([0.0; 3], vec![f]);
    let mut bx = object(
        "crate",
        ObjectShape::Box {
            width: 2.0,
            height: 2.0,
            depth: 2.0,
        },
        [0.0, 0.0, 0.0],
    );
    bx.mass = 20.0;
    sc.objects = vec![bx];
    let mut s = solver(sc, 32);
    let w = s.world().clone();
    let m0 = Measures::of(&w, &s.snapshot_now(0).unwrap()).momentum;
    assert!((m0[0] - 64.0 * 3.0).abs() < 1e-9);
    for f in 1..=48 {
        s.step_frame(f).unwrap();
    }
    let snap = s.snapshot_now(48).unwrap();
    let m1 = Measures::of(&w, &snap).momentum;
    let body = &s.bodies()[0];
    assert!(
        body.linear_velocity.x * 20.0 > 0.1 * m0[0],
        "the box barely moved: v = {}",
        body.linear_velocity
    );
    for k in 0..3 {
        assert!(
            (m1[k] - m0[k]).abs() < 1e-6 * m0[0],
            "momentum {m0:?} -> {m1:?}"
        );
    }
    // The snapshot's body state agrees with the solver's.
    assert_eq!(
        snap.bodies[0].linear_velocity,
        body.linear_velocity.to_array()
    );
}

/// A sphere hitting a box above its centre sets the box spinning (about -z for a hit
/// along +x above the centre) and conserves linear momentum.
#[test]
fn off_centre_hit_sets_a_body_spinning() {
    let mut sc = scene([0.0; 3], vec![]);
    let mut ball = object(
        "ball",
        ObjectShape::Sphere { radius: 0.75 },
        [-4.0, 0.8, 0.0],
    );
    ball.initial_linear_velocity = [3.0, 0.0, 0.0];
    ball.normal_attenuation = 0.5;
    let bx = object(
        "crate",
        ObjectShape::Box {
            width: 2.0,
            height: 2.0,
            depth: 2.0,
        },
        [0.0, 0.0, 0.0],
    );
    sc.objects = vec![ball, bx];
    let mut s = solver(sc, 50);
    for f in 1..=48 {
        s.step_frame(f).unwrap();
    }
    let (ball, bx) = (&s.bodies()[0], &s.bodies()[1]);
    assert!(bx.linear_velocity.x > 0.3, "box: {}", bx.linear_velocity);
    assert!(
        bx.angular_velocity.z < -0.1,
        "box spin: {}",
        bx.angular_velocity
    );
    let p = ball.linear_momentum() + bx.linear_momentum();
    assert!(
        (p.x - 3.0).abs() < 1e-9 && p.y.abs() < 1e-9 && p.z.abs() < 1e-9,
        "{p}"
    );
}

/// Recorded `.sim` frames carry every object with a unit quaternion, its origin
/// (which falls under gravity) and the Geo mesh written before frame 0.
#[test]
fn sim_frames_contain_objects_with_unit_quaternions() {
    let dir = tempfile::tempdir().unwrap();
    let text = r#"<Scene Name="spin" FramesPerSecond="24">
  <Environment Width="20" Height="30" Depth="20"/>
  <Object Name="top" Shape="Cone" Radius="1" Height="2" ParticleSize="0.5"
          InitialPosition="0 10 0" InitialRotation="30 0 10" InitialAngularVelocity="1 2 3"/>
  <Object Name="post" Shape="Box" Width="1" Height="4" Depth="1" ParticleSize="0.5"
          InitialPosition="5 2 0" IsDynamic="false"/>
</Scene>"#;
    let scene_path = dir.path().join("spin.scene");
    let scene = parse_scene_str(text, &scene_path).unwrap();
    let world = World::from_scene(scene, WorldOptions::default()).unwrap();
    let mut s = CpuSolver::<f32>::new(world, SolverOptions::default());
    let layout =
        OutputLayout::new(&scene_path, "spin", 24.0, None, OutputFormats::default()).unwrap();
    layout.prepare().unwrap();
    let sim_dir = layout.sim_dir().to_path_buf();
    simulate(
        &mut s,
        RunConfig {
            frames: 6,
            layout: Some(layout),
            check_every: 0,
        },
        |_| {},
    )
    .unwrap();
    let mut heights = Vec::new();
    for frame in 0..=6u32 {
        let text = std::fs::read_to_string(sim_dir.join(format!("spin.{frame:04}.sim"))).unwrap();
        let objects: Vec<&str> = text
            .lines()
            .filter(|l| l.trim_start().starts_with("<Object "))
            .collect();
        assert_eq!(objects.len(), 2, "{text}");
        for (line, name) in objects.iter().zip(["top", "post"]) {
            assert_eq!(attr(line, "Name"), name);
            assert_eq!(attr(line, "Filename"), format!("spinGeo/{name}.obj"));
            let q = numbers(&attr(line, "Rotation"));
            assert_eq!(q.len(), 4);
            let n = (q.iter().map(|x| x * x).sum::<f64>()).sqrt();
            assert!((n - 1.0).abs() < 1e-6, "|q| = {n} in {line}");
            let p = numbers(&attr(line, "Position"));
            if name == "top" {
                heights.push(p[1]);
            } else {
                assert_eq!(p, vec![5.0, 2.0, 0.0]);
                assert_eq!(q, vec![0.0, 0.0, 0.0, 1.0]);
            }
        }
    }
    // Frame 0 reports InitialPosition; the origin then falls.
    assert!((heights[0] - 10.0).abs() < 1e-5, "{heights:?}");
    assert!(heights[6] < heights[0] - 0.1, "{heights:?}");
    // The meshes are in <SceneName>Geo inside the Sim folder: `Filename` is relative
    // to the .sim file's folder.
    for name in ["top", "post"] {
        let m = load_obj(&sim_dir.join(format!("spinGeo/{name}.obj"))).unwrap();
        assert!(!m.triangles.is_empty());
    }
}

fn attr(line: &str, name: &str) -> String {
    let key = format!(" {name}=\"");
    let start = line.find(&key).unwrap() + key.len();
    let end = start + line[start..].find('"').unwrap();
    line[start..end].to_string()
}

fn numbers(s: &str) -> Vec<f64> {
    s.split_whitespace().map(|x| x.parse().unwrap()).collect()
}

/// The fluid `<Mesh>` generator fills an OBJ cube: a 2 × 2 × 2 cube at Spacing 0.5 is
/// 4 × 4 × 4 voxel centres.
#[test]
fn fluid_mesh_generator_fills_a_cube() {
    let dir = tempfile::tempdir().unwrap();
    let cube = Mesh::box_(2.0, 2.0, 2.0).map_vertices(|v| [v[0], v[1] + 5.0, v[2]]);
    let mut bytes = Vec::new();
    write_obj(&cube, &mut bytes).unwrap();
    std::fs::create_dir_all(dir.path().join("geo")).unwrap();
    std::fs::write(dir.path().join("geo/cube.obj"), bytes).unwrap();
    let text = r#"<Scene Name="cube">
  <Fluid Name="jelly">
    <Mesh Filename="geo/cube.obj" Spacing="0.5"/>
  </Fluid>
</Scene>"#;
    let scene = parse_scene_str(text, &dir.path().join("cube.scene")).unwrap();
    let pts = &scene.fluids[0].positions;
    assert_eq!(pts.len(), 64);
    for p in pts {
        assert!(
            p[0].abs() < 1.0 && (p[1] - 5.0).abs() < 1.0 && p[2].abs() < 1.0,
            "{p:?}"
        );
    }
    // x fastest, then y, then z.
    assert!(pts[1][0] > pts[0][0] && pts[1][1] == pts[0][1]);
    assert!(pts[4][1] > pts[0][1] && pts[16][2] > pts[0][2]);
    // A bad mesh is an error at the element's line.
    let bad = text.replace("geo/cube.obj", "geo/missing.obj");
    let e = parse_scene_str(&bad, &dir.path().join("cube.scene"))
        .unwrap_err()
        .to_string();
    assert!(e.contains(":3:") && e.contains("missing.obj"), "{e}");
}

/// The body passes agree across precisions and pair modes: a fluid pushing a box gives
/// the same box velocity in f32 pair-once as in f64 gather, within f32 noise.
#[test]
fn body_passes_agree_across_precision_and_pair_mode() {
    use softsub::backend::factory::create_solver;
    use softsub::backend::solver::{PairMode, Precision};
    let mut f = fluid("jet", lattice([-6.0, -1.5, -1.5], [4, 4, 4], 1.0, 0.0, 3));
    f.initial_speed = [3.0, 0.0, 0.0];
    let mut sc = scene([0.0, -1.0, 0.0], vec![f]);
    sc.objects = vec![object(
        "crate",
        ObjectShape::Box {
            width: 2.0,
            height: 2.0,
            depth: 2.0,
        },
        [0.0; 3],
    )];
    let mut v = Vec::new();
    for (precision, pair_mode) in [
        (Precision::F64, PairMode::Gather),
        (Precision::F32, PairMode::PairOnce),
    ] {
        let world = World::from_scene(sc.clone(), WorldOptions::default()).unwrap();
        let opts = SolverOptions {
            backend: softsub::backend::solver::Backend::Cpu,
            precision,
            pair_mode,
            ..Default::default()
        };
        let mut s = create_solver(world, opts).unwrap();
        for f in 1..=24 {
            s.step_frame(f).unwrap();
        }
        v.push(s.snapshot_now(24).unwrap().bodies[0].linear_velocity);
    }
    assert!(v[0][0] > 0.5, "{v:?}");
    for k in 0..3 {
        assert!((v[0][k] - v[1][k]).abs() < 0.02 * v[0][0], "{v:?}");
    }
}

/// The GPU backend's contact search (`RigidPass::body_grid` + `collide_bodies_in`,
/// a small grid over the body particles alone) answers the same contacts as the CPU
/// solver's (`collide_bodies` over the sort of every particle): two overlapping
/// spheres closing in, a static box touching one of them, fluid particles around.
#[test]
fn body_grid_contacts_match_the_solver_grid() {
    let mut sc = scene(
        [0.0; 3],
        vec![fluid(
            "mist",
            lattice([-3.0, 2.0, -1.0], [6, 2, 2], 1.0, 0.1, 5),
        )],
    );
    let mut a = object("a", ObjectShape::Sphere { radius: 1.0 }, [-0.9, 0.0, 0.0]);
    a.initial_linear_velocity = [1.0, 0.3, 0.0];
    let mut b = object("b", ObjectShape::Sphere { radius: 1.0 }, [0.9, 0.2, 0.1]);
    b.initial_linear_velocity = [-1.0, 0.0, 0.2];
    b.initial_angular_velocity = [0.0, 0.5, 0.0];
    let mut post = object(
        "post",
        ObjectShape::Box {
            width: 1.0,
            height: 3.0,
            depth: 1.0,
        },
        [2.3, 0.0, 0.0],
    );
    post.is_dynamic = false;
    sc.objects = vec![a, b, post];
    let w = World::from_scene(sc, WorldOptions::default()).unwrap();
    let g = w.grid;
    let n = w.particle_count();
    let pos: Vec<[f32; 3]> = w
        .positions
        .iter()
        .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
        .collect();
    let mut keys = Vec::new();
    softsub::model::grid::compute_keys(&g, &pos, &mut keys);
    let mut starts = Vec::new();
    softsub::model::grid::count_buckets(&g, &keys, &mut starts);
    softsub::model::grid::exclusive_prefix_sum(&mut starts);
    let (mut cursor, mut order) = (Vec::new(), Vec::new());
    softsub::model::grid::scatter_order(&keys, &starts, &mut cursor, &mut order);
    starts.push(n as u32);
    let spos: Vec<[f32; 3]> = order.iter().map(|&o| pos[o as usize]).collect();
    let sent: Vec<u32> = order.iter().map(|&o| w.entity_of[o as usize]).collect();
    let mut cpu = softsub::backend::rigid_pass::RigidPass::new(&w);
    let mut gpu = cpu.clone();
    let grid = gpu.body_grid();
    let pairs_cpu = cpu.collide_bodies(&starts, &spos, &order, &sent);
    let pairs_gpu = gpu.collide_bodies_in(&grid);
    assert_eq!(pairs_cpu, 2, "a–b and b–post touch");
    assert_eq!(pairs_gpu, pairs_cpu);
    for (c, g) in cpu.states().iter().zip(gpu.states()) {
        for k in 0..3 {
            assert!((c.centre_of_mass[k] - g.centre_of_mass[k]).abs() < 1e-9);
            assert!((c.linear_velocity[k] - g.linear_velocity[k]).abs() < 1e-9);
            assert!((c.angular_velocity[k] - g.angular_velocity[k]).abs() < 1e-9);
        }
    }
    assert!(cpu.states()[0].linear_velocity[0] < 1.0, "no impulse on a");
}

/// A frame record built by consuming a snapshot (the run loop's way, freeing the
/// snapshot block by block) equals the one built from a borrowed snapshot: four fluids
/// and two objects (fig501), after a frame of motion.
#[test]
fn frame_from_an_owned_snapshot_equals_the_borrowed_one() {
    use softsub::output::FrameRecord;
    let scene = softsub::scene::load_scene(Path::new("scenes/fig501-interactions.scene")).unwrap();
    let world = World::from_scene(scene, WorldOptions::default()).unwrap();
    let mut solver = CpuSolver::<f32>::new(world, SolverOptions::default());
    solver.step_frame(1).unwrap();
    let s = solver.snapshot_now(1).unwrap();
    let borrowed = FrameRecord::from_snapshot(&s, solver.world());
    let owned = FrameRecord::from_snapshot_owned(s, solver.world());
    assert_eq!(owned.fluids.len(), 4);
    assert_eq!(owned.objects.len(), 2);
    assert_eq!(owned, borrowed);
}
