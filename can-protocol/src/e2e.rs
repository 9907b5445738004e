//! End-to-end protection in the spirit of AUTOSAR E2E profiles 1/11.
//!
//! Sender: byte 1 carries an 8-bit alive counter that advances by one per frame sent (wrapping
//! 255 → 0; profile 1 uses a 4-bit counter, we use the whole byte so that lost-frame counts and
//! the cycle pairing of sensor frames reach 255 cycles). Byte 0 carries CRC-8/SAE-J1850 over
//! the frame's 16-bit data ID (low byte, high byte) and bytes 1.. (see [`crate::crc`]); for
//! the cycle-bound sensor parts ([`crate::FrameKind::cycle_bound`]) also over bits 8..31 of
//! their cycle, between the two ([`crate::crc::e2e_crc_in_cycle`]), so that the 8-bit counter
//! wrapping does not let a part of cycle k − 256 pass as one of cycle k. The checker takes the
//! CRC verdict of the [`FrameView`] it is given: a receiver that knows its cycle builds it with
//! [`FrameView::in_cycle`].
//!
//! Receiver: one [`E2eChecker`] per frame type classifies every frame as
//! [`E2eStatus::Ok`], [`E2eStatus::Repeated`], [`E2eStatus::Lost`], [`E2eStatus::WrongSequence`]
//! or [`E2eStatus::Corrupted`].

use crate::{FrameKind, FrameView};

/// Result of checking one received frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum E2eStatus {
    /// CRC correct, counter advanced by one (or the first frame seen): accept.
    Ok,
    /// CRC correct, counter unchanged: a duplicate, reject.
    Repeated,
    /// CRC correct, counter advanced by `n + 1`: `n` frames were lost, this one is fresh: accept.
    Lost(u8),
    /// CRC correct, counter went back or jumped more than the allowed delta: reject and
    /// resynchronise on this counter.
    WrongSequence,
    /// CRC wrong, or the frame is not of this checker's type: reject, state unchanged.
    Corrupted,
}

impl E2eStatus {
    /// Whether the frame's data may be used.
    pub fn accepted(self) -> bool {
        matches!(self, E2eStatus::Ok | E2eStatus::Lost(_))
    }
}

/// Default largest accepted counter advance: 16, i.e. up to 15 consecutive lost frames are
/// reported as `Lost(n)`; a larger jump (or any step back) is `WrongSequence`. 16 cycles is
/// longer than any watchdog timeout we configure, so a genuine gap trips the watchdog first,
/// while stale frames replayed from up to 240 frames back are caught as wrong sequence.
pub const DEFAULT_MAX_DELTA: u8 = 16;

/// Receiver-side checker for one frame type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct E2eChecker {
    kind: FrameKind,
    last: Option<u8>,
    max_delta: u8,
}

impl E2eChecker {
    /// A checker for frames of `kind`, accepting counter advances up to [`DEFAULT_MAX_DELTA`].
    pub const fn new(kind: FrameKind) -> Self {
        Self {
            kind,
            last: None,
            max_delta: DEFAULT_MAX_DELTA,
        }
    }
    /// A checker accepting counter advances `1..=max_delta` (`max_delta` ≥ 1; 0 is taken as 1).
    pub const fn with_max_delta(kind: FrameKind, max_delta: u8) -> Self {
        let max_delta = if max_delta == 0 { 1 } else { max_delta };
        Self {
            kind,
            last: None,
            max_delta,
        }
    }
    /// Forget the last counter: the next frame is accepted as the first one.
    pub fn reset(&mut self) {
        self.last = None;
    }
    /// The last counter seen on a frame with a good CRC.
    pub fn last_counter(&self) -> Option<u8> {
        self.last
    }
    /// Classify `frame` and update the state.
    pub fn check(&mut self, frame: &FrameView<'_>) -> E2eStatus {
        if frame.kind() != self.kind || !frame.crc_ok() {
            return E2eStatus::Corrupted;
        }
        let c = frame.counter();
        let status = match self.last {
            None => E2eStatus::Ok,
            Some(l) => match c.wrapping_sub(l) {
                0 => E2eStatus::Repeated,
                1 => E2eStatus::Ok,
                d if d <= self.max_delta => E2eStatus::Lost(d - 1),
                _ => E2eStatus::WrongSequence,
            },
        };
        if status != E2eStatus::Repeated {
            self.last = Some(c);
        }
        status
    }
}

