// Pass 5: the force on each sorted particle, gathered over the 27 cells around it.
// CPU twin: the gather mode of `src/backend/cpu.rs` (`ForceCtx::for_each` +
// `pair_force`): per neighbour the distance test against the largest cut-off first
// (which also rejects a far particle sharing a bucket through the periodic hash: no
// cell test), then the pair's rule (no function, or beyond its own cut-off: skipped),
// then the force. Owned by `src/backend/gpu/forces.rs`; preceded by the generated
// constants and `common.wgsl`. Specialised by override constants: MULTI (more than
// one entity: look rules up), VISC (a viscosity term), DAMP (a damping term).
// `TableRef` and `PairRule` mirror `src/model/forces.rs` (`tests/integration/gpu_layout.rs`).
//
// Two entry points share the pair evaluation (`pair_force`): `main` walks the 27 cells
// of the world grid (`starts`: the kernel twin of the CPU's per-substep search, run by the
// conformance tests; the solver runs `listed`),
// `listed` reads particle `i`'s candidates from the Verlet list of
// `shaders/neighbours.wgsl` (`list[s * n + i]`, `list_count[i]` of them): every lane of
// a uniform block runs the same trip count and a warp's loads are consecutive words.
// A particle whose candidates overflowed the list's slots walks the 27 cells of the
// LIST grid (`L`, `list_starts`: the state is in its order while the list lives)
// around its position at the build (`ref_pos`) instead: no pair is ever dropped.
// `main` binds placeholders for the list.

struct TableRef {
    offset: u32,
    len: u32,
    inv_dr: f32,
    cutoff: f32,
}

struct PairRule {
    function: u32,
    viscosity: f32,
    damping: f32,
    cutoff2: f32,
    table: TableRef,
}

struct ListParams {
    n: u32,
    slots: u32,
    rebuild2: f32,
    radius2: f32,
}

override MULTI: bool = true;
override VISC: bool = true;
override DAMP: bool = true;

const NO_FUNCTION: u32 = 0xFFFFFFFFu;
const TAU: f32 = 6.28318530717958647692;

@group(0) @binding(0) var<uniform> P: SimParams;
@group(0) @binding(1) var<storage, read> pos: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> vel: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> ent: array<u32>;
@group(0) @binding(4) var<storage, read> id: array<u32>;
@group(0) @binding(5) var<storage, read> starts: array<u32>;
@group(0) @binding(6) var<storage, read> rules: array<PairRule>;
@group(0) @binding(7) var<storage, read> tables: array<f32>;
@group(0) @binding(8) var<storage, read_write> force: array<vec4<f32>>;
@group(0) @binding(9) var<uniform> L: SimParams;
@group(0) @binding(10) var<uniform> Q: ListParams;
@group(0) @binding(11) var<storage, read> list: array<u32>;
@group(0) @binding(12) var<storage, read> list_count: array<u32>;
@group(0) @binding(13) var<storage, read> ref_pos: array<vec4<f32>>;
@group(0) @binding(14) var<storage, read> list_starts: array<u32>;

// `forces::table_lookup`.
fn table_lookup(t: TableRef, r: f32) -> f32 {
    if (!(r < t.cutoff)) {
        return 0.0;
    }
    let x = r * t.inv_dr;
    let k = min(u32(x), t.len - 2u);
    let frac = x - f32(k);
    let a = tables[t.offset + k];
    let b = tables[t.offset + k + 1u];
    return a + (b - a) * frac;
}

// `forces::coincident_direction`.
fn coincident_direction(id_i: u32, id_j: u32) -> vec3<f32> {
    let lo = min(id_i, id_j);
    let hi = max(id_i, id_j);
    var h = (lo * 0x9E3779B9u) ^ (hi * 0x85EBCA6Bu);
    h = h ^ (h >> 16u);
    h = h * 0x7FEB352Du;
    h = h ^ (h >> 15u);
    let u = f32(h & 0xFFFFu) / 65535.0;
    let v = f32(h >> 16u) / 65535.0;
    let z = 2.0 * u - 1.0;
    let s = sqrt(max(1.0 - z * z, 0.0));
    let phi = v * TAU;
    let d = vec3<f32>(s * cos(phi), s * sin(phi), z);
    if (id_i < id_j) {
        return d;
    }
    return -d;
}

