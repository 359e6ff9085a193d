//! The `.scene` parser: XML text to a validated [`SceneDesc`].
//!
//! Entry points: [`load_scene`] (read a file) and [`parse_scene_str`] (parse text; the
//! path is only used in messages, for the default scene `Name` (the file stem) and to
//! resolve relative OBJ `Filename`s against the scene file's folder). Errors are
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
//!    particle counts, names, pairs).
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

use std::collections::HashMap;
use std::fmt;
use std::path::{Path, PathBuf};

use quick_xml::XmlVersion;
use quick_xml::events::Event;
use quick_xml::events::attributes::AttrError;
use quick_xml::reader::Reader;

use super::generate::{self, MAX_SCENE_PARTICLES};
use super::params::{self, DefaultValue as ParamDefault, Multiplicity, Param, Value};
use super::{
    CameraDesc, EnvironmentDesc, FluidDesc, ForceFunctionDesc, FunctionShape, InteractionDesc,
    InteractionsDesc, ObjectDesc, ObjectShape, PairDesc, SceneDesc,
};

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

// ------------------------------------------------------------------ source positions

struct Source<'a> {
    text: &'a str,
    path: &'a Path,
    line_starts: Vec<usize>,
}

impl<'a> Source<'a> {
    fn new(text: &'a str, path: &'a Path) -> Self {
        let mut line_starts = vec![0];
        line_starts.extend(text.match_indices('\n').map(|(i, _)| i + 1));
        Source {
            text,
            path,
            line_starts,
        }
    }

    /// 1-based line and column (in characters) of a byte offset.
    fn loc(&self, offset: usize) -> Location {
        let mut offset = offset.min(self.text.len());
        while offset > 0 && !self.text.is_char_boundary(offset) {
            offset -= 1;
        }
        let line = self.line_starts.partition_point(|&s| s <= offset).max(1);
        let start = self.line_starts[line - 1];
        let column = self
            .text
            .get(start..offset)
            .map_or(1, |s| s.chars().count() + 1);
        Location {
            path: self.path.to_path_buf(),
            line: u32::try_from(line).unwrap_or(u32::MAX),
            column: u32::try_from(column).unwrap_or(u32::MAX),
        }
    }

    fn xml_err(&self, offset: usize, message: impl Into<String>) -> SceneError {
        SceneError::Xml {
            at: self.loc(offset),
            message: message.into(),
        }
    }

    fn element_err(
        &self,
        offset: usize,
        element: String,
        message: impl Into<String>,
    ) -> SceneError {
        SceneError::Element {
            at: self.loc(offset),
            element,
            message: message.into(),
        }
    }
}

// ------------------------------------------------------------------ pass 1: the tree

#[derive(Debug)]
struct RawAttr {
    key: String,
    value: String,
    offset: usize,
}

#[derive(Debug)]
struct Node {
    name: String,
    offset: usize,
    attrs: Vec<RawAttr>,
    children: Vec<Node>,
    /// Text runs (byte offset of the run, raw text): only kept for text elements.
    text: Vec<(usize, String)>,
}

impl Node {
    fn attr(&self, key: &str) -> Option<&RawAttr> {
        self.attrs.iter().find(|a| a.key == key)
    }

    /// The element as a tag for messages: `<Fluid Name="honey">`, `<Pair A="a" B="b">`.
    fn label(&self) -> String {
        let mut s = format!("<{}", self.name);
        let keys: &[&str] = if self.name == "Pair" {
            &["A", "B"]
        } else {
            &["Name"]
        };
        for k in keys {
            if let Some(a) = self.attr(k) {
                s.push_str(&format!(" {}={:?}", k, truncate(&a.value, 40)));
            }
        }
        s.push('>');
        s
    }
}

/// Byte offsets of each attribute key in the tag text `<name a="1" b='2'>` starting at
/// `tag_start`, in order; `None` once the scan loses track (then the element's offset
/// is used).
fn attr_offsets(
    text: &str,
    tag_start: usize,
    name_len: usize,
    keys: &[&str],
) -> Vec<Option<usize>> {
    let bytes = text.as_bytes();
    let mut cur = tag_start + 1 + name_len;
    let mut out = Vec::with_capacity(keys.len());
    let skip_ws = |mut i: usize| {
        while i < bytes.len() && bytes[i].is_ascii_whitespace() {
            i += 1;
        }
        i
    };
    let mut lost = false;
    for key in keys {
        if lost {
            out.push(None);
            continue;
        }
        let k = skip_ws(cur);
        if !text.get(k..).is_some_and(|t| t.starts_with(key)) {
            lost = true;
            out.push(None);
            continue;
        }
        out.push(Some(k));
        let mut i = skip_ws(k + key.len());
        if bytes.get(i) != Some(&b'=') {
            lost = true;
            continue;
        }
        i = skip_ws(i + 1);
        let Some(&quote) = bytes.get(i) else {
            lost = true;
            continue;
        };
        match text.get(i + 1..).and_then(|t| t.find(quote as char)) {
            Some(end) if quote == b'"' || quote == b'\'' => cur = i + 1 + end + 1,
            _ => lost = true,
        }
    }
    out
}

