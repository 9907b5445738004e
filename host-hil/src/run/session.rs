//! One HIL session: the scenario, the loop that exchanges sensor data and motor torques with a
//! controller endpoint every 1 ms, the recorded trace and the metrics.

use crate::sim::plant::{Plant, PlantConfig, PlantError, PlantOutputs};
use ctrl_core::{ControlOutput, Controller, ControllerConfig, Measurement};
use serde::{Deserialize, Serialize};

/// Everything a run depends on; `DIR/config.json` is this, and `hil run --config` reads it back.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// The true plant.
    pub plant: PlantConfig,
    /// The controller's configuration (nominal model, gains, task).
    pub controller: ControllerConfig,
    /// Length of the run, s.
    pub duration_s: f64,
    /// Hysteresis compensation on (paper eq. 40) or off (τ_d = w_d).
    pub compensation: bool,
    /// Start of the settled window over which tracking metrics are computed, s.
    pub settle_s: f64,
    /// The controller node's loop supervisor (bounds and times; `enabled: false` turns it
    /// off). Missing in a file: the defaults, so config.json files written before it load.
    #[serde(default)]
    pub supervisor: ctrl_node::SupervisorConfig,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            plant: PlantConfig::default(),
            controller: ControllerConfig::default(),
            duration_s: 20.0,
            compensation: true,
            settle_s: 5.0,
            supervisor: ctrl_node::SupervisorConfig::default(),
        }
    }
}

impl Scenario {
    /// Number of control periods in the run.
    pub fn steps(&self) -> u64 {
        (self.duration_s / self.plant.dt_s).round() as u64
    }
}

/// Why a session stopped early.
#[derive(Debug)]
pub enum SessionError {
    /// The plant left its valid domain.
    Plant(PlantError),
    /// The controller endpoint failed (bus error, timeout policy, dead process...).
    Endpoint(String),
    /// Writing one of the run's files failed (full disk, file size limit...): the run stops
    /// at once.
    Output {
        /// The file.
        path: String,
        /// The I/O error.
        error: String,
    },
    /// The controller latched a fault and said so in a `Fault` frame (only when the link is
    /// asked to stop on one, as `hil campaign` does).
    ControllerFault {
        /// The wire cycle the fault frame names.
        cycle: u32,
        /// The fault code's name as decoded from the frame.
        code: String,
    },
    /// An error (`effect`) that followed from an earlier fault or miss the link saw
    /// (`cause`: e.g. the controller's SensorTimeout after a stall of the plant, then the
    /// object out of reach): the cause is named first.
    Caused {
        /// The first fault or miss of the chain.
        cause: String,
        /// What ended the run.
        effect: Box<SessionError>,
    },
    /// The plant's start state has a value its sensor frame cannot carry (the controller
    /// would reject every set): what, and what in the plant's configuration causes it
    /// (`crate::link::unsendable`).
    PlantStart(String),
    /// SIGINT or SIGTERM asked the run to stop (`crate::run::interrupt`); it stopped at the end
    /// of a cycle, with its files whole.
    Interrupted,
}

impl std::fmt::Display for SessionError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SessionError::Plant(e) => write!(f, "plant: {e}"),
            SessionError::Endpoint(e) => write!(f, "controller: {e}"),
            SessionError::Output { path, error } => write!(f, "writing {path}: {error}"),
            SessionError::ControllerFault { cycle, code } => {
                write!(f, "controller fault {code} at cycle {cycle}")
            }
            SessionError::Caused { cause, effect } => write!(f, "{cause}; then {effect}"),
            SessionError::PlantStart(why) => write!(f, "plant: {why}"),
            SessionError::Interrupted => write!(f, "interrupted"),
        }
    }
}

impl std::error::Error for SessionError {}

impl From<PlantError> for SessionError {
    fn from(e: PlantError) -> Self {
        SessionError::Plant(e)
    }
}

/// What the controller endpoint answered for one cycle.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Reply {
    /// Motor torques to hold over the next period.
    pub u_nm: [f64; 4],
    /// The controller's own view (telemetry and adaptive gains), as far as it reached the HIL.
    pub output: ControlOutput,
}

