//! README.md's table of the default run ("What the run shows"), generated from the recorded
//! metrics of that run (`docs/figures/metrics_{on,off}.json`, which `scripts/update-figures`
//! writes) and the acceptance thresholds of [`host_hil::run::acceptance`], between the markers
//! `<!-- generated: run-metrics -->` … `<!-- end generated: run-metrics -->`; and its table of
//! the default campaign ("Robustness", markers `campaign`) from the recorded summaries of seeds
//! 1 and 2 (`docs/figures/campaign_summary.json`, `campaign_summary_seed2.json`); and its
//! table of the firmware's cost (markers `firmware-cost`) from a recorded QEMU run
//! (`docs/figures/firmware_metrics.json`).
//! `host-hil/tests/readme.rs` fails when README.md is stale;
//! `cargo xtask docs` rewrites it.

use anyhow::{anyhow, Context, Result};
use host_hil::run::acceptance::{
    CONSTRAINT_RESIDUAL_MAX_M, DU_MAX_FRAC, THRESHOLDS, U_PEAK_FRAC, U_TV_MAX_NM_PER_S,
};
use host_hil::run::display::{grouped, sig2};
use host_hil::run::session::Metrics;
use std::fmt::{self, Write};
use std::path::Path;

/// The marker name of the generated table in README.md.
pub const SECTION: &str = "run-metrics";

/// The marker name of the generated campaign table in README.md.
pub const CAMPAIGN_SECTION: &str = "campaign";

/// The marker name of the generated firmware-cost table in README.md.
pub const FIRMWARE_SECTION: &str = "firmware-cost";

/// The marker name of the generated real-time table in README.md and docs/vcan.md.
pub const LATENCY_SECTION: &str = "latency";

fn mark(pass: bool) -> &'static str {
    if pass {
        "✓"
    } else {
        "✗"
    }
}

/// The acceptance cell of the threshold on `metric`, in display units (`scale` per SI unit).
fn acceptance(metric: &str, on: &Metrics, scale: f64, unit: &str) -> String {
    let t = THRESHOLDS
        .iter()
        .find(|t| t.metric == metric)
        .unwrap_or_else(|| unreachable!("{metric} is a threshold"));
    let op = t.bound.symbol();
    let limit = t.limit * scale;
    if limit == 0.0 {
        format!("{op} 0 {}", mark(t.passes(on)))
    } else {
        format!("{op} {limit} {unit} {}", mark(t.passes(on)))
    }
}

/// A row of the run table: label, the metric, how it is shown, the acceptance cell.
type Row<'a> = (
    &'a str,
    fn(&Metrics) -> f64,
    &'a dyn Fn(f64) -> String,
    String,
);

/// An effort row: a [`Row`] and its bound.
type EffortRow<'a> = (
    &'a str,
    fn(&Metrics) -> f64,
    &'a dyn Fn(f64) -> String,
    String,
    f64,
);

/// The torque limit of the default controller, N·m (the table is of the default scenario).
fn u_max_nm() -> f64 {
    f64::from(
        host_hil::run::session::Scenario::default()
            .controller
            .u_max_nm,
    )
}

