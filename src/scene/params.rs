//! Every scene element and parameter, declared once.
//!
//! [`ELEMENTS`] says which element may appear inside which, and how often. [`PARAMS`] says,
//! for every `(element, attribute)`, its value kind ([`Kind`]), unit, default ([`DefaultValue`])
//! and valid range. The parser ([`super::parse`]) validates every attribute from these two
//! tables and nothing else: an attribute that is not in [`PARAMS`] is an error, a value is
//! parsed and range-checked by [`parse_value`] from its declared [`Kind`], and a default
//! is the declared text parsed the same way.
//!
//! Entry points: [`lookup`], [`params_of`], [`parse_value`], [`element`], [`markdown_table`],
//! [`markdown_tree`]
//! (the table rendered for the README), [`json`] (the same for tools: `softsub params --json`).
//!
//! Units are free: "length" is the scene's length unit, "time" is seconds, "force" is
//! mass·length/time², "—" is dimensionless.

/// What values an attribute accepts. Numbers use `.` as the decimal point (`1e-3` is
/// fine); NaN and infinities are always refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kind {
    /// Any finite number.
    Float,
    /// A finite number `>= 0`.
    NonNegative,
    /// A finite number `> 0`.
    Positive,
    /// A finite number in `(0, hi]`.
    PositiveAtMost(f64),
    /// A finite number in `[lo, hi]`.
    Range(f64, f64),
    /// A whole number (no sign, no decimal point) in `[min, max]`.
    Integer { min: u64, max: u64 },
    /// Three finite numbers separated by whitespace.
    Vec3,
    /// Three numbers in `[0, 1]` (red, green, blue).
    Colour,
    /// Three numbers, each of magnitude at most the bound.
    BoundedVec3(f64),
    /// `true`, `false`, `1` or `0`.
    Bool,
    /// A name: not empty, not `.` or `..`, at most [`MAX_NAME_BYTES`] bytes, no `/`, `\`
    /// or control characters (names become file names, with suffixes and temporary
    /// names around them).
    Name,
    /// A file path (not empty), relative to the scene file's folder.
    Path,
    /// Exactly one of the listed words (case-sensitive).
    Enum(&'static [&'static str]),
    /// One or more [`Kind::Name`]s separated by whitespace (each a declared Fluid or
    /// Object `Name`, checked by the parser).
    Names,
}

/// The longest name (`Scene/@Name`, `Fluid/@Name`, `Object/@Name`), in bytes. A name
/// becomes one file-name component with a frame number, an extension and, while it is
/// written, a temporary prefix and suffix (`.<name>.<tick>.pdc.tmp-<pid>`: up to 33
/// bytes more); file systems allow 255 bytes per component, and 200 leaves room for
/// every output format's suffix.
pub const MAX_NAME_BYTES: usize = 200;

/// The largest magnitude a number may have: `f32::MAX` (about 3.4e38). The hashed grid,
/// the force tables and the GPU are `f32` for every precision, so a larger value would
/// be infinite there.
pub const MAX_MAGNITUDE: f64 = f32::MAX as f64;

/// The largest gravity component (length/time²): 10⁵ × Earth's in metres.
pub const MAX_GRAVITY: f64 = 1e6;

/// The highest frame rate (1/s): Maya's 6000 ticks per second (a `.pdc` file is named
/// by its tick, so two frames within one tick would share a file name).
pub const MAX_FRAMES_PER_SECOND: f64 = 6000.0;

/// A parsed and validated attribute value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Float(f64),
    Int(u64),
    Vec3([f64; 3]),
    Bool(bool),
    Text(String),
}

/// The default of a parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DefaultValue {
    /// The attribute must be given.
    Required,
    /// This text, parsed by the parameter's [`Kind`], when the attribute is left out.
    Value(&'static str),
    /// Depends on other attributes or on the file; the text says how.
    Depends(&'static str),
}

/// One declared parameter: `element/@name`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Param {
    /// Element name, e.g. `Fluid`.
    pub element: &'static str,
    /// Attribute name, e.g. `Viscosity`.
    pub name: &'static str,
    pub kind: Kind,
    /// Unit, for the documentation ("length", "force", "—", ...).
    pub unit: &'static str,
    pub default: DefaultValue,
    /// Rule beyond the kind's own (cross-attribute rules, when it is required); "" if none.
    pub rule: &'static str,
    /// What it means.
    pub doc: &'static str,
}

/// How many times an element may appear inside its parent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Multiplicity {
    /// At most once.
    AtMostOne,
    /// Any number of times.
    Many,
}

/// One declared element. Each element name has exactly one parent (`None`: the root).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ElementDecl {
    pub name: &'static str,
    pub parent: Option<&'static str>,
    pub multiplicity: Multiplicity,
    /// Whether the element holds text (only `Particles`).
    pub text: bool,
}

use Multiplicity::{AtMostOne, Many};

/// The element tree: `Scene` > (`Camera`?, `Environment`?, `Interactions`?, `Fluid`*,
/// `Object`*, `Sink`*, `Field`*), `Interactions` > (`FluidFluid`?, `FluidObject`?, `Pair`*),
/// `Fluid` > (`Particles`?, `Box`*, `Sphere`*, `Mesh`*, `Surface`?, `Emitter`*),
/// `Emitter` > `Key`*; children in any order.
pub static ELEMENTS: &[ElementDecl] = &[
    el("Scene", None, AtMostOne),
    el("Camera", Some("Scene"), AtMostOne),
    el("Environment", Some("Scene"), AtMostOne),
    el("Interactions", Some("Scene"), AtMostOne),
    el("Fluid", Some("Scene"), Many),
    el("Object", Some("Scene"), Many),
    el("FluidFluid", Some("Interactions"), AtMostOne),
    el("FluidObject", Some("Interactions"), AtMostOne),
    el("Pair", Some("Interactions"), Many),
    ElementDecl {
        name: "Particles",
        parent: Some("Fluid"),
        multiplicity: AtMostOne,
        text: true,
    },
    el("Box", Some("Fluid"), Many),
    el("Sphere", Some("Fluid"), Many),
    el("Mesh", Some("Fluid"), Many),
    el("Surface", Some("Fluid"), AtMostOne),
    el("Emitter", Some("Fluid"), Many),
    el("Key", Some("Emitter"), Many),
    el("Sink", Some("Scene"), Many),
    el("Field", Some("Scene"), Many),
];

