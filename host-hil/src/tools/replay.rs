//! `hil replay`: the sensor stream of a recording played to a controller again, and its
//! `TorqueCmd` frames compared with the recorded ones: the regression test after a change of
//! the controller or its firmware. The controller is the in-process SIL node, stepped frame by
//! frame on the recording's clock ([`replay_inproc`]), or any node behind a [`Bus`] (a node on
//! a SocketCAN interface, the QEMU image), to which the recording is played like `canplayer`
//! does ([`play`]).

use crate::bus::{Bus, BusError};
use crate::link::candump::Logged;
use can_protocol::{FrameKind, FrameView, Message, RawFrame, Sender};
use ctrl_core::ControllerConfig;
use ctrl_node::{Node, NodeConfig};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// Whether the HIL sends frames with this identifier (the frames a replay plays).
fn from_hil(f: &RawFrame) -> bool {
    FrameKind::from_id(f.id()).is_some_and(|k| k.def().sender == Sender::Hil)
}

/// The cycle a `TorqueCmd` frame answers (read from its `cycle` signal without checking the
/// frame, so a damaged recorded frame is still compared), `None` for other frames.
pub fn torque_cycle(f: &RawFrame) -> Option<u32> {
    let def = FrameKind::TorqueCmd.def();
    if f.id() != def.id || f.data().len() != def.len as usize {
        return None;
    }
    let s = def.signals.iter().find(|s| s.name == "cycle")?;
    u32::try_from(s.read_raw(f.data())).ok()
}

/// The first `TorqueCmd` frame of every cycle among `frames`.
fn torque_by_cycle<'a>(frames: impl Iterator<Item = &'a RawFrame>) -> BTreeMap<u32, RawFrame> {
    let mut m = BTreeMap::new();
    for f in frames {
        if let Some(c) = torque_cycle(f) {
            m.entry(c).or_insert(*f);
        }
    }
    m
}

/// The in-process SIL node (the same `ctrl_node::Node` as the firmware) fed the recording's
/// HIL frames in their recorded order. Its clock is the later of the recording's time stamp and
/// the sim time of the last `CycleStart`, advanced in whole cycles through gaps of the
/// recording, as the in-process session's node sees time. Returns every frame it sent.
pub fn replay_inproc(
    rec: &[Logged],
    controller: ControllerConfig,
    cfg: NodeConfig,
) -> Vec<RawFrame> {
    let mut node = Node::with_controller(cfg, controller);
    let mut out = Vec::new();
    let mut now_us = 0u64;
    let cycle_us = u64::from(can_protocol::CYCLE_US);
    for l in rec.iter().filter(|l| from_hil(&l.frame)) {
        let t = ctrl_node::clock::cycle_time_us(&l.frame).map_or(l.t_us, |t| t.max(l.t_us));
        while now_us + cycle_us < t {
            now_us += cycle_us;
            node.tick(now_us, &mut |f| out.push(f));
        }
        now_us = now_us.max(t);
        node.tick(now_us, &mut |f| out.push(f));
        node.on_frame(&l.frame, &mut |f| out.push(f));
    }
    out
}

/// How [`play`] paces the recording.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pace {
    /// After each frame that the recording shows answered by a `TorqueCmd`, wait for the node's
    /// `TorqueCmd` of that cycle (up to the answer timeout), then go on: as fast as the node.
    Lockstep,
    /// The recorded time stamps, sped up by this factor (1.0: as recorded), like `canplayer`.
    Rate(f64),
}

