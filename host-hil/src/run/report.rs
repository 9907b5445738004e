//! Printed reports: the bus-load budget (`hil bus-load`).

use can_protocol::bus_load::{
    budget, control_path_with_events, worst_cycle, worst_cycle_with_events, DATA_BPS, MAX_LOAD,
    NOMINAL_BPS,
};
use can_protocol::Schedule;

/// Print every frame's worst-case bits and time and the worst 1 ms cycle.
pub fn print_bus_load() {
    println!(
        "CAN FD, 11-bit ids, BRS: {} kbit/s nominal, {} Mbit/s data; worst-case bit stuffing\n",
        NOMINAL_BPS / 1000,
        DATA_BPS / 1_000_000
    );
    println!(
        "{:<16} {:>5} {:>4} {:>12} {:>9} {:>9} {:>9}",
        "frame", "id", "len", "schedule", "nom bits", "data bits", "time µs"
    );
    for f in budget() {
        let sched = match f.schedule {
            Schedule::EveryCycle => "1 ms".to_string(),
            Schedule::Slotted { period, offset } => format!("{period} ms @{offset}"),
            Schedule::Event => "event".to_string(),
        };
        println!(
            "{:<16} 0x{:03X} {:>4} {:>12} {:>9} {:>9} {:>9.1}",
            f.name, f.id, f.len, sched, f.bits.nominal, f.bits.data, f.time_us
        );
    }
    let w = worst_cycle();
    println!(
        "\nworst cycle (k mod hyperperiod = {}): {:.1} µs of 1000 µs = {:.1} % (budget {:.0} %)",
        w.cycle,
        w.busy_us,
        100.0 * w.load(),
        100.0 * MAX_LOAD
    );
    let c = control_path_with_events();
    println!(
        "control-loop frames + one Command + one Fault: {:.1} µs = {:.1} % (budget {:.0} %)",
        c.busy_us,
        100.0 * c.load(),
        100.0 * MAX_LOAD
    );
    let e = worst_cycle_with_events();
    println!(
        "worst cycle + one Command, one Fault and one CommandAck (rare; reported, not budgeted): {:.1} µs = {:.1} %",
        e.busy_us,
        100.0 * e.load()
    );
}

/// A table cell of `s`, padded to `width` characters (not bytes: "λ", "✓" and "·" are one).
fn pad(s: &str, width: usize) -> String {
    format!("{s:<width$}")
}

