//! The container: an axis-aligned box of walls (scene `Environment`), its floor at
//! `y = 0`. Entry point: [`Walls`].

/// The container's walls: an axis-aligned box. A particle *centre* is inside when
/// `min[k] <= x[k] <= max[k]` on every axis, the ends included (its size does not
/// count); the backends move one past a wall back onto it (`apply_walls`, and
/// `collide_with_walls` for a dynamic body's particles). A scene's particles must
/// start inside: `crate::scene::EnvironmentDesc::outside` checks it at load.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Walls {
    /// Lower corner (length).
    pub min: [f64; 3],
    /// Upper corner (length).
    pub max: [f64; 3],
    /// Restitution in [0, 1].
    pub normal_attenuation: f64,
    /// Tangential velocity scale in [0, 1].
    pub tangent_attenuation: f64,
}
