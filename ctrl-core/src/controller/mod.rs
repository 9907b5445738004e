//! The paper's three-step controller (Section 3), as implemented (docs/derivation.md lists
//! every deviation from the paper's algebra and why):
//!
//! 1. **w_d** (eq. 39): the object's sliding surface `s = ė + Λ1·e + k_I·∫e`, the adaptive
//!    robust term `ρ̂ = (â0 + â1‖x‖ + â2‖ẋ‖²)·sat(s/φ)` with law (42) (dead zone at the boundary
//!    layer, projection onto `[0, â_max]`), the commanded object acceleration
//!    `ẍ1_c = ẍ1r − Λ1·ė − k_I·e − K·s − ρ̂`, the contact force `λ_c = λ_d − k_λ·∫e_λ`, the
//!    internal force `f_c = f_d − K_FI·∫e_FI` (integral form, `docs/derivation.md` §6), all mapped to link
//!    torques by the nominal closed-chain inverse dynamics.
//! 2. **τ_d** (eq. 40): the exact inverse of the backlash model run as an observer on the
//!    measured τ, minus the robust term `Γ·sat(J⁻¹h·s/φ_Γ)`; without compensation `τ_d = w_d`.
//! 3. **u** (eq. 41): τ_d passes a 2nd-order command filter that supplies τ̇_d and τ̈_d; then
//!    `u = J̄_m·v̇_τ + ĥ_m − K_τ·s_τ − P_τ·sat(s_τ/φ_τ)` with `s_τ = ė_τ + Λ_τ·e_τ`,
//!    `v̇_τ = τ̈_d − Λ_τ·ė_τ`, `J̄_m = J_m/K_m`, `ĥ_m = J_m·q̈̂ + τ`; saturated to `±u_max`.
//!
//! Here: the controller's state and its step. Beside it: `config` (gains, estimator settings,
//! the nominal model), `prepare` (the force-free work done as each arm's JointState arrives,
//! and the observers), `inverse` (step 2's hysteresis inverse and its reversal decision),
//! `filter` (step 3's command filter and its torque headroom), `tests`.

// Joint loops index several per-joint arrays at once (j = 2k + i mirrors the math's arm k,
// joint i); iterator zips over four arrays would hide that.
#![allow(clippy::needless_range_loop)]

use crate::api::{ArmSample, ControlOutput, Measurement, ModelFault, Telemetry};
use crate::estimator::{play, Eso, EsoGains};
use crate::hysteresis::Backlash;
use crate::model::{
    chain_forward_with, chain_inverse_from, chain_inverse_motion, internal_force, ArmParams,
    ArmTerms, Constraint, ObjectParams,
};
use crate::real::Real;
use crate::trajectory::{blended, PhaseClock, RefSample, Sinusoid};
use nalgebra::{Matrix2, Vector2};

mod config;
mod filter;
mod inverse;
mod prepare;
#[cfg(test)]
mod tests;

pub use config::*;

/// Saturation to [−1, 1], the boundary-layer replacement of sgn.
fn sat(x: f32) -> f32 {
    clamp(x, -1.0, 1.0)
}

/// `x` limited to [lo, hi] (`lo ≤ hi` MUST hold: the configuration's bounds). `f32::clamp`
/// without its `lo ≤ hi` assertion and panic path, which cost ~10 instructions per call on
/// the M4F for bounds that are not compile-time constants; same results (NaN stays NaN).
fn clamp(x: f32, lo: f32, hi: f32) -> f32 {
    if x < lo {
        lo
    } else if x > hi {
        hi
    } else {
        x
    }
}

/// Constants of the step derived from the configuration once, in [`Controller::new`]: the
/// reciprocals of the boundary layers (a multiplication per joint instead of a division, 14
/// cycles each on the M4F), J̄_m, the ramp rate and the constraint's directions h and n (a
/// `tan` and a `sincos`).
#[derive(Clone, Copy, Debug)]
struct Derived {
    inv_phi: f32,
    inv_gamma_phi: f32,
    inv_p_tau_phi: f32,
    jm_bar: f32,
    ramp: f32,
    con: Constraint<f32>,
    inv_dt: f32,
    inv_c_u: f32,
    adapt_deadzone: f32,
    a_wd_rate: f32,
    a_dob: f32,
    inv_dob_tau: f32,
    a_dob2: f32,
    brake_gap_nm: f32,
    /// The command filter's largest change of τ̈_c in one period (`cmd_jerk_max_nm_s3 · dt`).
    jerk_step: f32,
    eso_motor: EsoGains,
    eso_link: EsoGains,
    inv_jm: f32,
    /// 1/(m0 hᵀh): the object equation's ẍ1 per newton along h.
    inv_m0_hh: f32,
    /// The control period in µs, and the trajectory's phase clock.
    dt_us: u64,
    phase: PhaseClock,
    /// Coefficient of the low-pass on the object equation's ẍ1.
    a_force: f32,
}

