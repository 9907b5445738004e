//! `hil campaign`: a robustness study. N draws of the true plant from a spread file, each run
//! with compensation on and off through the frames (in-process node, lockstep), metrics only,
//! in parallel; per-run rows in `campaign.csv`, a summary in `summary.json` and figures.
//! Every draw is a function of (seed, index) alone, so `--jobs`, `--shard` and `merge` do not
//! change a single byte of `campaign.csv` or `summary.json` (docs/campaign.md).
//!
//! The folder holds the studies built on metrics-only runs through the frames: this campaign
//! and `hil soak` ([`soak`]), one long run measured in windows.

pub mod figures;
pub mod resume;
pub mod soak;
pub mod spread;

use crate::link::transport::{run_session_metrics, Transport};
use crate::run::acceptance::{self, THRESHOLDS};
use crate::run::session::{Metrics, Scenario, SessionError};
use anyhow::{bail, ensure, Context, Result};
use rayon::prelude::*;
use serde_json::{json, Value};
use spread::{Spread, FACTORS};
use std::collections::BTreeMap;
use std::path::Path;

/// What a campaign is: the base scenario (the controller's configuration and the nominal true
/// plant that the spread varies), the spread, the number of draws and the seed.
#[derive(Clone, Debug, PartialEq)]
pub struct Campaign {
    /// Base scenario; `compensation` is set per run.
    pub base: Scenario,
    /// Which plant factors are drawn, how.
    pub spread: Spread,
    /// Number of draws (indices 0..draws).
    pub draws: u64,
    /// Seed of every draw's random numbers.
    pub seed: u64,
}

/// The default number of draws.
pub const DEFAULT_DRAWS: u64 = 200;
/// The default seed.
pub const DEFAULT_SEED: u64 = 1;

