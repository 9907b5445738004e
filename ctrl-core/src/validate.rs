//! Range checks of every value of a configuration, with the offending key and its allowed range.
//!
//! [`ControllerConfig::check`] guards the few bounds the step divides by; [`ControllerConfig::validate`]
//! checks every key for finiteness and a range, so that a configuration read from a file
//! cannot run with a negative mass, a one-sided contact pulled on (λ_d < 0) or a gain that was
//! infinite in f32. The same checks of the arm, object and hysteresis parameters serve the
//! plant's f64 configuration (the `hil` harness).
//!
//! The ranges are sanity bounds, not tuning: wide enough for any arm pair this project models
//! (the paper's values are 1 m links, 1 kg masses, J_m = 5 kg·m², K_m = 100 N·m/rad, λ_d = 10 N)
//! and narrow enough that products and squares of them stay far inside f32's range (below
//! ~1e12) in the controller's arithmetic.

use crate::controller::{ControllerConfig, Gains};
use crate::hysteresis::Backlash;
use crate::model::{ArmParams, ObjectParams};

/// The values a key may take.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Allowed {
    /// A finite value between `lo` and `hi`; an open end excludes the bound itself.
    Interval {
        /// Lower bound.
        lo: f64,
        /// The lower bound itself is not allowed.
        lo_open: bool,
        /// Upper bound.
        hi: f64,
        /// The upper bound itself is not allowed.
        hi_open: bool,
    },
    /// Exactly −1 or +1 (a branch sign).
    Sign,
}

impl Allowed {
    /// `[lo, hi]`.
    pub const fn closed(lo: f64, hi: f64) -> Self {
        Allowed::Interval {
            lo,
            lo_open: false,
            hi,
            hi_open: false,
        }
    }

    /// `(0, hi]`: a strictly positive value.
    pub const fn positive(hi: f64) -> Self {
        Allowed::Interval {
            lo: 0.0,
            lo_open: true,
            hi,
            hi_open: false,
        }
    }

    /// Whether `v` is allowed (NaN and ±∞ never are).
    pub fn contains(&self, v: f64) -> bool {
        if !v.is_finite() {
            return false;
        }
        match *self {
            Allowed::Interval {
                lo,
                lo_open,
                hi,
                hi_open,
            } => {
                let above = if lo_open { v > lo } else { v >= lo };
                let below = if hi_open { v < hi } else { v <= hi };
                above && below
            }
            Allowed::Sign => v == 1.0 || v == -1.0,
        }
    }
}

impl core::fmt::Display for Allowed {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            Allowed::Interval {
                lo,
                lo_open,
                hi,
                hi_open,
            } => write!(
                f,
                "{}{lo}, {hi}{}",
                if lo_open { '(' } else { '[' },
                if hi_open { ')' } else { ']' }
            ),
            Allowed::Sign => write!(f, "-1 or +1"),
        }
    }
}

/// A configuration value that is not finite or outside its allowed range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OutOfRange {
    /// The key as in a config file, relative to its section (`arms[1].m1_kg`).
    pub key: &'static str,
    /// The value found.
    pub value: f64,
    /// What the key allows.
    pub allowed: Allowed,
}

impl core::fmt::Display for OutOfRange {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "{} = {:e} is outside its allowed range {} (finite)",
            self.key, self.value, self.allowed
        )
    }
}

/// `Ok` when `value` is in `allowed`, else the error naming `key`.
pub fn check(key: &'static str, value: f64, allowed: Allowed) -> Result<(), OutOfRange> {
    if allowed.contains(value) {
        Ok(())
    } else {
        Err(OutOfRange {
            key,
            value,
            allowed,
        })
    }
}

/// Link lengths, m.
pub const LENGTH_M: Allowed = Allowed::positive(10.0);
/// Point masses (links and object), kg.
pub const MASS_KG: Allowed = Allowed::positive(1e3);
/// Positions in the world frame (bases, offsets, initial position), m.
pub const POSITION_M: Allowed = Allowed::closed(-10.0, 10.0);
/// Gravitational acceleration, m/s² (0: none; 100 covers any planet this is run for).
pub const GRAVITY_M_S2: Allowed = Allowed::closed(0.0, 100.0);
/// Incline of the constraint line, rad (±1.4 rad ≈ ±80°: tan α stays below 6).
pub const INCLINE_RAD: Allowed = Allowed::closed(-1.4, 1.4);
/// Motor inertia, kg·m².
pub const INERTIA_KG_M2: Allowed = Allowed::positive(1e3);
/// Joint stiffness, N·m/rad.
pub const STIFFNESS_NM_RAD: Allowed = Allowed::positive(1e6);
/// Hysteresis rate a, 1/(N·m), and slope c (dimensionless).
pub const BACKLASH_POSITIVE: Allowed = Allowed::positive(1e3);
/// Hysteresis slope parameter b (dimensionless; the model's inverse assumes b ≥ 0).
pub const BACKLASH_B: Allowed = Allowed::closed(0.0, 1e3);
/// Forces of the task (internal force, initial forces), N.
pub const FORCE_N: Allowed = Allowed::closed(-1e4, 1e4);
/// The desired contact force, N: the contact is one-sided, the arms can only push.
pub const CONTACT_FORCE_N: Allowed = Allowed::positive(1e4);
/// Durations of the task (blend, ramp, filter time constants), s.
pub const DURATION_S: Allowed = Allowed::closed(0.0, 1e3);
/// The control period, s (10 µs to 100 ms; the wire protocol's cycle is 1 ms).
pub const PERIOD_S: Allowed = Allowed::closed(1e-5, 0.1);
/// Motor torque limit, N·m.
pub const TORQUE_LIMIT_NM: Allowed = Allowed::positive(1e5);
/// Angular frequency, rad/s.
pub const FREQUENCY_RAD_S: Allowed = Allowed::closed(0.0, 1e4);
/// A gain or bound that may be zero (off).
pub const GAIN: Allowed = Allowed::closed(0.0, 1e6);
/// A gain or boundary layer that must be positive (something divides by it).
pub const GAIN_POSITIVE: Allowed = Allowed::positive(1e6);
/// The command filter's acceleration bound, N·m/s² (the default is 5 000).
pub const ACCEL_NM_S2: Allowed = Allowed::closed(0.0, 1e9);
/// A fraction.
pub const FRACTION: Allowed = Allowed::closed(0.0, 1.0);

