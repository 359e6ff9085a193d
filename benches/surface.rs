//! What a surface costs per frame (issues 10 and 25).
//!
//! `cargo bench --bench surface`. Groups:
//! - `surface/frame/200000`: what `softsub surface` does for a frame of the 200k block
//!   beyond reading it: the mesh and its OBJ text (written to a sink). The block is
//!   the frame `benches/surface-vs-splashsurf.sh` meshes (fig504-200k frame 2, a 58³
//!   jittered block that has barely moved) but for its size and a floor;
//! - `surface/frame-reference/200000`: the same by the reference mesher
//!   (`surface_points_reference`: every node's exact value, no narrow band, `f64`), the
//!   mesher before the band, for an A/B in one process (`-- frame` runs both);
//! - `surface/particles/N`: one fluid's surface, a jittered cubic block of N particles
//!   (ParticleSize = Spacing = 1, Jitter 0.1), default Radius 1.5, Threshold 0.75,
//!   CellSize 0.25, volume control on, N = 10k, 50k, 200k;
//! - `surface/cell/C`: the 10k block at CellSize C = 0.5, 0.25, 0.125;
//! - `surface/slab/N`: the same N spread as a slab 4 particles thick (a slumped pool:
//!   far more surface per particle than a block), N = 50k, 200k.
//!
//! Criterion's "elem/s" is particles per second.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use softsub::scene::SurfaceDesc;
use softsub::scene::generate::SplitMix64;
use softsub::surface::{SurfaceSettings, obj, surface_points, surface_points_reference};
use std::time::Duration;

/// A jittered lattice of `nx × ny × nz` points at spacing 1 (SplitMix64 jitter ±0.1).
fn lattice(nx: usize, ny: usize, nz: usize) -> Vec<[f64; 3]> {
    let mut rng = SplitMix64::new(7);
    let mut rnd = move || rng.next_f64() * 0.2 - 0.1;
    let mut pts = Vec::with_capacity(nx * ny * nz);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                pts.push([i as f64 + rnd(), j as f64 + 0.5 + rnd(), k as f64 + rnd()]);
            }
        }
    }
    pts
}

fn block(n: usize) -> Vec<[f64; 3]> {
    let side = (n as f64).cbrt().round() as usize;
    lattice(side, side, n.div_ceil(side * side))
}

fn settings(cell: f64) -> SurfaceSettings {
    let mut fluid = softsub::scene::FluidDesc {
        surface: SurfaceDesc {
            lattice_spacing: Some(1.0),
            cell_size: Some(cell),
            ..SurfaceDesc::default()
        },
        ..bench_fluid()
    };
    fluid.particle_size = 1.0;
    SurfaceSettings::of(&fluid)
}

fn bench_fluid() -> softsub::scene::FluidDesc {
    use softsub::scene::*;
    FluidDesc {
        name: "bench".into(),
        function: ForceFunctionDesc {
            shape: FunctionShape::LennardJones {
                amplitude: 2.0,
                finite_distance: 1.0,
            },
            distance: 1.6,
            minimum_force: -2.0,
            maximum_force: 20.0,
        },
        viscosity: 0.5,
        initial_speed: [0.0; 3],
        particle_size: 1.0,
        colour: [1.0; 3],
        particle_mass: 1.0,
        positions: Vec::new(),
        surface: SurfaceDesc::default(),
        pour: Default::default(),
    }
}

fn surfaces(c: &mut Criterion) {
    let mut g = c.benchmark_group("surface");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(8));
    let s = settings(0.25);
    {
        let pts = block(200_000);
        g.throughput(Throughput::Elements(pts.len() as u64));
        g.bench_with_input(BenchmarkId::new("frame", 200_000), &pts, |b, pts| {
            b.iter(|| {
                let out = surface_points(pts, &s, None).expect("surface");
                obj::write_obj(&out.mesh, "bench", &mut std::io::sink()).expect("obj");
                out.mesh.triangles.len()
            })
        });
        g.bench_with_input(
            BenchmarkId::new("frame-reference", 200_000),
            &pts,
            |b, pts| {
                b.iter(|| {
                    let out = surface_points_reference(pts, &s, None).expect("surface");
                    obj::write_obj(&out.mesh, "bench", &mut std::io::sink()).expect("obj");
                    out.mesh.triangles.len()
                })
            },
        );
    }
    for &n in &[10_000usize, 50_000, 200_000] {
        let pts = block(n);
        let out = surface_points(&pts, &s, None).expect("surface");
        eprintln!(
            "block {n}: {} triangles, volume {:.1} vs N s³ {:.1} ({:+.2} %)",
            out.mesh.triangles.len(),
            out.volume,
            out.target_volume,
            (out.volume / out.target_volume - 1.0) * 100.0
        );
        g.throughput(Throughput::Elements(pts.len() as u64));
        g.bench_with_input(BenchmarkId::new("particles", n), &pts, |b, pts| {
            b.iter(|| surface_points(pts, &s, None).expect("surface"))
        });
    }
    let pts = block(10_000);
    for &cell in &[0.5, 0.25, 0.125] {
        let s = settings(cell);
        g.throughput(Throughput::Elements(pts.len() as u64));
        g.bench_with_input(BenchmarkId::new("cell", cell), &pts, |b, pts| {
            b.iter(|| surface_points(pts, &s, None).expect("surface"))
        });
    }
    for &n in &[50_000usize, 200_000] {
        let side = ((n / 4) as f64).sqrt().round() as usize;
        let pts = lattice(side, 4, n.div_ceil(side * 4));
        let out = surface_points(&pts, &s, None).expect("surface");
        eprintln!(
            "slab {n}: {} triangles, volume {:+.2} % of N s³",
            out.mesh.triangles.len(),
            (out.volume / out.target_volume - 1.0) * 100.0
        );
        g.throughput(Throughput::Elements(pts.len() as u64));
        g.bench_with_input(BenchmarkId::new("slab", n), &pts, |b, pts| {
            b.iter(|| surface_points(pts, &s, None).expect("surface"))
        });
    }
    g.finish();
}

criterion_group!(benches, surfaces);
criterion_main!(benches);
