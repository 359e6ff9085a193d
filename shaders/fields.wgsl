// The fields' pass (issue 26): every `<Field>`'s force added to each particle's force,
// between the forces and the integration. CPU twin: `model::fields::field_force`,
// `Fields::apply`, `curl_noise`, `gradient_noise`, `hash3` (ported line for line, in
// f32). Owned by `src/backend/gpu/kernels/fields.rs`; preceded by the generated
// constants and `common.wgsl`.
//
// `fields[k]` is field `k` (file order); `affects[k * E + e]` (E = arrayLength(&mass),
// the entities) is 1 where field `k` acts on entity `e`; `mass[e]` the entity's particle
// mass; `clock[0]` the substeps run so far (the time is `clock[0] · dt`), advanced by
// `tick` at the end of the pass.

// One field, mirrored by `GpuField` (`kernels/fields.rs`), 96 bytes.
struct GpuField {
    // Centre (length), `w` unused.
    position: vec4<f32>,
    // Unit direction or axis, `w` unused.
    direction: vec4<f32>,
    // The volume's sizes: sphere (radius), box (edges xyz), cylinder (radius, height).
    volume_size: vec4<f32>,
    // 0 uniform, 1 air, 2 drag, 3 radial, 4 newton, 5 vortex, 6 turbulence.
    kind: u32,
    // 0 infinite, 1 sphere, 2 box, 3 cylinder.
    volume: u32,
    // 1 when `max_distance` applies.
    has_max: u32,
    _pad0: u32,
    magnitude: f32,
    falloff: f32,
    max_distance: f32,
    // Air: its speed; Newton: its minimum distance; Turbulence: its frequency.
    a: f32,
    // Turbulence: its phase (per second).
    b: f32,
    _pad1: u32,
    _pad2: u32,
    _pad3: u32,
}

// True: the pass adds to the forces the force pass wrote; false (no force pass): it
// writes them.
override ACCUMULATE: bool = true;

@group(0) @binding(0) var<uniform> P: SimParams;
@group(0) @binding(1) var<storage, read> pos: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> vel: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> ent: array<u32>;
@group(0) @binding(4) var<storage, read_write> force: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> fields: array<GpuField>;
@group(0) @binding(6) var<storage, read> affects: array<u32>;
@group(0) @binding(7) var<storage, read> mass: array<f32>;
@group(0) @binding(8) var<storage, read_write> clock: array<u32>;

fn hash3(ix: i32, iy: i32, iz: i32, channel: u32) -> u32 {
    var h = (bitcast<u32>(ix) * 0x8da6b343u) ^ (bitcast<u32>(iy) * 0xd8163841u)
        ^ (bitcast<u32>(iz) * 0xcb1ab31fu) ^ (channel * 0x165667b1u);
    h = h ^ (h >> 16u);
    h = h * 0x7feb352du;
    h = h ^ (h >> 15u);
    h = h * 0x846ca68bu;
    h = h ^ (h >> 16u);
    return h;
}

// `GRADIENTS[k]` of `model/fields.rs`: the cube's edge midpoints.
fn gradient(k: u32) -> vec3<f32> {
    switch k {
        case 0u: { return vec3<f32>(1.0, 1.0, 0.0); }
        case 1u: { return vec3<f32>(-1.0, 1.0, 0.0); }
        case 2u: { return vec3<f32>(1.0, -1.0, 0.0); }
        case 3u: { return vec3<f32>(-1.0, -1.0, 0.0); }
        case 4u: { return vec3<f32>(1.0, 0.0, 1.0); }
        case 5u: { return vec3<f32>(-1.0, 0.0, 1.0); }
        case 6u: { return vec3<f32>(1.0, 0.0, -1.0); }
        case 7u: { return vec3<f32>(-1.0, 0.0, -1.0); }
        case 8u: { return vec3<f32>(0.0, 1.0, 1.0); }
        case 9u: { return vec3<f32>(0.0, -1.0, 1.0); }
        case 10u: { return vec3<f32>(0.0, 1.0, -1.0); }
        default: { return vec3<f32>(0.0, -1.0, -1.0); }
    }
}

fn fade(t: vec3<f32>) -> vec3<f32> {
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
}

fn dfade(t: vec3<f32>) -> vec3<f32> {
    return 30.0 * t * t * (t * (t - 2.0) + 1.0);
}

