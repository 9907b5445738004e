//! `hil check DIR` and `hil frames`: the verdict on a run folder comes from the acceptance
//! thresholds in code (exit code 0 only on PASS, the failed criterion named), and scripts get
//! frame identifiers from the frame table.

use std::path::{Path, PathBuf};

mod support;
use support::{hil, stdout};

/// A short clean run (0.5 s, compensation on) into a fresh folder; its case folder.
fn short_run(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hil-check-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let o = hil(&[
        "run",
        "--compensation",
        "on",
        "--duration",
        "0.5",
        "--settle",
        "0",
        "--quiet",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    dir.join("compensation_on")
}

/// Rewrite metrics.json with `f` applied to its object.
fn edit_metrics(dir: &Path, f: impl FnOnce(&mut serde_json::Map<String, serde_json::Value>)) {
    let p = dir.join("metrics.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    f(v.as_object_mut().unwrap());
    std::fs::write(&p, serde_json::to_string_pretty(&v).unwrap()).unwrap();
}

fn line<'a>(out: &'a str, name: &str) -> &'a str {
    out.lines()
        // A threshold's line names it for people and, in parentheses, as metrics.json does.
        .find(|l| l.split_whitespace().nth(1) == Some(name) || l.contains(&format!(" ({name}) ")))
        .unwrap_or_else(|| panic!("no line for {name} in:\n{out}"))
}

#[test]
fn a_short_clean_run_passes_with_the_settled_thresholds_skipped() {
    let dir = short_run("clean");
    let o = hil(&[
        "check",
        dir.to_str().unwrap(),
        "--clean",
        "--same-as",
        dir.to_str().unwrap(),
    ]);
    let out = stdout(&o);
    assert!(o.status.success(), "{out}");
    assert!(line(&out, "pos_err_max_m").contains("skip"), "{out}");
    assert!(line(&out, "lambda_min_n").contains("PASS"), "{out}");
    assert!(line(&out, "deadline_misses").contains("PASS"), "{out}");
    assert!(out.lines().last().unwrap().starts_with("PASS"), "{out}");
}

#[test]
fn a_threshold_missed_over_a_long_enough_window_fails_and_is_named() {
    let dir = short_run("long");
    edit_metrics(&dir, |m| {
        m.insert("sim_time_s".into(), 20.0.into());
        m.insert("pos_err_max_m".into(), 2e-3.into());
        m.insert("contact_force_err_rms_n".into(), 0.05.into());
    });
    let o = hil(&["check", dir.to_str().unwrap()]);
    let out = stdout(&o);
    assert_eq!(o.status.code(), Some(1), "{out}");
    assert!(line(&out, "pos_err_max_m").contains("FAIL"), "{out}");
    assert!(
        line(&out, "contact_force_err_rms_n").contains("PASS"),
        "{out}"
    );
}

#[test]
fn lift_off_fails_even_in_a_short_run() {
    let dir = short_run("lift");
    edit_metrics(&dir, |m| {
        m.insert("lambda_min_n".into(), (-0.5).into());
    });
    let o = hil(&["check", dir.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(line(&stdout(&o), "lambda_min_n").contains("FAIL"));
}

#[test]
fn clean_requires_no_deadline_misses_and_no_faults() {
    let dir = short_run("unclean");
    edit_metrics(&dir, |m| {
        m.insert("deadline_misses".into(), 3.into());
    });
    let d = dir.to_str().unwrap();
    assert!(hil(&["check", d]).status.success());
    let o = hil(&["check", d, "--clean"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(line(&stdout(&o), "deadline_misses").contains("FAIL"));
}

#[test]
fn a_different_torque_command_or_trace_fails_same_as() {
    let (a, b) = (short_run("same-a"), short_run("same-b"));
    let (da, db) = (a.to_str().unwrap(), b.to_str().unwrap());
    assert!(hil(&["check", da, "--same-as", db]).status.success());
    // Change one data byte of one TorqueCmd frame of b's log.
    let log = std::fs::read_to_string(b.join("frames.log")).unwrap();
    // candump's FD form: "ID##", one flags digit, then the data.
    let tag = format!(" {:03X}##", can_protocol::FrameKind::TorqueCmd.def().id);
    let at = log.find(&tag).expect("a TorqueCmd frame") + tag.len() + 1;
    let mut bytes = log.into_bytes();
    bytes[at] = if bytes[at] == b'0' { b'1' } else { b'0' };
    std::fs::write(b.join("frames.log"), bytes).unwrap();
    let o = hil(&["check", da, "--same-as", db]);
    assert_eq!(o.status.code(), Some(1));
    let out = stdout(&o);
    assert!(line(&out, "TorqueCmd").contains("FAIL"), "{out}");
    assert!(line(&out, "trace.csv").contains("PASS"), "{out}");
}

#[test]
fn a_missing_run_folder_is_an_error_that_names_the_file() {
    let o = hil(&["check", "/nonexistent/run"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("metrics.json"));
}

#[test]
fn frames_prints_the_table_and_single_ids() {
    let o = hil(&["frames", "--id", "TorqueCmd"]);
    assert!(o.status.success());
    assert_eq!(stdout(&o), "110\n");
    let o = hil(&["frames", "--id", "NoSuchFrame"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("NoSuchFrame"));
    let o = hil(&["frames"]);
    assert!(stdout(&o)
        .lines()
        .any(|l| l.starts_with("CycleStart") && l.contains(" 100 ")));
}
