//! What one recorded frame holds: [`FrameRecord`] (built from a solver's
//! [`Snapshot`] by [`FrameRecord::from_snapshot`], or by [`FrameRecord::from_snapshot_owned`]
//! which frees the snapshot as it converts), [`FluidFrame`], [`ObjectFrame`].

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
    /// [`from_snapshot`](Self::from_snapshot), consuming the snapshot: its f64 positions
    /// (24 bytes a particle) are freed once converted, before the velocities are
    /// converted, so the conversion holds at most 48 + 12 bytes a particle at once
    /// instead of 48 + 24 (part of the run's peak, see [`crate::backend::memory`]).
    pub fn from_snapshot_owned(snapshot: Snapshot, world: &World) -> FrameRecord {
        let f32x3 = |v: &[f64; 3]| [v[0] as f32, v[1] as f32, v[2] as f32];
        let Snapshot {
            frame,
            positions,
            velocities,
            bodies,
        } = snapshot;
        let fluids: Vec<_> = world
            .entities
            .iter()
            .filter(|e| e.kind == EntityKind::Fluid)
            .collect();
        let range = |e: &crate::world::Entity| e.first as usize..(e.first + e.count) as usize;
        let mut pos: Vec<Vec<[f32; 3]>> = fluids
            .iter()
            .map(|e| positions[range(e)].iter().map(f32x3).collect())
            .collect();
        drop(positions);
        let mut vel: Vec<Vec<[f32; 3]>> = fluids
            .iter()
            .map(|e| velocities[range(e)].iter().map(f32x3).collect())
            .collect();
        drop(velocities);
        let fluids = fluids
            .iter()
            .zip(pos.drain(..).zip(vel.drain(..)))
            .map(|(e, (positions, velocities))| FluidFrame {
                name: e.name.clone(),
                positions,
                velocities,
                first_id: e.first,
            })
            .collect();
        FrameRecord {
            number: frame,
            time: frame as f64 * world.frame_time(),
            fluids,
            objects: object_frames(world, &bodies),
        }
    }

    /// Bytes a record of `particles` fluid particles takes in memory (24 each: `f32`
    /// positions and velocities), [`FrameRecord::heap_bytes`] before it exists.
    pub fn bytes_for(particles: usize) -> u64 {
        crate::backend::memory::FRAME_BYTES_PER_PARTICLE * particles as u64
    }

    /// Bytes the record's particle arrays take in memory (24 a fluid particle).
    pub fn heap_bytes(&self) -> u64 {
        self.fluids
            .iter()
            .map(|f| ((f.positions.len() + f.velocities.len()) * 12) as u64)
            .sum()
    }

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
            objects: object_frames(world, &s.bodies),
        }
    }
}

/// One [`ObjectFrame`] per body of `world`, where `bodies` says it is.
fn object_frames(
    world: &World,
    bodies: &[crate::backend::rigid_pass::BodyState],
) -> Vec<ObjectFrame> {
    world
        .bodies
        .iter()
        .zip(bodies)
        .map(|(b, s)| ObjectFrame {
            name: b.body.name.clone(),
            uniform_scale: b.uniform_scale,
            position: s.origin,
            rotation: s.rotation,
            filename: object_mesh_filename(&world.scene.name, &b.body.name),
        })
        .collect()
}
