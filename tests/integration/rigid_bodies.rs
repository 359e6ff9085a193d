//! Rigid bodies, meshes and the ray-parity voxelizer: physics laws and fill accuracy.

use glam::{DMat3, DQuat, DVec3};
use softsub::bodies::body::*;
use softsub::bodies::contact::*;
use softsub::bodies::inertia::*;
use softsub::geometry::mesh::{Mesh, MeshError, load_obj, write_obj};
use softsub::geometry::voxelize::{VoxelError, VoxelGrid, voxelize, voxelize_file, voxelize_in};
use softsub::model::walls::Walls;
use softsub::scene::{ObjectDesc, ObjectShape};

fn pts(v: &[[f64; 3]]) -> Vec<DVec3> {
    v.iter().map(|p| DVec3::from_array(*p)).collect()
}

fn floor_walls(normal_attenuation: f64, tangent_attenuation: f64) -> Walls {
    Walls {
        min: [-100.0, 0.0, -100.0],
        max: [100.0, 1000.0, 100.0],
        normal_attenuation,
        tangent_attenuation,
    }
}

fn sphere_body(mass: f64, radius: f64, spacing: f64, at: DVec3) -> RigidBody {
    let vox = voxelize(&Mesh::sphere(radius, 32), spacing).unwrap();
    let mut b = RigidBody::new(mass, inertia_sphere(mass, radius), at).unwrap();
    let p = pts(&vox.points);
    let c = centroid(&p);
    b.points = p.iter().map(|q| *q - c).collect();
    b
}

