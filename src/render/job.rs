//! `softsub render`: draw frames of a scene (simulated on the fly) or of a recorded run,
//! one PNG per frame, `DIR/<SceneName>.<frame4>.png`, written atomically, and an
//! optional contact sheet.
//!
//! Entry points: [`select_frames`] and [`every_kth`] (frames of an inclusive
//! [`FrameRange`], `A..B`),
//! [`FramePainter`] (device, renderer, camera, output folder: records in, PNGs out),
//! [`render_simulated`] (a [`Solver`] stepped frame by frame, each state read back as a
//! snapshot and drawn; with the GPU solver this is a read-back per frame, not a draw
//! from its own buffers), [`render_records`] (frames from any reader, e.g. a recorded
//! run).

use super::camera::{Camera, CameraOverrides};
use super::renderer::{Offscreen, open_device};
use super::scene::RenderScene;
use super::sheet::{THUMB_WIDTH, contact_sheet, thumbnail};
use super::{Image, RenderError};
use crate::analysis::health::{HealthBounds, check_health};
use crate::backend::error::SimError;
use crate::backend::solver::Solver;
use crate::output::FrameRecord;
use crate::recorded::FrameRange;
use crate::world::World;
use std::path::{Path, PathBuf};

/// Every `every`-th of `frames`, from the first.
pub fn every_kth(frames: &[u32], every: u32) -> Result<Vec<u32>, RenderError> {
    if every == 0 {
        return Err(RenderError::Args("--every 0: must be at least 1".into()));
    }
    Ok(frames.iter().copied().step_by(every as usize).collect())
}

/// The frames of `span` (default `0..=last_available`) taking every `every`-th from its
/// first; each must exist (`<= last_available`).
pub fn select_frames(
    span: Option<FrameRange>,
    every: u32,
    last_available: u32,
    what: &str,
) -> Result<Vec<u32>, RenderError> {
    if every == 0 {
        return Err(RenderError::Args("--every 0: must be at least 1".into()));
    }
    let span = span.unwrap_or(FrameRange {
        first: 0,
        last: last_available,
    });
    if span.last > last_available {
        return Err(RenderError::Args(format!(
            "--frames {}..{}: past the last frame of {what} ({last_available})",
            span.first, span.last
        )));
    }
    Ok((span.first..=span.last).step_by(every as usize).collect())
}

/// What `render` draws with and where it writes.
#[derive(Debug, Clone)]
pub struct RenderSettings {
    /// Image size (pixels).
    pub width: u32,
    pub height: u32,
    /// Output folder (created if missing).
    pub out_dir: PathBuf,
    /// Camera flags.
    pub overrides: CameraOverrides,
    /// Keep thumbnails for a contact sheet.
    pub sheet: bool,
}

/// The default output folder: `<SceneName>Render/` beside `scene_path`.
pub fn default_out_dir(scene_path: &Path, scene_name: &str) -> PathBuf {
    scene_path
        .parent()
        .unwrap_or(Path::new("."))
        .join(format!("{scene_name}Render"))
}

/// The path of frame `n`'s picture.
pub fn frame_path(dir: &Path, scene_name: &str, n: u32) -> PathBuf {
    dir.join(format!("{scene_name}.{n:04}.png"))
}

/// Draws records and writes them.
pub struct FramePainter {
    pub offscreen: Offscreen,
    pub scene: RenderScene,
    pub camera: Camera,
    settings: RenderSettings,
    /// Frame number and thumbnail of every frame written (with `sheet`).
    pub thumbs: Vec<(u32, Image)>,
    /// Files written.
    pub written: Vec<PathBuf>,
}

impl FramePainter {
    /// Opens a device (nothing is written yet: an error here leaves no trace).
    pub fn new(world: &World, settings: RenderSettings) -> Result<FramePainter, RenderError> {
        let ctx = open_device()?;
        let mut offscreen = Offscreen::new(ctx, settings.width, settings.height)?;
        let scene = RenderScene::new(world);
        offscreen.renderer.set_scene(&scene);
        let aspect = settings.width as f64 / settings.height as f64;
        let camera = Camera::from_scene(&world.scene, scene.bounds(), aspect, &settings.overrides);
        Ok(FramePainter {
            offscreen,
            scene,
            camera,
            settings,
            thumbs: Vec::new(),
            written: Vec::new(),
        })
    }

    /// Draws one record.
    pub fn draw(&mut self, rec: &FrameRecord) -> Result<Image, RenderError> {
        let data = self.scene.frame(rec)?;
        self.offscreen.render(&data, &self.camera)
    }

    /// Draws one record and writes its PNG (creating the output folder on first use).
    pub fn paint(&mut self, rec: &FrameRecord) -> Result<PathBuf, RenderError> {
        let img = self.draw(rec)?;
        let dir = &self.settings.out_dir;
        std::fs::create_dir_all(dir).map_err(|source| RenderError::Write {
            path: dir.clone(),
            source,
        })?;
        let path = frame_path(dir, &self.scene.name, rec.number);
        img.write_png(&path)?;
        if self.settings.sheet {
            self.thumbs.push((rec.number, thumbnail(&img, THUMB_WIDTH)));
        }
        self.written.push(path.clone());
        Ok(path)
    }

    /// Writes the contact sheet of the frames painted so far.
    pub fn write_sheet(&self, path: &Path) -> Result<(), RenderError> {
        contact_sheet(&self.thumbs).write_png(path).map(|_| ())
    }
}

/// Errors of a render job: the simulation's or the drawing's.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error(transparent)]
    Render(#[from] RenderError),
}

/// Simulates `solver` from its initial state up to the last of `frames` (sorted),
/// checking every frame's health as `run` does, and paints the frames listed.
/// `progress` gets each frame number painted.
pub fn render_simulated(
    solver: &mut dyn Solver,
    frames: &[u32],
    painter: &mut FramePainter,
    mut progress: impl FnMut(u32),
) -> Result<(), JobError> {
    let world = solver.world().clone();
    let bounds = HealthBounds::of(&world);
    let last = frames.last().copied().unwrap_or(0);
    let mut wanted = frames.iter().copied().peekable();
    let mut deliver = |solver: &mut dyn Solver, wait: bool| -> Result<(), JobError> {
        for s in solver.take_snapshots(wait)? {
            check_health(&world, &s, &bounds)?;
            while wanted.peek().is_some_and(|&f| f < s.frame) {
                wanted.next();
            }
            if wanted.peek() == Some(&s.frame) {
                painter.paint(&FrameRecord::from_snapshot(&s, &world))?;
                progress(s.frame);
                wanted.next();
            }
        }
        Ok(())
    };
    solver.request_snapshot(0)?;
    deliver(solver, false)?;
    for f in 1..=last {
        solver.step_frame(f)?;
        solver.request_snapshot(f)?;
        deliver(solver, false)?;
    }
    deliver(solver, true)
}

/// Paints `frames`, each read by `read`.
pub fn render_records<E: Into<JobError>>(
    frames: &[u32],
    mut read: impl FnMut(u32) -> Result<FrameRecord, E>,
    painter: &mut FramePainter,
    mut progress: impl FnMut(u32),
) -> Result<(), JobError> {
    for &f in frames {
        let rec = read(f).map_err(Into::into)?;
        painter.paint(&rec)?;
        progress(f);
    }
    Ok(())
}
