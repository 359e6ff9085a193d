//! Previews (`softsub::render`, `softsub render`): projection, occlusion, size, floor,
//! reflection and container on rendered pixels; recorded frames against live ones;
//! split frame ranges; bad arguments.
//!
//! They need a GPU adapter (lavapipe is enough: `VK_DRIVER_FILES=/usr/share/vulkan/icd.d/lvp_icd.x86_64.json`).
//! Without one they print a skip message and pass, except when `CI` is set: then they
//! fail.
//!
//! Tolerances: a centroid and a disc radius within 1 pixel of the spec's camera formula;
//! recorded and live renderings byte-identical (the `.sim` text round-trips `f32`).

use crate::common;
use glam::DVec3;
use softsub::output::FrameRecord;
use softsub::render::Image;
use softsub::render::camera::Camera;
use softsub::render::renderer::{Offscreen, open_device};
use softsub::render::scene::{FrameData, RenderScene};
use softsub::scene::parse_scene_str;
use softsub::world::World;
use std::path::Path;
use std::process::Command;

fn offscreen(w: u32, h: u32) -> Option<Offscreen> {
    match open_device() {
        Ok(ctx) => Some(Offscreen::new(ctx, w, h).expect("offscreen target")),
        Err(e) => {
            common::skip_unless_ci("render test", e);
            None
        }
    }
}

/// A scene of one-particle fluids `(position, ParticleSize, Colour)`, with an optional
/// `<Environment>` 20 × 10 × 20 (`Reflective` as given) and extra XML.
fn world(particles: &[([f64; 3], f64, [f64; 3])], env: Option<bool>, extra: &str) -> World {
    let mut xml = String::from("<Scene Name=\"t\" Frames=\"2\">\n");
    if let Some(r) = env {
        xml +=
            &format!("<Environment Width=\"20\" Height=\"10\" Depth=\"20\" Reflective=\"{r}\"/>\n");
    }
    for (i, (p, size, c)) in particles.iter().enumerate() {
        xml += &format!(
            "<Fluid Name=\"f{i}\" InteractionDistance=\"1.6\" Amplitude=\"1\" FiniteDistance=\"1\" \
             MinimumForce=\"0\" MaximumForce=\"1\" Viscosity=\"0\" ParticleSize=\"{size}\" \
             Colour=\"{} {} {}\" NumberOfParticles=\"1\"><Particles>{} {} {}</Particles></Fluid>\n",
            c[0], c[1], c[2], p[0], p[1], p[2]
        );
    }
    xml += extra;
    xml += "</Scene>\n";
    let scene = parse_scene_str(&xml, Path::new("t.scene")).unwrap();
    World::from_scene(scene, Default::default()).unwrap()
}

/// The world's initial state as instance data (no bodies moved).
fn initial(world: &World) -> FrameData {
    let n = world.scene.fluids.len();
    FrameData {
        number: 0,
        positions: world
            .positions
            .iter()
            .zip(&world.entity_of)
            .filter(|(_, e)| (**e as usize) < n)
            .map(|(p, _)| [p[0] as f32, p[1] as f32, p[2] as f32, 0.0])
            .collect(),
        entities: world
            .entity_of
            .iter()
            .copied()
            .filter(|e| (*e as usize) < n)
            .collect(),
        bodies: Vec::new(),
    }
}

fn empty() -> FrameData {
    FrameData::default()
}

fn draw(off: &mut Offscreen, world: &World, frame: &FrameData, cam: &Camera) -> Image {
    let scene = RenderScene::new(world);
    off.renderer.set_scene(&scene);
    off.render(frame, cam).unwrap()
}

fn differs(a: [u8; 4], b: [u8; 4], by: i32) -> bool {
    (0..3).any(|c| (a[c] as i32 - b[c] as i32).abs() > by)
}

/// Pixels of `img` that differ from `bg` by more than 8 in a channel.
fn mask(img: &Image, bg: &Image) -> Vec<(u32, u32)> {
    let mut out = Vec::new();
    for y in 0..img.height {
        for x in 0..img.width {
            if differs(img.pixel(x, y), bg.pixel(x, y), 8) {
                out.push((x, y));
            }
        }
    }
    out
}

