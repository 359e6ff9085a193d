// Shared by every preview shader (src/render/common.rs): the per-pass uniform block,
// the mirror of the reflection pass, the clip of reflected fragments to the floor,
// and the lighting (sky/ground ambient, diffuse, Blinn-Phong specular).

struct Globals {
    view_proj: mat4x4<f32>,
    // xyz: the eye (world); w unused.
    eye: vec4<f32>,
    // xyz: direction towards the light (world, already mirrored in the reflection pass).
    light: vec4<f32>,
    // The floor rectangle: min x, min z, max x, max z.
    floor_rect: vec4<f32>,
    // x: mirror sign (1, or -1 in the reflection pass); y: 1 to clip to the floor;
    // z: floor alpha; w: checker cell size.
    params: vec4<f32>,
};

@group(0) @binding(0) var<uniform> g: Globals;

fn mirror(p: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(p.x, p.y * g.params.x, p.z);
}

// In the reflection pass: whether the eye ray to `p` crosses the floor rectangle
// (a reflection is only seen in the floor). Always true in the direct pass.
fn seen_in_floor(p: vec3<f32>) -> bool {
    if (g.params.y < 0.5) {
        return true;
    }
    let e = g.eye.xyz;
    if (e.y <= 0.0 || p.y >= 0.0) {
        return false;
    }
    let q = e + (p - e) * (e.y / (e.y - p.y));
    return q.x >= g.floor_rect.x && q.x <= g.floor_rect.z
        && q.z >= g.floor_rect.y && q.z <= g.floor_rect.w;
}

fn shade(base: vec3<f32>, n_in: vec3<f32>, p: vec3<f32>) -> vec3<f32> {
    let n = normalize(n_in);
    let l = normalize(g.light.xyz);
    let v = normalize(g.eye.xyz - p);
    let h = normalize(l + v);
    // The hemisphere of the real world: a mirrored normal keeps its real "up".
    let up = n.y * g.params.x;
    let sky = vec3<f32>(0.55, 0.62, 0.75);
    let ground = vec3<f32>(0.22, 0.20, 0.18);
    let ambient = mix(ground, sky, up * 0.5 + 0.5) * 0.45;
    let diffuse = max(dot(n, l), 0.0) * 0.75;
    let specular = pow(max(dot(n, h), 0.0), 48.0) * 0.35;
    return base * (ambient + diffuse) + vec3<f32>(specular);
}
