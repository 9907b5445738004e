//! The plant: two flexible-joint arms rigidly holding the object on the constraint line, with
//! backlash-like hysteresis between transmission and link (`docs/derivation.md` §1–3), simulated in f64.
//!
//! State (14): x1, ẋ1, q_m (4), q̇_m (4), w (4). The link angles follow from x1 by inverse
//! kinematics (both grasps rigid), and ẍ1, λ, F_e from w through the closed-chain forward
//! dynamics of `ctrl_core::model::chain_forward`. The motor torque u is held over each 1 ms
//! period (zero-order hold) and integrated with RK4 sub-steps.

use ctrl_core::hysteresis::Backlash;
use ctrl_core::model::{
    chain_forward_with, chain_inverse, ArmParams, ArmTerms, ChainAccel, Constraint, ObjectParams,
};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// Bounded joint disturbance f_i(t) = amp·sin(ω t + φ) per joint (zero at t = 0).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Disturbance {
    /// Amplitude per joint, N·m.
    pub amp_nm: [f64; 4],
    /// Angular frequency per joint, rad/s.
    pub omega_rad_s: [f64; 4],
}

impl Disturbance {
    /// f(t) per joint.
    pub fn at(&self, t_s: f64) -> [f64; 4] {
        core::array::from_fn(|j| self.amp_nm[j] * (self.omega_rad_s[j] * t_s).sin())
    }
}

/// Everything the true plant is made of, and how it is integrated.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    /// True arm parameters.
    pub arms: [ArmParams<f64>; 2],
    /// True object and constraint.
    pub object: ObjectParams<f64>,
    /// Motor inertia J_m, kg·m².
    pub jm_kg_m2: f64,
    /// Joint stiffness K_m, N·m/rad.
    pub km_nm_rad: f64,
    /// Hysteresis between τ and w; `None` makes the transmission ideal (w = τ).
    pub hysteresis: Option<Backlash<f64>>,
    /// Joint disturbance f(t).
    pub disturbance: Disturbance,
    /// Initial object position x1(0) (at rest).
    pub x1_0_m: f64,
    /// Initial contact force the static start holds, N.
    pub lambda_0_n: f64,
    /// Initial internal force of arm 1 the static start holds, N.
    pub f_internal_0_n: [f64; 2],
    /// Initial hysteresis offset δ(0) = w − c·τ per joint, N·m.
    pub delta_0_nm: [f64; 4],
    /// Control period (zero-order hold of u), s.
    pub dt_s: f64,
    /// RK4 sub-steps per control period. Default 1: against a 64-sub-step reference its error
    /// is 100× below the sensor frames' quanta (tests/tests/plant_physics.rs,
    /// `default_substeps_match_a_fine_reference`); 2 cost twice the plant time for nothing the
    /// controller can see.
    pub substeps: u32,
    /// What the drive's sensors make of the plant's outputs (`crate::sim::sensors`). Missing in a
    /// file: ideal sensors, the model of every run before it existed.
    #[serde(default)]
    pub sensors: crate::sim::sensors::SensorConfig,
}

/// The true arm of the default scenario (paper Section 4).
pub const fn paper_arm(base_x_m: f64, elbow_sign: f64) -> ArmParams<f64> {
    ArmParams {
        l1_m: 1.0,
        l2_m: 1.0,
        m1_kg: 1.0,
        m2_kg: 1.0,
        base_m: [base_x_m, 0.3],
        elbow_sign,
    }
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            arms: [paper_arm(-1.0, -1.0), paper_arm(1.0, 1.0)],
            object: ObjectParams {
                m0_kg: 2.0,
                g_m_s2: 9.8,
                alpha_rad: core::f64::consts::FRAC_PI_6,
                r_m: 0.2,
                l_m: 1.0,
            },
            jm_kg_m2: 5.0,
            km_nm_rad: 100.0,
            hysteresis: Some(Backlash {
                a: 1.0,
                b: 0.345,
                c: 3.1635,
            }),
            // 0.5 N·m on every joint at incommensurate frequencies: bounded, unknown to the controller.
            disturbance: Disturbance {
                amp_nm: [0.5, 0.3, 0.5, 0.3],
                omega_rad_s: [2.0, 3.1, 2.3, 2.9],
            },
            x1_0_m: 0.1,
            lambda_0_n: 10.0,
            f_internal_0_n: [10.0, 10.0],
            delta_0_nm: [0.0; 4],
            dt_s: 1e-3,
            substeps: 1,
            sensors: crate::sim::sensors::SensorConfig::IDEAL,
        }
    }
}

