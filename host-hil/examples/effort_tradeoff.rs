//! Accuracy versus torque effort of the compensated controller: the default campaign (draws of
//! the true plant from the default spread, compensation on, through the frames) for several
//! bounds A on the command filter's acceleration (`gains.cmd_accel_max_nm_s2`), plus the
//! controller as it was before the robustness work (every new term off).
//!
//! Prints a Markdown table (docs/results.md, "Effort") and writes the figure
//! `docs/figures/effort_tradeoff.svg`:
//!
//! ```sh
//! cargo run --release -p host-hil --example effort_tradeoff [-- DRAWS [SEED [OUT.svg]]]
//! ```

use anyhow::{Context, Result};
use host_hil::campaign::{spread::Spread, Campaign, Record};
use host_hil::session::Scenario;
use host_hil::transport::{run_session, Transport};
use plotters::prelude::*;

/// One controller variant of the study.
struct Variant {
    label: String,
    scenario: Scenario,
}

/// The controller before the robustness work: dead zone at the boundary layer (30 mm/s), no
/// disturbance observer, unbounded command filter, reversal by the sign of w_d − ŵ, no
/// conditional integration.
fn before(mut s: Scenario) -> Scenario {
    let g = &mut s.controller.gains;
    g.phi_m_s = 0.03;
    g.adapt_deadzone_m_s = 0.0;
    g.dob_tau_s = 0.0;
    g.cmd_accel_max_nm_s2 = 0.0;
    g.reversal_rate_nm_s = 0.0;
    g.freeze_cross_nm = 0.0;
    g.u_headroom_frac = 0.0;
    s
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    if v.is_empty() {
        f64::NAN
    } else {
        v[v.len() / 2]
    }
}

/// (label, pass rate ON, incomplete ON, median u_limited_frac, median u_tv, default-run λ RMS,
/// default-run u_limited_frac, default-run u_tv, default-run OFF u_tv)
struct Row {
    label: String,
    pass: f64,
    incomplete: usize,
    ulim_med: f64,
    tv_med: f64,
    lam_rms_default: f64,
    pos_max_default: f64,
    ulim_default: f64,
    tv_default: f64,
    tv_default_off: f64,
}

fn study(v: &Variant, draws: u64, seed: u64) -> Result<Row> {
    let c = Campaign {
        base: v.scenario,
        spread: Spread::default(),
        draws,
        seed,
    };
    let idx: Vec<u64> = (0..draws).collect();
    let recs = c.run(&idx, 2, &|| {})?;
    let on: Vec<&Record> = recs.iter().filter(|r| r.compensation).collect();
    let pass = on.iter().filter(|r| r.verdict().pass).count() as f64 / on.len() as f64;
    let incomplete = on.iter().filter(|r| !r.completed).count();
    let done: Vec<&&Record> = on.iter().filter(|r| r.completed).collect();
    let ulim_med = median(done.iter().map(|r| r.metric("u_limited_frac")).collect());
    let tv_med = median(done.iter().map(|r| r.metric("u_tv_nm_per_s")).collect());
    let run = |comp: bool| -> Result<host_hil::session::Metrics> {
        let s = Scenario {
            compensation: comp,
            ..v.scenario
        };
        Ok(run_session(&s, &Transport::default(), None, |_, _| {})?.metrics)
    };
    let d_on = run(true)?;
    let d_off = run(false)?;
    Ok(Row {
        label: v.label.clone(),
        pass,
        incomplete,
        ulim_med,
        tv_med,
        lam_rms_default: d_on.contact_force_err_rms_n,
        pos_max_default: d_on.pos_err_max_m,
        ulim_default: d_on.u_limited_frac,
        tv_default: d_on.u_tv_nm_per_s,
        tv_default_off: d_off.u_tv_nm_per_s,
    })
}

/// Short x-axis label of a variant.
fn short(label: &str) -> String {
    label
        .replace("A unbounded", "A = inf")
        .replace(", no headroom bound", "")
        .replace(", headroom ", " / hr ")
        .replace(" (default)", " *")
}

