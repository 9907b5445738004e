//! The scalar of the models: `nalgebra::RealField` plus the transcendental functions, each
//! taken from one place per scalar type on every target.
//!
//! Why not `RealField`'s own `sin`/`exp`: with `std`, those call the platform's libm (glibc on
//! the host), without it the `libm` crate (the MCU). Their last bits differ, so the same f32
//! controller would command slightly different torques on the host (SIL) and in the firmware.
//! Taking every transcendental from one implementation makes the controller bit-identical on
//! both (`+ − × ÷ √` are IEEE-exact everywhere), which is what lets the QEMU firmware's torque
//! frames be compared with the SIL controller's byte for byte.
//!
//! - f32 (the controller): [`crate::fmath`], pure f32 and integer arithmetic. The `libm` crate's
//!   f32 functions compute in f64, which the Cortex-M4F does in software (≈ 1 250 instructions
//!   per `sinf`; docs/firmware.md).
//! - f64 (the host plant only): the `libm` crate.

use nalgebra::RealField;

/// A model scalar: f32 in the controller, f64 in the plant.
pub trait Real: RealField + Copy {
    /// (sin x, cos x).
    fn sincos(self) -> (Self, Self);
    /// cos x.
    fn cos_l(self) -> Self;
    /// arccos x.
    fn acos_l(self) -> Self;
    /// atan2(self, x).
    fn atan2_l(self, x: Self) -> Self;
    /// tan x.
    fn tan_l(self) -> Self;
    /// eˣ.
    fn exp_l(self) -> Self;
    /// ln x.
    fn ln_l(self) -> Self;
    /// A constant, from f64.
    fn c(v: f64) -> Self;
}

impl Real for f32 {
    #[inline]
    fn sincos(self) -> (f32, f32) {
        crate::fmath::sincos(self)
    }
    #[inline]
    fn cos_l(self) -> f32 {
        crate::fmath::cos(self)
    }
    fn acos_l(self) -> f32 {
        crate::fmath::acos(self)
    }
    fn atan2_l(self, x: f32) -> f32 {
        crate::fmath::atan2(self, x)
    }
    #[inline]
    fn tan_l(self) -> f32 {
        crate::fmath::tan(self)
    }
    #[inline]
    fn exp_l(self) -> f32 {
        crate::fmath::exp(self)
    }
    #[inline]
    fn ln_l(self) -> f32 {
        crate::fmath::ln(self)
    }
    fn c(v: f64) -> f32 {
        v as f32
    }
}

impl Real for f64 {
    fn sincos(self) -> (f64, f64) {
        libm::sincos(self)
    }
    fn cos_l(self) -> f64 {
        libm::cos(self)
    }
    fn acos_l(self) -> f64 {
        libm::acos(self)
    }
    fn atan2_l(self, x: f64) -> f64 {
        libm::atan2(self, x)
    }
    fn tan_l(self) -> f64 {
        libm::tan(self)
    }
    fn exp_l(self) -> f64 {
        libm::exp(self)
    }
    fn ln_l(self) -> f64 {
        libm::log(self)
    }
    fn c(v: f64) -> f64 {
        v
    }
}
