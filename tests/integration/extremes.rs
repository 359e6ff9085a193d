//! Numerical behaviour at the extremes, each asserting what happens, on both backends
//! where it applies (the GPU where an adapter exists; with `CI` set a missing adapter
//! fails instead of skipping).

use crate::common;
use softsub::analysis::measures::Measures;
use softsub::backend::factory::create_solver;
use softsub::backend::solver::{Backend, Snapshot, SolverOptions};
use softsub::scene::parse_scene_str;
use softsub::world::{World, WorldOptions};
use std::path::Path;
use std::process::Command;

fn backends() -> Vec<Backend> {
    let mut b = vec![Backend::Cpu];
    if common::gpu_or_skip("GPU cases").is_some() {
        b.push(Backend::Gpu);
    }
    b
}

/// The `--backend` names to run the CLI with: `cpu`, and `gpu` where an adapter exists.
fn cli_backends() -> Vec<&'static str> {
    backends()
        .into_iter()
        .map(|b| if b == Backend::Gpu { "gpu" } else { "cpu" })
        .collect()
}

/// `softsub run -q --backend <backend> --out <out> <scene>`.
fn run_cli(backend: &str, out: &Path, scene: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_softsub"))
        .args(["run", "-q", "--backend", backend, "--out"])
        .arg(out)
        .arg(scene)
        .output()
        .unwrap()
}

fn world(xml: &str, substeps: Option<u32>) -> World {
    let scene = parse_scene_str(xml, Path::new("extreme.scene")).unwrap_or_else(|e| panic!("{e}"));
    World::from_scene(
        scene,
        WorldOptions {
            substeps,
            ..Default::default()
        },
    )
    .unwrap()
}

/// Runs `frames` frames on `backend`, checking every frame is finite; the last snapshot.
fn run(w: &World, backend: Backend, frames: u32) -> Snapshot {
    let mut s = create_solver(
        w.clone(),
        SolverOptions {
            backend,
            ..Default::default()
        },
    )
    .unwrap();
    let mut last = s.snapshot_now(0).unwrap();
    for f in 1..=frames {
        s.step_frame(f).unwrap();
        last = s.snapshot_now(f).unwrap();
        let finite = last
            .positions
            .iter()
            .chain(&last.velocities)
            .flatten()
            .all(|x| x.is_finite());
        assert!(finite, "{backend:?}: non-finite state at frame {f}");
    }
    last
}

fn lattice(n: usize, spacing: f64, origin: [f64; 3]) -> String {
    let side = (n as f64).cbrt().ceil() as usize;
    let mut s = String::new();
    for k in 0..n {
        let (i, j, l) = (k % side, (k / side) % side, k / (side * side));
        s += &format!(
            "{} {} {}  ",
            origin[0] + i as f64 * spacing,
            origin[1] + j as f64 * spacing,
            origin[2] + l as f64 * spacing
        );
    }
    s
}

#[test]
fn very_high_viscosity_is_stable_at_the_suggested_substeps_and_damps_motion() {
    let xml = format!(
        r#"<Scene Frames="24"><Environment Width="20" Height="20" Depth="20"/>
        <Fluid Name="pitch" Viscosity="40" InitialSpeed="3 0 0"><Particles>{}</Particles></Fluid></Scene>"#,
        lattice(125, 1.0, [-2.0, 1.0, -2.0])
    );
    let w8 = world(&xml, None);
    let report = softsub::analysis::stability::assess(&w8);
    assert!(
        report.unstable().count() == 1,
        "8 substeps should be outside the stable region for Viscosity 40"
    );
    let w = world(&xml, Some(report.suggested_substeps));
    for b in backends() {
        let s = run(&w, b, 24);
        let m = Measures::of(&w, &s);
        // Viscosity damps the particles' relative motion: they move as one block.
        let mean = [
            m.momentum[0] / m.mass,
            m.momentum[1] / m.mass,
            m.momentum[2] / m.mass,
        ];
        let spread = s
            .velocities
            .iter()
            .map(|v| {
                ((v[0] - mean[0]).powi(2) + (v[1] - mean[1]).powi(2) + (v[2] - mean[2]).powi(2))
                    .sqrt()
            })
            .fold(0.0, f64::max);
        assert!(
            spread < 0.5,
            "{b:?}: relative speeds up to {spread} in a Viscosity-40 block"
        );
    }
}

