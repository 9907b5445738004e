//! The controller on real sensors: the measurements behind docs/results.md, "Sensors and
//! effort". Prints Markdown tables and writes `docs/figures/sensor_study.json` and
//! `docs/figures/effort_tradeoff.svg`:
//!
//! ```sh
//! cargo run --release -p host-hil --example sensor_study [-- DRAWS [SEED]]
//! ```
//!
//! 1. The default scenario (compensation on, through the frames) per sensor model: the
//!    presets, and `typical` with only its encoders or only its force sensors.
//! 2. The torque headroom (`gains.u_headroom_frac`) against accuracy and robustness: the
//!    default campaign with ideal sensors, and the default run with ideal and `typical`
//!    sensors, per headroom.
//! 3. The object observer's bandwidth (`estimator.link_rad_s`) against robustness and torque
//!    smoothness: the campaign with ideal and with `typical` sensors (its force biases fixed
//!    at the preset's, so that the bias frontier below does not mask it).
//! 4. The contact-force sensor's bias against the pass rate: the default campaign with
//!    `typical` sensors, its draws grouped by |bias of λ|.

use anyhow::Result;
use host_hil::campaign::{spread::Spread, Campaign, Record};
use host_hil::link::transport::{run_session, Transport};
use host_hil::run::session::{Metrics, Scenario};
use host_hil::sim::sensors::{SensorConfig, Velocity};
use plotters::prelude::*;
use serde_json::json;

fn default_run(scn: &Scenario) -> Result<Metrics> {
    Ok(run_session(scn, &Transport::default(), None, |_, _| {})?.metrics)
}

/// The campaign's compensated records.
fn campaign(base: Scenario, spread: Spread, draws: u64, seed: u64) -> Result<Vec<Record>> {
    let c = Campaign {
        base,
        spread,
        draws,
        seed,
    };
    let idx: Vec<u64> = (0..draws).collect();
    let recs = c.run(&idx, 2, &|| {})?;
    Ok(recs.into_iter().filter(|r| r.compensation).collect())
}

fn pass_rate(recs: &[Record]) -> f64 {
    recs.iter().filter(|r| r.verdict().pass).count() as f64 / recs.len().max(1) as f64
}

fn faults(recs: &[Record]) -> usize {
    recs.iter().filter(|r| r.fault_code.is_some()).count()
}

