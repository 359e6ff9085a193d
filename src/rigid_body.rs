//! Rigid bodies made of particles: state, inertia tensors, explicit Euler integration
//! and impulse-based collision response (thesis §2.3.2 and the "Inertia tensors"
//! appendix).
//!
//! Entry points:
//! - [`RigidBody::new`] and [`RigidBody::from_object`] (a scene `<Object>` and its
//!   particles), or [`body_from_object`] (also builds and fills the shape);
//! - the inertia tensors [`inertia_sphere`], [`inertia_box`], [`inertia_cylinder`],
//!   [`inertia_cone`] (about the centre of mass; [`inertia_cone_apex`] is the thesis's
//!   tensor about the apex), [`inertia_of_points`], [`inertia_of_voxels`];
//! - [`RigidBody::integrate`] (explicit Euler), [`RigidBody::apply_impulse`];
//! - [`collide_bodies`] (two bodies at a contact point) and [`collide_with_walls`] (a
//!   body's particles against the container, with the thesis's step-5 interpenetration
//!   fix).
//!
//! Conventions and units: lengths in the scene's length unit, time in seconds, mass in
//! the scene's mass unit; velocities length/time, angular velocities radians/time,
//! inertia mass·length², impulses mass·length/time. A body's `position` is its centre of
//! mass in world space; its `orientation` maps body space to world space. Every
//! primitive's axis is y (the thesis's tables put the cylinder's and cone's axis on z;
//! here they are permuted onto y, matching [`crate::mesh::Mesh::cylinder`] and
//! [`crate::mesh::Mesh::cone`]).
//!
//! Static bodies (`is_dynamic = false`) never move and are infinitely heavy: their
//! inverse mass and inverse inertia are zero, impulses and integration leave them as
//! they are.
//!
//! Where two entities meet, their attenuations are multiplied (scene-format.md):
//! restitution `e = NormalAttenuation_a × NormalAttenuation_b`, friction factor
//! `μ = TangentAttenuation_a × TangentAttenuation_b` (1: no friction, 0: the relative
//! tangential velocity is stopped).

use crate::mesh::{self, Mesh, MeshError};
use crate::scene::{ObjectDesc, ObjectShape};
use crate::voxelize::{self, VoxelError, Voxelization};
use crate::world::Walls;
use glam::{DMat3, DQuat, DVec3};

/// Relative velocities and tangential speeds below this (length/time) are treated as 0.
const SPEED_EPS: f64 = 1e-12;

/// Errors building a rigid body; each names the object, the bad value and the rule.
#[derive(Debug, thiserror::Error)]
pub enum RigidBodyError {
    #[error("object `{name}`: mass {mass} is not valid (it must be finite and > 0)")]
    Mass { name: String, mass: f64 },
    #[error("object `{name}`: UniformScale {scale} is not valid (it must be finite and > 0)")]
    Scale { name: String, scale: f64 },
    #[error(
        "object `{name}`: no particles (the shape is smaller than one voxel of ParticleSize {particle_size}; use a smaller ParticleSize or a larger shape)"
    )]
    NoParticles { name: String, particle_size: f64 },
    #[error(
        "object `{name}`: inertia tensor {inertia:?} is not invertible (a body needs a positive moment about every axis)"
    )]
    SingularInertia { name: String, inertia: [f64; 9] },
    #[error("object `{name}`: {source}")]
    Mesh {
        name: String,
        #[source]
        source: MeshError,
    },
    #[error("object `{name}`: {source}")]
    Voxel {
        name: String,
        #[source]
        source: VoxelError,
    },
}

