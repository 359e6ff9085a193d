//! The floor pipeline (`shaders/render_floor.wgsl`): the rectangle `y = 0` under the
//! container, a checkerboard blended with the floor alpha of the pass's
//! [`super::common::Globals`] (opaque unless the floor is reflective).
//!
//! Entry points: [`FloorPipeline::new`], [`FloorPipeline::draw`].

use super::common::{Targets, shader};

pub struct FloorPipeline {
    pipeline: wgpu::RenderPipeline,
}

impl FloorPipeline {
    pub fn new(device: &wgpu::Device, globals: &wgpu::BindGroupLayout, t: Targets) -> Self {
        let module = shader(
            device,
            "render_floor",
            include_str!("../../shaders/render_floor.wgsl"),
        );
        let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("render floor"),
            bind_group_layouts: &[Some(globals)],
            immediate_size: 0,
        });
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("render floor"),
            layout: Some(&pl),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: wgpu::PrimitiveState {
                cull_mode: None,
                ..Default::default()
            },
            depth_stencil: Some(t.depth(true)),
            multisample: t.multisample(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: t.format,
                    blend: Some(wgpu::BlendState::ALPHA_BLENDING),
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        });
        FloorPipeline { pipeline }
    }

    /// Draws the floor of the pass `globals` describes.
    pub fn draw(&self, pass: &mut wgpu::RenderPass<'_>, globals: &wgpu::BindGroup) {
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, globals, &[]);
        pass.draw(0..6, 0..1);
    }
}
