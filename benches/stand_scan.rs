//! Calibrates `softsub check`'s "will it stand" estimate
//! ([`softsub::analysis::standing`]): runs blocks of several substances, packings and
//! heights on the floor for 3 s each and compares what stood with what the estimate
//! says.
//!
//! `cargo bench --bench stand_scan [-- --quick]` (`--quick`: two heights instead of
//! three). A block is `10 × H × 6` lattice sites of spacing 1 (cubic) or a face-centred
//! cubic block of the same footprint and height with nearest neighbours 1 apart, jitter
//! 0.02, in a container wide enough never to touch it. It *stood* when the
//! 95th-percentile height of its particles at 3 s is at least 0.85 of that at frame 0
//! (the figure scenes' rule, issue "the thesis's figures"). Each run takes the scene's
//! substeps or the stability rule's, whichever is larger, so that a divergence is not
//! read as a slump. Prints a Markdown table and the hit rate.
//!
//! One block, traced (for looking into a case): `STAND_ONE=<substance index>,<fcc 0|1>,<layers>`,
//! with `STAND_TRACE=1` (height, width and mean v² every 6 frames), `STAND_FLUID='<Fluid
//! attributes>'` (another substance), `STAND_SUBSTEPS=N`, `STAND_GRAVITY='x y z'`.

use softsub::analysis::stability::assess;
use softsub::analysis::standing::{self, Verdict};
use softsub::backend::solver::{Backend, SolverOptions};
use softsub::scene::generate::SplitMix64;
use softsub::scene::parse_scene_str;
use softsub::world::{World, WorldOptions};
use std::path::Path;

/// Seconds each block runs.
const SECONDS: u32 = 3;
/// The height kept that counts as standing (dimensionless).
const KEPT: f64 = 0.85;

/// The substances: a label and the `<Fluid>` attributes.
const SUBSTANCES: &[(&str, &str)] = &[
    (
        "fig503 wall before (A 3, max 25, reach 1.8, viscosity 1.2)",
        r#"InteractionDistance="1.8" Amplitude="3" FiniteDistance="1" MinimumForce="-3" MaximumForce="25" Viscosity="1.2""#,
    ),
    (
        "A 3, max 200, reach 1.8, viscosity 1.2",
        r#"InteractionDistance="1.8" Amplitude="3" FiniteDistance="1" MinimumForce="-3" MaximumForce="200" Viscosity="1.2""#,
    ),
    (
        "A 30, max 300, reach 1.8, viscosity 1.2",
        r#"InteractionDistance="1.8" Amplitude="30" FiniteDistance="1" MinimumForce="-30" MaximumForce="300" Viscosity="1.2""#,
    ),
    (
        "fig505 jelly before (A 4, max 30, reach 2, viscosity 1.5)",
        r#"InteractionDistance="2" Amplitude="4" FiniteDistance="1" MinimumForce="-4" MaximumForce="30" Viscosity="1.5""#,
    ),
    (
        "slump dough (A 20, max 400, reach 1.6, viscosity 2)",
        r#"InteractionDistance="1.6" Amplitude="20" FiniteDistance="1" MinimumForce="-20" MaximumForce="400" Viscosity="2""#,
    ),
    (
        "A 10, max 100, reach 1.8, viscosity 3",
        r#"InteractionDistance="1.8" Amplitude="10" FiniteDistance="1" MinimumForce="-10" MaximumForce="100" Viscosity="3""#,
    ),
    (
        "A 30, max 300, reach 1.8, viscosity 5",
        r#"InteractionDistance="1.8" Amplitude="30" FiniteDistance="1" MinimumForce="-30" MaximumForce="300" Viscosity="5""#,
    ),
    (
        "A 30, max 300, reach 2.2, viscosity 5",
        r#"InteractionDistance="2.2" Amplitude="30" FiniteDistance="1" MinimumForce="-30" MaximumForce="300" Viscosity="5""#,
    ),
    (
        "A 100, max 1000, reach 1.8, viscosity 3",
        r#"InteractionDistance="1.8" Amplitude="100" FiniteDistance="1" MinimumForce="-100" MaximumForce="1000" Viscosity="3""#,
    ),
    (
        "A 100, max 1000, reach 1.8, viscosity 8",
        r#"InteractionDistance="1.8" Amplitude="100" FiniteDistance="1" MinimumForce="-100" MaximumForce="1000" Viscosity="8""#,
    ),
    (
        "A 400, max 4000, reach 1.8, viscosity 8",
        r#"InteractionDistance="1.8" Amplitude="400" FiniteDistance="1" MinimumForce="-400" MaximumForce="4000" Viscosity="8""#,
    ),
];

