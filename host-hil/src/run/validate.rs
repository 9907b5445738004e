//! Validation of a whole scenario before it runs: every key of the plant and controller
//! sections checked for finiteness and range (`ctrl_core::validate` holds the ranges), the
//! plant's and controller's periods that must agree, and a run that computes something (at
//! least one period).

use crate::run::session::Scenario;
use crate::sim::plant::PlantConfig;
use ctrl_core::validate::{self as v, check, Allowed, OutOfRange};

/// RK4 sub-steps per control period (1: plain RK4; 1 000 is already far finer than the
/// fastest mode needs: the joint spring's √(K_m/J_m) ≈ 4.5 rad/s at the defaults).
pub const SUBSTEPS: (u32, u32) = (1, 1000);
/// Joint disturbance amplitude, N·m (the default scenario's is 0.5; the motor limit is 200).
pub const DISTURBANCE_NM: Allowed = Allowed::closed(-1e3, 1e3);
/// Initial hysteresis offset δ(0), N·m.
pub const DELTA_NM: Allowed = Allowed::closed(-1e3, 1e3);
/// The initial contact force the static start holds, N (≥ 0: the contact is one-sided).
pub const CONTACT_FORCE_0_N: Allowed = Allowed::closed(0.0, 1e4);
/// Length of a run, s (10⁷ s: the wire's u32 cycle counter at 1 ms lasts 4.3·10⁶ s; the
/// step-count check below is the exact bound).
pub const RUN_S: Allowed = Allowed::positive(RUN_S_MAX);

fn named(section: &str, e: OutOfRange) -> String {
    out_of_range(&format!("{section}."), &e)
}

