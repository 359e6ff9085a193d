//! A rigid body made of particles: its state, construction and explicit Euler
//! integration (thesis §2.3.2).
//!
//! Entry points:
//! - [`RigidBody::new`] and [`RigidBody::from_object`] (a scene `<Object>` and its
//!   particles), or [`body_from_object`] (also builds and fills the shape);
//! - [`RigidBody::integrate`] (explicit Euler), [`RigidBody::apply_impulse`].
//!
//! The inertia tensors are in [`crate::bodies::inertia`] (the primitives' about the
//! centre of mass, [`crate::bodies::inertia::inertia_cone_apex`] the thesis's cone
//! tensor about the apex, [`crate::bodies::inertia::inertia_of_points`] a cloud's); the
//! collision response in [`crate::bodies::contact`]
//! ([`crate::bodies::contact::collide_bodies`],
//! [`crate::bodies::contact::collide_with_walls`]).
//!
//! Conventions and units: lengths in the scene's length unit, time in seconds, mass in
//! the scene's mass unit; velocities length/time, angular velocities radians/time,
//! inertia mass·length², impulses mass·length/time. A body's `position` is its centre of
//! mass in world space; its `orientation` maps body space to world space. Every
//! primitive's axis is y (the thesis's tables put the cylinder's and cone's axis on z;
//! here they are permuted onto y, matching [`crate::geometry::mesh::Mesh::cylinder`] and
//! [`crate::geometry::mesh::Mesh::cone`]).
//!
//! Static bodies (`is_dynamic = false`) never move and are infinitely heavy: their
//! inverse mass and inverse inertia are zero, impulses and integration leave them as
//! they are.
//!
//! Where two entities meet, their attenuations are multiplied (scene-format.md):
//! restitution `e = NormalAttenuation_a × NormalAttenuation_b`, friction factor
//! `μ = TangentAttenuation_a × TangentAttenuation_b` (1: no friction, 0: the relative
//! tangential velocity is stopped).

use crate::bodies::inertia::{
    centroid, inertia_box, inertia_cone, inertia_cylinder, inertia_of_voxels, inertia_sphere, skew,
};
use crate::geometry::mesh::{self, Mesh, MeshError};
use crate::geometry::voxelize::{self, VoxelError, Voxelization};
use crate::scene::{ObjectDesc, ObjectShape};
use glam::{DMat3, DQuat, DVec3};

/// Relative velocities and tangential speeds below this (length/time) are treated as 0.
pub(crate) const SPEED_EPS: f64 = 1e-12;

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

impl RigidBodyError {
    /// The object the error is about.
    pub fn object_name(&self) -> &str {
        match self {
            RigidBodyError::Mass { name, .. }
            | RigidBodyError::Scale { name, .. }
            | RigidBodyError::NoParticles { name, .. }
            | RigidBodyError::SingularInertia { name, .. }
            | RigidBodyError::Mesh { name, .. }
            | RigidBodyError::Voxel { name, .. } => name,
        }
    }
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
