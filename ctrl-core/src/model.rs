//! Rigid-body model of the two planar 2-link arms, the object and the constraint line
//! (paper eqs. 1, 7, 57–59), generic over the scalar so the controller runs it in `f32`
//! and the plant simulator in `f64`.
//!
//! Conventions (`docs/derivation.md` §1): joint `q2` is the elbow angle relative to link 1, gravity
//! acts along −y, point masses sit at the link ends, `F_ei` is the force end-effector `i`
//! exerts on the object, and both end-effectors are at the object's centre (`J_o = [I; I]`).
//! The constraint is the straight line `x2 = Ω(x1)` of eq. (59) with unit normal `n`
//! (so `J_c = nᵀ` and λ is a force in newtons; λ > 0 means the surface pushes the object).

use crate::real::Real;
use nalgebra::{Matrix2, Vector2};

/// Geometry and masses of one planar 2-link arm.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct ArmParams<T> {
    /// Length of link 1.
    pub l1_m: T,
    /// Length of link 2.
    pub l2_m: T,
    /// Point mass at the elbow (end of link 1).
    pub m1_kg: T,
    /// Point mass at the wrist (end of link 2).
    pub m2_kg: T,
    /// Position of the shoulder joint in the world frame.
    pub base_m: [T; 2],
    /// Elbow branch used by inverse kinematics: `+1` picks `q2 > 0`, `−1` picks `q2 < 0`.
    pub elbow_sign: T,
}

/// The object, the constraint line and gravity.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct ObjectParams<T> {
    /// Object mass m0.
    pub m0_kg: T,
    /// Gravitational acceleration (acts along −y).
    pub g_m_s2: T,
    /// Incline angle α of the constraint line.
    pub alpha_rad: T,
    /// R of eq. (59).
    pub r_m: T,
    /// L of eq. (59).
    pub l_m: T,
}

/// Everything about one arm at one instant that the closed-chain equations need.
#[derive(Clone, Copy, Debug)]
pub struct ArmTerms<T: Real> {
    /// Jacobian J_e (wrist velocity = J q̇).
    pub j: Matrix2<T>,
    /// J_e⁻¹.
    pub j_inv: Matrix2<T>,
    /// Inertia matrix D(q).
    pub d: Matrix2<T>,
    /// Coriolis/centrifugal torque C(q, q̇) q̇.
    pub c_qd: Vector2<T>,
    /// Gravity torque G(q).
    pub g: Vector2<T>,
    /// J̇_e q̇.
    pub jd_qd: Vector2<T>,
}

/// sin/cos of q1, q2 and q1 + q2 at one pose: what J, J̇, D, C and G are built from.
///
/// The sum's pair comes from the angle-sum identities (six flops instead of a third `sincos`,
/// twice per control step; docs/firmware.md has the cost). As accurate as `sincos(q1 + q2)`:
/// the identities add about 2ε absolute, the rounding of q1 + q2 that they avoid is up to
/// ε·|q1 + q2|. Built once per pose, it lets the plant share one set of `sincos` between its
/// Jacobian inverse (for q̇) and the terms, which otherwise each take their own.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointTrig<T> {
    /// (sin q1, cos q1).
    pub sc1: (T, T),
    /// (sin q2, cos q2).
    pub sc2: (T, T),
    /// (sin(q1 + q2), cos(q1 + q2)).
    pub sc12: (T, T),
}

impl<T: Real> JointTrig<T> {
    /// From the two angles (two `sincos`).
    #[inline(always)]
    pub fn new(q: &Vector2<T>) -> Self {
        Self::from_pairs(q[0].sincos(), q[1].sincos())
    }

    /// From (sin q1, cos q1) and (sin q2, cos q2) computed elsewhere (MUST be `sincos` of
    /// the same angles for the terms to be those of [`ArmParams::terms`]).
    #[inline(always)]
    pub fn from_pairs(sc1: (T, T), sc2: (T, T)) -> Self {
        let ((s1, c1), (s2, c2)) = (sc1, sc2);
        Self {
            sc1,
            sc2,
            sc12: (s1 * c2 + c1 * s2, c1 * c2 - s1 * s2),
        }
    }
}

