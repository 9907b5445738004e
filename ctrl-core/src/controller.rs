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

// Joint loops index several per-joint arrays at once (j = 2k + i mirrors the math's arm k,
// joint i); iterator zips over four arrays would hide that.
#![allow(clippy::needless_range_loop)]

use crate::api::{ArmSample, ControlOutput, Measurement, ModelFault, Telemetry};
use crate::estimator::{play, Eso, EsoGains};
use crate::hysteresis::Backlash;
use crate::model::{
    chain_forward_with, chain_inverse_with, internal_force, ArmParams, ArmTerms, Constraint,
    ObjectParams,
};
use crate::real::Real;
use crate::trajectory::{blended, PhaseClock, RefSample, Sinusoid};
use nalgebra::Vector2;

/// Gains of the three steps. Paper values where the paper gives them (K_FI = 20, Γ = 2,
/// K_τ = 10); the others, and K, from the closed-loop runs of docs/results.md (the table of
/// every default with its reason: docs/derivation.md §5). A key missing from a config file
/// takes its default here, never a value that switches its term off.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct Gains {
    /// Λ1 of the sliding surface, 1/s (docs/derivation.md §5).
    pub lambda1_per_s: f32,
    /// K, gain on s, 1/s (paper: 10; docs/derivation.md §5).
    pub k_per_s: f32,
    /// Integral term k_I of the position surface, 1/s² (docs/derivation.md §6).
    pub ki_per_s2: f32,
    /// Integral gain on the contact-force error, 1/s (integral only: λ is algebraic in w).
    pub k_lambda_per_s: f32,
    /// K_FI, integral gain on the internal-force error, 1/s (paper: 20, in integral form).
    pub k_fi_per_s: f32,
    /// Γ of eq. (40), N·m (paper: 2).
    pub gamma_nm: f32,
    /// Boundary layer of the Γ term, in units of J⁻¹h·s (rad/s).
    pub gamma_phi_rad_s: f32,
    /// K_τ of eq. (41), N·m·s/N·m (paper: 10).
    pub k_tau: f32,
    /// Λ_τ of the flexible-joint surface, 1/s.
    pub lambda_tau_per_s: f32,
    /// P_τ of eq. (41), N·m: bound on the ĥ_m error the robust term covers.
    pub p_tau_nm: f32,
    /// Boundary layer of the P_τ term, N·m/s.
    pub p_tau_phi_nm_s: f32,
    /// Natural frequency of the τ_d command filter, rad/s.
    pub cmd_filter_rad_s: f32,
    /// Bound A on the command filter's τ̈_c, N·m/s² (0: the linear filter alone): small
    /// moves see the linear filter, a backlash crossing accelerates at most A and brakes
    /// along √(A·|d|) (docs/results.md, "Effort before the sensor work").
    pub cmd_accel_max_nm_s2: f32,
    /// Bound on the rate of change of the command filter's τ̈_c, N·m/s³ (0: none): u follows
    /// τ̈_c through J̄_m, so this bounds its change per period by J̄_m·J·dt.
    pub cmd_jerk_max_nm_s3: f32,
    /// Reversal rule of the inverse, N·m/s: τ_d reverses its direction only when the command's
    /// own rate ẇ_d (filtered over `wd_rate_tau_s`) points against it by more than this; while
    /// w_d lies behind ŵ without such a reversal, τ_d holds. 0: the direction follows the sign
    /// of w_d − ŵ (with `reversal_band_nm`), which reverses on every wiggle of w_d.
    pub reversal_rate_nm_s: f32,
    /// Torque headroom of the command filter: its acceleration is also bounded, per joint and
    /// step, so that the motor torque stays within this fraction of `u_max_nm` (u is affine in
    /// τ̈_c, so the bound is exact up to the P_τ term's small slope). 0: no such bound. The
    /// knee of the scan in docs/results.md ("Sensors and effort").
    pub u_headroom_frac: f32,
    /// Time constant of the ẇ_d filter of the reversal rule, s.
    pub wd_rate_tau_s: f32,
    /// Reversal band of the band rule (`reversal_rate_nm_s` = 0), N·m: a reversal is
    /// commanded only when w_d lies more than this beyond ŵ against the direction of motion.
    pub reversal_band_nm: f32,
    /// Between reversals of the reversal rule τ_d moves in the rule's direction only.
    pub inverse_ratchet: bool,
    /// Adaptation rate κ of law (42).
    pub kappa: f32,
    /// Boundary layer φ of ρ̂, m/s.
    pub phi_m_s: f32,
    /// Conditional integration, N·m: while any joint's command filter lags τ_d by more than
    /// this (a backlash crossing in progress), the position, force and disturbance integrators
    /// hold. 0: never.
    pub freeze_cross_nm: f32,
    /// Time constant of the link-torque disturbance observer, s (0: off): per joint
    /// f̂ = ŵ − (D q̈ + C q̇ + G + Jᵀ F_e) from the measured wrist forces, added to w_d under
    /// compensation (docs/derivation.md §4).
    pub dob_tau_s: f32,
    /// The disturbance observer's filter as two first-order stages of `dob_tau_s / 2` each
    /// (`false`: one stage of `dob_tau_s`).
    pub dob_second_order: bool,
    /// Dead zone of the adaptation (42), m/s (0: the boundary layer φ, as the paper).
    pub adapt_deadzone_m_s: f32,
    /// Leakage σ of the adaptation, 1/s (0: none, law (42) as the paper): â decays toward 0
    /// at this rate while |s| is inside the dead zone.
    pub adapt_leak_per_s: f32,
    /// Projection bounds of â0 [m/s²], â1 [1/s²], â2 [1/m].
    pub a_max: [f32; 3],
    /// Bound on the position integral ∫e, m·s (anti-windup; 12× the largest |∫e| measured,
    /// docs/results.md, "Faults").
    pub e_int_max_m_s: f32,
    /// Bound on the force integrals ∫e_λ and ∫e_FI, N·s (anti-windup; 10× the largest
    /// measured).
    pub force_int_max_n_s: f32,
    /// Bound on the command filter's τ_c and on the disturbance observer's f̂, N·m: the
    /// default motor limit (in steady state the transmission carries u).
    pub tau_c_max_nm: f32,
    /// Bound on the command filter's rate τ̇_c, N·m/s: above the linear filter's peak rate for
    /// a full-range step (2·u_max·ω_f/e), so it cuts no response to a command inside ±u_max.
    pub tau_c_rate_max_nm_s: f32,
}

/// How the controller estimates what the encoders do not measure directly
/// ([`crate::estimator`], `docs/derivation.md` §4 "Estimation").
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct EstimatorConfig {
    /// Velocities (and the angles the law uses) from the observers (`true`) or the measured
    /// q̇, q̇_m as they arrive (`false`: exact only with ideal sensors).
    pub observe: bool,
    /// Bandwidth of the motor-side observers, rad/s (driven by (u − τ)/J̄_m).
    pub motor_rad_s: f32,
    /// Bandwidth of the object observer, rad/s: one observer of x1 (the chain's one degree
    /// of freedom) on the mean of both wrists' measured positions, from which every link
    /// velocity follows (q̇_i = J_i⁻¹ h ẋ1).
    pub link_rad_s: f32,
    /// What drives the object observer's prediction of ẍ1.
    pub link_model: LinkModel,
    /// Cut-off of a first-order low-pass on the wrist forces of `LinkModel::Forces`, Hz
    /// (0: none).
    pub force_filter_hz: f32,
    /// Half width of the play between the estimated τ and the hysteresis observer, N·m
    /// (0: none).
    pub tau_play_nm: f32,
}