/// The keys of each arm's parameters, in [`check_arm`]'s order.
const ARM_KEYS: [[&str; 7]; 2] = [
    [
        "arms[0].l1_m",
        "arms[0].l2_m",
        "arms[0].m1_kg",
        "arms[0].m2_kg",
        "arms[0].base_m[0]",
        "arms[0].base_m[1]",
        "arms[0].elbow_sign",
    ],
    [
        "arms[1].l1_m",
        "arms[1].l2_m",
        "arms[1].m1_kg",
        "arms[1].m2_kg",
        "arms[1].base_m[0]",
        "arms[1].base_m[1]",
        "arms[1].elbow_sign",
    ],
];

/// Check every parameter of arm `index` (0 or 1; names its keys `arms[index].…`).
///
/// # Panics
/// If `index > 1` (there are two arms).
pub fn check_arm(index: usize, a: &ArmParams<f64>) -> Result<(), OutOfRange> {
    let k = &ARM_KEYS[index];
    check(k[0], a.l1_m, LENGTH_M)?;
    check(k[1], a.l2_m, LENGTH_M)?;
    check(k[2], a.m1_kg, MASS_KG)?;
    check(k[3], a.m2_kg, MASS_KG)?;
    check(k[4], a.base_m[0], POSITION_M)?;
    check(k[5], a.base_m[1], POSITION_M)?;
    check(k[6], a.elbow_sign, Allowed::Sign)
}

/// Check the object and constraint (`object.…`).
pub fn check_object(o: &ObjectParams<f64>) -> Result<(), OutOfRange> {
    check("object.m0_kg", o.m0_kg, MASS_KG)?;
    check("object.g_m_s2", o.g_m_s2, GRAVITY_M_S2)?;
    check("object.alpha_rad", o.alpha_rad, INCLINE_RAD)?;
    check("object.r_m", o.r_m, POSITION_M)?;
    check("object.l_m", o.l_m, POSITION_M)
}

/// Check the hysteresis parameters (`hysteresis.…`).
pub fn check_backlash(h: &Backlash<f64>) -> Result<(), OutOfRange> {
    check("hysteresis.a", h.a, BACKLASH_POSITIVE)?;
    check("hysteresis.b", h.b, BACKLASH_B)?;
    check("hysteresis.c", h.c, BACKLASH_POSITIVE)
}

fn arm_f64(a: &ArmParams<f32>) -> ArmParams<f64> {
    ArmParams {
        l1_m: f64::from(a.l1_m),
        l2_m: f64::from(a.l2_m),
        m1_kg: f64::from(a.m1_kg),
        m2_kg: f64::from(a.m2_kg),
        base_m: a.base_m.map(f64::from),
        elbow_sign: f64::from(a.elbow_sign),
    }
}