/// A metric of campaign.csv: its name (as in metrics.json) and how to read it.
pub type MetricCol = (&'static str, fn(&Metrics) -> f64);

/// The metrics written per run, in column order (wall time is left out: it would make equal
/// campaigns differ).
pub const METRICS: [MetricCol; 16] = [
    ("pos_err_max_m", |m| m.pos_err_max_m),
    ("pos_err_rms_m", |m| m.pos_err_rms_m),
    ("contact_force_err_max_n", |m| m.contact_force_err_max_n),
    ("contact_force_err_rms_n", |m| m.contact_force_err_rms_n),
    ("internal_force_err_max_n", |m| m.internal_force_err_max_n),
    ("internal_force_err_rms_n", |m| m.internal_force_err_rms_n),
    ("constraint_residual_max_m", |m| m.constraint_residual_max_m),
    ("grasp_residual_max_m", |m| m.grasp_residual_max_m),
    ("lambda_min_n", |m| m.lambda_min_n),
    ("u_limited_frac", |m| m.u_limited_frac),
    ("u_tv_nm_per_s", |m| m.u_tv_nm_per_s),
    ("du_max_nm", |m| m.du_max_nm),
    ("u_rms_nm", |m| m.u_rms_nm),
    ("u_peak_nm", |m| m.u_peak_nm),
    ("steps", |m| m.steps as f64),
    ("sim_time_s", |m| m.sim_time_s),
];

fn metric_index(name: &str) -> usize {
    METRICS
        .iter()
        .position(|(n, _)| *n == name)
        .expect("every threshold metric is a campaign metric")
}

/// One run of a campaign: a draw with compensation on or off.
#[derive(Clone, Debug, PartialEq)]
pub struct Record {
    /// Draw index.
    pub draw: u64,
    /// Compensation on.
    pub compensation: bool,
    /// The true plant's value of every factor, in [`FACTORS`] order.
    pub factors: Vec<f64>,
    /// The metrics, in [`METRICS`] order.
    pub metrics: Vec<f64>,
    /// The run ran its whole duration.
    pub completed: bool,
    /// Simulated time at which an incomplete run stopped, s.
    pub stop_time_s: Option<f64>,
    /// Why it stopped.
    pub stop_cause: Option<String>,
    /// The first controller fault's code name, if the controller sent one.
    pub fault_code: Option<String>,
}

impl Record {
    /// The acceptance verdict (an incomplete run fails).
    pub fn verdict(&self) -> acceptance::Verdict {
        let v = THRESHOLDS.map(|t| self.metrics[metric_index(t.metric)]);
        acceptance::judge_values(&v, self.completed)
    }

    /// The worst acceptance ratio for ranking: +∞ for a run that did not complete or has a NaN.
    pub fn effective_ratio(&self) -> f64 {
        let r = self.verdict().worst_ratio;
        if !self.completed || r.is_nan() {
            f64::INFINITY
        } else {
            r
        }
    }

    /// A metric by name.
    pub fn metric(&self, name: &str) -> f64 {
        self.metrics[metric_index(name)]
    }
}

/// The wire number of a fault code, found from its name among the codes this build knows.
pub fn fault_number(name: &str) -> Option<u8> {
    can_protocol::FaultCode::ALL
        .iter()
        .find(|c| format!("{c:?}") == name)
        .map(|c| c.code())
}

/// Mixed into the campaign seed for the draws' sensor-noise seeds.
const SENSOR_SEED_SALT: u64 = 0x5E45_0125_0000_0000;

impl Campaign {
    /// The scenario of draw `index` with compensation on or off, and its factor values.
    pub fn scenario(&self, index: u64, compensation: bool) -> (Scenario, Vec<f64>) {
        let (mut plant, factors) = self.spread.draw(&self.base.plant, self.seed, index);
        if !plant.sensors.is_ideal() {
            // Each draw's own sensor noise, from (seed, index) like its factors, on a stream
            // apart from theirs.
            let key = self.seed ^ SENSOR_SEED_SALT;
            plant.sensors.seed = crate::sim::rng::DrawRng::new(key, index).next_u64();
        }
        let scn = Scenario {
            plant,
            compensation,
            ..self.base
        };
        (scn, factors)
    }

    /// Run one draw with compensation on or off, metrics only, stopping at a controller fault.
    pub fn run_one(&self, index: u64, compensation: bool) -> Record {
        self.run_one_unless_interrupted(index, compensation).0
    }

    /// [`Campaign::run_one`], and whether a signal stopped the run (its record then holds
    /// what ran, not the draw's result, and is not kept: `--resume` runs it again).
    fn run_one_unless_interrupted(&self, index: u64, compensation: bool) -> (Record, bool) {
        let (scn, factors) = self.scenario(index, compensation);
        let tr = campaign_transport();
        match run_session_metrics(&scn, &tr, |_, _| {}) {
            Ok(res) => {
                let interrupted = matches!(res.error, Some(SessionError::Interrupted));
                let fault_code = res
                    .extra
                    .get("controller_faults")
                    .and_then(|f| f.get(0))
                    .and_then(|f| f.get("code"))
                    .and_then(Value::as_str)
                    .map(str::to_string);
                let m = &res.metrics;
                let rec = Record {
                    draw: index,
                    compensation,
                    factors,
                    metrics: METRICS.iter().map(|(_, f)| f(m)).collect(),
                    completed: m.completed,
                    stop_time_s: m.stop_time_s,
                    // As campaign.csv holds them, so that a record read back from the file
                    // (merge, --resume) is this one.
                    stop_cause: m.stop_cause.as_deref().map(clean),
                    fault_code: fault_code.as_deref().map(clean),
                };
                (rec, interrupted)
            }
            // The plant could not even start (e.g. x1(0) out of reach of the drawn arms).
            Err(e) => (
                Record {
                    draw: index,
                    compensation,
                    factors,
                    metrics: vec![f64::NAN; METRICS.len()],
                    completed: false,
                    stop_time_s: Some(0.0),
                    stop_cause: Some(clean(&format!("{e:#}"))),
                    fault_code: None,
                },
                false,
            ),
        }
    }

    /// Reject, before the first run, a campaign with a plant `hil run` would reject: the
    /// spread ([`Spread::check`]: what it can draw) and every draw of `indices` as drawn
    /// (checked as a config is, and able to start: `validate::check_plant_start`). The error
    /// names the factor and the bound, or the draw and its values.
    pub fn check(&self, indices: &[u64]) -> Result<()> {
        self.spread.check(&self.base.plant)?;
        for &i in indices {
            let (scn, factors) = self.scenario(i, true);
            let why = crate::run::validate::check_plant(&scn.plant)
                .err()
                .or_else(|| crate::run::validate::check_plant_start(&scn.plant).err());
            if let Some(why) = why {
                let drawn: Vec<String> = FACTORS
                    .iter()
                    .zip(&factors)
                    .filter(|(f, _)| self.spread.factors.contains_key(f.name))
                    .map(|(f, x)| format!("{} = {x}", f.name))
                    .collect();
                bail!(
                    "draw {i} (seed {}) is a plant no run accepts: {why}; its drawn factors: {}",
                    self.seed,
                    drawn.join(", ")
                );
            }
        }
        Ok(())
    }

    /// Run the draws `indices` (both cases each) on `jobs` threads; `done()` is called after
    /// every run. Records come back sorted by draw, compensation on first.
    pub fn run(
        &self,
        indices: &[u64],
        jobs: usize,
        done: &(dyn Fn() + Sync),
    ) -> Result<Vec<Record>> {
        let tasks: Vec<(u64, bool)> = indices
            .iter()
            .flat_map(|&i| [(i, true), (i, false)])
            .collect();
        self.run_tasks(&tasks, jobs, &|_| done())
    }

    /// Run `tasks` (draw, compensation) on `jobs` threads; `done(record)` is called as each
    /// run finishes, in the order they finish. After a signal (`crate::run::interrupt`) no run
    /// starts, the runs in progress stop at the end of their cycle and are left out: the
    /// records are those of the runs that finished, sorted by draw, compensation on first.
    pub fn run_tasks(
        &self,
        tasks: &[(u64, bool)],
        jobs: usize,
        done: &(dyn Fn(&Record) + Sync),
    ) -> Result<Vec<Record>> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(jobs)
            .build()
            .context("starting the worker threads")?;
        let mut recs: Vec<Record> = pool.install(|| {
            tasks
                .par_iter()
                .filter_map(|&(i, c)| {
                    if crate::run::interrupt::requested().is_some() {
                        return None;
                    }
                    let (r, interrupted) = self.run_one_unless_interrupted(i, c);
                    if interrupted {
                        return None;
                    }
                    done(&r);
                    Some(r)
                })
                .collect()
        });
        sort_records(&mut recs);
        Ok(recs)
    }

    /// What `campaign.json` records about the campaign (identical for every shard).
    pub fn meta(&self) -> Value {
        json!({
            "seed": self.seed,
            "draws": self.draws,
            "spread": self.spread.to_toml(),
            "base": serde_json::to_value(self.base).expect("scenario serialises"),
        })
    }

    /// Read back what [`Campaign::meta`] wrote.
    pub fn from_meta(v: &Value) -> Result<Self> {
        let seed = v["seed"].as_u64().context("campaign.json: `seed`")?;
        let draws = v["draws"].as_u64().context("campaign.json: `draws`")?;
        let spread = Spread::parse(
            v["spread"].as_str().context("campaign.json: `spread`")?,
            false,
        )
        .context("campaign.json: `spread`")?;
        let base: Scenario =
            serde_json::from_value(v["base"].clone()).context("campaign.json: `base`")?;
        Ok(Self {
            base,
            spread,
            draws,
            seed,
        })
    }
}

