//! Backlash-like hysteresis between the transmission torque τ and the link torque w
//! (paper eqs. 2, 30, 31):
//!
//! `dw/dt = a·|dτ/dt|·(c·τ − w) + b·dτ/dt`, so `w = c·τ + δ(τ)` with `|δ| ≲ (c − b)/a`.
//!
//! The model is rate-independent: along a monotone move of τ it has the closed form
//! `w(Δ) = w₀ + s·c·Δ − E·(1 − e^{−aΔ})`, `Δ = |τ − τ₀|`, `s = sign(τ − τ₀)`,
//! `E = w₀ − c·τ₀ + s·(c − b)/a`, which gives both an exact update ([`Backlash::advance`])
//! and an exact inverse ([`Backlash::inverse`]). The same code runs in the plant (f64) and
//! in the controller (f32).

use crate::real::Real;

/// Parameters a, b, c of the backlash-like model.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Backlash<T> {
    /// Rate of approach to the saturated branch, 1/(N·m).
    pub a: T,
    /// Slope parameter b (dimensionless).
    pub b: T,
    /// Slope c of the saturated branches (dimensionless).
    pub c: T,
}

/// Largest number of safeguarded Newton steps in [`Backlash::inverse`]. Newton converges in
/// 3–6 steps on this smooth, convex-or-concave branch (measured in the unit tests); the cap
/// only bounds the worst case.
const MAX_ITER: usize = 24;

impl<T: Real> Backlash<T> {
    /// (c − b)/a: the asymptotic distance of the saturated branches from w = c·τ.
    pub fn delta_bound(&self) -> T {
        (self.c - self.b) / self.a
    }

    /// dw/dt of the differential model.
    pub fn rate(&self, tau_nm: T, tau_dot_nm_s: T, w_nm: T) -> T {
        self.a * tau_dot_nm_s.abs() * (self.c * tau_nm - w_nm) + self.b * tau_dot_nm_s
    }

    /// Exact state after τ moves monotonically from `tau0_nm` to `tau1_nm`, starting at `w0_nm`.
    pub fn advance(&self, w0_nm: T, tau0_nm: T, tau1_nm: T) -> T {
        let d = tau1_nm - tau0_nm;
        if d == T::zero() {
            return w0_nm;
        }
        let s = if d > T::zero() { T::one() } else { -T::one() };
        let delta = d.abs();
        let e = w0_nm - self.c * tau0_nm + s * self.delta_bound();
        w0_nm + s * self.c * delta - e * (T::one() - (-self.a * delta).exp_l())
    }

    /// The τ reached by the smallest monotone move of τ from `tau0_nm` (model state `w0_nm`)
    /// after which the model output equals `w_target_nm`.
    ///
    /// Right after a reversal the map is not monotone (dw/dτ starts at 2b − c < 0 for the
    /// paper's values), so the inverse may have to jump past the turning point; this is the
    /// exact, rate-independent inverse that SPEC section 2 found stable, unlike the naive
    /// `(w_d − δ̂)/c`.
    pub fn inverse(&self, w0_nm: T, tau0_nm: T, w_target_nm: T) -> T {
        let dw = w_target_nm - w0_nm;
        if dw == T::zero() {
            return tau0_nm;
        }
        let mut best: Option<(T, T)> = None;
        for s in [T::one(), -T::one()] {
            if let Some(delta) = self.first_root(w0_nm, tau0_nm, s, dw) {
                if best.is_none_or(|(_, b)| delta < b) {
                    best = Some((s, delta));
                }
            }
        }
        // A root always exists in the direction of dw (the branch grows like c·Δ).
        best.map_or(tau0_nm, |(s, delta)| tau0_nm + s * delta)
    }

