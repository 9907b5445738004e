//! Trig and control-step benchmark, run in QEMU with `-icount shift=0 -append bench`.
//!
//! Cost: instructions per call, from TIMER0 around a loop of calls minus the same loop around an
//! identity function (40 instructions per 25 MHz tick at `shift=0`, so 2000-call loops resolve
//! 0.02 insn/call). Accuracy: against f64 `libm::sin`/`cos` over a grid of angles, and as the
//! tip-position error of a planar 2-link arm with the paper's 1 m links.

use core::f32::consts::PI;
use core::hint::black_box;

use ctrl_core::{Controller, ControllerConfig, Measurement};
use micromath::F32Ext;

use crate::app::Timebase;

/// Calls per timed loop.
const CALLS: u32 = 2000;
/// Angles in the accuracy sweep over [-2π, 2π] (the range q1 + q2 can take).
const SWEEP: u32 = 8192;
/// Grid per joint for the 2-link position sweep over [-π, π]².
const GRID: u32 = 64;
/// Paper link length l = 1.0 m (SPEC §1).
const LINK_M: f64 = 1.0;
/// Control steps timed for the step figure.
const STEPS: u32 = 1000;

type Trig = fn(f32) -> f32;
type Reference = fn(f64) -> f64;

fn mm_sin(x: f32) -> f32 {
    F32Ext::sin(x)
}
fn mm_cos(x: f32) -> f32 {
    F32Ext::cos(x)
}
fn libm_sin(x: f32) -> f32 {
    libm::sinf(x)
}
fn libm_cos(x: f32) -> f32 {
    libm::cosf(x)
}
fn ident(x: f32) -> f32 {
    x
}

fn time_loop<T: Timebase>(t: &mut T, f: Trig) -> u32 {
    let f = black_box(f);
    let mut acc = 0.0f32;
    let mut x = -3.0f32;
    let t0 = t.ticks();
    for _ in 0..CALLS {
        acc += f(black_box(x));
        x += 0.003;
    }
    let t1 = t.ticks();
    black_box(acc);
    t1.wrapping_sub(t0)
}

/// Instructions per call, times 100 (two decimals without float formatting of the mean).
fn cost_x100<T: Timebase>(t: &mut T, f: Trig) -> u32 {
    let base = time_loop(t, ident);
    let ticks = time_loop(t, f).saturating_sub(base);
    ((u64::from(ticks) * u64::from(T::UNITS_PER_TICK) * 100) / u64::from(CALLS)) as u32
}

fn max_err(f: Trig, reference: Reference) -> f64 {
    let mut worst = 0.0f64;
    for i in 0..=SWEEP {
        let x = -2.0 * PI + 4.0 * PI * (i as f32) / (SWEEP as f32);
        let e = libm::fabs(f64::from(f(x)) - reference(f64::from(x)));
        if e > worst {
            worst = e;
        }
    }
    worst
}

/// Largest tip-position error (m) of a 2-link arm whose forward kinematics uses `s`/`c`.
fn fk_err(s: Trig, c: Trig) -> f64 {
    let mut worst = 0.0f64;
    for i in 0..GRID {
        for j in 0..GRID {
            let q1 = -PI + 2.0 * PI * (i as f32) / (GRID as f32);
            let q2 = -PI + 2.0 * PI * (j as f32) / (GRID as f32);
            let l = LINK_M as f32;
            let x = l * c(q1) + l * c(q1 + q2);
            let y = l * s(q1) + l * s(q1 + q2);
            let (q1d, q12d) = (f64::from(q1), f64::from(q1 + q2));
            let xr = LINK_M * libm::cos(q1d) + LINK_M * libm::cos(q12d);
            let yr = LINK_M * libm::sin(q1d) + LINK_M * libm::sin(q12d);
            let e = libm::hypot(f64::from(x) - xr, f64::from(y) - yr);
            if e > worst {
                worst = e;
            }
        }
    }
    worst
}

/// Runs every measurement and prints one `bench:` line each over semihosting.
pub fn run<T: Timebase>(t: &mut T) {
    info!(
        "bench: unit={} per_tick={} calls={}",
        T::UNIT,
        T::UNITS_PER_TICK,
        CALLS
    );
    let cases: [(&str, Trig, Reference); 4] = [
        ("micromath_sin", mm_sin, libm::sin),
        ("micromath_cos", mm_cos, libm::cos),
        ("libm_sinf", libm_sin, libm::sin),
        ("libm_cosf", libm_cos, libm::cos),
    ];
    for (name, f, r) in cases {
        let c = cost_x100(t, f);
        let e = max_err(f, r);
        info!(
            "bench: {} insn_per_call={}.{:02} max_abs_err={:e}",
            name,
            c / 100,
            c % 100,
            e
        );
    }
    info!(
        "bench: fk_2link_max_pos_err_m micromath={:e} libm={:e}",
        fk_err(mm_sin, mm_cos),
        fk_err(libm_sin, libm_cos)
    );

    let mut ctrl = Controller::new(ControllerConfig::default());
    let mut m = Measurement {
        lambda_n: 10.0,
        ..Measurement::default()
    };
    let mut sum = 0u64;
    let mut max = 0u32;
    for k in 0..STEPS {
        m.t_s = k as f32 * 1e-3;
        m.q_rad = [0.3, 1.2, 2.8, -1.2];
        let t0 = t.ticks();
        let out = ctrl.step(black_box(&m));
        let d = t.ticks().wrapping_sub(t0) * T::UNITS_PER_TICK;
        black_box(out);
        sum += u64::from(d);
        max = max.max(d);
    }
    info!(
        "bench: ctrl_step steps={} mean={} max={} {}",
        STEPS,
        sum / u64::from(STEPS),
        max,
        T::UNIT
    );
}
