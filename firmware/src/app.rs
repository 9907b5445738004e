//! The main loop, shared by both boards: `ctrl_node::Node` (the same node the host SIL controller
//! runs) between a frame port and a time base, plus the driver-enable line and step profiling.
//!
//! Frames in → [`ctrl_node::Node::on_frame`]; a complete sensor set runs the control step inside
//! that call and queues `TorqueCmd` (and the frames due that cycle), which go out through the
//! board's [`CanPort`]. [`ctrl_node::Node::tick`] runs on every loop pass for the watchdog and the
//! timed heartbeat/status.

use can_protocol::{FrameKind, NodeState, RawFrame};
use ctrl_core::ControllerConfig;
use ctrl_node::{ClockMode, FrameBuf, Node, NodeClock, NodeConfig};
use embedded_hal::digital::OutputPin;

use crate::profile::{mark_step_begin, mark_step_end, StepStats};

/// Steps between two profiling reports (1 s at the 1 kHz control rate).
pub const REPORT_EVERY: u32 = 1000;
/// Frames one `on_frame`/`tick` call can emit (torque, telemetry, heartbeat, status, fault: 5);
/// 8 leaves margin, and the node counts any that do not fit.
const OUT_FRAMES: usize = 8;

/// The identifier of the cycle-start frame, from can-protocol's frame table.
pub fn cycle_start_id() -> u16 {
    FrameKind::CycleStart.id()
}

/// Where frames come from and go to: FDCAN1 on the STM32G474, UART0 on QEMU.
pub trait CanPort {
    /// The next received frame, if any (never blocks).
    fn recv(&mut self) -> Option<RawFrame>;
    /// Queues `frame` for transmission; `false` if it had to be dropped (transmit queue full).
    fn send(&mut self, frame: &RawFrame) -> bool;
}

/// Time and a free-running counter for profiling.
pub trait Timebase {
    /// What one counter tick is worth, in [`Timebase::UNIT`]s.
    const UNITS_PER_TICK: u32;
    /// The unit of the profiling figures ("cycles" on the STM32, "insn" under QEMU -icount).
    const UNIT: &'static str;
    /// Microseconds since boot (monotonic; call at least once per counter wrap).
    fn now_us(&mut self) -> u64;
    /// The raw free-running counter; differences are taken with `wrapping_sub`.
    fn ticks(&mut self) -> u32;
}

/// The board's I/O as the loop sees it.
pub struct Io<C, T, EN, LED> {
    /// Frame transport.
    pub can: C,
    /// Time base.
    pub time: T,
    /// Power-stage enable: high lets the motor drivers apply torque, low is the safe state.
    pub driver_enable: EN,
    /// Status LED: on while the node is `Running`.
    pub led: LED,
}

/// The loop's own state.
pub struct App {
    node: Node,
    clock: NodeClock,
    enabled: bool,
    stats: StepStats,
    steps_seen: u32,
    dropped_tx: u32,
}

impl App {
    /// The node with the default configuration (watchdog 5 cycles) and controller, on a clock
    /// in `mode` (the wall clock on a real bus, lockstep with a host that is not real time).
    pub fn new(mode: ClockMode) -> Self {
        Self {
            node: Node::with_controller(NodeConfig::default(), ControllerConfig::default()),
            clock: NodeClock::new(mode),
            enabled: false,
            stats: StepStats::default(),
            steps_seen: 0,
            dropped_tx: 0,
        }
    }

    /// The node (state, counters, last output).
    pub fn node(&self) -> &Node {
        &self.node
    }

    /// One pass: drain received frames, tick the node, follow its state with the driver enable.
    /// Returns `false` when no frame arrived (the board may then sleep until its next wake-up).
    pub fn poll<C, T, EN, LED>(&mut self, io: &mut Io<C, T, EN, LED>) -> bool
    where
        C: CanPort,
        T: Timebase,
        EN: OutputPin,
        LED: OutputPin,
    {
        let mut any = false;
        while let Some(frame) = io.can.recv() {
            any = true;
            let board_us = io.time.now_us();
            self.clock.on_frame(&frame, board_us);
            let mut out = FrameBuf::<OUT_FRAMES>::default();
            self.node.tick(self.clock.now_us(board_us), &mut out);
            let t0 = mark_step_begin(&mut io.time);
            self.node.on_frame(&frame, &mut out);
            let dt = mark_step_end(&mut io.time, t0);
            let steps = self.node.counters().control_steps;
            if steps != self.steps_seen {
                self.steps_seen = steps;
                self.stats
                    .add(dt.saturating_mul(T::UNITS_PER_TICK));
            }
            self.flush(io, &out);
        }
        let board_us = io.time.now_us();
        let mut out = FrameBuf::<OUT_FRAMES>::default();
        self.node.tick(self.clock.now_us(board_us), &mut out);
        self.flush(io, &out);
        self.report::<T>();
        any
    }

    fn flush<C, T, EN, LED>(&mut self, io: &mut Io<C, T, EN, LED>, out: &FrameBuf<OUT_FRAMES>)
    where
        C: CanPort,
        EN: OutputPin,
        LED: OutputPin,
    {
        // Follow the node's state before sending its frames: torque off is applied first.
        let run = self.node.state() == NodeState::Running;
        if run != self.enabled {
            self.enabled = run;
            if run {
                let _ = io.driver_enable.set_high();
                let _ = io.led.set_high();
            } else {
                let _ = io.driver_enable.set_low();
                let _ = io.led.set_low();
            }
            info!(
                "node state {}: driver {}",
                self.node.state().code(),
                if run { "on" } else { "off" }
            );
        }
        for f in out.frames() {
            if !io.can.send(f) {
                self.dropped_tx = self.dropped_tx.wrapping_add(1);
            }
        }
        self.dropped_tx = self.dropped_tx.wrapping_add(out.dropped);
    }

    fn report<T: Timebase>(&mut self) {
        if self.stats.count >= REPORT_EVERY {
            let s = self.stats.take();
            let c = self.node.counters();
            info!(
                "step n={} mean={} max={} {} steps={} rejected={} dropped_tx={}",
                s.count,
                s.mean(),
                s.max,
                T::UNIT,
                c.control_steps,
                c.rejected_total(),
                self.dropped_tx
            );
        }
    }
}