impl<T: Real> ArmParams<T> {
    fn trig(q: &Vector2<T>) -> (T, T, T, T) {
        let (s1, c1, _, _, s12, c12) = Self::trig6(q);
        (s1, c1, s12, c12)
    }

    fn trig6(q: &Vector2<T>) -> (T, T, T, T, T, T) {
        let t = JointTrig::new(q);
        (t.sc1.0, t.sc1.1, t.sc2.0, t.sc2.1, t.sc12.0, t.sc12.1)
    }

    /// Forward kinematics: wrist position in the world frame.
    pub fn fk(&self, q: &Vector2<T>) -> Vector2<T> {
        let (s1, c1, s12, c12) = Self::trig(q);
        Vector2::new(
            self.base_m[0] + self.l1_m * c1 + self.l2_m * c12,
            self.base_m[1] + self.l1_m * s1 + self.l2_m * s12,
        )
    }

    /// Elbow position in the world frame.
    pub fn elbow(&self, q: &Vector2<T>) -> Vector2<T> {
        let (s1, c1) = q[0].sincos();
        Vector2::new(
            self.base_m[0] + self.l1_m * c1,
            self.base_m[1] + self.l1_m * s1,
        )
    }

    /// Jacobian J_e(q) of eq. (57).
    pub fn jacobian(&self, q: &Vector2<T>) -> Matrix2<T> {
        self.jacobian_at(&JointTrig::new(q))
    }

    /// [`ArmParams::jacobian`] from the pose's sines and cosines.
    #[inline(always)]
    pub fn jacobian_at(&self, t: &JointTrig<T>) -> Matrix2<T> {
        let ((s1, c1), (s12, c12)) = (t.sc1, t.sc12);
        Matrix2::new(
            -self.l1_m * s1 - self.l2_m * s12,
            -self.l2_m * s12,
            self.l1_m * c1 + self.l2_m * c12,
            self.l2_m * c12,
        )
    }

    /// Time derivative of the Jacobian, J̇_e(q, q̇).
    pub fn jacobian_dot(&self, q: &Vector2<T>, qd: &Vector2<T>) -> Matrix2<T> {
        let (s1, c1, s12, c12) = Self::trig(q);
        let w12 = qd[0] + qd[1];
        Matrix2::new(
            -self.l1_m * c1 * qd[0] - self.l2_m * c12 * w12,
            -self.l2_m * c12 * w12,
            -self.l1_m * s1 * qd[0] - self.l2_m * s12 * w12,
            -self.l2_m * s12 * w12,
        )
    }

    /// Inertia matrix D(q) of eq. (57).
    pub fn inertia(&self, q: &Vector2<T>) -> Matrix2<T> {
        let c2 = q[1].cos_l();
        let (l1, l2, m1, m2) = (self.l1_m, self.l2_m, self.m1_kg, self.m2_kg);
        let two = T::one() + T::one();
        let d11 = (m1 + m2) * l1 * l1 + m2 * l2 * l2 + two * m2 * l1 * l2 * c2;
        let d12 = m2 * l2 * l2 + m2 * l1 * l2 * c2;
        let d22 = m2 * l2 * l2;
        Matrix2::new(d11, d12, d12, d22)
    }

    /// Coriolis/centrifugal matrix C(q, q̇) of eq. (57) (Ḋ − 2C is skew-symmetric).
    pub fn coriolis(&self, q: &Vector2<T>, qd: &Vector2<T>) -> Matrix2<T> {
        let h = -self.m2_kg * self.l1_m * self.l2_m * q[1].sincos().0;
        Matrix2::new(h * qd[1], h * (qd[0] + qd[1]), -h * qd[0], T::zero())
    }

    /// Gravity torque G(q) of eq. (57), gravity g along −y.
    pub fn gravity(&self, q: &Vector2<T>, g_m_s2: T) -> Vector2<T> {
        let c1 = q[0].cos_l();
        let c12 = (q[0] + q[1]).cos_l();
        let g2 = self.m2_kg * g_m_s2 * self.l2_m * c12;
        Vector2::new((self.m1_kg + self.m2_kg) * g_m_s2 * self.l1_m * c1 + g2, g2)
    }

