//! `hil check DIR`: the verdict on a run folder (the judging is `host_hil::tools::check`).

use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args)]
pub(crate) struct CheckArgs {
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

pub(crate) fn cmd(a: CheckArgs) -> Result<()> {
    let opt = host_hil::tools::check::Options {
        clean: a.clean,
        same_as: a.same_as,
        step_cost: a.step_cost,
    };
    let report = host_hil::tools::check::check_run(&a.dir, &opt)?;
    print!("{}", report.render(&a.dir));
    if !report.pass() {
        std::process::exit(1);
    }
    Ok(())
}
