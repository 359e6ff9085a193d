//! Scene description: what a `.scene` file says, validated, with every default applied.
//!
//! Entry points: [`load_scene`] (read and validate a file), [`parse_scene_str`] (the same
//! from a string, for tests and tools). The types here are plain data: the world model
//! ([`crate::world::World`]) is built from a [`SceneDesc`].
//!
//! The syntax is the project's file-format contract, restated and extended for users in
//! `scenes/README.md`. Every parameter is declared once, with its unit, default and
//! valid range, in [`params`]; the parser validates every attribute from that one table,
//! and the manual's tables are generated from it.
//!
//! Units are free (the thesis uses arbitrary units): "length" below is the scene's
//! length unit, "time" is seconds, "force" is mass·length/time².

pub mod desc;
pub mod generate;
pub mod params;
pub mod parse;

pub use desc::{
    CameraDesc, EmitterDesc, EmitterKey, EmitterShape, EnvironmentDesc, FieldDesc, FieldType,
    FieldVolume, FluidDesc, ForceFunctionDesc, FunctionShape, InteractionDesc, InteractionsDesc,
    ObjectDesc, ObjectShape, Outside, PairDesc, PourDesc, SceneDesc, SinkDesc, SinkShape,
    SurfaceDesc, WallExcess,
};
pub use parse::{AttributeError, Location, SceneError, load_scene, parse_scene_str};
