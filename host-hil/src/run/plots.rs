//! SVG figures of a run, laid out like the paper's Figs. 2–9, in the units a control engineer
//! reads (mm, N, N·m): each error over the whole run beside a zoom on the settled window, the
//! motor torques with their limit and bound, the adaptive gains. Legends sit beside the data,
//! never over it; tick labels carry the decimals their spacing needs (no "-0.0").

use crate::run::session::{Metrics, TraceRow};
use plotters::prelude::*;
use std::path::Path;

/// Line colours shared by the figures.
pub(crate) const BLUE_C: RGBColor = RGBColor(31, 119, 180);
/// Second line colour.
pub(crate) const RED_C: RGBColor = RGBColor(214, 39, 40);
/// Third line colour.
pub(crate) const GREEN_C: RGBColor = RGBColor(44, 160, 44);
/// Fourth line colour.
pub(crate) const ORANGE_C: RGBColor = RGBColor(255, 127, 14);
/// Reference lines: a limit.
const GREY_C: RGBColor = RGBColor(90, 90, 90);
/// Reference lines: a bound inside the limit.
const PURPLE_C: RGBColor = RGBColor(148, 103, 189);

/// Width of the legend strip to the right of a panel's plotting area, px.
const LEGEND_W: u32 = 150;

type Res = Result<(), Box<dyn std::error::Error>>;

/// One line of a panel.
pub(crate) struct Line<'a> {
    /// Legend text.
    pub label: &'a str,
    /// Colour.
    pub color: RGBColor,
    /// Points (x, y).
    pub pts: Vec<(f64, f64)>,
    /// Drawn dashed (a limit or a bound, not data).
    pub dashed: bool,
}

impl<'a> Line<'a> {
    /// A data line.
    pub fn data(label: &'a str, color: RGBColor, pts: Vec<(f64, f64)>) -> Self {
        Self {
            label,
            color,
            pts,
            dashed: false,
        }
    }

    /// A horizontal reference line at `y` over `x0..x1` (dashed, grey unless given).
    pub fn level(label: &'a str, color: RGBColor, y: f64, (x0, x1): (f64, f64)) -> Self {
        Self {
            label,
            color,
            pts: vec![(x0, y), (x1, y)],
            dashed: true,
        }
    }
}

/// A step of 1, 2 or 5 × 10ⁿ that divides `span` into about `n` parts.
pub(crate) fn nice_step(span: f64, n: usize) -> f64 {
    if !(span.is_finite() && span > 0.0) {
        return 1.0;
    }
    let raw = span / n.max(1) as f64;
    let p = 10f64.powf(raw.log10().floor());
    let m = raw / p;
    let k = if m <= 1.0 {
        1.0
    } else if m <= 2.0 {
        2.0
    } else if m <= 5.0 {
        5.0
    } else {
        10.0
    };
    k * p
}

/// A linear axis over `lo..hi` whose ticks are the multiples of a 1-2-5 step in it (about
/// `n` of them), every one of them, the last included (plotters' own choice drops some).
#[derive(Clone, Debug)]
pub(crate) struct NiceAxis {
    lo: f64,
    hi: f64,
    /// The step between ticks.
    pub step: f64,
}

impl NiceAxis {
    /// An axis over `lo..hi` with about `n` ticks.
    pub fn new(lo: f64, hi: f64, n: usize) -> Self {
        Self {
            lo,
            hi,
            step: nice_step(hi - lo, n),
        }
    }
}

impl plotters::coord::ranged1d::Ranged for NiceAxis {
    type FormatOption = plotters::coord::ranged1d::DefaultFormatting;
    type ValueType = f64;

    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        let logic = (v - self.lo) / (self.hi - self.lo);
        let actual = limit.1 - limit.0;
        if actual == 0 || !logic.is_finite() {
            return limit.1;
        }
        limit.0 + (f64::from(actual) * logic + 1e-3).floor() as i32
    }

    fn key_points<H: plotters::coord::ranged1d::KeyPointHint>(&self, hint: H) -> Vec<f64> {
        // Only the bold lines (the light mesh is not drawn).
        if hint.weight().allow_light_points() || hint.max_num_points() == 0 {
            return Vec::new();
        }
        let first = (self.lo / self.step - 1e-9).ceil() as i64;
        let last = (self.hi / self.step + 1e-9).floor() as i64;
        (first..=last).map(|k| k as f64 * self.step).collect()
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.lo..self.hi
    }
}