const fn el(
    name: &'static str,
    parent: Option<&'static str>,
    multiplicity: Multiplicity,
) -> ElementDecl {
    ElementDecl {
        name,
        parent,
        multiplicity,
        text: false,
    }
}

/// The declaration of element `name`, if any.
pub fn element(name: &str) -> Option<&'static ElementDecl> {
    ELEMENTS.iter().find(|e| e.name == name)
}

/// The elements allowed directly inside `parent`.
pub fn children_of(parent: &str) -> impl Iterator<Item = &'static ElementDecl> + '_ {
    ELEMENTS.iter().filter(move |e| e.parent == Some(parent))
}

const fn p(
    element: &'static str,
    name: &'static str,
    kind: Kind,
    unit: &'static str,
    default: DefaultValue,
    rule: &'static str,
    doc: &'static str,
) -> Param {
    Param {
        element,
        name,
        kind,
        unit,
        default,
        rule,
        doc,
    }
}

use DefaultValue::{Depends, Required, Value as Def};
use Kind::*;

const FUNCTIONS: &[&str] = &["Linear", "LennardJones"];
const SHAPES: &[&str] = &["Sphere", "Box", "Cylinder", "Cone"];
/// The words of `Emitter/@Shape` (`crate::scene::desc::EmitterShape`).
pub const EMITTER_SHAPES: &[&str] = &["Point", "Disc", "Box", "Sphere", "Mesh", "Object"];
/// The words of `Sink/@Shape` (`crate::scene::desc::SinkShape`).
pub const SINK_SHAPES: &[&str] = &["Plane", "Box", "Sphere"];
/// The words of `Field/@Type` (`crate::scene::desc::FieldType`).
pub const FIELD_TYPES: &[&str] = &[
    "Uniform",
    "Air",
    "Drag",
    "Radial",
    "Newton",
    "Vortex",
    "Turbulence",
];
/// The words of `Field/@Volume` (`crate::scene::desc::FieldVolume`).
pub const FIELD_VOLUMES: &[&str] = &["Infinite", "Sphere", "Box", "Cylinder"];
/// The words of a generator's `Packing` (`crate::scene::generate::Packing`).
pub const PACKINGS: &[&str] = &["cubic", "fcc"];
/// The doc of every generator's `Packing` (declared once, used three times).
const PACKING_DOC: &str = "Lattice: `cubic` (6 nearest neighbours) or `fcc` (face-centred cubic, \
     close-packed, 12 nearest neighbours, √2 times as many particles); Spacing is the \
     nearest-neighbour distance in both. Under central pair forces a cubic block has \
     almost no shear stiffness and slumps; a stiff substance stands as fcc";
const U32: u64 = u32::MAX as u64;
const UNIT: Kind = Range(0.0, 1.0);

/// Rule text shared by the interaction elements.
const LINEAR_ONLY: &str = "only with Function=\"Linear\"";
const LJ_ONLY: &str = "only with Function=\"LennardJones\"";
const OVERRIDE_DEFAULT: &str = "the overridden interaction's";

