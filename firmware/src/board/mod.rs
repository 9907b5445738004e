//! Board support: one module per board, selected by the crate feature of the same name.

#[cfg(feature = "qemu")]
pub mod qemu;
#[cfg(feature = "stm32g474")]
pub mod stm32g474;
