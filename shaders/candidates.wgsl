// The particles a pouring substep's CPU must look at (issue 26): `flag` marks each of
// the `C.len` elements (live: `i < P.n`) whose id is in the sorted list `dying` (this
// substep's lifespan deaths, binary search: `sorted_search.wgsl`) or whose position is in one of the
// `C.regions` regions (a sink's box or half-space with a rounding margin, only for
// entities a sink acts on; an emitter's room box, for every particle) into `flags`
// and `scan`; the Rust side scans `scan` (`shaders/prefix_sum.wgsl`, exclusive) and
// `gather` writes each marked particle's record to `records[scan[i]]`, their number
// to `count[0]`. CPU twin: `candidates::is_candidate`
// (`src/backend/gpu/kernels/candidates.rs`, which owns this file); preceded by the
// generated constants, `common.wgsl` and `sorted_search.wgsl`.

// Rust: `layout::PourRegion`. Box (`kind` 0): `a.xyz` lower, `b.xyz` upper corner,
// boundary included. Half-space (`kind` 1): `a.xyz` the normal, `a.w` its dot with the
// plane's point, `b.x` the rounding margin's scale. `sinks` 1: only entities with a
// sink.
struct PourRegion {
    a: vec4<f32>,
    b: vec4<f32>,
    kind: u32,
    sinks: u32,
    _pad0: u32,
    _pad1: u32,
}

// Rust: `layout::PourCandidate`.
struct PourCandidate {
    pos: vec4<f32>,
    index: u32,
    ent: u32,
    id: u32,
    _pad0: u32,
}

@group(0) @binding(0) var<uniform> P: SimParams;
@group(0) @binding(1) var<uniform> C: PourParams;
@group(0) @binding(2) var<storage, read> pos: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> ent: array<u32>;
@group(0) @binding(4) var<storage, read> id: array<u32>;
@group(0) @binding(5) var<storage, read> dying: array<u32>;
@group(0) @binding(6) var<storage, read> regions: array<PourRegion>;
@group(0) @binding(7) var<storage, read> has_sink: array<u32>;
@group(0) @binding(8) var<storage, read_write> flags: array<u32>;
@group(0) @binding(9) var<storage, read_write> scan: array<u32>;
@group(0) @binding(10) var<storage, read_write> records: array<PourCandidate>;
@group(0) @binding(11) var<storage, read_write> count: array<u32>;

// Entry `k` of `dying` (for `in_sorted`, the shared piece `sorted_search.wgsl`).
fn sorted_at(k: u32) -> u32 {
    return dying[k];
}

fn is_candidate(i: u32) -> bool {
    if (in_sorted(id[i], C.list)) {
        return true;
    }
    let p = pos[i].xyz;
    let sink = has_sink[ent[i]] != 0u;
    for (var r = 0u; r < C.regions; r++) {
        let g = regions[r];
        if (g.sinks == 1u && !sink) {
            continue;
        }
        if (g.kind == 0u) {
            if (all(p >= g.a.xyz) && all(p <= g.b.xyz)) {
                return true;
            }
        } else {
            let s = dot(p, g.a.xyz) - g.a.w;
            let m = 1e-5 * (dot(abs(p), abs(g.a.xyz)) + g.b.x) + 1e-30;
            if (s < m) {
                return true;
            }
        }
    }
    return false;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn flag(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wid, nwg, lid);
    if (i >= C.len) {
        return;
    }
    var k = 0u;
    if (i < P.n && is_candidate(i)) {
        k = 1u;
    }
    flags[i] = k;
    scan[i] = k;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn gather(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wid, nwg, lid);
    if (i >= P.n) {
        return;
    }
    if (flags[i] == 1u) {
        records[scan[i]] = PourCandidate(pos[i], i, ent[i], id[i], 0u);
    }
    if (i == P.n - 1u) {
        count[0] = scan[i] + flags[i];
    }
}
