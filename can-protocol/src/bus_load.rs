//! Worst-case bus load, computed from the frame table.
//!
//! CAN FD frame with an 11-bit identifier and bit-rate switch (ISO 11898-1:2015):
//!
//! | part | bits | rate |
//! |---|---|---|
//! | SOF, ID(11), RRS, IDE, FDF, res | 16 | nominal |
//! | BRS, ESI, DLC(4) | 6 | data |
//! | data field | 8·len | data |
//! | stuff count (3-bit Gray + parity) | 4 | data |
//! | CRC | 17 (len ≤ 16) or 21 | data |
//! | fixed stuff bits in the CRC field | 6 (CRC-17) or 7 (CRC-21) | data |
//! | CRC delimiter | 1 | data |
//! | ACK slot, ACK delimiter, EOF(7), intermission(3) | 12 | nominal |
//!
//! Dynamic bit stuffing covers SOF through the end of the data field (n = 22 + 8·len bits);
//! the worst case is ⌊(n − 1)/4⌋ stuff bits (one after the first 5 equal bits, then one every
//! 4 bits). At most ⌊(16 − 1)/4⌋ = 3 of them fall in the nominal-rate part; the worst case
//! counts those 3 at the nominal rate and the rest at the data rate.
//! The bit-rate switch happens inside BRS and the CRC delimiter; both are counted at the data
//! rate, as the lead's budget rule says ("data part from BRS through CRC delimiter").

use crate::{FrameDef, FrameKind, Schedule, CYCLE_US, DEFS};

/// Nominal (arbitration) bit rate, bit/s.
pub const NOMINAL_BPS: u32 = 1_000_000;
/// Data-phase bit rate, bit/s.
pub const DATA_BPS: u32 = 5_000_000;
/// Budget: the worst cycle may use at most this fraction of the cycle (`docs/protocol.md`, "Bus load").
pub const MAX_LOAD: f64 = 0.5;

/// Worst-case bit counts of one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameBits {
    /// Bits sent at the nominal rate (incl. worst-case stuff bits there).
    pub nominal: u32,
    /// Bits sent at the data rate (incl. worst-case dynamic and fixed stuff bits).
    pub data: u32,
}

impl FrameBits {
    /// All bits.
    pub fn total(&self) -> u32 {
        self.nominal + self.data
    }
    /// Time on the bus in µs at the given rates.
    pub fn time_us(&self, nominal_bps: u32, data_bps: u32) -> f64 {
        self.nominal as f64 * 1e6 / nominal_bps as f64 + self.data as f64 * 1e6 / data_bps as f64
    }
}

/// Worst-case bits of a CAN FD frame (11-bit id, BRS) with `len` data bytes.
pub fn frame_bits(len: usize) -> FrameBits {
    let arb = 16u32; // SOF, 11 id bits, RRS, IDE, FDF, res
    let dyn_bits = arb + 6 + 8 * len as u32; // ... through the end of the data field
    let stuff = (dyn_bits - 1) / 4;
    let stuff_nominal = (arb - 1) / 4;
    let (crc, fixed_stuff) = if len <= 16 { (17, 6) } else { (21, 7) };
    let tail = 12; // ACK slot, ACK delimiter, EOF, intermission
    FrameBits {
        nominal: arb + stuff_nominal + tail,
        data: 6 + 8 * len as u32 + (stuff - stuff_nominal) + 4 + crc + fixed_stuff + 1,
    }
}

/// Worst-case load of one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameLoad {
    /// Which frame.
    pub kind: FrameKind,
    /// Frame name.
    pub name: &'static str,
    /// Identifier.
    pub id: crate::StandardId,
    /// Payload bytes.
    pub len: u8,
    /// When it is sent.
    pub schedule: Schedule,
    /// Worst-case bits.
    pub bits: FrameBits,
    /// Worst-case time on the bus, µs.
    pub time_us: f64,
}

fn load_of(d: &FrameDef) -> FrameLoad {
    let bits = frame_bits(d.len as usize);
    FrameLoad {
        kind: d.kind,
        name: d.name,
        id: d.id,
        len: d.len,
        schedule: d.schedule,
        bits,
        time_us: bits.time_us(NOMINAL_BPS, DATA_BPS),
    }
}

/// Every frame's worst-case bits and time, in identifier order.
pub fn budget() -> impl Iterator<Item = FrameLoad> {
    DEFS.iter().map(load_of)
}

/// The bus time of the frames due in one cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CycleLoad {
    /// Cycle index `k mod period` of the worst cycle.
    pub cycle: u32,
    /// Bus time of the frames counted, µs.
    pub busy_us: f64,
}

impl CycleLoad {
    /// Fraction of the 1 ms cycle.
    pub fn load(&self) -> f64 {
        self.busy_us / CYCLE_US as f64
    }
}

/// Least common multiple of the periodic frames' periods (one full schedule).
pub fn hyperperiod() -> u32 {
    fn gcd(a: u32, b: u32) -> u32 {
        if b == 0 {
            a
        } else {
            gcd(b, a % b)
        }
    }
    DEFS.iter()
        .filter_map(|d| d.schedule.period_cycles())
        .fold(1, |acc, p| acc / gcd(acc, p) * p)
}

/// Bus time of the periodic frames due in cycle `k`.
pub fn cycle_load(k: u32) -> CycleLoad {
    CycleLoad {
        cycle: k,
        busy_us: budget()
            .filter(|f| f.schedule.due(k))
            .map(|f| f.time_us)
            .sum(),
    }
}

