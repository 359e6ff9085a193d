//! What a divergent load costs on the device: the force kernel's access pattern (26
//! list slots per particle, slot-major, a lattice's neighbour offsets) over 100,000
//! particles, one kernel per way of loading, each the best of 10 dispatches (in turns,
//! below). Storage buffers (what the solver uses), a sampled texture for the positions
//! and the list (`textureLoad`), a uniform buffer for a 4096-sample table.
//!
//! Last, the floor under any per-particle list kernel: the listed kernel's pair
//! arithmetic (`forces.wgsl`'s `pair_force_flat`: distance, `sqrt`, `1/r`, the table's
//! index and interpolation, viscosity, damping, the branch-free selects) over the same
//! 26 candidates a particle, with each neighbour's position and velocity made from the
//! particle's own (a lattice offset: nothing loaded), once with the two table samples
//! from a uniform buffer and once with none (a formula in their place, no load at all).
//!
//! `cargo bench --bench gpu_loads` (prints a table; no criterion). The kernels run in
//! turns, ten rounds, and each reports its best dispatch, so that a noisy machine's
//! slow phases fall on all of them. On lavapipe (Mesa 22.3) every storage-buffer load
//! of a non-uniform address is a loop over the SIMD lanes, so the force pass costs
//! about its loads: see the README's "Where issue 13 stands". Without an adapter it
//! says so and does nothing.

use softsub::backend::gpu::context::GpuContext;
use std::time::Instant;
use wgpu::util::DeviceExt;

/// Texture rows are this many texels wide (within every device's 2D limit).
const WIDTH: u32 = 8192;
/// Particles.
const N: u32 = 100_000;
/// List slots per particle (the 100 k lattice's candidates within cut-off + skin).
const SLOTS: u32 = 26;
/// Samples in the table.
const TABLE: usize = 4096;
/// Neighbour offsets of a 49 × ~50 × 49 lattice in index space (x ±1, y ±50, z ±2500).
const OFFSETS: [i64; 26] = [
    1, -1, 50, -50, 2500, -2500, 51, 49, -49, -51, 2501, 2499, -2499, -2501, 2550, 2450, -2450,
    -2550, 2551, 2549, 2451, 2449, -2449, -2451, -2549, -2551,
];

const DECLARATIONS: &str = r#"
@group(0) @binding(0) var<storage, read> list: array<u32>;
@group(0) @binding(1) var<storage, read> pos: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> outp: array<vec4<f32>>;
@group(0) @binding(3) var ptex: texture_2d<f32>;
@group(0) @binding(4) var ltex: texture_2d<u32>;
@group(0) @binding(5) var<storage, read> tabs: array<f32>;
@group(0) @binding(6) var<uniform> tabu: array<vec4<f32>, 1024>;
fn at(j: u32) -> vec2<i32> { return vec2<i32>(i32(j % W), i32(j / W)); }
"#;

/// (what, loop body, the bindings it reads besides `outp`).
const KERNELS: [(&str, &str, &[u32]); 10] = [
    (
        "storage list only",
        "let j = list[s * N + i]; sum += vec4<f32>(f32(j));",
        &[0],
    ),
    (
        "storage list + storage position",
        "let j = list[s * N + i]; sum += pos[j];",
        &[0, 1],
    ),
    (
        "storage list + texture position",
        "let j = list[s * N + i]; sum += textureLoad(ptex, at(j), 0);",
        &[0, 3],
    ),
    (
        "texture list + texture position",
        "let j = textureLoad(ltex, at(s * N + i), 0).x; sum += textureLoad(ptex, at(j), 0);",
        &[3, 4],
    ),
    (
        "storage list + 2 storage (position, velocity)",
        "let j = list[s * N + i]; sum += pos[j] + pos[j + 7u];",
        &[0, 1],
    ),
    (
        "texture list + 2 texture (position, velocity)",
        "let j = textureLoad(ltex, at(s * N + i), 0).x; sum += textureLoad(ptex, at(j), 0) + textureLoad(ptex, at(j + 7u), 0);",
        &[3, 4],
    ),
    (
        "texture list + texture position + 2 storage table samples",
        "let j = textureLoad(ltex, at(s * N + i), 0).x; let p = textureLoad(ptex, at(j), 0); let t = u32(p.x * 3000.0); sum += p + vec4<f32>(tabs[t] + tabs[t + 1u]);",
        &[3, 4, 5],
    ),
    (
        "texture list + texture position + 2 uniform table samples",
        "let j = textureLoad(ltex, at(s * N + i), 0).x; let p = textureLoad(ptex, at(j), 0); let t = u32(p.x * 3000.0); sum += p + vec4<f32>(tabu[t / 4u][t % 4u] + tabu[(t + 1u) / 4u][(t + 1u) % 4u]);",
        &[3, 4, 6],
    ),
    (
        "pair arithmetic, 2 uniform table samples, nothing else loaded",
        "sum += pair(p, v, s, true);",
        &[6],
    ),
    (
        "pair arithmetic alone (no load at all)",
        "sum += pair(p, v, s, false);",
        &[6],
    ),
];