/// Writes the table (header, rows, source line): compensation on with ideal sensors (`on`) and
/// with `typical` sensors (`typ`), and off with ideal sensors (`off`); the acceptance column
/// judges both compensated runs.
pub fn write_table(on: &Metrics, typ: &Metrics, off: &Metrics, w: &mut dyn Write) -> fmt::Result {
    writeln!(
        w,
        "| metric | on, ideal sensors | on, `typical` sensors | off, ideal sensors | acceptance (both on) |"
    )?;
    writeln!(w, "|---|---|---|---|---|")?;
    let mm = |x: f64| format!("{} mm", sig2(x * 1e3));
    let n = |x: f64| format!("{} N", sig2(x));
    let nm = |x: f64| format!("{} N·m", sig2(x));
    let both = |a: String, b: String| {
        if a.ends_with('✓') && b.ends_with('✓') {
            a
        } else {
            b
        }
    };
    let acc = |metric: &str, scale: f64, unit: &str| {
        both(
            acceptance(metric, on, scale, unit),
            acceptance(metric, typ, scale, unit),
        )
    };
    let rows: [Row; 6] = [
        (
            "max position error",
            |m| m.pos_err_max_m,
            &mm,
            acc("pos_err_max_m", 1e3, "mm"),
        ),
        (
            "RMS position error",
            |m| m.pos_err_rms_m,
            &mm,
            String::new(),
        ),
        (
            "RMS contact-force error",
            |m| m.contact_force_err_rms_n,
            &n,
            acc("contact_force_err_rms_n", 1.0, "N"),
        ),
        (
            "max contact-force error",
            |m| m.contact_force_err_max_n,
            &n,
            acc("contact_force_err_max_n", 1.0, "N"),
        ),
        (
            "max internal-force error",
            |m| m.internal_force_err_max_n,
            &n,
            acc("internal_force_err_max_n", 1.0, "N"),
        ),
        (
            "minimum contact force λ",
            |m| m.lambda_min_n,
            &n,
            acc("lambda_min_n", 1.0, "N"),
        ),
    ];
    for (label, get, fmt_v, acc) in &rows {
        writeln!(
            w,
            "| {label} | {} | {} | {} | {acc} |",
            fmt_v(get(on)),
            fmt_v(get(typ)),
            fmt_v(get(off))
        )?;
    }
    let r = |m: &Metrics| {
        let x = m.constraint_residual_max_m;
        if x == 0.0 {
            "0 m".to_string()
        } else {
            format!("{x:.1e} m")
        }
    };
    let res_ok = |m: &Metrics| m.constraint_residual_max_m <= CONSTRAINT_RESIDUAL_MAX_M;
    writeln!(
        w,
        "| constraint residual | {} | {} | {} | ≤ {CONSTRAINT_RESIDUAL_MAX_M:e} m {} |",
        r(on),
        r(typ),
        r(off),
        mark(res_ok(on) && res_ok(typ))
    )?;
    let u_max = u_max_nm();
    let effort: [EffortRow; 3] = [
        (
            "total variation of u, worst joint",
            |m| m.u_tv_nm_per_s,
            &|x| format!("{} N·m/s", grouped(x)),
            format!("≤ {} N·m/s", grouped(U_TV_MAX_NM_PER_S)),
            U_TV_MAX_NM_PER_S,
        ),
        (
            "largest one-cycle change of u",
            |m| m.du_max_nm,
            &nm,
            format!("≤ {}", nm(DU_MAX_FRAC * u_max)),
            DU_MAX_FRAC * u_max,
        ),
        (
            "largest motor torque \\|u\\|",
            |m| m.u_peak_nm,
            &nm,
            format!("< {}", nm(U_PEAK_FRAC * u_max)),
            U_PEAK_FRAC * u_max,
        ),
    ];
    for (i, (label, get, fmt_v, bound, limit)) in effort.iter().enumerate() {
        // The peak must stay strictly below its bound, the others at most at theirs.
        let ok = |m: &Metrics| {
            if i == 2 {
                get(m) < *limit
            } else {
                get(m) <= *limit
            }
        };
        writeln!(
            w,
            "| {label} | {} | {} | {} | {bound} {} |",
            fmt_v(get(on)),
            fmt_v(get(typ)),
            fmt_v(get(off)),
            mark(ok(on) && ok(typ))
        )?;
    }
    writeln!(
        w,
        "\n(`docs/figures/metrics_{{on,on_typical,off}}.json`, written by `scripts/update-figures`.)"
    )
}