fn centroid(m: &[(u32, u32)]) -> [f64; 2] {
    let n = m.len() as f64;
    let sx: f64 = m.iter().map(|p| p.0 as f64 + 0.5).sum();
    let sy: f64 = m.iter().map(|p| p.1 as f64 + 0.5).sum();
    [sx / n, sy / n]
}

fn cameras() -> Vec<Camera> {
    let c = |eye: [f64; 3], yaw, pitch, fov| Camera {
        eye: DVec3::from(eye),
        yaw,
        pitch,
        fov,
        near: 0.01,
    };
    vec![
        c([0.0, 1.0, 10.0], 0.0, 0.0, 45.0),
        c([3.0, 2.0, -4.0], 40.0, 0.0, 45.0),   // turned
        c([-2.0, 6.0, 5.0], 0.0, -35.0, 45.0),  // tilted
        c([1.0, -2.0, 3.0], 160.0, 20.0, 60.0), // turned, tilted, wider
    ]
}

#[test]
fn a_lone_particle_lands_where_the_camera_formula_says() {
    let Some(mut off) = offscreen(320, 240) else {
        return;
    };
    for cam in cameras() {
        let p = cam.eye + cam.forward() * 8.0 + cam.right() * 1.3 - cam.up() * 0.8;
        let w = world(&[(p.to_array(), 0.3, [1.0, 0.0, 0.0])], None, "");
        let bg = draw(&mut off, &w, &empty(), &cam);
        let img = draw(&mut off, &w, &initial(&w), &cam);
        let m = mask(&img, &bg);
        assert!(
            m.len() > 20,
            "{cam:?}: the particle covers only {} px",
            m.len()
        );
        let got = centroid(&m);
        let want = cam.pixel(p, 320, 240).unwrap();
        assert!(
            (got[0] - want[0]).abs() <= 1.0 && (got[1] - want[1]).abs() <= 1.0,
            "{cam:?}: centroid {got:?}, the formula says {want:?}"
        );
        // Red, as its Colour.
        let c = img.pixel(want[0] as u32, want[1] as u32);
        assert!(c[0] > c[1] + 60 && c[0] > c[2] + 60, "colour {c:?}");
    }
}

#[test]
fn a_particle_behind_the_camera_is_absent() {
    let Some(mut off) = offscreen(320, 240) else {
        return;
    };
    for cam in cameras() {
        for side in [-2.0, 0.0, 2.0] {
            let p = cam.eye - cam.forward() * 4.0 + cam.right() * side;
            let w = world(&[(p.to_array(), 1.0, [1.0, 0.0, 0.0])], None, "");
            let bg = draw(&mut off, &w, &empty(), &cam);
            let img = draw(&mut off, &w, &initial(&w), &cam);
            assert_eq!(mask(&img, &bg).len(), 0, "{cam:?}: drawn from behind");
        }
    }
}

#[test]
fn the_nearer_particle_hides_the_farther_from_either_side() {
    let Some(mut off) = offscreen(320, 240) else {
        return;
    };
    let cam = cameras()[2];
    let red = cam.eye + cam.forward() * 6.0;
    let blue = cam.eye + cam.forward() * 7.5;
    // Blue is bigger: its rim shows around the red one.
    let w = world(
        &[
            (red.to_array(), 1.0, [1.0, 0.0, 0.0]),
            (blue.to_array(), 2.5, [0.0, 0.0, 1.0]),
        ],
        None,
        "",
    );
    let img = draw(&mut off, &w, &initial(&w), &cam);
    let c = img.pixel(160, 120);
    assert!(c[0] > c[2] + 60, "from the front the centre is red: {c:?}");
    // Red's disc is 24 px in radius, blue's 48 px.
    let ring = img.pixel(160 + 36, 120);
    assert!(ring[2] > ring[0] + 30, "blue's rim shows: {ring:?}");
    // From the other side (turned round, beyond the blue one): blue in front.
    let back = Camera {
        eye: cam.eye + cam.forward() * 13.5,
        yaw: cam.yaw + 180.0,
        pitch: -cam.pitch,
        ..cam
    };
    assert!((back.forward() + cam.forward()).length() < 1e-9);
    let img = draw(&mut off, &w, &initial(&w), &back);
    let c = img.pixel(160, 120);
    assert!(c[2] > c[0] + 60, "from behind the centre is blue: {c:?}");
}