/// The state of one rigid body.
#[derive(Debug, Clone, PartialEq)]
pub struct RigidBody {
    /// Name of the scene object ("" for bodies built in code).
    pub name: String,
    /// Mass (mass), > 0.
    pub mass: f64,
    /// `1 / mass`, or 0 for a static body.
    pub inv_mass: f64,
    /// Inertia tensor about the centre of mass, body space (mass·length²).
    pub inertia: DMat3,
    /// Its inverse, or zero for a static body.
    pub inv_inertia: DMat3,
    /// Centre of mass, world space (length).
    pub position: DVec3,
    /// Unit quaternion rotating body space into world space.
    pub orientation: DQuat,
    /// Velocity of the centre of mass (length/time).
    pub linear_velocity: DVec3,
    /// Angular velocity, world space (radians/time).
    pub angular_velocity: DVec3,
    /// Restitution (`NormalAttenuation`), in [0, 1].
    pub normal_attenuation: f64,
    /// Friction (`TangentAttenuation`): factor kept of the tangential relative
    /// velocity at a contact, in [0, 1].
    pub tangent_attenuation: f64,
    /// `false`: never moves, infinitely heavy.
    pub is_dynamic: bool,
    /// The body's particles, body space, relative to the centre of mass (length).
    pub points: Vec<DVec3>,
    /// Body-space vector from the centre of mass to the object's origin (the point
    /// `InitialPosition` placed and `.sim` files' `Position` report), length.
    pub origin_offset: DVec3,
    /// Force accumulated since the last integration (force), world space.
    pub force: DVec3,
    /// Torque about the centre of mass accumulated since the last integration
    /// (force·length), world space.
    pub torque: DVec3,
}

impl RigidBody {
    /// A dynamic body at rest at `position` (its centre of mass), identity orientation,
    /// attenuations 1, no particles. Errors if the mass is not finite and > 0 or the
    /// inertia tensor is not invertible.
    pub fn new(mass: f64, inertia: DMat3, position: DVec3) -> Result<RigidBody, RigidBodyError> {
        if !(mass.is_finite() && mass > 0.0) {
            return Err(RigidBodyError::Mass {
                name: String::new(),
                mass,
            });
        }
        let det = inertia.determinant();
        let scale = inertia.x_axis.x.abs() + inertia.y_axis.y.abs() + inertia.z_axis.z.abs();
        if !(det.is_finite() && scale > 0.0 && det.abs() > 1e-12 * scale.powi(3)) {
            return Err(RigidBodyError::SingularInertia {
                name: String::new(),
                inertia: inertia.to_cols_array(),
            });
        }
        Ok(RigidBody {
            name: String::new(),
            mass,
            inv_mass: 1.0 / mass,
            inertia,
            inv_inertia: inertia.inverse(),
            position,
            orientation: DQuat::IDENTITY,
            linear_velocity: DVec3::ZERO,
            angular_velocity: DVec3::ZERO,
            normal_attenuation: 1.0,
            tangent_attenuation: 1.0,
            is_dynamic: true,
            points: Vec::new(),
            origin_offset: DVec3::ZERO,
            force: DVec3::ZERO,
            torque: DVec3::ZERO,
        })
    }

    /// Makes the body dynamic or static; a static body gets zero inverse mass and
    /// inverse inertia and zero velocities.
    pub fn set_dynamic(&mut self, dynamic: bool) {
        self.is_dynamic = dynamic;
        if dynamic {
            self.inv_mass = 1.0 / self.mass;
            self.inv_inertia = self.inertia.inverse();
        } else {
            self.inv_mass = 0.0;
            self.inv_inertia = DMat3::ZERO;
            self.linear_velocity = DVec3::ZERO;
            self.angular_velocity = DVec3::ZERO;
        }
    }