/// Writes the campaign table from the summaries of `hil campaign` (summary.json): columns
/// (label, summary, case "on"/"off"), rows the pass rates, faults, effort and on-versus-off.
pub fn write_campaign_table(
    cols: &[(&str, &serde_json::Value, &str)],
    w: &mut dyn Write,
) -> fmt::Result {
    let get = |v: &serde_json::Value, path: &[&str]| {
        path.iter()
            .try_fold(v, |v, k| v.get(*k))
            .and_then(|v| v.as_f64())
    };
    // Pass rates of 200 draws step by 0.5 %: one decimal.
    let pct = |x: Option<f64>| x.map_or("–".to_string(), |x| format!("{:.1} %", 100.0 * x));
    let draws = cols
        .first()
        .and_then(|c| get(c.1, &["draws"]))
        .unwrap_or(0.0);
    write!(w, "| {draws} draws, thresholds of the table above |")?;
    for (label, _, _) in cols {
        write!(w, " {label} |")?;
    }
    writeln!(w)?;
    writeln!(w, "|---|{}", "---|".repeat(cols.len()))?;
    let cells = |w: &mut dyn Write, label: &str, f: &dyn Fn(&serde_json::Value, &str) -> String| {
        write!(w, "| {label} |")?;
        for (_, v, case) in cols {
            write!(w, " {} |", f(v, case))?;
        }
        writeln!(w)
    };
    let rate = |t: Option<&'static str>| {
        move |v: &serde_json::Value, case: &str| {
            pct(match t {
                None => get(v, &[case, "pass_rate"]),
                Some(t) => get(v, &[case, "pass_rate_per_threshold", t]),
            })
        }
    };
    cells(w, "all five thresholds", &rate(None))?;
    cells(w, "max position error ≤ 1 mm", &rate(Some("pos_err_max_m")))?;
    cells(
        w,
        "RMS contact-force error ≤ 0.1 N",
        &rate(Some("contact_force_err_rms_n")),
    )?;
    let faults = |v: &serde_json::Value, case: &str| {
        let counts = v.get(case).and_then(|c| c.get("fault_counts"));
        let list: Vec<String> = counts
            .and_then(|c| c.as_object())
            .map(|m| {
                m.iter()
                    .map(|(k, n)| format!("{} ({k})", n.as_u64().unwrap_or(0)))
                    .collect()
            })
            .unwrap_or_default();
        if list.is_empty() {
            "0".to_string()
        } else {
            list.join(", ")
        }
    };
    cells(w, "runs ended by a controller fault", &faults)?;
    let tv = |v: &serde_json::Value, case: &str| {
        get(v, &[case, "metrics", "u_tv_nm_per_s", "p50"])
            .map_or("–".into(), |x| format!("{} N·m/s", grouped(x)))
    };
    cells(w, "median total variation of u", &tv)?;
    let peak = |v: &serde_json::Value, case: &str| {
        get(v, &[case, "metrics", "u_peak_nm", "max"])
            .map_or("–".into(), |x| format!("{} N·m", sig2(x)))
    };
    cells(w, "largest \\|u\\| of any draw", &peak)?;
    let beats = |v: &serde_json::Value, case: &str| {
        if case == "on" {
            pct(get(v, &["on_beats_off_pos_err_rms_rate"]))
        } else {
            String::new()
        }
    };
    cells(w, "on beats off in position RMS", &beats)?;
    writeln!(
        w,
        "\n(`docs/figures/campaign_summary*.json`, written by `scripts/update-figures`.)"
    )
}

