//! Where the node's output frames go.

use can_protocol::{EncodeReport, Message, RawFrame};

/// A transmit queue: the firmware's FDCAN TX FIFO, a SocketCAN socket, an in-process bus or a
/// test vector. `send` must not block; a sink that cannot take the frame drops it (and should
/// count that itself).
pub trait FrameSink {
    /// Queue (a copy of) `frame` for transmission.
    fn send(&mut self, frame: &RawFrame);

    /// Encode `msg` with alive counter `counter` and queue the frame; returns what encoding had
    /// to change. The node sends every frame this way. The default encodes on the stack and
    /// calls [`FrameSink::send`]; a sink that owns frame slots ([`FrameBuf`]) encodes straight
    /// into its next slot instead (no copy of the frame).
    fn send_message(&mut self, msg: &Message, counter: u8) -> EncodeReport {
        let e = msg.encode(counter);
        self.send(&e.frame);
        e.report
    }
}

impl<F: FnMut(RawFrame)> FrameSink for F {
    fn send(&mut self, frame: &RawFrame) {
        self(*frame)
    }
}

/// A fixed-capacity sink (no alloc) that keeps the frames of one call, or of several until
/// [`FrameBuf::clear`]; extra frames are counted in `dropped`. Frames are encoded in place, so
/// a buffer that lives as long as the loop is never zeroed again after [`FrameBuf::new`].
#[derive(Clone, Debug)]
pub struct FrameBuf<const N: usize> {
    slots: [RawFrame; N],
    len: usize,
    /// Frames that did not fit (since the last [`FrameBuf::clear`]).
    pub dropped: u32,
}

impl<const N: usize> FrameBuf<N> {
    /// Empty.
    pub const fn new() -> Self {
        Self {
            slots: [RawFrame::EMPTY; N],
            len: 0,
            dropped: 0,
        }
    }
    /// The frames, in send order.
    pub fn frames(&self) -> &[RawFrame] {
        &self.slots[..self.len]
    }
    /// Forget the frames and the drop count (the slots keep their bytes until reused).
    pub fn clear(&mut self) {
        self.len = 0;
        self.dropped = 0;
    }
}

impl<const N: usize> Default for FrameBuf<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> FrameSink for FrameBuf<N> {
    fn send(&mut self, frame: &RawFrame) {
        match self.slots.get_mut(self.len) {
            Some(slot) => {
                *slot = *frame;
                self.len += 1;
            }
            None => self.dropped += 1,
        }
    }

    fn send_message(&mut self, msg: &Message, counter: u8) -> EncodeReport {
        match self.slots.get_mut(self.len) {
            Some(slot) => {
                let report = msg.encode_into(counter, slot);
                self.len += 1;
                report
            }
            None => {
                // The report still matters (the node flags saturated torque).
                self.dropped += 1;
                msg.encode(counter).report
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use can_protocol::{Command, CommandKind, StandardId, TorqueCmd};

    #[test]
    fn closure_and_buffer_sinks() {
        let f = RawFrame::new(StandardId::new(0x100).unwrap(), &[1, 2]).unwrap();
        let mut got = 0;
        let mut s = |_: RawFrame| got += 1;
        s.send(&f);
        s.send(&f);
        assert_eq!(got, 2);
        let mut b = FrameBuf::<1>::default();
        b.send(&f);
        b.send(&f);
        assert_eq!((b.frames(), b.dropped), (&[f][..], 1));
        b.clear();
        assert_eq!((b.frames().len(), b.dropped), (0, 0));
    }

    #[test]
    fn buffer_encodes_in_place_like_encode() {
        let big = Message::TorqueCmd(TorqueCmd {
            cycle: 3,
            u_nm: [1e9, 0.5, -0.5, 0.0],
        });
        let small = Message::Command(Command {
            command: CommandKind::Stop,
        });
        let mut b = FrameBuf::<2>::new();
        // Slots that held longer frames before.
        b.send(&RawFrame::new(StandardId::new(0x7FF).unwrap(), &[0xFF; 64]).unwrap());
        b.send(&RawFrame::new(StandardId::new(0x7FF).unwrap(), &[0xFF; 64]).unwrap());
        b.clear();
        let mut v = std::vec::Vec::new();
        let mut c = |f: RawFrame| v.push(f);
        for (m, k) in [(&big, 1), (&small, 2), (&big, 3)] {
            assert_eq!(b.send_message(m, k), c.send_message(m, k));
        }
        assert!(
            !b.send_message(&big, 4).is_clean(),
            "report of a dropped frame"
        );
        assert_eq!(b.dropped, 2);
        assert_eq!(b.frames(), &v[..2]);
    }
}
