//! Pass 2, pouring (issue 26): a fluid's `MaxParticles`, `Lifespan` and `<Emitter>`s,
//! the scene's `<Sink>`s and `<Field>`s, with their cross-attribute rules (an attribute
//! that does not apply to the chosen shape or type is refused; directions are not zero;
//! `Start < End`; names in `Fluids` and `Affects` are declared).

use std::collections::HashMap;

use super::attrs::Attrs;
use super::entity::Entity;
use super::error::Result;
use super::source::Source;
use super::tree::Node;
use crate::scene::desc::{
    EmitterDesc, EmitterShape, FieldDesc, FieldType, FieldVolume, PourDesc, SinkDesc, SinkShape,
};
use crate::scene::params;

/// `Direction` or `Normal`, normalised; refused when zero.
fn unit(a: &Attrs, name: &str) -> Result<[f64; 3]> {
    let v = a.vec3(name)?;
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if n.is_nan() || n <= 0.0 || !n.is_finite() {
        return Err(a.err(name, "must not be 0 0 0 (a direction)"));
    }
    Ok([v[0] / n, v[1] / n, v[2] / n])
}

/// `Size`, every edge > 0.
fn size(a: &Attrs) -> Result<[f64; 3]> {
    let s = a.vec3("Size")?;
    if s.iter().any(|&x| x <= 0.0) {
        return Err(a.err("Size", "each edge must be > 0"));
    }
    Ok(s)
}

/// Refuses each of `names` present on the element: it does not apply (`why`).
fn forbid_all(a: &Attrs, names: &[&str], why: &str) -> Result<()> {
    names.iter().try_for_each(|n| a.forbid(n, why))
}

/// A fluid's pouring parameters and emitters. `finite_distance` (length) is the
/// fluid's, the default `MinimumDistance`.
pub(super) fn build_pour(
    src: &Source,
    fluid: &Node,
    a: &Attrs,
    finite_distance: f64,
) -> Result<PourDesc> {
    let max_particles = match a.opt_u64("MaxParticles")? {
        Some(n) => {
            Some(u32::try_from(n).map_err(|_| a.err("MaxParticles", "must fit in 32 bits"))?)
        }
        None => None,
    };
    let lifespan = a.opt_f64("Lifespan")?;
    let lifespan_spread = a.f64("LifespanSpread")?;
    match lifespan {
        None if a.raw("LifespanSpread").is_some() => {
            return Err(a.err("LifespanSpread", "does not apply: only with Lifespan"));
        }
        Some(l) if lifespan_spread > l => {
            return Err(a.err(
                "LifespanSpread",
                format!(
                    "must be <= Lifespan ({}): a lifespan is never negative",
                    params::format_number(l)
                ),
            ));
        }
        _ => {}
    }
    let lifespan_seed = a.u64("LifespanSeed")?;
    let mut emitters = Vec::new();
    for node in fluid.children.iter().filter(|c| c.name == "Emitter") {
        emitters.push(build_emitter(src, node, finite_distance)?);
    }
    Ok(PourDesc {
        max_particles,
        lifespan,
        lifespan_spread,
        lifespan_seed,
        emitters,
    })
}

fn build_emitter(src: &Source, node: &Node, finite_distance: f64) -> Result<EmitterDesc> {
    let a = Attrs::new(src, node)?;
    let shape = match a.string("Shape")?.as_str() {
        "Point" => {
            forbid_all(&a, &["Radius", "Size"], "Shape Point has no size")?;
            EmitterShape::Point
        }
        "Disc" => {
            a.forbid("Size", "only with Shape Box")?;
            EmitterShape::Disc {
                radius: a.f64("Radius")?,
            }
        }
        "Box" => {
            a.forbid("Radius", "only with Shape Disc or Sphere")?;
            EmitterShape::Box { size: size(&a)? }
        }
        _ => {
            a.forbid("Size", "only with Shape Box")?;
            EmitterShape::Sphere {
                radius: a.f64("Radius")?,
            }
        }
    };
    let start = a.f64("Start")?;
    let end = a.opt_f64("End")?.unwrap_or(f64::INFINITY);
    if end <= start {
        return Err(a.err(
            "End",
            format!("must be > Start ({})", params::format_number(start)),
        ));
    }
    Ok(EmitterDesc {
        shape,
        position: a.vec3("Position")?,
        direction: unit(&a, "Direction")?,
        speed: a.f64("Speed")?,
        spread: a.f64("Spread")?,
        rate: a.f64("Rate")?,
        start,
        end,
        seed: a.u64("Seed")?,
        minimum_distance: a.opt_f64("MinimumDistance")?.unwrap_or(finite_distance),
    })
}

