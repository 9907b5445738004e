//! `ctrl-core`: the controller of two coordinated flexible-joint arms holding an object on a
//! constraint line, with backlash-like hysteresis at the joints.
//!
//! # Where to start
//!
//! [`Controller`] is the whole law: build it from a [`ControllerConfig`] (the default is the
//! paper's scenario with the nominal model of `docs/derivation.md`), then call
//! [`Controller::step`] once per 1 ms period with a [`Measurement`]; it returns a
//! [`ControlOutput`] whose `u_nm` are the four motor torques, saturated to the configured limit.
//! State lives in the `Controller` value; nothing allocates. The mathematics, step by step, is in
//! `docs/derivation.md` §4; [`hysteresis`] holds the backlash model and its exact inverse,
//! [`model`] the arms, object and constraint.
//!
//! **Joint order** everywhere (arrays of 4): `[arm1 joint1, arm1 joint2, arm2 joint1, arm2
//! joint2]`; wrist forces `[F_e1x, F_e1y, F_e2x, F_e2y]`.
//!
//! **Unit suffixes**: `_m` metres, `_m_s` m/s, `_rad` radians, `_rad_s` rad/s, `_n` newtons,
//! `_nm` newton-metres, `_nm_rad` N·m/rad, `_kg`, `_kg_m2` kg·m², `_s` seconds, `_per_s` 1/s,
//! `_hz`. Values without a suffix are dimensionless.
//!
//! ```
//! use ctrl_core::{Controller, ControllerConfig, Measurement};
//!
//! let cfg = ControllerConfig::default();
//! let mut c = Controller::new(cfg);
//! // The object at x1 = 0.1 m on the constraint line, both wrists on it, at rest.
//! let p = cfg.object.position(0.1);
//! let (a1, a2) = (cfg.arms[0].ik(&p).unwrap(), cfg.arms[1].ik(&p).unwrap());
//! let q_rad = [a1[0], a1[1], a2[0], a2[1]];
//! let m = Measurement {
//!     t_us: 0,
//!     q_rad,
//!     qd_rad_s: [0.0; 4],
//!     qm_rad: q_rad,
//!     qmd_rad_s: [0.0; 4],
//!     fe_n: [0.0, 10.0, 0.0, 10.0],
//!     lambda_n: 10.0,
//! };
//! let out = c.step(&m);
//! assert!(out.u_nm.iter().all(|u| u.is_finite() && u.abs() <= cfg.u_max_nm));
//! ```
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod api;
pub mod controller;
pub mod estimator;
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
