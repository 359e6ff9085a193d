//! The particle pipeline (`shaders/render_particles.wgsl`): sphere impostors, one
//! instanced draw of 4-vertex strips, positions, entity indices and materials read from
//! storage buffers (so any buffer of `vec4<f32>` centres can be drawn, the GPU solver's
//! own included).
//!
//! Entry points: [`ParticlePipeline::new`], [`ParticlePipeline::bind`],
//! [`ParticlePipeline::draw`].

use super::common::{PipelineSpec, Targets, shader};

/// The pipeline and its group-1 layout.
pub struct ParticlePipeline {
    pipeline: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
}

fn storage(binding: u32) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::VERTEX,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Storage { read_only: true },
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

impl ParticlePipeline {
    pub fn new(device: &wgpu::Device, globals: &wgpu::BindGroupLayout, t: Targets) -> Self {
        let module = shader(
            device,
            "render_particles",
            include_str!("../../shaders/render_particles.wgsl"),
        );
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("render particles"),
            entries: &[storage(0), storage(1), storage(2)],
        });
        let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("render particles"),
            bind_group_layouts: &[Some(globals), Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = t.pipeline(
            device,
            &PipelineSpec {
                label: "render particles",
                module: &module,
                layout: &pl,
                buffers: &[],
                topology: wgpu::PrimitiveTopology::TriangleStrip,
                depth_write: true,
                blend: None,
            },
        );
        ParticlePipeline { pipeline, layout }
    }

    /// Group 1 over `positions` (`vec4<f32>` centres), `entities` (`u32` each) and
    /// `materials` (`vec4<f32>`: rgb, radius).
    pub fn bind(
        &self,
        device: &wgpu::Device,
        positions: &wgpu::Buffer,
        entities: &wgpu::Buffer,
        materials: &wgpu::Buffer,
    ) -> wgpu::BindGroup {
        device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("render particles"),
            layout: &self.layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: positions.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: entities.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: materials.as_entire_binding(),
                },
            ],
        })
    }

    /// Draws `count` particles.
    pub fn draw(
        &self,
        pass: &mut wgpu::RenderPass<'_>,
        globals: &wgpu::BindGroup,
        group: &wgpu::BindGroup,
        count: u32,
    ) {
        if count == 0 {
            return;
        }
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, globals, &[]);
        pass.set_bind_group(1, group, &[]);
        pass.draw(0..4, 0..count);
    }
}
