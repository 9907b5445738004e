//! The controller's configuration: the gains of the three steps, the estimators' settings, the
//! limits and the nominal model the controller believes in.

use super::*;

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
