//! `hil bench`: throughput of the campaign's metrics-only path, or what a live view costs.

use crate::OnOff;
use anyhow::{bail, Result};
use host_hil::link::transport::Transport;
use host_hil::run::session::{self, Scenario};

#[derive(clap::Args)]
pub(crate) struct BenchArgs {
    /// Number of runs.
    #[arg(long, default_value_t = 15)]
    runs: u32,
    /// Compensation of the runs.
    #[arg(long, value_enum, ignore_case = true, default_value = "on")]
    compensation: OnOff,
    /// Measure what `hil run --monitor` costs instead: each run once with and once without a
    /// live view (headless, 120×40, 10 Hz), both writing frames.log; prints the median ratio.
    #[arg(long)]
    monitor: bool,
}

/// On-CPU time of the calling thread (Linux `/proc/thread-self/schedstat`), s.
fn thread_cpu_s() -> Option<f64> {
    let t = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = t.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

pub(crate) fn cmd(a: BenchArgs) -> Result<()> {
    if a.runs == 0 {
        bail!("--runs must be at least 1");
    }
    let scn = Scenario {
        compensation: a.compensation == OnOff::On,
        ..Scenario::default()
    };
    if a.monitor {
        return bench_monitor(&scn, a.runs);
    }
    let tr = host_hil::campaign::campaign_transport();
    let (mut wall, mut cpu, mut direct_cpu) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..a.runs {
        // Reference under the same load: the same scenario with the controller called directly
        // (no frames, no node), as `benches/loop.rs` scenario_20s_direct.
        let c0 = thread_cpu_s();
        let mut ep = session::Direct::new(scn.controller, scn.compensation);
        session::run_with(&scn, &mut ep, &mut |_| Ok(()), |_, _| {})
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        if let (Some(c0), Some(c1)) = (c0, thread_cpu_s()) {
            direct_cpu.push(c1 - c0);
        }
        let (w0, c0) = (std::time::Instant::now(), thread_cpu_s());
        let r = host_hil::link::transport::run_session_metrics(&scn, &tr, |_, _| {})?;
        if !r.metrics.completed {
            bail!("bench run stopped: {:?}", r.metrics.stop_cause);
        }
        wall.push(w0.elapsed().as_secs_f64());
        if let (Some(c0), Some(c1)) = (c0, thread_cpu_s()) {
            cpu.push(c1 - c0);
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let w = median(&mut wall);
    println!(
        "{} runs of {} s (metrics only, through the frames, one thread): median wall {:.1} ms = {:.0}× real time",
        a.runs,
        scn.duration_s,
        w * 1e3,
        scn.duration_s / w
    );
    if !cpu.is_empty() {
        let c = median(&mut cpu);
        println!(
            "median on-CPU time {:.1} ms = {:.0}× real time per core (wall includes waiting for a core on a loaded host)",
            c * 1e3,
            scn.duration_s / c
        );
        let d = median(&mut direct_cpu);
        println!(
            "reference, controller called directly (no frames): median on-CPU {:.1} ms = {:.0}× real time per core",
            d * 1e3,
            scn.duration_s / d
        );
    }
    Ok(())
}

/// `hil bench --monitor`: pairs of the same lockstep session (writing frames.log), one
/// without and one with a headless live view; the median of the per-pair wall-time ratios.
fn bench_monitor(scn: &Scenario, runs: u32) -> Result<()> {
    let dir = std::env::temp_dir().join(format!("hil-bench-monitor-{}", std::process::id()));
    let once = |with_view: bool| -> Result<f64> {
        std::fs::create_dir_all(&dir)?;
        let mut tr = Transport::default();
        let view = with_view.then(|| {
            let term = ratatui::Terminal::new(ratatui::backend::TestBackend::new(120, 40))
                .expect("a test backend cannot fail");
            let (tap, h) = host_hil::tools::monitor::start(
                term,
                || Ok(None),
                host_hil::tools::monitor::DEFAULT_REDRAW_HZ,
                scn.controller.trajectory,
                false,
                || {},
            );
            tr.monitor = Some(tap);
            h
        });
        let w0 = std::time::Instant::now();
        let r = host_hil::link::transport::run_session_with(
            scn,
            &tr,
            Some(&dir),
            &mut |_| Ok(()),
            |_, _| {},
        )?;
        let w = w0.elapsed().as_secs_f64();
        drop(tr);
        if let Some(h) = view {
            let (_, m, end) = h.join().map_err(|_| anyhow::anyhow!("view panicked"))?;
            end?;
            if m.frames == 0 {
                bail!("the view saw no frames");
            }
        }
        if !r.metrics.completed {
            bail!("bench run stopped: {:?}", r.metrics.stop_cause);
        }
        Ok(w)
    };
    let (mut ratios, mut plain) = (Vec::new(), Vec::new());
    for i in 0..runs {
        // Alternate which goes first, so a drift in the host's load favours neither.
        let (w_plain, w_view) = if i % 2 == 0 {
            let p = once(false)?;
            (p, once(true)?)
        } else {
            let v = once(true)?;
            (once(false)?, v)
        };
        plain.push(w_plain);
        ratios.push(w_view / w_plain);
    }
    std::fs::remove_dir_all(&dir).ok();
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let r = median(&mut ratios);
    println!(
        "{runs} pairs of {} s lockstep sessions writing frames.log (median without a view {:.1} ms): \
         with a live view at {} Hz, median wall-time ratio {r:.3} ({:+.1} %; range {:.3}..{:.3})",
        scn.duration_s,
        median(&mut plain) * 1e3,
        host_hil::tools::monitor::DEFAULT_REDRAW_HZ,
        100.0 * (r - 1.0),
        ratios[0],
        ratios[ratios.len() - 1]
    );
    Ok(())
}