    /// Builds the body of a scene `<Object>` from its particles `local_points`: the
    /// voxel centres of its *unscaled* shape in object space (length, relative to the
    /// object's origin).
    ///
    /// - the points are multiplied by `UniformScale`; the centre of mass is their
    ///   centroid; [`RigidBody::points`] are relative to it;
    /// - orientation: `InitialRotation` Euler angles in degrees, X applied first, then
    ///   Y, then Z: `q = qz * qy * qx`;
    /// - `InitialPosition` places the object's origin, so the centre of mass is
    ///   `InitialPosition + q * centroid`;
    /// - inertia: a primitive's formula with its dimensions scaled (so the tensor
    ///   scales by `UniformScale²`, the mass unchanged); for a mesh,
    ///   [`inertia_of_voxels`] of the scaled points, with voxel edge `spacing`: the
    ///   distance between the *scaled* points (length); `None` means the points were
    ///   filled at `ParticleSize` in object space, so the edge is
    ///   `ParticleSize × UniformScale` ([`body_from_object`] fills at
    ///   `ParticleSize / UniformScale` and passes `Some(ParticleSize)`);
    /// - `InitialLinearVelocity`, `InitialAngularVelocity` (radians/time, world
    ///   space), attenuations and `IsDynamic` are copied.
    pub fn from_object(
        desc: &ObjectDesc,
        local_points: &[[f64; 3]],
        spacing: Option<f64>,
    ) -> Result<RigidBody, RigidBodyError> {
        let name = desc.name.clone();
        let s = desc.uniform_scale;
        if !(s.is_finite() && s > 0.0) {
            return Err(RigidBodyError::Scale { name, scale: s });
        }
        if !(desc.mass.is_finite() && desc.mass > 0.0) {
            return Err(RigidBodyError::Mass {
                name,
                mass: desc.mass,
            });
        }
        if local_points.is_empty() {
            return Err(RigidBodyError::NoParticles {
                name,
                particle_size: desc.particle_size,
            });
        }
        let scaled: Vec<DVec3> = local_points
            .iter()
            .map(|p| DVec3::from_array(*p) * s)
            .collect();
        let c = centroid(&scaled);
        let points: Vec<DVec3> = scaled.iter().map(|p| *p - c).collect();
        let m = desc.mass;
        let inertia = match desc.shape {
            ObjectShape::Sphere { radius } => inertia_sphere(m, radius * s),
            ObjectShape::Box {
                width,
                height,
                depth,
            } => inertia_box(m, width * s, height * s, depth * s),
            ObjectShape::Cylinder { radius, height } => inertia_cylinder(m, radius * s, height * s),
            ObjectShape::Cone { radius, height } => inertia_cone(m, radius * s, height * s),
            ObjectShape::Mesh { .. } => {
                inertia_of_voxels(m, &points, spacing.unwrap_or(desc.particle_size * s))
            }
        };
        let mut body = RigidBody::new(m, inertia, DVec3::ZERO).map_err(|e| match e {
            RigidBodyError::SingularInertia { inertia, .. } => RigidBodyError::SingularInertia {
                name: name.clone(),
                inertia,
            },
            RigidBodyError::Mass { mass, .. } => RigidBodyError::Mass {
                name: name.clone(),
                mass,
            },
            other => other,
        })?;
        let q = euler_xyz_degrees(desc.initial_rotation);
        body.name = name;
        body.orientation = q;
        body.position = DVec3::from_array(desc.initial_position) + q * c;
        body.origin_offset = -c;
        body.points = points;
        body.linear_velocity = DVec3::from_array(desc.initial_linear_velocity);
        body.angular_velocity = DVec3::from_array(desc.initial_angular_velocity);
        body.normal_attenuation = desc.normal_attenuation;
        body.tangent_attenuation = desc.tangent_attenuation;
        body.set_dynamic(desc.is_dynamic);
        if !desc.is_dynamic {
            // A static object never moves, whatever velocity the scene gives it.
            body.linear_velocity = DVec3::ZERO;
            body.angular_velocity = DVec3::ZERO;
        }
        Ok(body)
    }

    /// Rotation matrix of the orientation (body to world).
    pub fn rotation(&self) -> DMat3 {
        DMat3::from_quat(self.orientation)
    }

    /// World-space inverse inertia `R I⁻¹ Rᵀ` (zero for a static body).
    pub fn world_inv_inertia(&self) -> DMat3 {
        let r = self.rotation();
        r * self.inv_inertia * r.transpose()
    }

    /// World-space inertia `R I Rᵀ` about the centre of mass.
    pub fn world_inertia(&self) -> DMat3 {
        let r = self.rotation();
        r * self.inertia * r.transpose()
    }

    /// World position of a body-space point (relative to the centre of mass).
    pub fn world_point(&self, local: DVec3) -> DVec3 {
        self.position + self.orientation * local
    }

