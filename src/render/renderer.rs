//! The renderer: owns the preview pipelines and their buffers, and draws one frame
//! into any colour target (an offscreen texture, a window's surface).
//!
//! Entry points: [`open_device`] (any adapter, lavapipe included; none is an error naming
//! `mesa-vulkan-drivers`), [`Renderer::new`], [`Renderer::set_scene`],
//! [`Renderer::upload`], [`Renderer::encode`], [`Offscreen`] (render to a texture
//! and read the pixels back as an [`Image`]), and [`check_target_size`] (a size the
//! device cannot draw, refused before anything is created).
//!
//! A frame is: clear; when the floor is reflective, the reflection pass (particles,
//! meshes and container edges mirrored in `y = 0`, kept only where seen through the
//! floor); the floor (blended at [`REFLECTIVE_FLOOR_ALPHA`] over the reflection, else
//! opaque); then particles, meshes and edges. 4× MSAA where the format allows it.

use super::RenderError;
use super::camera::Camera;
use super::common::{DEPTH_FORMAT, Globals, Targets, globals_group, globals_layout};
use super::floor::FloorPipeline;
use super::lines::{LinePipeline, box_edges};
use super::meshes::MeshPipeline;
use super::particles::ParticlePipeline;
use super::scene::{FrameData, RenderScene};
use crate::backend::error::GpuError;
use crate::backend::gpu::context::GpuContext;

/// Opacity of a reflective floor over its reflection (the reflection shows at
/// `1 - alpha`).
pub const REFLECTIVE_FLOOR_ALPHA: f32 = 0.4;

/// Background colour (linear).
pub const BACKGROUND: wgpu::Color = wgpu::Color {
    r: 0.035,
    g: 0.04,
    b: 0.05,
    a: 1.0,
};

/// The message naming the driver to install.
pub const NO_ADAPTER_HINT: &str = "no GPU or software Vulkan driver was found: install one (on Debian/Ubuntu: `apt install mesa-vulkan-drivers`, which brings the lavapipe CPU driver)";

fn gpu_err(e: GpuError) -> RenderError {
    match e {
        GpuError::NoAdapter(_) => RenderError::NoAdapter(NO_ADAPTER_HINT.into()),
        other => RenderError::Gpu(other.to_string()),
    }
}

/// Opens a device on the best adapter (software ones allowed).
pub fn open_device() -> Result<GpuContext, RenderError> {
    GpuContext::new(false).map_err(gpu_err)
}

/// A storage buffer that grows (powers of two) as needed.
struct Growable {
    buffer: wgpu::Buffer,
    capacity: u64,
    usage: wgpu::BufferUsages,
    label: &'static str,
}

impl Growable {
    fn new(device: &wgpu::Device, label: &'static str, usage: wgpu::BufferUsages) -> Self {
        let usage = usage | wgpu::BufferUsages::COPY_DST;
        Growable {
            buffer: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: 64,
                usage,
                mapped_at_creation: false,
            }),
            capacity: 64,
            usage,
            label,
        }
    }
    /// Writes `data`; returns true when the buffer was replaced (rebind it).
    fn write(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, data: &[u8]) -> bool {
        let need = (data.len() as u64).max(16).next_multiple_of(16);
        let grown = need > self.capacity;
        if grown {
            self.capacity = need.next_power_of_two();
            self.buffer = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(self.label),
                size: self.capacity,
                usage: self.usage,
                mapped_at_creation: false,
            });
        }
        if !data.is_empty() {
            queue.write_buffer(&self.buffer, 0, data);
        }
        grown
    }
}

/// The pipelines, the scene's and the frame's buffers.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    targets: Targets,
    particles: ParticlePipeline,
    floor: FloorPipeline,
    lines: LinePipeline,
    meshes: MeshPipeline,
    direct: (wgpu::Buffer, wgpu::BindGroup),
    mirrored: (wgpu::Buffer, wgpu::BindGroup),
    positions: Growable,
    entities: Growable,
    materials: Growable,
    particle_group: wgpu::BindGroup,
    particle_count: u32,
    mesh_vertices: Growable,
    mesh_ranges: Vec<std::ops::Range<u32>>,
    transforms: Growable,
    body_colours: Growable,
    mesh_group: wgpu::BindGroup,
    edges: Growable,
    edge_count: u32,
    floor_rect: Option<[f32; 4]>,
    reflective: bool,
    cell: f32,
    attachments: Option<(u32, u32, Option<wgpu::TextureView>, wgpu::TextureView)>,
}

