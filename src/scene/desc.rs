//! The scene description types: plain data, every default applied. [`SceneDesc`] is a
//! whole scene; the rest are its parts.

/// A whole scene, as read from a `.scene` file, with every default applied.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneDesc {
    /// `Scene/@Name`; defaults to the file's stem. Names the output folders.
    pub name: String,
    /// Frames per second of the output (`FramesPerSecond`, 1/time). Default 24.
    pub frames_per_second: f64,
    /// Frames to simulate (`Frames`). Default 120. The command line may override.
    pub frames: u32,
    /// Updates per frame (`Substeps`, the thesis's `updateNum`). Default 8.
    pub substeps: u32,
    /// Optional camera, only used by previews.
    pub camera: Option<CameraDesc>,
    /// The container and gravity. `None`: no `<Environment>` element, so no walls
    /// and the default gravity.
    pub environment: Option<EnvironmentDesc>,
    /// Gravity acceleration (length/time²). `Environment/@Gravity`, default `0 -9.81 0`.
    pub gravity: [f64; 3],
    /// The global functions and the per-pair dictionary.
    pub interactions: InteractionsDesc,
    /// Fluids in file order.
    pub fluids: Vec<FluidDesc>,
    /// Objects (rigid bodies) in file order.
    pub objects: Vec<ObjectDesc>,
    /// `<Sink>`s in file order.
    pub sinks: Vec<SinkDesc>,
    /// `<Field>`s in file order.
    pub fields: Vec<FieldDesc>,
}

impl SceneDesc {
    /// Whether some fluid's particle count can change during a run (an emitter, a
    /// lifespan or a sink).
    pub fn pours(&self) -> bool {
        !self.sinks.is_empty() || self.fluids.iter().any(|f| f.pour.changes_count())
    }

    /// Whether fluid `k`'s (file order) particle count can change during a run: it has
    /// an emitter or a lifespan, or a sink removes it. Its frames then carry each
    /// particle's id, and its count is the frame's own.
    pub fn fluid_changes_count(&self, k: usize) -> bool {
        self.fluids.get(k).is_some_and(|f| f.pour.changes_count())
            || self.sinks.iter().any(|s| s.fluids.contains(&k))
    }
    /// Total number of fluid particles in the scene.
    pub fn fluid_particle_count(&self) -> usize {
        self.fluids.iter().map(|f| f.positions.len()).sum()
    }
    /// Time step of one substep, in seconds: `1 / (FramesPerSecond * Substeps)`.
    pub fn dt(&self) -> f64 {
        1.0 / (self.frames_per_second * self.substeps as f64)
    }
}

/// `<Camera Eye VerticalAngle HorizontalAngle/>`.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraDesc {
    /// Camera position (length).
    pub eye: [f64; 3],
    /// Degrees.
    pub vertical_angle: f64,
    /// Degrees.
    pub horizontal_angle: f64,
    /// Vertical field of view (degrees), default 45.
    pub field_of_view: f64,
}

/// `<Environment>`: the box container. `x ∈ [-Width/2, Width/2]`, `y ∈ [0, Height]`,
/// `z ∈ [-Depth/2, Depth/2]`.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvironmentDesc {
    /// Container width along x (length), > 0.
    pub width: f64,
    /// Container height along y (length), > 0; the floor is y = 0.
    pub height: f64,
    /// Container depth along z (length), > 0.
    pub depth: f64,
    /// Reflectivity of the floor (previews only).
    pub reflective: bool,
    /// Restitution of the walls, in [0, 1]: the normal velocity is reversed and scaled by it.
    pub normal_attenuation: f64,
    /// Friction of the walls, in [0, 1]: the tangential velocity is scaled by it.
    pub tangent_attenuation: f64,
}

impl EnvironmentDesc {
    /// Lower corner of the container (length).
    pub fn min(&self) -> [f64; 3] {
        [-self.width / 2.0, 0.0, -self.depth / 2.0]
    }
    /// Upper corner of the container (length).
    pub fn max(&self) -> [f64; 3] {
        [self.width / 2.0, self.height, self.depth / 2.0]
    }

