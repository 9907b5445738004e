//! The in-process bus: two endpoints joined by queues, for a plant and a controller node in the
//! same process (the default of `hil run`). Frames keep their order, as on a CAN bus whose
//! senders queue in FIFO mode.

use super::{Bus, BusError};
use can_protocol::RawFrame;
use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

struct Queue {
    frames: Mutex<(VecDeque<RawFrame>, bool)>,
    ready: Condvar,
}

/// Frames a direction of the bus holds without growing, allocated at the start so that a
/// reader that falls behind (a node thread off the CPU) does not make the sender allocate in
/// its real-time loop: 200 cycles of a stalled reader at the plant's five sensor frames a cycle.
const QUEUE_FRAMES: usize = 1024;

impl Default for Queue {
    fn default() -> Self {
        Self {
            frames: Mutex::new((VecDeque::with_capacity(QUEUE_FRAMES), false)),
            ready: Condvar::new(),
        }
    }
}

/// One end of an in-process bus.
pub struct InProcBus {
    rx: Arc<Queue>,
    tx: Arc<Queue>,
}

impl InProcBus {
    /// Two connected endpoints: what one sends, the other receives.
    pub fn pair() -> (InProcBus, InProcBus) {
        let a = Arc::new(Queue::default());
        let b = Arc::new(Queue::default());
        (
            InProcBus {
                rx: a.clone(),
                tx: b.clone(),
            },
            InProcBus { rx: b, tx: a },
        )
    }
}

impl Drop for InProcBus {
    fn drop(&mut self) {
        // Tell the peer that nobody will send to it any more.
        if let Ok(mut g) = self.rx.frames.lock() {
            g.1 = true;
        }
        if let Ok(mut g) = self.tx.frames.lock() {
            g.1 = true;
        }
        self.tx.ready.notify_all();
        self.rx.ready.notify_all();
    }
}

impl Bus for InProcBus {
    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        let mut g = self.tx.frames.lock().map_err(|_| BusError::Disconnected)?;
        if g.1 {
            return Err(BusError::Disconnected);
        }
        g.0.push_back(*frame);
        drop(g);
        self.tx.ready.notify_one();
        Ok(())
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<RawFrame>, BusError> {
        let deadline = Instant::now() + timeout;
        let mut g = self.rx.frames.lock().map_err(|_| BusError::Disconnected)?;
        loop {
            if let Some(f) = g.0.pop_front() {
                return Ok(Some(f));
            }
            if g.1 {
                return Err(BusError::Disconnected);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            g = self
                .rx
                .ready
                .wait_timeout(g, deadline - now)
                .map_err(|_| BusError::Disconnected)?
                .0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_cross_in_order_and_time_out_when_idle() {
        let (mut a, mut b) = InProcBus::pair();
        for i in 0..3u8 {
            a.send(
                &RawFrame::new(
                    can_protocol::StandardId::new(0x100 + i as u16).unwrap(),
                    &[i],
                )
                .unwrap(),
            )
            .unwrap();
        }
        for i in 0..3u8 {
            assert_eq!(
                b.recv_timeout(Duration::from_millis(10))
                    .unwrap()
                    .unwrap()
                    .data(),
                &[i]
            );
        }
        assert_eq!(b.recv_timeout(Duration::from_millis(5)).unwrap(), None);
        // Room for a reader that falls behind, made at the start.
        assert!(a.tx.frames.lock().unwrap().0.capacity() >= QUEUE_FRAMES);
        drop(a);
        assert!(matches!(
            b.recv_timeout(Duration::from_millis(5)),
            Err(BusError::Disconnected)
        ));
    }
}
