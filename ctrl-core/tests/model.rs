//! Model checks: kinematics against finite differences, D symmetric positive definite,
//! Ḋ − 2C skew-symmetric, and the reduced closed-chain solve against a direct 6×6 solve.

use ctrl_core::model::{chain_forward, chain_inverse, internal_force, ArmParams, ObjectParams};
use nalgebra::{Matrix2, Matrix6, Vector2, Vector6};

const ARM: ArmParams<f64> = ArmParams {
    l1_m: 1.0,
    l2_m: 1.0,
    m1_kg: 1.0,
    m2_kg: 1.0,
    base_m: [-1.0, 0.3],
    elbow_sign: -1.0,
};
const ARM2: ArmParams<f64> = ArmParams {
    l1_m: 1.0,
    l2_m: 1.0,
    m1_kg: 1.0,
    m2_kg: 1.0,
    base_m: [1.0, 0.3],
    elbow_sign: 1.0,
};
const OBJ: ObjectParams<f64> = ObjectParams {
    m0_kg: 2.0,
    g_m_s2: 9.8,
    alpha_rad: core::f64::consts::FRAC_PI_6,
    r_m: 0.2,
    l_m: 1.0,
};

fn samples() -> Vec<(Vector2<f64>, Vector2<f64>)> {
    vec![
        (Vector2::new(0.3, -1.2), Vector2::new(0.4, -0.7)),
        (Vector2::new(-0.8, 1.9), Vector2::new(-1.1, 0.3)),
        (Vector2::new(1.4, 0.5), Vector2::new(0.2, 2.0)),
    ]
}

#[test]
fn jacobian_and_its_derivative_match_finite_differences() {
    let h = 1e-6;
    for (q, qd) in samples() {
        let j = ARM.jacobian(&q);
        for c in 0..2 {
            let mut dq = Vector2::zeros();
            dq[c] = h;
            let fd = (ARM.fk(&(q + dq)) - ARM.fk(&(q - dq))) / (2.0 * h);
            assert!((fd - j.column(c)).norm() < 1e-8, "J column {c}");
        }
        let jd_fd = (ARM.jacobian(&(q + qd * h)) - ARM.jacobian(&(q - qd * h))) / (2.0 * h);
        assert!((jd_fd - ARM.jacobian_dot(&q, &qd)).norm() < 1e-7);
        // Gravity is the gradient of the potential energy.
        for c in 0..2 {
            let mut dq = Vector2::zeros();
            dq[c] = h;
            let fd = (ARM.potential_energy_j(&(q + dq), 9.8)
                - ARM.potential_energy_j(&(q - dq), 9.8))
                / (2.0 * h);
            assert!((fd - ARM.gravity(&q, 9.8)[c]).abs() < 1e-6);
        }
    }
}

#[test]
fn inverse_kinematics_inverts_forward_kinematics_on_its_branch() {
    for x1 in [-0.2, -0.1, 0.0, 0.1, 0.2] {
        let p = OBJ.position(x1);
        for arm in [ARM, ARM2] {
            let q = arm.ik(&p).expect("reachable");
            assert!((arm.fk(&q) - p).norm() < 1e-12);
            assert_eq!(q[1].signum(), arm.elbow_sign);
            // Far from singular over the working range: |sin q2| > 0.8 (0.84 at worst, arm 2 at x1 = 0.2 m).
            assert!(q[1].sin().abs() > 0.8);
        }
    }
    assert!(ARM.ik(&Vector2::new(5.0, 0.0)).is_none());
}

#[test]
fn inertia_is_symmetric_positive_definite_and_d_dot_minus_2c_is_skew() {
    let h = 1e-6;
    for (q, qd) in samples() {
        let d = ARM.inertia(&q);
        assert_eq!(d, d.transpose());
        let eig = d.symmetric_eigenvalues();
        assert!(eig.iter().all(|&l| l > 0.0), "eigenvalues {eig}");
        let d_dot = (ARM.inertia(&(q + qd * h)) - ARM.inertia(&(q - qd * h))) / (2.0 * h);
        let n: Matrix2<f64> = d_dot - ARM.coriolis(&q, &qd) * 2.0;
        assert!((n + n.transpose()).norm() < 1e-8, "not skew: {n}");
    }
}

