//! `softsub view`: the thesis's live viewer (its §4.5.2): a window that simulates and
//! draws every frame with the preview [`super::renderer::Renderer`].
//!
//! Entry points: the window-free parts that the window calls, tested without a display
//! (the window itself, the winit event loop, is the command line's `crate::cli::view`,
//! so that the library builds without winit): [`Controls`] (keys and mouse → camera
//! moves and [`Command`]s),
//! [`Session`] (the solver, the frames recorded so far, [`Session::restart`],
//! [`Session::save`]), [`apply`] (a command on a session) and [`title`]; before any
//! window, [`check_window_size`] (the size against the adapter's largest texture and,
//! on lavapipe, the memory left) and [`display_error`] (which display failed).
//!
//! Keys: Up/Down move the camera forward/back, Left/Right turn it, dragging with the left
//! mouse button turns it too (and tilts it); `R` restarts at the initial frame, `S`
//! writes the frames recorded so far (record mode: every simulated frame is kept in
//! memory) to `<SceneName>Sim/`; Space pauses, `.` advances one frame, Esc quits.

use super::RenderError;
use super::camera::{Camera, MAX_PITCH};
use crate::analysis::health::{HealthBounds, check_health};
use crate::backend::error::SimError;
use crate::backend::factory::create_solver;
use crate::backend::solver::{Solver, SolverOptions};
use crate::output::{FrameRecord, OutputFormats, OutputLayout, write_frame_files};
use crate::world::World;
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The keys the viewer knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Key {
    Up,
    Down,
    Left,
    Right,
    R,
    S,
    Space,
    Period,
    Escape,
}

/// One input event, as the window reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Input {
    KeyDown(Key),
    KeyUp(Key),
    /// The left mouse button.
    MouseDown,
    MouseUp,
    /// Cursor position (pixels).
    MouseMove(f64, f64),
}

/// What an input asks of the session.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    None,
    Restart,
    Save,
    Quit,
}

/// Camera and pause state driven by the keys and the mouse.
#[derive(Debug, Clone)]
pub struct Controls {
    held: HashSet<Key>,
    dragging: bool,
    last_mouse: Option<(f64, f64)>,
    /// Simulation paused (Space).
    pub paused: bool,
    step_once: bool,
    /// Forward/back speed (length/second).
    pub move_speed: f64,
    /// Turning speed of the arrow keys (degrees/second).
    pub turn_speed: f64,
    /// Turning per pixel dragged (degrees).
    pub drag_degrees: f64,
}

impl Controls {
    /// Controls for a scene whose framed box is `extent` long (its diagonal, length):
    /// the arrows cross it in about 4 s.
    pub fn new(extent: f64) -> Controls {
        Controls {
            held: HashSet::new(),
            dragging: false,
            last_mouse: None,
            paused: false,
            step_once: false,
            move_speed: (extent / 4.0).max(1e-3),
            turn_speed: 60.0,
            drag_degrees: 0.25,
        }
    }

    /// Applies one input; camera turns from dragging happen here, key moves in [`tick`].
    ///
    /// [`tick`]: Controls::tick
    pub fn handle(&mut self, input: Input, camera: &mut Camera) -> Command {
        match input {
            Input::KeyDown(k) => {
                self.held.insert(k);
                match k {
                    Key::R => return Command::Restart,
                    Key::S => return Command::Save,
                    Key::Escape => return Command::Quit,
                    Key::Space => self.paused = !self.paused,
                    Key::Period => {
                        self.paused = true;
                        self.step_once = true;
                    }
                    _ => {}
                }
            }
            Input::KeyUp(k) => {
                self.held.remove(&k);
            }
            Input::MouseDown => self.dragging = true,
            Input::MouseUp => self.dragging = false,
            Input::MouseMove(x, y) => {
                if let (true, Some((lx, ly))) = (self.dragging, self.last_mouse) {
                    // Dragging right turns the view right (like the Right key); up tilts up.
                    camera.yaw -= (x - lx) * self.drag_degrees;
                    camera.pitch =
                        (camera.pitch - (y - ly) * self.drag_degrees).clamp(-MAX_PITCH, MAX_PITCH);
                }
                self.last_mouse = Some((x, y));
            }
        }
        Command::None
    }

    /// Moves the camera for the keys held during `dt` seconds.
    pub fn tick(&mut self, dt: f64, camera: &mut Camera) {
        let held = |k| self.held.contains(&k);
        let mut dir = 0.0;
        if held(Key::Up) {
            dir += 1.0;
        }
        if held(Key::Down) {
            dir -= 1.0;
        }
        camera.eye += camera.forward() * dir * self.move_speed * dt;
        let mut turn = 0.0;
        if held(Key::Left) {
            turn += 1.0;
        }
        if held(Key::Right) {
            turn -= 1.0;
        }
        camera.yaw += turn * self.turn_speed * dt;
    }

