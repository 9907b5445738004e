//! A node's clock: the time its watchdog and timed frames run on, from the board's (or host's)
//! monotonic microseconds and, in lockstep sessions, the simulation time in `CycleStart`.
//!
//! One definition for the firmware (both boards), the host SIL node and the in-process session.

use can_protocol::{FrameKind, FrameView, Message, RawFrame};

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
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NodeClock {
    mode: ClockMode,
    sim_us: u64,
    last_rx_us: u64,
}

impl NodeClock {
    /// A clock in `mode`, at time 0.
    pub const fn new(mode: ClockMode) -> Self {
        Self {
            mode,
            sim_us: 0,
            last_rx_us: 0,
        }
    }

    /// The mode.
    pub fn mode(&self) -> ClockMode {
        self.mode
    }

    /// Note a frame received at local time `local_us`: in lockstep, a valid `CycleStart`
    /// advances the simulation time.
    pub fn on_frame(&mut self, frame: &RawFrame, local_us: u64) {
        self.last_rx_us = local_us;
        if let ClockMode::Lockstep { .. } = self.mode {
            if let Some(t) = cycle_time_us(frame) {
                self.sim_us = self.sim_us.max(t);
            }
        }
    }

    /// The node's time at local time `local_us` (monotonic as long as `local_us` is).
    pub fn now_us(&self, local_us: u64) -> u64 {
        match self.mode {
            ClockMode::Wall => local_us,
            ClockMode::Lockstep { grace_us } => {
                self.sim_us
                    + local_us
                        .saturating_sub(self.last_rx_us)
                        .saturating_sub(grace_us)
            }
        }
    }
}

/// The simulation time carried by a `CycleStart` frame with a good CRC, µs.
pub fn cycle_time_us(frame: &RawFrame) -> Option<u64> {
    // The identifier first: the other frames need no CRC computed here.
    if frame.id() != FrameKind::CycleStart.id() {
        return None;
    }
    let v = FrameView::new(frame).ok()?;
    if v.kind() != FrameKind::CycleStart || !v.crc_ok() {
        return None;
    }
    match v.decode().ok()?.message {
        Message::CycleStart(cs) => Some(u64::from(cs.sim_time_us)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use can_protocol::CycleStart;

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
        c.on_frame(&cs(7, 7_000), 1_000_000);
        assert_eq!(
            c.now_us(1_000_100),
            7_000,
            "inside the grace the plant's time rules"
        );
        assert_eq!(
            c.now_us(1_002_500),
            9_000,
            "2 ms of silence beyond the grace count"
        );
        // A non-CycleStart frame ends the silence but does not move simulated time.
        c.on_frame(&RawFrame::new(0x141, &[0; 8]).unwrap(), 1_003_000);
        assert_eq!(c.now_us(1_003_000), 7_000);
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