impl Derived {
    fn new(cfg: &ControllerConfig) -> Self {
        let g = &cfg.gains;
        Self {
            inv_phi: 1.0 / g.phi_m_s,
            inv_gamma_phi: 1.0 / g.gamma_phi_rad_s,
            inv_p_tau_phi: 1.0 / g.p_tau_phi_nm_s,
            jm_bar: cfg.jm_kg_m2 / cfg.km_nm_rad,
            ramp: if cfg.comp_ramp_s > 0.0 {
                cfg.dt_s / cfg.comp_ramp_s
            } else {
                1.0
            },
            con: cfg.object.constraint(),
            inv_dt: 1.0 / cfg.dt_s,
            // ∂u/∂τ̈_c of step 3: J̄_m directly, (K_τ + J̄_m·Λ_τ)·dt through τ̇_c and K_τ·Λ_τ·dt²
            // through τ_c.
            inv_c_u: {
                let jm_bar = cfg.jm_kg_m2 / cfg.km_nm_rad;
                let dt = cfg.dt_s;
                1.0 / (jm_bar
                    + (g.k_tau + jm_bar * g.lambda_tau_per_s) * dt
                    + g.k_tau * g.lambda_tau_per_s * dt * dt)
            },
            adapt_deadzone: if g.adapt_deadzone_m_s > 0.0 {
                g.adapt_deadzone_m_s
            } else {
                g.phi_m_s
            },
            a_wd_rate: cfg.dt_s / (g.wd_rate_tau_s + cfg.dt_s),
            a_dob: cfg.dt_s / (g.dob_tau_s + cfg.dt_s),
            inv_dob_tau: 1.0 / (g.dob_tau_s + cfg.dt_s),
            a_dob2: if g.dob_second_order {
                cfg.dt_s / (0.5 * g.dob_tau_s + cfg.dt_s)
            } else {
                0.0
            },
            // Where √(A·|d|) falls below the linear target ω/2·|d|.
            brake_gap_nm: 4.0 * g.cmd_accel_max_nm_s2 / (g.cmd_filter_rad_s * g.cmd_filter_rad_s),
            jerk_step: g.cmd_jerk_max_nm_s3 * cfg.dt_s,
            eso_motor: EsoGains::new(cfg.estimator.motor_rad_s, cfg.dt_s),
            eso_link: EsoGains::new(cfg.estimator.link_rad_s, cfg.dt_s),
            inv_jm: 1.0 / cfg.jm_kg_m2,
            a_force: if cfg.estimator.force_filter_hz > 0.0 {
                1.0 - (-2.0 * core::f32::consts::PI * cfg.estimator.force_filter_hz * cfg.dt_s)
                    .exp_l()
            } else {
                1.0
            },
            dt_us: (cfg.dt_s * 1e6 + 0.5) as u64,
            phase: PhaseClock::new(cfg.trajectory.omega_rad_s),
            inv_m0_hh: {
                let h = cfg.object.constraint().h;
                1.0 / (cfg.object.m0_kg * h.norm_squared())
            },
        }
    }
}

/// Terms of no arm (`Controller::arms` before the first sample).
const ARM_TERMS_ZERO: ArmTerms<f32> = ArmTerms {
    j: Matrix2::new(0.0, 0.0, 0.0, 0.0),
    j_inv: Matrix2::new(0.0, 0.0, 0.0, 0.0),
    d: Matrix2::new(0.0, 0.0, 0.0, 0.0),
    c_qd: Vector2::new(0.0, 0.0),
    g: Vector2::new(0.0, 0.0),
    jd_qd: Vector2::new(0.0, 0.0),
};

/// Wrist position from the arm's terms: the first column of J_e is (−(y − y_b), x − x_b), so
/// forward kinematics needs no trigonometry of its own.
fn wrist(arm: &ArmParams<f32>, t: &ArmTerms<f32>) -> Vector2<f32> {
    Vector2::new(arm.base_m[0] + t.j[(1, 0)], arm.base_m[1] - t.j[(0, 0)])
}

/// One arm's share of the coming step ([`Controller::arm_work`]): done ahead from its joint
/// sample ([`Controller::prepare_arm`]) or by the step itself. The arm's terms are in
/// `Controller::arms`, where the step reads them.
#[derive(Clone, Copy, Debug)]
struct Prepared {
    /// Bit patterns of the sample (q, q̇, q_m, q̇_m) the work below was done for ahead; `None`:
    /// nothing prepared (or already used: every step clears it).
    key: Option<[u32; 8]>,
    /// The sample as the law uses it (motors from their observers, link velocities from the
    /// object observer once both arms are in).
    sample: ArmSample,
    /// Whether the arm's terms (`Controller::arms`) could be built: `false` where the Jacobian
    /// is singular.
    regular: bool,
    /// The hysteresis observer of the arm's joints advanced to the sample's τ (and the τ it
    /// was advanced to); `None` before the first step (whose start sets ŵ from the static
    /// state instead).
    w_hat_nm: Option<([f32; 2], [f32; 2])>,
    /// The arm's motor observers corrected by the sample.
    motor: [Eso; 2],
    /// The time (µs) the work was done for (the observers' prediction depends on it).
    t_us: u64,
}

impl Prepared {
    const NONE: Self = Self {
        key: None,
        sample: ArmSample {
            q_rad: [0.0; 2],
            qd_rad_s: [0.0; 2],
            qm_rad: [0.0; 2],
            qmd_rad_s: [0.0; 2],
        },
        regular: false,
        w_hat_nm: None,
        motor: [Eso::at_rest(0.0); 2],
        t_us: 0,
    };
}

/// An arm's sample as bit patterns (a bit-for-bit match,
/// so that a step with prepared work gives the same output as one without): q and q_m first,
/// the words the prepared work depends on with the observers ([`Controller::prepared_for`]).
#[inline(always)]
fn sample_key(q: [f32; 2], qd: [f32; 2], qm: [f32; 2], qmd: [f32; 2]) -> [u32; 8] {
    [
        q[0].to_bits(),
        q[1].to_bits(),
        qm[0].to_bits(),
        qm[1].to_bits(),
        qd[0].to_bits(),
        qd[1].to_bits(),
        qmd[0].to_bits(),
        qmd[1].to_bits(),
    ]
}

/// Everything of a step that needs no force measurement ([`Controller::kinematic`]): step 1
/// up to the force loops, and what steps 2 and 3 and the disturbance observer take from it per
/// arm. With both arms' samples and the time it can be done ahead of the `Forces` frame.
#[derive(Clone, Copy, Debug)]
struct Kinematic {
    /// The transmission torques τ = K_m·(q_m − q) and their rates τ̇ of the step's sample.
    tau_nm: [f32; 4],
    tau_dot_nm_s: [f32; 4],
    /// Object position and velocity (arm 1's wrist).
    x: Vector2<f32>,
    xd: Vector2<f32>,
    /// The trajectory's own sample.
    target: RefSample<f32>,
    /// Position error against the blended reference.
    e: f32,
    /// Commanded object acceleration.
    x1dd_c: f32,
    /// ∫e and â after this step (the step stores them).
    e_int_m_s: f32,
    a_hat: [f32; 3],
    /// Per joint, step 2's robust term Γ·sat(σ/φ_Γ), σ = J⁻¹·h·s.
    robust_nm: [f32; 4],
    /// Per arm, the closed-chain inverse dynamics' part that needs no force (D q̈ + C q̇ + G at
    /// ẍ1_c, [`chain_inverse_motion`]).
    w_motion_nm: [Vector2<f32>; 2],
    /// Per joint, step 3's H_m = J_m·q̈ + τ (q̈ = J⁻¹·(h·ẍ1_c − J̇q̇)) and the bounds of the
    /// command filter's τ̈_c from the torque headroom ([`Controller::headroom`]).
    h_m_nm: [f32; 4],
    bounds: [(f32, f32); 4],
    /// Per joint, what the command filter takes from its state ([`Controller::command_filter_ahead`]).
    filter: [FilterAhead; 4],
    /// The disturbance observer's filtered ẋ1 after this step, and per arm its model
    /// D·q̈_est + C q̇ + G without the Jᵀ F_e term (zeros when the observer is off).
    dob_v_m_s: f32,
    dob_model_nm: [Vector2<f32>; 2],
}

