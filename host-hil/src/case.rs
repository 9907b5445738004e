//! One case of `hil run` into its folder: clear what an earlier run left, run through the
//! frames with the trace streamed to disk, write the metrics and figures of what ran.

use crate::output::{self, TraceFile};
use crate::session::{RunResult, Scenario};
use crate::transport::{run_session_with, Transport};
use anyhow::Result;
use std::path::Path;

/// Run `scn` over `tr` into `dir`: `config.json` first, `trace.csv` and `frames.log` as the
/// run goes (unless `tr` turns them off), `metrics.json` and the figures at the end, also for
/// a run that stopped early (`res.error`; its settled metrics are NaN) or was interrupted by a
/// signal (`stop_cause: "interrupted"`, and `signal` names it). Only a run that could not
/// start is an `Err`, and then `dir` holds no file of an earlier run either. `dir` is locked
/// for the run ([`output::lock_dir`]). `RunResult::trace` holds the rows the figures draw, not
/// every row.
pub fn run_case(
    scn: &Scenario,
    dir: &Path,
    tr: &Transport,
    progress: impl FnMut(u64, u64),
) -> Result<RunResult> {
    output::prepare_dir(dir)?;
    let _lock = output::lock_dir(dir)?;
    output::clear_run_dir(dir)?;
    output::write_config(dir, scn)?;
    // Room for metrics.json should the run fill the disk (none if even that does not fit).
    let reserve = output::Reserve::create(dir).ok();
    let trace_path = dir.join("trace.csv");
    let mut trace = TraceFile::create(tr.trace.then_some(trace_path.as_path()), scn.steps())?;
    let mut res = run_session_with(scn, tr, Some(dir), &mut |r| trace.push(r), progress)?;
    let (kept, flushed) = trace.finish();
    res.trace = kept;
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
        if let Some(sig) = crate::interrupt::requested() {
            res.extra
                .insert("signal".into(), crate::interrupt::name(sig).into());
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