/// The model of ẍ1 the object observer predicts with ([`EstimatorConfig::link_model`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum LinkModel {
    /// None: the observer's third state carries all of ẍ1 (an α-β-γ filter).
    None,
    /// The object equation on the measured wrist forces: m0 hᵀh ẍ1 = hᵀ(F_e1 + F_e2 − G_o).
    Forces,
    /// The closed chain's forward dynamics with the hysteresis observer's ŵ (nominal model).
    Chain,
    /// `Chain`, corrected by the difference of `Forces` and `Chain` low-passed at
    /// `EstimatorConfig::force_filter_hz`: the chain's shape without its gain errors, the
    /// forces' mean without their noise.
    Blend,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            observe: true,
            motor_rad_s: 200.0,
            link_rad_s: 40.0,
            link_model: LinkModel::Blend,
            force_filter_hz: 20.0,
            tau_play_nm: 0.005,
        }
    }
}

/// Everything the controller needs: nominal model, task, gains, limits.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct ControllerConfig {
    /// Nominal arm models (deliberately off from the plant's, `docs/derivation.md` §5).
    pub arms: [ArmParams<f32>; 2],
    /// Nominal object and constraint.
    pub object: ObjectParams<f32>,
    /// Nominal motor inertia J_m per joint, kg·m².
    pub jm_kg_m2: f32,
    /// Nominal joint stiffness K_m per joint, N·m/rad.
    pub km_nm_rad: f32,
    /// Nominal hysteresis model.
    pub hysteresis: Backlash<f32>,
    /// Desired object trajectory x1d(t).
    pub trajectory: Sinusoid<f32>,
    /// Desired contact force λ_d, N (paper: 10).
    pub lambda_d_n: f32,
    /// Desired internal force of arm 1, f_d (F_Id = [f_d; −f_d]), N (paper: [10, 10]).
    pub f_internal_d_n: [f32; 2],
    /// Length of the smooth start from the measured state into x1d, s.
    pub t_blend_s: f32,
    /// Ramp of the compensation on↔off switch, s (`docs/derivation.md` §6: about 2 s).
    pub comp_ramp_s: f32,
    /// Motor torque limit |u| ≤ u_max, N·m.
    pub u_max_nm: f32,
    /// Control period, s.
    pub dt_s: f32,
    /// Gains.
    pub gains: Gains,
    /// State estimation. Missing in a file: the default (observers on).
    #[cfg_attr(feature = "serde", serde(default))]
    pub estimator: EstimatorConfig,
}

impl Default for Gains {
    fn default() -> Self {
        Self {
            lambda1_per_s: 7.0,
            k_per_s: 7.0,
            ki_per_s2: 25.0,
            k_lambda_per_s: 20.0,
            k_fi_per_s: 20.0,
            gamma_nm: 2.0,
            gamma_phi_rad_s: 5.0,
            k_tau: 10.0,
            lambda_tau_per_s: 50.0,
            p_tau_nm: 0.5,
            p_tau_phi_nm_s: 20.0,
            cmd_filter_rad_s: 150.0,
            cmd_accel_max_nm_s2: 5000.0,
            cmd_jerk_max_nm_s3: 1.0e6,
            reversal_rate_nm_s: 0.5,
            wd_rate_tau_s: 0.01,
            u_headroom_frac: 0.85,
            reversal_band_nm: 0.0,
            inverse_ratchet: true,
            kappa: 100.0,
            phi_m_s: 0.1,
            a_max: [2.0, 2.0, 10.0],
            adapt_leak_per_s: 1.0,
            adapt_deadzone_m_s: 0.005,
            dob_tau_s: 0.03,
            dob_second_order: true,
            freeze_cross_nm: 0.2,
            e_int_max_m_s: default_e_int_max_m_s(),
            force_int_max_n_s: default_force_int_max_n_s(),
            tau_c_max_nm: default_tau_c_max_nm(),
            tau_c_rate_max_nm_s: default_tau_c_rate_max_nm_s(),
        }
    }
}

impl ControllerConfig {
    /// Checks the bounds the step relies on: positive period, torque limit and boundary
    /// layers, non-negative projection bounds and ramp. A configuration read from a file
    /// should pass this before it reaches [`Controller::new`]; the name of the first offending
    /// field is returned.
    pub fn check(&self) -> Result<(), &'static str> {
        let g = &self.gains;
        let pos = |x: f32| x.is_finite() && x > 0.0;
        let checks = [
            (pos(self.dt_s), "dt_s must be > 0"),
            (pos(self.u_max_nm), "u_max_nm must be > 0"),
            (self.comp_ramp_s >= 0.0, "comp_ramp_s must be >= 0"),
            (pos(g.phi_m_s), "gains.phi_m_s must be > 0"),
            (pos(g.gamma_phi_rad_s), "gains.gamma_phi_rad_s must be > 0"),
            (pos(g.p_tau_phi_nm_s), "gains.p_tau_phi_nm_s must be > 0"),
            (pos(self.km_nm_rad), "km_nm_rad must be > 0"),
            (
                g.a_max.iter().all(|&a| a >= 0.0),
                "gains.a_max must be >= 0",
            ),
            (pos(self.hysteresis.a), "hysteresis.a must be > 0"),
            (pos(self.hysteresis.c), "hysteresis.c must be > 0"),
            (
                !self.estimator.observe
                    || (pos(self.estimator.motor_rad_s) && pos(self.estimator.link_rad_s)),
                "estimator.motor_rad_s and link_rad_s must be > 0",
            ),
            (
                self.estimator.tau_play_nm >= 0.0,
                "estimator.tau_play_nm must be >= 0",
            ),
        ];
        checks
            .iter()
            .find(|(ok, _)| !ok)
            .map_or(Ok(()), |&(_, why)| Err(why))
    }
}

/// The nominal arm of the default scenario: the paper's 1 m links with masses 15 % low.
pub const fn nominal_arm(base_x_m: f32, elbow_sign: f32) -> ArmParams<f32> {
    ArmParams {
        l1_m: 1.0,
        l2_m: 1.0,
        m1_kg: 0.85,
        m2_kg: 0.85,
        base_m: [base_x_m, 0.3],
        elbow_sign,
    }
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            // Arm bases at (∓1.0, 0.3) m, elbows up (`docs/derivation.md` §5, defaults).
            arms: [nominal_arm(-1.0, -1.0), nominal_arm(1.0, 1.0)],
            // m0 nominal 1.7 kg (true 2.0 kg, −15 %); geometry as the plant.
            object: ObjectParams {
                m0_kg: 1.7,
                g_m_s2: 9.8,
                alpha_rad: core::f32::consts::FRAC_PI_6,
                r_m: 0.2,
                l_m: 1.0,
            },
            // J_m nominal 5.5 (true 5, +10 %); K_m as the paper.
            jm_kg_m2: 5.5,
            km_nm_rad: 100.0,
            hysteresis: Backlash {
                a: 1.0,
                b: 0.345,
                c: 3.1635,
            },
            trajectory: Sinusoid {
                amp_m: -0.1,
                omega_rad_s: 1.0,
                offset_m: 0.0,
            },
            lambda_d_n: 10.0,
            f_internal_d_n: [10.0, 10.0],
            t_blend_s: 1.5,
            comp_ramp_s: 2.0,
            u_max_nm: 200.0,
            dt_s: 1e-3,
            gains: Gains::default(),
            estimator: EstimatorConfig::default(),
        }
    }
}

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

