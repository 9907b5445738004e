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

use crate::port::Timebase;

/// Calls per timed loop.
const CALLS: u32 = 2000;
/// Angles in the accuracy sweep over [-2π, 2π] (the range q1 + q2 can take).
const SWEEP: u32 = 8192;
/// Grid per joint for the 2-link position sweep over [-π, π]².
const GRID: u32 = 64;
/// Paper link length l = 1.0 m (`docs/derivation.md` §5).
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
fn fm_sin(x: f32) -> f32 {
    ctrl_core::fmath::sin(x)
}
fn fm_cos(x: f32) -> f32 {
    ctrl_core::fmath::cos(x)
}
fn fm_sincos(x: f32) -> f32 {
    let (s, c) = ctrl_core::fmath::sincos(x);
    s + c
}
fn fm_tan(x: f32) -> f32 {
    ctrl_core::fmath::tan(x * 0.25)
}
fn fm_exp(x: f32) -> f32 {
    ctrl_core::fmath::exp(x * 5.0)
}
fn fm_ln(x: f32) -> f32 {
    ctrl_core::fmath::ln(x + 3.5)
}
fn fm_atan2(x: f32) -> f32 {
    ctrl_core::fmath::atan2(x, 0.7)
}
fn fm_acos(x: f32) -> f32 {
    ctrl_core::fmath::acos(x * 0.3)
}
fn lm_sqrt(x: f32) -> f32 {
    libm::sqrtf(x + 3.5)
}
fn ident_mul(x: f32) -> f32 {
    x * 0.25
}

/// Instructions per call of an arbitrary closure (2000 calls, minus an empty loop).
fn cost_closure<T: Timebase>(t: &mut T, mut f: impl FnMut(u32)) -> u32 {
    let t0 = t.ticks();
    for i in 0..CALLS {
        f(black_box(i));
    }
    let t1 = t.ticks();
    let t2 = t.ticks();
    for i in 0..CALLS {
        black_box(i);
    }
    let t3 = t.ticks();
    let d = t1.wrapping_sub(t0).saturating_sub(t3.wrapping_sub(t2));
    ((u64::from(d) * u64::from(t.units_per_tick()) * 100) / u64::from(CALLS)) as u32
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
    ((u64::from(ticks) * u64::from(t.units_per_tick()) * 100) / u64::from(CALLS)) as u32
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

fn cost_closure_trig<T: Timebase>(t: &mut T, f: Trig) -> u32 {
    cost_x100(t, f)
}

/// Runs every measurement and prints one `bench:` line each over semihosting.
pub fn run<T: Timebase>(t: &mut T) {
    info!(
        "bench: unit={} per_tick={} calls={}",
        T::UNIT,
        t.units_per_tick(),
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
    info!(
        "bench: fk_2link_max_pos_err_m fmath={:e}",
        fk_err(fm_sin, fm_cos)
    );
    let more: [(&str, Trig); 13] = [
        ("fmath_sin", fm_sin),
        ("fmath_cos", fm_cos),
        ("fmath_sincos", fm_sincos),
        ("fmath_tan", fm_tan),
        ("fmath_exp", fm_exp),
        ("fmath_ln", fm_ln),
        ("fmath_atan2", fm_atan2),
        ("fmath_acos", fm_acos),
        ("libm_sqrtf", lm_sqrt),
        ("ident_mul", ident_mul),
        ("libm_expf", |x| libm::expf(x * 5.0)),
        ("fmath_sin_large", |x| ctrl_core::fmath::sin(x + 1000.0)),
        ("ident_add", |x| x + 1000.0),
    ];
    for (name, f) in more {
        let c = cost_closure_trig(t, f);
        info!("bench: {} insn_per_call={}.{:02}", name, c / 100, c % 100);
    }
    {
        use can_protocol::*;
        let js = JointState {
            arm: Arm::Arm1,
            q_rad: [0.3, 1.2],
            qd_rad_s: [0.1, -0.2],
            qm_rad: [0.31, 1.21],
            qmd_rad_s: [0.1, -0.2],
        };
        let fo = Forces {
            fe_n: [10.0, -3.0, -9.5, 2.0],
            lambda_n: 9.8,
        };
        let set = encode_sensor_set(77, 77_000, &[js, js], &fo);
        let names = [
            "decode_cyclestart",
            "decode_jointstate",
            "decode_jointstate2",
            "decode_forces",
        ];
        for (e, name) in set.iter().zip(names) {
            let fr = e.frame;
            let c = cost_closure(t, |_| {
                black_box(Message::decode(black_box(&fr)).ok());
            });
            info!("bench: {} insn_per_call={}.{:02}", name, c / 100, c % 100);
        }
        let c = cost_closure(t, |i| {
            black_box(
                Message::TorqueCmd(TorqueCmd {
                    cycle: i,
                    u_nm: black_box([1.5, -2.25, 49.9, -0.001]),
                })
                .encode(3),
            );
        });
        info!(
            "bench: encode_torquecmd insn_per_call={}.{:02}",
            c / 100,
            c % 100
        );
        let c = cost_closure(t, |_| {
            black_box(
                Message::Telemetry(Telemetry {
                    e_m: black_box(1e-4),
                    ed_m_s: 0.01,
                    e_lambda_n: 0.2,
                    e_fi_n: [0.1, -0.1, 0.3, -0.3],
                })
                .encode(3),
            );
        });
        info!(
            "bench: encode_telemetry insn_per_call={}.{:02}",
            c / 100,
            c % 100
        );
        let sset = ctrl_node::SensorSet {
            start: CycleStart {
                cycle: 7,
                sim_time_us: 7000,
            },
            joints: [js, js],
            forces: fo,
        };
        let c = cost_closure(t, |_| {
            black_box(black_box(&sset).measurement());
        });
        info!(
            "bench: sensorset_measurement insn_per_call={}.{:02}",
            c / 100,
            c % 100
        );
    }

    let mut ctrl = Controller::new(ControllerConfig::default());
    let mut m = Measurement {
        lambda_n: 10.0,
        ..Measurement::default()
    };
    let mut sum = 0u64;
    let mut max = 0u32;
    for k in 0..STEPS {
        m.t_us = u64::from(k) * 1_000;
        m.q_rad = [0.3, 1.2, 2.8, -1.2];
        let t0 = t.ticks();
        let out = ctrl.step(black_box(&m));
        let d = t.ticks().wrapping_sub(t0) * t.units_per_tick();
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