/// Something that closes the loop: given cycle `k`'s sensor data, return the motor torques.
pub trait Endpoint {
    /// One control cycle.
    fn cycle(&mut self, k: u64, sensors: &PlantOutputs) -> Result<Reply, SessionError>;
    /// Counters and timing the endpoint wants in `metrics.json`.
    fn extra_metrics(&self) -> serde_json::Map<String, serde_json::Value> {
        serde_json::Map::new()
    }
}

/// Sensor values as the controller sees them (f32).
pub fn measurement(o: &PlantOutputs) -> Measurement {
    let f = |a: [f64; 4]| a.map(|v| v as f32);
    Measurement {
        t_us: (o.t_s * 1e6).round() as u64,
        q_rad: f(o.q_rad),
        qd_rad_s: f(o.qd_rad_s),
        qm_rad: f(o.qm_rad),
        qmd_rad_s: f(o.qmd_rad_s),
        fe_n: f(o.fe_n),
        lambda_n: o.lambda_n as f32,
    }
}

/// The controller called directly, without frames: for benchmarks and controller-only tests.
pub struct Direct(pub Controller);

impl Direct {
    /// A direct endpoint for a scenario.
    pub fn new(cfg: ControllerConfig, compensation: bool) -> Self {
        let mut c = Controller::new(cfg);
        c.set_compensation(compensation);
        Self(c)
    }
}

impl Endpoint for Direct {
    fn cycle(&mut self, _k: u64, sensors: &PlantOutputs) -> Result<Reply, SessionError> {
        let out = self.0.step(&measurement(sensors));
        Ok(Reply {
            u_nm: out.u_nm.map(f64::from),
            output: out,
        })
    }
}

/// One row of `trace.csv` (one per control period).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TraceRow {
    /// Plant outputs at the sample.
    pub o: PlantOutputs,
    /// Desired x1d, ẋ1d.
    pub x1d_m: f64,
    /// Desired velocity.
    pub x1d_dot_m_s: f64,
    /// Internal force F_I = [f; −f] measured by the plant.
    pub fi_n: [f64; 4],
    /// What the controller answered.
    pub reply: Reply,
}

/// The columns of `trace.csv`, in order.
pub const TRACE_HEADER: &str =
    "t_s,x1_m,x1d_m,x1dot_m_s,x1dot_d_m_s,lambda_n,fi1x_n,fi1y_n,fi2x_n,fi2y_n,\
w1_nm,w2_nm,w3_nm,w4_nm,tau1_nm,tau2_nm,tau3_nm,tau4_nm,u1_nm,u2_nm,u3_nm,u4_nm,\
a0_hat,a1_hat,a2_hat,e_ctrl_m,e_lambda_ctrl_n,constraint_residual_m";

impl TraceRow {
    /// The row as CSV (fixed formatting so equal runs give byte-identical files).
    pub fn csv(&self) -> String {
        use std::fmt::Write;
        let o = &self.o;
        let mut s = String::with_capacity(400);
        let _ = write!(
            s,
            "{:.3},{:.9},{:.9},{:.9},{:.9},{:.6}",
            o.t_s, o.x_m[0], self.x1d_m, o.x1d_m_s, self.x1d_dot_m_s, o.lambda_n
        );
        for v in self
            .fi_n
            .iter()
            .chain(&o.w_nm)
            .chain(&o.tau_nm)
            .chain(&self.reply.u_nm)
        {
            let _ = write!(s, ",{v:.6}");
        }
        let out = &self.reply.output;
        for g in out.gains {
            let _ = write!(s, ",{g:.6}");
        }
        let _ = write!(
            s,
            ",{:.9},{:.6},{:.3e}",
            out.telemetry.e_m, out.telemetry.e_lambda_n, o.constraint_residual_m
        );
        s
    }
}