#[test]
fn the_disc_radius_is_the_projected_particle_radius() {
    let Some(mut off) = offscreen(400, 300) else {
        return;
    };
    for (size, dist) in [(2.0, 10.0), (1.0, 6.0), (0.5, 9.0)] {
        let cam = cameras()[1];
        let p = cam.eye + cam.forward() * dist;
        let w = world(&[(p.to_array(), size, [1.0, 1.0, 1.0])], None, "");
        let bg = draw(&mut off, &w, &empty(), &cam);
        let img = draw(&mut off, &w, &initial(&w), &cam);
        let m = mask(&img, &bg);
        let want = cam.sphere_radius_px(size / 2.0, dist, 300);
        let row: Vec<_> = m.iter().filter(|q| q.1 == 150).collect();
        let col: Vec<_> = m.iter().filter(|q| q.0 == 200).collect();
        let across = row.len() as f64 / 2.0;
        let down = col.len() as f64 / 2.0;
        let area = (m.len() as f64 / std::f64::consts::PI).sqrt();
        for got in [across, down, area] {
            assert!(
                (got - want).abs() <= 1.0,
                "size {size} at {dist}: radius {got:.2} px, projection {want:.2} px"
            );
        }
    }
}

#[test]
fn the_floor_mirrors_only_when_reflective() {
    let Some(mut off) = offscreen(320, 240) else {
        return;
    };
    let cam = Camera {
        eye: DVec3::new(0.0, 5.0, 9.0),
        yaw: 0.0,
        pitch: -35.0,
        fov: 45.0,
        near: 0.01,
    };
    let p = [0.0, 2.0, 0.0];
    let image = cam.pixel(DVec3::new(0.0, -2.0, 0.0), 320, 240).unwrap();
    let (x, y) = (image[0] as u32, image[1] as u32);
    for reflective in [true, false] {
        let w = world(&[(p, 1.5, [1.0, 0.0, 0.0])], Some(reflective), "");
        let floor = draw(&mut off, &w, &empty(), &cam);
        let img = draw(&mut off, &w, &initial(&w), &cam);
        let (a, b) = (img.pixel(x, y), floor.pixel(x, y));
        if reflective {
            assert!(
                a[0] as i32 - a[1] as i32 > b[0] as i32 - b[1] as i32 + 15,
                "a red reflection at {image:?}: {a:?} over the floor's {b:?}"
            );
        } else {
            for dy in 0..5 {
                for dx in 0..5 {
                    let (a, b) = (
                        img.pixel(x + dx - 2, y + dy - 2),
                        floor.pixel(x + dx - 2, y + dy - 2),
                    );
                    assert_eq!(a, b, "no reflection without Reflective");
                }
            }
        }
    }
}

#[test]
fn the_floor_and_the_container_edges_are_drawn() {
    let Some(mut off) = offscreen(320, 240) else {
        return;
    };
    let cam = Camera {
        eye: DVec3::new(0.0, 8.0, 30.0),
        yaw: 0.0,
        pitch: -15.0,
        fov: 45.0,
        near: 0.01,
    };
    let bare = world(&[([0.0, 2.0, 0.0], 1.0, [1.0, 0.0, 0.0])], None, "");
    let boxed = world(&[([0.0, 2.0, 0.0], 1.0, [1.0, 0.0, 0.0])], Some(false), "");
    let bg = draw(&mut off, &bare, &empty(), &cam);
    let img = draw(&mut off, &boxed, &empty(), &cam);
    // The floor under the container's centre.
    let f = cam.pixel(DVec3::new(3.0, 0.0, 3.0), 320, 240).unwrap();
    assert!(differs(
        img.pixel(f[0] as u32, f[1] as u32),
        bg.pixel(f[0] as u32, f[1] as u32),
        20
    ));
    // Outside the container, above it: background.
    assert_eq!(img.pixel(160, 2), bg.pixel(160, 2));
    // The middle of each front vertical edge: a light line pixel nearby.
    for x in [-10.0, 10.0] {
        let e = cam.pixel(DVec3::new(x, 5.0, 10.0), 320, 240).unwrap();
        let bright = (0..3).any(|dx| {
            let p = img.pixel(e[0] as u32 + dx - 1, e[1] as u32);
            p[0] > bg.pixel(0, 0)[0] + 60
        });
        assert!(bright, "edge at x = {x}, pixel {e:?}");
    }
}

