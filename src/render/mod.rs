//! Previews: the particles drawn as shaded spheres, the floor (with its mirror
//! reflection when `Reflective`), the container's edges and the rigid bodies' meshes,
//! on the same wgpu device kind the solver uses; PNG frames, contact sheets, and a live
//! viewer.
//!
//! Entry points:
//! - [`scene::RenderScene::new`]: what a world looks like (colours, radii, floor,
//!   container, meshes), and [`scene::RenderScene::frame`]: one recorded frame
//!   ([`crate::output::FrameRecord`]) turned into the renderer's instance data;
//! - [`camera::Camera`]: the spec's camera convention and the default framing;
//! - [`renderer::Renderer`]: the pipelines, drawing into any colour target;
//!   [`renderer::Offscreen`]: render to a texture and read back an [`Image`];
//! - [`sheet::contact_sheet`]: a grid of thumbnails with frame numbers;
//! - [`job::render_simulated`] and [`job::render_records`]: what `softsub render` does
//!   (simulate, or read recorded frames with [`crate::recorded::RecordedRun`], draw each,
//!   write `DIR/<SceneName>.<frame4>.png` atomically); the `render` subcommand's
//!   arguments are in `crate::cli::render`;
//! - [`viewer`]: what `softsub view` does without its window (live simulation in a
//!   [`viewer::Session`], the thesis's keys through [`viewer::Controls`], window-free
//!   and tested); the winit window is the command line's `crate::cli::view`.
//!
//! Each pipeline lives in the Rust file named like its shader: `particles.rs` ↔
//! `shaders/render_particles.wgsl`, `floor.rs` ↔ `render_floor.wgsl`, `lines.rs` ↔
//! `render_lines.wgsl`, `meshes.rs` ↔ `render_meshes.wgsl`; `common.rs` ↔
//! `render_common.wgsl` (the uniform block and the lighting every shader shares).

pub mod camera;
pub mod common;
pub mod floor;
pub mod job;
pub mod lines;
pub mod meshes;
pub mod particles;
pub mod renderer;
pub mod scene;
pub mod sheet;
pub mod viewer;

use std::io::Write;
use std::path::{Path, PathBuf};

/// Errors of rendering.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("no GPU adapter to render with: {0}")]
    NoAdapter(String),
    #[error("GPU: {0}")]
    Gpu(String),
    #[error("--size {0}: {1}")]
    BadSize(String, String),
    #[error("frame {frame}: {what}")]
    Frame { frame: u32, what: String },
    #[error("cannot write `{path}`: {source}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{0}")]
    Args(String),
}

/// An 8-bit sRGB RGBA image, rows top to bottom.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    /// `width * height * 4` bytes.
    pub rgba: Vec<u8>,
}

impl Image {
    /// A `width × height` image of one colour.
    pub fn filled(width: u32, height: u32, rgba: [u8; 4]) -> Image {
        Image {
            width,
            height,
            rgba: rgba.repeat((width * height) as usize),
        }
    }
    /// The pixel at column `x`, row `y`.
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 4] {
        let i = ((y * self.width + x) * 4) as usize;
        [
            self.rgba[i],
            self.rgba[i + 1],
            self.rgba[i + 2],
            self.rgba[i + 3],
        ]
    }
    /// Sets the pixel at column `x`, row `y` (ignored outside the image).
    pub fn set(&mut self, x: i64, y: i64, c: [u8; 4]) {
        if x >= 0 && y >= 0 && (x as u32) < self.width && (y as u32) < self.height {
            let i = ((y as u32 * self.width + x as u32) * 4) as usize;
            self.rgba[i..i + 4].copy_from_slice(&c);
        }
    }
    /// Encodes the image as PNG.
    pub fn encode_png(&self, out: impl Write) -> std::io::Result<()> {
        let mut enc = png::Encoder::new(out, self.width, self.height);
        enc.set_color(png::ColorType::Rgba);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::Fast);
        let mut w = enc.write_header().map_err(std::io::Error::other)?;
        w.write_image_data(&self.rgba)
            .map_err(std::io::Error::other)?;
        w.finish().map_err(std::io::Error::other)
    }
    /// Writes the image as a PNG file by [`crate::host::files::write_user_file`]'s
    /// convention: atomically for a regular file (nothing appears under `path` on
    /// failure), through a device or FIFO, a symlink kept. Returns the bytes written.
    pub fn write_png(&self, path: &Path) -> Result<u64, RenderError> {
        crate::host::files::write_user_file(path, |w| self.encode_png(w)).map_err(|source| {
            RenderError::Write {
                path: path.to_path_buf(),
                source,
            }
        })
    }
    /// Reads a PNG file (8-bit RGB or RGBA) back, for tests and tools.
    pub fn read_png(path: &Path) -> Result<Image, RenderError> {
        let err = |e: String| RenderError::Write {
            path: path.to_path_buf(),
            source: std::io::Error::other(e),
        };
        let file = std::fs::File::open(path).map_err(|e| err(e.to_string()))?;
        let mut dec = png::Decoder::new(std::io::BufReader::new(file));
        dec.set_transformations(png::Transformations::EXPAND);
        let mut reader = dec.read_info().map_err(|e| err(e.to_string()))?;
        let mut buf = vec![0; reader.output_buffer_size().unwrap_or(0)];
        let info = reader
            .next_frame(&mut buf)
            .map_err(|e| err(e.to_string()))?;
        let (w, h) = (info.width, info.height);
        let rgba = match info.color_type {
            png::ColorType::Rgba => buf[..(w * h * 4) as usize].to_vec(),
            png::ColorType::Rgb => buf[..(w * h * 3) as usize]
                .chunks(3)
                .flat_map(|c| [c[0], c[1], c[2], 255])
                .collect(),
            other => return Err(err(format!("unsupported PNG colour type {other:?}"))),
        };
        Ok(Image {
            width: w,
            height: h,
            rgba,
        })
    }
}

/// The largest image width or height [`parse_size`] takes (pixels); a device may
/// allow less (`view` checks its adapter's `max_texture_dimension_2d`).
pub const MAX_SIZE: u32 = 16384;

/// Parses `WxH` (e.g. `1280x720`): both at least 1 and at most [`MAX_SIZE`].
pub fn parse_size(s: &str) -> Result<(u32, u32), RenderError> {
    let bad = |why: &str| RenderError::BadSize(s.to_string(), why.to_string());
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| bad("expected WIDTHxHEIGHT, e.g. 1280x720"))?;
    let num = |t: &str, what: &str| {
        let n = t
            .trim()
            .parse::<u64>()
            .map_err(|_| bad("width and height must be whole numbers"))?;
        match u32::try_from(n) {
            Ok(n) if (1..=MAX_SIZE).contains(&n) => Ok(n),
            _ if n == 0 => Err(bad(&format!("the {what} must be at least 1 pixel"))),
            _ => Err(bad(&format!(
                "the {what} {n} is too large: at most {MAX_SIZE} pixels"
            ))),
        }
    };
    Ok((num(w, "width")?, num(h, "height")?))
}