    /// Which of `points` (length) start outside the container, by wall, or `None` when
    /// all are inside. The walls' own rule (`crate::model::walls`): a particle's
    /// *centre* must lie in `[min, max]` on every axis, ends included; its size does
    /// not count (a particle centred on a wall is inside). A particle outside is moved
    /// onto the wall at the first substep, on top of its neighbours there. The test is
    /// in `f64`; it holds in the solvers' `f32` too, since rounding is monotonic (a
    /// centre `<= max` stays `<=` the rounded `max`).
    pub fn outside(&self, points: impl IntoIterator<Item = [f64; 3]>) -> Option<Outside> {
        let (lo, hi) = (self.min(), self.max());
        let mut out = Outside {
            total: 0,
            count: 0,
            first: None,
            walls: [WallExcess::default(); 6],
            limits: (lo, hi),
        };
        for (i, p) in points.into_iter().enumerate() {
            out.total += 1;
            let mut past = false;
            for k in 0..3 {
                for (side, excess) in [(2 * k, lo[k] - p[k]), (2 * k + 1, p[k] - hi[k])] {
                    if excess > 0.0 {
                        past = true;
                        let w = &mut out.walls[side];
                        w.count += 1;
                        w.excess = w.excess.max(excess);
                    }
                }
            }
            if past {
                out.count += 1;
                out.first.get_or_insert((i, p));
            }
        }
        (out.count > 0).then_some(out)
    }
}

/// The particles of one generator or object that start outside the container: see
/// [`EnvironmentDesc::outside`]. Its `Display` reads `3 of 120 particles start outside
/// the container: 3 below the floor y = 0, by up to 0.5; the first is particle 0 at
/// (0, -0.5, 0); the walls hold particle centres in x [-10, 10], y [0, 16], z [-6, 6]`
/// (lengths past a wall and positions to 3 decimals).
#[derive(Debug, Clone, PartialEq)]
pub struct Outside {
    /// Particles looked at.
    pub total: usize,
    /// Particles outside (past one wall or more).
    pub count: usize,
    /// The first particle outside: its index among the points and its position (length).
    pub first: Option<(usize, [f64; 3])>,
    /// Per wall, in the order x min, x max, y min (the floor), y max, z min, z max.
    pub walls: [WallExcess; 6],
    /// The container's corners (length).
    pub limits: ([f64; 3], [f64; 3]),
}

/// How many particles lie past one wall, and the farthest by how much (length).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct WallExcess {
    pub count: usize,
    /// The largest distance (length) of a particle centre past the wall.
    pub excess: f64,
}

/// A length for messages, to 3 decimals without trailing zeros (`1.09`, `-0.5`, `3`).
fn short(x: f64) -> String {
    let s = format!("{x:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}

impl std::fmt::Display for Outside {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let n = crate::scene::params::format_number;
        const SIDES: [&str; 6] = [
            "left of the wall x = ",
            "right of the wall x = ",
            "below the floor y = ",
            "above the ceiling y = ",
            "behind the wall z = ",
            "in front of the wall z = ",
        ];
        let (lo, hi) = self.limits;
        write!(
            f,
            "{} of {} particles start outside the container:",
            self.count, self.total
        )?;
        let mut sep = " ";
        for (side, w) in self.walls.iter().enumerate() {
            if w.count == 0 {
                continue;
            }
            let k = side / 2;
            let plane = if side % 2 == 0 { lo[k] } else { hi[k] };
            write!(
                f,
                "{sep}{} {}{}, by up to {}",
                w.count,
                SIDES[side],
                n(plane),
                short(w.excess)
            )?;
            sep = "; ";
        }
        if let Some((i, p)) = self.first {
            write!(
                f,
                "; the first is particle {i} at ({}, {}, {})",
                short(p[0]),
                short(p[1]),
                short(p[2])
            )?;
        }
        write!(
            f,
            "; the walls hold particle centres in x [{}, {}], y [{}, {}], z [{}, {}]",
            n(lo[0]),
            n(hi[0]),
            n(lo[1]),
            n(hi[1]),
            n(lo[2]),
            n(hi[2])
        )
    }
}

/// The shape of a sampled force function. Positive force = repulsive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FunctionShape {
    /// `f(r) = Intercept + Slope * r` (force, force/length).
    Linear { intercept: f64, slope: f64 },
    /// `f(r) = 4 * Amplitude * ((FiniteDistance/r)^12 - (FiniteDistance/r)^6)`
    /// (Amplitude in force, FiniteDistance in length).
    LennardJones {
        amplitude: f64,
        finite_distance: f64,
    },
}

