//! The monitor's view of a recorded session, drawn headless on ratatui's TestBackend: node
//! state, rejects by reason, deadline misses, latency and the plot titles, from the frames.

use host_hil::link::candump;
use host_hil::tools::monitor::Model;
use ratatui::backend::TestBackend;
use ratatui::Terminal;

fn screen(m: &Model) -> String {
    host_hil::tools::monitor::screen_text(m, false)
}

#[test]
fn a_recorded_session_shows_state_counters_and_plots() {
    let d = std::env::temp_dir().join(format!("hil-monitor-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_hil"))
        .args([
            "run",
            "--compensation",
            "on",
            "--duration",
            "0.5",
            "--settle",
            "0",
            "--quiet",
            "--out",
        ])
        .arg(&d)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (rec, _) = candump::read(&d.join("compensation_on/frames.log")).unwrap();
    std::fs::remove_dir_all(&d).ok();
    let scn = host_hil::run::session::Scenario::default();
    let mut m = Model::new(scn.controller.trajectory);
    // Stop before the final Stop command: the node is Running.
    // Cut right after a TorqueCmd, so no cycle is pending at the cut.
    let n = 1 + rec[..rec.len() - 20]
        .iter()
        .rposition(|l| l.frame.id() == can_protocol::FrameKind::TorqueCmd.id())
        .unwrap();
    for l in &rec[..n] {
        m.on_frame(l.t_us, &l.frame);
    }
    let s = screen(&m);
    assert!(s.contains("state Running"), "{s}");
    assert!(s.contains("fault None"), "{s}");
    assert!(s.contains("deadline misses 0"), "{s}");
    assert!(s.contains("rejected here: none"), "{s}");
    for t in [
        "position error e [mm]",
        "contact-force error e_λ [N]",
        "u [N·m] ━u1 ━u2 ━u3 ━u4",
        "gains ━â0 ━â1 ━â2",
    ] {
        assert!(s.contains(t), "{t} missing:\n{s}");
    }
    // A time axis in seconds, the last 5 s up to the last cycle.
    assert!(
        s.contains(" s│") || s.contains(" s "),
        "no time labels:\n{s}"
    );
    assert!(m.e_mm.0.len() > 100 && m.e_lambda_n.0.len() > 100);
    // e = x1 − x1d in mm, as the Telemetry carries it.
    let (x1, x1d) = (m.x1.0 .0.back().unwrap().1, m.x1.1 .0.back().unwrap().1);
    let e = m.e_mm.0.back().unwrap().1;
    assert!((e - 1e3 * (x1 - x1d)).abs() < 1e-6, "{e} vs {x1} − {x1d}");
    assert!(m.bus_load() > 0.1 && m.bus_load() < 0.5, "{}", m.bus_load());
    assert!(m.x1.0 .0.len() > 100 && m.u_nm[0].0.len() > 400);
    // λ_d = λ − e_λ is the set point, 10 N.
    let ld = m.lambda_n.1 .0.back().unwrap().1;
    assert!((ld - 10.0).abs() < 2e-3, "{ld}");

    // A command from the monitor follows the HIL's Command frames (CompensationOn, Start).
    assert_eq!(m.next_command_counter(), 2);
    assert_eq!(m.next_command_counter(), 3);

    // A repeated frame and a damaged one are counted by reason.
    let last = rec[n - 1];
    m.on_frame(last.t_us, &last.frame);
    let mut data = rec[n - 2].frame.data().to_vec();
    data[3] ^= 1;
    m.on_frame(
        last.t_us,
        &can_protocol::RawFrame::new(rec[n - 2].frame.id(), &data).unwrap(),
    );
    // The rest of the session without its TorqueCmd frames: every cycle is a deadline miss.
    let cycles = rec[n..]
        .iter()
        .filter(|l| l.frame.id() == can_protocol::FrameKind::CycleStart.id())
        .count() as u64;
    for l in rec[n..]
        .iter()
        .filter(|l| l.frame.id() != can_protocol::FrameKind::TorqueCmd.id())
    {
        m.on_frame(l.t_us, &l.frame);
    }
    assert!(cycles >= 2);
    assert_eq!(m.deadline_misses, cycles - 1);
    let s = screen(&m);
    assert!(s.contains("repeated 1"), "{s}");
    assert!(s.contains("corrupted 1"), "{s}");
}

