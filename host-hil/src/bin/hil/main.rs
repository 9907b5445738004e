//! `hil`: hardware-in-the-loop sessions of two flexible-joint arms holding an object on a
//! constraint surface.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use host_hil::bus::socketcan::SocketCanBus;
use host_hil::output::{self, DirLock};
use host_hil::session::{self, RunResult, Scenario};
use host_hil::sil::{run_node, StopWhen};
use host_hil::transport::{node_clock, ControllerKind, TimingKind, Transport};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::time::Duration;

#[derive(Parser)]
#[command(
    name = "hil",
    version,
    about = "HIL harness for coordinated flexible-joint arms with hysteresis"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Clone, Copy, ValueEnum, PartialEq, Eq, Debug)]
enum OnOff {
    On,
    Off,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the paper's scenario. Without --compensation: both cases into OUT/compensation_{on,off}.
    Run(RunArgs),
    /// Run the controller node on a CAN interface (software in the loop).
    Controller(ControllerArgs),
    /// Print the worst-case CAN FD bus load of one 1 ms cycle, computed from the frame table.
    BusLoad,
    /// Robustness study: N draws of the true plant from a spread, each run with compensation
    /// on and off (metrics only), into OUT/campaign.csv, summary.json and figures
    /// (docs/campaign.md). `hil campaign merge SHARD_DIR... --out DIR` combines shards.
    Campaign(CampaignArgs),
    /// One long run (default 1 h) through the frames, metrics only, measured in windows: does
    /// the loop hold its performance, do the adaptive gains settle? Writes OUT/soak.json,
    /// soak.csv and soak.svg.
    Soak(SoakArgs),
    /// Throughput of the campaign's metrics-only path: N runs of the default scenario through
    /// the frames on one thread; prints the median real-time factor by wall and by on-CPU time.
    Bench(BenchArgs),
    /// A recording (frames.log) as physical signals: CSV, one column per signal, E2E status
    /// per frame.
    Decode(host_hil::decode::DecodeArgs),
    /// Play a recording's sensor stream to a controller again and compare its TorqueCmd
    /// frames with the recorded ones (exit code 1 on any difference).
    Replay(host_hil::replay::ReplayArgs),
    /// Terminal view of the session on a CAN interface: state, counters, live plots; keys to
    /// pause, send Start/Stop/FaultReset, quit.
    Monitor(host_hil::monitor::MonitorArgs),
    /// Judge a run folder: completion, the acceptance thresholds, optionally a clean run and
    /// identity with a reference run; prints one line per criterion, exit code 0 only on PASS.
    Check(CheckArgs),
    /// Print the CAN frame table (name, id, length, sender, schedule, data ID), or with --id NAME
    /// only that frame's identifier in hex as candump writes it.
    Frames(FramesArgs),
    /// Run the firmware's QEMU image with the command line `hil` uses (stdio inherited), or
    /// print it with --print; words after `--` are the firmware's command line (e.g. bench).
    #[command(name = "qemu-cmd")]
    Qemu(host_hil::qemu::QemuCmdArgs),
    /// This host's own timer lateness under the real-time settings of `hil run --timing
    /// realtime` (like cyclictest): a thread paced at 1 kHz; p50/p99/max and a histogram.
    Latency(host_hil::rt::LatencyArgs),
}

#[derive(clap::Args)]
struct CheckArgs {
    /// The run folder (metrics.json, config.json; trace.csv and frames.log for --same-as).
    dir: PathBuf,
    /// Also require no deadline misses, no rejected frames and no controller faults.
    #[arg(long)]
    clean: bool,
    /// A reference run folder: trace.csv and the TorqueCmd frames must be identical to its.
    #[arg(long)]
    same_as: Option<PathBuf>,
    /// Also require the controller's step cost in its Status frames (a firmware image or a
    /// board reports it once a 1000-step window is complete; the SIL node does not).
    #[arg(long)]
    step_cost: bool,
}

#[derive(clap::Args)]
struct FramesArgs {
    /// Print only this frame's identifier (three hex digits), e.g. --id TorqueCmd.
    #[arg(long)]
    id: Option<String>,
}