/// In the scene file's terms: `Lennard-Jones (Amplitude 2, FiniteDistance 1)`,
/// `linear (Intercept 28, Slope -20)`.
impl std::fmt::Display for FunctionShape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Linear { intercept, slope } => {
                write!(f, "linear (Intercept {intercept}, Slope {slope})")
            }
            Self::LennardJones {
                amplitude,
                finite_distance,
            } => write!(
                f,
                "Lennard-Jones (Amplitude {amplitude}, FiniteDistance {finite_distance})"
            ),
        }
    }
}

/// A force function between two particles: a shape, clamped to
/// `[minimum_force, maximum_force]`, zero for `r >= distance`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceFunctionDesc {
    pub shape: FunctionShape,
    /// Cut-off distance (length), > 0.
    pub distance: f64,
    /// Lower clamp (force).
    pub minimum_force: f64,
    /// Upper clamp (force), >= minimum_force.
    pub maximum_force: f64,
}

impl ForceFunctionDesc {
    /// The rest distance (length): where the force is zero, the equilibrium of two
    /// particles. `FiniteDistance` for a Lennard-Jones function; for a linear one its
    /// zero `-Intercept / Slope` when that lies in `(0, Distance]`, else `Distance`.
    /// The one rule the stability assessment and the energy measures use.
    pub fn rest_distance(&self) -> f64 {
        match self.shape {
            FunctionShape::LennardJones {
                finite_distance, ..
            } => finite_distance,
            FunctionShape::Linear { intercept, slope } if slope != 0.0 => {
                let z = -intercept / slope;
                if z > 0.0 && z <= self.distance {
                    z
                } else {
                    self.distance
                }
            }
            FunctionShape::Linear { .. } => self.distance,
        }
    }
}

/// A global interaction (`FluidFluid` or `FluidObject`) or one `Pair`: a function plus
/// the relative-velocity damping along the contact normal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InteractionDesc {
    pub function: ForceFunctionDesc,
    /// `Damping` (1/time, per unit mass): adds `Damping * ((v_j - v_i) . n) n`. Default 0.
    pub damping: f64,
}

/// `<Pair A B ...>`: overrides the global function between two named entities.
///
/// `A` and `B` name a fluid or an object (not two objects: they collide by impulses). A
/// `Pair` with `A == B` naming a fluid replaces that fluid's own function. Attributes
/// left out take the values of the interaction overridden (`FluidFluid`, `FluidObject`
/// or the fluid's own function, damping 0); see [`crate::scene::parse`].
#[derive(Debug, Clone, PartialEq)]
pub struct PairDesc {
    /// Name of a fluid or object.
    pub a: String,
    /// Name of a fluid or object (may equal `a` only for a fluid: it then replaces the
    /// fluid's own Lennard-Jones function).
    pub b: String,
    pub interaction: InteractionDesc,
}

/// `<Interactions>`: the thesis's two global functions and its dictionary.
#[derive(Debug, Clone, PartialEq)]
pub struct InteractionsDesc {
    /// Between particles of two different fluids. Default: thesis Figure 2.3.4, the
    /// spec's example: Linear, Intercept 10, Slope -10, Distance 1, clamp [0, 5]
    /// (5 at contact, falling to 0 at 1.0).
    pub fluid_fluid: InteractionDesc,
    /// Between a fluid particle and an object particle. Default: thesis Figure 2.3.3,
    /// the spec's example: Linear, Intercept 7.5, Slope -5, Distance 1.5, clamp [0, 5]
    /// (5 at contact, falling to 0 at 1.5).
    pub fluid_object: InteractionDesc,
    /// Per-pair overrides, in file order.
    pub pairs: Vec<PairDesc>,
}

