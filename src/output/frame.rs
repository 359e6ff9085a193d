//! What one recorded frame holds: [`FrameRecord`] (built from a solver's
//! [`Snapshot`] by [`FrameRecord::from_snapshot`]), [`FluidFrame`], [`ObjectFrame`].

use crate::backend::solver::Snapshot;
use crate::model::forces::EntityKind;
use crate::output::layout::object_mesh_filename;
use crate::world::World;

/// One recorded frame, everything in scene order (the order of the scene file).
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRecord {
    /// Frame number: 0 is the initial state, 1 the first simulated frame.
    pub number: u32,
    /// Simulated time (seconds): `number / FramesPerSecond`.
    pub time: f64,
    /// One entry per fluid, in scene order.
    pub fluids: Vec<FluidFrame>,
    /// One entry per object, in scene order.
    pub objects: Vec<ObjectFrame>,
}

/// The state of one fluid at one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FluidFrame {
    /// The fluid's `Name` (also its Maya particle shape's name).
    pub name: String,
    /// Positions (length), in the scene file's particle order.
    pub positions: Vec<[f32; 3]>,
    /// Velocities (length/time), same order.
    pub velocities: Vec<[f32; 3]>,
    /// Index in the scene of the fluid's first particle: particle `k` of this fluid has
    /// `particleId = first_id + k` (global scene order: fluids in file order, each
    /// fluid's particles in file order).
    pub first_id: u32,
}

/// The state of one object at one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectFrame {
    /// The object's `Name`.
    pub name: String,
    /// Uniform scale.
    pub uniform_scale: f64,
    /// Position of the body's origin (length).
    pub position: [f64; 3],
    /// Unit quaternion `x y z w`.
    pub rotation: [f64; 4],
    /// The object's mesh file, as written in the `.sim` file.
    pub filename: String,
}

impl FrameRecord {
    /// The frame's output record, one [`FluidFrame`] per fluid and one [`ObjectFrame`]
    /// per object (its origin, rotation `x y z w`, `UniformScale`, and the mesh
    /// [`object_mesh_filename`] names).
    pub fn from_snapshot(snapshot: &Snapshot, world: &World) -> FrameRecord {
        let s = snapshot;
        let f32x3 = |v: &[f64; 3]| [v[0] as f32, v[1] as f32, v[2] as f32];
        let fluids = world
            .entities
            .iter()
            .filter(|e| e.kind == EntityKind::Fluid)
            .map(|e| {
                let r = e.first as usize..(e.first + e.count) as usize;
                FluidFrame {
                    name: e.name.clone(),
                    positions: s.positions[r.clone()].iter().map(f32x3).collect(),
                    velocities: s.velocities[r].iter().map(f32x3).collect(),
                    first_id: e.first,
                }
            })
            .collect();
        FrameRecord {
            number: s.frame,
            time: s.frame as f64 * world.frame_time(),
            fluids,
            objects: world
                .bodies
                .iter()
                .zip(&s.bodies)
                .map(|(b, s)| ObjectFrame {
                    name: b.body.name.clone(),
                    uniform_scale: b.uniform_scale,
                    position: s.origin,
                    rotation: s.rotation,
                    filename: object_mesh_filename(&world.scene.name, &b.body.name),
                })
                .collect(),
        }
    }
}