/// A tick label for `v` on an axis whose ticks are `step` apart: as many decimals as the step
/// needs, and zero written as "0" (never "-0.0").
pub(crate) fn tick_label(v: f64, step: f64) -> String {
    let decimals = if step > 0.0 && step.is_finite() {
        (-(step.log10() + 1e-9).floor()).max(0.0) as usize
    } else {
        3
    };
    if (v.abs() < step * 1e-6) || v == 0.0 {
        return "0".into();
    }
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        "0".into()
    } else {
        s
    }
}

/// A panel of `lines` over `x_range` (default: the lines' own), with nicely spaced ticks
/// labelled at the precision of their spacing, and the legend in a strip to the right of the
/// plotting area.
pub(crate) fn panel_lines(
    area: &DrawingArea<SVGBackend, plotters::coord::Shift>,
    title: &str,
    x_label: &str,
    y_label: &str,
    x_range: Option<(f64, f64)>,
    lines: &[Line],
) -> Res {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for l in lines {
        for &(x, y) in &l.pts {
            if !(x.is_finite() && y.is_finite()) {
                continue;
            }
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if let Some((a, b)) = x_range {
        (x0, x1) = (a, b);
    }
    if !(x0.is_finite() && y0.is_finite() && y1.is_finite()) || x1 <= x0 {
        return Ok(());
    }
    if y1 - y0 < 1e-12 {
        (y0, y1) = (y0 - 0.5, y1 + 0.5);
    }
    let pad = (y1 - y0) * 0.08;
    let (y0, y1) = (y0 - pad, y1 + pad);
    let (w, _) = area.dim_in_pixel();
    // The strip is kept even for one line: stacked panels then share their x axis.
    let (plot, legend) = area.split_horizontally(w.saturating_sub(LEGEND_W));
    let (xa, ya) = (NiceAxis::new(x0, x1, 10), NiceAxis::new(y0, y1, 6));
    let (x_step, y_step) = (xa.step, ya.step);
    let mut chart = ChartBuilder::on(&plot)
        .caption(title, ("sans-serif", 17))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(72)
        .build_cartesian_2d(xa, ya)?;
    let x_fmt = move |v: &f64| tick_label(*v, x_step);
    let y_fmt = move |v: &f64| tick_label(*v, y_step);
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .x_labels(100)
        .y_labels(100)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    // Zero, where the axis holds it.
    if y0 < 0.0 && y1 > 0.0 {
        chart.draw_series(LineSeries::new([(x0, 0.0), (x1, 0.0)], BLACK.mix(0.35)))?;
    }
    for l in lines {
        if l.dashed {
            chart.draw_series(DashedLineSeries::new(
                l.pts.iter().copied(),
                6,
                4,
                l.color.stroke_width(1),
            ))?;
        } else {
            chart.draw_series(LineSeries::new(
                l.pts.iter().copied(),
                l.color.stroke_width(1),
            ))?;
        }
    }
    // The legend, beside the plotting area: a short line of each colour and its label.
    for (i, l) in lines.iter().filter(|l| !l.label.is_empty()).enumerate() {
        let y = 40 + 20 * i as i32;
        let style = l.color.stroke_width(2);
        if l.dashed {
            legend.draw(&PathElement::new(vec![(4, y), (10, y)], style))?;
            legend.draw(&PathElement::new(vec![(14, y), (20, y)], style))?;
        } else {
            legend.draw(&PathElement::new(vec![(4, y), (20, y)], style))?;
        }
        legend.draw(&Text::new(
            l.label.to_string(),
            (26, y - 7),
            ("sans-serif", 13).into_font(),
        ))?;
    }
    Ok(())
}

/// The rows' points (t, f(row)); `trace` is already thinned to the figure's resolution.
fn pts(trace: &[TraceRow], f: impl Fn(&TraceRow) -> f64) -> Vec<(f64, f64)> {
    trace.iter().map(|r| (r.o.t_s, f(r))).collect()
}

/// The rows of the settled window t ≥ `from_s`.
fn settled(trace: &[TraceRow], from_s: f64) -> &[TraceRow] {
    let cut = trace
        .iter()
        .position(|r| r.o.t_s + 1e-9 >= from_s)
        .unwrap_or(trace.len());
    &trace[cut..]
}

const C1: RGBColor = BLUE_C;
const C2: RGBColor = RED_C;

/// What the figures of one run need besides its rows.
#[derive(Clone, Copy, Debug)]
pub struct RunFigures<'a> {
    /// λ_d, N.
    pub lambda_d_n: f64,
    /// F_Id, N.
    pub fid_n: [f64; 4],
    /// "with compensation" / "no compensation".
    pub tag: &'a str,
    /// Start of the settled window, s.
    pub settle_s: f64,
    /// Length of the run asked for, s (the time axis).
    pub duration_s: f64,
    /// The controller's torque limit, N·m.
    pub u_max_nm: f64,
    /// The run's metrics (quoted in the zoom panels' titles).
    pub metrics: &'a Metrics,
}

/// The figures one run writes, in its folder.
pub const RUN_FIGURES: [&str; 6] = [
    "fig_tracking.svg",
    "fig_tracking_error.svg",
    "fig_contact_force_error.svg",
    "fig_internal_force_error.svg",
    "fig_torque.svg",
    "fig_gains.svg",
];

/// Write the run figures ([`RUN_FIGURES`]) into `dir`: `trace` the rows kept for the figures
/// (thinned to about 2 000), `tail` the last rows of the run at every cycle (the torque's zoom).
pub fn write_run_figures(dir: &Path, trace: &[TraceRow], tail: &[TraceRow], f: &RunFigures) -> Res {
    for file in RUN_FIGURES {
        // Through a temporary name: each figure is whole or as it was.
        crate::run::output::write_staged(&dir.join(file), |path| {
            run_figure(path, file, trace, tail, f)
        })?;
    }
    Ok(())
}

/// A value for a title: "0.080 mm", "–" when not measured.
fn quote(si: f64, unit: crate::run::acceptance::Unit) -> String {
    crate::run::display::with_unit(si, unit)
}

fn run_figure(
    path: &Path,
    file: &str,
    trace: &[TraceRow],
    tail: &[TraceRow],
    f: &RunFigures,
) -> Res {
    use crate::run::acceptance::{MM, N};
    let whole = (0.0, f.duration_s.max(trace.last().map_or(0.0, |r| r.o.t_s)));
    let window = (f.settle_s, whole.1);
    let set = settled(trace, f.settle_s);
    let tag = f.tag;
    let m = f.metrics;
    // Two columns (whole run | settled window) or one wide panel per row.
    let (rows, cols, height) = match file {
        "fig_tracking.svg" => (2, 1, 300),
        "fig_tracking_error.svg" => (2, 2, 300),
        "fig_contact_force_error.svg" => (1, 2, 320),
        "fig_internal_force_error.svg" => (2, 2, 300),
        "fig_torque.svg" => (2, 1, 320),
        _ => (1, 1, 360),
    };
    let width = if cols == 2 { 1400 } else { 1000 };
    let root = SVGBackend::new(path, (width, height * rows as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((rows, cols));
    let settled_title = |what: &str| format!("{what}, settled window t ≥ {} s", f.settle_s);
    // A quantity over the whole run (left) beside its zoom on the settled window (right).
    let whole_and_settled = |pair: &[DrawingArea<SVGBackend, plotters::coord::Shift>],
                             title: &str,
                             zoom_title: &str,
                             y_label: &str,
                             lines: &dyn Fn(&[TraceRow]) -> Vec<Line>|
     -> Res {
        panel_lines(
            &pair[0],
            title,
            "t [s]",
            y_label,
            Some(whole),
            &lines(trace),
        )?;
        panel_lines(
            &pair[1],
            zoom_title,
            "t [s]",
            y_label,
            Some(window),
            &lines(set),
        )
    };
    match file {
        "fig_tracking.svg" => {
            panel_lines(
                &areas[0],
                &format!("Object position x1 and its reference x1d ({tag})"),
                "t [s]",
                "x1 [mm]",
                Some(whole),
                &[
                    Line::data("x1", C1, pts(trace, |r| r.o.x_m[0] * 1e3)),
                    Line::data("x1d", C2, pts(trace, |r| r.x1d_m * 1e3)),
                ],
            )?;
            panel_lines(
                &areas[1],
                &format!("Object velocity ẋ1 and its reference ẋ1d ({tag})"),
                "t [s]",
                "ẋ1 [mm/s]",
                Some(whole),
                &[
                    Line::data("ẋ1", C1, pts(trace, |r| r.o.x1d_m_s * 1e3)),
                    Line::data("ẋ1d", C2, pts(trace, |r| r.x1d_dot_m_s * 1e3)),
                ],
            )?;
        }
        "fig_tracking_error.svg" => {
            let e = |r: &TraceRow| (r.o.x_m[0] - r.x1d_m) * 1e3;
            let ed = |r: &TraceRow| (r.o.x1d_m_s - r.x1d_dot_m_s) * 1e3;
            whole_and_settled(
                &areas[0..2],
                &format!("Position error e = x1 − x1d ({tag})"),
                &format!(
                    "{}: max |e| {}, RMS {}",
                    settled_title("e"),
                    quote(m.pos_err_max_m, MM),
                    quote(m.pos_err_rms_m, MM)
                ),
                "e [mm]",
                &|rows| vec![Line::data("e", C1, pts(rows, e))],
            )?;
            whole_and_settled(
                &areas[2..4],
                &format!("Velocity error ė ({tag})"),
                &settled_title("ė"),
                "ė [mm/s]",
                &|rows| vec![Line::data("ė", C1, pts(rows, ed))],
            )?;
        }
        "fig_contact_force_error.svg" => {
            let el = |r: &TraceRow| r.o.lambda_n - f.lambda_d_n;
            whole_and_settled(
                &areas[0..2],
                &format!("Contact-force error λ − λd ({tag})"),
                &format!(
                    "{}: max {}, RMS {}",
                    settled_title("e_λ"),
                    quote(m.contact_force_err_max_n, N),
                    quote(m.contact_force_err_rms_n, N)
                ),
                "e_λ [N]",
                &|rows| vec![Line::data("e_λ", C1, pts(rows, el))],
            )?;
        }
        "fig_internal_force_error.svg" => {
            for arm in 0..2 {
                let (jx, jy) = (2 * arm, 2 * arm + 1);
                let fid = f.fid_n;
                whole_and_settled(
                    &areas[2 * arm..2 * arm + 2],
                    &format!("Internal-force error F_I − F_Id, arm {} ({tag})", arm + 1),
                    &format!("arm {}, settled window t ≥ {} s", arm + 1, f.settle_s),
                    "e_FI [N]",
                    &|rows| {
                        vec![
                            Line::data("x", C1, pts(rows, move |r| r.fi_n[jx] - fid[jx])),
                            Line::data("y", C2, pts(rows, move |r| r.fi_n[jy] - fid[jy])),
                        ]
                    },
                )?;
            }
        }
        "fig_torque.svg" => {
            let colors = [C1, C2, GREEN_C, ORANGE_C];
            let names = [
                "u1 (arm 1, j1)",
                "u2 (arm 1, j2)",
                "u3 (arm 2, j1)",
                "u4 (arm 2, j2)",
            ];
            let peak_label = format!("±{} u_max (bound)", crate::run::acceptance::U_PEAK_FRAC);
            let u_lines = |rows: &[TraceRow], span: (f64, f64)| {
                let mut v: Vec<Line> = (0..4)
                    .map(|j| Line::data(names[j], colors[j], pts(rows, move |r| r.reply.u_nm[j])))
                    .collect();
                let peak = crate::run::acceptance::U_PEAK_FRAC * f.u_max_nm;
                for (label, y, c) in [
                    ("±u_max (limit)", f.u_max_nm, GREY_C),
                    (peak_label.as_str(), peak, PURPLE_C),
                ] {
                    v.push(Line::level(label, c, y, span));
                    v.push(Line::level("", c, -y, span));
                }
                v
            };
            panel_lines(
                &areas[0],
                &format!(
                    "Motor torques u ({tag}); t ≥ {} s: largest |u| {}",
                    f.settle_s,
                    quote(m.u_peak_nm, crate::run::acceptance::NM)
                ),
                "t [s]",
                "u [N·m]",
                Some(whole),
                &u_lines(trace, whole),
            )?;
            let span = (
                tail.first().map_or(0.0, |r| r.o.t_s),
                tail.last().map_or(0.0, |r| r.o.t_s),
            );
            panel_lines(
                &areas[1],
                &format!(
                    "the last {:.1} s of the run, every cycle",
                    span.1 - span.0 + tail.get(1).map_or(0.0, |r| r.o.t_s - span.0)
                ),
                "t [s]",
                "u [N·m]",
                Some(span),
                &u_lines(tail, span),
            )?;
        }
        _ => {
            panel_lines(
                &areas[0],
                &format!("Adaptive gains of the robust term, law (42) ({tag})"),
                "t [s]",
                "â",
                Some(whole),
                &[
                    Line::data(
                        "â0 [m/s²]",
                        C1,
                        pts(trace, |r| f64::from(r.reply.output.gains[0])),
                    ),
                    Line::data(
                        "â1 [1/s²]",
                        C2,
                        pts(trace, |r| f64::from(r.reply.output.gains[1])),
                    ),
                    Line::data(
                        "â2 [1/m]",
                        GREEN_C,
                        pts(trace, |r| f64::from(r.reply.output.gains[2])),
                    ),
                ],
            )?;
        }
    }
    root.present()?;
    Ok(())
}

/// Overlay of the compensated and uncompensated runs' errors (`comparison.svg`), in mm and N.
/// Only rows with t ≥ `from_s` are drawn (the settled window, where the difference shows),
/// on a time axis to `to_s`.
pub fn write_comparison(
    path: &Path,
    on: &[TraceRow],
    off: &[TraceRow],
    lambda_d_n: f64,
    (from_s, to_s): (f64, f64),
) -> Res {
    // Through a temporary name: the figure is whole or as it was.
    crate::run::output::write_staged(path, |p| comparison(p, on, off, lambda_d_n, (from_s, to_s)))
}

fn comparison(
    path: &Path,
    on: &[TraceRow],
    off: &[TraceRow],
    lambda_d_n: f64,
    (from_s, to_s): (f64, f64),
) -> Res {
    let (on, off) = (settled(on, from_s), settled(off, from_s));
    let root = SVGBackend::new(path, (1000, 640)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((2, 1));
    let span = Some((from_s, to_s));
    panel_lines(
        &areas[0],
        &format!("Position error e = x1 − x1d, settled window t ≥ {from_s} s"),
        "t [s]",
        "e [mm]",
        span,
        &[
            Line::data(
                "compensation off",
                C2,
                pts(off, |r| (r.o.x_m[0] - r.x1d_m) * 1e3),
            ),
            Line::data(
                "compensation on",
                C1,
                pts(on, |r| (r.o.x_m[0] - r.x1d_m) * 1e3),
            ),
        ],
    )?;
    panel_lines(
        &areas[1],
        &format!("Contact-force error λ − λd, settled window t ≥ {from_s} s"),
        "t [s]",
        "e_λ [N]",
        span,
        &[
            Line::data(
                "compensation off",
                C2,
                pts(off, |r| r.o.lambda_n - lambda_d_n),
            ),
            Line::data(
                "compensation on",
                C1,
                pts(on, |r| r.o.lambda_n - lambda_d_n),
            ),
        ],
    )?;
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_nice_and_never_negative_zero() {
        assert_eq!(nice_step(20.0, 10), 2.0);
        assert_eq!(nice_step(0.12, 6), 0.02);
        assert_eq!(nice_step(0.0007, 6), 0.0002);
        assert_eq!(tick_label(-0.0, 0.02), "0");
        assert_eq!(tick_label(-1e-17, 0.02), "0");
        assert_eq!(tick_label(-0.04, 0.02), "-0.04");
        assert_eq!(tick_label(20.0, 2.0), "20");
        assert_eq!(tick_label(0.0004, 0.0002), "0.0004");
        assert_eq!(tick_label(0.5, 0.5), "0.5");
        assert_eq!(tick_label(19.1, 0.1), "19.1");
    }
}