/// Reads a metric written as `null` (NaN: not measured) back as NaN.
fn null_as_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// The metrics of one run (`metrics.json`; later issues add keys, these stay).
///
/// Every metric "over t ≥ settle_s" is NaN (`null` in metrics.json, and failing every
/// threshold) when the run did not complete or its settled window holds no sample
/// (`settled_samples == 0`): a run that stopped early or ended before `settle_s` has not
/// measured the settled behaviour, and 0.0 would pass every threshold.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// max |x1 − x1d| over t ≥ settle_s, m.
    #[serde(deserialize_with = "null_as_nan")]
    pub pos_err_max_m: f64,
    /// RMS of x1 − x1d over t ≥ settle_s, m.
    #[serde(deserialize_with = "null_as_nan")]
    pub pos_err_rms_m: f64,
    /// max |λ − λ_d| over t ≥ settle_s, N.
    #[serde(deserialize_with = "null_as_nan")]
    pub contact_force_err_max_n: f64,
    /// RMS of λ − λ_d over t ≥ settle_s, N.
    #[serde(deserialize_with = "null_as_nan")]
    pub contact_force_err_rms_n: f64,
    /// max over components of |F_I − F_Id| over t ≥ settle_s, N.
    #[serde(deserialize_with = "null_as_nan")]
    pub internal_force_err_max_n: f64,
    /// RMS over components and time of F_I − F_Id over t ≥ settle_s, N.
    #[serde(deserialize_with = "null_as_nan")]
    pub internal_force_err_rms_n: f64,
    /// max distance of the object from the constraint line over the run, m.
    pub constraint_residual_max_m: f64,
    /// max distance of a wrist from the object centre over the run, m.
    pub grasp_residual_max_m: f64,
    /// min λ over the run (negative: the object would lift off), N.
    pub lambda_min_n: f64,
    /// Control periods run.
    pub steps: u64,
    /// Simulated time, s.
    pub sim_time_s: f64,
    /// Wall-clock time of the run, s.
    pub wall_time_s: f64,
    /// Hysteresis compensation on.
    pub compensation: bool,
    /// Fraction of joint-samples over t ≥ settle_s whose motor torque is at the torque limit
    /// `controller.u_max_nm` (within one TorqueCmd resolution step, [`U_LIMIT_TOL_NM`]).
    #[serde(default, deserialize_with = "null_as_nan")]
    pub u_limited_frac: f64,
    /// Total variation Σ|u_k − u_{k−1}| of the motor torque over t ≥ settle_s divided by the
    /// window's duration, worst joint, N·m/s.
    #[serde(default, deserialize_with = "null_as_nan")]
    pub u_tv_nm_per_s: f64,
    /// Largest one-step change |u_k − u_{k−1}| of any joint over t ≥ settle_s, N·m.
    #[serde(default, deserialize_with = "null_as_nan")]
    pub du_max_nm: f64,
    /// RMS of the motor torque over joints and t ≥ settle_s, N·m.
    #[serde(default, deserialize_with = "null_as_nan")]
    pub u_rms_nm: f64,
    /// Largest |u| of any joint over t ≥ settle_s, N·m.
    #[serde(default, deserialize_with = "null_as_nan")]
    pub u_peak_nm: f64,
    /// The run ran its whole duration (false: it stopped early, see `stop_cause`).
    #[serde(default)]
    pub completed: bool,
    /// Simulated time at which an incomplete run stopped, s.
    #[serde(default)]
    pub stop_time_s: Option<f64>,
    /// Why an incomplete run stopped (plant domain, controller fault, endpoint error).
    #[serde(default)]
    pub stop_cause: Option<String>,
    /// Start of the settled window the metrics "over t ≥ settle_s" cover, s.
    #[serde(default)]
    pub settle_s: f64,
    /// Samples in the settled window (0: those metrics are NaN).
    #[serde(default)]
    pub settled_samples: u64,
}

impl Metrics {
    /// Mark every metric over the settled window as not measured (NaN).
    pub fn clear_settled(&mut self) {
        for v in [
            &mut self.pos_err_max_m,
            &mut self.pos_err_rms_m,
            &mut self.contact_force_err_max_n,
            &mut self.contact_force_err_rms_n,
            &mut self.internal_force_err_max_n,
            &mut self.internal_force_err_rms_n,
            &mut self.u_limited_frac,
            &mut self.u_tv_nm_per_s,
            &mut self.du_max_nm,
            &mut self.u_rms_nm,
            &mut self.u_peak_nm,
        ] {
            *v = f64::NAN;
        }
    }
}

