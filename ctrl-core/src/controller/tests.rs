//! The controller's unit tests: each step against hand-computed values, the prepared work
//! against the unprepared step.

use super::*;

#[test]
fn config_check_names_the_bad_field() {
    assert_eq!(ControllerConfig::default().check(), Ok(()));
    let d = ControllerConfig::default();
    let c = ControllerConfig {
        u_max_nm: -1.0,
        ..d
    };
    assert_eq!(c.check(), Err("u_max_nm must be > 0"));
    let mut c = d;
    c.gains.a_max[2] = -0.5;
    assert_eq!(c.check(), Err("gains.a_max must be >= 0"));
    let c = ControllerConfig {
        dt_s: f32::NAN,
        ..d
    };
    assert_eq!(c.check(), Err("dt_s must be > 0"));
}

/// Default gains with ω_f = 150 rad/s, A = 5 000 N·m/s², dt = 1 ms: the numbers the
/// hand computations below use.
fn ctl() -> Controller {
    // The blocks by themselves: measured velocities and no jerk bound (the observers and
    // the jerk bound have tests of their own).
    let mut cfg = ControllerConfig::default();
    cfg.estimator.observe = false;
    cfg.gains.cmd_jerk_max_nm_s3 = 0.0;
    let c = Controller::new(cfg);
    let g = &c.cfg.gains;
    assert_eq!(
        (g.cmd_filter_rad_s, g.cmd_accel_max_nm_s2, c.cfg.dt_s),
        (150.0, 5000.0, 1e-3)
    );
    c
}

fn near(a: f32, b: f64, tol: f64) -> bool {
    (f64::from(a) - b).abs() <= tol * b.abs().max(1.0)
}

#[test]
fn command_filter_is_linear_for_small_moves() {
    // |d| = 0.01 N·m < 4A/ω² = 0.889 N·m: velocity target ω/2·d, gain 2ω, so
    // τ̈_c = 2ω(ω/2·d − v) = ω²·d − 2ω·v = 22 500·0.01 − 300·0.2 = 165 N·m/s².
    let mut c = ctl();
    c.tau_c_nm[1] = 3.0;
    c.tau_c_dot_nm_s[1] = 0.2;
    let a = c.command_filter_accel(1, 3.01, 1.0, -1.0);
    assert!(near(a, 165.0, 1e-5), "{a}");
    // Semi-implicit Euler: τ̇ = 0.2 + 165e-3 = 0.365, τ_c = 3 + 0.365e-3.
    let (tc, tcd) = c.command_filter_next(1, a);
    assert!(
        near(tcd, 0.365, 1e-5) && near(tc, 3.000365, 1e-7),
        "{tc} {tcd}"
    );
    // Nothing is stored until the caller commits.
    assert_eq!((c.tau_c_nm[1], c.tau_c_dot_nm_s[1]), (3.0, 0.2));
}

#[test]
fn command_filter_follows_the_braking_curve_for_large_moves() {
    // d = 2 N·m beyond the gap: v* = √(A·d) = 100 N·m/s. From v = 90: 2ω(v* − v) =
    // 3 000 N·m/s² (inside ±A); from rest it would be 30 000, bounded to A.
    let mut c = ctl();
    c.tau_c_dot_nm_s[0] = 90.0;
    let a = c.command_filter_accel(0, 2.0, 1.0, -1.0);
    assert!(near(a, 3000.0, 1e-4), "{a}");
    c.tau_c_dot_nm_s[0] = 0.0;
    assert_eq!(c.command_filter_accel(0, 2.0, 1.0, -1.0), 5000.0);
    assert_eq!(c.command_filter_accel(0, -2.0, 1.0, -1.0), -5000.0);
    // A headroom bound [lo, hi] with lo ≤ hi clamps further.
    assert_eq!(c.command_filter_accel(0, 2.0, -10.0, 40.0), 40.0);
}

/// What `step_into` derives before step 1.
struct Sensed {
    tau: [f32; 4],
    tau_dot: [f32; 4],
    arms: [ArmTerms<f32>; 2],
}