    /// World positions of the body's particles, in [`RigidBody::points`] order.
    pub fn world_points(&self) -> Vec<DVec3> {
        self.points.iter().map(|p| self.world_point(*p)).collect()
    }

    /// World position of the object's origin (what `.sim` files report as `Position`).
    pub fn origin(&self) -> DVec3 {
        self.world_point(self.origin_offset)
    }

    /// Velocity of the material point at world position `p`: `v + ω × (p - x)`.
    pub fn velocity_at(&self, p: DVec3) -> DVec3 {
        self.linear_velocity + self.angular_velocity.cross(p - self.position)
    }

    /// Applies an impulse `j` (mass·length/time) at world point `at`:
    /// `v += j / m`, `ω += I⁻¹_world (r × j)` with `r = at - x` (torque is `r × j`; the
    /// thesis's `j × r` has the wrong sign). No effect on a static body.
    pub fn apply_impulse(&mut self, j: DVec3, at: DVec3) {
        if !self.is_dynamic {
            return;
        }
        let r = at - self.position;
        self.linear_velocity += j * self.inv_mass;
        self.angular_velocity += self.world_inv_inertia() * r.cross(j);
    }

    /// Accumulates a force `f` (force, world space) acting at world point `at`, for the
    /// next [`RigidBody::integrate`].
    pub fn apply_force(&mut self, f: DVec3, at: DVec3) {
        self.force += f;
        self.torque += (at - self.position).cross(f);
    }

    /// Moves the body by `d` (length), e.g. to fix an interpenetration. No effect on a
    /// static body.
    pub fn translate(&mut self, d: DVec3) {
        if self.is_dynamic {
            self.position += d;
        }
    }

    /// One explicit Euler step of `dt` (seconds) under `gravity` (length/time²) and the
    /// accumulated force and torque, which are then cleared:
    /// `x += v dt`, `q += ½ (ω, 0) q dt` (renormalised), both with the old velocities,
    /// then `v += (F/m + g) dt` and `ω += I⁻¹_world (τ - ω × (I_world ω)) dt` (the
    /// gyroscopic term keeps the angular momentum of a free body). A static body does
    /// not move.
    pub fn integrate(&mut self, dt: f64, gravity: DVec3) {
        if self.is_dynamic {
            let w = self.angular_velocity;
            // World inertia at the old orientation, matching the old ω.
            let inv_i = self.world_inv_inertia();
            let iw = self.world_inertia() * w;
            self.position += self.linear_velocity * dt;
            let spin = DQuat::from_xyzw(w.x, w.y, w.z, 0.0) * self.orientation;
            let q = self.orientation + spin * (0.5 * dt);
            self.orientation = q.normalize();
            self.linear_velocity += (self.force * self.inv_mass + gravity) * dt;
            self.angular_velocity += inv_i * (self.torque - w.cross(iw)) * dt;
        }
        self.force = DVec3::ZERO;
        self.torque = DVec3::ZERO;
    }

    /// Kinetic energy `½ m v² + ½ ω·(I_world ω)` (mass·length²/time²); 0 when static.
    pub fn kinetic_energy(&self) -> f64 {
        if !self.is_dynamic {
            return 0.0;
        }
        0.5 * self.mass * self.linear_velocity.length_squared()
            + 0.5
                * self
                    .angular_velocity
                    .dot(self.world_inertia() * self.angular_velocity)
    }

    /// Linear momentum `m v` (zero when static).
    pub fn linear_momentum(&self) -> DVec3 {
        if self.is_dynamic {
            self.linear_velocity * self.mass
        } else {
            DVec3::ZERO
        }
    }

    /// Angular momentum about the fixed world point `o`: `(x - o) × m v + I_world ω`
    /// (zero when static).
    pub fn angular_momentum_about(&self, o: DVec3) -> DVec3 {
        if !self.is_dynamic {
            return DVec3::ZERO;
        }
        (self.position - o).cross(self.linear_momentum())
            + self.world_inertia() * self.angular_velocity
    }

