//! What the USD stage needs beyond the frames: each fluid's width and colour, each
//! object's mesh and colour, the fluids that get a surface mesh.
//!
//! Entry points: [`StageInfo`] (set on a layout with
//! [`super::layout::OutputLayout::with_stage_info`]), [`StageInfo::from_scene`].

use crate::geometry::mesh::Mesh;
use crate::scene::SceneDesc;

/// One fluid's static look.
#[derive(Debug, Clone, PartialEq)]
pub struct FluidInfo {
    /// The fluid's `Name`.
    pub name: String,
    /// `ParticleSize` (length): each point's `widths` entry.
    pub particle_size: f64,
    /// `Colour` (RGB, 0..1): `primvars:displayColor`.
    pub colour: [f64; 3],
    /// Whether its particle count changes over the run (emitters, sinks, lifespans:
    /// issue 26): its `ids` and `widths` are then time samples of each frame's clip
    /// instead of the topology layer's constants.
    pub changes_count: bool,
}

/// One object's geometry.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectInfo {
    /// The object's `Name`.
    pub name: String,
    /// Its mesh in object space, unscaled (length); `None` when unknown.
    pub mesh: Option<Mesh>,
    /// `Colour` (RGB, 0..1): the mesh's `primvars:displayColor`.
    pub colour: [f64; 3],
}

/// What the stage needs beyond the frames. Matched to a frame's fluids and objects by
/// name; one missing here gets no widths/colour (fluid) or no geometry (object).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StageInfo {
    /// The fluids, in scene order.
    pub fluids: Vec<FluidInfo>,
    /// The objects, in scene order.
    pub objects: Vec<ObjectInfo>,
    /// Fluids that get a `/<Scene>/<Fluid>_surface` mesh (the `surface` format).
    pub surfaced: Vec<String>,
}

impl StageInfo {
    /// From the scene's fluids and the objects' meshes `(name, mesh)`.
    pub fn from_scene(scene: &SceneDesc, meshes: &[(&str, &Mesh)]) -> StageInfo {
        StageInfo {
            fluids: scene
                .fluids
                .iter()
                .enumerate()
                .map(|(k, f)| FluidInfo {
                    name: f.name.clone(),
                    particle_size: f.particle_size,
                    colour: f.colour,
                    changes_count: scene.fluid_changes_count(k),
                })
                .collect(),
            objects: scene
                .objects
                .iter()
                .map(|o| ObjectInfo {
                    name: o.name.clone(),
                    mesh: meshes
                        .iter()
                        .find(|(n, _)| *n == o.name)
                        .map(|(_, m)| (*m).clone()),
                    colour: o.colour,
                })
                .collect(),
            surfaced: Vec::new(),
        }
    }
}