#[test]
fn rigid_bodies_are_drawn_as_their_meshes_at_the_frame_transform() {
    let Some(mut off) = offscreen(320, 240) else {
        return;
    };
    let w = world(
        &[([8.0, 1.0, 0.0], 1.0, [1.0, 0.0, 0.0])],
        Some(false),
        "<Object Name=\"ball\" Shape=\"Sphere\" Radius=\"1.5\" ParticleSize=\"0.5\" InitialPosition=\"0 3 0\"/>",
    );
    let cam = Camera {
        eye: DVec3::new(0.0, 5.0, 20.0),
        yaw: 0.0,
        pitch: -10.0,
        fov: 45.0,
        near: 0.01,
    };
    let scene = RenderScene::new(&w);
    let rec = |x: f64| FrameRecord {
        number: 1,
        time: 0.0,
        fluids: Vec::new(),
        objects: vec![softsub::output::ObjectFrame {
            name: "ball".into(),
            uniform_scale: 1.0,
            position: [x, 3.0, 0.0],
            rotation: [0.0, 0.0, 0.0, 1.0],
            filename: String::new(),
        }],
    };
    off.renderer.set_scene(&scene);
    let at_left = off.render(&scene.frame(&rec(-4.0)).unwrap(), &cam).unwrap();
    let at_right = off.render(&scene.frame(&rec(4.0)).unwrap(), &cam).unwrap();
    let l = cam.pixel(DVec3::new(-4.0, 3.0, 0.0), 320, 240).unwrap();
    let r = cam.pixel(DVec3::new(4.0, 3.0, 0.0), 320, 240).unwrap();
    let grey = |p: [u8; 4]| p[0] > 60 && (p[0] as i32 - p[2] as i32).abs() < 40;
    let (lp, rp) = (l[0] as u32, r[0] as u32);
    assert!(
        grey(at_left.pixel(lp, l[1] as u32)),
        "ball drawn where the frame puts it"
    );
    assert!(grey(at_right.pixel(rp, r[1] as u32)));
    assert_ne!(
        at_left.pixel(rp, r[1] as u32),
        at_right.pixel(rp, r[1] as u32)
    );
}

#[test]
fn an_object_is_drawn_in_its_colour() {
    let Some(mut off) = offscreen(320, 240) else {
        return;
    };
    let cam = Camera {
        eye: DVec3::new(0.0, 3.0, 20.0),
        yaw: 0.0,
        pitch: 0.0,
        fov: 45.0,
        near: 0.01,
    };
    let mut ball = |colour: &str| {
        let w = world(
            &[],
            None,
            &format!(
                "<Object Name=\"ball\" Shape=\"Box\" Width=\"3\" Height=\"3\" Depth=\"3\" \
                 InitialPosition=\"0 3 0\" IsDynamic=\"false\" {colour}/>"
            ),
        );
        let scene = RenderScene::new(&w);
        let rec = FrameRecord {
            number: 0,
            time: 0.0,
            fluids: Vec::new(),
            objects: vec![softsub::output::ObjectFrame {
                name: "ball".into(),
                uniform_scale: 1.0,
                position: [0.0, 3.0, 0.0],
                rotation: [0.0, 0.0, 0.0, 1.0],
                filename: String::new(),
            }],
        };
        off.renderer.set_scene(&scene);
        let img = off.render(&scene.frame(&rec).unwrap(), &cam).unwrap();
        let c = cam.pixel(DVec3::new(0.0, 3.0, 1.5), 320, 240).unwrap();
        img.pixel(c[0] as u32, c[1] as u32)
    };
    let red = ball("Colour=\"0.8 0.05 0.05\"");
    let green = ball("Colour=\"0 1 0\"");
    let grey = ball("");
    assert!(
        red[0] > 120 && red[0] > 3 * red[1] && red[0] > 3 * red[2],
        "{red:?}"
    );
    assert!(
        green[1] > 120 && green[1] > 3 * green[0] && green[1] > 3 * green[2],
        "{green:?}"
    );
    // The default: the neutral grey objects always had.
    let spread = grey.iter().take(3).max().unwrap() - grey.iter().take(3).min().unwrap();
    assert!(grey[0] > 60 && spread < 40, "{grey:?}");
}

