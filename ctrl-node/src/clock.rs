//! A node's clock: the time its watchdog and timed frames run on, from the board's (or host's)
//! monotonic microseconds and, in lockstep sessions, the simulation time in `CycleStart`.
//!
//! One definition for the firmware (both boards), the host SIL node and the in-process session.

use can_protocol::{CycleStart, FrameKind, FrameView, Message, RawFrame, CYCLE_US};

/// Where a node's time comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum ClockMode {
    /// The local monotonic clock: real-time sessions and the real board.
    Wall,
    /// Lockstep: the simulation time of the last valid `CycleStart`, so a plant slower than real
    /// time cannot trip the watchdog; local time beyond `grace_us` of silence is added, so a
    /// plant that went silent still does.
    Lockstep {
        /// Silence tolerated before local time counts, µs.
        grace_us: u64,
    },
}

/// The clock of one node.
///
/// In lockstep, time comes only from `CycleStart` frames that continue the last one taken
/// (CRC good, alive counter = cycle mod 256, cycle 1 ..= [`MAX_CYCLE_ADVANCE`] on; the
/// first one sets the clock to its time unless the clock is already past it): the clock moves by their simulation-time step, at most one cycle length per cycle (a frame far
/// ahead cannot throw the clock forward), across the wrap of the 32-bit µs time. Only such a
/// frame ends a silence: any other frame (a heartbeat, a command, a `CycleStart` that breaks
/// the sequence) leaves local time counting after the grace, so a plant that stopped sending
/// sensor data still trips the watchdog. A `CycleStart` that breaks the sequence becomes the
/// reference the next one must continue (a restarted HIL is followed after one frame), without
/// moving the clock. The clock never goes back.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NodeClock {
    mode: ClockMode,
    /// Node time at the last `CycleStart` taken (lockstep).
    base_us: u64,
    /// Local time of the last `CycleStart` taken (lockstep).
    last_rx_us: u64,
    /// Cycle and simulation time of the last `CycleStart` seen with a good CRC: the reference.
    last: Option<(u32, u32)>,
}

/// Largest cycle advance between two `CycleStart`s the lockstep clock takes time from: the
/// receive checkers' default largest alive-counter advance
/// ([`can_protocol::e2e::DEFAULT_MAX_DELTA`]), so the clock accepts what the node accepts.
pub const MAX_CYCLE_ADVANCE: u32 = can_protocol::e2e::DEFAULT_MAX_DELTA as u32;

impl NodeClock {
    /// A clock in `mode`, at time 0.
    pub const fn new(mode: ClockMode) -> Self {
        Self {
            mode,
            base_us: 0,
            last_rx_us: 0,
            last: None,
        }
    }

    /// The mode.
    pub fn mode(&self) -> ClockMode {
        self.mode
    }

    /// Note a frame received at local time `local_us`: in lockstep, a `CycleStart` that
    /// continues the last one advances the simulation time (see [`NodeClock`]).
    pub fn on_frame(&mut self, frame: &RawFrame, local_us: u64) {
        let ClockMode::Lockstep { .. } = self.mode else {
            return;
        };
        let Some(cs) = cycle_start(frame) else {
            return;
        };
        let reference = self.last.replace((cs.cycle, cs.sim_time_us));
        let Some((c0, t0)) = reference else {
            // The first one: the plant's time, unless the clock is already past it.
            self.base_us = self.now_us(local_us).max(u64::from(cs.sim_time_us));
            self.last_rx_us = local_us;
            return;
        };
        let dc = cs.cycle.wrapping_sub(c0);
        let dt = u64::from(cs.sim_time_us.wrapping_sub(t0));
        let max_dt = u64::from(dc) * u64::from(CYCLE_US);
        if !(1..=MAX_CYCLE_ADVANCE).contains(&dc) || dt > max_dt {
            return;
        }
        // Never back: a silence the clock already counted stays counted.
        let step = dt.max(self.silence_us(local_us));
        self.base_us = self.base_us.wrapping_add(step);
        self.last_rx_us = local_us;
    }

    /// Local time beyond the grace since the last `CycleStart` taken (lockstep), µs.
    fn silence_us(&self, local_us: u64) -> u64 {
        match self.mode {
            ClockMode::Wall => 0,
            ClockMode::Lockstep { grace_us } => local_us
                .saturating_sub(self.last_rx_us)
                .saturating_sub(grace_us),
        }
    }

    /// The node's time at local time `local_us` (monotonic as long as `local_us` is; it wraps
    /// at `u64::MAX`, which the node handles).
    pub fn now_us(&self, local_us: u64) -> u64 {
        match self.mode {
            ClockMode::Wall => local_us,
            ClockMode::Lockstep { .. } => self.base_us.wrapping_add(self.silence_us(local_us)),
        }
    }
}

