// Pass 1+2: the bucket of each particle and the particle count per bucket. The
// atomicAdd's return value is the particle's slot within its bucket (for the scatter).
// CPU twins: `grid::compute_keys`, `grid::count_buckets`. Owned by
// `src/backend/gpu/kernels/hash.rs`; preceded by the generated constants and `common.wgsl`.

@group(0) @binding(0) var<uniform> P: SimParams;
@group(0) @binding(1) var<storage, read> pos: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> keys: array<u32>;
@group(0) @binding(3) var<storage, read_write> slots: array<u32>;
@group(0) @binding(4) var<storage, read_write> counts: array<atomic<u32>>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wid, nwg, lid);
    if (i >= P.n) {
        return;
    }
    let k = bucket_of_cell(cell_of(pos[i].xyz, P.inv_cell));
    keys[i] = k;
    slots[i] = atomicAdd(&counts[k], 1u);
}
