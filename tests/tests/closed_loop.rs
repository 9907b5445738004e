//! The paper's scenario in closed loop: the acceptance thresholds (`host_hil::run::acceptance`) on
//! the settled window hold with every signal quantised through the CAN frames, and the
//! in-process session is deterministic.

use host_hil::link::transport::{run_session, Transport};
use host_hil::run::session::{run, Direct, Metrics, RunResult, Scenario};

fn via_frames(compensation: bool) -> (RunResult, tempdir::Dir) {
    let scn = Scenario {
        compensation,
        ..Scenario::default()
    };
    let dir = tempdir::Dir::new(if compensation { "on" } else { "off" });
    let res = run_session(&scn, &Transport::default(), Some(dir.path()), |_, _| {})
        .expect("session runs");
    assert!(res.error.is_none(), "stopped early: {:?}", res.error);
    (res, dir)
}

fn assert_thresholds(m: &Metrics) {
    assert_eq!(m.steps, 20_000);
    // The acceptance thresholds, as defined once in host_hil::run::acceptance.
    let failed = host_hil::run::acceptance::failures(m);
    assert!(failed.is_empty(), "acceptance: {}", failed.join("; "));
    assert!(
        m.constraint_residual_max_m <= host_hil::run::acceptance::CONSTRAINT_RESIDUAL_MAX_M,
        "constraint_residual_max_m {}",
        m.constraint_residual_max_m
    );
    assert!(
        m.grasp_residual_max_m <= 1e-9,
        "grasp_residual_max_m {}",
        m.grasp_residual_max_m
    );
}

#[test]
fn compensated_loop_through_frames_meets_the_thresholds_and_counts_every_frame() {
    let (res, dir) = via_frames(true);
    assert_thresholds(&res.metrics);
    let x = &res.extra;
    assert_eq!(x["deadline_misses"], 0);
    assert_eq!(x["frames_rejected_total"], 0);
    assert_eq!(x["due_frames_missing"], 0);
    // One torque command per plant period plus the start-up cycle.
    assert_eq!(x["frames_rx"]["TorqueCmd"], 20_001);
    let logged = std::fs::read_to_string(dir.path().join("frames.log"))
        .unwrap()
        .lines()
        .count();
    assert_eq!(
        serde_json::json!(logged),
        x["frames_total"],
        "frames.log and metrics disagree"
    );
}

#[test]
fn quantisation_through_frames_changes_the_result_only_slightly() {
    let scn = Scenario::default();
    let mut ep = Direct::new(scn.controller, true);
    let direct = run(&scn, &mut ep, |_, _| {}).unwrap().metrics;
    assert_thresholds(&direct);
    let (framed, _d) = via_frames(true);
    // 1 µrad / 10 µrad/s / 1 mN quantisation: the position metric moves by far less than 10 %.
    let rel = (framed.metrics.pos_err_max_m - direct.pos_err_max_m).abs() / direct.pos_err_max_m;
    assert!(
        rel < 0.1,
        "quantisation changed pos_err_max_m by {:.1} %",
        rel * 100.0
    );
}

#[test]
fn two_in_process_runs_give_byte_identical_traces() {
    let (a, _da) = via_frames(true);
    let (b, _db) = via_frames(true);
    assert_eq!(a.trace.len(), b.trace.len());
    for (i, (ra, rb)) in a.trace.iter().zip(&b.trace).enumerate() {
        assert_eq!(ra.csv(), rb.csv(), "row {i} differs");
    }
}

/// The paper claims the uncompensated errors do not converge. With this controller's integral
/// and adaptive terms they do converge, to a few millimetres (docs/results.md shows why); what
/// the physics gives is a clear but smaller gap. This guards the measured gap (≥ 3× in position
/// RMS and ≥ 1.5× in contact-force RMS); the paper's 10× is reported as not reproduced.
#[test]
fn uncompensated_loop_is_measurably_worse() {
    let (on, _d1) = via_frames(true);
    let (off, _d2) = via_frames(false);
    assert!(
        off.metrics.lambda_min_n > 0.0,
        "object lifted off without compensation: {}",
        off.metrics.lambda_min_n
    );
    let pos = off.metrics.pos_err_rms_m / on.metrics.pos_err_rms_m;
    let lam = off.metrics.contact_force_err_rms_n / on.metrics.contact_force_err_rms_n;
    assert!(pos >= 3.0, "position RMS ratio off/on {pos}");
    assert!(lam >= 1.5, "contact-force RMS ratio off/on {lam}");
}

mod tempdir {
    /// A fresh directory under the system temp dir, removed on drop.
    pub struct Dir(std::path::PathBuf);
    impl Dir {
        pub fn new(tag: &str) -> Self {
            static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
            let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let p = std::env::temp_dir().join(format!("hil-test-{}-{tag}-{n}", std::process::id()));
            std::fs::create_dir_all(&p).unwrap();
            Self(p)
        }
        pub fn path(&self) -> &std::path::Path {
            &self.0
        }
    }
    impl Drop for Dir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}
