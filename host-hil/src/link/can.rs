//! The plant's side of the CAN link: every cycle it sends the sensor frames and takes the motor
//! torques only from a valid `TorqueCmd` frame, in lockstep or in real time; it records every
//! frame in candump log format and counts what it rejected, what was late and how long a
//! round trip took.

use crate::bus::Bus;
use crate::run::session::{Endpoint, Reply, SessionError};
use crate::sim::plant::PlantOutputs;
use can_protocol::{
    encode_sensor_set, Arm, Command, CommandKind, E2eChecker, E2eStatus, Encoded, FaultCode,
    Forces, FrameKind, FrameView, Heartbeat, JointState, Message, NodeState, RawFrame, Sender,
    TxCounter,
};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// How the plant and the controller keep time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Timing {
    /// The plant waits for cycle k's torque command (deterministic); waiting longer than
    /// `timeout` counts as a deadline miss.
    Lockstep {
        /// How long to wait for a command.
        timeout: Duration,
    },
    /// 1 kHz wall-clock pacing; a command that has not arrived by the end of its cycle is a miss.
    Realtime,
}

/// What the plant does when the controller misses a deadline (docs/protocol.md, "faults"):
/// the last torque is held for `hold_cycles` cycles (one late frame must not jerk the arms),
/// then the motors get zero torque, as a drive's power stage does when its command stream
/// stops; after `abort_after` consecutive misses the session ends with an error.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MissPolicy {
    /// Cycles the last command is held.
    pub hold_cycles: u32,
    /// Consecutive misses that end the session.
    pub abort_after: u32,
}

impl Default for MissPolicy {
    fn default() -> Self {
        // 3 cycles = 3 ms of hold: shorter than the flexible joints' time constants (the
        // slowest τ-loop pole is at Λ_τ = 50 /s, 20 ms); 500 ms of silence ends the run.
        Self {
            hold_cycles: 3,
            abort_after: 500,
        }
    }
}

/// Candump log writer (`(time) iface ID##FDATA`), readable by `canplayer` and `cantools`.
///
/// One log is shared (cheap clones) by the link, which records what the plant received, and
/// a [`LoggedBus`] under the fault injector, which records what the plant put on the wire
/// after injection: the log is what was on the bus. Both stamp frames with the link's one
/// time base ([`FrameLog::set_time`]). The first write error is kept and stops the session
/// ([`FrameLog::error`]); later frames are not written.
///
/// A log made by [`FrameLog::create`] writes on the calling thread (lockstep, where waiting
/// for the disk only slows the run down). One made by [`FrameLog::create_queued`] (real time)
/// hands every frame through a bounded queue to a writer thread of its own, which formats,
/// writes and feeds the live view: the loop never waits for the disk nor allocates; a frame
/// that finds the queue full is counted, and the log's flush then fails naming how many.
#[derive(Clone, Default)]
pub struct FrameLog(Option<std::sync::Arc<LogInner>>);

/// Where a [`FrameLog`]'s frames go.
enum LogInner {
    /// Written on the calling thread.
    Direct(std::sync::Mutex<LogFile>),
    /// Queued to a writer thread.
    Queued(QueuedLog),
}

/// The loop's end of a queued [`FrameLog`].
struct QueuedLog {
    tx: std::sync::mpsc::SyncSender<LogMsg>,
    path: std::path::PathBuf,
    /// [`FrameLog::set_time`]'s time, as f64 bits.
    now_s: std::sync::atomic::AtomicU64,
    /// Frames that found the queue full.
    dropped: std::sync::atomic::AtomicU64,
    /// The writer's first write error (set once; `failed` says so without a lock).
    failed: std::sync::atomic::AtomicBool,
    error: std::sync::Arc<std::sync::Mutex<Option<String>>>,
}

/// A message to the writer thread of a queued [`FrameLog`].
enum LogMsg {
    Frame(f64, RawFrame),
    Tap(std::sync::mpsc::SyncSender<TapBatch>),
    Flush(std::sync::mpsc::SyncSender<Result<(), String>>),
}

/// Frames a queued [`FrameLog`] holds for its writer: about 8 s of the loop's frames (8 a
/// cycle), 5 MB, allocated (and with locked memory, faulted in) once at the start.
pub const FRAME_QUEUE: usize = 65_536;

/// The file behind a [`FrameLog`].
struct LogFile {
    out: crate::run::output::LineFile,
    path: std::path::PathBuf,
    iface: String,
    now_s: f64,
    error: Option<String>,
    tap: Option<Tap>,
}

/// Frames handed to a live view in one message (about 64 cycles of 8 frames): one channel
/// send per batch instead of per frame keeps the tap's cost on the session small.
const TAP_BATCH_FRAMES: usize = 512;

/// Batches a live view may hold unread before the session skips batches instead of
/// waiting for it (the view loses frames, the session never waits).
pub const TAP_QUEUE_BATCHES: usize = 64;

/// Frames for a live view: what went into frames.log, stamped as there, in batches.
#[derive(Debug, Default)]
pub struct TapBatch {
    /// (time s, frame), in log order.
    pub frames: Vec<(f64, RawFrame)>,
    /// Frames of earlier batches skipped because the view was behind.
    pub skipped: u64,
    /// What the run tells the view besides the frames (sent by the run, not the log).
    pub event: Option<crate::tools::monitor::Event>,
}

/// The tap of a [`FrameLog`]: the batch being filled and where it goes.
struct Tap {
    tx: std::sync::mpsc::SyncSender<TapBatch>,
    batch: TapBatch,
}

impl Tap {
    fn send(&mut self) {
        let b = std::mem::take(&mut self.batch);
        let n = b.frames.len() as u64;
        if let Err(std::sync::mpsc::TrySendError::Full(b)) = self.tx.try_send(b) {
            self.batch.skipped = b.skipped + n;
        }
    }
}

impl LogFile {
    fn open(p: &std::path::Path, iface: &str) -> std::io::Result<Self> {
        Ok(LogFile {
            out: crate::run::output::LineFile::create(p)?,
            path: p.to_path_buf(),
            iface: iface.to_string(),
            now_s: 0.0,
            error: None,
            tap: None,
        })
    }

    fn write(&mut self, t_s: f64, f: &RawFrame) {
        if self.error.is_some() {
            return;
        }
        if let Err(e) = self
            .out
            .write_line(crate::link::candump::line(t_s, &self.iface, f).as_bytes())
        {
            self.error = Some(e.to_string());
        }
        if let Some(tap) = &mut self.tap {
            tap.batch.frames.push((t_s, *f));
            if tap.batch.frames.len() >= TAP_BATCH_FRAMES {
                tap.send();
            }
        }
    }

