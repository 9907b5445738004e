//! `hil controller`: the controller node on a CAN interface (software in the loop).

use anyhow::Result;
use host_hil::bus::socketcan::SocketCanBus;
use host_hil::link::sil::{run_node, StopWhen};
use host_hil::link::transport::{node_clock, TimingKind};
use host_hil::run::output;
use host_hil::run::session::Scenario;
use std::path::PathBuf;
use std::time::Duration;

#[derive(clap::Args)]
pub(crate) struct ControllerArgs {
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
    rt: host_hil::link::rt::RtArgs,
}

pub(crate) fn cmd(a: ControllerArgs) -> Result<()> {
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
        let s = host_hil::link::rt::setup_thread("node", &a.rt.settings()?);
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
