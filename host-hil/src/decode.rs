//! `hil decode`: a recording (`frames.log`, candump format) as physical signals, one CSV row
//! per frame and one column per signal of the frame table (`Frame.signal`, as cantools names
//! them), on the recording's time base (sim time for a lockstep run, so `t_s` lines up with
//! `trace.csv`). Each row also says what a receiver's E2E check and checked decode make of the
//! frame. Columns of signals the row's frame does not carry are empty (pandas reads NaN,
//! PlotJuggler skips them); a signal at its invalid marker (SNA) is `nan`.

use crate::candump::Logged;
use can_protocol::{
    CycleFollower, DecodeError, E2eChecker, E2eStatus, FrameKind, SignalKind, DEFS,
};
use std::collections::BTreeMap;
use std::io::Write;

/// What a decode saw, for the summary line.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Summary {
    /// Rows written.
    pub frames: u64,
    /// Frames per frame name (`unknown` for identifiers outside the table).
    pub per_frame: BTreeMap<String, u64>,
    /// Frames whose E2E status was not `ok`, by status.
    pub e2e: BTreeMap<String, u64>,
    /// Frames the checked decode rejected, by reason.
    pub rejected: BTreeMap<String, u64>,
}

/// The CSV header: `t_s,id,frame,e2e,decode`, then `Frame.signal` for every signal of the table.
pub fn header() -> String {
    let mut h = String::from("t_s,id,frame,e2e,decode");
    for d in &DEFS {
        for s in d.signals {
            h.push(',');
            h.push_str(d.name);
            h.push('.');
            h.push_str(s.name);
        }
    }
    h
}

/// The E2E status as the CSV writes it.
pub fn e2e_name(s: E2eStatus) -> String {
    match s {
        E2eStatus::Ok => "ok".into(),
        E2eStatus::Repeated => "repeated".into(),
        E2eStatus::Lost(n) => format!("lost_{n}"),
        E2eStatus::WrongSequence => "wrong_sequence".into(),
        E2eStatus::Corrupted => "corrupted".into(),
    }
}

/// Decimal places that show one step of `factor` exactly (0 for integer factors).
fn decimals(factor: f64) -> usize {
    let mut d = 0;
    while d < 9 && (factor * 10f64.powi(d as i32)).fract().abs() > 1e-9 {
        d += 1;
    }
    d
}

/// Write the decoded recording as CSV into `w`.
pub fn write_csv<W: Write>(frames: &[Logged], w: &mut W) -> std::io::Result<Summary> {
    let mut sum = Summary::default();
    writeln!(w, "{}", header())?;
    let mut checkers = FrameKind::ALL.map(E2eChecker::new);
    // Sensor parts are checked in the cycle of the last CycleStart (their CRC covers it).
    let mut cycle = CycleFollower::new();
    let decs: Vec<Vec<usize>> = DEFS
        .iter()
        .map(|d| d.signals.iter().map(|s| decimals(s.factor)).collect())
        .collect();
    let mut line = String::with_capacity(1024);
    for l in frames {
        use std::fmt::Write as _;
        line.clear();
        let f = &l.frame;
        let _ = write!(line, "{:.6},0x{:03X}", l.t_s(), f.id());
        sum.frames += 1;
        let view = cycle.view(f);
        let (name, e2e, decode) = match &view {
            Ok(v) => {
                let e2e = e2e_name(checkers[v.kind() as usize].check(v));
                let dec = match v.decode() {
                    Ok(_) => "ok".to_string(),
                    Err(e) => format!("{e:?}"),
                };
                (v.def().name, e2e, dec)
            }
            Err(e @ (DecodeError::UnknownId | DecodeError::WrongLength)) => {
                let name = FrameKind::from_id(f.id()).map_or("unknown", |k| k.def().name);
                (name, "-".to_string(), format!("{e:?}"))
            }
            Err(e) => ("unknown", "-".to_string(), format!("{e:?}")),
        };
        *sum.per_frame.entry(name.to_string()).or_default() += 1;
        if e2e != "ok" {
            *sum.e2e.entry(e2e.clone()).or_default() += 1;
        }
        if decode != "ok" {
            *sum.rejected.entry(decode.clone()).or_default() += 1;
        }
        let _ = write!(line, ",{name},{e2e},{decode}");
        for (di, d) in DEFS.iter().enumerate() {
            let mine = view.as_ref().is_ok_and(|v| v.kind() == d.kind);
            for (si, s) in d.signals.iter().enumerate() {
                line.push(',');
                if !mine {
                    continue;
                }
                let raw = s.read_raw(f.data());
                if s.invalid_marker() == Some(raw) {
                    line.push_str("nan");
                } else if s.kind == SignalKind::Physical {
                    let _ = write!(line, "{:.*}", decs[di][si], s.to_phys(raw));
                } else {
                    let _ = write!(line, "{raw}");
                }
            }
        }
        line.push('\n');
        w.write_all(line.as_bytes())?;
    }
    Ok(sum)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimals_show_one_step() {
        assert_eq!(decimals(1.0), 0);
        assert_eq!(decimals(1e-3), 3);
        assert_eq!(decimals(1e-6), 6);
        assert_eq!(decimals(1e-4), 4);
    }
}

/// `hil decode FRAMES [--out CSV]`.
#[derive(clap::Args, Debug)]
pub struct DecodeArgs {
    /// The recording (a `frames.log` of `hil run`, or any candump log of this bus).
    pub frames: std::path::PathBuf,
    /// Output CSV (default: standard output).
    #[arg(long)]
    pub out: Option<std::path::PathBuf>,
}

/// Run `hil decode`: the CSV, and a summary on standard error.
pub fn cmd(a: DecodeArgs) -> anyhow::Result<()> {
    use anyhow::Context;
    let (frames, skipped) = crate::candump::read(&a.frames)?;
    if frames.is_empty() {
        anyhow::bail!(
            "{} holds no frame of this bus{}: nothing to decode (a run that wrote it stopped \
             before its first cycle, or it is not a frames.log)",
            a.frames.display(),
            if skipped > 0 {
                format!(" (only {skipped} remote, error or 29-bit frames)")
            } else {
                " (it is empty)".to_string()
            }
        );
    }
    let sum = match &a.out {
        Some(p) => {
            let f =
                std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?;
            let mut w = std::io::BufWriter::new(f);
            let s =
                write_csv(&frames, &mut w).with_context(|| format!("writing {}", p.display()))?;
            w.flush()
                .with_context(|| format!("writing {}", p.display()))?;
            s
        }
        None => {
            let mut w = std::io::BufWriter::new(std::io::stdout().lock());
            let s = write_csv(&frames, &mut w).context("writing to standard output")?;
            w.flush().context("writing to standard output")?;
            s
        }
    };
    let per: Vec<String> = sum
        .per_frame
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    eprintln!(
        "hil decode: {} frames ({}){}",
        sum.frames,
        per.join(", "),
        if skipped > 0 {
            format!(", {skipped} remote/error/29-bit frames skipped")
        } else {
            String::new()
        }
    );
    eprintln!(
        "hil decode: E2E not ok: {}; decode rejected: {}",
        if sum.e2e.is_empty() {
            "none".to_string()
        } else {
            format!("{:?}", sum.e2e)
        },
        if sum.rejected.is_empty() {
            "none".to_string()
        } else {
            format!("{:?}", sum.rejected)
        },
    );
    if let Some(p) = &a.out {
        eprintln!("hil decode: wrote {}", p.display());
    }
    Ok(())
}