    fn set_tap(&mut self, tx: std::sync::mpsc::SyncSender<TapBatch>) {
        self.tap = Some(Tap {
            tx,
            batch: TapBatch::default(),
        });
    }

    fn flush(&mut self) -> Result<(), String> {
        if let Some(e) = &self.error {
            return Err(e.clone());
        }
        if let Some(t) = &mut self.tap {
            t.send();
        }
        self.out.flush().map_err(|e| e.to_string())
    }
}

/// The writer thread of a queued [`FrameLog`]: until every sender is gone.
fn log_writer(
    mut file: LogFile,
    rx: std::sync::mpsc::Receiver<LogMsg>,
    error: std::sync::Arc<std::sync::Mutex<Option<String>>>,
    failed: impl Fn(),
) {
    let mut reported = false;
    for msg in rx {
        match msg {
            LogMsg::Frame(t, f) => file.write(t, &f),
            LogMsg::Tap(tx) => file.set_tap(tx),
            LogMsg::Flush(reply) => {
                let _ = reply.send(file.flush());
            }
        }
        if let (false, Some(e)) = (reported, &file.error) {
            reported = true;
            *error.lock().unwrap_or_else(|p| p.into_inner()) = Some(e.clone());
            failed();
        }
    }
    let _ = file.flush();
}

impl FrameLog {
    /// A log into `path`, naming the interface `iface`, written on the calling thread; `None`
    /// path logs nothing.
    pub fn create(path: Option<&std::path::Path>, iface: &str) -> std::io::Result<Self> {
        let Some(p) = path else {
            return Ok(Self(None));
        };
        let f = LogFile::open(p, iface)?;
        Ok(Self(Some(std::sync::Arc::new(LogInner::Direct(
            std::sync::Mutex::new(f),
        )))))
    }

    /// A log into `path` whose frames a writer thread of its own writes, through a queue of
    /// [`FRAME_QUEUE`] frames (see [`FrameLog`]); `None` path logs nothing.
    pub fn create_queued(path: Option<&std::path::Path>, iface: &str) -> std::io::Result<Self> {
        let Some(p) = path else {
            return Ok(Self(None));
        };
        let file = LogFile::open(p, iface)?;
        let (tx, rx) = std::sync::mpsc::sync_channel(FRAME_QUEUE);
        let error = std::sync::Arc::new(std::sync::Mutex::new(None));
        let inner = std::sync::Arc::new(LogInner::Queued(QueuedLog {
            tx,
            path: p.to_path_buf(),
            now_s: Default::default(),
            dropped: Default::default(),
            failed: Default::default(),
            error: error.clone(),
        }));
        // The writer holds the log weakly: when the loop's clones are gone, so is the sender,
        // and the writer ends after the last frame.
        let weak = std::sync::Arc::downgrade(&inner);
        std::thread::Builder::new()
            .name("hil-frames-log".into())
            .spawn(move || {
                log_writer(file, rx, error, move || {
                    if let Some(i) = weak.upgrade() {
                        if let LogInner::Queued(q) = &*i {
                            q.failed.store(true, std::sync::atomic::Ordering::Release);
                        }
                    }
                })
            })?;
        Ok(Self(Some(inner)))
    }

    /// Also hand every frame written from now on to `tx` (a live view), in batches; a full
    /// channel skips the batch. A log without a file (`None` path) hands out nothing.
    pub fn set_tap(&self, tx: std::sync::mpsc::SyncSender<TapBatch>) {
        match self.0.as_deref() {
            None => {}
            Some(LogInner::Direct(m)) => m.lock().unwrap_or_else(|p| p.into_inner()).set_tap(tx),
            Some(LogInner::Queued(q)) => {
                let _ = q.tx.send(LogMsg::Tap(tx));
            }
        }
    }

    /// The time [`LoggedBus`] stamps the frames it sends with from now on.
    pub fn set_time(&self, t_s: f64) {
        match self.0.as_deref() {
            None => {}
            // A poisoned lock: a panic elsewhere already ends the run; the file is still usable.
            Some(LogInner::Direct(m)) => m.lock().unwrap_or_else(|p| p.into_inner()).now_s = t_s,
            Some(LogInner::Queued(q)) => q
                .now_s
                .store(t_s.to_bits(), std::sync::atomic::Ordering::Relaxed),
        }
    }

    /// Record one frame at time `t_s` (sim time in lockstep, wall time since the plant's
    /// start in real time).
    pub fn record(&self, t_s: f64, f: &RawFrame) {
        match self.0.as_deref() {
            None => {}
            Some(LogInner::Direct(m)) => m.lock().unwrap_or_else(|p| p.into_inner()).write(t_s, f),
            Some(LogInner::Queued(q)) => {
                // Full (the writer is behind): counted, never waited for.
                let _ =
                    q.tx.try_send(LogMsg::Frame(t_s, *f))
                        .map_err(|_| q.dropped.fetch_add(1, std::sync::atomic::Ordering::Relaxed));
            }
        }
    }

    /// Record one frame at the time last set by [`FrameLog::set_time`].
    pub fn record_now(&self, f: &RawFrame) {
        match self.0.as_deref() {
            None => {}
            Some(LogInner::Direct(m)) => {
                let mut l = m.lock().unwrap_or_else(|p| p.into_inner());
                let t = l.now_s;
                l.write(t, f)
            }
            Some(LogInner::Queued(q)) => self.record(
                f64::from_bits(q.now_s.load(std::sync::atomic::Ordering::Relaxed)),
                f,
            ),
        }
    }

    /// The first write error, naming the file.
    pub fn error(&self) -> Option<SessionError> {
        let (path, error) = match self.0.as_deref()? {
            LogInner::Direct(m) => {
                let l = m.lock().unwrap_or_else(|p| p.into_inner());
                (l.path.clone(), l.error.clone()?)
            }
            LogInner::Queued(q) => {
                if !q.failed.load(std::sync::atomic::Ordering::Acquire) {
                    return None;
                }
                let e = q.error.lock().unwrap_or_else(|p| p.into_inner()).clone()?;
                (q.path.clone(), e)
            }
        };
        Some(SessionError::Output {
            path: path.display().to_string(),
            error,
        })
    }

    /// Frames a queued log could not take because its queue was full (0 for a direct one).
    pub fn dropped(&self) -> u64 {
        match self.0.as_deref() {
            Some(LogInner::Queued(q)) => q.dropped.load(std::sync::atomic::Ordering::Relaxed),
            _ => 0,
        }
    }

