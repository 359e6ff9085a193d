//! A trade-off's results: [`TradeoffRow`]s with their [`Outcome`], and the
//! [`TradeoffReport`] with its table, CSV, Pareto front and SVG plot.

use std::io::Write;
use std::path::Path;

use super::settings::{Setting, TradeoffError, backend_name};

/// How a row ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Ran every frame.
    Stable,
    /// Diverged at `frame`.
    Unstable { frame: u32, reason: String },
    /// Could not run here.
    Unavailable { reason: String },
}

impl Outcome {
    pub fn label(&self) -> &'static str {
        match self {
            Outcome::Stable => "ok",
            Outcome::Unstable { .. } => "unstable",
            Outcome::Unavailable { .. } => "unavailable",
        }
    }
    pub fn reason(&self) -> &str {
        match self {
            Outcome::Stable => "",
            Outcome::Unstable { reason, .. } | Outcome::Unavailable { reason } => reason,
        }
    }
}

/// One measured setting.
#[derive(Debug, Clone, PartialEq)]
pub struct TradeoffRow {
    pub setting: Setting,
    pub outcome: Outcome,
    /// Solver wall time (seconds) until the end or the divergence; `None` if unavailable.
    pub seconds: Option<f64>,
    /// Short-horizon RMS position error (rest spacings); `None` unless stable.
    pub error: Option<f64>,
    /// Energy difference against the reference (per particle, in `ε`); `None` unless stable.
    pub energy_drift: Option<f64>,
    /// Centre-of-mass difference against the reference (rest spacings); `None` unless stable.
    pub com_drift: Option<f64>,
}

impl TradeoffRow {
    pub fn stable(&self) -> bool {
        self.outcome == Outcome::Stable
    }
}

/// The whole measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct TradeoffReport {
    pub scene: String,
    pub particles: usize,
    pub frames: u32,
    pub horizon_frames: u32,
    /// Rest spacing `r₀` (length): the unit of `error` and `com_drift`.
    pub rest_spacing: f64,
    /// `N ε` (energy): the unit of `energy_drift`.
    pub energy_unit: f64,
    pub reference: Setting,
    /// Wall time of the reference run (seconds).
    pub reference_seconds: f64,
    pub rows: Vec<TradeoffRow>,
}

