//! `hil campaign`: the robustness study, one draw of it, a resume, a merge of shards (the
//! study itself is `host_hil::campaign`).

use crate::parse_sensors;
use crate::run::{print_table, run_pair, Ui};
use anyhow::{bail, Context, Result};
use clap::Subcommand;
use host_hil::run::output;
use host_hil::run::session::Scenario;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub(crate) struct CampaignArgs {
    #[command(subcommand)]
    sub: Option<CampaignSub>,
    /// Spread file (TOML, or JSON when it ends in .json); default: the built-in spread,
    /// written to OUT/spread.toml.
    #[arg(long)]
    spread: Option<PathBuf>,
    /// Number of draws.
    #[arg(long, default_value_t = host_hil::campaign::DEFAULT_DRAWS)]
    draws: u64,
    /// Seed; each draw's random numbers follow from (seed, draw index).
    #[arg(long, default_value_t = host_hil::campaign::DEFAULT_SEED)]
    seed: u64,
    /// Worker threads (default: the number of cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Output directory.
    #[arg(long, default_value = "results/campaign")]
    out: PathBuf,
    /// Run only shard K of N (draws with index mod N = K − 1), e.g. 2/8; combine the shard
    /// folders with `hil campaign merge`.
    #[arg(long)]
    shard: Option<String>,
    /// Write draw I as an ordinary `hil run` folder (OUT/compensation_{on,off}) to debug it.
    #[arg(long)]
    draw: Option<u64>,
    /// Base scenario (a config.json as `hil run --config` takes): the controller's
    /// configuration, duration, settle time and the nominal true plant the spread varies.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Length of each run in seconds (default: the base scenario's).
    #[arg(long, allow_hyphen_values = true)]
    duration: Option<f64>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Finish the campaign in DIR that a signal (or a kill) stopped: run only its missing runs,
    /// with the settings of DIR/campaign.json; the result is byte-identical to an
    /// uninterrupted campaign. Takes --jobs and --quiet only.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["spread", "draws", "seed", "config", "duration", "shard", "draw", "out", "sensors"])]
    resume: Option<PathBuf>,
    /// Sensor model of every draw: a preset (ideal, typical, harsh) or a JSON file (default:
    /// the base scenario's, ideal); each draw gets its own noise seed.
    #[arg(long, value_parser = parse_sensors)]
    sensors: Option<host_hil::sim::sensors::SensorConfig>,
}

#[derive(Subcommand)]
enum CampaignSub {
    /// Combine shard folders into one campaign (byte-identical to an unsharded run).
    Merge {
        /// The shard folders.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
    },
}

pub(crate) fn cmd(a: CampaignArgs) -> Result<()> {
    use host_hil::campaign::{self, Campaign};
    if let Some(CampaignSub::Merge { dirs, out }) = &a.sub {
        let dirs: Vec<&Path> = dirs.iter().map(PathBuf::as_path).collect();
        let (c, recs) = campaign::merge(&dirs, out)?;
        print_campaign(&c, &recs);
        println!(
            "\nmerged {} shard folders into {}",
            dirs.len(),
            out.display()
        );
        return Ok(());
    }
    if a.draws == 0 {
        bail!("--draws must be at least 1");
    }
    let jobs = match a.jobs {
        Some(0) => bail!("--jobs must be at least 1"),
        Some(j) => j,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    if let Some(dir) = &a.resume {
        if !dir.join("campaign.json").is_file() {
            bail!(
                "--resume {}: no campaign.json there, so no campaign to resume",
                dir.display()
            );
        }
        host_hil::run::interrupt::install().context("installing the SIGINT/SIGTERM handlers")?;
        let _lock = output::lock_dir(dir)?;
        let (c, shard) = campaign::resume::read_meta(dir)?;
        let indices = match shard {
            Some((k, n)) => campaign::shard_indices(c.draws, k, n),
            None => (0..c.draws).collect(),
        };
        c.check(&indices)?;
        let done = campaign::resume::read_finished(dir, &c, shard)?;
        eprintln!(
            "hil campaign: resuming {}: {} of {} runs finished before",
            dir.display(),
            done.len(),
            2 * indices.len()
        );
        return run_campaign_into(dir, &c, shard, done, true, jobs, a.quiet);
    }
    let mut base = match &a.config {
        Some(p) => output::read_scenario(p)?,
        None => Scenario::default(),
    };
    if let Some(d) = a.duration {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration must be a positive number of seconds, got {d}");
        }
        base.duration_s = d;
    }
    if let Some(s) = a.sensors {
        base.plant.sensors = s;
    }
    host_hil::run::validate::check_scenario(&base)
        .map_err(|e| anyhow::anyhow!("invalid base scenario: {e}"))?;
    let spread = match &a.spread {
        Some(p) => campaign::spread::Spread::read(p)?,
        None => campaign::spread::Spread::default(),
    };
    let c = Campaign {
        base,
        spread,
        draws: a.draws,
        seed: a.seed,
    };
    if let Some(i) = a.draw {
        if i >= c.draws {
            bail!("--draw {i}: the campaign has draws 0..{}", c.draws - 1);
        }
        if a.shard.is_some() {
            bail!("--draw and --shard do not go together");
        }
        c.check(&[i])?;
        host_hil::run::interrupt::install().context("installing the SIGINT/SIGTERM handlers")?;
        output::prepare_dir(&a.out)?;
        let (scn, factors) = c.scenario(i, true);
        let (r_on, r_off) = run_pair(
            &scn,
            &a.out,
            &Ui::plain(a.quiet),
            &campaign::campaign_transport(),
            true,
        )?;
        let f: serde_json::Map<String, serde_json::Value> = campaign::spread::FACTORS
            .iter()
            .zip(&factors)
            .map(|(f, &x)| (f.name.to_string(), serde_json::json!(x)))
            .collect();
        let info = serde_json::json!({"draw": i, "seed": c.seed, "draws": c.draws, "factors": f});
        output::write_atomic(
            &a.out.join("draw.json"),
            (serde_json::to_string_pretty(&info)? + "\n").as_bytes(),
        )?;
        print_table(&[("on", &r_on), ("off", &r_off)], scn.controller.u_max_nm);
        for (name, r) in [("on", &r_on), ("off", &r_off)] {
            let fails = host_hil::run::acceptance::failures(&r.metrics);
            if fails.is_empty() {
                println!("compensation {name}: passes every threshold");
            } else {
                println!("compensation {name}: fails {}", fails.join("; "));
            }
        }
        println!("\nwrote draw {i} to {}", a.out.display());
        return Ok(());
    }
    let shard = a.shard.as_deref().map(campaign::parse_shard).transpose()?;
    let indices: Vec<u64> = match shard {
        Some((k, n)) => campaign::shard_indices(c.draws, k, n),
        None => (0..c.draws).collect(),
    };
    c.check(&indices)?;
    host_hil::run::interrupt::install().context("installing the SIGINT/SIGTERM handlers")?;
    output::prepare_dir(&a.out)?;
    let _lock = output::lock_dir(&a.out)?;
    campaign::resume::ensure_no_unfinished(&a.out)?;
    run_campaign_into(&a.out, &c, shard, Vec::new(), false, jobs, a.quiet)
}

