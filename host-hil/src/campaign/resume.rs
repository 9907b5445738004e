//! A campaign folder that keeps what finished: the runs' rows go into campaign.csv as they
//! finish, `run.json` says where the folder stands ([`State`]), a campaign stopped by a signal
//! writes the summary of what finished (marked `partial`), and `hil campaign --resume DIR`
//! runs only the missing runs. The end result is byte-identical to an uninterrupted campaign:
//! every run is a function of (seed, draw, compensation) alone, and a record read back from
//! campaign.csv equals the one the run made (numbers in round-trip form, free text as the
//! CSV holds it).

use super::{
    csv_header, csv_row, parse_csv, shard_indices, sort_records, summary, write_csv, write_meta,
    write_outputs, write_summary_value, Campaign, Record,
};
use crate::run::output::write_atomic;
use anyhow::{bail, ensure, Context, Result};
use serde_json::{json, Value};
use std::collections::BTreeSet;
use std::io::Write;
use std::path::Path;
use std::sync::Mutex;

/// The file that says where a campaign folder stands.
pub const RUN_FILE: &str = "run.json";
/// The rows of the runs, written as they finish and sorted at the end.
pub const CSV_FILE: &str = "campaign.csv";

/// Where a campaign folder stands (`run.json`'s `state`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum State {
    /// Started and not ended: still running, or killed (then its lock is free).
    Running,
    /// Stopped by a signal; campaign.csv holds the runs that finished.
    Interrupted,
    /// Every run is in campaign.csv (a run.json without `state`, written before states
    /// existed, is complete too).
    Complete,
}

impl State {
    /// The name in run.json.
    pub fn name(self) -> &'static str {
        match self {
            State::Running => "running",
            State::Interrupted => "interrupted",
            State::Complete => "complete",
        }
    }
}

/// `dir`'s run.json: its state and its whole content; `None` when there is none.
pub fn status(dir: &Path) -> Result<Option<(State, Value)>> {
    let p = dir.join(RUN_FILE);
    let text = match std::fs::read_to_string(&p) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", p.display())),
    };
    let v: Value =
        serde_json::from_str(&text).with_context(|| format!("invalid JSON in {}", p.display()))?;
    let state = match v.get("state").and_then(Value::as_str) {
        None | Some("complete") => State::Complete,
        Some("running") => State::Running,
        Some("interrupted") => State::Interrupted,
        Some(other) => bail!("{}: unknown state {other:?}", p.display()),
    };
    Ok(Some((state, v)))
}

/// "k of n runs finished" from a run.json.
fn progress(v: &Value) -> String {
    match (v["runs_done"].as_u64(), v["runs_total"].as_u64()) {
        (Some(k), Some(n)) => format!("{k} of {n} runs finished"),
        _ => "runs finished: unknown".into(),
    }
}

/// Refuse to start a new campaign in `dir` over an unfinished one (its finished runs would be
/// lost): the error says how to finish it.
pub fn ensure_no_unfinished(dir: &Path) -> Result<()> {
    match status(dir)? {
        Some((State::Running, v)) => bail!(
            "{} holds a campaign that stopped before it ended (killed: its run.json still says \
             running; {}): `hil campaign --resume {}` runs the missing runs; to start over, \
             remove the folder or choose another --out",
            dir.display(),
            progress(&v),
            dir.display()
        ),
        Some((State::Interrupted, v)) => bail!(
            "{} holds an interrupted campaign ({}): `hil campaign --resume {}` runs the \
             missing runs; to start over, remove the folder or choose another --out",
            dir.display(),
            progress(&v),
            dir.display()
        ),
        _ => Ok(()),
    }
}

/// Refuse a folder whose campaign has not finished (for `merge`).
pub fn ensure_complete(dir: &Path) -> Result<()> {
    match status(dir)? {
        Some((state @ (State::Running | State::Interrupted), v)) => bail!(
            "{} is an unfinished campaign ({}, {}): `hil campaign --resume {}` first",
            dir.display(),
            state.name(),
            progress(&v),
            dir.display()
        ),
        _ => Ok(()),
    }
}

/// Remove the results of an earlier campaign from `dir` (summary.json, run.json, the figures):
/// a folder never holds a summary of other runs than its campaign.csv's.
pub fn clear_results(dir: &Path) -> Result<()> {
    let mut files = vec![
        dir.join("summary.json"),
        dir.join(RUN_FILE),
        dir.join("pass_rates.svg"),
        dir.join("worst_ratio_on_vs_off.svg"),
    ];
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with("factor_") && name.ends_with(".svg") {
                files.push(e.path());
            }
        }
    }
    for f in files {
        match std::fs::remove_file(&f) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => {
                return Err(e).with_context(|| {
                    format!("cannot remove {} of an earlier campaign", f.display())
                })
            }
        }
    }
    Ok(())
}