    /// Flush to disk (a queued log: everything queued so far, waiting for its writer); the
    /// error names the file. A queued log that dropped frames fails here, saying how many.
    pub fn flush(&self) -> Result<(), SessionError> {
        if let Some(e) = self.error() {
            return Err(e);
        }
        let (path, r) = match self.0.as_deref() {
            None => return Ok(()),
            Some(LogInner::Direct(m)) => {
                let mut l = m.lock().unwrap_or_else(|p| p.into_inner());
                (l.path.clone(), l.flush())
            }
            Some(LogInner::Queued(q)) => {
                let (tx, rx) = std::sync::mpsc::sync_channel(1);
                let r = match q.tx.send(LogMsg::Flush(tx)) {
                    Ok(()) => rx
                        .recv()
                        .unwrap_or_else(|_| Err("its writer thread ended".into())),
                    Err(_) => Err("its writer thread ended".into()),
                };
                let dropped = self.dropped();
                let r = r.and_then(|()| match dropped {
                    0 => Ok(()),
                    n => Err(format!(
                        "{n} frames not written: its writer thread fell more than \
                         {FRAME_QUEUE} frames behind the loop"
                    )),
                });
                (q.path.clone(), r)
            }
        };
        r.map_err(|error| SessionError::Output {
            path: path.display().to_string(),
            error,
        })
    }
}

/// How long the end of a session waits for the controller's CommandAck of its Stop: a
/// generous multiple of the round trips measured over vcan0 in the VM (p99 ~4 ms, max ~11 ms).
const STOP_ACK_WAIT: Duration = Duration::from_millis(500);

/// A bus that records every frame it sends into a [`FrameLog`]: placed under the fault
/// injector, it logs what actually went onto the wire (corrupted, duplicated, late; not the
/// dropped ones).
pub struct LoggedBus {
    inner: Box<dyn Bus>,
    log: FrameLog,
}

impl LoggedBus {
    /// Log what is sent over `inner` into `log`.
    pub fn new(inner: Box<dyn Bus>, log: FrameLog) -> Self {
        Self { inner, log }
    }
}

impl Bus for LoggedBus {
    fn send(&mut self, frame: &RawFrame) -> Result<(), crate::bus::BusError> {
        self.inner.send(frame)?;
        self.log.record_now(frame);
        Ok(())
    }

    fn recv_timeout(
        &mut self,
        timeout: Duration,
    ) -> Result<Option<RawFrame>, crate::bus::BusError> {
        self.inner.recv_timeout(timeout)
    }

    fn answers_inline(&self) -> bool {
        self.inner.answers_inline()
    }

    fn report(&self) -> serde_json::Map<String, serde_json::Value> {
        self.inner.report()
    }
}

/// Frame counts by [`FrameKind`] (index = discriminant): counted per frame without a name
/// lookup; [`KindCounts::by_name`] gives the map `metrics.json` holds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct KindCounts([u64; FrameKind::ALL.len()]);

impl KindCounts {
    /// Count one frame of `kind`.
    fn bump(&mut self, kind: FrameKind) {
        self.0[kind as usize] += 1;
    }
    /// Frames of `kind` counted.
    pub fn get(&self, kind: FrameKind) -> u64 {
        self.0[kind as usize]
    }
    /// All frames counted.
    pub fn total(&self) -> u64 {
        self.0.iter().sum()
    }
    /// The counts by frame name, only the frames counted at least once.
    pub fn by_name(&self) -> BTreeMap<String, u64> {
        FrameKind::ALL
            .iter()
            .filter(|k| self.get(**k) > 0)
            .map(|k| (k.def().name.to_string(), self.get(*k)))
            .collect()
    }
}

/// Counters of the link, reported in `metrics.json`.
#[derive(Clone, Debug, Default)]
pub struct LinkStats {
    /// Frames sent by the plant, by frame.
    pub tx: KindCounts,
    /// Frames received and accepted, by frame.
    pub rx: KindCounts,
    /// Frames received and rejected, by reason.
    pub rejected: BTreeMap<String, u64>,
    /// Cycles whose command did not arrive in time.
    pub deadline_misses: u64,
    /// Round-trip latencies (last sensor frame sent → torque command received), µs, as a
    /// histogram (constant memory in the run's length).
    pub latency_us: crate::link::histogram::LatencyHist,
    /// Fault frames received: (cycle, code).
    pub faults: Vec<(u32, String)>,
    /// The controller's last reported state.
    pub controller_state: Option<NodeState>,
    /// The controller's own counters from its last status: rejected frames, lost frames, last
    /// reason (kept as the enum: a Status frame is decoded in the loop, which must not allocate).
    pub controller_rejects: (u16, u16, Option<can_protocol::RejectReason>),
    /// Real time: cycles the plant itself started more than half a cycle late.
    pub plant_overruns: u64,
    /// Status frames that reported an active torque limit.
    pub status_torque_limited: u64,
    /// The controller's supervisor trips from its last Status frame.
    pub controller_supervisor_trips: u8,
    /// The controller's control-step cost from its last Status frame (a firmware board's own
    /// DWT figure; `None` from a host node, or before the board's first report window).
    pub controller_step_cost: Option<can_protocol::StepCost>,
    /// Frames sent with a saturated or NaN signal, by frame.
    pub tx_flagged: KindCounts,
    /// Lockstep cycles in which a due telemetry/heartbeat/status frame did not arrive.
    pub due_frames_missing: u64,
    /// Real time: the longest stall of the plant, the largest gap between two consecutive
    /// sensor sets less one cycle, µs, and the sim time of the set that ended it.
    pub longest_stall: Option<(f64, f64)>,
    /// What had happened when the first fault frame arrived: the first link in the chain of
    /// an early stop ([`LinkStats::first_cause`]).
    pub first_fault: Option<FaultContext>,
    /// The sim time of the first deadline miss.
    pub first_miss_s: Option<f64>,
}

/// The state of the link when the controller's first fault frame arrived.
#[derive(Clone, Debug, PartialEq)]
pub struct FaultContext {
    /// The fault code's name.
    pub code: String,
    /// The wire cycle the fault frame names.
    pub cycle: u32,
    /// Sim time at which the plant received it, s.
    pub t_s: f64,
    /// Deadline misses before it.
    pub misses_before: u64,
    /// Real time: the plant's wake-ups more than half a cycle late before it.
    pub late_cycles_before: u64,
    /// Real time: the longest stall before it (µs, sim time), as [`LinkStats::longest_stall`].
    pub stall_before: Option<(f64, f64)>,
}

