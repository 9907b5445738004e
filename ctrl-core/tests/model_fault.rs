//! The law reports a singular or non-finite model term (`ControlOutput::model_fault`) instead
//! of a silent zero or saturated torque, and reports the error against the reference it tracks.

use ctrl_core::{Controller, ControllerConfig, Measurement, ModelFault};

/// Elbows bent, at rest, some wrist force: a regular pose.
fn regular() -> Measurement {
    Measurement {
        t_us: 0,
        q_rad: [0.6, 1.2, 2.5, -1.2],
        qd_rad_s: [0.0; 4],
        qm_rad: [0.61, 1.21, 2.51, -1.19],
        qmd_rad_s: [0.0; 4],
        fe_n: [10.0, 2.0, -10.0, 2.0],
        lambda_n: 10.0,
    }
}

#[test]
fn regular_pose_has_no_model_fault() {
    let mut c = Controller::new(ControllerConfig::default());
    let o = c.step(&regular());
    assert_eq!(o.model_fault, ModelFault::None);
    assert!(o.u_nm.iter().all(|u| u.is_finite()));
    assert!(o.u_nm.iter().any(|&u| u != 0.0));
}

#[test]
fn straight_elbow_is_a_singular_model_fault_not_a_silent_zero() {
    for j in [1, 3] {
        let mut c = Controller::new(ControllerConfig::default());
        let mut m = regular();
        m.q_rad[j] = 0.0; // elbow straight: the arm's Jacobian is singular
        let o = c.step(&m);
        assert_eq!(o.model_fault, ModelFault::Singular, "q[{j}] = 0");
        assert_eq!(o.u_nm, [0.0; 4]);
    }
}

#[test]
fn non_finite_intermediate_is_reported_even_when_u_saturates_finite() {
    let mut c = Controller::new(ControllerConfig::default());
    c.step(&regular());
    let mut m = regular();
    m.t_us = 1_000;
    m.fe_n[0] = f32::INFINITY; // w_d = ±∞: the saturated u alone would not show it
    let o = c.step(&m);
    assert_eq!(o.model_fault, ModelFault::NonFinite);
    let mut c = Controller::new(ControllerConfig::default());
    let mut m = regular();
    m.lambda_n = f32::NAN;
    assert_eq!(c.step(&m).model_fault, ModelFault::NonFinite);
}

#[test]
fn tracked_error_starts_at_zero_and_equals_the_true_error_after_the_smooth_start() {
    let cfg = ControllerConfig::default();
    let mut c = Controller::new(cfg);
    let o = c.step(&regular());
    // The smooth start begins at the measured position: nothing to track yet, while the error
    // against x1d(0) = 0 is the whole start offset (x1 as the law sees it: the mean of the two
    // wrists' forward kinematics, 0.032 m in this pose, whose wrists are apart).
    assert!(o.e_track_m.abs() < 1e-6, "e_track {}", o.e_track_m);
    assert!(
        (o.telemetry.e_m - 0.0322).abs() < 1e-3,
        "e_m {}",
        o.telemetry.e_m
    );
    let mut m = regular();
    m.t_us = ((cfg.t_blend_s + 0.5) * 1e6) as u64;
    let o = c.step(&m);
    assert_eq!(o.e_track_m, o.telemetry.e_m);
}