/// Tolerance for "at the torque limit": one step of the TorqueCmd torque signal (0.001 N·m),
/// since the plant receives the torques quantised through the frame.
pub const U_LIMIT_TOL_NM: f64 = 1e-3;

/// The torque-effort metrics of [`Metrics`] over a window of motor-torque samples.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Effort {
    /// Fraction of joint-samples at the torque limit.
    pub u_limited_frac: f64,
    /// Total variation per second, worst joint, N·m/s.
    pub u_tv_nm_per_s: f64,
    /// Largest one-step change over all joints, N·m.
    pub du_max_nm: f64,
    /// RMS over joints and time, N·m.
    pub u_rms_nm: f64,
    /// Largest |u| of any joint, N·m.
    pub u_peak_nm: f64,
}

/// Running accumulation of [`Effort`]: feed the samples of the window in time order.
#[derive(Clone, Debug)]
pub struct EffortAcc {
    u_max_nm: f64,
    n: u64,
    n_limited: u64,
    sum_sq: f64,
    tv_nm: [f64; 4],
    du_max_nm: f64,
    peak_nm: f64,
    prev: Option<[f64; 4]>,
    t_first_s: f64,
    t_last_s: f64,
}

impl EffortAcc {
    /// An empty window for a torque limit of `u_max_nm`.
    pub fn new(u_max_nm: f64) -> Self {
        Self {
            u_max_nm,
            n: 0,
            n_limited: 0,
            sum_sq: 0.0,
            tv_nm: [0.0; 4],
            du_max_nm: 0.0,
            peak_nm: 0.0,
            prev: None,
            t_first_s: 0.0,
            t_last_s: 0.0,
        }
    }

    /// One sample: the torques `u_nm` the plant received at time `t_s`.
    pub fn add(&mut self, t_s: f64, u_nm: &[f64; 4]) {
        if self.prev.is_none() {
            self.t_first_s = t_s;
        }
        self.t_last_s = t_s;
        self.n += 1;
        for (j, &u) in u_nm.iter().enumerate() {
            self.sum_sq += u * u;
            self.peak_nm = self.peak_nm.max(u.abs());
            if u.abs() >= self.u_max_nm - U_LIMIT_TOL_NM {
                self.n_limited += 1;
            }
            if let Some(p) = self.prev {
                let du = (u - p[j]).abs();
                self.tv_nm[j] += du;
                self.du_max_nm = self.du_max_nm.max(du);
            }
        }
        self.prev = Some(*u_nm);
    }

    /// The metrics of the samples so far (all zero for an empty window; the total variation
    /// is zero for a window of one sample).
    pub fn finish(&self) -> Effort {
        if self.n == 0 {
            return Effort::default();
        }
        let joint_samples = (4 * self.n) as f64;
        let span_s = self.t_last_s - self.t_first_s;
        let tv_max = self.tv_nm.iter().copied().fold(0.0, f64::max);
        Effort {
            u_limited_frac: self.n_limited as f64 / joint_samples,
            u_tv_nm_per_s: if span_s > 0.0 { tv_max / span_s } else { 0.0 },
            du_max_nm: self.du_max_nm,
            u_rms_nm: (self.sum_sq / joint_samples).sqrt(),
            u_peak_nm: self.peak_nm,
        }
    }
}

/// Running accumulation of [`Metrics`].
struct Acc {
    m: Metrics,
    n_settled: u64,
    pos_sq: f64,
    lam_sq: f64,
    fi_sq: f64,
    effort: EffortAcc,
}

