//! Pass 1: `quick-xml` events to a small tree of elements, checking well-formedness and
//! the element structure (unknown, misplaced and duplicate elements).

use quick_xml::XmlVersion;
use quick_xml::errors::IllFormedError;
use quick_xml::events::Event;
use quick_xml::events::attributes::AttrError;
use quick_xml::reader::Reader;

use super::error::{Result, SceneError, truncate};
use super::source::Source;
use crate::scene::params::{self, Multiplicity};

#[derive(Debug)]
pub(super) struct RawAttr {
    pub(super) key: String,
    pub(super) value: String,
    pub(super) offset: usize,
}

#[derive(Debug)]
pub(super) struct Node {
    pub(super) name: String,
    pub(super) offset: usize,
    pub(super) attrs: Vec<RawAttr>,
    pub(super) children: Vec<Node>,
    /// Text runs (byte offset of the run, raw text): only kept for text elements.
    pub(super) text: Vec<(usize, String)>,
}

impl Node {
    pub(super) fn attr(&self, key: &str) -> Option<&RawAttr> {
        self.attrs.iter().find(|a| a.key == key)
    }

    /// The element as a tag for messages: `<Fluid Name="honey">`, `<Pair A="a" B="b">`.
    pub(super) fn label(&self) -> String {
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
pub(super) fn attr_offsets(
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

pub(super) fn read_tree(src: &Source) -> Result<Node> {
    let (body, base) = strip_bom(src)?;
    let mut reader = Reader::from_str(body);
    // XML 1.0 (production 15) forbids `--` inside a comment and a comment ending in
    // `-`; quick-xml checks that only when asked.
    reader.config_mut().check_comments = true;
    let mut stack: Vec<Node> = Vec::new();
    let mut root: Option<Node> = None;
    loop {
        let start = base + reader.buffer_position() as usize;
        let event = match reader.read_event() {
            Ok(e) => e,
            Err(e) => {
                let at = base + reader.error_position() as usize;
                return Err(read_error(src, start, at, e));
            }
        };
        let end = base + reader.buffer_position() as usize;
        match event {
            Event::Start(e) => stack.push(open_element(src, &stack, root.is_some(), &e, start)?),
            Event::Empty(e) => {
                let node = open_element(src, &stack, root.is_some(), &e, start)?;
                attach(&mut stack, &mut root, node);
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
                text_run(src, &mut stack, &event, start, end)?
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

/// The text after a UTF-8 byte order mark, and the mark's length. quick-xml drops a
/// mark without counting it in its positions: every position is shifted by its length.
fn strip_bom<'t>(src: &Source<'t>) -> Result<(&'t str, usize)> {
    let body = src.text.strip_prefix('\u{feff}').unwrap_or(src.text);
    let base = src.text.len() - body.len();
    if base > 0 && body.starts_with('\u{feff}') {
        return Err(src.xml_err(
            base,
            "a second byte order mark (U+FEFF): a file starts with at most one; remove the extra one",
        ));
    }
    Ok((body, base))
}

/// quick-xml's error `e` for the event starting at `start` (its own position: `at`).
fn read_error(src: &Source, start: usize, at: usize, e: quick_xml::Error) -> SceneError {
    match e {
        quick_xml::Error::IllFormed(IllFormedError::DoubleHyphenInComment) => {
            // quick-xml's position is the comment's start for a second `--`: find the
            // first one after `<!--` ourselves.
            let hyphens = src
                .text
                .get(start + 4..)
                .and_then(|t| t.find("--"))
                .map_or(start, |k| start + 4 + k);
            src.xml_err(
                hyphens,
                "`--` inside a comment: XML forbids two hyphens in a row between `<!--` \
                 and `-->` (and a `-` just before `-->`), so other XML tools refuse the \
                 file; reword it (e.g. write an option `--substeps` as `substeps`)",
            )
        }
        e => {
            // quick-xml quotes the offending text (a mismatched end tag's name may run
            // for lines): keep messages short.
            let message = truncate(&e.to_string().replace('\n', "\\n"), 200);
            src.xml_err(at, message)
        }
    }
}

/// The element `e` opened at `start`, checked against its place (the root must be the
/// one `<Scene>`; a child must be one its parent, the top of `stack`, takes), with its
/// attributes (well-formed, no `<`, normalized) and their positions.
fn open_element(
    src: &Source,
    stack: &[Node],
    have_root: bool,
    e: &quick_xml::events::BytesStart<'_>,
    start: usize,
) -> Result<Node> {
    let name = e.name().as_ref().to_string();
    match stack.last() {
        None if have_root => {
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
        // XML 1.0 (AttValue) forbids a literal `<` in an attribute value; quick-xml
        // lets it through.
        if attr.value.contains('<') {
            return Err(src.xml_err(
                start,
                format!(
                    "in <{name}> attribute `{key}`: a value must not contain `<` (write `&lt;`); the file is not well-formed XML"
                ),
            ));
        }
        let value = attr
            .normalized_value(XmlVersion::Implicit1_0)
            .map_err(|err| src.xml_err(start, format!("in <{name}> attribute `{key}`: {err}")))?;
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
    Ok(Node {
        name,
        offset: start,
        attrs,
        children: Vec::new(),
        text: Vec::new(),
    })
}

/// A run of text (`start..end` in the source, an event of text, CDATA or an entity
/// reference): kept by a text element, refused elsewhere unless blank.
fn text_run(
    src: &Source,
    stack: &mut [Node],
    event: &Event<'_>,
    start: usize,
    end: usize,
) -> Result<()> {
    let raw = src.text.get(start..end).unwrap_or("");
    let (content, offset) = match event {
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
    if let (true, Some(n)) = (in_text_element, stack.last_mut()) {
        n.text.push((offset, content.to_string()));
    }
    Ok(())
}

/// A malformed attribute, positioned in the source (quick-xml's positions are relative
/// to the tag's content, which starts after `<`).
pub(super) fn attr_error(
    src: &Source,
    tag_start: usize,
    name: &str,
    err: &AttrError,
) -> SceneError {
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
        AttrError::Duplicated(p, first) => {
            let key: String = src
                .text
                .get(at(*p)..)
                .unwrap_or("")
                .chars()
                .take_while(|c| !c.is_whitespace() && *c != '=')
                .take(80)
                .collect();
            (
                at(*p),
                format!(
                    "duplicate attribute `{key}` (first at column {})",
                    src.loc(at(*first)).column
                ),
            )
        }
    };
    src.xml_err(pos, format!("in <{name}>: {what}"))
}

pub(super) fn attach(stack: &mut [Node], root: &mut Option<Node>, node: Node) {
    match stack.last_mut() {
        Some(parent) => parent.children.push(node),
        None => *root = Some(node),
    }
}

/// Is `<name>` allowed (once more) inside `parent`?
pub(super) fn check_child(src: &Source, parent: &Node, name: &str, offset: usize) -> Result<()> {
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
