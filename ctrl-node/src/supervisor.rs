//! The loop supervisor: detects a control loop leaving its envelope and names the fault.
//!
//! Written against plain data ([`Sample`], a cycle number as the clock), so the same code runs
//! in the MCU image, the host SIL node and tests. [`Node`](crate::Node) feeds it once per
//! control step from [`Node::send_deferred`](crate::Node::send_deferred), i.e. after that
//! step's `TorqueCmd` is queued: a trip latches the fault there and zeroes the torque from the
//! next cycle on, and the timed checks cost nothing inside the measured control step. The
//! cheap checks that must act before a torque goes out (the law's
//! [`ModelFault`](ctrl_core::ModelFault), a non-finite torque) are in the node's step itself.
//!
//! Each check is "condition held at every control step of the last N cycles", with N from the
//! configured time and the cycle length (at least 1). One step inside the bound resets its
//! timer. A sensor set lost in between does not reset it (the cycle numbers advance, so the
//! gap counts as time spent outside the bound). NaN counts as outside every bound.
//!
//! Defaults ([`SupervisorConfig::default`]) and the measurements behind them:
//! docs/protocol.md, "Loop supervisor".

use can_protocol::FaultCode;

/// Bounds and times of the supervisor's checks (part of [`NodeConfig`](crate::NodeConfig);
/// the `supervisor` section of a scenario file, `hil run --config`).
///
/// Each default says where its value came from: the signals of the default scenario (20 s,
/// compensation on and off), of perturbed plants that still pass the acceptance thresholds,
/// and of plants that blow up, measured with `cargo run --release -p host-hil --example
/// envelope` (docs/protocol.md, "Loop supervisor", has the table).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct SupervisorConfig {
    /// Supervision on. Off: no check runs and nothing trips (the node as before the
    /// supervisor; for measuring a loop that blows up).
    pub enabled: bool,
    /// Bound on |e_track|, the object's position error against the reference the law tracks
    /// (`ControlOutput::e_track_m`), m.
    pub pos_err_bound_m: f32,
    /// How long |e_track| must stay beyond its bound to trip `TrackingDiverged`, s.
    pub pos_err_time_s: f32,
    /// Bound on the contact-force error |λ − λ_d| (`Telemetry::e_lambda_n`), N.
    pub lambda_err_bound_n: f32,
    /// How long |λ − λ_d| must stay beyond its bound to trip `ContactForceDiverged`, s.
    pub lambda_err_time_s: f32,
    /// Smallest safe measured contact force λ (`Measurement::lambda_n`), N: below it the object
    /// is lifting off the surface.
    pub lambda_min_safe_n: f32,
    /// How long λ must stay below `lambda_min_safe_n` to trip `ContactLost`, s.
    pub lambda_low_time_s: f32,
    /// How long a motor torque must stay at its limit (the node's `torque_limited`: the law's
    /// saturation or the TorqueCmd range) to trip `TorqueSaturated`, s. Shorter: the Status
    /// flag "limit active" only.
    pub torque_limit_time_s: f32,
}

// Where the defaults come from: `cargo run --release -p host-hil --example envelope` runs the
// default plant and 20 perturbed ones (J_m ×0.7…3.5, K_m ×0.7…1.55, disturbance ×2…9.9,
// hysteresis c ×0.9…1.2), 20 s, compensation on and off (42 runs): 9 pass the acceptance
// thresholds ("passing"), 26 do not but stay in the plant's domain ("survivors", among them the
// default scenario without compensation), 7 blow up (the plant leaves its domain at
// 1.7–19.1 s). docs/protocol.md, "Loop supervisor", has the table.