fn read_tree(src: &Source) -> Result<Node> {
    // quick-xml drops a UTF-8 byte order mark without counting it in its positions:
    // strip it here and shift every position by its length.
    let body = src.text.strip_prefix('\u{feff}').unwrap_or(src.text);
    let base = src.text.len() - body.len();
    let mut reader = Reader::from_str(body);
    let mut stack: Vec<Node> = Vec::new();
    let mut root: Option<Node> = None;
    loop {
        let start = base + reader.buffer_position() as usize;
        let event = match reader.read_event() {
            Ok(e) => e,
            Err(e) => {
                return Err(src.xml_err(base + reader.error_position() as usize, e.to_string()));
            }
        };
        let end = base + reader.buffer_position() as usize;
        let is_empty = matches!(event, Event::Empty(_));
        match event {
            Event::Start(e) | Event::Empty(e) => {
                let name = e.name().as_ref().to_string();
                let parent = stack.last();
                match parent {
                    None if root.is_some() => {
                        return Err(src.xml_err(
                            start,
                            format!("a second root element <{name}>: only one <Scene> is allowed"),
                        ));
                    }
                    None if name != "Scene" => {
                        return Err(src.element_err(
                            start,
                            format!("<{name}>"),
                            "the root element must be <Scene>",
                        ));
                    }
                    None => {}
                    Some(parent) => check_child(src, parent, &name, start)?,
                }
                let mut raw = Vec::new();
                for attr in e.attributes() {
                    let attr = attr.map_err(|err| attr_error(src, start, &name, &err))?;
                    let key = attr.key.as_ref().to_string();
                    let value = attr
                        .normalized_value(XmlVersion::Implicit1_0)
                        .map_err(|err| {
                            src.xml_err(start, format!("in <{name}> attribute `{key}`: {err}"))
                        })?;
                    raw.push((key, value.into_owned()));
                }
                let keys: Vec<&str> = raw.iter().map(|(k, _)| k.as_str()).collect();
                let offsets = attr_offsets(src.text, start, name.len(), &keys);
                let attrs = raw
                    .into_iter()
                    .zip(offsets)
                    .map(|((key, value), off)| RawAttr {
                        key,
                        value,
                        offset: off.unwrap_or(start),
                    })
                    .collect();
                let node = Node {
                    name,
                    offset: start,
                    attrs,
                    children: Vec::new(),
                    text: Vec::new(),
                };
                if is_empty {
                    attach(&mut stack, &mut root, node);
                } else {
                    stack.push(node);
                }
            }
            Event::End(_) => {
                // quick-xml checks that the end tag matches the open one.
                if let Some(node) = stack.pop() {
                    attach(&mut stack, &mut root, node);
                } else {
                    return Err(src.xml_err(start, "end tag without a start tag"));
                }
            }
            Event::Text(_) | Event::CData(_) | Event::GeneralRef(_) => {
                let raw = src.text.get(start..end).unwrap_or("");
                let (content, offset) = match &event {
                    Event::CData(_) => {
                        let inner = raw
                            .strip_prefix("<![CDATA[")
                            .and_then(|r| r.strip_suffix("]]>"));
                        (inner.unwrap_or(""), start + 9)
                    }
                    _ => (raw, start),
                };
                let in_text_element = stack
                    .last()
                    .and_then(|n| params::element(&n.name))
                    .is_some_and(|d| d.text);
                let blank = content
                    .chars()
                    .all(|c| c.is_whitespace() || c == '\u{feff}');
                let is_ref = matches!(event, Event::GeneralRef(_));
                if is_ref || (!blank && !in_text_element) {
                    {
                        let where_ = match stack.last() {
                            Some(n) => format!("inside <{}>", n.name),
                            None => "outside the root element".to_string(),
                        };
                        return Err(src.xml_err(
                            start,
                            format!(
                                "unexpected text {:?} {where_}",
                                truncate(content.trim(), 40)
                            ),
                        ));
                    }
                }
                if let (true, Some(n)) = (in_text_element, stack.last_mut()) {
                    n.text.push((offset, content.to_string()));
                }
            }
            Event::Comment(_) | Event::Decl(_) | Event::PI(_) | Event::DocType(_) => {}
            Event::Eof => {
                if let Some(open) = stack.last() {
                    return Err(src.xml_err(
                        src.text.len(),
                        format!(
                            "unexpected end of file: <{}> (opened at line {}) is not closed",
                            open.name,
                            src.loc(open.offset).line
                        ),
                    ));
                }
                break;
            }
        }
    }
    root.ok_or_else(|| src.xml_err(0, "no root element: a scene file holds one <Scene> element"))
}

