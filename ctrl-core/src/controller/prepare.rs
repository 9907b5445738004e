//! The work of a step that needs no force measurement, done as each arm's `JointState` arrives
//! ([`Controller::prepare_arm`]): the arm's terms, its motor observers and, once both arms are
//! in, the force-free part of the three steps; used by the step only for exactly the same bits.

use super::*;

impl Controller {
    /// Does the part of the coming step that depends on arm `k`'s joint sample alone (the
    /// arm's kinematic and dynamic terms, its motors' observers and the hysteresis observer
    /// of its joints), so that the step, run when the last frame of the sensor set arrives,
    /// has less left to do. The node calls it when the arm's `JointState` arrives, before the
    /// `Forces` frame that completes the set: the work is done while the rest of the set is
    /// still on the bus. Once both arms are prepared, everything else that needs no force
    /// measurement is done too (`prepare_step`: the object observer, the link
    /// velocities, `kinematic`, and before the first step the start's
    /// force-free part, for the step at `t_us`).
    ///
    /// A hint, never a change of result: the step uses the prepared work only where its
    /// measurement holds bit for bit the same q, q̇ and q_m for that arm, computes it itself
    /// otherwise, and forgets what was prepared. A step's output is the same whether this was
    /// called, called with other data, called twice, or not at all (tested).
    ///
    /// # Panics
    /// If `k > 1`.
    pub fn prepare_arm(&mut self, k: usize, raw: &ArmSample, t_us: u64) {
        self.arm_work(k, raw, t_us);
        self.prep[k].key = Some(sample_key(
            raw.q_rad,
            raw.qd_rad_s,
            raw.qm_rad,
            raw.qmd_rad_s,
        ));
        self.kin_key = None;
        let (a, b) = (&self.prep[0], &self.prep[1]);
        if a.key.is_some() && b.key.is_some() && a.regular && b.regular {
            self.prepare_step(t_us);
            self.kin_key = Some(t_us);
        }
    }

    /// Arm `k`'s share of the step at `t_us` from its raw joint sample, written where the step
    /// reads it: the sample as the law uses it (motor angles and velocities from their
    /// observers, [`Controller::observe_motors`]), the observers corrected by it, the hysteresis
    /// observer of its joints advanced to its τ (once started) in `prep[k]`, and the arm's
    /// terms in `arms[k]` (with the observers, without the velocity terms: those wait for the
    /// object's velocity, [`Controller::prepare_step`]). Leaves `prep[k].key` alone.
    ///
    /// Out of line: one copy serves `prepare_arm` and the step's own fallback.
    #[inline(never)]
    pub(super) fn arm_work(&mut self, k: usize, raw: &ArmSample, t_us: u64) {
        let km = self.cfg.km_nm_rad;
        let observe = self.cfg.estimator.observe;
        let (s, motor) = self.observe_motors(k, raw, t_us);
        let qd = if observe {
            Vector2::zeros()
        } else {
            Vector2::new(s.qd_rad_s[0], s.qd_rad_s[1])
        };
        let terms = self.cfg.arms[k].terms(
            &Vector2::new(s.q_rad[0], s.q_rad[1]),
            &qd,
            self.cfg.object.g_m_s2,
        );
        // The same expressions as in `observe`, so the same bits.
        let w_hat_nm = self.started.then(|| {
            let mut w = [0.0f32; 2];
            let mut t = [0.0f32; 2];
            for i in 0..2 {
                let j = 2 * k + i;
                (w[i], t[i]) = self.observe_joint(j, km * (s.qm_rad[i] - s.q_rad[i]));
            }
            (w, t)
        });
        // Field by field: a whole `Prepared` built and moved in is a `memcpy` call on the M4F.
        let p = &mut self.prep[k];
        p.sample = s;
        p.regular = terms.is_some();
        p.w_hat_nm = w_hat_nm;
        p.motor = motor;
        p.t_us = t_us;
        if let Some(t) = terms {
            self.arms[k] = t;
        }
    }

    /// The force-free rest of the step at `t_us`, once both arms' shares are in `prep` and
    /// `arms` (both regular): the object observer corrected by both wrists and the link
    /// velocities from it (with the observers), τ and τ̇, before the first step the start's
    /// force-free part ([`Controller::start_motion`]), and [`Controller::kinematic`] into
    /// `kin`. Done by [`Controller::prepare_arm`] once both arms are in, or by the step.
    #[inline(never)]
    pub(super) fn prepare_step(&mut self, t_us: u64) {
        let km = self.cfg.km_nm_rad;
        let observe = self.cfg.estimator.observe;
        if observe {
            let ex = self.observe_object(t_us);
            let qd0 = self.complete_terms(0, ex.v);
            let qd1 = self.complete_terms(1, ex.v);
            self.prep[0].sample.qd_rad_s = qd0;
            self.prep[1].sample.qd_rad_s = qd1;
            self.prep_x = ex;
        }
        let (s0, s1) = (&self.prep[0].sample, &self.prep[1].sample);
        let mut tau = [0.0f32; 4];
        let mut tau_dot = [0.0f32; 4];
        for (k, s) in [s0, s1].into_iter().enumerate() {
            for i in 0..2 {
                tau[2 * k + i] = km * (s.qm_rad[i] - s.q_rad[i]);
                tau_dot[2 * k + i] = km * (s.qmd_rad_s[i] - s.qd_rad_s[i]);
            }
        }
        let qd0 = Vector2::new(s0.qd_rad_s[0], s0.qd_rad_s[1]);
        // The object where the law sees it: the object observer's x1 (both wrists), or arm
        // 1's wrist.
        let x = if observe {
            self.cfg.object.position_with(&self.k.con, self.prep_x.x)
        } else {
            wrist(&self.cfg.arms[0], &self.arms[0])
        };
        if !self.started {
            self.start_motion(t_us, x[0], &tau);
        }
        self.kinematic(x, qd0, t_us, &tau, &tau_dot);
    }

