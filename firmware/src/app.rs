//! The main loop, shared by both boards: `ctrl_node::Node` (the same node the host SIL controller
//! runs) between a frame port and a time base, plus the driver-enable line and step profiling.
//!
//! Frames in → [`ctrl_node::Node::receive`]; a complete sensor set runs the control step inside
//! that call and queues `TorqueCmd`, which goes out through the board's [`CanPort`] at once; then
//! [`ctrl_node::Node::send_deferred`] builds the other frames due that cycle (Telemetry,
//! Heartbeat, Status). [`ctrl_node::Node::tick`] runs on every loop pass for the watchdog and the
//! timed heartbeat/status. Two figures are logged every 1000 steps: `step` (the control step,
//! sensor frame in → `TorqueCmd` queued) and `cycle` (all node calls of one cycle).

use can_protocol::{FaultCode, FrameKind, NodeState, RawFrame, StandardId, StepCost};
use ctrl_core::ControllerConfig;
use ctrl_node::{ClockMode, FrameBuf, Node, NodeClock, NodeConfig};
use embedded_hal::digital::OutputPin;

/// The board interface, re-exported where the boards and binaries have always found it.
pub use crate::port::{CanPort, Timebase};
use crate::profile::{mark_step_begin, mark_step_end, StepStats, UNITS_PER_US};

/// Steps between two profiling reports (1 s at the 1 kHz control rate).
pub const REPORT_EVERY: u32 = 1000;
/// Frames one `on_frame`/`tick` call can emit (torque, telemetry, heartbeat, status, fault: 5);
/// 8 leaves margin, and the node counts any that do not fit.
const OUT_FRAMES: usize = 8;

/// The identifier of the cycle-start frame, from can-protocol's frame table.
pub fn cycle_start_id() -> StandardId {
    FrameKind::CycleStart.id()
}

/// [`Node::receive`]: the node's handling of one received frame, and when the frame completes a
/// sensor set the measured control step (decode, the control law, `TorqueCmd` encoded). Out of
/// line, so that it and everything inlined into it is one function apart from the loop's
/// start-up, logging and board code: on the STM32 image the linker script puts it, and the
/// out-of-line functions it calls, into CCM SRAM by name (section `.ccmram`,
/// memory/stm32g474.x; copied by `board::stm32g474::init_ccmram` before `main` uses it). The
/// QEMU image runs it from its code memory.
#[inline(never)]
fn node_receive(node: &mut Node, frame: &RawFrame, out: &mut FrameBuf<OUT_FRAMES>) -> bool {
    node.receive(frame, out)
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
    /// The node's output frames, reused by every call (cleared, never zeroed again).
    out: FrameBuf<OUT_FRAMES>,
    /// The control step: [`Node::receive`] of the frame that ran the law, until `TorqueCmd`
    /// is queued.
    stats: StepStats,
    /// All node work of one cycle: every `tick`, `receive` and `send_deferred` since the
    /// previous cycle's sensor set, up to and including this set's deferred frames.
    cycle_stats: StepStats,
    /// Node ticks of the cycle so far.
    cycle_ticks: u32,
    steps_seen: u32,
    dropped_tx: u32,
    /// Node time of the last `tick`, if no other node call came after it.
    ticked_at: Option<u64>,
}

impl App {
    /// The node with the default configuration (watchdog 5 cycles) and controller, on a clock
    /// in `mode` (the wall clock on a real bus, lockstep with a host that is not real time).
    pub fn new(mode: ClockMode) -> Self {
        Self {
            node: Node::with_controller(NodeConfig::default(), ControllerConfig::default()),
            clock: NodeClock::new(mode),
            enabled: false,
            out: FrameBuf::new(),
            stats: StepStats::default(),
            cycle_stats: StepStats::default(),
            cycle_ticks: 0,
            steps_seen: 0,
            dropped_tx: 0,
            ticked_at: None,
        }
    }

    /// The node (state, counters, last output).
    pub fn node(&self) -> &Node {
        &self.node
    }