/// Wrist position from the arm's terms: the first column of J_e is (−(y − y_b), x − x_b), so
/// forward kinematics needs no trigonometry of its own.
fn wrist(arm: &ArmParams<f32>, t: &ArmTerms<f32>) -> Vector2<f32> {
    Vector2::new(arm.base_m[0] + t.j[(1, 0)], arm.base_m[1] - t.j[(0, 0)])
}

/// Work of the coming step done ahead from one arm's joint sample ([`Controller::prepare_arm`]).
#[derive(Clone, Copy, Debug)]
struct Prepared {
    /// Bit patterns of the sample (q, q̇, q_m, q̇_m) the work below was done for; `None`:
    /// nothing prepared (or already used: every step clears it).
    key: Option<[u32; 8]>,
    /// The sample itself.
    sample: ArmSample,
    /// The arm's terms at (q, q̇); `None` where the Jacobian is singular.
    terms: Option<ArmTerms<f32>>,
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
        terms: None,
        w_hat_nm: None,
        motor: [Eso::at_rest(0.0); 2],
        t_us: 0,
    };
}

/// An arm's sample as bit patterns (a bit-for-bit match,
/// so that a step with prepared work gives the same output as one without).
#[inline(always)]
fn sample_key(q: [f32; 2], qd: [f32; 2], qm: [f32; 2], qmd: [f32; 2]) -> [u32; 8] {
    [
        q[0].to_bits(),
        q[1].to_bits(),
        qd[0].to_bits(),
        qd[1].to_bits(),
        qm[0].to_bits(),
        qm[1].to_bits(),
        qmd[0].to_bits(),
        qmd[1].to_bits(),
    ]
}

/// Everything of a step that needs no force measurement ([`Controller::kinematic`]): step 1
/// up to the force loops, and what steps 2 and 3 and the disturbance observer take from it per
/// arm. With both arms' samples and the time it can be done ahead of the `Forces` frame.
#[derive(Clone, Copy, Debug)]
struct Kinematic {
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
    /// Per arm: step 2's σ = J⁻¹·h·s.
    sigma: [Vector2<f32>; 2],
    /// Per joint, step 3's H_m = J_m·q̈ + τ (q̈ = J⁻¹·(h·ẍ1_c − J̇q̇)) and the bounds of the
    /// command filter's τ̈_c from the torque headroom ([`Controller::headroom`]).
    h_m_nm: [f32; 4],
    bounds: [(f32, f32); 4],
    /// The disturbance observer's filtered ẋ1 after this step, and per arm its model
    /// D·q̈_est + C q̇ + G without the Jᵀ F_e term (zeros when the observer is off).
    dob_v_m_s: f32,
    dob_model_nm: [Vector2<f32>; 2],
}

