// The floor y = 0 over the container's rectangle (src/render/floor.rs): a lit grey
// checkerboard, blended over the reflection when the floor is reflective.

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) world: vec3<f32>,
};

@vertex
fn vs(@builtin(vertex_index) vi: u32) -> VsOut {
    // Two triangles: corners 0 1 2, 2 1 3 of the rectangle.
    var corners = array<vec2<u32>, 6>(
        vec2<u32>(0u, 0u), vec2<u32>(1u, 0u), vec2<u32>(0u, 1u),
        vec2<u32>(0u, 1u), vec2<u32>(1u, 0u), vec2<u32>(1u, 1u));
    let k = corners[vi];
    let r = g.floor_rect;
    let x = select(r.x, r.z, k.x == 1u);
    let z = select(r.y, r.w, k.y == 1u);
    var out: VsOut;
    out.world = vec3<f32>(x, 0.0, z);
    out.clip = g.view_proj * vec4<f32>(out.world, 1.0);
    return out;
}

@fragment
fn fs(in: VsOut) -> @location(0) vec4<f32> {
    let cell = max(g.params.w, 1e-6);
    let c = floor(in.world.xz / cell);
    let odd = (i32(c.x) + i32(c.y)) & 1;
    let base = select(vec3<f32>(0.34, 0.35, 0.37), vec3<f32>(0.46, 0.47, 0.49), odd == 1);
    return vec4<f32>(shade(base, vec3<f32>(0.0, 1.0, 0.0), in.world), g.params.z);
}
