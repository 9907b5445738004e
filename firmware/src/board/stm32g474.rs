//! STM32G474RE board support: clocks at 170 MHz, FDCAN1 at 1 Mbit/s / 5 Mbit/s with BRS, GPIO
//! for the status LED and the driver enable, DWT cycle counter as time base.
//!
//! Pins (NUCLEO-G474RE, UM2505; change here for another board):
//! - FDCAN1_RX = PA11, FDCAN1_TX = PA12, alternate function 9 (DS12288 table 13). The NUCLEO has
//!   no transceiver: wire a CAN FD transceiver (e.g. TCAN1042, MCP2562FD, ≥ 5 Mbit/s) to them.
//! - Status LED LD2 = PA5 (UM2505 §6.4), active high.
//! - Driver enable = PB12 (free on morpho CN10; our choice), active high. Give it an external
//!   pull-down at the driver so that reset, power-up and a hung MCU all mean "torque off".
//!
//! Clock tree (RM0440 §7): HSE 24 MHz (the NUCLEO's X3 crystal; CAN FD needs a crystal, HSI16's
//! ±1 % is outside the CAN FD oscillator tolerance) → PLLM /6 = 4 MHz → PLLN ×85 = 340 MHz VCO →
//! PLLR /2 = 170 MHz SYSCLK = HCLK = PCLK1 = PCLK2, PLLQ /4 = 85 MHz FDCAN kernel clock.
//! 170 MHz needs range 1 boost mode and 4 flash wait states (RM0440 table 9, §6.1.5).
#![allow(unsafe_code)]

use core::cell::RefCell;
use core::convert::Infallible;
use core::num::{NonZeroU16, NonZeroU8};

use can_protocol::{RawFrame, StandardId};
use cortex_m::peripheral::{DCB, DWT};
use critical_section::Mutex;
use ctrl_node::can_bus::{BusMonitor, BusReading, BusUpdate};
use embedded_hal::digital::{ErrorType, OutputPin, StatefulOutputPin};
use fdcan::config::{DataBitTiming, FrameTransmissionConfig, NominalBitTiming};
use fdcan::filter::{Action, Filter, FilterType, StandardFilter, StandardFilterSlot};
use fdcan::frame::{FrameFormat, TxFrameHeader};
use fdcan::id::StandardId as FdcanId;
use fdcan::interrupt::{Interrupt, InterruptLine, Interrupts};
use fdcan::{FdCan, Fifo0, Fifo1, NormalOperationMode, Rx, Tx};
use heapless::Deque;
use stm32g4::stm32g474 as pac;
use stm32g4::stm32g474::interrupt;

use crate::app::{CanPort, Timebase};

/// SYSCLK = HCLK after [`init_clocks`].
pub const SYSCLK_HZ: u32 = 170_000_000;
/// FDCAN kernel clock (PLLQ).
pub const FDCAN_CLK_HZ: u32 = 85_000_000;
/// HSE crystal of the NUCLEO-G474RE (UM2505 §6.7.1: X3, 24 MHz).
pub const HSE_HZ: u32 = 24_000_000;

/// Nominal phase: 85 MHz / 1 = 85 tq per bit → 1 Mbit/s; sample point (1 + 67) / 85 = 80 %
/// (CiA 601-3 recommends 75–80 % for 1 Mbit/s); SJW = TSEG2 for the widest resync range.
pub const NOMINAL: (u16, u8, u8, u8) = (1, 67, 17, 17);
/// Data phase: 85 MHz / 1 = 17 tq per bit → 5 Mbit/s; sample point (1 + 12) / 17 = 76.5 %
/// (CiA 601-3: 70–80 % at 5 Mbit/s); SJW 4 (≤ TSEG2).
pub const DATA: (u8, u8, u8, u8) = (1, 12, 4, 4);
/// Transmitter delay compensation offset, in minimum time quanta: DBRP × (1 + DTSEG1) = the data
/// sample point (RM0440 §44.3.3; needed above ~2 Mbit/s, where the transceiver loop delay exceeds
/// a fraction of the bit).
pub const TDC_OFFSET: u8 = 13;
/// Frames buffered between the FDCAN interrupt and the main loop. One 1 ms cycle brings about
/// 6–8 frames (`docs/protocol.md`, "Timing of one cycle"); 16 holds two cycles if the main loop is late once.
pub const RX_QUEUE: usize = 16;