impl Acc {
    fn new(scn: &Scenario) -> Self {
        Self {
            m: Metrics {
                lambda_min_n: f64::INFINITY,
                compensation: scn.compensation,
                settle_s: scn.settle_s,
                ..Default::default()
            },
            n_settled: 0,
            pos_sq: 0.0,
            lam_sq: 0.0,
            fi_sq: 0.0,
            effort: EffortAcc::new(f64::from(scn.controller.u_max_nm)),
        }
    }

    fn add(&mut self, scn: &Scenario, row: &TraceRow) {
        let o = &row.o;
        let m = &mut self.m;
        m.constraint_residual_max_m = m.constraint_residual_max_m.max(o.constraint_residual_m);
        m.grasp_residual_max_m = m.grasp_residual_max_m.max(o.grasp_residual_m);
        m.lambda_min_n = m.lambda_min_n.min(o.lambda_n);
        if o.t_s + 1e-9 >= scn.settle_s {
            let e = o.x_m[0] - row.x1d_m;
            let el = o.lambda_n - f64::from(scn.controller.lambda_d_n);
            let fd = scn.controller.f_internal_d_n.map(f64::from);
            let fid = [fd[0], fd[1], -fd[0], -fd[1]];
            m.pos_err_max_m = m.pos_err_max_m.max(e.abs());
            m.contact_force_err_max_n = m.contact_force_err_max_n.max(el.abs());
            self.pos_sq += e * e;
            self.lam_sq += el * el;
            for (fi, fid) in row.fi_n.iter().zip(fid) {
                let ef = fi - fid;
                m.internal_force_err_max_n = m.internal_force_err_max_n.max(ef.abs());
                self.fi_sq += ef * ef / 4.0;
            }
            self.effort.add(o.t_s, &row.reply.u_nm);
            self.n_settled += 1;
        }
    }

    fn finish(mut self, steps: u64, sim_time_s: f64, wall_time_s: f64) -> Metrics {
        self.m.settled_samples = self.n_settled;
        let n = self.n_settled.max(1) as f64;
        self.m.pos_err_rms_m = (self.pos_sq / n).sqrt();
        self.m.contact_force_err_rms_n = (self.lam_sq / n).sqrt();
        self.m.internal_force_err_rms_n = (self.fi_sq / n).sqrt();
        self.m.steps = steps;
        self.m.sim_time_s = sim_time_s;
        self.m.wall_time_s = wall_time_s;
        let e = self.effort.finish();
        self.m.u_limited_frac = e.u_limited_frac;
        self.m.u_tv_nm_per_s = e.u_tv_nm_per_s;
        self.m.du_max_nm = e.du_max_nm;
        self.m.u_rms_nm = e.u_rms_nm;
        self.m.u_peak_nm = e.u_peak_nm;
        self.m
    }
}

/// The result of a run: every row and the metrics (plus the endpoint's own counters).
pub struct RunResult {
    /// One row per control period (empty from [`run_with`], whose sink saw the rows).
    pub trace: Vec<TraceRow>,
    /// The last rows of the run at every cycle (`hil run`: the last second, for the figures'
    /// zoom; empty where nobody kept them).
    pub tail: Vec<TraceRow>,
    /// Metrics over the run.
    pub metrics: Metrics,
    /// Endpoint counters (frames, rejects, latency...).
    pub extra: serde_json::Map<String, serde_json::Value>,
    /// Set when the run stopped early; the trace holds what ran.
    pub error: Option<SessionError>,
}

impl RunResult {
    /// End the run with `e` if it has no error yet (an error found after the loop, such as a
    /// file that could not be flushed): incomplete, settled metrics not measured.
    pub fn fail_late(&mut self, e: SessionError) {
        if self.error.is_none() {
            self.metrics.completed = false;
            self.metrics.clear_settled();
            self.metrics.stop_time_s = Some(self.metrics.sim_time_s);
            self.metrics.stop_cause = Some(e.to_string());
            self.error = Some(e);
        }
    }
}

/// Run a scenario against an endpoint and keep every row in `RunResult::trace`;
/// `progress(k, n)` is called every 100 periods.
pub fn run(
    scn: &Scenario,
    endpoint: &mut dyn Endpoint,
    progress: impl FnMut(u64, u64),
) -> Result<RunResult, SessionError> {
    let mut trace = Vec::new();
    let mut res = run_with(
        scn,
        endpoint,
        &mut |row: &TraceRow| {
            trace.push(*row);
            Ok(())
        },
        progress,
    )?;
    res.trace = trace;
    Ok(res)
}

