//! The tradeoff measurement on a small scene: the error falls with the substeps, coarse
//! tables are worse than fine ones, the reference has zero error against itself, the
//! CSV and the SVG are written, and an unstable setting is a row, not a panic.

use softsub::analysis::tradeoff::report::{Outcome, TradeoffReport};
use softsub::analysis::tradeoff::runner::run_tradeoff_scene;
use softsub::analysis::tradeoff::settings::TradeoffGrid;
use softsub::backend::solver::{Backend, Precision};
use softsub::model::forces::ForceEval;
use softsub::scene::{SceneDesc, parse_scene_str};
use softsub::world::Integrator;
use std::path::Path;

/// 216 particles of a viscous Lennard-Jones jelly in a box, falling under gravity.
const JELLY: &str = r#"<Scene Name="jelly" FramesPerSecond="24" Frames="4" Substeps="8">
  <Environment Width="12" Height="12" Depth="12" Reflective="true"
               NormalAttenuation="0.5" TangentAttenuation="0.9" Gravity="0 -9.81 0"/>
  <Fluid Name="jelly" InteractionDistance="1.6" Amplitude="2" FiniteDistance="1"
         MinimumForce="-2" MaximumForce="20" Viscosity="0.5" InitialSpeed="0 0 0"
         ParticleSize="1" Colour="1 0.7 0.1">
    <Box Min="-2.5 1 -2.5" Max="2.5 6 2.5" Spacing="1" Jitter="0.1" Seed="3"/>
  </Fluid>
</Scene>"#;

fn jelly() -> SceneDesc {
    parse_scene_str(JELLY, Path::new("jelly.scene")).expect("the test scene parses")
}

/// The jelly made stiff and barely damped: 1 substep per frame is far outside the
/// stable region.
fn stiff() -> SceneDesc {
    let mut s = jelly();
    let f = &mut s.fluids[0];
    f.function.shape = softsub::scene::FunctionShape::LennardJones {
        amplitude: 200.0,
        finite_distance: 1.0,
    };
    f.function.maximum_force = 2000.0;
    f.function.minimum_force = -200.0;
    f.viscosity = 0.01;
    s
}

fn grid(substeps: &[u32], tables: &[ForceEval], precision: Precision) -> TradeoffGrid {
    TradeoffGrid {
        substeps: substeps.to_vec(),
        tables: tables.to_vec(),
        precisions: vec![precision],
        integrators: vec![Integrator::SemiImplicit],
        backends: vec![Backend::Cpu],
        reference_substeps: Some(64),
        horizon_frames: 3,
    }
}

fn error_of(r: &TradeoffReport, substeps: u32, table: ForceEval) -> f64 {
    let row = r
        .rows
        .iter()
        .find(|x| x.setting.substeps == substeps && x.setting.table == table)
        .expect("row present");
    assert_eq!(row.outcome, Outcome::Stable, "{}", row.setting);
    row.error.expect("stable rows have an error")
}

#[test]
fn error_falls_with_substeps() {
    let scene = jelly();
    assert!((100..=300).contains(&scene.fluid_particle_count()));
    for integrator in [Integrator::Explicit, Integrator::SemiImplicit] {
        let mut g = grid(&[4, 8, 16], &[ForceEval::Analytic], Precision::F64);
        g.integrators = vec![integrator];
        let r = run_tradeoff_scene(&scene, &g, 3).unwrap();
        let e: Vec<f64> = [4, 8, 16]
            .iter()
            .map(|&s| error_of(&r, s, ForceEval::Analytic))
            .collect();
        assert!(
            e[0] > e[1] && e[1] > e[2],
            "{integrator}: error should fall with substeps, got {e:?}\n{}",
            r.table()
        );
        // First order: halving dt roughly halves the error (the reference at 64 takes
        // its share), so at least a factor 1.3 per doubling.
        assert!(e[0] > 1.3 * e[1], "{integrator}: {e:?}");
    }
}

#[test]
fn coarse_tables_are_worse_than_fine_ones() {
    let g = grid(
        &[16],
        &[ForceEval::Table(64), ForceEval::Table(4096)],
        Precision::F64,
    );
    let r = run_tradeoff_scene(&jelly(), &g, 3).unwrap();
    let coarse = error_of(&r, 16, ForceEval::Table(64));
    let fine = error_of(&r, 16, ForceEval::Table(4096));
    assert!(
        coarse > fine,
        "table 64 error {coarse} should exceed table 4096 error {fine}\n{}",
        r.table()
    );
}

#[test]
fn reference_has_zero_error_against_itself() {
    let mut g = grid(&[8], &[ForceEval::Analytic], Precision::F64);
    g.reference_substeps = Some(8);
    let r = run_tradeoff_scene(&jelly(), &g, 3).unwrap();
    assert_eq!(r.rows.len(), 1);
    assert_eq!(r.rows[0].setting, r.reference);
    assert_eq!(r.rows[0].error, Some(0.0));
    assert_eq!(r.rows[0].energy_drift, Some(0.0));
    assert_eq!(r.rows[0].com_drift, Some(0.0));
}

#[test]
fn csv_and_svg_are_written() {
    let mut g = grid(
        &[2, 8],
        &[ForceEval::Table(64), ForceEval::Analytic],
        Precision::F32,
    );
    g.backends = vec![Backend::Cpu, Backend::Gpu];
    g.reference_substeps = Some(16);
    let r = run_tradeoff_scene(&jelly(), &g, 2).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("t.csv");
    r.write_csv_file(&csv).unwrap();
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for col in [
        "substeps",
        "table",
        "precision",
        "integrator",
        "backend",
        "seconds",
        "error",
        "energy_drift",
        "com_drift",
        "stable",
    ] {
        assert!(
            header.contains(&col),
            "column {col} missing from {header:?}"
        );
    }
    assert_eq!(lines.count(), r.rows.len());
    // GPU rows: unavailable (no backend yet) or measured, never a crash.
    for row in r.rows.iter().filter(|x| x.setting.backend == Backend::Gpu) {
        if let Outcome::Unavailable { reason } = &row.outcome {
            assert!(!reason.is_empty());
        }
    }
    let front = r.pareto_front();
    assert!(!front.is_empty());
    let svg = dir.path().join("t.svg");
    r.plot_svg(&svg).unwrap();
    let s = std::fs::read_to_string(&svg).unwrap();
    assert!(s.starts_with("<svg") || s.contains("<svg"));
    assert_eq!(s.matches("<!-- pareto:").count(), front.len());
    assert!(
        s.to_ascii_uppercase().contains("#DC143C"),
        "Pareto markers (crimson) missing"
    );
}

#[test]
fn unstable_setting_is_a_row_not_a_panic() {
    let mut g = grid(&[1, 64], &[ForceEval::Analytic], Precision::F32);
    g.integrators = vec![Integrator::Explicit];
    g.reference_substeps = Some(256);
    let r = run_tradeoff_scene(&stiff(), &g, 6).unwrap();
    let one = &r.rows[0];
    assert_eq!(one.setting.substeps, 1);
    assert!(
        matches!(one.outcome, Outcome::Unstable { .. }),
        "1 substep on the stiff scene should be unstable:\n{}",
        r.table()
    );
    assert!(!r.pareto_front().contains(&0));
    let mut out = Vec::new();
    r.write_csv(&mut out).unwrap();
    assert!(String::from_utf8(out).unwrap().contains(",false,unstable,"));
}
