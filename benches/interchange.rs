//! Encoding cost of one frame of 100 000 particles (one fluid, with velocities) in each
//! output format, into memory (no disk): `.sim` and `.pdc` for reference, then PLY,
//! VTP and the USD clip layer (text usda).
//!
//! `cargo bench --bench interchange` — criterion reports "elem/s" = particles per
//! second, and the time per frame.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use softsub::output::{FluidFrame, FrameRecord, pdc, ply, sim, usd, vtk};

fn frame(n: usize) -> FrameRecord {
    // Deterministic, irregular coordinates (every digit of the shortest form used).
    let mut s = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 40) as f32 / (1u64 << 24) as f32 * 20.0 - 10.0
    };
    let positions = (0..n).map(|_| [next(), next(), next()]).collect();
    let velocities = (0..n).map(|_| [next(), next(), next()]).collect();
    FrameRecord {
        number: 12,
        time: 0.5,
        fluids: vec![FluidFrame {
            name: "honey".into(),
            positions,
            velocities,
            first_id: 0,
            ids: Vec::new(),
        }],
        objects: vec![],
    }
}

pub fn encode(c: &mut Criterion) {
    let n = 100_000;
    let f = frame(n);
    let fluid = &f.fluids[0];
    let mut group = c.benchmark_group("encode_frame");
    group.sample_size(10);
    group.throughput(Throughput::Elements(n as u64));
    let mut buf = Vec::with_capacity(16 << 20);
    group.bench_function(BenchmarkId::new("sim", n), |b| {
        b.iter(|| {
            buf.clear();
            sim::write_sim(&f, &mut buf).unwrap();
        })
    });
    group.bench_function(BenchmarkId::new("pdc", n), |b| {
        b.iter(|| {
            buf.clear();
            pdc::write_pdc(fluid, &mut buf).unwrap();
        })
    });
    group.bench_function(BenchmarkId::new("ply", n), |b| {
        b.iter(|| {
            buf.clear();
            ply::write_ply(fluid, 12, 0.5, &mut buf).unwrap();
        })
    });
    group.bench_function(BenchmarkId::new("vtp", n), |b| {
        b.iter(|| {
            buf.clear();
            vtk::write_vtp(fluid, &mut buf).unwrap();
        })
    });
    group.bench_function(BenchmarkId::new("usd_clip", n), |b| {
        b.iter(|| {
            buf.clear();
            usd::write_clip("bench", None, &f, &[], &mut buf).unwrap();
        })
    });
    group.finish();
    for (name, len) in [
        ("sim", {
            buf.clear();
            sim::write_sim(&f, &mut buf).unwrap();
            buf.len()
        }),
        ("ply", {
            buf.clear();
            ply::write_ply(fluid, 12, 0.5, &mut buf).unwrap();
            buf.len()
        }),
        ("vtp", {
            buf.clear();
            vtk::write_vtp(fluid, &mut buf).unwrap();
            buf.len()
        }),
        ("usd_clip", {
            buf.clear();
            usd::write_clip("bench", None, &f, &[], &mut buf).unwrap();
            buf.len()
        }),
    ] {
        println!("{name}: {len} bytes per frame of {n} particles");
    }
}

criterion_group!(benches, encode);
criterion_main!(benches);
