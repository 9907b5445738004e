//! Writing a run's files: `config.json`, `metrics.json`, `trace.csv` and the figures.

use crate::session::{RunResult, Scenario, TRACE_HEADER};
use anyhow::{Context, Result};
use std::io::Write;
use std::path::Path;

/// Create `dir` (and parents) and check it is writable, with an error that names it.
pub fn prepare_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create output directory {}", dir.display()))?;
    let probe = dir.join(".write-test");
    std::fs::write(&probe, b"")
        .with_context(|| format!("output directory {} is not writable", dir.display()))?;
    let _ = std::fs::remove_file(probe);
    Ok(())
}

/// Read a scenario file; unknown or missing keys are errors that name the key.
pub fn read_scenario(path: &Path) -> Result<Scenario> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read config {}", path.display()))?;
    let scn: Scenario = serde_json::from_str(&text)
        .with_context(|| format!("invalid config {}", path.display()))?;
    scn.controller
        .check()
        .map_err(|why| anyhow::anyhow!("invalid config {}: controller.{why}", path.display()))?;
    scn.supervisor
        .check()
        .map_err(|why| anyhow::anyhow!("invalid config {}: supervisor.{why}", path.display()))?;
    Ok(scn)
}

/// The metrics object of a run, with the endpoint's counters merged in.
pub fn metrics_json(res: &RunResult) -> serde_json::Value {
    let mut v = serde_json::to_value(&res.metrics).expect("metrics serialise");
    if let serde_json::Value::Object(map) = &mut v {
        for (k, x) in &res.extra {
            map.insert(k.clone(), x.clone());
        }
        if let Some(e) = &res.error {
            map.insert("error".into(), serde_json::Value::String(e.to_string()));
        }
    }
    v
}

/// Write every file of a run into `dir`.
pub fn write_run(dir: &Path, scn: &Scenario, res: &RunResult) -> Result<()> {
    let cfg = serde_json::to_string_pretty(scn)?;
    std::fs::write(dir.join("config.json"), cfg + "\n").context("writing config.json")?;
    let m = serde_json::to_string_pretty(&metrics_json(res))?;
    std::fs::write(dir.join("metrics.json"), m + "\n").context("writing metrics.json")?;
    let f = std::fs::File::create(dir.join("trace.csv")).context("creating trace.csv")?;
    let mut w = std::io::BufWriter::new(f);
    writeln!(w, "{TRACE_HEADER}")?;
    for row in &res.trace {
        writeln!(w, "{}", row.csv())?;
    }
    w.flush().context("writing trace.csv")?;
    let fd = scn.controller.f_internal_d_n.map(f64::from);
    let tag = if scn.compensation {
        "with compensation"
    } else {
        "no compensation"
    };
    crate::plots::write_run_figures(
        dir,
        &res.trace,
        f64::from(scn.controller.lambda_d_n),
        [fd[0], fd[1], -fd[0], -fd[1]],
        tag,
    )
    .map_err(|e| anyhow::anyhow!("writing figures: {e}"))?;
    Ok(())
}
