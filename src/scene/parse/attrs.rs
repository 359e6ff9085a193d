//! Pass 2, attributes: every attribute checked against [`params::PARAMS`] (unknown
//! attribute, value kind, range, default).

use super::error::{AttributeError, Result, SceneError};
use super::source::Source;
use super::tree::{Node, RawAttr};
use crate::scene::generate;
use crate::scene::params::{self, DefaultValue as ParamDefault, Param, Value};

/// The attributes of one element, checked against [`params::PARAMS`].
pub(super) struct Attrs<'a> {
    pub(super) src: &'a Source<'a>,
    pub(super) node: &'a Node,
    pub(super) label: String,
}

impl<'a> Attrs<'a> {
    /// Checks that every attribute of `node` is declared for its element.
    pub(super) fn new(src: &'a Source<'a>, node: &'a Node) -> Result<Self> {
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

    pub(super) fn raw(&self, name: &str) -> Option<&'a RawAttr> {
        self.node.attr(name)
    }

    /// An error about attribute `name` (at the attribute if present, else the element).
    pub(super) fn err(&self, name: &str, message: impl Into<String>) -> SceneError {
        let raw = self.raw(name);
        SceneError::Attribute(Box::new(AttributeError {
            at: self.src.loc(raw.map_or(self.node.offset, |a| a.offset)),
            element: self.label.clone(),
            attribute: name.to_string(),
            value: raw.map(|a| a.value.clone()),
            message: message.into(),
        }))
    }

    pub(super) fn element_err(&self, message: impl Into<String>) -> SceneError {
        self.src
            .element_err(self.node.offset, self.label.clone(), message)
    }

    pub(super) fn param(&self, name: &str) -> Result<&'static Param> {
        params::lookup(&self.node.name, name).ok_or_else(|| {
            self.element_err(format!(
                "internal error: parameter `{name}` is not declared"
            ))
        })
    }

    pub(super) fn missing(&self, name: &str, why: &str) -> SceneError {
        let rule = self
            .param(name)
            .map(|p| params::kind_rule(&p.kind))
            .unwrap_or_default();
        self.err(name, format!("missing required attribute{why} ({rule})"))
    }

    /// The attribute's value if present, validated by its declared kind.
    pub(super) fn opt(&self, name: &str) -> Result<Option<Value>> {
        let param = self.param(name)?;
        match self.raw(name) {
            None => Ok(None),
            Some(a) => params::parse_value(&param.kind, &a.value)
                .map(Some)
                .map_err(|rule| self.err(name, rule)),
        }
    }

    /// The attribute's value, or its declared default.
    pub(super) fn get(&self, name: &str) -> Result<Value> {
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

    pub(super) fn kind_err(&self, name: &str) -> SceneError {
        self.element_err(format!("internal error: `{name}` has an unexpected kind"))
    }

    pub(super) fn f64(&self, name: &str) -> Result<f64> {
        match self.get(name)? {
            Value::Float(x) => Ok(x),
            _ => Err(self.kind_err(name)),
        }
    }
    pub(super) fn opt_f64(&self, name: &str) -> Result<Option<f64>> {
        match self.opt(name)? {
            None => Ok(None),
            Some(Value::Float(x)) => Ok(Some(x)),
            Some(_) => Err(self.kind_err(name)),
        }
    }
    pub(super) fn vec3(&self, name: &str) -> Result<[f64; 3]> {
        match self.get(name)? {
            Value::Vec3(v) => Ok(v),
            _ => Err(self.kind_err(name)),
        }
    }
    pub(super) fn bool(&self, name: &str) -> Result<bool> {
        match self.get(name)? {
            Value::Bool(b) => Ok(b),
            _ => Err(self.kind_err(name)),
        }
    }
    pub(super) fn u64(&self, name: &str) -> Result<u64> {
        match self.get(name)? {
            Value::Int(n) => Ok(n),
            _ => Err(self.kind_err(name)),
        }
    }
    pub(super) fn opt_u64(&self, name: &str) -> Result<Option<u64>> {
        match self.opt(name)? {
            None => Ok(None),
            Some(Value::Int(n)) => Ok(Some(n)),
            Some(_) => Err(self.kind_err(name)),
        }
    }
    pub(super) fn u32(&self, name: &str) -> Result<u32> {
        let n = self.u64(name)?;
        u32::try_from(n).map_err(|_| self.err(name, "must fit in 32 bits"))
    }
    pub(super) fn string(&self, name: &str) -> Result<String> {
        match self.get(name)? {
            Value::Text(s) => Ok(s),
            _ => Err(self.kind_err(name)),
        }
    }
    pub(super) fn opt_string(&self, name: &str) -> Result<Option<String>> {
        match self.opt(name)? {
            None => Ok(None),
            Some(Value::Text(s)) => Ok(Some(s)),
            Some(_) => Err(self.kind_err(name)),
        }
    }

    /// Refuses attribute `name` if present: it does not apply (`why`).
    pub(super) fn forbid(&self, name: &str, why: &str) -> Result<()> {
        match self.raw(name) {
            Some(_) => Err(self.err(name, format!("does not apply: {why}"))),
            None => Ok(()),
        }
    }

    /// `MinimumForce <= MaximumForce`, naming both values.
    pub(super) fn check_clamp(&self, min: f64, max: f64) -> Result<()> {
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

/// A generator's `Packing` (validated against its declared words by [`Attrs::string`]).
pub(super) fn packing(g: &Attrs) -> Result<generate::Packing> {
    let word = g.string("Packing")?;
    generate::Packing::from_word(&word).ok_or_else(|| g.kind_err("Packing"))
}
