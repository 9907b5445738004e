//! `hil check DIR`: the verdict on a run folder (`metrics.json`, `config.json`, `trace.csv`,
//! `frames.log`, as `hil run` writes them), so that scripts ask the binary instead of keeping
//! their own copy of the thresholds.
//!
//! What is judged:
//! - the run completed;
//! - the acceptance thresholds ([`crate::run::acceptance::THRESHOLDS`]) when the settled window is at
//!   least [`MIN_SETTLED_WINDOW_S`] long; λ > 0 and the constraint residual (both over the whole
//!   run) always;
//! - with [`Options::clean`]: no deadline misses, no rejected frames, no controller faults (a run
//!   without injected faults);
//! - with [`Options::same_as`]: `trace.csv` byte-identical to the reference run's, and every
//!   TorqueCmd frame in `frames.log` identical to the reference's (the controller commands the
//!   same torques, bit for bit);
//! - with [`Options::step_cost`]: the step cost a firmware reports in its Status frames.

use crate::run::acceptance::{self, Bound, Threshold, CONSTRAINT_RESIDUAL_MAX_M};
use crate::run::session::Metrics;
use anyhow::{Context, Result};
use can_protocol::FrameKind;
use std::path::{Path, PathBuf};

/// The shortest settled window over which the acceptance thresholds are judged, s. The
/// thresholds were set for the 15 s window of the default 20 s run; the firmware-in-the-loop
/// script judged them from 10 s runs (a 5 s window, about one period of x1d = −0.1 sin t) and
/// this keeps that rule.
pub const MIN_SETTLED_WINDOW_S: f64 = 5.0;

/// What to judge besides completion and the thresholds.
#[derive(Clone, Debug, Default)]
pub struct Options {
    /// Also require no deadline misses, no rejected frames and no controller faults.
    pub clean: bool,
    /// A reference run folder whose `trace.csv` and TorqueCmd frames must be identical.
    pub same_as: Option<PathBuf>,
    /// Require a plausible step cost from the controller's Status frames (metrics.json
    /// `controller_step_cost`: 0 < mean ≤ max, at most 1000 steps of a window over budget).
    pub step_cost: bool,
}

/// One criterion of the verdict.
#[derive(Clone, Debug, PartialEq)]
pub struct Criterion {
    /// What was checked.
    pub name: String,
    /// `Some(pass)` when judged, `None` when not applicable (the reason is in `detail`).
    pub pass: Option<bool>,
    /// The values behind it.
    pub detail: String,
}

/// The verdict on one run folder.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// Every criterion, in the order printed.
    pub criteria: Vec<Criterion>,
}

impl Report {
    /// No judged criterion failed.
    pub fn pass(&self) -> bool {
        self.criteria.iter().all(|c| c.pass != Some(false))
    }

    /// The report as printed by `hil check`: one line per criterion, then the verdict.
    pub fn render(&self, dir: &Path) -> String {
        let width = self
            .criteria
            .iter()
            .map(|c| c.name.len())
            .max()
            .unwrap_or(0);
        let mut out = format!("check {}\n", dir.display());
        for c in &self.criteria {
            let tag = match c.pass {
                Some(true) => "PASS",
                Some(false) => "FAIL",
                None => "skip",
            };
            out += &format!("  {tag}  {:<width$}  {}\n", c.name, c.detail);
        }
        let failed = self
            .criteria
            .iter()
            .filter(|c| c.pass == Some(false))
            .count();
        let judged = self.criteria.iter().filter(|c| c.pass.is_some()).count();
        out += &format!(
            "{}: {} passed, {failed} failed\n",
            if failed == 0 { "PASS" } else { "FAIL" },
            judged - failed
        );
        out
    }
}

fn read_json(path: &Path) -> Result<serde_json::Value> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("invalid JSON in {}", path.display()))
}

fn threshold_criterion(t: &Threshold, m: &Metrics) -> Criterion {
    let v = (t.get)(m);
    Criterion {
        name: threshold_name(t),
        pass: Some(t.passes_value(v)),
        detail: format!(
            "{} (needs {})",
            crate::run::display::with_unit(v, t.unit),
            t.describe_limit()
        ),
    }
}

/// A threshold's line name: for people, then as in metrics.json ("max position error
/// (pos_err_max_m)").
fn threshold_name(t: &Threshold) -> String {
    format!("{} ({})", t.label, t.metric)
}

/// The data fields of the TorqueCmd frames of a candump log, in order.
pub fn torque_commands(frames_log: &str) -> Vec<&str> {
    let prefix = format!("{:03X}##", FrameKind::TorqueCmd.id());
    frames_log
        .lines()
        .filter_map(|l| l.split_whitespace().nth(2))
        .filter(|w| w.starts_with(&prefix))
        .collect()
}

