//! The paper's scenario in closed loop (issue 2, point 5): thresholds on the settled window.

use host_hil::session::{run, Direct, Metrics, Scenario};

fn run_case(compensation: bool) -> Metrics {
    let scn = Scenario { compensation, ..Scenario::default() };
    let mut ep = Direct::new(scn.controller, scn.compensation);
    let res = run(&scn, &mut ep, |_, _| {}).expect("runs");
    assert!(res.error.is_none(), "stopped early: {:?}", res.error);
    res.metrics
}

#[test]
fn compensated_loop_meets_the_acceptance_thresholds() {
    let m = run_case(true);
    assert_eq!(m.steps, 20_000);
    assert!(m.pos_err_max_m <= 1e-3, "pos_err_max_m {}", m.pos_err_max_m);
    assert!(m.contact_force_err_rms_n <= 0.1, "contact_force_err_rms_n {}", m.contact_force_err_rms_n);
    assert!(m.contact_force_err_max_n <= 1.0, "contact_force_err_max_n {}", m.contact_force_err_max_n);
    assert!(m.internal_force_err_max_n <= 1.0, "internal_force_err_max_n {}", m.internal_force_err_max_n);
    assert!(m.lambda_min_n > 0.0, "lambda_min_n {}", m.lambda_min_n);
    assert!(m.constraint_residual_max_m <= 1e-9, "constraint_residual_max_m {}", m.constraint_residual_max_m);
    assert!(m.grasp_residual_max_m <= 1e-9, "grasp_residual_max_m {}", m.grasp_residual_max_m);
}

/// The paper claims the uncompensated errors do not converge. With this controller's integral
/// and adaptive terms they do converge, to a few millimetres (docs/results.md shows why); what
/// the physics gives is a clear but smaller gap. This guards the measured gap (≥ 3× in position
/// RMS and ≥ 1.5× in contact-force RMS); the paper's 10× is reported as not reproduced.
#[test]
fn uncompensated_loop_is_measurably_worse() {
    let on = run_case(true);
    let off = run_case(false);
    assert!(off.lambda_min_n > 0.0, "object lifted off without compensation: {}", off.lambda_min_n);
    let pos = off.pos_err_rms_m / on.pos_err_rms_m;
    let lam = off.contact_force_err_rms_n / on.contact_force_err_rms_n;
    assert!(pos >= 3.0, "position RMS ratio off/on {pos}");
    assert!(lam >= 1.5, "contact-force RMS ratio off/on {lam}");
}
