//! `hil decode`: a recording (`frames.log`, candump format) as physical signals, one CSV row
//! per frame (or with `--per-cycle` one per control cycle, every frame's signals side by side)
//! and one column per signal of the frame table (`Frame.signal`, as cantools names them).
//! `t_s` is the plant's time of the frame's cycle, (cycle − 1)·dt: the sensor set of wire cycle
//! k + 1 carries the plant's state at t = k·dt, as row k of `trace.csv` does (the start-up set,
//! wire cycle 0, is at −dt); `log_t_s` is the recording's own stamp (sim time in lockstep, wall
//! time in real time). Each row also says what a receiver's E2E check and checked decode make of
//! the frame. Columns of signals the row's frame does not carry are empty (pandas reads NaN,
//! PlotJuggler skips them); a signal at its "no value" marker (the DBC's SNA) is `nan`.

use crate::link::candump::Logged;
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

/// `,Frame.signal` for every signal of the table.
fn signal_columns() -> String {
    let mut h = String::new();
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

/// The CSV header: `t_s,cycle,log_t_s,id,frame,e2e,decode`, then `Frame.signal` for every
/// signal of the table.
pub fn header() -> String {
    format!("t_s,cycle,log_t_s,id,frame,e2e,decode{}", signal_columns())
}

/// The header of `--per-cycle`: `t_s,cycle,frames,rejected`, then `Frame.signal` for every
/// signal of the table.
pub fn cycle_header() -> String {
    format!("t_s,cycle,frames,rejected{}", signal_columns())
}

/// The plant's time of wire cycle `cycle` of a run with control period `dt_s`: (cycle − 1)·dt.
pub fn cycle_time_s(cycle: u32, dt_s: f64) -> f64 {
    (f64::from(cycle) - 1.0) * dt_s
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

/// One frame of a recording, decoded.
struct Decoded {
    /// The wire cycle it belongs to: its own (CycleStart, TorqueCmd), else the last good
    /// CycleStart's; `None` in a recording without any CycleStart.
    cycle: Option<u32>,
    name: &'static str,
    e2e: String,
    decode: String,
    /// The frame's kind and its signal cells, when it was identified.
    cells: Option<(usize, Vec<String>)>,
}

impl Decoded {
    fn accepted(&self) -> bool {
        self.e2e == "ok" && self.decode == "ok"
    }
}

/// Decode every frame (with the cells of its signals) and count what was seen.
fn decode_all(frames: &[Logged]) -> (Vec<Decoded>, Summary) {
    let mut sum = Summary::default();
    let mut checkers = FrameKind::ALL.map(E2eChecker::new);
    // Sensor parts are checked in the cycle of the last CycleStart (their CRC covers it).
    let mut follow = CycleFollower::new();
    let decs: Vec<Vec<usize>> = DEFS
        .iter()
        .map(|d| d.signals.iter().map(|s| decimals(s.factor)).collect())
        .collect();
    // Frames before the first CycleStart (a recording that starts mid-cycle) belong to the
    // cycle before it.
    let first = {
        let mut f = CycleFollower::new();
        frames.iter().find_map(|l| {
            let _ = f.view(&l.frame);
            f.cycle()
        })
    };
    let mut out = Vec::with_capacity(frames.len());
    for l in frames {
        let f = &l.frame;
        sum.frames += 1;
        let view = follow.view(f);
        let mut own_cycle = None;
        let (name, e2e, decode) = match &view {
            Ok(v) => {
                let e2e = e2e_name(checkers[v.kind() as usize].check(v));
                let dec = match v.decode() {
                    Ok(d) => {
                        match d.message {
                            can_protocol::Message::CycleStart(c) => own_cycle = Some(c.cycle),
                            can_protocol::Message::TorqueCmd(t) => own_cycle = Some(t.cycle),
                            _ => {}
                        }
                        "ok".to_string()
                    }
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
        let cells = view.as_ref().ok().map(|v| {
            let di = v.kind() as usize;
            let d = &DEFS[di];
            let cells = d
                .signals
                .iter()
                .enumerate()
                .map(|(si, s)| {
                    let raw = s.read_raw(f.data());
                    if can_protocol::frames::sna_raw(d.kind, s) == Some(raw) {
                        "nan".to_string()
                    } else if s.kind == SignalKind::Physical {
                        format!("{:.*}", decs[di][si], s.to_phys(raw))
                    } else {
                        raw.to_string()
                    }
                })
                .collect();
            (di, cells)
        });
        let cycle = own_cycle
            .or(follow.cycle())
            .or(first.map(|c| c.saturating_sub(1)));
        out.push(Decoded {
            cycle,
            name,
            e2e,
            decode,
            cells,
        });
    }
    (out, sum)
}

/// Write the signal cells of one frame kind (`cells` of frame table index `di`, or nothing)
/// into `line`, as the columns of every frame.
fn push_columns(line: &mut String, filled: &[Option<&Vec<String>>]) {
    for (di, d) in DEFS.iter().enumerate() {
        match filled[di] {
            Some(cells) => {
                for c in cells {
                    line.push(',');
                    line.push_str(c);
                }
            }
            None => {
                for _ in d.signals {
                    line.push(',');
                }
            }
        }
    }
}

/// Write the decoded recording as CSV into `w`, one row per frame; `dt_s` is the run's control
/// period (for `t_s`).
pub fn write_csv<W: Write + ?Sized>(
    frames: &[Logged],
    dt_s: f64,
    w: &mut W,
) -> std::io::Result<Summary> {
    use std::fmt::Write as _;
    let (rows, sum) = decode_all(frames);
    writeln!(w, "{}", header())?;
    let mut line = String::with_capacity(1024);
    for (l, r) in frames.iter().zip(&rows) {
        line.clear();
        match r.cycle {
            Some(c) => {
                let _ = write!(line, "{:.6},{c}", cycle_time_s(c, dt_s));
            }
            // No CycleStart in the whole recording: its own time base.
            None => {
                let _ = write!(line, "{:.6},", l.t_s());
            }
        }
        let _ = write!(
            line,
            ",{:.6},0x{:03X},{},{},{}",
            l.t_s(),
            l.frame.id(),
            r.name,
            r.e2e,
            r.decode
        );
        let mut filled = [None; DEFS.len()];
        if let Some((di, cells)) = &r.cells {
            filled[*di] = Some(cells);
        }
        push_columns(&mut line, &filled);
        line.push('\n');
        w.write_all(line.as_bytes())?;
    }
    Ok(sum)
}

/// Write the decoded recording as CSV into `w`, one row per wire cycle: per frame kind the
/// signals of the last frame of that kind in the cycle that passed the E2E check and decode
/// (empty when none came), `frames` the frames of the cycle and `rejected` how many of them
/// failed. Frames of a recording without any CycleStart have no cycle and are left out.
pub fn write_cycle_csv<W: Write + ?Sized>(
    frames: &[Logged],
    dt_s: f64,
    w: &mut W,
) -> std::io::Result<Summary> {
    use std::fmt::Write as _;
    let (rows, sum) = decode_all(frames);
    writeln!(w, "{}", cycle_header())?;
    /// What one cycle collected.
    struct Cycle<'a> {
        frames: u64,
        rejected: u64,
        filled: [Option<&'a Vec<String>>; DEFS.len()],
    }
    let mut cycles: BTreeMap<u32, Cycle> = BTreeMap::new();
    for r in &rows {
        let Some(c) = r.cycle else { continue };
        let e = cycles.entry(c).or_insert(Cycle {
            frames: 0,
            rejected: 0,
            filled: [None; DEFS.len()],
        });
        e.frames += 1;
        match (&r.cells, r.accepted()) {
            (Some((di, cells)), true) => e.filled[*di] = Some(cells),
            _ => e.rejected += 1,
        }
    }
    let mut line = String::with_capacity(2048);
    for (c, e) in &cycles {
        line.clear();
        let _ = write!(
            line,
            "{:.6},{c},{},{}",
            cycle_time_s(*c, dt_s),
            e.frames,
            e.rejected
        );
        push_columns(&mut line, &e.filled);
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

/// `hil decode FRAMES [--out CSV] [--per-cycle] [--dt-s S]`.
#[derive(clap::Args, Debug)]
pub struct DecodeArgs {
    /// The recording (a `frames.log` of `hil run`, or any candump log of this bus).
    pub frames: std::path::PathBuf,
    /// Output CSV (default: standard output).
    #[arg(long)]
    pub out: Option<std::path::PathBuf>,
    /// One row per control cycle, every frame's signals side by side (what pandas and
    /// PlotJuggler load as a time series), instead of one row per frame.
    #[arg(long)]
    pub per_cycle: bool,
    /// The control period for t_s = (cycle − 1)·dt, s (default: plant.dt_s of the config.json
    /// beside the recording, else the default scenario's 0.001).
    #[arg(long)]
    pub dt_s: Option<f64>,
}

/// The control period of the run that wrote `frames`: `plant.dt_s` of the config.json beside
/// it, else the default scenario's.
fn dt_of(frames: &std::path::Path) -> f64 {
    frames
        .parent()
        .map(|d| d.join("config.json"))
        .filter(|p| p.is_file())
        .and_then(|p| crate::run::output::read_scenario(&p).ok())
        .unwrap_or_default()
        .plant
        .dt_s
}

/// Run `hil decode`: the CSV, and a summary on standard error.
pub fn cmd(a: DecodeArgs) -> anyhow::Result<()> {
    use anyhow::Context;
    let (frames, skipped) = crate::link::candump::read(&a.frames)?;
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
    let dt_s = match a.dt_s {
        Some(d) if d.is_finite() && d > 0.0 => d,
        Some(d) => anyhow::bail!("--dt-s must be a positive number of seconds, got {d}"),
        None => dt_of(&a.frames),
    };
    let write = |w: &mut dyn Write| {
        if a.per_cycle {
            write_cycle_csv(&frames, dt_s, &mut *w)
        } else {
            write_csv(&frames, dt_s, &mut *w)
        }
    };
    let sum = match &a.out {
        Some(p) => {
            let f =
                std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?;
            let mut w = std::io::BufWriter::new(f);
            let s = write(&mut w).with_context(|| format!("writing {}", p.display()))?;
            w.flush()
                .with_context(|| format!("writing {}", p.display()))?;
            s
        }
        None => {
            let mut w = std::io::BufWriter::new(std::io::stdout().lock());
            let s = write(&mut w).context("writing to standard output")?;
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