/// A malformed attribute, positioned in the source (quick-xml's positions are relative
/// to the tag's content, which starts after `<`).
fn attr_error(src: &Source, tag_start: usize, name: &str, err: &AttrError) -> SceneError {
    let at = |p: usize| tag_start + 1 + p;
    let (pos, what) = match err {
        AttrError::ExpectedEq(p) => (at(*p), "expected `=` after the attribute name".to_string()),
        AttrError::ExpectedValue(p) => (at(*p), "expected a quoted value after `=`".to_string()),
        AttrError::UnquotedValue(p) => (
            at(*p),
            "attribute values must be enclosed in `\"` or `'`".to_string(),
        ),
        AttrError::ExpectedQuote(p, q) => (
            at(*p),
            format!("expected the closing quote `{}`", *q as char),
        ),
        AttrError::Duplicated(p, first) => (
            at(*p),
            format!(
                "duplicate attribute (first at column {})",
                src.loc(at(*first)).column
            ),
        ),
    };
    src.xml_err(pos, format!("in <{name}>: {what}"))
}

fn attach(stack: &mut [Node], root: &mut Option<Node>, node: Node) {
    match stack.last_mut() {
        Some(parent) => parent.children.push(node),
        None => *root = Some(node),
    }
}

/// Is `<name>` allowed (once more) inside `parent`?
fn check_child(src: &Source, parent: &Node, name: &str, offset: usize) -> Result<()> {
    let decl = params::element(name).filter(|d| d.parent == Some(parent.name.as_str()));
    let Some(decl) = decl else {
        let allowed: Vec<String> = params::children_of(&parent.name)
            .map(|d| format!("<{}>", d.name))
            .collect();
        let allowed = if allowed.is_empty() {
            "none".to_string()
        } else {
            allowed.join(", ")
        };
        return Err(src.element_err(
            offset,
            format!("<{name}>"),
            format!(
                "unknown element inside {} (allowed: {allowed})",
                parent.label()
            ),
        ));
    };
    if decl.multiplicity == Multiplicity::AtMostOne
        && let Some(first) = parent.children.iter().find(|c| c.name == name)
    {
        return Err(src.element_err(
            offset,
            format!("<{name}>"),
            format!(
                "duplicate element: at most one <{name}> inside <{}> (the first is at line {})",
                parent.name,
                src.loc(first.offset).line
            ),
        ));
    }
    Ok(())
}

// ------------------------------------------------------------------ pass 2: attributes

/// The attributes of one element, checked against [`params::PARAMS`].
struct Attrs<'a> {
    src: &'a Source<'a>,
    node: &'a Node,
    label: String,
}

impl<'a> Attrs<'a> {
    /// Checks that every attribute of `node` is declared for its element.
    fn new(src: &'a Source<'a>, node: &'a Node) -> Result<Self> {
        let label = node.label();
        for a in &node.attrs {
            if params::lookup(&node.name, &a.key).is_none() {
                let known: Vec<&str> = params::params_of(&node.name).map(|p| p.name).collect();
                let known = if known.is_empty() {
                    format!("<{}> takes no attributes", node.name)
                } else {
                    format!("known: {}", known.join(", "))
                };
                return Err(SceneError::Attribute(Box::new(AttributeError {
                    at: src.loc(a.offset),
                    element: label,
                    attribute: a.key.clone(),
                    value: None,
                    message: format!("unknown attribute ({known})"),
                })));
            }
        }
        Ok(Attrs { src, node, label })
    }