/// The end-of-run table of `hil run`: one column per case (`(name, metrics)`), the metrics of
/// the settled window in engineering units with ✓/✗ against the acceptance thresholds and the
/// effort bounds (`crate::run::acceptance`, for a torque limit `u_max_nm`), the bound in the last
/// column; then the wall time of each case.
pub fn run_table(cases: &[(&str, &crate::run::session::Metrics)], u_max_nm: f64) -> String {
    use crate::run::acceptance::{
        effort_bounds, Threshold, CONSTRAINT_RESIDUAL_MAX_M, MM, N, THRESHOLDS,
    };
    use crate::run::display::with_unit;
    use crate::run::session::Metrics;
    type Get = fn(&Metrics) -> f64;
    /// A row: label, the value of each case as text, the bound (empty: shown, not judged).
    struct Row {
        label: String,
        cells: Vec<String>,
        bound: String,
    }
    let judged = |t: &Threshold| Row {
        label: t.label.to_string(),
        cells: cases
            .iter()
            .map(|(_, m)| {
                let v = (t.get)(m);
                let mark = if t.passes_value(v) { "✓" } else { "✗" };
                format!("{} {mark}", with_unit(v, t.unit))
            })
            .collect(),
        bound: t.describe_limit(),
    };
    let shown = |label: &str, get: Get, unit| Row {
        label: label.to_string(),
        cells: cases.iter().map(|(_, m)| with_unit(get(m), unit)).collect(),
        bound: String::new(),
    };
    let th = |metric: &str| {
        THRESHOLDS
            .iter()
            .find(|t| t.metric == metric)
            .unwrap_or_else(|| unreachable!("{metric} is a threshold"))
    };
    let mut rows = vec![
        judged(th("pos_err_max_m")),
        shown("RMS position error", |m| m.pos_err_rms_m, MM),
        judged(th("contact_force_err_rms_n")),
        judged(th("contact_force_err_max_n")),
        judged(th("internal_force_err_max_n")),
        shown(
            "RMS internal-force error",
            |m| m.internal_force_err_rms_n,
            N,
        ),
        judged(th("lambda_min_n")),
    ];
    rows.push(Row {
        label: "constraint residual".into(),
        cells: cases
            .iter()
            .map(|(_, m)| {
                let r = m.constraint_residual_max_m;
                let mark = if r <= CONSTRAINT_RESIDUAL_MAX_M {
                    "✓"
                } else {
                    "✗"
                };
                if r == 0.0 {
                    format!("0 m {mark}")
                } else {
                    format!("{r:.1e} m {mark}")
                }
            })
            .collect(),
        bound: format!("≤ {CONSTRAINT_RESIDUAL_MAX_M:e} m"),
    });
    rows.push(Row {
        label: "motor torque at its limit (share)".into(),
        cells: cases
            .iter()
            .map(|(_, m)| {
                if m.u_limited_frac.is_nan() {
                    "–".into()
                } else {
                    format!("{:.1} %", 100.0 * m.u_limited_frac)
                }
            })
            .collect(),
        bound: String::new(),
    });
    rows.extend(effort_bounds(u_max_nm).iter().map(judged));
    let settle = cases.first().map_or(f64::NAN, |(_, m)| m.settle_s);
    let head = format!("t ≥ {settle} s (λ, residual: whole run)");
    let w0 = rows
        .iter()
        .map(|r| r.label.chars().count())
        .chain([head.chars().count()])
        .max()
        .unwrap_or(0)
        + 2;
    let wc: Vec<usize> = (0..cases.len())
        .map(|i| {
            rows.iter()
                .map(|r| r.cells[i].chars().count())
                .chain([cases[i].0.chars().count()])
                .max()
                .unwrap_or(0)
                + 3
        })
        .collect();
    let mut out = pad(&head, w0);
    for (i, (name, _)) in cases.iter().enumerate() {
        out += &pad(name, wc[i]);
    }
    out += "acceptance\n";
    for r in &rows {
        out += &pad(&r.label, w0);
        for (i, c) in r.cells.iter().enumerate() {
            out += &pad(c, wc[i]);
        }
        out += r.bound.trim_end();
        out = out.trim_end().to_string();
        out.push('\n');
    }
    let walls: Vec<String> = cases
        .iter()
        .map(|(name, m)| format!("{name} {:.2} s", m.wall_time_s))
        .collect();
    out += &format!("wall time: {}\n", walls.join(", "));
    out
}

