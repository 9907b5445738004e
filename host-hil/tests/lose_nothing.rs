//! Interrupted, concurrent, long and out-of-domain runs end in a clear state: a signal sent to a
//! real `hil` child process stops it at the end of a cycle with whole files and the run marked
//! interrupted (a second signal exits at once); a campaign stopped by a signal or killed keeps
//! its finished runs and `--resume` ends byte-identical to an uninterrupted one; one run owns a
//! folder; results are never cut; a run that would not fit on its disk does not start; a spread
//! that can draw a plant `hil run` rejects is rejected before the first draw.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

mod support;
use support::{hil, json, stderr};

const HIL: &str = env!("CARGO_BIN_EXE_hil");

fn tmp(tag: &str) -> PathBuf {
    support::tmp("lose", tag)
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// A `hil` child with its output captured.
fn spawn(args: &[&str]) -> Child {
    Command::new(HIL)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("hil starts")
}

/// Send `sig` (a `kill -s` name) to `child`.
fn signal(child: &Child, sig: &str) {
    let st = Command::new("kill")
        .args(["-s", sig, &child.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(st.success(), "kill -s {sig} failed");
}

/// Wait until `cond` holds, polling; panics (killing `child`) after `limit`.
fn wait_for(child: &mut Child, limit: Duration, what: &str, cond: impl Fn() -> bool) {
    let t0 = Instant::now();
    while !cond() {
        if let Some(st) = child.try_wait().expect("try_wait") {
            panic!("hil ended ({st:?}) before {what}");
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            panic!("{what}: not within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The child's end, within `limit` (killed and failing the test otherwise).
fn finish(mut child: Child, limit: Duration) -> (ExitStatus, String) {
    let t0 = Instant::now();
    loop {
        if child.try_wait().expect("try_wait").is_some() {
            let o = child.wait_with_output().expect("output");
            return (o.status, stderr(&o));
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            panic!("hil did not end within {limit:?} after the signal");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn size(p: &Path) -> u64 {
    std::fs::metadata(p).map_or(0, |m| m.len())
}

/// The file ends on a whole line.
fn ends_whole(p: &Path) -> bool {
    std::fs::read(p)
        .map(|b| b.last() == Some(&b'\n'))
        .unwrap_or(false)
}

/// Temporary files of atomic writes (`.NAME.tmp-…`) left in `dir`.
fn leftovers(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .map(|rd| {
            rd.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.contains(".tmp-"))
                .collect()
        })
        .unwrap_or_default()
}

/// A run long enough to be interrupted (600 s simulated: minutes of wall time), one case.
fn long_run(out: &Path) -> Child {
    spawn(&[
        "run",
        "--compensation",
        "on",
        "--duration",
        "600",
        "--quiet",
        "--out",
        s(out),
    ])
}

#[test]
fn sigint_stops_a_run_at_the_end_of_a_cycle_with_whole_files_marked_interrupted() {
    let dir = tmp("sigint");
    let case = dir.join("compensation_on");
    let mut child = long_run(&dir);
    let trace = case.join("trace.csv");
    wait_for(
        &mut child,
        Duration::from_secs(60),
        "trace.csv grows",
        || size(&trace) > 300_000,
    );
    signal(&child, "INT");
    let (st, err) = finish(child, Duration::from_secs(30));
    assert_eq!(st.code(), Some(130), "{st:?}\n{err}");
    assert!(
        err.contains("interrupted by SIGINT") && err.contains(s(&dir)),
        "{err}"
    );
    let m = json(&case.join("metrics.json"));
    assert_eq!(m["completed"], false, "{m}");
    assert_eq!(m["stop_cause"], "interrupted", "{m}");
    assert_eq!(m["signal"], "SIGINT", "{m}");
    let steps = m["steps"].as_u64().unwrap();
    assert!(steps > 0 && steps < 600_000, "{m}");
    // Every row of what ran, and nothing cut.
    for f in ["trace.csv", "frames.log"] {
        assert!(ends_whole(&case.join(f)), "{f} ends in mid-line");
    }
    let rows = std::fs::read_to_string(&trace).unwrap().lines().count() as u64 - 1;
    assert_eq!(rows, steps, "trace.csv rows against metrics.json steps");
    assert!(leftovers(&case).is_empty(), "{:?}", leftovers(&case));
    // The recording of the interrupted run is a whole recording.
    let csv = case.join("decoded.csv");
    let o = hil(&["decode", s(&case.join("frames.log")), "--out", s(&csv)]);
    assert!(o.status.success(), "decode: {}", stderr(&o));
    let o = hil(&["replay", s(&case.join("frames.log"))]);
    assert!(o.status.success(), "replay: {}", stderr(&o));
    let said = String::from_utf8_lossy(&o.stdout).into_owned() + &stderr(&o);
    assert!(
        said.contains(&format!("{} identical, 0 differ", steps + 1)),
        "{said}"
    );
    // `hil check` says the run is not complete, and why.
    let o = hil(&["check", s(&case)]);
    assert_eq!(o.status.code(), Some(1));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("FAIL  run completed") && out.contains("SIGINT"),
        "{out}"
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn sigterm_during_the_first_case_of_a_pair_starts_no_second_case() {
    let dir = tmp("sigterm-pair");
    let mut child = spawn(&["run", "--duration", "600", "--quiet", "--out", s(&dir)]);
    let trace = dir.join("compensation_on/trace.csv");
    wait_for(
        &mut child,
        Duration::from_secs(60),
        "trace.csv grows",
        || size(&trace) > 300_000,
    );
    signal(&child, "TERM");
    let (st, err) = finish(child, Duration::from_secs(30));
    assert_eq!(st.code(), Some(143), "{st:?}\n{err}");
    let m = json(&dir.join("compensation_on/metrics.json"));
    assert_eq!(m["stop_cause"], "interrupted");
    assert_eq!(m["signal"], "SIGTERM");
    // Its folder was taken (locked) with the pair's, and is empty.
    let off: Vec<_> = std::fs::read_dir(dir.join("compensation_off"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert!(off.is_empty(), "the second case ran: {off:?}");
    assert!(!dir.join("comparison.svg").exists());
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_second_signal_exits_at_once() {
    // Stopped, the process holds both signals pending; on SIGCONT the first sets the flag and
    // the second finds it set and exits before any more of the run happens.
    let dir = tmp("twice");
    let case = dir.join("compensation_on");
    let mut child = long_run(&dir);
    let trace = case.join("trace.csv");
    wait_for(
        &mut child,
        Duration::from_secs(60),
        "trace.csv grows",
        || size(&trace) > 300_000,
    );
    signal(&child, "STOP");
    signal(&child, "INT");
    signal(&child, "TERM");
    signal(&child, "CONT");
    let (st, err) = finish(child, Duration::from_secs(10));
    assert!(
        matches!(st.code(), Some(130 | 143)),
        "exit {st:?} (a graceful stop would report it): {err}"
    );
    assert!(
        !err.contains("interrupted by"),
        "it stopped gracefully instead: {err}"
    );
    // No metrics.json (never an empty one), config.json whole, the streams on whole lines.
    assert!(!case.join("metrics.json").exists());
    json(&case.join("config.json"));
    assert!(ends_whole(&trace), "trace.csv cut in mid-line");
    assert!(
        ends_whole(&case.join("frames.log")),
        "frames.log cut in mid-line"
    );
    assert!(leftovers(&case).is_empty(), "{:?}", leftovers(&case));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn one_run_owns_a_folder_and_a_second_is_refused_naming_the_first() {
    let dir = tmp("owned");
    let case = dir.join("compensation_on");
    let mut first = long_run(&dir);
    let trace = case.join("trace.csv");
    wait_for(
        &mut first,
        Duration::from_secs(60),
        "trace.csv grows",
        || size(&trace) > 100_000,
    );
    let pid = first.id().to_string();
    for (args, out) in [
        (
            vec!["run", "--compensation", "on", "--duration", "6", "--quiet"],
            &dir,
        ),
        (vec!["run", "--duration", "6", "--quiet"], &dir),
        (
            vec!["campaign", "--draws", "1", "--duration", "1", "--quiet"],
            &case,
        ),
    ] {
        let mut a = args.clone();
        a.extend(["--out", s(out)]);
        let o = hil(&a);
        assert_eq!(o.status.code(), Some(1), "{a:?}: {}", stderr(&o));
        let e = stderr(&o);
        assert!(
            e.contains("is in use by another hil process") && e.contains(&format!("pid {pid}")),
            "{a:?}: {e}"
        );
    }
    // `hil check` does not judge a folder that is being written.
    let o = hil(&["check", s(&case)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains(&format!("pid {pid}")), "{}", stderr(&o));
    // The first run went on, untouched: its files are its own.
    let before = size(&trace);
    wait_for(
        &mut first,
        Duration::from_secs(60),
        "trace.csv grows on",
        || size(&trace) > before + 100_000,
    );
    signal(&first, "INT");
    let (st, err) = finish(first, Duration::from_secs(30));
    assert_eq!(st.code(), Some(130), "{err}");
    let m = json(&case.join("metrics.json"));
    let cfg = json(&case.join("config.json"));
    assert_eq!(cfg["duration_s"], 600.0);
    let rows = std::fs::read_to_string(&trace).unwrap().lines().count() as u64 - 1;
    assert_eq!(rows, m["steps"].as_u64().unwrap());
    // Released: the lock file is gone and the next run takes the folder.
    assert!(!case.join(".hil.lock").exists());
    let o = hil(&[
        "run",
        "--compensation",
        "on",
        "--duration",
        "0.2",
        "--settle",
        "0",
        "--quiet",
        "--out",
        s(&dir),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_result_file_that_cannot_be_written_is_absent_not_cut() {
    // A file size limit of 2 blocks (1 KiB as sh counts): config.json (~3 kB) cannot be
    // written. Written in place it would be left cut at the limit.
    let dir = tmp("efbig-config");
    let case = dir.join("compensation_on");
    let script = format!(
        "trap '' XFSZ; ulimit -f 2; exec '{HIL}' run --compensation on --duration 1 --settle 0 --quiet --out '{}'",
        dir.display()
    );
    let o = Command::new("sh")
        .args(["-c", &script])
        .output()
        .expect("sh runs");
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains(&format!("writing {}", s(&case.join("config.json")))),
        "{e}"
    );
    assert!(
        !case.join("config.json").exists(),
        "a cut config.json was left"
    );
    assert!(leftovers(&case).is_empty(), "{:?}", leftovers(&case));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_run_that_would_not_fit_on_the_disk_does_not_start() {
    let dir = tmp("too-long");
    let case = dir.join("compensation_on");
    // The longest run the wire's cycle counter allows: about 2.5 TB of trace.csv and
    // frames.log, more than a test machine has free.
    let longest_s = "4e6";
    let scn = host_hil::run::session::Scenario {
        duration_s: 4e6,
        ..Default::default()
    };
    let need = host_hil::run::diskspace::estimate_case(&scn, "inproc", true, true).total();
    let free = host_hil::run::diskspace::available_bytes(&std::env::temp_dir()).unwrap();
    if need <= free {
        eprintln!("skipped: {free} bytes free, a {longest_s} s run fits ({need} bytes)");
        return;
    }
    let o = hil(&[
        "run",
        "--compensation",
        "on",
        "--duration",
        longest_s,
        "--quiet",
        "--out",
        s(&dir),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("would write about")
            && e.contains("TB")
            && e.contains("is free")
            && e.contains("trace.csv")
            && e.contains("frames.log")
            && e.contains("--no-trace"),
        "{e}"
    );
    assert!(!dir.exists(), "the refused run created its folder");
    // Without trace.csv the frames.log alone still does not fit.
    let o = hil(&[
        "run",
        "--duration",
        longest_s,
        "--no-trace",
        "--quiet",
        "--out",
        s(&dir),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.contains("frames.log") && !e.contains("trace.csv"), "{e}");
    // Metrics and figures only: no trace.csv, no frames.log, and metrics.json says so.
    let o = hil(&[
        "run",
        "--compensation",
        "on",
        "--duration",
        "0.5",
        "--settle",
        "0",
        "--no-trace",
        "--no-frames-log",
        "--quiet",
        "--out",
        s(&dir),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!case.join("trace.csv").exists() && !case.join("frames.log").exists());
    assert!(case.join("fig_tracking.svg").is_file());
    let m = json(&case.join("metrics.json"));
    assert_eq!(m["completed"], true);
    assert_eq!(m["steps"], 500);
    assert_eq!(m["trace.csv"], "not written (--no-trace)");
    assert_eq!(m["frames.log"], "not written (--no-frames-log)");
    let o = hil(&["check", s(&case), "--same-as", s(&case)]);
    assert!(
        stderr(&o).contains("not written (--no-trace)"),
        "{}",
        stderr(&o)
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn the_estimate_of_what_a_run_writes_holds_for_todays_build() {
    // The measured figures (`diskspace::MEASURED`) against a run of this build: within 2 %.
    let dir = tmp("estimate");
    let case = dir.join("compensation_on");
    let o = hil(&[
        "run",
        "--compensation",
        "on",
        "--duration",
        "5",
        "--settle",
        "1",
        "--quiet",
        "--out",
        s(&dir),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let scn = host_hil::run::session::Scenario {
        duration_s: 5.0,
        settle_s: 1.0,
        ..Default::default()
    };
    let e = host_hil::run::diskspace::estimate_case(&scn, "inproc", true, true);
    for (file, est) in [("trace.csv", e.trace_bytes), ("frames.log", e.frames_bytes)] {
        let got = size(&case.join(file)) as f64;
        let rel = (est as f64 - got).abs() / got;
        assert!(
            rel < 0.02,
            "{file}: {got} bytes written, {est} estimated ({:.1} % off): measure again \
             (host-hil/src/run/diskspace.rs)",
            100.0 * rel
        );
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// A short base scenario (10 s, settled from 2 s) for the campaign tests.
fn base_config(dir: &Path) -> PathBuf {
    let scn = host_hil::run::session::Scenario {
        duration_s: 10.0,
        settle_s: 2.0,
        ..Default::default()
    };
    std::fs::create_dir_all(dir).unwrap();
    let p = dir.join("base.json");
    std::fs::write(&p, serde_json::to_string_pretty(&scn).unwrap()).unwrap();
    p
}

fn campaign_args<'a>(base: &'a Path, out: &'a Path, jobs: &'a str) -> Vec<&'a str> {
    vec![
        "campaign",
        "--draws",
        "8",
        "--seed",
        "5",
        "--jobs",
        jobs,
        "--quiet",
        "--config",
        s(base),
        "--out",
        s(out),
    ]
}

/// The files of a campaign that are a function of the campaign alone.
fn deterministic_files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n != "run.json" && !n.starts_with('.'))
        .collect();
    names.sort();
    names
        .into_iter()
        .map(|n| {
            let b = std::fs::read(dir.join(&n)).unwrap();
            (n, b)
        })
        .collect()
}

/// Data rows of campaign.csv.
fn rows(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("campaign.csv"))
        .map_or(0, |t| t.lines().count().saturating_sub(1))
}

/// Start the campaign into `out` on one thread and stop it with `sig` after two runs.
fn stopped_campaign(base: &Path, out: &Path, sig: &str) -> (ExitStatus, String) {
    let mut child = spawn(&campaign_args(base, out, "1"));
    wait_for(
        &mut child,
        Duration::from_secs(120),
        "two runs finish",
        || rows(out) >= 2,
    );
    signal(&child, sig);
    finish(child, Duration::from_secs(60))
}

#[test]
fn a_campaign_stopped_mid_way_keeps_its_runs_and_resumes_to_the_same_bytes() {
    let root = tmp("resume");
    let base = base_config(&root);
    let (reference, termed, killed) = (root.join("ref"), root.join("term"), root.join("kill"));
    let o = hil(&campaign_args(&base, &reference, "2"));
    assert!(o.status.success(), "{}", stderr(&o));
    let want = deterministic_files(&reference);
    assert_eq!(rows(&reference), 16);

    // SIGTERM (a Slurm preemption): the finished runs, sorted, a partial summary.
    let (st, err) = stopped_campaign(&base, &termed, "TERM");
    assert_eq!(st.code(), Some(143), "{st:?}: {err}");
    assert!(err.contains("--resume"), "{err}");
    let n = rows(&termed);
    assert!((2..16).contains(&n), "{n} rows after the signal");
    let run = json(&termed.join("run.json"));
    assert_eq!(run["state"], "interrupted");
    assert_eq!(run["signal"], "SIGTERM");
    assert_eq!(run["runs_done"], n as u64);
    let summary = json(&termed.join("summary.json"));
    assert_eq!(summary["partial"]["runs_done"], n as u64);
    assert_eq!(summary["partial"]["runs_total"], 16);
    // Every kept row is the uninterrupted campaign's row of that run.
    let ref_csv = std::fs::read_to_string(reference.join("campaign.csv")).unwrap();
    for line in std::fs::read_to_string(termed.join("campaign.csv"))
        .unwrap()
        .lines()
    {
        assert!(ref_csv.lines().any(|l| l == line), "a row differs: {line}");
    }
    // A new campaign does not start over it.
    let o = hil(&campaign_args(&base, &termed, "2"));
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("interrupted campaign") && stderr(&o).contains("--resume"));
    // Nor is it merged as if it were whole.
    let o = hil(&["campaign", "merge", s(&termed), "--out", s(&root.join("m"))]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("unfinished"), "{}", stderr(&o));
    let o = hil(&["campaign", "--resume", s(&termed), "--jobs", "2", "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(json(&termed.join("run.json"))["state"], "complete");
    assert!(
        deterministic_files(&termed) == want,
        "resumed after SIGTERM: bytes differ"
    );

    // SIGKILL: nothing written at the end; the rows written as the runs finished remain.
    let (st, _) = stopped_campaign(&base, &killed, "KILL");
    assert_eq!(st.code(), None, "killed");
    assert_eq!(json(&killed.join("run.json"))["state"], "running");
    let o = hil(&campaign_args(&base, &killed, "2"));
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--resume"), "{}", stderr(&o));
    let o = hil(&["campaign", "--resume", s(&killed), "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        deterministic_files(&killed) == want,
        "resumed after SIGKILL: bytes differ"
    );
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn a_spread_that_can_draw_a_rejected_plant_is_rejected_before_the_first_draw() {
    let root = tmp("spread");
    std::fs::create_dir_all(&root).unwrap();
    let cases = [
        (
            "mass",
            r#"arm1_m1_kg = { dist = "uniform", lo = -0.2, hi = 1.3, mode = "scale" }"#,
            &["arm1_m1_kg", "-0.2", "plant.arms[0].m1_kg"][..],
        ),
        (
            "normal",
            r#"km_nm_rad = { dist = "normal", mean = 1.0, sd = 0.2, mode = "scale" }"#,
            &["km_nm_rad", "8.57", "plant.km_nm_rad"][..],
        ),
        (
            "stiffness",
            r#"km_nm_rad = { dist = "fixed", value = -100.0, mode = "absolute" }"#,
            &["km_nm_rad", "-100", "plant.km_nm_rad"][..],
        ),
        (
            "inertia",
            r#"jm_kg_m2 = { dist = "uniform", lo = 0.0, hi = 1.0, mode = "scale" }"#,
            &["jm_kg_m2", "plant.jm_kg_m2"][..],
        ),
        (
            "reach",
            r#"x1_0_m = { dist = "uniform", lo = 0.0, hi = 5.0, mode = "absolute" }"#,
            &["x1_0_m", "reach"][..],
        ),
    ];
    for (tag, text, want) in cases {
        let spread = root.join(format!("{tag}.toml"));
        std::fs::write(&spread, text).unwrap();
        let out = root.join(tag);
        let o = hil(&[
            "campaign",
            "--draws",
            "4",
            "--duration",
            "1",
            "--quiet",
            "--spread",
            s(&spread),
            "--out",
            s(&out),
        ]);
        assert_eq!(o.status.code(), Some(1), "{tag}: {}", stderr(&o));
        let e = stderr(&o);
        for w in want {
            assert!(e.contains(w), "{tag}: `{w}` not in: {e}");
        }
        assert!(!out.join("campaign.csv").exists(), "{tag}: it ran");
    }
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn a_start_the_sensors_cannot_report_is_a_plant_error() {
    // With the plant object's l_m = 0 arm 2's first joint starts beyond the angle range of
    // its frame: the controller rejects every such frame and would never answer.
    let dir = tmp("lm0");
    std::fs::create_dir_all(&dir).unwrap();
    let mut v = serde_json::to_value(host_hil::run::session::Scenario::default()).unwrap();
    v["plant"]["object"]["l_m"] = serde_json::json!(0.0);
    let cfg = dir.join("lm0.json");
    std::fs::write(&cfg, v.to_string()).unwrap();
    let out = dir.join("run");
    let case = out.join("compensation_on");
    let o = hil(&[
        "run",
        "--config",
        s(&cfg),
        "--compensation",
        "on",
        "--duration",
        "1",
        "--settle",
        "0",
        "--quiet",
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains("plant: ") && e.contains("JointStateArm2.q1_rad") && e.contains("plant.object"),
        "{e}"
    );
    assert!(!e.contains("controller:"), "blamed on the controller: {e}");
    let m = json(&case.join("metrics.json"));
    assert!(
        m["stop_cause"].as_str().unwrap().starts_with("plant: "),
        "{m}"
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn decoding_a_recording_without_frames_is_an_error() {
    let dir = tmp("decode-empty");
    std::fs::create_dir_all(&dir).unwrap();
    for (name, text, why) in [
        ("empty.log", "", "it is empty"),
        ("remote.log", "(0.000100) vcan0 7FF#R\n", "remote"),
    ] {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        let o = hil(&["decode", s(&p)]);
        assert_eq!(o.status.code(), Some(1), "{name}");
        let e = stderr(&o);
        assert!(e.contains("no frame") && e.contains(why), "{name}: {e}");
        assert!(o.stdout.is_empty(), "{name}: wrote a CSV");
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_disk_that_fills_during_a_run_leaves_metrics_that_say_so_and_no_cut_file() {
    // An 8 MB tmpfs in a mount namespace of its own (root, as on CI): the run starts (its
    // 3.4 MB estimate fits), then the disk is filled behind its back. What the run left is
    // copied out before the namespace goes.
    let root = tmp("full-disk");
    let (mnt, out) = (root.join("mnt"), root.join("out"));
    let case = out.join("compensation_on");
    std::fs::create_dir_all(&mnt).unwrap();
    let script = format!(
        "mount -t tmpfs -o size=8m tmpfs '{m}' || exit 77
         : >'{r}/mounted'
         '{HIL}' run --compensation on --timing realtime --duration 5 --settle 0 --quiet --out '{m}/r' 2>'{r}/err' &
         p=$!
         sleep 0.7
         dd if=/dev/zero of='{m}/filler' bs=64k 2>/dev/null
         wait $p
         echo $? >'{r}/rc'
         cp -a '{m}/r' '{o}'",
        m = mnt.display(),
        r = root.display(),
        o = out.display()
    );
    let st = Command::new("unshare")
        .args(["-m", "sh", "-c", &script])
        .status();
    if !root.join("mounted").exists() {
        eprintln!("skipped: no private tmpfs here (unshare -m, mount: {st:?})");
        let _ = std::fs::remove_dir_all(root);
        return;
    }
    assert!(
        st.as_ref().is_ok_and(|s| s.success()),
        "the script failed: {st:?}"
    );
    let rc = std::fs::read_to_string(root.join("rc")).unwrap();
    let err = std::fs::read_to_string(root.join("err")).unwrap();
    assert_eq!(rc.trim(), "1", "{err}");
    assert!(err.contains("No space left on device"), "{err}");
    let m = json(&case.join("metrics.json"));
    assert_eq!(m["completed"], false, "{m}");
    let cause = m["stop_cause"].as_str().unwrap();
    assert!(cause.contains("No space left on device"), "{cause}");
    for f in ["trace.csv", "frames.log"] {
        assert!(ends_whole(&case.join(f)), "{f} ends in mid-line");
    }
    for e in std::fs::read_dir(&case).unwrap().flatten() {
        let len = e.metadata().unwrap().len();
        assert!(len > 0, "{:?} is empty", e.file_name());
    }
    assert!(leftovers(&case).is_empty(), "{:?}", leftovers(&case));
    let o = hil(&[
        "decode",
        s(&case.join("frames.log")),
        "--out",
        s(&root.join("d.csv")),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(root);
}