/// What `step_into` derives before step 1 (τ, τ̇, the terms; start and observer run).
fn sensed(c: &mut Controller, m: &Measurement) -> Sensed {
    let g = c.cfg.object.g_m_s2;
    let v = |a: &[f32; 4], k: usize| Vector2::new(a[2 * k], a[2 * k + 1]);
    let arms = [0, 1].map(|k| {
        c.cfg.arms[k]
            .terms(&v(&m.q_rad, k), &v(&m.qd_rad_s, k), g)
            .expect("regular pose")
    });
    let km = c.cfg.km_nm_rad;
    let tau = core::array::from_fn(|j| km * (m.qm_rad[j] - m.q_rad[j]));
    let tau_dot = core::array::from_fn(|j| km * (m.qmd_rad_s[j] - m.qd_rad_s[j]));
    c.arms = arms;
    if !c.started {
        let x1 = wrist(&c.cfg.arms[0], &arms[0])[0];
        c.start_motion(m.t_us, x1, &tau);
        c.start_forces(&m.fe_n, &tau);
    }
    c.observe(&tau, [None, None]);
    Sensed { tau, tau_dot, arms }
}

/// Step 1 for an object at rest on its reference: no error, ẍ1_c = 0 (so q̈ = 0 and
/// H_m = τ), w_d = 0, and the headroom bounds of `c`'s state, set in `c`.
fn still(c: &mut Controller, sn: &Sensed) -> LinkTorque {
    let bounds = core::array::from_fn(|j| c.headroom(j, sn.tau[j], sn.tau[j], sn.tau_dot[j]));
    let filter = core::array::from_fn(|j| c.command_filter_ahead(j));
    c.kin = Kinematic {
        h_m_nm: sn.tau,
        bounds,
        filter,
        ..Kinematic::ZERO
    };
    LinkTorque {
        e_lambda: 0.0,
        e_f: Vector2::zeros(),
        w_d: [Vector2::zeros(); 2],
    }
}

/// The state of a controller at rest at the default start pose, as the plant starts.
fn at_rest() -> (Controller, Measurement) {
    at_rest_with(ctl())
}

/// The default controller (observers, jerk bound) at rest.
fn at_rest_default() -> (Controller, Measurement) {
    at_rest_with(Controller::new(ControllerConfig::default()))
}

fn at_rest_with(c: Controller) -> (Controller, Measurement) {
    let cfg = c.cfg;
    let x = cfg.object.position(0.1);
    let mut m = Measurement::default();
    for k in 0..2 {
        let q = cfg.arms[k].ik(&x).expect("reachable");
        m.q_rad[2 * k] = q[0];
        m.q_rad[2 * k + 1] = q[1];
    }
    for j in 0..4 {
        m.qm_rad[j] = m.q_rad[j] + 0.05;
    }
    m.lambda_n = cfg.lambda_d_n;
    (c, m)
}

fn arm_sample(m: &Measurement, k: usize) -> ArmSample {
    let pick = |v: &[f32; 4]| [v[2 * k], v[2 * k + 1]];
    ArmSample {
        q_rad: pick(&m.q_rad),
        qd_rad_s: pick(&m.qd_rad_s),
        qm_rad: pick(&m.qm_rad),
        qmd_rad_s: pick(&m.qmd_rad_s),
    }
}

/// Every output bit of a step, NaN included.
fn bits(o: &ControlOutput) -> std::string::String {
    std::format!("{o:?}")
}

#[test]
fn prepared_work_never_changes_a_step() {
    // With the observers (the default: the prepared work depends on q and q_m only) and
    // with the measured velocities (on every word of the sample).
    prepared_work_matches_plain_steps(at_rest_default());
    let mut cfg = ControllerConfig::default();
    cfg.estimator.observe = false;
    prepared_work_matches_plain_steps(at_rest_with(Controller::new(cfg)));
}

