// Dynamic rigid bodies on the GPU (only compiled and run for scenes with dynamic
// objects). Preceded by the generated constants and `common.wgsl`. Three entry points over one bind group layout:
//
// - `place`: before the sort, every particle of a dynamic body is put where its body
//   is, `x = R·offset[id] + com`, `v = v_body + ω × (x − com)`. CPU twin:
//   `RigidPass::place_particles`.
// - `invert`: after the scatter, `place_of[id[s]] = s` for the bodies' particles (the
//   inverse permutation).
// - `reduce`: one workgroup per body: the sum of the forces on its particles and their
//   torque about the centre of mass, `Σ (R·offset) × f`, tree-reduced in workgroup
//   memory; writes `sums[2b]` (force) and `sums[2b + 1]` (torque). CPU twin:
//   `RigidPass::apply_particle_forces`.
//
// Owned by `src/backend/gpu/kernels/bodies.rs` (one module, three pipelines), which mirrors
// `BodyTransform` and `BodyRange` (`tests/integration/gpu_layout.rs` checks the layouts). The
// reduction's tree needs a power-of-two WORKGROUP_SIZE (asserted in `kernel.rs`).

struct BodyTransform {
    // Columns of the rotation matrix (body to world), `w` unused.
    r0: vec4<f32>,
    r1: vec4<f32>,
    r2: vec4<f32>,
    // Centre of mass, velocity of the centre of mass, angular velocity; `w` unused.
    com: vec4<f32>,
    v: vec4<f32>,
    w: vec4<f32>,
}

struct BodyRange {
    // The body's first particle id.
    first: u32,
    // Its particle count (0 for a static body).
    count: u32,
    _pad0: u32,
    _pad1: u32,
}

const NOT_A_BODY: u32 = 0xffffffffu;

@group(0) @binding(0) var<uniform> P: SimParams;
@group(0) @binding(1) var<storage, read_write> pos: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> vel: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> ent: array<u32>;
@group(0) @binding(4) var<storage, read> id: array<u32>;
@group(0) @binding(5) var<storage, read> body_of_entity: array<u32>;
@group(0) @binding(6) var<storage, read> transforms: array<BodyTransform>;
@group(0) @binding(7) var<storage, read> offsets: array<vec4<f32>>;
@group(0) @binding(8) var<storage, read_write> place_of: array<u32>;
@group(0) @binding(9) var<storage, read> force: array<vec4<f32>>;
@group(0) @binding(10) var<storage, read> ranges: array<BodyRange>;
@group(0) @binding(11) var<storage, read_write> sums: array<vec4<f32>>;

fn rotate(t: BodyTransform, o: vec3<f32>) -> vec3<f32> {
    return t.r0.xyz * o.x + t.r1.xyz * o.y + t.r2.xyz * o.z;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn place(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
         @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wid, nwg, lid);
    if (i >= P.n) {
        return;
    }
    let k = body_of_entity[ent[i]];
    if (k == NOT_A_BODY) {
        return;
    }
    let t = transforms[k];
    let r = rotate(t, offsets[id[i]].xyz);
    pos[i] = vec4<f32>(r + t.com.xyz, 0.0);
    vel[i] = vec4<f32>(t.v.xyz + cross(t.w.xyz, r), 0.0);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn invert(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
    let s = linear_index(wid, nwg, lid);
    // Only a body's particles: their ids are the scene's, below the buffers'
    // capacity (a pouring run's births take ids past it, and its removals never take
    // a body's particle: sinks and lifespans act on fluids only).
    if (s >= P.n || body_of_entity[ent[s]] == NOT_A_BODY) {
        return;
    }
    place_of[id[s]] = s;
}

var<workgroup> sf: array<vec3<f32>, WORKGROUP_SIZE>;
var<workgroup> st: array<vec3<f32>, WORKGROUP_SIZE>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn reduce(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let b = wid.x;
    let range = ranges[b];
    let t = transforms[b];
    var f = vec3<f32>(0.0);
    var tq = vec3<f32>(0.0);
    for (var k = lid; k < range.count; k += WORKGROUP_SIZE) {
        let pid = range.first + k;
        let fk = force[place_of[pid]].xyz;
        let r = rotate(t, offsets[pid].xyz);
        f += fk;
        tq += cross(r, fk);
    }
    sf[lid] = f;
    st[lid] = tq;
    workgroupBarrier();
    for (var stride = WORKGROUP_SIZE / 2u; stride > 0u; stride = stride / 2u) {
        if (lid < stride) {
            sf[lid] = sf[lid] + sf[lid + stride];
            st[lid] = st[lid] + st[lid + stride];
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        sums[2u * b] = vec4<f32>(sf[0], 0.0);
        sums[2u * b + 1u] = vec4<f32>(st[0], 0.0);
    }
}
