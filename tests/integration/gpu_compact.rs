//! The pouring substep's device passes against their CPU twins (issue 26 item 4):
//! the compaction (`kernels/compact.rs`: keep flags, the existing scan, scatter) on
//! odd sizes and several keep patterns (none, all, alternating, random, the ends
//! only), exact; the candidates' pass (`kernels/candidates.rs`) flags exactly what its
//! twin flags where rounding cannot tell them apart, never misses a particle the CPU's
//! own f64 rules (`in_sink`, the deaths list, an emitter's room box) take, and gathers
//! the flagged records in order; and, on the CPU alone, the room test of
//! `Emitters::emit` gives the same births from the particles in the emitters' room
//! boxes (`EmitterState::room`, as the candidates' pass rounds them) as from all.
//!
//! The GPU tests need an adapter (lavapipe in CI); with none they skip with a
//! message, except where `CI` is set: then they fail.

use crate::common::{self, Rng};
use bytemuck::cast_slice;
use softsub::backend::gpu::buffers::{BufferPlan, ParticleSet};
use softsub::backend::gpu::context::GpuContext;
use softsub::backend::gpu::kernels::candidates::{
    self, CandidatesBuffers, CandidatesKernel, box_region, is_candidate, sink_region,
};
use softsub::backend::gpu::kernels::compact::{self, CompactBuffers, CompactKernel};
use softsub::backend::gpu::kernels::prefix_sum::{self, Scan};
use softsub::backend::gpu::layout::{PourCandidate, PourParams, PourRegion, SimParams};
use softsub::model::emit::{Birth, Emitters};
use softsub::model::removal::{in_sink, sink_box};
use softsub::scene::desc::{SinkDesc, SinkShape};
use softsub::scene::parse_scene_str;
use std::path::Path;

const SIZES: [usize; 9] = [1, 2, 255, 256, 257, 4_097, 12_289, 65_537, 100_003];

fn gpu() -> Option<GpuContext> {
    common::gpu_or_skip("GPU compaction and candidates test")
}

/// Live particles `n` in buffers of `len` (≥ n): the uniforms of both passes.
fn uniforms(
    ctx: &GpuContext,
    n: usize,
    len: usize,
    list: usize,
    regions: usize,
) -> [wgpu::Buffer; 2] {
    let sim = SimParams {
        n: n as u32,
        ..bytemuck::Zeroable::zeroed()
    };
    let pour = PourParams {
        len: len as u32,
        list: list as u32,
        regions: regions as u32,
        _pad0: 0,
    };
    [
        ctx.uniform("sim", bytemuck::bytes_of(&sim)),
        ctx.uniform("pour", bytemuck::bytes_of(&pour)),
    ]
}

/// A state on the device and its arrays: `(set, pos, vel, ent, id)`.
type State = (
    ParticleSet,
    Vec<[f32; 4]>,
    Vec<[f32; 4]>,
    Vec<u32>,
    Vec<u32>,
);

/// A random state of `n` particles in buffers of `len`: distinct bit patterns per
/// particle, so that a misplaced element shows.
fn state(ctx: &GpuContext, n: usize, len: usize, r: &mut Rng) -> State {
    let pos: Vec<[f32; 4]> = (0..n)
        .map(|i| {
            [
                r.next() as f32 * 10.0 - 5.0,
                r.next() as f32 * 10.0,
                i as f32,
                0.5,
            ]
        })
        .collect();
    let vel: Vec<[f32; 4]> = (0..n)
        .map(|i| [-(i as f32), r.next() as f32, 1.0, 0.0])
        .collect();
    let ent: Vec<u32> = (0..n).map(|i| (i % 3) as u32).collect();
    let id: Vec<u32> = (0..n).map(|i| 7 * i as u32 + 3).collect();
    let set = ParticleSet::new(ctx, "state", len);
    set.write(ctx, &pos, &vel, &ent, &id);
    (set, pos, vel, ent, id)
}

fn read_vec4(ctx: &GpuContext, b: &wgpu::Buffer, n: usize) -> Vec<[f32; 4]> {
    let bytes = ctx.read_back(b, 16 * n as u64).unwrap();
    cast_slice(&bytes[..16 * n]).to_vec()
}

