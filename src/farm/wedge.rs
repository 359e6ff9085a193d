//! `softsub wedge`: one scene per combination of attribute values.
//!
//! Entry points: [`SetSpec`] (`--set 'Fluid[honey]/@Viscosity=0.2,0.5,1'`, parsed by
//! its `FromStr`), [`set_attribute`] (one edit of a scene's text, everything else
//! kept byte for byte), [`Wedge::build`] (every combination, each variant's text),
//! [`super::manifest::write_wedge`] (the scenes and `manifest.json`).
//!
//! A path is `/`-separated element steps from the root's children down, then `@Attribute`:
//! `Scene/@Frames`, `Environment/@Gravity`, `Fluid[honey]/@Viscosity`,
//! `Fluid[honey]/Box/@Spacing`, `Object[2]/@Mass`. `[x]` picks the child whose `Name` is
//! `x`, or, when `x` is a number and no child is named so, the `x`-th (1-based) child of
//! that element; without `[...]` the step must match exactly one child. Values are
//! comma-separated (a vector value keeps its spaces: `0 -9.81 0,0 -1 0`). Relative
//! `Filename`s are made absolute in every variant, since the variants live in another
//! folder than the scene.

use quick_xml::events::Event;
use quick_xml::reader::Reader;
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// Errors of `softsub wedge`.
#[derive(Debug, thiserror::Error)]
pub enum WedgeError {
    #[error("{what} `{value}`: {rule}")]
    SlurmValue {
        what: &'static str,
        value: String,
        rule: &'static str,
    },
    #[error("--set `{spec}`: {why}")]
    BadSet { spec: String, why: String },
    #[error("--set `{path}`: {why}")]
    NoMatch { path: String, why: String },
    #[error("{}: {source}", .path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("the scene is not well-formed XML at byte {at}: {message}")]
    Xml { at: u64, message: String },
    #[error("variant {index} ({values}) is not a valid scene")]
    Invalid {
        index: usize,
        values: String,
        #[source]
        source: crate::scene::SceneError,
    },
    #[error(
        "the --set lists ({lists} values) give {count} variants: more than the {MAX_VARIANTS} a wedge may have"
    )]
    TooMany { lists: String, count: String },
    #[error(
        "{step}: {variants} variants × {ranges} tasks each (frames 0..={frames}, --frames-per-task {per_task}) is more than the {max} tasks a step may have; raise --frames-per-task",
        max = super::steps::MAX_TASKS
    )]
    TooManyTasks {
        step: &'static str,
        variants: usize,
        ranges: u64,
        frames: u32,
        per_task: u32,
    },
    #[error("--out {}: {why}", .out.display())]
    OutInUse { out: PathBuf, why: String },
    #[error(
        "--set `{second}` sets the same attribute as --set `{first}`: give each attribute once, with all its values in one list"
    )]
    Duplicate { first: String, second: String },
}

/// The most variants one wedge writes.
pub const MAX_VARIANTS: usize = 10_000;

/// One element step of a path: its name and optional `[selector]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Step {
    pub element: String,
    pub select: Option<String>,
}

/// `--set PATH=V1,V2,...`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SetSpec {
    /// The path as written (for names and messages).
    pub path: String,
    pub steps: Vec<Step>,
    pub attribute: String,
    pub values: Vec<String>,
}

/// The byte offset of the first `c` in `s` outside `[...]` selectors.
fn outside_brackets(s: &str, c: char) -> Option<usize> {
    let mut depth = 0usize;
    for (i, ch) in s.char_indices() {
        match ch {
            '[' => depth += 1,
            ']' => depth = depth.saturating_sub(1),
            _ if ch == c && depth == 0 => return Some(i),
            _ => {}
        }
    }
    None
}

/// `s` split at every `c` outside `[...]` selectors.
fn split_outside_brackets(s: &str, c: char) -> Vec<&str> {
    let mut out = Vec::new();
    let mut rest = s;
    while let Some(i) = outside_brackets(rest, c) {
        out.push(&rest[..i]);
        rest = &rest[i + c.len_utf8()..];
    }
    out.push(rest);
    out
}

