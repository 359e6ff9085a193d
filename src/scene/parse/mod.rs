//! The `.scene` parser: XML text to a validated [`SceneDesc`].
//!
//! Entry points: [`load_scene`] (read a file) and [`parse_scene_str`] (parse text; the
//! path is only used in messages, for the default scene `Name` (the file stem) and to
//! resolve relative OBJ `Filename`s against the scene file's folder);
//! [`referenced_files`] (the input files a scene names, for a run's fingerprint). Errors are
//! [`SceneError`]s whose messages read
//! ``scenes/honey.scene:7:3: <Fluid Name="honey"> attribute `Viscosity` = "-1": must be >= 0``.
//!
//! It works in two passes:
//! 1. `quick-xml` events to a small tree, checking well-formedness and the element
//!    structure ([`params::ELEMENTS`]: unknown, misplaced and duplicate elements) and
//!    remembering the byte offset of every element, attribute and text run;
//! 2. the tree to a [`SceneDesc`]: every attribute is checked against
//!    [`params::PARAMS`] (unknown attribute, value kind, range, default), then the
//!    cross-attribute rules (`MinimumForce <= MaximumForce`, `Filename` xor `Shape`,
//!    particle counts, names, pairs, every fluid particle starting inside the
//!    container: [`EnvironmentDesc::outside`], reported at the `<Particles>` or
//!    generator element that made it).
//!
//! Choices where the contract is silent (also in the parameter table):
//! - `FluidFluid` / `FluidObject`: every attribute left out takes the value of
//!   [`InteractionsDesc::default()`] for that element. With `Function="LennardJones"`,
//!   `Amplitude` and `FiniteDistance` are required (there is no global Lennard-Jones
//!   default).
//! - `Pair`: every attribute left out takes the value of the interaction it overrides:
//!   `FluidFluid` (as given in this file) for two different fluids, `FluidObject` for a
//!   fluid and an object, the fluid's own function (damping 0) for `A == B` naming a
//!   fluid. If its `Function` differs from the overridden one's, that function's own
//!   parameters are required. A `Pair` between two objects is refused (objects collide
//!   by impulses, there is no force function to override), as is one between an object
//!   and itself.
//! - An attribute that does not apply (`Amplitude` with a Linear function, `Radius` on a
//!   `Shape="Box"`, `Width` with `Filename`) is an error rather than silently ignored.
//! - Names (`Scene/@Name`, `Fluid/@Name`, `Object/@Name`) must be non-empty and contain
//!   no `/`, `\` or control characters: they become file names.
//! - Non-whitespace text is only allowed inside `<Particles>`.
//! - Every fluid particle must start inside the container (the walls' rule: centres in
//!   `[min, max]`, ends included, sizes not counted); a dynamic object's particles too,
//!   checked where they are made (`crate::world::World::from_scene`). A static object
//!   may stand through a wall: the walls never act on it.

use std::collections::HashMap;
use std::fmt;
use std::path::{Path, PathBuf};

use quick_xml::XmlVersion;
use quick_xml::errors::IllFormedError;
use quick_xml::events::Event;
use quick_xml::events::attributes::AttrError;
use quick_xml::reader::Reader;

use super::desc::{
    CameraDesc, EnvironmentDesc, FluidDesc, ForceFunctionDesc, FunctionShape, InteractionDesc,
    InteractionsDesc, ObjectDesc, ObjectShape, PairDesc, SceneDesc,
};
use super::generate::{self, MAX_SCENE_PARTICLES};
use super::params::{self, DefaultValue as ParamDefault, Multiplicity, Param, Value};

mod attrs;
mod elements;
mod pour;
mod source;
mod surface;
mod tree;

use attrs::*;
use elements::*;
use source::*;
use surface::*;
use tree::*;

/// A place in a scene file: path, 1-based line and 1-based column (in characters).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Location {
    pub path: PathBuf,
    pub line: u32,
    pub column: u32,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}:{}", self.path.display(), self.line, self.column)
    }
}

/// Why a scene could not be loaded. Every variant but [`SceneError::Io`] carries the
/// [`Location`] of the problem.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The file could not be read.
    #[error("{}: cannot read scene file: {source}", .path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The file is not UTF-8 (`at`: the first bad byte).
    #[error("{at}: the scene file is not valid UTF-8")]
    Encoding { at: Location },
    /// The text is not well-formed XML.
    #[error("{at}: XML error: {message}")]
    Xml { at: Location, message: String },
    /// A structural or cross-attribute problem of an element. `element` is rendered as a
    /// tag, e.g. `<Fluid Name="honey">`.
    #[error("{at}: {element}: {message}")]
    Element {
        at: Location,
        element: String,
        message: String,
    },
    /// A bad, unknown or missing attribute (boxed to keep `Result`s small).
    #[error("{0}")]
    Attribute(Box<AttributeError>),
}

/// A bad, unknown or missing attribute: see [`SceneError::Attribute`].
#[derive(Debug, thiserror::Error)]
#[error("{at}: {element} attribute `{attribute}`{}: {message}", value_part(.value))]
pub struct AttributeError {
    pub at: Location,
    /// The element as a tag, e.g. `<Fluid Name="honey">`.
    pub element: String,
    pub attribute: String,
    /// The offending text, if there is one (`None`: missing or unknown attribute).
    pub value: Option<String>,
    /// The rule broken.
    pub message: String,
}

fn value_part(value: &Option<String>) -> String {
    match value {
        Some(v) => format!(" = {:?}", truncate(v, 80)),
        None => String::new(),
    }
}

fn truncate(s: &str, max_chars: usize) -> String {
    if s.chars().count() <= max_chars {
        s.to_string()
    } else {
        let mut t: String = s.chars().take(max_chars).collect();
        t.push('…');
        t
    }
}

impl SceneError {
    /// Where the problem is (`None` for I/O errors).
    pub fn location(&self) -> Option<&Location> {
        match self {
            SceneError::Io { .. } => None,
            SceneError::Encoding { at }
            | SceneError::Xml { at, .. }
            | SceneError::Element { at, .. } => Some(at),
            SceneError::Attribute(a) => Some(&a.at),
        }
    }
    /// 1-based line of the problem (`None` for I/O errors).
    pub fn line(&self) -> Option<usize> {
        self.location().map(|l| l.line as usize)
    }
    /// 1-based column of the problem (`None` for I/O errors).
    pub fn column(&self) -> Option<usize> {
        self.location().map(|l| l.column as usize)
    }
}

type Result<T> = std::result::Result<T, SceneError>;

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
            out.push((a.value.clone(), elements::resolve(src, &a.value)));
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
