//! How the plant reaches its controller: the plant's side of the CAN link ([`can`], re-exported
//! here: `link::CanLink`), the transports and peers behind `hil run` ([`transport`]), fault
//! injection on the bus ([`inject`]), the controller node on the host ([`sil`]), the real-time
//! set-up of the loop threads ([`rt`], [`histogram`]) and the candump recordings the link writes
//! ([`candump`]).

pub mod can;
pub mod candump;
pub mod histogram;
pub mod inject;
pub mod rt;
pub mod sil;
pub mod transport;

pub use can::*;