/// Sender-side alive counter of one frame type.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TxCounter(u8);

impl TxCounter {
    /// A counter that starts at 0.
    pub const fn new() -> Self {
        Self(0)
    }
    /// The counter for the next frame; advances by one (wrapping).
    pub fn next_counter(&mut self) -> u8 {
        let c = self.0;
        self.0 = c.wrapping_add(1);
        c
    }
    /// The value the next call to [`TxCounter::next_counter`] returns.
    pub fn peek(&self) -> u8 {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Command, CommandKind, CycleStart, Message, RawFrame};

    fn cs(counter: u8) -> RawFrame {
        Message::CycleStart(CycleStart {
            cycle: 7,
            sim_time_us: 7000,
        })
        .encode(counter)
        .frame
    }

    fn check(c: &mut E2eChecker, f: &RawFrame) -> E2eStatus {
        c.check(&FrameView::new(f).unwrap())
    }

    #[test]
    fn classifies_every_case() {
        let mut c = E2eChecker::new(FrameKind::CycleStart);
        assert_eq!(
            check(&mut c, &cs(254)),
            E2eStatus::Ok,
            "first frame synchronises"
        );
        assert_eq!(check(&mut c, &cs(255)), E2eStatus::Ok);
        assert_eq!(check(&mut c, &cs(0)), E2eStatus::Ok, "wraps 255 → 0");
        assert_eq!(check(&mut c, &cs(0)), E2eStatus::Repeated);
        assert_eq!(check(&mut c, &cs(3)), E2eStatus::Lost(2));
        assert_eq!(check(&mut c, &cs(2)), E2eStatus::WrongSequence, "step back");
        assert_eq!(check(&mut c, &cs(3)), E2eStatus::Ok, "resynchronised on 2");
        assert_eq!(check(&mut c, &cs(3 + 16)), E2eStatus::Lost(15));
        assert_eq!(
            check(&mut c, &cs(19 + 17)),
            E2eStatus::WrongSequence,
            "jump beyond max delta"
        );
        let mut bad = cs(37).data().to_vec();
        bad[5] ^= 0x10;
        let bad = RawFrame::new(FrameKind::CycleStart.id(), &bad).unwrap();
        assert_eq!(check(&mut c, &bad), E2eStatus::Corrupted);
        assert_eq!(
            c.last_counter(),
            Some(36),
            "corrupted frame leaves the state alone"
        );
        assert_eq!(check(&mut c, &cs(37)), E2eStatus::Ok);
    }

    #[test]
    fn other_frame_type_is_corrupted() {
        let mut c = E2eChecker::new(FrameKind::CycleStart);
        let f = Message::Command(Command {
            command: CommandKind::Start,
        })
        .encode(0)
        .frame;
        assert_eq!(check(&mut c, &f), E2eStatus::Corrupted);
    }

    #[test]
    fn same_payload_under_other_id_fails_crc() {
        // JointState arm 1 and arm 2 share a layout; only the data ID tells them apart.
        let f1 = Message::JointState(crate::JointState {
            arm: crate::Arm::Arm1,
            q_rad: [0.1, 0.2],
            qd_rad_s: [0.0; 2],
            qm_rad: [0.1, 0.2],
            qmd_rad_s: [0.0; 2],
        })
        .encode(5)
        .frame;
        let moved = RawFrame::new(FrameKind::JointStateArm2.id(), f1.data()).unwrap();
        assert!(!FrameView::new(&moved).unwrap().crc_ok());
        assert!(FrameView::new(&f1).unwrap().crc_ok());
    }

    #[test]
    fn tx_counter_wraps() {
        let mut t = TxCounter::new();
        for i in 0..300u32 {
            assert_eq!(t.next_counter(), (i % 256) as u8);
        }
    }

    #[test]
    fn small_max_delta() {
        let mut c = E2eChecker::with_max_delta(FrameKind::CycleStart, 1);
        assert_eq!(check(&mut c, &cs(1)), E2eStatus::Ok);
        assert_eq!(check(&mut c, &cs(3)), E2eStatus::WrongSequence);
    }
}
