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

fn figure(path: &std::path::Path, rows: &[Row]) -> Result<(), Box<dyn std::error::Error>> {
    let root = SVGBackend::new(path, (900, 520)).into_drawing_area();
    root.fill(&WHITE)?;
    let tv_max = rows.iter().map(|r| r.tv_med).fold(0.0, f64::max) * 1.15;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "accuracy vs torque effort (default campaign, compensation on)",
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..tv_max, 0.0..1.05)?;
    chart
        .configure_mesh()
        .x_desc("median total variation of u, worst joint [N·m/s]")
        .y_desc("fraction of draws passing")
        .draw()?;
    chart.draw_series(rows.iter().map(|r| {
        let c = if r.label.starts_with("before") {
            RED
        } else {
            BLUE
        };
        EmptyElement::at((r.tv_med, r.pass))
            + Circle::new((0, 0), 6, c.filled())
            + Text::new(
                format!("{} (u at limit {:.2} %)", r.label, 100.0 * r.ulim_med),
                (8, -14),
                ("sans-serif", 13),
            )
    }))?;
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
    for a in [0.0, 5000.0, 3500.0, 2500.0, 1800.0, 1200.0] {
        let mut s = base;
        s.controller.gains.cmd_accel_max_nm_s2 = a;
        let label = if a == 0.0 {
            "A unbounded".to_string()
        } else if a == base.controller.gains.cmd_accel_max_nm_s2 {
            format!("A = {a:.0} (default)")
        } else {
            format!("A = {a:.0}")
        };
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
        rows.push(r);
    }
    figure(std::path::Path::new(&out), &rows).map_err(|e| anyhow::anyhow!("figure: {e}"))?;
    eprintln!("wrote {out}");
    Ok(())
}
