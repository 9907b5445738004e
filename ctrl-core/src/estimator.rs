//! State estimation from encoder angles: a third-order extended-state observer (ESO) per
//! joint and side, and the play operator that keeps measurement noise out of the hysteresis
//! observer's reversal decisions (`docs/derivation.md` §4, "Estimation", argues the choice
//! against a filtered difference, an α-β-γ filter and Levant's differentiator).
//!
//! The observer of one angle θ has the states (θ̂, ω̂, d̂): position, velocity and a lumped
//! acceleration the model does not explain. Over a period `T` with the model's acceleration
//! `a` held,
//!
//! ```text
//! predict:  θ⁻ = θ̂ + T ω̂ + T²/2 (a + d̂),   ω⁻ = ω̂ + T (a + d̂),   d⁻ = d̂
//! correct:  ν = y − θ⁻;  θ̂ = θ⁻ + l₁ ν,  ω̂ = ω⁻ + l₂ ν,  d̂ = d⁻ + l₃ ν
//! ```
//!
//! with the gains that put the three poles of the error dynamics `(I − L C) A` at
//! `p = e^{−ω_o T}`: `l₁ = 1 − p³`, `l₂ = 3 (1 − p)² (1 + p) / (2T)`, `l₃ = (1 − p)³ / T²`
//! ([`EsoGains::new`]). A constant model error (a wrong inertia, an unmodelled force) ends in
//! `d̂`, not in the velocity; white measurement noise of σ reaches ω̂ with the gain
//! [`EsoGains::velocity_noise_gain`] (114 /s at ω_o = 200 rad/s and T = 1 ms, against √2/T =
//! 1 414 /s for a backward difference).
//!
//! ```
//! use ctrl_core::estimator::{Eso, EsoGains};
//!
//! let g = EsoGains::new(200.0, 1e-3);
//! let mut e = Eso::at_rest(0.0);
//! // A joint turning at 1 rad/s that the model says stands still: the observer finds the
//! // velocity within a few time constants.
//! for k in 1..=200 {
//!     e.predict(&g, 0.0);
//!     e = e.corrected(&g, k as f32 * 1e-3);
//! }
//! assert!((e.v - 1.0).abs() < 1e-3);
//! ```

use crate::real::Real;

/// Gains of a third-order ESO with its three poles at `e^{−ω_o T}` (module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EsoGains {
    /// Correction gains l₁ (1), l₂ (1/s), l₃ (1/s²).
    pub l: [f32; 3],
    /// The period T, s.
    pub dt_s: f32,
    half_dt2: f32,
}

impl EsoGains {
    /// Gains for a bandwidth `omega_rad_s` (the poles' continuous-time equivalent) at a
    /// period `dt_s`. `omega_rad_s` MUST be > 0.
    pub fn new(omega_rad_s: f32, dt_s: f32) -> Self {
        let p = (-omega_rad_s * dt_s).exp_l();
        let q = 1.0 - p;
        Self {
            l: [
                1.0 - p * p * p,
                3.0 * q * q * (1.0 + p) / (2.0 * dt_s),
                q * q * q / (dt_s * dt_s),
            ],
            dt_s,
            half_dt2: 0.5 * dt_s * dt_s,
        }
    }

    /// The error dynamics `F = (I − L C) A` of one period (row-major), in f64 for analysis.
    pub fn error_dynamics(&self) -> [[f64; 3]; 3] {
        let t = f64::from(self.dt_s);
        let a = [[1.0, t, 0.5 * t * t], [0.0, 1.0, t], [0.0, 0.0, 1.0]];
        let l = self.l.map(f64::from);
        let mut f = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                // (I − L C) A = A − L (C A), C A = A's first row.
                f[i][j] = a[i][j] - l[i] * a[0][j];
            }
        }
        f
    }

    /// Standard deviations of the estimates (θ̂, ω̂, d̂) per unit of white measurement noise:
    /// the stationary solution of `P = F P Fᵀ + L Lᵀ` (the estimation error obeys
    /// `e⁺ = F e − L v`), by iteration until it no longer changes.
    pub fn noise_gains(&self) -> [f64; 3] {
        let f = self.error_dynamics();
        let l = self.l.map(f64::from);
        let mut p = [[0.0f64; 3]; 3];
        for _ in 0..100_000 {
            let mut fp = [[0.0; 3]; 3];
            for i in 0..3 {
                for j in 0..3 {
                    fp[i][j] = (0..3).map(|k| f[i][k] * p[k][j]).sum();
                }
            }
            let mut next = [[0.0; 3]; 3];
            for i in 0..3 {
                for j in 0..3 {
                    next[i][j] = (0..3).map(|k| fp[i][k] * f[j][k]).sum::<f64>() + l[i] * l[j];
                }
            }
            let done = (0..3).all(|i| (next[i][i] - p[i][i]).abs() <= 1e-15 * next[i][i]);
            p = next;
            if done {
                break;
            }
        }
        [p[0][0], p[1][1], p[2][2]].map(|v| v.sqrt_l())
    }

    /// [`EsoGains::noise_gains`]' velocity entry, 1/s: σ(ω̂) per unit σ of the angle.
    pub fn velocity_noise_gain(&self) -> f64 {
        self.noise_gains()[1]
    }
}

