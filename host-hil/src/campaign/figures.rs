//! SVG figures of a campaign: pass rate per threshold (on vs off), the on-vs-off scatter of
//! the worst acceptance ratio, and the worst ratio against the strongest factors. Thresholds
//! and factors are labelled for people (with their bounds and units), ratios are drawn on a
//! log axis in ratio units with the pass line at 1, legends sit beside the data.

use super::{factor_ranking, Record, FACTORS};
use crate::run::acceptance::THRESHOLDS;
use plotters::prelude::*;
use std::path::Path;

type Res = Result<(), Box<dyn std::error::Error>>;

const C_ON: RGBColor = RGBColor(31, 119, 180);
const C_OFF: RGBColor = RGBColor(214, 39, 40);

/// How many factor figures are drawn (the strongest by |Spearman ρ|).
pub const FACTOR_FIGURES: usize = 3;

/// Ratios drawn on the log axes: from [`RATIO_MIN`] to [`RATIO_MAX`]; a run that did not
/// complete (no ratio) is drawn at [`RATIO_MAX`] with its own marker.
const RATIO_MIN: f64 = 1e-3;
/// See [`RATIO_MIN`].
const RATIO_MAX: f64 = 100.0;

/// Write every campaign figure into `dir`.
pub fn write_all(dir: &Path, recs: &[Record]) -> Res {
    // Each through a temporary name: a figure is whole or as it was.
    use crate::run::output::write_staged;
    write_staged(&dir.join("pass_rates.svg"), |p| pass_rates(p, recs))?;
    write_staged(&dir.join("worst_ratio_on_vs_off.svg"), |p| scatter(p, recs))?;
    for (rank, (name, rho)) in factor_ranking(recs)
        .into_iter()
        .filter(|(_, r)| !r.is_nan())
        .take(FACTOR_FIGURES)
        .enumerate()
    {
        let fi = FACTORS.iter().position(|f| f.name == name).expect("factor");
        write_staged(&dir.join(format!("factor_{}_{name}.svg", rank + 1)), |p| {
            factor_fig(p, recs, fi, rho)
        })?;
    }
    Ok(())
}

/// The unit of a factor's value, from its name (the plant's unit, as campaign.csv holds it).
pub fn factor_unit(name: &str) -> &'static str {
    const SUFFIXES: [(&str, &str); 8] = [
        ("_kg_m2", "kg·m²"),
        ("_nm_rad", "N·m/rad"),
        ("_rad_s", "rad/s"),
        ("_kg", "kg"),
        ("_nm", "N·m"),
        ("_rad", "rad"),
        ("_m", "m"),
        ("_n", "N"),
    ];
    SUFFIXES
        .iter()
        .find(|(s, _)| name.ends_with(s))
        .map_or("", |(_, u)| u)
}

/// A factor's axis label: "joint 3 disturbance amplitude [N·m]".
pub fn factor_label(fi: usize) -> String {
    let f = &FACTORS[fi];
    match factor_unit(f.name) {
        "" => f.doc.to_string(),
        u => format!("{} [{u}]", f.doc),
    }
}

/// A legend in the strip `area` (beside a chart): a marker drawn by `mark` and a label per
/// entry.
fn legend<F>(area: &DrawingArea<SVGBackend, plotters::coord::Shift>, entries: &[(&str, F)]) -> Res
where
    F: Fn(&DrawingArea<SVGBackend, plotters::coord::Shift>, (i32, i32)) -> Res,
{
    for (i, (label, mark)) in entries.iter().enumerate() {
        let y = 50 + 22 * i as i32;
        mark(area, (12, y))?;
        area.draw(&Text::new(
            label.to_string(),
            (28, y - 7),
            ("sans-serif", 13).into_font(),
        ))?;
    }
    Ok(())
}

