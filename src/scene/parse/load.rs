//! The entry points (the top layer): reading a file or text through pass 1 ([`read_tree`])
//! and pass 2 ([`build_scene`]), and the look-ups on a parsed tree that other modules ask
//! for (where an object is declared, which files a scene names).

use std::path::{Path, PathBuf};

use super::elements::build_scene;
use super::error::{Result, SceneError, value_part};
use super::source::{Source, resolve};
use super::tree::{Node, read_tree};
use crate::scene::desc::SceneDesc;

/// Reads and validates a `.scene` file.
pub fn load_scene(path: &Path) -> Result<SceneDesc> {
    let bytes = std::fs::read(path).map_err(|source| SceneError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    match std::str::from_utf8(&bytes) {
        Ok(text) => parse_scene_str(text, path),
        Err(e) => {
            let valid = &bytes[..e.valid_up_to()];
            // The valid prefix is UTF-8, so the position can be computed on it.
            let text = String::from_utf8_lossy(valid);
            let src = Source::new(&text, path);
            Err(SceneError::Encoding {
                at: src.loc(text.len()),
            })
        }
    }
}

/// Parses and validates scene text. `path` names the file in messages, gives the default
/// scene `Name` (its stem) and the folder that relative OBJ `Filename`s are resolved
/// against; it is not opened.
pub fn parse_scene_str(text: &str, path: &Path) -> Result<SceneDesc> {
    let src = Source::new(text, path);
    let root = read_tree(&src)?;
    build_scene(&src, &root)
}

/// Where object `name` is declared in the scene file at `path`, for errors found after
/// parsing (its mesh, its voxelization, its inertia): `file:line:column: <Object
/// Name="…"> attribute `Filename` = "…"` (or `Shape`), or `None` if the file no longer
/// parses or holds no such object.
pub fn object_context(path: &Path, name: &str) -> Option<String> {
    object_attr_context(path, name, &["Filename", "Shape"])
}

/// Like [`object_context`], pointing at the first of `attributes` the object gives (at
/// the element when it gives none of them).
pub fn object_attr_context(path: &Path, name: &str, attributes: &[&str]) -> Option<String> {
    let text = std::fs::read_to_string(path).ok()?;
    let src = Source::new(&text, path);
    let root = read_tree(&src).ok()?;
    let node = root
        .children
        .iter()
        .find(|c| c.name == "Object" && c.attr("Name").is_some_and(|a| a.value == name))?;
    let attr = attributes.iter().find_map(|k| node.attr(k));
    Some(match attr {
        Some(a) => format!(
            "{}: {} attribute `{}`{}",
            src.loc(a.offset),
            node.label(),
            a.key,
            value_part(&Some(a.value.clone()))
        ),
        None => format!("{}: {}", src.loc(node.offset), node.label()),
    })
}

/// The input files scene text names, in document order: each `<Object Filename>` and
/// each fluid's `<Mesh Filename>`, as written (`post.obj`) and resolved against the
/// scene file's folder (what the loader opens). `None` when the text is not a
/// well-formed scene (then nothing loads it either).
pub fn referenced_files(text: &str, path: &Path) -> Option<Vec<(String, PathBuf)>> {
    fn walk(src: &Source, node: &Node, out: &mut Vec<(String, PathBuf)>) {
        if (node.name == "Object" || node.name == "Mesh")
            && let Some(a) = node.attr("Filename")
        {
            out.push((a.value.clone(), resolve(src, &a.value)));
        }
        for c in &node.children {
            walk(src, c, out);
        }
    }
    let src = Source::new(text, path);
    let root = read_tree(&src).ok()?;
    let mut out = Vec::new();
    walk(&src, &root, &mut out);
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::super::tree::attr_offsets;
    use super::*;

    #[test]
    fn referenced_files_are_the_objects_and_the_fluids_meshes() {
        let text = r#"<Scene Name="s"><Fluid Name="a"><Mesh Filename="m/a.obj" Spacing="1"/></Fluid><Object Name="o" Filename="post.obj" ParticleSize="1"/><Object Name="b" Shape="Sphere" Radius="1" ParticleSize="1"/></Scene>"#;
        let files = referenced_files(text, Path::new("d/s.scene")).unwrap();
        assert_eq!(
            files,
            vec![
                ("m/a.obj".to_string(), PathBuf::from("d/m/a.obj")),
                ("post.obj".to_string(), PathBuf::from("d/post.obj")),
            ]
        );
    }

    #[test]
    fn line_and_column() {
        let text = "ab\ncdé\nf";
        let src = Source::new(text, Path::new("x"));
        let l = src.loc(0);
        assert_eq!((l.line, l.column), (1, 1));
        let l = src.loc(3);
        assert_eq!((l.line, l.column), (2, 1));
        let l = src.loc(7); // after "é" (2 bytes)
        assert_eq!((l.line, l.column), (2, 4));
        let l = src.loc(6); // inside "é": back to its start
        assert_eq!((l.line, l.column), (2, 3));
        let l = src.loc(8);
        assert_eq!((l.line, l.column), (3, 1));
        let l = src.loc(1000);
        assert_eq!((l.line, l.column), (3, 2));
    }

    #[test]
    fn attribute_offsets() {
        let t = r#"<Fluid Name="Name" B = 'x"y' C="3">"#;
        let offs = attr_offsets(t, 0, 5, &["Name", "B", "C"]);
        assert_eq!(offs, vec![Some(7), Some(19), Some(29)]);
    }
}