impl FromStr for SetSpec {
    type Err = WedgeError;
    fn from_str(spec: &str) -> Result<SetSpec, WedgeError> {
        let bad = |why: &str| WedgeError::BadSet {
            spec: spec.chars().take(200).collect(),
            why: why.to_string(),
        };
        // The path ends at the first `=` outside a `[Name]` selector (a Name may hold
        // `=`, `/` or `@`).
        let (path, values) = outside_brackets(spec, '=')
            .map(|i| (&spec[..i], &spec[i + 1..]))
            .ok_or_else(|| bad("expected PATH=V1,V2,... (e.g. Fluid[honey]/@Viscosity=0.2,0.5)"))?;
        let path = path.trim();
        let mut parts = split_outside_brackets(path, '/');
        let attribute = parts
            .pop()
            .and_then(|a| a.strip_prefix('@'))
            .filter(|_| !parts.is_empty())
            .ok_or_else(|| bad("the path must end with /@Attribute"))?;
        if attribute.is_empty() || !attribute.chars().all(|c| c.is_ascii_alphanumeric()) {
            return Err(bad("the attribute name must be letters and digits"));
        }
        let mut steps = Vec::new();
        for s in parts {
            let (element, select) = match s.split_once('[') {
                Some((e, rest)) => {
                    let sel = rest
                        .strip_suffix(']')
                        .filter(|sel| !sel.contains(['[', ']']))
                        .ok_or_else(|| {
                            bad("a `[` without its `]` (one `[Name]` or `[index]` a step)")
                        })?;
                    (e, Some(sel.to_string()))
                }
                None => (s, None),
            };
            if element.is_empty() || !element.chars().all(|c| c.is_ascii_alphanumeric()) {
                return Err(bad("an element name must be letters and digits"));
            }
            steps.push(Step {
                element: element.to_string(),
                select,
            });
        }
        // `Scene/...` names the root itself.
        if steps
            .first()
            .is_some_and(|s| s.element == "Scene" && s.select.is_none())
        {
            steps.remove(0);
        }
        let values: Vec<String> = values.split(',').map(|v| v.trim().to_string()).collect();
        if values.iter().any(String::is_empty) {
            return Err(bad("an empty value in the list"));
        }
        Ok(SetSpec {
            path: path.to_string(),
            steps,
            attribute: attribute.to_string(),
            values,
        })
    }
}

/// An element of the scene text: its name, `Name` and `Filename` values, the byte span
/// of its start tag and of each attribute's raw value (as quick-xml read them),
/// children.
#[derive(Debug)]
struct El {
    name: String,
    name_attr: Option<String>,
    filename: Option<String>,
    tag: (usize, usize),
    /// `(attribute, span of its raw value between the quotes)`, in the tag's order.
    attrs: Vec<(String, (usize, usize))>,
    children: Vec<El>,
}

/// The byte span of `part` inside `text` (`part` is a slice quick-xml borrowed from it).
fn span_in(text: &str, part: &str) -> Option<(usize, usize)> {
    let start = (part.as_ptr() as usize).checked_sub(text.as_ptr() as usize)?;
    let end = start.checked_add(part.len())?;
    (text.get(start..end) == Some(part)).then_some((start, end))
}