/// The state of one angle's observer.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Eso {
    /// Position θ̂ (the unit of the measured angle).
    pub x: f32,
    /// Velocity ω̂, per second.
    pub v: f32,
    /// Lumped acceleration d̂ the model does not explain, per second².
    pub d: f32,
}

impl Eso {
    /// At rest at the measured `y`.
    pub const fn at_rest(y: f32) -> Self {
        Self {
            x: y,
            v: 0.0,
            d: 0.0,
        }
    }

    /// Advance the state over one period with the model's acceleration `a` held.
    #[inline(always)]
    pub fn predict(&mut self, g: &EsoGains, a: f32) {
        let acc = a + self.d;
        self.x += g.dt_s * self.v + g.half_dt2 * acc;
        self.v += g.dt_s * acc;
    }

    /// The state corrected by the measurement `y` of its position (the predicted state
    /// itself is left alone, so the correction can be computed ahead).
    #[inline(always)]
    pub fn corrected(&self, g: &EsoGains, y: f32) -> Self {
        let nu = y - self.x;
        Self {
            x: self.x + g.l[0] * nu,
            v: self.v + g.l[1] * nu,
            d: self.d + g.l[2] * nu,
        }
    }
}

/// The play (backlash) operator of width `2·half_width`: its output follows the input only
/// once the input has moved more than `half_width` past it, so a wiggle smaller than the band
/// never reverses its direction. The hysteresis observer is advanced along this output: fed
/// the raw measured τ, every noise wiggle was a reversal of the model, and the backlash map's
/// minor loops pulled ŵ toward cτ (by 2·a·|δ|·ε per wiggle of ε), losing its memory of the
/// branch within about a second.
#[inline(always)]
pub fn play(output: f32, input: f32, half_width: f32) -> f32 {
    if input > output + half_width {
        input - half_width
    } else if input < output - half_width {
        input + half_width
    } else {
        output
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gains_match_the_closed_form_at_200_rad_s() {
        // p = e^{−0.2} = 0.818731: l1 = 1 − p³ = 0.451188, l2 = 3·(0.181269)²·1.818731/0.002 =
        // 89.6399 /s, l3 = 0.181269³/1e-6 = 5 956.2 /s².
        let g = EsoGains::new(200.0, 1e-3);
        assert!((g.l[0] - 0.451_188).abs() < 2e-6, "{}", g.l[0]);
        assert!((g.l[1] - 89.64).abs() < 0.01, "{}", g.l[1]);
        assert!((g.l[2] - 5_956.2).abs() < 1.0, "{}", g.l[2]);
    }

    #[test]
    fn error_dynamics_have_a_triple_pole_at_p() {
        // The characteristic polynomial of F is (z − p)³: trace 3p, sum of principal 2×2
        // minors 3p², determinant p³.
        let g = EsoGains::new(150.0, 1e-3);
        let p = (-0.15f64).exp();
        let f = g.error_dynamics();
        let tr = f[0][0] + f[1][1] + f[2][2];
        let m2 = f[0][0] * f[1][1] - f[0][1] * f[1][0] + f[0][0] * f[2][2] - f[0][2] * f[2][0]
            + f[1][1] * f[2][2]
            - f[1][2] * f[2][1];
        let det = f[0][0] * (f[1][1] * f[2][2] - f[1][2] * f[2][1])
            - f[0][1] * (f[1][0] * f[2][2] - f[1][2] * f[2][0])
            + f[0][2] * (f[1][0] * f[2][1] - f[1][1] * f[2][0]);
        assert!((tr - 3.0 * p).abs() < 1e-6, "{tr}");
        assert!((m2 - 3.0 * p * p).abs() < 1e-6, "{m2}");
        assert!((det - p * p * p).abs() < 1e-6, "{det}");
    }

    #[test]
    fn step_of_the_measurement_moves_the_state_by_the_gains() {
        // From rest at 0, a measured step of 1e-3: the first correction is L·1e-3.
        let g = EsoGains::new(200.0, 1e-3);
        let mut e = Eso::at_rest(0.0);
        e.predict(&g, 0.0);
        let c = e.corrected(&g, 1e-3);
        assert_eq!(c.x, g.l[0] * 1e-3);
        assert_eq!(c.v, g.l[1] * 1e-3);
        assert_eq!(c.d, g.l[2] * 1e-3);
        // The estimate then settles on the step without overshoot of its velocity's sign
        // change beyond the triple pole's: after 100 periods (20 time constants) it is there.
        let mut e = c;
        for _ in 0..100 {
            e.predict(&g, 0.0);
            e = e.corrected(&g, 1e-3);
        }
        assert!(
            (e.x - 1e-3).abs() < 1e-7 && e.v.abs() < 1e-4 && e.d.abs() < 1e-1,
            "{e:?}"
        );
    }

    #[test]
    fn error_decays_as_the_analytic_matrix_power() {
        // A model error: the joint accelerates at 2 rad/s² while the model says 0. The
        // estimation error e = (θ − θ̂, ω − ω̂, d − d̂) obeys e⁺ = F e exactly (no noise): check
        // the simulated f32 observer against F^k e₀ in f64.
        let g = EsoGains::new(100.0, 1e-3);
        let f = g.error_dynamics();
        let t = 1e-3f64;
        let acc = 2.0f64;
        let mut e_an = [0.0f64, 0.0, acc];
        let mut est = Eso::at_rest(0.0);
        for k in 1..=200u32 {
            est.predict(&g, 0.0);
            let tk = f64::from(k) * t;
            est = est.corrected(&g, (0.5 * acc * tk * tk) as f32);
            let mut next = [0.0; 3];
            for i in 0..3 {
                next[i] = (0..3).map(|j| f[i][j] * e_an[j]).sum();
            }
            e_an = next;
            let e_sim = [
                0.5 * acc * tk * tk - f64::from(est.x),
                acc * tk - f64::from(est.v),
                acc - f64::from(est.d),
            ];
            assert!(
                (e_sim[1] - e_an[1]).abs() < 2e-5,
                "k {k}: {e_sim:?} vs {e_an:?}"
            );
            assert!(
                (e_sim[2] - e_an[2]).abs() < 2e-2,
                "k {k}: {e_sim:?} vs {e_an:?}"
            );
        }
        // And it is gone (20 time constants): the disturbance state holds the 2 rad/s², the
        // velocity is the true 0.4 rad/s.
        assert!(
            (est.d - 2.0).abs() < 0.01 && (est.v - 0.4).abs() < 1e-4,
            "{est:?}"
        );
    }

    #[test]
    fn velocity_noise_matches_its_analytic_gain() {
        // White noise of σ = 1e-5 on a still angle (deterministic LCG + Box–Muller).
        let g = EsoGains::new(200.0, 1e-3);
        let want = g.velocity_noise_gain();
        assert!((want - 114.0).abs() < 1.0, "{want}");
        let mut seed = 12345u64;
        let mut unit = || {
            seed = seed
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((seed >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let sigma = 1e-5;
        let mut e = Eso::at_rest(0.0);
        let (mut n, mut s2) = (0u32, 0.0f64);
        for k in 0..200_000 {
            let (u1, u2) = (unit(), unit());
            let z = (-2.0 * u1.ln()).sqrt() * (core::f64::consts::TAU * u2).cos();
            e.predict(&g, 0.0);
            e = e.corrected(&g, (sigma * z) as f32);
            if k > 1000 {
                n += 1;
                s2 += f64::from(e.v) * f64::from(e.v);
            }
        }
        let got = (s2 / f64::from(n)).sqrt() / sigma;
        assert!((got / want - 1.0).abs() < 0.03, "{got} vs {want}");
    }

    #[test]
    fn play_ignores_wiggles_inside_its_band() {
        let mut y = 0.0;
        for x in [0.004, -0.004, 0.003, 0.0] {
            y = play(y, x, 0.005);
            assert_eq!(y, 0.0);
        }
        y = play(y, 0.008, 0.005);
        assert!((y - 0.003).abs() < 1e-9);
        // Back by less than the band: held; by more: follows from the other side.
        y = play(y, 0.0, 0.005);
        assert!((y - 0.003).abs() < 1e-9);
        y = play(y, -0.004, 0.005);
        assert!((y - 0.001).abs() < 1e-9);
    }
}