/// GPIO port register offsets (RM0440 §9.4).
const GPIO_MODER: usize = 0x00;
const GPIO_OSPEEDR: usize = 0x08;
const GPIO_ODR: usize = 0x14;
const GPIO_BSRR: usize = 0x18;
const GPIO_AFRH: usize = 0x24;
const GPIOA: usize = 0x4800_0000;
const GPIOB: usize = 0x4800_0400;

/// Puts the power stage in the safe state: driver enable (PB12) low. Register-level, no locks, so
/// the panic and fault handlers can call it first, whatever state the program is in.
pub fn safe_state() {
    // SAFETY: BSRR is write-only and a write has no effect beyond resetting the pins whose bits
    // are set (bit 16 + 12 = PB12 reset); it is atomic, so racing a main-loop write is harmless.
    unsafe { core::ptr::write_volatile((GPIOB + GPIO_BSRR) as *mut u32, 1 << (16 + 12)) }
}

/// Copies the section `.ccmram` (the control step's code: memory/stm32g474.x, docs/firmware.md
/// "Code in CCM SRAM") from its load image in flash to CCM SRAM, where it runs. `main` calls it
/// first, before anything placed there can run. Word by word through volatile accesses, so that
/// the copy cannot become a `memcpy` call; DSB then ISB, so that instructions are fetched from
/// CCM SRAM only once the stores are complete. The one place the CCM code depends on (the
/// linker places the code, this makes it valid); the CCM SRAM clock is on after reset, in Sleep
/// too (RCC_AHB2SMENR.CCMSRAMSMEN = 1), and its write protection off (SYSCFG_SWPR = 0).
pub fn init_ccmram() {
    extern "C" {
        static mut __sccmram: u32;
        static mut __eccmram: u32;
        static __siccmram: u32;
    }
    // SAFETY: the symbols are defined by memory/stm32g474.x: [__sccmram, __eccmram) is the run
    // address range of .ccmram in CCM SRAM (8-aligned at both ends, so a whole number of
    // words) and nothing else is placed there; __siccmram is its load image in flash, as long
    // and in another region, so the ranges are disjoint. Nothing in the range has run or been
    // read yet (main calls this first; no interrupt is enabled before it), so overwriting it
    // races with nothing.
    unsafe {
        let mut dst = core::ptr::addr_of_mut!(__sccmram);
        let end = core::ptr::addr_of_mut!(__eccmram);
        let mut src = core::ptr::addr_of!(__siccmram);
        while dst < end {
            dst.write_volatile(src.read_volatile());
            dst = dst.add(1);
            src = src.add(1);
        }
    }
    cortex_m::asm::dsb();
    cortex_m::asm::isb();
}

/// A push-pull output pin on port `BASE`, pin `N`, implementing embedded-hal's `OutputPin`.
pub struct Pin<const BASE: usize, const N: u8>;

impl<const BASE: usize, const N: u8> Pin<BASE, N> {
    /// Configures the pin as a low-speed push-pull output, initially low.
    fn output() -> Self {
        let mut p = Self;
        let _ = p.set_low();
        // SAFETY: read-modify-write of this pin's MODER field only, during single-threaded
        // init (before interrupts are enabled); the port clock is on (init_gpio).
        unsafe {
            let moder = (BASE + GPIO_MODER) as *mut u32;
            let v = core::ptr::read_volatile(moder);
            core::ptr::write_volatile(moder, (v & !(0b11 << (2 * N))) | (0b01 << (2 * N)));
        }
        p
    }
}

impl<const BASE: usize, const N: u8> ErrorType for Pin<BASE, N> {
    type Error = Infallible;
}