/// Default `pos_err_bound_m`: 0.03 m. Measured max |e_track| over the whole run: default scenario
/// 4.5 mm on / 6.6 mm off, worst passing run 12.4 mm (K_m ×0.8, on, at t = 0.24 s in the smooth
/// start), worst survivor 19.2 mm (K_m ×0.7, on); the blow-ups reach 0.6–1.1 m.
pub const DEFAULT_POS_ERR_BOUND_M: f32 = 0.03;
/// Default `pos_err_time_s`: 0.05 s (50 cycles): long against a single bad sample, short against
/// the blow-ups: with it the check trips 0.83–1.8 s before the plant leaves its domain (at
/// 0.87–0.96 s in the five fast ones, which exit at 1.73–2.73 s; 1.1 s before in the others).
pub const DEFAULT_POS_ERR_TIME_S: f32 = 0.05;
/// Default `lambda_err_bound_n`: 20 N (λ_d = 10 N). Measured max |λ − λ_d| over the whole run
/// (in every passing run within the first 0.1 s, while the force loop settles): default scenario
/// 4.5 N on / 3.5 N off,
/// worst passing run 9.9 N (K_m ×0.8, on), worst survivor 13.5 N (K_m ×0.7, on); blow-ups reach
/// 200 N to 3e7 N.
pub const DEFAULT_LAMBDA_ERR_BOUND_N: f32 = 20.0;
/// Default `lambda_err_time_s`: 0.05 s; no good run or survivor reaches the bound at all, the
/// blow-ups trip it 1.0–2.1 s before their exit (0.61–0.79 s in the five fast ones).
pub const DEFAULT_LAMBDA_ERR_TIME_S: f32 = 0.05;
/// Default `lambda_min_safe_n`: 2 N (λ_d = 10 N; below 0 the object lifts off). Measured min λ:
/// default scenario 9.19 N on / 8.02 N off, worst passing run 8.33 N (J_m ×2.5, on), survivors
/// down to 3.49 N (K_m ×1.4, on) and −0.96 N (K_m ×1.55, off: a real lift-off at t ≈ 0.08 s,
/// which trips, as it should).
pub const DEFAULT_LAMBDA_MIN_SAFE_N: f32 = 2.0;
/// Default `lambda_low_time_s`: 0.02 s. Lift-off is the fastest way out: in every blow-up λ < 2 N
/// is the first check to trip, 1.1–4.6 s before the plant leaves its domain (0.42–0.74 s in the
/// five fast ones; 17.12 s for disturbance ×9.9, exit 19.10 s).
pub const DEFAULT_LAMBDA_LOW_TIME_S: f32 = 0.02;
/// Default `torque_limit_time_s`: 0.5 s. Measured longest run of consecutive steps with a torque
/// at its limit: default scenario 19 ms on / 17 ms off, worst passing run 103 ms (K_m ×0.8, on),
/// worst survivor 149 ms (J_m ×3, off); the blow-ups saturate for 1.4–2.4 s without a break.
pub const DEFAULT_TORQUE_LIMIT_TIME_S: f32 = 0.5;

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            pos_err_bound_m: DEFAULT_POS_ERR_BOUND_M,
            pos_err_time_s: DEFAULT_POS_ERR_TIME_S,
            lambda_err_bound_n: DEFAULT_LAMBDA_ERR_BOUND_N,
            lambda_err_time_s: DEFAULT_LAMBDA_ERR_TIME_S,
            lambda_min_safe_n: DEFAULT_LAMBDA_MIN_SAFE_N,
            lambda_low_time_s: DEFAULT_LAMBDA_LOW_TIME_S,
            torque_limit_time_s: DEFAULT_TORQUE_LIMIT_TIME_S,
        }
    }
}

impl SupervisorConfig {
    /// Checks what the supervisor relies on: finite, non-negative bounds and times (a
    /// configuration read from a file should pass this before it reaches a node). The name of
    /// the first offending field is returned.
    pub fn check(&self) -> Result<(), &'static str> {
        let ok = |x: f32| x.is_finite() && x >= 0.0;
        let checks = [
            (ok(self.pos_err_bound_m), "pos_err_bound_m must be >= 0"),
            (ok(self.pos_err_time_s), "pos_err_time_s must be >= 0"),
            (
                ok(self.lambda_err_bound_n),
                "lambda_err_bound_n must be >= 0",
            ),
            (ok(self.lambda_err_time_s), "lambda_err_time_s must be >= 0"),
            (
                self.lambda_min_safe_n.is_finite(),
                "lambda_min_safe_n must be finite",
            ),
            (ok(self.lambda_low_time_s), "lambda_low_time_s must be >= 0"),
            (
                ok(self.torque_limit_time_s),
                "torque_limit_time_s must be >= 0",
            ),
        ];
        checks
            .iter()
            .find(|(ok, _)| !ok)
            .map_or(Ok(()), |&(_, why)| Err(why))
    }
}

