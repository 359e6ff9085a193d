//! The container: an axis-aligned box of walls (scene `Environment`), its floor at
//! `y = 0`. Entry point: [`Walls`].

/// The container's walls: an axis-aligned box.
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