/// Writes the firmware-cost table from the metrics.json of a QEMU firmware-in-the-loop run
/// (`docs/figures/firmware_metrics.json`, recorded by `scripts/update-figures --firmware`). The
/// budget is the firmware's own (`STEP_BUDGET_UNITS` in firmware/src/profile.rs), which the
/// host reports in the key `over_budget_<budget>`.
pub fn write_firmware_table(m: &serde_json::Value, w: &mut dyn Write) -> fmt::Result {
    let obj = |k: &str| m.get(k).and_then(|v| v.as_object());
    let num = |o: Option<&serde_json::Map<String, serde_json::Value>>, k: &str| {
        o.and_then(|o| o.get(k)).and_then(|v| v.as_f64())
    };
    let (run, win, cyc) = (
        obj("firmware_step_run"),
        obj("firmware_step"),
        obj("firmware_cycle"),
    );
    let budget = run
        .and_then(|o| {
            o.keys()
                .find_map(|k| k.strip_prefix("over_budget_")?.parse::<f64>().ok())
        })
        .unwrap_or(f64::NAN);
    // Instructions at 170 MHz and one instruction per cycle.
    let cell = |x: Option<f64>| {
        x.map_or("–".to_string(), |x| {
            format!("{} ({:.1} µs)", grouped(x), x / 170.0)
        })
    };
    let over = |o: Option<&serde_json::Map<String, serde_json::Value>>| {
        o.and_then(|o| o.iter().find(|(k, _)| k.starts_with("over_budget_")))
            .and_then(|(_, v)| v.as_f64())
    };
    writeln!(
        w,
        "| per 1 ms cycle | mean | max | budget {:.0} µs = {} |",
        budget / 170.0,
        grouped(budget)
    )?;
    writeln!(w, "|---|---|---|---|")?;
    let steps = num(run, "steps").unwrap_or(0.0);
    writeln!(
        w,
        "| control step: decode the completing sensor frame, `Controller::step`, encode and queue TorqueCmd, all {} steps of the run | {} | {} | {} of {} steps over |",
        grouped(steps),
        cell(num(run, "mean")),
        cell(num(run, "max")),
        over(run).map_or("–".into(), grouped),
        grouped(steps)
    )?;
    let last = num(win, "last_step").unwrap_or(0.0);
    let first = last - num(win, "steps").unwrap_or(0.0) + 1.0;
    writeln!(
        w,
        "| the same, steps {}–{} (the last window) | {} | {} | {} over |",
        grouped(first),
        grouped(last),
        cell(num(win, "mean")),
        cell(num(win, "max")),
        over(win).map_or("–".into(), grouped)
    )?;
    let share = num(cyc, "mean").map_or("–".into(), |x| format!("{:.1} %", x / 170.0 / 10.0));
    writeln!(
        w,
        "| the node's whole work per cycle (same window): four sensor frames, the step, Telemetry/Heartbeat/Status, ticks | {} | {} | {share} of the 1 ms cycle |",
        cell(num(cyc, "mean")),
        cell(num(cyc, "max"))
    )?;
    let misses = m
        .get("deadline_misses")
        .and_then(|v| v.as_u64())
        .unwrap_or(0);
    let note = if misses > 0 {
        format!(
            " That run had {misses} lockstep deadline miss(es) (the host was loaded), after which \
             its frames no longer match the SIL node's; the counts are the firmware's own."
        )
    } else {
        String::new()
    };
    writeln!(
        w,
        "\n(`docs/figures/firmware_metrics.json`, the 20 s QEMU run recorded by \
         `scripts/update-figures --firmware`.{note})"
    )
}