/// Play the HIL frames of `rec` onto `bus` and collect what the other nodes send, until the
/// recording is played and every recorded `TorqueCmd` cycle has an answer or `answer_timeout`
/// passed without one.
pub fn play(
    bus: &mut dyn Bus,
    rec: &[Logged],
    pace: Pace,
    answer_timeout: Duration,
) -> Result<Vec<RawFrame>, BusError> {
    // For each HIL frame, the TorqueCmd cycles recorded after it and before the next HIL frame.
    let mut plan: Vec<(Logged, Vec<u32>)> = Vec::new();
    for l in rec {
        if from_hil(&l.frame) {
            plan.push((*l, Vec::new()));
        } else if let (Some(c), Some(last)) = (torque_cycle(&l.frame), plan.last_mut()) {
            last.1.push(c);
        }
    }
    let want: std::collections::BTreeSet<u32> = plan.iter().flat_map(|p| p.1.clone()).collect();
    let mut got = Vec::new();
    let mut answered = std::collections::BTreeSet::new();
    let mut take = |f: RawFrame, answered: &mut std::collections::BTreeSet<u32>| {
        if let Some(c) = torque_cycle(&f) {
            answered.insert(c);
        }
        got.push(f);
    };
    let t_first = plan.first().map_or(0, |p| p.0.t_us);
    let start = Instant::now();
    for (l, answers) in &plan {
        if let Pace::Rate(r) = pace {
            let due = start + Duration::from_secs_f64((l.t_us - t_first) as f64 * 1e-6 / r);
            loop {
                let now = Instant::now();
                if now >= due {
                    break;
                }
                if let Some(f) = bus.recv_timeout(due - now)? {
                    take(f, &mut answered);
                }
            }
        }
        bus.send(&l.frame)?;
        if pace == Pace::Lockstep {
            for c in answers {
                let deadline = Instant::now() + answer_timeout;
                while !answered.contains(c) {
                    let now = Instant::now();
                    if now >= deadline {
                        break;
                    }
                    if let Some(f) = bus.recv_timeout(deadline - now)? {
                        take(f, &mut answered);
                    }
                }
            }
        }
    }
    // The last answers.
    let mut deadline = Instant::now() + answer_timeout;
    while !want.is_subset(&answered) {
        let now = Instant::now();
        if now >= deadline {
            break;
        }
        match bus.recv_timeout(deadline - now)? {
            Some(f) => {
                // Only an answer extends the wait: heartbeats go on for ever.
                if torque_cycle(&f).is_some() {
                    deadline = Instant::now() + answer_timeout;
                }
                take(f, &mut answered);
            }
            None => break,
        }
    }
    Ok(got)
}

/// One cycle whose replayed `TorqueCmd` is not the recorded one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mismatch {
    /// The cycle.
    pub cycle: u32,
    /// The recorded frame (`None`: the replay sent one the recording does not have).
    pub recorded: Option<RawFrame>,
    /// The replayed frame (`None`: the node did not answer this cycle).
    pub replayed: Option<RawFrame>,
}

fn torques(f: &RawFrame) -> Option<[f32; 4]> {
    decoded(f).ok()
}

/// The torques of a TorqueCmd frame, or why a receiver rejects it (`BadCrc`, ...).
fn decoded(f: &RawFrame) -> Result<[f32; 4], String> {
    let d = FrameView::new(f)
        .and_then(|v| v.decode())
        .map_err(|e| format!("{e:?}"))?;
    match d.message {
        Message::TorqueCmd(t) => Ok(t.u_nm),
        other => Err(format!("not a TorqueCmd ({other:?})")),
    }
}

impl std::fmt::Display for Mismatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let show = |fr: &Option<RawFrame>| match fr {
            None => "none".to_string(),
            Some(fr) => match decoded(fr) {
                Ok(u) => format!("u = {u:?} N·m"),
                Err(why) => format!("frame rejected: {why} (data {:02X?})", fr.data()),
            },
        };
        write!(
            f,
            "cycle {}: recorded {}, replayed {}",
            self.cycle,
            show(&self.recorded),
            show(&self.replayed)
        )
    }
}