impl LinkStats {
    /// The first link of the chain that ended a run early, if the link saw one: the first
    /// fault the controller reported, with the misses and the longest stall of the plant
    /// before it; without a fault, the deadline misses. `None` when the link saw neither.
    pub fn first_cause(&self) -> Option<String> {
        let stall = |st: Option<(f64, f64)>| {
            st.map(|(us, at)| {
                let d = if us < 1000.0 {
                    format!("{:.0} µs", us.max(0.0))
                } else {
                    format!("{:.1} ms", us * 1e-3)
                };
                format!("longest stall of the plant {d} (at t = {at:.3} s)")
            })
        };
        if let Some(f) = &self.first_fault {
            let mut after = vec![format!("{} deadline misses", f.misses_before)];
            if f.late_cycles_before > 0 || f.stall_before.is_some() {
                after.push(format!(
                    "{} plant cycles late by more than half a cycle",
                    f.late_cycles_before
                ));
            }
            after.extend(stall(f.stall_before));
            return Some(format!(
                "controller fault {} at t = {:.3} s (wire cycle {}), after {}",
                f.code,
                f.t_s,
                f.cycle,
                after.join(", ")
            ));
        }
        let t = self.first_miss_s?;
        let mut s = format!(
            "{} deadline misses, the first at t = {t:.3} s",
            self.deadline_misses
        );
        if let Some(st) = stall(self.longest_stall) {
            s += &format!(", {st}");
        }
        Some(s)
    }
}

/// The reject reasons [`CanLink`] counts by name (others are decode errors, by their `Debug`).
const STATIC_REJECT_REASONS: [&str; 5] = [
    "CycleMismatch",
    "UnexpectedFrame",
    "Repeated",
    "WrongSequence",
    "BadCrc",
];

/// The reject counts that are not zero.
fn nonzero(m: &BTreeMap<String, u64>) -> BTreeMap<String, u64> {
    m.iter()
        .filter(|(_, &n)| n > 0)
        .map(|(k, &n)| (k.clone(), n))
        .collect()
}

fn bump(m: &mut BTreeMap<String, u64>, k: &str) {
    // Look up before inserting: `entry` would allocate the key on every frame.
    match m.get_mut(k) {
        Some(n) => *n += 1,
        None => {
            m.insert(k.to_string(), 1);
        }
    }
}

/// The plant-side endpoint that talks to a controller node over a [`Bus`].
pub struct CanLink {
    bus: Box<dyn Bus>,
    timing: Timing,
    policy: MissPolicy,
    compensation: bool,
    log: FrameLog,
    tx_hb: TxCounter,
    tx_cmd: TxCounter,
    rx_check: BTreeMap<can_protocol::StandardId, E2eChecker>,
    stats: LinkStats,
    last: Reply,
    consecutive_misses: u32,
    /// Real time: the plant's cycle 0 (set once, at the end of the preamble); the time base
    /// of frames.log, as sim time is trace.csv's.
    t0: Instant,
    /// The preamble is over and `t0` is set (frames before it are stamped 0).
    started: bool,
    hb_count: u32,
    stop_on_fault: bool,
    commands: Option<MonitorCommands>,
    /// Round-trip latencies are recorded (the default).
    measure_latency: bool,
    /// The wire cycle of the last sensor set sent, and of the last `TorqueCmd` taken: a
    /// `TorqueCmd` is taken only for a cycle not before the last taken and not after the last
    /// sent.
    sent_cycle: Option<u32>,
    torque_cycle: Option<u32>,
    /// Real time: the pacing of the plant's cycles (started at the end of the preamble).
    pacer: Option<crate::link::rt::Pacer>,
    /// Real time: spin this long before each cycle's deadline.
    spin: Duration,
    /// Real time: when the last sensor set went out.
    last_set_sent: Option<Instant>,
}

/// Where a live view's commands come from; shared by the sessions of one `hil run`.
pub type MonitorCommands = std::sync::Arc<std::sync::Mutex<std::sync::mpsc::Receiver<CommandKind>>>;

impl CanLink {
    /// A link over `bus`; `compensation` is commanded at the start. `log` records what the
    /// plant receives; what it sends is recorded by a [`LoggedBus`] (with the same log) at the
    /// bottom of `bus`, if there is one.
    pub fn new(
        bus: Box<dyn Bus>,
        timing: Timing,
        policy: MissPolicy,
        compensation: bool,
        log: FrameLog,
    ) -> Self {
        let rx_kinds = [
            FrameKind::TorqueCmd,
            FrameKind::Telemetry,
            FrameKind::Status,
            FrameKind::HeartbeatCtrl,
            FrameKind::Fault,
            FrameKind::CommandAck,
        ];
        Self {
            bus,
            timing,
            policy,
            compensation,
            log,
            tx_hb: TxCounter::new(),
            tx_cmd: TxCounter::new(),
            rx_check: rx_kinds
                .iter()
                .map(|k| (k.id(), E2eChecker::new(*k)))
                .collect(),
            stats: LinkStats {
                // The reasons a frame can be rejected for without a decode error, counted from
                // 0 so that the first of them allocates no key in the loop (a real-time cycle
                // allocates nothing; the zeros are left out of metrics.json).
                rejected: STATIC_REJECT_REASONS
                    .iter()
                    .map(|r| (r.to_string(), 0))
                    .collect(),
                ..LinkStats::default()
            },
            last: Reply::default(),
            consecutive_misses: 0,
            t0: Instant::now(),
            started: false,
            hb_count: 0,
            stop_on_fault: false,
            commands: None,
            measure_latency: true,
            sent_cycle: None,
            torque_cycle: None,
            pacer: None,
            spin: Duration::ZERO,
            last_set_sent: None,
        }
    }

    /// Record round-trip latencies (`latency_*` in `metrics.json`; on by default). Off, a
    /// lockstep link over a bus that [answers inline](Bus::answers_inline) reads no clock
    /// per cycle: its latency would only time the inline node's step on this thread, and it
    /// waits for nothing that could time out (the metrics-only path of `hil campaign`).
    pub fn set_measure_latency(&mut self, on: bool) {
        self.measure_latency = on;
    }

    /// The cycle needs no clock: lockstep over a bus that answers inline, no latency recorded.
    fn clock_free(&self) -> bool {
        matches!(self.timing, Timing::Lockstep { .. })
            && !self.measure_latency
            && self.bus.answers_inline()
    }

    /// Send the commands a live view puts on `rx` (its Start, Stop, FaultReset keys), each at
    /// the start of the next cycle, with the link's own alive counter.
    pub fn set_commands(&mut self, rx: MonitorCommands) {
        self.commands = Some(rx);
    }

    /// Real time: wake `spin` before each cycle's deadline and spin to it (default: none).
    pub fn set_spin(&mut self, spin: Duration) {
        self.spin = spin;
    }

    /// Real time: the wake-ups of the plant's cycles so far (`None` in lockstep, or before
    /// the first cycle).
    pub fn wake_stats(&self) -> Option<&crate::link::rt::WakeStats> {
        self.pacer.as_ref().map(crate::link::rt::Pacer::stats)
    }