/// The block's particles as `<Particles>` text: `nx × ny × nz` cubic sites of spacing 1,
/// or face-centred cubic sites (cubic cell √2, nearest neighbours 1) filling the same
/// box, jittered by up to 0.02 per axis (SplitMix64), bottom layer at y = 0.02 (on the floor, so that it does not fall onto it).
fn block(fcc: bool, nx: usize, ny: usize, nz: usize) -> Vec<[f64; 3]> {
    let mut rng = SplitMix64::new(11);
    let mut jitter = move || rng.next_f64() * 0.04 - 0.02;
    let (w, h, d) = ((nx - 1) as f64, (ny - 1) as f64, (nz - 1) as f64);
    let mut out = Vec::new();
    let (cell, basis): (f64, &[[f64; 3]]) = if fcc {
        (
            std::f64::consts::SQRT_2,
            &[
                [0.0, 0.0, 0.0],
                [0.5, 0.5, 0.0],
                [0.5, 0.0, 0.5],
                [0.0, 0.5, 0.5],
            ],
        )
    } else {
        (1.0, &[[0.0, 0.0, 0.0]])
    };
    let n = |len: f64| (len / cell).floor() as i64 + 1;
    for k in 0..n(d) {
        for j in 0..n(h) {
            for i in 0..n(w) {
                for b in basis {
                    let p = [
                        (i as f64 + b[0]) * cell,
                        (j as f64 + b[1]) * cell,
                        (k as f64 + b[2]) * cell,
                    ];
                    if p[0] <= w + 1e-9 && p[1] <= h + 1e-9 && p[2] <= d + 1e-9 {
                        out.push([
                            p[0] - w / 2.0 + jitter(),
                            p[1] + 0.02 + jitter(),
                            p[2] - d / 2.0 + jitter(),
                        ]);
                    }
                }
            }
        }
    }
    out
}

fn scene(fluid: &str, points: &[[f64; 3]], substeps: u32) -> String {
    let text: Vec<String> = points
        .iter()
        .map(|p| format!("{:.4} {:.4} {:.4}", p[0], p[1], p[2]))
        .collect();
    format!(
        r#"<Scene Name="stand" FramesPerSecond="24" Frames="{}" Substeps="{substeps}">
  <Environment Width="80" Height="120" Depth="80" Gravity="{gravity}"/>
  <Fluid Name="block" {fluid} ParticleSize="1" NumberOfParticles="{}">
    <Particles>{}</Particles>
  </Fluid>
</Scene>"#,
        SECONDS * 24,
        points.len(),
        text.join("  "),
        gravity = std::env::var("STAND_GRAVITY").unwrap_or_else(|_| "0 -9.81 0".into()),
    )
}

/// The 95th-percentile height of `points`.
fn top(points: &[[f64; 3]]) -> f64 {
    let mut y: Vec<f64> = points.iter().map(|p| p[1]).collect();
    y.sort_by(f64::total_cmp);
    y[(y.len() * 95 / 100).min(y.len() - 1)]
}