/// What the supervisor looks at in one control step (plain data: the node fills it from the
/// law's output and the measurement).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sample {
    /// Position error against the reference the law tracks, m (`ControlOutput::e_track_m`).
    pub e_track_m: f32,
    /// Contact-force error λ − λ_d, N.
    pub e_lambda_n: f32,
    /// Measured contact force λ, N.
    pub lambda_n: f32,
    /// A motor torque was at its limit this step.
    pub torque_limited: bool,
}

/// The checks, in the order they are evaluated (the first that trips names the fault when
/// several trip in the same step: the most specific first).
const CHECKS: usize = 4;
const CONTACT_LOST: usize = 0;
const FORCE: usize = 1;
const TRACKING: usize = 2;
const TORQUE: usize = 3;
const CODES: [FaultCode; CHECKS] = [
    FaultCode::ContactLost,
    FaultCode::ContactForceDiverged,
    FaultCode::TrackingDiverged,
    FaultCode::TorqueSaturated,
];

/// The supervisor's state: one timer per check.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Supervisor {
    cfg: SupervisorConfig,
    /// Cycles each condition must hold (≥ 1).
    cycles: [u32; CHECKS],
    /// Cycle at which each condition started to hold without a break, if it holds.
    since: [Option<u32>; CHECKS],
}

/// Cycles in `time_s` at `cycle_us`, rounded to the nearest, at least 1.
fn cycles_in(time_s: f32, cycle_us: u32) -> u32 {
    let n = time_s * 1e6 / cycle_us.max(1) as f32 + 0.5;
    // `as` saturates (NaN → 0); check() rejects negative and non-finite times.
    (n as u32).max(1)
}

impl Supervisor {
    /// A supervisor with `cfg`, for control cycles of `cycle_us`.
    pub fn new(cfg: SupervisorConfig, cycle_us: u32) -> Self {
        let mut cycles = [0; CHECKS];
        cycles[CONTACT_LOST] = cycles_in(cfg.lambda_low_time_s, cycle_us);
        cycles[FORCE] = cycles_in(cfg.lambda_err_time_s, cycle_us);
        cycles[TRACKING] = cycles_in(cfg.pos_err_time_s, cycle_us);
        cycles[TORQUE] = cycles_in(cfg.torque_limit_time_s, cycle_us);
        Self {
            cfg,
            cycles,
            since: [None; CHECKS],
        }
    }

    /// The configuration.
    pub fn config(&self) -> &SupervisorConfig {
        &self.cfg
    }

    /// Cycles a condition must hold before it trips, per fault code (`None` for codes that are
    /// not the supervisor's timed checks).
    pub fn cycles_for(&self, code: FaultCode) -> Option<u32> {
        CODES
            .iter()
            .position(|&c| c == code)
            .map(|i| self.cycles[i])
    }

    /// Forget every timer (on `Start` and on `FaultReset`).
    pub fn reset(&mut self) {
        self.since = [None; CHECKS];
    }

