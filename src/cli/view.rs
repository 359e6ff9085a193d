//! `softsub view`: its arguments, and the window: the winit event loop that draws a
//! live [`Session`] every frame and turns keys into [`Controls`]' commands. The parts it
//! calls, tested without a display, are the library's [`crate::render::viewer`].
//!
//! Entry points: [`ViewArgs`] / [`view_command`], and [`view`] (the window).

use crate::backend::solver::{Backend, SolverOptions};
use crate::render::RenderError;
use crate::render::camera::{Camera, CameraOverrides};
use crate::render::renderer::{NO_ADAPTER_HINT, Renderer, map_read, padded_row, unpad};
use crate::render::scene::RenderScene;
use crate::render::viewer::{
    Command, Controls, Input, Key, NO_DISPLAY, Session, apply, check_window_size,
    display_available, display_error, title,
};
use crate::world::{World, WorldOptions};
use clap::Args;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;
use winit::application::ApplicationHandler;
use winit::event::{ElementState, MouseButton, WindowEvent};
use winit::event_loop::{ActiveEventLoop, ControlFlow, EventLoop};
use winit::keyboard::{KeyCode, PhysicalKey};
use winit::window::{Window, WindowId};

/// `softsub view`.
#[derive(Debug, Args)]
pub struct ViewArgs {
    /// The `.scene` file.
    pub scene: PathBuf,
    /// Simulating backend: auto, cpu or gpu.
    #[arg(long, default_value = "auto")]
    pub backend: Backend,
    /// Updates per frame (overrides the scene's `Substeps`; at least 1).
    #[arg(long, value_parser = super::counts::positive_count)]
    pub substeps: Option<u32>,
    /// Close the window after this many simulated frames (scripted use and tests).
    #[arg(long)]
    pub exit_after: Option<u32>,
    /// Write the window's last image to this PNG when it closes.
    #[arg(long)]
    pub screenshot: Option<PathBuf>,
    /// Window size in pixels, `WIDTHxHEIGHT`.
    #[arg(long, default_value = "960x540")]
    pub size: String,
}

/// `softsub view SCENE`: the size checked, then the window.
pub fn view_command(args: ViewArgs) -> anyhow::Result<()> {
    let size = crate::render::parse_size(&args.size)?;
    view(ViewOptions {
        scene: args.scene,
        backend: args.backend,
        substeps: args.substeps,
        exit_after: args.exit_after,
        screenshot: args.screenshot,
        size,
    })
}

/// The window's device, its surface and the renderer drawing into it.
struct Gpu {
    ctx: crate::backend::gpu::context::GpuContext,
    surface: wgpu::Surface<'static>,
    config: wgpu::SurfaceConfiguration,
    renderer: Renderer,
}

/// The viewer: the live session, its controls and camera, the window once open.
struct App {
    pub session: Session,
    pub controls: Controls,
    pub camera: Camera,
    pub scene: RenderScene,
    pub size: (u32, u32),
    pub exit_after: Option<u32>,
    pub screenshot: Option<PathBuf>,
    pub error: Option<anyhow::Error>,
    window: Option<Arc<Window>>,
    gpu: Option<Gpu>,
    simulated: u32,
    last_tick: Instant,
    fps: (Instant, u32, f64),
}

/// The viewer's key for a physical key (`None`: one it ignores).
fn key_of(code: KeyCode) -> Option<Key> {
    Some(match code {
        KeyCode::ArrowUp => Key::Up,
        KeyCode::ArrowDown => Key::Down,
        KeyCode::ArrowLeft => Key::Left,
        KeyCode::ArrowRight => Key::Right,
        KeyCode::KeyR => Key::R,
        KeyCode::KeyS => Key::S,
        KeyCode::Space => Key::Space,
        KeyCode::Period | KeyCode::NumpadDecimal => Key::Period,
        KeyCode::Escape => Key::Escape,
        _ => return None,
    })
}