// The analytic gradient of `gradient_noise(p, channel)` (its value is not needed).
fn noise_gradient(p: vec3<f32>, channel: u32) -> vec3<f32> {
    let i = floor(p);
    let u = p - i;
    let w = fade(u);
    let dw = dfade(u);
    let ii = vec3<i32>(i);
    var grad = vec3<f32>(0.0);
    for (var corner = 0u; corner < 8u; corner++) {
        let c = vec3<u32>(corner & 1u, (corner >> 1u) & 1u, (corner >> 2u) & 1u);
        let g = gradient(hash3(ii.x + i32(c.x), ii.y + i32(c.y), ii.z + i32(c.z), channel) % 12u);
        let d = u - vec3<f32>(c);
        let gd = dot(g, d);
        let one = c == vec3<u32>(1u);
        let wk = select(1.0 - w, w, one);
        let dwk = select(-dw, dw, one);
        let weight = wk.x * wk.y * wk.z;
        let dweight = vec3<f32>(dwk.x * wk.y * wk.z, wk.x * dwk.y * wk.z, wk.x * wk.y * dwk.z);
        grad = grad + weight * g + gd * dweight;
    }
    return grad;
}

fn curl_noise(p: vec3<f32>) -> vec3<f32> {
    let g0 = noise_gradient(p, 0u);
    let g1 = noise_gradient(p, 1u);
    let g2 = noise_gradient(p, 2u);
    return vec3<f32>(g2.y - g1.z, g0.z - g2.x, g1.x - g0.y);
}

fn inside(f: GpuField, d: vec3<f32>) -> bool {
    let s = f.volume_size;
    switch f.volume {
        case 1u: { return dot(d, d) <= s.x * s.x; }
        case 2u: { return all(abs(d) <= s.xyz * 0.5); }
        case 3u: { return d.x * d.x + d.z * d.z <= s.x * s.x && abs(d.y) <= s.y * 0.5; }
        default: { return true; }
    }
}

fn field_force(f: GpuField, x: vec3<f32>, v: vec3<f32>, m: f32, t: f32) -> vec3<f32> {
    let d = x - f.position.xyz;
    if (!inside(f, d)) {
        return vec3<f32>(0.0);
    }
    let r = sqrt(dot(d, d));
    var s = f.magnitude;
    if (f.has_max != 0u) {
        if (!(r <= f.max_distance)) {
            return vec3<f32>(0.0);
        }
        if (f.falloff > 0.0) {
            let base = max(1.0 - r / f.max_distance, 0.0);
            s = select(0.0, s * pow(base, f.falloff), base > 0.0);
        }
    }
    let dir = f.direction.xyz;
    switch f.kind {
        case 0u: { return dir * s; }
        case 1u: { return (dir * f.a - v) * (s * m); }
        case 2u: { return v * (-s * m); }
        case 3u: {
            if (r > 0.0) {
                return d * (s / r);
            }
            return vec3<f32>(0.0);
        }
        case 4u: {
            let rr = max(r, f.a);
            return d * (-s * m / (rr * rr * rr));
        }
        case 5u: {
            let c = cross(dir, d);
            let n = sqrt(dot(c, c));
            if (n > 0.0) {
                return c * (s / n);
            }
            return vec3<f32>(0.0);
        }
        default: {
            let p = f.a * x + vec3<f32>(f.b * t);
            return curl_noise(p) * s;
        }
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wid, nwg, lid);
    if (i >= P.n) {
        return;
    }
    let e = ent[i];
    let entities = arrayLength(&mass);
    let x = pos[i].xyz;
    let v = vel[i].xyz;
    let m = mass[e];
    let t = f32(clock[0]) * P.dt;
    var sum = vec3<f32>(0.0);
    let count = arrayLength(&fields);
    for (var k = 0u; k < count; k++) {
        if (affects[k * entities + e] == 0u) {
            continue;
        }
        sum = sum + field_force(fields[k], x, v, m, t);
    }
    if (ACCUMULATE) {
        let f = force[i];
        force[i] = vec4<f32>(f.xyz + sum, f.w);
    } else {
        force[i] = vec4<f32>(sum, 0.0);
    }
}

// The clock: one substep more (one thread; dispatched as one group after `main`).
@compute @workgroup_size(WORKGROUP_SIZE)
fn tick(@builtin(local_invocation_index) lid: u32) {
    if (lid == 0u) {
        clock[0] = clock[0] + 1u;
    }
}
