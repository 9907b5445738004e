//! `hil run` with bad input and runs that fail: a clear error naming the key and its allowed
//! range, a non-zero exit (never a panic or an abort), no file of an earlier run left behind,
//! null metrics for what was not measured, and a frames.log that records what was on the bus.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

mod support;
use support::{hil, stderr};

/// `hil` with a deadline: a run that hangs is killed and fails the test.
fn hil_within(args: &[&str], limit: Duration) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("hil starts");
    let t0 = Instant::now();
    while child.try_wait().expect("wait").is_none() {
        if t0.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("hil {args:?} did not finish within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().expect("output")
}

fn tmp(tag: &str) -> PathBuf {
    support::tmp("bad", tag)
}

/// Exit code 1 (hil's error exit), not a panic (101) or a signal.
fn assert_clean_failure(o: &Output, what: &str) {
    assert_eq!(
        o.status.code(),
        Some(1),
        "{what}: {:?}\n{}",
        o.status,
        stderr(o)
    );
    assert!(!stderr(o).contains("panicked"), "{what}: {}", stderr(o));
}

fn metrics(dir: &Path) -> serde_json::Value {
    support::json(&dir.join("metrics.json"))
}

/// The default scenario as a JSON value (what `config.json` of a default run holds).
fn default_config() -> serde_json::Value {
    serde_json::to_value(host_hil::run::session::Scenario::default()).unwrap()
}

/// A config file of the default scenario with a settled window from `settle_s`.
fn settled_from(dir: &Path, settle_s: f64) -> PathBuf {
    let v = with(
        &default_config(),
        &["settle_s"],
        serde_json::json!(settle_s),
    );
    write_config(dir, "settle.json", &v)
}

/// `base` with the value at `path` (keys and array indices) replaced.
fn with(base: &serde_json::Value, path: &[&str], value: serde_json::Value) -> serde_json::Value {
    let mut v = base.clone();
    let mut at = &mut v;
    for k in path {
        at = match k.parse::<usize>() {
            Ok(i) => &mut at[i],
            Err(_) => &mut at[*k],
        };
    }
    *at = value;
    v
}

fn write_config(dir: &Path, name: &str, v: &serde_json::Value) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let p = dir.join(name);
    // serde_json writes 1e39 as a float literal, which reads back as +inf in an f32 field.
    std::fs::write(&p, v.to_string()).unwrap();
    p
}

