// Pass 6: a = F / m + g, explicit (x += v dt, then v += a dt) or semi-implicit Euler
// (SEMI_IMPLICIT: v first), then the container's walls (WALLS). CPU twin:
// `backend::cpu::integrate_particle` + `apply_walls`. Owned by
// `src/backend/gpu/kernels/integrate.rs`; preceded by the generated constants and `common.wgsl`.

override SEMI_IMPLICIT: bool = false;
override WALLS: bool = false;

@group(0) @binding(0) var<uniform> P: SimParams;
@group(0) @binding(1) var<storage, read_write> pos: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> vel: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> ent: array<u32>;
@group(0) @binding(4) var<storage, read> force: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> inv_mass: array<f32>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wid, nwg, lid);
    if (i >= P.n) {
        return;
    }
    let im = inv_mass[ent[i]];
    if (im < 0.0) {
        return; // a particle of a static object: it never moves
    }
    var x = pos[i].xyz;
    var v = vel[i].xyz;
    let a = force[i].xyz * im + P.gravity.xyz;
    let dt = P.dt;
    if (SEMI_IMPLICIT) {
        v = v + a * dt;
        x = x + v * dt;
    } else {
        x = x + v * dt;
        v = v + a * dt;
    }
    if (WALLS) {
        for (var k = 0u; k < 3u; k++) {
            var outward = false;
            if (x[k] < P.wall_min[k]) {
                x[k] = P.wall_min[k];
                outward = v[k] < 0.0;
            } else if (x[k] > P.wall_max[k]) {
                x[k] = P.wall_max[k];
                outward = v[k] > 0.0;
            }
            if (outward) {
                v[k] = -v[k] * P.normal_attenuation;
                let a1 = (k + 1u) % 3u;
                let b1 = (k + 2u) % 3u;
                v[a1] = v[a1] * P.tangent_attenuation;
                v[b1] = v[b1] * P.tangent_attenuation;
            }
        }
    }
    pos[i] = vec4<f32>(x, 0.0);
    vel[i] = vec4<f32>(v, 0.0);
}
