//! Pass 2, pouring (issue 26): a fluid's `MaxParticles`, `Lifespan` and `<Emitter>`s,
//! the scene's `<Sink>`s and `<Field>`s, with their cross-attribute rules (an attribute
//! that does not apply to the chosen shape or type is refused; directions are not zero;
//! `Start < End`; keys by ascending time; a `Shape="Mesh"` emitter's OBJ file loads and
//! is a usable surface; names in `Fluids`, `Affects` and an emitter's `Object` are
//! declared).
//!
//! Entry points: `build_pour`, `resolve_objects` (after every `<Object>`),
//! `build_sink`, `build_field`.

use std::collections::HashMap;
use std::sync::Arc;

use glam::{DQuat, DVec3};

use super::attrs::Attrs;
use super::entity::Entity;
use super::error::Result;
use super::source::{Source, resolve};
use super::tree::Node;
use crate::geometry::mesh::load_obj;
use crate::scene::desc::{
    EmitterDesc, EmitterKey, EmitterShape, FieldDesc, FieldType, FieldVolume, PourDesc, SinkDesc,
    SinkShape,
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
        emitters.push(build_emitter(
            src,
            node,
            finite_distance,
            max_particles.is_some(),
        )?);
    }
    Ok(PourDesc {
        max_particles,
        lifespan,
        lifespan_spread,
        lifespan_seed,
        emitters,
    })
}

/// The world-space mesh of a `Shape="Mesh"` emitter: the OBJ file at `Filename`
/// (resolved against the scene's folder), placed by `Scale`, `Rotation` (degrees, X then
/// Y then Z) and `Position`; refused when it cannot be read, has no triangles, no area,
/// or non-manifold edges (an edge of more than two triangles: no single outward side).
fn emitter_mesh(src: &Source, a: &Attrs) -> Result<EmitterShape> {
    let filename = resolve(src, &a.string("Filename")?);
    let mesh = load_obj(&filename).map_err(|e| a.err("Filename", e.to_string()))?;
    mesh.validate()
        .map_err(|e| a.err("Filename", e.to_string()))?;
    if mesh.triangles.is_empty() {
        return Err(a.err(
            "Filename",
            "the mesh has no triangles: nothing to emit from",
        ));
    }
    let stats = mesh.edge_stats();
    if stats.non_manifold > 0 {
        return Err(a.err(
            "Filename",
            format!(
                "{} of the mesh's {} edges are non-manifold (shared by more than two \
                 triangles): a surface emitter needs one outward side everywhere",
                stats.non_manifold, stats.edges
            ),
        ));
    }
    let scale = a.f64("Scale")?;
    let [x, y, z] = a.vec3("Rotation")?.map(f64::to_radians);
    let q = DQuat::from_rotation_z(z) * DQuat::from_rotation_y(y) * DQuat::from_rotation_x(x);
    let at = DVec3::from_array(a.vec3("Position")?);
    let placed = mesh.map_vertices(|v| (at + q * (DVec3::from_array(v) * scale)).to_array());
    let area = placed.area();
    if !(area.is_finite() && area > 0.0) {
        return Err(a.err(
            "Filename",
            "the mesh's surface has no area (every triangle degenerate): nothing to emit from",
        ));
    }
    Ok(EmitterShape::Mesh {
        filename,
        mesh: Arc::new(placed),
    })
}

/// An emitter's `<Key>`s, by strictly ascending `Time`, each giving `Rate` or
/// `Active` or both.
fn build_keys(src: &Source, node: &Node) -> Result<Vec<EmitterKey>> {
    let mut keys: Vec<EmitterKey> = Vec::new();
    for k in node.children.iter().filter(|c| c.name == "Key") {
        let a = Attrs::new(src, k)?;
        let time = a.f64("Time")?;
        let previous = keys.last().map_or(f64::NEG_INFINITY, |k| k.time);
        if time <= previous {
            return Err(a.err(
                "Time",
                format!(
                    "keys out of order: must be > the previous Key's Time ({})",
                    params::format_number(previous)
                ),
            ));
        }
        let rate = a.opt_f64("Rate")?;
        let active = match a.raw("Active") {
            Some(_) => Some(a.bool("Active")?),
            None => None,
        };
        if rate.is_none() && active.is_none() {
            return Err(a.element_err("a Key gives Rate or Active (or both)"));
        }
        keys.push(EmitterKey { time, rate, active });
    }
    Ok(keys)
}

