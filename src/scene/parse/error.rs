//! The parser's errors (layer 0, a leaf): [`Location`] (file:line:column), [`SceneError`]
//! and [`AttributeError`], with the helpers that render offending values in messages.

use std::fmt;
use std::path::PathBuf;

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

pub(super) fn value_part(value: &Option<String>) -> String {
    match value {
        Some(v) => format!(" = {:?}", truncate(v, 80)),
        None => String::new(),
    }
}

pub(super) fn truncate(s: &str, max_chars: usize) -> String {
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

pub(super) type Result<T> = std::result::Result<T, SceneError>;