    /// End the session at the first `Fault` frame from the controller, with
    /// [`SessionError::ControllerFault`] naming its code (off by default: `hil run` keeps
    /// running and records the fault).
    pub fn set_stop_on_fault(&mut self, on: bool) {
        self.stop_on_fault = on;
    }

    /// The link's counters.
    pub fn stats(&self) -> &LinkStats {
        &self.stats
    }

    /// The time base of frames.log: sim time in lockstep; in real time the wall time since
    /// the plant's cycle 0 (0 before it, as in lockstep), so that it never runs backwards and
    /// lines up with trace.csv's sim time.
    fn stamp(&self, sim_t_s: f64) -> f64 {
        match self.timing {
            Timing::Lockstep { .. } => sim_t_s,
            Timing::Realtime if self.started => self.t0.elapsed().as_secs_f64(),
            Timing::Realtime => 0.0,
        }
    }

    fn send(&mut self, msg: Message, counter: u8, sim_t_s: f64) -> Result<(), SessionError> {
        self.send_encoded(msg.encode(counter), sim_t_s)
    }

    fn send_encoded(&mut self, enc: Encoded, sim_t_s: f64) -> Result<(), SessionError> {
        self.log.set_time(self.stamp(sim_t_s));
        self.bus
            .send(&enc.frame)
            .map_err(|e| SessionError::Endpoint(e.to_string()))?;
        // `enc` comes from `Message::encode`: its identifier is a protocol frame's.
        if let Some(kind) = FrameKind::from_id(enc.frame.id()) {
            self.stats.tx.bump(kind);
            if !enc.report.is_clean() {
                // A plant value outside a signal's range went out saturated (or NaN as invalid).
                self.stats.tx_flagged.bump(kind);
            }
        }
        Ok(())
    }

    /// Send a command frame (start, stop, fault reset, compensation on/off).
    pub fn command(&mut self, command: CommandKind, sim_t_s: f64) -> Result<(), SessionError> {
        let c = self.tx_cmd.next_counter();
        self.send(Message::Command(Command { command }), c, sim_t_s)
    }

    /// Check and apply one received frame; returns the torque command's cycle if it is one.
    fn accept(&mut self, f: &RawFrame, sim_t_s: f64) -> Option<u32> {
        let t = self.stamp(sim_t_s);
        self.log.record(t, f);
        let view = match FrameView::new(f) {
            Ok(v) => v,
            Err(e) => {
                bump(&mut self.stats.rejected, &format!("{e:?}"));
                return None;
            }
        };
        if view.kind() == FrameKind::TorqueCmd && view.crc_ok() && !self.fresh_torque(f) {
            // A TorqueCmd for a cycle already answered or not yet sent (one replayed from an
            // earlier cycle: its alive counter may be the genuine one's): dropped before its
            // E2E check, so the genuine one still passes it.
            bump(&mut self.stats.rejected, "CycleMismatch");
            return None;
        }
        let Some(check) = self.rx_check.get_mut(&f.id()) else {
            // A frame the plant itself sends (an echo), or another node's: not ours to use.
            bump(&mut self.stats.rejected, "UnexpectedFrame");
            return None;
        };
        let status = check.check(&view);
        if !status.accepted() {
            let reason = match status {
                E2eStatus::Repeated => "Repeated",
                E2eStatus::WrongSequence => "WrongSequence",
                _ => "BadCrc",
            };
            bump(&mut self.stats.rejected, reason);
            return None;
        }
        let msg = match view.decode() {
            Ok(d) => d.message,
            Err(e) => {
                bump(&mut self.stats.rejected, &format!("{e:?}"));
                return None;
            }
        };
        self.stats.rx.bump(view.kind());
        match msg {
            Message::TorqueCmd(c) => {
                self.torque_cycle = Some(c.cycle);
                self.last.u_nm = c.u_nm.map(f64::from);
                return Some(c.cycle);
            }
            Message::Telemetry(tm) => {
                let t = &mut self.last.output.telemetry;
                t.e_m = tm.e_m;
                t.ed_m_s = tm.ed_m_s;
                t.e_lambda_n = tm.e_lambda_n;
                t.e_fi_n = tm.e_fi_n;
            }
            Message::Status(s) => {
                self.last.output.gains = s.gains;
                self.last.output.torque_limited = s.torque_limited;
                self.stats.status_torque_limited += u64::from(s.torque_limited);
                self.stats.controller_supervisor_trips = s.supervisor_trips;
                self.stats.controller_step_cost = s.step_cost;
                self.stats.controller_rejects = (s.reject_count, s.lost_count, s.last_reject);
                self.stats.controller_state = Some(s.state);
            }
            Message::Heartbeat(h) => self.stats.controller_state = Some(h.state),
            Message::Fault(fault) if fault.code != FaultCode::None => {
                let code = format!("{:?}", fault.code);
                if self.stats.first_fault.is_none() {
                    self.stats.first_fault = Some(FaultContext {
                        code: code.clone(),
                        cycle: fault.cycle,
                        t_s: sim_t_s,
                        misses_before: self.stats.deadline_misses,
                        late_cycles_before: self
                            .pacer
                            .as_ref()
                            .map_or(0, |p| p.stats().late_over_half_cycle()),
                        stall_before: self.stats.longest_stall,
                    });
                }
                self.stats.faults.push((fault.cycle, code));
            }
            _ => {}
        }
        None
    }

    /// Whether the TorqueCmd `f` (good CRC) answers a cycle not before the last one taken (a
    /// duplicate of that one is left to the E2E check: `Repeated`) and not after the last one
    /// sent (wrapping comparisons: the 32-bit cycle).
    fn fresh_torque(&self, f: &RawFrame) -> bool {
        let sig = &FrameKind::TorqueCmd.def().signals[can_protocol::field::torque_cmd::CYCLE];
        let c = sig.read_raw(f.data()) as u32;
        let not_after = |a: u32, b: u32| b.wrapping_sub(a) < 1 << 31;
        self.sent_cycle.is_some_and(|s| not_after(c, s))
            && self.torque_cycle.is_none_or(|l| not_after(l, c))
    }

    /// Receive until the torque command for `cycle` arrives or `deadline` passes (`None`: a
    /// bus that answers inline, which never waits: until it has nothing more).
    fn await_command(
        &mut self,
        cycle: u32,
        deadline: Option<Instant>,
        sim_t_s: f64,
    ) -> Result<bool, SessionError> {
        loop {
            let wait = match deadline {
                Some(deadline) => {
                    let now = Instant::now();
                    if now >= deadline {
                        return Ok(false);
                    }
                    deadline - now
                }
                None => Duration::ZERO,
            };
            match self.bus.recv_timeout(wait) {
                Ok(Some(f)) => {
                    if self.accept(&f, sim_t_s) == Some(cycle) {
                        return Ok(true);
                    }
                }
                Ok(None) => return Ok(false),
                Err(e) => return Err(SessionError::Endpoint(e.to_string())),
            }
        }
    }
}