/// fig502's posts, the thesis's "red posts": `softsub render` of the shipped scene,
/// and of the same scene without their `Colour`, at pixels on the two front posts.
#[test]
fn fig502s_posts_render_red() {
    if let Err(e) = open_device() {
        common::skip_unless_ci("render test", e);
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/fig502-viscous.scene");
    let text = std::fs::read_to_string(&shipped).unwrap();
    assert!(
        text.contains(" Colour=\"0.8 0.05 0.05\"/>"),
        "fig502's posts' Colour changed"
    );
    let plain = dir.path().join("fig502-viscous.scene");
    std::fs::write(&plain, text.replace(" Colour=\"0.8 0.05 0.05\"/>", "/>")).unwrap();
    let (w, h) = (320u32, 180u32);
    let render = |scene: &Path, out: &str| {
        let out = dir.path().join(out);
        run_ok(
            softsub()
                .arg("render")
                .arg(scene)
                .args(["--frames", "0", "--size", &format!("{w}x{h}"), "--out"])
                .arg(&out),
        );
        Image::read_png(&out.join("fig502-viscous.0000.png")).unwrap()
    };
    let red = render(&shipped, "red");
    let grey = render(&plain, "grey");
    let world = World::from_scene(
        softsub::scene::load_scene(&shipped).unwrap(),
        Default::default(),
    )
    .unwrap();
    let cam = Camera::from_scene(
        &world.scene,
        RenderScene::new(&world).bounds(),
        w as f64 / h as f64,
        &Default::default(),
    );
    // The front face (z = 8 + Radius) of the front posts post1 and post3, up their height.
    let mut probes = Vec::new();
    for x in [-2.0, 18.5] {
        for k in 1..=12 {
            let p = cam.pixel(DVec3::new(x, k as f64, 9.0), w, h).unwrap();
            probes.push((p[0] as u32, p[1] as u32));
        }
    }
    let is_red =
        |p: [u8; 4]| p[0] > 100 && p[0] as u32 > 2 * p[1] as u32 && p[0] as u32 > 2 * p[2] as u32;
    let reds = probes
        .iter()
        .filter(|&&(x, y)| is_red(red.pixel(x, y)))
        .count();
    assert!(
        reds == probes.len(),
        "{reds} of {} post pixels red",
        probes.len()
    );
    let reds = probes
        .iter()
        .filter(|&&(x, y)| is_red(grey.pixel(x, y)))
        .count();
    assert_eq!(reds, 0, "without Colour the posts are grey");
}

// ---- the command line

fn softsub() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_softsub"));
    c.arg("-q");
    c
}

fn quick_copy(dir: &Path) -> std::path::PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/quick.scene");
    let dst = dir.join("quick.scene");
    std::fs::copy(src, &dst).unwrap();
    dst
}