    fn raw(&self, name: &str) -> Option<&'a RawAttr> {
        self.node.attr(name)
    }

    /// An error about attribute `name` (at the attribute if present, else the element).
    fn err(&self, name: &str, message: impl Into<String>) -> SceneError {
        let raw = self.raw(name);
        SceneError::Attribute(Box::new(AttributeError {
            at: self.src.loc(raw.map_or(self.node.offset, |a| a.offset)),
            element: self.label.clone(),
            attribute: name.to_string(),
            value: raw.map(|a| a.value.clone()),
            message: message.into(),
        }))
    }

    fn element_err(&self, message: impl Into<String>) -> SceneError {
        self.src
            .element_err(self.node.offset, self.label.clone(), message)
    }

    fn param(&self, name: &str) -> Result<&'static Param> {
        params::lookup(&self.node.name, name).ok_or_else(|| {
            self.element_err(format!(
                "internal error: parameter `{name}` is not declared"
            ))
        })
    }

    fn missing(&self, name: &str, why: &str) -> SceneError {
        let rule = self
            .param(name)
            .map(|p| params::kind_rule(&p.kind))
            .unwrap_or_default();
        self.err(name, format!("missing required attribute{why} ({rule})"))
    }

    /// The attribute's value if present, validated by its declared kind.
    fn opt(&self, name: &str) -> Result<Option<Value>> {
        let param = self.param(name)?;
        match self.raw(name) {
            None => Ok(None),
            Some(a) => params::parse_value(&param.kind, &a.value)
                .map(Some)
                .map_err(|rule| self.err(name, rule)),
        }
    }

    /// The attribute's value, or its declared default.
    fn get(&self, name: &str) -> Result<Value> {
        if let Some(v) = self.opt(name)? {
            return Ok(v);
        }
        let param = self.param(name)?;
        match param.default {
            ParamDefault::Required => Err(self.missing(name, "")),
            ParamDefault::Value(text) => params::parse_value(&param.kind, text).map_err(|rule| {
                self.err(
                    name,
                    format!("internal error: bad default {text:?}: {rule}"),
                )
            }),
            ParamDefault::Depends(_) => {
                Err(self.element_err(format!("internal error: `{name}` has no fixed default")))
            }
        }
    }

    fn kind_err(&self, name: &str) -> SceneError {
        self.element_err(format!("internal error: `{name}` has an unexpected kind"))
    }

    fn f64(&self, name: &str) -> Result<f64> {
        match self.get(name)? {
            Value::Float(x) => Ok(x),
            _ => Err(self.kind_err(name)),
        }
    }
    fn opt_f64(&self, name: &str) -> Result<Option<f64>> {
        match self.opt(name)? {
            None => Ok(None),
            Some(Value::Float(x)) => Ok(Some(x)),
            Some(_) => Err(self.kind_err(name)),
        }
    }
    fn vec3(&self, name: &str) -> Result<[f64; 3]> {
        match self.get(name)? {
            Value::Vec3(v) => Ok(v),
            _ => Err(self.kind_err(name)),
        }
    }
    fn bool(&self, name: &str) -> Result<bool> {
        match self.get(name)? {
            Value::Bool(b) => Ok(b),
            _ => Err(self.kind_err(name)),
        }
    }
    fn u64(&self, name: &str) -> Result<u64> {
        match self.get(name)? {
            Value::Int(n) => Ok(n),
            _ => Err(self.kind_err(name)),
        }
    }
    fn opt_u64(&self, name: &str) -> Result<Option<u64>> {
        match self.opt(name)? {
            None => Ok(None),
            Some(Value::Int(n)) => Ok(Some(n)),
            Some(_) => Err(self.kind_err(name)),
        }
    }
    fn u32(&self, name: &str) -> Result<u32> {
        let n = self.u64(name)?;
        u32::try_from(n).map_err(|_| self.err(name, "must fit in 32 bits"))
    }
    fn string(&self, name: &str) -> Result<String> {
        match self.get(name)? {
            Value::Text(s) => Ok(s),
            _ => Err(self.kind_err(name)),
        }
    }
    fn opt_string(&self, name: &str) -> Result<Option<String>> {
        match self.opt(name)? {
            None => Ok(None),
            Some(Value::Text(s)) => Ok(Some(s)),
            Some(_) => Err(self.kind_err(name)),
        }
    }

    /// Refuses attribute `name` if present: it does not apply (`why`).
    fn forbid(&self, name: &str, why: &str) -> Result<()> {
        match self.raw(name) {
            Some(_) => Err(self.err(name, format!("does not apply: {why}"))),
            None => Ok(()),
        }
    }

    /// `MinimumForce <= MaximumForce`, naming both values.
    fn check_clamp(&self, min: f64, max: f64) -> Result<()> {
        if min <= max {
            return Ok(());
        }
        let name = if self.raw("MinimumForce").is_some() || self.raw("MaximumForce").is_none() {
            "MinimumForce"
        } else {
            "MaximumForce"
        };
        Err(self.err(
            name,
            format!(
                "MinimumForce ({}) must be <= MaximumForce ({})",
                params::format_number(min),
                params::format_number(max)
            ),
        ))
    }
}

// ------------------------------------------------------------------ pass 2: elements

/// Where a fluid or object name was declared.
struct Entity {
    is_fluid: bool,
    index: usize,
    line: u32,
}