/// Recorded and replayed `TorqueCmd` frames, compared cycle by cycle, byte for byte.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Comparison {
    /// Cycles with a recorded `TorqueCmd`.
    pub recorded: usize,
    /// Cycles with a replayed `TorqueCmd`.
    pub replayed: usize,
    /// Cycles whose frames are identical.
    pub identical: usize,
    /// Cycles of both whose frames differ.
    pub differing: usize,
    /// Recorded cycles the replay did not answer.
    pub missing: usize,
    /// Replayed cycles the recording does not have.
    pub extra: usize,
    /// Largest torque difference over the differing cycles that both decode, N·m.
    pub max_du_nm: f64,
    /// Differing cycles where the recorded or the replayed frame does not decode (no torque
    /// difference can be named for them).
    pub undecodable: usize,
    /// The mismatch of the lowest cycle.
    pub first: Option<Mismatch>,
}

impl Comparison {
    /// Whether every recorded cycle was answered identically and nothing else was sent.
    pub fn identical(&self) -> bool {
        self.differing == 0 && self.missing == 0 && self.extra == 0
    }
}

/// Compare the `TorqueCmd` frames of the recording with those of the replay.
pub fn compare(rec: &[Logged], replayed: &[RawFrame]) -> Comparison {
    let a = torque_by_cycle(rec.iter().map(|l| &l.frame).filter(|f| !from_hil(f)));
    let b = torque_by_cycle(replayed.iter());
    let mut c = Comparison {
        recorded: a.len(),
        replayed: b.len(),
        ..Default::default()
    };
    let cycles: std::collections::BTreeSet<u32> = a.keys().chain(b.keys()).copied().collect();
    for k in cycles {
        let (x, y) = (a.get(&k).copied(), b.get(&k).copied());
        match (x, y) {
            (Some(x), Some(y)) if x == y => {
                c.identical += 1;
                continue;
            }
            (Some(x), Some(y)) => {
                c.differing += 1;
                match (torques(&x), torques(&y)) {
                    (Some(u), Some(v)) => {
                        for (p, q) in u.iter().zip(&v) {
                            c.max_du_nm = c.max_du_nm.max(f64::from((p - q).abs()));
                        }
                    }
                    _ => c.undecodable += 1,
                }
            }
            (Some(_), None) => c.missing += 1,
            (None, _) => c.extra += 1,
        }
        if c.first.is_none() {
            c.first = Some(Mismatch {
                cycle: k,
                recorded: x,
                replayed: y,
            });
        }
    }
    c
}

/// Which controller a replay drives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ReplayController {
    /// The SIL node in this process, stepped frame by frame (without --iface), or the node
    /// already running on the interface (with --iface).
    Node,
    /// The QEMU firmware image (`target/firmware/qemu.elf`), over its UART bus.
    Qemu,
}

/// `hil replay FRAMES [--iface IFACE] [--rate R] ...`.
#[derive(clap::Args, Debug)]
pub struct ReplayArgs {
    /// The recording (a `frames.log` of `hil run`).
    pub frames: std::path::PathBuf,
    /// Play the recording onto this CAN interface and compare what the node there answers.
    #[arg(long)]
    pub iface: Option<String>,
    /// The controller to drive.
    #[arg(long, value_enum, ignore_case = true, default_value = "node")]
    pub controller: ReplayController,
    /// Speed of playback onto a bus: 1.0 as recorded, 2.0 twice as fast; 0: lockstep (wait for
    /// each recorded TorqueCmd's answer, as fast as the node goes). The in-process node is
    /// always stepped as fast as it goes.
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// Scenario whose controller and supervisor sections configure the in-process node
    /// (default: config.json beside the recording, as `hil run` writes it, else the defaults).
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// Watchdog of the in-process node, cycles.
    #[arg(long, default_value_t = ctrl_node::DEFAULT_WATCHDOG_CYCLES)]
    pub watchdog_cycles: u32,
    /// Seconds to wait for an answer on a bus before counting the cycle as missing.
    #[arg(long, default_value_t = 2.0)]
    pub timeout_s: f64,
    /// Firmware image for --controller qemu.
    #[arg(long)]
    pub firmware: Option<std::path::PathBuf>,
}

