//! The mesh pipeline (`shaders/render_meshes.wgsl`): each rigid body's mesh (flat
//! triangles, object space) drawn at its frame's transform and in its `Colour`, read
//! from storage buffers of `mat4x4<f32>` and `vec4<f32>` indexed by the instance (=
//! body) index.
//!
//! Entry points: [`MeshPipeline::new`], [`MeshPipeline::bind`], [`MeshPipeline::draw`].

use super::common::{PipelineSpec, Targets, shader};

pub struct MeshPipeline {
    pipeline: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
}

impl MeshPipeline {
    pub fn new(device: &wgpu::Device, globals: &wgpu::BindGroupLayout, t: Targets) -> Self {
        let module = shader(
            device,
            "render_meshes",
            include_str!("../../shaders/render_meshes.wgsl"),
        );
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("render meshes"),
            entries: &[0, 1].map(|binding| wgpu::BindGroupLayoutEntry {
                binding,
                visibility: wgpu::ShaderStages::VERTEX,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Storage { read_only: true },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }),
        });
        let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("render meshes"),
            bind_group_layouts: &[Some(globals), Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = t.pipeline(
            device,
            &PipelineSpec {
                label: "render meshes",
                module: &module,
                layout: &pl,
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: 24,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3],
                })],
                topology: wgpu::PrimitiveTopology::TriangleList,
                depth_write: true,
                blend: None,
            },
        );
        MeshPipeline { pipeline, layout }
    }

    /// Group 1 over `transforms` (one `mat4x4<f32>` per body) and `colours` (one
    /// `vec4<f32>` per body: linear RGB, `w` unused).
    pub fn bind(
        &self,
        device: &wgpu::Device,
        transforms: &wgpu::Buffer,
        colours: &wgpu::Buffer,
    ) -> wgpu::BindGroup {
        device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("render meshes"),
            layout: &self.layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: transforms.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: colours.as_entire_binding(),
                },
            ],
        })
    }

    /// Draws body `k`'s vertices `ranges[k]` of `vertices` at transform `k`.
    pub fn draw(
        &self,
        pass: &mut wgpu::RenderPass<'_>,
        globals: &wgpu::BindGroup,
        group: &wgpu::BindGroup,
        vertices: &wgpu::Buffer,
        ranges: &[std::ops::Range<u32>],
    ) {
        if ranges.iter().all(|r| r.is_empty()) {
            return;
        }
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, globals, &[]);
        pass.set_bind_group(1, group, &[]);
        pass.set_vertex_buffer(0, vertices.slice(..));
        for (k, r) in ranges.iter().enumerate() {
            if !r.is_empty() {
                pass.draw(r.clone(), k as u32..k as u32 + 1);
            }
        }
    }
}