#[test]
fn tiny_and_huge_interaction_distances() {
    // Tiny: everything scaled down 100×; two particles still settle at FiniteDistance.
    let tiny = r#"<Scene Frames="48"><Environment Gravity="0 0 0" Width="1" Height="1" Depth="1"/>
        <Fluid Name="dust" InteractionDistance="0.016" FiniteDistance="0.01" Amplitude="0.02"
               MinimumForce="-0.02" MaximumForce="0.2" Viscosity="5">
          <Particles>0 0.5 0  0.013 0.5 0</Particles></Fluid></Scene>"#;
    let w = world(tiny, Some(64));
    for b in backends() {
        let s = run(&w, b, 48);
        let d = ((s.positions[0][0] - s.positions[1][0]).powi(2)).sqrt();
        assert!(
            (d - 0.01).abs() < 5e-4,
            "{b:?}: tiny pair settled at {d}, expected 0.01"
        );
    }
    // Huge: every particle neighbours every other (one cell for all of them).
    let huge = format!(
        r#"<Scene Frames="12"><Environment Gravity="0 0 0" Width="100" Height="100" Depth="100"/>
        <Fluid Name="gel" InteractionDistance="30" Viscosity="1"><Particles>{}</Particles></Fluid></Scene>"#,
        lattice(200, 1.0, [0.0, 40.0, 0.0])
    );
    let w = world(&huge, None);
    for b in backends() {
        let m0 = Measures::of(&w, &run(&w, b, 0));
        let m = Measures::of(&w, &run(&w, b, 12));
        for k in 0..3 {
            assert!(
                (m.momentum[k] - m0.momentum[k]).abs() < 1e-2,
                "{b:?}: momentum drift {:?}",
                m.momentum
            );
        }
    }
}