fn build_emitter(
    src: &Source,
    node: &Node,
    finite_distance: f64,
    has_max_particles: bool,
) -> Result<EmitterDesc> {
    let a = Attrs::new(src, node)?;
    let shape_word = a.string("Shape")?;
    let surface_only = "only with Shape Mesh or Object";
    if shape_word != "Mesh" {
        forbid_all(
            &a,
            &["Filename", "Rotation", "Scale"],
            "only with Shape Mesh",
        )?;
    }
    if shape_word != "Object" {
        forbid_all(
            &a,
            &["Object", "InheritVelocity", "RatePerDistance"],
            "only with Shape Object (the other shapes do not move)",
        )?;
    }
    if !matches!(shape_word.as_str(), "Mesh" | "Object") {
        a.forbid("Offset", surface_only)?;
    }
    let shape = match shape_word.as_str() {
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
        "Sphere" => {
            a.forbid("Size", "only with Shape Box")?;
            EmitterShape::Sphere {
                radius: a.f64("Radius")?,
            }
        }
        "Mesh" => {
            forbid_all(&a, &["Radius", "Size"], "the mesh gives the shape")?;
            if a.raw("Filename").is_none() {
                return Err(a.missing("Filename", " with Shape Mesh"));
            }
            emitter_mesh(src, &a)?
        }
        _ => {
            forbid_all(
                &a,
                &["Radius", "Size", "Position"],
                "the Object gives the shape and place",
            )?;
            let Some(name) = a.opt_string("Object")? else {
                return Err(a.missing("Object", " with Shape Object"));
            };
            // The index is resolved once every Object is declared ([`resolve_objects`]).
            EmitterShape::Object {
                name,
                object: usize::MAX,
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
    let keys = build_keys(src, node)?;
    let keyed_rate = keys.iter().any(|k| k.rate.is_some());
    let rate_per_distance = a.f64("RatePerDistance")?;
    if rate_per_distance > 0.0 && !has_max_particles {
        return Err(a.err(
            "RatePerDistance",
            "needs the fluid's MaxParticles: how far a body moves is not known before the \
             run, so without a limit the peak particle count (check, memory) is unbounded",
        ));
    }
    let rate = match a.opt_f64("Rate")? {
        Some(_) if keyed_rate => {
            return Err(a.err(
                "Rate",
                "does not apply: a Key gives the rate (give it in a Key at the first Time)",
            ));
        }
        Some(r) => r,
        None if keyed_rate || rate_per_distance > 0.0 => 0.0,
        None => {
            return Err(a.missing("Rate", " (or RatePerDistance, or a Key with a Rate)"));
        }
    };
    let minimum_distance = a.opt_f64("MinimumDistance")?.unwrap_or(finite_distance);
    Ok(EmitterDesc {
        along_normal: shape.is_surface() && a.raw("Direction").is_none(),
        shape,
        position: a.vec3("Position")?,
        direction: unit(&a, "Direction")?,
        speed: a.f64("Speed")?,
        spread: a.f64("Spread")?,
        rate,
        rate_per_distance,
        inherit_velocity: a.f64("InheritVelocity")?,
        offset: a.opt_f64("Offset")?.unwrap_or(minimum_distance),
        start,
        end,
        keys,
        seed: a.u64("Seed")?,
        minimum_distance,
    })
}

/// Resolves the `Object` of each `Shape="Object"` emitter of `fluid` (`node`, its
/// element) against the declared entities, once every `<Object>` is known.
pub(super) fn resolve_objects(
    src: &Source,
    node: &Node,
    pour: &mut PourDesc,
    entities: &HashMap<String, Entity>,
) -> Result<()> {
    let nodes = node.children.iter().filter(|c| c.name == "Emitter");
    for (e, n) in pour.emitters.iter_mut().zip(nodes) {
        if let EmitterShape::Object { name, object } = &mut e.shape {
            match entities.get(name.as_str()) {
                Some(ent) if !ent.is_fluid => *object = ent.index,
                Some(_) => {
                    let a = Attrs::new(src, n)?;
                    return Err(a.err(
                        "Object",
                        format!("`{name}` is a Fluid; a surface emitter needs an Object"),
                    ));
                }
                None => {
                    let a = Attrs::new(src, n)?;
                    return Err(a.err("Object", format!("`{name}` is not a declared Object Name")));
                }
            }
        }
    }
    Ok(())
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
    substeps: u32,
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
        only(&["Frequency", "Phase", "Refresh"], "Turbulence")?;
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
            refresh: match a.opt_u64("Refresh")? {
                Some(r) if r > substeps as u64 => {
                    return Err(a.err(
                        "Refresh",
                        format!("{r} substeps is more than the Scene's Substeps ({substeps})"),
                    ));
                }
                r => r.map(|r| r as u32),
            },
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