    /// One pass: drain received frames, tick the node, follow its state with the driver enable.
    /// Returns `false` when no frame arrived (the board may then sleep until its next wake-up).
    ///
    /// A frame that completes a sensor set is handled torque first: [`Node::receive`] (the
    /// measured control step), `TorqueCmd` onto the bus, then [`Node::send_deferred`] for the
    /// cycle's other frames, so the bus order is that of [`Node::on_frame`].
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
            let now_us = self.clock.now_us(board_us);
            self.out.clear();
            let c0 = io.time.ticks();
            self.node.tick(now_us, &mut self.out);
            let t0 = mark_step_begin(&mut io.time);
            let set_done = node_receive(&mut self.node, &frame, &mut self.out);
            let dt = mark_step_end(&mut io.time, t0);
            let mut node_ticks = t0.wrapping_sub(c0).wrapping_add(dt);
            let steps = self.node.control_steps();
            let stepped = steps != self.steps_seen;
            if stepped {
                self.steps_seen = steps;
                let units = dt.saturating_mul(io.time.units_per_tick());
                self.stats.add(units);
                // A step longer than the node's budget (by default the whole 1 ms cycle)
                // latches CycleOverrun; its Fault frame goes out with this flush.
                self.node.end_step(units / UNITS_PER_US, &mut self.out);
            }
            self.flush(io);
            if set_done {
                self.out.clear();
                let h0 = io.time.ticks();
                self.node.send_deferred(&mut self.out);
                node_ticks = node_ticks.wrapping_add(io.time.ticks().wrapping_sub(h0));
                self.flush(io);
            }
            self.cycle_ticks = self.cycle_ticks.wrapping_add(node_ticks);
            self.ticked_at = None;
            if set_done {
                if stepped {
                    self.cycle_stats
                        .add(self.cycle_ticks.saturating_mul(io.time.units_per_tick()));
                }
                self.cycle_ticks = 0;
            }
            if stepped {
                // Right after the window's last step, not after the loop: the loop can take
                // the next cycle's frames too (under QEMU lockstep the HIL sends them as soon
                // as TorqueCmd is out), which made windows of 1 001–1 003 steps, so that a
                // 20 s run's last window never filled and its steps went unreported.
                self.report::<T>();
            }
        }
        let board_us = io.time.now_us();
        let now_us = self.clock.now_us(board_us);
        // A tick at the time of the previous one, with no node call in between, does nothing
        // (`Node::tick` is idempotent at a fixed time), so the idle loop skips it. Under QEMU
        // in lockstep the node's time moves only with each CycleStart (and after the silence
        // grace), while the board wakes about a hundred times per cycle.
        if self.ticked_at != Some(now_us) {
            self.out.clear();
            let c0 = io.time.ticks();
            self.node.tick(now_us, &mut self.out);
            self.cycle_ticks = self
                .cycle_ticks
                .wrapping_add(io.time.ticks().wrapping_sub(c0));
            self.ticked_at = Some(now_us);
            self.flush(io);
        }
        any
    }

    /// A fault the board found (bus-off): [`Node::raise_fault`], then the driver enable follows
    /// the node (low) before its Fault frame is queued.
    pub fn raise_fault<C, T, EN, LED>(&mut self, code: FaultCode, io: &mut Io<C, T, EN, LED>)
    where
        C: CanPort,
        EN: OutputPin,
        LED: OutputPin,
    {
        self.out.clear();
        self.node.raise_fault(code, &mut self.out);
        self.flush(io);
    }

    /// Sends the frames in `self.out`.
    fn flush<C, T, EN, LED>(&mut self, io: &mut Io<C, T, EN, LED>)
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
        for f in self.out.frames() {
            if !io.can.send(f) {
                self.dropped_tx = self.dropped_tx.wrapping_add(1);
            }
        }
        self.dropped_tx = self.dropped_tx.wrapping_add(self.out.dropped);
    }

    fn report<T: Timebase>(&mut self) {
        if self.stats.count >= REPORT_EVERY {
            let s = self.stats.take();
            let cy = self.cycle_stats.take();
            // The same window in Status (`step_*` signals), for a host that sees only the bus.
            let sat = |v: u32| v.min(u32::from(u16::MAX)) as u16;
            self.node.set_step_cost(Some(StepCost {
                mean_cycles: sat(s.mean()),
                max_cycles: sat(s.max),
                over_budget: sat(s.over_budget),
            }));
            let c = self.node.counters();
            info!(
                "step n={} mean={} max={} {} over={} steps={} rejected={} dropped_tx={}",
                s.count,
                s.mean(),
                s.max,
                T::UNIT,
                s.over_budget,
                c.control_steps,
                c.rejected_total(),
                self.dropped_tx
            );
            info!(
                "cycle n={} mean={} max={} {} steps={}",
                cy.count,
                cy.mean(),
                cy.max,
                T::UNIT,
                c.control_steps
            );
        }
    }
}