fn read_elements(text: &str) -> Result<El, WedgeError> {
    let mut reader = Reader::from_str(text);
    let mut stack: Vec<El> = Vec::new();
    let mut root = None;
    loop {
        let start = reader.buffer_position() as usize;
        let ev = reader.read_event().map_err(|e| WedgeError::Xml {
            at: reader.error_position(),
            message: e.to_string(),
        })?;
        let end = reader.buffer_position() as usize;
        let empty = matches!(ev, Event::Empty(_));
        match ev {
            Event::Start(e) | Event::Empty(e) => {
                let xml = |at: usize, message: String| WedgeError::Xml {
                    at: at as u64,
                    message,
                };
                let mut attrs = Vec::new();
                let (mut name_attr, mut filename) = (None, None);
                for a in e.attributes() {
                    let a = a.map_err(|err| xml(start, err.to_string()))?;
                    let key = a.key.as_ref().to_string();
                    let span = span_in(text, &a.value).ok_or_else(|| {
                        xml(
                            start,
                            format!("attribute {key}: value not found in the text"),
                        )
                    })?;
                    let value = a
                        .normalized_value(quick_xml::XmlVersion::Implicit1_0)
                        .map_err(|err| xml(start, format!("attribute {key}: {err}")))?
                        .into_owned();
                    match key.as_str() {
                        "Name" => name_attr = Some(value),
                        "Filename" => filename = Some(value),
                        _ => {}
                    }
                    attrs.push((key, span));
                }
                let el = El {
                    name: e.name().as_ref().to_string(),
                    name_attr,
                    filename,
                    tag: (start, end),
                    attrs,
                    children: Vec::new(),
                };
                if empty {
                    match stack.last_mut() {
                        Some(p) => p.children.push(el),
                        None => root = Some(el),
                    }
                } else {
                    stack.push(el);
                }
            }
            Event::End(_) => {
                if let Some(el) = stack.pop() {
                    match stack.last_mut() {
                        Some(p) => p.children.push(el),
                        None => root = Some(el),
                    }
                }
            }
            Event::Eof => break,
            _ => {}
        }
    }
    root.ok_or(WedgeError::Xml {
        at: 0,
        message: "no root element".into(),
    })
}

fn find<'a>(root: &'a El, spec: &SetSpec) -> Result<&'a El, WedgeError> {
    let no = |why: String| WedgeError::NoMatch {
        path: spec.path.clone(),
        why,
    };
    let mut el = root;
    for step in &spec.steps {
        let same: Vec<&El> = el
            .children
            .iter()
            .filter(|c| c.name == step.element)
            .collect();
        let picked: Vec<&El> = match &step.select {
            None => same.clone(),
            Some(sel) => {
                let named: Vec<&El> = same
                    .iter()
                    .copied()
                    .filter(|c| c.name_attr.as_deref() == Some(sel.as_str()))
                    .collect();
                match (named.is_empty(), sel.parse::<usize>()) {
                    (true, Ok(n)) if n >= 1 => same.get(n - 1).copied().into_iter().collect(),
                    _ => named,
                }
            }
        };
        el = match picked.as_slice() {
            [one] => one,
            [] => {
                let names: Vec<String> = same
                    .iter()
                    .map(|c| c.name_attr.clone().unwrap_or_else(|| "(no Name)".into()))
                    .collect();
                return Err(no(format!(
                    "no <{}> matches here (present: {})",
                    step.element,
                    if names.is_empty() {
                        "none".into()
                    } else {
                        names.join(", ")
                    }
                )));
            }
            many => {
                return Err(no(format!(
                    "{} <{}> elements match; pick one with [Name] or [index]",
                    many.len(),
                    step.element
                )));
            }
        };
    }
    Ok(el)
}

fn escape(v: &str) -> String {
    v.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('"', "&quot;")
        .replace('\'', "&apos;")
}

/// Sets `attribute` of `el` (read from `text`) to `value`: its raw value, between the
/// quotes quick-xml found, is replaced, or, when the tag has none, the attribute is added
/// before the tag's end. Everything else is kept byte for byte; text inside another
/// attribute's value is never touched.
fn set_in_element(text: &str, el: &El, attribute: &str, value: &str) -> String {
    let value = escape(value);
    if let Some((_, (vs, ve))) = el.attrs.iter().find(|(k, _)| k == attribute) {
        // The raw value is quoted with `"` or `'`; an escaped `"` reads back in either.
        return format!("{}{}{}", &text[..*vs], value, &text[*ve..]);
    }
    let t = &text[el.tag.0..el.tag.1];
    let close = if t.ends_with("/>") { 2 } else { 1 };
    let at = el.tag.1 - close;
    format!(
        "{} {attribute}=\"{value}\"{}",
        text[..at].trim_end(),
        &text[at..]
    )
}

/// `text` with the element at `spec`'s path given `attribute = value`.
pub fn set_attribute(text: &str, spec: &SetSpec, value: &str) -> Result<String, WedgeError> {
    let root = read_elements(text)?;
    let el = find(&root, spec)?;
    Ok(set_in_element(text, el, &spec.attribute, value))
}

