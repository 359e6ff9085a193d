//! Pouring (issue 26): emitters, lifespans, sinks and fields on the CPU backend, with
//! tests that could fail: the birth count against `Rate × t` until `MaxParticles`,
//! births never inside another particle's repulsive core, ids never reused, the same
//! particles from the same seed, a uniform field's `Δv = F t / m`, drag's exponential
//! decay, a vortex's angular momentum, turbulence's zero divergence, lifespans and
//! sinks removing exactly the particles they should, and the scene errors.

use softsub::backend::cpu::CpuSolver;
use softsub::backend::solver::{Snapshot, Solver, SolverOptions};
use softsub::model::emit::{Birth, Emitters};
use softsub::model::fields::curl_noise;
use softsub::model::removal::{Lifespan, Removal};
use softsub::scene::parse_scene_str;
use softsub::world::{World, WorldOptions};
use std::path::Path;

fn solver(text: &str) -> CpuSolver<f32> {
    let scene = parse_scene_str(text, Path::new("t.scene")).unwrap();
    let world = World::from_scene(scene, WorldOptions::default()).unwrap();
    CpuSolver::<f32>::new(world, SolverOptions::default())
}

fn snap(s: &mut CpuSolver<f32>, frame: u32) -> Snapshot {
    s.snapshot_now(frame).unwrap()
}

/// Live ids of a snapshot (every id for a run whose count never changes).
fn ids(s: &Snapshot) -> Vec<u32> {
    match &s.live {
        Some(l) => l.ids.clone(),
        None => (0..s.positions.len() as u32).collect(),
    }
}

const FAST_POUR: &str = r#"<Scene Name="p" FramesPerSecond="24" Substeps="8">
  <Environment Width="4000" Height="400" Depth="400" Gravity="0 0 0"/>
  <Fluid Name="f" MaxParticles="150">
    <Emitter Shape="Disc" Position="0 200 0" Radius="0.5" Direction="1 0 0" Speed="200"
             Rate="100" Seed="5" Start="0.25"/>
  </Fluid>
</Scene>"#;

#[test]
fn count_follows_rate_until_max_particles_and_ids_are_never_reused() {
    let mut s = solver(FAST_POUR);
    let mut seen = std::collections::BTreeSet::new();
    let mut last_max = None;
    for frame in 1..=48u32 {
        s.step_frame(frame).unwrap();
        let sn = snap(&mut s, frame);
        let t = frame as f64 / 24.0;
        let expected = ((100.0 * (t - 0.25)).max(0.0).floor() as usize).min(150);
        let n = sn.positions.len();
        assert!(
            n.abs_diff(expected) <= 1,
            "frame {frame} (t {t:.3}): {n} particles, expected {expected} ± 1"
        );
        let ids = ids(&sn);
        assert!(ids.windows(2).all(|w| w[0] < w[1]), "ids ascend");
        if let Some(m) = last_max {
            assert!(ids.iter().all(|&i| i <= m || !seen.contains(&i)));
        }
        seen.extend(ids.iter().copied());
        last_max = ids.last().copied();
    }
    // 150 live, and (nothing removed) exactly the ids 0..150.
    assert_eq!(seen.len(), 150);
    assert_eq!(seen.iter().copied().max(), Some(149));
}

#[test]
fn the_same_seed_gives_the_same_particles_and_another_seed_others() {
    let run = |text: &str| {
        let mut s = solver(text);
        for f in 1..=12 {
            s.step_frame(f).unwrap();
        }
        snap(&mut s, 12)
    };
    let a = run(FAST_POUR);
    let b = run(FAST_POUR);
    assert_eq!(a, b);
    let c = run(&FAST_POUR.replace("Seed=\"5\"", "Seed=\"6\""));
    assert_eq!(a.positions.len(), c.positions.len());
    assert_ne!(a.positions, c.positions);
}

