//! `hil run`: the paper's scenario, one case or both, with its progress, live view and
//! tables.

use crate::{parse_sensors, OnOff};
use anyhow::{bail, Context, Result};
use host_hil::link::transport::{ControllerKind, TimingKind, Transport};
use host_hil::run::output::{self, DirLock};
use host_hil::run::session::{self, RunResult, Scenario};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub(crate) struct RunArgs {
    /// Hysteresis compensation; omit to run both cases and compare them.
    #[arg(long, value_enum, ignore_case = true)]
    compensation: Option<OnOff>,
    /// Length of the run in seconds (default: the scenario's, 20 s).
    #[arg(long, allow_hyphen_values = true)]
    duration: Option<f64>,
    /// Start of the settled window the tracking metrics cover, s (default: the scenario's,
    /// 5 s); a run that ends before it measures nothing and fails.
    #[arg(long, allow_hyphen_values = true)]
    settle: Option<f64>,
    /// Output folder: each case writes OUT/compensation_on or OUT/compensation_off (one
    /// case or both), replacing what an earlier run of that case left there (metrics.json,
    /// trace.csv, frames.log, config.json, figures; other files stay); both cases also write
    /// OUT/comparison.svg. Nothing is removed before the checks that can be made in advance.
    #[arg(long, default_value = "results")]
    out: PathBuf,
    /// A scenario file (a config.json written by an earlier run).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Sensor model: a preset (ideal, typical, harsh; docs/sensors.md) or a JSON file holding
    /// one (as config.json's plant.sensors); default: the scenario's (ideal).
    #[arg(long, value_parser = parse_sensors)]
    sensors: Option<host_hil::sim::sensors::SensorConfig>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// CAN interface for the session (vcan0, can0); default: the in-process bus.
    #[arg(long)]
    iface: Option<String>,
    /// Where the controller node runs.
    #[arg(long, value_enum, ignore_case = true, default_value = "inproc")]
    controller: ControllerKind,
    /// Lockstep (deterministic) or real-time (1 kHz wall clock) timing.
    #[arg(long, value_enum, ignore_case = true, default_value = "lockstep")]
    timing: TimingKind,
    /// Lockstep: seconds to wait for a cycle's command before counting a deadline miss.
    #[arg(long, default_value_t = 2.0)]
    lockstep_timeout_s: f64,
    /// Inject faults: comma-separated key=value among seed, drop, duplicate, corrupt, delay
    /// (probabilities per sensor frame), noise_rad, noise_n (std devs), sensors_stop_s,
    /// controller_silent_s (sim times), e.g. `drop=0.001,corrupt=0.001,seed=7`.
    #[arg(long, value_parser = host_hil::link::inject::Injection::parse)]
    inject: Option<host_hil::link::inject::Injection>,
    /// Watchdog of the host controller node: cycles without a valid sensor set before it
    /// latches SensorTimeout (the firmware's default is 5; a loaded non-real-time host running
    /// `--timing realtime` may need more).
    #[arg(long, default_value_t = ctrl_node::DEFAULT_WATCHDOG_CYCLES)]
    watchdog_cycles: u32,
    /// The controller node's loop supervisor on or off (default: the scenario's, on; its
    /// bounds and times are the `supervisor` section of a --config file).
    #[arg(long, value_enum, ignore_case = true)]
    supervisor: Option<OnOff>,
    /// Firmware image for --controller qemu (default: target/firmware/qemu.elf, built by
    /// scripts/firmware-build).
    #[arg(long)]
    firmware: Option<PathBuf>,
    /// Extra argument for qemu-system-arm with --controller qemu (repeatable), e.g.
    /// `--qemu-arg=-d --qemu-arg=exec,nochain` for an instruction trace
    /// (tests/firmware/profile-step.sh).
    #[arg(long = "qemu-arg", allow_hyphen_values = true)]
    qemu_args: Vec<String>,
    /// End the run at the first controller Fault frame (as `hil campaign` does), instead of
    /// recording it and running on.
    #[arg(long)]
    stop_on_fault: bool,
    /// Watch the session live in the terminal (as `hil monitor` shows a bus), fed from the
    /// frames of frames.log: position and contact-force errors, motor torques, adaptive gains.
    /// A lockstep run then goes at the wall clock's pace (--pace 1) and the view stays open at
    /// the end until q. Keys: p pause, s Start, x Stop (torque off: in a simulation the object
    /// falls and the run stops), r FaultReset, q close the view (the run goes on, its progress
    /// bar back), Ctrl-C stop the run (results marked incomplete).
    #[arg(long)]
    monitor: bool,
    /// Lockstep: simulated seconds per wall second (1: as fast as real time, 0: as fast as it
    /// goes; default 1 with --monitor, else 0). Results are the same at any pace.
    #[arg(long, allow_hyphen_values = true)]
    pace: Option<f64>,
    #[command(flatten)]
    rt: host_hil::link::rt::RtArgs,
    /// Do not write trace.csv (metrics.json and the figures are still written): a long run
    /// that keeps only its metrics.
    #[arg(long)]
    no_trace: bool,
    /// Do not write frames.log (`hil decode`, `hil replay` and `hil check --same-as` need it).
    #[arg(long, conflicts_with = "monitor")]
    no_frames_log: bool,
}

