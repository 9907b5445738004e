//! One case of `hil run` into its folder: clear what an earlier run left, run through the
//! frames with the trace streamed to disk, write the metrics and figures of what ran.

use crate::link::transport::{run_session_with, Transport};
use crate::run::output::{self, DirLock, TraceFile};
use crate::run::session::{Metrics, RunResult, Scenario};
use anyhow::Result;

/// Run `scn` over `tr` into the folder `lock` owns ([`output::lock_dir`]): clear what an
/// earlier run of this case left there ([`output::clear_case_dir`]), `config.json` first,
/// `trace.csv` and `frames.log` as the run goes (unless `tr` turns them off), `metrics.json`
/// and the figures at the end, also for a run that stopped early (`res.error`; its settled
/// metrics are NaN) or was interrupted by a signal (`stop_cause: "interrupted"`, and `signal`
/// names it). A run whose controller could not be started (QEMU, `hil controller`, the bus:
/// what [`crate::link::transport::preflight`] cannot see in advance) is an `Err`, and leaves a
/// metrics.json with `completed: false` and that error as its `stop_cause`.
/// `RunResult::trace` holds the rows the figures draw, not every row.
pub fn run_case(
    scn: &Scenario,
    lock: &DirLock,
    tr: &Transport,
    progress: impl FnMut(u64, u64),
) -> Result<RunResult> {
    let dir = lock.dir();
    output::clear_case_dir(dir)?;
    output::write_config(dir, scn)?;
    // Room for metrics.json should the run fill the disk (none if even that does not fit).
    let reserve = output::Reserve::create(dir).ok();
    let trace_path = dir.join("trace.csv");
    let mut trace = TraceFile::create(tr.trace.then_some(trace_path.as_path()), scn.steps())?;
    let mut res = match run_session_with(scn, tr, Some(dir), &mut |r| trace.push(r), progress) {
        Ok(r) => r,
        Err(e) => {
            drop(reserve);
            let res = not_started(scn, &format!("{e:#}"));
            output::write_results(dir, scn, &res)?;
            return Err(e.context(format!(
                "the run did not start ({} says so: completed false)",
                dir.join("metrics.json").display()
            )));
        }
    };
    let (kept, tail, flushed) = trace.finish();
    res.trace = kept;
    res.tail = tail;
    if let Err(e) = flushed {
        res.fail_late(e);
    }
    // A write that failed half-way (a full disk) leaves part of a line; the writers are closed
    // by now, so nothing comes after the cut.
    if res.error.is_some() {
        for f in ["trace.csv", "frames.log"] {
            let _ = output::cut_to_whole_lines(&dir.join(f));
        }
    }
    // Also when a signal stopped a peer first (a `hil controller` or QEMU child gets the
    // terminal's Ctrl-C too) and the run ended on that.
    if res.error.is_some() {
        if let Some(sig) = crate::run::interrupt::requested() {
            res.extra
                .insert("signal".into(), crate::run::interrupt::name(sig).into());
        }
    }
    for (on, file, flag) in [
        (tr.trace, "trace.csv", "--no-trace"),
        (tr.frames_log, "frames.log", "--no-frames-log"),
    ] {
        if !on {
            res.extra
                .insert(file.into(), format!("not written ({flag})").into());
        }
    }
    drop(reserve);
    output::write_results(dir, scn, &res)?;
    Ok(res)
}

/// The result of a run that stopped before its first cycle with `cause`: nothing measured.
fn not_started(scn: &Scenario, cause: &str) -> RunResult {
    let mut metrics = Metrics {
        compensation: scn.compensation,
        settle_s: scn.settle_s,
        lambda_min_n: f64::NAN,
        stop_time_s: Some(0.0),
        stop_cause: Some(cause.to_string()),
        ..Default::default()
    };
    metrics.clear_settled();
    RunResult {
        trace: Vec::new(),
        tail: Vec::new(),
        metrics,
        extra: serde_json::Map::new(),
        error: None,
    }
}

/// Why `scn` would measure nothing: its settled window (t ≥ settle_s) holds no sample of a
/// run of `duration_s`. Known before the run, so `hil run` refuses it before it clears
/// anything. `None` when the window holds a sample.
pub fn settled_window_empty(scn: &Scenario) -> Option<String> {
    // The last sample is at (steps − 1)·dt; the session counts a sample with t + 1e-9 ≥
    // settle_s as settled.
    let last_s = scn.steps().saturating_sub(1) as f64 * scn.plant.dt_s;
    (scn.steps() == 0 || last_s + 1e-9 < scn.settle_s).then(|| {
        format!(
            "the settled window t ≥ settle_s = {} s would be empty: the run ends at duration_s \
             = {} s, so it would measure none of its tracking metrics. Run longer than \
             settle_s (e.g. --duration {}) or state a shorter window (--settle, or settle_s in \
             a --config file)",
            scn.settle_s,
            scn.duration_s,
            scn.settle_s + 1.0
        )
    })
}

/// Why a run that ran to its end still measured nothing: its settled window (t ≥ settle_s)
/// holds no sample. `None` when it does (or the run stopped early: that error comes first).
pub fn empty_window(scn: &Scenario, res: &RunResult) -> Option<String> {
    (res.error.is_none() && res.metrics.settled_samples == 0).then(|| {
        format!(
            "the settled window t ≥ settle_s = {} s is empty: the run ended at duration_s = {} s, \
             so its tracking metrics are null (not measured). Run longer than settle_s (e.g. \
             --duration {}) or state a shorter window (--settle, or settle_s in a --config file)",
            scn.settle_s,
            scn.duration_s,
            scn.settle_s + 1.0
        )
    })
}