    /// Periods the plant ran since the observers' prediction without a step (a sensor set
    /// that did not arrive, the torque held), at most [`MAX_MISSED_PERIODS`].
    #[inline(always)]
    pub(super) fn missed_periods(&self, t_us: u64) -> u32 {
        let Some(t0) = self.eso_t_us else { return 0 };
        let dt = self.k.dt_us;
        let n = (t_us.saturating_sub(t0) + dt / 2) / dt;
        n.min(u64::from(MAX_MISSED_PERIODS)) as u32
    }

    /// Arm `k`'s sample with its motor angles and velocities from the motor observers
    /// (`EstimatorConfig::observe`; predicted for this step by [`Controller::after_step`],
    /// and over any period without a step since, with their model accelerations held), and
    /// those observers corrected by the raw sample. Without `observe` the raw sample. Before
    /// the first step the observers start at rest on the sample.
    #[inline(always)]
    pub(super) fn observe_motors(
        &self,
        k: usize,
        raw: &ArmSample,
        t_us: u64,
    ) -> (ArmSample, [Eso; 2]) {
        let mut est = [Eso::at_rest(0.0); 2];
        if !self.cfg.estimator.observe {
            return (*raw, est);
        }
        let started = self.eso_t_us.is_some();
        let missed = self.missed_periods(t_us);
        let mut out = *raw;
        for i in 0..2 {
            let j = 2 * k + i;
            let mut m = if started {
                self.eso_motor[j]
            } else {
                Eso::at_rest(raw.qm_rad[i])
            };
            for _ in 0..missed {
                m.predict(&self.k.eso_motor, self.eso_acc_motor[j]);
            }
            let m = m.corrected(&self.k.eso_motor, raw.qm_rad[i]);
            out.qm_rad[i] = m.x;
            out.qmd_rad_s[i] = m.v;
            est[i] = m;
        }
        (out, est)
    }

    /// The object observer corrected by x1 as both wrists measure it (the mean of the two
    /// forward kinematics, from the arms' pose terms in `arms`).
    #[inline(always)]
    pub(super) fn observe_object(&self, t_us: u64) -> Eso {
        let (a, b) = (&self.arms[0], &self.arms[1]);
        let x1 = 0.5 * (wrist(&self.cfg.arms[0], a)[0] + wrist(&self.cfg.arms[1], b)[0]);
        if self.eso_t_us.is_none() {
            return Eso::at_rest(x1);
        }
        let mut e = self.eso_x;
        for _ in 0..self.missed_periods(t_us) {
            e.predict(&self.k.eso_link, self.eso_acc_x);
        }
        e.corrected(&self.k.eso_link, x1)
    }

    /// Arm `k`'s link velocities for an object velocity `xd1` (q̇ = J⁻¹ h ẋ1: both grasps
    /// rigid, the object on the line), with the velocity terms of `arms[k]` set for them
    /// (they depend on its pose terms only, so setting them again is harmless).
    #[inline(always)]
    pub(super) fn complete_terms(&mut self, k: usize, xd1: f32) -> [f32; 2] {
        let h = self.k.con.h;
        let m2 = self.cfg.arms[k].m2_kg;
        let t = &mut self.arms[k];
        let qd = t.j_inv * (h * xd1);
        (t.c_qd, t.jd_qd) = t.velocity_terms(m2, &qd);
        [qd[0], qd[1]]
    }

    /// The hysteresis observer of joint `j` advanced to the transmission torque `tau` through
    /// the play of `EstimatorConfig::tau_play_nm` ([`play`]): (ŵ, the τ it was advanced to).
    #[inline(always)]
    pub(super) fn observe_joint(&self, j: usize, tau: f32) -> (f32, f32) {
        let t = play(self.tau_obs_nm[j], tau, self.cfg.estimator.tau_play_nm);
        let w = self
            .cfg
            .hysteresis
            .advance(self.w_hat_nm[j], self.tau_obs_nm[j], t);
        (w, t)
    }

    /// Whether arm `k`'s prepared work was done for the measurement `m`.
    #[inline(always)]
    pub(super) fn prepared_for(&self, k: usize, m: &Measurement) -> bool {
        let (a, b) = (2 * k, 2 * k + 1);
        let Some(key) = self.prep[k].key else {
            return false;
        };
        if self.prep[k].t_us != m.t_us {
            return false;
        }
        // Word by word, not `key == now`: the array comparison is a `memcmp` call on the M4F
        // (docs/firmware.md). With the observers
        // the prepared work depends on q and q_m only (the motors' velocities come from their
        // observers, the links' from the object observer), so the measured q̇ and q̇_m are not
        // compared then.
        let now = sample_key(
            [m.q_rad[a], m.q_rad[b]],
            [m.qd_rad_s[a], m.qd_rad_s[b]],
            [m.qm_rad[a], m.qm_rad[b]],
            [m.qmd_rad_s[a], m.qmd_rad_s[b]],
        );
        let mut diff = 0u32;
        for i in 0..4 {
            diff |= key[i] ^ now[i];
        }
        if !self.cfg.estimator.observe {
            for i in 4..8 {
                diff |= key[i] ^ now[i];
            }
        }
        diff == 0
    }
}