/// The integrated state.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct PlantState {
    /// Object position x1.
    pub x1_m: f64,
    /// Object velocity ẋ1.
    pub x1d_m_s: f64,
    /// Motor angles q_m.
    pub qm_rad: [f64; 4],
    /// Motor velocities q̇_m.
    pub qmd_rad_s: [f64; 4],
    /// Link torques w (hysteresis output state).
    pub w_nm: [f64; 4],
}

/// Everything observable at one instant (sensors plus quantities only the simulator knows).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct PlantOutputs {
    /// Time.
    pub t_s: f64,
    /// Link angles q.
    pub q_rad: [f64; 4],
    /// Link velocities q̇.
    pub qd_rad_s: [f64; 4],
    /// Motor angles q_m.
    pub qm_rad: [f64; 4],
    /// Motor velocities q̇_m.
    pub qmd_rad_s: [f64; 4],
    /// Wrist forces F_e on the object.
    pub fe_n: [f64; 4],
    /// Contact force λ.
    pub lambda_n: f64,
    /// Object position (x1, x2).
    pub x_m: [f64; 2],
    /// Object velocity along x1.
    pub x1d_m_s: f64,
    /// Object acceleration along x1.
    pub x1dd_m_s2: f64,
    /// Transmission torques τ.
    pub tau_nm: [f64; 4],
    /// Link torques w.
    pub w_nm: [f64; 4],
    /// Distance of the wrists from the object centre (grasp residual), m.
    pub grasp_residual_m: f64,
    /// Distance of the object centre from the constraint line, m.
    pub constraint_residual_m: f64,
}

/// Why the plant cannot go on.
#[derive(Debug, Clone, PartialEq)]
pub enum PlantError {
    /// The object left the arms' reach (inverse kinematics has no solution) at this x1.
    OutOfReach(f64),
    /// A Jacobian became singular at this x1.
    Singular(f64),
    /// The state is no longer finite.
    NotFinite,
}

/// A position for a message: fixed-point while it is readable, else scientific (a blown-up
/// state must not print as a 300-digit number).
struct Pos(f64);

impl std::fmt::Display for Pos {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.0.abs() < 1e6 {
            write!(f, "{:.4}", self.0)
        } else {
            write!(f, "{:.4e}", self.0)
        }
    }
}

impl std::fmt::Display for PlantError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PlantError::OutOfReach(x) => {
                write!(f, "object at x1 = {} m is out of the arms' reach", Pos(*x))
            }
            PlantError::Singular(x) => write!(f, "arm Jacobian singular at x1 = {} m", Pos(*x)),
            PlantError::NotFinite => write!(f, "plant state is not finite"),
        }
    }
}

impl std::error::Error for PlantError {}

/// The link side at one state: kinematics, arm terms and the closed-chain solution.
#[derive(Clone, Copy, Debug)]
struct LinkSide {
    q: [Vector2<f64>; 2],
    qd: [Vector2<f64>; 2],
    terms: [ArmTerms<f64>; 2],
}

/// One arm's inverse kinematics and terms at a state.
type ArmState = (Vector2<f64>, Vector2<f64>, ArmTerms<f64>);

/// Everything derived from one state: link side, τ, τ̇, w and the chain solution.
#[derive(Clone, Copy, Debug)]
struct Solved {
    link: LinkSide,
    tau: [f64; 4],
    tau_dot: [f64; 4],
    w: [f64; 4],
    acc: ChainAccel<f64>,
}

/// The part of a [`Solved`] that the state derivative needs.
#[derive(Clone, Copy, Debug, Default)]
struct Rates {
    tau: [f64; 4],
    tau_dot: [f64; 4],
    w: [f64; 4],
    x1dd_m_s2: f64,
}