/// The real-time table (README "Real time", docs/vcan.md) from the figures recorded by
/// `scripts/latency-figures` (`docs/figures/latency.json`): wake-up lateness with and without
/// the real-time set-up next to cyclictest's, and the targets of the 60 s real-time run.
pub fn write_latency_table(v: &serde_json::Value, w: &mut dyn Write) -> fmt::Result {
    let f = |x: &serde_json::Value| match x.as_f64() {
        Some(us) if us < 10.0 => format!("{us:.1}"),
        Some(us) => format!("{us:.0}"),
        None => "-".into(),
    };
    writeln!(
        w,
        "As of {}, this host ({}), {}; each line {} s of 1 ms cycles unless it says otherwise; \
         wake-up lateness, µs:",
        v["date"].as_str().unwrap_or("?"),
        v["host"].as_str().unwrap_or("?"),
        v["load"].as_str().unwrap_or("?"),
        v["seconds_each"]
    )?;
    writeln!(w)?;
    writeln!(
        w,
        "| measured | scheduling | p50 | p99 | max | cycles late by > 500 µs |"
    )?;
    writeln!(w, "|---|---|---|---|---|---|")?;
    let rt = &v["realtime_60s"];
    let other = &v["realtime_other_20s"];
    let rows: [(&str, &str, &serde_json::Value); 7] = [
        (
            "`cyclictest -m -p 80`",
            "SCHED_FIFO 80",
            &v["cyclictest_fifo80"],
        ),
        (
            "`hil latency`",
            "SCHED_FIFO 80, memory locked",
            &v["hil_latency_fifo80"],
        ),
        (
            "`cyclictest` (no `-p`)",
            "SCHED_OTHER",
            &v["cyclictest_other"],
        ),
        (
            "`hil latency --rt-priority 0`",
            "SCHED_OTHER",
            &v["hil_latency_other"],
        ),
        (
            "`hil run --timing realtime`, 60 s: the plant's cycle",
            "SCHED_FIFO 80, memory locked",
            rt,
        ),
        (
            "`cyclictest -m -p 80` beside that run, 60 s",
            "SCHED_FIFO 80",
            &v["cyclictest_fifo80_beside_realtime_60s"],
        ),
        (
            "`hil run --timing realtime --rt-priority 0`, 20 s",
            "SCHED_OTHER",
            other,
        ),
    ];
    for (what, sched, x) in rows {
        writeln!(
            w,
            "| {what} | {sched} | {} | {} | {} | {} |",
            f(&x["p50_us"]),
            f(&x["p99_us"]),
            f(&x["max_us"]),
            x["late_over_half_cycle"]
        )?;
    }
    writeln!(w)?;
    let t = &v["targets"];
    let dev = v["tracking_deviation_rt_vs_lockstep"].as_object();
    let worst = dev.and_then(|d| {
        d.iter()
            .filter_map(|(k, x)| Some((k, x.as_f64()?)))
            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
    });
    let ct = &v["cyclictest_fifo80_beside_realtime_60s"];
    let ratio =
        rt["p99_us"].as_f64().unwrap_or(f64::NAN) / ct["p99_us"].as_f64().unwrap_or(f64::NAN);
    let ok = |k: &str| mark(t[k].as_bool() == Some(true));
    writeln!(
        w,
        "Targets of the 60 s real-time run (compensation on, the build beside): {} with {} \
         deadline misses {}; tracking metrics within 1 % of the lockstep run's: {} {}; the \
         plant's p99 {} µs = {ratio:.1}× cyclictest's {} µs beside it (at most 2×) {}.",
        if rt["completed"] == true {
            "completed".to_string()
        } else {
            format!(
                "stopped at t = {:.3} s ({})",
                rt["sim_time_s"].as_f64().unwrap_or(f64::NAN),
                rt["stop_cause"].as_str().unwrap_or("?")
            )
        },
        rt["deadline_misses"],
        ok("completed_without_deadline_miss"),
        match worst {
            Some((k, x)) => format!("worst `{k}` {:+.2} %", 100.0 * x),
            None => "not measured".into(),
        },
        ok("tracking_within_1_percent"),
        f(&rt["p99_us"]),
        f(&ct["p99_us"]),
        ok("plant_p99_within_2x_cyclictest"),
    )?;
    let outcome = |r: &serde_json::Value, dev: &serde_json::Value| {
        if r["completed"] == true {
            let worst = dev.as_object().and_then(|d| {
                d.iter()
                    .filter_map(|(k, x)| Some((k, x.as_f64()?)))
                    .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
            });
            format!(
                "completed with {} deadline misses{}",
                r["deadline_misses"],
                worst.map_or(String::new(), |(k, x)| format!(
                    ", tracking metrics within {:.2} % of the lockstep run's (worst `{k}`)",
                    100.0 * x.abs()
                ))
            )
        } else {
            format!(
                "stopped at t = {:.3} s: {}",
                r["sim_time_s"].as_f64().unwrap_or(f64::NAN),
                r["stop_cause"].as_str().unwrap_or("?")
            )
        }
    };
    writeln!(
        w,
        "With the host node's watchdog at 50 cycles (`--watchdog-cycles 50`) the same 60 s run {}.",
        outcome(
            &v["realtime_60s_watchdog50"],
            &v["tracking_deviation_watchdog50_vs_lockstep"]
        )
    )?;
    writeln!(
        w,
        "Without the set-up (`--rt-priority 0`), the 20 s run {}.",
        outcome(other, &serde_json::Value::Null)
    )?;
    writeln!(
        w,
        "\n(`docs/figures/latency.json`, measured by `scripts/latency-figures`.)"
    )
}