#[derive(Debug, Clone, Copy)]
enum Pattern {
    None,
    All,
    Alternating,
    Random,
    Ends,
}

/// The drop list (indices, ascending) of `pattern` over `n`.
fn drops_of(p: Pattern, n: usize, r: &mut Rng) -> Vec<u32> {
    let n = n as u32;
    match p {
        Pattern::None => (0..n).collect(),
        Pattern::All => Vec::new(),
        Pattern::Alternating => (0..n).filter(|i| i % 2 == 1).collect(),
        Pattern::Random => (0..n).filter(|_| r.next() < 0.3).collect(),
        // Everything but the first and the last.
        Pattern::Ends => (1..n.saturating_sub(1)).collect(),
    }
}

#[test]
fn compaction_keeps_the_survivors_in_order_like_its_cpu_twin() {
    let Some(ctx) = gpu() else { return };
    let kernel = CompactKernel::new(&ctx).unwrap();
    let mut r = Rng(26);
    for &n in &SIZES {
        // Buffers a little larger than the live count, as under a pouring run.
        let len = n + n / 7 + 3;
        let mut plan = BufferPlan::default();
        prefix_sum::add_levels(&mut plan, "scan", len as u32);
        let levels = plan.allocate(&ctx);
        let (src, pos, vel, ent, id) = state(&ctx, n, len, &mut r);
        let dst = ParticleSet::new(&ctx, "dst", len);
        let flags = ctx.storage("flags", 4 * len as u64);
        let scan_buf = ctx.storage("scan", 4 * len as u64);
        let scan = Scan::new(&ctx, &scan_buf, len as u32, &levels, "scan").unwrap();
        for p in [
            Pattern::None,
            Pattern::All,
            Pattern::Alternating,
            Pattern::Random,
            Pattern::Ends,
        ] {
            let drops = drops_of(p, n, &mut r);
            let [sim, pour] = uniforms(&ctx, n, len, drops.len(), 0);
            let list = ctx.storage_init("drops", cast_slice(&drops));
            let b = CompactBuffers {
                params: &sim,
                pour: &pour,
                drops: &list,
                flags: &flags,
                scan: &scan_buf,
                src: &src,
                dst: &dst,
            };
            let bound = kernel.bind(&ctx, &b, len as u32).unwrap();
            ctx.submit_pass(|cp| kernel.record(&ctx, cp, &bound, &scan, n as u32));
            ctx.wait().unwrap();
            let want_flags = compact::keep_flags(n as u32, len as u32, &drops);
            let got_flags = ctx.read_u32(&flags, len).unwrap();
            assert_eq!(got_flags, want_flags, "n={n} {p:?}: the keep flags");
            let m = n - drops.len();
            let what = |a: &str| format!("n={n} {p:?}: {m} kept, the {a} differ");
            assert_eq!(
                read_vec4(&ctx, &dst.pos, m),
                compact::compact(&want_flags, &pos),
                "{}",
                what("positions")
            );
            assert_eq!(
                read_vec4(&ctx, &dst.vel, m),
                compact::compact(&want_flags, &vel),
                "{}",
                what("velocities")
            );
            assert_eq!(
                ctx.read_u32(&dst.ent, m).unwrap(),
                compact::compact(&want_flags, &ent),
                "{}",
                what("entities")
            );
            let ids = ctx.read_u32(&dst.id, m).unwrap();
            assert_eq!(ids, compact::compact(&want_flags, &id), "{}", what("ids"));
            // The survivors' ids ascend, as they did: their order is kept.
            assert!(ids.windows(2).all(|w| w[0] < w[1]), "{}", what("order"));
        }
    }
}

fn sink(shape: SinkShape, position: [f64; 3]) -> SinkDesc {
    SinkDesc {
        shape,
        position,
        fluids: vec![0],
    }
}

