//! `can-protocol`: CAN FD frames between the HIL plant and the controller node.
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![deny(unsafe_code)]

pub mod raw;
pub use raw::{RawFrame, RawFrameError, MAX_DATA_LEN};