/// The names of a `Names` attribute, each checked against the declared entities
/// (`fluids_only`: fluids only).
fn names(
    a: &Attrs,
    name: &str,
    entities: &HashMap<String, Entity>,
    fluids_only: bool,
) -> Result<Option<Vec<String>>> {
    let Some(text) = a.opt_string(name)? else {
        return Ok(None);
    };
    let mut out = Vec::new();
    for n in text.split_whitespace() {
        match entities.get(n) {
            Some(e) if e.is_fluid || !fluids_only => out.push(n.to_string()),
            Some(_) => {
                return Err(a.err(
                    name,
                    format!("`{n}` is an Object; a sink removes fluid particles only"),
                ));
            }
            None => {
                let what = if fluids_only {
                    "Fluid"
                } else {
                    "Fluid or Object"
                };
                return Err(a.err(name, format!("`{n}` is not a declared {what} Name")));
            }
        }
    }
    Ok(Some(out))
}

pub(super) fn build_sink(
    src: &Source,
    node: &Node,
    entities: &HashMap<String, Entity>,
) -> Result<SinkDesc> {
    let a = Attrs::new(src, node)?;
    let shape = match a.string("Shape")?.as_str() {
        "Plane" => {
            forbid_all(&a, &["Size", "Radius"], "Shape Plane has no size")?;
            SinkShape::Plane {
                normal: unit(&a, "Normal")?,
            }
        }
        "Box" => {
            forbid_all(&a, &["Normal", "Radius"], "only with another Shape")?;
            SinkShape::Box { size: size(&a)? }
        }
        _ => {
            forbid_all(&a, &["Normal", "Size"], "only with another Shape")?;
            SinkShape::Sphere {
                radius: a.f64("Radius")?,
            }
        }
    };
    let fluids = match names(&a, "Fluids", entities, true)? {
        Some(list) => list
            .iter()
            .filter_map(|n| entities.get(n).map(|e| e.index))
            .collect(),
        None => {
            let mut all: Vec<usize> = entities
                .values()
                .filter(|e| e.is_fluid)
                .map(|e| e.index)
                .collect();
            all.sort_unstable();
            all
        }
    };
    Ok(SinkDesc {
        shape,
        position: a.vec3("Position")?,
        fluids,
    })
}

pub(super) fn build_field(
    src: &Source,
    node: &Node,
    entities: &HashMap<String, Entity>,
) -> Result<FieldDesc> {
    let a = Attrs::new(src, node)?;
    let ty = a.string("Type")?;
    let only =
        |names: &[&str], types: &str| forbid_all(&a, names, &format!("only with Type {types}"));
    if ty != "Air" {
        only(&["Speed"], "Air")?;
    }
    if ty != "Newton" {
        only(&["MinDistance"], "Newton")?;
    }
    if ty != "Turbulence" {
        only(&["Frequency", "Phase"], "Turbulence")?;
    }
    if matches!(ty.as_str(), "Drag" | "Radial" | "Newton" | "Turbulence") {
        a.forbid("Direction", "Uniform, Air and Vortex have a direction")?;
    }
    let kind = match ty.as_str() {
        "Uniform" => FieldType::Uniform,
        "Air" => FieldType::Air {
            speed: a.f64("Speed")?,
        },
        "Drag" => FieldType::Drag,
        "Radial" => FieldType::Radial,
        "Newton" => FieldType::Newton {
            min_distance: a.f64("MinDistance")?,
        },
        "Vortex" => FieldType::Vortex,
        _ => FieldType::Turbulence {
            frequency: a.f64("Frequency")?,
            phase: a.f64("Phase")?,
        },
    };
    let volume = match a.string("Volume")?.as_str() {
        "Infinite" => {
            forbid_all(
                &a,
                &["Radius", "Size"],
                "only with a Volume other than Infinite",
            )?;
            FieldVolume::Infinite
        }
        "Sphere" => {
            a.forbid("Size", "only with Volume Box or Cylinder")?;
            FieldVolume::Sphere {
                radius: a.f64("Radius")?,
            }
        }
        "Box" => {
            a.forbid("Radius", "only with Volume Sphere or Cylinder")?;
            FieldVolume::Box { size: size(&a)? }
        }
        _ => FieldVolume::Cylinder {
            radius: a.f64("Radius")?,
            height: size(&a)?[1],
        },
    };
    let max_distance = a.opt_f64("MaxDistance")?;
    if max_distance.is_none() {
        a.forbid("Falloff", "only with MaxDistance")?;
    }
    Ok(FieldDesc {
        kind,
        magnitude: a.f64("Magnitude")?,
        position: a.vec3("Position")?,
        direction: unit(&a, "Direction")?,
        max_distance,
        falloff: a.f64("Falloff")?,
        volume,
        affects: names(&a, "Affects", entities, false)?,
    })
}