#[derive(clap::Args)]
struct SoakArgs {
    /// Length of the run, s.
    #[arg(long, default_value_t = 3600.0, allow_hyphen_values = true)]
    duration: f64,
    /// Length of each window, s.
    #[arg(long, default_value_t = 600.0, allow_hyphen_values = true)]
    window: f64,
    /// Sensor model: a preset (ideal, typical, harsh) or a JSON file.
    #[arg(long, value_parser = parse_sensors)]
    sensors: Option<host_hil::sensors::SensorConfig>,
    /// A scenario file (a config.json of an earlier run).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Hysteresis compensation.
    #[arg(long, value_enum, ignore_case = true, default_value = "on")]
    compensation: OnOff,
    /// Output directory.
    #[arg(long, default_value = "results/soak")]
    out: PathBuf,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(clap::Args)]
struct BenchArgs {
    /// Number of runs.
    #[arg(long, default_value_t = 15)]
    runs: u32,
    /// Compensation of the runs.
    #[arg(long, value_enum, ignore_case = true, default_value = "on")]
    compensation: OnOff,
    /// Measure what `hil run --monitor` costs instead: each run once with and once without a
    /// live view (headless, 120×40, 10 Hz), both writing frames.log; prints the median ratio.
    #[arg(long)]
    monitor: bool,
}

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
struct CampaignArgs {
    #[command(subcommand)]
    sub: Option<CampaignSub>,
    /// Spread file (TOML, or JSON when it ends in .json); default: the built-in spread,
    /// written to OUT/spread.toml.
    #[arg(long)]
    spread: Option<PathBuf>,
    /// Number of draws.
    #[arg(long, default_value_t = host_hil::campaign::DEFAULT_DRAWS)]
    draws: u64,
    /// Seed; each draw's random numbers follow from (seed, draw index).
    #[arg(long, default_value_t = host_hil::campaign::DEFAULT_SEED)]
    seed: u64,
    /// Worker threads (default: the number of cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Output directory.
    #[arg(long, default_value = "results/campaign")]
    out: PathBuf,
    /// Run only shard K of N (draws with index mod N = K − 1), e.g. 2/8; combine the shard
    /// folders with `hil campaign merge`.
    #[arg(long)]
    shard: Option<String>,
    /// Write draw I as an ordinary `hil run` folder (OUT/compensation_{on,off}) to debug it.
    #[arg(long)]
    draw: Option<u64>,
    /// Base scenario (a config.json as `hil run --config` takes): the controller's
    /// configuration, duration, settle time and the nominal true plant the spread varies.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Length of each run in seconds (default: the base scenario's).
    #[arg(long, allow_hyphen_values = true)]
    duration: Option<f64>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Finish the campaign in DIR that a signal (or a kill) stopped: run only its missing runs,
    /// with the settings of DIR/campaign.json; the result is byte-identical to an
    /// uninterrupted campaign. Takes --jobs and --quiet only.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["spread", "draws", "seed", "config", "duration", "shard", "draw", "out", "sensors"])]
    resume: Option<PathBuf>,
    /// Sensor model of every draw: a preset (ideal, typical, harsh) or a JSON file (default:
    /// the base scenario's, ideal); each draw gets its own noise seed.
    #[arg(long, value_parser = parse_sensors)]
    sensors: Option<host_hil::sensors::SensorConfig>,
}

fn parse_sensors(s: &str) -> Result<host_hil::sensors::SensorConfig, String> {
    host_hil::sensors::SensorConfig::from_arg(s)
}

#[derive(Subcommand)]
enum CampaignSub {
    /// Combine shard folders into one campaign (byte-identical to an unsharded run).
    Merge {
        /// The shard folders.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
    },
}

#[derive(clap::Args)]
struct ControllerArgs {
    /// CAN interface (vcan0, can0).
    #[arg(long)]
    iface: String,
    /// Clock of the node's watchdog: the plant's cycle time (lockstep) or the wall clock.
    #[arg(long, value_enum, ignore_case = true, default_value = "lockstep")]
    timing: TimingKind,
    /// Exit after this many seconds without a frame (0: run until killed).
    #[arg(long, default_value_t = 0.0)]
    idle_exit_s: f64,
    /// A scenario file whose controller section configures the node.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Watchdog: cycles without a valid sensor set before SensorTimeout.
    #[arg(long, default_value_t = ctrl_node::DEFAULT_WATCHDOG_CYCLES)]
    watchdog_cycles: u32,
    #[command(flatten)]
    rt: host_hil::rt::RtArgs,
}

