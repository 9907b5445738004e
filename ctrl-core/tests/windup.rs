//! Bounded integrators and command filter (anti-windup): under a valid but constant wrong
//! measurement (contact and wrist forces stuck at +1000 N, the top of their frame range) the
//! controller's states stop at their bounds instead of growing for as long as it lasts.

use ctrl_core::{ControlOutput, Controller, ControllerConfig, Measurement, ModelFault};

/// A regular pose at rest with every force at +1000 N.
fn stuck(t_s: f32) -> Measurement {
    let t_us = (f64::from(t_s) * 1e6).round() as u64;
    Measurement {
        t_us,
        q_rad: [0.6, 1.2, 2.5, -1.2],
        qd_rad_s: [0.0; 4],
        qm_rad: [0.61, 1.21, 2.51, -1.19],
        qmd_rad_s: [0.0; 4],
        fe_n: [1000.0; 4],
        lambda_n: 1000.0,
    }
}

fn largest(o: &ControlOutput) -> (f32, f32) {
    let m = |a: &[f32; 4]| a.iter().fold(0.0f32, |m, x| m.max(x.abs()));
    (m(&o.w_d_nm), m(&o.tau_d_nm))
}

#[test]
fn a_stuck_force_winds_the_states_up_to_their_bounds_and_no_further() {
    let mut c = Controller::new(ControllerConfig::default());
    let at = |c: &mut Controller, from: u32, to: u32| {
        let mut o = ControlOutput::default();
        for k in from..to {
            o = c.step(&stuck(k as f32 * 1e-3));
            assert_eq!(o.model_fault, ModelFault::None, "step {k}");
            assert!(o.u_nm.iter().all(|u| u.is_finite() && u.abs() <= 200.0));
        }
        largest(&o)
    };
    // After 20 s and three periods of the reference (x1d = −0.1 sin t) later: the integral of
    // e_λ = 990 N grows by 1.9·10⁴ N·s in between; bounded, the commands it feeds are where
    // they were (up to the reference's phase, 1 ms apart).
    let (w20, t20) = at(&mut c, 0, 20_000);
    let (w39, t39) = at(&mut c, 20_000, 38_850);
    assert!(
        w39 <= w20 * 1.01 && t39 <= t20 * 1.01,
        "w_d {w20} → {w39}, τ_d {t20} → {t39}"
    );
    // The level: the bounds hold the force integrators' share at k·10 N·s = 200 N, which maps
    // to 155 N·m of w_d here; unbounded the integrals reach 1 942 N·m before the conditional
    // integration holds them (a crossing under way), and more in closed loop.
    assert!(w39 < 1e3, "w_d {w39}");
}
