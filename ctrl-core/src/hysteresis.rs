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

use crate::real::{one_minus_exp_neg, Real};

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

/// Start of the root search of h(Δ) = c·Δ − E'·(1 − e^{−aΔ}) − D from h(0) = −D, h'(0) = p,
/// h''(0) = q and h'''(0) = −a·q (`d` = D), kept inside `[lo, hi]` (else `lo`).
///
/// A Householder step of order 3 from Δ = 0, D·(6p² + 3Dq)/(6p³ + 6Dpq − aqD²), is within ~Δ⁴
/// of the root for the small moves of one control period, so that usually the first
/// evaluation of h confirms it. Where p is small against √(2qD) (close to a turning point) the
/// one-point steps degrade and the root of the quadratic model, 2D/(p + √(p² + 2qD)), is used
/// instead; Halley's step 2Dp/(2p² + Dq) and Newton's D/p are the fallbacks where the
/// Householder denominator has the wrong sign.
#[inline(always)]
fn start<T: Real>(a: T, p: T, q: T, d: T, lo: T, hi: T) -> T {
    let zero = T::zero();
    let two = T::one() + T::one();
    let three = two + T::one();
    let six = three + three;
    let den = two * p * p + d * q;
    let den3 = six * p * p * p + six * d * p * q - a * q * d * d;
    let x = if p > zero && p * p < two * q * d {
        // Root of the quadratic model, then one Newton step on the quartic Taylor model
        // −D + pΔ + qΔ²/2 − aqΔ³/6 + a²qΔ⁴/24 (no exponential), which the quadratic one is
        // too coarse for this close to a turning point.
        let x2 = two * d / (p + (p * p + two * q * d).sqrt_l());
        let ax = a * x2;
        let half = T::c(0.5);
        let m = q * x2 * x2 * (half - ax * (T::c(1.0 / 6.0) - ax * T::c(1.0 / 24.0)));
        let t = p * x2 + m - d;
        let dt = p + q * x2 * (T::one() - ax * (half - ax * T::c(1.0 / 6.0)));
        if dt > zero {
            x2 - t / dt
        } else {
            x2
        }
    } else if den3 * p > zero {
        d * (six * p * p + three * d * q) / den3
    } else if den > zero {
        two * d * p / den
    } else {
        d / p
    };
    if x >= lo && x <= hi {
        x
    } else {
        lo
    }
}

/// Whether a Halley step of size `step` to `next` (h' = `slope`, h'' = `curv` at its start)
/// has landed on the root to working precision: its leading-order error K·step³,
/// K = h''²/(4h'²) + a·|h''/(6h')|, is below 2ε(1 + Δ + |τ0|), the rounding of the τ0 + s·Δ
/// the caller forms (see `solve`). Compared without divisions.
#[inline(always)]
fn lands<T: Real>(a: T, slope: T, curv: T, step: T, next: T, tau0: T) -> bool {
    let two = T::one() + T::one();
    let k_num = curv * curv / (two * two) + a * (curv * slope).abs() * T::c(1.0 / 6.0);
    k_num * step * step * step
        <= T::default_epsilon() * two * (T::one() + next.abs() + tau0.abs()) * slope * slope
}

