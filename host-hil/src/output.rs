//! Writing a run's files: `config.json`, `metrics.json`, `trace.csv` and the figures.
//!
//! A run first clears every file an earlier run left in its folder ([`clear_run_dir`]), so a
//! run that fails leaves only its own (partial) results, never an earlier run's. The trace is
//! streamed to disk as it is made ([`TraceFile`]): memory stays flat in the run's length.

use crate::session::{RunResult, Scenario, SessionError, TraceRow, TRACE_HEADER};
use anyhow::{Context, Result};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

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

/// Every file `hil run` writes into a case folder.
pub const RUN_FILES: [&str; 9] = [
    "config.json",
    "metrics.json",
    "trace.csv",
    "frames.log",
    "controller-config.json",
    "fig_tracking.svg",
    "fig_tracking_error.svg",
    "fig_contact_force_error.svg",
    "fig_internal_force_error.svg",
];

/// The case folders and the figure of a both-cases run inside its output folder.
pub const PAIR_DIRS: [&str; 2] = ["compensation_on", "compensation_off"];
/// The comparison figure of a both-cases run.
pub const COMPARISON_FILE: &str = "comparison.svg";

/// Remove what an earlier `hil run` (one case or both) wrote into `dir`: its [`RUN_FILES`],
/// the comparison figure and the [`RUN_FILES`] of both case folders. Other files are left.
pub fn clear_run_dir(dir: &Path) -> Result<()> {
    let mut files: Vec<PathBuf> = RUN_FILES.iter().map(|f| dir.join(f)).collect();
    files.push(dir.join(COMPARISON_FILE));
    for case in PAIR_DIRS {
        files.extend(RUN_FILES.iter().map(|f| dir.join(case).join(f)));
    }
    for f in files {
        match std::fs::remove_file(&f) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => {
                return Err(e).with_context(|| {
                    format!("cannot remove {} left by an earlier run", f.display())
                })
            }
        }
    }
    Ok(())
}

/// The largest config file read, bytes (a config.json is about 5 kB; this bounds what
/// `--config /dev/zero` or a wrong file can make the run read).
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// Read a scenario file; unknown or missing keys are errors that name the key, and so is every
/// value outside its range (`crate::validate`).
pub fn read_scenario(path: &Path) -> Result<Scenario> {
    let f = std::fs::File::open(path)
        .with_context(|| format!("cannot read config {}", path.display()))?;
    let mut text = String::new();
    f.take(MAX_CONFIG_BYTES + 1)
        .read_to_string(&mut text)
        .with_context(|| format!("cannot read config {}", path.display()))?;
    if text.len() as u64 > MAX_CONFIG_BYTES {
        anyhow::bail!(
            "config {} is larger than {} bytes: not a scenario file",
            path.display(),
            MAX_CONFIG_BYTES
        );
    }
    // Through a JSON value: a number too large for its f32 field (κ = 1e39) then arrives as
    // ±inf and is named by the range check, instead of a parse error naming only a column.
    let value: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("invalid config {}", path.display()))?;
    let scn: Scenario = serde_json::from_value(value)
        .with_context(|| format!("invalid config {}", path.display()))?;
    crate::validate::check_scenario(&scn)
        .map_err(|why| anyhow::anyhow!("invalid config {}: {why}", path.display()))?;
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

/// Points per figure curve: a trace of N rows keeps every ⌊N / FIG_POINTS⌋-th row for the
/// figures (20 000 rows → 2 000 points), the same rows `plots` picks from a whole trace.
pub const FIG_POINTS: u64 = 2000;

/// `trace.csv` written row by row as the run makes them; keeps only the rows the figures
/// draw. A write error names the file.
pub struct TraceFile {
    path: PathBuf,
    out: std::io::BufWriter<std::fs::File>,
    stride: u64,
    k: u64,
    kept: Vec<TraceRow>,
}

impl TraceFile {
    /// Create `path` with the header, for a run of `steps` rows.
    pub fn create(path: &Path, steps: u64) -> Result<Self> {
        let f = std::fs::File::create(path)
            .with_context(|| format!("cannot create {}", path.display()))?;
        let mut out = std::io::BufWriter::new(f);
        writeln!(out, "{TRACE_HEADER}").with_context(|| format!("writing {}", path.display()))?;
        Ok(Self {
            path: path.to_path_buf(),
            out,
            stride: (steps / FIG_POINTS).max(1),
            k: 0,
            kept: Vec::new(),
        })
    }

    fn io_error(&self, e: std::io::Error) -> SessionError {
        SessionError::Output {
            path: self.path.display().to_string(),
            error: e.to_string(),
        }
    }

    /// Write one row.
    pub fn push(&mut self, row: &TraceRow) -> Result<(), SessionError> {
        if let Err(e) = writeln!(self.out, "{}", row.csv()) {
            return Err(self.io_error(e));
        }
        if self.k.is_multiple_of(self.stride) {
            self.kept.push(*row);
        }
        self.k += 1;
        Ok(())
    }

    /// Flush the file; the rows the figures draw.
    pub fn finish(mut self) -> Result<Vec<TraceRow>, SessionError> {
        if let Err(e) = self.out.flush() {
            return Err(self.io_error(e));
        }
        Ok(self.kept)
    }
}

/// Write `config.json` into `dir`.
pub fn write_config(dir: &Path, scn: &Scenario) -> Result<()> {
    let p = dir.join("config.json");
    let cfg = serde_json::to_string_pretty(scn)?;
    std::fs::write(&p, cfg + "\n").with_context(|| format!("writing {}", p.display()))
}

/// Write `metrics.json` and the figures of a run whose trace went to a [`TraceFile`]
/// (`res.trace`: the rows it kept).
pub fn write_results(dir: &Path, scn: &Scenario, res: &RunResult) -> Result<()> {
    let p = dir.join("metrics.json");
    let m = serde_json::to_string_pretty(&metrics_json(res))?;
    std::fs::write(&p, m + "\n").with_context(|| format!("writing {}", p.display()))?;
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
    .map_err(|e| anyhow::anyhow!("writing figures into {}: {e}", dir.display()))?;
    Ok(())
}