/// The four sensor frames of wire cycle `cycle` carrying the plant outputs `o` (inlined: on
/// the per-cycle path, a call returned the four frames through memory).
#[inline(always)]
fn sensor_set(cycle: u32, o: &PlantOutputs) -> [Encoded; 4] {
    let f = |a: [f64; 4], i: usize| [a[2 * i] as f32, a[2 * i + 1] as f32];
    let joint = |i: usize, arm| JointState {
        arm,
        q_rad: f(o.q_rad, i),
        qd_rad_s: f(o.qd_rad_s, i),
        qm_rad: f(o.qm_rad, i),
        qmd_rad_s: f(o.qmd_rad_s, i),
    };
    let forces = Forces {
        fe_n: o.fe_n.map(|v| v as f32),
        lambda_n: o.lambda_n as f32,
    };
    // The four sensor frames of the cycle, tagged with the cycle counter mod 256 as their
    // alive counter (docs/protocol.md).
    encode_sensor_set(
        cycle,
        (o.t_s * 1e6).round() as u32,
        &[joint(0, Arm::Arm1), joint(1, Arm::Arm2)],
        &forces,
    )
}

/// Why the plant outputs `o` cannot be sent: the first sensor signal outside its frame's
/// range (sent saturated, which the controller rejects as implausible) or NaN, named
/// `Frame.signal` with the range its frame carries and what in the plant's configuration puts
/// the value there. `None` when every value fits. At the start of a run this is a fault of
/// the plant's configuration, not of the controller.
pub fn unsendable(o: &PlantOutputs) -> Option<String> {
    for enc in sensor_set(0, o) {
        let kind = FrameKind::from_id(enc.frame.id())?;
        let bad = enc.report.saturated | enc.report.nan;
        if bad == 0 {
            continue;
        }
        let def = kind.def();
        let i = bad.trailing_zeros() as usize;
        let s = &def.signals[i];
        let how = if enc.report.nan >> i & 1 == 1 {
            "is not a number".to_string()
        } else {
            let (lo, hi) = (s.to_phys(s.raw_min()), s.to_phys(s.raw_max()));
            format!("is beyond [{lo}, {hi}], the range its frame carries")
        };
        let cause = if kind == FrameKind::Forces {
            "the static forces at the start (masses, plant.lambda_0_n, plant.f_internal_0_n) \
             are beyond what the force sensors report"
        } else {
            "the arms' geometry (plant.arms, plant.object, plant.x1_0_m) puts this joint where \
             its sensors cannot report it"
        };
        return Some(format!(
            "at the start (x1 = {:.4} m) {}.{} {how}: {cause}",
            o.x_m[0], def.name, s.name
        ));
    }
    None
}

impl CanLink {
    /// Send the four sensor frames (and the HIL heartbeat when due) of wire cycle `cycle`.
    fn send_sensors(&mut self, cycle: u32, o: &PlantOutputs) -> Result<(), SessionError> {
        let t = o.t_s;
        let set = sensor_set(cycle, o);
        self.sent_cycle = Some(cycle);
        for enc in set {
            self.send_encoded(enc, t)?;
        }
        if FrameKind::HeartbeatHil.def().schedule.due(cycle) {
            let hb = Heartbeat {
                sender: Sender::Hil,
                state: NodeState::Running,
                count: self.hb_count,
            };
            self.hb_count = self.hb_count.wrapping_add(1);
            let hc = self.tx_hb.next_counter();
            self.send(Message::Heartbeat(hb), hc, t)?;
        }
        Ok(())
    }

    /// Start-up, before the plant moves: one sensor set (wire cycle 0) takes the node from
    /// Init to Ready, then the compensation command and Start take it to Running. The plant is
    /// held (not stepped) meanwhile, as a brake would hold a real arm.
    fn preamble(&mut self, o: &PlantOutputs) -> Result<(), SessionError> {
        // A start the sensors cannot report is the plant's configuration's fault: the
        // controller would only ever see rejected frames and never answer.
        if let Some(why) = unsendable(o) {
            return Err(SessionError::PlantStart(why));
        }
        // First wait until the controller is on the bus: a node without sensor data sends its
        // heartbeat and status every 100 ms. A controller process or QEMU may take seconds to
        // open its socket, and a sensor set sent before that would be lost (resending it would
        // repeat alive counters, which observers rightly flag).
        const STARTUP_WAIT: Duration = Duration::from_secs(20);
        let give_up = Instant::now() + STARTUP_WAIT;
        loop {
            match self.bus.recv_timeout(Duration::from_millis(100)) {
                Ok(Some(f)) => {
                    self.accept(&f, o.t_s);
                    break;
                }
                Ok(None) if Instant::now() >= give_up => {
                    return Err(SessionError::Endpoint(format!(
                        "no controller on the bus: nothing heard from it within {} s",
                        STARTUP_WAIT.as_secs()
                    )))
                }
                // A signal while waiting for a controller ends the run now, not in 20 s.
                Ok(None) if crate::run::interrupt::requested().is_some() => {
                    return Err(SessionError::Interrupted)
                }
                Ok(None) => {}
                Err(e) => return Err(SessionError::Endpoint(e.to_string())),
            }
        }
        self.send_sensors(0, o)?;
        if self.timing == Timing::Realtime {
            // The node's watchdog runs from this set on (it is Ready now): the wait for its
            // answer and the commands below count in the plant's longest stall.
            self.last_set_sent = Some(Instant::now());
        }
        let wait = match self.timing {
            Timing::Lockstep { timeout } => timeout.max(Duration::from_secs(2)),
            Timing::Realtime => Duration::from_secs(2),
        };
        if !self.await_command(0, Some(Instant::now() + wait), o.t_s)? {
            return Err(SessionError::Endpoint(format!(
                "the controller did not answer the first sensor set within {:.1} s",
                wait.as_secs_f64()
            )));
        }
        let comp = if self.compensation {
            CommandKind::CompensationOn
        } else {
            CommandKind::CompensationOff
        };
        self.command(comp, o.t_s)?;
        self.command(CommandKind::Start, o.t_s)?;
        if self.timing == Timing::Realtime {
            let p = crate::link::rt::Pacer::start(crate::link::rt::CYCLE, self.spin);
            self.t0 = p.t0();
            self.pacer = Some(p);
        } else {
            self.t0 = Instant::now();
        }
        self.started = true;
        Ok(())
    }

