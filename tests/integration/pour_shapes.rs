//! Emitters on surfaces and in motion (issue 26, item 1): births on an OBJ mesh's
//! surface and on a moving `<Object>`'s, following the body; velocity inherited from
//! the body (exact); speed-driven flow (count = distance × `RatePerDistance` ± 1);
//! keyed rate and on/off (count = the keyed integral ± 1); the same particles from the
//! same seed; and the scene errors (file, line, column) for bad surfaces, names and keys.

use glam::{DQuat, DVec3};
use softsub::backend::cpu::CpuSolver;
use softsub::backend::solver::{Snapshot, Solver, SolverOptions};
use softsub::geometry::mesh::Mesh;
use softsub::model::emit::{self, Birth, Emitters, Pose};
use softsub::scene::parse_scene_str;
use softsub::world::{World, WorldOptions};
use std::path::Path;

fn parse(text: &str, path: &Path) -> softsub::scene::SceneDesc {
    parse_scene_str(text, path).unwrap()
}

fn solver(text: &str) -> CpuSolver<f32> {
    let world = World::from_scene(parse(text, Path::new("t.scene")), WorldOptions::default());
    CpuSolver::<f32>::new(world.unwrap(), SolverOptions::default())
}

fn snap(s: &mut CpuSolver<f32>, frame: u32) -> Snapshot {
    s.snapshot_now(frame).unwrap()
}

/// The fluid's (entity 0's) live particles of a snapshot: positions and velocities.
fn fluid_of(sn: &Snapshot) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let ent = sn
        .live
        .as_ref()
        .map(|l| l.entities.clone())
        .unwrap_or_default();
    let keep = |k: &usize| ent.get(*k) == Some(&0);
    let pos = (0..sn.positions.len())
        .filter(keep)
        .map(|k| sn.positions[k]);
    let vel = (0..sn.positions.len())
        .filter(keep)
        .map(|k| sn.velocities[k]);
    (pos.collect(), vel.collect())
}

/// A unit cube's OBJ (edges 1, centred on the origin, outward winding).
const CUBE: &str = "v -0.5 -0.5 -0.5\nv 0.5 -0.5 -0.5\nv 0.5 0.5 -0.5\nv -0.5 0.5 -0.5\n\
v -0.5 -0.5 0.5\nv 0.5 -0.5 0.5\nv 0.5 0.5 0.5\nv -0.5 0.5 0.5\n\
f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n";

#[test]
fn a_mesh_emitter_births_on_the_placed_surface_along_its_normals() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("cube.obj"), CUBE).unwrap();
    let scene_path = dir.path().join("m.scene");
    let scene = parse(
        r#"<Scene><Fluid Name="f">
  <Emitter Shape="Mesh" Filename="cube.obj" Scale="2" Rotation="0 0 30" Position="3 1 -2"
           Offset="0" Speed="2" Rate="400" MinimumDistance="0.05" Seed="8"/>
</Fluid></Scene>"#,
        &scene_path,
    );
    let mut e = Emitters::of(&scene);
    let mut out: Vec<Birth> = Vec::new();
    e.emit(
        0.5,
        &[] as &[[f32; 3]],
        &mut [0],
        &[None],
        u64::MAX,
        &mut out,
    );
    assert!(out.len() >= 195, "{} births of 200", out.len());
    let q = DQuat::from_rotation_z(30f64.to_radians());
    let mut faces = [0usize; 6];
    for b in &out {
        // Back to the cube's own frame: on its surface, max |coordinate| = 1/2.
        let local =
            q.inverse() * (DVec3::from_array(b.position) - DVec3::new(3.0, 1.0, -2.0)) / 2.0;
        let l = local.to_array();
        let (axis, m) = (0..3)
            .map(|k| (k, l[k].abs()))
            .fold((0, 0.0), |a, c| if c.1 > a.1 { c } else { a });
        assert!(
            (m - 0.5).abs() < 1e-9,
            "birth {l:?} (cube frame) is off the surface"
        );
        // The velocity: Speed along the face's outward normal (no Spread).
        let v = q.inverse() * DVec3::from_array(b.velocity);
        let mut n = [0.0; 3];
        n[axis] = l[axis].signum();
        assert!(
            (v - DVec3::from_array(n) * 2.0).length() < 1e-9,
            "velocity {v:?} at {l:?} is not 2 × the normal {n:?}"
        );
        faces[axis * 2 + (l[axis] > 0.0) as usize] += 1;
    }
    // Uniform by area: each face gets about a sixth.
    assert!(faces.iter().all(|&n| n > 15), "faces {faces:?}");
}