    /// The τ reached by moving τ from `tau0_nm` only in direction `dir` (`+1` up, `−1` down)
    /// until the model output equals `w_target_nm`; `None` when that branch never reaches it.
    pub fn inverse_along(&self, w0_nm: T, tau0_nm: T, w_target_nm: T, dir: T) -> Option<T> {
        let dw = w_target_nm - w0_nm;
        if dw == T::zero() {
            return Some(tau0_nm);
        }
        self.first_root(w0_nm, tau0_nm, dir, dw)
            .map(|d| tau0_nm + dir * d)
    }

    /// Smallest Δ ≥ 0 with φ(Δ) = dw on the branch of direction `s`, where
    /// φ(Δ) = s·c·Δ − E·(1 − e^{−aΔ}).
    fn first_root(&self, w0: T, tau0: T, s: T, dw: T) -> Option<T> {
        let (a, c) = (self.a, self.c);
        let e = w0 - c * tau0 + s * self.delta_bound();
        let phi = |d: T| s * c * d - e * (T::one() - (-a * d).exp_l());
        let dphi = |d: T| s * c - e * a * (-a * d).exp_l();
        // Interior extremum where e^{−aΔ*} = s·c/(E·a), if that lies in (0, 1).
        let ratio = s * c / (e * a);
        let turn = if e != T::zero() && ratio > T::zero() && ratio < T::one() {
            Some(-ratio.ln_l() / a)
        } else {
            None
        };
        let toward = dw * s > T::zero();
        let (lo, hi) = match turn {
            Some(dt) => {
                let phi_t = phi(dt);
                if !toward && dw.abs() <= phi_t.abs() {
                    (T::zero(), dt)
                } else if toward {
                    (dt, dt + (dw.abs() + phi_t.abs()) / c + T::one())
                } else {
                    return None;
                }
            }
            None if toward => (T::zero(), (dw.abs() + e.abs()) / c + T::one()),
            None => return None,
        };
        Some(solve_monotone(phi, dphi, dw, lo, hi))
    }
}