fn run_ok(c: &mut Command) {
    let o = c.output().unwrap();
    assert!(
        o.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

fn files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map(|r| {
            r.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

#[test]
fn recorded_frames_render_as_the_live_ones_and_split_ranges_as_the_whole() {
    if offscreen(8, 8).is_none() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let scene = quick_copy(tmp.path());
    run_ok(
        softsub()
            .args(["run", "--backend", "cpu", "--frames", "4"])
            .arg(&scene),
    );
    let sim = tmp.path().join("quickSim");
    let size = ["--size", "160x90"];
    run_ok(
        softsub()
            .arg("render")
            .arg(&sim)
            .args(size)
            .args(["--frames", "0..4"]),
    );
    let recorded = tmp.path().join("quickRender");
    let live = tmp.path().join("live");
    run_ok(
        softsub()
            .arg("render")
            .arg(&scene)
            .args(size)
            .args(["--backend", "cpu", "--frames", "0..4", "--out"])
            .arg(&live),
    );
    let split = tmp.path().join("split");
    for range in ["0..1", "2..4"] {
        run_ok(
            softsub()
                .arg("render")
                .arg(&scene)
                .args(size)
                .args(["--backend", "cpu", "--frames", range, "--out"])
                .arg(&split),
        );
    }
    let names: Vec<String> = (0..=4).map(|f| format!("quick.{f:04}.png")).collect();
    assert_eq!(files(&recorded), names);
    for n in &names {
        let a = std::fs::read(recorded.join(n)).unwrap();
        assert_eq!(
            a,
            std::fs::read(live.join(n)).unwrap(),
            "{n}: recorded vs live"
        );
        assert_eq!(
            a,
            std::fs::read(split.join(n)).unwrap(),
            "{n}: split vs whole"
        );
    }
    // The frames change as the substances slump.
    assert_ne!(
        std::fs::read(recorded.join(&names[0])).unwrap(),
        std::fs::read(recorded.join(&names[4])).unwrap()
    );
}

#[test]
fn a_contact_sheet_holds_every_frame() {
    if offscreen(8, 8).is_none() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let scene = quick_copy(tmp.path());
    let sheet = tmp.path().join("sheet.png");
    run_ok(
        softsub()
            .arg("render")
            .arg(&scene)
            .args([
                "--backend",
                "cpu",
                "--size",
                "320x180",
                "--frames",
                "0..4",
                "--every",
                "2",
                "--sheet",
            ])
            .arg(&sheet),
    );
    let img = Image::read_png(&sheet).unwrap();
    // Three thumbnails of 320x180: two columns, two rows.
    let g = softsub::render::sheet::GAP;
    assert_eq!(
        (img.width, img.height),
        (2 * (320 + g) + g, 2 * (180 + g) + g)
    );
    assert_eq!(files(&tmp.path().join("quickRender")).len(), 3);
}

fn fails_writing_nothing(args: &[&str], with_scene: bool, expect: &str) {
    let tmp = tempfile::tempdir().unwrap();
    let scene = quick_copy(tmp.path());
    let before = files(tmp.path());
    let mut c = softsub();
    c.arg("render");
    if with_scene {
        c.arg(&scene);
    }
    c.args(args);
    c.current_dir(tmp.path());
    let o = c.output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{args:?} succeeded");
    assert!(
        err.contains(expect),
        "{args:?}: error {err:?} does not say `{expect}`"
    );
    assert_eq!(files(tmp.path()), before, "{args:?} wrote something");
}

#[test]
fn bad_arguments_are_refused_before_anything_is_written() {
    fails_writing_nothing(&["--size", "0x0"], true, "must be at least 1 pixel");
    fails_writing_nothing(&["--size", "16385x10"], true, "at most 16384 pixels");
    fails_writing_nothing(&["--size", "big"], true, "WIDTHxHEIGHT");
    fails_writing_nothing(&["--frames", "40..60"], true, "past the last frame");
    fails_writing_nothing(&["--fov", "180"], true, "(0, 180)");
    fails_writing_nothing(&["--every", "0"], true, "at least 1");
    let tmp = tempfile::tempdir().unwrap();
    std::fs::create_dir(tmp.path().join("empty")).unwrap();
    let o = softsub()
        .arg("render")
        .arg(tmp.path().join("empty"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("holds no recorded frames"));
    assert_eq!(files(&tmp.path().join("empty")).len(), 0);
    assert_eq!(files(tmp.path()), vec!["empty".to_string()]);
}

#[test]
fn a_range_past_the_last_recorded_frame_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let scene = quick_copy(tmp.path());
    run_ok(
        softsub()
            .args(["run", "--backend", "cpu", "--frames", "2"])
            .arg(&scene),
    );
    let o = softsub()
        .arg("render")
        .arg(tmp.path().join("quickSim"))
        .args(["--frames", "0..5"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("last recorded frame"));
    assert!(!tmp.path().join("quickRender").exists());
}

#[test]
fn no_adapter_names_the_driver_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let scene = quick_copy(tmp.path());
    let o = softsub()
        .arg("render")
        .arg(&scene)
        .args(["--backend", "cpu"])
        .env("VK_DRIVER_FILES", tmp.path().join("no-such-driver.json"))
        .env("VK_ICD_FILENAMES", tmp.path().join("no-such-driver.json"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("mesa-vulkan-drivers"), "{err}");
    assert!(!tmp.path().join("quickRender").exists());
}
