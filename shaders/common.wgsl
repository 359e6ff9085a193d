// The shared prelude, not a kernel: `src/backend/gpu/kernel.rs` prepends it to every
// particle kernel (all but `prefix_sum.wgsl`), after the generated constants
// (`WORKGROUP_SIZE` from `layout::WORKGROUP_SIZE`). It declares, once, the structs more
// than one kernel reads and the hashed grid: `SimParams` and `ListParams` mirror
// `src/backend/gpu/layout.rs`, `TableRef` and `PairRule` mirror `src/model/forces.rs`
// (all checked against naga's layout by `tests/integration/gpu_layout.rs`); `cell_of` and
// `bucket_of_cell` mirror `src/model/grid.rs` (`GridParams::cell_of`,
// `GridParams::bucket_of_cell`).

struct SimParams {
    n: u32,
    entity_count: u32,
    bucket_count: u32,
    mask_x: u32,
    mask_y: u32,
    mask_z: u32,
    shift_y: u32,
    shift_z: u32,
    cell_size: f32,
    inv_cell: f32,
    dt: f32,
    max_cutoff2: f32,
    gravity: vec4<f32>,
    wall_min: vec4<f32>,
    wall_max: vec4<f32>,
    normal_attenuation: f32,
    tangent_attenuation: f32,
    _pad0: u32,
    _pad1: u32,
}

// A force function's sampled table in `tables` (`forces.wgsl`).
struct TableRef {
    offset: u32,
    len: u32,
    inv_dr: f32,
    cutoff: f32,
}

// The rule of an entity pair (`rules[a * entity_count + b]`: `forces.wgsl`,
// `neighbours.wgsl`); `function` is NO_FUNCTION where the pair has none.
struct PairRule {
    function: u32,
    viscosity: f32,
    damping: f32,
    cutoff2: f32,
    table: TableRef,
}

// The Verlet list's settings (`neighbours.wgsl`, `forces.wgsl`).
struct ListParams {
    n: u32,
    slots: u32,
    rebuild2: f32,
    radius2: f32,
}

const NO_FUNCTION: u32 = 0xFFFFFFFFu;

const MAX_CELL_COORD: f32 = 1048576.0;

fn cell_axis(x: f32, inv_cell: f32) -> i32 {
    let v = floor(x * inv_cell);
    if (v != v) {
        return 0; // NaN lands in cell 0
    }
    return i32(clamp(v, -MAX_CELL_COORD, MAX_CELL_COORD));
}

fn cell_of(p: vec3<f32>, inv_cell: f32) -> vec3<i32> {
    return vec3<i32>(cell_axis(p.x, inv_cell), cell_axis(p.y, inv_cell), cell_axis(p.z, inv_cell));
}

// The periodic hash of `GridParams::bucket_of_cell`: a power-of-two grid of buckets
// tiled over space (every kernel that includes this file declares the uniform `P`).
fn bucket_of_cell(c: vec3<i32>) -> u32 {
    return (bitcast<u32>(c.x) & P.mask_x) | ((bitcast<u32>(c.y) & P.mask_y) << P.shift_y)
        | ((bitcast<u32>(c.z) & P.mask_z) << P.shift_z);
}

// A pouring substep's device passes (`shaders/compact.wgsl`, `shaders/candidates.wgsl`):
// `len` elements of flags and scan, `list` entries of the sorted list searched,
// `regions` candidate regions. Rust: `layout::PourParams`.
struct PourParams {
    len: u32,
    list: u32,
    regions: u32,
    _pad0: u32,
}

// The linear index of a thread of a (possibly 2-D) dispatch of WORKGROUP_SIZE-thread
// groups.
fn linear_index(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) -> u32 {
    return (wid.y * nwg.x + wid.x) * WORKGROUP_SIZE + lid;
}
