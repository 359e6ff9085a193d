//! Byte offsets to file:line:column, the located errors built from them, and file names
//! resolved against the scene file's folder (layer 1: imports only `error`).

use std::path::{Path, PathBuf};

use super::error::{Location, SceneError};

pub(super) struct Source<'a> {
    pub(super) text: &'a str,
    pub(super) path: &'a Path,
    pub(super) line_starts: Vec<usize>,
}

impl<'a> Source<'a> {
    pub(super) fn new(text: &'a str, path: &'a Path) -> Self {
        let mut line_starts = vec![0];
        line_starts.extend(text.match_indices('\n').map(|(i, _)| i + 1));
        Source {
            text,
            path,
            line_starts,
        }
    }

    /// 1-based line and column (in characters) of a byte offset.
    pub(super) fn loc(&self, offset: usize) -> Location {
        let mut offset = offset.min(self.text.len());
        while offset > 0 && !self.text.is_char_boundary(offset) {
            offset -= 1;
        }
        let line = self.line_starts.partition_point(|&s| s <= offset).max(1);
        let start = self.line_starts[line - 1];
        let column = self
            .text
            .get(start..offset)
            .map_or(1, |s| s.chars().count() + 1);
        Location {
            path: self.path.to_path_buf(),
            line: u32::try_from(line).unwrap_or(u32::MAX),
            column: u32::try_from(column).unwrap_or(u32::MAX),
        }
    }

    pub(super) fn xml_err(&self, offset: usize, message: impl Into<String>) -> SceneError {
        SceneError::Xml {
            at: self.loc(offset),
            message: message.into(),
        }
    }

    pub(super) fn element_err(
        &self,
        offset: usize,
        element: String,
        message: impl Into<String>,
    ) -> SceneError {
        SceneError::Element {
            at: self.loc(offset),
            element,
            message: message.into(),
        }
    }
}

/// An OBJ path resolved against the scene file's folder (not opened).
pub(super) fn resolve(src: &Source, filename: &str) -> PathBuf {
    match src.path.parent() {
        Some(dir) => dir.join(filename),
        None => PathBuf::from(filename),
    }
}