/// Makes every relative `Filename` absolute against `folder`.
fn absolute_filenames(text: &str, folder: &Path) -> Result<String, WedgeError> {
    fn collect<'a>(el: &'a El, out: &mut Vec<&'a El>) {
        out.push(el);
        for c in &el.children {
            collect(c, out);
        }
    }
    let root = read_elements(text)?;
    let mut all = Vec::new();
    collect(&root, &mut all);
    // Edit from the end so earlier spans stay valid.
    all.sort_by_key(|e| std::cmp::Reverse(e.tag.0));
    let mut out = text.to_string();
    for el in all {
        if let Some(f) = &el.filename
            && Path::new(f).is_relative()
        {
            let abs = folder.join(f);
            out = set_in_element(&out, el, "Filename", &abs.to_string_lossy());
        }
    }
    Ok(out)
}

/// One variant of a wedge.
#[derive(Debug, Clone, PartialEq)]
pub struct Variant {
    pub index: usize,
    /// `(path, value)` of each `--set`, in order.
    pub values: Vec<(String, String)>,
    pub text: String,
    /// The variant's `Frames`.
    pub frames: u32,
}

/// Every combination of the `--set` values (the last `--set` varies fastest).
#[derive(Debug, Clone)]
pub struct Wedge {
    pub scene: PathBuf,
    pub sets: Vec<SetSpec>,
    pub variants: Vec<Variant>,
}

impl Wedge {
    /// Reads `scene`, builds every variant and checks each parses (so a bad value fails
    /// the wedge, located, before anything is written or submitted).
    pub fn build(scene: &Path, sets: Vec<SetSpec>) -> Result<Wedge, WedgeError> {
        let text = std::fs::read_to_string(scene).map_err(|source| WedgeError::Io {
            path: scene.to_path_buf(),
            source,
        })?;
        // The product of the value counts, checked: past MAX_VARIANTS it stops growing
        // (so a wedge of many long lists never overflows).
        let mut count: u128 = 1;
        for s in &sets {
            count = count.saturating_mul(s.values.len() as u128);
        }
        if count > MAX_VARIANTS as u128 {
            let lists: String = sets
                .iter()
                .map(|s| s.values.len().to_string())
                .collect::<Vec<_>>()
                .join(" × ")
                .chars()
                .take(200)
                .collect();
            let count = if count == u128::MAX {
                format!("more than {}", u128::MAX)
            } else {
                count.to_string()
            };
            return Err(WedgeError::TooMany { lists, count });
        }
        let count = count as usize;
        let folder = scene.parent().map(Path::to_path_buf).unwrap_or_default();
        let folder = std::fs::canonicalize(if folder.as_os_str().is_empty() {
            Path::new(".")
        } else {
            &folder
        })
        .map_err(|source| WedgeError::Io {
            path: folder.clone(),
            source,
        })?;
        let base = absolute_filenames(&text, &folder)?;
        // Two `--set`s of one attribute (by the same path or another that picks the same
        // element) would overwrite each other in every variant.
        let root = read_elements(&base)?;
        let mut targets: Vec<((usize, &str), &str)> = Vec::new();
        for s in &sets {
            let target = (find(&root, s)?.tag.0, s.attribute.as_str());
            if let Some((_, first)) = targets.iter().find(|(t, _)| *t == target) {
                return Err(WedgeError::Duplicate {
                    first: (*first).to_string(),
                    second: s.path.clone(),
                });
            }
            targets.push((target, &s.path));
        }
        let mut variants = Vec::with_capacity(count);
        for index in 0..count {
            let mut rest = index;
            let mut picks = vec![0; sets.len()];
            for (k, s) in sets.iter().enumerate().rev() {
                picks[k] = rest % s.values.len();
                rest /= s.values.len();
            }
            let mut t = base.clone();
            let mut values = Vec::new();
            for (s, &p) in sets.iter().zip(&picks) {
                t = set_attribute(&t, s, &s.values[p])?;
                values.push((s.path.clone(), s.values[p].clone()));
            }
            // A `--set` of a `Filename` is relative to the scene's folder, as the scene's
            // own are; the variant lives in another folder.
            let t = absolute_filenames(&t, &folder)?;
            let desc = values
                .iter()
                .map(|(p, v)| format!("{p}={v}"))
                .collect::<Vec<_>>()
                .join(", ");
            let name = format!("variant-{index}.scene");
            let parsed = crate::scene::parse_scene_str(&t, Path::new(&name)).map_err(|source| {
                WedgeError::Invalid {
                    index,
                    values: desc,
                    source,
                }
            })?;
            variants.push(Variant {
                index,
                values,
                text: t,
                frames: parsed.frames,
            });
        }
        Ok(Wedge {
            scene: scene.to_path_buf(),
            sets,
            variants,
        })
    }