impl Kinematic {
    const ZERO: Self = Self {
        tau_nm: [0.0; 4],
        tau_dot_nm_s: [0.0; 4],
        x: Vector2::new(0.0, 0.0),
        xd: Vector2::new(0.0, 0.0),
        target: RefSample {
            x_m: 0.0,
            xd_m_s: 0.0,
            xdd_m_s2: 0.0,
        },
        e: 0.0,
        x1dd_c: 0.0,
        e_int_m_s: 0.0,
        a_hat: [0.0; 3],
        robust_nm: [0.0; 4],
        w_motion_nm: [Vector2::new(0.0, 0.0); 2],
        h_m_nm: [0.0; 4],
        bounds: [(0.0, 0.0); 4],
        filter: [FilterAhead::ZERO; 4],
        dob_v_m_s: 0.0,
        dob_model_nm: [Vector2::new(0.0, 0.0); 2],
    };
}

/// What a joint's command filter takes from its own state ([`Controller::command_filter_ahead`]).
#[derive(Clone, Copy, Debug)]
struct FilterAhead {
    /// |τ̇_c|·A/J: how much earlier the braking starts (0 without a jerk bound).
    lead_nm: f32,
    /// The gap beyond which the braking curve takes over (4A/ω² + the lead).
    brake_at_nm: f32,
    /// τ̈_c within one period's jerk of its last value (with a jerk bound).
    jerk_lo: f32,
    jerk_hi: f32,
}

impl FilterAhead {
    const ZERO: Self = Self {
        lead_nm: 0.0,
        brake_at_nm: 0.0,
        jerk_lo: 0.0,
        jerk_hi: 0.0,
    };
}

/// What step 1 ([`Controller::link_torque`]) adds to the step's [`Kinematic`] part for steps
/// 2 and 3 and the output.
#[derive(Clone, Copy, Debug)]
struct LinkTorque {
    /// Force errors: λ − λ_d and arm 1's internal force minus F_Id.
    e_lambda: f32,
    e_f: Vector2<f32>,
    /// Desired link torques per arm.
    w_d: [Vector2<f32>; 2],
}

/// The controller: all its state lives here, owned by the caller.
#[derive(Clone, Debug)]
pub struct Controller {
    cfg: ControllerConfig,
    k: Derived,
    /// Compensation requested by the last command.
    compensation: bool,
    /// Blend from compensated (1) to uncompensated (0) τ_d, ramped over `comp_ramp_s`.
    comp_level: f32,
    started: bool,
    t0_us: u64,
    x1_0_m: f32,
    e_int_m_s: f32,
    lambda_int_n_s: f32,
    fi_int_n_s: [f32; 2],
    a_hat: [f32; 3],
    /// Hysteresis observer: estimated w and the τ it was last advanced to.
    w_hat_nm: [f32; 4],
    tau_obs_nm: [f32; 4],
    /// Command filter state (τ_c, τ̇_c) per joint.
    tau_c_nm: [f32; 4],
    tau_c_dot_nm_s: [f32; 4],
    /// The command filter's last τ̈_c per joint (for its jerk bound).
    tau_c_dd_nm_s2: [f32; 4],
    /// Direction (+1/−1) in which the inverse last moved τ_d, per joint.
    tau_dir: [f32; 4],
    /// Previous w_d and its filtered rate, per joint.
    w_d_prev_nm: [f32; 4],
    w_d_rate_nm_s: [f32; 4],
    /// Last inverse result per joint (held while w_d lies behind ŵ).
    tau_inv_nm: [f32; 4],
    /// The direction of joint `j` reversed and its inverse has not moved since.
    tau_dir_new: [bool; 4],
    /// Disturbance observer: filtered ẋ1 and the lumped link-torque estimate per joint.
    dob_v_m_s: f32,
    dob_f_nm: [f32; 4],
    /// The first stage of the observer's second-order filter.
    dob_stage_nm: [f32; 4],
    /// A crossing was in progress at the end of the last step.
    crossing: bool,
    /// Per arm, its share of the coming step ([`Controller::arm_work`]), done ahead by
    /// [`Controller::prepare_arm`] or by the step.
    prep: [Prepared; 2],
    /// The arms' terms of the coming step (valid where `prep[k].regular`), and after it, of
    /// the last step (what [`Controller::after_step`]'s object model uses). Built in place and
    /// read in place: a copy of the 144 bytes is a `memcpy` call on the M4F.
    arms: [ArmTerms<f32>; 2],
    /// The step's force-free part: done ahead once both arms were prepared, or by the step
    /// itself; steps 1–3 read it here (no copy of its ~140 bytes per step).
    kin: Kinematic,
    /// The time (µs) `kin` was prepared for; `None`: not prepared (or used). Valid
    /// only with both arms' [`Prepared`] matching the step's measurement (it is built from
    /// them and dropped whenever one changes, and when the states are bounded).
    kin_key: Option<u64>,
    /// The observers (motors, and the object's x1), predicted for the coming step at
    /// `eso_t_us` (`None`: not started; the first step starts them at rest on its measurement).
    eso_motor: [Eso; 4],
    eso_x: Eso,
    eso_t_us: Option<u64>,
    /// The object observer corrected by both arms' prepared samples (with `kin_key`).
    prep_x: Eso,
    /// The model accelerations the last prediction held (motor: (u − τ)/J̄_m; object: the
    /// object equation's ẍ1 or 0), held again over a period without a step.
    eso_acc_motor: [f32; 4],
    eso_acc_x: f32,
    /// The motor torques of the last step, and the τ it estimated (with the observers).
    u_last_nm: [f32; 4],
    tau_last_nm: [f32; 4],
    /// The object equation's ẍ1, low-passed (NaN before the first step).
    acc_x_filtered: f32,
    /// The last step's wrist forces, and whether its object model ([`Controller::after_step`])
    /// is still to be evaluated.
    fe_last_n: [f32; 4],
    model_due: bool,
}