fn prepared_work_matches_plain_steps((mut plain, m0): (Controller, Measurement)) {
    // Two controllers see the same 600 measurements (a wandering pose, motor angles and
    // forces, with a reset in the middle); the second is also handed `prepare_arm` calls:
    // none, the right sample, a sample one bit off (q, q_m or q̇_m), the right one twice, a
    // wrong one after the right one, or for the wrong arm, mostly for the step's time and
    // sometimes for the next; and now and then the states are bounded in between. Their
    // outputs must agree to the bit, and the right samples must actually be used.
    let mut hinted = plain.clone();
    let mut rng = 0x2545_f491_u32;
    let mut next = move || {
        rng ^= rng << 13;
        rng ^= rng >> 17;
        rng ^= rng << 5;
        rng
    };
    let r = |v: u32| (v % 2001) as f32 * 1e-3 - 1.0;
    let (mut used, mut used_kin) = (0, 0);
    let mut m = m0;
    for step in 0..600u32 {
        m.t_us = step as u64 * 1_000;
        for j in 0..4 {
            m.q_rad[j] += 2e-4 * r(next());
            m.qd_rad_s[j] = 0.2 * r(next());
            m.qm_rad[j] = m.q_rad[j] + 0.05 + 0.01 * r(next());
            m.qmd_rad_s[j] = m.qd_rad_s[j] + 0.5 * r(next());
            m.fe_n[j] = 5.0 * r(next());
        }
        m.lambda_n = 10.0 + r(next());
        if step == 300 {
            plain.reset();
            hinted.reset();
        }
        for k in 0..2 {
            let right = arm_sample(&m, k);
            let mut off = right;
            let flip = |x: &mut f32| *x = f32::from_bits(x.to_bits() ^ 1);
            match next() % 3 {
                0 => flip(&mut off.qm_rad[1]),
                1 => flip(&mut off.qmd_rad_s[0]),
                _ => flip(&mut off.q_rad[0]),
            }
            let t = if next() % 4 == 0 {
                m.t_us + 1_000
            } else {
                m.t_us
            };
            match next() % 6 {
                0 => {}
                1 => hinted.prepare_arm(k, &right, t),
                2 => hinted.prepare_arm(k, &off, t),
                3 => {
                    hinted.prepare_arm(k, &right, t);
                    hinted.prepare_arm(k, &right, t);
                }
                4 => {
                    hinted.prepare_arm(k, &right, t);
                    hinted.prepare_arm(k, &off, t);
                }
                _ => hinted.prepare_arm(1 - k, &right, t),
            }
        }
        if next() % 10 == 0 {
            // Bounding the states between preparing and stepping drops what was prepared
            // from them (`step` bounds after each step, so both see the same states).
            hinted.after_step();
            plain.after_step();
        }
        let both = hinted.prepared_for(0, &m) && hinted.prepared_for(1, &m);
        used += usize::from(hinted.prepared_for(0, &m)) + usize::from(hinted.prepared_for(1, &m));
        let t_bits = m.t_us;
        used_kin += usize::from(both && hinted.kin_key == Some(t_bits));
        let (a, b) = (plain.step(&m), hinted.step(&m));
        assert_eq!(bits(&a), bits(&b), "step {step}");
        assert!(
            hinted.prep.iter().all(|p| p.key.is_none()) && hinted.kin_key.is_none(),
            "a step forgets what was prepared"
        );
    }
    // Cases 1 and 3 of six per arm, done for the step's time in three of four, kept unless
    // the states were bounded in between (nine of ten): about 270 of 1 200.
    assert!(used > 200, "prepared arm work used {used} times");
    // Both arms right, at the step's time, not bounded since: ~1/9 · 3/4 · 9/10 of 600.
    assert!(
        used_kin > 20,
        "prepared force-free part used {used_kin} times"
    );
}

