//! How a session reaches its controller: the transports and peers behind `hil run`.

use crate::bus::qemu::{QemuBus, QemuOptions};
use crate::bus::{inproc::InProcBus, socketcan::SocketCanBus, Bus};
use crate::link::rt::{RtSettings, ThreadSched};
use crate::link::sil::{run_node, StopWhen};
use crate::link::{CanLink, FrameLog, LoggedBus, MissPolicy, Timing};
use crate::run::session::{self, RunResult, Scenario};
use anyhow::{bail, Context, Result};
use ctrl_node::ClockMode;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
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
    pub inject: crate::link::inject::Injection,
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
    /// Real time: the set-up of the loop threads (plant, in-process node, `hil controller`).
    pub rt: RtSettings,
    /// Write frames.log into the run folder (`hil run --no-frames-log`: off).
    pub frames_log: bool,
    /// Write trace.csv into the run folder (`hil run --no-trace`: off; the figures are still
    /// drawn from the rows kept for them).
    pub trace: bool,
    /// Lockstep: simulated seconds per wall second (`hil run --pace`; 0: as fast as it goes).
    pub pace: Pace,
}

/// The pace of a lockstep run: simulated seconds per wall second, 0 for as fast as it goes.
/// Shared, so that a live view that is closed can let its run go on at full speed.
#[derive(Clone, Debug, Default)]
pub struct Pace(Arc<AtomicU64>);

