//! SVG figures of a run, laid out like the paper's Figs. 2–9.

use crate::session::TraceRow;
use plotters::prelude::*;
use std::path::Path;

/// One curve: label, colour, points.
pub(crate) type Series<'a> = (&'a str, RGBColor, Vec<(f64, f64)>);

/// Line colours shared by the figures.
pub(crate) const BLUE_C: RGBColor = RGBColor(31, 119, 180);
/// Second line colour.
pub(crate) const RED_C: RGBColor = RGBColor(214, 39, 40);
/// Third line colour.
pub(crate) const GREEN_C: RGBColor = RGBColor(44, 160, 44);

fn panel(
    area: &DrawingArea<SVGBackend, plotters::coord::Shift>,
    title: &str,
    y_label: &str,
    series: &[Series],
) -> Result<(), Box<dyn std::error::Error>> {
    panel_at(area, title, "t [s]", y_label, series)
}

/// A panel of line series against `x_label`.
pub(crate) fn panel_at(
    area: &DrawingArea<SVGBackend, plotters::coord::Shift>,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<(), Box<dyn std::error::Error>> {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (_, _, pts) in series {
        for &(x, y) in pts {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if !(x0.is_finite() && y0.is_finite()) || x1 <= x0 {
        return Ok(());
    }
    let pad = ((y1 - y0) * 0.08).max(1e-12);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(32)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    for (label, color, pts) in series {
        let c = *color;
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(1)))?
            .label(*label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()?;
    Ok(())
}

/// Every `stride`-th row, to keep the SVGs small (20 000 rows → 2 000 points).
fn pts(trace: &[TraceRow], f: impl Fn(&TraceRow) -> f64) -> Vec<(f64, f64)> {
    let stride = (trace.len() / 2000).max(1);
    trace
        .iter()
        .step_by(stride)
        .map(|r| (r.o.t_s, f(r)))
        .collect()
}

const C1: RGBColor = BLUE_C;
const C2: RGBColor = RED_C;

/// Write the four figures of one run into `dir`.
pub fn write_run_figures(
    dir: &Path,
    trace: &[TraceRow],
    lambda_d_n: f64,
    fid_n: [f64; 4],
    tag: &str,
) -> Result<(), Box<dyn std::error::Error>> {
    let figs: [(&str, &str, usize); 4] = [
        (
            "fig_tracking.svg",
            "Object position and velocity tracking",
            2,
        ),
        (
            "fig_tracking_error.svg",
            "Position and velocity tracking errors",
            2,
        ),
        (
            "fig_contact_force_error.svg",
            "Contact force tracking error",
            1,
        ),
        ("fig_internal_force_error.svg", "Internal force errors", 2),
    ];
    for (i, (file, title, rows)) in figs.iter().enumerate() {
        // Through a temporary name: each figure is whole or as it was.
        crate::output::write_staged(&dir.join(file), |path| {
            let root = SVGBackend::new(path, (900, 300 * *rows as u32)).into_drawing_area();
            root.fill(&WHITE)?;
            let areas = root.split_evenly((*rows, 1));
            let t = |s: &str| format!("{title} ({tag}): {s}");
            match i {
                0 => {
                    panel(
                        &areas[0],
                        &t("x1"),
                        "x1 [m]",
                        &[
                            ("x1", C1, pts(trace, |r| r.o.x_m[0])),
                            ("x1d", C2, pts(trace, |r| r.x1d_m)),
                        ],
                    )?;
                    panel(
                        &areas[1],
                        &t("ẋ1"),
                        "ẋ1 [m/s]",
                        &[
                            ("ẋ1", C1, pts(trace, |r| r.o.x1d_m_s)),
                            ("ẋ1d", C2, pts(trace, |r| r.x1d_dot_m_s)),
                        ],
                    )?;
                }
                1 => {
                    panel(
                        &areas[0],
                        &t("e = x1 − x1d"),
                        "e [m]",
                        &[("e", C1, pts(trace, |r| r.o.x_m[0] - r.x1d_m))],
                    )?;
                    panel(
                        &areas[1],
                        &t("ė"),
                        "ė [m/s]",
                        &[("ė", C1, pts(trace, |r| r.o.x1d_m_s - r.x1d_dot_m_s))],
                    )?;
                }
                2 => {
                    panel(
                        &areas[0],
                        &t("λ − λd"),
                        "e_λ [N]",
                        &[("e_λ", C1, pts(trace, |r| r.o.lambda_n - lambda_d_n))],
                    )?;
                }
                _ => {
                    for (arm, area) in areas.iter().enumerate().take(2) {
                        let (jx, jy) = (2 * arm, 2 * arm + 1);
                        panel(
                            area,
                            &t(&format!("arm {}", arm + 1)),
                            "e_FI [N]",
                            &[
                                ("x", C1, pts(trace, move |r| r.fi_n[jx] - fid_n[jx])),
                                ("y", C2, pts(trace, move |r| r.fi_n[jy] - fid_n[jy])),
                            ],
                        )?;
                    }
                }
            }
            root.present()?;
            Ok::<(), Box<dyn std::error::Error>>(())
        })?;
    }
    Ok(())
}

/// Overlay of the compensated and uncompensated runs' errors (`comparison.svg`).
/// Only rows with t ≥ `from_s` are drawn (the settled window, where the difference shows).
pub fn write_comparison(
    path: &Path,
    on: &[TraceRow],
    off: &[TraceRow],
    lambda_d_n: f64,
    from_s: f64,
) -> Result<(), Box<dyn std::error::Error>> {
    // Through a temporary name: the figure is whole or as it was.
    crate::output::write_staged(path, |p| comparison(p, on, off, lambda_d_n, from_s))
}

fn comparison(
    path: &Path,
    on: &[TraceRow],
    off: &[TraceRow],
    lambda_d_n: f64,
    from_s: f64,
) -> Result<(), Box<dyn std::error::Error>> {
    let cut = |t: &[TraceRow]| t.iter().position(|r| r.o.t_s >= from_s).unwrap_or(0);
    let (on, off) = (&on[cut(on)..], &off[cut(off)..]);
    let root = SVGBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((2, 1));
    panel(
        &areas[0],
        "Position error, with and without hysteresis compensation (settled window)",
        "e [m]",
        &[
            ("off", C2, pts(off, |r| r.o.x_m[0] - r.x1d_m)),
            ("on", C1, pts(on, |r| r.o.x_m[0] - r.x1d_m)),
        ],
    )?;
    panel(
        &areas[1],
        "Contact force error, with and without hysteresis compensation (settled window)",
        "e_λ [N]",
        &[
            ("off", C2, pts(off, |r| r.o.lambda_n - lambda_d_n)),
            ("on", C1, pts(on, |r| r.o.lambda_n - lambda_d_n)),
        ],
    )?;
    root.present()?;
    Ok(())
}
