//! How a session reaches its controller: the transports and peers behind `hil run`.

use crate::bus::{inproc::InProcBus, socketcan::SocketCanBus, Bus};
use crate::link::{CanLink, FrameLog, LoggedBus, MissPolicy, Timing};
use crate::qemu::{QemuBus, QemuOptions};
use crate::session::{self, RunResult, Scenario};
use crate::sil::{run_node, StopWhen};
use anyhow::{bail, Context, Result};
use ctrl_node::ClockMode;
use std::path::Path;
use std::sync::atomic::Ordering;
use std::time::Duration;

#[derive(Clone, Copy, clap::ValueEnum, PartialEq, Eq, Debug)]
pub enum TimingKind {
    /// The plant waits for each cycle's command (deterministic).
    Lockstep,
    /// 1 kHz wall-clock pacing.
    Realtime,
}

#[derive(Clone, Copy, clap::ValueEnum, PartialEq, Eq, Debug)]
pub enum ControllerKind {
    /// The controller node in a thread of this process (default).
    Inproc,
    /// `hil controller` started as a second process (needs --iface).
    Sil,
    /// A controller already on the bus, e.g. a real board (needs --iface).
    External,
    /// The firmware's QEMU image (target/firmware/qemu.elf) in qemu-system-arm; with --iface,
    /// bridged onto that interface.
    Qemu,
}

/// How the session reaches the controller.
#[derive(Clone, Debug)]
pub struct Transport {
    /// CAN interface; `None`: the in-process bus.
    pub iface: Option<String>,
    /// Where the controller node runs.
    pub controller: ControllerKind,
    /// Lockstep or real time.
    pub timing: TimingKind,
    /// Lockstep: wait for a command this long before counting a deadline miss.
    pub lockstep_timeout_s: f64,
    /// Faults injected on the plant's side of the bus.
    pub inject: crate::inject::Injection,
    /// What the plant does when commands are late.
    pub miss_policy: MissPolicy,
    /// The QEMU firmware image (`--controller qemu`); default target/firmware/qemu.elf.
    pub firmware: Option<std::path::PathBuf>,
    /// Extra qemu-system-arm arguments (`--controller qemu`), appended to the command line.
    pub qemu_args: Vec<String>,
    /// Watchdog of the host node (in-process or SIL), in cycles without a valid sensor set.
    pub watchdog_cycles: u32,
    /// End the session at the first controller `Fault` frame (`hil campaign`); otherwise the
    /// fault is recorded and the run goes on.
    pub stop_on_fault: bool,
    /// A live view of the session (`hil run --monitor`); needs a run folder (frames.log).
    pub monitor: Option<MonitorTap>,
    /// Write frames.log into the run folder (`hil run --no-frames-log`: off).
    pub frames_log: bool,
    /// Write trace.csv into the run folder (`hil run --no-trace`: off; the figures are still
    /// drawn from the rows kept for them).
    pub trace: bool,
}

/// A live view's ends of a session: the frames of frames.log go to `frames`, the commands
/// on `commands` go onto the bus.
#[derive(Clone, Debug)]
pub struct MonitorTap {
    /// Where the frames go, in batches.
    pub frames: std::sync::mpsc::SyncSender<crate::link::TapBatch>,
    /// The view's Start, Stop and FaultReset.
    pub commands: crate::link::MonitorCommands,
}

impl Transport {
    /// The node configuration of a host node running `scn` (its supervisor section).
    pub fn node_config(&self, scn: &Scenario) -> ctrl_node::NodeConfig {
        ctrl_node::NodeConfig {
            watchdog_cycles: self.watchdog_cycles,
            supervisor: scn.supervisor,
            ..Default::default()
        }
    }
}

impl Default for Transport {
    fn default() -> Self {
        Self {
            iface: None,
            controller: ControllerKind::Inproc,
            timing: TimingKind::Lockstep,
            lockstep_timeout_s: 2.0,
            inject: Default::default(),
            miss_policy: MissPolicy::default(),
            firmware: None,
            qemu_args: Vec::new(),
            watchdog_cycles: ctrl_node::DEFAULT_WATCHDOG_CYCLES,
            stop_on_fault: false,
            monitor: None,
            frames_log: true,
            trace: true,
        }
    }
}

/// Open a SocketCAN interface as a bus.
pub fn open_bus(iface: &Option<String>) -> Result<Box<dyn Bus>> {
    match iface {
        Some(i) => Ok(Box::new(
            SocketCanBus::open(i).map_err(|e| anyhow::anyhow!("{e}"))?,
        )),
        None => bail!("internal: no interface"),
    }
}

