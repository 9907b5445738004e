//! `hil`: hardware-in-the-loop sessions of two flexible-joint arms holding an object on a
//! constraint surface.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use host_hil::bus::{inproc::InProcBus, socketcan::SocketCanBus, Bus};
use host_hil::link::{CanLink, FrameLog, MissPolicy, Timing};
use host_hil::output;
use host_hil::session::{self, RunResult, Scenario};
use host_hil::sil::{run_node, NodeClock, StopWhen};
use std::sync::atomic::Ordering;
use std::time::Duration;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};

#[derive(Parser)]
#[command(name = "hil", version, about = "HIL harness for coordinated flexible-joint arms with hysteresis")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Clone, Copy, ValueEnum, PartialEq, Eq, Debug)]
enum OnOff {
    On,
    Off,
}

#[derive(Clone, Copy, ValueEnum, PartialEq, Eq, Debug)]
enum ControllerKind {
    /// The controller node in a thread of this process (default).
    Inproc,
    /// `hil controller` started as a second process (needs --iface).
    Sil,
    /// A controller already on the bus, e.g. a real board (needs --iface).
    External,
}

#[derive(Clone, Copy, ValueEnum, PartialEq, Eq, Debug)]
enum TimingKind {
    /// The plant waits for each cycle's command (deterministic).
    Lockstep,
    /// 1 kHz wall-clock pacing.
    Realtime,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the paper's scenario. Without --compensation: both cases into OUT/compensation_{on,off}.
    Run(RunArgs),
    /// Run the controller node on a CAN interface (software in the loop).
    Controller(ControllerArgs),
    /// Print the worst-case CAN FD bus load of one 1 ms cycle, computed from the frame table.
    BusLoad,
}

#[derive(clap::Args)]
struct ControllerArgs {
    /// CAN interface (vcan0, can0).
    #[arg(long)]
    iface: String,
    /// Clock of the node's watchdog: the plant's cycle time (lockstep) or the wall clock.
    #[arg(long, value_enum, default_value = "lockstep")]
    timing: TimingKind,
    /// Exit after this many seconds without a frame (0: run until killed).
    #[arg(long, default_value_t = 0.0)]
    idle_exit_s: f64,
    /// A scenario file whose controller section configures the node.
    #[arg(long)]
    config: Option<PathBuf>,
}

#[derive(clap::Args)]
struct RunArgs {
    /// Hysteresis compensation; omit to run both cases and compare them.
    #[arg(long, value_enum)]
    compensation: Option<OnOff>,
    /// Length of the run in seconds (default: the scenario's, 20 s).
    #[arg(long)]
    duration: Option<f64>,
    /// Output directory.
    #[arg(long, default_value = "results")]
    out: PathBuf,
    /// A scenario file (a config.json written by an earlier run).
    #[arg(long)]
    config: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// CAN interface for the session (vcan0, can0); default: the in-process bus.
    #[arg(long)]
    iface: Option<String>,
    /// Where the controller node runs.
    #[arg(long, value_enum, default_value = "inproc")]
    controller: ControllerKind,
    /// Lockstep (deterministic) or real-time (1 kHz wall clock) timing.
    #[arg(long, value_enum, default_value = "lockstep")]
    timing: TimingKind,
    /// Lockstep: seconds to wait for a cycle's command before counting a deadline miss.
    #[arg(long, default_value_t = 2.0)]
    lockstep_timeout_s: f64,
}

/// How the session reaches the controller.
#[derive(Clone, Debug)]
struct Transport {
    iface: Option<String>,
    controller: ControllerKind,
    timing: TimingKind,
    lockstep_timeout_s: f64,
}

fn open_bus(iface: &Option<String>) -> Result<Box<dyn Bus>> {
    match iface {
        Some(i) => Ok(Box::new(SocketCanBus::open(i).map_err(|e| anyhow::anyhow!("{e}"))?)),
        None => bail!("internal: no interface"),
    }
}

/// A spawned helper that is stopped when dropped: a node thread or a `hil controller` process.
enum Peer {
    None,
    Thread(StopWhen, Option<std::thread::JoinHandle<()>>),
    Process(std::process::Child),
}

