//! The `hil` command line: bad arguments give a clear error and a non-zero exit; a config file
//! written by a run reproduces it; unknown or missing keys are errors that name the key.

use std::path::PathBuf;

mod support;
use support::{hil, stderr};

fn tmp(tag: &str) -> PathBuf {
    support::tmp("cli", tag)
}

#[test]
fn unknown_flag_is_rejected() {
    let o = hil(&["run", "--no-such-flag"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--no-such-flag"), "{}", stderr(&o));
}

#[test]
fn non_positive_duration_is_rejected() {
    for d in ["-1", "0", "nan"] {
        let o = hil(&[
            "run",
            "--compensation",
            "on",
            "--duration",
            d,
            "--quiet",
            "--out",
            tmp("dur").to_str().unwrap(),
        ]);
        assert!(!o.status.success(), "duration {d} accepted");
        assert!(stderr(&o).contains("duration"), "{}", stderr(&o));
    }
}

#[test]
fn unwritable_output_directory_is_rejected() {
    let o = hil(&[
        "run",
        "--compensation",
        "on",
        "--duration",
        "0.1",
        "--settle",
        "0",
        "--quiet",
        "--out",
        "/proc/hil-cannot-write-here",
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("/proc/hil-cannot-write-here"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn controller_kinds_that_need_an_interface_say_so() {
    let o = hil(&[
        "run",
        "--controller",
        "sil",
        "--duration",
        "0.1",
        "--quiet",
        "--out",
        tmp("sil").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--iface"), "{}", stderr(&o));
    // Values in any case; the kind named as the command line writes it.
    let o = hil(&[
        "run",
        "--controller",
        "SIL",
        "--compensation",
        "ON",
        "--quiet",
        "--out",
        tmp("sil").to_str().unwrap(),
    ]);
    assert!(
        stderr(&o).contains("--controller sil needs a CAN interface"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_written_config_reproduces_the_run_and_bad_keys_are_named() {
    let a = tmp("cfg-a");
    let o = hil(&[
        "run",
        "--compensation",
        "on",
        "--duration",
        "0.5",
        "--settle",
        "0.2",
        "--quiet",
        "--out",
        a.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in [
        "config.json",
        "metrics.json",
        "trace.csv",
        "frames.log",
        "fig_tracking.svg",
    ] {
        assert!(a.join("compensation_on").join(f).is_file(), "{f} missing");
    }
    let cfg = a.join("compensation_on/config.json");
    let b = tmp("cfg-b");
    let o = hil(&[
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--compensation",
        "on",
        "--quiet",
        "--out",
        b.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let ta = std::fs::read_to_string(a.join("compensation_on/trace.csv")).unwrap();
    let tb = std::fs::read_to_string(b.join("compensation_on/trace.csv")).unwrap();
    assert_eq!(ta.lines().count(), 501);
    assert!(ta == tb, "the config file did not reproduce the run");

    let text = std::fs::read_to_string(&cfg).unwrap();
    let unknown = text.replacen("\"duration_s\"", "\"duration_s\": 1.0, \"durashun_s\"", 1);
    let bad = a.join("unknown.json");
    std::fs::write(&bad, unknown).unwrap();
    let o = hil(&[
        "run",
        "--config",
        bad.to_str().unwrap(),
        "--quiet",
        "--out",
        tmp("cfg-c").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("durashun_s"), "{}", stderr(&o));
    // A key of a section is named with its section; a value out of range as written.
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let u = v["controller"]
        .as_object_mut()
        .unwrap()
        .remove("u_max_nm")
        .unwrap();
    v["controller"]["u_max_nmm"] = u;
    let nested = a.join("nested.json");
    std::fs::write(&nested, v.to_string()).unwrap();
    let o = hil(&[
        "run",
        "--config",
        nested.to_str().unwrap(),
        "--quiet",
        "--out",
    ]
    .into_iter()
    .chain([tmp("cfg-e").to_str().unwrap()])
    .collect::<Vec<_>>());
    assert!(
        stderr(&o).contains("controller.u_max_nmm: unknown field"),
        "{}",
        stderr(&o)
    );
    let neg = text.replacen("\"duration_s\": 0.5", "\"duration_s\": -3", 1);
    let neg_path = a.join("neg.json");
    std::fs::write(&neg_path, neg).unwrap();
    let o = hil(&[
        "run",
        "--config",
        neg_path.to_str().unwrap(),
        "--quiet",
        "--out",
        tmp("cfg-f").to_str().unwrap(),
    ]);
    assert!(
        stderr(&o).contains("duration_s = -3 is outside its allowed range"),
        "{}",
        stderr(&o)
    );

    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    // A plant key has no default (a gains key takes its default: tests/config_defaults.rs).
    v["plant"].as_object_mut().unwrap().remove("km_nm_rad");
    let missing = a.join("missing.json");
    std::fs::write(&missing, v.to_string()).unwrap();
    let o = hil(&[
        "run",
        "--config",
        missing.to_str().unwrap(),
        "--quiet",
        "--out",
        tmp("cfg-d").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("km_nm_rad"), "{}", stderr(&o));
    for d in [a, b] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn bus_load_prints_every_frame_and_the_worst_cycle() {
    let o = hil(&["bus-load"]);
    assert!(o.status.success());
    let out = String::from_utf8_lossy(&o.stdout);
    for name in [
        "CycleStart",
        "JointStateArm1",
        "Forces",
        "TorqueCmd",
        "Telemetry",
        "Status",
        "Fault",
    ] {
        assert!(out.contains(name), "{name} missing:\n{out}");
    }
    assert!(out.contains("worst cycle"), "{out}");
}

/// The scenario's `supervisor` section configures the node; a file without it (written before
/// the supervisor) loads with the defaults; `--supervisor off` overrides `enabled`; bad values
/// are named.
#[test]
fn the_supervisor_section_configures_the_node() {
    let a = tmp("sup-a");
    let o = hil(&[
        "run",
        "--compensation",
        "on",
        "--duration",
        "0.3",
        "--settle",
        "0.1",
        "--quiet",
        "--out",
        a.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(a.join("compensation_on/config.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["supervisor"]["enabled"], true);
    let faults = |dir: &PathBuf| -> serde_json::Value {
        let m = std::fs::read_to_string(dir.join("compensation_on/metrics.json")).unwrap();
        serde_json::from_str::<serde_json::Value>(&m).unwrap()["controller_faults"].clone()
    };
    assert_eq!(faults(&a), serde_json::json!([]));

    // Without the section: the defaults, the same run.
    let mut old = v.clone();
    old.as_object_mut().unwrap().remove("supervisor");
    let old_path = a.join("old.json");
    std::fs::write(&old_path, old.to_string()).unwrap();
    let b = tmp("sup-b");
    let o = hil(&[
        "run",
        "--config",
        old_path.to_str().unwrap(),
        "--compensation",
        "on",
        "--quiet",
        "--out",
        b.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(a.join("compensation_on/trace.csv")).unwrap(),
        std::fs::read_to_string(b.join("compensation_on/trace.csv")).unwrap()
    );

    // A 0.1 mm bound for 10 ms: the smooth start's few millimetres trip it.
    let mut tight = v.clone();
    tight["supervisor"] = serde_json::json!({"pos_err_bound_m": 1e-4, "pos_err_time_s": 0.01});
    let tight_path = a.join("tight.json");
    std::fs::write(&tight_path, tight.to_string()).unwrap();
    let c = tmp("sup-c");
    hil(&[
        "run",
        "--config",
        tight_path.to_str().unwrap(),
        "--compensation",
        "on",
        "--quiet",
        "--out",
        c.to_str().unwrap(),
    ]);
    let f = faults(&c);
    assert_eq!(f.as_array().unwrap().len(), 1, "{f}");
    assert_eq!(f[0]["code"], "TrackingDiverged");
    // The same file with --supervisor off: no fault.
    let d = tmp("sup-d");
    let o = hil(&[
        "run",
        "--config",
        tight_path.to_str().unwrap(),
        "--supervisor",
        "off",
        "--compensation",
        "on",
        "--quiet",
        "--out",
        d.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(faults(&d), serde_json::json!([]));

    let mut bad = v.clone();
    bad["supervisor"]["lambda_low_time_s"] = serde_json::json!(-1.0);
    let bad_path = a.join("bad.json");
    std::fs::write(&bad_path, bad.to_string()).unwrap();
    let o = hil(&[
        "run",
        "--config",
        bad_path.to_str().unwrap(),
        "--quiet",
        "--out",
        tmp("sup-e").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("supervisor.lambda_low_time_s"),
        "{}",
        stderr(&o)
    );
    for dir in [a, b, c, d] {
        let _ = std::fs::remove_dir_all(dir);
    }
}