/// A body-space box surface (edges 2, 1, 4), posed twice: every birth lies on the box
/// where the body is at that substep, and inherits exactly `f (v + ω × r)`.
#[test]
fn an_object_emitter_follows_its_body_and_inherits_its_velocity_exactly() {
    let scene = parse(
        r#"<Scene><Fluid Name="f" MaxParticles="100000">
  <Emitter Shape="Object" Object="b" Offset="0" Speed="0" Rate="200" InheritVelocity="0.75"
           MinimumDistance="0.01" Seed="2"/>
</Fluid>
<Object Name="b" Shape="Box" Width="2" Height="1" Depth="4"/></Scene>"#,
        Path::new("t.scene"),
    );
    let mut e = Emitters::of(&scene);
    let mesh = Mesh::box_(2.0, 1.0, 4.0);
    let pose_a = Pose {
        position: DVec3::new(1.0, 2.0, 3.0),
        orientation: DQuat::IDENTITY,
        linear_velocity: DVec3::new(0.5, 0.0, -1.0),
        angular_velocity: DVec3::new(0.0, 2.0, 0.0),
    };
    // The object's origin is its centre of mass here (offset 0).
    e.attach_body(0, &mesh, 1.0, [0.0; 3], pose_a);
    let pose_b = Pose {
        position: DVec3::new(-4.0, 7.0, 0.5),
        orientation: DQuat::from_axis_angle(DVec3::new(1.0, 1.0, 0.0).normalize(), 0.9),
        linear_velocity: DVec3::new(-3.0, 1.0, 0.0),
        angular_velocity: DVec3::new(1.0, -0.5, 2.5),
    };
    let mut births = 0;
    for (t, pose) in [(0.25, pose_a), (0.5, pose_b)] {
        e.track(t, &[pose]);
        let mut out = Vec::new();
        e.emit(
            t,
            &[] as &[[f32; 3]],
            &mut [0],
            &[Some(100000)],
            u64::MAX,
            &mut out,
        );
        assert_eq!(out.len(), 50, "200 a second for 0.25 s");
        births += out.len();
        for b in &out {
            let x = DVec3::from_array(b.position);
            let l = (pose.orientation.inverse() * (x - pose.position)).to_array();
            let h = [1.0, 0.5, 2.0];
            let on = (0..3).any(|k| (l[k].abs() - h[k]).abs() < 1e-9)
                && (0..3).all(|k| l[k].abs() <= h[k] + 1e-9);
            assert!(
                on,
                "birth at {l:?} (body frame) is off the box at this pose"
            );
            let v = 0.75 * (pose.linear_velocity + pose.angular_velocity.cross(x - pose.position));
            assert!(
                (DVec3::from_array(b.velocity) - v).length() <= 1e-12 * v.length().max(1.0),
                "velocity {:?}, expected 0.75 (v + ω × r) = {v:?}",
                b.velocity
            );
        }
    }
    assert_eq!(births, 100);
}

#[test]
fn speed_driven_flow_counts_distance_times_density() {
    let scene = parse(
        r#"<Scene><Fluid Name="f" MaxParticles="100000">
  <Emitter Shape="Object" Object="b" RatePerDistance="7.5" Speed="1" MinimumDistance="0.001"/>
</Fluid>
<Object Name="b" Shape="Sphere" Radius="2"/></Scene>"#,
        Path::new("t.scene"),
    );
    let mut e = Emitters::of(&scene);
    let at = |x: f64, y: f64| Pose {
        position: DVec3::new(x, y, 0.0),
        orientation: DQuat::IDENTITY,
        linear_velocity: DVec3::ZERO,
        angular_velocity: DVec3::ZERO,
    };
    e.attach_body(0, &Mesh::sphere(2.0, 16), 1.0, [0.0; 3], at(0.0, 0.0));
    let mut total = 0;
    let mut moved = 0.0f64;
    // A path of straight pieces (and a stop): 3-4-5 steps and back.
    let path: [(f64, f64); 5] = [(3.0, 4.0), (3.0, 4.0), (0.0, 0.0), (0.0, 1.5), (10.0, 1.5)];
    let mut last = (0.0f64, 0.0f64);
    for (k, &(x, y)) in path.iter().enumerate() {
        moved += (x - last.0).hypot(y - last.1);
        last = (x, y);
        let t = 0.1 * (k + 1) as f64;
        e.track(t, &[at(x, y)]);
        let mut out = Vec::new();
        e.emit(
            t,
            &[] as &[[f32; 3]],
            &mut [total],
            &[Some(100000)],
            u64::MAX,
            &mut out,
        );
        total += out.len() as u32;
        let expected = (7.5 * moved).floor() as u32;
        assert!(
            total.abs_diff(expected) <= 1,
            "after {moved} of path: {total} births, expected {expected} ± 1"
        );
    }
    assert_eq!(moved, 21.5);
    assert_eq!(e.list[0].distance, 21.5);
}