impl<const BASE: usize, const N: u8> OutputPin for Pin<BASE, N> {
    fn set_low(&mut self) -> Result<(), Infallible> {
        // SAFETY: atomic write-only BSRR, resets only this pin.
        unsafe { core::ptr::write_volatile((BASE + GPIO_BSRR) as *mut u32, 1 << (16 + N)) };
        Ok(())
    }
    fn set_high(&mut self) -> Result<(), Infallible> {
        // SAFETY: atomic write-only BSRR, sets only this pin.
        unsafe { core::ptr::write_volatile((BASE + GPIO_BSRR) as *mut u32, 1 << N) };
        Ok(())
    }
}

impl<const BASE: usize, const N: u8> StatefulOutputPin for Pin<BASE, N> {
    fn is_set_high(&mut self) -> Result<bool, Infallible> {
        // SAFETY: ODR read has no side effects.
        let odr = unsafe { core::ptr::read_volatile((BASE + GPIO_ODR) as *const u32) };
        Ok(odr & (1 << N) != 0)
    }
    fn is_set_low(&mut self) -> Result<bool, Infallible> {
        self.is_set_high().map(|h| !h)
    }
}

/// Status LED LD2.
pub type Led = Pin<GPIOA, 5>;
/// Motor driver enable.
pub type DriverEnable = Pin<GPIOB, 12>;

/// Switches to 170 MHz from the 24 MHz HSE (RM0440 §6.1.5 boost-mode sequence).
pub fn init_clocks(rcc: &pac::RCC, pwr: &pac::PWR, flash: &pac::FLASH) {
    rcc.apb1enr1().modify(|_, w| w.pwren().set_bit());
    rcc.cr().modify(|_, w| w.hseon().set_bit());
    while rcc.cr().read().hserdy().bit_is_clear() {}
    // Range 1 boost mode (R1MODE = 0), with AHB at /2 during the switch.
    rcc.cfgr().modify(|_, w| w.hpre().div2());
    pwr.cr5().modify(|_, w| w.r1mode().clear_bit());
    flash.acr().modify(|_, w| {
        w.latency()
            .wait4()
            .prften()
            .set_bit()
            .icen()
            .set_bit()
            .dcen()
            .set_bit()
    });
    while !flash.acr().read().latency().is_wait4() {}
    rcc.pllcfgr().write(|w| {
        w.pllsrc().hse();
        w.pllm().div6();
        w.plln().div85();
        w.pllr().div2();
        w.pllren().set_bit();
        w.pllq().div4();
        w.pllqen().set_bit()
    });
    rcc.cr().modify(|_, w| w.pllon().set_bit());
    while rcc.cr().read().pllrdy().bit_is_clear() {}
    rcc.cfgr()
        .modify(|_, w| w.sw().pll().ppre1().div1().ppre2().div1());
    while !rcc.cfgr().read().sws().is_pll() {}
    // ≥ 1 µs at the intermediate 85 MHz HCLK before going to /1 (RM0440 §6.1.5).
    cortex_m::asm::delay(170);
    rcc.cfgr().modify(|_, w| w.hpre().div1());
    // FDCAN kernel clock = PLLQ.
    rcc.ccipr().modify(|_, w| w.fdcansel().pllq());
}

/// Port clocks, LED and driver-enable outputs (both low), FDCAN1 pins PA11/PA12 as AF9.
pub fn init_gpio(rcc: &pac::RCC) -> (DriverEnable, Led) {
    rcc.ahb2enr()
        .modify(|_, w| w.gpioaen().set_bit().gpioben().set_bit());
    let en = DriverEnable::output();
    let led = Led::output();
    // SAFETY: read-modify-write of the PA11/PA12 fields of MODER, OSPEEDR and AFRH during
    // single-threaded init; GPIOA's clock is on.
    unsafe {
        let afrh = (GPIOA + GPIO_AFRH) as *mut u32;
        let v = core::ptr::read_volatile(afrh) & !(0xFF << 12);
        core::ptr::write_volatile(afrh, v | (9 << 12) | (9 << 16));
        let ospeedr = (GPIOA + GPIO_OSPEEDR) as *mut u32;
        let v = core::ptr::read_volatile(ospeedr) & !(0b1111 << 22);
        core::ptr::write_volatile(ospeedr, v | (0b1010 << 22)); // high speed (5 Mbit/s edges)
        let moder = (GPIOA + GPIO_MODER) as *mut u32;
        let v = core::ptr::read_volatile(moder) & !(0b1111 << 22);
        core::ptr::write_volatile(moder, v | (0b1010 << 22)); // alternate function
    }
    (en, led)
}