    /// Potential energy of the arm's two point masses (zero at the base height).
    pub fn potential_energy_j(&self, q: &Vector2<T>, g_m_s2: T) -> T {
        let y1 = self.elbow(q)[1] - self.base_m[1];
        let y2 = self.fk(q)[1] - self.base_m[1];
        g_m_s2 * (self.m1_kg * y1 + self.m2_kg * y2)
    }

    /// Inverse kinematics on the arm's fixed elbow branch; `None` when `p` is out of reach.
    pub fn ik(&self, p: &Vector2<T>) -> Option<Vector2<T>> {
        self.ik_trig(p).map(|(q, _)| q)
    }

    /// [`ArmParams::ik`] with the pose's sines and cosines, which it computes anyway (the
    /// elbow's `sincos` is shared, only q1's is added).
    pub fn ik_trig(&self, p: &Vector2<T>) -> Option<(Vector2<T>, JointTrig<T>)> {
        let dx = p[0] - self.base_m[0];
        let dy = p[1] - self.base_m[1];
        let two = T::one() + T::one();
        let c2 = (dx * dx + dy * dy - self.l1_m * self.l1_m - self.l2_m * self.l2_m)
            / (two * self.l1_m * self.l2_m);
        if c2 > T::one() || c2 < -T::one() {
            return None;
        }
        let q2 = self.elbow_sign * c2.acos_l();
        let sc2 = q2.sincos();
        let q1 = dy.atan2_l(dx) - (self.l2_m * sc2.0).atan2_l(self.l1_m + self.l2_m * sc2.1);
        Some((
            Vector2::new(q1, q2),
            JointTrig::from_pairs(q1.sincos(), sc2),
        ))
    }

    /// All the terms of eq. (1) at `(q, q̇)`; `None` when J_e is singular.
    ///
    /// Computes the sin/cos pairs once and builds J, J̇q̇, D, Cq̇ and G from them: this is
    /// on the hot path of both the 1 kHz controller and the plant's RK4 stages.
    // Inlined so that the controller builds both arms' terms in place: out of line, each
    // 88-byte result was returned through memory and copied into the caller's array (a
    // `memcpy` per arm on the M4F; docs/firmware.md).
    #[inline(always)]
    pub fn terms(&self, q: &Vector2<T>, qd: &Vector2<T>, g_m_s2: T) -> Option<ArmTerms<T>> {
        self.terms_at(&JointTrig::new(q), qd, g_m_s2)
    }

    /// [`ArmParams::terms`] from the pose's sines and cosines.
    #[inline(always)]
    pub fn terms_at(&self, t: &JointTrig<T>, qd: &Vector2<T>, g_m_s2: T) -> Option<ArmTerms<T>> {
        let ((s1, c1), (s2, c2), (s12, c12)) = (t.sc1, t.sc2, t.sc12);
        let (l1, l2, m1, m2) = (self.l1_m, self.l2_m, self.m1_kg, self.m2_kg);
        let j = Matrix2::new(-l1 * s1 - l2 * s12, -l2 * s12, l1 * c1 + l2 * c12, l2 * c12);
        // 2×2 inverse with one division (nalgebra's `try_inverse` divides each of the four
        // entries by the determinant: four VDIV, 14 cycles each on the M4F).
        let det = j[(0, 0)] * j[(1, 1)] - j[(0, 1)] * j[(1, 0)];
        if det == T::zero() || !det.is_finite() {
            return None;
        }
        let inv_det = T::one() / det;
        let j_inv = Matrix2::new(
            j[(1, 1)] * inv_det,
            -j[(0, 1)] * inv_det,
            -j[(1, 0)] * inv_det,
            j[(0, 0)] * inv_det,
        );
        let w12 = qd[0] + qd[1];
        let jd_qd = Vector2::new(
            (-l1 * c1 * qd[0] - l2 * c12 * w12) * qd[0] - l2 * c12 * w12 * qd[1],
            (-l1 * s1 * qd[0] - l2 * s12 * w12) * qd[0] - l2 * s12 * w12 * qd[1],
        );
        let two = T::one() + T::one();
        let d12 = m2 * l2 * l2 + m2 * l1 * l2 * c2;
        let d = Matrix2::new(
            (m1 + m2) * l1 * l1 + m2 * l2 * l2 + two * m2 * l1 * l2 * c2,
            d12,
            d12,
            m2 * l2 * l2,
        );
        let h = -m2 * l1 * l2 * s2;
        let c_qd = Vector2::new(h * qd[1] * qd[0] + h * w12 * qd[1], -h * qd[0] * qd[0]);
        let g2 = m2 * g_m_s2 * l2 * c12;
        let g = Vector2::new((m1 + m2) * g_m_s2 * l1 * c1 + g2, g2);
        Some(ArmTerms {
            j,
            j_inv,
            d,
            c_qd,
            g,
            jd_qd,
        })
    }
}