fn build_scene(src: &Source, root: &Node) -> Result<SceneDesc> {
    let a = Attrs::new(src, root)?;
    let name = match a.opt_string("Name")? {
        Some(n) => n,
        None => src
            .path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .filter(|s| !s.is_empty())
            .unwrap_or_else(|| "scene".to_string()),
    };
    let frames_per_second = a.f64("FramesPerSecond")?;
    let frames = a.u32("Frames")?;
    let substeps = a.u32("Substeps")?;

    let mut camera = None;
    let mut environment = None;
    let mut gravity = [0.0, -9.81, 0.0];
    let mut interactions_node = None;
    let mut fluids = Vec::new();
    let mut objects = Vec::new();
    let mut entities: HashMap<String, Entity> = HashMap::new();
    let mut particle_total = 0usize;

    for child in &root.children {
        match child.name.as_str() {
            "Camera" => {
                let c = Attrs::new(src, child)?;
                camera = Some(CameraDesc {
                    eye: c.vec3("Eye")?,
                    vertical_angle: c.f64("VerticalAngle")?,
                    horizontal_angle: c.f64("HorizontalAngle")?,
                });
            }
            "Environment" => {
                let e = Attrs::new(src, child)?;
                environment = Some(EnvironmentDesc {
                    width: e.f64("Width")?,
                    height: e.f64("Height")?,
                    depth: e.f64("Depth")?,
                    reflective: e.bool("Reflective")?,
                    normal_attenuation: e.f64("NormalAttenuation")?,
                    tangent_attenuation: e.f64("TangentAttenuation")?,
                });
                gravity = e.vec3("Gravity")?;
            }
            "Interactions" => {
                Attrs::new(src, child)?;
                interactions_node = Some(child);
            }
            "Fluid" => {
                let fluid = build_fluid(src, child, &mut particle_total)?;
                register(src, child, &fluid.name, true, fluids.len(), &mut entities)?;
                fluids.push(fluid);
            }
            "Object" => {
                let object = build_object(src, child)?;
                register(
                    src,
                    child,
                    &object.name,
                    false,
                    objects.len(),
                    &mut entities,
                )?;
                objects.push(object);
            }
            other => {
                // Pass 1 only lets declared children through.
                return Err(src.element_err(
                    child.offset,
                    format!("<{other}>"),
                    "unexpected element",
                ));
            }
        }
    }

    let interactions = match interactions_node {
        Some(node) => build_interactions(src, node, &fluids, &objects, &entities)?,
        None => InteractionsDesc::default(),
    };

    Ok(SceneDesc {
        name,
        frames_per_second,
        frames,
        substeps,
        camera,
        environment,
        gravity,
        interactions,
        fluids,
        objects,
    })
}

fn register(
    src: &Source,
    node: &Node,
    name: &str,
    is_fluid: bool,
    index: usize,
    entities: &mut HashMap<String, Entity>,
) -> Result<()> {
    if let Some(first) = entities.get(name) {
        let what = if first.is_fluid {
            "a Fluid"
        } else {
            "an Object"
        };
        let a = Attrs {
            src,
            node,
            label: node.label(),
        };
        return Err(a.err(
            "Name",
            format!(
                "duplicate name: {what} named {name:?} is already declared at line {} \
                 (fluid and object names must be unique)",
                first.line
            ),
        ));
    }
    let line = src.loc(node.offset).line;
    entities.insert(
        name.to_string(),
        Entity {
            is_fluid,
            index,
            line,
        },
    );
    Ok(())
}

fn build_fluid(src: &Source, node: &Node, particle_total: &mut usize) -> Result<FluidDesc> {
    let a = Attrs::new(src, node)?;
    let name = a.string("Name")?;
    let interaction_distance = a.f64("InteractionDistance")?;
    let amplitude = a.f64("Amplitude")?;
    let finite_distance = a.f64("FiniteDistance")?;
    let minimum_force = a.f64("MinimumForce")?;
    let maximum_force = a.f64("MaximumForce")?;
    a.check_clamp(minimum_force, maximum_force)?;
    let viscosity = a.f64("Viscosity")?;
    let initial_speed = a.vec3("InitialSpeed")?;
    let particle_size = a.f64("ParticleSize")?;
    let colour = a.vec3("Colour")?;
    let particle_mass = a.f64("ParticleMass")?;
    let declared = a.opt_u64("NumberOfParticles")?;

    let mut positions = Vec::new();
    // The <Particles> text first, wherever it stands among the children.
    let mut from_text = 0usize;
    if let Some(p) = node.children.iter().find(|c| c.name == "Particles") {
        Attrs::new(src, p)?;
        positions = parse_particles(
            src,
            p,
            &a,
            MAX_SCENE_PARTICLES.saturating_sub(*particle_total),
        )?;
        from_text = positions.len();
        if let Some(n) = declared {
            let has_generators = node
                .children
                .iter()
                .any(|c| c.name != "Particles" && c.name != "Surface");
            if !has_generators && n != from_text as u64 {
                return Err(SceneError::Element {
                    at: src.loc(p.offset),
                    element: a.label.clone(),
                    message: format!(
                        "NumberOfParticles = {n} but <Particles> holds {from_text} points"
                    ),
                });
            }
        }
        *particle_total += from_text;
    }
    for g in node.children.iter().filter(|c| c.name != "Particles" && c.name != "Surface") {
        let limit = MAX_SCENE_PARTICLES.saturating_sub(*particle_total);
        let pts = generate_child(src, g, limit)?;
        *particle_total += pts.len();
        positions.extend(pts);
    }
    if let Some(n) = declared
        && n != positions.len() as u64
    {
        return Err(a.err(
            "NumberOfParticles",
            format!(
                "the fluid has {} particles ({from_text} from <Particles>, {} from \
                     generators), not {n}",
                positions.len(),
                positions.len() - from_text
            ),
        ));
    }

    let surface = build_surface(src, node, from_text)?;
    Ok(FluidDesc {
        name,
        function: ForceFunctionDesc {
            shape: FunctionShape::LennardJones {
                amplitude,
                finite_distance,
            },
            distance: interaction_distance,
            minimum_force,
            maximum_force,
        },
        viscosity,
        initial_speed,
        particle_size,
        colour,
        particle_mass,
        positions,
        surface,
    })
}