    /// One control step of cycle `cycle` (the node's cycle counter; it MUST NOT go back
    /// between resets). Returns the fault to latch, if a check tripped; the timers keep
    /// running, so the caller latches and stops feeding (the node does: it is in Fault).
    pub fn observe(&mut self, cycle: u32, s: &Sample) -> Option<FaultCode> {
        if !self.cfg.enabled {
            return None;
        }
        let c = &self.cfg;
        // NaN counts as outside every bound.
        let beyond = |x: f32, bound: f32| x.abs() > bound || x.is_nan();
        let mut held = [false; CHECKS];
        held[CONTACT_LOST] = s.lambda_n < c.lambda_min_safe_n || s.lambda_n.is_nan();
        held[FORCE] = beyond(s.e_lambda_n, c.lambda_err_bound_n);
        held[TRACKING] = beyond(s.e_track_m, c.pos_err_bound_m);
        held[TORQUE] = s.torque_limited;
        let mut trip = None;
        for i in 0..CHECKS {
            if held[i] {
                let since = *self.since[i].get_or_insert(cycle);
                if trip.is_none() && cycle.wrapping_sub(since).saturating_add(1) >= self.cycles[i] {
                    trip = Some(CODES[i]);
                }
            } else {
                self.since[i] = None;
            }
        }
        trip
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CYCLE_US: u32 = 1000;

    fn good() -> Sample {
        Sample {
            e_track_m: 1e-4,
            e_lambda_n: 0.3,
            lambda_n: 10.3,
            torque_limited: false,
        }
    }

    /// A supervisor whose four times are 3, 4, 5 and 6 cycles (contact lost, force, tracking,
    /// torque), bounds 0.01 m, 2 N, λ ≥ 1 N.
    fn sup() -> Supervisor {
        Supervisor::new(
            SupervisorConfig {
                enabled: true,
                pos_err_bound_m: 0.01,
                pos_err_time_s: 0.005,
                lambda_err_bound_n: 2.0,
                lambda_err_time_s: 0.004,
                lambda_min_safe_n: 1.0,
                lambda_low_time_s: 0.003,
                torque_limit_time_s: 0.006,
            },
            CYCLE_US,
        )
    }

    /// Feed `bad` for `n` consecutive cycles from `k0`; the cycle of the first trip, if any.
    fn feed(s: &mut Supervisor, k0: u32, n: u32, bad: Sample) -> Option<(u32, FaultCode)> {
        (k0..k0 + n).find_map(|k| s.observe(k, &bad).map(|c| (k, c)))
    }

    #[test]
    fn times_become_cycles() {
        let s = sup();
        assert_eq!(s.cycles_for(FaultCode::ContactLost), Some(3));
        assert_eq!(s.cycles_for(FaultCode::ContactForceDiverged), Some(4));
        assert_eq!(s.cycles_for(FaultCode::TrackingDiverged), Some(5));
        assert_eq!(s.cycles_for(FaultCode::TorqueSaturated), Some(6));
        assert_eq!(s.cycles_for(FaultCode::SensorTimeout), None);
        assert_eq!(
            cycles_in(0.0, 1000),
            1,
            "zero time: trips on the first step"
        );
        assert_eq!(cycles_in(0.0504, 1000), 50);
        assert_eq!(cycles_in(0.5, 1000), 500);
        assert_eq!(cycles_in(0.5, 2000), 250);
        let d = Supervisor::new(SupervisorConfig::default(), CYCLE_US);
        assert_eq!(d.cycles_for(FaultCode::TrackingDiverged), Some(50));
        assert_eq!(d.cycles_for(FaultCode::TorqueSaturated), Some(500));
    }

    /// Each check: N − 1 cycles beyond its bound do not trip, the N-th does, with its code.
    #[test]
    fn each_check_trips_after_exactly_n_cycles_with_its_code() {
        let cases: [(Sample, FaultCode, u32); 4] = [
            (
                Sample {
                    lambda_n: 0.5,
                    e_lambda_n: -1.5, // within its own bound: only λ < λ_min trips
                    ..good()
                },
                FaultCode::ContactLost,
                3,
            ),
            (
                Sample {
                    e_lambda_n: -2.5,
                    lambda_n: 7.5,
                    ..good()
                },
                FaultCode::ContactForceDiverged,
                4,
            ),
            (
                Sample {
                    e_track_m: -0.011,
                    ..good()
                },
                FaultCode::TrackingDiverged,
                5,
            ),
            (
                Sample {
                    torque_limited: true,
                    ..good()
                },
                FaultCode::TorqueSaturated,
                6,
            ),
        ];
        for (bad, code, n) in cases {
            let mut s = sup();
            assert_eq!(feed(&mut s, 100, 10, good()), None);
            assert_eq!(feed(&mut s, 110, n - 1, bad), None, "{code:?}: N−1 cycles");
            assert_eq!(
                s.observe(110 + n - 1, &bad),
                Some(code),
                "{code:?}: N-th cycle"
            );
        }
    }

    #[test]
    fn one_step_inside_the_bound_resets_the_timer() {
        let mut s = sup();
        let bad = Sample {
            e_track_m: 0.02,
            ..good()
        };
        assert_eq!(feed(&mut s, 0, 4, bad), None);
        assert_eq!(s.observe(4, &good()), None, "recovered");
        assert_eq!(feed(&mut s, 5, 4, bad), None, "counts from 0 again");
        assert_eq!(s.observe(9, &bad), Some(FaultCode::TrackingDiverged));
        // reset() forgets a running timer too.
        let mut s = sup();
        assert_eq!(feed(&mut s, 0, 4, bad), None);
        s.reset();
        assert_eq!(feed(&mut s, 4, 4, bad), None);
        assert_eq!(s.observe(8, &bad), Some(FaultCode::TrackingDiverged));
    }

    #[test]
    fn the_bound_itself_is_inside() {
        let mut s = sup();
        let at = Sample {
            e_track_m: 0.01,
            e_lambda_n: -2.0,
            lambda_n: 1.0,
            torque_limited: false,
        };
        assert_eq!(feed(&mut s, 0, 100, at), None);
    }

    #[test]
    fn a_lost_cycle_counts_as_time_outside() {
        let mut s = sup();
        let bad = Sample {
            e_track_m: 0.05,
            ..good()
        };
        assert_eq!(s.observe(10, &bad), None);
        assert_eq!(s.observe(11, &bad), None);
        // cycles 12 and 13 never completed; at 14 the condition has held for 5 cycles.
        assert_eq!(s.observe(14, &bad), Some(FaultCode::TrackingDiverged));
    }

    #[test]
    fn nan_is_outside_every_bound() {
        let mut s = sup();
        let nan = Sample {
            e_track_m: f32::NAN,
            e_lambda_n: 0.0,
            lambda_n: 10.0,
            torque_limited: false,
        };
        assert_eq!(
            feed(&mut s, 0, 5, nan),
            Some((4, FaultCode::TrackingDiverged))
        );
        let mut s = sup();
        let nan = Sample {
            lambda_n: f32::NAN,
            ..good()
        };
        assert_eq!(feed(&mut s, 0, 5, nan), Some((2, FaultCode::ContactLost)));
    }

    #[test]
    fn most_specific_code_first_when_several_trip_together() {
        let mut s = Supervisor::new(
            SupervisorConfig {
                pos_err_time_s: 0.003,
                lambda_err_time_s: 0.003,
                lambda_low_time_s: 0.003,
                torque_limit_time_s: 0.003,
                ..sup().cfg
            },
            CYCLE_US,
        );
        let all_bad = Sample {
            e_track_m: 1.0,
            e_lambda_n: -10.0,
            lambda_n: 0.0,
            torque_limited: true,
        };
        assert_eq!(
            feed(&mut s, 0, 3, all_bad),
            Some((2, FaultCode::ContactLost))
        );
    }

    #[test]
    fn disabled_never_trips() {
        let mut s = Supervisor::new(
            SupervisorConfig {
                enabled: false,
                ..sup().cfg
            },
            CYCLE_US,
        );
        let all_bad = Sample {
            e_track_m: 1.0,
            e_lambda_n: -10.0,
            lambda_n: 0.0,
            torque_limited: true,
        };
        assert_eq!(feed(&mut s, 0, 10_000, all_bad), None);
    }

    #[test]
    fn cycle_counter_wraps() {
        let mut s = sup();
        let bad = Sample {
            e_track_m: 0.05,
            ..good()
        };
        let k0 = u32::MAX - 2;
        assert_eq!(
            (0..5).find_map(|i| s.observe(k0.wrapping_add(i), &bad)),
            Some(FaultCode::TrackingDiverged)
        );
        assert_eq!(s.since[TRACKING], Some(k0));
    }

    #[test]
    fn config_check_names_the_bad_field() {
        assert_eq!(SupervisorConfig::default().check(), Ok(()));
        let c = SupervisorConfig {
            pos_err_time_s: -1.0,
            ..Default::default()
        };
        assert_eq!(c.check(), Err("pos_err_time_s must be >= 0"));
        let c = SupervisorConfig {
            lambda_err_bound_n: f32::NAN,
            ..Default::default()
        };
        assert_eq!(c.check(), Err("lambda_err_bound_n must be >= 0"));
    }
}