impl Controller {
    /// A controller in its initial state.
    pub fn new(cfg: ControllerConfig) -> Self {
        Self {
            cfg,
            k: Derived::new(&cfg),
            compensation: true,
            comp_level: 1.0,
            started: false,
            t0_us: 0,
            x1_0_m: 0.0,
            e_int_m_s: 0.0,
            lambda_int_n_s: 0.0,
            fi_int_n_s: [0.0; 2],
            a_hat: [0.0; 3],
            w_hat_nm: [0.0; 4],
            tau_obs_nm: [0.0; 4],
            tau_c_nm: [0.0; 4],
            tau_c_dot_nm_s: [0.0; 4],
            tau_c_dd_nm_s2: [0.0; 4],
            tau_dir: [1.0; 4],
            w_d_prev_nm: [f32::NAN; 4],
            w_d_rate_nm_s: [0.0; 4],
            tau_inv_nm: [0.0; 4],
            tau_dir_new: [true; 4],
            dob_v_m_s: f32::NAN,
            dob_f_nm: [0.0; 4],
            dob_stage_nm: [0.0; 4],
            crossing: false,
            prep: [Prepared::NONE; 2],
            arms: [ARM_TERMS_ZERO; 2],
            kin: Kinematic::ZERO,
            kin_key: None,
            eso_motor: [Eso::at_rest(0.0); 4],
            eso_x: Eso::at_rest(0.0),
            eso_t_us: None,
            prep_x: Eso::at_rest(0.0),
            eso_acc_motor: [0.0; 4],
            eso_acc_x: 0.0,
            u_last_nm: [0.0; 4],
            tau_last_nm: [0.0; 4],
            acc_x_filtered: f32::NAN,
            fe_last_n: [0.0; 4],
            model_due: false,
        }
    }

    /// The configuration in effect.
    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    /// Forget all dynamic state; the next step starts a new smooth start from its measurement.
    pub fn reset(&mut self) {
        let comp = self.compensation;
        *self = Self::new(self.cfg);
        self.compensation = comp;
    }

    /// Hysteresis compensation on (paper eq. 40) or off (τ_d = w_d). Every switch, including
    /// the one to "off" at the start (the controller always starts compensated, from a
    /// hysteresis-consistent static state), is ramped over `comp_ramp_s`: an abrupt switch makes
    /// w jump to about c times the needed torque and lifts the object off (`docs/derivation.md` §6).
    pub fn set_compensation(&mut self, on: bool) {
        self.compensation = on;
    }

    /// Whether hysteresis compensation is requested.
    pub fn compensation(&self) -> bool {
        self.compensation
    }

    /// Adaptive gains â0, â1, â2.
    pub fn adaptive_gains(&self) -> [f32; 3] {
        self.a_hat
    }

    /// The start's part that needs no force measurement (done ahead by
    /// [`Controller::prepare_step`] for the first step, which then completes it with
    /// [`Controller::start_forces`]): the smooth start from `x1_m` at `t_us`, the hysteresis
    /// observer's τ and the command filter at the measured τ. Leaves `started` alone: until
    /// the first step these fields are read by nothing but the first step's force-free part,
    /// and a first step without this preparation sets them again.
    fn start_motion(&mut self, t_us: u64, x1_m: f32, tau: &[f32; 4]) {
        self.t0_us = t_us;
        self.x1_0_m = x1_m;
        self.tau_obs_nm = *tau;
        self.tau_c_nm = *tau;
        self.tau_inv_nm = *tau;
        self.tau_c_dot_nm_s = [0.0; 4];
    }

    /// First step, after [`Controller::start_motion`]: initialise the hysteresis and
    /// disturbance observers from the measured, static state (the wrist forces `fe_n`, the
    /// terms in `arms` and the measured τ).
    fn start_forces(&mut self, fe_n: &[f32; 4], tau: &[f32; 4]) {
        self.started = true;
        // At rest, w = G(q) + Jᵀ F_e (eq. 1 with q̇ = q̈ = 0), from the nominal model.
        for k in 0..2 {
            let fe = Vector2::new(fe_n[2 * k], fe_n[2 * k + 1]);
            let w = self.arms[k].g + self.arms[k].j.transpose() * fe;
            for i in 0..2 {
                let j = 2 * k + i;
                let h = &self.cfg.hysteresis;
                let mut w_hat = w[i];
                if self.cfg.gains.dob_tau_s > 0.0 {
                    // A static w that the model cannot reach from the measured τ (|w − cτ|
                    // beyond the loop's bound (c − b)/a: a K_m or c unlike the model's)
                    // is brought onto the loop; the disturbance observer starts with the
                    // difference, so w_d starts where it was.
                    let bound = h.delta_bound();
                    let delta = clamp(w_hat - h.c * tau[j], -bound, bound);
                    w_hat = h.c * tau[j] + delta;
                    self.dob_f_nm[j] = w_hat - w[i];
                    self.dob_stage_nm[j] = self.dob_f_nm[j];
                }
                self.w_hat_nm[j] = w_hat;
            }
        }
    }