impl<T: Real> ArmTerms<T> {
    /// The velocity terms C(q, q̇)q̇ and J̇_e q̇ of the pose these terms are of, at another
    /// q̇, for an arm whose wrist mass is `m2_kg` (the arm's): both from J_e alone, since
    /// l₂ sin(q1+q2) = −J₀₁, l₂ cos(q1+q2) = J₁₁, l₁ cos q1 = J₁₀ − J₁₁, l₁ sin q1 = J₀₁ − J₀₀
    /// and l₁ l₂ sin q2 = det J_e. What a law needs when q̇ comes from an estimate made after
    /// the pose's terms: no trigonometry again. Equal to [`ArmParams::terms`]'s within rounding.
    #[inline(always)]
    pub fn velocity_terms(&self, m2_kg: T, qd: &Vector2<T>) -> (Vector2<T>, Vector2<T>) {
        let j = &self.j;
        let w12 = qd[0] + qd[1];
        let (q0s, w2) = (qd[0] * qd[0], w12 * w12);
        let jd_qd = Vector2::new(
            -(j[(1, 0)] - j[(1, 1)]) * q0s - j[(1, 1)] * w2,
            (j[(0, 0)] - j[(0, 1)]) * q0s + j[(0, 1)] * w2,
        );
        let h = -m2_kg * (j[(0, 0)] * j[(1, 1)] - j[(0, 1)] * j[(1, 0)]);
        let c_qd = Vector2::new(h * qd[1] * qd[0] + h * w12 * qd[1], -h * q0s);
        (c_qd, jd_qd)
    }
}

impl<T: Real> ObjectParams<T> {
    /// Ω(x1) of eq. (59): the height of the constraint line at `x1`.
    pub fn omega(&self, x1_m: T) -> T {
        self.omega_with(&self.constraint(), x1_m)
    }

    /// [`ObjectParams::omega`] with the constraint directions `con` (MUST be
    /// `self.constraint()`): tan α = h₂, (sin α, cos α) = (−n₁, n₂), no trigonometry.
    pub fn omega_with(&self, con: &Constraint<T>, x1_m: T) -> T {
        let (s, c) = (-con.n[0], con.n[1]);
        self.r_m * c - con.h[1] * (self.l_m - (x1_m + self.r_m * s))
    }

    /// [`ObjectParams::position`] with the constraint directions `con` (MUST be
    /// `self.constraint()`).
    pub fn position_with(&self, con: &Constraint<T>, x1_m: T) -> Vector2<T> {
        Vector2::new(x1_m, self.omega_with(con, x1_m))
    }

    /// Object centre at `x1` on the constraint.
    pub fn position(&self, x1_m: T) -> Vector2<T> {
        Vector2::new(x1_m, self.omega(x1_m))
    }

    /// h = H E₁ᵀ = (1, dΩ/dx1): ẋ = h ẋ1 and, the line being straight, ẍ = h ẍ1.
    pub fn h(&self) -> Vector2<T> {
        Vector2::new(T::one(), self.alpha_rad.tan_l())
    }