/// The FDCAN1 instance for the `fdcan` crate.
pub struct Can1;

// SAFETY: `Can1` is created once, in `init_fdcan`, and owns FDCAN1; the address is FDCAN1's
// register block (RM0440 table 4; the PAC's `FDCAN1::PTR`).
unsafe impl fdcan::Instance for Can1 {
    const REGISTERS: *mut fdcan::RegisterBlock = pac::FDCAN1::PTR as *mut _;
}

// SAFETY: FDCAN1's message RAM starts at SRAMCAN base 0x4000_A400 (RM0440 §44.3.3, the PAC's
// `FDCAN` block); only FDCAN1 uses that 212-word slice and nothing else in this image touches it.
unsafe impl fdcan::message_ram::Instance for Can1 {
    const MSG_RAM: *mut fdcan::message_ram::RegisterBlock = pac::FDCAN::PTR as *mut _;
}

type RxParts = (
    Rx<Can1, NormalOperationMode, Fifo0>,
    Rx<Can1, NormalOperationMode, Fifo1>,
);

static RX_PARTS: Mutex<RefCell<Option<RxParts>>> = Mutex::new(RefCell::new(None));
static RX_QUEUE_: Mutex<RefCell<Deque<RawFrame, RX_QUEUE>>> =
    Mutex::new(RefCell::new(Deque::new()));
static RX_DROPPED: Mutex<RefCell<u32>> = Mutex::new(RefCell::new(0));

/// Brings FDCAN1 up in normal mode: FD with BRS, the timings above, TDC on; the cycle-start id
/// goes to FIFO 1 (so that data frames can never crowd the trigger out), everything else to
/// FIFO 0. RX runs in the FDCAN1_IT0 interrupt into a heapless queue.
pub fn init_fdcan(rcc: &pac::RCC, cycle_start_id: StandardId) -> FdCanPort {
    rcc.apb1enr1().modify(|_, w| w.fdcanen().set_bit());
    let mut can = FdCan::new(Can1).into_config_mode();
    let nz16 = |v: u16| NonZeroU16::new(v).unwrap_or(NonZeroU16::MIN);
    let nz8 = |v: u8| NonZeroU8::new(v).unwrap_or(NonZeroU8::MIN);
    can.set_nominal_bit_timing(NominalBitTiming {
        prescaler: nz16(NOMINAL.0),
        seg1: nz8(NOMINAL.1),
        seg2: nz8(NOMINAL.2),
        sync_jump_width: nz8(NOMINAL.3),
    });
    can.set_data_bit_timing(DataBitTiming {
        transceiver_delay_compensation: true,
        prescaler: nz8(DATA.0),
        seg1: nz8(DATA.1),
        seg2: nz8(DATA.2),
        sync_jump_width: nz8(DATA.3),
    });
    // The fdcan crate (0.2.1) does not write DBTP.TDC or TDCR; do it while CCE/INIT are set.
    // SAFETY: FDCAN1 is in configuration mode and owned by `can`; these two registers are not
    // touched by the crate after set_data_bit_timing.
    let regs = unsafe { &*pac::FDCAN1::PTR };
    regs.dbtp().modify(|_, w| w.tdc().set_bit());
    regs.tdcr()
        .write(|w| unsafe { w.tdco().bits(TDC_OFFSET).tdcf().bits(0) });
    can.set_frame_transmit(FrameTransmissionConfig::AllowFdCanAndBRS);
    can.set_automatic_retransmit(true);
    let id = fdcan_id(cycle_start_id);
    can.set_standard_filter(
        StandardFilterSlot::_0,
        Filter {
            filter: FilterType::DedicatedSingle(id),
            action: Action::StoreInFifo1,
        },
    );
    can.set_standard_filter(
        StandardFilterSlot::_1,
        StandardFilter::accept_all_into_fifo0(),
    );
    can.enable_interrupt_line(InterruptLine::_0, true);
    // The error-state changes too, so that a bus-off wakes the main loop from WFI even on a
    // silent bus; the loop reads the state itself (FdCanPort::poll_bus), the handler only
    // acknowledges them.
    can.enable_interrupts(
        Interrupts::RX_FIFO0_NEW_MSG
            | Interrupts::RX_FIFO1_NEW_MSG
            | Interrupts::BUS_OFF
            | Interrupts::ERR_PASSIVE
            | Interrupts::WARNING_STATUS,
    );
    let can = can.into_normal();
    let (_ctrl, tx, rx0, rx1) = can.split();
    critical_section::with(|cs| RX_PARTS.borrow_ref_mut(cs).replace((rx0, rx1)));
    // SAFETY: the handler only touches state behind critical-section mutexes set up above.
    unsafe { cortex_m::peripheral::NVIC::unmask(pac::Interrupt::FDCAN1_IT0) };
    FdCanPort {
        tx,
        bus: BusMonitor::new(),
    }
}

