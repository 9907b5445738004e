//! `hil campaign`: the same campaign.csv and summary.json whatever --jobs, sharded and merged
//! or not; --draw reproduces a draw's metrics and `hil run --config` reproduces --draw; bad
//! spread files name the offending key; the torque-effort metrics match hand-computed values;
//! a controller fault ends a campaign run as not completed.

use host_hil::run::session::{EffortAcc, Scenario};
use std::path::{Path, PathBuf};
use std::process::Output;

mod support;
use support::hil;

fn ok(args: &[&str]) -> Output {
    let o = hil(args);
    assert!(
        o.status.success(),
        "hil {args:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn tmp(tag: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("hil-campaign-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    std::fs::create_dir_all(&p).unwrap();
    p
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// A short base scenario (2 s, settled from 0.5 s) so a campaign test takes seconds.
fn base_config(dir: &Path) -> PathBuf {
    let scn = Scenario {
        duration_s: 2.0,
        settle_s: 0.5,
        ..Scenario::default()
    };
    let p = dir.join("base.json");
    std::fs::write(&p, serde_json::to_string_pretty(&scn).unwrap()).unwrap();
    p
}

fn campaign(base: &Path, out: &Path, extra: &[&str]) {
    let mut args = vec![
        "campaign",
        "--draws",
        "6",
        "--seed",
        "7",
        "--quiet",
        "--config",
        base.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    ok(&args);
}

#[test]
fn jobs_and_shards_do_not_change_a_byte_and_draw_reproduces_a_row() {
    let root = tmp("det");
    let base = base_config(&root);
    let (j1, j2, s1, s2, merged, one) = (
        root.join("j1"),
        root.join("j2"),
        root.join("s1"),
        root.join("s2"),
        root.join("merged"),
        root.join("draw3"),
    );
    campaign(&base, &j1, &["--jobs", "1"]);
    campaign(&base, &j2, &["--jobs", "2"]);
    campaign(&base, &s1, &["--jobs", "1", "--shard", "1/2"]);
    campaign(&base, &s2, &["--jobs", "2", "--shard", "2/2"]);
    ok(&[
        "campaign",
        "merge",
        s1.to_str().unwrap(),
        s2.to_str().unwrap(),
        "--out",
        merged.to_str().unwrap(),
    ]);
    let csv = read(&j1.join("campaign.csv"));
    let summary = read(&j1.join("summary.json"));
    for d in [&j2, &merged] {
        assert_eq!(read(&d.join("campaign.csv")), csv, "{}", d.display());
        assert_eq!(read(&d.join("summary.json")), summary, "{}", d.display());
    }
    // A shard holds only its draws (index mod 2 = K − 1) and no summary.
    let s1_draws: Vec<String> = read(&s1.join("campaign.csv"))
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().to_string())
        .collect();
    assert_eq!(s1_draws, ["0", "0", "2", "2", "4", "4"]);
    assert!(!s1.join("summary.json").exists());

    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 1 + 12, "header + 6 draws × on/off");
    let header: Vec<&str> = lines[0].split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let row = |draw: &str, comp: &str| -> Vec<&str> {
        lines
            .iter()
            .map(|l| l.split(',').collect::<Vec<_>>())
            .find(|c| c[0] == draw && c[1] == comp)
            .unwrap()
    };
    // On and off of a draw share its plant; two draws differ.
    assert_eq!(row("3", "on")[col("m0_kg")], row("3", "off")[col("m0_kg")]);
    assert_ne!(row("3", "on")[col("m0_kg")], row("4", "on")[col("m0_kg")]);
    let s: serde_json::Value = serde_json::from_str(&summary).unwrap();
    assert_eq!(s["on"]["runs"], 6);
    assert_eq!(s["draws"], 6);
    for t in host_hil::run::acceptance::THRESHOLDS {
        assert!(s["on"]["pass_rate_per_threshold"][t.metric].is_number());
    }
    assert!(j1.join("pass_rates.svg").exists() && j1.join("worst_ratio_on_vs_off.svg").exists());
    assert!(!j1.join("trace.csv").exists() && !j1.join("frames.log").exists());

    // --draw 3 writes an ordinary run folder whose metrics are the campaign's row.
    campaign(&base, &one, &["--draw", "3"]);
    for comp in ["on", "off"] {
        let m: serde_json::Value = serde_json::from_str(&read(
            &one.join(format!("compensation_{comp}/metrics.json")),
        ))
        .unwrap();
        let r = row("3", comp);
        for (name, _) in host_hil::campaign::METRICS {
            let want: f64 = r[col(name)].parse().unwrap();
            let got = m[name].as_f64().unwrap();
            assert_eq!(got, want, "draw 3 {comp}: {name}");
        }
        assert!(one.join(format!("compensation_{comp}/trace.csv")).exists());
        assert!(one.join(format!("compensation_{comp}/frames.log")).exists());
    }
    // ... and `hil run --config` of its config.json reproduces that run byte for byte.
    let rerun = root.join("rerun");
    ok(&[
        "run",
        "--compensation",
        "on",
        "--quiet",
        "--config",
        one.join("compensation_on/config.json").to_str().unwrap(),
        "--out",
        rerun.to_str().unwrap(),
    ]);
    for f in ["trace.csv", "frames.log", "config.json"] {
        assert_eq!(
            read(&rerun.join("compensation_on").join(f)),
            read(&one.join("compensation_on").join(f)),
            "{f}"
        );
    }
    // Merging shards that do not cover the campaign is an error naming what is missing.
    let o = hil(&[
        "campaign",
        "merge",
        s1.to_str().unwrap(),
        "--out",
        root.join("bad").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("missing 1 on"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn sensors_are_deterministic_per_seed_and_draw_and_the_same_with_jobs_and_shards() {
    let root = tmp("sensors");
    let base = base_config(&root);
    let (j1, j2, s1, s2, merged, one) = (
        root.join("j1"),
        root.join("j2"),
        root.join("s1"),
        root.join("s2"),
        root.join("merged"),
        root.join("draw2"),
    );
    let typ = ["--sensors", "typical"];
    campaign(&base, &j1, &[&typ[..], &["--jobs", "1"]].concat());
    campaign(&base, &j2, &[&typ[..], &["--jobs", "2"]].concat());
    campaign(&base, &s1, &[&typ[..], &["--shard", "1/2"]].concat());
    campaign(&base, &s2, &[&typ[..], &["--shard", "2/2"]].concat());
    ok(&[
        "campaign",
        "merge",
        s1.to_str().unwrap(),
        s2.to_str().unwrap(),
        "--out",
        merged.to_str().unwrap(),
    ]);
    let csv = read(&j1.join("campaign.csv"));
    assert_eq!(read(&j2.join("campaign.csv")), csv);
    assert_eq!(read(&merged.join("campaign.csv")), csv);
    let lines: Vec<Vec<&str>> = csv.lines().map(|l| l.split(',').collect()).collect();
    let col = |name: &str| lines[0].iter().position(|h| *h == name).unwrap();
    let bias = |draw: &str, comp: &str| -> f64 {
        lines.iter().find(|c| c[0] == draw && c[1] == comp).unwrap()[col("force_bias5_n")]
            .parse()
            .unwrap()
    };
    // Each draw has its own biases within the tolerance, on and off the same.
    let b: Vec<f64> = (0..6).map(|d| bias(&d.to_string(), "on")).collect();
    assert!(b
        .iter()
        .all(|x| x.abs() <= host_hil::sim::sensors::PRESET_FORCE_BIAS_MAX_N));
    assert!(b.windows(2).any(|w| w[0] != w[1]));
    assert_eq!(bias("2", "on"), bias("2", "off"));
    // The sensors change the runs: ideal sensors give other metrics for the same plants.
    let ideal = root.join("ideal");
    campaign(&base, &ideal, &["--jobs", "2"]);
    let ideal_csv = read(&ideal.join("campaign.csv"));
    assert_ne!(ideal_csv, csv);
    assert!(ideal_csv.lines().nth(1).unwrap().contains("NaN"));
    // --draw writes the draw's sensor model, seed included, into config.json; `hil run`
    // of it repeats the run byte for byte.
    campaign(&base, &one, &[&typ[..], &["--draw", "2"]].concat());
    let cfg: serde_json::Value =
        serde_json::from_str(&read(&one.join("compensation_on/config.json"))).unwrap();
    let sensors = &cfg["plant"]["sensors"];
    assert_eq!(sensors["link_encoder"]["bits"], 19);
    assert_eq!(
        sensors["force"]["bias_n"][4].as_f64().unwrap(),
        bias("2", "on")
    );
    let rerun = root.join("rerun");
    ok(&[
        "run",
        "--compensation",
        "on",
        "--quiet",
        "--config",
        one.join("compensation_on/config.json").to_str().unwrap(),
        "--out",
        rerun.to_str().unwrap(),
    ]);
    assert_eq!(
        read(&rerun.join("compensation_on/trace.csv")),
        read(&one.join("compensation_on/trace.csv"))
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn spread_file_errors_name_the_key_and_exit_non_zero() {
    let root = tmp("spread");
    let cases: [(&str, &str, &str); 6] = [
        (
            "a.toml",
            "arm1_m1_kg = { dist = \"uniform\", lo = 0.7, hi2 = 1.3, mode = \"scale\" }\n",
            "arm1_m1_kg.hi2",
        ),
        (
            "b.toml",
            "arm9_m1_kg = { dist = \"uniform\", lo = 0.7, hi = 1.3, mode = \"scale\" }\n",
            "arm9_m1_kg",
        ),
        (
            "c.toml",
            "m0_kg = { dist = \"uniform\", lo = 0.7, mode = \"scale\" }\n",
            "m0_kg.hi",
        ),
        (
            "d.json",
            "{\"km_nm_rad\": {\"dist\": \"normal\", \"mean\": 1.0, \"sd\": -1, \"mode\": \"scale\"}}",
            "km_nm_rad.sd",
        ),
        (
            "e.toml",
            "x1_0_m = { dist = \"uniform\", lo = 0.0, hi = 0.1, mode = \"relative\" }\n",
            "x1_0_m.mode",
        ),
        (
            "f.toml",
            "hyst_a = { dist = \"beta\", lo = 0.0, hi = 0.1, mode = \"scale\" }\n",
            "hyst_a.dist",
        ),
    ];
    for (file, text, key) in cases {
        let p = root.join(file);
        std::fs::write(&p, text).unwrap();
        let o = hil(&[
            "campaign",
            "--draws",
            "1",
            "--quiet",
            "--spread",
            p.to_str().unwrap(),
            "--out",
            root.join("out").to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{file} accepted");
        assert!(
            err.contains(key),
            "{file}: error does not name {key}: {err}"
        );
        assert!(
            err.contains(file),
            "{file}: error does not name the file: {err}"
        );
    }
    // A valid JSON spread parses to the same as its TOML twin.
    let json = host_hil::campaign::spread::Spread::parse(
        r#"{"m0_kg": {"dist": "uniform", "lo": 0.9, "hi": 1.1, "mode": "scale"}}"#,
        true,
    )
    .unwrap();
    let toml = host_hil::campaign::spread::Spread::parse(
        "m0_kg = { dist = \"uniform\", lo = 0.9, hi = 1.1, mode = \"scale\" }",
        false,
    )
    .unwrap();
    assert_eq!(json, toml);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn effort_metrics_match_hand_computed_values() {
    // u_max = 2 N·m, three samples 1 s apart.
    let mut acc = EffortAcc::new(2.0);
    acc.add(0.0, &[0.0, 1.0, -2.0, 0.5]);
    acc.add(1.0, &[1.0, 1.0, 2.0, 0.5]);
    acc.add(2.0, &[-1.0, 1.0, 1.9995, 0.5]);
    let e = acc.finish();
    // At the limit (within 1e-3): -2, 2 and 1.9995 on joint 3: 3 of 12 joint-samples.
    assert_eq!(e.u_limited_frac, 0.25);
    // Joint 3 varies most: |2 − (−2)| + |1.9995 − 2| = 4.0005 N·m over 2 s.
    assert!((e.u_tv_nm_per_s - 4.0005 / 2.0).abs() < 1e-12, "{e:?}");
    assert_eq!(e.du_max_nm, 4.0);
    // Σu² = 5.25 + 6.25 + (1 + 1 + 1.9995² + 0.25) = 17.74800025 over 12 joint-samples.
    assert!((e.u_rms_nm - (17.748_000_25f64 / 12.0).sqrt()).abs() < 1e-12);
    // Empty and single-sample windows.
    assert_eq!(EffortAcc::new(2.0).finish().u_rms_nm, 0.0);
    let mut one = EffortAcc::new(2.0);
    one.add(5.0, &[3.0, 0.0, 0.0, 0.0]);
    let e1 = one.finish();
    assert_eq!(
        (e1.u_tv_nm_per_s, e1.du_max_nm, e1.u_limited_frac),
        (0.0, 0.0, 0.25)
    );
}

#[test]
fn effort_metrics_of_a_run_match_its_trace() {
    let dir = tmp("effort");
    let scn = Scenario {
        duration_s: 1.5,
        settle_s: 0.5,
        ..Scenario::default()
    };
    let cfg = dir.join("cfg.json");
    std::fs::write(&cfg, serde_json::to_string(&scn).unwrap()).unwrap();
    ok(&[
        "run",
        "--compensation",
        "on",
        "--quiet",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]);
    let m: serde_json::Value =
        serde_json::from_str(&read(&dir.join("compensation_on/metrics.json"))).unwrap();
    let trace = read(&dir.join("compensation_on/trace.csv"));
    let mut lines = trace.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let u_cols: Vec<usize> = (1..=4)
        .map(|j| {
            header
                .iter()
                .position(|h| *h == format!("u{j}_nm"))
                .unwrap()
        })
        .collect();
    let mut acc = EffortAcc::new(f64::from(scn.controller.u_max_nm));
    for l in lines {
        let c: Vec<f64> = l.split(',').map(|v| v.parse().unwrap()).collect();
        if c[0] + 1e-9 >= scn.settle_s {
            acc.add(c[0], &core::array::from_fn(|j| c[u_cols[j]]));
        }
    }
    let e = acc.finish();
    // trace.csv rounds u to 1e-6 N·m.
    let close = |name: &str, want: f64, tol: f64| {
        let got = m[name].as_f64().unwrap();
        assert!(
            (got - want).abs() <= tol,
            "{name}: metrics {got}, trace {want}"
        );
    };
    close("u_rms_nm", e.u_rms_nm, 1e-5);
    close("du_max_nm", e.du_max_nm, 1e-5);
    close("u_tv_nm_per_s", e.u_tv_nm_per_s, 1e-2);
    close("u_limited_frac", e.u_limited_frac, 1e-12);
    assert!(e.u_rms_nm > 1.0, "the arms are held against gravity: {e:?}");
    assert_eq!(m["completed"], true);
    assert!(m["stop_cause"].is_null());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_controller_fault_ends_a_campaign_run_as_not_completed() {
    // The campaign's transport with the sensor frames stopping at 0.5 s: the node's watchdog
    // latches SensorTimeout and the run stops there instead of running out its time.
    let scn = Scenario {
        duration_s: 2.0,
        settle_s: 0.2,
        ..Scenario::default()
    };
    let tr = host_hil::link::transport::Transport {
        lockstep_timeout_s: 0.02,
        inject: host_hil::link::inject::Injection {
            seed: 3,
            sensors_stop_s: Some(0.5),
            ..Default::default()
        },
        ..host_hil::campaign::campaign_transport()
    };
    let r = host_hil::link::transport::run_session_metrics(&scn, &tr, |_, _| {}).unwrap();
    let m = &r.metrics;
    assert!(!m.completed);
    let cause = m.stop_cause.as_deref().unwrap();
    assert!(cause.contains("SensorTimeout"), "{cause}");
    let t = m.stop_time_s.unwrap();
    assert!(t > 0.5 && t < 0.6, "stopped at {t}");
    assert!(!host_hil::run::acceptance::judge(m).pass);
    assert!(r.trace.is_empty(), "metrics-only keeps no rows");
    assert_eq!(host_hil::campaign::fault_number("SensorTimeout"), Some(1));
}

#[test]
fn metrics_only_over_the_inline_node_counts_the_same_frames_and_times_nothing() {
    // The metrics-only path reads no clock per cycle over the inline node: no latency, but
    // the same metrics and the same frame counters, by name, as the run that keeps its trace.
    let scn = Scenario {
        duration_s: 1.0,
        settle_s: 0.5,
        ..Scenario::default()
    };
    let tr = host_hil::campaign::campaign_transport();
    let full = host_hil::link::transport::run_session(&scn, &tr, None, |_, _| {}).unwrap();
    let lean = host_hil::link::transport::run_session_metrics(&scn, &tr, |_, _| {}).unwrap();
    assert!(full.metrics.completed && lean.metrics.completed);
    let strip = |m: &host_hil::run::session::Metrics| {
        let mut v = serde_json::to_value(m).unwrap();
        v.as_object_mut().unwrap().remove("wall_time_s");
        v
    };
    assert_eq!(strip(&full.metrics), strip(&lean.metrics));
    for key in ["latency_p50_us", "latency_p99_us", "latency_max_us"] {
        assert!(full.extra[key].as_f64().is_some(), "{key} measured");
        assert!(lean.extra[key].is_null(), "{key}: {}", lean.extra[key]);
    }
    for key in ["frames_tx", "frames_rx", "frames_total", "deadline_misses"] {
        assert_eq!(full.extra[key], lean.extra[key], "{key}");
    }
    let tx = &lean.extra["frames_tx"];
    // Wire cycle 0 and 1000 periods: 1001 sensor sets; commands: compensation, Start, Stop.
    assert_eq!(tx["CycleStart"], 1001, "{tx}");
    assert_eq!(tx["Command"], 3, "{tx}");
    assert_eq!(lean.extra["frames_rx"]["TorqueCmd"], 1001);
}

#[test]
fn hil_run_stop_on_fault_ends_where_the_campaign_would() {
    let dir = tmp("sof");
    let o = hil(&[
        "run",
        "--compensation",
        "on",
        "--duration",
        "1.5",
        "--settle",
        "0.5",
        "--inject",
        "sensors_stop_s=0.5,seed=2",
        "--lockstep-timeout-s",
        "0.02",
        "--stop-on-fault",
        "--quiet",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("controller fault SensorTimeout"), "{err}");
    let m: serde_json::Value =
        serde_json::from_str(&read(&dir.join("compensation_on/metrics.json"))).unwrap();
    assert_eq!(m["completed"], false);
    assert!(m["stop_time_s"].as_f64().unwrap() < 0.6);
    let _ = std::fs::remove_dir_all(&dir);
}
