//! Where the node's output frames go.

use can_protocol::RawFrame;

/// A transmit queue: the firmware's FDCAN TX FIFO, a SocketCAN socket, an in-process bus or a
/// test vector. `send` must not block; a sink that cannot take the frame drops it (and should
/// count that itself).
pub trait FrameSink {
    /// Queue `frame` for transmission.
    fn send(&mut self, frame: RawFrame);
}

impl<F: FnMut(RawFrame)> FrameSink for F {
    fn send(&mut self, frame: RawFrame) {
        self(frame)
    }
}

/// A fixed-capacity sink (no alloc) that keeps the frames of one call; extra frames are
/// counted in `dropped`.
#[derive(Clone, Debug, Default)]
pub struct FrameBuf<const N: usize> {
    /// The frames, in send order.
    pub frames: heapless::Vec<RawFrame, N>,
    /// Frames that did not fit.
    pub dropped: u32,
}

impl<const N: usize> FrameSink for FrameBuf<N> {
    fn send(&mut self, frame: RawFrame) {
        if self.frames.push(frame).is_err() {
            self.dropped += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closure_and_buffer_sinks() {
        let f = RawFrame::new(0x100, &[1, 2]).unwrap();
        let mut got = 0;
        let mut s = |_: RawFrame| got += 1;
        s.send(f);
        s.send(f);
        assert_eq!(got, 2);
        let mut b = FrameBuf::<1>::default();
        b.send(f);
        b.send(f);
        assert_eq!((b.frames.len(), b.dropped), (1, 1));
    }
}
