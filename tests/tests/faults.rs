//! Fault reactions of the whole loop (`docs/protocol.md`, "Fault reactions"), with faults
//! injected on the plant's side of the in-process bus. Node-level reactions (every reject
//! reason, the watchdog timing in simulated time) are unit-tested in ctrl-node; these check
//! what the HIL sees end to end.

use host_hil::link::inject::Injection;
use host_hil::link::transport::{run_session, Transport};
use host_hil::link::MissPolicy;
use host_hil::run::session::{RunResult, Scenario};

fn session(inj: Injection, duration_s: f64, policy: MissPolicy) -> RunResult {
    let scn = Scenario {
        duration_s,
        ..Scenario::default()
    };
    let dir = std::env::temp_dir().join(format!("hil-fault-{}-{}", std::process::id(), inj.seed));
    std::fs::create_dir_all(&dir).unwrap();
    // A short lockstep timeout: a dropped sensor frame costs one deadline miss, not 2 s.
    let tr = Transport {
        lockstep_timeout_s: 0.02,
        inject: inj,
        miss_policy: policy,
        ..Transport::default()
    };
    let r = run_session(&scn, &tr, Some(&dir), |_, _| {}).expect("session starts");
    let _ = std::fs::remove_dir_all(&dir);
    r
}

#[test]
fn rare_frame_faults_are_rejected_and_counted_and_the_loop_holds() {
    let inj = Injection {
        seed: 11,
        drop: 0.002,
        duplicate: 0.002,
        corrupt: 0.002,
        delay: 0.002,
        ..Default::default()
    };
    let r = session(inj, 20.0, MissPolicy::default());
    assert!(r.error.is_none(), "{:?}", r.error);
    let x = &r.extra;
    let inj = &x["injected"];
    for k in ["dropped", "duplicated", "corrupted", "delayed"] {
        assert!(inj[k].as_u64().unwrap() > 10, "{k} not injected: {inj}");
    }
    // The controller saw and rejected the bad frames (duplicates, bit flips, late frames).
    let rejected = x["controller_rejected"]["total"].as_u64().unwrap();
    assert!(rejected > 100, "controller rejected only {rejected}");
    // Every cycle whose sensor set was damaged got no command (a miss) and nothing else did.
    let misses = x["deadline_misses"].as_u64().unwrap();
    assert!(misses > 50 && misses < 1000, "deadline misses {misses}");
    // Holding the last torque over a missed cycle keeps the closed loop within its thresholds
    // (the acceptance thresholds of host_hil::run::acceptance, all of them).
    let failed = host_hil::run::acceptance::failures(&r.metrics);
    assert!(failed.is_empty(), "acceptance: {}", failed.join("; "));
}

#[test]
fn silent_controller_gets_hold_then_zero_torque_then_the_run_ends() {
    let inj = Injection {
        seed: 12,
        controller_silent_s: Some(2.0),
        ..Default::default()
    };
    let policy = MissPolicy {
        hold_cycles: 3,
        abort_after: 100,
    };
    let r = session(inj, 5.0, policy);
    let err = r
        .error
        .as_ref()
        .expect("the run must end with an error")
        .to_string();
    assert!(err.contains("silent for 100"), "{err}");
    assert_eq!(r.extra["deadline_misses"], 100);
    // Rows: the last commanded torque is held for 3 cycles after the controller falls silent,
    // then the plant applies zero torque.
    let first_silent = r
        .trace
        .iter()
        .position(|row| row.o.t_s >= 2.0 - 1e-9)
        .unwrap();
    let last_u = r.trace[first_silent - 1].reply.u_nm;
    assert!(
        last_u.iter().any(|u| u.abs() > 1.0),
        "torque before silence {last_u:?}"
    );
    for row in &r.trace[first_silent..first_silent + 3] {
        assert_eq!(row.reply.u_nm, last_u, "hold at t = {}", row.o.t_s);
    }
    for row in &r.trace[first_silent + 3..] {
        assert_eq!(row.reply.u_nm, [0.0; 4], "zero torque at t = {}", row.o.t_s);
    }
}

#[test]
fn sensor_frames_stop_then_the_watchdog_latches_a_sensor_timeout() {
    let inj = Injection {
        seed: 13,
        sensors_stop_s: Some(2.0),
        ..Default::default()
    };
    let policy = MissPolicy {
        hold_cycles: 3,
        abort_after: 150,
    };
    let r = session(inj, 5.0, policy);
    assert!(
        r.error.is_some(),
        "the run must end: the controller gets no data"
    );
    let faults = r.extra["controller_faults"].as_array().unwrap();
    assert_eq!(faults.len(), 1, "one latched fault: {faults:?}");
    assert_eq!(faults[0]["code"], "SensorTimeout");
    // The fault names the last cycle the node saw: the one before the sensors stopped
    // (plant period k is wire cycle k + 1; t = 2.0 s is period 2000).
    assert_eq!(faults[0]["cycle"], 2000);
    // No command after the sensors stopped: the node never steps without a valid set.
    assert_eq!(r.extra["frames_rx"]["TorqueCmd"], 2001);
}

