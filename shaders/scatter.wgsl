// Pass 4: move each particle's state to its sorted place `starts[key] + slot`. The id
// moves with it, so outputs keep the scene's order. CPU twin: `grid::scatter_order`
// + `backend::cpu`'s permutation (same set per bucket, order within a bucket may
// differ). With a held field (lines ending `// held`) the held forces move too,
// `HELD_GROUPS` `vec4`s a particle (`kernels/fields.rs`). Owned by `src/backend/gpu/kernels/scatter.rs`; preceded by the generated constants
// and `common.wgsl`.

@group(0) @binding(0) var<uniform> P: SimParams;
@group(0) @binding(1) var<storage, read> keys: array<u32>;
@group(0) @binding(2) var<storage, read> slots: array<u32>;
@group(0) @binding(3) var<storage, read> starts: array<u32>;
@group(0) @binding(4) var<storage, read> pos_in: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> vel_in: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read> ent_in: array<u32>;
@group(0) @binding(7) var<storage, read> id_in: array<u32>;
@group(0) @binding(8) var<storage, read_write> pos_out: array<vec4<f32>>;
@group(0) @binding(9) var<storage, read_write> vel_out: array<vec4<f32>>;
@group(0) @binding(10) var<storage, read_write> ent_out: array<u32>;
@group(0) @binding(11) var<storage, read_write> id_out: array<u32>;
@group(0) @binding(12) var<storage, read> held_in: array<vec4<f32>>; // held
@group(0) @binding(13) var<storage, read_write> held_out: array<vec4<f32>>; // held

override HELD_GROUPS: u32 = 1u; // held

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wid, nwg, lid);
    if (i >= P.n) {
        return;
    }
    let dst = starts[keys[i]] + slots[i];
    pos_out[dst] = pos_in[i];
    vel_out[dst] = vel_in[i];
    ent_out[dst] = ent_in[i];
    id_out[dst] = id_in[i];
    for (var g = 0u; g < HELD_GROUPS; g++) { // held
        held_out[dst * HELD_GROUPS + g] = held_in[i * HELD_GROUPS + g]; // held
    } // held
}