/// A live view of an in-process session (`hil run --monitor`): `keys` are the keys pressed,
/// in order, from the first poll; returns the run folder's files and the view's end.
fn session_with_view(
    dir: &std::path::Path,
    keys: Vec<host_hil::tools::monitor::Key>,
) -> (
    String,
    host_hil::tools::monitor::Model,
    host_hil::tools::monitor::LiveEnd,
) {
    let scn = short_scenario();
    let mut keys = keys.into_iter();
    let term = Terminal::new(TestBackend::new(120, 40)).unwrap();
    let (tap, h) = host_hil::tools::monitor::start(
        term,
        move || Ok(keys.next()),
        host_hil::tools::monitor::DEFAULT_REDRAW_HZ,
        scn.controller.trajectory,
        false,
        || {},
    );
    let tr = host_hil::link::transport::Transport {
        monitor: Some(tap),
        ..Default::default()
    };
    // Give the view its first key poll before the session's first cycle.
    std::thread::sleep(std::time::Duration::from_millis(50));
    run_into(&scn, dir, &tr);
    drop(tr);
    let (term, model, end) = h.join().unwrap();
    let s = host_hil::tools::monitor::buffer_text(term.backend().buffer());
    (s, model, end.unwrap())
}

/// One case of `scn` into the folder `dir`, as `hil run` writes it.
fn run_into(
    scn: &host_hil::run::session::Scenario,
    dir: &std::path::Path,
    tr: &host_hil::link::transport::Transport,
) {
    host_hil::run::output::prepare_dir(dir).unwrap();
    let lock = host_hil::run::output::lock_dir(dir).unwrap();
    host_hil::run::case::run_case(scn, &lock, tr, |_, _| {}).unwrap();
}

fn short_scenario() -> host_hil::run::session::Scenario {
    host_hil::run::session::Scenario {
        duration_s: 0.5,
        settle_s: 0.0,
        compensation: true,
        ..Default::default()
    }
}

fn read(d: &std::path::Path, f: &str) -> String {
    std::fs::read_to_string(d.join(f)).unwrap()
}

/// metrics.json without its wall-clock figures.
fn metrics_without_wall_clock(d: &std::path::Path) -> serde_json::Value {
    let mut v: serde_json::Value = serde_json::from_str(&read(d, "metrics.json")).unwrap();
    fn strip(v: &mut serde_json::Value) {
        if let Some(o) = v.as_object_mut() {
            o.retain(|k, _| !WALL_CLOCK_KEYS.iter().any(|w| k.contains(w)));
            o.values_mut().for_each(strip);
        }
    }
    strip(&mut v);
    v
}

/// Keys of metrics.json that measure the host's wall clock, not the session: the run's
/// length and the round-trip latencies of the link.
const WALL_CLOCK_KEYS: [&str; 2] = ["wall_time_s", "latency_"];

#[test]
fn a_live_view_sees_every_frame_and_changes_no_result() {
    use host_hil::tools::monitor::{Key, LiveEnd};
    let base = std::env::temp_dir().join(format!("hil-monitor-live-{}", std::process::id()));
    let (plain, viewed) = (base.join("plain"), base.join("viewed"));
    let tr = host_hil::link::transport::Transport::default();
    run_into(&short_scenario(), &plain, &tr);
    let (s, m, end) = session_with_view(&viewed, vec![Key::Pause]);
    assert_eq!(end, LiveEnd::SessionEnded);
    for f in ["trace.csv", "frames.log", "config.json"] {
        assert!(
            read(&plain, f) == read(&viewed, f),
            "{f} differs with a view"
        );
    }
    assert_eq!(
        metrics_without_wall_clock(&plain),
        metrics_without_wall_clock(&viewed)
    );
    // The view took every frame of frames.log, none skipped, and drew the end of the session.
    let lines = read(&viewed, "frames.log").lines().count() as u64;
    assert_eq!(m.frames, lines);
    assert!(m.rejects.is_empty(), "{:?}", m.rejects);
    assert!(s.contains("hil monitor (run over)"), "{s}");
    assert!(s.contains(&format!("frames {lines}")), "{s}");
    assert!(s.contains("t = 0.499 s"), "{s}");
    std::fs::remove_dir_all(&base).ok();
}