/// The fdcan crate's form of a protocol identifier. Both types hold `0..=0x7FF`, so the
/// fallback is never taken; it keeps the conversion free of a panic path.
fn fdcan_id(id: StandardId) -> FdcanId {
    FdcanId::new(id.as_raw()).unwrap_or(FdcanId::ZERO)
}

fn drain<F: fdcan::FifoNr>(
    rx: &mut Rx<Can1, NormalOperationMode, F>,
    q: &mut Deque<RawFrame, RX_QUEUE>,
    dropped: &mut u32,
) {
    let mut buf = [0u8; 64];
    while let Ok(r) = rx.receive(&mut buf) {
        let info = r.unwrap();
        let raw_id = match info.id {
            fdcan::id::Id::Standard(s) => s.as_raw(),
            // Extended ids are not part of the protocol; the filter does not pass them anyway.
            fdcan::id::Id::Extended(_) => continue,
        };
        // The identifier enters the protocol's type here; one it refused (none: fdcan's is
        // 11-bit too) is dropped and counted like a frame that does not fit.
        let Some(id) = StandardId::new(raw_id) else {
            *dropped = dropped.wrapping_add(1);
            continue;
        };
        let len = usize::from(info.len).min(buf.len());
        match RawFrame::new(id, &buf[..len]) {
            Ok(f) if q.push_back(f).is_ok() => {}
            _ => *dropped = dropped.wrapping_add(1),
        }
    }
}

#[interrupt]
fn FDCAN1_IT0() {
    critical_section::with(|cs| {
        let mut parts = RX_PARTS.borrow_ref_mut(cs);
        let mut q = RX_QUEUE_.borrow_ref_mut(cs);
        let mut dropped = RX_DROPPED.borrow_ref_mut(cs);
        if let Some((rx0, rx1)) = parts.as_mut() {
            // Cycle-start (FIFO 1) first, so that it is never behind data frames of its cycle.
            drain(rx1, &mut q, &mut dropped);
            drain(rx0, &mut q, &mut dropped);
        }
    });
    // SAFETY: IR is write-1-to-clear; only this handler clears these flags (the error-state
    // flags only wake the main loop, which reads the state from PSR, not from IR).
    let regs = unsafe { &*pac::FDCAN1::PTR };
    regs.ir().write(|w| unsafe {
        w.bits(
            (Interrupt::RxFifo0NewMsg as u32)
                | (Interrupt::RxFifo1NewMsg as u32)
                | (Interrupt::BusOff as u32)
                | (Interrupt::ErrPassive as u32)
                | (Interrupt::WarningStatus as u32),
        )
    });
}

/// FDCAN1 as the loop's frame port, with its error state.
pub struct FdCanPort {
    tx: Tx<Can1, NormalOperationMode>,
    /// Error state and counts (ctrl-node's hardware-independent bus state machine).
    bus: BusMonitor,
}

impl FdCanPort {
    /// Frames the RX interrupt had to drop (queue full), and frames not sent (TX FIFO full).
    pub fn dropped(&self) -> (u32, u32) {
        (
            critical_section::with(|cs| *RX_DROPPED.borrow_ref(cs)),
            self.bus.counts().tx_overflows,
        )
    }

