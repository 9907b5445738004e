//! `hil`: hardware-in-the-loop sessions of two flexible-joint arms holding an object on a
//! constraint surface.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use host_hil::output;
use host_hil::session::{self, Direct, RunResult, Scenario};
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

#[derive(Subcommand)]
enum Cmd {
    /// Run the paper's scenario. Without --compensation: both cases into OUT/compensation_{on,off}.
    Run(RunArgs),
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

fn run_one(scn: &Scenario, dir: &Path, quiet: bool) -> Result<RunResult> {
    output::prepare_dir(dir)?;
    let label = if scn.compensation { "compensation on" } else { "compensation off" };
    let pb = progress_bar(quiet, scn.steps(), label);
    let dt = scn.plant.dt_s;
    let mut ep = Direct::new(scn.controller, scn.compensation);
    let res = session::run(scn, &mut ep, |k, _| {
        pb.set_position(k);
        pb.set_message(format!("{:.1} s", k as f64 * dt));
    })
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    pb.finish();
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
            let res = run_one(&scn, &a.out, a.quiet)?;
            print_table(&[(if scn.compensation { "on" } else { "off" }, &res)]);
            println!("\nwrote {}", a.out.display());
        }
        None => {
            let on = Scenario { compensation: true, ..scn };
            let off = Scenario { compensation: false, ..scn };
            let r_on = run_one(&on, &a.out.join("compensation_on"), a.quiet)?;
            let r_off = run_one(&off, &a.out.join("compensation_off"), a.quiet)?;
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

fn main() {
    let cli = Cli::parse();
    let r = match cli.cmd {
        Cmd::Run(a) => cmd_run(a),
    };
    if let Err(e) = r.context("hil failed") {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