    /// Lockstep: after `TorqueCmd(cycle)`, also wait for the controller frames due in that
    /// cycle (telemetry, heartbeat, status), so the trace does not depend on thread timing.
    fn await_due(&mut self, cycle: u32, sim_t_s: f64) -> Result<(), SessionError> {
        if !self.stats.faults.is_empty() {
            return Ok(());
        }
        // The frames due in this cycle and how many of each had arrived before (fixed-size:
        // this runs every cycle, so no allocation).
        let mut due: [(FrameKind, u64); 3] = [(FrameKind::Telemetry, 0); 3];
        let mut n_due = 0;
        for k in [
            FrameKind::Telemetry,
            FrameKind::HeartbeatCtrl,
            FrameKind::Status,
        ] {
            if k.def().schedule.due(cycle) {
                due[n_due] = (k, self.stats.rx.get(k));
                n_due += 1;
            }
        }
        let due = &due[..n_due];
        let clock_free = self.clock_free();
        let mut deadline = None;
        loop {
            let missing = due.iter().any(|(k, b)| self.stats.rx.get(*k) == *b);
            if !missing {
                return Ok(());
            }
            // A bus that answers inline never waits: no deadline, nothing to time.
            let wait = if clock_free {
                Duration::ZERO
            } else {
                let deadline =
                    *deadline.get_or_insert_with(|| Instant::now() + Duration::from_millis(200));
                let now = Instant::now();
                if now >= deadline {
                    self.stats.due_frames_missing += 1;
                    return Ok(());
                }
                deadline - now
            };
            match self.bus.recv_timeout(wait) {
                Ok(Some(f)) => {
                    self.accept(&f, sim_t_s);
                }
                Ok(None) => {
                    self.stats.due_frames_missing += 1;
                    return Ok(());
                }
                Err(e) => return Err(SessionError::Endpoint(e.to_string())),
            }
        }
    }

    /// With stop-on-fault: the first fault frame received ends the session.
    fn check_fault(&self) -> Result<(), SessionError> {
        match self.stats.faults.first() {
            Some((cycle, code)) if self.stop_on_fault => Err(SessionError::ControllerFault {
                cycle: *cycle,
                code: code.clone(),
            }),
            _ => Ok(()),
        }
    }

    /// End of session: command Stop (torque off) and flush the frame log.
    pub fn stop(&mut self, sim_t_s: f64) -> Result<(), SessionError> {
        self.command(CommandKind::Stop, sim_t_s)?;
        // Every command is answered (CommandAck): wait for the Stop's, briefly, so that the
        // recording and the counters hold it as the bus does (a controller that never
        // answers only ends the wait).
        let ack_id = FrameKind::CommandAck.def().id;
        let deadline = Instant::now() + STOP_ACK_WAIT;
        loop {
            let now = Instant::now();
            if now >= deadline {
                break;
            }
            match self.bus.recv_timeout(deadline - now) {
                Ok(Some(f)) => {
                    let is_ack = f.id() == ack_id;
                    self.accept(&f, sim_t_s);
                    if is_ack {
                        break;
                    }
                }
                Ok(None) | Err(_) => break,
            }
        }
        self.log.flush()
    }
}

impl Endpoint for CanLink {
    fn cycle(&mut self, k: u64, o: &PlantOutputs) -> Result<Reply, SessionError> {
        if k == 0 {
            self.preamble(o)?;
        }
        if let Some(rx) = self.commands.clone() {
            // Poisoned: the view's thread panicked; its queue is still readable.
            let rx = rx.lock().unwrap_or_else(|p| p.into_inner());
            while let Ok(c) = rx.try_recv() {
                self.command(c, o.t_s)?;
            }
        }
        let r = self.cycle_inner(k, o);
        // A frame log that cannot be written stops the run at once, naming the file.
        if let Some(e) = self.log.error() {
            return Err(e);
        }
        r
    }

    fn extra_metrics(&self) -> serde_json::Map<String, serde_json::Value> {
        self.link_metrics()
    }
}

impl CanLink {
    fn cycle_inner(&mut self, k: u64, o: &PlantOutputs) -> Result<Reply, SessionError> {
        // Wire cycle 0 was the preamble; plant period k is wire cycle k + 1.
        let cycle = (k + 1) as u32;
        let t = o.t_s;
        let cycle_start = match self.timing {
            Timing::Realtime => {
                // An absolute deadline: a late cycle does not push the later ones back.
                let p = self.pacer.get_or_insert_with(|| {
                    crate::link::rt::Pacer::start(crate::link::rt::CYCLE, self.spin)
                });
                p.wait(k);
                Some(p.due(k))
            }
            Timing::Lockstep { .. } => None,
        };
        self.send_sensors(cycle, o)?;
        let sent = (!self.clock_free()).then(Instant::now);
        if let (Timing::Realtime, Some(now)) = (self.timing, sent) {
            if let Some(prev) = self.last_set_sent.replace(now) {
                let stall_us =
                    ((now - prev).as_secs_f64() - crate::link::rt::CYCLE.as_secs_f64()) * 1e6;
                if self.stats.longest_stall.is_none_or(|(us, _)| stall_us > us) {
                    self.stats.longest_stall = Some((stall_us, t));
                }
            }
        }
        let deadline = match (self.timing, sent) {
            (_, None) => None,
            (Timing::Lockstep { timeout }, Some(sent)) => Some(sent + timeout),
            (Timing::Realtime, Some(sent)) => {
                // The end of the cycle; but a plant that itself started the cycle late (the host
                // stalled) gives the controller most of a cycle still, and counts an overrun of
                // its own instead of blaming the controller.
                let cycle_start = cycle_start.unwrap_or(sent);
                let cycle = Duration::from_micros(u64::from(can_protocol::CYCLE_US));
                if sent > cycle_start + cycle / 2 {
                    self.stats.plant_overruns += 1;
                }
                Some((cycle_start + cycle).max(sent + cycle * 9 / 10))
            }
        };
        let got = self.await_command(cycle, deadline, t)?;
        self.check_fault()?;
        if got {
            if let (true, Some(sent)) = (self.measure_latency, sent) {
                self.stats
                    .latency_us
                    .add(sent.elapsed().as_secs_f64() * 1e6);
            }
            self.consecutive_misses = 0;
            if matches!(self.timing, Timing::Lockstep { .. }) {
                self.await_due(cycle, t)?;
            }
        } else {
            self.stats.deadline_misses += 1;
            self.stats.first_miss_s.get_or_insert(t);
            self.consecutive_misses += 1;
            if self.consecutive_misses > self.policy.hold_cycles {
                self.last.u_nm = [0.0; 4];
            }
            if self.consecutive_misses >= self.policy.abort_after {
                return Err(SessionError::Endpoint(format!(
                    "controller silent for {} consecutive cycles (last command before cycle {})",
                    self.consecutive_misses,
                    cycle + 1 - self.consecutive_misses
                )));
            }
        }
        self.check_fault()?;
        Ok(self.last)
    }