#[test]
fn births_never_start_inside_another_particles_core() {
    // A crowd of particles 0.6 apart fills the emitter's box; the emitter (minimum
    // distance 1) may only place particles where none is nearer than 1.
    let scene = parse_scene_str(
        r#"<Scene><Fluid Name="f"><Box Min="-2 -2 -2" Max="0 2 2" Spacing="0.6"/>
           <Emitter Shape="Box" Size="6 6 6" Rate="10000" MinimumDistance="1" Seed="9"/>
           </Fluid></Scene>"#,
        Path::new("t.scene"),
    )
    .unwrap();
    let crowd: Vec<[f32; 3]> = scene.fluids[0]
        .positions
        .iter()
        .map(|p| p.map(|c| c as f32))
        .collect();
    let mut e = Emitters::of(&scene);
    let mut out: Vec<Birth> = Vec::new();
    let mut live = vec![crowd.len() as u32];
    e.emit(1.0, &crowd, &mut live, &[None], u64::MAX, &mut out);
    assert!(out.len() > 20, "only {} births found room", out.len());
    let d = |a: [f64; 3], b: [f64; 3]| {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    };
    for (k, b) in out.iter().enumerate() {
        for c in &crowd {
            let c = c.map(|x| x as f64);
            assert!(
                d(b.position, c) >= 1.0,
                "birth {k} at {:?} is {} from {c:?}",
                b.position,
                d(b.position, c)
            );
        }
        for o in &out[..k] {
            assert!(
                d(b.position, o.position) >= 1.0,
                "births {k} and another {}",
                d(b.position, o.position)
            );
        }
    }
    // Some birth went into the crowd's half of the box: a rule that refused every
    // place near the crowd's bounding box would not test the distance.
    assert!(
        out.iter()
            .any(|b| b.position[0] < 0.0 && b.position[0] > -2.5)
    );
}

fn one_particle(field: &str, speed: &str, mass: f64) -> CpuSolver<f32> {
    solver(&format!(
        r#"<Scene FramesPerSecond="24" Substeps="8">
  <Environment Width="1000" Height="1000" Depth="1000" Gravity="0 0 0"/>
  <Fluid Name="f" ParticleMass="{mass}" InitialSpeed="{speed}"><Particles>0 500 0</Particles></Fluid>
  {field}
</Scene>"#
    ))
}

#[test]
fn a_uniform_field_gives_f_t_over_m() {
    let mut s = one_particle(
        r#"<Field Type="Uniform" Magnitude="3" Direction="0 0 1"/>"#,
        "0 0 0",
        0.5,
    );
    for f in 1..=24 {
        s.step_frame(f).unwrap();
    }
    let v = snap(&mut s, 24).velocities[0];
    // Δv = F t / m = 3 × 1 / 0.5 = 6 along z.
    assert!(
        (v[2] - 6.0).abs() < 1e-4 && v[0].abs() < 1e-9 && v[1].abs() < 1e-9,
        "{v:?}"
    );
}