/// The simulation time carried by a `CycleStart` frame with a good CRC, µs.
pub fn cycle_time_us(frame: &RawFrame) -> Option<u64> {
    cycle_start(frame).map(|cs| u64::from(cs.sim_time_us))
}

/// A `CycleStart` frame with a good CRC whose alive counter is its cycle mod 256 (the HIL's
/// rule, which the node's sensor-set assembly also checks).
fn cycle_start(frame: &RawFrame) -> Option<CycleStart> {
    // The identifier first: the other frames need no CRC computed here.
    if frame.id() != FrameKind::CycleStart.id() {
        return None;
    }
    let v = FrameView::new(frame).ok()?;
    if v.kind() != FrameKind::CycleStart || !v.crc_ok() {
        return None;
    }
    let d = v.decode().ok()?;
    match d.message {
        Message::CycleStart(cs) if d.counter == cs.cycle as u8 => Some(cs),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use can_protocol::{CycleStart, StandardId};

    fn cs(cycle: u32, t_us: u32) -> RawFrame {
        Message::CycleStart(CycleStart {
            cycle,
            sim_time_us: t_us,
        })
        .encode((cycle % 256) as u8)
        .frame
    }

    #[test]
    fn lockstep_follows_simulation_time_then_local_time_after_the_grace() {
        let mut c = NodeClock::new(ClockMode::Lockstep { grace_us: 500 });
        c.on_frame(&cs(7, 7_000), 400);
        assert_eq!(
            c.now_us(500),
            7_000,
            "inside the grace the plant's time rules"
        );
        assert_eq!(
            c.now_us(2_900),
            9_000,
            "2 ms of silence beyond the grace count"
        );
        // Any other frame leaves the silence counting (the plant's sensor data has stopped).
        c.on_frame(
            &RawFrame::new(StandardId::new(0x141).unwrap(), &[0; 8]).unwrap(),
            3_000,
        );
        assert_eq!(c.now_us(3_000), 9_100);
        // The next cycle ends it; the clock does not go back to the plant's 8 ms.
        c.on_frame(&cs(8, 8_000), 3_000);
        assert_eq!(c.now_us(3_000), 9_100);
        c.on_frame(&cs(9, 9_000), 3_100);
        assert_eq!(c.now_us(3_400), 10_100);
    }

    #[test]
    fn a_frame_that_breaks_the_sequence_never_moves_the_clock() {
        let mut c = NodeClock::new(ClockMode::Lockstep { grace_us: 500 });
        c.on_frame(&cs(1, 1_000), 0);
        // Next cycle, but 10 s ahead: no time.
        c.on_frame(&cs(2, 10_002_000), 10);
        assert_eq!(c.now_us(10), 1_000);
        // The genuine cycle 2 breaks the (forged) reference: no time, it is the new one.
        c.on_frame(&cs(2, 2_000), 20);
        assert_eq!(c.now_us(20), 1_000);
        c.on_frame(&cs(3, 3_000), 30);
        assert_eq!(c.now_us(30), 2_000);
        // A cycle from the past, a jump of 17 cycles, a counter that is not the cycle's tag.
        c.on_frame(&cs(1, 1_000), 40);
        c.on_frame(&cs(18, 18_000), 50);
        let odd = Message::CycleStart(CycleStart {
            cycle: 19,
            sim_time_us: 19_000,
        })
        .encode(0)
        .frame;
        c.on_frame(&odd, 60);
        assert_eq!(c.now_us(60), 2_000);
        // None of them ended the silence either: local time counts after the grace.
        assert_eq!(c.now_us(30 + 500 + 7), 2_007);
    }

    #[test]
    fn simulation_time_wrap_keeps_the_clock_running() {
        let mut c = NodeClock::new(ClockMode::Lockstep { grace_us: 500 });
        let t = u32::MAX - 1_500;
        c.on_frame(&cs(100, t), 0);
        c.on_frame(&cs(101, t.wrapping_add(1_000)), 1);
        c.on_frame(&cs(102, t.wrapping_add(2_000)), 2);
        assert_eq!(c.now_us(2), u64::from(t) + 2_000);
    }

    #[test]
    fn wall_is_local_time_and_bad_frames_carry_no_time() {
        let mut c = NodeClock::new(ClockMode::Wall);
        c.on_frame(&cs(1, 1_000), 50);
        assert_eq!(c.now_us(123), 123);
        let mut bad = cs(2, 2_000);
        let mut data = [0u8; 12];
        data.copy_from_slice(bad.data());
        data[5] ^= 1;
        bad = RawFrame::new(bad.id(), &data).unwrap();
        assert_eq!(cycle_time_us(&bad), None);
        assert_eq!(cycle_time_us(&cs(3, 3_000)), Some(3_000));
    }
}