    /// The matrix `K` mapping an impulse `j` at world point `p` to the change of the
    /// velocity of the material point there: `K = E/m - [r]× I⁻¹_world [r]×`,
    /// `r = p - x` (zero for a static body).
    pub fn impulse_response(&self, p: DVec3) -> DMat3 {
        if !self.is_dynamic {
            return DMat3::ZERO;
        }
        let rx = skew(p - self.position);
        DMat3::IDENTITY * self.inv_mass - rx * self.world_inv_inertia() * rx
    }

    /// `1/m + ((I⁻¹_world (r × n)) × r) · n` with `r = p - x`: the body's share of the
    /// thesis's impulse denominator along unit direction `n` at world point `p`.
    pub fn inverse_effective_mass(&self, p: DVec3, n: DVec3) -> f64 {
        if !self.is_dynamic {
            return 0.0;
        }
        let r = p - self.position;
        self.inv_mass + (self.world_inv_inertia() * r.cross(n)).cross(r).dot(n)
    }
}

/// Rotation of Euler angles in degrees applied X first, then Y, then Z:
/// `q = qz * qy * qx`.
pub fn euler_xyz_degrees(deg: [f64; 3]) -> DQuat {
    let [x, y, z] = deg.map(f64::to_radians);
    DQuat::from_rotation_z(z) * DQuat::from_rotation_y(y) * DQuat::from_rotation_x(x)
}

/// Solid sphere of mass `m` and radius `r`: `2/5 m r²` on the diagonal.
pub fn inertia_sphere(m: f64, r: f64) -> DMat3 {
    DMat3::from_diagonal(DVec3::splat(0.4 * m * r * r))
}

/// Solid box (cuboid) of mass `m`, width `w` (x), height `h` (y), depth `d` (z), about
/// its centre: `m/12 (h²+d², w²+d², w²+h²)`.
pub fn inertia_box(m: f64, w: f64, h: f64, d: f64) -> DMat3 {
    DMat3::from_diagonal(DVec3::new(h * h + d * d, w * w + d * d, w * w + h * h) * (m / 12.0))
}

/// Solid cylinder of mass `m`, radius `r`, height `h`, axis y, about its centre:
/// `m/12 (3r² + h²)` about x and z, `m r²/2` about y.
pub fn inertia_cylinder(m: f64, r: f64, h: f64) -> DMat3 {
    let side = m / 12.0 * (3.0 * r * r + h * h);
    DMat3::from_diagonal(DVec3::new(side, 0.5 * m * r * r, side))
}

/// The thesis's solid-cone tensor (appendix), axis y, **about the apex**:
/// `3/5 m h² + 3/20 m r²` about x and z, `3/10 m r²` about y.
pub fn inertia_cone_apex(m: f64, r: f64, h: f64) -> DMat3 {
    let side = 0.6 * m * h * h + 0.15 * m * r * r;
    DMat3::from_diagonal(DVec3::new(side, 0.3 * m * r * r, side))
}

/// Solid cone of mass `m`, base radius `r`, height `h`, axis y, **about its centre of
/// mass** (on the axis, `3h/4` from the apex, `h/4` above the base, where
/// [`crate::mesh::Mesh::cone`] puts the origin): the apex tensor shifted by the
/// parallel-axis theorem, `I_com = I_apex - m (3h/4)²` about x and z, i.e.
/// `3/80 m h² + 3/20 m r²`; `3/10 m r²` about y (the axis does not move).
pub fn inertia_cone(m: f64, r: f64, h: f64) -> DMat3 {
    let d = 0.75 * h;
    inertia_cone_apex(m, r, h) - DMat3::from_diagonal(DVec3::new(m * d * d, 0.0, m * d * d))
}

/// Centroid (mean) of points; zero for none.
pub fn centroid(points: &[DVec3]) -> DVec3 {
    if points.is_empty() {
        return DVec3::ZERO;
    }
    points.iter().copied().sum::<DVec3>() / points.len() as f64
}

