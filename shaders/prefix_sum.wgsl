// Pass 3: exclusive prefix sum, multi-level. `scan_blocks` scans each block of
// WG * ITEMS elements in place (each thread scans ITEMS consecutive elements
// serially, then the threads' totals are scanned Hillis-Steele in workgroup memory:
// few barriers per element, which matters on software drivers) and writes the block's
// total to `sums`; the block sums are scanned the same way (recursively, by the Rust
// side), then `add_back` adds each block's scanned sum to its elements. Wrapping u32,
// like `grid::exclusive_prefix_sum`.

struct ScanParams {
    n: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

const WG: u32 = 256u;
// Elements per thread; mirrored by `prefix_sum::ITEMS_PER_THREAD`.
const ITEMS: u32 = 16u;
const BLOCK: u32 = WG * ITEMS;

@group(0) @binding(0) var<uniform> S: ScanParams;
@group(0) @binding(1) var<storage, read_write> data: array<u32>;
@group(0) @binding(2) var<storage, read_write> sums: array<u32>;

var<workgroup> tmp: array<u32, 256>;

@compute @workgroup_size(256)
fn scan_blocks(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let block = wid.y * nwg.x + wid.x;
    let base = block * BLOCK + lid * ITEMS;
    var local: array<u32, 16>;
    var total = 0u;
    for (var k = 0u; k < ITEMS; k++) {
        var v = 0u;
        if (base + k < S.n) {
            v = data[base + k];
        }
        local[k] = total; // exclusive within the thread
        total = total + v;
    }
    tmp[lid] = total;
    workgroupBarrier();
    for (var off = 1u; off < WG; off = off * 2u) {
        var t = 0u;
        if (lid >= off) {
            t = tmp[lid - off];
        }
        workgroupBarrier();
        tmp[lid] = tmp[lid] + t;
        workgroupBarrier();
    }
    let before = tmp[lid] - total;
    for (var k = 0u; k < ITEMS; k++) {
        if (base + k < S.n) {
            data[base + k] = before + local[k];
        }
    }
    // A 2-D dispatch may have a few blocks past the end: they write nothing.
    if (lid == WG - 1u && block * BLOCK < S.n) {
        sums[block] = tmp[lid];
    }
}

@compute @workgroup_size(256)
fn add_back(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
            @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG + lid;
    if (i < S.n) {
        data[i] = data[i] + sums[i / BLOCK];
    }
}