    /// Unit normal n of the constraint (J_c = nᵀ), pointing away from the surface (+y side).
    pub fn normal(&self) -> Vector2<T> {
        let (s, c) = self.alpha_rad.sincos();
        Vector2::new(-s, c)
    }

    /// Gravity term G_o of eq. (58).
    pub fn g_o(&self) -> Vector2<T> {
        Vector2::new(T::zero(), self.m0_kg * self.g_m_s2)
    }
}

/// The result of the closed-chain forward dynamics.
#[derive(Clone, Copy, Debug)]
pub struct ChainAccel<T: Real> {
    /// Object acceleration along x1.
    pub x1dd_m_s2: T,
    /// Contact force λ along the unit normal.
    pub lambda_n: T,
    /// Wrist forces F_e1, F_e2 exerted on the object.
    pub fe_n: [Vector2<T>; 2],
}

/// Forward dynamics of the closed chain: given the arms' terms at the current state, the link
/// torques `w` and the joint disturbances `f`, solve eqs. (1) and (7) with the grasp and
/// constraint conditions for ẍ1, λ and F_e (six equations, six unknowns).
///
/// Derivation (docs/derivation.md): q̈ᵢ = Jᵢ⁻¹(h ẍ1 − J̇ᵢq̇ᵢ) turns eq. (1) into
/// F_eᵢ = bᵢ − Mᵢ h ẍ1 with Mᵢ = Jᵢ⁻ᵀDᵢJᵢ⁻¹ and bᵢ = Jᵢ⁻ᵀ(wᵢ − fᵢ − Cᵢq̇ᵢ − Gᵢ) + MᵢJ̇ᵢq̇ᵢ;
/// the object equation then reads (m0 I + M₁ + M₂) h ẍ1 − n λ = b₁ + b₂ − G_o, whose
/// projections on h (hᵀn = 0) and on n give ẍ1 and λ.
pub fn chain_forward<T: Real>(
    obj: &ObjectParams<T>,
    arms: &[ArmTerms<T>; 2],
    w_nm: &[Vector2<T>; 2],
    f_nm: &[Vector2<T>; 2],
) -> ChainAccel<T> {
    chain_forward_with(obj, &obj.constraint(), arms, w_nm, f_nm)
}

/// [`chain_forward`] with the constraint directions `con` (MUST be `obj.constraint()`)
/// computed by the caller once.
pub fn chain_forward_with<T: Real>(
    obj: &ObjectParams<T>,
    con: &Constraint<T>,
    arms: &[ArmTerms<T>; 2],
    w_nm: &[Vector2<T>; 2],
    f_nm: &[Vector2<T>; 2],
) -> ChainAccel<T> {
    let (h, n) = (con.h, con.n);
    let mut m_tot = Matrix2::identity() * obj.m0_kg;
    let mut b_tot = -obj.g_o();
    let mut m_i = [Matrix2::zeros(); 2];
    let mut b_i = [Vector2::zeros(); 2];
    for k in 0..2 {
        let a = &arms[k];
        let jit = a.j_inv.transpose();
        m_i[k] = jit * a.d * a.j_inv;
        b_i[k] = jit * (w_nm[k] - f_nm[k] - a.c_qd - a.g) + m_i[k] * a.jd_qd;
        m_tot += m_i[k];
        b_tot += b_i[k];
    }
    let mh = m_tot * h;
    let x1dd = h.dot(&b_tot) / h.dot(&mh);
    let lambda = n.dot(&(mh * x1dd - b_tot));
    ChainAccel {
        x1dd_m_s2: x1dd,
        lambda_n: lambda,
        fe_n: [b_i[0] - m_i[0] * h * x1dd, b_i[1] - m_i[1] * h * x1dd],
    }
}

/// The constraint's two constant directions: h = (1, dΩ/dx1) (ẋ = h ẋ1, ẍ = h ẍ1) and the unit
/// normal n. One `tan` and one `sincos`: worth computing once when the geometry is fixed, as it
/// is in the controller ([`chain_inverse_with`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Constraint<T: Real> {
    /// h = H E₁ᵀ, see [`ObjectParams::h`].
    pub h: Vector2<T>,
    /// Unit normal, see [`ObjectParams::normal`].
    pub n: Vector2<T>,
}