pub(crate) fn progress_bar(quiet: bool, n: u64, label: &str) -> ProgressBar {
    if quiet {
        // With its length: a bar shown later (a live view closed) knows how far it is.
        return ProgressBar::with_draw_target(Some(n), indicatif::ProgressDrawTarget::hidden());
    }
    let pb = ProgressBar::new(n);
    style_bar(&pb, label);
    pb
}

fn style_bar(pb: &ProgressBar, label: &str) {
    pb.set_style(
        ProgressStyle::with_template("{prefix:>18} [{bar:30}] {percent:>3}% sim {msg} ({elapsed})")
            .expect("template")
            .progress_chars("=> "),
    );
    pb.set_prefix(label.to_string());
}

/// A live view of `hil run --monitor`, as the run sees it.
struct View {
    /// Where the run's events go (a clone of the sessions' tap).
    events: std::sync::mpsc::SyncSender<host_hil::link::TapBatch>,
    /// The view is on screen (false once it ended: `q`, Ctrl-C).
    open: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

/// What a run shows besides its files: progress bars (unless quiet, or while a live view is
/// on screen: the bar takes over when the view is closed), and its lines of text (held back
/// while a view is on screen, printed once it is gone).
pub(crate) struct Ui {
    quiet: bool,
    view: std::cell::RefCell<Option<View>>,
    later: std::cell::RefCell<Vec<String>>,
    /// The last case's outcome, as the view was told it, said that it stopped (its error
    /// needs no second line there).
    stopped_told: std::cell::Cell<bool>,
}

impl Ui {
    /// No view.
    pub(crate) fn plain(quiet: bool) -> Self {
        Self {
            quiet,
            view: Default::default(),
            later: Default::default(),
            stopped_told: Default::default(),
        }
    }

    fn view_open(&self) -> bool {
        self.view
            .borrow()
            .as_ref()
            .is_some_and(|v| v.open.load(std::sync::atomic::Ordering::Acquire))
    }

    /// A progress bar of `n` steps; hidden while a view is on screen (made hidden: a bar made
    /// on the terminal draws as it is styled).
    fn progress_bar(&self, n: u64, label: &str) -> ProgressBar {
        progress_bar(self.quiet || self.view_open(), n, label)
    }

    /// A bar hidden for a view that has been closed since is drawn from now on.
    fn resume(&self, pb: &ProgressBar, label: &str) {
        if !self.quiet && pb.is_hidden() && !self.view_open() {
            pb.set_draw_target(indicatif::ProgressDrawTarget::stderr());
            style_bar(pb, label);
        }
    }

    /// Tell the view (if any) what the run does.
    fn event(&self, e: host_hil::tools::monitor::Event) {
        if let Some(v) = self.view.borrow().as_ref() {
            // A view that was closed no longer listens.
            let _ = v.events.send(host_hil::link::TapBatch {
                event: Some(e),
                ..Default::default()
            });
        }
    }

