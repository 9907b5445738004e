//! What a `hil run` will write, estimated before it starts, against the free space of its
//! output folder: a run that would not fit refuses to start, naming both figures
//! (`--no-trace` and `--no-frames-log` keep a long run to its metrics and figures).
//!
//! The estimate is built from one measured run ([`MEASURED`]): bytes per row of trace.csv and
//! per line of frames.log, lines of frames.log per control cycle, and what the small files
//! and figures take. The only part that grows with the simulated time besides the number of
//! rows is the integer part of the time stamps, which the estimate counts exactly.

use crate::run::session::Scenario;
use anyhow::{bail, Context, Result};
use std::path::Path;

/// The files of one measured run: the default scenario, 20 s, `hil run --compensation on
/// --out DIR` (in-process node, lockstep, interface name "inproc"), measured with `ls -l DIR` and by counting rows, lines and the digits of the time stamps' integer
/// seconds. `host-hil/tests/lose_nothing.rs` checks the estimate against a run of today's
/// build.
pub struct Measured {
    /// Control cycles of the run (20 s at 1 ms).
    pub cycles: u64,
    /// trace.csv, bytes.
    pub trace_bytes: u64,
    /// Of them, the header line (with its newline).
    pub trace_header_bytes: u64,
    /// Digits of the integer seconds of `t_s`, summed over the rows.
    pub trace_time_digits: u64,
    /// frames.log, bytes.
    pub frames_bytes: u64,
    /// frames.log, lines.
    pub frames_lines: u64,
    /// Digits of the integer seconds of the time stamps, summed over the lines.
    pub frames_time_digits: u64,
    /// Length of the interface name on every line ("inproc").
    pub frames_iface_len: u64,
    /// Everything else in the folder: config.json, metrics.json and the six figures (which
    /// draw at most `output::FIG_POINTS` points per curve and the last `output::TAIL_ROWS`
    /// rows, so they do not grow with the run).
    pub other_bytes: u64,
}

/// The measured run (see [`Measured`]).
pub const MEASURED: Measured = Measured {
    cycles: 20_000,
    trace_bytes: 5_643_830,
    trace_header_bytes: 222,
    trace_time_digits: 30_000,
    frames_bytes: 6_920_145,
    frames_lines: 110_613,
    frames_time_digits: 165_915,
    frames_iface_len: 6,
    other_bytes: 561_019,
};

/// Σ over cycles k = 0..n of the digits of ⌊k·dt⌋ (the integer seconds of a time stamp):
/// one digit each, one more for each power of ten the time has passed.
pub fn time_digits(cycles: u64, dt_s: f64) -> u64 {
    let mut sum = cycles;
    let mut p = 10.0;
    while p < cycles as f64 * dt_s {
        let first = (p / dt_s).ceil() as u64;
        sum += cycles.saturating_sub(first);
        p *= 10.0;
    }
    sum
}

/// What one case of a run writes, bytes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Estimate {
    /// trace.csv (0 with `--no-trace`).
    pub trace_bytes: u64,
    /// frames.log (0 with `--no-frames-log`).
    pub frames_bytes: u64,
    /// config.json, metrics.json, figures.
    pub other_bytes: u64,
}

impl Estimate {
    /// The whole case.
    pub fn total(&self) -> u64 {
        self.trace_bytes + self.frames_bytes + self.other_bytes
    }
}

/// The estimate for one case of `scn` on interface `iface`, writing trace.csv and frames.log
/// or not.
pub fn estimate_case(scn: &Scenario, iface: &str, trace: bool, frames_log: bool) -> Estimate {
    let m = &MEASURED;
    let n = scn.steps();
    let digits = time_digits(n, scn.plant.dt_s) as f64;
    let row_bytes =
        (m.trace_bytes - m.trace_header_bytes - m.trace_time_digits) as f64 / m.cycles as f64;
    let lines_per_cycle = m.frames_lines as f64 / m.cycles as f64;
    let line_bytes = (m.frames_bytes - m.frames_time_digits) as f64 / m.frames_lines as f64
        - m.frames_iface_len as f64
        + iface.len() as f64;
    let trace_bytes = if trace {
        m.trace_header_bytes as f64 + n as f64 * row_bytes + digits
    } else {
        0.0
    };
    let frames_bytes = if frames_log {
        lines_per_cycle * (n as f64 * line_bytes + digits)
    } else {
        0.0
    };
    Estimate {
        trace_bytes: trace_bytes.ceil() as u64,
        frames_bytes: frames_bytes.ceil() as u64,
        other_bytes: m.other_bytes,
    }
}