/// `App::poll` on the host, with a mock port, time base and pins: the call order of the loop
/// (torque first, then the cycle's deferred frames), the driver enable following the node's
/// state, and the watchdog's safe state.
#[cfg(test)]
mod tests {
    use super::*;
    use can_protocol::{
        encode_sensor_set, Arm, Command, CommandKind, Forces, JointState, Message, RawFrame,
        TxCounter,
    };
    use core::convert::Infallible;
    use std::collections::VecDeque;
    use std::vec::Vec;

    #[derive(Default)]
    struct Port {
        rx: VecDeque<RawFrame>,
        tx: Vec<RawFrame>,
    }
    impl CanPort for Port {
        fn recv(&mut self) -> Option<RawFrame> {
            self.rx.pop_front()
        }
        fn send(&mut self, frame: &RawFrame) -> bool {
            self.tx.push(*frame);
            true
        }
    }

    /// Time set by the test; the counter advances by one per read, each tick worth
    /// `units_per_tick` units (1 when left 0).
    #[derive(Default)]
    struct Clock {
        us: u64,
        ticks: u32,
        units_per_tick: u32,
    }
    impl Timebase for Clock {
        const UNIT: &'static str = "ticks";
        fn units_per_tick(&self) -> u32 {
            self.units_per_tick.max(1)
        }
        fn now_us(&mut self) -> u64 {
            self.us
        }
        fn ticks(&mut self) -> u32 {
            self.ticks = self.ticks.wrapping_add(1);
            self.ticks
        }
    }

    #[derive(Default)]
    struct Pin {
        high: bool,
    }
    impl embedded_hal::digital::ErrorType for Pin {
        type Error = Infallible;
    }
    impl OutputPin for Pin {
        fn set_low(&mut self) -> Result<(), Infallible> {
            self.high = false;
            Ok(())
        }
        fn set_high(&mut self) -> Result<(), Infallible> {
            self.high = true;
            Ok(())
        }
    }

    type TestIo = Io<Port, Clock, Pin, Pin>;

    fn io() -> TestIo {
        Io {
            can: Port::default(),
            time: Clock {
                us: 5_000_000,
                ..Clock::default()
            },
            driver_enable: Pin::default(),
            led: Pin::default(),
        }
    }

    fn sensor_set(k: u32) -> [RawFrame; 4] {
        let j = |arm| JointState {
            arm,
            q_rad: [0.3, -0.3],
            qd_rad_s: [0.0; 2],
            qm_rad: [0.31, -0.31],
            qmd_rad_s: [0.0; 2],
        };
        let forces = Forces {
            fe_n: [10.0, 0.0, -10.0, 0.0],
            lambda_n: 10.0,
        };
        encode_sensor_set(k, k * 1000, &[j(Arm::Arm1), j(Arm::Arm2)], &forces).map(|e| e.frame)
    }

