//! The desired object trajectory (paper eq. 59) and the smooth start that blends the measured
//! initial state into it (`docs/derivation.md` §6: starting 0.1 m off the trajectory with K = Λ1 = 10
//! saturates the motors).

use crate::real::Real;

/// Position, velocity and acceleration of a reference at one instant.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct RefSample<T> {
    /// Position.
    pub x_m: T,
    /// Velocity.
    pub xd_m_s: T,
    /// Acceleration.
    pub xdd_m_s2: T,
}

/// x1d(t) = x_off + amp·sin(ω t + φ); the paper's is amp = −0.1 m, ω = 1 rad/s.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Sinusoid<T> {
    /// Amplitude (signed; the paper's −0.1 m).
    pub amp_m: T,
    /// Angular frequency.
    pub omega_rad_s: T,
    /// Constant offset.
    pub offset_m: T,
}

impl<T: Real> Sinusoid<T> {
    /// The reference at time `t_s`.
    pub fn at(&self, t_s: T) -> RefSample<T> {
        let (s, c) = (self.omega_rad_s * t_s).sincos();
        let w = self.omega_rad_s;
        RefSample {
            x_m: self.offset_m + self.amp_m * s,
            xd_m_s: self.amp_m * w * c,
            xdd_m_s2: -self.amp_m * w * w * s,
        }
    }
}

/// The phase of a sinusoid at an integer time, kept exact over any run length: turns per µs
/// as a 64-bit binary fraction, so that `t_us · inc` wraps exactly at whole turns (the only
/// rounding is that of `inc`, 2⁻⁶⁴ turn per µs: under 10⁻⁹ rad after a year).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PhaseClock {
    inc: u64,
}

impl PhaseClock {
    /// The clock of a sinusoid of angular frequency `omega_rad_s` (either sign).
    pub fn new(omega_rad_s: f32) -> Self {
        // Computed once, in f64: turns per µs times 2⁶⁴.
        let turns_per_us = f64::from(omega_rad_s) / core::f64::consts::TAU * 1e-6;
        let scaled = turns_per_us * 18_446_744_073_709_551_616.0;
        Self {
            inc: (scaled as i64) as u64,
        }
    }

    /// ω·t reduced to [0, 2π), rad (24 bits of the turn: 3.7e-7 rad).
    #[inline(always)]
    pub fn angle_rad(&self, t_us: u64) -> f32 {
        let turn = t_us.wrapping_mul(self.inc) >> 40;
        turn as f32 * (core::f32::consts::TAU / 16_777_216.0)
    }
}

impl Sinusoid<f32> {
    /// The reference at the phase ω·t = `angle_rad` ([`PhaseClock::angle_rad`]).
    pub fn at_angle(&self, angle_rad: f32) -> RefSample<f32> {
        let (s, c) = angle_rad.sincos();
        let w = self.omega_rad_s;
        RefSample {
            x_m: self.offset_m + self.amp_m * s,
            xd_m_s: self.amp_m * w * c,
            xdd_m_s2: -self.amp_m * w * w * s,
        }
    }
}

/// Quintic blend σ(t) from 0 to 1 over `t_blend_s` with σ̇ = σ̈ = 0 at both ends;
/// returns (σ, σ̇, σ̈).
pub fn quintic_blend<T: Real>(t_s: T, t_blend_s: T) -> (T, T, T) {
    if t_blend_s <= T::zero() || t_s >= t_blend_s {
        return (T::one(), T::zero(), T::zero());
    }
    if t_s <= T::zero() {
        return (T::zero(), T::zero(), T::zero());
    }
    let r = t_s / t_blend_s;
    let c = T::c;
    let r2 = r * r;
    let r3 = r2 * r;
    let s = r3 * (c(10.0) - c(15.0) * r + c(6.0) * r2);
    let sd = r2 * (c(30.0) - c(60.0) * r + c(30.0) * r2) / t_blend_s;
    let sdd = r * (c(60.0) - c(180.0) * r + c(120.0) * r2) / (t_blend_s * t_blend_s);
    (s, sd, sdd)
}

/// The reference the controller tracks: it starts at rest at the measured position `x0_m`
/// and blends into `target` over `t_blend_s`, after which it is exactly `target`.
pub fn blended<T: Real>(target: RefSample<T>, x0_m: T, t_s: T, t_blend_s: T) -> RefSample<T> {
    let (s, sd, sdd) = quintic_blend(t_s, t_blend_s);
    let d = target.x_m - x0_m;
    let two = T::one() + T::one();
    RefSample {
        x_m: x0_m + s * d,
        xd_m_s: sd * d + s * target.xd_m_s,
        xdd_m_s2: sdd * d + two * sd * target.xd_m_s + s * target.xdd_m_s2,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blend_starts_at_rest_and_ends_on_target() {
        let tr = Sinusoid {
            amp_m: -0.1f64,
            omega_rad_s: 1.0,
            offset_m: 0.0,
        };
        let r0 = blended(tr.at(0.0), 0.1, 0.0, 1.5);
        assert_eq!((r0.x_m, r0.xd_m_s), (0.1, 0.0));
        let t = 1.6;
        let (b, r) = (blended(tr.at(t), 0.1, t, 1.5), tr.at(t));
        assert!((b.x_m - r.x_m).abs() < 1e-15 && b.xd_m_s == r.xd_m_s && b.xdd_m_s2 == r.xdd_m_s2);
    }

    #[test]
    fn blend_derivatives_match_finite_differences() {
        let tr = Sinusoid {
            amp_m: -0.1f64,
            omega_rad_s: 1.0,
            offset_m: 0.0,
        };
        let f = |t: f64| blended(tr.at(t), 0.1, t, 1.5);
        let h = 1e-6;
        for &t in &[0.2, 0.7, 1.1, 1.45] {
            let v = (f(t + h).x_m - f(t - h).x_m) / (2.0 * h);
            let a = (f(t + h).xd_m_s - f(t - h).xd_m_s) / (2.0 * h);
            assert!((v - f(t).xd_m_s).abs() < 1e-7);
            assert!((a - f(t).xdd_m_s2).abs() < 1e-6);
        }
    }
}