/// Run the runs of `c` (shard `shard`) missing from `done` into `dir` (whose lock the caller
/// holds) with a progress bar, and print the result; stopped by a signal, the error says
/// what was kept.
fn run_campaign_into(
    dir: &Path,
    c: &host_hil::campaign::Campaign,
    shard: Option<(u64, u64)>,
    done: Vec<host_hil::campaign::Record>,
    resumed: bool,
    jobs: usize,
    quiet: bool,
) -> Result<()> {
    use host_hil::campaign;
    let runs = 2 * match shard {
        Some((k, n)) => campaign::shard_indices(c.draws, k, n).len(),
        None => c.draws as usize,
    } as u64;
    let pb = if quiet {
        ProgressBar::hidden()
    } else {
        let pb = ProgressBar::new(runs);
        pb.set_style(
            ProgressStyle::with_template(
                "{prefix:>10} [{bar:40}] {pos}/{len} runs ({elapsed}, eta {eta})",
            )
            .expect("template")
            .progress_chars("=> "),
        );
        pb.set_prefix("campaign");
        pb
    };
    pb.set_position(done.len() as u64);
    pb.reset_eta();
    let out = campaign::resume::run_into(dir, c, shard, done, resumed, jobs, &|| pb.inc(1))?;
    if let Some(signal) = out.interrupted {
        // The bar stays at the runs that finished.
        pb.abandon();
        return Err(host_hil::run::interrupt::Interrupted {
            signal,
            what: format!(
                "{} of {} runs finished and are kept in {} (campaign.csv{}; run.json says \
                 interrupted); `hil campaign --resume {}` runs the missing ones",
                out.recs.len(),
                out.runs_total,
                dir.display(),
                if shard.is_none() {
                    ", summary.json marked partial"
                } else {
                    ""
                },
                dir.display()
            ),
        }
        .into());
    }
    pb.finish();
    if shard.is_none() {
        print_campaign(c, &out.recs);
    }
    if out.ran == 0 {
        println!(
            "\nno run was missing: the campaign in {} was complete; its results are rewritten",
            dir.display()
        );
        return Ok(());
    }
    println!(
        "\n{} runs ({:.0} s simulated) in {:.1} s wall on {jobs} threads ({:.0}× real time per thread); wrote {}",
        out.ran,
        out.sim_time_s,
        out.wall_time_s,
        out.sim_time_s / out.wall_time_s / jobs as f64,
        dir.display()
    );
    Ok(())
}

fn print_campaign(c: &host_hil::campaign::Campaign, recs: &[host_hil::campaign::Record]) {
    let s = host_hil::campaign::summary(c, recs);
    print!("\n{}", host_hil::run::report::campaign_table(&s));
}
