//! What the main loop ([`crate::app::App`]) needs from a board: a frame port and a time base.
//! Both boards implement these (`board::stm32g474`: FDCAN1 and the DWT cycle counter;
//! `board::qemu`: UART0 and CMSDK TIMER0), and the host tests of `App::poll` implement them
//! with mocks. This module depends on nothing else in the crate, so the loop (`app`) and the
//! step profiling (`profile`) both depend on it and not on each other.

use can_protocol::RawFrame;

/// Where frames come from and go to: FDCAN1 on the STM32G474, UART0 on QEMU.
///
/// # MUST
/// - [`CanPort::recv`] and [`CanPort::send`] never block: the loop calls them from its one
///   thread and must keep ticking the node's watchdog.
/// - Frames are sent in the order of the `send` calls (the loop sends `TorqueCmd` first).
/// - `recv` returns every received frame once, in arrival order, and `None` when none is
///   waiting.
pub trait CanPort {
    /// The next received frame, if any (never blocks).
    fn recv(&mut self) -> Option<RawFrame>;
    /// Queues `frame` for transmission; `false` if it had to be dropped (transmit queue full).
    fn send(&mut self, frame: &RawFrame) -> bool;
}

/// Time and a free-running counter for profiling.
///
/// # MUST
/// - [`Timebase::now_us`] is monotonic (never goes back) across the counter's wraps, provided
///   it is called at least once per wrap; the loop calls it on every pass.
/// - [`Timebase::ticks`] is free-running and wraps at `u32::MAX`; callers take differences
///   with `wrapping_sub`.
/// - [`Timebase::units_per_tick`] does not change for the life of the time base (the step
///   statistics multiply by it).
pub trait Timebase {
    /// What one counter tick is worth, in [`Timebase::UNIT`]s (under QEMU it depends on the
    /// `-icount` shift, so it is not a constant).
    fn units_per_tick(&self) -> u32;
    /// The unit of the profiling figures ("cycles" on the STM32, "insn" under QEMU -icount).
    const UNIT: &'static str;
    /// Microseconds since boot (monotonic; call at least once per counter wrap).
    fn now_us(&mut self) -> u64;
    /// The raw free-running counter; differences are taken with `wrapping_sub`.
    fn ticks(&mut self) -> u32;
}