impl Pace {
    /// A pace of `x` simulated seconds per wall second.
    pub fn new(x: f64) -> Self {
        Self(Arc::new(AtomicU64::new(x.to_bits())))
    }
    /// The pace now.
    pub fn get(&self) -> f64 {
        f64::from_bits(self.0.load(Ordering::Relaxed))
    }
    /// Change the pace (0: as fast as it goes).
    pub fn set(&self, x: f64) {
        self.0.store(x.to_bits(), Ordering::Relaxed);
    }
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
            rt: RtSettings::default(),
            frames_log: true,
            trace: true,
            pace: Pace::default(),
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

/// The name of a controller kind as the command line writes it (`sil`, not `Sil`).
pub fn controller_name(k: ControllerKind) -> String {
    clap::ValueEnum::to_possible_value(&k)
        .map_or_else(|| format!("{k:?}"), |v| v.get_name().to_string())
}

/// A controller kind that does not go with the interface or timing asked for.
fn check_combination(tr: &Transport) -> Result<()> {
    match (tr.controller, &tr.iface) {
        (ControllerKind::Sil | ControllerKind::External, None) => bail!(
            "--controller {} needs a CAN interface: add --iface vcan0 (or can0)",
            controller_name(tr.controller)
        ),
        (ControllerKind::Qemu, _) if tr.timing == TimingKind::Realtime => bail!(
            "--controller qemu runs in lockstep only: QEMU emulates the M4F slower than real time"
        ),
        _ => Ok(()),
    }
}

/// Whether `program` names an executable file: a path, or a name found on `PATH`.
fn program_exists(program: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    let executable = |p: &Path| {
        std::fs::metadata(p).is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
    };
    if program.components().count() > 1 {
        return executable(program);
    }
    std::env::var_os("PATH")
        .is_some_and(|paths| std::env::split_paths(&paths).any(|d| executable(&d.join(program))))
}

/// Everything about `tr` that can be found wrong before a run starts, so that `hil run`
/// refuses it before it clears an earlier run's results: a controller kind that does not go
/// with the interface or timing, an interface that cannot be opened (opened and closed
/// again), a firmware image that is not there, no `qemu-system-arm`.
pub fn preflight(tr: &Transport) -> Result<()> {
    check_combination(tr)?;
    if let Some(i) = &tr.iface {
        drop(SocketCanBus::open(i).map_err(|e| anyhow::anyhow!("{e}"))?);
    }
    if tr.controller == ControllerKind::Qemu {
        let o = qemu_options(tr);
        if let Some(m) = o.missing_image() {
            bail!("cannot start the controller: {m}");
        }
        if !program_exists(&o.qemu) {
            bail!(
                "cannot start the controller: {} not found (Debian: apt-get install \
                 qemu-system-arm; scripts/firmware-build installs it)",
                o.qemu.display()
            );
        }
    }
    Ok(())
}

/// Open the plant's bus and start the controller peer the transport asks for.
pub fn start_peer(
    tr: &Transport,
    scn: &Scenario,
    dir: Option<&Path>,
) -> Result<(Box<dyn Bus>, Peer)> {
    start_peer_with(tr, scn, dir, &Arc::default())
}

/// [`start_peer`]; a node thread in real time is set up as a loop thread and puts the
/// scheduling it got into `node_sched`.
fn start_peer_with(
    tr: &Transport,
    scn: &Scenario,
    dir: Option<&Path>,
    node_sched: &Arc<OnceLock<ThreadSched>>,
) -> Result<(Box<dyn Bus>, Peer)> {
    let spawn_thread = |mut bus: Box<dyn Bus>| {
        let stop = StopWhen::default();
        let s2 = stop.clone();
        let cfg = scn.controller;
        let clock = node_clock(tr.timing);
        let node_cfg = tr.node_config(scn);
        let rt = (tr.timing == TimingKind::Realtime).then_some(tr.rt);
        let sched = node_sched.clone();
        let h = std::thread::spawn(move || {
            if let Some(rt) = rt {
                let _ = sched.set(crate::link::rt::setup_thread("node", &rt));
            }
            if let Err(e) = run_node(bus.as_mut(), cfg, node_cfg, clock, &s2) {
                eprintln!("controller node stopped: {e}");
            }
        });
        Peer::Thread(stop, Some(h))
    };
    match (tr.controller, &tr.iface) {
        (ControllerKind::Inproc, None) if tr.timing == TimingKind::Lockstep => {
            // Lockstep: the node runs inline, on the plant's thread (deterministic and fast).
            let node = crate::link::sil::InlineNode::new(scn.controller, tr.node_config(scn));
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
            check_combination(tr)?;
            unreachable!(
                "the combination check refuses a SIL or external controller without an interface"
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
            let mut cmd = std::process::Command::new(exe);
            cmd.args([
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
            .arg(&cfg_path);
            if tr.timing == TimingKind::Realtime {
                cmd.args(tr.rt.to_args());
            }
            let child = cmd
                .stdin(std::process::Stdio::null())
                .spawn()
                .context("starting `hil controller`")?;
            // Let the child open its socket before the first sensor set goes out.
            std::thread::sleep(Duration::from_millis(200));
            Ok((plant, Peer::Process(child)))
        }
        (ControllerKind::External, Some(_)) => Ok((open_bus(&tr.iface)?, Peer::None)),
        (ControllerKind::Qemu, None) => {
            check_combination(tr)?;
            let q = QemuBus::spawn(qemu_options(tr)).map_err(|e| anyhow::anyhow!("{e}"))?;
            Ok((Box::new(q), Peer::None))
        }
        (ControllerKind::Qemu, Some(_)) => {
            check_combination(tr)?;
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

/// [`run_session_metrics`] handing every row to `sink` (what `hil soak` measures its windows
/// with).
pub fn run_session_metrics_with(
    scn: &Scenario,
    tr: &Transport,
    sink: &mut dyn FnMut(&session::TraceRow) -> Result<(), session::SessionError>,
    progress: impl FnMut(u64, u64),
) -> Result<RunResult> {
    run_session_inner(scn, tr, None, sink, progress, false)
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
    let realtime = tr.timing == TimingKind::Realtime;
    let log_path = dir.filter(|_| tr.frames_log).map(|d| d.join("frames.log"));
    let iface = tr.iface.as_deref().unwrap_or("inproc");
    // Real time: frames.log is written by a thread of its own, the loop only queues frames.
    let log = if realtime {
        FrameLog::create_queued(log_path.as_deref(), iface)
    } else {
        FrameLog::create(log_path.as_deref(), iface)
    }
    .with_context(|| {
        format!(
            "creating {}",
            log_path.clone().unwrap_or_default().display()
        )
    })?;
    let node_sched = Arc::default();
    let (bus, peer) = start_peer_with(tr, scn, dir, &node_sched)?;
    let bus: Box<dyn Bus> = if log_path.is_some() {
        Box::new(LoggedBus::new(bus, log.clone()))
    } else {
        bus
    };
    let bus: Box<dyn Bus> = if tr.inject.is_active() {
        Box::new(crate::link::inject::FaultyBus::new(bus, tr.inject))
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
    link.set_spin(Duration::from_micros(u64::from(tr.rt.spin_us)));
    if let Some(m) = &tr.monitor {
        link.set_commands(m.commands.clone());
    }
    // A paced lockstep run waits until the wall clock has caught up with its row's time (the
    // results do not change: lockstep is deterministic, only the wall-clock figures do).
    let paced_from = std::time::Instant::now();
    let pace = tr.pace.clone();
    let wait_for_pace = move |t_s: f64| {
        let p = pace.get();
        if realtime || !(p > 0.0 && p.is_finite()) {
            return;
        }
        let due = Duration::from_secs_f64(t_s / p);
        let now = paced_from.elapsed();
        // Sleeps of at least a millisecond: a sleep per cycle would cost more than it paces.
        if due > now + Duration::from_millis(1) {
            std::thread::sleep(due - now);
        }
    };
    // A signal (`crate::run::interrupt`) ends the run once the cycle's row is handed on: the
    // session loop asks this sink once per cycle.
    let mut sink = |row: &session::TraceRow| {
        wait_for_pace(row.o.t_s);
        sink(row)?;
        match crate::run::interrupt::requested() {
            None => Ok(()),
            Some(_) => Err(session::SessionError::Interrupted),
        }
    };
    let (res, plant_sched) = if realtime {
        let (r, sched) = run_realtime(scn, &mut link, &tr.rt, &mut sink, progress);
        (r, Some(sched))
    } else {
        (session::run_with(scn, &mut link, &mut sink, progress), None)
    };
    let mut res = res.map_err(|e| anyhow::anyhow!("{e}"))?;
    name_first_cause(&mut res, link.stats());
    // The run's own error (it stopped first) stays the one reported; a failure to send Stop
    // or to write frames.log at the end is this run's error when it had none.
    if let Err(e) = link.stop(res.metrics.sim_time_s) {
        res.fail_late(e);
    }
    drop(peer);
    res.extra = session::Endpoint::extra_metrics(&link);
    if let Some(plant) = plant_sched {
        res.extra.insert(
            "scheduling".into(),
            serde_json::json!({
                "plant": plant,
                // A node in another process (`hil controller`, a board) reports its own.
                "node": node_sched.get(),
                "requested": tr.rt,
            }),
        );
    }
    Ok(res)
}

/// An error that followed from a fault or a miss the link saw first (a SensorTimeout after a
/// stall of the plant, then the object out of reach) names that first: the run's error
/// becomes [`session::SessionError::Caused`], and so does `metrics.stop_cause`. A controller
/// fault that itself ended the run (`--stop-on-fault`) or a file that could not be written is
/// left as it is.
fn name_first_cause(res: &mut RunResult, stats: &crate::link::LinkStats) {
    use session::SessionError;
    let Some(cause) = stats.first_cause() else {
        return;
    };
    match res.error.take() {
        Some(e @ (SessionError::Plant(_) | SessionError::Endpoint(_))) => {
            let e = SessionError::Caused {
                cause,
                effect: Box::new(e),
            };
            res.metrics.stop_cause = Some(e.to_string());
            res.error = Some(e);
        }
        other => res.error = other,
    }
}

/// Trace rows (and progress reports) a real-time loop can hand to the thread that writes them
/// before it has to drop one: 8 s of the loop's rows, allocated once at the start.
pub const ROW_QUEUE: usize = 8192;

/// What the real-time loop hands to the thread that writes the trace.
// The row inline: boxing it would allocate in the loop, and the queue's slots are allocated
// once anyway.
#[allow(clippy::large_enum_variant)]
enum Record {
    Row(session::TraceRow),
    Progress(u64, u64),
}

/// The session loop of a real-time run on a loop thread of its own ("hil-plant", set up by
/// [`crate::link::rt::setup_thread`]); the trace rows and progress reports go through a bounded
/// queue of [`ROW_QUEUE`] to this thread, which calls `sink` and `progress`: the loop never
/// waits for a file or a terminal. A sink that fails ends the run with its error, a few cycles
/// later; a row that finds the queue full is counted, and the run then fails naming how many.
fn run_realtime(
    scn: &Scenario,
    link: &mut CanLink,
    rt: &RtSettings,
    sink: &mut dyn FnMut(&session::TraceRow) -> Result<(), session::SessionError>,
    mut progress: impl FnMut(u64, u64),
) -> (Result<RunResult, session::SessionError>, ThreadSched) {
    use session::SessionError;
    use std::sync::mpsc::{sync_channel, TrySendError};
    let (tx, rx) = sync_channel::<Record>(ROW_QUEUE);
    let sink_failed = AtomicBool::new(false);
    let sink_error: Mutex<Option<SessionError>> = Mutex::new(None);
    let dropped = AtomicU64::new(0);
    let (r, sched) = std::thread::scope(|s| {
        let (failed, error, dropped) = (&sink_failed, &sink_error, &dropped);
        let rt = *rt;
        let plant = std::thread::Builder::new()
            .name("hil-plant".into())
            .spawn_scoped(s, move || {
                let sched = crate::link::rt::setup_thread("plant", &rt);
                let mut to_writer = |row: &session::TraceRow| {
                    if failed.load(Ordering::Acquire) {
                        let e = error.lock().unwrap_or_else(|p| p.into_inner()).take();
                        return Err(e.unwrap_or_else(|| SessionError::Output {
                            path: "the trace".into(),
                            error: "its writer failed".into(),
                        }));
                    }
                    if let Err(TrySendError::Full(_)) = tx.try_send(Record::Row(*row)) {
                        dropped.fetch_add(1, Ordering::Relaxed);
                    }
                    Ok(())
                };
                let r = session::run_with(scn, link, &mut to_writer, |k, n| {
                    let _ = tx.try_send(Record::Progress(k, n));
                });
                (r, sched)
            })
            .expect("spawning the plant's loop thread");
        for rec in rx {
            match rec {
                Record::Row(row) if !sink_failed.load(Ordering::Relaxed) => {
                    if let Err(e) = sink(&row) {
                        *sink_error.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
                        sink_failed.store(true, Ordering::Release);
                    }
                }
                Record::Row(_) => {}
                Record::Progress(k, n) => progress(k, n),
            }
        }
        plant
            .join()
            .unwrap_or_else(|p| std::panic::resume_unwind(p))
    });
    let r = r.map(|mut res| {
        let n = dropped.load(Ordering::Relaxed);
        if n > 0 {
            res.fail_late(SessionError::Output {
                path: "the trace".into(),
                error: format!(
                    "{n} rows not written: its writer fell more than {ROW_QUEUE} rows behind the loop"
                ),
            });
        }
        res
    });
    (r, sched)
}
