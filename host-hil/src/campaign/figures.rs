//! SVG figures of a campaign: pass rate per threshold (on vs off), the on-vs-off scatter of
//! the worst acceptance ratio, and the worst ratio against the strongest factors.

use super::{factor_ranking, Record, FACTORS};
use crate::acceptance::THRESHOLDS;
use plotters::prelude::*;
use std::path::Path;

type Res = Result<(), Box<dyn std::error::Error>>;

const C_ON: RGBColor = RGBColor(31, 119, 180);
const C_OFF: RGBColor = RGBColor(214, 39, 40);

/// How many factor figures are drawn (the strongest by |Spearman ρ|).
pub const FACTOR_FIGURES: usize = 3;

/// Write every campaign figure into `dir`.
pub fn write_all(dir: &Path, recs: &[Record]) -> Res {
    // Each through a temporary name: a figure is whole or as it was.
    use crate::output::write_staged;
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

fn pass_rates(path: &Path, recs: &[Record]) -> Res {
    let mut labels: Vec<String> = THRESHOLDS.iter().map(|t| t.metric.to_string()).collect();
    labels.push("overall".into());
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
            k as f64 / rs.len() as f64
        }
    };
    let n = labels.len();
    let root = SVGBackend::new(path, (900, 480)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption("pass rate per acceptance threshold", ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..n as f64, 0.0..1.05)?;
    let lab = labels.clone();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n * 2 + 1)
        .x_label_formatter(&move |x| {
            let i = x.floor() as usize;
            if (x - i as f64 - 0.5).abs() < 0.01 && i < lab.len() {
                lab[i].clone()
            } else {
                String::new()
            }
        })
        .y_desc("fraction of draws passing")
        .draw()?;
    for (on, color, off) in [(true, C_ON, 0.1), (false, C_OFF, 0.5)] {
        let bars: Vec<_> = (0..n)
            .map(|i| {
                let r = rate(on, (i < THRESHOLDS.len()).then_some(i));
                let x0 = i as f64 + off;
                Rectangle::new([(x0, 0.0), (x0 + 0.4, r)], color.filled())
            })
            .collect();
        chart
            .draw_series(bars)?
            .label(if on {
                "compensation on"
            } else {
                "compensation off"
            })
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], color.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::LowerRight)
        .draw()?;
    root.present()?;
    Ok(())
}

/// log10 of a ratio for plotting; runs that did not complete go to the top, at `cap`.
fn log_ratio(r: &Record, cap: f64) -> f64 {
    let x = r.effective_ratio();
    if x.is_finite() && x > 0.0 {
        x.log10().min(cap)
    } else if x.is_finite() {
        -3.0
    } else {
        cap
    }
}

fn scatter(path: &Path, recs: &[Record]) -> Res {
    let on: Vec<&Record> = recs.iter().filter(|r| r.compensation).collect();
    let pts: Vec<(f64, f64)> = on
        .iter()
        .filter_map(|a| {
            recs.iter()
                .find(|b| !b.compensation && b.draw == a.draw)
                .map(|b| (log_ratio(b, 2.0), log_ratio(a, 2.0)))
        })
        .collect();
    let lo = pts
        .iter()
        .flat_map(|p| [p.0, p.1])
        .fold(0.0f64, f64::min)
        .floor()
        .max(-3.0);
    let root = SVGBackend::new(path, (640, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "worst acceptance ratio per draw (≤ 1 passes; top edge: did not complete)",
            ("sans-serif", 16),
        )
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(lo..2.05, lo..2.05)?;
    chart
        .configure_mesh()
        .x_desc("log10 worst ratio, compensation off")
        .y_desc("log10 worst ratio, compensation on")
        .draw()?;
    chart.draw_series(LineSeries::new([(lo, lo), (2.0, 2.0)], BLACK.mix(0.4)))?;
    chart.draw_series(LineSeries::new([(0.0, lo), (0.0, 2.0)], C_OFF.mix(0.5)))?;
    chart.draw_series(LineSeries::new([(lo, 0.0), (2.0, 0.0)], C_ON.mix(0.5)))?;
    chart.draw_series(
        pts.iter()
            .map(|&(x, y)| Circle::new((x, y), 3, C_ON.mix(0.7).filled())),
    )?;
    root.present()?;
    Ok(())
}

fn factor_fig(path: &Path, recs: &[Record], fi: usize, rho: f64) -> Res {
    let name = FACTORS[fi].name;
    let series = |on: bool| -> Vec<(f64, f64)> {
        recs.iter()
            .filter(|r| r.compensation == on && r.factors[fi].is_finite())
            .map(|r| (r.factors[fi], log_ratio(r, 2.0)))
            .collect()
    };
    let (son, soff) = (series(true), series(false));
    let all: Vec<&(f64, f64)> = son.iter().chain(&soff).collect();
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
    let lo = all.iter().map(|p| p.1).fold(0.0f64, f64::min).floor();
    let root = SVGBackend::new(path, (720, 480)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("worst acceptance ratio vs {name} (Spearman ρ on = {rho:.2})"),
            ("sans-serif", 16),
        )
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(x0..x1, lo..2.05)?;
    chart
        .configure_mesh()
        .x_desc(name)
        .y_desc("log10 worst ratio (≤ 0 passes)")
        .draw()?;
    chart.draw_series(LineSeries::new([(x0, 0.0), (x1, 0.0)], BLACK.mix(0.4)))?;
    for (pts, color, label) in [
        (&son, C_ON, "compensation on"),
        (&soff, C_OFF, "compensation off"),
    ] {
        chart
            .draw_series(
                pts.iter()
                    .map(|&(x, y)| Circle::new((x, y), 3, color.mix(0.7).filled())),
            )?
            .label(label)
            .legend(move |(x, y)| Circle::new((x + 6, y), 3, color.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()?;
    root.present()?;
    Ok(())
}
