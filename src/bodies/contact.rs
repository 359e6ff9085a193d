//! Impulse-based collision response (thesis §2.3.2.c–d): between two bodies at a contact
//! point ([`collide_bodies`]) and between a body's particles and the container's walls
//! ([`collide_with_walls`], with the step-5 interpenetration fix). Where two entities meet
//! their attenuations are multiplied.

use crate::bodies::body::{RigidBody, SPEED_EPS};
use crate::model::walls::Walls;
use glam::{DMat3, DVec3};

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