/// Inertia tensor of `points` carrying `m / N` each, about their centroid:
/// `I = Σ m_i (|r|² E - r rᵀ)`. Zero for no points.
pub fn inertia_of_points(m: f64, points: &[DVec3]) -> DMat3 {
    if points.is_empty() {
        return DMat3::ZERO;
    }
    let c = centroid(points);
    let mi = m / points.len() as f64;
    let mut i = DMat3::ZERO;
    for p in points {
        let r = *p - c;
        let outer = DMat3::from_cols(r * r.x, r * r.y, r * r.z);
        i += (DMat3::IDENTITY * r.length_squared() - outer) * mi;
    }
    i
}

/// Inertia of voxels of edge `spacing` (length) centred on `points`, mass `m / N` each:
/// [`inertia_of_points`] plus each cube's own `m_i spacing² / 6` about every axis (exact
/// for a box filled with whole voxels; always invertible).
pub fn inertia_of_voxels(m: f64, points: &[DVec3], spacing: f64) -> DMat3 {
    if points.is_empty() {
        return DMat3::ZERO;
    }
    inertia_of_points(m, points) + DMat3::IDENTITY * (m * spacing * spacing / 6.0)
}

/// The mesh of an object's shape, in object space, unscaled: a primitive (32 segments,
/// centred on its centre of mass, axis y) or the OBJ file.
pub fn object_mesh(shape: &ObjectShape) -> Result<Mesh, MeshError> {
    const SEGMENTS: u32 = 32;
    Ok(match shape {
        ObjectShape::Sphere { radius } => Mesh::sphere(*radius, SEGMENTS),
        ObjectShape::Box {
            width,
            height,
            depth,
        } => Mesh::box_(*width, *height, *depth),
        ObjectShape::Cylinder { radius, height } => Mesh::cylinder(*radius, *height, SEGMENTS),
        ObjectShape::Cone { radius, height } => Mesh::cone(*radius, *height, SEGMENTS),
        ObjectShape::Mesh { filename } => mesh::load_obj(filename)?,
    })
}

/// Builds an object's mesh ([`object_mesh`]), fills it at `ParticleSize / UniformScale`
/// in object space (so the scaled particles are `ParticleSize` apart) and makes its body
/// ([`RigidBody::from_object`]). Returns the body and the fill (its warnings included).
pub fn body_from_object(desc: &ObjectDesc) -> Result<(RigidBody, Voxelization), RigidBodyError> {
    let name = desc.name.clone();
    let s = desc.uniform_scale;
    if !(s.is_finite() && s > 0.0) {
        return Err(RigidBodyError::Scale { name, scale: s });
    }
    let mesh = object_mesh(&desc.shape).map_err(|source| RigidBodyError::Mesh {
        name: name.clone(),
        source,
    })?;
    let vox = voxelize::voxelize(&mesh, desc.particle_size / s).map_err(|source| {
        RigidBodyError::Voxel {
            name: name.clone(),
            source,
        }
    })?;
    let body = RigidBody::from_object(desc, &vox.points, Some(desc.particle_size))?;
    Ok((body, vox))
}

/// `[r]×`: the matrix with `skew(r) * x = r × x`.
fn skew(r: DVec3) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(0.0, r.z, -r.y),
        DVec3::new(-r.z, 0.0, r.x),
        DVec3::new(r.y, -r.x, 0.0),
    )
}

/// The tangential (friction) impulse that scales the tangential part `u` of the relative
/// contact velocity by `mu`: with `K` the contact's impulse-to-velocity matrix (the sum
/// of both bodies' [`RigidBody::impulse_response`]), solves the 2×2 tangent-plane system
/// `K_tt j = (mu - 1) u` so the whole tangential velocity (both tangent directions)
/// becomes exactly `mu u`, never reversed. The impulse lies in the tangent plane, so it
/// does no work against the normal velocity and the kinetic energy cannot increase.
/// Zero when `u` is negligible, `mu >= 1`, or `K` is singular.
fn friction_impulse(k: DMat3, n: DVec3, u: DVec3, mu: f64) -> DVec3 {
    let speed = u.length();
    if speed.is_nan() || speed <= SPEED_EPS || mu >= 1.0 {
        return DVec3::ZERO;
    }
    let t1 = u / speed;
    let t2 = n.cross(t1);
    let (a, b) = (t1.dot(k * t1), t1.dot(k * t2));
    let (c, d) = (t2.dot(k * t1), t2.dot(k * t2));
    let target = (mu - 1.0) * speed;
    let det = a * d - b * c;
    if det > 0.0 && det.is_finite() {
        // [a b; c d] (j1, j2) = (target, 0)
        let j1 = d * target / det;
        let j2 = -c * target / det;
        j1 * t1 + j2 * t2
    } else if a > 0.0 && a.is_finite() {
        target / a * t1
    } else {
        DVec3::ZERO
    }
}