/// A session of `scn` through the in-process node (lockstep), no injected faults.
fn supervised_session(scn: &Scenario) -> RunResult {
    let dir = std::env::temp_dir().join(format!(
        "hil-supervisor-{}-{}-{}",
        std::process::id(),
        scn.compensation,
        scn.supervisor.enabled
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let r = run_session(scn, &Transport::default(), Some(&dir), |_, _| {}).expect("session starts");
    let _ = std::fs::remove_dir_all(&dir);
    r
}

fn faults(r: &RunResult) -> Vec<(u64, String)> {
    r.extra["controller_faults"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            (
                f["cycle"].as_u64().unwrap(),
                f["code"].as_str().unwrap().to_string(),
            )
        })
        .collect()
}

/// The default scenario, 20 s, compensation on and off: the supervisor's defaults never trip.
#[test]
fn supervisor_never_trips_in_the_default_scenario() {
    for compensation in [true, false] {
        let scn = Scenario {
            compensation,
            ..Scenario::default()
        };
        assert!(scn.supervisor.enabled);
        let r = supervised_session(&scn);
        assert!(r.error.is_none(), "comp {compensation}: {:?}", r.error);
        assert_eq!(r.metrics.steps, 20_000);
        assert!(
            faults(&r).is_empty(),
            "comp {compensation}: {:?}",
            faults(&r)
        );
        assert_eq!(r.extra["controller_supervisor_trips"], 0);
    }
}

/// Plant J_m ×3.5 (17.5 kg·m²): without the supervisor the loop blows up until the object is out
/// of the arms' reach; with it, a supervisor fault is latched well before that, and the
/// controller commands zero torque from the next cycle on.
#[test]
fn blow_up_ends_in_a_supervisor_fault_before_the_plant_leaves_its_reach() {
    for compensation in [true, false] {
        let mut scn = Scenario {
            compensation,
            duration_s: 5.0,
            ..Scenario::default()
        };
        scn.plant.jm_kg_m2 = 17.5;
        scn.supervisor.enabled = false;
        let free = supervised_session(&scn);
        let err = free
            .error
            .as_ref()
            .unwrap_or_else(|| panic!("comp {compensation}: J_m x3.5 must blow up"))
            .to_string();
        assert!(err.contains("reach"), "comp {compensation}: {err}");
        // No supervisor, no envelope check: at most the watchdog's fault at the very end, when
        // the blown-up velocities leave the frames' range and the node stops using the
        // saturated values (checked below: the supervisor trips 500 cycles before the exit).
        assert!(
            faults(&free).iter().all(|(_, c)| c == "SensorTimeout"),
            "{:?}",
            faults(&free)
        );
        // Plant period k is wire cycle k + 1.
        let exit_cycle = free.metrics.steps;

        scn.supervisor.enabled = true;
        let sup = supervised_session(&scn);
        let f = faults(&sup);
        assert_eq!(f.len(), 1, "comp {compensation}: one latched fault: {f:?}");
        let (cycle, code) = &f[0];
        assert!(
            [
                "TrackingDiverged",
                "ContactForceDiverged",
                "ContactLost",
                "TorqueSaturated"
            ]
            .contains(&code.as_str()),
            "{code}"
        );
        assert!(
            cycle + 500 < exit_cycle,
            "comp {compensation}: {code} at cycle {cycle}, plant out of reach at {exit_cycle}"
        );
        // Up to the trip both runs are the same loop; after it every command is zero.
        let trip_row = *cycle as usize; // row k answers wire cycle k + 1
        assert_eq!(
            sup.trace[..trip_row - 1]
                .iter()
                .map(|r| r.reply.u_nm)
                .collect::<Vec<_>>(),
            free.trace[..trip_row - 1]
                .iter()
                .map(|r| r.reply.u_nm)
                .collect::<Vec<_>>()
        );
        assert!(sup.trace[trip_row - 1].reply.u_nm.iter().any(|&u| u != 0.0));
        for row in &sup.trace[trip_row..] {
            assert_eq!(row.reply.u_nm, [0.0; 4], "t = {}", row.o.t_s);
        }
    }
}