    /// The link-torque disturbance observer (`Gains::dob_tau_s`): per joint
    /// f̂ ← f̂ + a·(ŵ − (D q̈ + C q̇ + G + Jᵀ F_e) − f̂), with the measured wrist forces and q̈
    /// from a filtered derivative of ẋ1 (D q̈ + C q̇ + G per arm from
    /// [`Controller::kinematic`]), added to w_d in proportion to the compensation level.
    /// `update` false holds f̂ (conditional integration).
    #[inline(always)]
    fn disturbance_observer(
        &mut self,
        fe: &[Vector2<f32>; 2],
        update: bool,
        w_d: &mut [Vector2<f32>; 2],
    ) {
        let a = self.k.a_dob;
        let a2 = self.k.a_dob2;
        for k in 0..2 {
            let model = self.kin.dob_model_nm[k] + self.arms[k].j.transpose() * fe[k];
            for i in 0..2 {
                let j = 2 * k + i;
                if update {
                    let r = self.w_hat_nm[j] - model[i];
                    if a2 > 0.0 {
                        // Two first-order stages of half the time constant each: the same
                        // bandwidth, a second-order roll-off of the measured forces' noise.
                        self.dob_stage_nm[j] += a2 * (r - self.dob_stage_nm[j]);
                        self.dob_f_nm[j] += a2 * (self.dob_stage_nm[j] - self.dob_f_nm[j]);
                    } else {
                        self.dob_f_nm[j] += a * (r - self.dob_f_nm[j]);
                    }
                }
                w_d[k][i] += self.comp_level * self.dob_f_nm[j];
            }
        }
    }

    /// One control period. No allocation; all state in `self`.
    pub fn step(&mut self, m: &Measurement) -> ControlOutput {
        let mut out = ControlOutput::default();
        self.step_into(m, &mut out);
        self.after_step();
        out
    }

    /// [`Controller::step`] writing its output into `out` (the firmware node's kept slot):
    /// no 108-byte return value to copy on the M4F.
    ///
    /// MUST be followed by [`Controller::after_step`] before the next step (`step` does it;
    /// the node does it after the torque frame is out, so the clamps, the observers' model and
    /// their prediction cost the timed step nothing).
    ///
    /// What needs no force measurement is done by `arm_work` and
    /// `prepare_step`, ahead ([`Controller::prepare_arm`]) or here; then the
    /// hysteresis observer (`observe`) and the paper's three steps, each its own
    /// function (all inlined: one body on the M4F): `link_torque` (step 1,
    /// w_d), `transmission_torque` (step 2, τ_d) and
    /// `motor_torque` (step 3, u).
    #[inline(always)]
    pub fn step_into(&mut self, raw: &Measurement, out: &mut ControlOutput) {
        // What `prepare_arm` did ahead for exactly this measurement, used once.
        let ready = [self.prepared_for(0, raw), self.prepared_for(1, raw)];
        let pre_kin = ready[0] && ready[1] && self.kin_key == Some(raw.t_us);
        self.prep[0].key = None;
        self.prep[1].key = None;
        self.kin_key = None;
        if !pre_kin {
            self.step_fallback(raw, ready);
            if !(self.prep[0].regular && self.prep[1].regular) {
                // A singular Jacobian cannot be controlled through the task space: zero
                // torque, reported as a model fault (the node latches ModelSingular instead of
                // sending the zeros as a valid command).
                *out = ControlOutput {
                    model_fault: ModelFault::Singular,
                    ..ControlOutput::default()
                };
                return;
            }
        }
        let observe = self.cfg.estimator.observe;
        let tau = self.kin.tau_nm;
        let tau_dot = self.kin.tau_dot_nm_s;
        if !self.started {
            self.start_forces(&raw.fe_n, &tau);
        }
        self.observe(&tau, [self.prep[0].w_hat_nm, self.prep[1].w_hat_nm]);
        let lt = self.link_torque(raw);
        let tau_d = self.transmission_torque(&lt);
        let (u, limited) = self.motor_torque(&tau, &tau_dot, &tau_d);
        if observe {
            // The observers' states corrected by this step's sample (in `prep` and `prep_x`)
            // become theirs, and their models are evaluated, in `after_step`.
            self.fe_last_n = raw.fe_n;
            self.model_due = true;
        }
        // Non-finite intermediate results: NaN and ±∞ propagate through one sum of the terms u
        // is built from (a saturated u can look finite when its input is not), and the measured
        // force errors, which the integrators ignore while a crossing holds them.
        let w_d = &lt.w_d;
        let kin = &self.kin;
        let mut probe = kin.x1dd_c + w_d[0][0] + w_d[0][1] + w_d[1][0] + w_d[1][1];
        probe += lt.e_lambda + lt.e_f[0] + lt.e_f[1];
        for j in 0..4 {
            probe += tau_d[j] + self.tau_c_nm[j] + self.tau_c_dot_nm_s[j];
        }
        let (e_f, target) = (lt.e_f, kin.target);
        // Field by field into the caller's slot (a whole `ControlOutput` built and moved in is
        // a `memcpy` call on the M4F).
        out.u_nm = u;
        out.telemetry = Telemetry {
            e_m: kin.x[0] - target.x_m,
            ed_m_s: kin.xd[0] - target.xd_m_s,
            e_lambda_n: lt.e_lambda,
            e_fi_n: [e_f[0], e_f[1], -e_f[0], -e_f[1]],
        };
        out.w_d_nm = [w_d[0][0], w_d[0][1], w_d[1][0], w_d[1][1]];
        out.tau_d_nm = tau_d;
        out.w_hat_nm = self.w_hat_nm;
        out.gains = self.a_hat;
        out.torque_limited = limited;
        out.e_track_m = kin.e;
        out.model_fault = if probe.is_finite() {
            ModelFault::None
        } else {
            ModelFault::NonFinite
        };
    }

    /// The step's force-free part where [`Controller::prepare_arm`] did not do it for this
    /// measurement: the share of each arm not prepared for it ([`Controller::arm_work`]), then,
    /// if both arms are regular, [`Controller::prepare_step`]. Out of line: the node's steps
    /// come prepared.
    #[inline(never)]
    fn step_fallback(&mut self, raw: &Measurement, ready: [bool; 2]) {
        for k in 0..2 {
            if !ready[k] {
                let (a, b) = (2 * k, 2 * k + 1);
                let sample = ArmSample {
                    q_rad: [raw.q_rad[a], raw.q_rad[b]],
                    qd_rad_s: [raw.qd_rad_s[a], raw.qd_rad_s[b]],
                    qm_rad: [raw.qm_rad[a], raw.qm_rad[b]],
                    qmd_rad_s: [raw.qmd_rad_s[a], raw.qmd_rad_s[b]],
                };
                self.arm_work(k, &sample, raw.t_us);
            }
        }
        if self.prep[0].regular && self.prep[1].regular {
            self.prepare_step(raw.t_us);
        }
    }

