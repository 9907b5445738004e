//! The controller beyond the one default scenario: the exact-model case (the adaptive and
//! robust terms must act against the disturbance on their own), torque a real drive accepts,
//! and single parameters pushed to the edges of the campaign's spread. Thresholds are the
//! acceptance thresholds of `host_hil::run::acceptance`, unchanged.

use host_hil::link::transport::{run_session, Transport};
use host_hil::run::session::{Direct, Metrics, Scenario};

fn run(scn: &Scenario) -> (Metrics, Option<String>) {
    let r = run_session(scn, &Transport::default(), None, |_, _| {}).expect("session runs");
    (r.metrics, r.error.map(|e| e.to_string()))
}

fn with_comp(scn: Scenario, compensation: bool) -> Scenario {
    Scenario {
        compensation,
        ..scn
    }
}

fn assert_passes(m: &Metrics, err: &Option<String>, what: &str) {
    assert!(err.is_none(), "{what}: stopped early: {err:?}");
    let failed = host_hil::run::acceptance::failures(m);
    assert!(failed.is_empty(), "{what}: {}", failed.join("; "));
}

/// The controller's nominal model set to the plant's true values (the disturbance stays).
fn exact_model() -> Scenario {
    let mut s = Scenario::default();
    let p = s.plant;
    for k in 0..2 {
        s.controller.arms[k].m1_kg = p.arms[k].m1_kg as f32;
        s.controller.arms[k].m2_kg = p.arms[k].m2_kg as f32;
    }
    s.controller.object.m0_kg = p.object.m0_kg as f32;
    s.controller.jm_kg_m2 = p.jm_kg_m2 as f32;
    s
}

#[test]
fn exact_nominal_model_with_the_disturbance_meets_the_thresholds() {
    // With the adaptation's dead zone at the boundary layer (the first design) this case
    // failed (pos max 1.23 mm): no mass error drove the gains up, and nothing acted against the
    // 0.3–0.5 N·m disturbance.
    let (m, err) = run(&exact_model());
    assert_passes(&m, &err, "exact model");
}

/// With an exact model nothing but the disturbance is left, and the robust/adaptive parts must
/// act against it. With the disturbance observer that is the observer; without it, the adaptive
/// term (42) acts on its own: the gains leave 0 after the smooth start and the position error
/// falls well below the one without adaptation. (With the leakage that keeps the gains from
/// drifting, docs/derivation.md §4, it no longer holds the 1 mm bound alone: 1.45 mm.)
#[test]
fn adaptive_term_acts_against_the_disturbance_when_the_observer_is_off() {
    let mut scn = exact_model();
    scn.controller.gains.dob_tau_s = 0.0;
    // The controller called directly, so the gains are read unquantised.
    let mut ep = Direct::new(scn.controller, true);
    let r = host_hil::run::session::run(&scn, &mut ep, |_, _| {}).unwrap();
    let a0_max = r
        .trace
        .iter()
        .filter(|row| row.o.t_s >= scn.settle_s)
        .map(|row| row.reply.output.gains[0])
        .fold(0.0f32, f32::max);
    assert!(a0_max > 0.0, "â0 never left 0 after the smooth start");
    let (m, err) = run(&scn);
    assert!(err.is_none(), "{err:?}");
    let mut no_adapt = scn;
    no_adapt.controller.gains.kappa = 0.0;
    let (m0, err0) = run(&no_adapt);
    assert!(err0.is_none());
    assert!(
        m.pos_err_max_m < 0.7 * m0.pos_err_max_m,
        "adaptation: {:.3} mm, without: {:.3} mm",
        m.pos_err_max_m * 1e3,
        m0.pos_err_max_m * 1e3
    );
}

/// The effort bounds of `host_hil::run::acceptance` on a compensated run: total variation, the
/// largest one-cycle change and the peak of u.
fn assert_effort(m: &Metrics, what: &str) {
    use host_hil::run::acceptance::{DU_MAX_FRAC, U_PEAK_FRAC, U_TV_MAX_NM_PER_S};
    let u_max = f64::from(Scenario::default().controller.u_max_nm);
    assert_eq!(
        m.u_limited_frac, 0.0,
        "{what}: u at its limit in {}",
        m.u_limited_frac
    );
    assert!(
        m.u_tv_nm_per_s <= U_TV_MAX_NM_PER_S,
        "{what}: u total variation {:.0} N·m/s",
        m.u_tv_nm_per_s
    );
    assert!(
        m.du_max_nm <= DU_MAX_FRAC * u_max,
        "{what}: one-cycle jump of u {:.1} N·m",
        m.du_max_nm
    );
    assert!(
        m.u_peak_nm < U_PEAK_FRAC * u_max,
        "{what}: |u| reached {:.1} N·m",
        m.u_peak_nm
    );
}

#[test]
fn compensated_torque_is_smooth_and_off_its_limit_with_ideal_and_typical_sensors() {
    for (name, sensors) in [
        ("ideal", host_hil::sim::sensors::SensorConfig::IDEAL),
        ("typical", host_hil::sim::sensors::SensorConfig::TYPICAL),
    ] {
        let mut scn = with_comp(Scenario::default(), true);
        scn.plant.sensors = sensors;
        let (m, err) = run(&scn);
        assert_passes(&m, &err, name);
        assert_effort(&m, name);
    }
}

#[test]
fn compensated_loop_holds_at_the_edges_of_the_spread_one_factor_at_a_time() {
    // The campaign's spread bounds, one factor at a time (the combined corner is the campaign's
    // business): stiffness and motor inertia ±30 %, hysteresis c ±20 %, twice the disturbance.
    type Case = (&'static str, fn(&mut Scenario));
    let cases: [Case; 7] = [
        ("K_m x0.7", |s| s.plant.km_nm_rad *= 0.7),
        ("K_m x1.3", |s| s.plant.km_nm_rad *= 1.3),
        ("J_m x0.7", |s| s.plant.jm_kg_m2 *= 0.7),
        ("J_m x1.3", |s| s.plant.jm_kg_m2 *= 1.3),
        ("c x0.8", |s| s.plant.hysteresis.as_mut().unwrap().c *= 0.8),
        ("c x1.2", |s| s.plant.hysteresis.as_mut().unwrap().c *= 1.2),
        ("disturbance x2", |s| {
            s.plant
                .disturbance
                .amp_nm
                .iter_mut()
                .for_each(|a| *a *= 2.0)
        }),
    ];
    for (what, f) in cases {
        let mut s = Scenario::default();
        f(&mut s);
        let (m, err) = run(&s);
        assert_passes(&m, &err, what);
    }
}