#[test]
fn the_views_keys_send_commands_into_the_session_and_q_leaves_it_running() {
    use can_protocol::CommandKind::{FaultReset, Start, Stop};
    use host_hil::tools::monitor::{Key, LiveEnd};
    let base = std::env::temp_dir().join(format!("hil-monitor-keys-{}", std::process::id()));
    let d = base.join("keys");
    let keys = vec![
        Key::Command(Stop),
        Key::Command(FaultReset),
        Key::Command(Start),
    ];
    let (_, _, end) = session_with_view(&d, keys);
    assert_eq!(end, LiveEnd::SessionEnded);
    let (rec, _) = candump::read(&d.join("frames.log")).unwrap();
    let commands: Vec<_> = rec
        .iter()
        .filter_map(|l| {
            match can_protocol::FrameView::new(&l.frame)
                .ok()?
                .decode()
                .ok()?
                .message
            {
                can_protocol::Message::Command(c) => Some(c.command),
                _ => None,
            }
        })
        .collect();
    // The HIL's CompensationOn and Start, the view's three, the HIL's final Stop.
    assert_eq!(
        commands,
        vec![
            can_protocol::CommandKind::CompensationOn,
            Start,
            Stop,
            FaultReset,
            Start,
            Stop
        ]
    );
    // q closes the view at once; the session runs to its end unchanged.
    let q = base.join("q");
    let (_, m, end) = session_with_view(&q, vec![Key::Quit]);
    assert_eq!(end, LiveEnd::Quit);
    assert_eq!(m.frames, 0);
    assert_eq!(
        metrics_without_wall_clock(&q)["completed"],
        serde_json::Value::Bool(true)
    );
    std::fs::remove_dir_all(&base).ok();
}

