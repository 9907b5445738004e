//! The QEMU mps2-an386 image: the controller node with its CAN frames on UART0.
//!
//! Run with `hil qemu-cmd` (the command line `hil` uses, host-hil/src/bus/qemu.rs; docs/firmware.md).
//! With `-append bench` it runs the trig and step benchmarks instead and exits. With
//! `-append icount_shift=N` (what `hil` passes with its `-icount shift=N`) the profiling figures
//! are converted at 40/2^N instructions per timer tick instead of 40.
#![no_std]
#![no_main]
#![deny(unsafe_code)]

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, heprintln};
use ctrl_node::ClockMode;
use firmware::app::{App, Io, Timebase};
use firmware::board::qemu::{self, Timer0, UartCan, VirtualPin};

/// The HIL drives QEMU in lockstep, slower than real time (see docs/firmware.md), so the node
/// keeps simulation time from the cycle-start frames; 500 ms of silence (the host SIL node's
/// lockstep grace, host-hil `node_clock`) before board time counts toward the watchdog.
const CLOCK: ClockMode = ClockMode::Lockstep { grace_us: 500_000 };

#[entry]
fn main() -> ! {
    let mut buf = [0u8; 128];
    let args = qemu::cmdline(&mut buf);
    let bench = args.split_ascii_whitespace().any(|w| w == "bench");
    let shift = args
        .split_ascii_whitespace()
        .find_map(|w| w.strip_prefix("icount_shift="))
        .map_or(Some(0), |v| v.parse::<u32>().ok());
    let Some(time) = shift.and_then(Timer0::for_icount_shift) else {
        heprintln!(
            "firmware qemu: bad icount_shift= on the command line '{}' (0..={} supported)",
            args,
            Timer0::MAX_ICOUNT_SHIFT
        );
        debug::exit(debug::EXIT_FAILURE);
        loop {
            cortex_m::asm::wfi();
        }
    };
    if bench {
        let mut t = time;
        firmware::trig_bench::run(&mut t);
        debug::exit(debug::EXIT_SUCCESS);
        loop {
            cortex_m::asm::wfi();
        }
    }
    heprintln!(
        "firmware qemu: up, UART0 framing v1, {} instructions per timer tick",
        time.units_per_tick()
    );
    let mut io = Io {
        can: UartCan::new(),
        time,
        driver_enable: VirtualPin::driver_enable(),
        led: VirtualPin::led(),
    };
    let mut app = App::new(CLOCK);
    loop {
        if !app.poll(&mut io) {
            qemu::idle();
        }
    }
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    // Safe state first: nothing after this line may run before the power stage is off.
    qemu::safe_state();
    heprintln!("PANIC: {}", info);
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}
