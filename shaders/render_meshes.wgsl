// Rigid bodies as their meshes (src/render/meshes.rs): flat-shaded triangles in object
// space, placed by the body's transform and coloured by its `Colour` (linear RGB, `w`
// unused; instance index = body index).

@group(1) @binding(0) var<storage, read> transforms: array<mat4x4<f32>>;
@group(1) @binding(1) var<storage, read> colours: array<vec4<f32>>;

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) @interpolate(flat) colour: vec3<f32>,
};

@vertex
fn vs(@location(0) p: vec3<f32>, @location(1) n: vec3<f32>,
      @builtin(instance_index) ii: u32) -> VsOut {
    let m = transforms[ii];
    var out: VsOut;
    out.world = mirror((m * vec4<f32>(p, 1.0)).xyz);
    out.normal = mirror((m * vec4<f32>(n, 0.0)).xyz);
    out.clip = g.view_proj * vec4<f32>(out.world, 1.0);
    out.colour = colours[ii].xyz;
    return out;
}

@fragment
fn fs(in: VsOut) -> @location(0) vec4<f32> {
    if (!seen_in_floor(in.world)) {
        discard;
    }
    var n = normalize(in.normal);
    // Face the viewer (meshes may be wound either way, and the mirror flips them).
    if (dot(n, g.eye.xyz - in.world) < 0.0) {
        n = -n;
    }
    return vec4<f32>(shade(in.colour, n, in.world), 1.0);
}