    /// The hysteresis observer: ŵ advanced along the measured τ (per arm, taken from `pre`
    /// where `prepare_arm` already advanced it for this τ).
    #[inline(always)]
    fn observe(&mut self, tau: &[f32; 4], pre: [Option<([f32; 2], [f32; 2])>; 2]) {
        for (k, pre) in pre.iter().enumerate() {
            let j = 2 * k;
            let ((w0, w1), (t0, t1)) = match pre {
                Some((w, t)) => ((w[0], w[1]), (t[0], t[1])),
                None => {
                    let (w0, t0) = self.observe_joint(j, tau[j]);
                    let (w1, t1) = self.observe_joint(j + 1, tau[j + 1]);
                    ((w0, w1), (t0, t1))
                }
            };
            self.w_hat_nm[j] = w0;
            self.w_hat_nm[j + 1] = w1;
            self.tau_obs_nm[j] = t0;
            self.tau_obs_nm[j + 1] = t1;
        }
    }

    /// The part of a step that needs no force measurement, from the arms' terms, the object's
    /// position `x` (observed, or arm 1's wrist), arm 1's q̇
    /// and the time, into `kin`, changing no other state: step 1's position loop (reference,
    /// error, sliding variable, the adaptive robust term and its adaptation law, ẍ1_c), and per
    /// arm σ, q̈ and the disturbance observer's kinematic model. What it would change (∫e, â,
    /// the observer's filtered ẋ1) goes into `kin` too; [`Controller::link_torque`] stores it.
    /// Written into `kin` field by field: a `Kinematic` returned by value and assigned is a
    /// `memcpy` call of its ~270 bytes on the M4F.
    ///
    /// Out of line: one copy serves `prepare_arm` and the step's own fallback (two inlined
    /// copies took the QEMU image over its flash budget; docs/firmware.md).
    #[inline(never)]
    fn kinematic(
        &mut self,
        x: Vector2<f32>,
        qd0: Vector2<f32>,
        t_us: u64,
        tau: &[f32; 4],
        tau_dot: &[f32; 4],
    ) {
        // Borrowed, not copied: the configuration is ~360 bytes, a memcpy of ~280 instructions
        // per step on the M4F.
        let cfg = &self.cfg;
        let g = &cfg.gains;
        let dt = cfg.dt_s;
        let arms = &self.arms;
        // Time since the start (the blend and the adaptation's start) and the trajectory's
        // phase, both from the integer time.
        let t = t_us.saturating_sub(self.t0_us) as f32 * 1e-6;
        let xd = arms[0].j * qd0;
        let target = cfg.trajectory.at_angle(self.k.phase.angle_rad(t_us));
        let r: RefSample<f32> = blended(target, self.x1_0_m, t, cfg.t_blend_s);
        let e = x[0] - r.x_m;
        let e_dot = xd[0] - r.xd_m_s;
        let s = e_dot + g.lambda1_per_s * e + g.ki_per_s2 * self.e_int_m_s;
        // Conditional integration: the integrators hold while a backlash crossing is under way.
        let e_int_m_s = if self.crossing {
            self.e_int_m_s
        } else {
            self.e_int_m_s + e * dt
        };

        // Adaptive robust term (42): regressor (1, ‖x‖, ‖ẋ‖²), dead zone `adapt_deadzone_m_s`.
        let reg = [1.0, x.norm_squared().sqrt_l(), xd.norm_squared()];
        let rho = (self.a_hat[0] * reg[0] + self.a_hat[1] * reg[1] + self.a_hat[2] * reg[2])
            * sat(s * self.k.inv_phi);
        let dz = self.k.adapt_deadzone;
        let mut a_hat = self.a_hat;
        // Law (42) outside the dead zone, with a leakage toward 0 (σ-modification), and
        // not during the smooth start, whose transient is the reference's, not an
        // uncertainty the robust term must cover.
        let growth = if s.abs() > dz && t >= cfg.t_blend_s {
            g.kappa * (s.abs() - dz) * dt
        } else {
            0.0
        };
        let keep = 1.0 - g.adapt_leak_per_s * dt;
        for k in 0..3 {
            a_hat[k] = clamp(keep * a_hat[k] + growth * reg[k], 0.0, g.a_max[k]);
        }
        let x1dd_c = r.xdd_m_s2 - g.lambda1_per_s * e_dot - g.ki_per_s2 * e - g.k_per_s * s - rho;

        let h = self.k.con.h;
        for k in 0..2 {
            let sigma = arms[k].j_inv * h * s;
            let qdd_hat = arms[k].j_inv * (h * x1dd_c - arms[k].jd_qd);
            self.kin.w_motion_nm[k] = chain_inverse_motion(&self.k.con, &arms[k], x1dd_c);
            for i in 0..2 {
                let j = 2 * k + i;
                self.kin.robust_nm[j] = g.gamma_nm * sat(sigma[i] * self.k.inv_gamma_phi);
                let h_m = cfg.jm_kg_m2 * qdd_hat[i] + tau[j];
                self.kin.h_m_nm[j] = h_m;
                self.kin.bounds[j] = self.headroom(j, h_m, tau[j], tau_dot[j]);
                self.kin.filter[j] = self.command_filter_ahead(j);
            }
        }
        // The disturbance observer's q̈ from a filtered derivative of ẋ1.
        let mut dob_v_m_s = self.dob_v_m_s;
        if g.dob_tau_s > 0.0 {
            if !dob_v_m_s.is_finite() {
                dob_v_m_s = xd[0];
            }
            let x1dd_est = (xd[0] - dob_v_m_s) * self.k.inv_dob_tau;
            dob_v_m_s += self.k.a_dob * (xd[0] - dob_v_m_s);
            for k in 0..2 {
                let t = &arms[k];
                let qdd = t.j_inv * (h * x1dd_est - t.jd_qd);
                self.kin.dob_model_nm[k] = t.d * qdd + t.c_qd + t.g;
            }
        } else {
            self.kin.dob_model_nm = [Vector2::zeros(); 2];
        }
        let k = &mut self.kin;
        k.tau_nm = *tau;
        k.tau_dot_nm_s = *tau_dot;
        k.x = x;
        k.xd = xd;
        k.target = target;
        k.e = e;
        k.x1dd_c = x1dd_c;
        k.e_int_m_s = e_int_m_s;
        k.a_hat = a_hat;
        k.dob_v_m_s = dob_v_m_s;
    }

