// The GPU Verlet neighbour list: candidates within the cut-off plus a skin, built from
// a counting sort and reused across substeps while no particle has moved more than
// half the skin; the device decides each rebuild (no read-back). CPU twin:
// `src/backend/verlet.rs` (`NeighbourList::build`, `max_displacement2`). Owned by
// `src/backend/gpu/kernels/neighbours.rs`; preceded by the generated constants and
// `common.wgsl`. Here `P` is the LIST grid's parameters (cells of cut-off + skin);
// `pos`/`vel`/`ent`/`id` are the current state (set 0), `ref_*` the state at the last
// build in the same order (set 1: the sort's output, which nothing else writes).
//
// Entry points, in the order a substep runs them:
// - `check`: any particle moved more than the rebuild distance (or NaN) → `flags[0]`;
// - `decide` (one thread): the rebuild's indirect dispatches get their sizes
//   (`args_full`) or zero, and the flag is cleared;
// - (indirect, on a rebuild) `clear` the list grid's bucket counts, its counting sort
//   (`hash.wgsl`, `prefix_sum.wgsl`, `scatter.wgsl`) of set 0 into set 1, `settle`
//   (each bucket in id order), `copy_back` into set 0, `build` (the list: slot `s` of
//   particle `i` at `list[s * n + i]`, so the lanes of a warp read consecutive words).
//   The state is in the list grid's order while the list lives, so a cell's candidates
//   are consecutive places.
// `flags`: [0] rebuild wanted, [1] rebuilds so far, [2] particles whose candidates
// overflowed the list's slots at the last build (the force pass walks their cells).
// `PairRule` (the build's per-pair cut-off), `ListParams` and `NO_FUNCTION` are the
// prelude's (`common.wgsl`).


// More than one entity: look each pair's rule up (one entity: the one rule is in
// force, the forces exist).
override MULTI: bool = true;

@group(0) @binding(0) var<uniform> P: SimParams;
@group(0) @binding(1) var<uniform> Q: ListParams;
@group(0) @binding(2) var<storage, read_write> pos: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> vel: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> ent: array<u32>;
@group(0) @binding(5) var<storage, read_write> id: array<u32>;
@group(0) @binding(6) var<storage, read_write> ref_pos: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read_write> ref_vel: array<vec4<f32>>;
@group(0) @binding(8) var<storage, read_write> ref_ent: array<u32>;
@group(0) @binding(9) var<storage, read_write> ref_id: array<u32>;
@group(0) @binding(10) var<storage, read> list_starts: array<u32>;
@group(0) @binding(11) var<storage, read_write> list: array<u32>;
@group(0) @binding(12) var<storage, read_write> list_count: array<u32>;
@group(0) @binding(13) var<storage, read> rules: array<PairRule>;
@group(0) @binding(14) var<storage, read_write> flags: array<atomic<u32>>;
@group(0) @binding(15) var<storage, read_write> args: array<u32>;
@group(0) @binding(16) var<storage, read> args_full: array<u32>;
@group(0) @binding(17) var<storage, read_write> counts: array<u32>;
// With a held field: the held forces of set 0 and set 1, `HELD_GROUPS` `vec4`s a
// particle (`kernels/fields.rs`), moved with the rest by `settle` and `copy_back`.
@group(0) @binding(18) var<storage, read_write> held: array<vec4<f32>>; // held
@group(0) @binding(19) var<storage, read_write> ref_held: array<vec4<f32>>; // held

override HELD_GROUPS: u32 = 1u; // held