/// The listed kernel's pair code (`pair_force_flat` for one entity with viscosity and
/// damping, the lattice's cut-off 1.6, a 1024-sample table), for a neighbour at the
/// `s`-th lattice offset (scaled per particle) of `p`: nothing is loaded but, with
/// `table`, the two samples from the uniform buffer.
const PAIR: &str = r#"
const CUTOFF: f32 = 1.6;
const LEN: u32 = 1024u;
fn pair(p: vec4<f32>, v: vec4<f32>, s: u32, table: bool) -> vec4<f32> {
    // The 26 cells around a lattice site, made from `s` (a constant array indexed by a
    // variable would be copied to each lane's memory).
    let t = s + select(0u, 1u, s >= 13u);
    let o = vec3<f32>(f32(t % 3u) - 1.0, f32(t / 3u % 3u) - 1.0, f32(t / 9u) - 1.0) * p.w;
    let d = (p.xyz + o) - p.xyz;
    let r2 = dot(d, d);
    let in_range = r2 < CUTOFF * CUTOFF;
    let r = sqrt(r2);
    let n = d * select(0.0, 1.0 / r, r > 0.0);
    let x = r * (f32(LEN - 1u) / CUTOFF);
    let k = min(u32(min(x, f32(LEN))), LEN - 2u);
    let frac = x - f32(k);
    var a = 0.0;
    var b = 0.0;
    if (in_range) {
        if (table) {
            a = tabu[k / 4u][k % 4u];
            b = tabu[(k + 1u) / 4u][(k + 1u) % 4u];
        } else {
            a = frac * 0.5;
            b = frac - 0.25;
        }
    }
    let f = select(0.0, a + (b - a) * frac, r < CUTOFF);
    let dv = (v.xyz + 0.1 * o) - v.xyz;
    let out = -f * n + 0.5 * dv + (0.25 * dot(dv, n)) * n;
    let keep = in_range && r2 > 0.0;
    return vec4<f32>(select(vec3<f32>(0.0), out, keep), select(0.0, 1.0, in_range && !(r2 > 0.0)));
}
"#;

