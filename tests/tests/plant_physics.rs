//! Physics of the plant simulator: energy balance, constraint and grasp residuals.

use host_hil::sim::plant::{Disturbance, Plant, PlantConfig};

fn ideal_transmission() -> PlantConfig {
    PlantConfig {
        hysteresis: None,
        disturbance: Disturbance {
            amp_nm: [0.0; 4],
            omega_rad_s: [0.0; 4],
        },
        ..PlantConfig::default()
    }
}

/// With u = 0, no disturbance and w = τ (no hysteresis losses), the total mechanical energy of
/// arms, object, motors and joint springs is conserved. Tolerance: RK4 at the default 1 ms
/// step drifts by O(h⁴); 1e-7 relative to the energy swing is two orders above what we measure.
#[test]
fn unforced_plant_conserves_energy() {
    let mut p = Plant::new(ideal_transmission()).unwrap();
    let e0 = p.energy_j().unwrap();
    let mut swing: f64 = 0.0;
    let mut max_drift: f64 = 0.0;
    // 0.3 s: the arms fall under gravity but stay within reach.
    for _ in 0..300 {
        p.step(&[0.0; 4]).unwrap();
        let e = p.energy_j().unwrap();
        max_drift = max_drift.max((e - e0).abs());
        let ke: f64 = p.state().qmd_rad_s.iter().map(|v| 0.5 * 5.0 * v * v).sum();
        swing = swing.max(ke);
    }
    assert!(
        swing > 1.0,
        "the test must move the plant (motor KE {swing} J)"
    );
    assert!(
        max_drift < 1e-7 * swing.max(1.0),
        "energy drift {max_drift} J for swing {swing} J"
    );
}

/// With constant motor torques the energy balance is exact: E(t) − E(0) = Σ u_j·(q_mj(t) − q_mj(0)).
#[test]
fn constant_torque_work_balances_energy() {
    let mut p = Plant::new(ideal_transmission()).unwrap();
    let e0 = p.energy_j().unwrap();
    let qm0 = p.state().qm_rad;
    // Slightly more than the holding torque: the chain moves along the constraint.
    let u = [12.0, 4.0, -6.0, -2.0];
    let mut worst: f64 = 0.0;
    let mut moved: f64 = 0.0;
    for _ in 0..1000 {
        p.step(&u).unwrap();
        let w_in: f64 = (0..4).map(|j| u[j] * (p.state().qm_rad[j] - qm0[j])).sum();
        let e = p.energy_j().unwrap();
        worst = worst.max((e - e0 - w_in).abs());
        moved = moved.max(w_in.abs());
    }
    assert!(
        moved > 0.1,
        "input work {moved} J too small to test anything"
    );
    assert!(worst < 1e-6, "energy balance residual {worst} J");
}

/// The initial state is static and consistent: holding torques give zero acceleration,
/// λ = 10 N and F_I = F_Id, for both the ideal transmission and the hysteresis.
#[test]
fn initial_state_is_static_and_consistent() {
    for cfg in [ideal_transmission(), PlantConfig::default()] {
        let p = Plant::new(cfg).unwrap();
        let o = p.outputs().unwrap();
        assert!(o.x1dd_m_s2.abs() < 1e-9, "x1dd {}", o.x1dd_m_s2);
        assert!((o.lambda_n - 10.0).abs() < 1e-9);
        assert!(((o.fe_n[0] - o.fe_n[2]) / 2.0 - 10.0).abs() < 1e-9);
        assert!(((o.fe_n[1] - o.fe_n[3]) / 2.0 - 10.0).abs() < 1e-9);
        assert!(o.grasp_residual_m < 1e-12 && o.constraint_residual_m < 1e-12);
    }
}

/// The default integration is far inside what the controller can see. Under the holding
/// torques plus a 2 N·m sinusoid on every motor (hysteresis and disturbance on, the default
/// plant), 1 s with the default sub-steps stays within 1e-8 m of x1, 1e-6 N·m of τ and 1e-5
/// N·m of w of a 64-sub-step reference. The sensor frames quantise angles to 1 µrad, i.e.
/// ~1e-6 m at the wrist (1 m links) and K_m·1 µrad = 1e-4 N·m of τ: the bounds are 100× (x1,
/// τ) and 10× (w, which is not sensed) below that. Measured on 2026-12-16, one sub-step:
/// 4.7e-9 m, 7.5e-7 N·m, 6.5e-6 N·m; RK4 is not fourth order here because |τ̇| in the
/// hysteresis has a kink at every reversal.
#[test]
fn default_substeps_match_a_fine_reference() {
    let run = |substeps: u32| {
        let cfg = PlantConfig {
            substeps,
            ..PlantConfig::default()
        };
        let mut p = Plant::new(cfg).unwrap();
        let hold = p.outputs().unwrap().tau_nm;
        let mut last = p.outputs().unwrap();
        for k in 0..1000 {
            let t = f64::from(k) * 1e-3;
            let u: [f64; 4] = core::array::from_fn(|j| hold[j] + 2.0 * (7.0 * t + j as f64).sin());
            p.step(&u).unwrap();
            last = p.outputs().unwrap();
        }
        last
    };
    let fine = run(64);
    let dflt = run(PlantConfig::default().substeps);
    let start = Plant::new(PlantConfig::default())
        .unwrap()
        .outputs()
        .unwrap();
    assert!(
        (fine.x_m[0] - start.x_m[0]).abs() > 1e-3,
        "the input must move the object ({} m)",
        fine.x_m[0] - start.x_m[0]
    );
    let dx = (dflt.x_m[0] - fine.x_m[0]).abs();
    let dtau = (0..4)
        .map(|j| (dflt.tau_nm[j] - fine.tau_nm[j]).abs())
        .fold(0.0, f64::max);
    let dw = (0..4)
        .map(|j| (dflt.w_nm[j] - fine.w_nm[j]).abs())
        .fold(0.0, f64::max);
    assert!(dx < 1e-8, "x1 off by {dx} m");
    assert!(dtau < 1e-6, "τ off by {dtau} N·m");
    assert!(dw < 1e-5, "w off by {dw} N·m");
}