/// A spawned helper that is stopped when dropped: a node thread or a `hil controller` process.
pub enum Peer {
    /// Nothing to stop.
    None,
    /// A node thread.
    Thread(StopWhen, Option<std::thread::JoinHandle<()>>),
    /// A `hil controller` process.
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

fn qemu_options(tr: &Transport) -> QemuOptions {
    let mut o = QemuOptions::default();
    if let Some(img) = &tr.firmware {
        o.image = img.clone();
    }
    o.extra_args.clone_from(&tr.qemu_args);
    o
}

/// Forward frames both ways between the QEMU firmware and a CAN interface, in a thread.
fn bridge(mut qemu: Box<dyn Bus>, mut can: Box<dyn Bus>) -> Peer {
    let stop = StopWhen::default();
    let s2 = stop.clone();
    let h = std::thread::spawn(move || {
        while !s2.flag.load(Ordering::Relaxed) {
            let mut idle = true;
            match can.recv_timeout(Duration::from_micros(200)) {
                Ok(Some(f)) => {
                    idle = false;
                    if let Err(e) = qemu.send(&f) {
                        eprintln!("qemu bridge: {e}");
                        return;
                    }
                }
                Ok(None) => {}
                Err(e) => {
                    eprintln!("qemu bridge: {e}");
                    return;
                }
            }
            loop {
                match qemu.recv_timeout(if idle {
                    Duration::from_micros(200)
                } else {
                    Duration::ZERO
                }) {
                    Ok(Some(f)) => {
                        if let Err(e) = can.send(&f) {
                            eprintln!("qemu bridge: {e}");
                            return;
                        }
                    }
                    Ok(None) => break,
                    Err(e) => {
                        eprintln!("qemu bridge: {e}");
                        return;
                    }
                }
            }
        }
    });
    Peer::Thread(stop, Some(h))
}

/// The node clock that goes with a timing mode.
pub fn node_clock(t: TimingKind) -> ClockMode {
    match t {
        // 500 ms: a plant that stalls for less (a build on a shared 2-core host, a slow VM)
        // must not trip a lockstep watchdog; the firmware's QEMU image uses the same grace.
        TimingKind::Lockstep => ClockMode::Lockstep { grace_us: 500_000 },
        TimingKind::Realtime => ClockMode::Wall,
    }
}

/// Open the plant's bus and start the controller peer the transport asks for.
pub fn start_peer(
    tr: &Transport,
    scn: &Scenario,
    dir: Option<&Path>,
) -> Result<(Box<dyn Bus>, Peer)> {
    let spawn_thread = |mut bus: Box<dyn Bus>| {
        let stop = StopWhen::default();
        let s2 = stop.clone();
        let cfg = scn.controller;
        let clock = node_clock(tr.timing);
        let node_cfg = tr.node_config(scn);
        let h = std::thread::spawn(move || {
            if let Err(e) = run_node(bus.as_mut(), cfg, node_cfg, clock, &s2) {
                eprintln!("controller node stopped: {e}");
            }
        });
        Peer::Thread(stop, Some(h))
    };
    match (tr.controller, &tr.iface) {
        (ControllerKind::Inproc, None) if tr.timing == TimingKind::Lockstep => {
            // Lockstep: the node runs inline, on the plant's thread (deterministic and fast).
            let node = crate::sil::InlineNode::new(scn.controller, tr.node_config(scn));
            Ok((Box::new(node), Peer::None))
        }
        (ControllerKind::Inproc, None) => {
            // Real time: the node in its own thread with the wall clock, as on a separate MCU.
            let (a, b) = InProcBus::pair();
            Ok((Box::new(a), spawn_thread(Box::new(b))))
        }
        (ControllerKind::Inproc, Some(_)) => {
            let plant = open_bus(&tr.iface)?;
            let node = open_bus(&tr.iface)?;
            Ok((plant, spawn_thread(node)))
        }
        (ControllerKind::Sil | ControllerKind::External, None) => {
            bail!(
                "--controller {:?} needs a CAN interface: add --iface vcan0 (or can0)",
                tr.controller
            )
        }
        (ControllerKind::Sil, Some(iface)) => {
            let plant = open_bus(&tr.iface)?;
            let dir = dir.context("--controller sil needs an output directory for its config")?;
            let cfg_path = dir.join("controller-config.json");
            std::fs::write(&cfg_path, serde_json::to_string_pretty(scn)?)?;
            let exe = std::env::current_exe().context("locating the hil binary")?;
            let timing = match tr.timing {
                TimingKind::Lockstep => "lockstep",
                TimingKind::Realtime => "realtime",
            };
            let child = std::process::Command::new(exe)
                .args([
                    "controller",
                    "--iface",
                    iface,
                    "--timing",
                    timing,
                    "--idle-exit-s",
                    "10",
                    "--watchdog-cycles",
                    &tr.watchdog_cycles.to_string(),
                    "--config",
                ])
                .arg(&cfg_path)
                .stdin(std::process::Stdio::null())
                .spawn()
                .context("starting `hil controller`")?;
            // Let the child open its socket before the first sensor set goes out.
            std::thread::sleep(Duration::from_millis(200));
            Ok((plant, Peer::Process(child)))
        }
        (ControllerKind::External, Some(_)) => Ok((open_bus(&tr.iface)?, Peer::None)),
        (ControllerKind::Qemu, None) => {
            if tr.timing == TimingKind::Realtime {
                bail!("--controller qemu runs in lockstep only: QEMU emulates the M4F slower than real time");
            }
            let q = QemuBus::spawn(qemu_options(tr)).map_err(|e| anyhow::anyhow!("{e}"))?;
            Ok((Box::new(q), Peer::None))
        }
        (ControllerKind::Qemu, Some(_)) => {
            if tr.timing == TimingKind::Realtime {
                bail!("--controller qemu runs in lockstep only: QEMU emulates the M4F slower than real time");
            }
            let q = QemuBus::spawn(qemu_options(tr)).map_err(|e| anyhow::anyhow!("{e}"))?;
            let can = open_bus(&tr.iface)?;
            let plant = open_bus(&tr.iface)?;
            Ok((plant, bridge(Box::new(q), can)))
        }
    }
}

/// Run a scenario through frames over the transport, keeping every row in the result's trace;
/// writes `frames.log` (and the SIL controller's config) into `dir` when given.
/// `--controller sil` needs a `dir`.
pub fn run_session(
    scn: &Scenario,
    tr: &Transport,
    dir: Option<&Path>,
    progress: impl FnMut(u64, u64),
) -> Result<RunResult> {
    let mut trace = Vec::new();
    let mut res = run_session_with(
        scn,
        tr,
        dir,
        &mut |r| {
            trace.push(*r);
            Ok(())
        },
        progress,
    )?;
    res.trace = trace;
    Ok(res)
}

/// Run a scenario through frames without keeping a trace (metrics only, as `hil campaign`
/// does): no `dir`, so no frames.log, and the rows are dropped as they are made. Over the
/// inline node no round-trip latency is recorded (it would time only the node's step on this
/// thread; see [`CanLink::set_measure_latency`]): `latency_*` are null there.
pub fn run_session_metrics(
    scn: &Scenario,
    tr: &Transport,
    progress: impl FnMut(u64, u64),
) -> Result<RunResult> {
    run_session_inner(scn, tr, None, &mut |_| Ok(()), progress, false)
}

/// Run a scenario through frames over the transport, handing every row to `sink`
/// (see [`session::run_with`]); writes `frames.log` into `dir` when given: the frames the
/// plant put on the bus (after fault injection) and those it received.
pub fn run_session_with(
    scn: &Scenario,
    tr: &Transport,
    dir: Option<&Path>,
    sink: &mut dyn FnMut(&session::TraceRow) -> Result<(), session::SessionError>,
    progress: impl FnMut(u64, u64),
) -> Result<RunResult> {
    run_session_inner(scn, tr, dir, sink, progress, true)
}

/// [`run_session_with`], recording round-trip latencies or not.
fn run_session_inner(
    scn: &Scenario,
    tr: &Transport,
    dir: Option<&Path>,
    sink: &mut dyn FnMut(&session::TraceRow) -> Result<(), session::SessionError>,
    progress: impl FnMut(u64, u64),
    latency: bool,
) -> Result<RunResult> {
    let log_path = dir.filter(|_| tr.frames_log).map(|d| d.join("frames.log"));
    let log = FrameLog::create(log_path.as_deref(), tr.iface.as_deref().unwrap_or("inproc"))
        .with_context(|| {
            format!(
                "creating {}",
                log_path.clone().unwrap_or_default().display()
            )
        })?;
    let (bus, peer) = start_peer(tr, scn, dir)?;
    let bus: Box<dyn Bus> = if log_path.is_some() {
        Box::new(LoggedBus::new(bus, log.clone()))
    } else {
        bus
    };
    let bus: Box<dyn Bus> = if tr.inject.is_active() {
        Box::new(crate::inject::FaultyBus::new(bus, tr.inject))
    } else {
        bus
    };
    let timing = match tr.timing {
        TimingKind::Lockstep => Timing::Lockstep {
            timeout: Duration::from_secs_f64(tr.lockstep_timeout_s),
        },
        TimingKind::Realtime => Timing::Realtime,
    };
    if let Some(m) = &tr.monitor {
        log.set_tap(m.frames.clone());
    }
    // Metrics only: no latency over the inline node; a real bus or process keeps it.
    let latency = latency || !bus.answers_inline();
    let mut link = CanLink::new(bus, timing, tr.miss_policy, scn.compensation, log);
    link.set_stop_on_fault(tr.stop_on_fault);
    link.set_measure_latency(latency);
    if let Some(m) = &tr.monitor {
        link.set_commands(m.commands.clone());
    }
    // A signal (`crate::interrupt`) ends the run once the cycle's row is handed on: the
    // session loop asks this sink once per cycle.
    let mut sink = |row: &session::TraceRow| {
        sink(row)?;
        match crate::interrupt::requested() {
            None => Ok(()),
            Some(_) => Err(session::SessionError::Interrupted),
        }
    };
    let res = session::run_with(scn, &mut link, &mut sink, progress);
    let mut res = res.map_err(|e| anyhow::anyhow!("{e}"))?;
    // The run's own error (it stopped first) stays the one reported; a failure to send Stop
    // or to write frames.log at the end is this run's error when it had none.
    if let Err(e) = link.stop(res.metrics.sim_time_s) {
        res.fail_late(e);
    }
    drop(peer);
    res.extra = session::Endpoint::extra_metrics(&link);
    Ok(res)
}