/// The worst cycle of the periodic schedule (every cyclic and slotted frame due in it).
pub fn worst_cycle() -> CycleLoad {
    (0..hyperperiod()).map(cycle_load).fold(
        CycleLoad {
            cycle: 0,
            busy_us: 0.0,
        },
        |w, c| {
            if c.busy_us > w.busy_us {
                c
            } else {
                w
            }
        },
    )
}

/// Bus time of one of each event frame (a Command, a Fault and a CommandAck), µs.
pub fn events_us() -> f64 {
    budget()
        .filter(|f| f.schedule == Schedule::Event)
        .map(|f| f.time_us)
        .sum()
}

/// Bus time of one of each event frame with a higher priority (a lower identifier) than every
/// control-loop frame: the events that can delay a sensor set or a torque command, µs.
pub fn priority_events_us() -> f64 {
    let first_loop_id = DEFS
        .iter()
        .filter(|d| d.schedule == Schedule::EveryCycle)
        .map(|d| d.id)
        .min()
        .unwrap_or(crate::StandardId::ZERO);
    budget()
        .filter(|f| f.schedule == Schedule::Event && f.id < first_loop_id)
        .map(|f| f.time_us)
        .sum()
}

/// Worst cycle plus one of each event frame on top (not part of the 50 % rule; reported so
/// the margin is visible).
pub fn worst_cycle_with_events() -> CycleLoad {
    let w = worst_cycle();
    CycleLoad {
        cycle: w.cycle,
        busy_us: w.busy_us + events_us(),
    }
}

/// The control loop's own frames (sent every cycle) plus one of each event frame of higher
/// priority (Command, Fault). Those events have the highest priorities, so this bounds the
/// time by which the sensor set and the torque command of a cycle have crossed the bus;
/// heartbeats, status, telemetry and the command acknowledgement have lower priority and
/// cannot delay them.
pub fn control_path_with_events() -> CycleLoad {
    let busy_us = budget()
        .filter(|f| f.schedule == Schedule::EveryCycle)
        .map(|f| f.time_us)
        .sum::<f64>()
        + priority_events_us();
    CycleLoad { cycle: 0, busy_us }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_bits_by_hand() {
        // 12 bytes: nominal 16 + 3 + 12 = 31; dynamic region 118 bits → 29 stuff bits, 26 of
        // them at the data rate; data 6 + 96 + 26 + 4 + 17 + 6 + 1 = 156.
        assert_eq!(
            frame_bits(12),
            FrameBits {
                nominal: 31,
                data: 156
            }
        );
        // 24 bytes uses CRC-21 with 7 fixed stuff bits: 6 + 192 + (53 − 3) + 4 + 21 + 7 + 1.
        assert_eq!(
            frame_bits(24),
            FrameBits {
                nominal: 31,
                data: 281
            }
        );
        // 0 bytes: dynamic 22 bits → 5 stuff bits (3 nominal, 2 data).
        assert_eq!(
            frame_bits(0),
            FrameBits {
                nominal: 31,
                data: 6 + 2 + 4 + 17 + 6 + 1
            }
        );
        let t = frame_bits(12).time_us(NOMINAL_BPS, DATA_BPS);
        assert!((t - (31.0 + 156.0 * 0.2)).abs() < 1e-9, "{t}");
        // 16 → 20 bytes switches CRC-17 → CRC-21.
        assert_eq!(frame_bits(20).data - frame_bits(16).data, 32 + 8 + 4 + 1);
    }

    #[test]
    fn worst_cycle_within_budget() {
        let w = worst_cycle();
        assert!(
            w.load() <= MAX_LOAD,
            "worst cycle {} uses {:.1} %",
            w.cycle,
            w.load() * 100.0
        );
        // The worst cycle is the one with Status in it: 32 bytes since it carries the step
        // cost, longer than Telemetry's 20 (an even cycle was the worst before).
        assert!(crate::FrameKind::Status.def().schedule.due(w.cycle));
        let c = control_path_with_events();
        assert!(
            c.load() <= MAX_LOAD,
            "control path with events {:.1} %",
            c.load() * 100.0
        );
    }

    #[test]
    fn every_frame_counted_and_schedule_staggered() {
        assert_eq!(budget().count(), DEFS.len());
        assert_eq!(hyperperiod(), 100);
        // No two low-rate frames share a cycle, and none shares one with Telemetry.
        for k in 0..hyperperiod() {
            let extra = DEFS
                .iter()
                .filter(|d| matches!(d.schedule, Schedule::Slotted { .. }) && d.schedule.due(k))
                .count();
            assert!(extra <= 1, "cycle {k} has {extra} slotted frames");
        }
        // The budget is sensitive: sending Telemetry every cycle would break the 50 % rule.
        let tel = budget()
            .find(|f| f.kind == crate::FrameKind::Telemetry)
            .unwrap();
        let hb = budget()
            .find(|f| f.kind == crate::FrameKind::HeartbeatCtrl)
            .unwrap();
        let every: f64 = budget()
            .filter(|f| f.schedule == Schedule::EveryCycle)
            .map(|f| f.time_us)
            .sum();
        assert!(every + tel.time_us + hb.time_us > MAX_LOAD * CYCLE_US as f64);
    }
}