#[test]
fn drag_decays_at_its_rate() {
    let mut s = one_particle(r#"<Field Type="Drag" Magnitude="0.7"/>"#, "5 0 0", 2.0);
    for f in 1..=48 {
        s.step_frame(f).unwrap();
    }
    let v = snap(&mut s, 48).velocities[0][0];
    // Explicit Euler: v_n = v0 (1 − k dt)^n, which is v0 e^{−k t} to a relative
    // n (k dt)² / 2 = 0.26 % at this dt.
    let (k, dt, n) = (0.7f64, 1.0 / 192.0, 384);
    let euler = 5.0 * (1.0 - k * dt).powi(n);
    let exact = 5.0 * (-k * 2.0f64).exp();
    assert!((v - euler).abs() < 1e-4 * euler, "{v} vs Euler {euler}");
    assert!((v - exact).abs() < 3e-3 * exact, "{v} vs e^(-kt) {exact}");
}

#[test]
fn a_vortex_adds_the_angular_momentum_of_its_torque() {
    // Eight particles at rest on a ring of radius 3 about the y axis, far apart (no
    // pair forces): each feels a tangential force of 2, so L_y grows by 8 × 3 × 2 × t
    // (the ring widens a little as they move: less than 1 % in 0.25 s).
    let ring: Vec<String> = (0..8)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 8.0;
            format!("{} 500 {}", 3.0 * a.cos(), 3.0 * a.sin())
        })
        .collect();
    let mut s = solver(&format!(
        r#"<Scene FramesPerSecond="24" Substeps="8">
  <Environment Width="1000" Height="1000" Depth="1000" Gravity="0 0 0"/>
  <Fluid Name="f" InteractionDistance="1.6"><Particles>{}</Particles></Fluid>
  <Field Type="Vortex" Magnitude="2" Position="0 500 0" Direction="0 1 0"/>
</Scene>"#,
        ring.join("  ")
    ));
    for f in 1..=6 {
        s.step_frame(f).unwrap();
    }
    let sn = snap(&mut s, 6);
    let l: f64 = sn
        .positions
        .iter()
        .zip(&sn.velocities)
        .map(|(p, v)| p[2] * v[0] - p[0] * v[2])
        .sum();
    let expected = 8.0 * 3.0 * 2.0 * 0.25;
    assert!(
        (l.abs() - expected).abs() < 0.01 * expected,
        "L_y {l}, expected ±{expected}"
    );
    // Every particle turns the same way about the axis.
    let signs: Vec<f64> = sn
        .positions
        .iter()
        .zip(&sn.velocities)
        .map(|(p, v)| (p[2] * v[0] - p[0] * v[2]).signum())
        .collect();
    assert!(signs.iter().all(|&x| x == signs[0]));
}

#[test]
fn turbulence_is_divergence_free() {
    let h = 1e-4;
    let mut worst: f64 = 0.0;
    let mut scale: f64 = 0.0;
    let mut r = softsub::scene::generate::SplitMix64::new(11);
    for _ in 0..200 {
        let p = [0, 1, 2].map(|_| 20.0 * r.next_f64() - 10.0);
        let mut div = 0.0;
        for a in 0..3 {
            let mut hi = p;
            let mut lo = p;
            hi[a] += h;
            lo[a] -= h;
            let d = (curl_noise(hi)[a] - curl_noise(lo)[a]) / (2.0 * h);
            div += d;
            scale = scale.max(d.abs());
        }
        worst = worst.max(div.abs());
    }
    // Central differences of step h: an O(h²) error on derivatives of order 1–10.
    assert!(scale > 0.5, "the field varies (largest ∂F/∂x {scale})");
    assert!(
        worst < 1e-5 * scale.max(1.0),
        "divergence up to {worst}, derivatives up to {scale}"
    );
}

#[test]
fn a_lifespan_removes_each_particle_at_its_age() {
    let text = r#"<Scene FramesPerSecond="24" Substeps="8">
  <Environment Width="1000" Height="1000" Depth="1000" Gravity="0 0 0"/>
  <Fluid Name="f" Lifespan="0.5" LifespanSpread="0.3" LifespanSeed="4">
    <Box Min="0 500 0" Max="36 500 0" Spacing="4"/>
  </Fluid>
</Scene>"#;
    let mut s = solver(text);
    let rule = Lifespan {
        mean: 0.5,
        spread: 0.3,
        seed: 4,
    };
    let dt = 1.0 / 192.0;
    let mut removed_some = false;
    for frame in 1..=24u32 {
        s.step_frame(frame).unwrap();
        let got = ids(&snap(&mut s, frame));
        // Removed at the first substep start s dt >= its lifespan; frame n ran the
        // substeps starting at 0 .. 8n − 1.
        let last_start = (8 * frame - 1) as f64 * dt;
        let expected: Vec<u32> = (0..10)
            .filter(|&id| Removal::lifespan(&rule, id) > last_start)
            .collect();
        assert_eq!(got, expected, "frame {frame}");
        removed_some |= got.len() < 10 && !got.is_empty();
    }
    assert!(
        removed_some,
        "the spread spaces the removals over several frames"
    );
}