/// The fluid's `<Surface>` (defaults left as `None`), and the generators' common `Spacing`
/// when every particle comes from generators (`from_text == 0`) sharing one.
fn build_surface(src: &Source, fluid: &Node, from_text: usize) -> Result<crate::scene::SurfaceDesc> {
    let mut out = crate::scene::SurfaceDesc::default();
    if let Some(node) = fluid.children.iter().find(|c| c.name == "Surface") {
        let a = Attrs::new(src, node)?;
        out.radius = a.opt_f64("Radius")?;
        out.cell_size = a.opt_f64("CellSize")?;
        let threshold = a.f64("Threshold")?;
        if threshold <= 0.0 || threshold >= 1.0 {
            return Err(a.err("Threshold", "must be in (0, 1), both ends excluded"));
        }
        out.threshold = Some(threshold);
        out.volume_control = Some(a.bool("VolumeControl")?);
    }
    let mut spacings = Vec::new();
    for g in fluid.children.iter().filter(|c| matches!(c.name.as_str(), "Box" | "Sphere" | "Mesh")) {
        spacings.push(Attrs::new(src, g)?.f64("Spacing")?);
    }
    if from_text == 0 && !spacings.is_empty() && spacings.iter().all(|&s| s == spacings[0]) {
        out.lattice_spacing = Some(spacings[0]);
    }
    Ok(out)
}

/// The numbers of a `<Particles>` element, as points; errors point at the bad token.
fn parse_particles(
    src: &Source,
    node: &Node,
    fluid: &Attrs,
    limit: usize,
) -> Result<Vec<[f64; 3]>> {
    let mut numbers: Vec<f64> = Vec::new();
    for (offset, run) in &node.text {
        let mut rest = run.as_str();
        let mut base = *offset;
        loop {
            let trimmed = rest.trim_start();
            base += rest.len() - trimmed.len();
            if trimmed.is_empty() {
                break;
            }
            let len = trimmed.find(char::is_whitespace).unwrap_or(trimmed.len());
            let token = &trimmed[..len];
            match token.parse::<f64>() {
                Ok(x) if x.is_finite() => numbers.push(x),
                _ => {
                    let rule = if token.parse::<f64>().is_ok() {
                        "must be a finite number (NaN and infinities are refused)"
                    } else {
                        "not a number (numbers use `.` as the decimal point, separated by whitespace)"
                    };
                    return Err(SceneError::Element {
                        at: src.loc(base),
                        element: format!("{} <Particles>", fluid.label),
                        message: format!(
                            "number {} ({:?}): {rule}",
                            numbers.len() + 1,
                            truncate(token, 40)
                        ),
                    });
                }
            }
            if numbers.len() / 3 > limit {
                return Err(src.element_err(
                    node.offset,
                    format!("{} <Particles>", fluid.label),
                    format!("more than the {limit} particles still allowed in a scene"),
                ));
            }
            base += len;
            rest = &trimmed[len..];
        }
    }
    if !numbers.len().is_multiple_of(3) {
        return Err(src.element_err(
            node.offset,
            format!("{} <Particles>", fluid.label),
            format!(
                "holds {} numbers, not a multiple of 3 (x y z per particle)",
                numbers.len()
            ),
        ));
    }
    Ok(numbers
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect())
}

fn generate_child(src: &Source, node: &Node, limit: usize) -> Result<Vec<[f64; 3]>> {
    let g = Attrs::new(src, node)?;
    let wrap = |e: generate::GenerateError| match e {
        generate::GenerateError::MinAboveMax { axis, min, max } => g.err(
            "Min",
            format!(
                "Min must be <= Max on every axis, but on {axis} Min = {} > Max = {}",
                params::format_number(min),
                params::format_number(max)
            ),
        ),
        other => g.element_err(other.to_string()),
    };
    match node.name.as_str() {
        "Box" => {
            let min = g.vec3("Min")?;
            let max = g.vec3("Max")?;
            let spacing = g.f64("Spacing")?;
            let jitter = g.f64("Jitter")?;
            let seed = g.u64("Seed")?;
            generate::box_lattice(min, max, spacing, jitter, seed, limit).map_err(wrap)
        }
        "Sphere" => {
            let center = g.vec3("Center")?;
            let radius = g.f64("Radius")?;
            let spacing = g.f64("Spacing")?;
            let jitter = g.f64("Jitter")?;
            let seed = g.u64("Seed")?;
            generate::sphere_lattice(center, radius, spacing, jitter, seed, limit).map_err(wrap)
        }
        "Mesh" => {
            let filename = resolve(src, &g.string("Filename")?);
            let spacing = g.f64("Spacing")?;
            generate::mesh_fill(&filename, spacing, limit).map_err(wrap)
        }
        other => Err(src.element_err(node.offset, format!("<{other}>"), "unexpected element")),
    }
}

