//! Preview rendering: seconds per frame at 1280×720 (4× MSAA, reflective floor, so the
//! particles are drawn twice), 100k and 1M particles: upload of the frame's positions,
//! the draw, and the read-back of the image (what `softsub render` does per frame,
//! before PNG encoding); and the PNG encoding of one frame alone.
//!
//! `cargo bench --bench render`. Without a GPU adapter it prints why and measures
//! nothing. On this project's machines the adapter is lavapipe (a CPU driver).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use softsub::render::camera::{Camera, CameraOverrides};
use softsub::render::renderer::{Offscreen, open_device};
use softsub::render::scene::{FrameData, Material, RenderScene};
use std::time::Duration;

const W: u32 = 1280;
const H: u32 = 720;

/// About `n` particles on a jittered lattice of spacing 1 filling the lower half of a
/// cube container, as a settled fluid looks.
fn frame(n: usize) -> (RenderScene, FrameData) {
    let side = (n as f64 * 2.0).cbrt().ceil() as usize;
    let layers = n.div_ceil(side * side);
    let half = side as f64 / 2.0;
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut rnd = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f32 / (1u64 << 53) as f32 - 0.5
    };
    let mut positions = Vec::with_capacity(n);
    'fill: for y in 0..layers {
        for z in 0..side {
            for x in 0..side {
                if positions.len() == n {
                    break 'fill;
                }
                positions.push([
                    x as f32 - half as f32 + 0.5 + 0.1 * rnd(),
                    y as f32 + 0.5 + 0.1 * rnd(),
                    z as f32 - half as f32 + 0.5 + 0.1 * rnd(),
                    0.0,
                ]);
            }
        }
    }
    let scene = RenderScene {
        name: "bench".into(),
        materials: vec![Material {
            colour: [1.0, 0.7, 0.1],
            radius: 0.5,
        }],
        fluid_names: vec!["honey".into()],
        bodies: Vec::new(),
        container: Some(([-half, 0.0, -half], [half, side as f64, half])),
        reflective: true,
        initial_bounds: None,
    };
    let data = FrameData {
        number: 0,
        entities: vec![0; positions.len()],
        positions,
        bodies: Vec::new(),
    };
    (scene, data)
}

fn bench(c: &mut Criterion) {
    let ctx = match open_device() {
        Ok(ctx) => ctx,
        Err(e) => {
            eprintln!("no GPU adapter ({e}); nothing to measure");
            return;
        }
    };
    eprintln!("adapter: {} ({:?})", ctx.info.name, ctx.info.device_type);
    let mut off = Offscreen::new(ctx, W, H).expect("offscreen target");
    let mut group = c.benchmark_group("render_1280x720");
    group.sample_size(10);
    group.warm_up_time(Duration::from_secs(1));
    group.measurement_time(Duration::from_secs(8));
    let mut last = None;
    for n in [100_000usize, 1_000_000] {
        let (scene, data) = frame(n);
        off.renderer.set_scene(&scene);
        let cam = Camera::from_scene(
            &softsub::scene::parse_scene_str("<Scene/>", std::path::Path::new("b.scene"))
                .expect("empty scene"),
            scene.bounds(),
            W as f64 / H as f64,
            &CameraOverrides::default(),
        );
        group.bench_with_input(BenchmarkId::new("frame", n), &data, |b, data| {
            b.iter(|| off.render(data, &cam).expect("render"));
        });
        last = Some(off.render(&data, &cam).expect("render"));
    }
    group.finish();
    if let Some(img) = last {
        c.bench_function("png_encode_1280x720", |b| {
            b.iter(|| {
                let mut out = Vec::with_capacity(1 << 20);
                img.encode_png(&mut out).expect("encode");
                out
            })
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