/// Runs one block; returns (the estimate's ratio, substeps used, height kept, diverged).
fn run(fluid: &str, fcc: bool, layers: usize) -> (f64, f64, Verdict, u32, f64, bool) {
    let points = block(fcc, 10, layers, 6);
    let path = Path::new("stand_scan.scene");
    let load = |substeps| {
        let desc = parse_scene_str(&scene(fluid, &points, substeps), path).expect("scan scene");
        World::from_scene(desc, WorldOptions::default()).expect("scan world")
    };
    let probe = load(8);
    let est = standing::assess(&probe);
    let ratio = est.first().map_or(f64::INFINITY, |s| s.ratio());
    let shear = est.first().map_or(f64::INFINITY, |s| s.shear_ratio());
    let verdict = est.first().map_or(Verdict::Stands, |s| s.verdict());
    let substeps = std::env::var("STAND_SUBSTEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| assess(&probe).suggested_substeps.max(8));
    let world = load(substeps);
    let h0 = top(&points);
    let options = SolverOptions {
        backend: Backend::Cpu,
        ..Default::default()
    };
    let mut solver = softsub::backend::factory::create_solver(world, options).expect("cpu solver");
    let trace = std::env::var_os("STAND_TRACE").is_some();
    for f in 1..=SECONDS * 24 {
        if solver.step_frame(f).is_err() {
            return (ratio, shear, verdict, substeps, 0.0, true);
        }
        if trace && f % 6 == 0 {
            let s = solver.snapshot_now(f).expect("snapshot");
            let mut x: Vec<f64> = s.positions.iter().map(|p| p[0]).collect();
            x.sort_by(f64::total_cmp);
            let ke: f64 = s
                .velocities
                .iter()
                .map(|v| v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
                .sum::<f64>()
                / x.len() as f64;
            eprintln!(
                "  frame {f}: top {:.2} (start {h0:.2}), x 5-95 % {:.2}..{:.2}, mean v² {ke:.3e}",
                top(&s.positions),
                x[x.len() / 20],
                x[x.len() * 19 / 20]
            );
        }
    }
    let snap = solver.snapshot_now(SECONDS * 24).expect("snapshot");
    (
        ratio,
        shear,
        verdict,
        substeps,
        top(&snap.positions) / h0,
        false,
    )
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let heights: &[usize] = if quick { &[6, 16] } else { &[5, 10, 20] };
    if let Ok(one) = std::env::var("STAND_ONE") {
        // `STAND_ONE=<substance index>,<fcc 0|1>,<layers>`: one block, traced.
        let v: Vec<usize> = one.split(',').filter_map(|t| t.parse().ok()).collect();
        if let [i, fcc, layers] = v[..] {
            let fluid = std::env::var("STAND_FLUID").unwrap_or_else(|_| SUBSTANCES[i].1.into());
            println!("{:?}", run(&fluid, fcc == 1, layers));
        }
        return;
    }
    println!(
        "| substance | packing | layers | strength / weight | shear strength / weight | says | substeps | height kept at {SECONDS} s | stood | right |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let (mut right, mut total) = (0, 0);
    let (mut false_stand, mut false_slump, mut marginal) = (0, 0, 0);
    for (label, fluid) in SUBSTANCES {
        for fcc in [false, true] {
            for &layers in heights {
                let (ratio, shear, verdict, substeps, kept, diverged) = run(fluid, fcc, layers);
                let says = verdict != Verdict::Slumps;
                let stood = !diverged && kept >= KEPT;
                total += 1;
                if verdict == Verdict::Marginal {
                    marginal += 1;
                } else if says == stood {
                    right += 1;
                } else if says {
                    false_stand += 1;
                } else {
                    false_slump += 1;
                }
                println!(
                    "| {label} | {} | {layers} | {ratio:.2} | {shear:.3} | {} | {substeps} | {} | {} | {} |",
                    if fcc { "fcc" } else { "cubic" },
                    match verdict {
                        Verdict::Stands => "stands",
                        Verdict::Marginal => "marginal",
                        Verdict::Slumps => "slumps",
                    },
                    if diverged {
                        "diverged".to_string()
                    } else {
                        format!("{kept:.2}")
                    },
                    if stood { "yes" } else { "no" },
                    if verdict == Verdict::Marginal {
                        "—"
                    } else if says == stood {
                        "yes"
                    } else {
                        "**no**"
                    }
                );
            }
        }
    }
    let decided = total - marginal;
    println!(
        "\n{total} blocks, {marginal} marginal; of the {decided} decided, right {right} ({:.0} %); said stands but slumped: {false_stand}; said slumps but stood: {false_slump}",
        100.0 * right as f64 / decided.max(1) as f64
    );
}