impl Default for InteractionsDesc {
    fn default() -> Self {
        InteractionsDesc {
            fluid_fluid: InteractionDesc {
                function: ForceFunctionDesc {
                    shape: FunctionShape::Linear {
                        intercept: 10.0,
                        slope: -10.0,
                    },
                    distance: 1.0,
                    minimum_force: 0.0,
                    maximum_force: 5.0,
                },
                damping: 0.0,
            },
            fluid_object: InteractionDesc {
                function: ForceFunctionDesc {
                    shape: FunctionShape::Linear {
                        intercept: 7.5,
                        slope: -5.0,
                    },
                    distance: 1.5,
                    minimum_force: 0.0,
                    maximum_force: 5.0,
                },
                damping: 0.0,
            },
            pairs: Vec::new(),
        }
    }
}

/// `<Fluid>`: one substance.
#[derive(Debug, Clone, PartialEq)]
pub struct FluidDesc {
    /// Unique among fluids and objects.
    pub name: String,
    /// The fluid's own Lennard-Jones function (`InteractionDistance`, `Amplitude`,
    /// `FiniteDistance`, `MinimumForce`, `MaximumForce`).
    pub function: ForceFunctionDesc,
    /// `Viscosity` (1/time, per unit mass): adds `Viscosity * (v_j - v_i)` for every
    /// neighbour j of the same fluid within `InteractionDistance`.
    pub viscosity: f64,
    /// Initial velocity of every particle (length/time).
    pub initial_speed: [f64; 3],
    /// Particle diameter (length), previews and voxel size.
    pub particle_size: f64,
    /// RGB in [0, 1], previews only.
    pub colour: [f64; 3],
    /// Mass of each particle (mass), > 0. Default 1.
    pub particle_mass: f64,
    /// Initial positions (length), in file order: the `<Particles>` text first, then
    /// each generator in order.
    pub positions: Vec<[f64; 3]>,
    /// The `<Surface>` element (all defaults when absent).
    pub surface: SurfaceDesc,
    /// Emitters, lifespans and the particle limit (issue 26).
    pub pour: PourDesc,
}

/// `<Surface>` inside a `<Fluid>` (spec, "`Surface`"). `None` takes the spec's default,
/// resolved by `softsub::surface::SurfaceSettings::of`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SurfaceDesc {
    /// `Radius` (length) of each particle's field; default `1.5 × ParticleSize`.
    pub radius: Option<f64>,
    /// `Threshold` in `(0, 1)`; default `0.75`.
    pub threshold: Option<f64>,
    /// `CellSize` (length) of a marching-cubes cell; default `ParticleSize / 4`.
    pub cell_size: Option<f64>,
    /// `VolumeControl`; default `true`.
    pub volume_control: Option<bool>,
    /// Not an attribute: when every particle of the fluid comes from generators with one
    /// spacing and packing, the edge (length) of one particle's share of the volume, the
    /// `s` of the volume `N × s³`: the generators' `Spacing` in a cubic lattice,
    /// `Spacing / 2^(1/6)` in a close-packed one (`Packing="fcc"`).
    pub lattice_spacing: Option<f64>,
}

/// Geometry of an object.
#[derive(Debug, Clone, PartialEq)]
pub enum ObjectShape {
    Sphere {
        radius: f64,
    },
    Box {
        width: f64,
        height: f64,
        depth: f64,
    },
    Cylinder {
        radius: f64,
        height: f64,
    },
    Cone {
        radius: f64,
        height: f64,
    },
    /// An OBJ mesh, the path resolved against the scene file's folder.
    Mesh {
        filename: std::path::PathBuf,
    },
}

/// `<Object>`: a rigid body made of particles.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectDesc {
    pub name: String,
    pub shape: ObjectShape,
    /// Voxel size used to fill the shape with particles (length), > 0.
    pub particle_size: f64,
    /// Uniform scale, > 0.
    pub uniform_scale: f64,
    /// Initial position of the body's origin (length).
    pub initial_position: [f64; 3],
    /// Euler angles in degrees, applied X then Y then Z.
    pub initial_rotation: [f64; 3],
    /// length/time.
    pub initial_linear_velocity: [f64; 3],
    /// radians/time.
    pub initial_angular_velocity: [f64; 3],
    /// Restitution in [0, 1].
    pub normal_attenuation: f64,
    /// Friction (tangent velocity scale) in [0, 1].
    pub tangent_attenuation: f64,
    /// Mass, > 0.
    pub mass: f64,
    pub is_dynamic: bool,
    /// RGB in [0, 1] of the body's mesh (`Colour`, an extension of the spec): renders,
    /// the viewer and the USD stage's `displayColor`. Default
    /// [`ObjectDesc::default_colour`], a neutral grey.
    pub colour: [f64; 3],
}