fn opt(x: Option<f64>) -> String {
    x.map(|v| format!("{v:.6e}")).unwrap_or_default()
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Marker colour of the Pareto front in the SVG (crimson).
pub const PARETO_COLOUR: (u8, u8, u8) = (220, 20, 60);

impl TradeoffReport {
    /// Indices of the stable rows on the Pareto front (no other stable row is both at
    /// least as fast and at least as accurate, and better in one), fastest first.
    pub fn pareto_front(&self) -> Vec<usize> {
        let pts: Vec<(usize, f64, f64)> = self
            .rows
            .iter()
            .enumerate()
            .filter_map(|(i, r)| match (r.stable(), r.seconds, r.error) {
                (true, Some(t), Some(e)) => Some((i, t, e)),
                _ => None,
            })
            .collect();
        let mut front: Vec<(usize, f64)> = pts
            .iter()
            .filter(|&&(i, t, e)| {
                !pts.iter()
                    .any(|&(j, t2, e2)| j != i && t2 <= t && e2 <= e && (t2 < t || e2 < e))
            })
            .map(|&(i, t, _)| (i, t))
            .collect();
        front.sort_by(|a, b| a.1.total_cmp(&b.1));
        front.into_iter().map(|(i, _)| i).collect()
    }

    /// The CSV header.
    pub const CSV_HEADER: &'static str = "substeps,table,precision,integrator,backend,seconds,error,energy_drift,com_drift,stable,status,pareto,reason";

    /// Writes one line per row; see [`Self::CSV_HEADER`]. Empty fields where a value
    /// was not measured.
    pub fn write_csv(&self, out: &mut impl Write) -> std::io::Result<()> {
        writeln!(out, "{}", Self::CSV_HEADER)?;
        let front = self.pareto_front();
        for (i, r) in self.rows.iter().enumerate() {
            let s = &r.setting;
            writeln!(
                out,
                "{},{},{},{},{},{},{},{},{},{},{},{},{}",
                s.substeps,
                s.table,
                s.precision,
                s.integrator,
                backend_name(s.backend),
                opt(r.seconds),
                opt(r.error),
                opt(r.energy_drift),
                opt(r.com_drift),
                r.stable(),
                r.outcome.label(),
                front.contains(&i),
                csv_field(r.outcome.reason())
            )?;
        }
        Ok(())
    }

    /// [`Self::write_csv`] into a file, by [`crate::host::files::write_user_file`]'s
    /// convention (atomic for a regular file, through a device or FIFO, a symlink kept).
    pub fn write_csv_file(&self, path: &Path) -> Result<(), TradeoffError> {
        crate::host::files::write_user_file(path, |mut w| self.write_csv(&mut w))
            .map(|_| ())
            .map_err(|source| TradeoffError::Io {
                path: path.display().to_string(),
                source,
            })
    }

    /// A plain-text table of every row.
    pub fn table(&self) -> String {
        let mut s = format!(
            "scene `{}`: {} particles, {} frames; error = RMS position over frames 1..={} in rest spacings ({:.4}); energy in N eps ({:.4e}); reference: {} ({:.3} s)\n",
            self.scene,
            self.particles,
            self.frames,
            self.horizon_frames,
            self.rest_spacing,
            self.energy_unit,
            self.reference,
            self.reference_seconds
        );
        s += &format!(
            "{:>8} {:>8} {:>4} {:>13} {:>4} {:>10} {:>10} {:>10} {:>10} {:>11}  {}\n",
            "substeps",
            "table",
            "prec",
            "integrator",
            "back",
            "seconds",
            "error",
            "energy",
            "com",
            "status",
            "note"
        );
        let front = self.pareto_front();
        for (i, r) in self.rows.iter().enumerate() {
            let st = &r.setting;
            let f = |x: Option<f64>| x.map(|v| format!("{v:.3e}")).unwrap_or_else(|| "-".into());
            let note = match &r.outcome {
                Outcome::Stable if front.contains(&i) => "pareto".to_string(),
                Outcome::Stable => String::new(),
                Outcome::Unstable { frame, reason } => format!("frame {frame}: {reason}"),
                Outcome::Unavailable { reason } => reason.clone(),
            };
            s += &format!(
                "{:>8} {:>8} {:>4} {:>13} {:>4} {:>10} {:>10} {:>10} {:>10} {:>11}  {}\n",
                st.substeps,
                st.table.to_string(),
                st.precision.to_string(),
                st.integrator.to_string(),
                backend_name(st.backend),
                f(r.seconds),
                f(r.error),
                f(r.energy_drift),
                f(r.com_drift),
                r.outcome.label(),
                note
            );
        }
        s
    }

    /// Draws error (rest spacings) against wall time (seconds), both log scale, one
    /// point per stable row, the Pareto front as a line with crimson
    /// ([`PARETO_COLOUR`]) markers, into an SVG file. Each front point is also named in
    /// an SVG comment `<!-- pareto: SETTING -->`.
    pub fn plot_svg(&self, path: &Path) -> Result<(), TradeoffError> {
        let svg = self.plot_svg_string()?;
        crate::host::files::write_user_file(path, |w| w.write_all(svg.as_bytes()))
            .map(|_| ())
            .map_err(|source| TradeoffError::Io {
                path: path.display().to_string(),
                source,
            })
    }

    /// [`Self::plot_svg`] into a string.
    pub fn plot_svg_string(&self) -> Result<String, TradeoffError> {
        use plotters::prelude::*;
        let err = |e: &dyn std::fmt::Display| TradeoffError::Plot {
            path: "svg".into(),
            what: e.to_string(),
        };
        const FLOOR: f64 = 1e-12;
        let pts: Vec<(f64, f64)> = self
            .rows
            .iter()
            .filter_map(|r| match (r.stable(), r.seconds, r.error) {
                (true, Some(t), Some(e)) => Some((t.max(1e-9), e.max(FLOOR))),
                _ => None,
            })
            .collect();
        let front: Vec<(f64, f64)> = self
            .pareto_front()
            .iter()
            .filter_map(|&i| {
                let r = &self.rows[i];
                Some((r.seconds?.max(1e-9), r.error?.max(FLOOR)))
            })
            .collect();
        let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, 0.0f64, f64::INFINITY, 0.0f64);
        for &(x, y) in &pts {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        if pts.is_empty() {
            (x0, x1, y0, y1) = (1e-3, 1.0, 1e-6, 1.0);
        }
        let (x0, x1, y0, y1) = (x0 / 1.5, x1 * 1.5, y0 / 1.5, y1 * 1.5);
        let mut buf = String::new();
        {
            let root = SVGBackend::with_string(&mut buf, (900, 600)).into_drawing_area();
            root.fill(&WHITE).map_err(|e| err(&e))?;
            let mut chart = ChartBuilder::on(&root)
                .caption(
                    format!(
                        "{}: error vs wall time ({} frames)",
                        self.scene, self.frames
                    ),
                    ("sans-serif", 20),
                )
                .margin(15)
                .x_label_area_size(45)
                .y_label_area_size(70)
                .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
                .map_err(|e| err(&e))?;
            chart
                .configure_mesh()
                .x_desc("wall time (s)")
                .y_desc("RMS position error (rest spacings)")
                .x_label_formatter(&|x| format!("{x:.0e}"))
                .y_label_formatter(&|y| format!("{y:.0e}"))
                .draw()
                .map_err(|e| err(&e))?;
            chart
                .draw_series(
                    pts.iter()
                        .map(|&p| Circle::new(p, 3, RGBColor(70, 110, 180).filled())),
                )
                .map_err(|e| err(&e))?
                .label("setting")
                .legend(|(x, y)| Circle::new((x, y), 3, RGBColor(70, 110, 180).filled()));
            let (r, g, b) = PARETO_COLOUR;
            let c = RGBColor(r, g, b);
            chart
                .draw_series(LineSeries::new(front.iter().copied(), c.stroke_width(2)))
                .map_err(|e| err(&e))?;
            chart
                .draw_series(front.iter().map(|&p| TriangleMarker::new(p, 7, c.filled())))
                .map_err(|e| err(&e))?
                .label("Pareto front")
                .legend(move |(x, y)| TriangleMarker::new((x, y), 7, c.filled()));
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|e| err(&e))?;
            root.present().map_err(|e| err(&e))?;
        }
        let mut comments = String::new();
        for &i in &self.pareto_front() {
            comments += &format!("<!-- pareto: {} -->\n", self.rows[i].setting);
        }
        Ok(match buf.rfind("</svg>") {
            Some(k) => format!("{}{}{}", &buf[..k], comments, &buf[k..]),
            None => buf + &comments,
        })
    }
}