fn pass_rates(path: &Path, recs: &[Record]) -> Res {
    let mut labels: Vec<String> = THRESHOLDS.iter().map(|t| t.describe()).collect();
    labels.push("every threshold, run completed".into());
    let rate = |on: bool, i: Option<usize>| {
        let rs: Vec<&Record> = recs.iter().filter(|r| r.compensation == on).collect();
        let k = rs
            .iter()
            .filter(|r| {
                let v = r.verdict();
                match i {
                    Some(i) => r.completed && v.per_threshold[i],
                    None => v.pass,
                }
            })
            .count();
        if rs.is_empty() {
            0.0
        } else {
            100.0 * k as f64 / rs.len() as f64
        }
    };
    let n = labels.len();
    let root = SVGBackend::new(path, (1000, 460)).into_drawing_area();
    root.fill(&WHITE)?;
    let (plot, strip) = root.split_horizontally(820);
    let draws = recs.iter().filter(|r| r.compensation).count();
    let mut chart = ChartBuilder::on(&plot)
        .caption(
            format!("Share of the {draws} draws passing each acceptance threshold"),
            ("sans-serif", 18),
        )
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(250)
        .build_cartesian_2d(0.0..100.0, 0.0..n as f64)?;
    // Top to bottom in report order: row i of the labels at y = n − i − 0.5.
    let lab = labels.clone();
    let y_fmt = move |y: &f64| {
        let i = (n as f64 - y - 0.5).round();
        if (n as f64 - y - 0.5 - i).abs() < 0.01 && i >= 0.0 && (i as usize) < lab.len() {
            lab[i as usize].clone()
        } else {
            String::new()
        }
    };
    chart
        .configure_mesh()
        .disable_y_mesh()
        .y_labels(2 * n + 1)
        .y_label_formatter(&y_fmt)
        .x_labels(11)
        .x_label_formatter(&|x| format!("{x:.0}"))
        .x_desc("draws passing [%]")
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    for (on, color, at) in [(true, C_ON, 0.52), (false, C_OFF, 0.12)] {
        let bars: Vec<_> = (0..n)
            .map(|i| {
                let r = rate(on, (i < THRESHOLDS.len()).then_some(i));
                let y0 = (n - 1 - i) as f64 + at;
                Rectangle::new([(0.0, y0), (r, y0 + 0.36)], color.filled())
            })
            .collect();
        chart.draw_series(bars)?;
        // The value beside each bar (a 0 % bar is otherwise invisible).
        chart.draw_series((0..n).map(|i| {
            let r = rate(on, (i < THRESHOLDS.len()).then_some(i));
            let y = (n - 1 - i) as f64 + at + 0.3;
            Text::new(
                format!("{r:.1} %"),
                (r + 0.8, y),
                ("sans-serif", 12).into_font().color(&color),
            )
        }))?;
    }
    let square = |c: RGBColor| {
        move |a: &DrawingArea<SVGBackend, plotters::coord::Shift>, (x, y): (i32, i32)| -> Res {
            a.draw(&Rectangle::new(
                [(x - 6, y - 6), (x + 6, y + 6)],
                c.filled(),
            ))?;
            Ok(())
        }
    };
    legend(
        &strip,
        &[
            ("compensation on", square(C_ON)),
            ("compensation off", square(C_OFF)),
        ],
    )?;
    root.present()?;
    Ok(())
}

/// Where a run's worst ratio is drawn on a log axis: its ratio, clamped into
/// [[`RATIO_MIN`], [`RATIO_MAX`]]; `None` for a run that did not complete (drawn apart).
fn plotted_ratio(r: &Record) -> Option<f64> {
    let x = r.effective_ratio();
    x.is_finite().then(|| x.clamp(RATIO_MIN, RATIO_MAX))
}

/// A log-axis tick label of a ratio: 0.001, 0.01, 0.1, 1, 10, 100.
fn ratio_label(v: &f64) -> String {
    let l = v.log10();
    if (l - l.round()).abs() > 1e-6 {
        return String::new();
    }
    if *v >= 1.0 {
        format!("{v:.0}")
    } else {
        format!("{v}")
    }
}