impl Rates {
    #[inline(always)]
    fn of(s: &Solved) -> Self {
        Self {
            tau: s.tau,
            tau_dot: s.tau_dot,
            w: s.w,
            x1dd_m_s2: s.acc.x1dd_m_s2,
        }
    }
}

/// The simulated plant.
#[derive(Clone, Debug)]
pub struct Plant {
    cfg: PlantConfig,
    /// The constraint's constant directions h and n, computed once (a `tan` and a `sincos`
    /// that every stage would otherwise repeat three times).
    con: Constraint<f64>,
    state: PlantState,
    t_s: f64,
    /// The last solve of `outputs()`, keyed by its state and time: the next step's first RK4
    /// stage solves exactly the same point, so it reuses the result (bit-identical; saves one
    /// of the nine closed-chain solves of a period).
    last_solve: std::cell::Cell<Option<(PlantState, f64)>>,
    /// What `derivative` needs of that solve (kept apart from its key so that a miss does
    /// not copy the ~450-byte solve out of the cell).
    last_rates: std::cell::Cell<Rates>,
    /// The last disturbance f(t) evaluated, keyed by t: RK4's second and third stages share
    /// their time, as do a sub-step's last stage and the next one's first (bit-identical).
    last_disturbance: std::cell::Cell<Option<(f64, [f64; 4])>>,
}

fn v2(a: &[f64; 4], k: usize) -> Vector2<f64> {
    Vector2::new(a[2 * k], a[2 * k + 1])
}

impl Plant {
    /// The plant at rest at `x1_0_m`, with link torques that hold λ_0 and F_I0 statically and
    /// motor states consistent with them through the hysteresis (δ(0) as configured).
    pub fn new(cfg: PlantConfig) -> Result<Self, PlantError> {
        let mut plant = Self {
            cfg,
            con: cfg.object.constraint(),
            state: PlantState {
                x1_m: cfg.x1_0_m,
                ..Default::default()
            },
            t_s: 0.0,
            last_solve: std::cell::Cell::new(None),
            last_rates: std::cell::Cell::new(Rates::default()),
            last_disturbance: std::cell::Cell::new(None),
        };
        let link = plant.link_side(cfg.x1_0_m, 0.0)?;
        let f0 = Vector2::new(cfg.f_internal_0_n[0], cfg.f_internal_0_n[1]);
        let w = chain_inverse(&cfg.object, &link.terms, 0.0, cfg.lambda_0_n, f0);
        for j in 0..4 {
            let w_j = w[j / 2][j % 2];
            let tau = match cfg.hysteresis {
                Some(h) => (w_j - cfg.delta_0_nm[j]) / h.c,
                None => w_j,
            };
            plant.state.w_nm[j] = w_j;
            plant.state.qm_rad[j] = link.q[j / 2][j % 2] + tau / cfg.km_nm_rad;
        }
        Ok(plant)
    }

    /// The configuration in effect.
    pub fn config(&self) -> &PlantConfig {
        &self.cfg
    }

    /// The integrated state.
    pub fn state(&self) -> &PlantState {
        &self.state
    }

    /// Simulated time.
    pub fn t_s(&self) -> f64 {
        self.t_s
    }

    #[inline(always)]
    fn link_side(&self, x1: f64, x1d: f64) -> Result<LinkSide, PlantError> {
        let obj = &self.cfg.object;
        let x = obj.position_with(&self.con, x1);
        let xd = self.con.h * x1d;
        let arm = |k: usize| -> Result<ArmState, PlantError> {
            let arm = &self.cfg.arms[k];
            // One set of sines and cosines per arm and stage, shared by q̇ and the terms.
            let (q, trig) = arm.ik_trig(&x).ok_or(PlantError::OutOfReach(x1))?;
            let j_inv = arm
                .jacobian_at(&trig)
                .try_inverse()
                .ok_or(PlantError::Singular(x1))?;
            let qd = j_inv * xd;
            let terms = arm
                .terms_at(&trig, &qd, obj.g_m_s2)
                .ok_or(PlantError::Singular(x1))?;
            Ok((q, qd, terms))
        };
        let (q0, qd0, t0) = arm(0)?;
        let (q1, qd1, t1) = arm(1)?;
        Ok(LinkSide {
            q: [q0, q1],
            qd: [qd0, qd1],
            terms: [t0, t1],
        })
    }