impl Drop for Peer {
    fn drop(&mut self) {
        match self {
            Peer::None => {}
            Peer::Thread(stop, h) => {
                stop.flag.store(true, Ordering::Relaxed);
                if let Some(h) = h.take() {
                    let _ = h.join();
                }
            }
            Peer::Process(c) => {
                let _ = c.kill();
                let _ = c.wait();
            }
        }
    }
}

fn node_clock(t: TimingKind) -> NodeClock {
    match t {
        TimingKind::Lockstep => NodeClock::Virtual { grace: Duration::from_millis(500) },
        TimingKind::Realtime => NodeClock::Wall,
    }
}

fn start_peer(tr: &Transport, scn: &Scenario, dir: &Path) -> Result<(Box<dyn Bus>, Peer)> {
    let spawn_thread = |mut bus: Box<dyn Bus>| {
        let stop = StopWhen::default();
        let s2 = stop.clone();
        let cfg = scn.controller;
        let clock = node_clock(tr.timing);
        let h = std::thread::spawn(move || {
            if let Err(e) = run_node(bus.as_mut(), cfg, ctrl_node::NodeConfig::default(), clock, &s2) {
                eprintln!("controller node stopped: {e}");
            }
        });
        Peer::Thread(stop, Some(h))
    };
    match (tr.controller, &tr.iface) {
        (ControllerKind::Inproc, None) => {
            let (a, b) = InProcBus::pair();
            Ok((Box::new(a), spawn_thread(Box::new(b))))
        }
        (ControllerKind::Inproc, Some(_)) => {
            let plant = open_bus(&tr.iface)?;
            let node = open_bus(&tr.iface)?;
            Ok((plant, spawn_thread(node)))
        }
        (ControllerKind::Sil | ControllerKind::External, None) => {
            bail!("--controller {:?} needs a CAN interface: add --iface vcan0 (or can0)", tr.controller)
        }
        (ControllerKind::Sil, Some(iface)) => {
            let plant = open_bus(&tr.iface)?;
            let cfg_path = dir.join("controller-config.json");
            std::fs::write(&cfg_path, serde_json::to_string_pretty(scn)?)?;
            let exe = std::env::current_exe().context("locating the hil binary")?;
            let timing = match tr.timing {
                TimingKind::Lockstep => "lockstep",
                TimingKind::Realtime => "realtime",
            };
            let child = std::process::Command::new(exe)
                .args(["controller", "--iface", iface, "--timing", timing, "--idle-exit-s", "10", "--config"])
                .arg(&cfg_path)
                .stdin(std::process::Stdio::null())
                .spawn()
                .context("starting `hil controller`")?;
            // Let the child open its socket before the first sensor set goes out.
            std::thread::sleep(Duration::from_millis(200));
            Ok((plant, Peer::Process(child)))
        }
        (ControllerKind::External, Some(_)) => Ok((open_bus(&tr.iface)?, Peer::None)),
    }
}

fn progress_bar(quiet: bool, n: u64, label: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(n);
    pb.set_style(
        ProgressStyle::with_template("{prefix:>18} [{bar:40}] {percent:>3}% sim {msg} ({elapsed})")
            .expect("template")
            .progress_chars("=> "),
    );
    pb.set_prefix(label.to_string());
    pb
}

fn run_one(scn: &Scenario, dir: &Path, quiet: bool, tr: &Transport) -> Result<RunResult> {
    output::prepare_dir(dir)?;
    let label = if scn.compensation { "compensation on" } else { "compensation off" };
    let (bus, peer) = start_peer(tr, scn, dir)?;
    let timing = match tr.timing {
        TimingKind::Lockstep => Timing::Lockstep { timeout: Duration::from_secs_f64(tr.lockstep_timeout_s) },
        TimingKind::Realtime => Timing::Realtime,
    };
    let log = FrameLog::create(Some(&dir.join("frames.log")), tr.iface.as_deref().unwrap_or("inproc"))
        .with_context(|| format!("creating {}", dir.join("frames.log").display()))?;
    let mut link = CanLink::new(bus, timing, MissPolicy::default(), scn.compensation, log);
    let pb = progress_bar(quiet, scn.steps(), label);
    let dt = scn.plant.dt_s;
    let res = session::run(scn, &mut link, |k, _| {
        pb.set_position(k);
        pb.set_message(format!("{:.1} s", k as f64 * dt));
    });
    pb.finish();
    let mut res = res.map_err(|e| anyhow::anyhow!("{e}"))?;
    link.stop(res.metrics.sim_time_s).map_err(|e| anyhow::anyhow!("{e}"))?;
    drop(peer);
    res.extra = session::Endpoint::extra_metrics(&link);
    output::write_run(dir, scn, &res)?;
    if let Some(e) = &res.error {
        bail!("run stopped at t = {:.3} s: {e} (partial results in {})", res.metrics.sim_time_s, dir.display());
    }
    Ok(res)
}