    /// Step 1: the desired link torque w_d (paper eqs. 11, 41–42): the sliding variable s of
    /// the position loop and the adaptive robust term ([`Controller::kinematic`], whose state
    /// changes are stored here), the integral force loops, the closed chain's inverse
    /// dynamics, and the disturbance observer's estimate on top.
    #[inline(always)]
    fn link_torque(&mut self, m: &Measurement) -> LinkTorque {
        let integrate = !self.crossing;
        self.e_int_m_s = self.kin.e_int_m_s;
        self.a_hat = self.kin.a_hat;
        let cfg = &self.cfg;
        let g = &cfg.gains;
        let dt = cfg.dt_s;

        // Force loops (integral form).
        let fe = [
            Vector2::new(m.fe_n[0], m.fe_n[1]),
            Vector2::new(m.fe_n[2], m.fe_n[3]),
        ];
        let f_meas = internal_force(&fe);
        let f_d = Vector2::new(cfg.f_internal_d_n[0], cfg.f_internal_d_n[1]);
        let e_f = f_meas - f_d;
        let e_lambda = m.lambda_n - cfg.lambda_d_n;
        if integrate {
            self.lambda_int_n_s += e_lambda * dt;
            self.fi_int_n_s[0] += e_f[0] * dt;
            self.fi_int_n_s[1] += e_f[1] * dt;
        }
        let lambda_c = cfg.lambda_d_n - g.k_lambda_per_s * self.lambda_int_n_s;
        let f_c = f_d - Vector2::new(self.fi_int_n_s[0], self.fi_int_n_s[1]) * g.k_fi_per_s;
        let mut w_d = chain_inverse_from(
            &cfg.object,
            &self.k.con,
            &self.arms,
            self.kin.x1dd_c,
            lambda_c,
            f_c,
            &self.kin.w_motion_nm,
        );
        let dob_on = g.dob_tau_s > 0.0;
        // Compensation level, ramped over comp_ramp_s on every switch.
        let target_rate = if self.compensation { 1.0 } else { 0.0 };
        let ramp = self.k.ramp;
        self.comp_level += clamp(target_rate - self.comp_level, -ramp, ramp);
        if dob_on {
            self.dob_v_m_s = self.kin.dob_v_m_s;
            self.disturbance_observer(&fe, integrate, &mut w_d);
        }
        LinkTorque { e_lambda, e_f, w_d }
    }

    /// Step 2: the desired transmission torque τ_d (paper eq. 40): w_d through the inverse
    /// of the hysteresis (the reversal rule of `Gains::reversal_rate_nm_s`, or the band rule
    /// of `Gains::reversal_band_nm`), minus the robust term γ·sat(σ), blended with the
    /// uncompensated τ_d = w_d by the compensation level.
    #[inline(always)]
    fn transmission_torque(&mut self, lt: &LinkTorque) -> [f32; 4] {
        let g = &self.cfg.gains;
        let hyst = self.cfg.hysteresis;
        let (band, rev_rate) = (g.reversal_band_nm, g.reversal_rate_nm_s);
        let mut tau_d = [0.0f32; 4];
        for k in 0..2 {
            for i in 0..2 {
                let j = 2 * k + i;
                let wd = lt.w_d[k][i];
                // From the (τ, ŵ) the hysteresis observer was advanced to.
                let tau_obs = self.tau_obs_nm[j];
                let inv = if rev_rate > 0.0 {
                    self.invert_by_command_rate(j, tau_obs, wd)
                } else {
                    Self::invert_hysteresis(
                        &hyst,
                        self.w_hat_nm[j],
                        &mut self.tau_dir[j],
                        tau_obs,
                        wd,
                        band,
                    )
                };
                let comp = inv - self.kin.robust_nm[j];
                tau_d[j] = self.comp_level * comp + (1.0 - self.comp_level) * wd;
            }
        }
        tau_d
    }

    /// Step 3: the motor torque u (paper eqs. 43–45) that makes τ follow the command filter's
    /// τ_c, with the filter's acceleration bounded by the torque headroom (both from
    /// [`Controller::kinematic`]: H_m and the bounds need no force measurement); u clamped to
    /// ±u_max (`true`: a clamp was active). Also decides whether a backlash crossing is under
    /// way (`Gains::freeze_cross_nm`), which holds step 1's integrators on the next step.
    #[inline(always)]
    fn motor_torque(
        &mut self,
        tau: &[f32; 4],
        tau_dot: &[f32; 4],
        tau_d: &[f32; 4],
    ) -> ([f32; 4], bool) {
        let cfg = &self.cfg;
        let g = &cfg.gains;
        let (lambda_tau, k_tau, p_tau) = (g.lambda_tau_per_s, g.k_tau, g.p_tau_nm);
        let (u_max, freeze_cross) = (cfg.u_max_nm, g.freeze_cross_nm);
        let inv_p_tau_phi = self.k.inv_p_tau_phi;
        let mut u = [0.0f32; 4];
        let mut limited = false;
        let mut crossing = false;
        for k in 0..2 {
            for i in 0..2 {
                let j = 2 * k + i;
                let jm_bar = self.k.jm_bar;
                let h_m = self.kin.h_m_nm[j];
                // u of step 3 for a τ̈_c, with the filter state it gives.
                let u_for = |a: f32, (tc, tcd): (f32, f32)| {
                    let e_tau = tau[j] - tc;
                    let e_tau_dot = tau_dot[j] - tcd;
                    let s_tau = e_tau_dot + lambda_tau * e_tau;
                    let v_tau_dot = a - lambda_tau * e_tau_dot;
                    jm_bar * v_tau_dot + h_m - k_tau * s_tau - p_tau * sat(s_tau * inv_p_tau_phi)
                };
                let (lo, hi) = self.kin.bounds[j];
                let tau_c_dd =
                    self.command_filter_accel_with(j, tau_d[j], &self.kin.filter[j], lo, hi);
                self.tau_c_dd_nm_s2[j] = tau_c_dd;
                let next = self.command_filter_next(j, tau_c_dd);
                let raw = u_for(tau_c_dd, next);
                (self.tau_c_nm[j], self.tau_c_dot_nm_s[j]) = next;
                let clamped = clamp(raw, -u_max, u_max);
                limited |= clamped != raw;
                crossing |= (tau_d[j] - self.tau_c_nm[j]).abs() > freeze_cross;
                u[j] = clamped;
            }
        }
        self.crossing = crossing && freeze_cross > 0.0;
        self.u_last_nm = u;
        (u, limited)
    }
}

