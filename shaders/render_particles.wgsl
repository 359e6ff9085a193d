// Particles as sphere impostors (src/render/particles.rs): one camera-facing quad per
// instance, read straight from storage buffers; the fragment intersects the eye ray
// with the sphere, shades the hit and writes its depth (exact per-pixel occlusion).

struct Material {
    // rgb: linear colour; w: radius (0: not drawn).
    colour: vec4<f32>,
};

@group(1) @binding(0) var<storage, read> positions: array<vec4<f32>>;
@group(1) @binding(1) var<storage, read> entities: array<u32>;
@group(1) @binding(2) var<storage, read> materials: array<Material>;

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) @interpolate(flat) centre: vec3<f32>,
    @location(2) @interpolate(flat) colour: vec4<f32>,
};

@vertex
fn vs(@builtin(vertex_index) vi: u32, @builtin(instance_index) ii: u32) -> VsOut {
    var out: VsOut;
    let m = materials[entities[ii]];
    let r = m.colour.w;
    let c = mirror(positions[ii].xyz);
    let e = g.eye.xyz;
    let dv = c - e;
    let d = length(dv);
    out.centre = c;
    out.colour = m.colour;
    out.world = c;
    if (r <= 0.0 || d <= r * 1.001) {
        // Not drawn (an object's particle), or the eye is inside it: a degenerate quad.
        out.clip = vec4<f32>(-2.0, -2.0, 0.0, 1.0);
        return out;
    }
    let w = dv / d;
    var up = vec3<f32>(0.0, 1.0, 0.0);
    if (abs(w.y) > 0.99) {
        up = vec3<f32>(1.0, 0.0, 0.0);
    }
    let u = normalize(cross(w, up));
    let v = cross(u, w);
    // The tangent cone meets the plane through the centre in a circle of this radius.
    let half = r * d / sqrt(d * d - r * r) * 1.05;
    let corner = vec2<f32>(f32(vi & 1u) * 2.0 - 1.0, f32(vi >> 1u) * 2.0 - 1.0);
    let p = c + (u * corner.x + v * corner.y) * half;
    out.world = p;
    out.clip = g.view_proj * vec4<f32>(p, 1.0);
    return out;
}

struct FsOut {
    @location(0) colour: vec4<f32>,
    @builtin(frag_depth) depth: f32,
};

@fragment
fn fs(in: VsOut) -> FsOut {
    var out: FsOut;
    let e = g.eye.xyz;
    let dir = normalize(in.world - e);
    let r = in.colour.w;
    let oc = in.centre - e;
    let b = dot(oc, dir);
    let q = oc - dir * b;
    let h = r * r - dot(q, q);
    if (h < 0.0) {
        discard;
    }
    let t = b - sqrt(h);
    if (t <= 0.0) {
        discard;
    }
    let hit = e + dir * t;
    if (!seen_in_floor(hit)) {
        discard;
    }
    let n = (hit - in.centre) / r;
    let clip = g.view_proj * vec4<f32>(hit, 1.0);
    out.depth = clip.z / clip.w;
    out.colour = vec4<f32>(shade(in.colour.rgb, n, hit), 1.0);
    return out;
}