/// The transport of every campaign run: the in-process node in lockstep, stopping at the first
/// controller fault.
pub fn campaign_transport() -> Transport {
    Transport {
        stop_on_fault: true,
        ..Transport::default()
    }
}

/// Sort by draw, compensation on first.
pub fn sort_records(recs: &mut [Record]) {
    recs.sort_by_key(|r| (r.draw, !r.compensation));
}

/// Parse `K/N` (1 ≤ K ≤ N).
pub fn parse_shard(s: &str) -> Result<(u64, u64)> {
    let (k, n) = s
        .split_once('/')
        .with_context(|| format!("--shard `{s}`: expected K/N, e.g. 1/4"))?;
    let k: u64 = k
        .trim()
        .parse()
        .with_context(|| format!("--shard `{s}`: K is not a number"))?;
    let n: u64 = n
        .trim()
        .parse()
        .with_context(|| format!("--shard `{s}`: N is not a number"))?;
    ensure!(
        n >= 1 && (1..=n).contains(&k),
        "--shard `{s}`: need 1 ≤ K ≤ N"
    );
    Ok((k, n))
}

/// The draws of shard K of N: every index with index mod N = K − 1.
pub fn shard_indices(draws: u64, k: u64, n: u64) -> Vec<u64> {
    (0..draws).filter(|i| i % n == k - 1).collect()
}

