//! The line pipeline (`shaders/render_lines.wgsl`): the container's 12 edges, depth
//! tested.
//!
//! Entry points: [`LinePipeline::new`], [`box_edges`], [`LinePipeline::draw`].

use super::common::{PipelineSpec, Targets, shader};

pub struct LinePipeline {
    pipeline: wgpu::RenderPipeline,
}

/// The 12 edges of the box `[lo, hi]`, two points each.
pub fn box_edges(lo: [f64; 3], hi: [f64; 3]) -> Vec<[f32; 3]> {
    let corner = |i: usize| {
        [
            if i & 1 == 0 { lo[0] } else { hi[0] } as f32,
            if i & 2 == 0 { lo[1] } else { hi[1] } as f32,
            if i & 4 == 0 { lo[2] } else { hi[2] } as f32,
        ]
    };
    let mut out = Vec::with_capacity(24);
    for a in 0..8usize {
        for bit in [1, 2, 4] {
            if a & bit == 0 {
                out.push(corner(a));
                out.push(corner(a | bit));
            }
        }
    }
    out
}

impl LinePipeline {
    pub fn new(device: &wgpu::Device, globals: &wgpu::BindGroupLayout, t: Targets) -> Self {
        let module = shader(
            device,
            "render_lines",
            include_str!("../../shaders/render_lines.wgsl"),
        );
        let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("render lines"),
            bind_group_layouts: &[Some(globals)],
            immediate_size: 0,
        });
        let pipeline = t.pipeline(
            device,
            &PipelineSpec {
                label: "render lines",
                module: &module,
                layout: &pl,
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: 12,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &wgpu::vertex_attr_array![0 => Float32x3],
                })],
                topology: wgpu::PrimitiveTopology::LineList,
                depth_write: false,
                blend: None,
            },
        );
        LinePipeline { pipeline }
    }

    /// Draws `count` points of `vertices` as segments.
    pub fn draw(
        &self,
        pass: &mut wgpu::RenderPass<'_>,
        globals: &wgpu::BindGroup,
        vertices: &wgpu::Buffer,
        count: u32,
    ) {
        if count == 0 {
            return;
        }
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, globals, &[]);
        pass.set_vertex_buffer(0, vertices.slice(..));
        pass.draw(0..count, 0..1);
    }
}