#[test]
fn motor_torque_at_rest_on_its_command_is_the_transmission_torque() {
    // τ_c = τ_d = τ, τ̇ = τ̇_c = 0, q̈ commanded 0 (q̇ = 0, ẍ1_c = 0): every error term is
    // zero and u = J_m·q̈ + τ = τ = K_m·(q_m − q) = 100·0.05 = 5 N·m per joint.
    let (mut c, m) = at_rest();
    let sn = sensed(&mut c, &m);
    c.tau_c_nm = sn.tau;
    c.tau_c_dot_nm_s = [0.0; 4];
    still(&mut c, &sn);
    let (u, limited) = c.motor_torque(&sn.tau, &sn.tau_dot, &sn.tau);
    for j in 0..4 {
        assert!(near(u[j], 5.0, 1e-5), "joint {j}: {}", u[j]);
    }
    assert!(!limited && !c.crossing);

    // A small step of τ_d on joint 2 (δ = 0.01 N·m): τ̈_c = ω²δ = 225, and with
    // e_τ = −a·dt², ė_τ = −a·dt, s_τ = ė_τ + Λ_τ·e_τ:
    // u = J̄_m(a − Λ_τ·ė_τ) + τ − K_τ·s_τ − P_τ·sat(s_τ/φ_τ).
    c.tau_c_nm = sn.tau;
    still(&mut c, &sn);
    let mut tau_d = sn.tau;
    tau_d[2] += 0.01;
    let (u, _) = c.motor_torque(&sn.tau, &sn.tau_dot, &tau_d);
    // The nominal J_m is 5.5 kg·m² (the true plant's 5 plus 10 %), K_m 100 N·m/rad.
    assert_eq!((c.cfg.jm_kg_m2, c.cfg.km_nm_rad), (5.5, 100.0));
    let (a, dt, lam, jm_bar) = (225.0f64, 1e-3, 50.0, 5.5 / 100.0);
    let (e, ed) = (-a * dt * dt, -a * dt);
    let s_tau = ed + lam * e;
    let want = jm_bar * (a - lam * ed) + 5.0 - 10.0 * s_tau - 0.5 * (s_tau / 20.0);
    // f32: τ_c = 5.000225 is stored to 0.24 µN·m, which K_τ·Λ_τ = 500 turns into ~1e-4 N·m.
    assert!(near(u[2], want, 5e-5), "{} vs {want}", u[2]);
    assert!(near(u[0], 5.0, 1e-5));
}

#[test]
fn headroom_bounds_the_filter_so_u_stays_within_its_fraction_of_the_limit() {
    // A 100 N·m step of τ_d from rest: the braking curve asks for A = 5 000 N·m/s², which
    // alone would give u ≈ J̄_m·A·(1 + Λ_τ·dt) + … ≈ 290 N·m; the headroom keeps u within
    // 0.85·200 N·m plus the P_τ term's swing 2·P_τ, which the affine bound leaves out.
    let (mut c, m) = at_rest();
    let sn = sensed(&mut c, &m);
    c.tau_c_nm = sn.tau;
    still(&mut c, &sn);
    let mut tau_d = sn.tau;
    tau_d[1] += 100.0;
    let (u, limited) = c.motor_torque(&sn.tau, &sn.tau_dot, &tau_d);
    assert!(!limited, "the clamp at u_max must not be needed");
    assert_eq!(c.cfg.gains.u_headroom_frac, 0.85);
    assert!(u[1] <= 170.0 + 2.0 * 0.5 && u[1] > 160.0, "u = {}", u[1]);
    assert!(c.tau_c_dot_nm_s[1] > 0.0 && c.tau_c_dot_nm_s[1] < 5.0);
    assert!(c.crossing, "a 100 N·m gap is a crossing in progress");
    // Without the headroom the same step saturates.
    let (mut c2, _) = at_rest();
    c2.cfg.gains.u_headroom_frac = 0.0;
    c2.k = Derived::new(&c2.cfg);
    let sn2 = sensed(&mut c2, &m);
    c2.tau_c_nm = sn2.tau;
    let (u2, limited2) = {
        still(&mut c2, &sn2);
        c2.motor_torque(&sn2.tau, &sn2.tau_dot, &tau_d)
    };
    assert!(limited2 && u2[1] == 200.0, "u = {}", u2[1]);
}