/// Largest number of safeguarded Halley/Newton steps in [`Backlash::inverse`]. From the
/// starting points of `first_root` the first evaluation confirms the root in 98 % of the 20 s
/// closed-loop scenario's 80 000 f32 solves and the search never takes more than 3 steps; the
/// cap only bounds the worst case.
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
        w0_nm + s * self.c * delta - e * one_minus_exp_neg(self.a * delta)
    }

    /// The τ reached by the smallest monotone move of τ from `tau0_nm` (model state `w0_nm`)
    /// after which the model output equals `w_target_nm`.
    ///
    /// Right after a reversal the map is not monotone (dw/dτ starts at 2b − c < 0 for the
    /// paper's values), so the inverse may have to jump past the turning point; this is the
    /// exact, rate-independent inverse, which is stable (`docs/derivation.md` §6), unlike the naive
    /// `(w_d − δ̂)/c`.
    ///
    /// The branch in the direction of `w_target − w0` ("toward") always reaches the target;
    /// the other one ("away") only before its turning point, if it dips far enough (see
    /// `first_root`). For b ≥ 0 the toward branch is always the smaller move, so the away
    /// branch is never solved: with E'_s = s·(w₀ − c·τ₀) + (c − b)/a the two branches' E' sum
    /// to 2(c − b)/a, and after the same move Δ > 0, with m = 1 − e^{−aΔ} ≤ aΔ, the toward
    /// branch has moved w by cΔ − E'_t·m toward the target and the away branch by E'_a·m − cΔ,
    /// a difference of 2cΔ − 2(c − b)·m/a ≥ 2bΔ > 0 (also > 0 at b = 0, where m < aΔ). The
    /// toward branch is ahead all the way and reaches the target first. (In the 20 s closed-loop
    /// scenario the away branch could reach the target in 1 157 of 3 170 reversals and, solved,
    /// never won; it cost a logarithm and a bracketed solve each time.)
    ///
    /// For b < 0 both are candidates, but the away root is never below the Newton step from
    /// Δ = 0, D/h'(0) (h is convex and decreasing there, its tangent at 0 lies below it), so it
    /// is solved only when the toward root is not already smaller than that.
    pub fn inverse(&self, w0_nm: T, tau0_nm: T, w_target_nm: T) -> T {
        let dw = w_target_nm - w0_nm;
        if dw == T::zero() {
            return tau0_nm;
        }
        let toward = if dw > T::zero() { T::one() } else { -T::one() };
        // A root always exists in the direction of dw (the branch grows like c·Δ).
        let far = self.first_root(w0_nm, tau0_nm, toward, dw);
        let away = -toward;
        let near = if self.b >= T::zero() {
            None
        } else {
            // E', D < 0 and h'(0) = p of the away branch as in `first_root`: a turning point
            // (and possibly a root before it) only where p < 0, and the root is ≥ D/p.
            let e = away * (w0_nm - self.c * tau0_nm) + self.delta_bound();
            let d = away * dw;
            let p = self.c - e * self.a;
            if p < T::zero() && far.is_none_or(|f| f >= d / p) {
                self.first_root_slow(e, d, p, e * self.a * self.a, tau0_nm)
            } else {
                None
            }
        };
        let best = match (near, far) {
            (Some(n), Some(f)) => Some(if f < n { (toward, f) } else { (away, n) }),
            (None, f) => f.map(|f| (toward, f)),
            (n, None) => n.map(|n| (away, n)),
        };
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
    /// φ(Δ) = s·c·Δ − E·(1 − e^{−aΔ}), E = w₀ − c·τ₀ + s·(c − b)/a.
    ///
    /// In the sign-normalised form h(Δ) = s·(φ(Δ) − dw) = c·Δ − E'·(1 − e^{−aΔ}) − D, with
    /// E' = s·E and D = s·dw, which side has a root is decided analytically, and the solve
    /// starts close to it:
    /// - h'' = E'·a²·e^{−aΔ}: convex for E' > 0, concave for E' < 0; h has an interior minimum
    ///   (the turning point Δ*, e^{−aΔ*} = c/(E'·a)) iff E'·a > c.
    /// - D > 0 ("toward"): h(0) = −D < 0 and h → +∞, so there is exactly one root, beyond Δ* if
    ///   there is a turning point. Bounds: h(Δ) ≥ c·Δ − E' − D for E' ≥ 0, so Δ_a = (E' + D)/c
    ///   is an upper bound (and the Newton step from 0, D/h'(0), another one by convexity); for
    ///   E' < 0, h(Δ) ≥ c·Δ − D gives the upper bound D/c and Δ_a a lower one.
    /// - D < 0 ("away"): h(0) = −D > 0; a root exists only below the turning point, iff
    ///   h(Δ*) = c·Δ* − E'·(1 − c/(E'·a)) − D ≤ 0 (no exponential needed: e^{−aΔ*} is known);
    ///   h is convex and decreasing on [0, Δ*].
    ///
    /// The first version bracketed with the turning point in both cases and started at the
    /// bracket's midpoint: 5.5 Newton steps of two exponentials each per solve in the closed
    /// loop. Now the start is one Householder step of order 3 from Δ = 0 (h and its first
    /// three derivatives at 0 need no exponential), and in 98 % of the closed-loop solves the
    /// first evaluation of h confirms it (same roots up to rounding).
    ///
    /// Split for the M4F: this part (always inlined) decides the usual case, a small move on
    /// a monotone branch, with one series evaluation and no call; everything else is in the
    /// out-of-line [`Backlash::first_root_slow`], so the common path does not pay for the
    /// slow path's register saves.
    #[inline(always)]
    fn first_root(&self, w0: T, tau0: T, s: T, dw: T) -> Option<T> {
        let (a, c) = (self.a, self.c);
        let e = s * (w0 - c * tau0) + self.delta_bound(); // E' (s² = 1)
        let d = s * dw; // D
        let zero = T::zero();
        // h(0) = −D, h'(0) = p, h''(0) = q need no exponential (see `start`).
        let p = c - e * a;
        let q = e * a * a;
        if d > zero && p > zero {
            // The closed loop's usual case (a small move on, no turning point ahead): h' ≥ p > 0
            // on [0, ∞) (h' moves monotonically from p toward c), so h is increasing with
            // exactly one root, and any Δ where h is within its rounding noise is that root.
            // The start usually is: check it with one series evaluation (and at most one
            // Halley step) before building the bracket and entering the safeguarded `solve`,
            // which would start from the same point and accept it by the same tests.
            let x = start(a, p, q, d, zero, T::max_value().unwrap_or_else(T::one));
            if let Some(r) = self.try_at(e, d, x, tau0) {
                return Some(r);
            }
        }
        self.first_root_slow(e, d, p, q, tau0)
    }

    /// [`Backlash::first_root`] from E' = `e`, D = `d`, p = h'(0), q = h''(0): bracket, start
    /// and safeguarded solve for every case.
    #[inline(never)]
    fn first_root_slow(&self, e: T, d: T, p: T, q: T, tau0: T) -> Option<T> {
        let (a, c) = (self.a, self.c);
        let zero = T::zero();
        let two = T::one() + T::one();
        if d > zero {
            let guess = (e + d) / c;
            if p <= zero {
                // Turning point Δ* (e^{−aΔ*} = c/(E'·a)); h(Δ*) < −D < 0 and the root lies
                // beyond it, below Δ_a. Past Δ* the branch is exactly h(Δ* + δ) = h(Δ*) +
                // (c/a)·φ(aδ) with φ(y) = y − (1 − e^{−y}) = y²/2 − y³/6 + …, so the root is
                // y = aδ with φ(y) = R = −a·h(Δ*)/c; with s = √(2R) the reversed series
                // y ≈ s + s²/6 + s³/36 starts the solve within O(s⁴) of it (the quadratic model
                // alone, y ≈ s, was off by s²/6 and cost a second iteration more often).
                let ratio = c / (e * a);
                let dt = -ratio.ln_l() / a;
                let h_t = c * dt - e * (T::one() - ratio) - d;
                let s2 = (-(two * a * h_t) / c).sqrt_l();
                let y = s2 * (T::one() + s2 * (T::c(1.0 / 6.0) + s2 * T::c(1.0 / 36.0)));
                let x0 = dt + y / a;
                let x0 = if x0 > dt && x0 <= guess { x0 } else { guess };
                // Past Δ* h increases: the start is usually confirmed as in the fast path.
                if let Some(r) = self.try_at(e, d, x0, tau0) {
                    return Some(r);
                }
                Some(self.solve(e, d, dt, guess, x0, true, tau0))
            } else if e >= zero {
                // Convex and increasing: the Newton step from 0 overshoots, another upper bound.
                let hi = guess.min(d / p);
                Some(self.solve(e, d, zero, hi, start(a, p, q, d, zero, hi), true, tau0))
            } else {
                // Concave and increasing: D/p and Δ_a are lower bounds, D/c an upper one.
                let (lo, hi) = (guess.max(d / p).max(zero), d / c);
                Some(self.solve(e, d, lo, hi, start(a, p, q, d, lo, hi), true, tau0))
            }
        } else if p < zero {
            let ratio = c / (e * a); // e^{−aΔ*} ∈ (0, 1)
            let dt = -ratio.ln_l() / a;
            let h_t = c * dt - e * (T::one() - ratio) - d;
            if h_t > zero {
                None
            } else {
                // Convex and decreasing on [0, Δ*]: the Newton step from 0 stays below the root.
                let lo = (d / p).min(dt);
                Some(self.solve(e, d, lo, dt, start(a, p, q, d, lo, dt), false, tau0))
            }
        } else {
            None
        }
    }

    /// One evaluation of h at `x` and at most one Halley step from it, accepted only by
    /// `solve`'s tests: h within its rounding noise at `x`, or a Halley step that `lands`.
    /// The step is taken only where h' > 0 at `x` (past any turning point: h' grows with Δ
    /// wherever there is one), so it goes toward the one root beyond. `None`: the caller
    /// searches with a bracket.
    #[inline(always)]
    fn try_at(&self, e: T, d: T, x: T, tau0: T) -> Option<T> {
        let (a, c) = (self.a, self.c);
        let zero = T::zero();
        let two = T::one() + T::one();
        let m = one_minus_exp_neg(a * x);
        let g = c * x - e * m - d;
        if g.abs() <= T::default_epsilon() * (c * x + e.abs() + d.abs()) * two {
            return Some(x);
        }
        let u = T::one() - m;
        let slope = c - e * a * u;
        let curv = e * a * a * u;
        let den = two * slope * slope - g * curv;
        if !(slope > zero && den > zero) {
            return None;
        }
        let next = x - two * g * slope / den;
        let step = (next - x).abs();
        let accept = next >= zero
            && (step <= T::default_epsilon() * two * (T::one() + x)
                || lands(a, slope, curv, step, next, tau0));
        accept.then_some(next)
    }

    /// Root of the monotone h(Δ) = c·Δ − E'·(1 − e^{−aΔ}) − D (`e` = E', `d` = D) on
    /// `[lo, hi]` (bracketing guaranteed by the caller; `increasing` is h's direction there),
    /// by Halley steps from `x0` kept inside the bracket, falling back to bisection. One
    /// exponential per step: h, h' and h'' share e^{−aΔ}. Stops when the step is below
    /// 2ε·(1 + Δ) or h is within the rounding noise of its own evaluation.
    #[allow(clippy::too_many_arguments)]
    fn solve(&self, e: T, d: T, mut lo: T, mut hi: T, x0: T, increasing: bool, tau0: T) -> T {
        let (a, c) = (self.a, self.c);
        let two = T::one() + T::one();
        let mut x = x0;
        for _ in 0..MAX_ITER {
            let m = one_minus_exp_neg(a * x);
            let u = T::one() - m;
            let g = c * x - e * m - d;
            // At the rounding-noise floor of g's evaluation x is a root to working precision.
            let noise = T::default_epsilon() * (c * x + e.abs() + d.abs()) * two;
            if g.abs() <= noise {
                return x;
            }
            if (g > T::zero()) == increasing {
                hi = x;
            } else {
                lo = x;
            }
            // Halley's step (cubic convergence; h'' = E'·a²·e^{−aΔ} costs no exponential),
            // Newton's where Halley's denominator degenerates.
            let slope = c - e * a * u;
            let curv = e * a * a * u;
            let den = two * slope * slope - g * curv;
            let halley = den != T::zero() && slope != T::zero();
            let mut next = if halley {
                x - two * g * slope / den
            } else if slope != T::zero() {
                x - g / slope
            } else {
                lo
            };
            let inside = next >= lo && next <= hi;
            if !inside {
                next = (lo + hi) / two;
            }
            let step = (next - x).abs();
            let eps2 = T::default_epsilon() * two;
            if step <= eps2 * (T::one() + x.abs()) {
                return next;
            }
            // To leading order Halley's error after a step δ is K·δ³, K = h''²/(4h'²) −
            // h'''/(6h') with h''' = −a·h''. When that is below the rounding of the result
            // τ0 + s·Δ the caller forms, the step has landed on the root to working precision,
            // and confirming it would cost another exponential for nothing (it did in 70 % of
            // the closed-loop solves: the start is off by about one ulp of τ). Compared without
            // divisions: (h''²/4 + a·|h''·h'|/6)·δ³ ≤ 2ε(1 + Δ + |τ0|)·h'². The test can only
            // pass where K·δ² ≪ 1, inside the region where the cubic model holds.
            if halley && inside && lands(a, slope, curv, step, next, tau0) {
                return next;
            }
            x = next;
        }
        x
    }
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
        // docs/derivation.md §6: right after a reversal from a saturated branch dw/dτ = 2b − c < 0.
        let k = P.delta_bound();
        let (w0, t0) = (P.c * 2.0 - k, 2.0);
        let w = P.advance(w0, t0, t0 - 1e-4);
        let slope = (w - w0) / -1e-4;
        assert!((slope - (2.0 * P.b - P.c)).abs() < 1e-3, "slope {slope}");
    }

    /// The inverse as it was before the analytic branch decision and the Halley starts
    /// (brackets from the turning point, Newton from the midpoint, two exponentials per step):
    /// the reference the new one must agree with.
    fn reference_inverse(p: &Backlash<f64>, w0: f64, tau0: f64, target: f64) -> f64 {
        fn solve(
            f: impl Fn(f64) -> f64,
            df: impl Fn(f64) -> f64,
            y: f64,
            mut lo: f64,
            mut hi: f64,
        ) -> f64 {
            let increasing = f(hi) - y > f(lo) - y;
            let mut x = (lo + hi) / 2.0;
            for _ in 0..200 {
                let g = f(x) - y;
                if g == 0.0 {
                    return x;
                }
                if (g > 0.0) == increasing {
                    hi = x;
                } else {
                    lo = x;
                }
                let mut next = x - g / df(x);
                if !(next > lo && next < hi) {
                    next = (lo + hi) / 2.0;
                }
                if (next - x).abs() <= f64::EPSILON * (1.0 + x.abs()) * 2.0 {
                    return next;
                }
                x = next;
            }
            x
        }
        let dw = target - w0;
        if dw == 0.0 {
            return tau0;
        }
        let mut best: Option<(f64, f64)> = None;
        for s in [1.0, -1.0] {
            let (a, c) = (p.a, p.c);
            let e = w0 - c * tau0 + s * p.delta_bound();
            let phi = |d: f64| s * c * d - e * (1.0 - (-a * d).exp());
            let dphi = |d: f64| s * c - e * a * (-a * d).exp();
            let ratio = s * c / (e * a);
            let turn = (e != 0.0 && ratio > 0.0 && ratio < 1.0).then(|| -ratio.ln() / a);
            let toward = dw * s > 0.0;
            let bracket = match turn {
                Some(dt) if !toward && dw.abs() <= phi(dt).abs() => Some((0.0, dt)),
                Some(dt) if toward => Some((dt, dt + (dw.abs() + phi(dt).abs()) / c + 1.0)),
                Some(_) => None,
                None if toward => Some((0.0, (dw.abs() + e.abs()) / c + 1.0)),
                None => None,
            };
            if let Some((lo, hi)) = bracket {
                let d = solve(phi, dphi, dw, lo, hi);
                if best.is_none_or(|(_, b)| d < b) {
                    best = Some((s, d));
                }
            }
        }
        best.map_or(tau0, |(s, d)| tau0 + s * d)
    }

    #[test]
    fn inverse_agrees_with_the_reference_everywhere_in_the_band() {
        // States across the whole reachable band |δ| ≤ (c − b)/a, targets from tiny to large
        // moves both ways, f64 and f32.
        let k = P.delta_bound();
        let p32 = Backlash {
            a: 1.0f32,
            b: 0.345,
            c: 3.1635,
        };
        let mut n = 0;
        for i in 0..=20 {
            let delta = -k + 2.0 * k * i as f64 / 20.0;
            for &tau0 in &[-3.0, -0.4, 0.0, 1.1, 2.5] {
                let w0 = P.c * tau0 + delta;
                for &dw in &[
                    -5.0, -1.3, -0.3, -0.02, -1e-4, -1e-7, 1e-7, 1e-4, 0.02, 0.3, 1.3, 5.0,
                ] {
                    let target = w0 + dw;
                    let t = P.inverse(w0, tau0, target);
                    let r = reference_inverse(&P, w0, tau0, target);
                    assert!(
                        (t - r).abs() <= 1e-9 * (1.0 + r.abs()),
                        "{w0} {tau0} {target}: {t} vs {r}"
                    );
                    assert!((P.advance(w0, tau0, t) - target).abs() < 1e-9);
                    for dir in [1.0, -1.0] {
                        let a = P.inverse_along(w0, tau0, target, dir);
                        // The directional inverse is the reference restricted to that side.
                        if let Some(a) = a {
                            assert!((P.advance(w0, tau0, a) - target).abs() < 1e-9);
                            assert!((a - tau0) * dir >= 0.0);
                        }
                    }
                    let t32 = p32.inverse(w0 as f32, tau0 as f32, target as f32);
                    let w32 = P.advance(w0, tau0, f64::from(t32));
                    // f32: the target is met to the f32 rounding of the inputs (|dw/dτ| ≤ c).
                    assert!(
                        (w32 - target).abs() < 2e-5 * (1.0 + target.abs()),
                        "{w0} {tau0} {target}: f32 {t32}, w {w32}"
                    );
                    n += 1;
                }
            }
        }
        assert_eq!(n, 21 * 5 * 12);
    }

    /// `inverse` skips the away branch where its root cannot be the smaller move (below the
    /// bound D/h'(0)); it must pick exactly what solving both branches picks, to the bit, in the
    /// closed loop's f32 across the band: reversals by tiny and large moves.
    #[test]
    fn skipping_the_away_branch_never_changes_the_result() {
        // The paper's b > 0 (the away branch is provably never the smaller move) and a b < 0
        // (where it can be, and the D/h'(0) bound decides whether to solve it).
        for (b, min_near_wins) in [(0.345f32, 0), (0.0, 0), (-0.4, 100)] {
            let p32 = Backlash {
                a: 1.0f32,
                b,
                c: 3.1635,
            };
            let k = p32.delta_bound();
            let (mut n, mut near_won) = (0, 0);
            for i in 0..=200 {
                let delta = -k + 2.0 * k * i as f32 / 200.0;
                for &tau0 in &[-12.9f32, -0.4, 0.0, 1.1, 3.7] {
                    let w0 = p32.c * tau0 + delta;
                    for &dw in &[1e-6f32, 3e-5, 4e-4, 2e-3, 0.011, 0.05, 0.2, 1.0, 3.0] {
                        for sign in [1.0f32, -1.0] {
                            let target = w0 + sign * dw;
                            // Both branches solved, the smaller move taken (ties: the away one).
                            let far = p32.first_root(w0, tau0, sign, target - w0);
                            let near = p32.first_root(w0, tau0, -sign, target - w0);
                            let both = match (near, far) {
                                (Some(a), Some(f)) if a <= f => {
                                    near_won += 1;
                                    tau0 - sign * a
                                }
                                (_, Some(f)) => tau0 + sign * f,
                                (a, None) => a.map_or(tau0, |a| tau0 - sign * a),
                            };
                            let got = p32.inverse(w0, tau0, target);
                            assert_eq!(
                                got.to_bits(),
                                both.to_bits(),
                                "b {b}: {w0} {tau0} {target}: {got} vs {both}"
                            );
                            n += 1;
                        }
                    }
                }
            }
            if min_near_wins == 0 {
                assert_eq!(near_won, 0, "b {b}: the away branch won {near_won} of {n}");
            } else {
                assert!(near_won >= min_near_wins, "b {b}: {near_won} of {n}");
            }
        }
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

    /// The closed loop's case: small moves continuing in one direction from states across the
    /// band, |τ0| up to 40 N·m. The f32 solve must land within a few ε of the exact root of its
    /// own (f32) inputs, wherever the branch is not flat (|dw/dτ| ≥ c/8 at the root; nearer a
    /// turning point the root is ill-conditioned in w and any solver loses digits).
    #[test]
    fn f32_small_moves_are_ulp_accurate() {
        let p32 = Backlash {
            a: 1.0f32,
            b: 0.345,
            c: 3.1635,
        };
        let k = P.delta_bound();
        let mut worst = 0.0f64;
        let mut n = 0;
        for i in 0..=40 {
            let delta = (-k + 2.0 * k * i as f64 / 40.0) as f32;
            for &tau0 in &[-37.3f32, -5.25, -0.4, 0.0, 1.1, 3.7, 12.9, 40.0] {
                let w0 = p32.c * tau0 + delta;
                for &dw in &[1e-5f32, 3e-4, 2e-3, 0.011, 0.05, 0.2] {
                    for dir in [1.0f32, -1.0] {
                        let target = w0 + dir * dw;
                        let Some(t32) = p32.inverse_along(w0, tau0, target, dir) else {
                            panic!("no root toward the target: {w0} {tau0} {target}");
                        };
                        let (w0d, t0d, tgd) = (f64::from(w0), f64::from(tau0), f64::from(target));
                        let t64 = P.inverse_along(w0d, t0d, tgd, f64::from(dir)).unwrap();
                        // Slope of the branch at the root: c − E'·a·e^{−aΔ}.
                        let s = f64::from(dir);
                        let e0 = s * (w0d - P.c * t0d) + k;
                        let h1 = P.c - e0 * P.a * (-P.a * (t64 - t0d).abs()).exp();
                        if h1.abs() < P.c / 8.0 {
                            continue;
                        }
                        // ε·|τ|, plus the f32 evaluation floor of 1 − e^{−aΔ} (absolute ε, times
                        // E', over the slope): with τ0 = 0 or near the saturated branch the root
                        // cannot be resolved finer than that with exp in f32.
                        let floor =
                            f64::from(f32::EPSILON) * (t64.abs() + t0d.abs() + e0.abs() / h1.abs());
                        let err = (f64::from(t32) - t64).abs() / floor;
                        worst = worst.max(err);
                        n += 1;
                    }
                }
            }
        }
        assert!(n > 2000, "{n} cases");
        std::println!("worst {worst} ε over {n}");
        assert!(worst <= 4.0, "worst {worst} ε");
    }
}