/// Run a scenario against an endpoint, handing every row to `sink` as it is made instead of
/// keeping it (`RunResult::trace` stays empty): the metrics-only path of `hil campaign` passes
/// a sink that does nothing; a sink that fails (a trace file that cannot be written) ends the
/// run at once with its error. A plant that cannot start or leaves its domain, an endpoint
/// error or a failed sink ends the run early with `error` set and `metrics.completed ==
/// false`: the metrics and the rows so far are what ran.
pub fn run_with(
    scn: &Scenario,
    endpoint: &mut dyn Endpoint,
    sink: &mut dyn FnMut(&TraceRow) -> Result<(), SessionError>,
    mut progress: impl FnMut(u64, u64),
) -> Result<RunResult, SessionError> {
    let start = std::time::Instant::now();
    let n = scn.steps();
    let mut acc = Acc::new(scn);
    let mut plant = match Plant::new(scn.plant) {
        Ok(p) => p,
        Err(e) => {
            let mut metrics = acc.finish(0, 0.0, start.elapsed().as_secs_f64());
            metrics.clear_settled();
            metrics.stop_time_s = Some(0.0);
            metrics.stop_cause = Some(SessionError::from(e.clone()).to_string());
            return Ok(RunResult {
                trace: Vec::new(),
                tail: Vec::new(),
                metrics,
                extra: endpoint.extra_metrics(),
                error: Some(e.into()),
            });
        }
    };
    let traj = scn.controller.trajectory;
    let traj = ctrl_core::trajectory::Sinusoid {
        amp_m: f64::from(traj.amp_m),
        omega_rad_s: f64::from(traj.omega_rad_s),
        offset_m: f64::from(traj.offset_m),
    };
    let mut sensors = crate::sim::sensors::Sensors::new(scn.plant.sensors, scn.plant.dt_s);
    let mut error = None;
    let mut steps = 0u64;
    for k in 0..n {
        let o = match plant.outputs() {
            Ok(o) => o,
            Err(e) => {
                error = Some(e.into());
                break;
            }
        };
        // The controller sees what the sensors measure; the trace and metrics keep the truth.
        let measured = sensors.measure(&o);
        let reply = match endpoint.cycle(k, &measured) {
            Ok(r) => r,
            Err(e) => {
                error = Some(e);
                break;
            }
        };
        let d = traj.at(o.t_s);
        let f = ctrl_core::model::internal_force(&[
            nalgebra::Vector2::new(o.fe_n[0], o.fe_n[1]),
            nalgebra::Vector2::new(o.fe_n[2], o.fe_n[3]),
        ]);
        let row = TraceRow {
            o,
            x1d_m: d.x_m,
            x1d_dot_m_s: d.xd_m_s,
            fi_n: [f[0], f[1], -f[0], -f[1]],
            reply,
        };
        acc.add(scn, &row);
        steps += 1;
        if let Err(e) = sink(&row) {
            error = Some(e);
            break;
        }
        if let Err(e) = plant.step(&reply.u_nm) {
            error = Some(e.into());
            break;
        }
        if k % 100 == 0 {
            progress(k, n);
        }
    }
    progress(n, n);
    let sim_time_s = steps as f64 * scn.plant.dt_s;
    let mut metrics = acc.finish(steps, sim_time_s, start.elapsed().as_secs_f64());
    metrics.completed = error.is_none();
    if !metrics.completed || metrics.settled_samples == 0 {
        metrics.clear_settled();
    }
    if let Some(e) = &error {
        metrics.stop_time_s = Some(sim_time_s);
        metrics.stop_cause = Some(e.to_string());
    }
    Ok(RunResult {
        trace: Vec::new(),
        tail: Vec::new(),
        metrics,
        extra: endpoint.extra_metrics(),
        error,
    })
}