/// Bytes as a person reads them (SI units: 1 GB = 10⁹ bytes).
pub fn fmt_bytes(b: u64) -> String {
    let x = b as f64;
    match b {
        0..10_000 => format!("{b} bytes"),
        10_000..1_000_000 => format!("{:.1} kB", x / 1e3),
        1_000_000..1_000_000_000 => format!("{:.1} MB", x / 1e6),
        1_000_000_000..1_000_000_000_000 => format!("{:.1} GB", x / 1e9),
        _ => format!("{:.1} TB", x / 1e12),
    }
}

/// Free bytes for this user on the file system that holds `dir` (or, while `dir` does not
/// exist yet, its nearest existing parent).
pub fn available_bytes(dir: &Path) -> Result<u64> {
    let mut p = dir;
    loop {
        if p.exists() {
            return fs4::available_space(p)
                .with_context(|| format!("cannot read the free space of {}", p.display()));
        }
        match p.parent() {
            Some(q) if !q.as_os_str().is_empty() => p = q,
            _ => return fs4::available_space(".").context("cannot read the free space of ."),
        }
    }
}

/// Refuse a run of `cases` cases of `est` each into `dir` when it would not fit into the free
/// space plus `reclaim` (the bytes of an earlier run's files the run removes first).
pub fn check(dir: &Path, scn: &Scenario, est: &Estimate, cases: u64, reclaim: u64) -> Result<()> {
    let need = est.total() * cases;
    let free = available_bytes(dir)?;
    if need > free.saturating_add(reclaim) {
        let mut parts = Vec::new();
        if est.trace_bytes > 0 {
            parts.push(format!("trace.csv {}", fmt_bytes(est.trace_bytes)));
        }
        if est.frames_bytes > 0 {
            parts.push(format!("frames.log {}", fmt_bytes(est.frames_bytes)));
        }
        parts.push(format!("other files {}", fmt_bytes(est.other_bytes)));
        bail!(
            "a run of {} s simulated would write about {} into {} ({}{}), but only {} is free \
             there{}: shorten --duration, free space, or keep only the metrics and figures \
             with --no-trace and --no-frames-log",
            scn.duration_s,
            fmt_bytes(need),
            dir.display(),
            parts.join(", "),
            if cases > 1 {
                format!(" per case, {cases} cases")
            } else {
                String::new()
            },
            fmt_bytes(free),
            if reclaim > 0 {
                format!(
                    " (and {} in the earlier run's files it replaces)",
                    fmt_bytes(reclaim)
                )
            } else {
                String::new()
            },
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_digits_count_each_power_of_ten() {
        // 0..9.999 s: one digit; 10..19.999 s: two.
        assert_eq!(time_digits(20_000, 1e-3), 30_000);
        assert_eq!(time_digits(0, 1e-3), 0);
        // 0..99.99 s at 10 ms: 1 000 one-digit and 9 000 two-digit stamps.
        assert_eq!(time_digits(10_000, 1e-2), 1_000 + 2 * 9_000);
    }

    #[test]
    fn the_estimate_of_the_measured_run_is_its_measurement() {
        let scn = Scenario::default();
        let e = estimate_case(&scn, "inproc", true, true);
        let m = &MEASURED;
        assert_eq!(time_digits(m.cycles, 1e-3), m.trace_time_digits);
        assert!(e.trace_bytes.abs_diff(m.trace_bytes) <= 1, "{e:?}");
        // Lines per cycle and digits per line are averages: equal within a line's length.
        assert!(e.frames_bytes.abs_diff(m.frames_bytes) <= 60, "{e:?}");
        let off = estimate_case(&scn, "inproc", false, false);
        assert_eq!(off.total(), m.other_bytes);
    }

    #[test]
    fn bytes_read_as_a_person_reads_them() {
        assert_eq!(fmt_bytes(512), "512 bytes");
        assert_eq!(fmt_bytes(16_700_000_000), "16.7 GB");
        assert_eq!(fmt_bytes(2_600_000_000_000), "2.6 TB");
    }
}
