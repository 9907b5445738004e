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
//!   f32 functions compute in f64, which the Cortex-M4F does in software (their cost:
//!   docs/firmware.md).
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
    /// √x, correctly rounded.
    fn sqrt_l(self) -> Self;
    /// A constant, from f64.
    fn c(v: f64) -> Self;
    /// Terms of the Taylor series of 1 − e^{−y} that reach this type's rounding for
    /// |y| ≤ 1/16 (truncation below |y|·(1/16)^n/(n+1)!: 1.3e-9·|y| for f32 with 5,
    /// 1.9e-18·|y| for f64 with 9), see [`one_minus_exp_neg`].
    const EXP_SERIES_TERMS: usize;
}

/// 1 − e^{−y}. For |y| ≤ 1/16 from its Taylor series (Horner, `T::EXP_SERIES_TERMS` terms, no
/// cancellation), otherwise `1 − exp(−y)`. The backlash model needs this at y = a·Δτ, the
/// torque moved in one control period (typically 0.02 N·m·a): there the series is both cheaper
/// than `exp` (five multiply-adds in f32) and more accurate (`1 −
/// exp(−y)` loses up to ε absolute to cancellation).
#[inline]
pub fn one_minus_exp_neg<T: Real>(y: T) -> T {
    if y.abs() <= T::c(1.0 / 16.0) {
        // y·(1 − y/2·(1 − y/3·(… (1 − y/n)))).
        let mut acc = T::one();
        let mut k = T::EXP_SERIES_TERMS;
        while k >= 2 {
            acc = T::one() - y * T::c(1.0 / k as f64) * acc;
            k -= 1;
        }
        y * acc
    } else {
        T::one() - (-y).exp_l()
    }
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
    /// The FPU's `VSQRT.F32` on an M4F (crate::vsqrt), `libm::sqrtf` elsewhere: both IEEE
    /// correctly rounded, so the same bits.
    #[inline]
    fn sqrt_l(self) -> f32 {
        #[cfg(all(target_arch = "arm", target_feature = "fpregs", target_abi = "eabihf"))]
        {
            crate::vsqrt::sqrt(self)
        }
        #[cfg(not(all(target_arch = "arm", target_feature = "fpregs", target_abi = "eabihf")))]
        {
            libm::sqrtf(self)
        }
    }
    fn c(v: f64) -> f32 {
        v as f32
    }
    const EXP_SERIES_TERMS: usize = 5;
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
    fn sqrt_l(self) -> f64 {
        libm::sqrt(self)
    }
    fn c(v: f64) -> f64 {
        v
    }
    const EXP_SERIES_TERMS: usize = 9;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_minus_exp_neg_is_accurate_on_both_sides_of_the_switch() {
        let (mut series32, mut outside32, mut series64) = (0.0f64, 0.0f64, 0.0f64);
        for i in -4000..=4000 {
            // Dense around the series range (|y| ≤ 1/16) and out to ±0.5.
            let y = f64::from(i) * 1.25e-4;
            if y == 0.0 {
                assert_eq!(one_minus_exp_neg(0.0f32), 0.0);
                continue;
            }
            let y32 = y as f32;
            let r32 = f64::from(one_minus_exp_neg(y32));
            let ex32 = -libm::expm1(-f64::from(y32));
            if y.abs() <= 1.0 / 16.0 {
                // Relative, in ε: the series has no cancellation.
                series32 =
                    series32.max((r32 - ex32).abs() / (ex32.abs() * f64::from(f32::EPSILON)));
                let exact = -libm::expm1(-y);
                let r64 = one_minus_exp_neg(y);
                series64 = series64.max((r64 - exact).abs() / (exact.abs() * f64::EPSILON));
            } else {
                // Absolute, in ε: 1 − exp(−y) keeps exp's absolute error (what the model had
                // everywhere before the series).
                outside32 = outside32.max((r32 - ex32).abs() / f64::from(f32::EPSILON));
            }
        }
        assert!(series32 <= 2.0, "f32 series {series32} ε relative");
        assert!(series64 <= 2.0, "f64 series {series64} ε relative");
        assert!(outside32 <= 1.0, "f32 outside {outside32} ε absolute");
    }
}