/// Drops a ball from `y0` (centre) and returns the ratio of its rebound height to its
/// drop height, both measured from the centre height at contact.
fn rebound_ratio(e_body: f64, e_wall: f64) -> f64 {
    let mut b = sphere_body(1.0, 1.0, 0.25, DVec3::new(0.0, 6.0, 0.0));
    b.normal_attenuation = e_body;
    let walls = floor_walls(e_wall, 1.0);
    let contact_height = -b.points.iter().map(|p| p.y).fold(f64::INFINITY, f64::min);
    let g = DVec3::new(0.0, -9.81, 0.0);
    let dt = 2e-4;
    let mut bounced = false;
    let mut apex = f64::NEG_INFINITY;
    for _ in 0..40_000 {
        b.integrate(dt, g);
        let particles = b.world_points();
        let touched = collide_with_walls(&mut b, &particles, &walls);
        if touched.iter().any(|c| c.impulse.is_some()) {
            assert!(!bounced, "a second impulse before the apex");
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
    // The fall does not set it spinning (symmetric contact).
    assert!(b.angular_velocity.length() < 1e-9, "{}", b.angular_velocity);
    (apex - contact_height) / (6.0 - contact_height)
}

#[test]
fn dropped_sphere_rebounds_to_e_squared_of_its_height() {
    for (eb, ew) in [(0.8, 1.0), (0.5, 0.9), (1.0, 1.0)] {
        let e: f64 = eb * ew;
        let r = rebound_ratio(eb, ew);
        assert!(
            (r - e * e).abs() < 0.02 * e * e + 0.005,
            "e = {e}: rebound ratio {r}, expected {}",
            e * e
        );
    }
}

#[test]
fn head_on_elastic_collision_of_equal_masses_exchanges_velocities() {
    let mut a = RigidBody::new(2.0, inertia_sphere(2.0, 1.0), DVec3::new(-1.0, 0.0, 0.0)).unwrap();
    let mut b = RigidBody::new(2.0, inertia_sphere(2.0, 1.0), DVec3::new(1.0, 0.0, 0.0)).unwrap();
    a.linear_velocity = DVec3::new(3.0, 0.0, 0.0);
    b.linear_velocity = DVec3::new(-0.5, 0.0, 0.0);
    let p0 = a.linear_momentum() + b.linear_momentum();
    let ke0 = a.kinetic_energy() + b.kinetic_energy();
    let hit = collide_bodies(&mut a, &mut b, DVec3::ZERO, DVec3::X).expect("approaching");
    assert!(hit.normal > 0.0);
    assert!((a.linear_velocity - DVec3::new(-0.5, 0.0, 0.0)).length() < 1e-12);
    assert!((b.linear_velocity - DVec3::new(3.0, 0.0, 0.0)).length() < 1e-12);
    assert!((a.linear_momentum() + b.linear_momentum() - p0).length() < 1e-12);
    assert!((a.kinetic_energy() + b.kinetic_energy() - ke0).abs() < 1e-12);
    assert_eq!(a.angular_velocity, DVec3::ZERO);
    // Separating now: no second impulse.
    assert!(collide_bodies(&mut a, &mut b, DVec3::ZERO, DVec3::X).is_none());

    // Inelastic: the separation speed is e times the approach speed, e = e_a e_b.
    let mut a = RigidBody::new(1.0, inertia_sphere(1.0, 1.0), DVec3::new(-1.0, 0.0, 0.0)).unwrap();
    let mut b = RigidBody::new(3.0, inertia_sphere(3.0, 1.0), DVec3::new(1.0, 0.0, 0.0)).unwrap();
    a.linear_velocity = DVec3::new(2.0, 0.0, 0.0);
    a.normal_attenuation = 0.5;
    b.normal_attenuation = 0.8;
    collide_bodies(&mut a, &mut b, DVec3::ZERO, DVec3::X).unwrap();
    let sep = b.linear_velocity.x - a.linear_velocity.x;
    assert!((sep - 0.4 * 2.0).abs() < 1e-12, "{sep}");
}

#[test]
fn off_centre_hit_spins_conserves_angular_momentum_and_loses_energy() {
    for mu in [1.0, 0.5, 0.0] {
        let mut a =
            RigidBody::new(1.0, inertia_sphere(1.0, 0.5), DVec3::new(-0.7, 1.5, 0.1)).unwrap();
        let mut b = RigidBody::new(3.0, inertia_box(3.0, 0.4, 4.0, 0.6), DVec3::ZERO).unwrap();
        b.orientation = DQuat::from_euler(glam::EulerRot::XYZ, 0.1, 0.2, 0.3);
        a.linear_velocity = DVec3::new(4.0, -1.0, 0.5);
        a.angular_velocity = DVec3::new(0.0, 0.0, 2.0);
        b.linear_velocity = DVec3::new(0.0, 0.3, 0.0);
        a.normal_attenuation = 0.9;
        a.tangent_attenuation = mu;
        let contact = DVec3::new(-0.2, 1.5, 0.1);
        let n = DVec3::new(1.0, 0.1, 0.0).normalize();
        let o = DVec3::new(1.0, 2.0, 3.0); // any fixed point
        let l0 = a.angular_momentum_about(o) + b.angular_momentum_about(o);
        let p0 = a.linear_momentum() + b.linear_momentum();
        let ke0 = a.kinetic_energy() + b.kinetic_energy();
        let u0 = {
            let v = b.velocity_at(contact) - a.velocity_at(contact);
            v - v.dot(n) * n
        };
        let hit = collide_bodies(&mut a, &mut b, contact, n).expect("approaching");
        assert!(hit.normal > 0.0);
        let l1 = a.angular_momentum_about(o) + b.angular_momentum_about(o);
        let p1 = a.linear_momentum() + b.linear_momentum();
        let ke1 = a.kinetic_energy() + b.kinetic_energy();
        assert!(
            (l1 - l0).length() < 1e-9 * l0.length().max(1.0),
            "mu {mu}: {l0} -> {l1}"
        );
        assert!((p1 - p0).length() < 1e-12, "mu {mu}");
        assert!(ke1 <= ke0 + 1e-12, "mu {mu}: energy {ke0} -> {ke1}");
        assert!(
            b.angular_velocity.z < -0.1,
            "mu {mu}: not spinning: {}",
            b.angular_velocity
        );
        // The relative normal velocity now separates.
        let v = b.velocity_at(contact) - a.velocity_at(contact);
        assert!(v.dot(n) > 0.0);
        // Friction never reverses the tangential relative velocity.
        let u1 = v - v.dot(n) * n;
        assert!(
            u1.dot(u0) >= -1e-12,
            "mu {mu}: tangential velocity reversed"
        );
        if mu == 0.0 {
            assert!(u1.length() < 1e-9, "full friction leaves {u1}");
        }
    }
}

#[test]
fn impulse_changes_spin_by_r_cross_j() {
    let mut b = RigidBody::new(1.0, DMat3::IDENTITY, DVec3::ZERO).unwrap();
    // A push along +x above the centre spins it about -z (right-hand rule).
    b.apply_impulse(DVec3::X, DVec3::Y);
    assert!((b.angular_velocity - DVec3::new(0.0, 0.0, -1.0)).length() < 1e-12);
    assert!((b.linear_velocity - DVec3::X).length() < 1e-12);
}

fn object(name: &str, shape: ObjectShape, dynamic: bool) -> ObjectDesc {
    ObjectDesc {
        name: name.into(),
        shape,
        particle_size: 0.25,
        uniform_scale: 1.0,
        initial_position: [0.0, 2.0, 0.0],
        initial_rotation: [0.0, 0.0, 0.0],
        initial_linear_velocity: [1.0, 2.0, 3.0],
        initial_angular_velocity: [0.5, 0.0, 0.0],
        normal_attenuation: 1.0,
        tangent_attenuation: 1.0,
        mass: 5.0,
        is_dynamic: dynamic,
        colour: ObjectDesc::default_colour(),
    }
}

#[test]
fn static_object_never_moves() {
    let desc = object(
        "post",
        ObjectShape::Box {
            width: 1.0,
            height: 4.0,
            depth: 1.0,
        },
        false,
    );
    let (mut post, _) = body_from_object(&desc).unwrap();
    let (x0, q0) = (post.position, post.orientation);
    assert_eq!(post.inv_mass, 0.0);
    assert_eq!(post.world_inv_inertia(), DMat3::ZERO);
    assert_eq!(post.linear_velocity, DVec3::ZERO);
    let mut ball =
        RigidBody::new(1.0, inertia_sphere(1.0, 0.5), DVec3::new(-1.0, 3.5, 0.0)).unwrap();
    ball.linear_velocity = DVec3::new(2.0, 0.0, 0.0);
    // An off-centre hit on the post, from the side.
    let hit = collide_bodies(&mut ball, &mut post, DVec3::new(-0.5, 3.5, 0.0), DVec3::X).unwrap();
    assert!(hit.normal > 0.0);
    // An infinitely heavy partner: the ball rebounds with e = 1.
    assert!((ball.linear_velocity - DVec3::new(-2.0, 0.0, 0.0)).length() < 1e-12);
    let walls = floor_walls(1.0, 1.0);
    for _ in 0..200 {
        post.apply_force(DVec3::new(10.0, 0.0, 0.0), post.position + DVec3::Y);
        post.integrate(0.01, DVec3::new(0.0, -9.81, 0.0));
        // Even "past" a wall it is not pushed.
        let below: Vec<DVec3> = post
            .world_points()
            .iter()
            .map(|p| *p - 10.0 * DVec3::Y)
            .collect();
        assert!(collide_with_walls(&mut post, &below, &walls).is_empty());
        post.apply_impulse(DVec3::new(0.0, 5.0, 0.0), post.position + DVec3::X);
    }
    assert_eq!(post.position, x0);
    assert_eq!(post.orientation, q0);
    assert_eq!(post.linear_velocity, DVec3::ZERO);
    assert_eq!(post.angular_velocity, DVec3::ZERO);
}

fn rel_diag_error(a: DMat3, b: DMat3) -> f64 {
    let scale = b.x_axis.x.abs().max(b.y_axis.y.abs()).max(b.z_axis.z.abs());
    let mut worst: f64 = 0.0;
    for c in 0..3 {
        for r in 0..3 {
            let (x, y) = (a.col(c)[r], b.col(c)[r]);
            let err = if r == c {
                (x - y).abs() / y.abs()
            } else {
                (x - y).abs() / scale
            };
            worst = worst.max(err);
        }
    }
    worst
}

#[test]
fn inertia_formulas_match_fine_voxelizations() {
    let m = 7.0;
    let s = 0.05;
    let cases: Vec<(&str, Mesh, DMat3)> = vec![
        ("sphere", Mesh::sphere(1.0, 64), inertia_sphere(m, 1.0)),
        (
            "box",
            Mesh::box_(1.0, 2.0, 1.5),
            inertia_box(m, 1.0, 2.0, 1.5),
        ),
        (
            "cylinder",
            Mesh::cylinder(0.8, 2.0, 64),
            inertia_cylinder(m, 0.8, 2.0),
        ),
        ("cone", Mesh::cone(1.0, 2.0, 64), inertia_cone(m, 1.0, 2.0)),
    ];
    for (name, mesh, formula) in cases {
        let v = voxelize(&mesh, s).unwrap();
        let p = pts(&v.points);
        let i = inertia_of_points(m, &p);
        let err = rel_diag_error(i, formula);
        assert!(
            err < 0.04,
            "{name}: voxels {i} vs formula {formula} ({err})"
        );
        // The primitive meshes have their centre of mass at the origin.
        let c = centroid(&p);
        assert!(c.length() < s, "{name}: centroid {c}");
    }
    // The thesis's apex tensor is the shifted one: parallel axes, 3h/4 apart.
    let apex = inertia_cone_apex(m, 1.0, 2.0);
    let com = inertia_cone(m, 1.0, 2.0);
    let d = 0.75 * 2.0;
    assert!((apex.x_axis.x - com.x_axis.x - m * d * d).abs() < 1e-12);
    // ... and it does not describe rotation about the centre of mass.
    let v = voxelize(&Mesh::cone(1.0, 2.0, 64), s).unwrap();
    assert!(rel_diag_error(inertia_of_points(m, &pts(&v.points)), apex) > 0.5);
}

#[test]
fn world_inverse_inertia_is_the_rotated_inverse() {
    let mut b = RigidBody::new(2.0, inertia_box(2.0, 1.0, 2.0, 3.0), DVec3::ZERO).unwrap();
    b.orientation = DQuat::from_euler(glam::EulerRot::ZYX, 0.4, -0.7, 1.1);
    let prod = b.world_inv_inertia() * b.world_inertia();
    assert!(rel_diag_error(prod, DMat3::IDENTITY) < 1e-12);
}

#[test]
fn free_spin_about_a_principal_axis_turns_at_omega() {
    let mut b = RigidBody::new(1.0, inertia_box(1.0, 1.0, 2.0, 3.0), DVec3::ZERO).unwrap();
    b.angular_velocity = DVec3::new(0.0, 2.0, 0.0);
    b.linear_velocity = DVec3::new(1.0, 0.0, 0.0);
    let dt = 1e-4;
    for _ in 0..5000 {
        b.integrate(dt, DVec3::ZERO);
    }
    // 0.5 s at 2 rad/s = 1 rad about y.
    let (axis, angle) = b.orientation.to_axis_angle();
    assert!((angle - 1.0).abs() < 1e-3, "{angle}");
    assert!((axis - DVec3::Y).length() < 1e-6);
    assert!((b.position.x - 0.5).abs() < 1e-9);
    assert!((b.orientation.length() - 1.0).abs() < 1e-12);
}

#[test]
fn from_object_scales_rotates_and_places() {
    let mut desc = object(
        "crate",
        ObjectShape::Box {
            width: 1.0,
            height: 2.0,
            depth: 3.0,
        },
        true,
    );
    desc.uniform_scale = 2.0;
    desc.initial_rotation = [90.0, 0.0, 0.0];
    desc.initial_position = [1.0, 5.0, -1.0];
    let (b, vox) = body_from_object(&desc).unwrap();
    // Filled at ParticleSize / scale in object space, so 0.25 apart once scaled.
    assert_eq!(vox.grid.spacing, 0.125);
    assert_eq!(b.points.len(), 8 * 16 * 24);
    assert!((b.position - DVec3::new(1.0, 5.0, -1.0)).length() < 1e-9);
    assert!((b.origin() - b.position).length() < 1e-9);
    let expect = inertia_box(5.0, 2.0, 4.0, 6.0);
    assert!(rel_diag_error(b.inertia, expect) < 1e-12);
    // X by 90°: body y goes to world z.
    assert!((b.orientation * DVec3::Y - DVec3::Z).length() < 1e-12);
    // Scaled points span 2 x 4 x 6 (minus a voxel).
    let ymax = b.points.iter().map(|p| p.y).fold(f64::MIN, f64::max);
    assert!((ymax - (2.0 - 0.125)).abs() < 1e-9, "{ymax}");
    assert_eq!(b.linear_velocity, DVec3::new(1.0, 2.0, 3.0));

    // A cone: its mesh is centred on the centre of mass.
    let cone = object(
        "cone",
        ObjectShape::Cone {
            radius: 1.0,
            height: 2.0,
        },
        true,
    );
    let (b, _) = body_from_object(&cone).unwrap();
    assert!(
        (b.position - DVec3::new(0.0, 2.0, 0.0)).length() < 0.1,
        "{}",
        b.position
    );

    // Bad values are refused, naming the object.
    let mut bad = cone.clone();
    bad.mass = 0.0;
    let e = body_from_object(&bad).unwrap_err().to_string();
    assert!(e.contains("`cone`") && e.contains("mass 0"), "{e}");
    let e = RigidBody::from_object(&cone, &[], None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no particles"), "{e}");
}

#[test]
fn sphere_torus_and_cubes_fill_their_volume() {
    let rot = DQuat::from_euler(glam::EulerRot::XYZ, 0.3, 0.5, 0.7);
    let rotated_cube =
        Mesh::box_(2.0, 2.0, 2.0).map_vertices(|v| (rot * DVec3::from_array(v)).to_array());
    let cases = [
        ("sphere", Mesh::sphere(1.0, 48), 0.1),
        ("torus", Mesh::torus(2.0, 0.75, 48, 24), 0.1),
        ("cube", Mesh::box_(2.0, 2.0, 2.0), 0.25),
        ("rotated cube", rotated_cube, 0.1),
    ];
    for (name, mesh, s) in cases {
        let v = voxelize(&mesh, s).unwrap();
        let filled = v.filled_volume();
        let exact = mesh.volume();
        assert!(
            (filled - exact).abs() < 0.03 * exact,
            "{name}: {} points fill {filled}, mesh volume {exact}",
            v.points.len()
        );
        assert_eq!(v.ambiguous, 0, "{name}");
        assert!(v.warnings.is_empty(), "{name}: {:?}", v.warnings);
    }
    // The torus's hole is empty.
    let v = voxelize(&Mesh::torus(2.0, 0.75, 48, 24), 0.1).unwrap();
    assert!(
        v.points
            .iter()
            .all(|p| (p[0] * p[0] + p[2] * p[2]).sqrt() > 1.2)
    );
}

#[test]
fn a_mesh_with_a_hole_is_refused() {
    let mut m = Mesh::box_(1.0, 1.0, 1.0);
    m.triangles.pop();
    match m.check_closed() {
        Err(MeshError::Open { open_edges, edges }) => {
            assert_eq!(open_edges, 3);
            assert_eq!(edges, 18);
        }
        other => panic!("{other:?}"),
    }
    let e = voxelize(&m, 0.1).unwrap_err();
    assert!(matches!(e, VoxelError::Mesh(MeshError::Open { .. })), "{e}");
    assert!(e.to_string().contains("3 of its 18 edges are open"), "{e}");
}

#[test]
fn bad_winding_warns_and_still_fills_correctly() {
    let good = voxelize(&Mesh::box_(2.0, 2.0, 2.0), 0.25).unwrap();
    // One triangle flipped: 3 edges used twice in the same direction.
    let mut m = Mesh::box_(2.0, 2.0, 2.0);
    let t = m.triangles[0];
    m.triangles[0] = [t[0], t[2], t[1]];
    let v = voxelize(&m, 0.25).unwrap();
    assert_eq!(v.points, good.points);
    assert!(
        v.warnings
            .iter()
            .any(|w| w.contains("3 of 18 edges") && w.contains("inconsistent winding")),
        "{:?}",
        v.warnings
    );
    // Wound inside out: negative volume, a warning, the same fill.
    let inv = Mesh::box_(2.0, 2.0, 2.0).flipped();
    assert!((inv.volume() + 8.0).abs() < 1e-12);
    let v = voxelize(&inv, 0.25).unwrap();
    assert_eq!(v.points, good.points);
    assert!(
        v.warnings.iter().any(|w| w.contains("inside out")),
        "{:?}",
        v.warnings
    );
}

#[test]
fn rays_through_faces_edges_and_vertices_fill_exactly() {
    // Faces on voxel-centre planes: centres at multiples of 0.5, cube [-1, 1]^3.
    let grid = VoxelGrid {
        origin: [-1.5; 3],
        spacing: 0.5,
        counts: [7; 3],
    };
    let v = voxelize_in(&Mesh::box_(2.0, 2.0, 2.0), &grid).unwrap();
    // Half-open rule: [-1, 1) per axis: centres -1, -0.5, 0, 0.5.
    assert_eq!(v.points.len(), 64);
    assert_eq!(v.ambiguous, 0);
    assert!(
        v.points
            .iter()
            .all(|p| p.iter().all(|&c| (-1.0..1.0).contains(&c)))
    );

    // A square prism turned 45° about z with exact vertices on the rays: the rays at
    // y = 0 (along x) and x = 0 (along y) go through its vertical edges, the rays at
    // z = ±1 lie in its end faces and go through its vertices.
    let a = std::f64::consts::SQRT_2;
    let mut prism = Mesh {
        vertices: vec![],
        triangles: vec![],
    };
    for z in [-1.0, 1.0] {
        for (x, y) in [(a, 0.0), (0.0, a), (-a, 0.0), (0.0, -a)] {
            prism.vertices.push([x, y, z]);
        }
    }
    let quads = [
        [0, 3, 2, 1],
        [4, 5, 6, 7],
        [0, 1, 5, 4],
        [1, 2, 6, 5],
        [2, 3, 7, 6],
        [3, 0, 4, 7],
    ];
    for q in quads {
        prism.triangles.push([q[0], q[1], q[2]]);
        prism.triangles.push([q[0], q[2], q[3]]);
    }
    assert!(prism.check_closed().unwrap().is_empty());
    assert!((prism.volume() - 8.0).abs() < 1e-12);
    let grid = VoxelGrid {
        origin: [-2.0; 3],
        spacing: 0.25,
        counts: [17; 3],
    };
    let v = voxelize_in(&prism, &grid).unwrap();
    assert_eq!(v.ambiguous, 0);
    let mut expect = Vec::new();
    for k in 0..17 {
        for j in 0..17 {
            for i in 0..17 {
                let p = [0, 1, 2].map(|ax| grid.centre(ax, [i, j, k][ax]));
                if p[0].abs() + p[1].abs() < a && p[2] >= -1.0 && p[2] < 1.0 {
                    expect.push(p);
                }
            }
        }
    }
    assert_eq!(v.points.len(), expect.len());
    assert_eq!(v.points, expect);

    // The fitted grid of the same prism has a column of centres at y = 0 (through the
    // vertical edges at x = ±√2): still exactly the analytic set.
    let v = voxelize(&prism, 0.2).unwrap();
    assert!(v.points.iter().any(|p| p[1] == 0.0));
    assert_eq!(v.ambiguous, 0);
    let g = v.grid;
    let mut expect = Vec::new();
    for k in 0..g.counts[2] {
        for j in 0..g.counts[1] {
            for i in 0..g.counts[0] {
                let p = [0, 1, 2].map(|ax| g.centre(ax, [i, j, k][ax]));
                if p[0].abs() + p[1].abs() < a && p[2].abs() < 1.0 {
                    expect.push(p);
                }
            }
        }
    }
    assert_eq!(v.points, expect);
}

#[test]
fn voxelize_file_reads_obj_and_writes_ply_atomically() {
    let dir = tempfile::tempdir().unwrap();
    // Two models (o ...) with quad faces: they are merged and triangulated.
    let obj = "\
o first
v -1 -1 -1
v 1 -1 -1
v 1 1 -1
v -1 1 -1
v -1 -1 1
v 1 -1 1
v 1 1 1
v -1 1 1
f 1 4 3 2
f 5 6 7 8
f 1 2 6 5
f 4 8 7 3
f 1 5 8 4
f 2 3 7 6
o second
v 3 -1 -1
v 5 -1 -1
v 5 1 -1
v 3 1 -1
v 3 -1 1
v 5 -1 1
v 5 1 1
v 3 1 1
f 9 12 11 10
f 13 14 15 16
f 9 10 14 13
f 12 16 15 11
f 9 13 16 12
f 10 11 15 14
";
    let path = dir.path().join("two.obj");
    std::fs::write(&path, obj).unwrap();
    let m = load_obj(&path).unwrap();
    assert_eq!(m.triangles.len(), 24);
    assert!((m.volume() - 16.0).abs() < 1e-12);
    let out = dir.path().join("two.ply");
    let r = voxelize_file(&path, 0.5, Some(&out)).unwrap();
    // Grid 12 x 4 x 4 over x in [-1, 5]: each cube gets 4 x 4 x 4 centres.
    assert_eq!(r.particles, 128);
    assert!((r.filled_volume - r.mesh_volume).abs() < 1e-9);
    let ply = std::fs::read_to_string(&out).unwrap();
    assert!(ply.starts_with("ply\nformat ascii 1.0\n"));
    assert!(ply.contains("element vertex 128\n"));
    assert_eq!(ply.lines().count(), 8 + 128);
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names.len(), 2, "temporary left behind: {names:?}");

    // Round trip through write_obj.
    let mut buf = Vec::new();
    write_obj(&Mesh::cone(1.0, 2.0, 12), &mut buf).unwrap();
    let cone_path = dir.path().join("cone.obj");
    std::fs::write(&cone_path, &buf).unwrap();
    let back = load_obj(&cone_path).unwrap();
    let cone = Mesh::cone(1.0, 2.0, 12);
    assert_eq!(back.vertices.len(), cone.vertices.len());
    assert_eq!(back.triangles.len(), cone.triangles.len());
    assert!(back.check_closed().unwrap().is_empty());
    assert!((back.volume() - cone.volume()).abs() < 1e-12);

    // Errors name the file.
    let missing = dir.path().join("missing.obj");
    let e = voxelize_file(&missing, 0.5, None).unwrap_err().to_string();
    assert!(e.contains("missing.obj"), "{e}");
    let open = dir.path().join("open.obj");
    std::fs::write(&open, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    let e = voxelize_file(&open, 0.5, None).unwrap_err().to_string();
    assert!(e.contains("open.obj") && e.contains("not closed"), "{e}");
    let e = voxelize_file(&path, 1e-5, None).unwrap_err().to_string();
    assert!(e.contains("two.obj") && e.contains("voxels"), "{e}");
}
