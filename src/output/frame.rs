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
    /// Empty: particle `k` has id `first_id + k`. Otherwise (a pouring run, issue 26)
    /// the id of each particle, ascending: `ids[k]` is particle `k`'s `particleId`.
    pub ids: Vec<u32>,
}

impl FluidFrame {
    /// The `particleId` of the fluid's particle `k`.
    pub fn id(&self, k: usize) -> u64 {
        match self.ids.get(k) {
            Some(&i) => u64::from(i),
            None => u64::from(self.first_id) + k as u64,
        }
    }

    /// The largest `particleId` of the frame, if any particle.
    pub fn last_id(&self) -> Option<u64> {
        self.positions.len().checked_sub(1).map(|k| self.id(k))
    }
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
    /// [`from_snapshot`](Self::from_snapshot), consuming the snapshot: its `f64` arrays
    /// are converted from the end, a block at a time, each block's memory returned as
    /// soon as it is converted ([`convert_freeing`]), so the conversion never holds
    /// more than the snapshot's 48 bytes a particle (plus one block) at once (part of
    /// the run's peak, see [`crate::backend::memory`]).
    pub fn from_snapshot_owned(snapshot: Snapshot, world: &World) -> FrameRecord {
        if snapshot.live.is_some() {
            return Self::from_snapshot(&snapshot, world);
        }
        let Snapshot {
            frame,
            mut positions,
            mut velocities,
            bodies,
            live: _,
        } = snapshot;
        let fluids: Vec<_> = world
            .entities
            .iter()
            .filter(|e| e.kind == EntityKind::Fluid)
            .collect();
        // Fluids come first and in order (`World::entities`): the last fluid's range
        // is the tail once the objects' particles are dropped.
        let convert = |all: &mut Vec<[f64; 3]>| -> Vec<Vec<[f32; 3]>> {
            let mut out: Vec<Vec<[f32; 3]>> = vec![Vec::new(); fluids.len()];
            for (k, e) in fluids.iter().enumerate().rev() {
                let end = ((e.first + e.count) as usize).min(all.len());
                all.truncate(end);
                out[k] = convert_freeing(all, (e.first as usize).min(end));
            }
            *all = Vec::new();
            out
        };
        let pos = convert(&mut positions);
        let vel = convert(&mut velocities);
        let fluids = fluids
            .iter()
            .zip(pos.into_iter().zip(vel))
            .map(|(e, (positions, velocities))| FluidFrame {
                name: e.name.clone(),
                positions,
                velocities,
                first_id: e.first,
                ids: Vec::new(),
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
    /// positions and velocities), before it exists.
    pub fn bytes_for(particles: usize) -> u64 {
        crate::backend::memory::FRAME_BYTES_PER_PARTICLE * particles as u64
    }

    /// The frame's output record, one [`FluidFrame`] per fluid and one [`ObjectFrame`]
    /// per object (its origin, rotation `x y z w`, `UniformScale`, and the mesh
    /// [`object_mesh_filename`] names).
    pub fn from_snapshot(snapshot: &Snapshot, world: &World) -> FrameRecord {
        let s = snapshot;
        let f32x3 = |v: &[f64; 3]| [v[0] as f32, v[1] as f32, v[2] as f32];
        if let Some(live) = &s.live {
            let mut fluids: Vec<FluidFrame> = world
                .entities
                .iter()
                .filter(|e| e.kind == EntityKind::Fluid)
                .map(|e| FluidFrame {
                    name: e.name.clone(),
                    positions: Vec::new(),
                    velocities: Vec::new(),
                    first_id: e.first,
                    ids: Vec::new(),
                })
                .collect();
            for (k, (&id, &e)) in live.ids.iter().zip(&live.entities).enumerate() {
                if let Some(f) = fluids.get_mut(e as usize) {
                    f.positions.push(f32x3(&s.positions[k]));
                    f.velocities.push(f32x3(&s.velocities[k]));
                    f.ids.push(id);
                }
            }
            return FrameRecord {
                number: s.frame,
                time: s.frame as f64 * world.frame_time(),
                fluids,
                objects: object_frames(world, &s.bodies),
            };
        }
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
                    ids: Vec::new(),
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

/// Elements converted between two releases of [`convert_freeing`]'s source: 65 536
/// (1.5 MiB of `f64` triples).
const CONVERT_BLOCK: usize = 1 << 16;

/// Converts `src[start..]` to `f32` and removes it from `src`, from the end a block at a
/// time, shrinking `src`'s allocation after each block so that its memory goes back to
/// the allocator (and, for large arrays, the system) while the `f32` copy fills. The
/// copy starts as zeroed memory, which the system maps only where it is written.
pub fn convert_freeing(src: &mut Vec<[f64; 3]>, start: usize) -> Vec<[f32; 3]> {
    let start = start.min(src.len());
    let n = src.len() - start;
    let mut out = vec![[0.0f32; 3]; n];
    let mut end = src.len();
    while end > start {
        let lo = end.saturating_sub(CONVERT_BLOCK).max(start);
        for (o, v) in out[lo - start..end - start].iter_mut().zip(&src[lo..end]) {
            *o = [v[0] as f32, v[1] as f32, v[2] as f32];
        }
        src.truncate(lo);
        src.shrink_to_fit();
        end = lo;
    }
    out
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

#[cfg(test)]
mod tests {
    use super::convert_freeing;

    #[test]
    fn convert_freeing_converts_the_tail_and_removes_it() {
        for (n, start) in [(0, 0), (1, 0), (5, 2), (70_001, 3), (200_000, 131_073)] {
            let src: Vec<[f64; 3]> = (0..n)
                .map(|i| [i as f64 * 0.5, -(i as f64), 1.0 / (i as f64 + 1.0)])
                .collect();
            let mut v = src.clone();
            let out = convert_freeing(&mut v, start);
            assert_eq!(v, src[..start], "n {n} start {start}: the head stays");
            assert_eq!(out.len(), n - start);
            for (o, s) in out.iter().zip(&src[start..]) {
                assert_eq!(
                    *o,
                    [s[0] as f32, s[1] as f32, s[2] as f32],
                    "n {n} start {start}"
                );
            }
        }
    }
}
