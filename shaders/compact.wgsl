// Compaction of the particle state (issue 26: a sink or a lifespan removed some),
// survivors in their order. `keep` flags each of the `C.len` elements (1: a live
// particle, `i < P.n`, whose index is not in the sorted list `drops`, binary search)
// into `flags` and `scan`; the Rust side then scans `scan` with
// `shaders/prefix_sum.wgsl` (exclusive) and `scatter` moves each kept particle `i` to
// `scan[i]` of the `_out` set. CPU twin: `compact::keep_flags` and `compact::compact`
// (`src/backend/gpu/kernels/compact.rs`, which owns this file); preceded by the
// generated constants, `common.wgsl` and `sorted_search.wgsl`.

@group(0) @binding(0) var<uniform> P: SimParams;
@group(0) @binding(1) var<uniform> C: PourParams;
@group(0) @binding(2) var<storage, read> drops: array<u32>;
@group(0) @binding(3) var<storage, read_write> flags: array<u32>;
@group(0) @binding(4) var<storage, read_write> scan: array<u32>;
@group(0) @binding(5) var<storage, read> pos_in: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read> vel_in: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read> ent_in: array<u32>;
@group(0) @binding(8) var<storage, read> id_in: array<u32>;
@group(0) @binding(9) var<storage, read_write> pos_out: array<vec4<f32>>;
@group(0) @binding(10) var<storage, read_write> vel_out: array<vec4<f32>>;
@group(0) @binding(11) var<storage, read_write> ent_out: array<u32>;
@group(0) @binding(12) var<storage, read_write> id_out: array<u32>;
// With a held field: the held forces, `HELD_GROUPS` `vec4`s a particle
// (`kernels/fields.rs`), moved with the rest.
@group(0) @binding(13) var<storage, read> held_in: array<vec4<f32>>; // held
@group(0) @binding(14) var<storage, read_write> held_out: array<vec4<f32>>; // held

override HELD_GROUPS: u32 = 1u; // held

// Entry `k` of `drops` (for `in_sorted`, the shared piece `sorted_search.wgsl`).
fn sorted_at(k: u32) -> u32 {
    return drops[k];
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn keep(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wid, nwg, lid);
    if (i >= C.len) {
        return;
    }
    var k = 0u;
    if (i < P.n && !in_sorted(i, C.list)) {
        k = 1u;
    }
    flags[i] = k;
    scan[i] = k;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn scatter(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
           @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wid, nwg, lid);
    if (i >= P.n || flags[i] == 0u) {
        return;
    }
    let d = scan[i];
    pos_out[d] = pos_in[i];
    vel_out[d] = vel_in[i];
    ent_out[d] = ent_in[i];
    id_out[d] = id_in[i];
    for (var g = 0u; g < HELD_GROUPS; g++) { // held
        held_out[d * HELD_GROUPS + g] = held_in[i * HELD_GROUPS + g]; // held
    } // held
}