fn figure(path: &std::path::Path, rows: &[Row]) -> Result<(), Box<dyn std::error::Error>> {
    let root = SVGBackend::new(path, (1000, 620)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(330);
    let n = rows.len();
    let labels: Vec<String> = rows.iter().map(|r| short(&r.label)).collect();
    let panel = |area: &DrawingArea<SVGBackend, plotters::coord::Shift>,
                 title: &str,
                 y_desc: &str,
                 y_max: f64,
                 value: &dyn Fn(&Row) -> f64|
     -> Result<(), Box<dyn std::error::Error>> {
        let lab = labels.clone();
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 17))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..n as f64, 0.0..y_max)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(2 * n + 1)
            .x_label_formatter(&move |x| {
                let i = x.floor() as usize;
                if (x - i as f64 - 0.5).abs() < 0.01 && i < lab.len() {
                    lab[i].clone()
                } else {
                    String::new()
                }
            })
            .y_desc(y_desc)
            .draw()?;
        chart.draw_series(rows.iter().enumerate().map(|(i, r)| {
            let c = if r.label.starts_with("before") {
                RED
            } else {
                BLUE
            };
            Rectangle::new(
                [(i as f64 + 0.2, 0.0), (i as f64 + 0.8, value(r))],
                c.mix(0.7).filled(),
            )
        }))?;
        Ok(())
    };
    panel(
        &top,
        "default campaign, compensation on: fraction of draws passing (* = default)",
        "pass rate",
        1.05,
        &|r| r.pass,
    )?;
    let ulim_max = rows.iter().map(|r| 100.0 * r.ulim_med).fold(0.5, f64::max) * 1.2;
    panel(
        &bottom,
        "median share of motor-torque samples at the ±200 N·m limit, %",
        "u at limit, %",
        ulim_max,
        &|r| 100.0 * r.ulim_med,
    )?;
    root.present()?;
    Ok(())
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let draws: u64 = args.first().map_or(Ok(200), |s| s.parse())?;
    let seed: u64 = args.get(1).map_or(Ok(1), |s| s.parse())?;
    let out = args
        .get(2)
        .map_or("docs/figures/effort_tradeoff.svg".into(), |s| s.clone());
    let base = Scenario::default();
    let mut variants = vec![Variant {
        label: "before".into(),
        scenario: before(base),
    }];
    let d = base.controller.gains;
    // (A, headroom): the command filter's acceleration bound and its torque-headroom bound.
    for (a, hr) in [
        (0.0, 0.0),
        (2500.0, 0.0),
        (1800.0, 0.0),
        (5000.0, 1.0),
        (5000.0, 0.9),
        (5000.0, 0.8),
        (2500.0, 0.9),
    ] {
        let mut s = base;
        s.controller.gains.cmd_accel_max_nm_s2 = a;
        s.controller.gains.u_headroom_frac = hr;
        let mut label = if a == 0.0 {
            "A unbounded".to_string()
        } else if hr == 0.0 {
            format!("A = {a:.0}, no headroom bound")
        } else {
            format!("A = {a:.0}, headroom {hr}")
        };
        if a == d.cmd_accel_max_nm_s2 && hr == d.u_headroom_frac {
            label += " (default)";
        }
        variants.push(Variant { label, scenario: s });
    }
    println!(
        "| controller | campaign ON pass | ON runs not completed | median u at limit | median u TV, N·m/s | default run: pos max | λ RMS | u at limit | u TV on / off |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let mut rows = Vec::new();
    for v in &variants {
        let r = study(v, draws, seed).with_context(|| format!("variant {}", v.label))?;
        println!(
            "| {} | {:.1} % | {} | {:.2} % | {:.0} | {:.3} mm | {:.3} N | {:.2} % | {:.0} / {:.0} ({:.1}×) |",
            r.label,
            100.0 * r.pass,
            r.incomplete,
            100.0 * r.ulim_med,
            r.tv_med,
            1e3 * r.pos_max_default,
            r.lam_rms_default,
            100.0 * r.ulim_default,
            r.tv_default,
            r.tv_default_off,
            r.tv_default / r.tv_default_off
        );
        if r.tv_default_off == 0.0 {
            eprintln!(
                "note: {}: the uncompensated default run did not complete",
                r.label
            );
        }
        rows.push(r);
    }
    figure(std::path::Path::new(&out), &rows).map_err(|e| anyhow::anyhow!("figure: {e}"))?;
    eprintln!("wrote {out}");
    Ok(())
}