fn median_of(recs: &[Record], metric: &str) -> f64 {
    let mut v: Vec<f64> = recs
        .iter()
        .filter(|r| r.completed)
        .map(|r| r.metric(metric))
        .collect();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

fn mm(x: f64) -> String {
    format!("{:.3} mm", 1e3 * x)
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let draws: u64 = args.first().map_or(Ok(200), |s| s.parse())?;
    let seed: u64 = args.get(1).map_or(Ok(1), |s| s.parse())?;
    let base = Scenario::default();
    let mut out = serde_json::Map::new();

    // 1. Sensor models, default run.
    let typ = SensorConfig::TYPICAL;
    let encoders_only = SensorConfig { force: None, ..typ };
    let forces_only = SensorConfig {
        link_encoder: None,
        motor_encoder: None,
        velocity: Velocity::Ideal,
        ..typ
    };
    let models = [
        ("ideal", SensorConfig::IDEAL),
        ("typical", typ),
        ("harsh", SensorConfig::HARSH),
        ("typical encoders only", encoders_only),
        ("typical force sensors only", forces_only),
    ];
    println!("| sensors | pos max | λ RMS | u total variation, worst joint | u RMS | largest one-cycle change of u | largest \\|u\\| |");
    println!("|---|---|---|---|---|---|---|");
    let mut rows = Vec::new();
    for (name, sensors) in models {
        let mut s = base;
        s.plant.sensors = sensors;
        let m = default_run(&s)?;
        println!(
            "| {name} | {} | {:.3} N | {:.0} N·m/s | {:.1} N·m | {:.1} N·m | {:.1} N·m |",
            mm(m.pos_err_max_m),
            m.contact_force_err_rms_n,
            m.u_tv_nm_per_s,
            m.u_rms_nm,
            m.du_max_nm,
            m.u_peak_nm
        );
        rows.push(json!({"sensors": name, "metrics": m}));
    }
    out.insert("sensor_models".into(), json!(rows));

    // 2. Headroom.
    println!("\n| torque headroom | campaign pass, ideal | runs ended by a fault | default run: pos max | λ RMS | largest \\|u\\| | u TV | with `typical`: largest \\|u\\| | u TV |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let mut rows = Vec::new();
    let mut fig = Vec::new();
    for hr in [0.45f32, 0.55, 0.65, 0.75, 0.85] {
        let mut s = base;
        s.controller.gains.u_headroom_frac = hr;
        let recs = campaign(s, Spread::default(), draws, seed)?;
        let m = default_run(&s)?;
        let mut st = s;
        st.plant.sensors = typ;
        let mt = default_run(&st)?;
        let default = if hr == base.controller.gains.u_headroom_frac {
            " (default)"
        } else {
            ""
        };
        println!(
            "| {hr}{default} | {:.1} % | {} | {} | {:.3} N | {:.0} N·m | {:.0} N·m/s | {:.0} N·m | {:.0} N·m/s |",
            100.0 * pass_rate(&recs),
            faults(&recs),
            mm(m.pos_err_max_m),
            m.contact_force_err_rms_n,
            m.u_peak_nm,
            m.u_tv_nm_per_s,
            mt.u_peak_nm,
            mt.u_tv_nm_per_s
        );
        fig.push((
            f64::from(hr),
            pass_rate(&recs),
            m.u_peak_nm,
            m.contact_force_err_rms_n,
        ));
        rows.push(json!({"headroom": hr, "campaign_pass": pass_rate(&recs), "campaign_faults": faults(&recs), "ideal": m, "typical": mt}));
    }
    out.insert("headroom".into(), json!(rows));

    // 3. Object observer bandwidth.
    let mut no_bias = Spread::default();
    for i in 1..=5 {
        no_bias.factors.remove(&format!("force_bias{i}_n"));
    }
    println!("\n| object observer bandwidth | campaign pass, ideal | faults | campaign pass, `typical` (biases fixed) | faults | median u TV, `typical` | default run, `typical`: u TV |");
    println!("|---|---|---|---|---|---|---|");
    let mut rows = Vec::new();
    for bw in [40.0f32, 60.0, 80.0] {
        let mut s = base;
        s.controller.estimator.link_rad_s = bw;
        let ri = campaign(s, Spread::default(), draws, seed)?;
        let mut st = s;
        st.plant.sensors = typ;
        let rt = campaign(st, no_bias.clone(), draws, seed)?;
        let mt = default_run(&st)?;
        let default = if bw == base.controller.estimator.link_rad_s {
            " (default)"
        } else {
            ""
        };
        println!(
            "| {bw} rad/s{default} | {:.1} % | {} | {:.1} % | {} | {:.0} N·m/s | {:.0} N·m/s |",
            100.0 * pass_rate(&ri),
            faults(&ri),
            100.0 * pass_rate(&rt),
            faults(&rt),
            median_of(&rt, "u_tv_nm_per_s"),
            mt.u_tv_nm_per_s
        );
        rows.push(json!({"link_rad_s": bw, "pass_ideal": pass_rate(&ri), "faults_ideal": faults(&ri), "pass_typical_fixed_bias": pass_rate(&rt), "faults_typical": faults(&rt), "median_tv_typical": median_of(&rt, "u_tv_nm_per_s"), "default_tv_typical": mt.u_tv_nm_per_s}));
    }
    out.insert("observer_bandwidth".into(), json!(rows));

    // 4. Contact-force bias.
    let mut st = base;
    st.plant.sensors = typ;
    let recs = campaign(st, Spread::default(), draws, seed)?;
    let bias_col = host_hil::campaign::spread::FACTORS
        .iter()
        .position(|f| f.name == "force_bias5_n")
        .expect("factor");
    println!("\n| |bias of the λ sensor| | draws | pass | failing the λ RMS bound |");
    println!("|---|---|---|---|");
    let mut rows = Vec::new();
    for (lo, hi) in [(0.0, 0.03), (0.03, 0.06), (0.06, 0.08), (0.08, 0.1)] {
        let group: Vec<Record> = recs
            .iter()
            .filter(|r| (lo..hi).contains(&r.factors[bias_col].abs()))
            .cloned()
            .collect();
        let lam_fail = group
            .iter()
            .filter(|r| {
                let x = r.metric("contact_force_err_rms_n");
                x.is_nan() || x > 0.1
            })
            .count();
        println!(
            "| {lo:.2}–{hi:.2} N | {} | {:.1} % | {} |",
            group.len(),
            100.0 * pass_rate(&group),
            lam_fail
        );
        rows.push(json!({"lo_n": lo, "hi_n": hi, "draws": group.len(), "pass": pass_rate(&group), "lambda_rms_failures": lam_fail}));
    }
    println!(
        "| all | {} | {:.1} % | |",
        recs.len(),
        100.0 * pass_rate(&recs)
    );
    out.insert("lambda_bias".into(), json!(rows));
    out.insert("draws".into(), json!(draws));
    out.insert("seed".into(), json!(seed));
    std::fs::write(
        "docs/figures/sensor_study.json",
        serde_json::to_string_pretty(&out)?,
    )?;
    figure(
        std::path::Path::new("docs/figures/effort_tradeoff.svg"),
        &fig,
    )
    .map_err(|e| anyhow::anyhow!("figure: {e}"))?;
    eprintln!("wrote docs/figures/sensor_study.json and docs/figures/effort_tradeoff.svg");
    Ok(())
}

/// Pass rate and largest |u| against the headroom.
fn figure(
    path: &std::path::Path,
    pts: &[(f64, f64, f64, f64)],
) -> Result<(), Box<dyn std::error::Error>> {
    let root = SVGBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(300);
    let mut c = ChartBuilder::on(&top)
        .caption(
            "Default campaign, ideal sensors: draws passing all five thresholds",
            ("sans-serif", 17),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(0.4..0.9, 0.0..100.0)?;
    c.configure_mesh()
        .x_desc("torque headroom (share of u_max)")
        .y_desc("pass rate [%]")
        .draw()?;
    c.draw_series(LineSeries::new(
        pts.iter().map(|p| (p.0, 100.0 * p.1)),
        BLUE.stroke_width(2),
    ))?;
    c.draw_series(
        pts.iter()
            .map(|p| Circle::new((p.0, 100.0 * p.1), 4, BLUE.filled())),
    )?;
    let mut c = ChartBuilder::on(&bottom)
        .caption(
            "Default run, ideal sensors: largest |u| (the limit is 200 N·m)",
            ("sans-serif", 17),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(0.4..0.9, 0.0..200.0)?;
    c.configure_mesh()
        .x_desc("torque headroom (share of u_max)")
        .y_desc("largest |u| [N·m]")
        .draw()?;
    c.draw_series(LineSeries::new(
        pts.iter().map(|p| (p.0, p.2)),
        RED.stroke_width(2),
    ))?;
    c.draw_series(pts.iter().map(|p| Circle::new((p.0, p.2), 4, RED.filled())))?;
    root.present()?;
    Ok(())
}
