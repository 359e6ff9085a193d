//! The `.scene` parser: XML text to a validated [`SceneDesc`].
//!
//! Entry points: [`load_scene`] (read a file) and [`parse_scene_str`] (parse text; the
//! path is only used in messages, for the default scene `Name` (the file stem) and to
//! resolve relative OBJ `Filename`s against the scene file's folder);
//! [`referenced_files`] (the input files a scene names, for a run's fingerprint). Errors are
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
//!    particle counts, names, pairs, every fluid particle starting inside the
//!    container: [`EnvironmentDesc::outside`], reported at the `<Particles>` or
//!    generator element that made it).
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
//! - Every fluid particle must start inside the container (the walls' rule: centres in
//!   `[min, max]`, ends included, sizes not counted); a dynamic object's particles too,
//!   checked where they are made (`crate::world::World::from_scene`). A static object
//!   may stand through a wall: the walls never act on it.
//!
//! Layout: each file imports only from the layers below it; this file only declares
//! and re-exports.
//! 0. `error` ([`SceneError`], [`Location`]) and `entity` (declared names): leaves;
//! 1. `source` (byte offsets to file:line:column, located errors, OBJ paths);
//! 2. `tree` (pass 1, the element tree);
//! 3. `attrs` (attribute readers, a generator's `Packing`);
//! 4. `surface` and `pour` (a fluid's `<Surface>`, pouring elements);
//! 5. `elements` (pass 2, the tree to a [`SceneDesc`]);
//! 6. `load` (the entry points above).
//!
//! [`SceneDesc`]: crate::scene::desc::SceneDesc
//! [`params::ELEMENTS`]: crate::scene::params::ELEMENTS
//! [`params::PARAMS`]: crate::scene::params::PARAMS
//! [`EnvironmentDesc::outside`]: crate::scene::desc::EnvironmentDesc::outside
//! [`InteractionsDesc::default()`]: crate::scene::desc::InteractionsDesc::default

mod attrs;
mod elements;
mod entity;
mod error;
mod load;
mod pour;
mod source;
mod surface;
mod tree;

pub use error::{AttributeError, Location, SceneError};
pub use load::{
    load_scene, object_attr_context, object_context, parse_scene_str, referenced_files,
};