    /// One 1 ms cycle of the HIL: the sensor set of cycle `k` arrives, then one poll.
    fn cycle(app: &mut App, io: &mut TestIo, k: u32) -> Vec<FrameKind> {
        io.can.tx.clear();
        io.can.rx.extend(sensor_set(k));
        assert!(app.poll(io), "frames arrived");
        io.time.us += 1000;
        io.can
            .tx
            .iter()
            .map(|f| FrameKind::from_id(f.id()).expect("protocol frame"))
            .collect()
    }

    fn start(app: &mut App, io: &mut TestIo, counter: &mut TxCounter) {
        let f = Message::Command(Command {
            command: CommandKind::Start,
        })
        .encode(counter.next_counter())
        .frame;
        io.can.rx.push_back(f);
        app.poll(io);
    }

    #[test]
    fn a_poll_without_frames_returns_false_and_keeps_the_driver_off() {
        let (mut app, mut io) = (App::new(ClockMode::Wall), io());
        assert!(!app.poll(&mut io));
        assert!(!io.driver_enable.high && !io.led.high);
        assert_eq!(app.node().state(), NodeState::Init);
    }

    #[test]
    fn running_the_torque_command_goes_out_first_and_the_driver_is_on() {
        let (mut app, mut io, mut ctr) = (App::new(ClockMode::Wall), io(), TxCounter::new());
        cycle(&mut app, &mut io, 1000);
        assert_eq!(app.node().state(), NodeState::Ready);
        assert!(!io.driver_enable.high, "no torque before Start");
        start(&mut app, &mut io, &mut ctr);
        assert_eq!(app.node().state(), NodeState::Running);
        assert!(io.driver_enable.high && io.led.high);
        // Cycle 1002 is even: Telemetry is due after the torque command.
        let sent = cycle(&mut app, &mut io, 1001);
        let sent2 = cycle(&mut app, &mut io, 1002);
        for s in [&sent, &sent2] {
            assert_eq!(s.first(), Some(&FrameKind::TorqueCmd), "{s:?}");
        }
        assert!(sent2.contains(&FrameKind::Telemetry), "{sent2:?}");
        assert_eq!(app.node().control_steps(), 2);
    }

    #[test]
    fn a_step_longer_than_its_budget_latches_cycle_overrun() {
        let (mut app, mut io, mut ctr) = (App::new(ClockMode::Wall), io(), TxCounter::new());
        cycle(&mut app, &mut io, 1000);
        start(&mut app, &mut io, &mut ctr);
        cycle(&mut app, &mut io, 1001);
        assert_eq!(app.node().state(), NodeState::Running);
        // One counter tick now worth 200 000 units: a step (≥ 1 tick) is ≥ 1 176 µs at
        // 170 units per µs, past the default budget of one 1 ms cycle.
        io.time.units_per_tick = 200_000;
        io.can.tx.clear();
        cycle(&mut app, &mut io, 1002);
        assert_eq!(app.node().state(), NodeState::Fault);
        assert_eq!(app.node().fault(), can_protocol::FaultCode::CycleOverrun);
        assert!(!io.driver_enable.high);
        assert!(io
            .can
            .tx
            .iter()
            .any(|f| FrameKind::from_id(f.id()) == Some(FrameKind::Fault)));
    }

    #[test]
    fn sensor_silence_trips_the_watchdog_and_turns_the_driver_off() {
        let (mut app, mut io, mut ctr) = (App::new(ClockMode::Wall), io(), TxCounter::new());
        cycle(&mut app, &mut io, 1000);
        start(&mut app, &mut io, &mut ctr);
        cycle(&mut app, &mut io, 1001);
        assert!(io.driver_enable.high);
        io.can.tx.clear();
        for _ in 0..20 {
            io.time.us += 1000;
            assert!(!app.poll(&mut io));
        }
        assert_eq!(app.node().state(), NodeState::Fault);
        assert!(!io.driver_enable.high && !io.led.high);
        assert!(io
            .can
            .tx
            .iter()
            .any(|f| FrameKind::from_id(f.id()) == Some(FrameKind::Fault)));
    }
}