    /// The file stem every variant's name starts with.
    pub fn stem(&self) -> String {
        self.scene
            .file_stem()
            .map_or("scene".into(), |s| s.to_string_lossy().into_owned())
    }

    /// The width of the variant numbers (at least 3 digits).
    pub fn digits(&self) -> usize {
        self.variants
            .len()
            .saturating_sub(1)
            .to_string()
            .len()
            .max(3)
    }

    /// `<stem>_<index>`.
    pub fn variant_name(&self, index: usize) -> String {
        format!("{}_{index:0width$}", self.stem(), width = self.digits())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SCENE: &str = r#"<Scene Name="w" Frames="4">
  <Environment Width="10" Height="10" Depth="10" Gravity="0 -9.81 0"/>
  <Fluid Name="honey" Viscosity="0.8"><Box Min="0 0 0" Max="1 1 1" Spacing="0.5"/></Fluid>
  <Fluid Name="oil"><Box Min="2 0 0" Max="3 1 1" Spacing="0.5"/></Fluid>
</Scene>"#;

    #[test]
    fn paths_parse() {
        let s: SetSpec = "Fluid[honey]/Box/@Spacing=0.25, 0.5".parse().unwrap();
        assert_eq!(s.steps.len(), 2);
        assert_eq!(s.steps[0].select.as_deref(), Some("honey"));
        assert_eq!(s.attribute, "Spacing");
        assert_eq!(s.values, vec!["0.25", "0.5"]);
        let s: SetSpec = "Scene/@Frames=1,2".parse().unwrap();
        assert!(s.steps.is_empty());
        // A Name may hold `=`, `/` and `@`: the path ends at the first `=` outside `[...]`.
        let s: SetSpec = "Fluid[a=b/@c]/Box/@Spacing=1,2".parse().unwrap();
        assert_eq!(s.steps[0].select.as_deref(), Some("a=b/@c"));
        assert_eq!((s.steps.len(), s.attribute.as_str()), (2, "Spacing"));
        assert_eq!(s.values, vec!["1", "2"]);
        for bad in [
            "Fluid/@",
            "Fluid[honey/@X=1",
            "@X=1",
            "Fluid/@X=",
            "Fluid/@X=1,,2",
            "Fluid",
            "Fluid[a[b]]/@X=1",
            "Fluid[a/@X=1",
        ] {
            assert!(bad.parse::<SetSpec>().is_err(), "{bad}");
        }
    }

    #[test]
    fn set_replaces_adds_and_keeps_the_rest() {
        let set = |p: &str, v: &str| set_attribute(SCENE, &p.parse::<SetSpec>().unwrap(), v);
        let t = set("Fluid[honey]/@Viscosity=x", "0.2").unwrap();
        assert_eq!(t, SCENE.replace(r#"Viscosity="0.8""#, r#"Viscosity="0.2""#));
        let t = set("Fluid[oil]/@Viscosity=x", "1").unwrap();
        assert!(t.contains(r#"<Fluid Name="oil" Viscosity="1">"#), "{t}");
        let t = set("Scene/@Frames=x", "9").unwrap();
        assert!(t.starts_with(r#"<Scene Name="w" Frames="9">"#), "{t}");
        let t = set("Fluid[2]/Box/@Spacing=x", "0.25").unwrap();
        assert!(t.contains(r#"Max="3 1 1" Spacing="0.25"/>"#), "{t}");
        let t = set("Environment/@Gravity=x", "a<b&\"").unwrap();
        assert!(t.contains(r#"Gravity="a&lt;b&amp;&quot;""#), "{t}");
        assert!(
            set("Fluid/@Viscosity=x", "1")
                .unwrap_err()
                .to_string()
                .contains("2 <Fluid>")
        );
        assert!(
            set("Fluid[mud]/@Viscosity=x", "1")
                .unwrap_err()
                .to_string()
                .contains("honey, oil")
        );
    }

    #[test]
    fn the_attribute_is_edited_not_look_alike_text_in_another_value() {
        let scene = r#"<Scene Name="w" Frames="4"><Fluid Name="a Viscosity='5' Spacing=x" Viscosity='0.5'><Box Min="0 0 0" Max="1 1 1" Spacing="0.5"/></Fluid></Scene>"#;
        let set = |p: &str, v: &str| set_attribute(scene, &p.parse::<SetSpec>().unwrap(), v);
        let t = set("Fluid[1]/@Viscosity=x", "0.9").unwrap();
        assert_eq!(t, scene.replace("Viscosity='0.5'", "Viscosity='0.9'"));
        let t = set("Fluid[1]/@Spacing=x", "it's").unwrap();
        assert!(t.contains(r#"Viscosity='0.5' Spacing="it&apos;s">"#), "{t}");
    }

    #[test]
    fn one_attribute_twice_and_too_many_variants_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("w.scene");
        std::fs::write(&p, SCENE).unwrap();
        let sets = vec![
            "Fluid[honey]/@Viscosity=0.1,0.2".parse().unwrap(),
            "Fluid[1]/@Viscosity=0.3".parse().unwrap(),
        ];
        let e = Wedge::build(&p, sets).unwrap_err();
        assert!(matches!(e, WedgeError::Duplicate { .. }), "{e}");
        let many: Vec<SetSpec> = (0..130)
            .map(|_| "Scene/@Frames=1,2".parse().unwrap())
            .collect();
        let e = Wedge::build(&p, many).unwrap_err();
        assert!(
            e.to_string().contains(&format!("more than {}", u128::MAX)),
            "{e}"
        );
    }

    #[test]
    fn every_combination_once_and_bad_values_located() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("w.scene");
        std::fs::write(&p, SCENE).unwrap();
        let sets = vec![
            "Fluid[honey]/@Viscosity=0.1,0.2,0.3".parse().unwrap(),
            "Scene/@Frames=5,6".parse().unwrap(),
        ];
        let w = Wedge::build(&p, sets).unwrap();
        assert_eq!(w.variants.len(), 6);
        assert_eq!(w.variants[1].values[1].1, "6");
        assert_eq!(w.variants[5].values[0].1, "0.3");
        assert_eq!(w.variants[5].frames, 6);
        assert_eq!(w.variant_name(5), "w_005");
        let bad = vec!["Fluid[honey]/@Viscosity=0.1,-2".parse().unwrap()];
        let e = Wedge::build(&p, bad).unwrap_err();
        assert!(matches!(e, WedgeError::Invalid { index: 1, .. }), "{e}");
    }

    #[test]
    fn a_set_filename_is_made_absolute_like_the_scenes_own() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("w.scene");
        let scene = SCENE.replace(
            "</Scene>",
            r#"<Object Name="post" Filename="a.obj" ParticleSize="0.5"/></Scene>"#,
        );
        std::fs::write(&p, scene).unwrap();
        let sets = vec![
            "Object[post]/@Filename=b.obj,/elsewhere/c.obj"
                .parse()
                .unwrap(),
        ];
        let w = Wedge::build(&p, sets).unwrap();
        let folder = std::fs::canonicalize(dir.path()).unwrap();
        let b = folder.join("b.obj");
        assert!(
            w.variants[0]
                .text
                .contains(&format!("Filename=\"{}\"", b.display())),
            "{}",
            w.variants[0].text
        );
        assert!(
            w.variants[1]
                .text
                .contains(r#"Filename="/elsewhere/c.obj""#)
        );
    }
}