impl ObjectDesc {
    /// The `Colour` of an object that gives none: `Object/@Colour`'s declared default
    /// in [`crate::scene::params::PARAMS`].
    pub fn default_colour() -> [f64; 3] {
        use crate::scene::params::{self, DefaultValue, Value};
        let declared = params::lookup("Object", "Colour").and_then(|p| match p.default {
            DefaultValue::Value(text) => params::parse_value(&p.kind, text).ok(),
            _ => None,
        });
        match declared {
            Some(Value::Vec3(c)) => c,
            // The table's unit tests parse every declared default.
            _ => unreachable!("Object/@Colour declares a colour default"),
        }
    }
}

/// Where an `<Emitter>` gives birth (`Emitter/@Shape`).
#[derive(Debug, Clone, PartialEq, Default)]
pub enum EmitterShape {
    /// At `Position`.
    #[default]
    Point,
    /// Uniformly on the disc of `Radius` (length) about `Position`, facing `Direction`.
    Disc { radius: f64 },
    /// Uniformly in the box of edges `size` (length) centred on `Position`.
    Box { size: [f64; 3] },
    /// Uniformly in the ball of `radius` (length) about `Position`.
    Sphere { radius: f64 },
    /// Uniformly (by area) on the surface of an OBJ mesh: `filename` resolved against
    /// the scene file's folder, `mesh` its triangles placed in the world (length:
    /// `Position + R(Rotation) · Scale · v` for each vertex `v`), checked non-empty,
    /// of positive area and without non-manifold edges.
    Mesh {
        filename: std::path::PathBuf,
        mesh: std::sync::Arc<crate::geometry::mesh::Mesh>,
    },
    /// Uniformly (by area) on the surface of `<Object>` `name`, number `object` in
    /// [`SceneDesc::objects`], moving with its body.
    Object { name: String, object: usize },
}

impl EmitterShape {
    /// Whether births lie on a surface (`Mesh`, `Object`).
    pub fn is_surface(&self) -> bool {
        matches!(
            self,
            EmitterShape::Mesh { .. } | EmitterShape::Object { .. }
        )
    }
}

/// One `<Key>` of an `<Emitter>`: at `time` (seconds) the rate (particles/time) takes
/// `rate` (linear between keys that give one) and/or the emitter turns on or off
/// (`active`, held until the next key that gives one).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EmitterKey {
    pub time: f64,
    pub rate: Option<f64>,
    pub active: Option<bool>,
}

/// `<Emitter>` inside a `<Fluid>`: pours that fluid (see `crate::model::emit`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EmitterDesc {
    pub shape: EmitterShape,
    /// Centre of the shape (length).
    pub position: [f64; 3],
    /// Unit direction of the initial velocity and the disc's normal.
    pub direction: [f64; 3],
    /// `Mesh` and `Object` shapes: the initial velocity is along the surface's outward
    /// normal at the birth place (`Direction` not given), not along `direction`.
    pub along_normal: bool,
    /// Initial speed (length/time).
    pub speed: f64,
    /// Half-angle (degrees) of the cone of initial velocities about `direction`.
    pub spread: f64,
    /// Births per second (particles/time) while active, when no key gives a rate.
    pub rate: f64,
    /// Births per unit of distance (particles/length) the emitter's body moves
    /// (`Object` shape; its centre of mass), on top of the rate.
    pub rate_per_distance: f64,
    /// Fraction (dimensionless) of the emitter's velocity at the birth place a birth
    /// inherits (`Object` shape: the body's `v + ω × r`).
    pub inherit_velocity: f64,
    /// `Mesh` and `Object` shapes: births lie this far (length) outside the surface,
    /// along its normal.
    pub offset: f64,
    /// Start time (seconds).
    pub start: f64,
    /// End time (seconds); `f64::INFINITY`: never.
    pub end: f64,
    /// `<Key>`s by ascending time: the rate and the on/off state over time.
    pub keys: Vec<EmitterKey>,
    /// Seed of the birth places and velocities.
    pub seed: u64,
    /// No birth closer than this (length) to any particle.
    pub minimum_distance: f64,
}