/// Points on and about the sinks' boundaries (give or take a few f32 ulps), anywhere
/// in their boxes, and far away.
fn points_about(
    sinks: &[SinkDesc],
    rooms: &[([f64; 3], [f64; 3])],
    n: usize,
    r: &mut Rng,
) -> Vec<[f32; 4]> {
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        let (c, half) = match k % 4 {
            0 | 1 => {
                let s = &sinks[k / 4 % sinks.len()];
                let half = match s.shape {
                    SinkShape::Box { size } => size.map(|h| h / 2.0),
                    SinkShape::Sphere { radius } => [radius; 3],
                    SinkShape::Plane { .. } => [3.0; 3],
                };
                (s.position, half)
            }
            2 => {
                let (lo, hi) = rooms[k / 4 % rooms.len()];
                (
                    std::array::from_fn(|c| (lo[c] + hi[c]) / 2.0),
                    std::array::from_fn(|c| (hi[c] - lo[c]) / 2.0),
                )
            }
            _ => ([0.0; 3], [60.0; 3]),
        };
        let p: [f32; 3] = std::array::from_fn(|d| {
            let side = (r.next() * 3.0).floor() - 1.0;
            let x = if r.next() < 0.5 {
                side
            } else {
                2.0 * r.next() - 1.0
            };
            let v = (c[d] + x * half[d]) as f32;
            let ulps = (r.next() * 9.0) as i32 - 4;
            f32::from_bits((v.to_bits() as i32 + ulps) as u32)
        });
        out.push([p[0], p[1], p[2], 0.0]);
    }
    out
}

/// Whether the CPU's own rules (f64, on the f32 position) would look at this
/// particle: dying, in a sink acting on its entity, or in a room box.
fn cpu_takes(
    p: [f32; 4],
    ent: u32,
    id: u32,
    dying: &[u32],
    sinks: &[SinkDesc],
    rooms: &[([f64; 3], [f64; 3])],
) -> bool {
    let x = [p[0] as f64, p[1] as f64, p[2] as f64];
    dying.binary_search(&id).is_ok()
        || (ent == 0 && sinks.iter().any(|s| in_sink(s, x)))
        || rooms
            .iter()
            .any(|(lo, hi)| (0..3).all(|k| x[k] >= lo[k] && x[k] <= hi[k]))
}