fn texture(
    ctx: &GpuContext,
    format: wgpu::TextureFormat,
    rows: u32,
    texel: u32,
    data: &[u8],
) -> wgpu::Texture {
    let size = wgpu::Extent3d {
        width: WIDTH,
        height: rows,
        depth_or_array_layers: 1,
    };
    let t = ctx.device.create_texture(&wgpu::TextureDescriptor {
        label: Some("gpu_loads texture"),
        size,
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    ctx.queue.write_texture(
        wgpu::TexelCopyTextureInfo {
            texture: &t,
            mip_level: 0,
            origin: wgpu::Origin3d::ZERO,
            aspect: wgpu::TextureAspect::All,
        },
        data,
        wgpu::TexelCopyBufferLayout {
            offset: 0,
            bytes_per_row: Some(WIDTH * texel),
            rows_per_image: Some(rows),
        },
        size,
    );
    t
}

fn main() {
    let Ok(ctx) = GpuContext::new(false) else {
        eprintln!("gpu_loads: no GPU adapter, skipped");
        return;
    };
    let dev = &ctx.device;
    let mut list = vec![0u32; (SLOTS * N) as usize];
    for s in 0..SLOTS as usize {
        for i in 0..N as usize {
            list[s * N as usize + i] = (i as i64 + OFFSETS[s]).rem_euclid(N as i64) as u32;
        }
    }
    let pos_rows = N.div_ceil(WIDTH);
    let pos: Vec<f32> = (0..(WIDTH * pos_rows * 4) as usize)
        .map(|k| (k % 97) as f32 * 0.01)
        .collect();
    let table: Vec<f32> = (0..TABLE).map(|k| k as f32 * 0.001).collect();
    let usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
    let init = |name: &str, bytes: &[u8], usage: wgpu::BufferUsages| {
        dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(name),
            contents: bytes,
            usage,
        })
    };
    let list_b = init("list", bytemuck::cast_slice(&list), usage);
    let pos_b = init("pos", bytemuck::cast_slice(&pos), usage);
    let tab_b = init(
        "table",
        bytemuck::cast_slice(&table),
        usage | wgpu::BufferUsages::UNIFORM,
    );
    let out_b = dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some("out"),
        size: N as u64 * 16,
        usage,
        mapped_at_creation: false,
    });
    let ptex = texture(
        &ctx,
        wgpu::TextureFormat::Rgba32Float,
        pos_rows,
        16,
        bytemuck::cast_slice(&pos),
    );
    let list_rows = (SLOTS * N).div_ceil(WIDTH);
    let mut padded = list.clone();
    padded.resize((WIDTH * list_rows) as usize, 0);
    let ltex = texture(
        &ctx,
        wgpu::TextureFormat::R32Uint,
        list_rows,
        4,
        bytemuck::cast_slice(&padded),
    );
    let (pview, lview) = (
        ptex.create_view(&Default::default()),
        ltex.create_view(&Default::default()),
    );
    println!(
        "gpu_loads on {}: {N} particles × {SLOTS} slots, best of 10 dispatches in turns",
        ctx.info.name
    );
    let mut runs = Vec::new();
    for (what, body, reads) in KERNELS {
        let src = format!(
            "const N: u32 = {N}u; const K: u32 = {SLOTS}u; const W: u32 = {WIDTH}u;\n{DECLARATIONS}{PAIR}
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) g: vec3<u32>) {{
    let i = g.x;
    if (i >= N) {{ return; }}
    var sum = vec4<f32>(0.0);
    let p = vec4<f32>(f32(i % 50u), f32(i / 50u % 50u), f32(i / 2500u), 1.0 + 0.01 * f32(i % 7u));
    let v = vec4<f32>(0.01 * f32(i % 13u), 0.0, 0.0, 0.0);
    for (var s = 0u; s < K; s++) {{ {body} }}
    outp[i] = sum;
}}"
        );
        let module = dev.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(what),
            source: wgpu::ShaderSource::Wgsl(src.into()),
        });
        let pipeline = dev.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(what),
            layout: None,
            module: &module,
            entry_point: Some("main"),
            compilation_options: Default::default(),
            cache: None,
        });
        let resource = |b: u32| match b {
            0 => list_b.as_entire_binding(),
            1 => pos_b.as_entire_binding(),
            3 => wgpu::BindingResource::TextureView(&pview),
            4 => wgpu::BindingResource::TextureView(&lview),
            _ => tab_b.as_entire_binding(),
        };
        let mut entries = vec![wgpu::BindGroupEntry {
            binding: 2,
            resource: out_b.as_entire_binding(),
        }];
        entries.extend(reads.iter().map(|&b| wgpu::BindGroupEntry {
            binding: b,
            resource: resource(b),
        }));
        let bg = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(what),
            layout: &pipeline.get_bind_group_layout(0),
            entries: &entries,
        });
        runs.push((what, pipeline, bg));
    }
    let mut best = vec![f64::MAX; runs.len()];
    for _ in 0..10 {
        for ((what, pipeline, bg), best) in runs.iter().zip(&mut best) {
            let t = Instant::now();
            let mut enc = dev.create_command_encoder(&Default::default());
            {
                let mut cp = enc.begin_compute_pass(&Default::default());
                cp.set_pipeline(pipeline);
                cp.set_bind_group(0, bg, &[]);
                cp.dispatch_workgroups(N.div_ceil(64), 1, 1);
            }
            ctx.queue.submit([enc.finish()]);
            if let Err(e) = ctx.wait() {
                eprintln!("gpu_loads: {what}: {e}");
                return;
            }
            *best = best.min(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    for ((what, _, _), best) in runs.iter().zip(&best) {
        println!("  {what:62} {best:7.2} ms");
    }
}