/// What a contact did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactImpulse {
    /// Normal impulse magnitude `J` (mass·length/time), >= 0.
    pub normal: f64,
    /// Tangential (friction) impulse on the second body / on the body against a wall.
    pub tangent: DVec3,
}

/// Impulse response between bodies `a` and `b` touching at world point `contact`, with
/// `normal` pointing from `a` towards `b` (normalised here). Only when approaching
/// (`v_rel · n < 0`, `v_rel = v_b(p) - v_a(p)`):
///
/// `J = -(1+e) v_rel·n / (1/m_a + 1/m_b + (I_a⁻¹(r_a×n)×r_a + I_b⁻¹(r_b×n)×r_b)·n)`,
/// `e = e_a e_b`; `b` gets `+J n`, `a` gets `-J n`. Then friction: with the tangential
/// relative velocity `u` after that, a tangential impulse in the tangent plane makes
/// it exactly `μ u`, `μ = μ_a μ_b` (never reversing it: at most it stops it). Returns `None` when they
/// separate, the normal is degenerate, or both are static.
pub fn collide_bodies(
    a: &mut RigidBody,
    b: &mut RigidBody,
    contact: DVec3,
    normal: DVec3,
) -> Option<ContactImpulse> {
    let n = normal.try_normalize()?;
    let k = a.inverse_effective_mass(contact, n) + b.inverse_effective_mass(contact, n);
    if !(k > 0.0 && k.is_finite()) {
        return None;
    }
    let vn = (b.velocity_at(contact) - a.velocity_at(contact)).dot(n);
    // Only when approaching (a NaN velocity does nothing).
    if vn.is_nan() || vn >= 0.0 {
        return None;
    }
    let e = a.normal_attenuation * b.normal_attenuation;
    let j = -(1.0 + e) * vn / k;
    a.apply_impulse(-j * n, contact);
    b.apply_impulse(j * n, contact);
    // Friction.
    let mu = (a.tangent_attenuation * b.tangent_attenuation).clamp(0.0, 1.0);
    let v = b.velocity_at(contact) - a.velocity_at(contact);
    let u = v - v.dot(n) * n;
    let k = a.impulse_response(contact) + b.impulse_response(contact);
    let tangent = friction_impulse(k, n, u, mu);
    if tangent != DVec3::ZERO {
        a.apply_impulse(-tangent, contact);
        b.apply_impulse(tangent, contact);
    }
    Some(ContactImpulse { normal: j, tangent })
}

/// One wall a body touched in [`collide_with_walls`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallContact {
    /// Axis of the wall's normal (0 x, 1 y, 2 z).
    pub axis: usize,
    /// Unit normal pointing into the container.
    pub normal: DVec3,
    /// Mean position of the particles past the wall (world, length): the contact point.
    pub point: DVec3,
    /// Deepest penetration (length); the body was moved back by it along `normal`.
    pub depth: f64,
    /// Particles past the wall.
    pub particles: usize,
    /// The impulse, if the body was approaching the wall there.
    pub impulse: Option<ContactImpulse>,
}