/// Every parameter, once. Units and defaults here are what the README documents.
#[rustfmt::skip]
pub static PARAMS: &[Param] = &[
    // ---- Scene
    p("Scene", "Name", Name, "—", Depends("the scene file's stem"), "",
      "Scene name; names the output folders and files"),
    p("Scene", "FramesPerSecond", PositiveAtMost(MAX_FRAMES_PER_SECOND), "1/time", Def("24"),
      "at most 6000: a `.pdc` file is named by its tick, 6000 per second",
      "Frames per second of the output"),
    p("Scene", "Frames", Integer { min: 0, max: U32 }, "frames", Def("120"), "",
      "How many frames to simulate (the command line may override)"),
    p("Scene", "Substeps", Integer { min: 1, max: U32 }, "—", Def("8"), "",
      "Updates per frame (the thesis's updateNum)"),
    // ---- Camera
    p("Camera", "Eye", Vec3, "length", Def("0 0 0"), "", "Position of the camera"),
    p("Camera", "VerticalAngle", Float, "degrees", Def("0"), "", "Vertical angle of the camera"),
    p("Camera", "HorizontalAngle", Float, "degrees", Def("0"), "",
      "Horizontal angle of the camera"),
    p("Camera", "FieldOfView", Range(1.0, 179.0), "degrees", Def("45"), "",
      "Vertical field of view of the preview camera"),
    // ---- Environment
    p("Environment", "Width", Positive, "length", Required, "",
      "Container width along x: x in [-Width/2, Width/2]"),
    p("Environment", "Height", Positive, "length", Required, "",
      "Container height along y: y in [0, Height], the floor is y = 0"),
    p("Environment", "Depth", Positive, "length", Required, "",
      "Container depth along z: z in [-Depth/2, Depth/2]"),
    p("Environment", "Reflective", Bool, "—", Def("true"), "",
      "Reflectivity of the floor (previews only)"),
    p("Environment", "NormalAttenuation", UNIT, "—", Def("0.5"), "",
      "Restitution of the walls: the normal velocity is reversed and scaled by it"),
    p("Environment", "TangentAttenuation", UNIT, "—", Def("0.9"), "",
      "Friction of the walls: the tangential velocity is scaled by it"),
    p("Environment", "Gravity", BoundedVec3(MAX_GRAVITY), "length/time²", Def("0 -9.81 0"),
      "each component at most 1e6 in magnitude: beyond, one frame's fall overflows what the health check and f32 state can follow, and no substep count helps",
      "Gravity acceleration (also the default when there is no Environment)"),
    // ---- FluidFluid (global, between particles of two different fluids)
    p("FluidFluid", "Function", Enum(FUNCTIONS), "—", Def("Linear"), "", "Shape of the force function"),
    p("FluidFluid", "Distance", Positive, "length", Def("1"), "", "Cut-off: the force is 0 for r >= Distance"),
    p("FluidFluid", "Intercept", Float, "force", Def("10"), LINEAR_ONLY, "Linear: f(r) = Intercept + Slope * r"),
    p("FluidFluid", "Slope", Float, "force/length", Def("-10"), LINEAR_ONLY, "Linear: f(r) = Intercept + Slope * r"),
    p("FluidFluid", "Amplitude", NonNegative, "force", Required, LJ_ONLY, "Lennard-Jones amplitude"),
    p("FluidFluid", "FiniteDistance", Positive, "length", Required, LJ_ONLY, "Lennard-Jones zero-force distance"),
    p("FluidFluid", "MinimumForce", Float, "force", Def("0"), "<= MaximumForce", "Lower clamp of the force"),
    p("FluidFluid", "MaximumForce", Float, "force", Def("5"), ">= MinimumForce", "Upper clamp of the force"),
    p("FluidFluid", "Damping", NonNegative, "1/time", Def("0"), "",
      "Adds Damping * ((v_j - v_i) . n) n along the contact normal n"),
    // ---- FluidObject (global, between a fluid particle and an object particle)
    p("FluidObject", "Function", Enum(FUNCTIONS), "—", Def("Linear"), "", "Shape of the force function"),
    p("FluidObject", "Distance", Positive, "length", Def("1.5"), "", "Cut-off: the force is 0 for r >= Distance"),
    p("FluidObject", "Intercept", Float, "force", Def("7.5"), LINEAR_ONLY, "Linear: f(r) = Intercept + Slope * r"),
    p("FluidObject", "Slope", Float, "force/length", Def("-5"), LINEAR_ONLY, "Linear: f(r) = Intercept + Slope * r"),
    p("FluidObject", "Amplitude", NonNegative, "force", Required, LJ_ONLY, "Lennard-Jones amplitude"),
    p("FluidObject", "FiniteDistance", Positive, "length", Required, LJ_ONLY, "Lennard-Jones zero-force distance"),
    p("FluidObject", "MinimumForce", Float, "force", Def("0"), "<= MaximumForce", "Lower clamp of the force"),
    p("FluidObject", "MaximumForce", Float, "force", Def("5"), ">= MinimumForce", "Upper clamp of the force"),
    p("FluidObject", "Damping", NonNegative, "1/time", Def("0"), "",
      "Adds Damping * ((v_j - v_i) . n) n along the contact normal n"),
    // ---- Pair (overrides the global interaction for two named entities)
    p("Pair", "A", Name, "—", Required, "a declared Fluid or Object Name", "First entity of the pair"),
    p("Pair", "B", Name, "—", Required,
      "a declared Fluid or Object Name; B = A only for a fluid (replaces its own function)",
      "Second entity of the pair"),
    p("Pair", "Function", Enum(FUNCTIONS), "—", Depends(OVERRIDE_DEFAULT), "", "Shape of the force function"),
    p("Pair", "Distance", Positive, "length", Depends(OVERRIDE_DEFAULT), "",
      "Cut-off: the force is 0 for r >= Distance"),
    p("Pair", "Intercept", Float, "force", Depends(OVERRIDE_DEFAULT),
      "only with Function=\"Linear\"; required if the overridden function is not Linear",
      "Linear: f(r) = Intercept + Slope * r"),
    p("Pair", "Slope", Float, "force/length", Depends(OVERRIDE_DEFAULT),
      "only with Function=\"Linear\"; required if the overridden function is not Linear",
      "Linear: f(r) = Intercept + Slope * r"),
    p("Pair", "Amplitude", NonNegative, "force", Depends(OVERRIDE_DEFAULT),
      "only with Function=\"LennardJones\"; required if the overridden function is not LennardJones",
      "Lennard-Jones amplitude"),
    p("Pair", "FiniteDistance", Positive, "length", Depends(OVERRIDE_DEFAULT),
      "only with Function=\"LennardJones\"; required if the overridden function is not LennardJones",
      "Lennard-Jones zero-force distance"),
    p("Pair", "MinimumForce", Float, "force", Depends(OVERRIDE_DEFAULT), "<= MaximumForce",
      "Lower clamp of the force"),
    p("Pair", "MaximumForce", Float, "force", Depends(OVERRIDE_DEFAULT), ">= MinimumForce",
      "Upper clamp of the force"),
    p("Pair", "Damping", NonNegative, "1/time", Depends(OVERRIDE_DEFAULT), "",
      "Adds Damping * ((v_j - v_i) . n) n along the contact normal n"),
    // ---- Fluid
    p("Fluid", "Name", Name, "—", Required, "unique among fluids and objects",
      "Name of the particle system (names its PDC files)"),
    p("Fluid", "InteractionDistance", Positive, "length", Def("1.6"), "",
      "Maximum distance of interaction between particles of this fluid"),
    p("Fluid", "Amplitude", NonNegative, "force", Def("2"), "", "Amplitude of the Lennard-Jones function"),
    p("Fluid", "FiniteDistance", Positive, "length", Def("1"), "",
      "Distance splitting repulsive and attractive force (f = 0 there)"),
    p("Fluid", "MinimumForce", Float, "force", Def("-2"), "<= MaximumForce", "Minimum force of interaction"),
    p("Fluid", "MaximumForce", Float, "force", Def("20"), ">= MinimumForce", "Maximum force of interaction"),
    p("Fluid", "Viscosity", NonNegative, "1/time", Def("0.5"), "",
      "Adds Viscosity * (v_j - v_i) for every neighbour j within InteractionDistance"),
    p("Fluid", "InitialSpeed", Vec3, "length/time", Def("0 0 0"), "", "Initial velocity of every particle"),
    p("Fluid", "ParticleSize", Positive, "length", Def("1"), "", "Particle diameter (previews)"),
    p("Fluid", "Colour", Colour, "—", Def("1 1 1"), "", "RGB colour of the particles (previews)"),
    p("Fluid", "ParticleMass", Positive, "mass", Def("1"), "", "Mass of each particle"),
    p("Fluid", "NumberOfParticles", Integer { min: 0, max: u64::MAX }, "—",
      Depends("the number of particles given"),
      "if given, equals the Particles count plus every generator's count",
      "Number of particles"),
    // ---- Box generator
    p("Box", "Min", Vec3, "length", Required, "<= Max on every axis", "Lower corner; first lattice point"),
    p("Box", "Max", Vec3, "length", Required, ">= Min on every axis", "Upper corner (inclusive within 1e-6 × Spacing)"),
    p("Box", "Spacing", Positive, "length", Required, "",
      "Nearest-neighbour distance; cubic: points Min + (i, j, k) * Spacing"),
    p("Box", "Jitter", Range(0.0, 0.5), "× Spacing", Def("0"), "",
      "Uniform random offset of at most Jitter * Spacing per axis"),
    p("Box", "Seed", Integer { min: 0, max: u64::MAX }, "—", Def("0"), "", "Seed of the jitter (SplitMix64)"),
    p("Box", "Packing", Enum(PACKINGS), "—", Def("cubic"), "", PACKING_DOC),
    // ---- Sphere generator
    p("Sphere", "Center", Vec3, "length", Required, "", "Centre; a lattice point"),
    p("Sphere", "Radius", Positive, "length", Required, "",
      "Keeps lattice points within Radius (+ 1e-6 × Spacing) of Center"),
    p("Sphere", "Spacing", Positive, "length", Required, "",
      "Nearest-neighbour distance; cubic: points Center + (i, j, k) * Spacing"),
    p("Sphere", "Jitter", Range(0.0, 0.5), "× Spacing", Def("0"), "",
      "Uniform random offset of at most Jitter * Spacing per axis"),
    p("Sphere", "Seed", Integer { min: 0, max: u64::MAX }, "—", Def("0"), "", "Seed of the jitter (SplitMix64)"),
    p("Sphere", "Packing", Enum(PACKINGS), "—", Def("cubic"), "", PACKING_DOC),
    // ---- Mesh generator
    p("Mesh", "Filename", Path, "—", Required, "", "OBJ mesh to fill by ray-parity voxelization, relative to the scene file"),
    p("Mesh", "Spacing", Positive, "length", Required, "", "Voxel size (cubic); the nearest-neighbour distance (fcc)"),
    p("Mesh", "Packing", Enum(PACKINGS), "—", Def("cubic"), "", PACKING_DOC),
    // ---- Surface (the blobby isosurface of a fluid, `softsub::surface`)
    p("Surface", "Radius", Positive, "length", Depends("1.5 × the fluid's ParticleSize"), "",
      "Radius of each particle's soft-object field (Wyvill, McPheeters and Wyvill 1986)"),
    p("Surface", "Threshold", Range(0.0, 1.0), "—", Def("0.75"), "0 < Threshold < 1 (both ends excluded)",
      "Level of the surface: sum of the particles' fields = Threshold"),
    p("Surface", "CellSize", Positive, "length", Depends("the fluid's ParticleSize / 4"), "",
      "Edge of a marching-cubes cell"),
    p("Surface", "VolumeControl", Bool, "—", Def("true"), "",
      "Lower each particle's field as its neighbours crowd it, so the enclosed volume stays N × s³"),
    // ---- Object
    p("Object", "Name", Name, "—", Required, "unique among fluids and objects", "Name of the rigid body"),
    p("Object", "Filename", Path, "—", Depends("none"), "either Filename or Shape, not both",
      "OBJ mesh of the body, relative to the scene file"),
    p("Object", "Shape", Enum(SHAPES), "—", Depends("none"), "either Filename or Shape, not both",
      "Primitive shape of the body"),
    p("Object", "Radius", Positive, "length", Depends("none"),
      "required with Shape Sphere, Cylinder or Cone; refused otherwise", "Radius of the shape"),
    p("Object", "Width", Positive, "length", Depends("none"), "required with Shape Box; refused otherwise",
      "Box size along x"),
    p("Object", "Height", Positive, "length", Depends("none"),
      "required with Shape Box, Cylinder or Cone; refused otherwise", "Size along y"),
    p("Object", "Depth", Positive, "length", Depends("none"), "required with Shape Box; refused otherwise",
      "Box size along z"),
    p("Object", "ParticleSize", Positive, "length", Def("0.5"), "", "Voxel size used to fill the body with particles"),
    p("Object", "UniformScale", Positive, "—", Def("1"), "", "Uniform scale"),
    p("Object", "InitialPosition", Vec3, "length", Def("0 0 0"), "", "Initial position of the body's origin"),
    p("Object", "InitialRotation", Vec3, "degrees", Def("0 0 0"), "", "Euler angles, applied X then Y then Z"),
    p("Object", "InitialLinearVelocity", Vec3, "length/time", Def("0 0 0"), "", "Initial linear velocity"),
    p("Object", "InitialAngularVelocity", Vec3, "radians/time", Def("0 0 0"), "", "Initial angular velocity"),
    p("Object", "NormalAttenuation", UNIT, "—", Def("0.5"), "", "Coefficient of restitution"),
    p("Object", "TangentAttenuation", UNIT, "—", Def("0.9"), "", "Friction (tangential velocity scale)"),
    p("Object", "Mass", Positive, "mass", Def("1"), "", "Mass of the body"),
    p("Object", "IsDynamic", Bool, "—", Def("true"), "", "false: the body never moves"),
    p("Object", "Colour", Colour, "—", Def("0.62 0.64 0.7"), "",
      "RGB colour of the body's mesh (renders, viewer, USD displayColor); an extension: the spec's Object has none"),
    // ---- Fluid: pouring (issue 26; extensions of the spec)
    p("Fluid", "MaxParticles", Integer { min: 0, max: U32 }, "—", Depends("no limit"), "",
      "Most live particles of the fluid at once: an Emitter waits while the fluid has this many"),
    p("Fluid", "Lifespan", Positive, "time", Depends("forever"), "",
      "Age at which a particle is removed (its birth: time 0 for the scene's own particles)"),
    p("Fluid", "LifespanSpread", NonNegative, "time", Def("0"), "only with Lifespan; <= Lifespan",
      "Each particle's lifespan is uniform in [Lifespan - LifespanSpread, Lifespan + LifespanSpread], by its id"),
    p("Fluid", "LifespanSeed", Integer { min: 0, max: u64::MAX }, "—", Def("0"), "",
      "Seed of the lifespans' spread (SplitMix64 of seed and particle id)"),
    // ---- Emitter (inside a Fluid: pours that fluid)
    p("Emitter", "Shape", Enum(EMITTER_SHAPES), "—", Def("Point"), "",
      "Where particles are born: a Point, a Disc (nozzle) facing Direction, a Box volume, a Sphere volume, \
       the surface of an OBJ Mesh (Filename) or the surface of an Object (moving with it)"),
    p("Emitter", "Position", Vec3, "length", Def("0 0 0"), "not with Shape Object",
      "Centre of the shape; Shape Mesh: where the mesh's origin goes"),
    p("Emitter", "Radius", Positive, "length", Def("0.5"), "only with Shape Disc or Sphere",
      "Radius of the disc or sphere"),
    p("Emitter", "Size", Vec3, "length", Def("1 1 1"), "only with Shape Box; each > 0",
      "Edges of the box along x, y, z"),
    p("Emitter", "Filename", Path, "—", Depends("none"),
      "required with Shape Mesh, refused otherwise; a non-empty mesh of positive area without non-manifold edges",
      "OBJ mesh whose surface emits, relative to the scene file (it need not be closed)"),
    p("Emitter", "Rotation", Vec3, "degrees", Def("0 0 0"), "only with Shape Mesh",
      "Euler angles of the mesh, applied X then Y then Z (as an Object's InitialRotation)"),
    p("Emitter", "Scale", Positive, "—", Def("1"), "only with Shape Mesh",
      "Uniform scale of the mesh: a vertex v is placed at Position + R(Rotation) · Scale · v"),
    p("Emitter", "Object", Name, "—", Depends("none"),
      "required with Shape Object, refused otherwise; a declared Object Name",
      "The Object (rigid body, moving or not) whose surface emits, where the body is at each substep"),
    p("Emitter", "Offset", NonNegative, "length", Depends("the MinimumDistance"),
      "only with Shape Mesh or Object",
      "Births lie this far outside the surface, along its outward normal (0: on it)"),
    p("Emitter", "Direction", Vec3, "—", Def("0 -1 0"),
      "not 0 0 0 (normalised)",
      "Direction of the initial velocity, and the disc's normal; Shape Mesh or Object: \
       the outward normal at the birth place unless given"),
    p("Emitter", "Speed", NonNegative, "length/time", Def("1"), "", "Initial speed along Direction"),
    p("Emitter", "Spread", Range(0.0, 180.0), "degrees", Def("0"), "",
      "Half-angle of the cone about Direction the initial velocities are drawn from (uniform on the cap)"),
    p("Emitter", "InheritVelocity", NonNegative, "—", Def("0"), "only with Shape Object",
      "A birth's velocity gains this times the body's velocity at the birth place (v + ω × r)"),
    p("Emitter", "Rate", NonNegative, "particles/time", Depends("required unless RatePerDistance or a Key gives a rate"),
      "not with a Key that gives a Rate",
      "Births per second while active: floor(Rate × (t - Start)) by time t"),
    p("Emitter", "RatePerDistance", NonNegative, "particles/length", Def("0"),
      "only with Shape Object; > 0 needs the fluid's MaxParticles",
      "Speed-driven flow: births per unit of distance the body's centre of mass moves while active, on top of the rate"),
    p("Emitter", "Start", NonNegative, "time", Def("0"), "< End", "Time the emitter starts"),
    p("Emitter", "End", Positive, "time", Depends("never"), "> Start", "Time the emitter stops: births still owed then are dropped"),
    p("Emitter", "Seed", Integer { min: 0, max: u64::MAX }, "—", Def("0"), "",
      "Seed of the birth places and velocities (SplitMix64): the same seed gives the same particles"),
    p("Emitter", "MinimumDistance", Positive, "length", Depends("the fluid's FiniteDistance"), "",
      "No birth closer than this to any particle (the repulsive core): a birth that finds no room waits for a later substep"),
    // ---- Key (inside an Emitter: its rate and on/off state over time)
    p("Key", "Time", NonNegative, "time", Required, "> the previous Key's Time",
      "When the key applies"),
    p("Key", "Rate", NonNegative, "particles/time", Depends("no rate key"),
      "a Key gives Rate or Active or both",
      "The rate at Time: linear between keys giving a rate, held before the first and after the last"),
    p("Key", "Active", Bool, "—", Depends("no on/off key"), "a Key gives Rate or Active or both",
      "Turns the emitter on (true) or off (false) from Time to the next key giving Active (before the first: on)"),
    // ---- Sink (removes the particles of fluids that enter it)
    p("Sink", "Shape", Enum(SINK_SHAPES), "—", Def("Plane"), "",
      "Plane: removes particles behind it, (x - Position) . Normal < 0; Box or Sphere: removes particles inside"),
    p("Sink", "Position", Vec3, "length", Def("0 0 0"), "", "A point of the plane, or the centre of the box or sphere"),
    p("Sink", "Normal", Vec3, "—", Def("0 1 0"), "only with Shape Plane; not 0 0 0", "The plane's normal (kept side)"),
    p("Sink", "Size", Vec3, "length", Def("1 1 1"), "only with Shape Box; each > 0", "Edges of the box"),
    p("Sink", "Radius", Positive, "length", Def("1"), "only with Shape Sphere", "Radius of the sphere"),
    p("Sink", "Fluids", Names, "—", Depends("every fluid"), "declared Fluid Names", "Fluids it removes"),
    // ---- Field (an outside force, as Maya's fields)
    p("Field", "Type", Enum(FIELD_TYPES), "—", Required, "",
      "Uniform: F = Magnitude Direction; Air: F = m Magnitude (Speed Direction - v); Drag: F = -m Magnitude v; \
       Radial: F = Magnitude (x - Position)/r; Newton: F = Magnitude m (Position - x)/max(r, MinDistance)³; \
       Vortex: F = Magnitude (Direction × (x - Position))/|…|; Turbulence: F = Magnitude curl N(Frequency x + Phase t)"),
    p("Field", "Magnitude", Float, "force (Air, Drag: 1/time; Newton: force/mass·length²)", Def("1"), "",
      "Strength of the field"),
    p("Field", "Position", Vec3, "length", Def("0 0 0"), "",
      "Centre of the field (Radial, Newton, Vortex, the volume and the falloff)"),
    p("Field", "Direction", Vec3, "—", Def("0 1 0"), "not 0 0 0 (normalised)",
      "Uniform: the force's direction; Air: the wind's; Vortex: the axis"),
    p("Field", "Speed", NonNegative, "length/time", Def("1"), "only with Type Air", "Air: the wind's speed"),
    p("Field", "MinDistance", Positive, "length", Def("0.1"), "only with Type Newton",
      "Newton: distances below it count as MinDistance"),
    p("Field", "Frequency", Positive, "1/length", Def("1"), "only with Type Turbulence",
      "Turbulence: spatial frequency of the noise"),
    p("Field", "Phase", Float, "1/time", Def("0"), "only with Type Turbulence",
      "Turbulence: how fast the noise drifts (the noise is sampled at Frequency x + Phase t (1, 1, 1))"),
    p("Field", "Refresh", Integer { min: 1, max: U32 }, "substeps", Depends("the Scene's Substeps (once a frame)"),
      "only with Type Turbulence; at most the Scene's Substeps",
      "Turbulence: substeps between evaluations of the noise, counted from each frame's first substep; between them each particle keeps the force evaluated at its position and time then (as Maya evaluates fields once a dynamics step); 1: every substep"),
    p("Field", "MaxDistance", Positive, "length", Depends("unlimited"), "",
      "No force farther than this from Position"),
    p("Field", "Falloff", NonNegative, "—", Def("0"), "only with MaxDistance",
      "The force is scaled by (1 - d / MaxDistance)^Falloff at distance d from Position"),
    p("Field", "Volume", Enum(FIELD_VOLUMES), "—", Def("Infinite"), "",
      "Where it acts: everywhere, or inside a Sphere (Radius), Box (Size) or vertical Cylinder (Radius, height Size's y) about Position"),
    p("Field", "Radius", Positive, "length", Def("1"), "only with Volume Sphere or Cylinder", "Radius of the volume"),
    p("Field", "Size", Vec3, "length", Def("1 1 1"), "only with Volume Box or Cylinder; each > 0",
      "Edges of the box volume (Cylinder: its height is the y)"),
    p("Field", "Affects", Names, "—", Depends("every fluid and object"), "declared Fluid or Object Names",
      "The fluids and objects the field acts on"),
];