fn scatter(path: &Path, recs: &[Record]) -> Res {
    // Per draw: (off, on), each a ratio or None (did not complete).
    let pairs: Vec<(Option<f64>, Option<f64>)> = recs
        .iter()
        .filter(|a| a.compensation)
        .filter_map(|a| {
            recs.iter()
                .find(|b| !b.compensation && b.draw == a.draw)
                .map(|b| (plotted_ratio(b), plotted_ratio(a)))
        })
        .collect();
    // Axes to RATIO_MAX and one decade beyond for the runs that did not complete.
    let edge = RATIO_MAX * 3.0;
    let at = |r: Option<f64>| r.unwrap_or(edge);
    let lo = pairs
        .iter()
        .flat_map(|p| [p.0, p.1])
        .flatten()
        .fold(1.0f64, f64::min);
    let lo = 10f64.powf(lo.log10().floor()).max(RATIO_MIN);
    let root = SVGBackend::new(path, (900, 640)).into_drawing_area();
    root.fill(&WHITE)?;
    let (plot, strip) = root.split_horizontally(650);
    let mut chart = ChartBuilder::on(&plot)
        .caption(
            "Worst acceptance ratio per draw (≤ 1 passes every threshold)",
            ("sans-serif", 16),
        )
        .margin(10)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d((lo..edge * 1.5).log_scale(), (lo..edge * 1.5).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("compensation off: worst ratio")
        .y_desc("compensation on: worst ratio")
        .x_label_formatter(&ratio_label)
        .y_label_formatter(&ratio_label)
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    let grey = BLACK.mix(0.4);
    chart.draw_series(LineSeries::new([(lo, lo), (RATIO_MAX, RATIO_MAX)], grey))?;
    chart.draw_series(LineSeries::new(
        [(1.0, lo), (1.0, edge * 1.5)],
        C_OFF.mix(0.6),
    ))?;
    chart.draw_series(LineSeries::new(
        [(lo, 1.0), (edge * 1.5, 1.0)],
        C_ON.mix(0.6),
    ))?;
    // The band of runs that did not complete, beyond RATIO_MAX.
    for (a, b) in [
        ((RATIO_MAX * 1.5, lo), (edge * 1.5, edge * 1.5)),
        ((lo, RATIO_MAX * 1.5), (edge * 1.5, edge * 1.5)),
    ] {
        chart.draw_series([Rectangle::new([a, b], BLACK.mix(0.06).filled())])?;
    }
    let band_font = ("sans-serif", 12).into_font().color(&BLACK.mix(0.6));
    chart.draw_series([Text::new(
        "on: did not complete",
        (lo * 1.3, edge * 1.35),
        band_font.clone(),
    )])?;
    chart.draw_series([Text::new(
        "off: did not complete",
        (RATIO_MAX * 1.6, lo * 1.6),
        band_font.transform(FontTransform::Rotate270),
    )])?;
    let done: Vec<(f64, f64)> = pairs
        .iter()
        .filter(|p| p.0.is_some() && p.1.is_some())
        .map(|p| (at(p.0), at(p.1)))
        .collect();
    let stopped: Vec<(f64, f64)> = pairs
        .iter()
        .filter(|p| p.0.is_none() || p.1.is_none())
        .map(|p| (at(p.0), at(p.1)))
        .collect();
    chart.draw_series(
        done.iter()
            .map(|&p| Circle::new(p, 3, C_ON.mix(0.7).filled())),
    )?;
    chart.draw_series(
        stopped
            .iter()
            .map(|&p| Cross::new(p, 4, BLACK.stroke_width(2))),
    )?;
    type Mark = Box<dyn Fn(&DrawingArea<SVGBackend, plotters::coord::Shift>, (i32, i32)) -> Res>;
    let line = |c: RGBAColor| -> Mark {
        Box::new(move |a, (x, y)| {
            a.draw(&PathElement::new(
                vec![(x - 8, y), (x + 8, y)],
                c.stroke_width(2),
            ))?;
            Ok(())
        })
    };
    let entries: Vec<(&str, Mark)> = vec![
        (
            "a draw (both runs completed)",
            Box::new(|a, p| {
                a.draw(&Circle::new(p, 3, C_ON.mix(0.7).filled()))?;
                Ok(())
            }),
        ),
        (
            "a run did not complete (grey band)",
            Box::new(|a, p| {
                a.draw(&Cross::new(p, 4, BLACK.stroke_width(2)))?;
                Ok(())
            }),
        ),
        ("pass line, on (ratio 1)", line(C_ON.mix(0.6))),
        ("pass line, off (ratio 1)", line(C_OFF.mix(0.6))),
        ("on = off", line(BLACK.mix(0.4))),
    ];
    legend(&strip, &entries)?;
    root.present()?;
    Ok(())
}

fn factor_fig(path: &Path, recs: &[Record], fi: usize, rho: f64) -> Res {
    let edge = RATIO_MAX * 3.0;
    let series = |on: bool, done: bool| -> Vec<(f64, f64)> {
        recs.iter()
            .filter(|r| r.compensation == on && r.factors[fi].is_finite())
            .filter(|r| plotted_ratio(r).is_some() == done)
            .map(|r| (r.factors[fi], plotted_ratio(r).unwrap_or(edge)))
            .collect()
    };
    let all: Vec<(f64, f64)> = [true, false]
        .iter()
        .flat_map(|&on| [series(on, true), series(on, false)])
        .flatten()
        .collect();
    let (mut x0, mut x1) = all
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.0), b.max(p.0)));
    if !(x0.is_finite() && x1.is_finite()) {
        return Ok(());
    }
    if x1 <= x0 {
        x0 -= 0.5;
        x1 += 0.5;
    }
    let pad = (x1 - x0) * 0.03;
    let (x0, x1) = (x0 - pad, x1 + pad);
    let lo = all
        .iter()
        .map(|p| p.1)
        .fold(1.0f64, f64::min)
        .log10()
        .floor();
    let lo = 10f64.powf(lo).max(RATIO_MIN);
    let root = SVGBackend::new(path, (960, 480)).into_drawing_area();
    root.fill(&WHITE)?;
    let (plot, strip) = root.split_horizontally(740);
    let mut chart = ChartBuilder::on(&plot)
        .caption(
            format!(
                "Worst acceptance ratio against {} (Spearman ρ, on: {rho:.2})",
                FACTORS[fi].doc
            ),
            ("sans-serif", 16),
        )
        .margin(10)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(
            crate::run::plots::NiceAxis::new(x0, x1, 8),
            (lo..edge * 1.5).log_scale(),
        )?;
    let x_step = crate::run::plots::nice_step(x1 - x0, 8);
    let x_fmt = move |v: &f64| crate::run::plots::tick_label(*v, x_step);
    chart
        .configure_mesh()
        .x_desc(factor_label(fi))
        .y_desc("worst ratio (≤ 1 passes)")
        .x_labels(100)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&ratio_label)
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    chart.draw_series(LineSeries::new([(x0, 1.0), (x1, 1.0)], BLACK.mix(0.5)))?;
    chart.draw_series([Rectangle::new(
        [(x0, RATIO_MAX * 1.5), (x1, edge * 1.5)],
        BLACK.mix(0.06).filled(),
    )])?;
    chart.draw_series([Text::new(
        "did not complete",
        (x0 + pad, edge * 1.35),
        ("sans-serif", 12).into_font().color(&BLACK.mix(0.6)),
    )])?;
    for (on, color) in [(true, C_ON), (false, C_OFF)] {
        chart.draw_series(
            series(on, true)
                .into_iter()
                .map(|p| Circle::new(p, 3, color.mix(0.7).filled())),
        )?;
        chart.draw_series(
            series(on, false)
                .into_iter()
                .map(|p| Cross::new(p, 4, color.stroke_width(2))),
        )?;
    }
    type Mark = Box<dyn Fn(&DrawingArea<SVGBackend, plotters::coord::Shift>, (i32, i32)) -> Res>;
    let dot = |c: RGBColor| -> Mark {
        Box::new(move |a, p| {
            a.draw(&Circle::new(p, 3, c.mix(0.7).filled()))?;
            Ok(())
        })
    };
    let cross = |c: RGBColor| -> Mark {
        Box::new(move |a, p| {
            a.draw(&Cross::new(p, 4, c.stroke_width(2)))?;
            Ok(())
        })
    };
    let entries: Vec<(&str, Mark)> = vec![
        ("compensation on", dot(C_ON)),
        ("compensation off", dot(C_OFF)),
        ("on, did not complete (grey band)", cross(C_ON)),
        ("off, did not complete (grey band)", cross(C_OFF)),
        (
            "pass line (ratio 1)",
            Box::new(|a, (x, y)| {
                a.draw(&PathElement::new(
                    vec![(x - 8, y), (x + 8, y)],
                    BLACK.mix(0.5).stroke_width(2),
                ))?;
                Ok(())
            }),
        ),
    ];
    legend(&strip, &entries)?;
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_factor_has_a_label_and_the_unit_its_name_says() {
        assert_eq!(factor_unit("dist3_amp_nm"), "N·m");
        assert_eq!(factor_unit("dist3_omega_rad_s"), "rad/s");
        assert_eq!(factor_unit("jm_kg_m2"), "kg·m²");
        assert_eq!(factor_unit("km_nm_rad"), "N·m/rad");
        assert_eq!(factor_unit("x1_0_m"), "m");
        assert_eq!(factor_unit("force_bias1_n"), "N");
        assert_eq!(factor_unit("hyst_c"), "");
        let i = FACTORS
            .iter()
            .position(|f| f.name == "dist3_amp_nm")
            .unwrap();
        assert_eq!(factor_label(i), "joint 3 disturbance amplitude [N·m]");
        assert_eq!(ratio_label(&1.0), "1");
        assert_eq!(ratio_label(&0.01), "0.01");
        assert_eq!(ratio_label(&100.0), "100");
        assert_eq!(ratio_label(&3.0), "");
    }
}
