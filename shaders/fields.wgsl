// The fields' pass (issue 26): every `<Field>`'s force added to each particle's force,
// between the forces and the integration. CPU twin: `model::fields::field_force`,
// `Fields::apply`, `curl_noise_lanes` (the f32 twin of `curl_noise`) and `hash3`
// (ported line for line). Owned by `src/backend/gpu/kernels/fields.rs`; preceded by
// the generated constants and `common.wgsl`.
//
// `fields[k]` is field `k` (file order); `affects[k * E + e]` (E = arrayLength(&mass),
// the entities) is 1 where field `k` acts on entity `e`; `mass[e]` the entity's particle
// mass; `clock[0]` the substeps run so far (the time is `clock[0] · dt`), advanced by
// `tick` at the end of the pass. A field of `refresh` > 1 is held (`model::fields::Held`):
// evaluated at the frame's substeps `j` with `j % refresh == 0` and kept until the next.
// The held fields of one refresh form a group (`slot`, of `HELD_GROUPS`), whose forces'
// sum particle `i` keeps in `held[i · HELD_GROUPS + slot]` (`w` 1 where held), in the
// state's order: the sorts and the compaction carry it with the particle, a birth
// starts with `w` 0 (no force held: it gets it afresh until the next refresh). Lines
// ending `// held` are compiled only with a held field (`kernel::HELD_TAG`).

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
    // Substeps between evaluations (more than 1: held in `held`).
    refresh: u32,
    magnitude: f32,
    falloff: f32,
    max_distance: f32,
    // Air: its speed; Newton: its minimum distance; Turbulence: its frequency.
    a: f32,
    // Turbulence: its phase (per second).
    b: f32,
    // A held field's group (its place in a particle's `held` entries), the frame's
    // substeps, the held groups.
    slot: u32,
    substeps: u32,
    held_groups: u32,
}

// True: the pass adds to the forces the force pass wrote; false (no force pass): it
// writes them.
override ACCUMULATE: bool = true;
// The held groups (`vec4`s a particle in `held`).
override HELD_GROUPS: u32 = 1u; // held

@group(0) @binding(0) var<uniform> P: SimParams;
@group(0) @binding(1) var<storage, read> pos: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> vel: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> ent: array<u32>;
@group(0) @binding(4) var<storage, read_write> force: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> fields: array<GpuField>;
@group(0) @binding(6) var<storage, read> affects: array<u32>;
@group(0) @binding(7) var<storage, read> mass: array<f32>;
@group(0) @binding(8) var<storage, read_write> clock: array<u32>;
@group(0) @binding(9) var<storage, read_write> held: array<vec4<f32>>; // held

// `hash3` of `model/fields.rs` without its last `h ^= h >> 16` (only the top 9 bits are
// used, which it leaves as they are).
fn hash3(c: vec3<u32>) -> u32 {
    var h = (c.x * 0x8da6b343u) ^ (c.y * 0xd8163841u) ^ (c.z * 0xcb1ab31fu);
    h = h ^ (h >> 16u);
    h = h * 0x7feb352du;
    h = h ^ (h >> 15u);
    h = h * 0x846ca68bu;
    return h;
}

// `v` with bit `31 - k` of `h` as its sign (a corner's gradient component, `k = 3 c + a`
// for channel c, axis a: `corner_gradients`).
fn flip(v: f32, h: u32, k: u32) -> f32 {
    return bitcast<f32>(bitcast<u32>(v) ^ ((h << k) & 0x80000000u));
}

// `curl_noise_lanes` of `model/fields.rs` (the curl of three channels of simplex
// noise), step for step: the skew split into exact parts, the corners' order, each
// corner's kernel, hash and sign-flipped gradients.
fn curl_noise(p: vec3<f32>) -> vec3<f32> {
    let F3 = 1.0 / 3.0;
    let G3 = 1.0 / 6.0;
    let fl = floor(p);
    let r = p - fl;
    let sum = fl.x + fl.y + fl.z;
    let k = floor(sum * F3);
    let j = sum - 3.0 * k;
    let sigma = (r.x + r.y + r.z + j) * F3;
    let c = floor(r + vec3<f32>(sigma));
    let t0 = (j + c.x + c.y + c.z) * G3;
    let x0 = r - c + vec3<f32>(t0);
    let cell = bitcast<vec3<u32>>(vec3<i32>(fl + vec3<f32>(k) + c));
    let xy = x0.x >= x0.y;
    let yz = x0.y >= x0.z;
    let xz = x0.x >= x0.z;
    let o1 = vec3<u32>(vec3<bool>(xy && xz, !xy && yz, !xz && !yz));
    let o2 = vec3<u32>(vec3<bool>(xy || xz, !xy || yz, !xz || !yz));
    var curl = vec3<f32>(0.0);
    for (var corner = 0u; corner < 4u; corner++) {
        var o = vec3<u32>(0u);
        if (corner == 1u) {
            o = o1;
        } else if (corner == 2u) {
            o = o2;
        } else if (corner == 3u) {
            o = vec3<u32>(1u);
        }
        let d = x0 - vec3<f32>(o) + vec3<f32>(f32(corner) * G3);
        let t = max(0.5 - dot(d, d), 0.0);
        let t2 = t * t;
        let m = -8.0 * t2 * t;
        let t4 = t2 * t2;
        let h = hash3(cell + o);
        let q = vec3<f32>(
            flip(d.x, h, 0u) + flip(d.y, h, 1u) + flip(d.z, h, 2u),
            flip(d.x, h, 3u) + flip(d.y, h, 4u) + flip(d.z, h, 5u),
            flip(d.x, h, 6u) + flip(d.y, h, 7u) + flip(d.z, h, 8u));
        let ta = vec3<f32>(
            flip(t4, h, 7u) - flip(t4, h, 5u),
            flip(t4, h, 2u) - flip(t4, h, 6u),
            flip(t4, h, 3u) - flip(t4, h, 1u));
        let b = vec3<f32>(d.y * q.z - d.z * q.y, d.z * q.x - d.x * q.z, d.x * q.y - d.y * q.x);
        curl = curl + (ta + m * b);
    }
    return curl * 25.0;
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
        let f = fields[k];
        if (f.refresh <= 1u && affects[k * entities + e] != 0u) {
            sum = sum + field_force(f, x, v, m, t);
        }
    }
    for (var g = 0u; g < HELD_GROUPS; g++) { // held
        let at = i * HELD_GROUPS + g; // held
        var due = false; // held
        for (var k = 0u; k < count; k++) { // held
            let f = fields[k]; // held
            if (f.refresh > 1u && f.slot == g) { // held
                due = (clock[0] % f.substeps) % f.refresh == 0u; // held
                break; // held
            } // held
        } // held
        let h = held[at]; // held
        if (!due && h.w == 1.0) { // held
            sum = sum + h.xyz; // held
            continue; // held
        } // held
        var s = vec3<f32>(0.0); // held
        for (var k = 0u; k < count; k++) { // held
            let f = fields[k]; // held
            if (f.refresh > 1u && f.slot == g && affects[k * entities + e] != 0u) { // held
                s = s + field_force(f, x, v, m, t); // held
            } // held
        } // held
        if (due) { // held
            held[at] = vec4<f32>(s, 1.0); // held
        } // held
        sum = sum + s; // held
    } // held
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