/// campaign.csv while the runs go: the rows already finished, then one row appended (one
/// write) as each run finishes. The first write error is kept.
struct Journal {
    file: Mutex<std::fs::File>,
    error: Mutex<Option<String>>,
}

impl Journal {
    /// Write `path` anew with the header and `done` (atomically), then open it to append.
    fn start(path: &Path, done: &[Record]) -> Result<Self> {
        write_csv(path, done)?;
        let file = std::fs::OpenOptions::new()
            .append(true)
            .open(path)
            .with_context(|| format!("cannot open {}", path.display()))?;
        Ok(Self {
            file: Mutex::new(file),
            error: Mutex::new(None),
        })
    }

    fn append(&self, r: &Record) {
        let line = csv_row(r) + "\n";
        let mut err = self.error.lock().unwrap_or_else(|p| p.into_inner());
        if err.is_some() {
            return;
        }
        let mut f = self.file.lock().unwrap_or_else(|p| p.into_inner());
        if let Err(e) = f.write_all(line.as_bytes()) {
            *err = Some(e.to_string());
        }
    }

    fn error(&self) -> Option<String> {
        self.error.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }
}

/// The campaign of folder `dir` (its campaign.json) and its shard.
pub fn read_meta(dir: &Path) -> Result<(Campaign, Option<(u64, u64)>)> {
    let p = dir.join("campaign.json");
    let text = std::fs::read_to_string(&p).with_context(|| {
        format!(
            "cannot read {}: {} is not a campaign folder",
            p.display(),
            dir.display()
        )
    })?;
    let v: Value =
        serde_json::from_str(&text).with_context(|| format!("invalid {}", p.display()))?;
    let c = Campaign::from_meta(&v).with_context(|| format!("in {}", p.display()))?;
    let shard = match v.get("shard") {
        None => None,
        Some(s) => Some((
            s["k"].as_u64().context("campaign.json: `shard.k`")?,
            s["n"].as_u64().context("campaign.json: `shard.n`")?,
        )),
    };
    Ok((c, shard))
}

/// The runs an earlier invocation finished into `dir` (its campaign.csv: rows in the order
/// they finished, or sorted; a last line cut by a killed process is left out, that run is run
/// again). Each row must be a run of `c` (its draw among the shard's, its factors those of
/// that draw), and no run may appear twice.
pub fn read_finished(dir: &Path, c: &Campaign, shard: Option<(u64, u64)>) -> Result<Vec<Record>> {
    let p = dir.join(CSV_FILE);
    let mut text = match std::fs::read_to_string(&p) {
        Ok(t) => t,
        // Killed before the header was written: nothing finished.
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", p.display())),
    };
    if text.is_empty() {
        text = csv_header() + "\n";
    }
    if !text.ends_with('\n') {
        let keep = text.rfind('\n').map_or(0, |i| i + 1);
        text.truncate(keep);
        if text.is_empty() {
            text = csv_header() + "\n";
        }
    }
    let recs = parse_csv(&text, &p)?;
    let indices: BTreeSet<u64> = match shard {
        Some((k, n)) => shard_indices(c.draws, k, n).into_iter().collect(),
        None => (0..c.draws).collect(),
    };
    let mut seen = BTreeSet::new();
    for r in &recs {
        let case = if r.compensation { "on" } else { "off" };
        ensure!(
            indices.contains(&r.draw),
            "{}: draw {} is not one of this campaign's (or shard's) draws",
            p.display(),
            r.draw
        );
        ensure!(
            seen.insert((r.draw, r.compensation)),
            "{}: draw {} ({case}) appears twice",
            p.display(),
            r.draw
        );
        let (_, factors) = c.scenario(r.draw, r.compensation);
        let same = factors.len() == r.factors.len()
            && factors
                .iter()
                .zip(&r.factors)
                .all(|(a, b)| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()));
        ensure!(
            same,
            "{}: the row of draw {} ({case}) has other factor values than campaign.json's \
             campaign draws: not this campaign's rows",
            p.display(),
            r.draw
        );
    }
    Ok(recs)
}

/// What [`run_into`] did.
pub struct Outcome {
    /// Every finished run of the campaign (or shard), sorted.
    pub recs: Vec<Record>,
    /// Runs of the campaign (or shard).
    pub runs_total: u64,
    /// Runs made by this invocation.
    pub ran: usize,
    /// Simulated time of this invocation's runs, s.
    pub sim_time_s: f64,
    /// Wall time of this invocation's runs, s.
    pub wall_time_s: f64,
    /// The signal that stopped it before every run was done.
    pub interrupted: Option<i32>,
}