impl<T: Real> ObjectParams<T> {
    /// h and n of the constraint line.
    pub fn constraint(&self) -> Constraint<T> {
        Constraint {
            h: self.h(),
            n: self.normal(),
        }
    }
}

/// Inverse dynamics of the closed chain (paper eqs. 1 and 11): the link torques `w` that give
/// object acceleration `x1dd`, contact force `lambda` and internal force `[f_i; −f_i]`
/// (`f_i` is arm 1's internal-force component), with no disturbance.
pub fn chain_inverse<T: Real>(
    obj: &ObjectParams<T>,
    arms: &[ArmTerms<T>; 2],
    x1dd_m_s2: T,
    lambda_n: T,
    f_internal_n: Vector2<T>,
) -> [Vector2<T>; 2] {
    chain_inverse_with(
        obj,
        &obj.constraint(),
        arms,
        x1dd_m_s2,
        lambda_n,
        f_internal_n,
    )
}

/// [`chain_inverse`] with the constraint directions `con` (MUST be `obj.constraint()`) computed
/// by the caller once.
pub fn chain_inverse_with<T: Real>(
    obj: &ObjectParams<T>,
    con: &Constraint<T>,
    arms: &[ArmTerms<T>; 2],
    x1dd_m_s2: T,
    lambda_n: T,
    f_internal_n: Vector2<T>,
) -> [Vector2<T>; 2] {
    let motion = [
        chain_inverse_motion(con, &arms[0], x1dd_m_s2),
        chain_inverse_motion(con, &arms[1], x1dd_m_s2),
    ];
    chain_inverse_from(obj, con, arms, x1dd_m_s2, lambda_n, f_internal_n, &motion)
}

/// The part of [`chain_inverse_with`] that needs no force: one arm's D q̈ + C q̇ + G for the
/// object acceleration `x1dd_m_s2` (q̈ = J⁻¹ (h ẍ1 − J̇ q̇)). A controller can have it ready
/// before its force measurement arrives ([`chain_inverse_from`] adds the rest).
#[inline]
pub fn chain_inverse_motion<T: Real>(
    con: &Constraint<T>,
    arm: &ArmTerms<T>,
    x1dd_m_s2: T,
) -> Vector2<T> {
    let qdd = arm.j_inv * (con.h * x1dd_m_s2 - arm.jd_qd);
    arm.d * qdd + arm.c_qd + arm.g
}

/// [`chain_inverse_with`] from its force-free part `motion` ([`chain_inverse_motion`] of each
/// arm at the same `x1dd_m_s2`): the same result, bit for bit.
#[inline]
pub fn chain_inverse_from<T: Real>(
    obj: &ObjectParams<T>,
    con: &Constraint<T>,
    arms: &[ArmTerms<T>; 2],
    x1dd_m_s2: T,
    lambda_n: T,
    f_internal_n: Vector2<T>,
    motion: &[Vector2<T>; 2],
) -> [Vector2<T>; 2] {
    let a_obj = con.h * x1dd_m_s2;
    let half = T::one() / (T::one() + T::one());
    // (J_oᵀ)⁺ (m0 ẍ + G_o − n λ): each arm carries half of the object's external wrench.
    let shared = (a_obj * obj.m0_kg + obj.g_o() - con.n * lambda_n) * half;
    let fe = [shared + f_internal_n, shared - f_internal_n];
    [
        motion[0] + arms[0].j.transpose() * fe[0],
        motion[1] + arms[1].j.transpose() * fe[1],
    ]
}

/// Internal-force component of arm 1, f = (F_e1 − F_e2)/2 (F_I = [f; −f], `docs/derivation.md` §1).
pub fn internal_force<T: Real>(fe_n: &[Vector2<T>; 2]) -> Vector2<T> {
    (fe_n[0] - fe_n[1]) / (T::one() + T::one())
}