/// The table `hil campaign` prints: pass rates per acceptance threshold (human labels with
/// their bounds), completion and faults, from a campaign's `summary.json` value `s`.
pub fn campaign_table(s: &serde_json::Value) -> String {
    use crate::run::acceptance::THRESHOLDS;
    let pct = |v: &serde_json::Value| {
        v.as_f64()
            .map_or("–".to_string(), |x| format!("{:.1} %", 100.0 * x))
    };
    let mut rows: Vec<[String; 3]> = vec![[
        "every threshold, run completed".into(),
        pct(&s["on"]["pass_rate"]),
        pct(&s["off"]["pass_rate"]),
    ]];
    for t in THRESHOLDS {
        rows.push([
            t.describe(),
            pct(&s["on"]["pass_rate_per_threshold"][t.metric]),
            pct(&s["off"]["pass_rate_per_threshold"][t.metric]),
        ]);
    }
    let count = |case: &str, k: &str| s[case][k].as_u64().unwrap_or(0);
    rows.push([
        "runs completed".into(),
        format!("{} of {}", count("on", "completed"), count("on", "runs")),
        format!("{} of {}", count("off", "completed"), count("off", "runs")),
    ]);
    let faults = |case: &str| {
        let list: Vec<String> = s[case]["fault_counts"]
            .as_object()
            .map(|m| {
                m.iter()
                    .map(|(k, n)| format!("{} {k}", n.as_u64().unwrap_or(0)))
                    .collect()
            })
            .unwrap_or_default();
        if list.is_empty() {
            "none".to_string()
        } else {
            list.join(", ")
        }
    };
    rows.push([
        "runs ended by a controller fault".into(),
        faults("on"),
        faults("off"),
    ]);
    let w0 = rows.iter().map(|r| r[0].chars().count()).max().unwrap_or(0) + 2;
    let w1 = rows
        .iter()
        .map(|r| r[1].chars().count())
        .max()
        .unwrap_or(0)
        .max(16)
        + 2;
    let num = |k: &str| s[k].as_f64().map_or("?".to_string(), |x| format!("{x}"));
    let mut out = format!(
        "{} draws, seed {}, t ≥ {} s of {} s\n",
        num("draws"),
        num("seed"),
        num("settle_s"),
        num("duration_s")
    );
    out += &format!(
        "{}{}{}\n",
        pad("share of draws passing", w0),
        pad("compensation on", w1),
        "compensation off"
    );
    for r in &rows {
        out += &format!("{}{}{}\n", pad(&r[0], w0), pad(&r[1], w1), r[2]);
    }
    out += &format!(
        "compensation on beats off in RMS position error: {} of the draws\n",
        pct(&s["on_beats_off_pos_err_rms_rate"])
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::session::Metrics;

    fn metrics() -> Metrics {
        Metrics {
            pos_err_max_m: 7.9964e-5,
            pos_err_rms_m: 2.8e-5,
            contact_force_err_rms_n: 0.051,
            contact_force_err_max_n: 0.73,
            internal_force_err_max_n: 0.32,
            internal_force_err_rms_n: 0.05,
            lambda_min_n: 9.1774,
            u_tv_nm_per_s: 1986.6,
            du_max_nm: 40.0,
            u_peak_nm: 150.0,
            settle_s: 5.0,
            completed: true,
            wall_time_s: 0.32,
            ..Default::default()
        }
    }

    #[test]
    fn the_run_table_is_in_engineering_units_judged_by_the_one_definition() {
        let on = metrics();
        let off = Metrics {
            pos_err_max_m: 8.2e-4,
            contact_force_err_rms_n: 0.14,
            u_peak_nm: 195.0,
            ..metrics()
        };
        let t = run_table(&[("on", &on), ("off", &off)], 200.0);
        let line = |label: &str| {
            t.lines()
                .find(|l| l.starts_with(label))
                .unwrap_or_else(|| panic!("no {label} row in\n{t}"))
                .split_whitespace()
                .collect::<Vec<_>>()
                .join(" ")
        };
        assert_eq!(
            line("max position error"),
            "max position error 0.080 mm ✓ 0.82 mm ✓ ≤ 1 mm"
        );
        assert_eq!(
            line("RMS contact-force error"),
            "RMS contact-force error 0.051 N ✓ 0.14 N ✗ ≤ 0.1 N"
        );
        assert_eq!(
            line("minimum contact force"),
            "minimum contact force λ 9.2 N ✓ 9.2 N ✓ > 0 N"
        );
        assert_eq!(
            line("total variation"),
            "total variation of u, worst joint 1 987 N·m/s ✓ 1 987 N·m/s ✓ ≤ 6 000 N·m/s"
        );
        // The peak bound is 0.9 of the torque limit, strictly.
        assert_eq!(
            line("largest motor torque"),
            "largest motor torque |u| 150 N·m ✓ 195 N·m ✗ < 180 N·m"
        );
        // A metric not measured is a dash and fails.
        let stopped = Metrics {
            pos_err_max_m: f64::NAN,
            ..metrics()
        };
        let t = run_table(&[("on", &stopped)], 200.0);
        assert!(t.contains("max position error"), "{t}");
        assert!(
            t.lines()
                .any(|l| l.starts_with("max position error") && l.contains("– ✗")),
            "{t}"
        );
    }

    #[test]
    fn the_campaign_table_has_labels_with_their_bounds() {
        let s = serde_json::json!({
            "draws": 20, "seed": 1, "settle_s": 5.0, "duration_s": 20.0,
            "on": {"pass_rate": 1.0, "runs": 20, "completed": 20, "fault_counts": {},
                   "pass_rate_per_threshold": {"pos_err_max_m": 1.0}},
            "off": {"pass_rate": 0.0, "runs": 20, "completed": 15,
                    "fault_counts": {"ContactLost": 5},
                    "pass_rate_per_threshold": {"pos_err_max_m": 0.3}},
            "on_beats_off_pos_err_rms_rate": 1.0,
        });
        let t = campaign_table(&s);
        assert!(t.contains("max position error ≤ 1 mm"), "{t}");
        assert!(t.contains("RMS contact-force error ≤ 0.1 N"), "{t}");
        assert!(t.contains("minimum contact force λ > 0 N"), "{t}");
        assert!(t.contains("15 of 20"), "{t}");
        assert!(t.contains("5 ContactLost"), "{t}");
        assert!(!t.contains("pos_err_max_m"), "{t}");
    }
}