#[test]
fn a_sink_removes_exactly_the_particles_inside_it() {
    // A 6 × 6 lattice 2 apart (beyond every interaction), at rest, no gravity; a sphere
    // sink of radius 4.5 about (5, 5): the 16 particles within it go at the first
    // substep, the others stay where they are.
    let text = r#"<Scene FramesPerSecond="24" Substeps="8">
  <Environment Width="1000" Height="1000" Depth="1000" Gravity="0 0 0"/>
  <Fluid Name="f"><Box Min="0 500 0" Max="10 510 0" Spacing="2"/></Fluid>
  <Sink Shape="Sphere" Position="5 505 0" Radius="4.5"/>
</Scene>"#;
    let mut s = solver(text);
    let before = snap(&mut s, 0);
    s.step_frame(1).unwrap();
    let after = snap(&mut s, 1);
    let inside =
        |p: [f64; 3]| (p[0] - 5.0).powi(2) + (p[1] - 505.0).powi(2) + p[2].powi(2) <= 4.5 * 4.5;
    let expected: Vec<u32> = (0..before.positions.len() as u32)
        .filter(|&i| !inside(before.positions[i as usize]))
        .collect();
    assert_eq!(before.positions.len() - expected.len(), 16);
    assert_eq!(ids(&after), expected);
    for (k, &i) in ids(&after).iter().enumerate() {
        assert_eq!(after.positions[k], before.positions[i as usize]);
    }
}