/// The declaration of `element/@name`, if any.
pub fn lookup(element: &str, name: &str) -> Option<&'static Param> {
    PARAMS
        .iter()
        .find(|p| p.element == element && p.name == name)
}

/// The parameters of one element, in table order.
pub fn params_of(element: &str) -> impl Iterator<Item = &'static Param> + '_ {
    PARAMS.iter().filter(move |p| p.element == element)
}

/// A number for messages: plain (`0.5`, `-2`, `1000000`), or in exponent notation
/// (`1e-300`, `1.5e20`) when very small or very large, so messages stay short.
pub fn format_number(x: f64) -> String {
    if x == 0.0 || !x.is_finite() || (1e-4..1e15).contains(&x.abs()) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

fn fmt_num(x: f64) -> String {
    format_number(x)
}

/// The rule a kind enforces, in words (as used in error messages and the table).
pub fn kind_rule(kind: &Kind) -> String {
    match kind {
        Float => "a number".into(),
        NonNegative => "a number >= 0".into(),
        Positive => "a number > 0".into(),
        PositiveAtMost(hi) => format!("a number > 0 and <= {}", fmt_num(*hi)),
        Range(lo, hi) => format!("a number in [{}, {}]", fmt_num(*lo), fmt_num(*hi)),
        Integer { min, max } if *max == u64::MAX => format!("an integer >= {min}"),
        Integer { min, max } if *max == u32::MAX as u64 => {
            format!("an integer >= {min} (32-bit)")
        }
        Integer { min, max } => format!("an integer in [{min}, {max}]"),
        Vec3 => "3 numbers".into(),
        BoundedVec3(m) => format!("3 numbers of magnitude <= {}", fmt_num(*m)),
        Colour => "3 numbers in [0, 1]".into(),
        Bool => "true, false, 1 or 0".into(),
        Name => format!("a name of 1 to {MAX_NAME_BYTES} bytes, not . or .., without / or \\"),
        Path => "a non-empty file path".into(),
        Enum(words) => format!("one of {}", words.join(", ")),
        Names => "names separated by spaces".into(),
    }
}

/// Parses one finite number; `Err` is the rule broken.
fn parse_f64(s: &str) -> Result<f64, String> {
    let t = s.trim();
    // Rust also accepts "inf", "NaN", "infinity": parse them, then refuse them below.
    match t.parse::<f64>() {
        Ok(x) if x.is_finite() && x.abs() <= MAX_MAGNITUDE => Ok(x),
        Ok(x) if x.is_finite() => Err(format!(
            "beyond the f32 range (magnitude at most {:.1e}): the grid, the force tables and the GPU are f32 for every precision",
            MAX_MAGNITUDE
        )),
        Ok(_) => Err("must be a finite number (NaN and infinities are refused)".into()),
        Err(_) if t.contains(',') => {
            Err("not a number (use `.` as the decimal point and spaces between numbers)".into())
        }
        Err(_) => Err("not a number".into()),
    }
}

/// Parses and validates `text` as `kind`. `Err` is the rule broken, ready for a message
/// such as ``attribute `Viscosity` = "-1": must be >= 0``.
pub fn parse_value(kind: &Kind, text: &str) -> Result<Value, String> {
    match kind {
        Float => parse_f64(text).map(Value::Float),
        NonNegative => {
            let x = parse_f64(text)?;
            if x >= 0.0 {
                Ok(Value::Float(x))
            } else {
                Err("must be >= 0".into())
            }
        }
        Positive => {
            let x = parse_f64(text)?;
            if x > 0.0 {
                Ok(Value::Float(x))
            } else {
                Err("must be > 0".into())
            }
        }
        PositiveAtMost(hi) => {
            let x = parse_f64(text)?;
            if x > 0.0 && x <= *hi {
                Ok(Value::Float(x))
            } else {
                Err(format!("must be > 0 and <= {}", fmt_num(*hi)))
            }
        }
        Range(lo, hi) => {
            let x = parse_f64(text)?;
            if x >= *lo && x <= *hi {
                Ok(Value::Float(x))
            } else {
                Err(format!("must be in [{}, {}]", fmt_num(*lo), fmt_num(*hi)))
            }
        }
        Integer { min, max } => {
            let t = text.trim();
            let rule = || kind_rule(kind);
            if t.is_empty() || !t.bytes().all(|b| b.is_ascii_digit()) {
                return Err(format!("must be {}", rule()));
            }
            match t.parse::<u64>() {
                Ok(n) if n >= *min && n <= *max => Ok(Value::Int(n)),
                _ => Err(format!("must be {}", rule())),
            }
        }
        Vec3 | Colour | BoundedVec3(_) => {
            let parts: Vec<&str> = text.split_whitespace().collect();
            if parts.len() != 3 {
                let hint = if text.contains(',') {
                    ", use spaces, not commas"
                } else {
                    ""
                };
                return Err(format!(
                    "must be 3 numbers separated by spaces (found {}{hint})",
                    parts.len()
                ));
            }
            let mut v = [0.0; 3];
            for (slot, part) in v.iter_mut().zip(&parts) {
                *slot = parse_f64(part).map_err(|e| format!("`{part}`: {e}"))?;
            }
            if *kind == Colour && v.iter().any(|c| !(0.0..=1.0).contains(c)) {
                return Err("each component must be in [0, 1]".into());
            }
            if let BoundedVec3(m) = kind
                && v.iter().any(|c| c.abs() > *m)
            {
                return Err(format!(
                    "each component must have magnitude <= {}",
                    fmt_num(*m)
                ));
            }
            Ok(Value::Vec3(v))
        }
        Bool => match text.trim() {
            "true" | "1" => Ok(Value::Bool(true)),
            "false" | "0" => Ok(Value::Bool(false)),
            _ => Err("must be true, false, 1 or 0".into()),
        },
        Name => {
            if text.is_empty() {
                Err("must not be empty".into())
            } else if text == "." || text == ".." {
                Err("must not be `.` or `..` (names become file names)".into())
            } else if text.len() > MAX_NAME_BYTES {
                Err(format!(
                    "too long: {} bytes, at most {MAX_NAME_BYTES} (names become file names, limited to 255 bytes with their suffixes)",
                    text.len()
                ))
            } else if text.contains(['/', '\\']) || text.chars().any(char::is_control) {
                Err(
                    "must not contain `/`, `\\` or control characters (names become file names)"
                        .into(),
                )
            } else {
                Ok(Value::Text(text.to_string()))
            }
        }
        Path => {
            if text.trim().is_empty() {
                Err("must not be empty".into())
            } else {
                Ok(Value::Text(text.to_string()))
            }
        }
        Names => {
            let names: Vec<&str> = text.split_whitespace().collect();
            if names.is_empty() {
                return Err("must name at least one Fluid or Object".into());
            }
            for n in names {
                parse_value(&Name, n).map_err(|e| format!("`{n}`: {e}"))?;
            }
            Ok(Value::Text(text.to_string()))
        }
        Enum(words) => {
            if words.contains(&text) {
                Ok(Value::Text(text.to_string()))
            } else {
                Err(format!("must be one of {}", words.join(", ")))
            }
        }
    }
}

fn md_escape(s: &str) -> String {
    s.replace('|', "\\|")
}

/// The element tree as a Markdown list (for `scenes/README.md`): each element under its
/// parent, with how often it may appear and whether it holds text, from [`ELEMENTS`].
pub fn markdown_tree() -> String {
    fn walk(out: &mut String, e: &ElementDecl, depth: usize) {
        let times = match e.multiplicity {
            Multiplicity::AtMostOne if e.parent.is_none() => "the root, once",
            Multiplicity::AtMostOne => "at most once",
            Multiplicity::Many => "any number",
        };
        let text = if e.text { "; its text is the data" } else { "" };
        out.push_str(&format!(
            "{}- `<{}>` ({times}{text})\n",
            "  ".repeat(depth),
            e.name
        ));
        for child in children_of(e.name) {
            walk(out, child, depth + 1);
        }
    }
    let mut out = String::new();
    for root in ELEMENTS.iter().filter(|e| e.parent.is_none()) {
        walk(&mut out, root, 0);
    }
    out
}

/// The parameter table as Markdown (for the README): element, attribute, kind/range,
/// unit, default, rule, meaning.
pub fn markdown_table() -> String {
    let mut out = String::from(
        "| Element | Attribute | Values | Unit | Default | Rule | Meaning |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for p in PARAMS {
        let default = match p.default {
            Required => "**required**".to_string(),
            Def(v) => format!("`{v}`"),
            Depends(t) => t.to_string(),
        };
        out.push_str(&format!(
            "| `{}` | `{}` | {} | {} | {} | {} | {} |\n",
            p.element,
            p.name,
            md_escape(&kind_rule(&p.kind)),
            md_escape(p.unit),
            md_escape(&default),
            md_escape(p.rule),
            md_escape(p.doc),
        ));
    }
    out
}

/// A kind as JSON: `{"type": ..}` with its bounds (`min`, `max`) or `words`, and the
/// rule in words (`values`, as [`kind_rule`] says it).
fn kind_json(kind: &Kind) -> serde_json::Value {
    use serde_json::json;
    let mut v = match kind {
        Float => json!({"type": "float"}),
        NonNegative => json!({"type": "float", "min": 0.0}),
        Positive => json!({"type": "float", "min": 0.0, "min_exclusive": true}),
        PositiveAtMost(hi) => {
            json!({"type": "float", "min": 0.0, "min_exclusive": true, "max": hi})
        }
        Range(lo, hi) => json!({"type": "float", "min": lo, "max": hi}),
        Integer { min, max } => json!({"type": "integer", "min": min, "max": max}),
        Vec3 => json!({"type": "vec3"}),
        BoundedVec3(m) => json!({"type": "vec3", "min": -m, "max": m}),
        Colour => json!({"type": "colour", "min": 0.0, "max": 1.0}),
        Bool => json!({"type": "bool"}),
        Name => json!({"type": "name", "max_bytes": MAX_NAME_BYTES}),
        Path => json!({"type": "path"}),
        Enum(words) => json!({"type": "enum", "words": words}),
        Names => json!({"type": "names"}),
    };
    v["values"] = kind_rule(kind).into();
    v
}

/// [`ELEMENTS`] and [`PARAMS`] as JSON (`softsub params --json`), for tools that build
/// their own forms from them (the Blender add-on does): `elements` (name, parent,
/// `multiplicity` `at_most_one` or `many`, `text`) and `params` (element, name, `kind`
/// (`type`; `min`, `max`, `min_exclusive` or `words` where the kind has them; `values`,
/// the rule in words), unit, `default` (`{"required": true}`, `{"value": text}` or
/// `{"depends": why}`), rule, doc), in table order.
pub fn json() -> serde_json::Value {
    use serde_json::json;
    let elements: Vec<serde_json::Value> = ELEMENTS
        .iter()
        .map(|e| {
            json!({
                "name": e.name,
                "parent": e.parent,
                "multiplicity": match e.multiplicity {
                    Multiplicity::AtMostOne => "at_most_one",
                    Multiplicity::Many => "many",
                },
                "text": e.text,
            })
        })
        .collect();
    let params: Vec<serde_json::Value> = PARAMS
        .iter()
        .map(|p| {
            json!({
                "element": p.element,
                "name": p.name,
                "kind": kind_json(&p.kind),
                "unit": p.unit,
                "default": match p.default {
                    Required => json!({"required": true}),
                    Def(v) => json!({"value": v}),
                    Depends(t) => json!({"depends": t}),
                },
                "rule": p.rule,
                "doc": p.doc,
            })
        })
        .collect();
    json!({"elements": elements, "params": params})
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    #[test]
    fn no_duplicate_parameters() {
        let mut seen = HashSet::new();
        for p in PARAMS {
            assert!(
                seen.insert((p.element, p.name)),
                "duplicate {}/@{}",
                p.element,
                p.name
            );
        }
    }

    #[test]
    fn every_parameter_belongs_to_a_declared_element() {
        for p in PARAMS {
            assert!(
                element(p.element).is_some(),
                "{} is not in ELEMENTS",
                p.element
            );
        }
    }

    #[test]
    fn element_names_are_unique() {
        let mut seen = HashSet::new();
        for e in ELEMENTS {
            assert!(seen.insert(e.name), "duplicate element {}", e.name);
            if let Some(parent) = e.parent {
                assert!(element(parent).is_some(), "parent {parent} undeclared");
            }
        }
    }

    #[test]
    fn every_default_parses_under_its_kind() {
        for p in PARAMS {
            if let Def(v) = p.default {
                assert!(
                    parse_value(&p.kind, v).is_ok(),
                    "{}/@{} default {v:?}",
                    p.element,
                    p.name
                );
            }
        }
    }

    #[test]
    fn values() {
        assert_eq!(parse_value(&Float, "1e-3"), Ok(Value::Float(1e-3)));
        assert!(parse_value(&Float, "NaN").is_err());
        assert!(parse_value(&Float, "inf").is_err());
        assert!(parse_value(&Float, "1e400").is_err());
        assert!(parse_value(&Float, "1,5").unwrap_err().contains('.'));
        assert!(
            parse_value(&NonNegative, "-1")
                .unwrap_err()
                .contains(">= 0")
        );
        assert!(parse_value(&Positive, "0").unwrap_err().contains("> 0"));
        assert_eq!(
            parse_value(&Vec3, " 0  -1\t2 "),
            Ok(Value::Vec3([0.0, -1.0, 2.0]))
        );
        assert!(parse_value(&Vec3, "0 1").is_err());
        assert!(parse_value(&Vec3, "0 1 2 3").is_err());
        assert!(parse_value(&Colour, "1 2 0").is_err());
        assert_eq!(parse_value(&Bool, "1"), Ok(Value::Bool(true)));
        assert!(parse_value(&Bool, "yes").is_err());
        let int1 = Integer { min: 1, max: U32 };
        assert!(parse_value(&int1, "0").is_err());
        assert!(parse_value(&int1, "2.0").is_err());
        assert!(parse_value(&int1, "-3").is_err());
        assert!(parse_value(&int1, "99999999999").is_err());
        assert_eq!(parse_value(&int1, "8"), Ok(Value::Int(8)));
        assert!(parse_value(&Enum(FUNCTIONS), "linear").is_err());
        assert!(parse_value(&Name, "a/b").is_err());
        assert!(parse_value(&Name, "").is_err());
        assert!(parse_value(&Name, ".").is_err());
        assert!(parse_value(&Name, "..").is_err());
        assert!(parse_value(&Name, "...").is_ok());
        assert!(parse_value(&Name, &"x".repeat(MAX_NAME_BYTES)).is_ok());
        assert!(parse_value(&Name, &"x".repeat(MAX_NAME_BYTES + 1)).is_err());
        assert!(parse_value(&Float, "3.4e38").is_ok());
        assert!(parse_value(&Float, "1e39").unwrap_err().contains("f32"));
        assert!(parse_value(&Vec3, "1e39 0 0").unwrap_err().contains("f32"));
        assert!(parse_value(&Float, "-1e300").is_err());
        let fps = PositiveAtMost(MAX_FRAMES_PER_SECOND);
        assert!(parse_value(&fps, "6000").is_ok());
        assert!(parse_value(&fps, "6000.5").unwrap_err().contains("6000"));
        assert!(parse_value(&fps, "0").is_err());
    }

    #[test]
    fn tree_lists_every_element_once_under_its_parent() {
        let md = markdown_tree();
        assert_eq!(md.lines().count(), ELEMENTS.len(), "{md}");
        assert!(md.starts_with("- `<Scene>` (the root, once)\n"), "{md}");
        assert!(md.contains("\n  - `<Fluid>` (any number)\n"), "{md}");
        assert!(
            md.contains("\n    - `<Particles>` (at most once; its text is the data)\n"),
            "{md}"
        );
    }

    #[test]
    fn markdown_has_every_row() {
        let md = markdown_table();
        assert_eq!(md.lines().count(), PARAMS.len() + 2);
        assert!(md.contains("| `Fluid` | `Viscosity` | a number >= 0 | 1/time | `0.5` |"));
    }

    #[test]
    fn json_has_every_parameter_with_its_kind() {
        let j = json();
        let params = j["params"].as_array().unwrap();
        assert_eq!(params.len(), PARAMS.len());
        assert_eq!(j["elements"].as_array().unwrap().len(), ELEMENTS.len());
        let visc = params
            .iter()
            .find(|p| p["element"] == "Fluid" && p["name"] == "Viscosity")
            .unwrap();
        assert_eq!(visc["kind"]["type"], "float");
        assert_eq!(visc["kind"]["min"], 0.0);
        assert_eq!(visc["unit"], "1/time");
        assert_eq!(visc["default"]["value"], "0.5");
        let shape = params
            .iter()
            .find(|p| p["element"] == "Object" && p["name"] == "Shape")
            .unwrap();
        assert_eq!(shape["kind"]["words"][1], "Box");
        assert_eq!(shape["default"]["depends"], "none");
    }
}
