//! Throughput of the campaign's metrics-only path: one 20 s run through the CAN frames (inline
//! node, lockstep, no trace, no frames.log), as `hil campaign` runs every draw. The real-time
//! factor per core is 20 s divided by the median; the goal is ≥ 300×.

use criterion::{criterion_group, criterion_main, Criterion};
use host_hil::campaign::campaign_transport;
use host_hil::link::transport::{run_session, run_session_metrics};
use host_hil::run::session::Scenario;
use std::hint::black_box;

fn benches(c: &mut Criterion) {
    let scn = Scenario::default();
    let tr = campaign_transport();
    let mut g = c.benchmark_group("campaign");
    g.sample_size(20);
    g.bench_function("run_20s_frames_metrics_only", |b| {
        b.iter(|| {
            let r = run_session_metrics(black_box(&scn), &tr, |_, _| {}).unwrap();
            black_box(r.metrics.pos_err_max_m)
        })
    });
    // The same run keeping every row in memory (what `hil run` does before writing trace.csv).
    g.bench_function("run_20s_frames_with_trace", |b| {
        b.iter(|| {
            let r = run_session(black_box(&scn), &tr, None, |_, _| {}).unwrap();
            black_box(r.trace.len())
        })
    });
    g.finish();
}

criterion_group!(campaign_benches, benches);
criterion_main!(campaign_benches);