// What particle `i` (at `p`, velocity `vi`, entity `ei`, id `id_i`) feels from `j`:
// the distance test against the largest cut-off (which also rejects a far particle
// sharing a bucket through the periodic hash), the pair's rule (none, or beyond its
// own cut-off: nothing), then the force. `rule0` is the one rule when !MULTI.
fn pair_force(p: vec3<f32>, vi: vec3<f32>, ei: u32, id_i: u32, rule0: PairRule, j: u32) -> vec3<f32> {
    let q = pos[j].xyz;
    let d = q - p;
    let r2 = dot(d, d);
    if (!(r2 < P.max_cutoff2)) {
        return vec3<f32>(0.0);
    }
    var rule: PairRule;
    if (MULTI) {
        rule = rules[ei * P.entity_count + ent[j]];
    } else {
        rule = rule0;
    }
    if (rule.function == NO_FUNCTION || !(r2 < rule.cutoff2)) {
        return vec3<f32>(0.0);
    }
    let r = sqrt(r2);
    var n: vec3<f32>;
    if (r > 0.0) {
        let inv = 1.0 / r;
        n = d * inv;
    } else {
        n = coincident_direction(id_i, id[j]);
    }
    let f = table_lookup(rule.table, r);
    var out = -f * n;
    if (VISC || DAMP) {
        let dv = vel[j].xyz - vi;
        if (VISC) {
            out = out + rule.viscosity * dv;
        }
        if (DAMP) {
            out = out + (rule.damping * dot(dv, n)) * n;
        }
    }
    return out;
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wid, nwg, lid);
    if (i >= P.n) {
        return;
    }
    let p = pos[i].xyz;
    var vi = vec3<f32>(0.0);
    if (VISC || DAMP) {
        vi = vel[i].xyz;
    }
    var ei = 0u;
    if (MULTI) {
        ei = ent[i];
    }
    let id_i = id[i];
    // One entity: the one rule, read once.
    var rule0: PairRule;
    if (!MULTI) {
        rule0 = rules[0];
    }
    let c = cell_of(p, P.inv_cell);
    var sum = vec3<f32>(0.0);
    // The 27 cells as 9 rows along x. With the periodic hash (every axis at least 4
    // buckets) the 27 buckets are distinct, and a row's three cells are three
    // consecutive buckets unless the row wraps around the period: then one range of
    // particles covers the row (the CPU's `NeighbourRanges`). A particle of a far cell
    // sharing a bucket fails the distance test.
    let x0 = c.x - 1;
    let wraps = (bitcast<u32>(x0) & P.mask_x) + 2u > P.mask_x;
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
                    s = starts[b];
                    e = starts[b + 1u];
                } else {
                    s = starts[b0];
                    e = starts[b0 + 3u];
                }
                for (var j = s; j < e; j++) {
                    if (j == i) {
                        continue;
                    }
                    sum = sum + pair_force(p, vi, ei, id_i, rule0, j);
                }
            }
        }
    }
    force[i] = vec4<f32>(sum, 0.0);
}

// `bucket_of_cell` on the list grid `L`.
fn list_bucket(c: vec3<i32>) -> u32 {
    return (bitcast<u32>(c.x) & L.mask_x) | ((bitcast<u32>(c.y) & L.mask_y) << L.shift_y)
        | ((bitcast<u32>(c.z) & L.mask_z) << L.shift_z);
}

