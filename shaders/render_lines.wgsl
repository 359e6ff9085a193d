// The container's edges (src/render/lines.rs): line segments from a vertex buffer.

struct VsOut {
    @builtin(position) clip: vec4<f32>,
};

@vertex
fn vs(@location(0) p: vec3<f32>) -> VsOut {
    var out: VsOut;
    out.clip = g.view_proj * vec4<f32>(mirror(p), 1.0);
    return out;
}

@fragment
fn fs(in: VsOut) -> @location(0) vec4<f32> {
    return vec4<f32>(0.80, 0.82, 0.86, 1.0);
}