    /// The error state machine (state and counts).
    pub fn bus(&self) -> &BusMonitor {
        &self.bus
    }

    /// Reads FDCAN1's error counters and state (ECR, PSR, CCCR.INIT), updates the bus state
    /// machine and, when it asks for it, starts the bus-off recovery by clearing CCCR.INIT
    /// (RM0440, FDCAN chapter: the FDCAN then waits for 129 occurrences of bus idle, 11 recessive bits
    /// each, before it takes part in bus traffic again). The caller raises the BusOff fault.
    /// Three register reads: call it from the main loop, not from the control step.
    pub fn poll_bus(&mut self) -> BusUpdate {
        // SAFETY: read-only accesses to ECR and PSR, and (below) one write of CCCR.INIT while
        // the FDCAN is in init mode after bus-off; nothing else in the image touches CCCR after
        // init_fdcan. Reading PSR resets its last-error codes, which nothing here uses.
        let regs = unsafe { &*pac::FDCAN1::PTR };
        let ecr = regs.ecr().read();
        let psr = regs.psr().read();
        let reading = BusReading {
            tec: u16::from(ecr.tec().bits()),
            rec: u16::from(ecr.rec().bits()),
            warning: psr.ew().bit_is_set(),
            passive: psr.ep().bit_is_set() || ecr.rp().bit_is_set(),
            bus_off: psr.bo().bit_is_set(),
            in_init: regs.cccr().read().init().bit_is_set(),
        };
        let u = self.bus.update(&reading);
        if u.start_recovery {
            regs.cccr().modify(|_, w| w.init().clear_bit());
        }
        u
    }
}

impl CanPort for FdCanPort {
    fn recv(&mut self) -> Option<RawFrame> {
        critical_section::with(|cs| RX_QUEUE_.borrow_ref_mut(cs).pop_front())
    }
    fn send(&mut self, frame: &RawFrame) -> bool {
        if self.tx.tx_queue_is_full() {
            self.bus.on_tx_overflow();
            return false;
        }
        let header = TxFrameHeader {
            len: frame.data().len() as u8,
            frame_format: FrameFormat::Fdcan,
            id: fdcan_id(frame.id()).into(),
            bit_rate_switching: true,
            marker: None,
        };
        self.tx.transmit(header, frame.data()).is_ok()
    }
}

/// Wake-ups per second of the SysTick tick: one per 1 ms control cycle, so that the watchdog
/// and the timed heartbeat/status run on a silent bus too (the loop otherwise sleeps in WFI
/// until a frame or an FDCAN error-state change arrives).
pub const WAKEUP_HZ: u32 = 1_000;

/// Starts SysTick as a [`WAKEUP_HZ`] wake-up (core clock, interrupt on; the bin's `SysTick`
/// handler is empty). An interrupt inside the timed control step adds its few cycles to that
/// step's DWT figure.
pub fn start_wakeup_tick(syst: &mut cortex_m::peripheral::SYST) {
    syst.set_clock_source(cortex_m::peripheral::syst::SystClkSource::Core);
    syst.set_reload(SYSCLK_HZ / WAKEUP_HZ - 1);
    syst.clear_current();
    syst.enable_interrupt();
    syst.enable_counter();
}

/// The DWT cycle counter (170 MHz), extended to 64 bits.
pub struct Cycles {
    last: u32,
    hi: u64,
}

impl Cycles {
    /// Enables the DWT cycle counter.
    pub fn new(dcb: &mut DCB, dwt: &mut DWT) -> Self {
        dcb.enable_trace();
        DWT::unlock();
        dwt.enable_cycle_counter();
        Self { last: 0, hi: 0 }
    }
}

impl Timebase for Cycles {
    const UNIT: &'static str = "cycles";
    fn units_per_tick(&self) -> u32 {
        1
    }
    fn now_us(&mut self) -> u64 {
        let t = DWT::cycle_count();
        if t < self.last {
            self.hi += 1 << 32;
        }
        self.last = t;
        (self.hi | u64::from(t)) / u64::from(SYSCLK_HZ / 1_000_000)
    }
    fn ticks(&mut self) -> u32 {
        DWT::cycle_count()
    }
}