fn fmt_f(x: f64) -> String {
    // Debug formatting: the shortest text that parses back to the same f64 (NaN, inf too).
    format!("{x:?}")
}

fn clean(s: &str) -> String {
    // Free text in a CSV field without quoting: no separators, quotes or line breaks.
    s.replace([',', '\n', '\r', '"'], ";")
}

/// The header of campaign.csv.
pub fn csv_header() -> String {
    let mut h = vec!["draw".to_string(), "compensation".to_string()];
    h.extend(FACTORS.iter().map(|f| f.name.to_string()));
    h.extend(METRICS.iter().map(|(n, _)| n.to_string()));
    h.extend(THRESHOLDS.iter().map(|t| format!("pass_{}", t.metric)));
    for s in [
        "worst_ratio",
        "pass",
        "completed",
        "stop_time_s",
        "stop_cause",
        "fault_code",
        "fault_number",
    ] {
        h.push(s.to_string());
    }
    h.join(",")
}

/// One row of campaign.csv.
pub fn csv_row(r: &Record) -> String {
    let v = r.verdict();
    let mut c = vec![
        r.draw.to_string(),
        if r.compensation { "on" } else { "off" }.to_string(),
    ];
    c.extend(r.factors.iter().map(|&x| fmt_f(x)));
    c.extend(r.metrics.iter().map(|&x| fmt_f(x)));
    c.extend(v.per_threshold.iter().map(|p| p.to_string()));
    c.push(fmt_f(v.worst_ratio));
    c.push(v.pass.to_string());
    c.push(r.completed.to_string());
    c.push(r.stop_time_s.map(fmt_f).unwrap_or_default());
    c.push(r.stop_cause.as_deref().map(clean).unwrap_or_default());
    c.push(r.fault_code.as_deref().map(clean).unwrap_or_default());
    c.push(
        r.fault_code
            .as_deref()
            .and_then(fault_number)
            .map(|n| n.to_string())
            .unwrap_or_default(),
    );
    c.join(",")
}

/// campaign.csv's text: the header and one row per record.
fn csv_text(recs: &[Record]) -> String {
    let mut s = csv_header();
    s.push('\n');
    for r in recs {
        s.push_str(&csv_row(r));
        s.push('\n');
    }
    s
}

/// Write campaign.csv (atomically: whole or as it was).
pub fn write_csv(path: &Path, recs: &[Record]) -> Result<()> {
    crate::run::output::write_atomic(path, csv_text(recs).as_bytes())
}

/// Read a campaign.csv back into records (the derived pass columns are recomputed).
pub fn read_csv(path: &Path) -> Result<Vec<Record>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    parse_csv(&text, path)
}

