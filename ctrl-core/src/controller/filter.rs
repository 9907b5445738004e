//! Step 3's command filter (τ_c, τ̇_c, τ̈_c under the jerk and rate bounds) and the torque
//! headroom that bounds its acceleration so that |u| stays within its share of u_max.

use super::*;

impl Controller {
    /// Torque headroom of joint `j`'s command filter acceleration, from step 3's H_m and the
    /// measured τ, τ̇: u is affine in τ̈_c, u = u₀ + c_u·τ̈_c (the P_τ term's slope left out,
    /// covered by the margin), so |u| ≤ f·u_max bounds τ̈_c to `[lo, hi]`; `lo > hi` (1, −1)
    /// means no bound (`Gains::u_headroom_frac` 0). Computed every step: computing it only
    /// near the limit made the worst step dearer (docs/firmware.md).
    #[inline(always)]
    pub(super) fn headroom(&self, j: usize, h_m: f32, tau: f32, tau_dot: f32) -> (f32, f32) {
        let g = &self.cfg.gains;
        if g.u_headroom_frac > 0.0 {
            let (lambda_tau, k_tau, p_tau) = (g.lambda_tau_per_s, g.k_tau, g.p_tau_nm);
            let dt = self.cfg.dt_s;
            let jm_bar = self.k.jm_bar;
            let e0 = tau - (self.tau_c_nm[j] + self.tau_c_dot_nm_s[j] * dt);
            let ed0 = tau_dot - self.tau_c_dot_nm_s[j];
            let s0 = ed0 + lambda_tau * e0;
            let u0 = h_m
                - jm_bar * lambda_tau * ed0
                - k_tau * s0
                - p_tau * sat(s0 * self.k.inv_p_tau_phi);
            let lim = g.u_headroom_frac * self.cfg.u_max_nm;
            ((-lim - u0) * self.k.inv_c_u, (lim - u0) * self.k.inv_c_u)
        } else {
            (1.0, -1.0)
        }
    }

    /// The τ_d command filter of joint `j`: its τ̈_c ([`Controller::command_filter_next`]
    /// advances (τ_c, τ̇_c) with it). Critically
    /// damped at ω_f (semi-implicit Euler; ω·dt = 0.15). With a bound A =
    /// `Gains::cmd_accel_max_nm_s2` it is the same filter for small moves (velocity target
    /// ω/2·d toward the gap d, tracked with gain 2ω), while a large move follows the braking
    /// curve √(A·|d|) (half of A kept for braking) with |τ̈_c| ≤ A, so it never overshoots;
    /// the curve takes over from |d| > 4A/ω², so the square root is only taken there. `lo` ≤
    /// `hi` bound τ̈_c further (the torque headroom); `lo` > `hi` means no such bound.
    #[cfg(test)]
    pub(super) fn command_filter_accel(&self, j: usize, tau_d: f32, lo: f32, hi: f32) -> f32 {
        self.command_filter_accel_with(j, tau_d, &self.command_filter_ahead(j), lo, hi)
    }

    /// What joint `j`'s command filter takes from its own state alone (so it is ready before
    /// the step, in [`Kinematic`]): with a jerk bound, the braking starts earlier by the
    /// distance covered while the acceleration turns around (|τ̇_c|·A/J), and τ̈_c stays within
    /// one period's jerk of its last value.
    #[inline(always)]
    pub(super) fn command_filter_ahead(&self, j: usize) -> FilterAhead {
        let g = &self.cfg.gains;
        let jerk_max = g.cmd_jerk_max_nm_s3;
        let lead = if jerk_max > 0.0 {
            self.tau_c_dot_nm_s[j].abs() * g.cmd_accel_max_nm_s2 / jerk_max
        } else {
            0.0
        };
        let prev = self.tau_c_dd_nm_s2[j];
        let jerk = self.k.jerk_step;
        FilterAhead {
            lead_nm: lead,
            brake_at_nm: self.k.brake_gap_nm + lead,
            jerk_lo: prev - jerk,
            jerk_hi: prev + jerk,
        }
    }

    /// [`Controller::command_filter_accel`] with the part `ahead` of
    /// [`Controller::command_filter_ahead`].
    pub(super) fn command_filter_accel_with(
        &self,
        j: usize,
        tau_d: f32,
        ahead: &FilterAhead,
        lo: f32,
        hi: f32,
    ) -> f32 {
        let g = &self.cfg.gains;
        let wf = g.cmd_filter_rad_s;
        let d = tau_d - self.tau_c_nm[j];
        let v = self.tau_c_dot_nm_s[j];
        if g.cmd_accel_max_nm_s2 > 0.0 {
            let am = g.cmd_accel_max_nm_s2;
            let v_star = if d.abs() > ahead.brake_at_nm {
                let b = (am * (d.abs() - ahead.lead_nm)).sqrt_l();
                if d < 0.0 {
                    -b
                } else {
                    b
                }
            } else {
                0.5 * wf * d
            };
            let mut a = clamp(2.0 * wf * (v_star - v), -am, am);
            if self.k.jerk_step > 0.0 {
                a = clamp(a, ahead.jerk_lo, ahead.jerk_hi);
            }
            if lo <= hi {
                clamp(a, lo, hi)
            } else {
                a
            }
        } else {
            wf * wf * d - 2.0 * wf * v
        }
    }

    /// (τ_c, τ̇_c) of joint `j` after one period at τ̈_c = `tau_c_dd` (semi-implicit Euler),
    /// without storing them.
    #[inline(always)]
    pub(super) fn command_filter_next(&self, j: usize, tau_c_dd: f32) -> (f32, f32) {
        let dt = self.cfg.dt_s;
        let v = self.tau_c_dot_nm_s[j] + tau_c_dd * dt;
        (self.tau_c_nm[j] + v * dt, v)
    }
}
