//! How the USD, PLY and VTK writers store a file: through a [`Save`] function that the
//! frame writer ([`super::writer`]) gives them, its atomic write (a temporary name in
//! the same folder, then a rename), so that they share it without depending on it.
//!
//! Entry point: [`Save`].

use std::fs::File;
use std::io;
use std::path::Path;

use super::error::OutputError;

/// Writes the file `path` of frame `frame` through `encode`, atomically; returns its
/// size in bytes. Errors name the frame and the file ([`OutputError::Write`]).
pub type Save<'a> =
    &'a dyn Fn(&Path, u32, &mut dyn FnMut(&mut File) -> io::Result<()>) -> Result<u64, OutputError>;