impl App {
    pub fn new(
        session: Session,
        camera: Camera,
        scene: RenderScene,
        size: (u32, u32),
        exit_after: Option<u32>,
        screenshot: Option<PathBuf>,
    ) -> App {
        let (lo, hi) = scene.bounds();
        App {
            session,
            controls: Controls::new((hi - lo).length()),
            camera,
            scene,
            size,
            exit_after,
            screenshot,
            error: None,
            window: None,
            gpu: None,
            simulated: 0,
            last_tick: Instant::now(),
            fps: (Instant::now(), 0, 0.0),
        }
    }

    fn fail(&mut self, el: &ActiveEventLoop, e: anyhow::Error) {
        self.error = Some(e);
        el.exit();
    }

    fn open(&mut self, el: &ActiveEventLoop) -> anyhow::Result<()> {
        let attrs = Window::default_attributes()
            .with_title(format!("softsub view {}", self.scene.name))
            .with_inner_size(winit::dpi::PhysicalSize::new(self.size.0, self.size.1));
        let window = Arc::new(el.create_window(attrs)?);
        let instance = crate::backend::gpu::context::instance();
        let surface = instance.create_surface(window.clone())?;
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: Some(&surface),
            apply_limit_buckets: false,
        }))
        .map_err(|e| RenderError::NoAdapter(format!("{NO_ADAPTER_HINT} ({e})")))?;
        let ctx = crate::backend::gpu::context::GpuContext::from_adapter(adapter)
            .map_err(|e| RenderError::Gpu(e.to_string()))?;
        let size = window.inner_size();
        let caps = surface.get_capabilities(&ctx.adapter);
        let max = ctx.limits.max_texture_dimension_2d;
        let (w, h) = (size.width.clamp(1, max), size.height.clamp(1, max));
        let mut config = surface
            .get_default_config(&ctx.adapter, w, h)
            .ok_or_else(|| {
                RenderError::Gpu("the window's surface is not supported by the adapter".into())
            })?;
        if let Some(f) = caps.formats.iter().find(|f| f.is_srgb()) {
            config.format = *f;
        }
        if caps.usages.contains(wgpu::TextureUsages::COPY_SRC) {
            config.usage |= wgpu::TextureUsages::COPY_SRC;
        }
        surface.configure(&ctx.device, &config);
        let mut renderer = Renderer::new(&ctx, config.format);
        renderer.set_scene(&self.scene);
        log::info!(
            "view: {} on {} ({:?}, {}x MSAA)",
            self.scene.name,
            ctx.info.name,
            config.format,
            renderer.samples()
        );
        self.gpu = Some(Gpu {
            ctx,
            surface,
            config,
            renderer,
        });
        window.request_redraw();
        self.window = Some(window);
        Ok(())
    }

    fn command(&mut self, el: &ActiveEventLoop, cmd: Command) {
        match apply(cmd, &mut self.session) {
            Ok((msg, quit)) => {
                if let Some(m) = msg {
                    log::info!("{m}");
                }
                if quit {
                    el.exit();
                }
            }
            // As the error's whole chain, `a: b: c`.
            Err(e) => log::error!("{:#}", anyhow::Error::from(e)),
        }
    }

    fn redraw(&mut self, el: &ActiveEventLoop) -> anyhow::Result<()> {
        let now = Instant::now();
        let dt = (now - self.last_tick).as_secs_f64().min(0.1);
        self.last_tick = now;
        self.controls.tick(dt, &mut self.camera);
        let mut last = false;
        if self.session.diverged.is_none() && self.controls.should_advance() {
            if let Err(e) = self.session.advance() {
                log::error!("the simulation stopped: {e}");
            }
            self.simulated += 1;
            self.fps.1 += 1;
            last = self.exit_after.is_some_and(|n| self.simulated >= n);
        }
        let frame_data = self.scene.frame(self.session.current())?;
        let Some(gpu) = self.gpu.as_mut() else {
            return Ok(());
        };
        gpu.renderer.upload(&frame_data);
        let tex = match gpu.surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(t)
            | wgpu::CurrentSurfaceTexture::Suboptimal(t) => t,
            wgpu::CurrentSurfaceTexture::Outdated | wgpu::CurrentSurfaceTexture::Lost => {
                gpu.surface.configure(&gpu.ctx.device, &gpu.config);
                return Ok(());
            }
            _ => return Ok(()),
        };
        let view = tex.texture.create_view(&Default::default());
        let (w, h) = (gpu.config.width, gpu.config.height);
        let mut enc = gpu.ctx.device.create_command_encoder(&Default::default());
        gpu.renderer.encode(&mut enc, &view, w, h, &self.camera);
        let shot = match (&self.screenshot, last) {
            (Some(_), true) => {
                if !gpu.config.usage.contains(wgpu::TextureUsages::COPY_SRC) {
                    anyhow::bail!(
                        "this window's surface cannot be read back for --screenshot; use `softsub render`"
                    );
                }
                let buf = gpu.ctx.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("screenshot"),
                    size: padded_row(w) as u64 * h as u64,
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                });
                enc.copy_texture_to_buffer(
                    wgpu::TexelCopyTextureInfo {
                        texture: &tex.texture,
                        mip_level: 0,
                        origin: wgpu::Origin3d::ZERO,
                        aspect: wgpu::TextureAspect::All,
                    },
                    wgpu::TexelCopyBufferInfo {
                        buffer: &buf,
                        layout: wgpu::TexelCopyBufferLayout {
                            offset: 0,
                            bytes_per_row: Some(padded_row(w)),
                            rows_per_image: Some(h),
                        },
                    },
                    wgpu::Extent3d {
                        width: w,
                        height: h,
                        depth_or_array_layers: 1,
                    },
                );
                Some(buf)
            }
            _ => None,
        };
        gpu.ctx.queue.submit([enc.finish()]);
        // A target the device could not allocate fails here, not frame after frame.
        gpu.ctx
            .check()
            .map_err(|e| RenderError::Gpu(format!("drawing the window: {e}")))?;
        if let (Some(buf), Some(path)) = (shot, &self.screenshot) {
            let data = map_read(&gpu.ctx, &buf)?;
            let bgra = matches!(
                gpu.config.format,
                wgpu::TextureFormat::Bgra8Unorm | wgpu::TextureFormat::Bgra8UnormSrgb
            );
            unpad(&data, w, h, bgra).write_png(path)?;
            log::info!("screenshot written to {}", path.display());
        }
        gpu.ctx.queue.present(tex);
        let secs = (now - self.fps.0).as_secs_f64();
        if secs >= 0.5 {
            self.fps = (now, 0, self.fps.1 as f64 / secs);
        }
        if let Some(win) = &self.window {
            win.set_title(&title(
                &self.scene.name,
                self.session.frame(),
                self.fps.2,
                self.session.throughput(),
                self.controls.paused,
                self.session.at_end(),
                self.session.diverged.as_deref(),
            ));
            win.request_redraw();
        }
        if last {
            el.exit();
        }
        Ok(())
    }
}