impl Renderer {
    /// Pipelines for colour targets of `format` on `ctx`'s device (4× MSAA when the
    /// adapter supports it for `format`).
    pub fn new(ctx: &GpuContext, format: wgpu::TextureFormat) -> Renderer {
        let flags = ctx.adapter.get_texture_format_features(format).flags;
        let depth_flags = ctx.adapter.get_texture_format_features(DEPTH_FORMAT).flags;
        let samples = if flags.sample_count_supported(4) && depth_flags.sample_count_supported(4) {
            4
        } else {
            1
        };
        let device = ctx.device.clone();
        let queue = ctx.queue.clone();
        let targets = Targets { format, samples };
        let gl = globals_layout(&device);
        let particles = ParticlePipeline::new(&device, &gl, targets);
        let floor = FloorPipeline::new(&device, &gl, targets);
        let lines = LinePipeline::new(&device, &gl, targets);
        let meshes = MeshPipeline::new(&device, &gl, targets);
        let direct = globals_group(&device, &gl);
        let mirrored = globals_group(&device, &gl);
        let st = wgpu::BufferUsages::STORAGE;
        let positions = Growable::new(&device, "render positions", st);
        let entities = Growable::new(&device, "render entities", st);
        let materials = Growable::new(&device, "render materials", st);
        let particle_group = particles.bind(
            &device,
            &positions.buffer,
            &entities.buffer,
            &materials.buffer,
        );
        let transforms = Growable::new(&device, "render transforms", st);
        let body_colours = Growable::new(&device, "render body colours", st);
        let mesh_group = meshes.bind(&device, &transforms.buffer, &body_colours.buffer);
        let mesh_vertices =
            Growable::new(&device, "render mesh vertices", wgpu::BufferUsages::VERTEX);
        let edges = Growable::new(&device, "render edges", wgpu::BufferUsages::VERTEX);
        Renderer {
            device,
            queue,
            targets,
            particles,
            floor,
            lines,
            meshes,
            direct,
            mirrored,
            positions,
            entities,
            materials,
            particle_group,
            particle_count: 0,
            mesh_vertices,
            mesh_ranges: Vec::new(),
            transforms,
            body_colours,
            mesh_group,
            edges,
            edge_count: 0,
            floor_rect: None,
            reflective: false,
            cell: 1.0,
            attachments: None,
        }
    }

    /// MSAA samples in use (1 or 4).
    pub fn samples(&self) -> u32 {
        self.targets.samples
    }

    fn rebind_particles(&mut self) {
        self.particle_group = self.particles.bind(
            &self.device,
            &self.positions.buffer,
            &self.entities.buffer,
            &self.materials.buffer,
        );
    }

    fn rebind_meshes(&mut self) {
        self.mesh_group = self.meshes.bind(
            &self.device,
            &self.transforms.buffer,
            &self.body_colours.buffer,
        );
    }

    /// Uploads what does not change from frame to frame.
    pub fn set_scene(&mut self, scene: &RenderScene) {
        let mats: Vec<[f32; 4]> = scene
            .materials
            .iter()
            .map(|m| [m.colour[0], m.colour[1], m.colour[2], m.radius])
            .collect();
        if self
            .materials
            .write(&self.device, &self.queue, bytemuck::cast_slice(&mats))
        {
            self.rebind_particles();
        }
        // The objects' materials follow the fluids', one per body.
        let colours: Vec<[f32; 4]> = scene.materials
            [scene.fluid_names.len().min(scene.materials.len())..]
            .iter()
            .map(|m| [m.colour[0], m.colour[1], m.colour[2], 1.0])
            .collect();
        if self
            .body_colours
            .write(&self.device, &self.queue, bytemuck::cast_slice(&colours))
        {
            self.rebind_meshes();
        }
        let mut verts: Vec<[f32; 6]> = Vec::new();
        self.mesh_ranges.clear();
        for b in &scene.bodies {
            let first = verts.len() as u32;
            verts.extend_from_slice(&b.vertices);
            self.mesh_ranges.push(first..verts.len() as u32);
        }
        self.mesh_vertices
            .write(&self.device, &self.queue, bytemuck::cast_slice(&verts));
        let edges = scene
            .container
            .map(|(lo, hi)| box_edges(lo, hi))
            .unwrap_or_default();
        self.edges
            .write(&self.device, &self.queue, bytemuck::cast_slice(&edges));
        self.edge_count = edges.len() as u32;
        self.floor_rect = scene.floor_rect();
        self.reflective = scene.reflective && self.floor_rect.is_some();
        self.cell = match scene.container {
            Some((lo, hi)) => ((hi[0] - lo[0]).max(hi[2] - lo[2]) / 16.0) as f32,
            None => 1.0,
        };
    }