#[test]
fn adaptation_acts_outside_its_dead_zone_and_stops_at_the_projection() {
    // First step from rest with the wrist moving at ẋ1 = 0.1 m/s: the blended reference
    // starts at rest on the measured x1, so e = 0, s = ė = 0.1 m/s, beyond the 5 mm/s dead
    // zone: â0 = κ·1·(|s| − dz)·dt = 100·0.095·1e-3 = 9.5e-3.
    let (mut c, mut m) = at_rest();
    let sn = sensed(&mut c, &m);
    let qd = sn.arms[0].j_inv * c.k.con.h * 0.1;
    let qd1 = sn.arms[1].j_inv * c.k.con.h * 0.1;
    m.qd_rad_s = [qd[0], qd[1], qd1[0], qd1[1]];
    m.qmd_rad_s = m.qd_rad_s;
    // The adaptation waits for the end of the smooth start: none here, and a reference
    // standing at the measured x1 = 0.1 m (so e = 0 as in the smooth start).
    let mut cfg = c.cfg;
    cfg.t_blend_s = 0.0;
    cfg.trajectory = Sinusoid {
        amp_m: 0.0,
        omega_rad_s: 1.0,
        offset_m: 0.1,
    };
    let mut c = Controller::new(cfg);
    let out = c.step(&m);
    assert!(near(out.gains[0], 9.5e-3, 1e-3), "{:?}", out.gains);
    // The regressor's second entry is ‖x‖ of the wrist, the third ‖ẋ‖² = 0.1²·(1 + tan²α).
    let x = c.k.con.h * 0.1;
    let want2 = 100.0 * f64::from(x.norm_squared()) * 0.095 * 1e-3;
    assert!(
        near(out.gains[2], want2, 1e-3),
        "{:?} vs {want2}",
        out.gains
    );
    // Inside the dead zone nothing moves.
    let mut c = Controller::new(c.cfg);
    let mut slow = m;
    for j in 0..4 {
        slow.qd_rad_s[j] = m.qd_rad_s[j] * 0.04; // ẋ1 = 4 mm/s
    }
    slow.qmd_rad_s = slow.qd_rad_s;
    assert_eq!(c.step(&slow).gains, [0.0; 3]);
    // Projection: a huge κ stops each gain at its bound a_max.
    let mut cfg = c.cfg;
    cfg.gains.kappa = 1e9;
    let mut c = Controller::new(cfg);
    assert_eq!(c.step(&m).gains, cfg.gains.a_max);
}

#[test]
fn reversal_rule_turns_on_the_filtered_command_rate() {
    // The rate filter's gain is dt/(τ_f + dt) = 1/11. A w_d falling by 10 mN·m per step
    // (−10 N·m/s) gives a filtered rate of −0.909 N·m/s after one step, past the 0.5
    // threshold: the direction turns. Falling by 5 mN·m (−0.4545) it does not.
    for (drop, turns) in [(0.01f32, true), (0.005, false)] {
        let mut c = ctl();
        c.w_hat_nm[0] = 1.0;
        c.tau_dir[0] = 1.0;
        let w_d0 = 1.0;
        c.invert_by_command_rate(0, 0.3, w_d0);
        assert_eq!(
            c.w_d_rate_nm_s[0], 0.0,
            "the first sample only primes the filter"
        );
        c.invert_by_command_rate(0, 0.3, w_d0 - drop);
        let want = -f64::from(drop) / 1e-3 / 11.0;
        assert!(
            near(c.w_d_rate_nm_s[0], want, 1e-4),
            "{}",
            c.w_d_rate_nm_s[0]
        );
        assert_eq!(c.tau_dir[0] < 0.0, turns, "drop {drop}");
    }
}

#[test]
fn reversal_rule_holds_the_last_inverse_while_w_d_lies_behind() {
    // Direction up, w_d below ŵ without a reversal of the command's rate: the last
    // τ_inv is held; once w_d is ahead of ŵ the exact inverse along the direction is used.
    let mut c = ctl();
    c.w_hat_nm[3] = 2.0;
    c.tau_dir[3] = 1.0;
    c.tau_inv_nm[3] = 0.7;
    assert_eq!(c.invert_by_command_rate(3, 0.6, 1.99), 0.7);
    let h = c.cfg.hysteresis;
    let want = h.inverse_along(2.0, 0.6, 2.05, 1.0).unwrap();
    assert_eq!(c.invert_by_command_rate(3, 0.6, 2.05), want);
    assert!(want > 0.6, "moving up along the branch");
    // And the inverse reaches its target: advancing the model to it gives w_d back.
    assert!((h.advance(2.0, 0.6, want) - 2.05).abs() < 1e-5);
}

#[test]
fn clamp_matches_f32_clamp() {
    for &x in &[
        -3.0f32,
        -1.0,
        -0.25,
        0.0,
        0.5,
        1.0,
        7.0,
        f32::INFINITY,
        f32::NEG_INFINITY,
    ] {
        assert_eq!(clamp(x, -1.0, 1.0), x.clamp(-1.0, 1.0));
        assert_eq!(clamp(x, 0.0, 2.0), x.clamp(0.0, 2.0));
    }
    assert!(clamp(f32::NAN, -1.0, 1.0).is_nan());
}