fn print_table(rows: &[(&str, &RunResult)]) {
    println!();
    print!("{:<28}", "metric (t ≥ 5 s)");
    for (name, _) in rows {
        print!("{name:>16}");
    }
    println!();
    let lines: [(&str, fn(&session::Metrics) -> f64); 8] = [
        ("pos_err_max_m", |m| m.pos_err_max_m),
        ("pos_err_rms_m", |m| m.pos_err_rms_m),
        ("contact_force_err_max_n", |m| m.contact_force_err_max_n),
        ("contact_force_err_rms_n", |m| m.contact_force_err_rms_n),
        ("internal_force_err_max_n", |m| m.internal_force_err_max_n),
        ("internal_force_err_rms_n", |m| m.internal_force_err_rms_n),
        ("lambda_min_n", |m| m.lambda_min_n),
        ("wall_time_s", |m| m.wall_time_s),
    ];
    for (name, f) in lines {
        print!("{name:<28}");
        for (_, r) in rows {
            print!("{:>16.4e}", f(&r.metrics));
        }
        println!();
    }
}

fn cmd_run(a: RunArgs) -> Result<()> {
    if !(a.lockstep_timeout_s.is_finite() && a.lockstep_timeout_s > 0.0) {
        bail!("--lockstep-timeout-s must be positive, got {}", a.lockstep_timeout_s);
    }
    let tr = Transport { iface: a.iface.clone(), controller: a.controller, timing: a.timing, lockstep_timeout_s: a.lockstep_timeout_s };
    let mut scn = match &a.config {
        Some(p) => output::read_scenario(p)?,
        None => Scenario::default(),
    };
    if let Some(d) = a.duration {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration must be a positive number of seconds, got {d}");
        }
        scn.duration_s = d;
    }
    match a.compensation {
        Some(c) => {
            scn.compensation = c == OnOff::On;
            let res = run_one(&scn, &a.out, a.quiet, &tr)?;
            print_table(&[(if scn.compensation { "on" } else { "off" }, &res)]);
            println!("\nwrote {}", a.out.display());
        }
        None => {
            let on = Scenario { compensation: true, ..scn };
            let off = Scenario { compensation: false, ..scn };
            let r_on = run_one(&on, &a.out.join("compensation_on"), a.quiet, &tr)?;
            let r_off = run_one(&off, &a.out.join("compensation_off"), a.quiet, &tr)?;
            host_hil::plots::write_comparison(&a.out.join("comparison.svg"), &r_on.trace, &r_off.trace, f64::from(scn.controller.lambda_d_n), scn.settle_s)
                .map_err(|e| anyhow::anyhow!("writing comparison figure: {e}"))?;
            print_table(&[("on", &r_on), ("off", &r_off)]);
            let ratio = |f: fn(&session::Metrics) -> f64| f(&r_off.metrics) / f(&r_on.metrics).max(1e-300);
            println!(
                "\noff/on ratio: pos_err_rms {:.1}×, contact_force_err_rms {:.1}×",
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
    let stop = StopWhen { idle: (a.idle_exit_s > 0.0).then(|| Duration::from_secs_f64(a.idle_exit_s)), ..Default::default() };
    eprintln!("hil controller: node on {} ({:?} clock)", a.iface, a.timing);
    let rep = run_node(&mut bus, scn.controller, ctrl_node::NodeConfig::default(), node_clock(a.timing), &stop)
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

fn main() {
    let cli = Cli::parse();
    let r = match cli.cmd {
        Cmd::Run(a) => cmd_run(a),
        Cmd::Controller(a) => cmd_controller(a),
        Cmd::BusLoad => cmd_bus_load(),
    };
    if let Err(e) = r.context("hil failed") {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