/// A fluid's pouring parameters: `MaxParticles`, `Lifespan`, `LifespanSpread`,
/// `LifespanSeed`, and its `<Emitter>`s.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PourDesc {
    /// Most live particles at once; `None`: no limit.
    pub max_particles: Option<u32>,
    /// Age (seconds) at which a particle is removed; `None`: never.
    pub lifespan: Option<f64>,
    /// Half-width (seconds) of the uniform spread of each particle's lifespan.
    pub lifespan_spread: f64,
    /// Seed of the lifespans' spread.
    pub lifespan_seed: u64,
    /// The fluid's emitters, in file order.
    pub emitters: Vec<EmitterDesc>,
}

impl PourDesc {
    /// Whether the fluid's particle count can change during a run.
    pub fn changes_count(&self) -> bool {
        self.lifespan.is_some() || !self.emitters.is_empty()
    }
}

/// `Sink/@Shape`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SinkShape {
    /// Removes particles with `(x - position) . normal < 0` (`normal` a unit vector).
    Plane { normal: [f64; 3] },
    /// Removes particles inside the box of edges `size` (length) centred on `position`.
    Box { size: [f64; 3] },
    /// Removes particles inside the ball of `radius` (length) about `position`.
    Sphere { radius: f64 },
}

/// `<Sink>`: removes the particles of some fluids that are in it.
#[derive(Debug, Clone, PartialEq)]
pub struct SinkDesc {
    pub shape: SinkShape,
    /// A point of the plane or the centre (length).
    pub position: [f64; 3],
    /// The fluids (indices in file order) it removes.
    pub fluids: Vec<usize>,
}

/// `Field/@Type`, with the parameters only one type has.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FieldType {
    /// `F = Magnitude · Direction` (force).
    Uniform,
    /// `F = m · Magnitude · (speed · Direction − v)` (Magnitude in 1/time).
    Air { speed: f64 },
    /// `F = −m · Magnitude · v` (Magnitude in 1/time).
    Drag,
    /// `F = Magnitude · (x − Position)/r` (force; positive pushes away).
    Radial,
    /// `F = Magnitude · m · (Position − x)/max(r, min_distance)³` (positive attracts).
    Newton { min_distance: f64 },
    /// `F = Magnitude · unit(Direction × (x − Position))` (force, about the axis).
    Vortex,
    /// `F = Magnitude · curl N(frequency · x + phase · t · (1, 1, 1))`, `N` a vector of
    /// three gradient noises (`crate::model::fields::curl_noise`), evaluated every
    /// `refresh` substeps (counted from each frame's first; `None`: once a frame) and
    /// held between (`crate::model::fields::Held`).
    Turbulence {
        frequency: f64,
        phase: f64,
        refresh: Option<u32>,
    },
}

/// `Field/@Volume`: where a field acts, about its `Position`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FieldVolume {
    Infinite,
    /// Within `radius` (length).
    Sphere {
        radius: f64,
    },
    /// Within the box of edges `size` (length).
    Box {
        size: [f64; 3],
    },
    /// Within the vertical cylinder of `radius` and `height` (length), centred.
    Cylinder {
        radius: f64,
        height: f64,
    },
}

/// `<Field>`: an outside force on some fluids and objects (see `crate::model::fields`).
#[derive(Debug, Clone, PartialEq)]
pub struct FieldDesc {
    pub kind: FieldType,
    /// Strength; its unit depends on the type (see [`FieldType`]).
    pub magnitude: f64,
    /// Centre (length).
    pub position: [f64; 3],
    /// Unit direction (Uniform, Air) or axis (Vortex).
    pub direction: [f64; 3],
    /// No force beyond this distance (length) from `position`; `None`: unlimited.
    pub max_distance: Option<f64>,
    /// Exponent of the falloff `(1 − d/max_distance)^falloff`.
    pub falloff: f64,
    pub volume: FieldVolume,
    /// Entities it acts on, by name; `None`: every fluid and object.
    pub affects: Option<Vec<String>>,
}