    /// Whether the simulation should advance a frame now (running, or `.` pressed).
    pub fn should_advance(&mut self) -> bool {
        if self.step_once {
            self.step_once = false;
            return true;
        }
        !self.paused
    }
}

/// A live simulation in record mode.
pub struct Session {
    initial: World,
    options: SolverOptions,
    solver: Box<dyn Solver>,
    bounds: HealthBounds,
    scene_path: PathBuf,
    /// Every frame simulated since the start (or the last restart), frame 0 first.
    pub recorded: Vec<FrameRecord>,
    /// Why the simulation stopped, if it diverged.
    pub diverged: Option<String>,
    /// Particle-substeps simulated since the (re)start, and the seconds they took.
    pub work: (f64, f64),
}

impl Session {
    /// A session on `world` (built from the scene at `scene_path`).
    pub fn new(
        world: World,
        options: SolverOptions,
        scene_path: &Path,
    ) -> Result<Session, SimError> {
        let bounds = HealthBounds::of(&world);
        let solver = create_solver(world.clone(), options)?;
        let mut s = Session {
            initial: world,
            options,
            solver,
            bounds,
            scene_path: scene_path.to_path_buf(),
            recorded: Vec::new(),
            diverged: None,
            work: (0.0, 0.0),
        };
        let first = s.solver.snapshot_now(0)?;
        s.recorded
            .push(FrameRecord::from_snapshot(&first, &s.initial));
        Ok(s)
    }

    /// The world simulated.
    pub fn world(&self) -> &World {
        &self.initial
    }

    /// The latest frame.
    pub fn current(&self) -> &FrameRecord {
        // `new` records frame 0, `restart` too: never empty.
        &self.recorded[self.recorded.len() - 1]
    }

    /// The latest frame's number.
    pub fn frame(&self) -> u32 {
        self.current().number
    }

    /// Whether the latest frame is the scene's last (`Frames`): the session then holds
    /// it, as the thesis's viewer stops at the end (`R` starts again).
    pub fn at_end(&self) -> bool {
        self.frame() >= self.initial.scene.frames
    }

    /// Simulates one more frame and records it; at the scene's last frame it holds
    /// ([`Self::at_end`]). A divergence stops the session (every later call does
    /// nothing) and is returned.
    pub fn advance(&mut self) -> Result<(), SimError> {
        if self.diverged.is_some() || self.at_end() {
            return Ok(());
        }
        let f = self.frame() + 1;
        let start = Instant::now();
        let result = (|| -> Result<crate::backend::solver::Snapshot, SimError> {
            self.solver.step_frame(f)?;
            let s = self.solver.snapshot_now(f)?;
            check_health(&self.initial, &s, &self.bounds)?;
            Ok(s)
        })();
        match result {
            Ok(s) => {
                self.work.0 += self.initial.particle_count() as f64 * self.initial.substeps as f64;
                self.work.1 += start.elapsed().as_secs_f64();
                self.recorded
                    .push(FrameRecord::from_snapshot(&s, &self.initial));
                Ok(())
            }
            Err(e) => {
                self.diverged = Some(e.to_string());
                Err(e)
            }
        }
    }

    /// Back to the initial frame (`R`): a fresh solver, the recording restarted.
    pub fn restart(&mut self) -> Result<(), SimError> {
        *self = Session::new(self.initial.clone(), self.options, &self.scene_path)?;
        Ok(())
    }

    /// Writes the frames recorded so far (`S`) as `softsub run` would, to
    /// `<SceneName>Sim/` beside the scene (or `out`). Returns the folder and the files.
    pub fn save(&self, out: Option<PathBuf>) -> Result<(PathBuf, u64), crate::output::OutputError> {
        let scene = &self.initial.scene;
        let layout = OutputLayout::new(
            &self.scene_path,
            &scene.name,
            scene.frames_per_second,
            out,
            OutputFormats::default(),
        )?;
        layout.prepare()?;
        let meshes: Vec<(&str, &crate::geometry::mesh::Mesh)> = self
            .initial
            .bodies
            .iter()
            .map(|b| (b.body.name.as_str(), &*b.mesh))
            .collect();
        let (mut files, _) = crate::output::geo::write_object_meshes(&layout, &meshes)?;
        for r in &self.recorded {
            files += write_frame_files(&layout, r)? as u64;
        }
        Ok((layout.sim_dir().to_path_buf(), files))
    }

    /// The solver's one-line description ([`Solver::describe`]).
    pub fn describe_solver(&self) -> String {
        self.solver.describe()
    }