#[test]
fn a_failed_run_leaves_no_result_of_an_earlier_run() {
    let dir = tmp("stale");
    let cfg = settled_from(&tmp("stale-cfg"), 0.1);
    let o = hil(&[
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--duration",
        "0.3",
        "--quiet",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in [
        "compensation_on/metrics.json",
        "compensation_off/metrics.json",
        "comparison.svg",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing after the good run");
    }
    // The object starts out of the arms' reach: the first case fails at t = 0.
    let bad = with(
        &default_config(),
        &["plant", "x1_0_m"],
        serde_json::json!(5.0),
    );
    let cfg = write_config(&tmp("stale-cfg"), "bad.json", &bad);
    let o = hil(&[
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--quiet",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_clean_failure(&o, "out of reach");
    assert!(stderr(&o).contains("reach"), "{}", stderr(&o));
    // What ran is written (nothing, at t = 0), with the cause; nothing of the good run is left.
    let m = metrics(&dir.join("compensation_on"));
    assert_eq!(m["completed"], false);
    assert_eq!(m["stop_time_s"], 0.0);
    assert!(m["stop_cause"].as_str().unwrap().contains("reach"), "{m}");
    assert!(m["pos_err_max_m"].is_null(), "{m}");
    for f in [
        "compensation_off/metrics.json",
        "compensation_off/trace.csv",
        "compensation_off/frames.log",
        "comparison.svg",
    ] {
        assert!(!dir.join(f).exists(), "{f} of the earlier run was left");
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_run_that_would_measure_nothing_is_refused_before_it_clears_anything() {
    let dir = tmp("empty-window");
    let case = dir.join("compensation_on");
    // A window the run reaches, stated on the command line: measured, and it passes.
    let o = hil(&[
        "run",
        "--compensation",
        "on",
        "--duration",
        "3",
        "--settle",
        "2",
        "--quiet",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let m = metrics(&case);
    assert_eq!(m["settled_samples"], 1000);
    assert!(m["pos_err_max_m"].as_f64().unwrap() > 0.0, "{m}");
    let before = std::fs::read(case.join("metrics.json")).unwrap();
    // Shorter than the 5 s settled window: known before the run, refused before it clears
    // the results above.
    let o = hil(&[
        "run",
        "--compensation",
        "on",
        "--duration",
        "3",
        "--quiet",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_clean_failure(&o, "--duration 3");
    assert!(
        stderr(&o).contains("settle_s = 5 s would be empty"),
        "{}",
        stderr(&o)
    );
    assert_eq!(std::fs::read(case.join("metrics.json")).unwrap(), before);
    assert!(case.join("trace.csv").is_file() && case.join("frames.log").is_file());

    // Runs that would compute nothing at all are refused before they start.
    let o = hil(&[
        "run",
        "--compensation",
        "on",
        "--duration",
        "1e-4",
        "--quiet",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_clean_failure(&o, "--duration 1e-4");
    assert!(
        stderr(&o).contains("shorter than one control period"),
        "{}",
        stderr(&o)
    );
    let base = default_config();
    let cfgdir = tmp("empty-window-cfg");
    for (path, value, key) in [
        (&["duration_s"][..], serde_json::json!(-1.0), "duration_s"),
        (&["duration_s"][..], serde_json::json!(0.0), "duration_s"),
        (&["settle_s"][..], serde_json::json!(1e9), "settle_s"),
        (
            &["plant", "dt_s"][..],
            serde_json::json!(-0.001),
            "plant.dt_s",
        ),
    ] {
        let cfg = write_config(&cfgdir, "c.json", &with(&base, path, value.clone()));
        let o = hil(&[
            "run",
            "--config",
            cfg.to_str().unwrap(),
            "--quiet",
            "--out",
            dir.to_str().unwrap(),
        ]);
        assert_clean_failure(&o, key);
        assert!(stderr(&o).contains(key), "{key} = {value}: {}", stderr(&o));
    }
    for d in [dir, cfgdir] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn a_run_that_stops_early_reports_null_settled_errors_its_time_and_cause() {
    // The controller goes silent at 0.2 s: the plant gives up after 500 missed cycles.
    let dir = tmp("early");
    let o = hil(&[
        "run",
        "--compensation",
        "on",
        "--duration",
        "8",
        "--inject",
        "controller_silent_s=0.2",
        "--lockstep-timeout-s",
        "0.001",
        "--quiet",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_clean_failure(&o, "silent controller");
    let case = dir.join("compensation_on");
    let m = metrics(&case);
    assert_eq!(m["completed"], false);
    let t = m["stop_time_s"].as_f64().unwrap();
    assert!(t > 0.2 && t < 1.0, "stopped at {t}");
    assert!(m["stop_cause"].as_str().unwrap().contains("silent"), "{m}");
    for k in [
        "pos_err_max_m",
        "pos_err_rms_m",
        "contact_force_err_rms_n",
        "internal_force_err_rms_n",
    ] {
        assert!(m[k].is_null(), "{k}: {}", m[k]);
    }
    // The trace holds what ran.
    let rows = std::fs::read_to_string(case.join("trace.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert_eq!(rows as u64, m["steps"].as_u64().unwrap());

    // A plant that blows up (J_m x3.5, no supervisor) after the settled window started: what
    // ran is written, and the window it did not finish is not measured.
    let mut blow = with(
        &default_config(),
        &["plant", "jm_kg_m2"],
        serde_json::json!(17.5),
    );
    blow = with(&blow, &["supervisor", "enabled"], serde_json::json!(false));
    blow = with(&blow, &["settle_s"], serde_json::json!(1.0));
    let cfg = write_config(&tmp("early-cfg"), "blow.json", &blow);
    let o = hil(&[
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--compensation",
        "on",
        "--duration",
        "5",
        "--quiet",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_clean_failure(&o, "blow-up");
    let m = metrics(&case);
    assert_eq!(m["completed"], false);
    assert!(m["stop_cause"].as_str().unwrap().contains("reach"), "{m}");
    assert!(m["settled_samples"].as_u64().unwrap() > 0, "{m}");
    assert!(m["pos_err_max_m"].is_null(), "{m}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn extreme_arguments_give_errors_not_panics_or_aborts() {
    let dir = tmp("extreme");
    let out = dir.to_str().unwrap();
    let base = default_config();
    let cfgdir = tmp("extreme-cfg");
    for dt in [0.0, 1e-300] {
        let cfg = write_config(
            &cfgdir,
            "dt.json",
            &with(&base, &["plant", "dt_s"], serde_json::json!(dt)),
        );
        let o = hil(&[
            "run",
            "--config",
            cfg.to_str().unwrap(),
            "--quiet",
            "--out",
            out,
        ]);
        assert_clean_failure(&o, "plant dt_s");
        assert!(stderr(&o).contains("plant.dt_s"), "{}", stderr(&o));
    }
    let o = hil(&[
        "run",
        "--lockstep-timeout-s",
        "1e20",
        "--duration",
        "0.1",
        "--quiet",
        "--out",
        out,
    ]);
    assert_clean_failure(&o, "--lockstep-timeout-s 1e20");
    assert!(
        stderr(&o).contains("--lockstep-timeout-s must be in (0, 3600]"),
        "{}",
        stderr(&o)
    );
    // A 10⁵ s run is not held in memory: it starts at once (and here ends when the controller
    // goes silent) instead of reserving a trace of 10⁸ rows. Its files would take ~65 GB, more
    // than a test machine may have free (the free-space check would refuse it): metrics only.
    let o = hil_within(
        &[
            "run",
            "--compensation",
            "on",
            "--duration",
            "1e5",
            "--no-trace",
            "--no-frames-log",
            "--inject",
            "controller_silent_s=0.05",
            "--lockstep-timeout-s",
            "0.001",
            "--quiet",
            "--out",
            out,
        ],
        Duration::from_secs(60),
    );
    assert_clean_failure(&o, "--duration 1e5");
    assert!(stderr(&o).contains("silent"), "{}", stderr(&o));
    // What a config read may take is bounded.
    let o = hil_within(
        &["run", "--config", "/dev/zero", "--quiet", "--out", out],
        Duration::from_secs(30),
    );
    assert_clean_failure(&o, "--config /dev/zero");
    assert!(
        stderr(&o).contains("/dev/zero") && stderr(&o).contains("larger than"),
        "{}",
        stderr(&o)
    );
    for d in [dir, cfgdir] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn every_bad_config_value_is_named_with_its_allowed_range() {
    let base = default_config();
    let dir = tmp("ranges");
    let out = tmp("ranges-out");
    let cases: &[(&[&str], serde_json::Value, &str)] = &[
        (
            &["plant", "arms", "0", "m1_kg"],
            serde_json::json!(1e308),
            "plant.arms[0].m1_kg",
        ),
        (
            &["plant", "arms", "1", "m2_kg"],
            serde_json::json!(-1.0),
            "plant.arms[1].m2_kg",
        ),
        (
            &["plant", "arms", "0", "l1_m"],
            serde_json::json!(0.0),
            "plant.arms[0].l1_m",
        ),
        (
            &["plant", "km_nm_rad"],
            serde_json::json!(0.0),
            "plant.km_nm_rad",
        ),
        (
            &["plant", "hysteresis", "c"],
            serde_json::json!(0.0),
            "plant.hysteresis.c",
        ),
        (
            &["plant", "hysteresis", "a"],
            serde_json::json!(-1.0),
            "plant.hysteresis.a",
        ),
        (
            &["plant", "disturbance", "amp_nm", "0"],
            serde_json::json!(1e6),
            "plant.disturbance.amp_nm[0]",
        ),
        (
            &["plant", "substeps"],
            serde_json::json!(0),
            "plant.substeps",
        ),
        (
            &["plant", "substeps"],
            serde_json::json!(1_000_000_000u32),
            "plant.substeps",
        ),
        (
            &["plant", "dt_s"],
            serde_json::json!(0.01),
            "controller.dt_s",
        ),
        (
            &["controller", "arms", "0", "m1_kg"],
            serde_json::json!(-0.85),
            "controller.arms[0].m1_kg",
        ),
        (
            &["controller", "object", "m0_kg"],
            serde_json::json!(-1.7),
            "controller.object.m0_kg",
        ),
        (
            &["controller", "lambda_d_n"],
            serde_json::json!(-10.0),
            "controller.lambda_d_n",
        ),
        (
            &["controller", "gains", "kappa"],
            serde_json::json!(1e39),
            "controller.gains.kappa",
        ),
        (
            &["controller", "km_nm_rad"],
            serde_json::json!(0.0),
            "controller.km_nm_rad",
        ),
        (
            &["controller", "arms", "1", "elbow_sign"],
            serde_json::json!(0.0),
            "controller.arms[1].elbow_sign",
        ),
    ];
    for (path, value, key) in cases {
        let cfg = write_config(&dir, "c.json", &with(&base, path, value.clone()));
        let o = hil_within(
            &[
                "run",
                "--config",
                cfg.to_str().unwrap(),
                "--compensation",
                "on",
                "--quiet",
                "--out",
                out.to_str().unwrap(),
            ],
            Duration::from_secs(30),
        );
        assert_clean_failure(&o, key);
        let e = stderr(&o);
        assert!(e.contains(key), "{key} = {value}: {e}");
        assert!(
            e.contains("allowed range") || e.contains("must be equal"),
            "{key} = {value}: no range in {e}"
        );
        assert!(
            !out.join("compensation_on/metrics.json").exists(),
            "{key}: a run was written"
        );
    }
    for d in [dir, out] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn an_io_error_names_the_file_and_stops_the_run_at_once() {
    // A file size limit of 64 blocks (32 or 64 KiB, as the shell counts): frames.log reaches it
    // within the first ~0.2 s of a 20 s run. SIGXFSZ ignored, so the write fails with EFBIG.
    let dir = tmp("efbig");
    let script = format!(
        "trap '' XFSZ; ulimit -f 64; exec '{}' run --compensation on --duration 20 --quiet --out '{}'",
        env!("CARGO_BIN_EXE_hil"),
        dir.display()
    );
    let o = Command::new("sh")
        .args(["-c", &script])
        .output()
        .expect("sh runs");
    assert_clean_failure(&o, "file size limit");
    let e = stderr(&o);
    assert!(
        e.contains("writing") && e.contains(&dir.display().to_string()),
        "{e}"
    );
    assert!(!e.contains("controller:"), "the controller is blamed: {e}");
    let m = metrics(&dir.join("compensation_on"));
    assert_eq!(m["completed"], false);
    assert!(m["stop_time_s"].as_f64().unwrap() < 2.0, "ran on: {m}");
    let _ = std::fs::remove_dir_all(dir);
}

/// Sensor frames (CycleStart, JointStateArm1/2, Forces) in a frames.log, and how many of them
/// fail their CRC (sensor parts checked in the cycle of the last CycleStart, as bound).
fn sensor_frames(log: &str) -> (u64, u64) {
    let (mut n, mut bad) = (0, 0);
    let mut cycle = can_protocol::CycleFollower::new();
    for line in log.lines() {
        let mut parts = line.split_whitespace();
        let _t = parts.next();
        let _iface = parts.next();
        let frame = parts.next().expect("frame");
        let (id, data) = frame.split_once("##").expect("FD frame");
        let id = can_protocol::StandardId::new(u16::from_str_radix(id, 16).unwrap()).unwrap();
        let name = can_protocol::FrameKind::from_id(id).map(|k| k.def().name);
        let sensor = ["CycleStart", "JointStateArm1", "JointStateArm2", "Forces"];
        if !name.is_some_and(|n| sensor.contains(&n)) {
            continue;
        }
        let bytes: Vec<u8> = (1..data.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&data[i..i + 2], 16).unwrap())
            .collect();
        let raw = can_protocol::RawFrame::new(id, &bytes).unwrap();
        n += 1;
        if cycle.view(&raw).and_then(|v| v.decode()).is_err() {
            bad += 1;
        }
    }
    (n, bad)
}

#[test]
fn frames_log_records_the_frames_as_injected() {
    let dir = tmp("inject-log");
    let cfg = settled_from(&tmp("inject-log-cfg"), 0.1);
    let o = hil(&[
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--compensation",
        "on",
        "--duration",
        "0.5",
        "--inject",
        "corrupt=0.02,drop=0.02,duplicate=0.02,seed=5",
        "--lockstep-timeout-s",
        "0.01",
        "--quiet",
        "--out",
        dir.to_str().unwrap(),
    ]);
    let dir = dir.join("compensation_on");
    let m = metrics(&dir);
    assert!(m["completed"] == true, "{}\n{m}", stderr(&o));
    let inj = &m["injected"];
    let (dropped, duplicated, corrupted) = (
        inj["dropped"].as_u64().unwrap(),
        inj["duplicated"].as_u64().unwrap(),
        inj["corrupted"].as_u64().unwrap(),
    );
    assert!(dropped > 0 && duplicated > 0 && corrupted > 0, "{inj}");
    let sent: u64 = ["CycleStart", "JointStateArm1", "JointStateArm2", "Forces"]
        .iter()
        .map(|k| m["frames_tx"][k].as_u64().unwrap())
        .sum();
    let (logged, bad_crc) =
        sensor_frames(&std::fs::read_to_string(dir.join("frames.log")).unwrap());
    assert_eq!(logged, sent - dropped + duplicated, "sent {sent}, {inj}");
    assert!(
        bad_crc >= corrupted,
        "{bad_crc} frames with a bad CRC logged, {corrupted} corrupted"
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn real_time_frames_log_has_one_monotonic_time_base() {
    let dir = tmp("rt-log");
    let cfg = settled_from(&tmp("rt-log-cfg"), 0.1);
    let o = hil(&[
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--compensation",
        "on",
        "--timing",
        "realtime",
        "--duration",
        "0.3",
        "--watchdog-cycles",
        "50",
        "--quiet",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let log = std::fs::read_to_string(dir.join("compensation_on/frames.log")).unwrap();
    let t: Vec<f64> = log
        .lines()
        .map(|l| l[1..l.find(')').unwrap()].parse().unwrap())
        .collect();
    assert!(t.len() > 1000, "{} frames", t.len());
    assert!(t[0] >= 0.0);
    for (i, w) in t.windows(2).enumerate() {
        assert!(
            w[1] >= w[0],
            "frames.log runs backwards at line {}: {} then {}",
            i + 2,
            w[0],
            w[1]
        );
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// Peak resident memory (VmHWM) of a `hil` run, kB: read from /proc while it runs (the peak
/// only grows, so the last read before it exits is at least the peak up to then).
fn peak_rss_kb(args: &[&str]) -> u64 {
    let mut child = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("hil starts");
    let status = format!("/proc/{}/status", child.id());
    let mut peak = 0;
    while child.try_wait().expect("wait").is_none() {
        if let Ok(s) = std::fs::read_to_string(&status) {
            if let Some(l) = s.lines().find(|l| l.starts_with("VmHWM:")) {
                let kb: u64 = l.split_whitespace().nth(1).unwrap().parse().unwrap();
                peak = peak.max(kb);
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(child.wait().unwrap().success(), "hil {args:?} failed");
    peak
}

#[test]
fn memory_stays_flat_in_the_length_of_the_run() {
    let dir = tmp("flat");
    let out = dir.to_str().unwrap();
    let run = |d: &str| {
        peak_rss_kb(&[
            "run",
            "--compensation",
            "on",
            "--duration",
            d,
            "--quiet",
            "--out",
            out,
        ])
    };
    let short = run("6");
    let long = run("60");
    // Keeping 60 000 rows of ~560 B would add ~30 MB; streamed, the two peaks are alike.
    assert!(
        long < short + 8 * 1024,
        "peak RSS {long} kB for 60 s against {short} kB for 6 s"
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// Sensor parts replayed from 256 cycles before, with the genuine parts' tags and alive
/// counters, are rejected by the controller and change nothing: the trace equals the clean
/// run's. (Before the parts were bound to their cycle, the replays were used and the genuine
/// parts rejected as repeated.)
#[test]
fn replayed_sensor_parts_change_nothing() {
    let cfg = settled_from(&tmp("replay-cfg"), 0.1);
    let run = |tag: &str, inject: Option<&str>| {
        let dir = tmp(tag);
        let mut args = vec![
            "run",
            "--config",
            cfg.to_str().unwrap(),
            "--compensation",
            "on",
            "--duration",
            "0.8",
            "--lockstep-timeout-s",
            "0.05",
            "--quiet",
            "--out",
            dir.to_str().unwrap(),
        ];
        if let Some(i) = inject {
            args.extend(["--inject", i]);
        }
        let o = hil(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        dir.join("compensation_on")
    };
    let clean = run("replay-clean", None);
    let replayed = run("replay-on", Some("replay=0.2,seed=11"));
    let m = metrics(&replayed);
    let n = m["injected"]["replayed"].as_u64().unwrap();
    // 3 parts per cycle from cycle 256 on, 20 % of them.
    assert!(n > 100, "{m}");
    assert!(
        m["controller_rejected"]["total"].as_u64().unwrap() > 0,
        "{m}"
    );
    assert_eq!(m["deadline_misses"], 0, "{m}");
    let trace = |d: &Path| std::fs::read(d.join("trace.csv")).unwrap();
    assert!(
        trace(&clean) == trace(&replayed),
        "the replays changed the trace"
    );
    for d in [clean, replayed] {
        let _ = std::fs::remove_dir_all(d.parent().unwrap());
    }
}

/// Every file under `dir` with its bytes, relative to `dir`.
fn tree(dir: &Path) -> std::collections::BTreeMap<PathBuf, Vec<u8>> {
    let mut out = std::collections::BTreeMap::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                todo.push(p);
            } else {
                out.insert(
                    p.strip_prefix(dir).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

#[test]
fn a_single_case_writes_its_own_folder_and_touches_nothing_else() {
    let dir = tmp("single");
    let cfg = settled_from(&tmp("single-cfg"), 0.1);
    let out = dir.to_str().unwrap();
    let both = hil(&[
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--duration",
        "0.3",
        "--quiet",
        "--out",
        out,
    ]);
    assert!(both.status.success(), "{}", stderr(&both));
    let before = tree(&dir);
    let o = hil(&[
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--compensation",
        "on",
        "--duration",
        "0.4",
        "--quiet",
        "--out",
        out,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains(&format!("wrote {out}/compensation_on")),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    let after = tree(&dir);
    // compensation_off and comparison.svg are the pair's, byte for byte; nothing in OUT itself.
    for (f, bytes) in &before {
        if !f.starts_with("compensation_on") {
            assert!(after.get(f) == Some(bytes), "{} changed", f.display());
        }
    }
    assert!(after
        .keys()
        .all(|f| f.starts_with("compensation_on") || before.contains_key(f)));
    assert_eq!(metrics(&dir.join("compensation_on"))["steps"], 400);
    // README's next commands find the recording.
    let o = hil(&[
        "decode",
        &format!("{out}/compensation_on/frames.log"),
        "--out",
        &format!("{out}/signals.csv"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for d in [dir, tmp("single-cfg")] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn a_run_that_cannot_start_leaves_the_earlier_results_as_they_were() {
    let dir = tmp("cannot-start");
    let cfg = settled_from(&tmp("cannot-start-cfg"), 0.1);
    let out = dir.to_str().unwrap();
    let o = hil(&[
        "run",
        "--config",
        cfg.to_str().unwrap(),
        "--duration",
        "0.3",
        "--quiet",
        "--out",
        out,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let before = tree(&dir);
    let no_image = dir.join("no-such.elf");
    for (args, says) in [
        // No such interface (on a kernel without CAN: no CAN at all).
        (vec!["--iface", "hilnone0"], "cannot open CAN interface"),
        (
            vec![
                "--controller",
                "qemu",
                "--firmware",
                no_image.to_str().unwrap(),
            ],
            "cannot start the controller: QEMU firmware image",
        ),
        (
            vec!["--controller", "sil"],
            "--controller sil needs a CAN interface",
        ),
        (
            vec!["--controller", "qemu", "--timing", "realtime"],
            "lockstep only",
        ),
    ] {
        for case in [&["--compensation", "on"][..], &[]] {
            let mut a = vec!["run", "--duration", "6", "--quiet", "--out", out];
            a.extend(&args);
            a.extend(case);
            let o = hil(&a);
            assert_clean_failure(&o, &format!("{a:?}"));
            assert!(stderr(&o).contains(says), "{a:?}: {}", stderr(&o));
            assert!(tree(&dir) == before, "{a:?} changed {out}");
        }
    }
    for d in [dir, tmp("cannot-start-cfg")] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn a_controller_that_dies_as_it_starts_leaves_metrics_saying_so() {
    // A "qemu-system-arm" that exits at once: the image exists, QEMU is on PATH, so the run
    // starts, clears the case folder and finds its controller gone.
    let dir = tmp("dies");
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let fake = bin.join("qemu-system-arm");
    std::fs::write(&fake, "#!/bin/sh\necho 'fake QEMU: no board' >&2\nexit 3\n").unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let image = dir.join("fw.elf");
    std::fs::write(&image, b"not an image").unwrap();
    let out = dir.join("out");
    let path = format!(
        "{}:{}",
        bin.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let o = Command::new(env!("CARGO_BIN_EXE_hil"))
        .args([
            "run",
            "--controller",
            "qemu",
            "--compensation",
            "on",
            "--duration",
            "6",
        ])
        .args(["--quiet", "--firmware"])
        .arg(&image)
        .arg("--out")
        .arg(&out)
        .env("PATH", path)
        .output()
        .unwrap();
    assert_clean_failure(&o, "a QEMU that exits");
    assert!(stderr(&o).contains("did not start"), "{}", stderr(&o));
    let m = metrics(&out.join("compensation_on"));
    assert_eq!(m["completed"], false, "{m}");
    assert_eq!(m["steps"], 0, "{m}");
    assert!(m["pos_err_max_m"].is_null(), "{m}");
    assert!(
        m["stop_cause"].as_str().unwrap().contains("QEMU exited"),
        "{m}"
    );
    let _ = std::fs::remove_dir_all(dir);
}