    /// Link torques and transmission torques at a state.
    fn torques(&self, s: &PlantState, link: &LinkSide) -> ([f64; 4], [f64; 4], [f64; 4]) {
        let km = self.cfg.km_nm_rad;
        let mut tau = [0.0; 4];
        let mut tau_dot = [0.0; 4];
        for j in 0..4 {
            tau[j] = km * (s.qm_rad[j] - link.q[j / 2][j % 2]);
            tau_dot[j] = km * (s.qmd_rad_s[j] - link.qd[j / 2][j % 2]);
        }
        let w = if self.cfg.hysteresis.is_some() {
            s.w_nm
        } else {
            tau
        };
        (tau, tau_dot, w)
    }

    #[inline(always)]
    fn solve(&self, s: &PlantState, t_s: f64) -> Result<Solved, PlantError> {
        let link = self.link_side(s.x1_m, s.x1d_m_s)?;
        let (tau, tau_dot, w) = self.torques(s, &link);
        let f = match self.last_disturbance.get() {
            Some((t_c, f)) if t_c == t_s => f,
            _ => {
                let f = self.cfg.disturbance.at(t_s);
                self.last_disturbance.set(Some((t_s, f)));
                f
            }
        };
        let acc = chain_forward_with(
            &self.cfg.object,
            &self.con,
            &link.terms,
            &[v2(&w, 0), v2(&w, 1)],
            &[v2(&f, 0), v2(&f, 1)],
        );
        Ok(Solved {
            link,
            tau,
            tau_dot,
            w,
            acc,
        })
    }

    fn derivative(&self, s: &PlantState, t_s: f64, u: &[f64; 4]) -> Result<PlantState, PlantError> {
        let Rates {
            tau,
            tau_dot,
            w,
            x1dd_m_s2,
        } = if self.last_solve.get() == Some((*s, t_s)) {
            self.last_rates.get()
        } else {
            Rates::of(&self.solve(s, t_s)?)
        };
        let mut d = PlantState {
            x1_m: s.x1d_m_s,
            x1d_m_s: x1dd_m_s2,
            ..Default::default()
        };
        for j in 0..4 {
            d.qm_rad[j] = s.qmd_rad_s[j];
            d.qmd_rad_s[j] = (u[j] - tau[j]) / self.cfg.jm_kg_m2;
            d.w_nm[j] = match self.cfg.hysteresis {
                Some(h) => h.rate(tau[j], tau_dot[j], w[j]),
                None => 0.0,
            };
        }
        Ok(d)
    }

    /// Advance one control period with the motor torques `u_nm` held constant.
    pub fn step(&mut self, u_nm: &[f64; 4]) -> Result<(), PlantError> {
        let n = self.cfg.substeps.max(1);
        let h = self.cfg.dt_s / n as f64;
        for _ in 0..n {
            let s0 = self.state;
            let t = self.t_s;
            let k1 = self.derivative(&s0, t, u_nm)?;
            let k2 = self.derivative(&axpy(&s0, 0.5 * h, &k1), t + 0.5 * h, u_nm)?;
            let k3 = self.derivative(&axpy(&s0, 0.5 * h, &k2), t + 0.5 * h, u_nm)?;
            let k4 = self.derivative(&axpy(&s0, h, &k3), t + h, u_nm)?;
            let mut s = s0;
            s.x1_m += h / 6.0 * (k1.x1_m + 2.0 * k2.x1_m + 2.0 * k3.x1_m + k4.x1_m);
            s.x1d_m_s += h / 6.0 * (k1.x1d_m_s + 2.0 * k2.x1d_m_s + 2.0 * k3.x1d_m_s + k4.x1d_m_s);
            for j in 0..4 {
                s.qm_rad[j] += h / 6.0
                    * (k1.qm_rad[j] + 2.0 * k2.qm_rad[j] + 2.0 * k3.qm_rad[j] + k4.qm_rad[j]);
                s.qmd_rad_s[j] += h / 6.0
                    * (k1.qmd_rad_s[j]
                        + 2.0 * k2.qmd_rad_s[j]
                        + 2.0 * k3.qmd_rad_s[j]
                        + k4.qmd_rad_s[j]);
                s.w_nm[j] +=
                    h / 6.0 * (k1.w_nm[j] + 2.0 * k2.w_nm[j] + 2.0 * k3.w_nm[j] + k4.w_nm[j]);
            }
            if !(s.x1_m.is_finite() && s.x1d_m_s.is_finite()) {
                return Err(PlantError::NotFinite);
            }
            self.state = s;
            self.t_s = t + h;
        }
        Ok(())
    }

