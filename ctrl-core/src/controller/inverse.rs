//! Step 2's hysteresis inverse: the exact inverse of the backlash model, with its reversal
//! decision taken on the command's rate through the play.

use super::*;

impl Controller {
    /// τ_d for one joint from the exact backlash inverse, keeping the direction of motion
    /// `tau_dir` unless w_d lies more than `band` beyond ŵ against it (then the smallest move
    /// in either direction, and `tau_dir` follows it).
    pub(super) fn invert_hysteresis(
        h: &Backlash<f32>,
        w_hat: f32,
        tau_dir: &mut f32,
        tau: f32,
        w_d: f32,
        band: f32,
    ) -> f32 {
        let dir = *tau_dir;
        let dw = w_d - w_hat;
        if dw * dir >= 0.0 {
            // On the way: continue in the same direction (a root always exists there).
            return h.inverse_along(w_hat, tau, w_d, dir).unwrap_or(tau);
        }
        if dw.abs() <= band {
            return tau;
        }
        let tau_d = h.inverse(w_hat, tau, w_d);
        if tau_d != tau {
            *tau_dir = if tau_d > tau { 1.0 } else { -1.0 };
        }
        tau_d
    }

    /// τ_d for joint `j` by the reversal rule of `Gains::reversal_rate_nm_s`: the direction of
    /// τ_d reverses only when the filtered command rate ẇ_d points against it by more than
    /// the threshold; along the direction the exact inverse, and while w_d lies behind ŵ
    /// without such a reversal, the last result held.
    pub(super) fn invert_by_command_rate(&mut self, j: usize, tau: f32, w_d: f32) -> f32 {
        let g = &self.cfg.gains;
        let prev = self.w_d_prev_nm[j];
        self.w_d_prev_nm[j] = w_d;
        if prev.is_finite() {
            let raw = (w_d - prev) * self.k.inv_dt;
            self.w_d_rate_nm_s[j] += self.k.a_wd_rate * (raw - self.w_d_rate_nm_s[j]);
        }
        if self.w_d_rate_nm_s[j] * self.tau_dir[j] < -g.reversal_rate_nm_s {
            self.tau_dir[j] = -self.tau_dir[j];
            self.tau_dir_new[j] = true;
        }
        let dir = self.tau_dir[j];
        let w_hat = self.w_hat_nm[j];
        if (w_d - w_hat) * dir >= 0.0 {
            let next = self
                .cfg
                .hysteresis
                .inverse_along(w_hat, tau, w_d, dir)
                .unwrap_or(tau);
            // Between reversals τ_d moves one way only: a step back would be a reversal of
            // the transmission too small to move w the right way (the backlash map moves it
            // the wrong way first), and measurement noise made such steps every cycle.
            if !self.cfg.gains.inverse_ratchet
                || (next - self.tau_inv_nm[j]) * dir > 0.0
                || self.tau_dir_new[j]
            {
                self.tau_inv_nm[j] = next;
                self.tau_dir_new[j] = false;
            }
        }
        self.tau_inv_nm[j]
    }
}
