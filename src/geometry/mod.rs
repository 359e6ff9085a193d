//! Geometry: triangle meshes (OBJ in and out, primitives) and the thesis's ray-parity
//! voxelization that fills a mesh with particles (§2.2.3). Used by the scene's `<Mesh>`
//! generator and by rigid bodies.
//!
//! Entry points: [`mesh::Mesh`], [`mesh::load_obj`], [`voxelize::voxelize`],
//! [`voxelize::voxelize_file`].

pub mod mesh;
pub mod voxelize;