/// A body's particles (`particles`, world space, length) against the container's walls.
/// For each of the six walls some particle is past: the contact point is the mean of
/// the particles past it; if the body's velocity there approaches the wall, an impulse
/// against an infinitely heavy wall, `J = -(1+e) v·n / (1/m + (I⁻¹(r×n)×r)·n)` with
/// `e = body NormalAttenuation × wall NormalAttenuation`, then friction scaling the
/// tangential velocity there by `body TangentAttenuation × wall TangentAttenuation`.
/// Then (the thesis's step 5) the body is moved back inside by the deepest
/// penetration along the wall's normal. Static bodies are left alone. Returns the walls
/// touched.
pub fn collide_with_walls(
    body: &mut RigidBody,
    particles: &[DVec3],
    walls: &Walls,
) -> Vec<WallContact> {
    let mut contacts = Vec::new();
    if !body.is_dynamic || particles.is_empty() {
        return contacts;
    }
    let mut shift = DVec3::ZERO;
    for axis in 0..3 {
        for low in [true, false] {
            let (plane, sign) = if low {
                (walls.min[axis], 1.0)
            } else {
                (walls.max[axis], -1.0)
            };
            let mut sum = DVec3::ZERO;
            let mut count = 0usize;
            let mut depth = 0.0f64;
            for p in particles {
                let p = *p + shift;
                let d = (plane - p[axis]) * sign; // > 0: past the wall
                if d > 0.0 {
                    sum += p;
                    count += 1;
                    depth = depth.max(d);
                }
            }
            if count == 0 {
                continue;
            }
            let mut n = DVec3::ZERO;
            n[axis] = sign;
            let point = sum / count as f64;
            let impulse = wall_impulse(body, point, n, walls);
            body.translate(n * depth);
            shift += n * depth;
            contacts.push(WallContact {
                axis,
                normal: n,
                point: point + n * depth,
                depth,
                particles: count,
                impulse,
            });
        }
    }
    contacts
}

fn wall_impulse(body: &mut RigidBody, p: DVec3, n: DVec3, walls: &Walls) -> Option<ContactImpulse> {
    let vn = body.velocity_at(p).dot(n);
    // Only when approaching (a NaN velocity does nothing).
    if vn.is_nan() || vn >= 0.0 {
        return None;
    }
    let k = body.inverse_effective_mass(p, n);
    if !(k > 0.0 && k.is_finite()) {
        return None;
    }
    let e = body.normal_attenuation * walls.normal_attenuation;
    let j = -(1.0 + e) * vn / k;
    body.apply_impulse(j * n, p);
    let mu = (body.tangent_attenuation * walls.tangent_attenuation).clamp(0.0, 1.0);
    let v = body.velocity_at(p);
    let u = v - v.dot(n) * n;
    let tangent = friction_impulse(body.impulse_response(p), n, u, mu);
    if tangent != DVec3::ZERO {
        body.apply_impulse(tangent, p);
    }
    Some(ContactImpulse { normal: j, tangent })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cone_parallel_axis() {
        let (m, r, h) = (2.0, 1.0, 3.0);
        let i = inertia_cone(m, r, h);
        let side = 3.0 / 80.0 * m * h * h + 3.0 / 20.0 * m * r * r;
        assert!((i.x_axis.x - side).abs() < 1e-12);
        assert!((i.z_axis.z - side).abs() < 1e-12);
        assert!((i.y_axis.y - 0.3 * m * r * r).abs() < 1e-12);
    }

    #[test]
    fn euler_order_is_x_then_y_then_z() {
        let q = euler_xyz_degrees([90.0, 90.0, 0.0]);
        // X first: y -> z; then Y: z -> x.
        let v = q * DVec3::Y;
        assert!((v - DVec3::X).length() < 1e-12, "{v}");
    }

    #[test]
    fn static_body_ignores_impulses() {
        let mut b = RigidBody::new(1.0, inertia_sphere(1.0, 1.0), DVec3::ZERO).unwrap();
        b.set_dynamic(false);
        b.apply_impulse(DVec3::X, DVec3::Y);
        b.integrate(0.1, DVec3::new(0.0, -9.81, 0.0));
        assert_eq!(b.position, DVec3::ZERO);
        assert_eq!(b.linear_velocity, DVec3::ZERO);
        assert_eq!(b.angular_velocity, DVec3::ZERO);
    }
}