    /// Sensors and internal quantities at the current state.
    pub fn outputs(&self) -> Result<PlantOutputs, PlantError> {
        let s = &self.state;
        let solved = self.solve(s, self.t_s)?;
        self.last_solve.set(Some((*s, self.t_s)));
        self.last_rates.set(Rates::of(&solved));
        let Solved {
            link, tau, w, acc, ..
        } = solved;
        let x = self.cfg.object.position(s.x1_m);
        let mut o = PlantOutputs {
            t_s: self.t_s,
            qm_rad: s.qm_rad,
            qmd_rad_s: s.qmd_rad_s,
            lambda_n: acc.lambda_n,
            x_m: [x[0], x[1]],
            x1d_m_s: s.x1d_m_s,
            x1dd_m_s2: acc.x1dd_m_s2,
            tau_nm: tau,
            w_nm: w,
            ..Default::default()
        };
        let mut grasp: f64 = 0.0;
        for k in 0..2 {
            for i in 0..2 {
                o.q_rad[2 * k + i] = link.q[k][i];
                o.qd_rad_s[2 * k + i] = link.qd[k][i];
                o.fe_n[2 * k + i] = acc.fe_n[k][i];
            }
            grasp = grasp.max((self.cfg.arms[k].fk(&link.q[k]) - x).norm());
        }
        o.grasp_residual_m = grasp;
        // Residual of Φ(x) = x2 − Ω(x1) = 0, measured perpendicular to the line.
        o.constraint_residual_m =
            ((x[1] - self.cfg.object.omega(x[0])) * self.cfg.object.alpha_rad.cos()).abs();
        Ok(o)
    }

    /// Total mechanical energy: link and object kinetic and potential energy, motor kinetic
    /// energy and the joint springs' energy. Conserved when u = 0, f = 0 and w = τ.
    pub fn energy_j(&self) -> Result<f64, PlantError> {
        let s = &self.state;
        let cfg = &self.cfg;
        let link = self.link_side(s.x1_m, s.x1d_m_s)?;
        let obj = &cfg.object;
        let x = obj.position(s.x1_m);
        let xd = obj.h() * s.x1d_m_s;
        let mut e = 0.5 * obj.m0_kg * xd.norm_squared() + obj.m0_kg * obj.g_m_s2 * x[1];
        for k in 0..2 {
            e += 0.5 * (link.qd[k].transpose() * link.terms[k].d * link.qd[k])[0];
            e += cfg.arms[k].potential_energy_j(&link.q[k], obj.g_m_s2);
        }
        for j in 0..4 {
            let stretch = s.qm_rad[j] - link.q[j / 2][j % 2];
            e += 0.5 * cfg.jm_kg_m2 * s.qmd_rad_s[j].powi(2)
                + 0.5 * cfg.km_nm_rad * stretch * stretch;
        }
        Ok(e)
    }

    /// Mutable access to the state, for tests that start from a chosen state.
    pub fn state_mut(&mut self) -> &mut PlantState {
        &mut self.state
    }
}

fn axpy(s: &PlantState, h: f64, d: &PlantState) -> PlantState {
    let mut r = *s;
    r.x1_m += h * d.x1_m;
    r.x1d_m_s += h * d.x1d_m_s;
    for j in 0..4 {
        r.qm_rad[j] += h * d.qm_rad[j];
        r.qmd_rad_s[j] += h * d.qmd_rad_s[j];
        r.w_nm[j] += h * d.w_nm[j];
    }
    r
}