/// The keyed rate: 0 → 100 over the first second, 100 from then on, off from 2 s to
/// 2.5 s, ending at 3.5 s.
const KEYED: &str = r#"<Scene Name="k" FramesPerSecond="24" Substeps="8">
  <Environment Width="4000" Height="400" Depth="400" Gravity="0 0 0"/>
  <Fluid Name="f">
    <Emitter Shape="Disc" Position="0 200 0" Radius="0.5" Direction="1 0 0" Speed="200"
             Seed="5" End="3.5">
      <Key Time="0" Rate="0"/>
      <Key Time="1" Rate="100"/>
      <Key Time="2" Active="false"/>
      <Key Time="2.5" Active="true"/>
    </Emitter>
  </Fluid>
</Scene>"#;

fn keyed_integral(t: f64) -> f64 {
    let t = t.min(3.5);
    if t <= 1.0 {
        50.0 * t * t
    } else if t <= 2.0 {
        50.0 + 100.0 * (t - 1.0)
    } else if t <= 2.5 {
        150.0
    } else {
        150.0 + 100.0 * (t - 2.5)
    }
}

#[test]
fn a_keyed_rate_and_on_off_keys_give_the_keyed_integral() {
    let desc = &parse(KEYED, Path::new("k.scene")).fluids[0].pour.emitters[0];
    for k in 0..=400 {
        let t = k as f64 * 0.01;
        let (got, want) = (emit::emitted(desc, t), keyed_integral(t));
        assert!(
            (got - want).abs() < 1e-9,
            "t {t}: integral {got}, expected {want}"
        );
    }
    let mut s = solver(KEYED);
    for frame in 1..=96u32 {
        s.step_frame(frame).unwrap();
        let n = snap(&mut s, frame).positions.len();
        let t = frame as f64 / 24.0;
        let expected = keyed_integral(t).floor() as usize;
        assert!(
            n.abs_diff(expected) <= 1,
            "frame {frame} (t {t:.3}): {n} particles, expected {expected} ± 1"
        );
    }
}

/// A dynamic sphere gliding at 4 length/s (no gravity, no forces reach it) emits by the
/// distance it moves; births inherit its whole velocity and have no speed of their
/// own, so each stays where it was born relative to the body: on its surface, `Offset`
/// out, however far the body has gone.
const GLIDING: &str = r#"<Scene Name="g" FramesPerSecond="24" Substeps="8">
  <Environment Width="400" Height="400" Depth="400" Gravity="0 0 0"/>
  <Interactions><FluidObject Distance="0.2"/></Interactions>
  <Fluid Name="f" InteractionDistance="0.2" FiniteDistance="0.1" MaxParticles="5000">
    <Emitter Shape="Object" Object="ball" RatePerDistance="6" Speed="0" InheritVelocity="1"
             Offset="0.5" MinimumDistance="0.3" Seed="3"/>
  </Fluid>
  <Object Name="ball" Shape="Sphere" Radius="2" ParticleSize="0.5"
          InitialPosition="-100 200 0" InitialLinearVelocity="4 0 0"/>
</Scene>"#;

#[test]
fn a_moving_objects_emitter_follows_it_and_pours_by_distance() {
    let run = || {
        let mut s = solver(GLIDING);
        for frame in 1..=24u32 {
            s.step_frame(frame).unwrap();
        }
        let centre = s.bodies()[0].position.to_array();
        (snap(&mut s, 24), centre)
    };
    let (sn, c) = run();
    assert!((c[0] - (-96.0)).abs() < 1e-3, "the ball glided to {c:?}");
    let (pos, _) = fluid_of(&sn);
    // 4 length/s for 1 s at 6 a unit: 24 (the last substep's move is counted at the next).
    assert!(
        pos.len().abs_diff(24) <= 1,
        "{} births, expected 24 ± 1",
        pos.len()
    );
    // On the 32-segment sphere's surface (radius 2, faces up to 0.5 % inside) + 0.5.
    for p in &pos {
        let r = ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt();
        assert!(
            r > 2.5 - 0.02 && r < 2.5 + 5e-3,
            "a birth {r} from the centre, not 2.5"
        );
    }
    // The same scene and seed: the same particles.
    assert_eq!(run().0, sn);
}

