//! `ctrl-node`: the controller node, written once for the MCU image, the host SIL controller and tests.
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![deny(unsafe_code)]
