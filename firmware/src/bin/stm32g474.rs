//! The STM32G474RE image: the controller node on FDCAN1 (1 Mbit/s nominal, 5 Mbit/s data, BRS),
//! logging with defmt over RTT. Flash and run: `probe-rs run --chip STM32G474RETx
//! target/firmware/stm32g474.elf` (docs/firmware.md).
#![no_std]
#![no_main]
#![deny(unsafe_code)]

use can_protocol::FaultCode;
use cortex_m_rt::{entry, exception, ExceptionFrame};
use ctrl_node::ClockMode;
use defmt_rtt as _;
use firmware::app::{cycle_start_id, App, Io};
use firmware::board::stm32g474 as board;
use stm32g4::stm32g474 as pac;

#[entry]
fn main() -> ! {
    // The control step's code runs from CCM SRAM: its copy from flash comes before anything else.
    board::init_ccmram();
    // After any reset PB12 is a floating input (GPIOB unclocked) and the driver's pull-down holds
    // enable low; init_gpio makes it an output driven low before anything can enable it.
    let (Some(dp), Some(mut cp)) = (pac::Peripherals::take(), cortex_m::Peripherals::take()) else {
        panic!("peripherals taken twice");
    };
    board::init_clocks(&dp.RCC, &dp.PWR, &dp.FLASH);
    let (driver_enable, led) = board::init_gpio(&dp.RCC);
    let time = board::Cycles::new(&mut cp.DCB, &mut cp.DWT);
    board::start_wakeup_tick(&mut cp.SYST);
    let can = board::init_fdcan(&dp.RCC, cycle_start_id());
    defmt::info!(
        "firmware stm32g474: up, SYSCLK {} Hz, FDCAN1 1M/5M BRS",
        board::SYSCLK_HZ
    );
    let mut io = Io {
        can,
        time,
        driver_enable,
        led,
    };
    // A real bus runs in real time: the node's watchdog counts board time (DWT).
    let mut app = App::new(ClockMode::Wall);
    loop {
        let busy = app.poll(&mut io);
        let bus = io.can.poll_bus();
        if bus.raise_bus_off {
            app.raise_fault(FaultCode::BusOff, &mut io);
        }
        if let Some((from, to)) = bus.changed {
            let c = io.can.bus().counts();
            defmt::warn!(
                "can: {} -> {} (warnings {}, passive {}, bus-off {}, recovered {}, tx overflows {})",
                from,
                to,
                c.warnings,
                c.passives,
                c.bus_offs,
                c.recoveries,
                c.tx_overflows
            );
        }
        if !busy {
            // Wake on the FDCAN interrupt or the 1 kHz SysTick; the watchdog runs on every wake-up,
            // and the DWT counter keeps counting in sleep.
            cortex_m::asm::wfi();
        }
    }
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    // Torque off first: nothing below may delay it.
    board::safe_state();
    cortex_m::interrupt::disable();
    defmt::error!("panic: {}", defmt::Display2Format(info));
    loop {
        cortex_m::asm::wfi();
    }
}

/// The 1 kHz wake-up tick ([`board::start_wakeup_tick`]): ending WFI is all it is for.
#[exception]
fn SysTick() {}

// cortex-m-rt requires HardFault handlers to be declared `unsafe fn`; the body is safe code.
#[allow(unsafe_code)]
#[exception]
unsafe fn HardFault(ef: &ExceptionFrame) -> ! {
    board::safe_state();
    defmt::error!("hard fault at pc {=u32:#x}", ef.pc());
    loop {
        cortex_m::asm::wfi();
    }
}