// `pair_force` without a branch, for any pair not coincident: the lanes of a SIMD
// group (a software GPU) or warp run the same instructions for every candidate, and a
// candidate out of range or coincident adds an exact zero (`select`). Returns the
// force in `xyz` and, in `w`, 1 where the pair is coincident and in range (then the
// caller evaluates it with `pair_force`).
fn pair_force_flat(p: vec3<f32>, vi: vec3<f32>, ei: u32, rule0: PairRule, j: u32) -> vec4<f32> {
    let d = pos[j].xyz - p;
    let r2 = dot(d, d);
    let near = r2 < P.max_cutoff2;
    var rule: PairRule;
    if (MULTI) {
        // The rule only for lanes within the largest cut-off (a masked-off lane loads
        // nothing; the others keep a zero rule, out of range below), and only where
        // `j` is of another entity: `rule0` is then `i`'s entity with itself.
        if (near) {
            let ej = ent[j];
            if (ej == ei) {
                rule = rule0;
            } else {
                rule = rules[ei * P.entity_count + ej];
            }
        }
    } else {
        rule = rule0;
    }
    let in_range = near && rule.function != NO_FUNCTION && r2 < rule.cutoff2;
    let r = sqrt(r2);
    let n = d * select(0.0, 1.0 / r, r > 0.0);
    let t = rule.table;
    let x = r * t.inv_dr;
    let k = min(u32(min(x, f32(t.len))), t.len - 2u);
    let frac = x - f32(k);
    // The gathers only for lanes in range (a masked-off lane loads nothing).
    var a = 0.0;
    var b = 0.0;
    var vj = vi;
    if (in_range) {
        a = tables[t.offset + k];
        b = tables[t.offset + k + 1u];
        if (VISC || DAMP) {
            vj = vel[j].xyz;
        }
    }
    let f = select(0.0, a + (b - a) * frac, r < t.cutoff);
    var out = -f * n;
    if (VISC || DAMP) {
        let dv = vj - vi;
        if (VISC) {
            out = out + rule.viscosity * dv;
        }
        if (DAMP) {
            out = out + (rule.damping * dot(dv, n)) * n;
        }
    }
    let keep = in_range && r2 > 0.0;
    return vec4<f32>(select(vec3<f32>(0.0), out, keep), select(0.0, 1.0, in_range && !(r2 > 0.0)));
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn listed(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wid, nwg, lid);
    if (i >= P.n) {
        return;
    }
    let p = pos[i].xyz;
    var vi = vec3<f32>(0.0);
    if (VISC || DAMP) {
        vi = vel[i].xyz;
    }
    var ei = 0u;
    if (MULTI) {
        ei = ent[i];
    }
    let id_i = id[i];
    // One entity: the one rule; several: `i`'s entity with itself (the flat pair code
    // takes it for neighbours of the same entity).
    let rule0 = rules[ei * P.entity_count + ei];
    let n = P.n;
    let count = list_count[i];
    var sum = vec3<f32>(0.0);
    if (count <= Q.slots) {
        var coincident = 0.0;
        for (var s = 0u; s < count; s++) {
            let f = pair_force_flat(p, vi, ei, rule0, list[s * n + i]);
            sum = sum + f.xyz;
            coincident = max(coincident, f.w);
        }
        // Coincident pairs (rare): a second pass over the list, whose trip count is 0
        // unless this particle has one, adds them with their direction.
        let again = select(0u, count, coincident > 0.0);
        for (var s = 0u; s < again; s++) {
            let j = list[s * n + i];
            let d = pos[j].xyz - p;
            if (dot(d, d) == 0.0) {
                sum = sum + pair_force(p, vi, ei, id_i, rule0, j);
            }
        }
    } else {
        // Overflow: every candidate of the 27 list-grid cells around the position at
        // the build (they hold every particle within cut-off + skin of it then).
        // Branch-free as above; a coincident pair (or the particle itself, at
        // distance 0) marks the cell for a second, exact pass.
        let c = cell_of(ref_pos[i].xyz, L.inv_cell);
        for (var oz = -1; oz <= 1; oz++) {
            for (var oy = -1; oy <= 1; oy++) {
                for (var ox = -1; ox <= 1; ox++) {
                    let b = list_bucket(vec3<i32>(c.x + ox, c.y + oy, c.z + oz));
                    let s = list_starts[b];
                    let e = list_starts[b + 1u];
                    var coincident = 0.0;
                    for (var j = s; j < e; j++) {
                        let f = pair_force_flat(p, vi, ei, rule0, j);
                        sum = sum + f.xyz;
                        coincident = max(coincident, select(f.w, 0.0, j == i));
                    }
                    let again = select(s, e, coincident > 0.0);
                    for (var j = s; j < again; j++) {
                        let d = pos[j].xyz - p;
                        if (j != i && dot(d, d) == 0.0) {
                            sum = sum + pair_force(p, vi, ei, id_i, rule0, j);
                        }
                    }
                }
            }
        }
    }
    force[i] = vec4<f32>(sum, 0.0);
}
