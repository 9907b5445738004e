//! Real time: a session in process with the loop threads under SCHED_FIFO completes (its
//! deadline misses reported, a measurement of the host); `hil latency` measures the host's own timer lateness; an early stop names
//! its first cause before its effect.

use std::path::{Path, PathBuf};

mod support;
use support::{hil, text};

fn tmp(tag: &str) -> PathBuf {
    support::tmp("rt", tag)
}

/// metrics.json of the compensated case run into `dir`.
fn metrics(dir: &Path) -> serde_json::Value {
    support::json(&dir.join("compensation_on/metrics.json"))
}

/// Whether this process may use SCHED_FIFO (root, CAP_SYS_NICE or an RLIMIT_RTPRIO): asked of
/// the kernel by `hil latency` itself, as a run would find out.
fn fifo_granted() -> bool {
    let dir = tmp("probe");
    std::fs::create_dir_all(&dir).unwrap();
    let j = dir.join("l.json");
    let o = hil(&[
        "latency",
        "--duration",
        "0.05",
        "--json",
        j.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&j).unwrap()).unwrap();
    let _ = std::fs::remove_dir_all(dir);
    v["scheduling"]["policy"] == "SCHED_FIFO"
}

#[test]
fn a_real_time_session_in_process_completes_under_sched_fifo() {
    let dir = tmp("session");
    let o = hil(&[
        "run",
        "--timing",
        "realtime",
        "--compensation",
        "on",
        "--duration",
        "6",
        "--quiet",
        "--out",
        dir.to_str().unwrap(),
    ]);
    let (out, err) = (text(&o.stdout), text(&o.stderr));
    let m = metrics(&dir);
    let sched = &m["scheduling"];
    let granted = fifo_granted();
    // What was in force is recorded, read back from the kernel, for both loop threads.
    for t in ["plant", "node"] {
        let want = if granted { "SCHED_FIFO" } else { "SCHED_OTHER" };
        assert_eq!(sched[t]["policy"], want, "{t}: {sched}");
        assert_eq!(sched[t]["requested_priority"], 80, "{sched}");
    }
    // The timing is printed at the end and is in metrics.json.
    assert!(
        out.contains("wake-up lateness of the plant's cycle: p50"),
        "{out}"
    );
    let wake = &m["wake_lateness"];
    assert_eq!(wake["cycles"], 6000, "{wake}");
    let hist: u64 = wake["histogram"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b["count"].as_u64().unwrap())
        .sum();
    assert_eq!(
        hist, 6000,
        "every cycle's wake-up is in the histogram: {wake}"
    );
    if !granted {
        assert!(err.contains("real-time set-up not fully granted"), "{err}");
        assert!(
            std::env::var_os("CI").is_none(),
            "CI runs as root: SCHED_FIFO must be granted there"
        );
        eprintln!(
            "skipped the deadline assertions: SCHED_FIFO is not granted here (not root, no \
             CAP_SYS_NICE, no RLIMIT_RTPRIO); CI runs as root"
        );
        return;
    }
    assert!(o.status.success(), "{out}\n{err}");
    assert_eq!(m["completed"], true, "{m}");
    assert_eq!(sched["plant"]["memory_locked"], true, "{sched}");
    assert_eq!(sched["plant"]["priority"], 80, "{sched}");
    // The session completes under SCHED_FIFO with locked memory. How many deadlines a busy
    // host makes it miss is a measurement, not a verdict (a VM's steal time stalls any
    // thread): reported here, and in docs/vcan.md's figures for this host.
    let misses = m["deadline_misses"].as_u64().unwrap();
    let host_late = wake["late_over_half_cycle"].as_u64().unwrap();
    eprintln!(
        "{misses} deadline misses, {host_late} plant wake-ups late by more than half a cycle \
         (max {} µs)",
        wake["max_us"]
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn hil_latency_measures_the_hosts_timer_lateness_and_refuses_bad_arguments() {
    let dir = tmp("latency");
    std::fs::create_dir_all(&dir).unwrap();
    let j = dir.join("latency.json");
    let o = hil(&[
        "latency",
        "--duration",
        "0.5",
        "--rt-priority",
        "0",
        "--json",
        j.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let out = text(&o.stdout);
    assert!(out.contains("scheduling: SCHED_OTHER"), "{out}");
    assert!(out.contains("wake-up lateness: p50"), "{out}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&j).unwrap()).unwrap();
    assert_eq!(v["wake_lateness"]["cycles"], 500, "{v}");
    let p50 = v["wake_lateness"]["p50_us"].as_f64().unwrap();
    let p99 = v["wake_lateness"]["p99_us"].as_f64().unwrap();
    let max = v["wake_lateness"]["max_us"].as_f64().unwrap();
    assert!(0.0 <= p50 && p50 <= p99 && p99 <= max, "{v}");
    assert_eq!(v["scheduling"]["memory_locked"], false, "{v}");

    for (args, want) in [
        (&["latency", "--duration", "0"][..], "--duration"),
        (&["latency", "--duration", "nan"][..], "--duration"),
        (&["latency", "--cpu", "100000"][..], "--cpu 100000"),
        (&["latency", "--rt-priority", "100"][..], "--rt-priority"),
        (&["latency", "--rt-spin-us", "900"][..], "half a cycle"),
        (
            &["run", "--timing", "realtime", "--cpu", "100000"][..],
            "--cpu 100000",
        ),
    ] {
        let o = hil(args);
        assert!(!o.status.success(), "{args:?} accepted");
        assert!(
            text(&o.stderr).contains(want),
            "{args:?}: {}",
            text(&o.stderr)
        );
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn an_early_stop_names_the_fault_that_started_it_before_its_effect() {
    // The sensor frames stop at 1 s: the node's watchdog latches SensorTimeout, the plant gets
    // no command and gives up after its miss policy; the message and stop_cause name the
    // SensorTimeout first, then what ended the run.
    let dir = tmp("cause");
    let o = hil(&[
        "run",
        "--compensation",
        "on",
        "--duration",
        "4",
        "--settle",
        "1",
        "--inject",
        "sensors_stop_s=1",
        "--lockstep-timeout-s",
        "0.001",
        "--quiet",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = text(&o.stderr);
    let m = metrics(&dir);
    let cause = m["stop_cause"].as_str().unwrap();
    let fault = cause
        .find("controller fault SensorTimeout at t = ")
        .expect(cause);
    let then = cause.find("; then ").expect(cause);
    assert_eq!(fault, 0, "the fault comes first: {cause}");
    assert!(then > fault, "{cause}");
    assert!(cause.contains("deadline misses"), "{cause}");
    assert!(
        err.contains(cause),
        "the printed error is stop_cause: {err}"
    );
    let t_fault: f64 = cause["controller fault SensorTimeout at t = ".len()..]
        .split(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(t_fault > 1.0 && t_fault < 1.1, "{cause}");
    let _ = std::fs::remove_dir_all(dir);
}