/// Run `hil replay`: prints the comparison; an error (exit code 1) when any cycle differs.
pub fn cmd(a: ReplayArgs) -> anyhow::Result<()> {
    use anyhow::{bail, Context};
    if !(a.rate.is_finite() && a.rate >= 0.0) {
        bail!(
            "--rate must be 0 (lockstep) or a positive speed-up, got {}",
            a.rate
        );
    }
    if !(a.timeout_s.is_finite() && a.timeout_s > 0.0) {
        bail!("--timeout-s must be positive, got {}", a.timeout_s);
    }
    let (rec, _) = crate::link::candump::read(&a.frames)?;
    if !rec.iter().any(|l| from_hil(&l.frame)) {
        bail!("{}: no HIL frames to replay", a.frames.display());
    }
    let pace = if a.rate == 0.0 {
        Pace::Lockstep
    } else {
        Pace::Rate(a.rate)
    };
    let timeout = Duration::from_secs_f64(a.timeout_s);
    let bus_err = |e: BusError| anyhow::anyhow!("{e}");
    let (what, replayed) = match (&a.iface, a.controller) {
        (Some(_), ReplayController::Qemu) => bail!("--controller qemu runs without --iface"),
        (Some(iface), ReplayController::Node) => {
            let mut bus = crate::bus::socketcan::SocketCanBus::open(iface).map_err(bus_err)?;
            let got = play(&mut bus, &rec, pace, timeout).map_err(bus_err)?;
            (format!("the node on {iface}"), got)
        }
        (None, ReplayController::Qemu) => {
            let mut opts = crate::bus::qemu::QemuOptions::default();
            if let Some(f) = &a.firmware {
                opts.image = f.clone();
            }
            let mut bus = crate::bus::qemu::QemuBus::spawn(opts).map_err(bus_err)?;
            let got = play(&mut bus, &rec, Pace::Lockstep, timeout).map_err(bus_err)?;
            ("the QEMU firmware".to_string(), got)
        }
        (None, ReplayController::Node) => {
            let beside = a.frames.parent().map(|d| d.join("config.json"));
            let cfg = a.config.clone().or(beside.filter(|p| p.exists()));
            let scn = match &cfg {
                Some(p) => crate::run::output::read_scenario(p)
                    .with_context(|| format!("configuring the node from {}", p.display()))?,
                None => crate::run::session::Scenario::default(),
            };
            let node_cfg = NodeConfig {
                watchdog_cycles: a.watchdog_cycles,
                supervisor: scn.supervisor,
                ..Default::default()
            };
            let got = replay_inproc(&rec, scn.controller, node_cfg);
            let from = cfg.map_or("defaults".to_string(), |p| p.display().to_string());
            (
                format!("the in-process SIL node (configured from {from})"),
                got,
            )
        }
    };
    let c = compare(&rec, &replayed);
    println!(
        "hil replay: {} recorded TorqueCmd cycles, {} answered by {what}: {} identical, {} differ, {} missing, {} extra",
        c.recorded, c.replayed, c.identical, c.differing, c.missing, c.extra
    );
    if let Some(m) = &c.first {
        println!("hil replay: first mismatch at {m}");
        let decodable = c.differing - c.undecodable;
        if decodable > 0 {
            println!(
                "hil replay: largest torque difference {:.3} N·m over the {decodable} differing \
                 cycles whose frames both decode",
                c.max_du_nm
            );
        }
        if c.undecodable > 0 {
            println!(
                "hil replay: {} differing cycles have a frame a receiver rejects (no torque \
                 difference for them)",
                c.undecodable
            );
        }
    }
    if !c.identical() {
        bail!(
            "replay differs from the recording in {} of {} cycles (first: cycle {})",
            c.differing + c.missing + c.extra,
            c.recorded.max(c.replayed),
            c.first.map_or(0, |m| m.cycle)
        );
    }
    if c.recorded == 0 {
        bail!(
            "{}: no TorqueCmd frames recorded to compare with",
            a.frames.display()
        );
    }
    Ok(())
}