/// An OBJ path resolved against the scene file's folder (not opened).
fn resolve(src: &Source, filename: &str) -> PathBuf {
    match src.path.parent() {
        Some(dir) => dir.join(filename),
        None => PathBuf::from(filename),
    }
}

fn build_object(src: &Source, node: &Node) -> Result<ObjectDesc> {
    let a = Attrs::new(src, node)?;
    let name = a.string("Name")?;
    let filename = a.opt_string("Filename")?;
    let shape_name = a.opt_string("Shape")?;
    let shape = match (filename, shape_name.as_deref()) {
        (Some(_), Some(_)) => {
            return Err(a.err(
                "Shape",
                "an Object takes either Filename or Shape, not both",
            ));
        }
        (None, None) => {
            return Err(a.element_err(
                "missing geometry: give Filename (an OBJ mesh) or Shape (Sphere, Box, Cylinder, Cone)",
            ));
        }
        (Some(f), None) => {
            for dim in ["Radius", "Width", "Height", "Depth"] {
                a.forbid(dim, "the geometry is a mesh (Filename)")?;
            }
            ObjectShape::Mesh {
                filename: resolve(src, &f),
            }
        }
        (None, Some(shape)) => {
            let need = |dim: &str| -> Result<f64> {
                a.opt_f64(dim)?
                    .ok_or_else(|| a.missing(dim, &format!(" with Shape={shape:?}")))
            };
            let why = format!("Shape={shape:?} does not use it");
            match shape {
                "Sphere" => {
                    for dim in ["Width", "Height", "Depth"] {
                        a.forbid(dim, &why)?;
                    }
                    ObjectShape::Sphere {
                        radius: need("Radius")?,
                    }
                }
                "Box" => {
                    a.forbid("Radius", &why)?;
                    ObjectShape::Box {
                        width: need("Width")?,
                        height: need("Height")?,
                        depth: need("Depth")?,
                    }
                }
                "Cylinder" | "Cone" => {
                    for dim in ["Width", "Depth"] {
                        a.forbid(dim, &why)?;
                    }
                    let radius = need("Radius")?;
                    let height = need("Height")?;
                    if shape == "Cone" {
                        ObjectShape::Cone { radius, height }
                    } else {
                        ObjectShape::Cylinder { radius, height }
                    }
                }
                _ => return Err(a.err("Shape", "must be one of Sphere, Box, Cylinder, Cone")),
            }
        }
    };
    Ok(ObjectDesc {
        name,
        shape,
        particle_size: a.f64("ParticleSize")?,
        uniform_scale: a.f64("UniformScale")?,
        initial_position: a.vec3("InitialPosition")?,
        initial_rotation: a.vec3("InitialRotation")?,
        initial_linear_velocity: a.vec3("InitialLinearVelocity")?,
        initial_angular_velocity: a.vec3("InitialAngularVelocity")?,
        normal_attenuation: a.f64("NormalAttenuation")?,
        tangent_attenuation: a.f64("TangentAttenuation")?,
        mass: a.f64("Mass")?,
        is_dynamic: a.bool("IsDynamic")?,
    })
}

fn function_name(shape: &FunctionShape) -> &'static str {
    match shape {
        FunctionShape::Linear { .. } => "Linear",
        FunctionShape::LennardJones { .. } => "LennardJones",
    }
}