    fn link_metrics(&self) -> serde_json::Map<String, serde_json::Value> {
        use serde_json::{json, Value};
        let s = &self.stats;
        let lat = &s.latency_us;
        let total_tx = s.tx.total();
        let total_rx = s.rx.total();
        let total_rej: u64 = s.rejected.values().sum();
        let mut m = serde_json::Map::new();
        m.insert("frames_tx".into(), json!(s.tx.by_name()));
        m.insert("frames_tx_saturated".into(), json!(s.tx_flagged.by_name()));
        m.insert("frames_rx".into(), json!(s.rx.by_name()));
        m.insert(
            "frames_total".into(),
            json!(total_tx + total_rx + total_rej),
        );
        m.insert("frames_rejected".into(), json!(nonzero(&s.rejected)));
        m.insert("frames_rejected_total".into(), json!(total_rej));
        m.insert("deadline_misses".into(), json!(s.deadline_misses));
        m.insert("plant_overruns".into(), json!(s.plant_overruns));
        m.insert("due_frames_missing".into(), json!(s.due_frames_missing));
        m.insert(
            "status_torque_limited".into(),
            json!(s.status_torque_limited),
        );
        m.insert(
            "controller_rejected".into(),
            json!({"total": s.controller_rejects.0, "lost": s.controller_rejects.1,
                "last_reason": s.controller_rejects.2.map(|r| format!("{r:?}"))}),
        );
        m.insert(
            "controller_supervisor_trips".into(),
            json!(s.controller_supervisor_trips),
        );
        // From the bus, so it comes from a real board as from QEMU (whose log gives
        // `firmware_step` too); null when the controller reports none.
        m.insert(
            "controller_step_cost".into(),
            s.controller_step_cost.map_or(Value::Null, |c| {
                json!({"mean_cycles": c.mean_cycles, "max_cycles": c.max_cycles,
                    "over_budget": c.over_budget, "source": "Status"})
            }),
        );
        m.insert("latency_p50_us".into(), json!(lat.percentile(0.5)));
        m.insert("latency_p99_us".into(), json!(lat.percentile(0.99)));
        m.insert("latency_max_us".into(), json!(lat.max_us()));
        // The least time a real-time cycle gives the controller is 0.9 cycle after the set went
        // out: the round trips longer than that are the misses real time would have.
        m.insert(
            "latency_over_deadline_frac".into(),
            json!(lat.fraction_above(0.9 * f64::from(can_protocol::CYCLE_US))),
        );
        m.insert(
            "controller_faults".into(),
            Value::Array(
                s.faults
                    .iter()
                    .map(|(c, f)| json!({"cycle": c, "code": f}))
                    .collect(),
            ),
        );
        for (k, v) in self.bus.report() {
            m.insert(k, v);
        }
        if let Some(w) = self.wake_stats() {
            m.insert("wake_lateness".into(), w.to_json());
            m.insert(
                "plant_longest_stall_us".into(),
                json!(s.longest_stall.map(|(us, _)| us.max(0.0))),
            );
        }
        m.insert(
            "timing".into(),
            json!(match self.timing {
                Timing::Lockstep { .. } => "lockstep",
                Timing::Realtime => "realtime",
            }),
        );
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::BusError;
    use can_protocol::TorqueCmd;
    use std::collections::VecDeque;

    /// A controller that answers every sensor set with `TorqueCmd(k)`, u = k mN·m, and, once
    /// it has sent 256 of them, first replays the one of 256 answers back (the same alive
    /// counter as the genuine one, an old cycle and torque).
    #[derive(Default)]
    struct Replayer {
        rx: VecDeque<RawFrame>,
        cycle: u32,
        tx: TxCounter,
        sent: Vec<RawFrame>,
        heard: bool,
    }

    fn torque_nm(k: u32) -> f32 {
        k as f32 * 1e-3
    }

    impl Bus for Replayer {
        fn send(&mut self, f: &RawFrame) -> Result<(), BusError> {
            match Message::decode(f).map(|d| d.message) {
                Ok(Message::CycleStart(cs)) => self.cycle = cs.cycle,
                _ if f.id() == FrameKind::Forces.id() => {
                    let k = self.cycle;
                    let cmd = Message::TorqueCmd(TorqueCmd {
                        cycle: k,
                        u_nm: [torque_nm(k); 4],
                    })
                    .encode(self.tx.next_counter())
                    .frame;
                    if self.sent.len() >= 256 {
                        self.rx.push_back(self.sent[self.sent.len() - 256]);
                    }
                    self.sent.push(cmd);
                    self.rx.push_back(cmd);
                }
                _ => {}
            }
            Ok(())
        }
        fn recv_timeout(&mut self, _: Duration) -> Result<Option<RawFrame>, BusError> {
            if !self.heard {
                // The controller is on the bus (the preamble waits for any frame of it).
                self.heard = true;
                let hb = Message::Heartbeat(Heartbeat {
                    sender: Sender::Controller,
                    state: NodeState::Init,
                    count: 0,
                });
                return Ok(Some(hb.encode(0).frame));
            }
            Ok(self.rx.pop_front())
        }
    }

    /// A TorqueCmd replayed from 256 answers back passed the HIL's E2E check (same alive
    /// counter), its torque was applied and the genuine one was rejected as `Repeated`.
    #[test]
    fn a_torque_cmd_replayed_from_an_earlier_cycle_is_rejected_and_the_genuine_one_used() {
        let mut link = CanLink::new(
            Box::new(Replayer::default()),
            Timing::Realtime,
            MissPolicy::default(),
            true,
            FrameLog::create(None, "test").unwrap(),
        );
        let o = PlantOutputs::default();
        for k in 0..300u64 {
            let r = link.cycle(k, &o).unwrap();
            // Plant period k is wire cycle k + 1.
            let want = f64::from(torque_nm(k as u32 + 1));
            // Within half the torque resolution (1 mN·m); the replay's is 256 mN·m off.
            assert!(
                r.u_nm.iter().all(|u| (u - want).abs() < 5e-4),
                "period {k}: {r:?}"
            );
        }
        let s = link.stats();
        // Wire cycles 0..=300 were answered; those from 256 on were preceded by a replay.
        assert_eq!(
            s.rejected.get("CycleMismatch"),
            Some(&(301 - 256)),
            "{:?}",
            s.rejected
        );
        assert_eq!(nonzero(&s.rejected).len(), 1, "{:?}", s.rejected);
        assert_eq!(s.rx.get(FrameKind::TorqueCmd), 301);
        assert_eq!(s.deadline_misses, 0);
    }
}