/// A value as a person writes it: -3, 0.001, 250 (scientific only far from 1: 1e39, 1e-9).
pub fn human(x: f64) -> String {
    if x == 0.0 || !x.is_finite() || (1e-4..1e7).contains(&x.abs()) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

/// The message of a key out of its range, the key after `prefix` (its section).
fn out_of_range(prefix: &str, e: &OutOfRange) -> String {
    format!(
        "{prefix}{} = {} is outside its allowed range {} (finite)",
        e.key,
        human(e.value),
        e.allowed
    )
}

/// Check every key of the plant section; the error names the key (`plant.…`) and its range.
pub fn check_plant(p: &PlantConfig) -> Result<(), String> {
    let plant = |e| named("plant", e);
    for (i, a) in p.arms.iter().enumerate() {
        v::check_arm(i, a).map_err(plant)?;
    }
    v::check_object(&p.object).map_err(plant)?;
    check("jm_kg_m2", p.jm_kg_m2, v::INERTIA_KG_M2).map_err(plant)?;
    check("km_nm_rad", p.km_nm_rad, v::STIFFNESS_NM_RAD).map_err(plant)?;
    if let Some(h) = &p.hysteresis {
        v::check_backlash(h).map_err(plant)?;
    }
    const AMP: [&str; 4] = [
        "disturbance.amp_nm[0]",
        "disturbance.amp_nm[1]",
        "disturbance.amp_nm[2]",
        "disturbance.amp_nm[3]",
    ];
    const OMEGA: [&str; 4] = [
        "disturbance.omega_rad_s[0]",
        "disturbance.omega_rad_s[1]",
        "disturbance.omega_rad_s[2]",
        "disturbance.omega_rad_s[3]",
    ];
    const DELTA: [&str; 4] = [
        "delta_0_nm[0]",
        "delta_0_nm[1]",
        "delta_0_nm[2]",
        "delta_0_nm[3]",
    ];
    for j in 0..4 {
        check(AMP[j], p.disturbance.amp_nm[j], DISTURBANCE_NM).map_err(plant)?;
        check(OMEGA[j], p.disturbance.omega_rad_s[j], v::FREQUENCY_RAD_S).map_err(plant)?;
        check(DELTA[j], p.delta_0_nm[j], DELTA_NM).map_err(plant)?;
    }
    check("x1_0_m", p.x1_0_m, v::POSITION_M).map_err(plant)?;
    check("lambda_0_n", p.lambda_0_n, CONTACT_FORCE_0_N).map_err(plant)?;
    check("f_internal_0_n[0]", p.f_internal_0_n[0], v::FORCE_N).map_err(plant)?;
    check("f_internal_0_n[1]", p.f_internal_0_n[1], v::FORCE_N).map_err(plant)?;
    check("dt_s", p.dt_s, v::PERIOD_S).map_err(plant)?;
    if !(SUBSTEPS.0..=SUBSTEPS.1).contains(&p.substeps) {
        return Err(format!(
            "plant.substeps = {} is outside its allowed range [{}, {}]",
            p.substeps, SUBSTEPS.0, SUBSTEPS.1
        ));
    }
    p.sensors.check().map_err(|e| format!("plant.{e}"))?;
    Ok(())
}

/// Check that the plant `p` can start: the object at x1(0) within both arms' reach, and a
/// start state every sensor frame can carry (`crate::link::unsendable`). `hil run` finds the
/// same when it starts (and stops at t = 0 with this cause); `hil campaign` asks it of every
/// drawn plant before its first run. The message begins with `plant: `.
pub fn check_plant_start(p: &PlantConfig) -> Result<(), String> {
    let o = crate::sim::plant::Plant::new(*p)
        .and_then(|plant| plant.outputs())
        .map_err(|e| format!("plant: {e}"))?;
    match crate::link::unsendable(&o) {
        Some(why) => Err(format!("plant: {why}")),
        None => Ok(()),
    }
}

/// Check a whole scenario: plant, controller and supervisor sections, the two periods and
/// the run's length. The message names the key and what it allows. (A settled window the run
/// does not reach is found by the run itself: `Metrics::settled_samples` is 0.)
pub fn check_scenario(s: &Scenario) -> Result<(), String> {
    check_plant(&s.plant)?;
    s.controller
        .validate()
        .map_err(|e| named("controller", e))?;
    s.controller
        .check()
        .map_err(|why| format!("controller.{why}"))?;
    s.supervisor
        .check()
        .map_err(|why| format!("supervisor.{why}"))?;
    // The controller integrates with its own dt_s: a plant stepping at another period makes
    // every rate and integral wrong by their ratio (0.01 against 0.001 blows up). Equal up to
    // the f32 rounding of the controller's copy (2⁻²⁴ relative).
    let dt_c = f64::from(s.controller.dt_s);
    if (s.plant.dt_s - dt_c).abs() > 1e-6 * s.plant.dt_s {
        return Err(format!(
            "plant.dt_s = {} s and controller.dt_s = {} s must be equal \
             (the controller integrates with its own period)",
            human(s.plant.dt_s),
            human(dt_c)
        ));
    }
    check("duration_s", s.duration_s, RUN_S).map_err(|e| out_of_range("", &e))?;
    check("settle_s", s.settle_s, Allowed::closed(0.0, RUN_S_MAX))
        .map_err(|e| out_of_range("", &e))?;
    let steps = s.duration_s / s.plant.dt_s;
    if steps.round() < 1.0 {
        return Err(format!(
            "duration_s = {} s is shorter than one control period (plant.dt_s = {} s): \
             the run would compute nothing",
            human(s.duration_s),
            human(s.plant.dt_s)
        ));
    }
    if steps.round() >= f64::from(u32::MAX) {
        return Err(format!(
            "duration_s = {} s is {steps:.3e} control periods: more than the wire's 32-bit \
             cycle counter holds ({})",
            human(s.duration_s),
            u32::MAX
        ));
    }
    Ok(())
}

/// The upper end of [`RUN_S`].
const RUN_S_MAX: f64 = 1e7;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_scenario_is_valid() {
        assert_eq!(check_scenario(&Scenario::default()), Ok(()));
    }

    #[test]
    fn plant_keys_are_named() {
        let mut s = Scenario::default();
        s.plant.arms[1].m2_kg = -1.0;
        let e = check_scenario(&s).unwrap_err();
        assert!(e.starts_with("plant.arms[1].m2_kg"), "{e}");
        let mut s = Scenario::default();
        s.plant.substeps = 0;
        assert!(check_scenario(&s).unwrap_err().contains("plant.substeps"));
        let mut s = Scenario::default();
        s.plant.dt_s = 0.01;
        assert!(check_scenario(&s).unwrap_err().contains("controller.dt_s"));
    }
}