/// Run the runs of `c` (shard `shard`) that are not in `done` into `dir` on `jobs` threads,
/// `tick()` after each: campaign.json, spread.toml and base_config.json first, rows into
/// campaign.csv as runs finish, run.json saying `running`; at the end campaign.csv sorted and,
/// for a whole campaign, summary.json and the figures, run.json `complete`. Stopped by a
/// signal: campaign.csv holds the finished runs (sorted), summary.json of them is marked
/// `partial`, run.json says `interrupted`. `resumed`: an earlier invocation started it (run.json
/// says so). The caller holds `dir`'s lock.
pub fn run_into(
    dir: &Path,
    c: &Campaign,
    shard: Option<(u64, u64)>,
    done: Vec<Record>,
    resumed: bool,
    jobs: usize,
    tick: &(dyn Fn() + Sync),
) -> Result<Outcome> {
    let indices = match shard {
        Some((k, n)) => shard_indices(c.draws, k, n),
        None => (0..c.draws).collect(),
    };
    let runs_total = 2 * indices.len() as u64;
    let have: BTreeSet<(u64, bool)> = done.iter().map(|r| (r.draw, r.compensation)).collect();
    let tasks: Vec<(u64, bool)> = indices
        .iter()
        .flat_map(|&i| [(i, true), (i, false)])
        .filter(|k| !have.contains(k))
        .collect();
    clear_results(dir)?;
    write_meta(dir, c, shard)?;
    let run_json = |state: State, runs_done: usize, extra: Value| -> Result<()> {
        let mut v = json!({
            "state": state.name(),
            "runs_done": runs_done,
            "runs_total": runs_total,
            "jobs": jobs,
            "resumed": resumed,
        });
        if let (Value::Object(m), Value::Object(x)) = (&mut v, extra) {
            m.extend(x);
        }
        let text = serde_json::to_string_pretty(&v)? + "\n";
        write_atomic(&dir.join(RUN_FILE), text.as_bytes())
    };
    run_json(
        State::Running,
        done.len(),
        json!({"pid": std::process::id()}),
    )?;
    let journal = Journal::start(&dir.join(CSV_FILE), &done)?;
    let start = std::time::Instant::now();
    let new = c.run_tasks(&tasks, jobs, &|r| {
        journal.append(r);
        tick();
    })?;
    let wall_time_s = start.elapsed().as_secs_f64();
    if let Some(e) = journal.error() {
        bail!(
            "writing {}: {e} (the runs finished before it are in that file: `hil campaign \
             --resume {}` goes on from them)",
            dir.join(CSV_FILE).display(),
            dir.display()
        );
    }
    let ran = new.len();
    let sim_time_s = new.iter().fold(0.0, |a, r| a + r.metric("sim_time_s"));
    let mut recs = done;
    recs.extend(new);
    sort_records(&mut recs);
    let complete = recs.len() as u64 == runs_total;
    let timing = json!({
        "wall_time_s": wall_time_s,
        "runs": ran,
        "sim_time_s": sim_time_s,
        "real_time_factor_per_job": (ran > 0).then(|| sim_time_s / wall_time_s / jobs as f64),
    });
    if complete {
        write_outputs(dir, c, &recs, shard)?;
        run_json(State::Complete, recs.len(), timing)?;
        return Ok(Outcome {
            recs,
            runs_total,
            ran,
            sim_time_s,
            wall_time_s,
            interrupted: None,
        });
    }
    let signal = crate::run::interrupt::requested();
    write_csv(&dir.join(CSV_FILE), &recs)?;
    if shard.is_none() {
        let mut s = summary(c, &recs);
        s["partial"] = partial_note(dir, &recs, &indices);
        write_summary_value(dir, &s, &recs)?;
    }
    let mut extra = timing;
    if let Some(sig) = signal {
        extra["signal"] = json!(crate::run::interrupt::name(sig));
    }
    run_json(State::Interrupted, recs.len(), extra)?;
    Ok(Outcome {
        recs,
        runs_total,
        ran,
        sim_time_s,
        wall_time_s,
        interrupted: Some(signal.unwrap_or(0)),
    })
}

/// How many of the runs are missing; the first of them; how to run them.
fn partial_note(dir: &Path, recs: &[Record], indices: &[u64]) -> Value {
    let have: BTreeSet<(u64, bool)> = recs.iter().map(|r| (r.draw, r.compensation)).collect();
    let missing: Vec<String> = indices
        .iter()
        .flat_map(|&i| [(i, true), (i, false)])
        .filter(|k| !have.contains(k))
        .map(|(i, on)| format!("{i} {}", if on { "on" } else { "off" }))
        .collect();
    json!({
        "runs_done": recs.len(),
        "runs_total": 2 * indices.len(),
        "runs_missing": missing.len(),
        "first_missing": missing.iter().take(10).collect::<Vec<_>>(),
        "resume": format!("hil campaign --resume {}", dir.display()),
    })
}