/// Root of a monotone `f(x) = y` on `[lo, hi]` (bracketing guaranteed by the caller) by Newton
/// steps kept inside the bracket, falling back to bisection.
fn solve_monotone<T: Real>(
    f: impl Fn(T) -> T,
    df: impl Fn(T) -> T,
    y: T,
    mut lo: T,
    mut hi: T,
) -> T {
    let two = T::one() + T::one();
    let g_lo = f(lo) - y;
    let increasing = f(hi) - y > g_lo;
    let mut x = (lo + hi) / two;
    for _ in 0..MAX_ITER {
        let g = f(x) - y;
        if g == T::zero() {
            return x;
        }
        if (g > T::zero()) == increasing {
            hi = x;
        } else {
            lo = x;
        }
        let slope = df(x);
        let mut next = if slope != T::zero() {
            x - g / slope
        } else {
            lo
        };
        if !(next > lo && next < hi) {
            next = (lo + hi) / two;
        }
        if (next - x).abs() <= T::default_epsilon() * (T::one() + x.abs()) * two {
            return next;
        }
        x = next;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: Backlash<f64> = Backlash {
        a: 1.0,
        b: 0.345,
        c: 3.1635,
    };

    /// Integrates the differential model with small Euler steps along a monotone ramp.
    fn integrate(w0: f64, tau0: f64, tau1: f64) -> f64 {
        let n = 200_000;
        let dtau = (tau1 - tau0) / n as f64;
        let (mut w, mut tau) = (w0, tau0);
        for _ in 0..n {
            // dt = 1 so tau_dot = dtau.
            w += P.rate(tau + 0.5 * dtau, dtau, w);
            tau += dtau;
        }
        w
    }

    #[test]
    fn closed_form_matches_the_differential_model() {
        for &(w0, t0, t1) in &[
            (0.0, 0.0, 2.0),
            (1.0, 0.5, -1.5),
            (-3.0, -1.0, 0.2),
            (5.0, 1.0, 1.3),
        ] {
            let exact = P.advance(w0, t0, t1);
            let num = integrate(w0, t0, t1);
            assert!(
                (exact - num).abs() < 1e-5,
                "{w0} {t0} {t1}: {exact} vs {num}"
            );
        }
    }

    #[test]
    fn inverse_reaches_the_target_with_the_smallest_move() {
        let k = P.delta_bound();
        // From a saturated up-branch: decreasing w needs a jump past the turning point.
        let (w0, t0) = (P.c * 2.0 - k, 2.0);
        for target in [w0 + 1.0, w0 - 0.1, w0 + 0.3, w0 - 4.0, w0] {
            let t = P.inverse(w0, t0, target);
            let w = P.advance(w0, t0, t);
            assert!((w - target).abs() < 1e-9, "target {target}: got {w}");
            // No smaller monotone move in either direction reaches the target.
            let d = (t - t0).abs();
            for s in [1.0, -1.0] {
                for i in 1..200 {
                    let dd = d * i as f64 / 200.0;
                    let wi = P.advance(w0, t0, t0 + s * dd);
                    let crossed = (wi - target).signum() != (w0 - target).signum();
                    assert!(
                        !crossed || (wi - target).abs() < 1e-6,
                        "smaller move crosses at {dd}"
                    );
                }
            }
        }
    }

    #[test]
    fn sinusoidal_loop_is_bounded_and_closes() {
        // τ = 3 sin(t): after the first half cycle the loop repeats and δ stays inside the bound.
        let k = P.delta_bound();
        let (mut w, mut tau_prev) = (0.0, 0.0);
        let mut first = Vec::new();
        let mut second = Vec::new();
        let n = 20_000;
        for i in 1..=3 * n {
            let t = i as f64 * core::f64::consts::TAU / n as f64;
            let tau = 3.0 * t.sincos().0;
            w = P.advance(w, tau_prev, tau);
            tau_prev = tau;
            let delta = w - P.c * tau;
            // Margin: the first rise from w = 0 starts inside the band; the bound holds with 1 %.
            assert!(delta.abs() <= k * 1.01, "delta {delta} exceeds {k}");
            if i > n && i <= 2 * n {
                first.push(w);
            } else if i > 2 * n {
                second.push(w);
            }
        }
        let max_diff = first
            .iter()
            .zip(&second)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        // The memory of the start state decays like e^{-a·|Δτ|}: after two more sweeps of
        // 2·3 N·m each, ≤ 2k·e^{-12} ≈ 3.5e-5 remains.
        assert!(
            max_diff < 2.0 * k * (-12.0f64).exp_l(),
            "loop does not close: {max_diff}"
        );
        // Loop width at τ = 0: the ascending and descending branches differ (a real loop).
        let w_up = first[0];
        let w_down = first[n / 2];
        assert!((w_up - w_down).abs() > 1.0, "no loop: {w_up} {w_down}");
        // Upper branch at the top of the sweep lies below c·τ + k, lower branch above c·τ − k.
        let top = first[n / 4];
        assert!(top <= P.c * 3.0 + k && top >= P.c * 3.0 - k);
    }

    #[test]
    fn reversal_moves_the_wrong_way_first() {
        // SPEC section 2: right after a reversal from a saturated branch dw/dτ = 2b − c < 0.
        let k = P.delta_bound();
        let (w0, t0) = (P.c * 2.0 - k, 2.0);
        let w = P.advance(w0, t0, t0 - 1e-4);
        let slope = (w - w0) / -1e-4;
        assert!((slope - (2.0 * P.b - P.c)).abs() < 1e-3, "slope {slope}");
    }

    #[test]
    fn f32_inverse_agrees_with_f64() {
        let p32 = Backlash {
            a: 1.0f32,
            b: 0.345,
            c: 3.1635,
        };
        for &(w0, t0, target) in &[(0.0, 0.0, 5.0), (3.0, 2.0, 2.5), (-2.0, -1.0, -2.5)] {
            let t64 = P.inverse(w0, t0, target);
            let t32 = p32.inverse(w0 as f32, t0 as f32, target as f32);
            assert!((t64 - t32 as f64).abs() < 1e-4, "{t64} vs {t32}");
        }
    }
}