    /// Particle-substeps per second since the (re)start.
    pub fn throughput(&self) -> f64 {
        if self.work.1 > 0.0 {
            self.work.0 / self.work.1
        } else {
            0.0
        }
    }
}

/// Why a key's command failed: the restarted solver's error, or the saved frames'.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error(transparent)]
    Output(#[from] crate::output::OutputError),
}

/// Carries out `cmd` on `session`; returns a line for the log (or `None`), and whether
/// to quit. The window calls exactly this.
pub fn apply(cmd: Command, session: &mut Session) -> Result<(Option<String>, bool), ViewError> {
    Ok(match cmd {
        Command::None => (None, false),
        Command::Quit => (None, true),
        Command::Restart => {
            session.restart()?;
            (Some("restarted at frame 0".into()), false)
        }
        Command::Save => {
            let (dir, files) = session.save(None)?;
            (
                Some(format!(
                    "wrote {} recorded frames ({files} files) to {}",
                    session.recorded.len(),
                    dir.display()
                )),
                false,
            )
        }
    })
}

/// The window title: scene, frame, frames/s, particle-substeps/s, and the state
/// (stopped by a divergence, at the scene's last frame, paused).
pub fn title(
    scene: &str,
    frame: u32,
    fps: f64,
    pss: f64,
    paused: bool,
    at_end: bool,
    diverged: Option<&str>,
) -> String {
    let state = match (diverged, at_end, paused) {
        (Some(d), _, _) => format!(" — STOPPED: {d}"),
        (None, true, _) => " — the scene's last frame (R restarts)".to_string(),
        (None, false, true) => " — paused".to_string(),
        _ => String::new(),
    };
    format!(
        "softsub view {scene} — frame {frame} — {fps:.1} frames/s — {pss:.3e} particle-substeps/s{state}"
    )
}

/// Whether a display is reachable (an X11 `DISPLAY`; the viewer is built for X11).
pub fn display_available() -> bool {
    std::env::var_os("DISPLAY").is_some_and(|d| !d.is_empty())
}

/// The error when there is no display.
pub const NO_DISPLAY: &str = "no display to open a window on (DISPLAY is not set; the viewer needs X11, e.g. `xvfb-run softsub view ...` on a headless machine); to draw frames without a window use `softsub render SCENE`";

/// The error when the event loop cannot start: with `DISPLAY` set, that its X display
/// could not be reached (`cause`: the window system's error), else [`NO_DISPLAY`].
pub fn display_error(display: Option<&std::ffi::OsStr>, cause: &dyn std::fmt::Display) -> String {
    match display.filter(|d| !d.is_empty()) {
        Some(d) => format!(
            "cannot connect to X display {} (DISPLAY is set, but no X server answers there: {cause}); start one (e.g. `Xvfb {} &`, or `xvfb-run softsub view ...`) or set DISPLAY to a running one; to draw frames without a window use `softsub render SCENE`",
            d.to_string_lossy(),
            d.to_string_lossy()
        ),
        None => format!("{NO_DISPLAY} ({cause})"),
    }
}

/// Bytes of device memory a window of `width × height` pixels takes: the surface's
/// colour (4 bytes a pixel, double-buffered), the 4× MSAA colour and depth targets
/// (4 samples × 4 bytes each), and the screenshot's read-back (4).
pub fn window_bytes(width: u32, height: u32) -> u64 {
    width as u64 * height as u64 * (2 * 4 + 4 * 4 + 4 * 4 + 4)
}

/// Refuses a window of `size` (pixels) this machine's adapter cannot draw, before
/// anything is created: larger than its largest texture (`max_texture_dimension_2d`),
/// with a 4× MSAA target larger than its largest allocation (`max_buffer_size`), or,
/// on a CPU adapter (lavapipe, whose device memory is host memory), more memory
/// ([`window_bytes`]) than this process may still allocate
/// ([`crate::host::memory::memory_limit`]); the rules of
/// [`super::renderer::check_target_size`]. Without an adapter nothing is refused here
/// (the window's own adapter request then says so).
pub fn check_window_size(size: (u32, u32)) -> Result<(), RenderError> {
    let (w, h) = size;
    let instance = crate::backend::gpu::context::instance();
    let Ok(adapter) = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
        power_preference: wgpu::PowerPreference::HighPerformance,
        force_fallback_adapter: false,
        compatible_surface: None,
        apply_limit_buckets: false,
    })) else {
        return Ok(());
    };
    super::renderer::check_target_size(
        &adapter.limits(),
        &adapter.get_info(),
        (w, h),
        window_bytes(w, h),
        "a window",
    )
}
