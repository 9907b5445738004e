//! The frame set: one `const` signal table per frame, typed messages, encode and decode.
//!
//! Every frame starts with the E2E header: byte 0 = CRC-8 (see [`crate::crc`]) over the data ID
//! and bytes 1.., byte 1 = 8-bit alive counter. All signals are little-endian (Intel).
//!
//! Split along its seams: `table` (the `const` frame table), `message` (the typed messages),
//! `codec` (encode, decode, the sensor set's seal) and `view` (checked views of received
//! frames); every item is re-exported here.

mod codec;
mod message;
mod table;
mod view;

pub use codec::*;
pub use message::*;
pub use table::*;
pub use view::*;

#[cfg(test)]
mod tests;