#[test]
fn a_headless_monitor_checks_its_arguments() {
    let run = |args: &[&str]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_hil"))
            .args(args)
            .output()
            .unwrap();
        (
            o.status.success(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let (ok, err) = run(&["monitor", "--iface", "vcan0", "--headless-s", "0"]);
    assert!(!ok && err.contains("--headless-s"), "{err}");
    let (ok, err) = run(&["monitor", "--iface", "vcan0", "--headless-s", "nan"]);
    assert!(!ok && err.contains("--headless-s"), "{err}");
    let (ok, err) = run(&["monitor", "--iface", "vcan0", "--screen", "/tmp/x"]);
    assert!(!ok && err.contains("--headless-s"), "{err}");
}

/// The frames of a recorded 0.5 s session (a lockstep case); `tag` keeps the folders of
/// tests that run at once apart.
fn recording(tag: &str) -> Vec<candump::Logged> {
    let d = std::env::temp_dir().join(format!("hil-monitor-{tag}-{}", std::process::id()));
    run_into(
        &short_scenario(),
        &d,
        &host_hil::link::transport::Transport::default(),
    );
    let (rec, _) = candump::read(&d.join("frames.log")).unwrap();
    std::fs::remove_dir_all(&d).ok();
    rec
}

/// The view of a recorded 0.5 s session, as `hil run --monitor` feeds it (a lockstep case).
fn recorded_model() -> Model {
    let scn = short_scenario();
    let rec = recording("rec");
    let mut m = Model::new(scn.controller.trajectory);
    m.case = Some("compensation on".into());
    m.duration_s = Some(0.5);
    m.sim_clock = true;
    for l in &rec {
        m.on_frame(l.t_us, &l.frame);
    }
    m
}

/// Frames the monitor's own socket dropped (a gap it is told of, as the kernel marks it) or a
/// batch the in-process view skipped are not taken for sequence errors, also over more than 128 cycles (where the sensor parts'
/// cycle tags no longer place them); the same gap untold is rejected, and a damaged frame
/// after the gap's next CycleStart is rejected as ever.
#[test]
fn a_gap_of_the_monitors_own_is_not_a_reject_but_an_error_after_it_still_is() {
    let rec = recording("gap");
    let trajectory = short_scenario().controller.trajectory;
    let cycle_starts: Vec<usize> = (0..rec.len())
        .filter(|&i| rec[i].frame.id() == can_protocol::FrameKind::CycleStart.id())
        .collect();
    // From the middle of cycle 100 to the middle of cycle 300: 200 cycles of frames lost.
    let (from, to) = (cycle_starts[100] + 2, cycle_starts[300] + 2);
    let after = cycle_starts[301];
    let n_gap = (to - from) as u64;
    let feed = |tell: &dyn Fn(&mut Model)| {
        let mut m = Model::new(trajectory);
        for (i, l) in rec.iter().enumerate() {
            if (from..to).contains(&i) {
                continue;
            }
            if i == to {
                tell(&mut m);
            }
            m.on_frame(l.t_us, &l.frame);
            if i == after + 1 {
                // The frame again: a repeat on the bus, after the gap's next CycleStart.
                m.on_frame(l.t_us, &l.frame);
            }
        }
        m
    };
    let told = feed(&|m| m.gap(n_gap));
    assert_eq!(told.socket_dropped, n_gap);
    assert_eq!(told.frames, (rec.len() - (to - from) + 1) as u64);
    assert_eq!(
        told.rejects.values().sum::<u64>(),
        1,
        "only the repeat: {:?}",
        told.rejects
    );
    assert_eq!(told.rejects.get("repeated"), Some(&1), "{:?}", told.rejects);
    // What the gap cut off before the next CycleStart is counted apart.
    assert!(
        told.unjudged_after_gap < 10,
        "{} unjudged",
        told.unjudged_after_gap
    );
    assert_eq!(told.deadline_misses, 0);
    assert!(screen(&told).contains(&format!("missed here (receive buffer full): {}", to - from)));
    // A batch the in-process view skipped (`hil run --monitor` behind) is the same kind of gap.
    let skipped = feed(&|m| m.skipped(n_gap));
    assert_eq!(skipped.view_skipped, n_gap);
    assert_eq!(skipped.rejects, told.rejects);
    assert!(screen(&skipped).contains(&format!("missed here (view behind): {n_gap}")));
    let untold = feed(&|_| {});
    assert!(
        untold.rejects.values().sum::<u64>() > 1,
        "an unannounced gap must show: {:?}",
        untold.rejects
    );
}

fn draw_at(m: &Model, st: &host_hil::tools::monitor::ViewStatus, w: u16, h: u16) -> String {
    let mut term = Terminal::new(TestBackend::new(w, h)).unwrap();
    term.draw(|f| host_hil::tools::monitor::draw_view(f, m, st))
        .unwrap();
    host_hil::tools::monitor::buffer_text(term.backend().buffer())
}

#[test]
fn at_80_by_24_every_panel_keeps_its_legend_time_axis_and_the_keys() {
    let m = recorded_model();
    let st = host_hil::tools::monitor::ViewStatus {
        pace: Some(1.0),
        ..Default::default()
    };
    let s = draw_at(&m, &st, 80, 24);
    for t in [
        "compensation on  t = 0.50 / 0.5 s",
        "pace 1×",
        "latency n/a (lockstep)",
        "position error e [mm]",
        "e_λ [N]",
        "━u1 ━u2 ━u3 ━u4",
        "━â0 ━â1 ━â2",
        // The time axis of the last 5 s, in seconds.
        "5 s",
        "q close view",
        "^C stop run",
    ] {
        assert!(s.contains(t), "{t:?} missing at 80×24:\n{s}");
    }
    assert!(!s.contains("-0 ") && !s.contains("-0│"), "a -0 label:\n{s}");
    // The header takes five rows (three lines, the keys and its border's two): the panels
    // keep the rest.
    assert!(s.lines().nth(5).unwrap().starts_with('└'), "{s}");
    // The end: the outcome of each case and how to close the view, instead of the keys.
    let st = host_hil::tools::monitor::ViewStatus {
        ended: Some(vec![
            "compensation on: completed, max position error 0.17 mm ✓".into(),
        ]),
        ..Default::default()
    };
    let s = draw_at(&m, &st, 80, 24);
    assert!(s.contains("hil monitor (run over)"), "{s}");
    assert!(s.contains("compensation on: completed"), "{s}");
    assert!(s.contains("q (or Esc) closes the view"), "{s}");
    assert!(!s.contains("^C stop run"), "{s}");
}

/// A view with `hold` whose keys come from `keys`: started, fed by a session of
/// `short_scenario` into `dir`, which then ends.
fn held_view(
    dir: &std::path::Path,
    keys: std::sync::mpsc::Receiver<host_hil::tools::monitor::Key>,
) -> std::thread::JoinHandle<host_hil::tools::monitor::LiveResult<TestBackend>> {
    let scn = short_scenario();
    let term = Terminal::new(TestBackend::new(100, 30)).unwrap();
    let (tap, h) = host_hil::tools::monitor::start(
        term,
        move || Ok(keys.try_recv().ok()),
        host_hil::tools::monitor::DEFAULT_REDRAW_HZ,
        scn.controller.trajectory,
        true,
        || {},
    );
    let events = tap.frames.clone();
    let tr = host_hil::link::transport::Transport {
        monitor: Some(tap),
        ..Default::default()
    };
    events
        .send(host_hil::link::TapBatch {
            event: Some(host_hil::tools::monitor::Event::Case {
                name: "compensation on".into(),
                duration_s: scn.duration_s,
                pace: None,
                sim_clock: true,
            }),
            ..Default::default()
        })
        .unwrap();
    run_into(&scn, dir, &tr);
    events
        .send(host_hil::link::TapBatch {
            event: Some(host_hil::tools::monitor::Event::CaseEnd(
                "compensation on: completed".into(),
            )),
            ..Default::default()
        })
        .unwrap();
    drop((tr, events));
    h
}

#[test]
fn the_view_stays_open_at_the_end_until_q_and_ctrl_c_closes_it_at_once() {
    use host_hil::tools::monitor::{Key, LiveEnd};
    let base = std::env::temp_dir().join(format!("hil-monitor-hold-{}", std::process::id()));
    let (tx, rx) = std::sync::mpsc::channel();
    let h = held_view(&base.join("held"), rx);
    // The session is over; the view waits (for as long as the user reads it).
    std::thread::sleep(std::time::Duration::from_millis(400));
    assert!(!h.is_finished(), "the view closed itself at the end");
    // Commands after the end go nowhere; q closes the view.
    tx.send(Key::Command(can_protocol::CommandKind::Start))
        .unwrap();
    tx.send(Key::Quit).unwrap();
    let (term, m, end) = h.join().unwrap();
    assert_eq!(end.unwrap(), LiveEnd::SessionEnded);
    let s = host_hil::tools::monitor::buffer_text(term.backend().buffer());
    assert!(s.contains("compensation on: completed"), "{s}");
    assert!(s.contains("the run is over"), "{s}");
    assert!(s.contains("latency n/a (lockstep)"), "{s}");
    assert!(m.frames > 2000, "{}", m.frames);

    // Ctrl-C while the view is held: closes it at once, as it does while a run goes on.
    let (tx, rx) = std::sync::mpsc::channel();
    let h = held_view(&base.join("interrupted"), rx);
    tx.send(Key::Interrupt).unwrap();
    let (_, _, end) = h.join().unwrap();
    assert_eq!(end.unwrap(), LiveEnd::Interrupted);
    std::fs::remove_dir_all(&base).ok();
}

#[test]
fn a_paced_run_takes_at_least_its_simulated_time_and_changes_no_result() {
    let base = std::env::temp_dir().join(format!("hil-monitor-pace-{}", std::process::id()));
    let (fast, paced) = (base.join("fast"), base.join("paced"));
    let scn = short_scenario();
    run_into(
        &scn,
        &fast,
        &host_hil::link::transport::Transport::default(),
    );
    let tr = host_hil::link::transport::Transport {
        pace: host_hil::link::transport::Pace::new(1.0),
        ..Default::default()
    };
    let t0 = std::time::Instant::now();
    run_into(&scn, &paced, &tr);
    let wall = t0.elapsed().as_secs_f64();
    // A lower bound only: a loaded machine takes longer, never shorter.
    assert!(wall >= 0.49, "0.5 s at pace 1 took {wall} s");
    for f in ["trace.csv", "frames.log"] {
        assert!(read(&fast, f) == read(&paced, f), "{f} differs when paced");
    }
    assert_eq!(
        metrics_without_wall_clock(&fast),
        metrics_without_wall_clock(&paced)
    );
    std::fs::remove_dir_all(&base).ok();
}

/// The panels draw a series cut to its lowest and highest point per slice of time: every
/// extreme stays, in time order, and at most two points a slice are left.
#[test]
fn a_decimated_series_keeps_its_extremes_in_time_order() {
    let mut s = host_hil::tools::monitor::Series::default();
    // 5 s at 1 kHz: a sine with a one-sample spike up at 2.0005 s and one down at 3.0005 s.
    for i in 0..5000 {
        let t = f64::from(i) * 1e-3;
        let v = match i {
            2000 => 9.0,
            3000 => -9.0,
            _ => (t * 7.0).sin(),
        };
        s.0.push_back((t, v));
    }
    let t = 4.999;
    let d = host_hil::tools::monitor::decimated(&s, t, 200);
    assert!(d.len() <= 400 && d.len() >= 200, "{}", d.len());
    assert!(d.windows(2).all(|w| w[0].0 < w[1].0), "not in time order");
    assert!(d.contains(&(2.0, 9.0)) && d.contains(&(3.0, -9.0)));
    // In every slice, its range is the range of the points there.
    let width = host_hil::tools::monitor::WINDOW_S / 200.0;
    for k in 0..200 {
        let inside = |p: &&(f64, f64)| ((p.0 / width).floor() as usize) == k;
        let range = |it: Vec<&(f64, f64)>| {
            it.iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                    (lo.min(p.1), hi.max(p.1))
                })
        };
        assert_eq!(
            range(d.iter().filter(inside).collect()),
            range(s.0.iter().filter(inside).collect()),
            "slice {k}"
        );
    }
}
