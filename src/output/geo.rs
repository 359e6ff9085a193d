//! The `<SceneName>Geo/` folder: each object's mesh, written once per run before frame 0
//! so that the `.sim` files' `Filename` (`<SceneName>Geo/<ObjectName>.obj`, see
//! [`crate::output::layout::object_mesh_filename`]) names a file that exists.
//!
//! Entry point: [`write_object_meshes`]. Meshes are object space, unscaled (a viewer
//! applies the frame's `UniformScale`, then `Rotation`, then `Position`), coordinates in
//! the scene's length unit; each file is written atomically (a temporary name, then a
//! rename), like the frames.

use super::error::OutputError;
use super::layout::OutputLayout;
use super::writer::write_atomic;
use crate::geometry::mesh::{Mesh, write_obj};

/// Writes `meshes` (object name, mesh) as `<geo dir>/<name>.obj`, creating the folder.
/// Returns the files and bytes written. Errors name the object and the file; an object
/// name that cannot be a file name is refused ([`OutputError::InvalidName`]).
pub fn write_object_meshes(
    layout: &OutputLayout,
    meshes: &[(&str, &Mesh)],
) -> Result<(u64, u64), OutputError> {
    if meshes.is_empty() {
        return Ok((0, 0));
    }
    let dir = layout.geo_dir();
    std::fs::create_dir_all(dir).map_err(|source| OutputError::CreateDir {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut bytes = 0;
    for (name, mesh) in meshes {
        super::layout::check_file_component(name)?;
        let path = dir.join(format!("{name}.obj"));
        bytes += write_atomic(&path, 0, layout.sync(), |f| {
            let mut w = std::io::BufWriter::new(f);
            write_obj(mesh, &mut w)?;
            std::io::Write::flush(&mut w)
        })
        .map_err(|e| match e {
            OutputError::Write { path, source, .. } => OutputError::Geometry {
                object: name.to_string(),
                path,
                source,
            },
            other => other,
        })?;
    }
    Ok((meshes.len() as u64, bytes))
}
