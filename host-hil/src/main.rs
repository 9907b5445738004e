//! `hil`: hardware-in-the-loop sessions of two flexible-joint arms holding an object on a
//! constraint surface.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use host_hil::bus::socketcan::SocketCanBus;
use host_hil::output;
use host_hil::session::{self, RunResult, Scenario};
use host_hil::sil::{run_node, StopWhen};
use host_hil::transport::{node_clock, run_session, ControllerKind, TimingKind, Transport};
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
    /// Watchdog: cycles without a valid sensor set before SensorTimeout.
    #[arg(long, default_value_t = ctrl_node::DEFAULT_WATCHDOG_CYCLES)]
    watchdog_cycles: u32,
}

#[derive(clap::Args)]
struct RunArgs {
    /// Hysteresis compensation; omit to run both cases and compare them.
    #[arg(long, value_enum)]
    compensation: Option<OnOff>,
    /// Length of the run in seconds (default: the scenario's, 20 s).
    #[arg(long, allow_hyphen_values = true)]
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
    #[arg(long, value_enum)]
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
    let label = if scn.compensation {
        "compensation on"
    } else {
        "compensation off"
    };
    let pb = progress_bar(quiet, scn.steps(), label);
    let dt = scn.plant.dt_s;
    let res = run_session(scn, tr, Some(dir), |k, _| {
        pb.set_position(k);
        pb.set_message(format!("{:.1} s", k as f64 * dt));
    });
    pb.finish();
    let res = res?;
    output::write_run(dir, scn, &res)?;
    if let Some(e) = &res.error {
        bail!(
            "run stopped at t = {:.3} s: {e} (partial results in {})",
            res.metrics.sim_time_s,
            dir.display()
        );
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
    type Getter = fn(&session::Metrics) -> f64;
    let lines: [(&str, Getter); 8] = [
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
        bail!(
            "--lockstep-timeout-s must be positive, got {}",
            a.lockstep_timeout_s
        );
    }
    let tr = Transport {
        iface: a.iface.clone(),
        controller: a.controller,
        timing: a.timing,
        lockstep_timeout_s: a.lockstep_timeout_s,
        inject: a.inject.unwrap_or_default(),
        firmware: a.firmware.clone(),
        qemu_args: a.qemu_args.clone(),
        watchdog_cycles: a.watchdog_cycles,
        ..Transport::default()
    };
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
    match a.compensation {
        Some(c) => {
            scn.compensation = c == OnOff::On;
            let res = run_one(&scn, &a.out, a.quiet, &tr)?;
            print_table(&[(if scn.compensation { "on" } else { "off" }, &res)]);
            println!("\nwrote {}", a.out.display());
        }
        None => {
            let on = Scenario {
                compensation: true,
                ..scn
            };
            let off = Scenario {
                compensation: false,
                ..scn
            };
            let r_on = run_one(&on, &a.out.join("compensation_on"), a.quiet, &tr)?;
            let r_off = run_one(&off, &a.out.join("compensation_off"), a.quiet, &tr)?;
            host_hil::plots::write_comparison(
                &a.out.join("comparison.svg"),
                &r_on.trace,
                &r_off.trace,
                f64::from(scn.controller.lambda_d_n),
                scn.settle_s,
            )
            .map_err(|e| anyhow::anyhow!("writing comparison figure: {e}"))?;
            print_table(&[("on", &r_on), ("off", &r_off)]);
            let ratio =
                |f: fn(&session::Metrics) -> f64| f(&r_off.metrics) / f(&r_on.metrics).max(1e-300);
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
    let stop = StopWhen {
        idle: (a.idle_exit_s > 0.0).then(|| Duration::from_secs_f64(a.idle_exit_s)),
        ..Default::default()
    };
    eprintln!("hil controller: node on {} ({:?} clock)", a.iface, a.timing);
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
