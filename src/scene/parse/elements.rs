//! Pass 2, elements: the tree to a [`SceneDesc`], with the cross-attribute rules
//! (`MinimumForce <= MaximumForce`, `Filename` xor `Shape`, particle counts, names, pairs,
//! fluid particles inside the `<Environment>`'s walls).

use std::collections::HashMap;

use super::attrs::{Attrs, packing};
use super::entity::Entity;
use super::error::{Result, SceneError, truncate};
use super::pour;
use super::source::{Source, resolve};
use super::surface::build_surface;
use super::tree::Node;
use crate::scene::desc::{
    CameraDesc, EnvironmentDesc, FluidDesc, ForceFunctionDesc, FunctionShape, InteractionDesc,
    InteractionsDesc, ObjectDesc, ObjectShape, PairDesc, SceneDesc,
};
use crate::scene::generate::{self, MAX_SCENE_PARTICLES};
use crate::scene::params;

pub(super) fn build_scene(src: &Source, root: &Node) -> Result<SceneDesc> {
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
    if a.opt_string("Name")?.is_none()
        && let Err(rule) = params::parse_value(&params::Kind::Name, &name)
    {
        return Err(src.element_err(
            root.offset,
            root.label(),
            format!(
                "no Name, and the file's stem {:?}, the default name, {rule}; give the scene a Name",
                truncate(&name, 80)
            ),
        ));
    }
    let frames_per_second = a.f64("FramesPerSecond")?;
    let frames = a.u32("Frames")?;
    let substeps = a.u32("Substeps")?;

    let mut camera = None;
    let mut environment = None;
    let mut environment_line = 0;
    let mut gravity = [0.0, -9.81, 0.0];
    let mut interactions_node = None;
    let mut fluids = Vec::new();
    let mut objects = Vec::new();
    let mut sink_nodes = Vec::new();
    let mut fluid_nodes = Vec::new();
    let mut field_nodes = Vec::new();
    let mut entities: HashMap<String, Entity> = HashMap::new();
    let mut particle_total = 0usize;
    // Each fluid's particle sources: (element, the fluid's label, its particles' range).
    let mut sources: Vec<(&Node, String, usize, std::ops::Range<usize>)> = Vec::new();

    for child in &root.children {
        match child.name.as_str() {
            "Camera" => {
                let c = Attrs::new(src, child)?;
                camera = Some(CameraDesc {
                    eye: c.vec3("Eye")?,
                    vertical_angle: c.f64("VerticalAngle")?,
                    horizontal_angle: c.f64("HorizontalAngle")?,
                    field_of_view: c.f64("FieldOfView")?,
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
                environment_line = src.loc(child.offset).line;
            }
            "Interactions" => {
                Attrs::new(src, child)?;
                interactions_node = Some(child);
            }
            "Fluid" => {
                let (fluid, parts) = build_fluid(src, child, &mut particle_total)?;
                let label = child.label();
                sources.extend(
                    parts
                        .into_iter()
                        .map(|(node, range)| (node, label.clone(), fluids.len(), range)),
                );
                register(src, child, &fluid.name, true, fluids.len(), &mut entities)?;
                fluids.push(fluid);
                fluid_nodes.push(child);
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
            "Sink" => sink_nodes.push(child),
            "Field" => field_nodes.push(child),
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

    if let Some(env) = &environment {
        for (node, label, f, range) in sources {
            let points = fluids[f].positions[range].iter().copied();
            if let Some(outside) = env.outside(points) {
                let advice = match node.name.as_str() {
                    "Box" => {
                        "keep Min and Max inside the walls (by Jitter × Spacing when jittered)"
                    }
                    "Sphere" => {
                        "keep Center ± Radius inside the walls (by Jitter × Spacing when jittered)"
                    }
                    "Mesh" => "move the OBJ file's vertices inside the walls",
                    _ => "move these points inside the walls",
                };
                return Err(src.element_err(
                    node.offset,
                    format!("{label} <{}>", node.name),
                    format!(
                        "{outside} (<Environment> at line {environment_line}), and would move \
                         these onto a wall at the first substep; {advice}, or widen the \
                         <Environment>"
                    ),
                ));
            }
        }
    }

    let interactions = match interactions_node {
        Some(node) => build_interactions(src, node, &fluids, &objects, &entities)?,
        None => InteractionsDesc::default(),
    };

    for (fluid, node) in fluids.iter_mut().zip(fluid_nodes) {
        pour::resolve_objects(src, node, &mut fluid.pour, &entities)?;
    }
    let sinks = sink_nodes
        .into_iter()
        .map(|n| pour::build_sink(src, n, &entities))
        .collect::<Result<Vec<_>>>()?;
    let fields = field_nodes
        .into_iter()
        .map(|n| pour::build_field(src, n, &entities, substeps))
        .collect::<Result<Vec<_>>>()?;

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
        sinks,
        fields,
    })
}

pub(super) fn register(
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

/// Where a fluid's particles come from: each `<Particles>` or generator element with
/// the range of [`FluidDesc::positions`] it made.
pub(super) type ParticleSources<'n> = Vec<(&'n Node, std::ops::Range<usize>)>;

/// A fluid, and its [`ParticleSources`].
pub(super) fn build_fluid<'n>(
    src: &Source,
    node: &'n Node,
    particle_total: &mut usize,
) -> Result<(FluidDesc, ParticleSources<'n>)> {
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
    let mut parts = Vec::new();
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
        parts.push((p, 0..from_text));
        if let Some(n) = declared {
            let has_generators = node.children.iter().any(|c| is_generator(&c.name));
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
    for g in node.children.iter().filter(|c| is_generator(&c.name)) {
        let limit = MAX_SCENE_PARTICLES.saturating_sub(*particle_total);
        let pts = generate_child(src, g, limit)?;
        *particle_total += pts.len();
        parts.push((g, positions.len()..positions.len() + pts.len()));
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
    let pour = pour::build_pour(src, node, &a, finite_distance)?;
    let fluid = FluidDesc {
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
        pour,
    };
    Ok((fluid, parts))
}

/// Whether a child of a `<Fluid>` makes particles (a generator: `Box`, `Sphere`, `Mesh`).
fn is_generator(name: &str) -> bool {
    matches!(name, "Box" | "Sphere" | "Mesh")
}

/// The numbers of a `<Particles>` element, as points; errors point at the bad token.
pub(super) fn parse_particles(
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

pub(super) fn generate_child(src: &Source, node: &Node, limit: usize) -> Result<Vec<[f64; 3]>> {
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
            let packing = packing(&g)?;
            generate::box_lattice(min, max, spacing, jitter, seed, packing, limit).map_err(wrap)
        }
        "Sphere" => {
            let center = g.vec3("Center")?;
            let radius = g.f64("Radius")?;
            let spacing = g.f64("Spacing")?;
            let jitter = g.f64("Jitter")?;
            let seed = g.u64("Seed")?;
            let packing = packing(&g)?;
            generate::sphere_lattice(center, radius, spacing, jitter, seed, packing, limit)
                .map_err(wrap)
        }
        "Mesh" => {
            let filename = resolve(src, &g.string("Filename")?);
            let spacing = g.f64("Spacing")?;
            generate::mesh_fill(&filename, spacing, packing(&g)?, limit).map_err(wrap)
        }
        other => Err(src.element_err(node.offset, format!("<{other}>"), "unexpected element")),
    }
}

pub(super) fn build_object(src: &Source, node: &Node) -> Result<ObjectDesc> {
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
            let filename = resolve(src, &f);
            ObjectShape::Mesh { filename }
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
        colour: a.vec3("Colour")?,
    })
}

pub(super) fn function_name(shape: &FunctionShape) -> &'static str {
    match shape {
        FunctionShape::Linear { .. } => "Linear",
        FunctionShape::LennardJones { .. } => "LennardJones",
    }
}

/// An interaction element (`FluidFluid`, `FluidObject`, `Pair`): every attribute left
/// out takes `base`'s value; the function's own parameters are required when the
/// function differs from `base`'s. `base_name` says what `base` is, for messages.
pub(super) fn build_interaction(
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

pub(super) fn build_interactions(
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
