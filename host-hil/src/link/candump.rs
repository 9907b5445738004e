//! Recordings in candump log format (`(seconds) iface ID##FDATA`), written and read with the
//! `socketcan` crate's candump code (`socketcan::dump`), so `frames.log` is what `candump -l`
//! writes and what `canplayer`, cantools and python-can read.

use crate::bus::socketcan::{socketcan_id, SocketCanBus};
use anyhow::{Context, Result};
use can_protocol::RawFrame;
use socketcan::dump::{CanDumpRecord, Reader};
use socketcan::id::FdFlags;
use socketcan::{CanAnyFrame, CanFdFrame};
use std::path::Path;

/// One frame of a recording.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Logged {
    /// Time stamp of the line, µs (sim time for a lockstep run, wall time for a real-time one).
    pub t_us: u64,
    /// The frame.
    pub frame: RawFrame,
}

impl Logged {
    /// Time stamp in seconds.
    pub fn t_s(&self) -> f64 {
        self.t_us as f64 * 1e-6
    }
}

/// The candump record of `frame` at `t_s` on `iface`: a CAN FD frame with bit-rate switch.
///
/// # Panics
/// MUST hold: `frame`'s length is a CAN FD length, which [`RawFrame`] guarantees by
/// construction (its id is a [`can_protocol::StandardId`], 11-bit by type).
pub fn record(t_s: f64, iface: &str, frame: &RawFrame) -> CanDumpRecord {
    let fd = CanFdFrame::with_flags(socketcan_id(frame.id()), frame.data(), FdFlags::BRS)
        .expect("RawFrame payloads are CAN FD lengths");
    CanDumpRecord {
        t_us: (t_s.max(0.0) * 1e6).round() as u64,
        device: iface.to_string(),
        frame: CanAnyFrame::Fd(fd),
    }
}

/// The log line of `frame` at `t_s` on `iface`, with its newline: written in one piece
/// ([`crate::run::output::LineFile`]), a log ends on a whole line wherever the process stops.
pub fn line(t_s: f64, iface: &str, frame: &RawFrame) -> String {
    format!("{}\n", record(t_s, iface, frame))
}

/// Read a candump log. Lines that are not frames of this protocol's kind (remote and error
/// frames, 29-bit identifiers) are skipped and counted; a line that is no candump line at all
/// is an error naming its line number.
pub fn read(path: &Path) -> Result<(Vec<Logged>, u64)> {
    let mut rd = Reader::from_file(path).with_context(|| format!("opening {}", path.display()))?;
    let (mut out, mut skipped) = (Vec::new(), 0u64);
    let mut line = 0u64;
    loop {
        line += 1;
        match rd.next_record() {
            Ok(Some(rec)) => match SocketCanBus::to_raw(&rec.frame) {
                Some(frame) => out.push(Logged {
                    t_us: rec.t_us,
                    frame,
                }),
                None => skipped += 1,
            },
            Ok(None) => break,
            Err(e) => {
                anyhow::bail!(
                    "{} line {line}: not a candump log line: {e}",
                    path.display()
                )
            }
        }
    }
    Ok((out, skipped))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_is_candump_fd_format_and_reads_back() {
        let f = RawFrame::new(can_protocol::StandardId::new(0x101).unwrap(), &[0xAB; 24]).unwrap();
        let s = line(1.234567, "vcan0", &f);
        // candump -l writes the FD flags nibble: BRS (1) | FDF (4).
        assert_eq!(s, format!("(1.234567) vcan0 101##5{}\n", "AB".repeat(24)));
        let dir = std::env::temp_dir().join(format!("candump-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("frames.log");
        // The old writer's flags (`##1`), a classical frame, a remote frame: all read.
        std::fs::write(&p, format!("{s}(2.000000) can0 020##1C70004\n(3.5) x\n")).unwrap();
        let err = read(&p).unwrap_err().to_string();
        assert!(err.contains("line 3"), "{err}");
        std::fs::write(
            &p,
            format!("{s}(2.000000) can0 020##1C70004\n(2.000001) can0 7FF#R\n"),
        )
        .unwrap();
        let (got, skipped) = read(&p).unwrap();
        std::fs::remove_dir_all(&dir).ok();
        assert_eq!(skipped, 1);
        assert_eq!(got.len(), 2);
        assert_eq!(
            got[0],
            Logged {
                t_us: 1_234_567,
                frame: f
            }
        );
        assert_eq!(
            got[1].frame,
            RawFrame::new(
                can_protocol::StandardId::new(0x020).unwrap(),
                &[0xC7, 0x00, 0x04]
            )
            .unwrap()
        );
        assert_eq!(got[1].t_us, 2_000_000);
    }
}