fn read_json(path: &Path) -> Result<serde_json::Value> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))
}

fn read_metrics(path: &Path) -> Result<Metrics> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text)
        .with_context(|| format!("{}: not a hil metrics.json", path.display()))
}

/// A generated section's writer.
type WriteSection<'a> = dyn Fn(&mut dyn Write) -> fmt::Result + 'a;

/// README.md (at `root`) as it should be: the generated table from the recorded metrics.
pub fn regenerate(root: &Path) -> Result<String> {
    let readme =
        std::fs::read_to_string(root.join("README.md")).context("cannot read README.md")?;
    let on = read_metrics(&root.join("docs/figures/metrics_on.json"))?;
    let off = read_metrics(&root.join("docs/figures/metrics_off.json"))?;
    let typ = read_metrics(&root.join("docs/figures/metrics_on_typical.json"))?;
    let s1 = read_json(&root.join("docs/figures/campaign_summary.json"))?;
    let s2 = read_json(&root.join("docs/figures/campaign_summary_seed2.json"))?;
    let t1 = read_json(&root.join("docs/figures/campaign_summary_typical.json"))?;
    let t2 = read_json(&root.join("docs/figures/campaign_summary_typical_seed2.json"))?;
    let h1 = read_json(&root.join("docs/figures/campaign_summary_harsh.json"))?;
    let fw = read_json(&root.join("docs/figures/firmware_metrics.json"))?;
    let mut out = String::new();
    let run = |w: &mut dyn Write| write_table(&on, &typ, &off, w);
    let campaign = |w: &mut dyn Write| {
        write_campaign_table(
            &[
                ("on, ideal, seed 1", &s1, "on"),
                ("on, ideal, seed 2", &s2, "on"),
                ("on, `typical`, seed 1", &t1, "on"),
                ("on, `typical`, seed 2", &t2, "on"),
                ("on, `harsh`, seed 1", &h1, "on"),
                ("off, ideal, seed 1", &s1, "off"),
            ],
            w,
        )
    };
    let firmware = |w: &mut dyn Write| write_firmware_table(&fw, w);
    let sections: [(&'static str, &WriteSection); 3] = [
        (SECTION, &run),
        (CAMPAIGN_SECTION, &campaign),
        (FIRMWARE_SECTION, &firmware),
    ];
    crate::protocol_tables::splice_sections(&readme, &sections, &mut out)
        .map_err(|e| anyhow!("README.md: {e:?}"))?;
    Ok(out)
}

/// The recorded real-time figures (`scripts/latency-figures`).
pub const LATENCY_FIGURES: &str = "docs/figures/latency.json";

/// docs/vcan.md (at `root`) as it should be: its real-time table from [`LATENCY_FIGURES`].
pub fn regenerate_vcan_doc(root: &Path) -> Result<String> {
    let doc = std::fs::read_to_string(root.join(VCAN_DOC)).context("cannot read docs/vcan.md")?;
    let lat = read_json(&root.join(LATENCY_FIGURES))?;
    let latency = |w: &mut dyn Write| write_latency_table(&lat, w);
    let sections: [(&'static str, &WriteSection); 1] = [(LATENCY_SECTION, &latency)];
    let mut out = String::new();
    crate::protocol_tables::splice_sections(&doc, &sections, &mut out)
        .map_err(|e| anyhow!("{VCAN_DOC}: {e:?}"))?;
    Ok(out)
}

/// The document on the SocketCAN and real-time sessions.
pub const VCAN_DOC: &str = "docs/vcan.md";