/// An interaction element (`FluidFluid`, `FluidObject`, `Pair`): every attribute left
/// out takes `base`'s value; the function's own parameters are required when the
/// function differs from `base`'s. `base_name` says what `base` is, for messages.
fn build_interaction(
    a: &Attrs,
    base: &InteractionDesc,
    base_name: &str,
) -> Result<InteractionDesc> {
    let function = a.opt_string("Function")?;
    let function = function
        .as_deref()
        .unwrap_or(function_name(&base.function.shape));
    let distance = a.opt_f64("Distance")?.unwrap_or(base.function.distance);
    let minimum_force = a
        .opt_f64("MinimumForce")?
        .unwrap_or(base.function.minimum_force);
    let maximum_force = a
        .opt_f64("MaximumForce")?
        .unwrap_or(base.function.maximum_force);
    a.check_clamp(minimum_force, maximum_force)?;
    let damping = a.opt_f64("Damping")?.unwrap_or(base.damping);
    let missing = |name: &str| {
        a.missing(
            name,
            &format!(
                " with Function={function:?} ({base_name} is {})",
                function_name(&base.function.shape)
            ),
        )
    };
    let shape = match function {
        "Linear" => {
            let why = "it belongs to Function=\"LennardJones\", this function is Linear";
            a.forbid("Amplitude", why)?;
            a.forbid("FiniteDistance", why)?;
            let (bi, bs) = match base.function.shape {
                FunctionShape::Linear { intercept, slope } => (Some(intercept), Some(slope)),
                _ => (None, None),
            };
            let intercept = a
                .opt_f64("Intercept")?
                .or(bi)
                .ok_or_else(|| missing("Intercept"))?;
            let slope = a.opt_f64("Slope")?.or(bs).ok_or_else(|| missing("Slope"))?;
            FunctionShape::Linear { intercept, slope }
        }
        "LennardJones" => {
            let why = "it belongs to Function=\"Linear\", this function is LennardJones";
            a.forbid("Intercept", why)?;
            a.forbid("Slope", why)?;
            let (ba, bf) = match base.function.shape {
                FunctionShape::LennardJones {
                    amplitude,
                    finite_distance,
                } => (Some(amplitude), Some(finite_distance)),
                _ => (None, None),
            };
            let amplitude = a
                .opt_f64("Amplitude")?
                .or(ba)
                .ok_or_else(|| missing("Amplitude"))?;
            let finite_distance = a
                .opt_f64("FiniteDistance")?
                .or(bf)
                .ok_or_else(|| missing("FiniteDistance"))?;
            FunctionShape::LennardJones {
                amplitude,
                finite_distance,
            }
        }
        _ => return Err(a.err("Function", "must be one of Linear, LennardJones")),
    };
    Ok(InteractionDesc {
        function: ForceFunctionDesc {
            shape,
            distance,
            minimum_force,
            maximum_force,
        },
        damping,
    })
}

fn build_interactions(
    src: &Source,
    node: &Node,
    fluids: &[FluidDesc],
    objects: &[ObjectDesc],
    entities: &HashMap<String, Entity>,
) -> Result<InteractionsDesc> {
    let defaults = InteractionsDesc::default();
    let mut out = InteractionsDesc::default();
    for child in &node.children {
        let a = Attrs::new(src, child)?;
        match child.name.as_str() {
            "FluidFluid" => {
                out.fluid_fluid =
                    build_interaction(&a, &defaults.fluid_fluid, "the default FluidFluid")?
            }
            "FluidObject" => {
                out.fluid_object =
                    build_interaction(&a, &defaults.fluid_object, "the default FluidObject")?
            }
            _ => {}
        }
    }
    let mut seen: HashMap<(String, String), u32> = HashMap::new();
    for child in node.children.iter().filter(|c| c.name == "Pair") {
        let a = Attrs::new(src, child)?;
        let name_a = a.string("A")?;
        let name_b = a.string("B")?;
        let find = |attr: &str, name: &str| {
            entities.get(name).ok_or_else(|| {
                let mut known: Vec<&str> = fluids
                    .iter()
                    .map(|f| f.name.as_str())
                    .chain(objects.iter().map(|o| o.name.as_str()))
                    .collect();
                known.sort_unstable();
                let known = if known.is_empty() {
                    "the scene declares no fluids or objects".to_string()
                } else {
                    format!("known: {}", known.join(", "))
                };
                a.err(attr, format!("names no Fluid or Object ({known})"))
            })
        };
        let ea = find("A", &name_a)?;
        let eb = find("B", &name_b)?;
        let (base, base_name) = match (ea.is_fluid, eb.is_fluid) {
            (true, true) if name_a == name_b => {
                let own = InteractionDesc {
                    function: fluids[ea.index].function,
                    damping: 0.0,
                };
                (own, "the fluid's own function")
            }
            (true, true) => (out.fluid_fluid, "FluidFluid"),
            (true, false) | (false, true) => (out.fluid_object, "FluidObject"),
            (false, false) if name_a == name_b => {
                return Err(a.err(
                    "B",
                    "a Pair between an object and itself is not allowed: particles of one \
                     object never interact with each other",
                ));
            }
            (false, false) => {
                return Err(a.err(
                    "B",
                    "a Pair between two objects is not supported: objects collide by impulses \
                     (NormalAttenuation, TangentAttenuation), there is no force function to override",
                ));
            }
        };
        let key = if name_a <= name_b {
            (name_a.clone(), name_b.clone())
        } else {
            (name_b.clone(), name_a.clone())
        };
        let line = src.loc(child.offset).line;
        if let Some(first) = seen.get(&key) {
            return Err(a.element_err(format!(
                "duplicate Pair for {{{}, {}}} (the first is at line {first})",
                key.0, key.1
            )));
        }
        seen.insert(key, line);
        let interaction = build_interaction(&a, &base, base_name)?;
        out.pairs.push(PairDesc {
            a: name_a,
            b: name_b,
            interaction,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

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