#[test]
fn reduced_chain_solution_equals_direct_six_by_six_solve() {
    let x1 = 0.07;
    let x1d = -0.05;
    let x = OBJ.position(x1);
    let xd = OBJ.h() * x1d;
    let arms = [ARM, ARM2];
    let mut terms = Vec::new();
    for arm in arms {
        let q = arm.ik(&x).unwrap();
        let qd = arm.jacobian(&q).try_inverse().unwrap() * xd;
        terms.push(arm.terms(&q, &qd, 9.8).unwrap());
    }
    let terms = [terms[0], terms[1]];
    let w = [Vector2::new(12.0, -3.0), Vector2::new(-7.5, 4.2)];
    let f = [Vector2::new(0.3, -0.1), Vector2::new(0.0, 0.2)];
    let red = chain_forward(&OBJ, &terms, &w, &f);
    // Unknowns z = [ẍ1, λ, F_e1, F_e2]; rows: arm 1 (2), arm 2 (2), object (2).
    let h = OBJ.h();
    let n = OBJ.normal();
    let mut a = Matrix6::zeros();
    let mut b = Vector6::zeros();
    for k in 0..2 {
        let t = &terms[k];
        let col = t.d * t.j_inv * h;
        let rhs = w[k] - f[k] - t.c_qd - t.g + t.d * t.j_inv * t.jd_qd;
        for r in 0..2 {
            a[(2 * k + r, 0)] = col[r];
            for c in 0..2 {
                a[(2 * k + r, 2 + 2 * k + c)] = t.j[(c, r)];
            }
            b[2 * k + r] = rhs[r];
        }
    }
    for r in 0..2 {
        a[(4 + r, 0)] = OBJ.m0_kg * h[r];
        a[(4 + r, 1)] = -n[r];
        a[(4 + r, 2 + r)] = -1.0;
        a[(4 + r, 4 + r)] = -1.0;
        b[4 + r] = -OBJ.g_o()[r];
    }
    let z = a.lu().solve(&b).expect("regular");
    assert!((z[0] - red.x1dd_m_s2).abs() < 1e-10);
    assert!((z[1] - red.lambda_n).abs() < 1e-9);
    let fe_direct = [Vector2::new(z[2], z[3]), Vector2::new(z[4], z[5])];
    for (direct, reduced) in fe_direct.iter().zip(&red.fe_n) {
        assert!((direct - reduced).norm() < 1e-9);
    }
    assert!((internal_force(&fe_direct) - internal_force(&red.fe_n)).norm() < 1e-9);
}

#[test]
fn inverse_dynamics_inverts_forward_dynamics() {
    let x = OBJ.position(-0.12);
    let xd = OBJ.h() * 0.08;
    let mut terms = Vec::new();
    for arm in [ARM, ARM2] {
        let q = arm.ik(&x).unwrap();
        let qd = arm.jacobian(&q).try_inverse().unwrap() * xd;
        terms.push(arm.terms(&q, &qd, 9.8).unwrap());
    }
    let terms = [terms[0], terms[1]];
    let fi = Vector2::new(10.0, 10.0);
    let w = chain_inverse(&OBJ, &terms, 0.37, 10.0, fi);
    let fwd = chain_forward(&OBJ, &terms, &w, &[Vector2::zeros(); 2]);
    assert!((fwd.x1dd_m_s2 - 0.37).abs() < 1e-10);
    assert!((fwd.lambda_n - 10.0).abs() < 1e-9);
    assert!((internal_force(&fwd.fe_n) - fi).norm() < 1e-9);
}

#[test]
fn fused_terms_equal_the_separate_functions() {
    for (q, qd) in samples() {
        let t = ARM.terms(&q, &qd, 9.8).unwrap();
        assert!((t.j - ARM.jacobian(&q)).norm() < 1e-14);
        assert!((t.d - ARM.inertia(&q)).norm() < 1e-14);
        assert!((t.c_qd - ARM.coriolis(&q, &qd) * qd).norm() < 1e-13);
        assert!((t.g - ARM.gravity(&q, 9.8)).norm() < 1e-13);
        assert!((t.jd_qd - ARM.jacobian_dot(&q, &qd) * qd).norm() < 1e-13);
        assert!((t.j_inv - ARM.jacobian(&q).try_inverse().unwrap()).norm() < 1e-13);
        assert!((t.j_inv * t.j - Matrix2::identity()).norm() < 1e-14);
    }
    // The velocity terms at another q̇, from J alone, equal those of the full terms.
    for (q, qd) in samples() {
        let t0 = ARM.terms(&q, &Vector2::zeros(), 9.8).unwrap();
        let t = ARM.terms(&q, &qd, 9.8).unwrap();
        let (c_qd, jd_qd) = t0.velocity_terms(ARM.m2_kg, &qd);
        assert!((c_qd - t.c_qd).norm() < 1e-13, "{c_qd} vs {}", t.c_qd);
        assert!((jd_qd - t.jd_qd).norm() < 1e-13, "{jd_qd} vs {}", t.jd_qd);
    }
    // A singular Jacobian (stretched arm, q2 = 0) has no terms.
    assert!(ARM
        .terms(&Vector2::new(0.3, 0.0), &Vector2::zeros(), 9.8)
        .is_none());
}
