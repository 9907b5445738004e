//! Speed of one controller step (f32), one plant step (f64, 1 ms of RK4 sub-steps) and the
//! whole 20 s scenario. README reports the medians; targets: controller step ≤ 2 µs on this
//! machine, the 20 s scenario ≥ 100× faster than real time.

use criterion::{criterion_group, criterion_main, Criterion};
use ctrl_core::Controller;
use host_hil::run::session::{measurement, run, Direct, Scenario};
use host_hil::sim::plant::Plant;
use std::hint::black_box;

fn benches(c: &mut Criterion) {
    let scn = Scenario::default();
    // A realistic state: 3 s into the compensated run.
    let mut plant = Plant::new(scn.plant).unwrap();
    let mut ctrl = Controller::new(scn.controller);
    for _ in 0..3000 {
        let m = measurement(&plant.outputs().unwrap());
        let u = ctrl.step(&m).u_nm.map(f64::from);
        plant.step(&u).unwrap();
    }
    let m = measurement(&plant.outputs().unwrap());
    c.bench_function("controller_step_f32", |b| {
        b.iter_batched_ref(
            || ctrl.clone(),
            |c| black_box(c.step(black_box(&m))),
            criterion::BatchSize::SmallInput,
        )
    });
    let u = ctrl.clone().step(&m).u_nm.map(f64::from);
    c.bench_function("plant_step_1ms", |b| {
        b.iter_batched_ref(
            || plant.clone(),
            |p| p.step(black_box(&u)).unwrap(),
            criterion::BatchSize::SmallInput,
        )
    });
    let mut g = c.benchmark_group("scenario");
    g.sample_size(10);
    g.bench_function("scenario_20s_direct", |b| {
        b.iter(|| {
            let mut ep = Direct::new(scn.controller, true);
            black_box(run(&scn, &mut ep, |_, _| {}).unwrap().metrics.pos_err_max_m)
        })
    });
    g.finish();
}

criterion_group!(loop_benches, benches);
criterion_main!(loop_benches);
