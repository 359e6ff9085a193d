//! What every preview pipeline shares: the per-pass uniform block ([`Globals`], the
//! `Globals` of `shaders/render_common.wgsl`), its bind group layout, the formats, and
//! [`shader`] (the common WGSL prelude followed by a pipeline's own source).

use super::camera::Camera;
use wgpu::util::DeviceExt;

/// Depth buffer format (reversed depth: cleared to 0, nearer is greater).
pub const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// Direction towards the light (world): above, a little left and in front.
pub const LIGHT: [f32; 3] = [-0.35, 1.0, 0.55];

/// The uniform block of one pass (direct or reflected).
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Globals {
    pub view_proj: [[f32; 4]; 4],
    pub eye: [f32; 4],
    pub light: [f32; 4],
    /// min x, min z, max x, max z of the floor (length).
    pub floor_rect: [f32; 4],
    /// mirror sign, clip-to-floor flag, floor alpha, checker cell (length).
    pub params: [f32; 4],
}

impl Globals {
    /// The block for `camera` on an image of `aspect`; `mirror` for the reflection pass.
    pub fn new(
        camera: &Camera,
        aspect: f64,
        mirror: bool,
        floor_rect: [f32; 4],
        floor_alpha: f32,
        cell: f32,
    ) -> Globals {
        let s = if mirror { -1.0 } else { 1.0 };
        Globals {
            view_proj: camera.view_proj(aspect).as_mat4().to_cols_array_2d(),
            eye: [
                camera.eye.x as f32,
                camera.eye.y as f32,
                camera.eye.z as f32,
                1.0,
            ],
            light: [LIGHT[0], LIGHT[1] * s, LIGHT[2], 0.0],
            floor_rect,
            params: [s, if mirror { 1.0 } else { 0.0 }, floor_alpha, cell],
        }
    }
}

/// The layout of group 0: the [`Globals`] uniform, seen by both stages.
pub fn globals_layout(device: &wgpu::Device) -> wgpu::BindGroupLayout {
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("render globals"),
        entries: &[wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        }],
    })
}

/// A uniform buffer holding `g`, and its bind group.
pub fn globals_group(
    device: &wgpu::Device,
    layout: &wgpu::BindGroupLayout,
) -> (wgpu::Buffer, wgpu::BindGroup) {
    let buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("render globals"),
        contents: bytemuck::bytes_of(&Globals::zeroed()),
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
    });
    let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("render globals"),
        layout,
        entries: &[wgpu::BindGroupEntry {
            binding: 0,
            resource: buf.as_entire_binding(),
        }],
    });
    (buf, group)
}

use bytemuck::Zeroable;

/// The common prelude (`shaders/render_common.wgsl`) followed by `source`, compiled.
pub fn shader(device: &wgpu::Device, label: &str, source: &str) -> wgpu::ShaderModule {
    const COMMON: &str = include_str!("../../shaders/render_common.wgsl");
    device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Wgsl(format!("{COMMON}\n{source}").into()),
    })
}

/// The settings every preview pipeline shares for its targets.
#[derive(Debug, Clone, Copy)]
pub struct Targets {
    /// Colour target format (the resolve target's).
    pub format: wgpu::TextureFormat,
    /// MSAA samples (1 or 4).
    pub samples: u32,
}

/// What differs between the renderer's pipelines ([`Targets::pipeline`]).
pub struct PipelineSpec<'a> {
    /// Debug label.
    pub label: &'a str,
    /// The shader (render prelude + the pipeline's own WGSL).
    pub module: &'a wgpu::ShaderModule,
    /// Bind group layouts: the globals, then the pipeline's own.
    pub layout: &'a wgpu::PipelineLayout,
    /// Vertex buffers (empty: everything from storage buffers).
    pub buffers: &'a [Option<wgpu::VertexBufferLayout<'a>>],
    /// Primitive topology.
    pub topology: wgpu::PrimitiveTopology,
    /// Whether the pipeline writes depth.
    pub depth_write: bool,
    /// Colour blending (`None`: opaque).
    pub blend: Option<wgpu::BlendState>,
}

impl Targets {
    /// A render pipeline of this renderer into these targets: entry points `vs` and
    /// `fs`, no culling, one colour target of [`Targets::format`], the depth test
    /// ([`Targets::depth`]) and MSAA ([`Targets::multisample`]); `spec` gives the rest.
    pub fn pipeline(&self, device: &wgpu::Device, spec: &PipelineSpec<'_>) -> wgpu::RenderPipeline {
        device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some(spec.label),
            layout: Some(spec.layout),
            vertex: wgpu::VertexState {
                module: spec.module,
                entry_point: Some("vs"),
                compilation_options: Default::default(),
                buffers: spec.buffers,
            },
            primitive: wgpu::PrimitiveState {
                topology: spec.topology,
                cull_mode: None,
                ..Default::default()
            },
            depth_stencil: Some(self.depth(spec.depth_write)),
            multisample: self.multisample(),
            fragment: Some(wgpu::FragmentState {
                module: spec.module,
                entry_point: Some("fs"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: self.format,
                    blend: spec.blend,
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        })
    }

    pub fn multisample(&self) -> wgpu::MultisampleState {
        wgpu::MultisampleState {
            count: self.samples,
            mask: !0,
            alpha_to_coverage_enabled: false,
        }
    }
    /// Depth test (greater: reversed depth), writing depth when `write`.
    pub fn depth(&self, write: bool) -> wgpu::DepthStencilState {
        wgpu::DepthStencilState {
            format: DEPTH_FORMAT,
            depth_write_enabled: Some(write),
            depth_compare: Some(wgpu::CompareFunction::GreaterEqual),
            stencil: Default::default(),
            bias: Default::default(),
        }
    }
}
