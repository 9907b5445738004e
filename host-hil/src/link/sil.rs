//! The controller node on the host (software in the loop): `ctrl_node::Node` — the same code the
//! firmware runs — driven by a [`Bus`] and a host clock. Used in a thread for the default
//! in-process session and as the `hil controller --iface IFACE` process.

use crate::bus::{Bus, BusError};
use can_protocol::RawFrame;
use ctrl_core::ControllerConfig;
use ctrl_node::clock::cycle_time_us;
use ctrl_node::{ClockMode, Counters, Node, NodeClock, NodeConfig};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// When the runner stops.
#[derive(Clone, Debug, Default)]
pub struct StopWhen {
    /// Set by the owner to stop the runner.
    pub flag: Arc<AtomicBool>,
    /// Stop after this long without any received frame (`None`: never).
    pub idle: Option<Duration>,
}

/// What the runner saw.
#[derive(Clone, Copy, Debug, Default)]
pub struct NodeReport {
    /// The node's counters at the end.
    pub counters: Counters,
    /// Frames received from the bus.
    pub frames_in: u64,
    /// Frames sent to the bus.
    pub frames_out: u64,
}

/// Run a node on `bus` until `stop` says so or the bus goes away; its clock runs in `mode`
/// on this host's monotonic clock.
pub fn run_node(
    bus: &mut dyn Bus,
    controller: ControllerConfig,
    cfg: NodeConfig,
    mode: ClockMode,
    stop: &StopWhen,
) -> Result<NodeReport, BusError> {
    let wall = mode == ClockMode::Wall;
    let mut node = Node::with_controller(cfg, controller);
    let mut clock = NodeClock::new(mode);
    let t0 = Instant::now();
    let local_us = || t0.elapsed().as_micros() as u64;
    let mut last_rx = Instant::now();
    let mut report = NodeReport::default();
    let mut out: Vec<RawFrame> = Vec::with_capacity(8);
    loop {
        if stop.flag.load(Ordering::Relaxed) {
            break;
        }
        let rx = match bus.recv_timeout(Duration::from_millis(1)) {
            Ok(f) => f,
            Err(BusError::Disconnected) => break,
            Err(e) => return Err(e),
        };
        match rx {
            Some(f) => {
                report.frames_in += 1;
                last_rx = Instant::now();
                let now = local_us();
                clock.on_frame(&f, now);
                if wall {
                    // On the wall clock a frame found here arrived at the latest now, maybe
                    // long before: if this thread itself was held off the CPU, the sensor sets
                    // queued meanwhile are taken before the watchdog looks at the time, so
                    // that it times the plant's silence, not this thread's.
                    node.on_frame(&f, &mut |fr| out.push(fr));
                    node.tick(clock.now_us(now), &mut |fr| out.push(fr));
                } else {
                    node.tick(clock.now_us(now), &mut |fr| out.push(fr));
                    node.on_frame(&f, &mut |fr| out.push(fr));
                }
            }
            None => {
                if stop.idle.is_some_and(|d| last_rx.elapsed() > d) {
                    break;
                }
                node.tick(clock.now_us(local_us()), &mut |fr| out.push(fr));
            }
        }
        for fr in out.drain(..) {
            bus.send(&fr)?;
            report.frames_out += 1;
        }
    }
    report.counters = node.counters();
    Ok(report)
}

/// The node called inline on every frame the plant sends: the default in-process session.
/// Same node code and frames as every other transport, without a thread hand-off per frame
/// (which costs more than the control step itself); its clock is the simulation time carried
/// by `CycleStart`, so it suits lockstep timing only. Each time the plant finds no answer, one
/// cycle of time passes for the node: a plant that stopped sending is then seen by the node's
/// watchdog after exactly its configured number of cycles.
pub struct InlineNode {
    node: Node,
    out: std::collections::VecDeque<RawFrame>,
    sim_us: u64,
    waited_us: u64,
}

impl InlineNode {
    /// A node running `controller`.
    pub fn new(controller: ControllerConfig, cfg: NodeConfig) -> Self {
        Self {
            node: Node::with_controller(cfg, controller),
            out: Default::default(),
            sim_us: 0,
            waited_us: 0,
        }
    }

    /// The node's counters.
    pub fn counters(&self) -> Counters {
        self.node.counters()
    }
}

impl Bus for InlineNode {
    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        if let Some(t) = cycle_time_us(frame) {
            self.sim_us = self.sim_us.max(t);
            self.waited_us = 0;
        }
        let out = &mut self.out;
        self.node
            .tick(self.sim_us + self.waited_us, &mut |f| out.push_back(f));
        self.node.on_frame(frame, &mut |f| out.push_back(f));
        Ok(())
    }

    fn answers_inline(&self) -> bool {
        true
    }

    fn recv_timeout(&mut self, _timeout: Duration) -> Result<Option<RawFrame>, BusError> {
        // The node answered synchronously: whatever it sent is here now. If nothing is, the
        // plant gives up on this cycle: one cycle passes for the node.
        if self.out.is_empty() {
            self.waited_us = self
                .waited_us
                .saturating_add(u64::from(can_protocol::CYCLE_US));
            let out = &mut self.out;
            self.node
                .tick(self.sim_us + self.waited_us, &mut |f| out.push_back(f));
        }
        Ok(self.out.pop_front())
    }
}
