//! Board-independent part of the controller-node firmware: the UART framing of CAN FD frames
//! (QEMU board), the main loop around the controller, step profiling, and the trig benchmark.
//!
//! Both boards share everything here and differ only in their board support module
//! (`board::stm32g474`, `board::qemu`), selected by the crate feature of the same name.
#![cfg_attr(not(test), no_std)]
#![deny(unsafe_code)]
#![warn(missing_docs)]

#[cfg(all(feature = "stm32g474", feature = "qemu"))]
compile_error!("enable exactly one board feature: `stm32g474` or `qemu`");

#[macro_use]
mod log;

pub mod app;
pub mod board;
pub mod port;
pub mod profile;
#[cfg(feature = "qemu")]
pub mod trig_bench;
