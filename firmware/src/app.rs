//! The main loop, shared by both boards: frames in, control step on the cycle-start frame, frames out.
//!
//! Until `ctrl-node` lands this is a thin local loop around `ctrl_core::Controller` and
//! `can_protocol::RawFrame` with placeholder identifiers ([`CYCLE_START_ID`], [`TORQUE_ID`]); the
//! node replaces the decode/encode, state machine and watchdog here, not the board interface.

use can_protocol::RawFrame;
use ctrl_core::{Controller, ControllerConfig, Measurement};
use embedded_hal::digital::OutputPin;

use crate::profile::StepStats;

/// Placeholder id of the cycle-start frame (replaced by can-protocol's definition).
pub const CYCLE_START_ID: u16 = 0x010;
/// Placeholder id of the motor-torque frame: 4 × f32 little-endian, N·m.
pub const TORQUE_ID: u16 = 0x100;
/// Steps between two profiling reports (1 s at the 1 kHz control rate).
pub const REPORT_EVERY: u32 = 1000;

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
    /// Status LED: on while the loop runs the controller.
    pub led: LED,
}

/// The loop's own state.
pub struct App {
    ctrl: Controller,
    meas: Measurement,
    running: bool,
    silence_us: u64,
    last_cycle_us: u64,
    stats: StepStats,
    dropped_tx: u32,
}

impl App {
    /// Controller in its initial state, driver disabled; `silence_us` without a cycle-start frame
    /// puts the driver in the safe state (a board constant: real time on the STM32, not on QEMU).
    pub fn new(silence_us: u64) -> Self {
        Self {
            ctrl: Controller::new(ControllerConfig::default()),
            meas: Measurement::default(),
            running: false,
            silence_us,
            last_cycle_us: 0,
            stats: StepStats::default(),
            dropped_tx: 0,
        }
    }

    /// One pass: drain received frames, run the watchdog. Call it in a loop; `false` when no frame
    /// arrived (the board may then sleep until its next wake-up source).
    pub fn poll<C, T, EN, LED>(&mut self, io: &mut Io<C, T, EN, LED>) -> bool
    where
        C: CanPort,
        T: Timebase,
        EN: OutputPin,
        LED: OutputPin,
    {
        let now = io.time.now_us();
        let mut any = false;
        while let Some(frame) = io.can.recv() {
            any = true;
            if frame.id() == CYCLE_START_ID {
                self.cycle(io, now);
            }
        }
        if self.running && now.wrapping_sub(self.last_cycle_us) > self.silence_us {
            self.running = false;
            // Safe state first, then report.
            let _ = io.driver_enable.set_low();
            let _ = io.led.set_low();
            info!(
                "watchdog: no cycle-start for {} us, driver disabled",
                self.silence_us as u32
            );
        }
        any
    }

    fn cycle<C, T, EN, LED>(&mut self, io: &mut Io<C, T, EN, LED>, now: u64)
    where
        C: CanPort,
        T: Timebase,
        EN: OutputPin,
        LED: OutputPin,
    {
        let t0 = io.time.ticks();
        let out = self.ctrl.step(&self.meas);
        let t1 = io.time.ticks();
        self.stats
            .add(t1.wrapping_sub(t0).saturating_mul(T::UNITS_PER_TICK));

        let mut data = [0u8; 16];
        for (chunk, u) in data.chunks_exact_mut(4).zip(out.u_nm) {
            chunk.copy_from_slice(&u.to_le_bytes());
        }
        if let Ok(f) = RawFrame::new(TORQUE_ID, &data) {
            if !io.can.send(&f) {
                self.dropped_tx = self.dropped_tx.wrapping_add(1);
            }
        }
        if !self.running {
            self.running = true;
            let _ = io.driver_enable.set_high();
            let _ = io.led.set_high();
            info!("cycle-start received, driver enabled");
        }
        self.last_cycle_us = now;
        if self.stats.count >= REPORT_EVERY {
            let s = self.stats.take();
            info!(
                "step n={} mean={} max={} {} dropped_tx={}",
                s.count,
                s.mean(),
                s.max,
                T::UNIT,
                self.dropped_tx
            );
        }
    }
}