/// The records of campaign.csv's text `text` (read from `path`, which errors name).
fn parse_csv(text: &str, path: &Path) -> Result<Vec<Record>> {
    let mut lines = text.lines();
    let header = lines.next().unwrap_or_default();
    ensure!(
        header == csv_header(),
        "{}: the columns are not those of this hil version's campaign.csv",
        path.display()
    );
    let nf = FACTORS.len();
    let nm = METRICS.len();
    let mut out = Vec::new();
    for (ln, line) in lines.enumerate() {
        let ctx = || format!("{} line {}", path.display(), ln + 2);
        let c: Vec<&str> = line.split(',').collect();
        ensure!(
            c.len() == header.split(',').count(),
            "{}: wrong number of fields",
            ctx()
        );
        let f = |s: &str| -> Result<f64> {
            s.parse::<f64>()
                .with_context(|| format!("{}: `{s}` is not a number", ctx()))
        };
        let opt = |s: &str| (!s.is_empty()).then(|| s.to_string());
        let tail = 2 + nf + nm + THRESHOLDS.len() + 2;
        out.push(Record {
            draw: c[0].parse().with_context(|| format!("{}: draw", ctx()))?,
            compensation: match c[1] {
                "on" => true,
                "off" => false,
                x => bail!("{}: compensation `{x}`", ctx()),
            },
            factors: c[2..2 + nf].iter().map(|s| f(s)).collect::<Result<_>>()?,
            metrics: c[2 + nf..2 + nf + nm]
                .iter()
                .map(|s| f(s))
                .collect::<Result<_>>()?,
            completed: c[tail] == "true",
            stop_time_s: if c[tail + 1].is_empty() {
                None
            } else {
                Some(f(c[tail + 1])?)
            },
            stop_cause: opt(c[tail + 2]),
            fault_code: opt(c[tail + 3]),
        });
    }
    Ok(out)
}

/// Nearest-rank percentile of sorted values (NaN when empty).
fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

/// Ranks 1..n, ties sharing their mean rank.
fn ranks(x: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..x.len()).collect();
    idx.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
    let mut r = vec![0.0; x.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && x[idx[j + 1]] == x[idx[i]] {
            j += 1;
        }
        let mean = (i + j) as f64 / 2.0 + 1.0;
        for &k in &idx[i..=j] {
            r[k] = mean;
        }
        i = j + 1;
    }
    r
}

/// Pearson correlation (NaN when either side is constant or has fewer than 2 values).
pub fn pearson(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    if x.len() < 2 {
        return f64::NAN;
    }
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    if sxx == 0.0 || syy == 0.0 {
        return f64::NAN;
    }
    sxy / (sxx * syy).sqrt()
}

/// Spearman rank correlation (runs that did not complete rank as the worst).
pub fn spearman(x: &[f64], y: &[f64]) -> f64 {
    pearson(&ranks(x), &ranks(y))
}

/// Factors ranked by |Spearman ρ| with the compensated runs' worst acceptance ratio.
pub fn factor_ranking(recs: &[Record]) -> Vec<(&'static str, f64)> {
    let on: Vec<&Record> = recs.iter().filter(|r| r.compensation).collect();
    let y: Vec<f64> = on.iter().map(|r| r.effective_ratio()).collect();
    let mut out: Vec<(&'static str, f64)> = FACTORS
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let x: Vec<f64> = on.iter().map(|r| r.factors[i]).collect();
            // A factor the plant lacks (NaN, e.g. no hysteresis) has no correlation.
            if x.iter().any(|v| v.is_nan()) {
                return (f.name, f64::NAN);
            }
            (f.name, spearman(&x, &y))
        })
        .collect();
    // Strongest first; NaN (factor not varied) last; ties in factor order (stable sort).
    out.sort_by(|a, b| {
        let key = |r: f64| if r.is_nan() { -1.0 } else { r.abs() };
        key(b.1).total_cmp(&key(a.1))
    });
    out
}