fn check_gains(g: &Gains) -> Result<(), OutOfRange> {
    let c = |key, v: f32, allowed| check(key, f64::from(v), allowed);
    c("gains.lambda1_per_s", g.lambda1_per_s, GAIN)?;
    c("gains.k_per_s", g.k_per_s, GAIN)?;
    c("gains.ki_per_s2", g.ki_per_s2, GAIN)?;
    c("gains.k_lambda_per_s", g.k_lambda_per_s, GAIN)?;
    c("gains.k_fi_per_s", g.k_fi_per_s, GAIN)?;
    c("gains.gamma_nm", g.gamma_nm, GAIN)?;
    c("gains.gamma_phi_rad_s", g.gamma_phi_rad_s, GAIN_POSITIVE)?;
    c("gains.k_tau", g.k_tau, GAIN)?;
    c("gains.lambda_tau_per_s", g.lambda_tau_per_s, GAIN)?;
    c("gains.p_tau_nm", g.p_tau_nm, GAIN)?;
    c("gains.p_tau_phi_nm_s", g.p_tau_phi_nm_s, GAIN_POSITIVE)?;
    c("gains.cmd_filter_rad_s", g.cmd_filter_rad_s, GAIN_POSITIVE)?;
    c(
        "gains.cmd_accel_max_nm_s2",
        g.cmd_accel_max_nm_s2,
        ACCEL_NM_S2,
    )?;
    c("gains.reversal_rate_nm_s", g.reversal_rate_nm_s, GAIN)?;
    c("gains.u_headroom_frac", g.u_headroom_frac, FRACTION)?;
    c("gains.wd_rate_tau_s", g.wd_rate_tau_s, DURATION_S)?;
    c("gains.reversal_band_nm", g.reversal_band_nm, GAIN)?;
    c("gains.kappa", g.kappa, GAIN)?;
    c("gains.phi_m_s", g.phi_m_s, GAIN_POSITIVE)?;
    c("gains.freeze_cross_nm", g.freeze_cross_nm, GAIN)?;
    c("gains.dob_tau_s", g.dob_tau_s, DURATION_S)?;
    c("gains.adapt_deadzone_m_s", g.adapt_deadzone_m_s, GAIN)?;
    c("gains.a_max[0]", g.a_max[0], GAIN)?;
    c("gains.a_max[1]", g.a_max[1], GAIN)?;
    c("gains.a_max[2]", g.a_max[2], GAIN)
}

impl ControllerConfig {
    /// Checks every key for finiteness and its range (see the module); the error names the
    /// first offending key (relative to the controller section) and its allowed range.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        let c = |key, v: f32, allowed| check(key, f64::from(v), allowed);
        for (i, a) in self.arms.iter().enumerate() {
            check_arm(i, &arm_f64(a))?;
        }
        let o = &self.object;
        check_object(&ObjectParams {
            m0_kg: f64::from(o.m0_kg),
            g_m_s2: f64::from(o.g_m_s2),
            alpha_rad: f64::from(o.alpha_rad),
            r_m: f64::from(o.r_m),
            l_m: f64::from(o.l_m),
        })?;
        c("jm_kg_m2", self.jm_kg_m2, INERTIA_KG_M2)?;
        c("km_nm_rad", self.km_nm_rad, STIFFNESS_NM_RAD)?;
        let h = &self.hysteresis;
        check_backlash(&Backlash {
            a: f64::from(h.a),
            b: f64::from(h.b),
            c: f64::from(h.c),
        })?;
        let t = &self.trajectory;
        c("trajectory.amp_m", t.amp_m, POSITION_M)?;
        c("trajectory.omega_rad_s", t.omega_rad_s, FREQUENCY_RAD_S)?;
        c("trajectory.offset_m", t.offset_m, POSITION_M)?;
        c("lambda_d_n", self.lambda_d_n, CONTACT_FORCE_N)?;
        c("f_internal_d_n[0]", self.f_internal_d_n[0], FORCE_N)?;
        c("f_internal_d_n[1]", self.f_internal_d_n[1], FORCE_N)?;
        c("t_blend_s", self.t_blend_s, DURATION_S)?;
        c("comp_ramp_s", self.comp_ramp_s, DURATION_S)?;
        c("u_max_nm", self.u_max_nm, TORQUE_LIMIT_NM)?;
        c("dt_s", self.dt_s, PERIOD_S)?;
        check_gains(&self.gains)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_configuration_is_valid() {
        assert_eq!(ControllerConfig::default().validate(), Ok(()));
    }

    #[test]
    fn each_bad_value_is_named_with_its_range() {
        let mut c = ControllerConfig::default();
        c.arms[1].m1_kg = -1.0;
        let e = c.validate().unwrap_err();
        assert_eq!(e.key, "arms[1].m1_kg");
        let mut c = ControllerConfig::default();
        c.object.m0_kg = -1.7;
        assert_eq!(c.validate().unwrap_err().key, "object.m0_kg");
        let c = ControllerConfig {
            lambda_d_n: -10.0,
            ..Default::default()
        };
        let e = c.validate().unwrap_err();
        assert_eq!(e.key, "lambda_d_n");
        let text = std::format!("{e}");
        assert!(
            text.contains("lambda_d_n") && text.contains("(0, 10000]"),
            "{text}"
        );
        let mut c = ControllerConfig::default();
        c.gains.kappa = f32::INFINITY;
        assert_eq!(c.validate().unwrap_err().key, "gains.kappa");
        let mut c = ControllerConfig::default();
        c.arms[0].elbow_sign = 0.5;
        assert_eq!(c.validate().unwrap_err().key, "arms[0].elbow_sign");
        let c = ControllerConfig {
            km_nm_rad: 0.0,
            ..Default::default()
        };
        assert_eq!(c.validate().unwrap_err().key, "km_nm_rad");
    }

    #[test]
    fn ranges_print_their_open_and_closed_ends() {
        assert_eq!(std::format!("{}", Allowed::positive(10.0)), "(0, 10]");
        assert_eq!(
            std::format!("{}", Allowed::closed(-1.4, 1.4)),
            "[-1.4, 1.4]"
        );
        assert!(!Allowed::closed(0.0, 1.0).contains(f64::NAN));
    }
}
