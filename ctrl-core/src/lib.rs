//! `ctrl-core`: the controller of two coordinated flexible-joint arms holding an object on a
//! constraint line, with backlash-like hysteresis at the joints.
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod api;
pub mod controller;
pub mod fmath;
pub mod hysteresis;
pub mod model;
pub mod real;
pub mod trajectory;
pub mod validate;
// The one `unsafe` of the crate: a call of the FPU's square root (see the module).
#[cfg(all(target_arch = "arm", target_feature = "fpregs", target_abi = "eabihf"))]
#[allow(unsafe_code)]
mod vsqrt;
pub use api::*;
pub use controller::{Controller, ControllerConfig};
