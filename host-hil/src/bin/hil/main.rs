//! `hil`: hardware-in-the-loop sessions of two flexible-joint arms holding an object on a
//! constraint surface.
//!
//! This file is the command line and its dispatch; each subcommand's arguments and work are in
//! a module of their own (`run`, `campaign`, `soak`, ...). `decode`, `replay`, `monitor`,
//! `qemu-cmd` and `latency` keep theirs in the library, next to what they drive.

mod bench;
mod bus_load;
mod campaign;
mod check;
mod controller;
mod frames;
mod run;
mod soak;

use clap::{Parser, Subcommand, ValueEnum};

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
    Run(run::RunArgs),
    /// Run the controller node on a CAN interface (software in the loop).
    Controller(controller::ControllerArgs),
    /// Print the worst-case CAN FD bus load of one 1 ms cycle, computed from the frame table.
    BusLoad,
    /// Robustness study: N draws of the true plant from a spread, each run with compensation
    /// on and off (metrics only), into OUT/campaign.csv, summary.json and figures
    /// (docs/campaign.md). `hil campaign merge SHARD_DIR... --out DIR` combines shards.
    Campaign(campaign::CampaignArgs),
    /// One long run (default 1 h) through the frames, metrics only, measured in windows: does
    /// the loop hold its performance, do the adaptive gains settle? Writes OUT/soak.json,
    /// soak.csv and soak.svg.
    Soak(soak::SoakArgs),
    /// Throughput of the campaign's metrics-only path: N runs of the default scenario through
    /// the frames on one thread; prints the median real-time factor by wall and by on-CPU time.
    Bench(bench::BenchArgs),
    /// A recording (frames.log) as physical signals: CSV, one column per signal, E2E status
    /// per frame.
    Decode(host_hil::tools::decode::DecodeArgs),
    /// Play a recording's sensor stream to a controller again and compare its TorqueCmd
    /// frames with the recorded ones (exit code 1 on any difference).
    Replay(host_hil::tools::replay::ReplayArgs),
    /// Terminal view of the session on a CAN interface: state, counters, live plots; keys to
    /// pause, send Start/Stop/FaultReset, quit.
    Monitor(host_hil::tools::monitor::MonitorArgs),
    /// Judge a run folder: completion, the acceptance thresholds, optionally a clean run and
    /// identity with a reference run; prints one line per criterion, exit code 0 only on PASS.
    Check(check::CheckArgs),
    /// Print the CAN frame table (name, id, length, sender, schedule, data ID), or with --id NAME
    /// only that frame's identifier in hex as candump writes it.
    Frames(frames::FramesArgs),
    /// Run the firmware's QEMU image with the command line `hil` uses (stdio inherited), or
    /// print it with --print; words after `--` are the firmware's command line (e.g. bench).
    #[command(name = "qemu-cmd")]
    Qemu(host_hil::bus::qemu::QemuCmdArgs),
    /// This host's own timer lateness under the real-time settings of `hil run --timing
    /// realtime` (like cyclictest): a thread paced at 1 kHz; p50/p99/max and a histogram.
    Latency(host_hil::link::rt::LatencyArgs),
}

fn parse_sensors(s: &str) -> Result<host_hil::sim::sensors::SensorConfig, String> {
    host_hil::sim::sensors::SensorConfig::from_arg(s)
}

fn main() {
    let cli = Cli::parse();
    let r = match cli.cmd {
        Cmd::Run(a) => run::cmd(a),
        Cmd::Controller(a) => controller::cmd(a),
        Cmd::BusLoad => bus_load::cmd(),
        Cmd::Campaign(a) => campaign::cmd(a),
        Cmd::Bench(a) => bench::cmd(a),
        Cmd::Soak(a) => soak::cmd(a),
        Cmd::Decode(a) => host_hil::tools::decode::cmd(a),
        Cmd::Replay(a) => host_hil::tools::replay::cmd(a),
        Cmd::Monitor(a) => host_hil::tools::monitor::cmd(a),
        Cmd::Check(a) => check::cmd(a),
        Cmd::Frames(a) => frames::cmd(a),
        Cmd::Qemu(a) => host_hil::bus::qemu::cmd(a),
        Cmd::Latency(a) => host_hil::link::rt::cmd_latency(a),
    };
    if let Err(e) = r {
        if let Some(i) = e.downcast_ref::<host_hil::run::interrupt::Interrupted>() {
            eprintln!("hil: {e:#}");
            std::process::exit(host_hil::run::interrupt::exit_code(i.signal));
        }
        eprintln!("error: {:#}", e.context("hil failed"));
        std::process::exit(1);
    }
}
