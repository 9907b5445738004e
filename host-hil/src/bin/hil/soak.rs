//! `hil soak`: one long run in windows (the study itself is `host_hil::campaign::soak`).

use crate::run::progress_bar;
use crate::{parse_sensors, OnOff};
use anyhow::{bail, Result};
use host_hil::run::output;
use host_hil::run::session::Scenario;
use std::path::PathBuf;

#[derive(clap::Args)]
pub(crate) struct SoakArgs {
    /// Length of the run, s.
    #[arg(long, default_value_t = 3600.0, allow_hyphen_values = true)]
    duration: f64,
    /// Length of each window, s.
    #[arg(long, default_value_t = 600.0, allow_hyphen_values = true)]
    window: f64,
    /// Sensor model: a preset (ideal, typical, harsh) or a JSON file.
    #[arg(long, value_parser = parse_sensors)]
    sensors: Option<host_hil::sim::sensors::SensorConfig>,
    /// A scenario file (a config.json of an earlier run).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Hysteresis compensation.
    #[arg(long, value_enum, ignore_case = true, default_value = "on")]
    compensation: OnOff,
    /// Output directory.
    #[arg(long, default_value = "results/soak")]
    out: PathBuf,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

pub(crate) fn cmd(a: SoakArgs) -> Result<()> {
    use host_hil::campaign::soak;
    use host_hil::run::acceptance::SOAK_DRIFT_MAX;
    if !(a.window.is_finite() && a.window >= soak::REFERENCE_S) {
        bail!(
            "--window must be at least {} s (the reference window), got {}",
            soak::REFERENCE_S,
            a.window
        );
    }
    let mut scn = match &a.config {
        Some(p) => output::read_scenario(p)?,
        None => Scenario::default(),
    };
    scn.duration_s = a.duration;
    scn.compensation = a.compensation == OnOff::On;
    if let Some(s) = a.sensors {
        scn.plant.sensors = s;
    }
    host_hil::run::validate::check_scenario(&scn)
        .map_err(|e| anyhow::anyhow!("invalid run: {e}"))?;
    if a.duration < scn.settle_s + soak::REFERENCE_S + a.window {
        bail!(
            "--duration {} s is shorter than the reference window (to {} s) and one window of {} s",
            a.duration,
            scn.settle_s + soak::REFERENCE_S,
            a.window
        );
    }
    output::prepare_dir(&a.out)?;
    let pb = progress_bar(a.quiet, scn.steps(), "soak");
    let dt = scn.plant.dt_s;
    let s = soak::run_soak(
        &scn,
        &host_hil::campaign::campaign_transport(),
        a.window,
        |k, _| {
            pb.set_position(k);
            pb.set_message(format!("{:.0} s", k as f64 * dt));
        },
    )?;
    pb.finish_and_clear();
    std::fs::write(a.out.join("soak.csv"), soak::csv(&s))?;
    let drift: serde_json::Map<String, serde_json::Value> = s
        .drift()
        .into_iter()
        .map(|(k, v)| (k.to_string(), serde_json::json!(v)))
        .collect();
    let json = serde_json::json!({
        "duration_s": a.duration,
        "window_s": a.window,
        "sensors": scn.plant.sensors.preset_name().unwrap_or("custom"),
        "compensation": scn.compensation,
        "completed": s.completed,
        "stop_cause": s.stop_cause,
        "reference": s.reference,
        "windows": s.windows,
        "drift_last_vs_reference": drift,
        "drift_last_vs_first": s
            .drift_from_first()
            .into_iter()
            .map(|(k, v)| (k.to_string(), serde_json::json!(v)))
            .collect::<serde_json::Map<String, serde_json::Value>>(),
        "drift_max": SOAK_DRIFT_MAX,
    });
    std::fs::write(
        a.out.join("soak.json"),
        serde_json::to_string_pretty(&json)?,
    )?;
    soak::write_figure(&a.out.join("soak.svg"), &s)
        .map_err(|e| anyhow::anyhow!("writing soak.svg: {e}"))?;
    let Some(last) = s.windows.last() else {
        bail!("the run measured no window");
    };
    println!(
        "\n{:<30} {:>13} {:>13} {:>21} {:>9} {:>9}",
        "metric",
        format!("{:.0}–{:.0} s", s.reference.t0_s, s.reference.t1_s),
        format!("{:.0}–{:.0} s", last.t0_s, last.t1_s),
        "15 s pieces: median",
        "vs 5–20 s",
        "vs first"
    );
    let units: [(&str, f64, &str); 7] = [
        ("max position error", 1e3, "mm"),
        ("RMS position error", 1e3, "mm"),
        ("RMS contact-force error", 1.0, "N"),
        ("max contact-force error", 1.0, "N"),
        ("total variation of u", 1.0, "N·m/s"),
        ("largest one-cycle change of u", 1.0, "N·m"),
        ("RMS of u", 1.0, "N·m"),
    ];
    let d_ref = s.drift();
    let d_first = s.drift_from_first();
    let (mut ok_ref, mut ok_first) = (true, true);
    let mark = |d: f64| {
        if d.abs() <= SOAK_DRIFT_MAX {
            "✓"
        } else {
            "✗"
        }
    };
    for (i, (label, scale, unit)) in units.iter().enumerate() {
        let (r, l, m) = (
            s.reference.whole.named()[i].1,
            last.whole.named()[i].1,
            last.matched.named()[i].1,
        );
        let (lo, hi) = last.spread[i];
        let (dr, df) = (d_ref[i].1, d_first.get(i).map_or(f64::NAN, |d| d.1));
        ok_ref &= dr.abs() <= SOAK_DRIFT_MAX;
        ok_first &= df.abs() <= SOAK_DRIFT_MAX;
        println!(
            "{label:<30} {:>13} {:>13} {:>21} {:>+7.1}% {} {:>+6.1}% {}",
            format!("{:.4} {unit}", r * scale),
            format!("{:.4} {unit}", l * scale),
            format!("{:.4} ({:.3}–{:.3})", m * scale, lo * scale, hi * scale),
            100.0 * dr,
            mark(dr),
            100.0 * df,
            mark(df)
        );
    }
    let g = |w: &soak::Window| {
        format!(
            "{:.3} {:.3} {:.3}",
            w.gains_end[0], w.gains_end[1], w.gains_end[2]
        )
    };
    println!(
        "adaptive gains â0 â1 â2 at {:.0} s: {}; at {:.0} s: {}; at the end: {}",
        s.reference.t1_s,
        g(&s.reference),
        s.windows[s.windows.len() / 2].t1_s,
        g(&s.windows[s.windows.len() / 2]),
        g(last)
    );
    let verdict = |ok: bool| {
        if ok {
            "every metric"
        } else {
            "NOT every metric"
        }
    };
    println!(
        "last window, length-matched: {} within ±{:.0} % of t = {:.0}–{:.0} s, {} within ±{:.0} % of the first window; wrote {}",
        verdict(ok_ref),
        100.0 * SOAK_DRIFT_MAX,
        s.reference.t0_s,
        s.reference.t1_s,
        verdict(ok_first),
        100.0 * SOAK_DRIFT_MAX,
        a.out.display()
    );
    if !s.completed {
        bail!(
            "the run stopped early: {}",
            s.stop_cause.as_deref().unwrap_or("unknown cause")
        );
    }
    Ok(())
}