    /// Uploads one frame's particles and body transforms.
    pub fn upload(&mut self, frame: &FrameData) {
        let a = self.positions.write(
            &self.device,
            &self.queue,
            bytemuck::cast_slice(&frame.positions),
        );
        let b = self.entities.write(
            &self.device,
            &self.queue,
            bytemuck::cast_slice(&frame.entities),
        );
        if a || b {
            self.rebind_particles();
        }
        self.particle_count = frame.positions.len() as u32;
        let mats: Vec<[[f32; 4]; 4]> = frame.bodies.iter().map(|m| m.to_cols_array_2d()).collect();
        if self
            .transforms
            .write(&self.device, &self.queue, bytemuck::cast_slice(&mats))
        {
            self.rebind_meshes();
        }
    }

    fn ensure_attachments(&mut self, width: u32, height: u32) {
        if matches!(&self.attachments, Some((w, h, _, _)) if *w == width && *h == height) {
            return;
        }
        let size = wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        };
        let tex = |format, label| {
            self.device
                .create_texture(&wgpu::TextureDescriptor {
                    label: Some(label),
                    size,
                    mip_level_count: 1,
                    sample_count: self.targets.samples,
                    dimension: wgpu::TextureDimension::D2,
                    format,
                    usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
                    view_formats: &[],
                })
                .create_view(&Default::default())
        };
        let msaa = (self.targets.samples > 1).then(|| tex(self.targets.format, "render msaa"));
        let depth = tex(DEPTH_FORMAT, "render depth");
        self.attachments = Some((width, height, msaa, depth));
    }

    /// Records the drawing of the uploaded frame from `camera` into `target` (a
    /// `width × height` view of the renderer's format).
    pub fn encode(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        target: &wgpu::TextureView,
        width: u32,
        height: u32,
        camera: &Camera,
    ) {
        self.ensure_attachments(width, height);
        let aspect = width as f64 / height as f64;
        let rect = self.floor_rect.unwrap_or([0.0; 4]);
        let alpha = if self.reflective {
            REFLECTIVE_FLOOR_ALPHA
        } else {
            1.0
        };
        let direct = Globals::new(camera, aspect, false, rect, alpha, self.cell);
        self.queue
            .write_buffer(&self.direct.0, 0, bytemuck::bytes_of(&direct));
        let mirrored = Globals::new(camera, aspect, true, rect, alpha, self.cell);
        self.queue
            .write_buffer(&self.mirrored.0, 0, bytemuck::bytes_of(&mirrored));
        let Some((_, _, msaa, depth)) = &self.attachments else {
            return;
        };
        let (view, resolve) = match msaa {
            Some(m) => (m, Some(target)),
            None => (target, None),
        };
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("render frame"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view,
                depth_slice: None,
                resolve_target: resolve,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(BACKGROUND),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: depth,
                depth_ops: Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(0.0),
                    store: wgpu::StoreOp::Discard,
                }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        if self.reflective {
            let g = &self.mirrored.1;
            self.particles
                .draw(&mut pass, g, &self.particle_group, self.particle_count);
            self.meshes.draw(
                &mut pass,
                g,
                &self.mesh_group,
                &self.mesh_vertices.buffer,
                &self.mesh_ranges,
            );
        }
        let g = &self.direct.1;
        if self.floor_rect.is_some() {
            self.floor.draw(&mut pass, g);
        }
        self.particles
            .draw(&mut pass, g, &self.particle_group, self.particle_count);
        self.meshes.draw(
            &mut pass,
            g,
            &self.mesh_group,
            &self.mesh_vertices.buffer,
            &self.mesh_ranges,
        );
        self.lines
            .draw(&mut pass, g, &self.edges.buffer, self.edge_count);
    }
}

/// Row pitch of a texture read-back (bytes, a multiple of 256).
pub fn padded_row(width: u32) -> u32 {
    (width * 4).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)
}

/// Reads the rows of a mapped read-back buffer into an RGBA image (`bgra`: swap red
/// and blue, for `Bgra8*` surfaces).
pub fn unpad(data: &[u8], width: u32, height: u32, bgra: bool) -> Image {
    let pitch = padded_row(width) as usize;
    let mut rgba = Vec::with_capacity((width * height * 4) as usize);
    for y in 0..height as usize {
        let row = &data[y * pitch..y * pitch + width as usize * 4];
        if bgra {
            for px in row.chunks(4) {
                rgba.extend_from_slice(&[px[2], px[1], px[0], px[3]]);
            }
        } else {
            rgba.extend_from_slice(row);
        }
    }
    Image {
        width,
        height,
        rgba,
    }
}

use super::Image;

/// Maps `buffer` and returns its bytes (blocking).
pub fn map_read(ctx: &GpuContext, buffer: &wgpu::Buffer) -> Result<Vec<u8>, RenderError> {
    let slice = buffer.slice(..);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    ctx.wait().map_err(gpu_err)?;
    rx.recv()
        .map_err(|e| RenderError::Gpu(e.to_string()))?
        .map_err(|e| RenderError::Gpu(e.to_string()))?;
    let out = slice
        .get_mapped_range()
        .map_err(|e| RenderError::Gpu(e.to_string()))?
        .to_vec();
    buffer.unmap();
    Ok(out)
}