@compute @workgroup_size(WORKGROUP_SIZE)
fn check(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
         @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wid, nwg, lid);
    if (i >= Q.n) {
        return;
    }
    let d = pos[i].xyz - ref_pos[i].xyz;
    // `!(a <= b)` is also true for NaN: a diverged state always rebuilds.
    if (!(dot(d, d) <= Q.rebuild2)) {
        atomicStore(&flags[0], 1u);
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn decide(@builtin(local_invocation_index) lid: u32) {
    if (lid != 0u) {
        return;
    }
    let rebuild = atomicLoad(&flags[0]) != 0u;
    let len = arrayLength(&args_full);
    for (var k = 0u; k < len; k++) {
        args[k] = select(0u, args_full[k], rebuild);
    }
    if (rebuild) {
        atomicAdd(&flags[1], 1u);
        atomicStore(&flags[2], 0u);
    }
    atomicStore(&flags[0], 0u);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn clear(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
         @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wid, nwg, lid);
    if (i < arrayLength(&counts)) {
        counts[i] = 0u;
    }
}

// One thread per list-grid bucket, after the scatter: the bucket's particles in set 1
// put in id order (an insertion sort; a bucket holds a few), so that the state's
// order after a rebuild, and with it every sum's rounding, is the same on every run
// (the scatter's order within a bucket follows its atomics).
@compute @workgroup_size(WORKGROUP_SIZE)
fn settle(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
    let b = linear_index(wid, nwg, lid);
    if (b >= P.bucket_count) {
        return;
    }
    let s = list_starts[b];
    let e = list_starts[b + 1u];
    for (var k = s + 1u; k < e; k++) {
        let key = ref_id[k];
        if (ref_id[k - 1u] < key) {
            continue;
        }
        let p = ref_pos[k];
        let v = ref_vel[k];
        let en = ref_ent[k];
        var m = k;
        while (m > s && ref_id[m - 1u] > key) {
            ref_pos[m] = ref_pos[m - 1u];
            ref_vel[m] = ref_vel[m - 1u];
            ref_ent[m] = ref_ent[m - 1u];
            ref_id[m] = ref_id[m - 1u];
            m -= 1u;
        }
        ref_pos[m] = p;
        ref_vel[m] = v;
        ref_ent[m] = en;
        ref_id[m] = key;
        // The held forces: `[m, k]` rotated one place up, as the loop above moved the
        // rest, and in its form. (A search for `m` first, then `for` loops shifting,
        // left the order wrong on lavapipe, differently from run to run:
        // `gpu_neighbours::listed_forces_match_the_cpu_also_when_the_list_overflows`,
        // 3001 particles in one bucket, failed with it and passes with this.)
        for (var g = 0u; g < HELD_GROUPS; g++) { // held
            let h = ref_held[k * HELD_GROUPS + g]; // held
            var j = k; // held
            while (j > m) { // held
                ref_held[j * HELD_GROUPS + g] = ref_held[(j - 1u) * HELD_GROUPS + g]; // held
                j -= 1u; // held
            } // held
            ref_held[m * HELD_GROUPS + g] = h; // held
        } // held
    }
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn copy_back(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wid, nwg, lid);
    if (i >= Q.n) {
        return;
    }
    pos[i] = ref_pos[i];
    vel[i] = ref_vel[i];
    ent[i] = ref_ent[i];
    id[i] = ref_id[i];
    for (var g = 0u; g < HELD_GROUPS; g++) { // held
        held[i * HELD_GROUPS + g] = ref_held[i * HELD_GROUPS + g]; // held
    } // held
}

// Particle `i`'s candidates: every `j != i` within `radius` (cut-off + skin) of it at
// the build (places of the list-grid-sorted state), for which a rule is in force, over
// the 27 list-grid cells around it (as 9 rows of 3 consecutive buckets, or 3 single
// buckets where a row wraps the period, as in `forces.wgsl`). The first `slots` are
// stored; `list_count` is the full count.
@compute @workgroup_size(WORKGROUP_SIZE)
fn build(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
         @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wid, nwg, lid);
    if (i >= Q.n) {
        return;
    }
    let p = ref_pos[i].xyz;
    let row_of_rules = ref_ent[i] * P.entity_count;
    let c = cell_of(p, P.inv_cell);
    let x0 = c.x - 1;
    let wraps = (bitcast<u32>(x0) & P.mask_x) + 2u > P.mask_x;
    let n = Q.n;
    let cap = Q.slots;
    let radius2 = Q.radius2;
    var count = 0u;
    for (var oz = -1; oz <= 1; oz++) {
        for (var oy = -1; oy <= 1; oy++) {
            let b0 = bucket_of_cell(vec3<i32>(x0, c.y + oy, c.z + oz));
            var segments = 1;
            if (wraps) {
                segments = 3;
            }
            for (var sgm = 0; sgm < segments; sgm++) {
                var s: u32;
                var e: u32;
                if (wraps) {
                    let b = bucket_of_cell(vec3<i32>(x0 + sgm, c.y + oy, c.z + oz));
                    s = list_starts[b];
                    e = list_starts[b + 1u];
                } else {
                    s = list_starts[b0];
                    e = list_starts[b0 + 3u];
                }
                // 32 candidates at a time: the tests branch-free into a mask, then one
                // store per hit (a software GPU runs a store's lanes one by one, so
                // the stores follow the hits, not the candidates).
                for (var j0 = s; j0 < e; j0 += 32u) {
                    let m = min(e - j0, 32u);
                    var hits = 0u;
                    for (var k = 0u; k < m; k++) {
                        let j = j0 + k;
                        let d = ref_pos[j].xyz - p;
                        var keep = j != i && dot(d, d) < radius2;
                        if (MULTI) {
                            keep = keep && rules[row_of_rules + ref_ent[j]].function != NO_FUNCTION;
                        }
                        hits |= select(0u, 1u << k, keep);
                    }
                    while (hits != 0u) {
                        if (count < cap) {
                            list[count * n + i] = j0 + firstTrailingBit(hits);
                        }
                        count += 1u;
                        hits &= hits - 1u;
                    }
                }
            }
        }
    }
    list_count[i] = count;
    if (count > cap) {
        atomicAdd(&flags[2], 1u);
    }
}
