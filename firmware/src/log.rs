//! One logging macro for both boards: defmt over RTT on the STM32G474, plain semihosting on QEMU
//! (to the host's stderr: QEMU writes semihosting stdout to its own stdout, which carries UART0).
//! Use only `{}` with primitive arguments so that the same call compiles for both back ends.

#[cfg(feature = "stm32g474")]
macro_rules! info {
    ($($t:tt)*) => { defmt::info!($($t)*) };
}

#[cfg(feature = "qemu")]
macro_rules! info {
    ($($t:tt)*) => { cortex_m_semihosting::heprintln!($($t)*) };
}

#[cfg(not(any(feature = "stm32g474", feature = "qemu")))]
macro_rules! info {
    ($($t:tt)*) => {{ let _ = format_args!($($t)*); }};
}