#[test]
fn candidates_hold_every_particle_the_cpu_takes_and_match_their_twin() {
    let Some(ctx) = gpu() else { return };
    let kernel = CandidatesKernel::new(&ctx).unwrap();
    let sinks = vec![
        sink(
            SinkShape::Box {
                size: [1.0, 0.3, 7.0],
            },
            [1000.1, -3.7, 0.25],
        ),
        sink(SinkShape::Sphere { radius: 0.7 }, [-2.0, 5e3, 1.0 / 3.0]),
        sink(
            SinkShape::Plane {
                normal: [0.3, -1.0, 0.2],
            },
            [4.0, -40.0, 1.5],
        ),
    ];
    let rooms = vec![
        ([-5.1, 7.0, -4.0], [3.0, 9.3, 4.0]),
        ([11.0, 0.0, -6.0], [12.0, 1.0, 6.0]),
    ];
    let mut regions: Vec<PourRegion> = sinks.iter().map(sink_region).collect();
    regions.extend(rooms.iter().map(|(lo, hi)| box_region(*lo, *hi, false)));
    // Entity 0 has a sink, 1 and 2 have none.
    let has_sink = [1u32, 0, 0];
    let mut r = Rng(4);
    for &n in &SIZES {
        let len = n + 5;
        let mut plan = BufferPlan::default();
        prefix_sum::add_levels(&mut plan, "scan", len as u32);
        let levels = plan.allocate(&ctx);
        let pos = points_about(&sinks, &rooms, n, &mut r);
        let ent: Vec<u32> = (0..n).map(|i| (i % 5 % 3) as u32).collect();
        let id: Vec<u32> = (0..n).map(|i| 3 * i as u32 + 1).collect();
        let mut dying: Vec<u32> = id.iter().copied().filter(|_| r.next() < 0.05).collect();
        dying.push(u32::MAX - 1); // an id no particle has (a death in vain)
        let set = ParticleSet::new(&ctx, "state", len);
        set.write(&ctx, &pos, &pos, &ent, &id);
        let [sim, pour] = uniforms(&ctx, n, len, dying.len(), regions.len());
        let (flags, scan_buf) = (
            ctx.storage("flags", 4 * len as u64),
            ctx.storage("scan", 4 * len as u64),
        );
        let records = ctx.storage("records", 32 * len as u64);
        let count = ctx.storage("count", 4);
        let (dy, rg, hs) = (
            ctx.storage_init("dying", cast_slice(&dying)),
            ctx.storage_init("regions", cast_slice(&regions)),
            ctx.storage_init("has sink", cast_slice(&has_sink)),
        );
        let b = CandidatesBuffers {
            params: &sim,
            pour: &pour,
            set: &set,
            dying: &dy,
            regions: &rg,
            has_sink: &hs,
            flags: &flags,
            scan: &scan_buf,
            records: &records,
            count: &count,
        };
        let bound = kernel.bind(&ctx, &b, len as u32).unwrap();
        let scan = Scan::new(&ctx, &scan_buf, len as u32, &levels, "scan").unwrap();
        ctx.submit_pass(|cp| kernel.record(&ctx, cp, &bound, &scan, n as u32));
        ctx.wait().unwrap();
        let got = ctx.read_u32(&flags, len).unwrap();
        assert!(
            got[n..].iter().all(|&f| f == 0),
            "n={n}: flags past the live count"
        );
        let (mut taken, mut near_plane) = (0, 0);
        for i in 0..n {
            let p = pos[i];
            let twin = is_candidate(
                [p[0], p[1], p[2]],
                ent[i],
                id[i],
                &dying,
                &regions,
                &has_sink,
            );
            let cpu = cpu_takes(p, ent[i], id[i], &dying, &sinks, &rooms);
            let what = format!(
                "n={n}, particle {i} at {p:?} (entity {}, id {}): gpu {}, twin {twin}, cpu {cpu}",
                ent[i], id[i], got[i]
            );
            assert!(!cpu || got[i] == 1, "missed: {what}");
            assert!(!cpu || twin, "the twin missed: {what}");
            taken += usize::from(cpu);
            // A half-space's test rounds differently on the device (fused
            // multiply-adds): the two may differ only about its margin.
            let g = &regions[2];
            let s = (0..3).map(|k| p[k] as f64 * g.a[k] as f64).sum::<f64>() - g.a[3] as f64;
            let scale = (0..3)
                .map(|k| (p[k] as f64 * g.a[k] as f64).abs())
                .sum::<f64>()
                + g.b[0] as f64;
            let m = candidates::PLANE_MARGIN as f64 * scale;
            if ent[i] == 0 && (s - m).abs() <= 1e-5 * scale {
                near_plane += 1;
                continue;
            }
            assert_eq!(got[i], u32::from(twin), "{what}");
        }
        if n > 1000 {
            assert!(taken > n / 10, "n={n}: only {taken} particles taken");
        }
        // The gather: the flagged particles' records, in order, and their count.
        let c = ctx.read_u32(&count, 1).unwrap()[0] as usize;
        let want: Vec<usize> = (0..n).filter(|&i| got[i] == 1).collect();
        assert_eq!(c, want.len(), "n={n}: the count");
        let bytes = ctx.read_back(&records, 32 * c as u64).unwrap();
        let recs: Vec<PourCandidate> = bytemuck::pod_collect_to_vec(&bytes[..32 * c]);
        for (rec, &i) in recs.iter().zip(&want) {
            let w = PourCandidate {
                pos: pos[i],
                index: i as u32,
                ent: ent[i],
                id: id[i],
                _pad0: 0,
            };
            // By bytes: a NaN position (an ulp below zero's bits) is read back as is.
            assert_eq!(
                bytemuck::bytes_of(rec),
                bytemuck::bytes_of(&w),
                "n={n}: the record of particle {i}: {rec:?}, want {w:?}"
            );
        }
        eprintln!(
            "n={n}: {c} candidates, {taken} the CPU takes, {near_plane} about the plane's margin"
        );
    }
}

