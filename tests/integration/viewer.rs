//! `softsub view`: the keys and the session the window drives, without a window
//! (`softsub::render::viewer::{Controls, Session, apply}`), and the window itself under
//! Xvfb on the software driver.
//!
//! The window test needs `xvfb-run` and a GPU adapter (lavapipe); without them it
//! prints a skip message and passes, except when `CI` is set: then it fails.

use crate::common;
use glam::DVec3;
use softsub::backend::solver::{Backend, SolverOptions};
use softsub::render::camera::Camera;
use softsub::render::viewer::{Command, Controls, Input, Key, Session, apply, title};
use softsub::world::World;
use std::path::Path;

fn camera() -> Camera {
    Camera {
        eye: DVec3::new(0.0, 8.0, 30.0),
        yaw: 0.0,
        pitch: -10.0,
        fov: 45.0,
        near: 0.01,
    }
}

#[test]
fn arrows_move_and_turn_the_camera_as_the_thesis_says() {
    let mut c = Controls::new(40.0);
    let mut cam = camera();
    let start = cam;
    assert_eq!(c.handle(Input::KeyDown(Key::Up), &mut cam), Command::None);
    c.tick(0.5, &mut cam);
    let moved = cam.eye - start.eye;
    assert!(
        (moved - start.forward() * c.move_speed * 0.5).length() < 1e-9,
        "Up: forward"
    );
    c.handle(Input::KeyUp(Key::Up), &mut cam);
    let here = cam.eye;
    c.tick(0.5, &mut cam);
    assert_eq!(cam.eye, here, "released: no move");
    c.handle(Input::KeyDown(Key::Down), &mut cam);
    c.tick(0.5, &mut cam);
    assert!(
        (cam.eye - start.eye).length() < 1e-9,
        "Down: back to the start"
    );
    c.handle(Input::KeyUp(Key::Down), &mut cam);
    c.handle(Input::KeyDown(Key::Left), &mut cam);
    c.tick(1.0, &mut cam);
    assert!(
        (cam.yaw - c.turn_speed).abs() < 1e-9,
        "Left turns left (positive yaw)"
    );
    c.handle(Input::KeyUp(Key::Left), &mut cam);
    c.handle(Input::KeyDown(Key::Right), &mut cam);
    c.tick(1.0, &mut cam);
    assert!(cam.yaw.abs() < 1e-9, "Right turns back");
    // Dragging with the left button turns like the arrows; moving without it does not.
    c.handle(Input::MouseMove(100.0, 100.0), &mut cam);
    c.handle(Input::MouseMove(140.0, 100.0), &mut cam);
    assert!(cam.yaw.abs() < 1e-9);
    c.handle(Input::MouseDown, &mut cam);
    c.handle(Input::MouseMove(180.0, 100.0), &mut cam);
    assert!(
        (cam.yaw + 40.0 * c.drag_degrees).abs() < 1e-9,
        "drag right turns right"
    );
    c.handle(Input::MouseUp, &mut cam);
}

#[test]
fn space_pauses_period_steps_escape_quits() {
    let mut c = Controls::new(10.0);
    let mut cam = camera();
    assert!(c.should_advance());
    c.handle(Input::KeyDown(Key::Space), &mut cam);
    assert!(!c.should_advance(), "paused");
    c.handle(Input::KeyDown(Key::Period), &mut cam);
    assert!(c.should_advance(), "one frame");
    assert!(!c.should_advance(), "then paused again");
    c.handle(Input::KeyDown(Key::Space), &mut cam);
    assert!(c.should_advance(), "resumed");
    assert_eq!(
        c.handle(Input::KeyDown(Key::Escape), &mut cam),
        Command::Quit
    );
    assert_eq!(c.handle(Input::KeyDown(Key::R), &mut cam), Command::Restart);
    assert_eq!(c.handle(Input::KeyDown(Key::S), &mut cam), Command::Save);
}

fn session(dir: &Path) -> Session {
    let scene_path = dir.join("quick.scene");
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/quick.scene"),
        &scene_path,
    )
    .unwrap();
    let scene = softsub::scene::load_scene(&scene_path).unwrap();
    let world = World::from_scene(scene, Default::default()).unwrap();
    let options = SolverOptions {
        backend: Backend::Cpu,
        ..Default::default()
    };
    Session::new(world, options, &scene_path).unwrap()
}

