//! The signals the loop supervisor bounds, measured in good runs and in blow-ups: where the
//! defaults of `ctrl_node::SupervisorConfig` come from (docs/protocol.md, "Loop supervisor").
//!
//! ```sh
//! cargo run --release -p host-hil --example envelope
//! ```
//!
//! Every plant below runs 20 s with compensation on and off, the controller called directly
//! (the node's frames quantise these signals at 1e-6 m / 1e-3 N, far below the bounds), with
//! the supervisor only watching (a shadow per check, each alone, with the default bound and
//! time). Printed per run: whether it passes the acceptance thresholds (t ≥ 5 s), where the
//! plant stopped, the worst of each supervised signal over the whole run (|e_track|: error
//! against the reference the law tracks; |λ − λ_d|; min λ; the longest run of steps with a
//! torque at its limit) and when each default check would trip.

use ctrl_core::{Controller, ControllerConfig};
use ctrl_node::supervisor::{Sample, Supervisor, SupervisorConfig};
use host_hil::run::session::{self, Endpoint, Reply, Scenario, SessionError};
use host_hil::sim::plant::{PlantConfig, PlantOutputs};

/// The controller called directly, the supervised signals recorded.
struct Watch {
    ctrl: Controller,
    shadows: Vec<(&'static str, Supervisor, Option<f64>)>,
    e_track_max: f64,
    e_track_at: f64,
    e_lambda_max: f64,
    e_lambda_at: f64,
    all: Supervisor,
    first: Option<(f64, can_protocol::FaultCode)>,
    lambda_min: f64,
    limited_run: u32,
    limited_run_max: u32,
}

/// One supervisor per check, the others switched off by bounds nothing reaches.
fn shadows() -> Vec<(&'static str, Supervisor, Option<f64>)> {
    let d = SupervisorConfig::default();
    let off = SupervisorConfig {
        pos_err_bound_m: 1e30,
        lambda_err_bound_n: 1e30,
        lambda_min_safe_n: -1e30,
        torque_limit_time_s: 1e9,
        ..d
    };
    let cy = can_protocol::CYCLE_US;
    vec![
        (
            "pos",
            Supervisor::new(
                SupervisorConfig {
                    pos_err_bound_m: d.pos_err_bound_m,
                    ..off
                },
                cy,
            ),
            None,
        ),
        (
            "e_lambda",
            Supervisor::new(
                SupervisorConfig {
                    lambda_err_bound_n: d.lambda_err_bound_n,
                    ..off
                },
                cy,
            ),
            None,
        ),
        (
            "lambda_low",
            Supervisor::new(
                SupervisorConfig {
                    lambda_min_safe_n: d.lambda_min_safe_n,
                    ..off
                },
                cy,
            ),
            None,
        ),
        (
            "torque",
            Supervisor::new(
                SupervisorConfig {
                    torque_limit_time_s: d.torque_limit_time_s,
                    ..off
                },
                cy,
            ),
            None,
        ),
    ]
}

impl Endpoint for Watch {
    fn cycle(&mut self, k: u64, sensors: &PlantOutputs) -> Result<Reply, SessionError> {
        let m = session::measurement(sensors);
        let out = self.ctrl.step(&m);
        let s = Sample {
            e_track_m: out.e_track_m,
            e_lambda_n: out.telemetry.e_lambda_n,
            lambda_n: m.lambda_n,
            torque_limited: out.torque_limited,
        };
        if f64::from(s.e_track_m.abs()) > self.e_track_max {
            self.e_track_max = f64::from(s.e_track_m.abs());
            self.e_track_at = sensors.t_s;
        }
        if f64::from(s.e_lambda_n.abs()) > self.e_lambda_max {
            self.e_lambda_max = f64::from(s.e_lambda_n.abs());
            self.e_lambda_at = sensors.t_s;
        }
        if self.first.is_none() {
            self.first = self.all.observe(k as u32, &s).map(|c| (sensors.t_s, c));
        }
        self.lambda_min = self.lambda_min.min(f64::from(s.lambda_n));
        self.limited_run = if s.torque_limited {
            self.limited_run + 1
        } else {
            0
        };
        self.limited_run_max = self.limited_run_max.max(self.limited_run);
        for (_, sup, trip) in &mut self.shadows {
            if trip.is_none() && sup.observe(k as u32, &s).is_some() {
                *trip = Some(sensors.t_s);
            }
        }
        Ok(Reply {
            u_nm: out.u_nm.map(f64::from),
            output: out,
        })
    }
}

fn plants() -> Vec<(String, PlantConfig)> {
    let d = PlantConfig::default();
    let mut v = vec![("default".to_string(), d)];
    for f in [0.7, 1.5, 2.0, 2.5, 3.0, 3.5] {
        v.push((
            format!("J_m x{f}"),
            PlantConfig {
                jm_kg_m2: d.jm_kg_m2 * f,
                ..d
            },
        ));
    }
    for f in [0.7, 0.8, 0.9, 1.2, 1.4, 1.55] {
        v.push((
            format!("K_m x{f}"),
            PlantConfig {
                km_nm_rad: d.km_nm_rad * f,
                ..d
            },
        ));
    }
    for f in [2.0, 4.0, 6.0, 8.0, 9.9] {
        let mut p = d;
        p.disturbance.amp_nm = d.disturbance.amp_nm.map(|a| a * f);
        v.push((format!("dist x{f}"), p));
    }
    for f in [0.9, 1.1, 1.2] {
        let mut p = d;
        if let Some(h) = &mut p.hysteresis {
            h.c *= f;
        }
        v.push((format!("c x{f}"), p));
    }
    v
}

fn main() {
    println!(
        "{:<12} {:>4} {:>5} {:>9} {:>10} {:>6} {:>10} {:>6} {:>9} {:>8} | trip at (s): {:>7} {:>8} {:>10} {:>7} | first trip",
        "plant",
        "comp",
        "pass",
        "end_s",
        "|e_trk|mm",
        "at_s",
        "|e_lam|N",
        "at_s",
        "min_lamN",
        "sat_ms",
        "pos",
        "e_lambda",
        "lambda_low",
        "torque"
    );
    for (name, plant) in plants() {
        for comp in [true, false] {
            let scn = Scenario {
                plant,
                compensation: comp,
                ..Scenario::default()
            };
            let mut ctrl = Controller::new(ControllerConfig::default());
            ctrl.set_compensation(comp);
            let mut w = Watch {
                ctrl,
                shadows: shadows(),
                e_track_max: 0.0,
                e_track_at: 0.0,
                e_lambda_max: 0.0,
                e_lambda_at: 0.0,
                all: Supervisor::new(SupervisorConfig::default(), can_protocol::CYCLE_US),
                first: None,
                lambda_min: f64::INFINITY,
                limited_run: 0,
                limited_run_max: 0,
            };
            let r = session::run(&scn, &mut w, |_, _| {}).expect("plant starts");
            let m = &r.metrics;
            let pass = r.error.is_none()
                && m.pos_err_max_m <= 1e-3
                && m.contact_force_err_rms_n <= 0.1
                && m.contact_force_err_max_n <= 1.0
                && m.internal_force_err_max_n <= 1.0;
            let end = match &r.error {
                None => "20 (ok)".to_string(),
                Some(_) => format!("{:.3}", m.sim_time_s),
            };
            let trip = |i: usize| {
                w.shadows[i]
                    .2
                    .map_or("-".to_string(), |t| format!("{t:.3}"))
            };
            println!(
                "{:<12} {:>4} {:>5} {:>9} {:>10.3} {:>6.3} {:>10.3} {:>6.3} {:>9.3} {:>8} | {:>19} {:>8} {:>10} {:>7} | {}",
                name,
                if comp { "on" } else { "off" },
                if pass { "yes" } else { "no" },
                end,
                w.e_track_max * 1e3,
                w.e_track_at,
                w.e_lambda_max,
                w.e_lambda_at,
                w.lambda_min,
                w.limited_run_max,
                trip(0),
                trip(1),
                trip(2),
                trip(3),
                w.first
                    .map_or("none".to_string(), |(t, c)| format!("{c:?} at {t:.3} s"))
            );
            if let Some(e) = &r.error {
                println!("{:<12}      stopped: {e}", "");
            }
        }
    }
}