/// `sink_box` holds what `in_sink` takes; a sink's region holds its box.
#[test]
fn a_sink_region_holds_its_box() {
    let s = sink(
        SinkShape::Box {
            size: [1.0, 2.0, 3.0],
        },
        [1e4, -0.5, 0.0],
    );
    let [lo, hi] = sink_box(&s).unwrap();
    let g = sink_region(&s);
    for k in 0..3 {
        assert!(
            (g.a[k] as f64) <= lo[k] && (g.b[k] as f64) >= hi[k],
            "{g:?} / {lo:?} {hi:?}"
        );
    }
    assert!(
        sink_box(&sink(
            SinkShape::Plane {
                normal: [0.0, 1.0, 0.0]
            },
            [0.0; 3]
        ))
        .is_none()
    );
}

/// Three emitters (a disc, a box volume, a point) pouring into a crowd; the room test
/// given only the particles in the emitters' room boxes (as the candidates' pass
/// rounds them, on the f32 positions) gives the births all of them give, substep by
/// substep.
#[test]
fn the_room_test_needs_only_the_particles_in_the_room_boxes() {
    let text = r#"<Scene FramesPerSecond="24" Frames="4" Substeps="4">
  <Environment Width="30" Height="30" Depth="30"/>
  <Fluid Name="a" InteractionDistance="1.6" Amplitude="2" FiniteDistance="1" ParticleSize="1" MaxParticles="900">
    <Emitter Shape="Disc" Position="0 5 0" Radius="2" Direction="0 -1 0" Speed="2" Spread="10" Rate="2000" Seed="1"/>
    <Emitter Shape="Box" Position="6 0 0" Size="2 2 2" Direction="0 1 0" Speed="1" Rate="900" Seed="2" MinimumDistance="0.7"/>
  </Fluid>
  <Fluid Name="b" InteractionDistance="1.6" Amplitude="2" FiniteDistance="0.8" ParticleSize="1">
    <Emitter Shape="Point" Position="-6 0 0" Direction="1 0 0" Speed="3" Rate="300" Seed="3" End="0.05"/>
  </Fluid>
</Scene>"#;
    let scene = parse_scene_str(text, Path::new("t.scene")).unwrap();
    let mut all = Emitters::of(&scene);
    let mut some = all.clone();
    let max = [Some(900), None];
    let (mut live_a, mut live_b) = (vec![0u32; 2], vec![0u32; 2]);
    let mut r = Rng(11);
    // A crowd about the emitters, some in their rooms, most outside.
    let mut pos: Vec<[f32; 3]> = (0..600)
        .map(|_| std::array::from_fn(|_| (r.next() * 20.0 - 10.0) as f32))
        .collect();
    let dt = all.dt;
    let (mut births, mut left_out) = (0, 0);
    for step in 1..=16 {
        let t = step as f64 * dt;
        let rooms: Vec<PourRegion> = some
            .list
            .iter()
            .filter(|e| e.may_emit(t, dt))
            .map(|e| {
                let (lo, hi) = e.room();
                box_region(lo, hi, false)
            })
            .collect();
        let near: Vec<[f32; 3]> = pos
            .iter()
            .copied()
            .filter(|p| is_candidate(*p, 0, 0, &[], &rooms, &[0]))
            .collect();
        left_out += pos.len() - near.len();
        let (mut a, mut b): (Vec<Birth>, Vec<Birth>) = (Vec::new(), Vec::new());
        all.emit(t, &pos, &mut live_a, &max, u64::MAX, &mut a);
        some.emit(t, &near, &mut live_b, &max, u64::MAX, &mut b);
        assert_eq!(a, b, "substep {step}: the births differ");
        assert_eq!(all, some, "substep {step}: the emitters' states differ");
        assert_eq!(live_a, live_b);
        births += a.len();
        pos.extend(a.iter().map(|b| b.position.map(|c| c as f32)));
        // Everything drifts down, making room for more.
        pos.iter_mut().for_each(|p| p[1] -= 0.3);
    }
    assert!(births > 60, "only {births} births");
    assert!(left_out > 5_000, "only {left_out} positions left out");
    // Some birth failed for want of room (the test can tell a crowd from none).
    let owed: u64 = all.list.iter().map(|e| e.due(16.0 * dt) - e.births).sum();
    assert!(owed > 0, "every birth found room");
}