/// Most periods without a step the observers are predicted over when the next sample comes
/// (the node's watchdog latches a fault after a few; beyond this the held model is no guide).
const MAX_MISSED_PERIODS: u32 = 16;

impl Controller {
    /// The work of a step its torque does not wait for, due before the next step (the node
    /// calls it once the step's `TorqueCmd` is out; [`Controller::step`] calls it itself):
    /// the state bounds (`bound_states`) and the observers' prediction over the
    /// coming period with this step's torques (motors: (u − τ)/J̄_m; the object: its model).
    pub fn after_step(&mut self) {
        self.bound_states();
        // What was prepared for the observers' state before this prediction is stale.
        self.prep[0].key = None;
        self.prep[1].key = None;
        if self.model_due {
            // Once per step (a second call, the states bounded again, predicts over another
            // period with the same model accelerations, as over a period without a step): the
            // step's corrected observers and τ (in `prep`, `prep_x` and `kin` until the next
            // sample is prepared), and the object's model.
            self.model_due = false;
            for k in 0..2 {
                self.eso_motor[2 * k] = self.prep[k].motor[0];
                self.eso_motor[2 * k + 1] = self.prep[k].motor[1];
            }
            self.eso_x = self.prep_x;
            self.eso_t_us = Some(self.prep[0].t_us);
            self.tau_last_nm = self.kin.tau_nm;
            self.eso_acc_x = self.object_model_accel();
        }
        if let (true, Some(t)) = (self.cfg.estimator.observe, self.eso_t_us) {
            let inv_jm = self.k.inv_jm;
            for j in 0..4 {
                let a_m = (self.u_last_nm[j] - self.tau_last_nm[j]) * inv_jm;
                self.eso_acc_motor[j] = a_m;
                self.eso_motor[j].predict(&self.k.eso_motor, a_m);
            }
            self.eso_x.predict(&self.k.eso_link, self.eso_acc_x);
            self.eso_t_us = Some(t + self.k.dt_us);
        }
    }

    /// The object observer's model of ẍ1 over the coming period (`EstimatorConfig::link_model`),
    /// from the last step's arms' terms, its hysteresis observer's ŵ and its wrist forces;
    /// advances the force part's low-pass (`EstimatorConfig::force_filter_hz`).
    fn object_model_accel(&mut self) -> f32 {
        let gravity = self.cfg.object.g_m_s2;
        let fe = &self.fe_last_n;
        let forces = || {
            // The object equation along h (hᵀn = 0).
            let h = self.k.con.h;
            let fx = fe[0] + fe[2];
            let fy = fe[1] + fe[3] - self.cfg.object.m0_kg * gravity;
            (h[0] * fx + h[1] * fy) * self.k.inv_m0_hh
        };
        let chain = || {
            let w = [
                Vector2::new(self.w_hat_nm[0], self.w_hat_nm[1]),
                Vector2::new(self.w_hat_nm[2], self.w_hat_nm[3]),
            ];
            let zero = [Vector2::zeros(); 2];
            chain_forward_with(&self.cfg.object, &self.k.con, &self.arms, &w, &zero).x1dd_m_s2
        };
        let (base, raw) = match self.cfg.estimator.link_model {
            LinkModel::None => (0.0, 0.0),
            LinkModel::Forces => (0.0, forces()),
            LinkModel::Chain => (chain(), 0.0),
            LinkModel::Blend => {
                let c = chain();
                (c, forces() - c)
            }
        };
        // The force part low-passed (`EstimatorConfig::force_filter_hz`).
        let a = self.k.a_force;
        if self.acc_x_filtered.is_finite() {
            self.acc_x_filtered += a * (raw - self.acc_x_filtered);
        } else {
            self.acc_x_filtered = raw;
        }
        base + self.acc_x_filtered
    }

    /// Bounds on the integrators and the command filter (anti-windup by clamping): under a
    /// measurement that stays wrong (a sensor stuck at +1000 N, a pose near a singularity)
    /// they reach their bounds and stop there, so the loop recovers when the data does,
    /// without a Stop/Start. NaN passes through (the model-fault probe has already seen it).
    /// The bounds never act in a good run (`Gains::e_int_max_m_s` and below say by how much).
    fn bound_states(&mut self) {
        // What was prepared from the unbounded states is stale.
        self.kin_key = None;
        let g = &self.cfg.gains;
        let (e_max, f_max) = (g.e_int_max_m_s, g.force_int_max_n_s);
        let (tc_max, tcd_max) = (g.tau_c_max_nm, g.tau_c_rate_max_nm_s);
        self.e_int_m_s = clamp(self.e_int_m_s, -e_max, e_max);
        self.lambda_int_n_s = clamp(self.lambda_int_n_s, -f_max, f_max);
        for v in &mut self.fi_int_n_s {
            *v = clamp(*v, -f_max, f_max);
        }
        for j in 0..4 {
            self.tau_c_nm[j] = clamp(self.tau_c_nm[j], -tc_max, tc_max);
            self.tau_c_dot_nm_s[j] = clamp(self.tau_c_dot_nm_s[j], -tcd_max, tcd_max);
            self.dob_f_nm[j] = clamp(self.dob_f_nm[j], -tc_max, tc_max);
            self.dob_stage_nm[j] = clamp(self.dob_stage_nm[j], -tc_max, tc_max);
        }
    }
}
