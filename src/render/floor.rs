//! The floor pipeline (`shaders/render_floor.wgsl`): the rectangle `y = 0` under the
//! container, a checkerboard blended with the floor alpha of the pass's
//! [`super::common::Globals`] (opaque unless the floor is reflective).
//!
//! Entry points: [`FloorPipeline::new`], [`FloorPipeline::draw`].

use super::common::{PipelineSpec, Targets, shader};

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
        let pipeline = t.pipeline(
            device,
            &PipelineSpec {
                label: "render floor",
                module: &module,
                layout: &pl,
                buffers: &[],
                topology: wgpu::PrimitiveTopology::TriangleList,
                depth_write: true,
                blend: Some(wgpu::BlendState::ALPHA_BLENDING),
            },
        );
        FloorPipeline { pipeline }
    }

    /// Draws the floor of the pass `globals` describes.
    pub fn draw(&self, pass: &mut wgpu::RenderPass<'_>, globals: &wgpu::BindGroup) {
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, globals, &[]);
        pass.draw(0..6, 0..1);
    }
}