impl ApplicationHandler for App {
    fn resumed(&mut self, el: &ActiveEventLoop) {
        if self.window.is_none()
            && let Err(e) = self.open(el)
        {
            self.fail(el, e);
        }
    }

    fn window_event(&mut self, el: &ActiveEventLoop, _id: WindowId, event: WindowEvent) {
        match event {
            WindowEvent::CloseRequested => el.exit(),
            WindowEvent::Resized(s) => {
                if let Some(g) = self.gpu.as_mut()
                    && s.width > 0
                    && s.height > 0
                {
                    // The window system may make it larger than the device draws.
                    let max = g.ctx.limits.max_texture_dimension_2d;
                    g.config.width = s.width.min(max);
                    g.config.height = s.height.min(max);
                    g.surface.configure(&g.ctx.device, &g.config);
                }
            }
            WindowEvent::KeyboardInput { event, .. } => {
                if let PhysicalKey::Code(code) = event.physical_key
                    && let Some(k) = key_of(code)
                {
                    let input = match event.state {
                        ElementState::Pressed if event.repeat => return,
                        ElementState::Pressed => Input::KeyDown(k),
                        ElementState::Released => Input::KeyUp(k),
                    };
                    let cmd = self.controls.handle(input, &mut self.camera);
                    self.command(el, cmd);
                }
            }
            WindowEvent::MouseInput {
                state,
                button: MouseButton::Left,
                ..
            } => {
                let input = match state {
                    ElementState::Pressed => Input::MouseDown,
                    ElementState::Released => Input::MouseUp,
                };
                self.controls.handle(input, &mut self.camera);
            }
            WindowEvent::CursorMoved { position, .. } => {
                self.controls
                    .handle(Input::MouseMove(position.x, position.y), &mut self.camera);
            }
            WindowEvent::RedrawRequested => {
                if let Err(e) = self.redraw(el) {
                    self.fail(el, e);
                }
            }
            _ => {}
        }
    }