#[test]
fn r_restarts_at_the_initial_frame_and_s_writes_the_frames_recorded_so_far() {
    let tmp = tempfile::tempdir().unwrap();
    let mut s = session(tmp.path());
    let initial = s.current().clone();
    for _ in 0..3 {
        s.advance().unwrap();
    }
    assert_eq!(s.frame(), 3);
    assert_eq!(s.recorded.len(), 4, "record mode keeps frames 0..=3");
    assert_ne!(s.current().fluids[0].positions, initial.fluids[0].positions);
    // S: the frames so far, as `softsub run` writes them.
    let (msg, quit) = apply(Command::Save, &mut s).unwrap();
    assert!(!quit && msg.unwrap().contains("4 recorded frames"));
    let sim = tmp.path().join("quickSim");
    for f in 0..=3 {
        assert!(sim.join(format!("quick.{f:04}.sim")).is_file(), "frame {f}");
    }
    assert!(!sim.join("quick.0004.sim").exists());
    // R: back to frame 0, same state, recording restarted.
    let (_, quit) = apply(Command::Restart, &mut s).unwrap();
    assert!(!quit);
    assert_eq!(s.frame(), 0);
    assert_eq!(s.recorded.len(), 1);
    assert_eq!(s.current(), &initial);
    s.advance().unwrap();
    assert_eq!(s.frame(), 1);
    assert!(apply(Command::Quit, &mut s).unwrap().1);
}

/// The session holds the scene's last frame instead of simulating past it.
#[test]
fn the_session_stops_at_the_scenes_last_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let mut s = session(tmp.path());
    let last = s.world().scene.frames;
    for _ in 0..last + 3 {
        s.advance().unwrap();
    }
    assert_eq!(s.frame(), last);
    assert!(s.at_end());
    assert_eq!(s.recorded.len() as u32, last + 1);
    apply(Command::Restart, &mut s).unwrap();
    assert!(!s.at_end());
}

#[test]
fn the_title_shows_frame_rates_and_a_stop() {
    let t = title("quick", 12, 23.5, 1.5e6, false, false, None);
    assert!(
        t.contains("frame 12")
            && t.contains("23.5 frames/s")
            && t.contains("1.500e6 particle-substeps/s")
    );
    assert!(title("q", 1, 1.0, 1.0, true, false, None).contains("paused"));
    assert!(title("q", 48, 1.0, 1.0, true, true, None).contains("last frame"));
    assert!(title("q", 1, 1.0, 1.0, false, false, Some("diverged")).contains("STOPPED: diverged"));
}

fn missing(what: &str) -> bool {
    common::skip_unless_ci("viewer window test", what);
    true
}

#[test]
fn the_window_opens_under_xvfb_and_its_screenshot_shows_the_particles() {
    let has_xvfb = std::process::Command::new("sh")
        .args(["-c", "command -v xvfb-run"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !has_xvfb && missing("xvfb-run is not installed (apt install xvfb xauth)") {
        return;
    }
    if softsub::render::renderer::open_device().is_err() && missing("no GPU adapter is usable") {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let shot = tmp.path().join("shot.png");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/quick.scene");
    let o = std::process::Command::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 1280x1024x24"])
        .arg(env!("CARGO_BIN_EXE_softsub"))
        .args([
            "view",
            "--backend",
            "cpu",
            "--exit-after",
            "30",
            "--size",
            "480x270",
            "--screenshot",
        ])
        .arg(&shot)
        .arg(&scene)
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "view failed: {err}");
    assert!(String::from_utf8_lossy(&o.stdout).contains("30 frames simulated"));
    let img = softsub::render::Image::read_png(&shot).unwrap();
    assert_eq!((img.width, img.height), (480, 270));
    // Honey (Colour 1 0.7 0.1) shows: many orange pixels, not a blank image.
    let mut orange = 0;
    for y in 0..img.height {
        for x in 0..img.width {
            let p = img.pixel(x, y);
            if p[0] > 150 && p[0] as i32 - p[2] as i32 > 80 {
                orange += 1;
            }
        }
    }
    assert!(
        orange > 500,
        "only {orange} honey-coloured pixels in the screenshot"
    );
}

#[test]
fn without_a_display_view_says_so_and_suggests_render() {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_softsub"))
        .args(["view", "--backend", "cpu"])
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/quick.scene"))
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("no display") && err.contains("softsub render"),
        "{err}"
    );
}