/// Judge the run folder `dir`. Errors: a file the verdict needs is missing or unreadable.
pub fn check_run(dir: &Path, opt: &Options) -> Result<Report> {
    // A folder a run is still writing holds another run's files or none yet (a run of both
    // cases owns the folder above its case folders too).
    let owner = crate::run::output::lock_owner(dir).or_else(|| {
        dir.parent()
            .filter(|p| !p.as_os_str().is_empty())
            .and_then(crate::run::output::lock_owner)
    });
    if let Some(owner) = owner {
        anyhow::bail!(
            "{} is being written by a running hil process, {owner}: check it once that run \
             has ended",
            dir.display()
        );
    }
    let raw = read_json(&dir.join("metrics.json"))?;
    let m: Metrics = serde_json::from_value(raw.clone())
        .with_context(|| format!("{}: not a hil metrics.json", dir.display()))?;
    let scn = crate::run::output::read_scenario(&dir.join("config.json"))?;
    let mut criteria = Vec::new();

    criteria.push(Criterion {
        name: "run completed".into(),
        pass: Some(m.completed),
        detail: match (&m.stop_cause, raw.get("error").and_then(|e| e.as_str())) {
            (_, Some(e)) => {
                let by = raw.get("signal").and_then(|s| s.as_str());
                format!(
                    "error: {e}{} at t = {} s",
                    by.map_or(String::new(), |s| format!(" by {s}")),
                    m.sim_time_s
                )
            }
            (Some(c), None) => format!("stopped at {:?} s: {c}", m.stop_time_s),
            (None, None) => format!("{} steps, {} s simulated", m.steps, m.sim_time_s),
        },
    });

    let window_s = (m.sim_time_s - scn.settle_s).max(0.0);
    for t in &acceptance::THRESHOLDS {
        if t.bound == Bound::Above || window_s >= MIN_SETTLED_WINDOW_S {
            criteria.push(threshold_criterion(t, &m));
        } else {
            criteria.push(Criterion {
                name: threshold_name(t),
                pass: None,
                detail: format!(
                    "settled window t ≥ {} s is {window_s:.1} s, shorter than {MIN_SETTLED_WINDOW_S} s",
                    scn.settle_s
                ),
            });
        }
    }
    let r = m.constraint_residual_max_m;
    criteria.push(Criterion {
        name: "constraint residual (constraint_residual_max_m)".into(),
        pass: Some(r <= CONSTRAINT_RESIDUAL_MAX_M),
        detail: format!(
            "{} m (needs ≤ {CONSTRAINT_RESIDUAL_MAX_M:e} m)",
            if r == 0.0 {
                "0".to_string()
            } else {
                format!("{r:.2e}")
            }
        ),
    });

    if opt.clean {
        let count = |k: &str| raw.get(k).and_then(|v| v.as_u64());
        for key in ["deadline_misses", "frames_rejected_total"] {
            let n = count(key);
            criteria.push(Criterion {
                name: key.into(),
                pass: Some(n == Some(0)),
                detail: n.map_or("missing from metrics.json".into(), |n| n.to_string()),
            });
        }
        let faults = raw.get("controller_faults").and_then(|v| v.as_array());
        criteria.push(Criterion {
            name: "controller_faults".into(),
            pass: Some(faults.is_some_and(|f| f.is_empty())),
            detail: faults.map_or("missing from metrics.json".into(), |f| {
                serde_json::Value::Array(f.clone()).to_string()
            }),
        });
    }

    if opt.step_cost {
        let sc = raw.get("controller_step_cost").filter(|v| !v.is_null());
        let field = |k: &str| sc.and_then(|v| v.get(k)).and_then(|v| v.as_u64());
        let (mean, max, over) = (
            field("mean_cycles"),
            field("max_cycles"),
            field("over_budget"),
        );
        let ok = matches!((mean, max, over), (Some(a), Some(b), Some(c)) if 0 < a && a <= b && c <= 1000);
        criteria.push(Criterion {
            name: "controller_step_cost from Status".into(),
            pass: Some(ok),
            detail: sc.map_or("not reported (null)".into(), |v| v.to_string()),
        });
    }

    if let Some(refdir) = &opt.same_as {
        let read = |d: &Path, f: &str| {
            std::fs::read(d.join(f)).with_context(|| {
                // A run made with --no-trace or --no-frames-log says so in its metrics.json.
                let why = read_json(&d.join("metrics.json"))
                    .ok()
                    .and_then(|m| m.get(f).and_then(|v| v.as_str()).map(str::to_string));
                match why {
                    Some(w) => format!("cannot read {}: {w}", d.join(f).display()),
                    None => format!("cannot read {}", d.join(f).display()),
                }
            })
        };
        let (a, b) = (read(dir, "trace.csv")?, read(refdir, "trace.csv")?);
        criteria.push(Criterion {
            name: "trace.csv identical to the reference".into(),
            pass: Some(a == b),
            detail: format!(
                "{} vs {} bytes{}",
                a.len(),
                b.len(),
                if a == b { ", identical" } else { ", DIFFERENT" }
            ),
        });
        let (fa, fb) = (read(dir, "frames.log")?, read(refdir, "frames.log")?);
        let (fa, fb) = (String::from_utf8_lossy(&fa), String::from_utf8_lossy(&fb));
        let (ca, cb) = (torque_commands(&fa), torque_commands(&fb));
        let differ =
            ca.iter().zip(&cb).filter(|(x, y)| x != y).count() + ca.len().abs_diff(cb.len());
        criteria.push(Criterion {
            name: "TorqueCmd frames identical to the reference".into(),
            pass: Some(differ == 0 && !cb.is_empty()),
            detail: format!("{} vs {} frames, {differ} differ", ca.len(), cb.len()),
        });
    }
    Ok(Report { criteria })
}