#[derive(clap::Args)]
struct RunArgs {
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
    sensors: Option<host_hil::sensors::SensorConfig>,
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
    #[arg(long, value_parser = host_hil::inject::Injection::parse)]
    inject: Option<host_hil::inject::Injection>,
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
    rt: host_hil::rt::RtArgs,
    /// Do not write trace.csv (metrics.json and the figures are still written): a long run
    /// that keeps only its metrics.
    #[arg(long)]
    no_trace: bool,
    /// Do not write frames.log (`hil decode`, `hil replay` and `hil check --same-as` need it).
    #[arg(long, conflicts_with = "monitor")]
    no_frames_log: bool,
}

fn progress_bar(quiet: bool, n: u64, label: &str) -> ProgressBar {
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
struct Ui {
    quiet: bool,
    view: std::cell::RefCell<Option<View>>,
    later: std::cell::RefCell<Vec<String>>,
    /// The last case's outcome, as the view was told it, said that it stopped (its error
    /// needs no second line there).
    stopped_told: std::cell::Cell<bool>,
}

impl Ui {
    /// No view.
    fn plain(quiet: bool) -> Self {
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
    fn event(&self, e: host_hil::monitor::Event) {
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
    let signal = host_hil::interrupt::requested()?;
    res.error.as_ref()?;
    Some(
        host_hil::interrupt::Interrupted {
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
    if let Some(why) = host_hil::case::empty_window(scn, &res) {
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
    ui.event(host_hil::monitor::Event::Case {
        name: label.into(),
        duration_s: scn.duration_s,
        pace: (pace > 0.0 && tr.timing == TimingKind::Lockstep).then_some(pace),
        sim_clock: tr.timing == TimingKind::Lockstep,
    });
    let pb = ui.progress_bar(scn.steps(), label);
    let dt = scn.plant.dt_s;
    let res = host_hil::case::run_case(scn, lock, tr, |k, _| {
        ui.resume(&pb, label);
        pb.set_position(k);
        pb.set_message(format!("{:.1} s", k as f64 * dt));
    });
    ui.stopped_told.set(true);
    ui.event(host_hil::monitor::Event::CaseEnd(match &res {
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
        .and_then(|r| host_hil::rt::summary(&r.extra))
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
    let fails = host_hil::acceptance::THRESHOLDS
        .iter()
        .chain(&host_hil::acceptance::effort_bounds(f64::from(
            scn.controller.u_max_nm,
        )))
        .filter(|t| !t.passes(m))
        .count();
    let t = &host_hil::acceptance::THRESHOLDS[0];
    format!(
        "{label}: completed, {} {} {}, {}",
        t.label,
        host_hil::display::with_unit((t.get)(m), t.unit),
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
    host_hil::transport::preflight(tr)?;
    if let Some(why) = host_hil::case::settled_window_empty(scn) {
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
fn run_pair(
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
    host_hil::plots::write_comparison(
        &out.join(output::COMPARISON_FILE),
        &r_on.trace,
        &r_off.trace,
        f64::from(scn.controller.lambda_d_n),
        (scn.settle_s, scn.duration_s),
    )
    .map_err(|e| anyhow::anyhow!("writing comparison figure: {e}"))?;
    Ok((r_on, r_off))
}

fn print_table(rows: &[(&str, &RunResult)], u_max_nm: f32) {
    let cases: Vec<(&str, &session::Metrics)> =
        rows.iter().map(|(n, r)| (*n, &r.metrics)).collect();
    print!(
        "\n{}",
        host_hil::report::run_table(&cases, f64::from(u_max_nm))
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

fn cmd_run(a: RunArgs) -> Result<()> {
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
    tr.pace = host_hil::transport::Pace::new(pace);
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
    host_hil::validate::check_scenario(&scn).map_err(|e| anyhow::anyhow!("invalid run: {e}"))?;
    let est = host_hil::diskspace::estimate_case(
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
    host_hil::diskspace::check(&a.out, &scn, &est, cases, earlier)?;
    // From here a signal stops the run at the end of a cycle instead of killing it.
    host_hil::interrupt::install().context("installing the SIGINT/SIGTERM handlers")?;
    let ui = Ui::plain(a.quiet);
    let view = if a.monitor {
        use std::sync::atomic::{AtomicBool, Ordering};
        let open = std::sync::Arc::new(AtomicBool::new(true));
        let closed = open.clone();
        // A pace that only the view asked for ends with the view: closed, the run goes on
        // at full speed.
        let (pace, implicit) = (tr.pace.clone(), a.pace.is_none());
        let (tap, h) = host_hil::monitor::start(
            ratatui::init(),
            host_hil::monitor::terminal_key,
            host_hil::monitor::DEFAULT_REDRAW_HZ,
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
            ui.event(host_hil::monitor::Event::CaseEnd(format!("error: {e:#}")));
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

fn cmd_controller(a: ControllerArgs) -> Result<()> {
    let scn = match &a.config {
        Some(p) => output::read_scenario(p)?,
        None => Scenario::default(),
    };
    let mut bus = SocketCanBus::open(&a.iface).map_err(|e| anyhow::anyhow!("{e}"))?;
    let stop = StopWhen {
        idle: (a.idle_exit_s > 0.0).then(|| Duration::from_secs_f64(a.idle_exit_s)),
        ..Default::default()
    };
    eprintln!("hil controller: node on {} ({:?} clock)", a.iface, a.timing);
    if a.timing == TimingKind::Realtime {
        let s = host_hil::rt::setup_thread("node", &a.rt.settings()?);
        eprintln!("hil controller: scheduling {}", s.describe());
    }
    let rep = run_node(
        &mut bus,
        scn.controller,
        ctrl_node::NodeConfig {
            watchdog_cycles: a.watchdog_cycles,
            supervisor: scn.supervisor,
            ..Default::default()
        },
        node_clock(a.timing),
        &stop,
    )
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    eprintln!(
        "hil controller: {} frames in, {} out, {} control steps, {} rejected",
        rep.frames_in,
        rep.frames_out,
        rep.counters.control_steps,
        rep.counters.rejected_total()
    );
    Ok(())
}

fn cmd_bus_load() -> Result<()> {
    host_hil::report::print_bus_load();
    Ok(())
}

fn cmd_campaign(a: CampaignArgs) -> Result<()> {
    use host_hil::campaign::{self, Campaign};
    if let Some(CampaignSub::Merge { dirs, out }) = &a.sub {
        let dirs: Vec<&Path> = dirs.iter().map(PathBuf::as_path).collect();
        let (c, recs) = campaign::merge(&dirs, out)?;
        print_campaign(&c, &recs);
        println!(
            "\nmerged {} shard folders into {}",
            dirs.len(),
            out.display()
        );
        return Ok(());
    }
    if a.draws == 0 {
        bail!("--draws must be at least 1");
    }
    let jobs = match a.jobs {
        Some(0) => bail!("--jobs must be at least 1"),
        Some(j) => j,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    if let Some(dir) = &a.resume {
        if !dir.join("campaign.json").is_file() {
            bail!(
                "--resume {}: no campaign.json there, so no campaign to resume",
                dir.display()
            );
        }
        host_hil::interrupt::install().context("installing the SIGINT/SIGTERM handlers")?;
        let _lock = output::lock_dir(dir)?;
        let (c, shard) = campaign::resume::read_meta(dir)?;
        let indices = match shard {
            Some((k, n)) => campaign::shard_indices(c.draws, k, n),
            None => (0..c.draws).collect(),
        };
        c.check(&indices)?;
        let done = campaign::resume::read_finished(dir, &c, shard)?;
        eprintln!(
            "hil campaign: resuming {}: {} of {} runs finished before",
            dir.display(),
            done.len(),
            2 * indices.len()
        );
        return run_campaign_into(dir, &c, shard, done, true, jobs, a.quiet);
    }
    let mut base = match &a.config {
        Some(p) => output::read_scenario(p)?,
        None => Scenario::default(),
    };
    if let Some(d) = a.duration {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration must be a positive number of seconds, got {d}");
        }
        base.duration_s = d;
    }
    if let Some(s) = a.sensors {
        base.plant.sensors = s;
    }
    host_hil::validate::check_scenario(&base)
        .map_err(|e| anyhow::anyhow!("invalid base scenario: {e}"))?;
    let spread = match &a.spread {
        Some(p) => campaign::spread::Spread::read(p)?,
        None => campaign::spread::Spread::default(),
    };
    let c = Campaign {
        base,
        spread,
        draws: a.draws,
        seed: a.seed,
    };
    if let Some(i) = a.draw {
        if i >= c.draws {
            bail!("--draw {i}: the campaign has draws 0..{}", c.draws - 1);
        }
        if a.shard.is_some() {
            bail!("--draw and --shard do not go together");
        }
        c.check(&[i])?;
        host_hil::interrupt::install().context("installing the SIGINT/SIGTERM handlers")?;
        output::prepare_dir(&a.out)?;
        let (scn, factors) = c.scenario(i, true);
        let (r_on, r_off) = run_pair(
            &scn,
            &a.out,
            &Ui::plain(a.quiet),
            &campaign::campaign_transport(),
            true,
        )?;
        let f: serde_json::Map<String, serde_json::Value> = campaign::spread::FACTORS
            .iter()
            .zip(&factors)
            .map(|(f, &x)| (f.name.to_string(), serde_json::json!(x)))
            .collect();
        let info = serde_json::json!({"draw": i, "seed": c.seed, "draws": c.draws, "factors": f});
        output::write_atomic(
            &a.out.join("draw.json"),
            (serde_json::to_string_pretty(&info)? + "\n").as_bytes(),
        )?;
        print_table(&[("on", &r_on), ("off", &r_off)], scn.controller.u_max_nm);
        for (name, r) in [("on", &r_on), ("off", &r_off)] {
            let fails = host_hil::acceptance::failures(&r.metrics);
            if fails.is_empty() {
                println!("compensation {name}: passes every threshold");
            } else {
                println!("compensation {name}: fails {}", fails.join("; "));
            }
        }
        println!("\nwrote draw {i} to {}", a.out.display());
        return Ok(());
    }
    let shard = a.shard.as_deref().map(campaign::parse_shard).transpose()?;
    let indices: Vec<u64> = match shard {
        Some((k, n)) => campaign::shard_indices(c.draws, k, n),
        None => (0..c.draws).collect(),
    };
    c.check(&indices)?;
    host_hil::interrupt::install().context("installing the SIGINT/SIGTERM handlers")?;
    output::prepare_dir(&a.out)?;
    let _lock = output::lock_dir(&a.out)?;
    campaign::resume::ensure_no_unfinished(&a.out)?;
    run_campaign_into(&a.out, &c, shard, Vec::new(), false, jobs, a.quiet)
}

/// Run the runs of `c` (shard `shard`) missing from `done` into `dir` (whose lock the caller
/// holds) with a progress bar, and print the result; stopped by a signal, the error says
/// what was kept.
fn run_campaign_into(
    dir: &Path,
    c: &host_hil::campaign::Campaign,
    shard: Option<(u64, u64)>,
    done: Vec<host_hil::campaign::Record>,
    resumed: bool,
    jobs: usize,
    quiet: bool,
) -> Result<()> {
    use host_hil::campaign;
    let runs = 2 * match shard {
        Some((k, n)) => campaign::shard_indices(c.draws, k, n).len(),
        None => c.draws as usize,
    } as u64;
    let pb = if quiet {
        ProgressBar::hidden()
    } else {
        let pb = ProgressBar::new(runs);
        pb.set_style(
            ProgressStyle::with_template(
                "{prefix:>10} [{bar:40}] {pos}/{len} runs ({elapsed}, eta {eta})",
            )
            .expect("template")
            .progress_chars("=> "),
        );
        pb.set_prefix("campaign");
        pb
    };
    pb.set_position(done.len() as u64);
    pb.reset_eta();
    let out = campaign::resume::run_into(dir, c, shard, done, resumed, jobs, &|| pb.inc(1))?;
    if let Some(signal) = out.interrupted {
        // The bar stays at the runs that finished.
        pb.abandon();
        return Err(host_hil::interrupt::Interrupted {
            signal,
            what: format!(
                "{} of {} runs finished and are kept in {} (campaign.csv{}; run.json says \
                 interrupted); `hil campaign --resume {}` runs the missing ones",
                out.recs.len(),
                out.runs_total,
                dir.display(),
                if shard.is_none() {
                    ", summary.json marked partial"
                } else {
                    ""
                },
                dir.display()
            ),
        }
        .into());
    }
    pb.finish();
    if shard.is_none() {
        print_campaign(c, &out.recs);
    }
    if out.ran == 0 {
        println!(
            "\nno run was missing: the campaign in {} was complete; its results are rewritten",
            dir.display()
        );
        return Ok(());
    }
    println!(
        "\n{} runs ({:.0} s simulated) in {:.1} s wall on {jobs} threads ({:.0}× real time per thread); wrote {}",
        out.ran,
        out.sim_time_s,
        out.wall_time_s,
        out.sim_time_s / out.wall_time_s / jobs as f64,
        dir.display()
    );
    Ok(())
}

/// On-CPU time of the calling thread (Linux `/proc/thread-self/schedstat`), s.
fn thread_cpu_s() -> Option<f64> {
    let t = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = t.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

fn cmd_soak(a: SoakArgs) -> Result<()> {
    use host_hil::acceptance::SOAK_DRIFT_MAX;
    use host_hil::soak;
    if !(a.window.is_finite() && a.window >= soak::REFERENCE_S) {
        bail!(
            "--window must be at least {} s (the reference window), got {}",
            soak::REFERENCE_S,
            a.window
        );
    }
    let mut scn = match &a.config {
        Some(p) => output::read_scenario(p)?,
        None => Scenario::default(),
    };
    scn.duration_s = a.duration;
    scn.compensation = a.compensation == OnOff::On;
    if let Some(s) = a.sensors {
        scn.plant.sensors = s;
    }
    host_hil::validate::check_scenario(&scn).map_err(|e| anyhow::anyhow!("invalid run: {e}"))?;
    if a.duration < scn.settle_s + soak::REFERENCE_S + a.window {
        bail!(
            "--duration {} s is shorter than the reference window (to {} s) and one window of {} s",
            a.duration,
            scn.settle_s + soak::REFERENCE_S,
            a.window
        );
    }
    output::prepare_dir(&a.out)?;
    let pb = progress_bar(a.quiet, scn.steps(), "soak");
    let dt = scn.plant.dt_s;
    let s = soak::run_soak(
        &scn,
        &host_hil::campaign::campaign_transport(),
        a.window,
        |k, _| {
            pb.set_position(k);
            pb.set_message(format!("{:.0} s", k as f64 * dt));
        },
    )?;
    pb.finish_and_clear();
    std::fs::write(a.out.join("soak.csv"), soak::csv(&s))?;
    let drift: serde_json::Map<String, serde_json::Value> = s
        .drift()
        .into_iter()
        .map(|(k, v)| (k.to_string(), serde_json::json!(v)))
        .collect();
    let json = serde_json::json!({
        "duration_s": a.duration,
        "window_s": a.window,
        "sensors": scn.plant.sensors.preset_name().unwrap_or("custom"),
        "compensation": scn.compensation,
        "completed": s.completed,
        "stop_cause": s.stop_cause,
        "reference": s.reference,
        "windows": s.windows,
        "drift_last_vs_reference": drift,
        "drift_last_vs_first": s
            .drift_from_first()
            .into_iter()
            .map(|(k, v)| (k.to_string(), serde_json::json!(v)))
            .collect::<serde_json::Map<String, serde_json::Value>>(),
        "drift_max": SOAK_DRIFT_MAX,
    });
    std::fs::write(
        a.out.join("soak.json"),
        serde_json::to_string_pretty(&json)?,
    )?;
    soak::write_figure(&a.out.join("soak.svg"), &s)
        .map_err(|e| anyhow::anyhow!("writing soak.svg: {e}"))?;
    let Some(last) = s.windows.last() else {
        bail!("the run measured no window");
    };
    println!(
        "\n{:<30} {:>13} {:>13} {:>21} {:>9} {:>9}",
        "metric",
        format!("{:.0}–{:.0} s", s.reference.t0_s, s.reference.t1_s),
        format!("{:.0}–{:.0} s", last.t0_s, last.t1_s),
        "15 s pieces: median",
        "vs 5–20 s",
        "vs first"
    );
    let units: [(&str, f64, &str); 7] = [
        ("max position error", 1e3, "mm"),
        ("RMS position error", 1e3, "mm"),
        ("RMS contact-force error", 1.0, "N"),
        ("max contact-force error", 1.0, "N"),
        ("total variation of u", 1.0, "N·m/s"),
        ("largest one-cycle change of u", 1.0, "N·m"),
        ("RMS of u", 1.0, "N·m"),
    ];
    let d_ref = s.drift();
    let d_first = s.drift_from_first();
    let (mut ok_ref, mut ok_first) = (true, true);
    let mark = |d: f64| {
        if d.abs() <= SOAK_DRIFT_MAX {
            "✓"
        } else {
            "✗"
        }
    };
    for (i, (label, scale, unit)) in units.iter().enumerate() {
        let (r, l, m) = (
            s.reference.whole.named()[i].1,
            last.whole.named()[i].1,
            last.matched.named()[i].1,
        );
        let (lo, hi) = last.spread[i];
        let (dr, df) = (d_ref[i].1, d_first.get(i).map_or(f64::NAN, |d| d.1));
        ok_ref &= dr.abs() <= SOAK_DRIFT_MAX;
        ok_first &= df.abs() <= SOAK_DRIFT_MAX;
        println!(
            "{label:<30} {:>13} {:>13} {:>21} {:>+7.1}% {} {:>+6.1}% {}",
            format!("{:.4} {unit}", r * scale),
            format!("{:.4} {unit}", l * scale),
            format!("{:.4} ({:.3}–{:.3})", m * scale, lo * scale, hi * scale),
            100.0 * dr,
            mark(dr),
            100.0 * df,
            mark(df)
        );
    }
    let g = |w: &soak::Window| {
        format!(
            "{:.3} {:.3} {:.3}",
            w.gains_end[0], w.gains_end[1], w.gains_end[2]
        )
    };
    println!(
        "adaptive gains â0 â1 â2 at {:.0} s: {}; at {:.0} s: {}; at the end: {}",
        s.reference.t1_s,
        g(&s.reference),
        s.windows[s.windows.len() / 2].t1_s,
        g(&s.windows[s.windows.len() / 2]),
        g(last)
    );
    let verdict = |ok: bool| {
        if ok {
            "every metric"
        } else {
            "NOT every metric"
        }
    };
    println!(
        "last window, length-matched: {} within ±{:.0} % of t = {:.0}–{:.0} s, {} within ±{:.0} % of the first window; wrote {}",
        verdict(ok_ref),
        100.0 * SOAK_DRIFT_MAX,
        s.reference.t0_s,
        s.reference.t1_s,
        verdict(ok_first),
        100.0 * SOAK_DRIFT_MAX,
        a.out.display()
    );
    if !s.completed {
        bail!(
            "the run stopped early: {}",
            s.stop_cause.as_deref().unwrap_or("unknown cause")
        );
    }
    Ok(())
}

fn cmd_bench(a: BenchArgs) -> Result<()> {
    if a.runs == 0 {
        bail!("--runs must be at least 1");
    }
    let scn = Scenario {
        compensation: a.compensation == OnOff::On,
        ..Scenario::default()
    };
    if a.monitor {
        return bench_monitor(&scn, a.runs);
    }
    let tr = host_hil::campaign::campaign_transport();
    let (mut wall, mut cpu, mut direct_cpu) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..a.runs {
        // Reference under the same load: the same scenario with the controller called directly
        // (no frames, no node), as `benches/loop.rs` scenario_20s_direct.
        let c0 = thread_cpu_s();
        let mut ep = session::Direct::new(scn.controller, scn.compensation);
        session::run_with(&scn, &mut ep, &mut |_| Ok(()), |_, _| {})
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        if let (Some(c0), Some(c1)) = (c0, thread_cpu_s()) {
            direct_cpu.push(c1 - c0);
        }
        let (w0, c0) = (std::time::Instant::now(), thread_cpu_s());
        let r = host_hil::transport::run_session_metrics(&scn, &tr, |_, _| {})?;
        if !r.metrics.completed {
            bail!("bench run stopped: {:?}", r.metrics.stop_cause);
        }
        wall.push(w0.elapsed().as_secs_f64());
        if let (Some(c0), Some(c1)) = (c0, thread_cpu_s()) {
            cpu.push(c1 - c0);
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let w = median(&mut wall);
    println!(
        "{} runs of {} s (metrics only, through the frames, one thread): median wall {:.1} ms = {:.0}× real time",
        a.runs,
        scn.duration_s,
        w * 1e3,
        scn.duration_s / w
    );
    if !cpu.is_empty() {
        let c = median(&mut cpu);
        println!(
            "median on-CPU time {:.1} ms = {:.0}× real time per core (wall includes waiting for a core on a loaded host)",
            c * 1e3,
            scn.duration_s / c
        );
        let d = median(&mut direct_cpu);
        println!(
            "reference, controller called directly (no frames): median on-CPU {:.1} ms = {:.0}× real time per core",
            d * 1e3,
            scn.duration_s / d
        );
    }
    Ok(())
}

/// `hil bench --monitor`: pairs of the same lockstep session (writing frames.log), one
/// without and one with a headless live view; the median of the per-pair wall-time ratios.
fn bench_monitor(scn: &Scenario, runs: u32) -> Result<()> {
    let dir = std::env::temp_dir().join(format!("hil-bench-monitor-{}", std::process::id()));
    let once = |with_view: bool| -> Result<f64> {
        std::fs::create_dir_all(&dir)?;
        let mut tr = Transport::default();
        let view = with_view.then(|| {
            let term = ratatui::Terminal::new(ratatui::backend::TestBackend::new(120, 40))
                .expect("a test backend cannot fail");
            let (tap, h) = host_hil::monitor::start(
                term,
                || Ok(None),
                host_hil::monitor::DEFAULT_REDRAW_HZ,
                scn.controller.trajectory,
                false,
                || {},
            );
            tr.monitor = Some(tap);
            h
        });
        let w0 = std::time::Instant::now();
        let r = host_hil::transport::run_session_with(
            scn,
            &tr,
            Some(&dir),
            &mut |_| Ok(()),
            |_, _| {},
        )?;
        let w = w0.elapsed().as_secs_f64();
        drop(tr);
        if let Some(h) = view {
            let (_, m, end) = h.join().map_err(|_| anyhow::anyhow!("view panicked"))?;
            end?;
            if m.frames == 0 {
                bail!("the view saw no frames");
            }
        }
        if !r.metrics.completed {
            bail!("bench run stopped: {:?}", r.metrics.stop_cause);
        }
        Ok(w)
    };
    let (mut ratios, mut plain) = (Vec::new(), Vec::new());
    for i in 0..runs {
        // Alternate which goes first, so a drift in the host's load favours neither.
        let (w_plain, w_view) = if i % 2 == 0 {
            let p = once(false)?;
            (p, once(true)?)
        } else {
            let v = once(true)?;
            (once(false)?, v)
        };
        plain.push(w_plain);
        ratios.push(w_view / w_plain);
    }
    std::fs::remove_dir_all(&dir).ok();
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let r = median(&mut ratios);
    println!(
        "{runs} pairs of {} s lockstep sessions writing frames.log (median without a view {:.1} ms): \
         with a live view at {} Hz, median wall-time ratio {r:.3} ({:+.1} %; range {:.3}..{:.3})",
        scn.duration_s,
        median(&mut plain) * 1e3,
        host_hil::monitor::DEFAULT_REDRAW_HZ,
        100.0 * (r - 1.0),
        ratios[0],
        ratios[ratios.len() - 1]
    );
    Ok(())
}

fn print_campaign(c: &host_hil::campaign::Campaign, recs: &[host_hil::campaign::Record]) {
    let s = host_hil::campaign::summary(c, recs);
    print!("\n{}", host_hil::report::campaign_table(&s));
}

fn cmd_check(a: CheckArgs) -> Result<()> {
    let opt = host_hil::check::Options {
        clean: a.clean,
        same_as: a.same_as,
        step_cost: a.step_cost,
    };
    let report = host_hil::check::check_run(&a.dir, &opt)?;
    print!("{}", report.render(&a.dir));
    if !report.pass() {
        std::process::exit(1);
    }
    Ok(())
}

fn cmd_frames(a: FramesArgs) -> Result<()> {
    use host_hil::frame_table;
    match a.id {
        Some(name) => match frame_table::by_name(&name) {
            Some(k) => println!("{}", frame_table::id_hex(k)),
            None => bail!("no frame named {name:?} (hil frames lists them)"),
        },
        None => print!("{}", frame_table::table()),
    }
    Ok(())
}

fn main() {
    let cli = Cli::parse();
    let r = match cli.cmd {
        Cmd::Run(a) => cmd_run(a),
        Cmd::Controller(a) => cmd_controller(a),
        Cmd::BusLoad => cmd_bus_load(),
        Cmd::Campaign(a) => cmd_campaign(a),
        Cmd::Bench(a) => cmd_bench(a),
        Cmd::Soak(a) => cmd_soak(a),
        Cmd::Decode(a) => host_hil::decode::cmd(a),
        Cmd::Replay(a) => host_hil::replay::cmd(a),
        Cmd::Monitor(a) => host_hil::monitor::cmd(a),
        Cmd::Check(a) => cmd_check(a),
        Cmd::Frames(a) => cmd_frames(a),
        Cmd::Qemu(a) => host_hil::qemu::cmd(a),
        Cmd::Latency(a) => host_hil::rt::cmd_latency(a),
    };
    if let Err(e) = r {
        if let Some(i) = e.downcast_ref::<host_hil::interrupt::Interrupted>() {
            eprintln!("hil: {e:#}");
            std::process::exit(host_hil::interrupt::exit_code(i.signal));
        }
        eprintln!("error: {:#}", e.context("hil failed"));
        std::process::exit(1);
    }
}