#[test]
fn surface_and_key_errors_name_the_place_the_value_and_the_rule() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("cube.obj"), CUBE).unwrap();
    std::fs::write(dir.path().join("points.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\n").unwrap();
    // Three triangles on one edge.
    std::fs::write(
        dir.path().join("fin.obj"),
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 -1 0\nv 0 0 1\nf 1 2 3\nf 2 1 4\nf 1 2 5\n",
    )
    .unwrap();
    let path = dir.path().join("s.scene");
    let err = |emitter: &str, fluid: &str| {
        let text = format!(
            "<Scene>\n<Fluid Name=\"f\" {fluid}>\n{emitter}\n</Fluid>\n<Object Name=\"o\" Shape=\"Sphere\" Radius=\"1\"/>\n</Scene>"
        );
        parse_scene_str(&text, &path).unwrap_err().to_string()
    };
    let at = format!("{}:3:", path.display());
    let e = err(
        r#"<Emitter Shape="Mesh" Filename="nothere.obj" Rate="1"/>"#,
        "",
    );
    assert!(
        e.starts_with(&at) && e.contains("nothere.obj") && e.contains("Filename"),
        "{e}"
    );
    let e = err(
        r#"<Emitter Shape="Mesh" Filename="points.obj" Rate="1"/>"#,
        "",
    );
    assert!(e.starts_with(&at) && e.contains("no triangles"), "{e}");
    let e = err(r#"<Emitter Shape="Mesh" Filename="fin.obj" Rate="1"/>"#, "");
    assert!(e.starts_with(&at) && e.contains("non-manifold"), "{e}");
    let e = err(r#"<Emitter Shape="Mesh" Rate="1"/>"#, "");
    assert!(
        e.contains("Filename") && e.contains("missing required"),
        "{e}"
    );
    let e = err(
        r#"<Emitter Shape="Point" Filename="cube.obj" Rate="1"/>"#,
        "",
    );
    assert!(
        e.contains("Filename") && e.contains("only with Shape Mesh"),
        "{e}"
    );
    let e = err(r#"<Emitter Shape="Object" Object="nobody" Rate="1"/>"#, "");
    assert!(
        e.starts_with(&at) && e.contains("\"nobody\"") && e.contains("not a declared Object"),
        "{e}"
    );
    let e = err(r#"<Emitter Shape="Object" Object="f" Rate="1"/>"#, "");
    assert!(e.contains("`f` is a Fluid"), "{e}");
    let e = err(
        r#"<Emitter Shape="Object" Object="o" RatePerDistance="2"/>"#,
        "",
    );
    assert!(
        e.contains("RatePerDistance") && e.contains("MaxParticles"),
        "{e}"
    );
    let e = err(
        r#"<Emitter Shape="Object" Object="o" RatePerDistance="-2"/>"#,
        "MaxParticles=\"9\"",
    );
    assert!(
        e.starts_with(&at) && e.contains("\"-2\"") && e.contains(">= 0"),
        "{e}"
    );
    let e = err(r#"<Emitter Rate="1" InheritVelocity="1"/>"#, "");
    assert!(
        e.contains("InheritVelocity") && e.contains("only with Shape Object"),
        "{e}"
    );
    let e = err(r#"<Emitter Rate="1" Offset="1"/>"#, "");
    assert!(
        e.contains("Offset") && e.contains("only with Shape Mesh or Object"),
        "{e}"
    );
    let keyed = |keys: &str| err(&format!("<Emitter>\n{keys}\n</Emitter>"), "");
    let e = keyed("<Key Time=\"1\" Rate=\"5\"/>\n<Key Time=\"0.5\" Rate=\"2\"/>");
    assert!(
        e.contains(":5:")
            && e.contains("out of order")
            && e.contains("(1)")
            && e.contains("\"0.5\""),
        "{e}"
    );
    let e = keyed("<Key Time=\"1\" Rate=\"-5\"/>");
    assert!(
        e.contains(":4:") && e.contains("\"-5\"") && e.contains(">= 0"),
        "{e}"
    );
    let e = keyed("<Key Time=\"1\"/>");
    assert!(e.contains("Rate or Active"), "{e}");
    let e = err(
        "<Emitter Rate=\"3\">\n<Key Time=\"1\" Rate=\"5\"/>\n</Emitter>",
        "",
    );
    assert!(
        e.contains("Rate") && e.contains("a Key gives the rate"),
        "{e}"
    );
    // And the good ones load.
    for good in [
        r#"<Emitter Shape="Mesh" Filename="cube.obj" Rate="1"/>"#,
        r#"<Emitter Shape="Object" Object="o" Rate="1" InheritVelocity="0.5"/>"#,
    ] {
        let text = format!(
            "<Scene>\n<Fluid Name=\"f\">\n{good}\n</Fluid>\n<Object Name=\"o\" Shape=\"Sphere\" Radius=\"1\"/>\n</Scene>"
        );
        parse_scene_str(&text, &path).unwrap();
    }
}