/// A stop cause without its numbers (`#` for each), so equal causes group in summary.json:
/// "plant: object at x1 = # m is out of the arms' reach", "controller fault SensorTimeout at
/// cycle #".
pub fn cause_kind(cause: &str) -> String {
    cause
        .split(' ')
        .map(|w| {
            let core = w.trim_end_matches([',', ';', ')', ':']);
            if !core.is_empty() && core.parse::<f64>().is_ok() {
                format!("#{}", &w[core.len()..])
            } else {
                w.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

fn case_summary(recs: &[&Record]) -> Value {
    let n = recs.len();
    let rate = |k: usize| {
        if n == 0 {
            f64::NAN
        } else {
            k as f64 / n as f64
        }
    };
    let verdicts: Vec<_> = recs.iter().map(|r| r.verdict()).collect();
    let mut per = serde_json::Map::new();
    for (i, t) in THRESHOLDS.iter().enumerate() {
        // Per threshold: the run completed and the metric is within that threshold.
        let k = recs
            .iter()
            .zip(&verdicts)
            .filter(|(r, v)| r.completed && v.per_threshold[i])
            .count();
        per.insert(t.metric.to_string(), json!(rate(k)));
    }
    let mut faults: BTreeMap<String, u64> = BTreeMap::new();
    let mut causes: BTreeMap<String, u64> = BTreeMap::new();
    for r in recs {
        if let Some(f) = &r.fault_code {
            *faults.entry(f.clone()).or_default() += 1;
        }
        if !r.completed {
            let c = r.stop_cause.as_deref().unwrap_or("unknown");
            *causes.entry(cause_kind(c)).or_default() += 1;
        }
    }
    let mut metrics = serde_json::Map::new();
    for (mi, (name, _)) in METRICS.iter().enumerate() {
        let mut v: Vec<f64> = recs
            .iter()
            .filter(|r| r.completed)
            .map(|r| r.metrics[mi])
            .filter(|x| !x.is_nan())
            .collect();
        v.sort_by(f64::total_cmp);
        metrics.insert(
            name.to_string(),
            json!({
                "n": v.len(),
                "min": v.first().copied().unwrap_or(f64::NAN),
                "p5": percentile(&v, 0.05),
                "p50": percentile(&v, 0.5),
                "p95": percentile(&v, 0.95),
                "max": v.last().copied().unwrap_or(f64::NAN),
            }),
        );
    }
    let mut ratios: Vec<f64> = recs.iter().map(|r| r.effective_ratio()).collect();
    ratios.sort_by(f64::total_cmp);
    json!({
        "runs": n,
        "completed": recs.iter().filter(|r| r.completed).count(),
        "pass": verdicts.iter().filter(|v| v.pass).count(),
        "pass_rate": rate(verdicts.iter().filter(|v| v.pass).count()),
        "pass_rate_per_threshold": per,
        "fault_counts": faults,
        "stop_causes": causes,
        "worst_ratio_p50": percentile(&ratios, 0.5),
        "worst_ratio_p95": percentile(&ratios, 0.95),
        "metrics": metrics,
    })
}

/// How many worst draws summary.json lists.
pub const WORST_DRAWS: usize = 10;

/// summary.json: a function of the campaign and its records only (no times, no shard), so a
/// merged campaign's is byte-identical to the unsharded one's.
pub fn summary(c: &Campaign, recs: &[Record]) -> Value {
    let on: Vec<&Record> = recs.iter().filter(|r| r.compensation).collect();
    let off: Vec<&Record> = recs.iter().filter(|r| !r.compensation).collect();
    let off_by_draw: BTreeMap<u64, &Record> = off.iter().map(|r| (r.draw, *r)).collect();
    // ON beats OFF in position RMS: an incomplete run counts as +∞, so two incomplete runs tie.
    let eff_rms = |r: &Record| {
        let x = r.metric("pos_err_rms_m");
        if r.completed && !x.is_nan() {
            x
        } else {
            f64::INFINITY
        }
    };
    let pairs: Vec<(&Record, &Record)> = on
        .iter()
        .filter_map(|r| off_by_draw.get(&r.draw).map(|o| (*r, *o)))
        .collect();
    let beats = pairs
        .iter()
        .filter(|(a, b)| eff_rms(a) < eff_rms(b))
        .count();
    let mut worst: Vec<&(&Record, &Record)> = pairs.iter().collect();
    worst.sort_by(|a, b| {
        b.0.effective_ratio()
            .total_cmp(&a.0.effective_ratio())
            .then(a.0.draw.cmp(&b.0.draw))
    });
    let worst: Vec<Value> = worst
        .iter()
        .take(WORST_DRAWS)
        .map(|(r_on, r_off)| {
            let factors: serde_json::Map<String, Value> = FACTORS
                .iter()
                .zip(&r_on.factors)
                .map(|(f, &x)| (f.name.to_string(), json!(x)))
                .collect();
            let case = |r: &Record| {
                json!({
                    "worst_ratio": r.verdict().worst_ratio,
                    "pass": r.verdict().pass,
                    "completed": r.completed,
                    "stop_cause": r.stop_cause,
                    "fault_code": r.fault_code,
                    "pos_err_max_m": r.metric("pos_err_max_m"),
                    "contact_force_err_rms_n": r.metric("contact_force_err_rms_n"),
                })
            };
            json!({
                "draw": r_on.draw,
                "on": case(r_on),
                "off": case(r_off),
                "factors": factors,
            })
        })
        .collect();
    let thresholds: Vec<Value> = THRESHOLDS
        .iter()
        .map(|t| {
            json!({
                "metric": t.metric,
                "bound": match t.bound {
                    acceptance::Bound::AtMost => "<=",
                    acceptance::Bound::Above => ">",
                    acceptance::Bound::Below => "<",
                },
                "limit": t.limit,
            })
        })
        .collect();
    let ranking: Vec<Value> = factor_ranking(recs)
        .iter()
        .map(|(n, r)| json!({"factor": n, "spearman_vs_worst_ratio_on": r}))
        .collect();
    json!({
        "draws": c.draws,
        "seed": c.seed,
        "duration_s": c.base.duration_s,
        "settle_s": c.base.settle_s,
        "thresholds": thresholds,
        "on": case_summary(&on),
        "off": case_summary(&off),
        "on_beats_off_pos_err_rms_rate": if pairs.is_empty() { f64::NAN } else { beats as f64 / pairs.len() as f64 },
        "factor_ranking": ranking,
        "worst_draws": worst,
    })
}

/// Write a campaign's outputs into `dir`: campaign.json, spread.toml, campaign.csv and — for a
/// whole campaign (not a shard) — summary.json and the figures.
pub fn write_outputs(
    dir: &Path,
    c: &Campaign,
    recs: &[Record],
    shard: Option<(u64, u64)>,
) -> Result<()> {
    write_meta(dir, c, shard)?;
    write_csv(&dir.join("campaign.csv"), recs)?;
    if shard.is_none() {
        write_summary(dir, c, recs)?;
    }
    Ok(())
}

/// Write what a campaign is into `dir`: campaign.json (with the shard), spread.toml and
/// base_config.json, each atomically.
pub fn write_meta(dir: &Path, c: &Campaign, shard: Option<(u64, u64)>) -> Result<()> {
    use crate::run::output::write_atomic;
    let mut meta = c.meta();
    if let Some((k, n)) = shard {
        meta["shard"] = json!({"k": k, "n": n});
    }
    let text = serde_json::to_string_pretty(&meta)? + "\n";
    write_atomic(&dir.join("campaign.json"), text.as_bytes())?;
    write_atomic(&dir.join("spread.toml"), c.spread.to_toml().as_bytes())?;
    let base = serde_json::to_string_pretty(&c.base)? + "\n";
    write_atomic(&dir.join("base_config.json"), base.as_bytes())
}

/// Write summary.json and the figures of a whole campaign.
pub fn write_summary(dir: &Path, c: &Campaign, recs: &[Record]) -> Result<()> {
    write_summary_value(dir, &summary(c, recs), recs)
}

/// Write `summary` as summary.json (atomically) and the figures of `recs` (none when there
/// is no record).
pub fn write_summary_value(dir: &Path, summary: &Value, recs: &[Record]) -> Result<()> {
    let s = serde_json::to_string_pretty(summary)? + "\n";
    crate::run::output::write_atomic(&dir.join("summary.json"), s.as_bytes())?;
    if recs.is_empty() {
        return Ok(());
    }
    figures::write_all(dir, recs).map_err(|e| anyhow::anyhow!("writing campaign figures: {e}"))
}

/// Combine shard folders into one campaign in `out`: the shards must be of the same campaign
/// and together hold every draw exactly once.
pub fn merge(dirs: &[&Path], out: &Path) -> Result<(Campaign, Vec<Record>)> {
    ensure!(!dirs.is_empty(), "merge: no shard folders given");
    let mut campaign: Option<Campaign> = None;
    let mut recs = Vec::new();
    for d in dirs {
        resume::ensure_complete(d)?;
        let p = d.join("campaign.json");
        let text =
            std::fs::read_to_string(&p).with_context(|| format!("cannot read {}", p.display()))?;
        let v: Value =
            serde_json::from_str(&text).with_context(|| format!("invalid {}", p.display()))?;
        let c = Campaign::from_meta(&v).with_context(|| format!("in {}", p.display()))?;
        match &campaign {
            None => campaign = Some(c),
            Some(first) => ensure!(
                *first == c,
                "{} is from another campaign (seed, draws, spread or base config differ from {})",
                d.display(),
                dirs[0].display()
            ),
        }
        recs.extend(read_csv(&d.join("campaign.csv"))?);
    }
    let c = campaign.expect("at least one shard");
    sort_records(&mut recs);
    let mut seen = std::collections::BTreeSet::new();
    for r in &recs {
        ensure!(
            r.draw < c.draws,
            "draw {} is beyond the campaign's {} draws",
            r.draw,
            c.draws
        );
        ensure!(
            seen.insert((r.draw, r.compensation)),
            "draw {} ({}) appears in more than one shard",
            r.draw,
            if r.compensation { "on" } else { "off" }
        );
    }
    let missing: Vec<String> = (0..c.draws)
        .flat_map(|i| [(i, true), (i, false)])
        .filter(|k| !seen.contains(k))
        .map(|(i, on)| format!("{i} {}", if on { "on" } else { "off" }))
        .take(10)
        .collect();
    ensure!(
        missing.is_empty(),
        "the shards do not cover the campaign: missing {} ...",
        missing.join(", ")
    );
    crate::run::output::prepare_dir(out)?;
    let _lock = crate::run::output::lock_dir(out)?;
    resume::clear_results(out)?;
    write_outputs(out, &c, &recs, None)?;
    Ok((c, recs))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn causes_group_without_their_numbers() {
        assert_eq!(
            cause_kind("plant: object at x1 = -0.7014 m is out of the arms' reach"),
            "plant: object at x1 = # m is out of the arms' reach"
        );
        assert_eq!(
            cause_kind("controller fault SensorTimeout at cycle 2000"),
            "controller fault SensorTimeout at cycle #"
        );
    }

    #[test]
    fn spearman_of_monotone_data_is_one_and_ties_share_ranks() {
        let x = [1.0, 2.0, 3.0, 4.0];
        assert!((spearman(&x, &[10.0, 20.0, 30.0, f64::INFINITY]) - 1.0).abs() < 1e-12);
        assert!((spearman(&x, &[4.0, 3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
        assert_eq!(ranks(&[5.0, 1.0, 5.0]), vec![2.5, 1.0, 2.5]);
        assert!(spearman(&x, &[1.0; 4]).is_nan());
    }

    #[test]
    fn shards_partition_the_draws() {
        let mut all: Vec<u64> = (1..=3).flat_map(|k| shard_indices(10, k, 3)).collect();
        all.sort();
        assert_eq!(all, (0..10).collect::<Vec<_>>());
        assert_eq!(parse_shard("2/3").unwrap(), (2, 3));
        assert!(
            parse_shard("0/3").is_err() && parse_shard("4/3").is_err() && parse_shard("x").is_err()
        );
    }
}