impl Kinematic {
    const ZERO: Self = Self {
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
        sigma: [Vector2::new(0.0, 0.0); 2],
        h_m_nm: [0.0; 4],
        bounds: [(0.0, 0.0); 4],
        dob_v_m_s: 0.0,
        dob_model_nm: [Vector2::new(0.0, 0.0); 2],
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
    /// Per arm, what [`Controller::prepare_arm`] did ahead of the coming step.
    prep: [Prepared; 2],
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
    /// The motor torques of the last step, and the τ it estimated.
    u_last_nm: [f32; 4],
    tau_last_nm: [f32; 4],
    /// The object equation's ẍ1, low-passed (NaN before the first step).
    acc_x_filtered: f32,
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

    /// Does the part of the coming step that depends on arm `k`'s joint sample alone (the
    /// arm's kinematic and dynamic terms, and the hysteresis observer of its joints), so that
    /// the step, run when the last frame of the sensor set arrives, has less left to do. The
    /// node calls it when the arm's `JointState` arrives, before the `Forces` frame that
    /// completes the set: the work is done while the rest of the set is still on the bus.
    /// Once both arms are prepared (and the controller has started), everything else that
    /// needs no force measurement is done too ([`Controller::kinematic`], for the step at
    /// `t_us`).
    ///
    /// A hint, never a change of result: the step uses the prepared work only where its
    /// measurement holds bit for bit the same q, q̇ and q_m for that arm, computes it itself
    /// otherwise, and forgets what was prepared. A step's output is the same whether this was
    /// called, called with other data, called twice, or not at all (tested).
    ///
    /// # Panics
    /// If `k > 1`.
    pub fn prepare_arm(&mut self, k: usize, raw: &ArmSample, t_us: u64) {
        let km = self.cfg.km_nm_rad;
        let observe = self.cfg.estimator.observe;
        let (s, motor) = self.observe_motors(k, raw, t_us);
        // With the observers the velocity terms wait for the object's velocity (below).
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
        // The same expressions as in `step_into` and `observe`, so the same bits.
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
        p.key = Some(sample_key(
            raw.q_rad,
            raw.qd_rad_s,
            raw.qm_rad,
            raw.qmd_rad_s,
        ));
        p.sample = s;
        p.terms = terms;
        p.w_hat_nm = w_hat_nm;
        p.motor = motor;
        p.t_us = t_us;
        self.kin_key = None;
        if let (true, Some(_), Some(_), Some(mut a), Some(mut b)) = (
            self.started,
            self.prep[0].key,
            self.prep[1].key,
            self.prep[0].terms,
            self.prep[1].terms,
        ) {
            if observe {
                let ex = self.observe_object(&a, &b, t_us);
                let qd0 = self.complete_terms(0, &mut a, ex.v);
                let qd1 = self.complete_terms(1, &mut b, ex.v);
                self.prep[0].terms = Some(a);
                self.prep[1].terms = Some(b);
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
            let x = if observe {
                self.cfg.object.position_with(&self.k.con, self.prep_x.x)
            } else {
                wrist(&self.cfg.arms[0], &a)
            };
            self.kin = self.kinematic([&a, &b], x, qd0, t_us, &tau, &tau_dot);
            self.kin_key = Some(t_us);
        }
    }

    /// Periods the plant ran since the observers' prediction without a step (a sensor set
    /// that did not arrive, the torque held), at most [`MAX_MISSED_PERIODS`].
    #[inline(always)]
    fn missed_periods(&self, t_us: u64) -> u32 {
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
    fn observe_motors(&self, k: usize, raw: &ArmSample, t_us: u64) -> (ArmSample, [Eso; 2]) {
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
    /// forward kinematics, from the arms' pose terms `a`, `b`).
    #[inline(always)]
    fn observe_object(&self, a: &ArmTerms<f32>, b: &ArmTerms<f32>, t_us: u64) -> Eso {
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
    /// rigid, the object on the line), with the velocity terms of `t` set for them.
    #[inline(always)]
    fn complete_terms(&self, k: usize, t: &mut ArmTerms<f32>, xd1: f32) -> [f32; 2] {
        let qd = t.j_inv * (self.k.con.h * xd1);
        (t.c_qd, t.jd_qd) = t.velocity_terms(self.cfg.arms[k].m2_kg, &qd);
        [qd[0], qd[1]]
    }

    /// The hysteresis observer of joint `j` advanced to the transmission torque `tau` through
    /// the play of `EstimatorConfig::tau_play_nm` ([`play`]): (ŵ, the τ it was advanced to).
    #[inline(always)]
    fn observe_joint(&self, j: usize, tau: f32) -> (f32, f32) {
        let t = play(self.tau_obs_nm[j], tau, self.cfg.estimator.tau_play_nm);
        let w = self
            .cfg
            .hysteresis
            .advance(self.w_hat_nm[j], self.tau_obs_nm[j], t);
        (w, t)
    }

    /// Whether arm `k`'s prepared work was done for the measurement `m`.
    #[inline(always)]
    fn prepared_for(&self, k: usize, m: &Measurement) -> bool {
        let (a, b) = (2 * k, 2 * k + 1);
        let Some(key) = self.prep[k].key else {
            return false;
        };
        if self.prep[k].t_us != m.t_us {
            return false;
        }
        let now = sample_key(
            [m.q_rad[a], m.q_rad[b]],
            [m.qd_rad_s[a], m.qd_rad_s[b]],
            [m.qm_rad[a], m.qm_rad[b]],
            [m.qmd_rad_s[a], m.qmd_rad_s[b]],
        );
        // Word by word, not `key == now`: the array comparison is a `memcmp` call on the M4F
        // (~150 instructions per arm, measured under QEMU on 2026-12-17).
        let mut diff = 0u32;
        for i in 0..8 {
            diff |= key[i] ^ now[i];
        }
        diff == 0
    }

    /// First step: latch the start of the smooth start and initialise the observers from the
    /// measured, static state.
    fn start(&mut self, m: &Measurement, arms: &[ArmTerms<f32>; 2], tau: &[f32; 4], x1_m: f32) {
        self.started = true;
        self.t0_us = m.t_us;
        self.x1_0_m = x1_m;
        // At rest, w = G(q) + Jᵀ F_e (eq. 1 with q̇ = q̈ = 0), from the nominal model.
        for k in 0..2 {
            let fe = Vector2::new(m.fe_n[2 * k], m.fe_n[2 * k + 1]);
            let w = arms[k].g + arms[k].j.transpose() * fe;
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
        self.tau_obs_nm = *tau;
        self.tau_c_nm = *tau;
        self.tau_inv_nm = *tau;
        self.tau_c_dot_nm_s = [0.0; 4];
    }

    /// τ_d for one joint from the exact backlash inverse, keeping the direction of motion
    /// `tau_dir` unless w_d lies more than `band` beyond ŵ against it (then the smallest move
    /// in either direction, and `tau_dir` follows it).
    fn invert_hysteresis(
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
    fn invert_by_command_rate(&mut self, j: usize, tau: f32, w_d: f32) -> f32 {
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

    /// The link-torque disturbance observer (`Gains::dob_tau_s`): per joint
    /// f̂ ← f̂ + a·(ŵ − (D q̈ + C q̇ + G + Jᵀ F_e) − f̂), with the measured wrist forces and q̈
    /// from a filtered derivative of ẋ1 (D q̈ + C q̇ + G per arm from
    /// [`Controller::kinematic`]), added to w_d in proportion to the compensation level.
    /// `update` false holds f̂ (conditional integration).
    #[inline(always)]
    fn disturbance_observer(
        &mut self,
        arms: &[ArmTerms<f32>; 2],
        fe: &[Vector2<f32>; 2],
        update: bool,
        w_d: &mut [Vector2<f32>; 2],
    ) {
        let a = self.k.a_dob;
        let a2 = self.k.a_dob2;
        for k in 0..2 {
            let model = self.kin.dob_model_nm[k] + arms[k].j.transpose() * fe[k];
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

    /// Torque headroom of joint `j`'s command filter acceleration, from step 3's H_m and the
    /// measured τ, τ̇: u is affine in τ̈_c, u = u₀ + c_u·τ̈_c (the P_τ term's slope left out,
    /// covered by the margin), so |u| ≤ f·u_max bounds τ̈_c to `[lo, hi]`; `lo > hi` (1, −1)
    /// means no bound (`Gains::u_headroom_frac` 0). (Computing the bound only where the
    /// unbounded u comes near it was measured on 2026-12-16 under QEMU: the mean step fell, the
    /// worst one, which the budget is about, rose by ~330 instructions.)
    #[inline(always)]
    fn headroom(&self, j: usize, h_m: f32, tau: f32, tau_dot: f32) -> (f32, f32) {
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
    fn command_filter_accel(&self, j: usize, tau_d: f32, lo: f32, hi: f32) -> f32 {
        let g = &self.cfg.gains;
        let wf = g.cmd_filter_rad_s;
        let d = tau_d - self.tau_c_nm[j];
        let v = self.tau_c_dot_nm_s[j];
        if g.cmd_accel_max_nm_s2 > 0.0 {
            let am = g.cmd_accel_max_nm_s2;
            // With a jerk bound the braking starts earlier by the distance covered while the
            // acceleration turns around (|v|·A/J).
            let jerk_max = g.cmd_jerk_max_nm_s3;
            let lead = if jerk_max > 0.0 {
                v.abs() * am / jerk_max
            } else {
                0.0
            };
            let v_star = if d.abs() > self.k.brake_gap_nm + lead {
                let b = (am * (d.abs() - lead)).sqrt_l();
                if d < 0.0 {
                    -b
                } else {
                    b
                }
            } else {
                0.5 * wf * d
            };
            let mut a = clamp(2.0 * wf * (v_star - v), -am, am);
            let prev = self.tau_c_dd_nm_s2[j];
            let jerk = g.cmd_jerk_max_nm_s3 * self.cfg.dt_s;
            if jerk > 0.0 {
                a = clamp(a, prev - jerk, prev + jerk);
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
    fn command_filter_next(&self, j: usize, tau_c_dd: f32) -> (f32, f32) {
        let dt = self.cfg.dt_s;
        let v = self.tau_c_dot_nm_s[j] + tau_c_dd * dt;
        (self.tau_c_nm[j] + v * dt, v)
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
    /// the node does it after the torque frame is out, so the clamps cost the timed step
    /// nothing).
    ///
    /// After τ, τ̇, the arms' terms and the hysteresis observer ([`Controller::observe`]), the
    /// paper's three steps, each its own function (all inlined: one body on the M4F):
    /// [`Controller::link_torque`] (step 1, w_d), [`Controller::transmission_torque`] (step 2,
    /// τ_d) and [`Controller::motor_torque`] (step 3, u).
    #[inline(always)]
    pub fn step_into(&mut self, raw: &Measurement, out: &mut ControlOutput) {
        // What `prepare_arm` did ahead for exactly this measurement, used once.
        let ready = [self.prepared_for(0, raw), self.prepared_for(1, raw)];
        let pre_kin = ready[0] && ready[1] && self.kin_key == Some(raw.t_us);
        let observe = self.cfg.estimator.observe;
        let gravity = self.cfg.object.g_m_s2;
        // The measurement as the law uses it (the motors from their observers), and the
        // arms' terms at its pose.
        let mut m = *raw;
        let mut motor = [[Eso::at_rest(0.0); 2]; 2];
        let mut terms = [None, None];
        for k in 0..2 {
            let (a, b) = (2 * k, 2 * k + 1);
            let s = if ready[k] {
                let p = &self.prep[k];
                motor[k] = p.motor;
                terms[k] = p.terms;
                p.sample
            } else {
                let raw_k = ArmSample {
                    q_rad: [raw.q_rad[a], raw.q_rad[b]],
                    qd_rad_s: [raw.qd_rad_s[a], raw.qd_rad_s[b]],
                    qm_rad: [raw.qm_rad[a], raw.qm_rad[b]],
                    qmd_rad_s: [raw.qmd_rad_s[a], raw.qmd_rad_s[b]],
                };
                let (s, mo) = self.observe_motors(k, &raw_k, raw.t_us);
                motor[k] = mo;
                let qd = if observe {
                    Vector2::zeros()
                } else {
                    Vector2::new(s.qd_rad_s[0], s.qd_rad_s[1])
                };
                terms[k] =
                    self.cfg.arms[k].terms(&Vector2::new(s.q_rad[0], s.q_rad[1]), &qd, gravity);
                s
            };
            for i in 0..2 {
                m.qd_rad_s[a + i] = s.qd_rad_s[i];
                m.qm_rad[a + i] = s.qm_rad[i];
                m.qmd_rad_s[a + i] = s.qmd_rad_s[i];
            }
        }
        let pre_w_hat = [
            self.prep[0].w_hat_nm.filter(|_| ready[0]),
            self.prep[1].w_hat_nm.filter(|_| ready[1]),
        ];
        let mut arms = match terms {
            [Some(a), Some(b)] => [a, b],
            // A singular Jacobian cannot be controlled through the task space: zero torque,
            // reported as a model fault (the node latches ModelSingular instead of sending
            // the zeros as a valid command).
            _ => {
                self.prep[0].key = None;
                self.prep[1].key = None;
                self.kin_key = None;
                *out = ControlOutput {
                    model_fault: ModelFault::Singular,
                    ..ControlOutput::default()
                };
                return;
            }
        };
        // The object observer and every link velocity from it (prepared: already in the
        // terms and samples).
        let mut ex = self.eso_x;
        if observe {
            if pre_kin {
                ex = self.prep_x;
            } else {
                ex = self.observe_object(&arms[0], &arms[1], raw.t_us);
                for k in 0..2 {
                    let [qa, qb] = self.complete_terms(k, &mut arms[k], ex.v);
                    m.qd_rad_s[2 * k] = qa;
                    m.qd_rad_s[2 * k + 1] = qb;
                }
            }
        }
        let m = &m;
        let mut tau = [0.0f32; 4];
        let mut tau_dot = [0.0f32; 4];
        let km = self.cfg.km_nm_rad;
        for j in 0..4 {
            tau[j] = km * (m.qm_rad[j] - m.q_rad[j]);
            tau_dot[j] = km * (m.qmd_rad_s[j] - m.qd_rad_s[j]);
        }
        let qd0 = Vector2::new(m.qd_rad_s[0], m.qd_rad_s[1]);
        self.prep[0].key = None;
        self.prep[1].key = None;
        if !self.started {
            // The smooth start begins where the law sees the object: the object observer's x1
            // (both wrists), or arm 1's wrist.
            let x1 = if observe {
                ex.x
            } else {
                wrist(&self.cfg.arms[0], &arms[0])[0]
            };
            self.start(m, &arms, &tau, x1);
        }
        if observe {
            for k in 0..2 {
                self.eso_motor[2 * k] = motor[k][0];
                self.eso_motor[2 * k + 1] = motor[k][1];
            }
            self.eso_x = ex;
            self.eso_t_us = Some(m.t_us);
        }
        self.tau_last_nm = tau;
        self.observe(&tau, pre_w_hat);
        self.kin_key = None;
        if !pre_kin {
            let x = if observe {
                self.cfg.object.position_with(&self.k.con, ex.x)
            } else {
                wrist(&self.cfg.arms[0], &arms[0])
            };
            self.kin = self.kinematic([&arms[0], &arms[1]], x, qd0, m.t_us, &tau, &tau_dot);
        }
        let lt = self.link_torque(m, &arms);
        let tau_d = self.transmission_torque(&lt);
        let (u, limited) = self.motor_torque(&tau, &tau_dot, &tau_d);
        if observe {
            let lm = self.cfg.estimator.link_model;
            let forces = || {
                // The object equation along h (hᵀn = 0).
                let h = self.k.con.h;
                let fx = m.fe_n[0] + m.fe_n[2];
                let fy = m.fe_n[1] + m.fe_n[3] - self.cfg.object.m0_kg * gravity;
                (h[0] * fx + h[1] * fy) * self.k.inv_m0_hh
            };
            let chain = || {
                let w = [
                    Vector2::new(self.w_hat_nm[0], self.w_hat_nm[1]),
                    Vector2::new(self.w_hat_nm[2], self.w_hat_nm[3]),
                ];
                let zero = [Vector2::zeros(); 2];
                chain_forward_with(&self.cfg.object, &self.k.con, &arms, &w, &zero).x1dd_m_s2
            };
            let (base, raw) = match lm {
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
            self.eso_acc_x = base + self.acc_x_filtered;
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
        *out = ControlOutput {
            u_nm: u,
            telemetry: Telemetry {
                e_m: kin.x[0] - target.x_m,
                ed_m_s: kin.xd[0] - target.xd_m_s,
                e_lambda_n: lt.e_lambda,
                e_fi_n: [e_f[0], e_f[1], -e_f[0], -e_f[1]],
            },
            w_d_nm: [w_d[0][0], w_d[0][1], w_d[1][0], w_d[1][1]],
            tau_d_nm: tau_d,
            w_hat_nm: self.w_hat_nm,
            gains: self.a_hat,
            torque_limited: limited,
            e_track_m: kin.e,
            model_fault: if probe.is_finite() {
                ModelFault::None
            } else {
                ModelFault::NonFinite
            },
        };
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
    /// and the time, without changing any state: step 1's position loop (reference, error,
    /// sliding variable, the adaptive robust term and its adaptation law, ẍ1_c), and per arm
    /// σ, q̈ and the disturbance observer's kinematic model. What it would change (∫e, â, the
    /// observer's filtered ẋ1) it returns; [`Controller::link_torque`] stores it.
    ///
    /// Out of line: one copy serves `prepare_arm` and the step's own fallback (flash: the
    /// QEMU image was within 1 KiB of its 128 KiB with two inlined copies, 2026-12-17).
    #[inline(never)]
    fn kinematic(
        &self,
        arms: [&ArmTerms<f32>; 2],
        x: Vector2<f32>,
        qd0: Vector2<f32>,
        t_us: u64,
        tau: &[f32; 4],
        tau_dot: &[f32; 4],
    ) -> Kinematic {
        // Borrowed, not copied: the configuration is ~360 bytes, a memcpy of ~280 instructions
        // per step on the M4F.
        let cfg = &self.cfg;
        let g = &cfg.gains;
        let dt = cfg.dt_s;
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
        let mut sigma = [Vector2::zeros(); 2];
        let mut h_m_nm = [0.0f32; 4];
        let mut bounds = [(0.0f32, 0.0f32); 4];
        for k in 0..2 {
            sigma[k] = arms[k].j_inv * h * s;
            let qdd_hat = arms[k].j_inv * (h * x1dd_c - arms[k].jd_qd);
            for i in 0..2 {
                let j = 2 * k + i;
                h_m_nm[j] = cfg.jm_kg_m2 * qdd_hat[i] + tau[j];
                bounds[j] = self.headroom(j, h_m_nm[j], tau[j], tau_dot[j]);
            }
        }
        // The disturbance observer's q̈ from a filtered derivative of ẋ1.
        let mut dob_v_m_s = self.dob_v_m_s;
        let mut dob_model_nm = [Vector2::zeros(); 2];
        if g.dob_tau_s > 0.0 {
            if !dob_v_m_s.is_finite() {
                dob_v_m_s = xd[0];
            }
            let x1dd_est = (xd[0] - dob_v_m_s) * self.k.inv_dob_tau;
            dob_v_m_s += self.k.a_dob * (xd[0] - dob_v_m_s);
            for k in 0..2 {
                let t = &arms[k];
                let qdd = t.j_inv * (h * x1dd_est - t.jd_qd);
                dob_model_nm[k] = t.d * qdd + t.c_qd + t.g;
            }
        }
        Kinematic {
            x,
            xd,
            target,
            e,
            x1dd_c,
            e_int_m_s,
            a_hat,
            sigma,
            h_m_nm,
            bounds,
            dob_v_m_s,
            dob_model_nm,
        }
    }

    /// Step 1: the desired link torque w_d (paper eqs. 11, 41–42): the sliding variable s of
    /// the position loop and the adaptive robust term ([`Controller::kinematic`], whose state
    /// changes are stored here), the integral force loops, the closed chain's inverse
    /// dynamics, and the disturbance observer's estimate on top.
    #[inline(always)]
    fn link_torque(&mut self, m: &Measurement, arms: &[ArmTerms<f32>; 2]) -> LinkTorque {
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
        let mut w_d = chain_inverse_with(
            &cfg.object,
            &self.k.con,
            arms,
            self.kin.x1dd_c,
            lambda_c,
            f_c,
        );
        let dob_on = g.dob_tau_s > 0.0;
        // Compensation level, ramped over comp_ramp_s on every switch.
        let target_rate = if self.compensation { 1.0 } else { 0.0 };
        let ramp = self.k.ramp;
        self.comp_level += clamp(target_rate - self.comp_level, -ramp, ramp);
        if dob_on {
            self.dob_v_m_s = self.kin.dob_v_m_s;
            self.disturbance_observer(arms, &fe, integrate, &mut w_d);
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
        let (band, rev_rate, gamma) = (g.reversal_band_nm, g.reversal_rate_nm_s, g.gamma_nm);
        let mut tau_d = [0.0f32; 4];
        for k in 0..2 {
            let sigma = self.kin.sigma[k];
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
                let comp = inv - gamma * sat(sigma[i] * self.k.inv_gamma_phi);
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
                let tau_c_dd = self.command_filter_accel(j, tau_d[j], lo, hi);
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
    /// the state bounds ([`Controller::bound_states`]) and the observers' prediction over the
    /// coming period with this step's torques (motors: (u − τ)/J̄_m; the object: its model).
    pub fn after_step(&mut self) {
        self.bound_states();
        // What was prepared for the observers' state before this prediction is stale.
        self.prep[0].key = None;
        self.prep[1].key = None;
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

/// Default `Gains::e_int_max_m_s` (a function for serde: a config file without the field gets it).
pub const fn default_e_int_max_m_s() -> f32 {
    0.05
}
/// Default `Gains::force_int_max_n_s`.
pub const fn default_force_int_max_n_s() -> f32 {
    10.0
}
/// Default `Gains::tau_c_max_nm`.
pub const fn default_tau_c_max_nm() -> f32 {
    200.0
}
/// Default `Gains::tau_c_rate_max_nm_s`.
pub const fn default_tau_c_rate_max_nm_s() -> f32 {
    20_000.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_check_names_the_bad_field() {
        assert_eq!(ControllerConfig::default().check(), Ok(()));
        let d = ControllerConfig::default();
        let c = ControllerConfig {
            u_max_nm: -1.0,
            ..d
        };
        assert_eq!(c.check(), Err("u_max_nm must be > 0"));
        let mut c = d;
        c.gains.a_max[2] = -0.5;
        assert_eq!(c.check(), Err("gains.a_max must be >= 0"));
        let c = ControllerConfig {
            dt_s: f32::NAN,
            ..d
        };
        assert_eq!(c.check(), Err("dt_s must be > 0"));
    }

    /// Default gains with ω_f = 150 rad/s, A = 5 000 N·m/s², dt = 1 ms: the numbers the
    /// hand computations below use.
    fn ctl() -> Controller {
        // The blocks by themselves: measured velocities and no jerk bound (the observers and
        // the jerk bound have tests of their own).
        let mut cfg = ControllerConfig::default();
        cfg.estimator.observe = false;
        cfg.gains.cmd_jerk_max_nm_s3 = 0.0;
        let c = Controller::new(cfg);
        let g = &c.cfg.gains;
        assert_eq!(
            (g.cmd_filter_rad_s, g.cmd_accel_max_nm_s2, c.cfg.dt_s),
            (150.0, 5000.0, 1e-3)
        );
        c
    }

    fn near(a: f32, b: f64, tol: f64) -> bool {
        (f64::from(a) - b).abs() <= tol * b.abs().max(1.0)
    }

    #[test]
    fn command_filter_is_linear_for_small_moves() {
        // |d| = 0.01 N·m < 4A/ω² = 0.889 N·m: velocity target ω/2·d, gain 2ω, so
        // τ̈_c = 2ω(ω/2·d − v) = ω²·d − 2ω·v = 22 500·0.01 − 300·0.2 = 165 N·m/s².
        let mut c = ctl();
        c.tau_c_nm[1] = 3.0;
        c.tau_c_dot_nm_s[1] = 0.2;
        let a = c.command_filter_accel(1, 3.01, 1.0, -1.0);
        assert!(near(a, 165.0, 1e-5), "{a}");
        // Semi-implicit Euler: τ̇ = 0.2 + 165e-3 = 0.365, τ_c = 3 + 0.365e-3.
        let (tc, tcd) = c.command_filter_next(1, a);
        assert!(
            near(tcd, 0.365, 1e-5) && near(tc, 3.000365, 1e-7),
            "{tc} {tcd}"
        );
        // Nothing is stored until the caller commits.
        assert_eq!((c.tau_c_nm[1], c.tau_c_dot_nm_s[1]), (3.0, 0.2));
    }

    #[test]
    fn command_filter_follows_the_braking_curve_for_large_moves() {
        // d = 2 N·m beyond the gap: v* = √(A·d) = 100 N·m/s. From v = 90: 2ω(v* − v) =
        // 3 000 N·m/s² (inside ±A); from rest it would be 30 000, bounded to A.
        let mut c = ctl();
        c.tau_c_dot_nm_s[0] = 90.0;
        let a = c.command_filter_accel(0, 2.0, 1.0, -1.0);
        assert!(near(a, 3000.0, 1e-4), "{a}");
        c.tau_c_dot_nm_s[0] = 0.0;
        assert_eq!(c.command_filter_accel(0, 2.0, 1.0, -1.0), 5000.0);
        assert_eq!(c.command_filter_accel(0, -2.0, 1.0, -1.0), -5000.0);
        // A headroom bound [lo, hi] with lo ≤ hi clamps further.
        assert_eq!(c.command_filter_accel(0, 2.0, -10.0, 40.0), 40.0);
    }

    /// What `step_into` derives before step 1.
    struct Sensed {
        tau: [f32; 4],
        tau_dot: [f32; 4],
        arms: [ArmTerms<f32>; 2],
    }

    /// What `step_into` derives before step 1 (τ, τ̇, the terms; start and observer run).
    fn sensed(c: &mut Controller, m: &Measurement) -> Sensed {
        let g = c.cfg.object.g_m_s2;
        let v = |a: &[f32; 4], k: usize| Vector2::new(a[2 * k], a[2 * k + 1]);
        let arms = [0, 1].map(|k| {
            c.cfg.arms[k]
                .terms(&v(&m.q_rad, k), &v(&m.qd_rad_s, k), g)
                .expect("regular pose")
        });
        let km = c.cfg.km_nm_rad;
        let tau = core::array::from_fn(|j| km * (m.qm_rad[j] - m.q_rad[j]));
        let tau_dot = core::array::from_fn(|j| km * (m.qmd_rad_s[j] - m.qd_rad_s[j]));
        if !c.started {
            let x1 = wrist(&c.cfg.arms[0], &arms[0])[0];
            c.start(m, &arms, &tau, x1);
        }
        c.observe(&tau, [None, None]);
        Sensed { tau, tau_dot, arms }
    }

    /// Step 1 for an object at rest on its reference: no error, ẍ1_c = 0 (so q̈ = 0 and
    /// H_m = τ), w_d = 0, and the headroom bounds of `c`'s state, set in `c`.
    fn still(c: &mut Controller, sn: &Sensed) -> LinkTorque {
        let bounds = core::array::from_fn(|j| c.headroom(j, sn.tau[j], sn.tau[j], sn.tau_dot[j]));
        c.kin = Kinematic {
            h_m_nm: sn.tau,
            bounds,
            ..Kinematic::ZERO
        };
        LinkTorque {
            e_lambda: 0.0,
            e_f: Vector2::zeros(),
            w_d: [Vector2::zeros(); 2],
        }
    }

    /// The state of a controller at rest at the default start pose, as the plant starts.
    fn at_rest() -> (Controller, Measurement) {
        at_rest_with(ctl())
    }

    /// The default controller (observers, jerk bound) at rest.
    fn at_rest_default() -> (Controller, Measurement) {
        at_rest_with(Controller::new(ControllerConfig::default()))
    }

    fn at_rest_with(c: Controller) -> (Controller, Measurement) {
        let cfg = c.cfg;
        let x = cfg.object.position(0.1);
        let mut m = Measurement::default();
        for k in 0..2 {
            let q = cfg.arms[k].ik(&x).expect("reachable");
            m.q_rad[2 * k] = q[0];
            m.q_rad[2 * k + 1] = q[1];
        }
        for j in 0..4 {
            m.qm_rad[j] = m.q_rad[j] + 0.05;
        }
        m.lambda_n = cfg.lambda_d_n;
        (c, m)
    }

    fn arm_sample(m: &Measurement, k: usize) -> ArmSample {
        let pick = |v: &[f32; 4]| [v[2 * k], v[2 * k + 1]];
        ArmSample {
            q_rad: pick(&m.q_rad),
            qd_rad_s: pick(&m.qd_rad_s),
            qm_rad: pick(&m.qm_rad),
            qmd_rad_s: pick(&m.qmd_rad_s),
        }
    }

    /// Every output bit of a step, NaN included.
    fn bits(o: &ControlOutput) -> std::string::String {
        std::format!("{o:?}")
    }

    #[test]
    fn prepared_work_never_changes_a_step() {
        // Two controllers see the same 600 measurements (a wandering pose, motor angles and
        // forces, with a reset in the middle); the second is also handed `prepare_arm` calls:
        // none, the right sample, a sample one bit off (q_m or q̇_m), the right one twice, a wrong one
        // after the right one, or for the wrong arm, mostly for the step's time and sometimes
        // for the next; and now and then the states are bounded in between. Their outputs
        // must agree to the bit, and the right samples must actually be used.
        let (mut plain, m0) = at_rest_default();
        let mut hinted = plain.clone();
        let mut rng = 0x2545_f491_u32;
        let mut next = move || {
            rng ^= rng << 13;
            rng ^= rng >> 17;
            rng ^= rng << 5;
            rng
        };
        let r = |v: u32| (v % 2001) as f32 * 1e-3 - 1.0;
        let (mut used, mut used_kin) = (0, 0);
        let mut m = m0;
        for step in 0..600u32 {
            m.t_us = step as u64 * 1_000;
            for j in 0..4 {
                m.q_rad[j] += 2e-4 * r(next());
                m.qd_rad_s[j] = 0.2 * r(next());
                m.qm_rad[j] = m.q_rad[j] + 0.05 + 0.01 * r(next());
                m.qmd_rad_s[j] = m.qd_rad_s[j] + 0.5 * r(next());
                m.fe_n[j] = 5.0 * r(next());
            }
            m.lambda_n = 10.0 + r(next());
            if step == 300 {
                plain.reset();
                hinted.reset();
            }
            for k in 0..2 {
                let right = arm_sample(&m, k);
                let mut off = right;
                if next() % 2 == 0 {
                    off.qm_rad[1] = f32::from_bits(off.qm_rad[1].to_bits() ^ 1);
                } else {
                    off.qmd_rad_s[0] = f32::from_bits(off.qmd_rad_s[0].to_bits() ^ 1);
                }
                let t = if next() % 4 == 0 {
                    m.t_us + 1_000
                } else {
                    m.t_us
                };
                match next() % 6 {
                    0 => {}
                    1 => hinted.prepare_arm(k, &right, t),
                    2 => hinted.prepare_arm(k, &off, t),
                    3 => {
                        hinted.prepare_arm(k, &right, t);
                        hinted.prepare_arm(k, &right, t);
                    }
                    4 => {
                        hinted.prepare_arm(k, &right, t);
                        hinted.prepare_arm(k, &off, t);
                    }
                    _ => hinted.prepare_arm(1 - k, &right, t),
                }
            }
            if next() % 10 == 0 {
                // Bounding the states between preparing and stepping drops what was prepared
                // from them (`step` bounds after each step, so both see the same states).
                hinted.after_step();
                plain.after_step();
            }
            let both = hinted.prepared_for(0, &m) && hinted.prepared_for(1, &m);
            used +=
                usize::from(hinted.prepared_for(0, &m)) + usize::from(hinted.prepared_for(1, &m));
            let t_bits = m.t_us;
            used_kin += usize::from(both && hinted.kin_key == Some(t_bits));
            let (a, b) = (plain.step(&m), hinted.step(&m));
            assert_eq!(bits(&a), bits(&b), "step {step}");
            assert!(
                hinted.prep.iter().all(|p| p.key.is_none()) && hinted.kin_key.is_none(),
                "a step forgets what was prepared"
            );
        }
        // Cases 1 and 3 of six per arm, done for the step's time in three of four, kept unless
        // the states were bounded in between (nine of ten): about 270 of 1 200.
        assert!(used > 200, "prepared arm work used {used} times");
        // Both arms right, at the step's time, not bounded since: ~1/9 · 3/4 · 9/10 of 600.
        assert!(
            used_kin > 20,
            "prepared force-free part used {used_kin} times"
        );
    }

    #[test]
    fn motor_torque_at_rest_on_its_command_is_the_transmission_torque() {
        // τ_c = τ_d = τ, τ̇ = τ̇_c = 0, q̈ commanded 0 (q̇ = 0, ẍ1_c = 0): every error term is
        // zero and u = J_m·q̈ + τ = τ = K_m·(q_m − q) = 100·0.05 = 5 N·m per joint.
        let (mut c, m) = at_rest();
        let sn = sensed(&mut c, &m);
        c.tau_c_nm = sn.tau;
        c.tau_c_dot_nm_s = [0.0; 4];
        still(&mut c, &sn);
        let (u, limited) = c.motor_torque(&sn.tau, &sn.tau_dot, &sn.tau);
        for j in 0..4 {
            assert!(near(u[j], 5.0, 1e-5), "joint {j}: {}", u[j]);
        }
        assert!(!limited && !c.crossing);

        // A small step of τ_d on joint 2 (δ = 0.01 N·m): τ̈_c = ω²δ = 225, and with
        // e_τ = −a·dt², ė_τ = −a·dt, s_τ = ė_τ + Λ_τ·e_τ:
        // u = J̄_m(a − Λ_τ·ė_τ) + τ − K_τ·s_τ − P_τ·sat(s_τ/φ_τ).
        c.tau_c_nm = sn.tau;
        still(&mut c, &sn);
        let mut tau_d = sn.tau;
        tau_d[2] += 0.01;
        let (u, _) = c.motor_torque(&sn.tau, &sn.tau_dot, &tau_d);
        // The nominal J_m is 5.5 kg·m² (the true plant's 5 plus 10 %), K_m 100 N·m/rad.
        assert_eq!((c.cfg.jm_kg_m2, c.cfg.km_nm_rad), (5.5, 100.0));
        let (a, dt, lam, jm_bar) = (225.0f64, 1e-3, 50.0, 5.5 / 100.0);
        let (e, ed) = (-a * dt * dt, -a * dt);
        let s_tau = ed + lam * e;
        let want = jm_bar * (a - lam * ed) + 5.0 - 10.0 * s_tau - 0.5 * (s_tau / 20.0);
        // f32: τ_c = 5.000225 is stored to 0.24 µN·m, which K_τ·Λ_τ = 500 turns into ~1e-4 N·m.
        assert!(near(u[2], want, 5e-5), "{} vs {want}", u[2]);
        assert!(near(u[0], 5.0, 1e-5));
    }

    #[test]
    fn headroom_bounds_the_filter_so_u_stays_within_its_fraction_of_the_limit() {
        // A 100 N·m step of τ_d from rest: the braking curve asks for A = 5 000 N·m/s², which
        // alone would give u ≈ J̄_m·A·(1 + Λ_τ·dt) + … ≈ 290 N·m; the headroom keeps u within
        // 0.85·200 N·m plus the P_τ term's swing 2·P_τ, which the affine bound leaves out.
        let (mut c, m) = at_rest();
        let sn = sensed(&mut c, &m);
        c.tau_c_nm = sn.tau;
        still(&mut c, &sn);
        let mut tau_d = sn.tau;
        tau_d[1] += 100.0;
        let (u, limited) = c.motor_torque(&sn.tau, &sn.tau_dot, &tau_d);
        assert!(!limited, "the clamp at u_max must not be needed");
        assert_eq!(c.cfg.gains.u_headroom_frac, 0.85);
        assert!(u[1] <= 170.0 + 2.0 * 0.5 && u[1] > 160.0, "u = {}", u[1]);
        assert!(c.tau_c_dot_nm_s[1] > 0.0 && c.tau_c_dot_nm_s[1] < 5.0);
        assert!(c.crossing, "a 100 N·m gap is a crossing in progress");
        // Without the headroom the same step saturates.
        let (mut c2, _) = at_rest();
        c2.cfg.gains.u_headroom_frac = 0.0;
        c2.k = Derived::new(&c2.cfg);
        let sn2 = sensed(&mut c2, &m);
        c2.tau_c_nm = sn2.tau;
        let (u2, limited2) = {
            still(&mut c2, &sn2);
            c2.motor_torque(&sn2.tau, &sn2.tau_dot, &tau_d)
        };
        assert!(limited2 && u2[1] == 200.0, "u = {}", u2[1]);
    }

    #[test]
    fn adaptation_acts_outside_its_dead_zone_and_stops_at_the_projection() {
        // First step from rest with the wrist moving at ẋ1 = 0.1 m/s: the blended reference
        // starts at rest on the measured x1, so e = 0, s = ė = 0.1 m/s, beyond the 5 mm/s dead
        // zone: â0 = κ·1·(|s| − dz)·dt = 100·0.095·1e-3 = 9.5e-3.
        let (mut c, mut m) = at_rest();
        let sn = sensed(&mut c, &m);
        let qd = sn.arms[0].j_inv * c.k.con.h * 0.1;
        let qd1 = sn.arms[1].j_inv * c.k.con.h * 0.1;
        m.qd_rad_s = [qd[0], qd[1], qd1[0], qd1[1]];
        m.qmd_rad_s = m.qd_rad_s;
        // The adaptation waits for the end of the smooth start: none here, and a reference
        // standing at the measured x1 = 0.1 m (so e = 0 as in the smooth start).
        let mut cfg = c.cfg;
        cfg.t_blend_s = 0.0;
        cfg.trajectory = Sinusoid {
            amp_m: 0.0,
            omega_rad_s: 1.0,
            offset_m: 0.1,
        };
        let mut c = Controller::new(cfg);
        let out = c.step(&m);
        assert!(near(out.gains[0], 9.5e-3, 1e-3), "{:?}", out.gains);
        // The regressor's second entry is ‖x‖ of the wrist, the third ‖ẋ‖² = 0.1²·(1 + tan²α).
        let x = c.k.con.h * 0.1;
        let want2 = 100.0 * f64::from(x.norm_squared()) * 0.095 * 1e-3;
        assert!(
            near(out.gains[2], want2, 1e-3),
            "{:?} vs {want2}",
            out.gains
        );
        // Inside the dead zone nothing moves.
        let mut c = Controller::new(c.cfg);
        let mut slow = m;
        for j in 0..4 {
            slow.qd_rad_s[j] = m.qd_rad_s[j] * 0.04; // ẋ1 = 4 mm/s
        }
        slow.qmd_rad_s = slow.qd_rad_s;
        assert_eq!(c.step(&slow).gains, [0.0; 3]);
        // Projection: a huge κ stops each gain at its bound a_max.
        let mut cfg = c.cfg;
        cfg.gains.kappa = 1e9;
        let mut c = Controller::new(cfg);
        assert_eq!(c.step(&m).gains, cfg.gains.a_max);
    }

    #[test]
    fn reversal_rule_turns_on_the_filtered_command_rate() {
        // The rate filter's gain is dt/(τ_f + dt) = 1/11. A w_d falling by 10 mN·m per step
        // (−10 N·m/s) gives a filtered rate of −0.909 N·m/s after one step, past the 0.5
        // threshold: the direction turns. Falling by 5 mN·m (−0.4545) it does not.
        for (drop, turns) in [(0.01f32, true), (0.005, false)] {
            let mut c = ctl();
            c.w_hat_nm[0] = 1.0;
            c.tau_dir[0] = 1.0;
            let w_d0 = 1.0;
            c.invert_by_command_rate(0, 0.3, w_d0);
            assert_eq!(
                c.w_d_rate_nm_s[0], 0.0,
                "the first sample only primes the filter"
            );
            c.invert_by_command_rate(0, 0.3, w_d0 - drop);
            let want = -f64::from(drop) / 1e-3 / 11.0;
            assert!(
                near(c.w_d_rate_nm_s[0], want, 1e-4),
                "{}",
                c.w_d_rate_nm_s[0]
            );
            assert_eq!(c.tau_dir[0] < 0.0, turns, "drop {drop}");
        }
    }

    #[test]
    fn reversal_rule_holds_the_last_inverse_while_w_d_lies_behind() {
        // Direction up, w_d below ŵ without a reversal of the command's rate: the last
        // τ_inv is held; once w_d is ahead of ŵ the exact inverse along the direction is used.
        let mut c = ctl();
        c.w_hat_nm[3] = 2.0;
        c.tau_dir[3] = 1.0;
        c.tau_inv_nm[3] = 0.7;
        assert_eq!(c.invert_by_command_rate(3, 0.6, 1.99), 0.7);
        let h = c.cfg.hysteresis;
        let want = h.inverse_along(2.0, 0.6, 2.05, 1.0).unwrap();
        assert_eq!(c.invert_by_command_rate(3, 0.6, 2.05), want);
        assert!(want > 0.6, "moving up along the branch");
        // And the inverse reaches its target: advancing the model to it gives w_d back.
        assert!((h.advance(2.0, 0.6, want) - 2.05).abs() < 1e-5);
    }

    #[test]
    fn clamp_matches_f32_clamp() {
        for &x in &[
            -3.0f32,
            -1.0,
            -0.25,
            0.0,
            0.5,
            1.0,
            7.0,
            f32::INFINITY,
            f32::NEG_INFINITY,
        ] {
            assert_eq!(clamp(x, -1.0, 1.0), x.clamp(-1.0, 1.0));
            assert_eq!(clamp(x, 0.0, 2.0), x.clamp(0.0, 2.0));
        }
        assert!(clamp(f32::NAN, -1.0, 1.0).is_nan());
    }
}