#[test]
fn scene_errors_name_the_place_the_value_and_the_rule() {
    let err = |body: &str| {
        let text = format!(
            "<Scene>\n<Fluid Name=\"f\">\n{body}\n</Fluid>\n<Object Name=\"o\" Shape=\"Sphere\" Radius=\"1\"/>\n</Scene>"
        );
        parse_scene_str(&text, Path::new("s.scene"))
            .unwrap_err()
            .to_string()
    };
    let e = err(r#"<Emitter Rate="-3"/>"#);
    assert!(
        e.starts_with("s.scene:3:") && e.contains("\"-3\"") && e.contains(">= 0"),
        "{e}"
    );
    let e = err(r#"<Emitter Rate="3" Direction="0 0 0"/>"#);
    assert!(
        e.contains("s.scene:3:") && e.contains("Direction") && e.contains("not be 0 0 0"),
        "{e}"
    );
    let e = err(r#"<Emitter Rate="3" Start="2" End="1"/>"#);
    assert!(e.contains("End") && e.contains("> Start (2)"), "{e}");
    let e = err(r#"<Emitter Rate="3" Shape="Point" Radius="1"/>"#);
    assert!(e.contains("Radius") && e.contains("does not apply"), "{e}");
    let e = err(r#"<Emitter/>"#);
    assert!(e.contains("Rate") && e.contains("missing required"), "{e}");
    let scene = |extra: &str| {
        let text = format!(
            "<Scene>\n<Fluid Name=\"f\"/>\n<Object Name=\"o\" Shape=\"Sphere\" Radius=\"1\"/>\n{extra}\n</Scene>"
        );
        parse_scene_str(&text, Path::new("s.scene"))
            .unwrap_err()
            .to_string()
    };
    let e = scene(r#"<Sink Fluids="f g"/>"#);
    assert!(
        e.contains("s.scene:4:") && e.contains("`g` is not a declared Fluid"),
        "{e}"
    );
    let e = scene(r#"<Sink Fluids="o"/>"#);
    assert!(e.contains("`o` is an Object"), "{e}");
    let e = scene(r#"<Field Type="Wind"/>"#);
    assert!(
        e.contains("Type") && e.contains("one of Uniform, Air"),
        "{e}"
    );
    let e = scene(r#"<Field Type="Drag" Speed="3"/>"#);
    assert!(
        e.contains("Speed") && e.contains("only with Type Air"),
        "{e}"
    );
    let e = scene(r#"<Field Type="Uniform" Falloff="2"/>"#);
    assert!(
        e.contains("Falloff") && e.contains("only with MaxDistance"),
        "{e}"
    );
    let e = scene(r#"<Field Type="Uniform" Affects="f x"/>"#);
    assert!(e.contains("`x` is not a declared Fluid or Object"), "{e}");
}

#[test]
fn the_shipped_pouring_scenes_load_and_pour() {
    for name in ["pour", "windy"] {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("scenes/{name}.scene"));
        let scene = softsub::scene::load_scene(&path).unwrap();
        let world = World::from_scene(scene, WorldOptions::default()).unwrap();
        let mut s = CpuSolver::<f32>::new(world, SolverOptions::default());
        s.step_frame(1).unwrap();
        s.step_frame(2).unwrap();
        let sn = snap(&mut s, 2);
        assert!(sn.positions.iter().flatten().all(|x| x.is_finite()));
        if name == "pour" {
            // 50 a second: 4 by t = 2/24 s.
            let n = sn
                .live
                .as_ref()
                .map_or(0, |l| l.entities.iter().filter(|&&e| e == 0).count());
            assert!(n.abs_diff(4) <= 1, "{n} honey particles at frame 2");
        }
    }
}

/// A nozzle with no room for its rate: each birth waits until the one before it has
/// moved its `MinimumDistance` away (at 1 length/s, one a second, against a rate of 100
/// a second), so births are owed when the emitter's `End` (1 s) comes. None is born at a
/// substep that starts after `End`: the count stops there, far below `Rate × (End −
/// Start)`, and the last birth is no later than `End`.
#[test]
fn an_emitter_pours_nothing_after_its_end() {
    let text = r#"<Scene Name="p" FramesPerSecond="24" Substeps="8">
  <Environment Width="400" Height="400" Depth="400" Gravity="0 0 0"/>
  <Fluid Name="f" InteractionDistance="0.1" FiniteDistance="0.05">
    <Emitter Shape="Point" Position="0 100 0" Direction="1 0 0" Speed="10"
             MinimumDistance="1" Rate="100" Seed="3" Start="0" End="1"/>
  </Fluid>
</Scene>"#;
    let mut s = solver(text);
    let mut counts = Vec::new();
    for frame in 1..=72u32 {
        s.step_frame(frame).unwrap();
        counts.push(snap(&mut s, frame).positions.len());
    }
    // By End (frame 24): about 10 a second get room (1 length at 10 length/s).
    let at_end = counts[23];
    assert!(
        (8..=30).contains(&at_end),
        "births by End: {at_end} (about 10 have room; the rate owes 100): {counts:?}"
    );
    assert!(
        counts[24..].iter().all(|&n| n == counts[24]) && counts[24] <= at_end + 1,
        "births after End (frame 24): {counts:?}"
    );
}

/// `run`'s closing line counts a pouring run's work by frame: particle-substeps/s ×
/// seconds is the substeps × the sum of the frames' counts (each frame at the count it
/// ends with), not the start's count (none here) times the frames.
#[test]
fn the_run_s_rate_counts_the_particles_each_frame_has() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("p.scene");
    let text = FAST_POUR.replace(r#"Substeps="8">"#, r#"Substeps="8" Frames="40">"#);
    std::fs::write(&scene, &text).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_softsub"))
        .args(["run", "--backend", "cpu", "--format", "sim", "--out"])
        .arg(dir.path().join("out"))
        .arg(&scene)
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let mut s = solver(&text);
    let mut frames = 0.0;
    for frame in 1..=40u32 {
        s.step_frame(frame).unwrap();
        frames += snap(&mut s, frame).positions.len() as f64;
    }
    let line = out
        .lines()
        .find(|l| l.contains("particle-substeps/s"))
        .unwrap_or_else(|| panic!("no closing line in {out}"));
    // `… in T s: R particle-substeps/s…`
    let (head, tail) = line.split_once(" s: ").unwrap();
    let t: f64 = head.rsplit(' ').next().unwrap().parse().unwrap();
    let r: f64 = tail.split(' ').next().unwrap().parse().unwrap();
    let want = 8.0 * frames;
    // T is printed to 0.01 s, R to 4 digits.
    let tol = want * (0.006 / t.max(0.01) + 1e-3);
    assert!(
        frames > 1000.0 && (r * t - want).abs() <= tol,
        "rate {r} × {t} s = {} particle-substeps, the frames' counts give {want}: {line}",
        r * t
    );
}