#[test]
fn particles_on_top_of_each_other_stay_finite_and_separate() {
    let xml = r#"<Scene Frames="4"><Environment Gravity="0 0 0" Width="20" Height="20" Depth="20"/>
        <Fluid Name="stack"><Particles>0 5 0  0 5 0  0 5 0  0 5 0  0 5 0  0 5 0  0 5 0  0 5 0</Particles></Fluid></Scene>"#;
    let w = world(xml, None);
    for b in backends() {
        let s = run(&w, b, 4);
        for i in 0..s.positions.len() {
            for j in 0..i {
                let d: f64 = (0..3)
                    .map(|k| (s.positions[i][k] - s.positions[j][k]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                assert!(
                    d > 1e-3,
                    "{b:?}: particles {i} and {j} still coincide ({d})"
                );
            }
        }
        // The clamp (MaximumForce 20) bounds the kick: no particle flies off.
        let m = Measures::of(&w, &s);
        assert!(m.max_speed < 50.0, "{b:?}: speed {}", m.max_speed);
    }
}

#[test]
fn every_particle_in_one_grid_cell() {
    let xml = format!(
        r#"<Scene Frames="6"><Environment Width="20" Height="20" Depth="20"/>
        <Fluid Name="blob" Viscosity="2"><Particles>{}</Particles></Fluid></Scene>"#,
        lattice(300, 0.05, [0.1, 5.1, 0.1])
    );
    let w = world(&xml, Some(32));
    for b in backends() {
        let m = Measures::of(&w, &run(&w, b, 6));
        assert!(
            m.extent().iter().all(|e| *e > 0.5),
            "{b:?}: the blob did not expand: {:?}",
            m.extent()
        );
    }
}

#[test]
fn one_particle_falls_exactly_as_explicit_euler_says() {
    let xml = r#"<Scene Frames="6" Substeps="8"><Environment Width="10" Height="100" Depth="10"/>
        <Fluid Name="drop"><Particles>0 50 0</Particles></Fluid></Scene>"#;
    let w = world(xml, None);
    let n = 6 * 8;
    let dt = w.dt;
    // x_{k+1} = x_k + v_k dt, v_{k+1} = v_k - g dt  =>  y_n = y0 - g dt² n(n-1)/2.
    let expected = 50.0 - 9.81 * dt * dt * (n * (n - 1)) as f64 / 2.0;
    for b in backends() {
        let s = run(&w, b, 6);
        assert!(
            (s.positions[0][1] - expected).abs() < 1e-4,
            "{b:?}: y {} expected {expected}",
            s.positions[0][1]
        );
        assert!(
            (s.velocities[0][1] + 9.81 * dt * n as f64).abs() < 1e-4,
            "{b:?}: vy {}",
            s.velocities[0][1]
        );
    }
}

#[test]
fn a_fluid_with_no_particles_runs_and_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("empty.scene");
    std::fs::write(
        &scene,
        r#"<Scene Frames="2"><Fluid Name="nothing"/><Fluid Name="drop"><Particles>0 1 0</Particles></Fluid></Scene>"#,
    )
    .unwrap();
    for b in cli_backends() {
        let out = dir.path().join(b);
        let o = run_cli(b, &out, &scene);
        assert!(
            o.status.success(),
            "{b}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let sim = std::fs::read_to_string(out.join("empty.0002.sim")).unwrap();
        assert!(
            sim.contains(r#"<Fluid Name="nothing" ParticleNumber="0">"#),
            "{sim}"
        );
        let pdc = std::fs::read(out.join("pdc/nothing.500.pdc")).unwrap();
        assert_eq!(
            &pdc[20..24],
            &0i32.to_be_bytes(),
            "{b}: particle count of an empty fluid's cache"
        );
    }
}

#[test]
fn particles_starting_outside_the_container_are_refused_and_strays_brought_inside() {
    let env = r#"<Environment Width="10" Height="10" Depth="10"/>"#;
    let xml = format!(
        r#"<Scene Frames="1">{env}
        <Fluid Name="strays"><Particles>30 5 0  0 -20 0  0 5 -40  -9 50 9</Particles></Fluid></Scene>"#
    );
    // A scene file's particles must start inside: the parser refuses these.
    let e = parse_scene_str(&xml, Path::new("extreme.scene")).unwrap_err();
    assert!(
        e.to_string()
            .contains("4 of 4 particles start outside the container"),
        "{e}"
    );
    // Built in code, the same strays are brought inside by the walls.
    let mut scene = parse_scene_str(&xml.replace(env, ""), Path::new("extreme.scene")).unwrap();
    scene.environment = Some(common::container(10.0, 10.0, 10.0));
    let w = World::from_scene(scene, Default::default()).unwrap();
    for b in backends() {
        let s = run(&w, b, 1);
        for p in &s.positions {
            assert!(
                p[0].abs() <= 5.0 && p[1] >= 0.0 && p[1] <= 10.0 && p[2].abs() <= 5.0,
                "{b:?}: {p:?} outside"
            );
        }
    }
}

#[test]
fn one_substep_and_a_thousand_substeps_a_frame() {
    let xml = format!(
        r#"<Scene Frames="2"><Environment Width="20" Height="20" Depth="20"/>
        <Fluid Name="dough" Amplitude="0.5" Viscosity="0.5"><Particles>{}</Particles></Fluid></Scene>"#,
        lattice(64, 1.0, [-2.0, 1.0, -2.0])
    );
    for substeps in [1, 1000] {
        let w = world(&xml, Some(substeps));
        assert_eq!(w.substeps, substeps);
        for b in backends() {
            let s = run(&w, b, 2);
            let m = Measures::of(&w, &s);
            // Two frames of free fall with the floor below: the block has moved down.
            assert!(
                m.centre_of_mass[1] < 2.5,
                "{b:?} at {substeps} substeps: y {}",
                m.centre_of_mass[1]
            );
        }
    }
}

#[test]
fn a_scene_too_large_is_refused_before_allocating_with_the_estimate() {
    let xml = r#"<Scene><Fluid Name="ocean"><Box Min="0 0 0" Max="5000 5000 5000" Spacing="1"/></Fluid></Scene>"#;
    let e = parse_scene_str(xml, Path::new("ocean.scene"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("1.25") && e.contains("e11") || e.contains("125"),
        "no estimate in: {e}"
    );
    assert!(e.contains("ocean.scene:1:"), "no location in: {e}");
}

#[test]
fn a_diverging_run_stops_with_a_clear_error_and_keeps_the_frames_before() {
    // Explicit Euler, no viscosity, very stiff: outside the stable region at 1 substep.
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("boom.scene");
    std::fs::write(
        &scene,
        format!(
            r#"<Scene Frames="200" Substeps="1"><Environment Gravity="0 0 0" Width="1000" Height="1000" Depth="1000"/>
            <Fluid Name="nitro" Amplitude="200" MinimumForce="-1000" MaximumForce="100000" Viscosity="0">
              <Particles>{}</Particles></Fluid></Scene>"#,
            lattice(64, 1.02, [0.0, 500.0, 0.0])
        ),
    )
    .unwrap();
    for b in cli_backends() {
        let out = dir.path().join(b);
        let o = run_cli(b, &out, &scene);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{b}: the run did not stop");
        for want in ["frame ", "nitro", "diverged", "--substeps"] {
            assert!(err.contains(want), "{b}: `{want}` missing in: {err}");
        }
        // Every frame written before is complete and finite.
        let mut frames = 0;
        for entry in std::fs::read_dir(&out).unwrap() {
            let p = entry.unwrap().path();
            if p.extension().is_some_and(|e| e == "sim") {
                let text = std::fs::read_to_string(&p).unwrap();
                assert!(
                    text.trim_end().ends_with("</Frame>"),
                    "{}: truncated",
                    p.display()
                );
                assert!(
                    !text.contains("NaN") && !text.contains("inf"),
                    "{}: non-finite",
                    p.display()
                );
                frames += 1;
            }
        }
        assert!(frames >= 1, "{b}: not even frame 0 was kept");
        assert!(frames < 201, "{b}: every frame was written");
    }
}