    /// A line for standard output: now, or once the view is gone.
    fn say(&self, line: String) {
        if self.view_open() {
            self.later.borrow_mut().push(line);
        } else {
            println!("{line}");
        }
    }

    /// The run is over: the view gets no more events; what was held back is printed.
    fn close(&self) {
        self.view.borrow_mut().take();
    }

    fn flush(&self) {
        for l in self.later.borrow_mut().drain(..) {
            println!("{l}");
        }
    }
}

/// The error of a run that a signal stopped (`main` exits with 128 + the signal), or `None`.
fn interrupted(res: &RunResult, dir: &Path) -> Option<anyhow::Error> {
    let signal = host_hil::run::interrupt::requested()?;
    res.error.as_ref()?;
    Some(
        host_hil::run::interrupt::Interrupted {
            signal,
            what: format!(
                "the run stopped at t = {:.3} s; what ran is in {} (metrics.json: completed \
                 false, stop_cause {:?})",
                res.metrics.sim_time_s,
                dir.display(),
                res.metrics.stop_cause.as_deref().unwrap_or("-")
            ),
        }
        .into(),
    )
}

fn run_one(scn: &Scenario, lock: &DirLock, ui: &Ui, tr: &Transport) -> Result<RunResult> {
    let dir = lock.dir();
    let res = run_one_allow_stop(scn, lock, ui, tr)?;
    if let Some(e) = interrupted(&res, dir) {
        return Err(e);
    }
    if let Some(e) = &res.error {
        bail!(
            "run stopped at t = {:.3} s: {e} (partial results in {}){}",
            res.metrics.sim_time_s,
            dir.display(),
            stop_hint(tr, &e.to_string())
        );
    }
    if let Some(why) = host_hil::run::case::empty_window(scn, &res) {
        bail!("{why} (results in {})", dir.display());
    }
    Ok(res)
}

/// What to try after a stop whose cause has a known remedy: a host node's watchdog tripped by
/// a real-time host that fell behind.
fn stop_hint(tr: &Transport, cause: &str) -> String {
    if tr.timing == TimingKind::Realtime
        && cause.starts_with("controller fault SensorTimeout")
        && tr.watchdog_cycles < 50
    {
        format!(
            ". A host that falls behind its 1 ms cycle trips the node's watchdog ({} cycles \
             without a sensor set): --watchdog-cycles 50 gives it room (README, \"Real time\")",
            tr.watchdog_cycles
        )
    } else {
        String::new()
    }
}

/// Run and write one case; a run that stops early is written and returned, not an error.
fn run_one_allow_stop(
    scn: &Scenario,
    lock: &DirLock,
    ui: &Ui,
    tr: &Transport,
) -> Result<RunResult> {
    let label = if scn.compensation {
        "compensation on"
    } else {
        "compensation off"
    };
    let pace = tr.pace.get();
    ui.event(host_hil::tools::monitor::Event::Case {
        name: label.into(),
        duration_s: scn.duration_s,
        pace: (pace > 0.0 && tr.timing == TimingKind::Lockstep).then_some(pace),
        sim_clock: tr.timing == TimingKind::Lockstep,
    });
    let pb = ui.progress_bar(scn.steps(), label);
    let dt = scn.plant.dt_s;
    let res = host_hil::run::case::run_case(scn, lock, tr, |k, _| {
        ui.resume(&pb, label);
        pb.set_position(k);
        pb.set_message(format!("{:.1} s", k as f64 * dt));
    });
    ui.stopped_told.set(true);
    ui.event(host_hil::tools::monitor::Event::CaseEnd(match &res {
        Ok(r) => {
            ui.stopped_told.set(!r.metrics.completed);
            outcome(label, scn, r, lock.dir())
        }
        Err(e) => format!("{label}: {e:#}"),
    }));
    match &res {
        // A run that stopped early leaves the bar where it stopped, not at 100 %.
        Ok(r) if !r.metrics.completed => {
            pb.set_position(r.metrics.steps);
            pb.set_message(format!("{:.1} s, stopped", r.metrics.sim_time_s));
            pb.abandon();
        }
        _ => pb.finish(),
    }
    if let Some(t) = res
        .as_ref()
        .ok()
        .and_then(|r| host_hil::link::rt::summary(&r.extra))
    {
        ui.say(format!(
            "{label}: {}",
            t.replace('\n', &format!("\n{label}: "))
        ));
    }
    res
}

/// What a case came to, in one line (the live view's last screen).
fn outcome(label: &str, scn: &Scenario, r: &RunResult, dir: &Path) -> String {
    let m = &r.metrics;
    if !m.completed {
        return format!(
            "{label}: stopped at t = {:.3} s: {} (partial results in {})",
            m.sim_time_s,
            m.stop_cause.as_deref().unwrap_or("unknown cause"),
            dir.display()
        );
    }
    let fails = host_hil::run::acceptance::THRESHOLDS
        .iter()
        .chain(&host_hil::run::acceptance::effort_bounds(f64::from(
            scn.controller.u_max_nm,
        )))
        .filter(|t| !t.passes(m))
        .count();
    let t = &host_hil::run::acceptance::THRESHOLDS[0];
    format!(
        "{label}: completed, {} {} {}, {}",
        t.label,
        host_hil::run::display::with_unit((t.get)(m), t.unit),
        if t.passes(m) { "✓" } else { "✗" },
        if fails == 0 {
            "every threshold and effort bound met".to_string()
        } else {
            format!(
                "{fails} {} missed (table below)",
                if fails == 1 {
                    "threshold or effort bound"
                } else {
                    "thresholds or effort bounds"
                }
            )
        }
    )
}

/// What can be found wrong with a run before it starts (the settled window, the interface,
/// the firmware image, the controller kind): checked before anything is cleared.
fn preflight(scn: &Scenario, tr: &Transport) -> Result<()> {
    host_hil::link::transport::preflight(tr)?;
    if let Some(why) = host_hil::run::case::settled_window_empty(scn) {
        bail!("{why}");
    }
    Ok(())
}

/// One case of a scenario into its folder OUT/compensation_on or OUT/compensation_off, as
/// `hil run --compensation on|off` writes it: only that folder is touched (the other case and
/// OUT/comparison.svg stay the last both-cases run's).
fn run_single(scn: &Scenario, out: &Path, ui: &Ui, tr: &Transport) -> Result<RunResult> {
    preflight(scn, tr)?;
    let dir = output::case_dir(out, scn.compensation);
    output::prepare_dir(&dir)?;
    let lock = output::lock_dir(&dir)?;
    // A run of both cases owns OUT and both case folders; it takes OUT first, so whichever
    // of the two comes second is refused.
    if let Some(owner) = output::lock_owner(out) {
        bail!(
            "output folder {} is in use by a run of both cases, {owner}: wait for it to end or \
             choose another --out",
            out.display()
        );
    }
    run_one(scn, &lock, ui, tr)
}

/// Both cases of a scenario into OUT/compensation_{on,off} and OUT/comparison.svg, as
/// `hil run` without --compensation writes them.
pub(crate) fn run_pair(
    scn: &Scenario,
    out: &Path,
    ui: &Ui,
    tr: &Transport,
    allow_stop: bool,
) -> Result<(RunResult, RunResult)> {
    preflight(scn, tr)?;
    let on = Scenario {
        compensation: true,
        ..*scn
    };
    let off = Scenario {
        compensation: false,
        ..*scn
    };
    let one = if allow_stop {
        run_one_allow_stop
    } else {
        run_one
    };
    output::prepare_dir(out)?;
    let _lock = output::lock_dir(out)?;
    let mut locks = Vec::new();
    for s in [&on, &off] {
        let dir = output::case_dir(out, s.compensation);
        output::prepare_dir(&dir)?;
        locks.push(output::lock_dir(&dir)?);
    }
    // Neither case nor the comparison of an earlier run may outlive a failure of this one.
    output::clear_pair(out)?;
    let r_on = one(&on, &locks[0], ui, tr)?;
    // A signal during the first case: the second does not start.
    if let Some(e) = interrupted(&r_on, locks[0].dir()) {
        return Err(e);
    }
    let r_off = one(&off, &locks[1], ui, tr)?;
    if let Some(e) = interrupted(&r_off, locks[1].dir()) {
        return Err(e);
    }
    host_hil::run::plots::write_comparison(
        &out.join(output::COMPARISON_FILE),
        &r_on.trace,
        &r_off.trace,
        f64::from(scn.controller.lambda_d_n),
        (scn.settle_s, scn.duration_s),
    )
    .map_err(|e| anyhow::anyhow!("writing comparison figure: {e}"))?;
    Ok((r_on, r_off))
}

pub(crate) fn print_table(rows: &[(&str, &RunResult)], u_max_nm: f32) {
    let cases: Vec<(&str, &session::Metrics)> =
        rows.iter().map(|(n, r)| (*n, &r.metrics)).collect();
    print!(
        "\n{}",
        host_hil::run::report::run_table(&cases, f64::from(u_max_nm))
    );
}

/// Throw away what was typed on the terminal and not read (`tcflush`): keys meant for a live
/// view that was closed must not land in the shell.
fn discard_typeahead() {
    use std::io::IsTerminal;
    if std::io::stdin().is_terminal() {
        // SAFETY: tcflush on fd 0 only discards queued input; no memory is passed.
        unsafe {
            libc::tcflush(libc::STDIN_FILENO, libc::TCIFLUSH);
        }
    }
}

pub(crate) fn cmd(a: RunArgs) -> Result<()> {
    // An hour: longer than any plant should wait for one command (and far inside what a
    // timer can hold).
    const LOCKSTEP_TIMEOUT_MAX_S: f64 = 3600.0;
    if !(a.lockstep_timeout_s > 0.0 && a.lockstep_timeout_s <= LOCKSTEP_TIMEOUT_MAX_S) {
        bail!(
            "--lockstep-timeout-s must be in (0, {LOCKSTEP_TIMEOUT_MAX_S}] s, got {}",
            a.lockstep_timeout_s
        );
    }
    let mut tr = Transport {
        iface: a.iface.clone(),
        controller: a.controller,
        timing: a.timing,
        lockstep_timeout_s: a.lockstep_timeout_s,
        inject: a.inject.unwrap_or_default(),
        firmware: a.firmware.clone(),
        qemu_args: a.qemu_args.clone(),
        watchdog_cycles: a.watchdog_cycles,
        stop_on_fault: a.stop_on_fault,
        rt: a.rt.settings()?,
        trace: !a.no_trace,
        frames_log: !a.no_frames_log,
        ..Transport::default()
    };
    if a.monitor {
        use std::io::IsTerminal;
        if !(std::io::stdin().is_terminal() && std::io::stdout().is_terminal()) {
            bail!(
                "--monitor needs a terminal (standard input and output a TTY); without one, \
                 watch a run on a CAN interface with `hil monitor --iface IFACE --headless-s S`"
            );
        }
    }
    match a.pace {
        Some(p) if !(p.is_finite() && p >= 0.0) => {
            bail!("--pace must be a number of simulated seconds per wall second ≥ 0, got {p}")
        }
        Some(p) if p > 0.0 && a.timing == TimingKind::Realtime => {
            bail!("--pace is for lockstep runs: --timing realtime runs on the wall clock already")
        }
        _ => {}
    }
    // With a live view, lockstep goes at the wall clock's pace unless told otherwise.
    let pace = a
        .pace
        .unwrap_or(if a.monitor && a.timing == TimingKind::Lockstep {
            1.0
        } else {
            0.0
        });
    tr.pace = host_hil::link::transport::Pace::new(pace);
    let mut scn = match &a.config {
        Some(p) => output::read_scenario(p)?,
        None => Scenario::default(),
    };
    if let Some(s) = a.supervisor {
        scn.supervisor.enabled = s == OnOff::On;
    }
    if matches!(
        a.controller,
        ControllerKind::Qemu | ControllerKind::External
    ) && scn.supervisor != ctrl_node::SupervisorConfig::default()
    {
        eprintln!(
            "hil: note: the supervisor section (or --supervisor) configures host nodes only; \
             a firmware controller runs its built-in defaults"
        );
    }
    if let Some(d) = a.duration {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration must be a positive number of seconds, got {d}");
        }
        scn.duration_s = d;
    }
    if let Some(s) = a.settle {
        scn.settle_s = s;
    }
    if let Some(s) = a.sensors {
        scn.plant.sensors = s;
    }
    host_hil::run::validate::check_scenario(&scn)
        .map_err(|e| anyhow::anyhow!("invalid run: {e}"))?;
    let est = host_hil::run::diskspace::estimate_case(
        &scn,
        a.iface.as_deref().unwrap_or("inproc"),
        tr.trace,
        tr.frames_log,
    );
    let (cases, earlier) = match a.compensation {
        Some(c) => (
            1,
            output::earlier_case_bytes(&output::case_dir(&a.out, c == OnOff::On)),
        ),
        None => (2, output::earlier_pair_bytes(&a.out)),
    };
    // Known before anything is cleared: a run that cannot start leaves the earlier results.
    if let Some(c) = a.compensation {
        scn.compensation = c == OnOff::On;
    }
    preflight(&scn, &tr)?;
    host_hil::run::diskspace::check(&a.out, &scn, &est, cases, earlier)?;
    // From here a signal stops the run at the end of a cycle instead of killing it.
    host_hil::run::interrupt::install().context("installing the SIGINT/SIGTERM handlers")?;
    let ui = Ui::plain(a.quiet);
    let view = if a.monitor {
        use std::sync::atomic::{AtomicBool, Ordering};
        let open = std::sync::Arc::new(AtomicBool::new(true));
        let closed = open.clone();
        // A pace that only the view asked for ends with the view: closed, the run goes on
        // at full speed.
        let (pace, implicit) = (tr.pace.clone(), a.pace.is_none());
        let (tap, h) = host_hil::tools::monitor::start(
            ratatui::init(),
            host_hil::tools::monitor::terminal_key,
            host_hil::tools::monitor::DEFAULT_REDRAW_HZ,
            scn.controller.trajectory,
            true,
            move || {
                ratatui::restore();
                closed.store(false, Ordering::Release);
                if implicit {
                    pace.set(0.0);
                }
            },
        );
        *ui.view.borrow_mut() = Some(View {
            events: tap.frames.clone(),
            open,
        });
        tr.monitor = Some(tap);
        Some(h)
    } else {
        None
    };
    let runs = match a.compensation {
        Some(_) => run_single(&scn, &a.out, &ui, &tr).map(|r| (r, None)),
        None => run_pair(&scn, &a.out, &ui, &tr, false).map(|(on, off)| (on, Some(off))),
    };
    // A run that failed says so on the view's last screen too (a case that stopped has).
    if let Err(e) = &runs {
        if !ui.stopped_told.get() {
            ui.event(host_hil::tools::monitor::Event::CaseEnd(format!(
                "error: {e:#}"
            )));
        }
    }
    // The view ends when the sessions' taps are gone (held open until `q`): these are the
    // last.
    drop(tr);
    ui.close();
    if let Some(h) = view {
        let r = h.join();
        match r {
            Ok((_, _, r)) => r.context("monitor")?,
            Err(_) => {
                ratatui::restore();
                bail!("the monitor's thread panicked")
            }
        };
        // Keys typed after the view was closed (the run went on) are not the shell's.
        discard_typeahead();
    }
    ui.flush();
    match runs? {
        (res, None) => {
            print_table(
                &[(if scn.compensation { "on" } else { "off" }, &res)],
                scn.controller.u_max_nm,
            );
            println!(
                "\nwrote {}",
                output::case_dir(&a.out, scn.compensation).display()
            );
        }
        (r_on, Some(r_off)) => {
            print_table(&[("on", &r_on), ("off", &r_off)], scn.controller.u_max_nm);
            let ratio =
                |f: fn(&session::Metrics) -> f64| f(&r_off.metrics) / f(&r_on.metrics).max(1e-300);
            println!(
                "\noff / on: RMS position error {:.1}×, RMS contact-force error {:.1}×",
                ratio(|m| m.pos_err_rms_m),
                ratio(|m| m.contact_force_err_rms_n)
            );
            println!("wrote {}", a.out.display());
        }
    }
    Ok(())
}
