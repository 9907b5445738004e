//! The controller's public data types: what goes in each 1 ms step and what comes out.
//!
//! Joint order everywhere: `[arm1 joint1, arm1 joint2, arm2 joint1, arm2 joint2]`.
//! Wrist-force order: `[F_e1x, F_e1y, F_e2x, F_e2y]` (force each end-effector exerts on the object).

/// One sample of everything the controller measures, in SI units.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Measurement {
    /// Time of the sample since the session's start, µs (an integer, so that hours of running
    /// cost no precision: an f32 of seconds resolves only 0.24 ms at one hour).
    pub t_us: u64,
    /// Link-side joint angles q.
    pub q_rad: [f32; 4],
    /// Link-side joint velocities q̇.
    pub qd_rad_s: [f32; 4],
    /// Motor-side angles q_m (reflected through the transmission).
    pub qm_rad: [f32; 4],
    /// Motor-side velocities q̇_m.
    pub qmd_rad_s: [f32; 4],
    /// Wrist forces F_e that each end-effector exerts on the object.
    pub fe_n: [f32; 4],
    /// Contact force λ along the constraint's unit normal (negative means lift-off).
    pub lambda_n: f32,
}

/// One arm's joint sensors of a sample: what one `JointState` frame carries, in SI units.
/// The input of [`crate::Controller::prepare_arm`].
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ArmSample {
    /// Link-side joint angles q of the arm's two joints.
    pub q_rad: [f32; 2],
    /// Link-side joint velocities q̇.
    pub qd_rad_s: [f32; 2],
    /// Motor-side angles q_m.
    pub qm_rad: [f32; 2],
    /// Motor-side velocities q̇_m.
    pub qmd_rad_s: [f32; 2],
}

/// On-board telemetry of one step, for plotting.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Telemetry {
    /// Object position error e = x1 − x1d.
    pub e_m: f32,
    /// Object velocity error ė.
    pub ed_m_s: f32,
    /// Contact-force error e_λ = λ − λ_d.
    pub e_lambda_n: f32,
    /// Internal-force errors e_FI = F_I − F_Id.
    pub e_fi_n: [f32; 4],
}

/// A model term the law could not evaluate in one step ([`ControlOutput::model_fault`]).
/// Reported instead of a silent zero or saturated torque, so the node can latch a fault.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(u8)]
pub enum ModelFault {
    /// Every model term was regular and finite.
    #[default]
    None = 0,
    /// An arm's Jacobian is singular (e.g. an elbow straight, q_i2 = 0): the task-space law
    /// cannot be evaluated; the output's torques are zero and MUST NOT be applied as a command.
    Singular = 1,
    /// An intermediate result (x1dd_c, w_d, τ_d, the command filter's τ_c or τ̇_c) is NaN or ±∞;
    /// the saturated torque may still look finite, and MUST NOT be applied.
    NonFinite = 2,
}

/// What the controller commands in one step.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ControlOutput {
    /// Motor torques u after saturation.
    pub u_nm: [f32; 4],
    /// Errors of this step.
    pub telemetry: Telemetry,
    /// Desired link torques w_d of step 1.
    pub w_d_nm: [f32; 4],
    /// Desired transmission torques τ_d of step 2 (before the command filter).
    pub tau_d_nm: [f32; 4],
    /// The observer's estimate of the link torques ŵ.
    pub w_hat_nm: [f32; 4],
    /// Adaptive gains â0, â1, â2 of law (42).
    pub gains: [f32; 3],
    /// True when any motor torque hit its saturation limit this step ("limit active",
    /// a status, not a fault).
    pub torque_limited: bool,
    /// Object position error against the reference the law tracks this step: the blended
    /// smooth-start reference from the measured start during the first `t_blend_s`, x1d(t)
    /// after (then equal to `telemetry.e_m`). What the node's supervisor bounds.
    pub e_track_m: f32,
    /// A singular or non-finite model term this step (`None` when the output is usable).
    pub model_fault: ModelFault,
}