/// Render to a texture and read it back.
pub struct Offscreen {
    pub renderer: Renderer,
    ctx: GpuContext,
    width: u32,
    height: u32,
    texture: wgpu::Texture,
    view: wgpu::TextureView,
    readback: wgpu::Buffer,
}

/// Device bytes a pixel of an [`Offscreen`] target takes: its colour (4), the 4× MSAA
/// colour and depth (16 each) and the read-back (4).
pub const OFFSCREEN_BYTES_PER_PIXEL: u64 = 40;

/// Refuses a `size` (pixels) target the device cannot draw, before anything is
/// created, saying "too large for this device" and why: larger than its largest
/// texture (`max_texture_dimension_2d`), a 4× MSAA target larger than its largest
/// allocation (`max_buffer_size`), or, on a CPU adapter (lavapipe, whose device memory
/// is host memory), `bytes` more than this process may still allocate
/// ([`crate::host::memory::memory_limit`]). `what` names the target in the message.
pub fn check_target_size(
    limits: &wgpu::Limits,
    info: &wgpu::AdapterInfo,
    size: (u32, u32),
    bytes: u64,
    what: &str,
) -> Result<(), RenderError> {
    let (w, h) = size;
    let bad = |why: String| RenderError::BadSize(format!("{w}x{h}"), why);
    let max = limits.max_texture_dimension_2d;
    if w > max || h > max {
        return Err(bad(format!(
            "too large for this device (max {max}x{max} pixels: the largest texture `{}` draws)",
            info.name
        )));
    }
    // The 4× MSAA colour and depth targets are the largest single allocations.
    let target = w as u64 * h as u64 * 4 * 4;
    let max_alloc = limits.max_buffer_size;
    if target > max_alloc {
        return Err(bad(format!(
            "too large for this device: its 4× MSAA target would take {:.2} GB, more than the {max_alloc} bytes `{}` allocates at once (max_buffer_size); use a smaller --size",
            target as f64 / 1e9,
            info.name
        )));
    }
    if info.device_type == wgpu::DeviceType::Cpu
        && let Some(limit) = crate::host::memory::memory_limit()
        && bytes > limit.bytes
    {
        return Err(bad(format!(
            "too large for this device: {what} this size needs about {:.1} GB on `{}` (its device memory is host memory), more than the {:.1} GB available ({limit}); use a smaller --size",
            bytes as f64 / 1e9,
            info.name,
            limit.bytes as f64 / 1e9
        )));
    }
    Ok(())
}

/// Colour format of offscreen images (sRGB, so the PNG bytes are display values).
pub const OFFSCREEN_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;

impl Offscreen {
    /// A `width × height` offscreen target on `ctx` (checked against the device's
    /// largest texture).
    pub fn new(ctx: GpuContext, width: u32, height: u32) -> Result<Offscreen, RenderError> {
        check_target_size(
            &ctx.limits,
            &ctx.info,
            (width, height),
            width as u64 * height as u64 * OFFSCREEN_BYTES_PER_PIXEL,
            "an image",
        )?;
        let renderer = Renderer::new(&ctx, OFFSCREEN_FORMAT);
        let texture = ctx.device.create_texture(&wgpu::TextureDescriptor {
            label: Some("render target"),
            size: wgpu::Extent3d {
                width,
                height,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: OFFSCREEN_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        });
        let view = texture.create_view(&Default::default());
        let readback = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("render read back"),
            size: padded_row(width) as u64 * height as u64,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Ok(Offscreen {
            renderer,
            ctx,
            width,
            height,
            texture,
            view,
            readback,
        })
    }

    /// The device.
    pub fn context(&self) -> &GpuContext {
        &self.ctx
    }

    /// Draws `frame` from `camera` and reads the image back.
    pub fn render(&mut self, frame: &FrameData, camera: &Camera) -> Result<Image, RenderError> {
        self.renderer.upload(frame);
        self.render_uploaded(camera)
    }

    /// Draws the frame last uploaded to [`Offscreen::renderer`] and reads it back.
    pub fn render_uploaded(&mut self, camera: &Camera) -> Result<Image, RenderError> {
        let mut enc = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("render"),
            });
        self.renderer
            .encode(&mut enc, &self.view, self.width, self.height, camera);
        enc.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: &self.texture,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &self.readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(padded_row(self.width)),
                    rows_per_image: Some(self.height),
                },
            },
            wgpu::Extent3d {
                width: self.width,
                height: self.height,
                depth_or_array_layers: 1,
            },
        );
        self.ctx.queue.submit([enc.finish()]);
        let data = map_read(&self.ctx, &self.readback)?;
        Ok(unpad(&data, self.width, self.height, false))
    }
}