    fn about_to_wait(&mut self, _el: &ActiveEventLoop) {
        if let Some(w) = &self.window {
            w.request_redraw();
        }
    }
}

/// Runs the window until it closes.
fn run_window(mut app: App) -> anyhow::Result<App> {
    let event_loop = {
        let mut b = EventLoop::builder();
        #[cfg(all(unix, not(target_os = "macos")))]
        {
            use winit::platform::x11::EventLoopBuilderExtX11;
            b.with_any_thread(true);
        }
        b.build().map_err(|e| {
            anyhow::anyhow!(display_error(std::env::var_os("DISPLAY").as_deref(), &e))
        })?
    };
    event_loop.set_control_flow(ControlFlow::Poll);
    event_loop.run_app(&mut app)?;
    Ok(app)
}

/// What `softsub view` opens ([`ViewArgs`], parsed).
#[derive(Debug, Clone)]
pub struct ViewOptions {
    /// The `.scene` file.
    pub scene: PathBuf,
    /// Simulating backend.
    pub backend: Backend,
    /// Updates per frame (overrides the scene's `Substeps`).
    pub substeps: Option<u32>,
    /// Close the window after this many simulated frames (scripted use and tests).
    pub exit_after: Option<u32>,
    /// Write the window's last image to this PNG when it closes.
    pub screenshot: Option<PathBuf>,
    /// Window size in pixels (width, height).
    pub size: (u32, u32),
}

/// `softsub view SCENE`: a window on the live simulation until it closes.
pub fn view(args: ViewOptions) -> anyhow::Result<()> {
    let (w, h) = args.size;
    if !display_available() {
        anyhow::bail!(NO_DISPLAY);
    }
    check_window_size(args.size)?;
    let scene = crate::scene::load_scene(&args.scene)?;
    let world = World::from_scene(
        scene,
        WorldOptions {
            substeps: args.substeps,
            ..Default::default()
        },
    )
    .map_err(|e| e.located(&args.scene))?;
    let options = SolverOptions {
        backend: args.backend,
        ..Default::default()
    };
    crate::backend::memory::check_memory(&world, &options)?;
    let scene = RenderScene::new(&world);
    let camera = Camera::from_scene(
        &world.scene,
        scene.bounds(),
        w as f64 / h as f64,
        &CameraOverrides::default(),
    );
    let session = Session::new(world, options, &args.scene)?;
    log::info!(
        "{}: {} particles, {}",
        session.world().scene.name,
        session.world().particle_count(),
        session.describe_solver()
    );
    let app = App::new(
        session,
        camera,
        scene,
        (w, h),
        args.exit_after,
        args.screenshot,
    );
    let app = run_window(app)?;
    if let Some(e) = app.error {
        return Err(e);
    }
    if let Some(d) = &app.session.diverged {
        anyhow::bail!("the simulation diverged and stopped: {d}");
    }
    println!(
        "view: {} frames simulated, last frame {}",
        app.session.recorded.len() - 1,
        app.session.frame()
    );
    Ok(())
}
