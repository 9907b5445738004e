//! The sensors between the true plant and the controller: what a drive measures of the plant's
//! outputs each cycle (docs/sensors.md: what each channel models and where its numbers come
//! from).
//!
//! - **Angles** (link q and motor q_m, four joints each): an encoder of `bits` per revolution,
//!   whose reading is the true angle plus a bias and Gaussian noise, rounded to the encoder's
//!   step `2π / 2^bits`. `None`: the exact angle (the frames' 1 µrad fixed point is the only
//!   rounding).
//! - **Velocities** (q̇, q̇_m): `ideal`, the plant's exact velocity, or `difference`, the backward
//!   difference of the measured angle at the cycle rate, `(θ̃_k − θ̃_{k−1}) / dt`, optionally
//!   through a first-order low-pass of a given cut-off, as a drive computes it from its encoder.
//! - **Forces** (the wrist forces F_e and the contact force λ): the true force plus a bias and
//!   Gaussian noise, optionally through a first-order low-pass of the sensor's bandwidth.
//! - **Delay**: the whole set `delay_cycles` cycles old (a drive that sends the previous
//!   cycle's sample).
//!
//! Deterministic: every channel draws from its own stream of the model's `seed`, so a run
//! repeats bit for bit and changing one channel's noise leaves the others' numbers alone.
//! The `ideal` model passes the plant's outputs through unchanged.

use crate::sim::plant::PlantOutputs;
use crate::sim::rng::DrawRng;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// An angle encoder per joint (all four joints of a kind share its resolution and noise).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Encoder {
    /// Resolution: 2^bits steps per revolution.
    pub bits: u32,
    /// Standard deviation of the Gaussian noise added before rounding, rad.
    pub noise_rad: f64,
    /// Bias (offset of the zero) per joint, rad.
    pub bias_rad: [f64; 4],
}

impl Encoder {
    /// An encoder of `bits` without noise or bias.
    pub const fn with_bits(bits: u32) -> Self {
        Self {
            bits,
            noise_rad: 0.0,
            bias_rad: [0.0; 4],
        }
    }

    /// One step of the encoder, rad.
    pub fn step_rad(&self) -> f64 {
        TAU / f64::from(self.bits).exp2()
    }
}

/// How the velocities are obtained.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Velocity {
    /// The plant's exact velocities.
    Ideal,
    /// Backward difference of the measured angle at the cycle rate.
    Difference {
        /// Cut-off of a first-order low-pass after the difference, Hz (`null`: none).
        cutoff_hz: Option<f64>,
    },
}

/// Force sensors: the four wrist-force components and the contact force.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForceSensor {
    /// Standard deviation of the Gaussian noise of every channel, N.
    pub noise_n: f64,
    /// Bias per channel, N: `[F_e1x, F_e1y, F_e2x, F_e2y, λ]`.
    pub bias_n: [f64; 5],
    /// Bandwidth of a first-order low-pass, Hz (`null`: none).
    pub bandwidth_hz: Option<f64>,
}

/// The sensor model of a run (`plant.sensors` in config.json).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorConfig {
    /// Link-side angle encoders (`null`: exact angles).
    pub link_encoder: Option<Encoder>,
    /// Motor-side angle encoders (`null`: exact angles).
    pub motor_encoder: Option<Encoder>,
    /// Velocities.
    pub velocity: Velocity,
    /// Force sensors (`null`: exact forces).
    pub force: Option<ForceSensor>,
    /// The set sent each cycle is this many cycles old (0 to [`MAX_DELAY_CYCLES`]).
    pub delay_cycles: u32,
    /// Seed of the noise (a campaign sets it per draw).
    pub seed: u64,
}

/// Longest sample delay the model holds.
pub const MAX_DELAY_CYCLES: u32 = 4;

/// The named sensor models of `--sensors`, in the order `hil run --help` lists them.
pub const PRESETS: [&str; 3] = ["ideal", "typical", "harsh"];

/// Force biases of the `typical` and `harsh` presets, N (`[F_e1x, F_e1y, F_e2x, F_e2y, λ]`):
/// one set inside the ±0.1 N tolerance of the presets, drawn once from U(−0.1, 0.1) by
/// `force_bias_draw(1)` (the test `preset_bias_is_its_documented_draw` checks it).
pub const PRESET_FORCE_BIAS_N: [f64; 5] = [0.039, 0.094, -0.015, 0.061, -0.028];

/// Tolerance of the presets' force biases, N (each channel's bias is within ±this).
pub const PRESET_FORCE_BIAS_MAX_N: f64 = 0.1;

/// Five biases drawn from U(−0.1, 0.1) N by stream 0 of `seed`, rounded to 1e-3 N.
pub fn force_bias_draw(seed: u64) -> [f64; 5] {
    let mut r = DrawRng::new(seed, 0);
    core::array::from_fn(|_| {
        let b = PRESET_FORCE_BIAS_MAX_N * (2.0 * r.unit() - 1.0);
        (b * 1e3).round() / 1e3
    })
}

impl Default for SensorConfig {
    /// Ideal sensors.
    fn default() -> Self {
        Self::IDEAL
    }
}

impl SensorConfig {
    /// Exact measurements (the plant's outputs as they are).
    pub const IDEAL: Self = Self {
        link_encoder: None,
        motor_encoder: None,
        velocity: Velocity::Ideal,
        force: None,
        delay_cycles: 0,
        seed: 0,
    };

    /// A drive as it is usually fitted: 19-bit link and 20-bit motor encoders, velocities by
    /// backward difference, force sensors with 0.05 N noise and a bias within ±0.1 N.
    pub const TYPICAL: Self = Self {
        link_encoder: Some(Encoder::with_bits(19)),
        motor_encoder: Some(Encoder::with_bits(20)),
        velocity: Velocity::Difference { cutoff_hz: None },
        force: Some(ForceSensor {
            noise_n: 0.05,
            bias_n: PRESET_FORCE_BIAS_N,
            bandwidth_hz: None,
        }),
        delay_cycles: 0,
        seed: 1,
    };

    /// Cheaper sensors: `typical` with 17-bit link encoders and 0.2 N force noise.
    pub const HARSH: Self = Self {
        link_encoder: Some(Encoder::with_bits(17)),
        force: Some(ForceSensor {
            noise_n: 0.2,
            bias_n: PRESET_FORCE_BIAS_N,
            bandwidth_hz: None,
        }),
        ..Self::TYPICAL
    };

    /// The preset called `name` ([`PRESETS`]).
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "ideal" => Some(Self::IDEAL),
            "typical" => Some(Self::TYPICAL),
            "harsh" => Some(Self::HARSH),
            _ => None,
        }
    }

    /// The name of the preset this model is (with any seed), if it is one.
    pub fn preset_name(&self) -> Option<&'static str> {
        PRESETS.into_iter().find(|n| {
            Self::preset(n).is_some_and(|p| {
                Self {
                    seed: self.seed,
                    ..p
                } == *self
            })
        })
    }

    /// Whether the model passes the plant's outputs through unchanged.
    pub fn is_ideal(&self) -> bool {
        Self { seed: 0, ..*self } == Self::IDEAL
    }

    /// A preset name, or a JSON file holding a `SensorConfig` (as in config.json's
    /// `plant.sensors`).
    pub fn from_arg(arg: &str) -> Result<Self, String> {
        if let Some(p) = Self::preset(arg) {
            return Ok(p);
        }
        let path = std::path::Path::new(arg);
        if !path.exists() {
            return Err(format!(
                "`{arg}` is neither a sensor preset ({}) nor a file",
                PRESETS.join(", ")
            ));
        }
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read sensor file {arg}: {e}"))?;
        let cfg: Self =
            serde_json::from_str(&text).map_err(|e| format!("invalid sensor file {arg}: {e}"))?;
        cfg.check().map_err(|e| format!("sensor file {arg}: {e}"))?;
        Ok(cfg)
    }

    /// Ranges: encoders of 8 to 32 bits, noise ≥ 0 and finite, biases finite and within
    /// ±1 rad (angles) or ±100 N (forces), cut-offs positive and below the Nyquist rate of a
    /// 1 ms cycle (500 Hz), delays up to [`MAX_DELAY_CYCLES`]. The message names the key
    /// (`sensors.…`).
    pub fn check(&self) -> Result<(), String> {
        fn finite_in(key: &str, x: f64, lo: f64, hi: f64) -> Result<(), String> {
            if x.is_finite() && (lo..=hi).contains(&x) {
                Ok(())
            } else {
                Err(format!("sensors.{key} = {x} is outside [{lo}, {hi}]"))
            }
        }
        fn cutoff(key: &str, f: Option<f64>) -> Result<(), String> {
            match f {
                Some(f) if !(f.is_finite() && f > 0.0 && f < 500.0) => Err(format!(
                    "sensors.{key} = {f} Hz must be > 0 and below the 500 Hz Nyquist rate of a 1 ms cycle"
                )),
                _ => Ok(()),
            }
        }
        for (name, enc) in [
            ("link_encoder", &self.link_encoder),
            ("motor_encoder", &self.motor_encoder),
        ] {
            if let Some(e) = enc {
                if !(8..=32).contains(&e.bits) {
                    return Err(format!(
                        "sensors.{name}.bits = {} is outside [8, 32]",
                        e.bits
                    ));
                }
                finite_in(&format!("{name}.noise_rad"), e.noise_rad, 0.0, 1.0)?;
                for (j, b) in e.bias_rad.iter().enumerate() {
                    finite_in(&format!("{name}.bias_rad[{j}]"), *b, -1.0, 1.0)?;
                }
            }
        }
        if let Velocity::Difference { cutoff_hz } = self.velocity {
            cutoff("velocity.cutoff_hz", cutoff_hz)?;
        }
        if let Some(f) = &self.force {
            finite_in("force.noise_n", f.noise_n, 0.0, 100.0)?;
            for (j, b) in f.bias_n.iter().enumerate() {
                finite_in(&format!("force.bias_n[{j}]"), *b, -100.0, 100.0)?;
            }
            cutoff("force.bandwidth_hz", f.bandwidth_hz)?;
        }
        if self.delay_cycles > MAX_DELAY_CYCLES {
            return Err(format!(
                "sensors.delay_cycles = {} is above {MAX_DELAY_CYCLES}",
                self.delay_cycles
            ));
        }
        Ok(())
    }
}

/// Coefficient of the discrete first-order low-pass `y ← y + α (x − y)` of cut-off `f_hz` at
/// period `dt_s`: `α = 1 − e^{−2π f dt}` (the exact discretisation of `1/(1 + s/(2π f))` for
/// an input held over the period).
pub fn lowpass_alpha(f_hz: f64, dt_s: f64) -> f64 {
    1.0 - (-TAU * f_hz * dt_s).exp()
}

/// Noise streams of the model's seed, one per channel kind.
const STREAM_LINK: u64 = 1;
const STREAM_MOTOR: u64 = 2;
const STREAM_FORCE: u64 = 3;

/// The sensors of one run: the model and its state (previous angles, filters, delay line).
#[derive(Clone, Debug)]
pub struct Sensors {
    cfg: SensorConfig,
    dt_s: f64,
    ideal: bool,
    rng_link: DrawRng,
    rng_motor: DrawRng,
    rng_force: DrawRng,
    /// Measured angles of the previous cycle (link, motor); `None` before the first.
    prev_angles: Option<([f64; 4], [f64; 4])>,
    /// Velocity filter outputs (link, motor).
    vel: ([f64; 4], [f64; 4]),
    /// Force filter outputs; `None` before the first sample.
    force: Option<[f64; 5]>,
    /// The last `delay_cycles + 1` measured sets, newest at `(head) % len`.
    line: [PlantOutputs; MAX_DELAY_CYCLES as usize + 1],
    taken: u64,
}

impl Sensors {
    /// The sensors of a run at control period `dt_s`.
    pub fn new(cfg: SensorConfig, dt_s: f64) -> Self {
        Self {
            cfg,
            dt_s,
            ideal: cfg.is_ideal(),
            rng_link: DrawRng::new(cfg.seed, STREAM_LINK),
            rng_motor: DrawRng::new(cfg.seed, STREAM_MOTOR),
            rng_force: DrawRng::new(cfg.seed, STREAM_FORCE),
            prev_angles: None,
            vel: ([0.0; 4], [0.0; 4]),
            force: None,
            line: [PlantOutputs::default(); MAX_DELAY_CYCLES as usize + 1],
            taken: 0,
        }
    }

    /// The model.
    pub fn config(&self) -> &SensorConfig {
        &self.cfg
    }

    /// What the sensors read of the plant's outputs `o` this cycle: `o` with its angles,
    /// velocities and forces replaced by their measurements (the other fields, which only
    /// the simulator knows, stay true). Call once per cycle, in order.
    pub fn measure(&mut self, o: &PlantOutputs) -> PlantOutputs {
        if self.ideal {
            return *o;
        }
        let mut m = *o;
        let read = |enc: &Option<Encoder>, rng: &mut DrawRng, true_rad: &[f64; 4]| {
            let Some(e) = enc else { return *true_rad };
            let step = e.step_rad();
            core::array::from_fn(|j| {
                let noisy = true_rad[j] + e.bias_rad[j] + e.noise_rad * rng.normal();
                (noisy / step).round() * step
            })
        };
        m.q_rad = read(&self.cfg.link_encoder, &mut self.rng_link, &o.q_rad);
        m.qm_rad = read(&self.cfg.motor_encoder, &mut self.rng_motor, &o.qm_rad);
        if let Velocity::Difference { cutoff_hz } = self.cfg.velocity {
            let (prev_q, prev_qm) = self.prev_angles.unwrap_or((m.q_rad, m.qm_rad));
            let a = cutoff_hz.map_or(1.0, |f| lowpass_alpha(f, self.dt_s));
            let inv_dt = 1.0 / self.dt_s;
            for j in 0..4 {
                let (dq, dqm) = (
                    (m.q_rad[j] - prev_q[j]) * inv_dt,
                    (m.qm_rad[j] - prev_qm[j]) * inv_dt,
                );
                self.vel.0[j] += a * (dq - self.vel.0[j]);
                self.vel.1[j] += a * (dqm - self.vel.1[j]);
            }
            m.qd_rad_s = self.vel.0;
            m.qmd_rad_s = self.vel.1;
        }
        self.prev_angles = Some((m.q_rad, m.qm_rad));
        if let Some(fs) = &self.cfg.force {
            let true_n = [o.fe_n[0], o.fe_n[1], o.fe_n[2], o.fe_n[3], o.lambda_n];
            let raw: [f64; 5] = core::array::from_fn(|i| {
                true_n[i] + fs.bias_n[i] + fs.noise_n * self.rng_force.normal()
            });
            let y = match (self.force, fs.bandwidth_hz) {
                (Some(mut y), Some(f)) => {
                    let a = lowpass_alpha(f, self.dt_s);
                    for i in 0..5 {
                        y[i] += a * (raw[i] - y[i]);
                    }
                    y
                }
                _ => raw,
            };
            self.force = Some(y);
            m.fe_n = [y[0], y[1], y[2], y[3]];
            m.lambda_n = y[4];
        }
        // The delay line: the set of `delay_cycles` cycles ago (the oldest there is, at first),
        // stamped with this cycle's time.
        let len = self.line.len() as u64;
        self.line[(self.taken % len) as usize] = m;
        let d = u64::from(self.cfg.delay_cycles).min(self.taken);
        let mut out = self.line[((self.taken - d) % len) as usize];
        self.taken += 1;
        out.t_s = o.t_s;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outputs(t_s: f64, q: f64, qm: f64) -> PlantOutputs {
        PlantOutputs {
            t_s,
            q_rad: [q, -q, 2.0 * q, 0.5],
            qd_rad_s: [0.1; 4],
            qm_rad: [qm, -qm, 2.0 * qm, 0.5],
            qmd_rad_s: [0.2; 4],
            fe_n: [1.0, 2.0, 3.0, 4.0],
            lambda_n: 10.0,
            ..PlantOutputs::default()
        }
    }

    #[test]
    fn ideal_passes_every_field_through() {
        let mut s = Sensors::new(SensorConfig::IDEAL, 1e-3);
        let o = outputs(0.3, 0.123_456_789, 0.2);
        assert_eq!(s.measure(&o), o);
    }

    #[test]
    fn encoder_rounds_to_its_step_after_bias() {
        // 10 bits: a step of 2π/1024 = 6.1359e-3 rad. 0.01 rad + 0.002 rad bias = 0.012 rad
        // = 1.956 steps → 2 steps = 1.22718e-2 rad; −0.01 + 0.002 = −0.008 → −1.304 → −1.
        let cfg = SensorConfig {
            link_encoder: Some(Encoder {
                bits: 10,
                noise_rad: 0.0,
                bias_rad: [0.002; 4],
            }),
            ..SensorConfig::IDEAL
        };
        let mut s = Sensors::new(cfg, 1e-3);
        let m = s.measure(&outputs(0.0, 0.01, 0.3));
        let step = TAU / 1024.0;
        assert!((m.q_rad[0] - 2.0 * step).abs() < 1e-15);
        assert!((m.q_rad[1] + step).abs() < 1e-15);
        // 0.02 + 0.002 = 0.022 rad = 3.585 steps → 4.
        assert!((m.q_rad[2] - 4.0 * step).abs() < 1e-15);
        // The motor side and the velocities are untouched.
        assert_eq!(m.qm_rad[0], 0.3);
        assert_eq!(m.qd_rad_s, [0.1; 4]);
    }

    #[test]
    fn velocity_is_the_backward_difference_of_the_rounded_angle() {
        // 12 bits: step 1.53398e-3 rad. Angles 0, 0.004, 0.0041 → 0, 3 steps (0.004/step =
        // 2.608), 3 steps (2.673): velocities 0 (first sample), 3·step/dt = 4.6019 rad/s, 0.
        let cfg = SensorConfig {
            link_encoder: Some(Encoder::with_bits(12)),
            velocity: Velocity::Difference { cutoff_hz: None },
            ..SensorConfig::IDEAL
        };
        let mut s = Sensors::new(cfg, 1e-3);
        let step = TAU / 4096.0;
        let v: Vec<f64> = [0.0, 0.004, 0.0041]
            .iter()
            .enumerate()
            .map(|(k, &q)| s.measure(&outputs(k as f64 * 1e-3, q, 0.0)).qd_rad_s[0])
            .collect();
        assert_eq!(v[0], 0.0);
        assert!((v[1] - 3.0 * step / 1e-3).abs() < 1e-9, "{}", v[1]);
        assert!(v[2].abs() < 1e-12);
        // The motor angles are exact, so their difference is the exact one: 0 here.
        assert_eq!(s.measure(&outputs(3e-3, 0.0041, 0.0)).qmd_rad_s[0], 0.0);
    }

    #[test]
    fn filtered_difference_follows_a_first_order_lag() {
        // A ramp of 1 rad/s through exact angles and a 50 Hz low-pass: after the first sample
        // (v = 0), y_k = 1 − (1 − α)^k, α = 1 − e^{−2π·50·0.001} = 1 − 0.730403 = 0.269597.
        let cfg = SensorConfig {
            velocity: Velocity::Difference {
                cutoff_hz: Some(50.0),
            },
            ..SensorConfig::IDEAL
        };
        let mut s = Sensors::new(cfg, 1e-3);
        let a = 1.0 - (-TAU * 50.0 * 1e-3f64).exp();
        assert!((a - 0.269_597).abs() < 1e-5);
        for k in 0..20 {
            let m = s.measure(&outputs(k as f64 * 1e-3, k as f64 * 1e-3, 0.0));
            let want = 1.0 - (1.0 - a).powi(k);
            assert!(
                (m.qd_rad_s[0] - want).abs() < 1e-9,
                "k {k}: {}",
                m.qd_rad_s[0]
            );
        }
    }

    #[test]
    fn force_noise_has_its_sigma_and_bias() {
        let cfg = SensorConfig {
            force: Some(ForceSensor {
                noise_n: 0.05,
                bias_n: [0.1, -0.1, 0.0, 0.02, -0.05],
                bandwidth_hz: None,
            }),
            ..SensorConfig::IDEAL
        };
        let mut s = Sensors::new(cfg, 1e-3);
        let n = 100_000;
        let (mut s1, mut s2) = ([0.0; 5], [0.0; 5]);
        for k in 0..n {
            let m = s.measure(&outputs(k as f64 * 1e-3, 0.0, 0.0));
            let e = [
                m.fe_n[0] - 1.0,
                m.fe_n[1] - 2.0,
                m.fe_n[2] - 3.0,
                m.fe_n[3] - 4.0,
                m.lambda_n - 10.0,
            ];
            for i in 0..5 {
                s1[i] += e[i];
                s2[i] += e[i] * e[i];
            }
        }
        for i in 0..5 {
            let mean = s1[i] / n as f64;
            let sd = (s2[i] / n as f64 - mean * mean).sqrt();
            // Standard error of the mean 0.05/√n = 1.6e-4 N; of σ about 1.1e-4 N.
            assert!(
                (mean - cfg.force.unwrap().bias_n[i]).abs() < 1e-3,
                "{i}: {mean}"
            );
            assert!((sd - 0.05).abs() < 1e-3, "{i}: {sd}");
        }
    }

    #[test]
    fn force_bandwidth_lowers_the_noise_by_its_analytic_gain() {
        // White noise σ through y ← y + α(x − y): stationary variance σ²·α/(2 − α).
        let cfg = SensorConfig {
            force: Some(ForceSensor {
                noise_n: 1.0,
                bias_n: [0.0; 5],
                bandwidth_hz: Some(20.0),
            }),
            ..SensorConfig::IDEAL
        };
        let a = lowpass_alpha(20.0, 1e-3);
        let want = (a / (2.0 - a)).sqrt();
        let mut s = Sensors::new(cfg, 1e-3);
        let n = 200_000;
        let mut s2 = 0.0;
        for k in 0..n {
            let m = s.measure(&outputs(k as f64 * 1e-3, 0.0, 0.0));
            if k >= 1000 {
                s2 += (m.lambda_n - 10.0).powi(2);
            }
        }
        let sd = (s2 / (n - 1000) as f64).sqrt();
        assert!((sd / want - 1.0).abs() < 0.02, "{sd} vs {want}");
    }

    #[test]
    fn delay_sends_the_set_of_cycles_before_with_this_cycles_time() {
        let cfg = SensorConfig {
            delay_cycles: 2,
            force: Some(ForceSensor {
                noise_n: 0.0,
                bias_n: [0.0; 5],
                bandwidth_hz: None,
            }),
            ..SensorConfig::IDEAL
        };
        let mut s = Sensors::new(cfg, 1e-3);
        let q: Vec<f64> = (0..5)
            .map(|k| {
                let m = s.measure(&outputs(k as f64 * 1e-3, k as f64, 0.0));
                assert_eq!(m.t_s, k as f64 * 1e-3);
                m.q_rad[0]
            })
            .collect();
        assert_eq!(q, [0.0, 0.0, 0.0, 1.0, 2.0]);
    }

    #[test]
    fn noise_is_deterministic_per_seed_and_channel() {
        let run = |cfg: SensorConfig| -> Vec<PlantOutputs> {
            let mut s = Sensors::new(cfg, 1e-3);
            (0..50)
                .map(|k| s.measure(&outputs(k as f64 * 1e-3, 0.1, 0.2)))
                .collect()
        };
        let a = run(SensorConfig::TYPICAL);
        assert_eq!(a, run(SensorConfig::TYPICAL));
        let other_seed = run(SensorConfig {
            seed: 2,
            ..SensorConfig::TYPICAL
        });
        assert_ne!(a, other_seed);
        // More force noise leaves the angles' numbers alone.
        let mut noisier = SensorConfig::TYPICAL;
        noisier.force.as_mut().unwrap().noise_n = 0.3;
        let b = run(noisier);
        assert!(a.iter().zip(&b).all(|(x, y)| x.q_rad == y.q_rad));
        assert!(a.iter().zip(&b).any(|(x, y)| x.lambda_n != y.lambda_n));
    }

    #[test]
    fn preset_bias_is_its_documented_draw() {
        assert_eq!(PRESET_FORCE_BIAS_N, force_bias_draw(1));
        assert!(PRESET_FORCE_BIAS_N
            .iter()
            .all(|b| b.abs() <= PRESET_FORCE_BIAS_MAX_N));
    }

    #[test]
    fn presets_round_trip_and_check() {
        for name in PRESETS {
            let p = SensorConfig::preset(name).unwrap();
            assert_eq!(p.check(), Ok(()));
            assert_eq!(p.preset_name(), Some(name));
            let json = serde_json::to_string(&p).unwrap();
            assert_eq!(serde_json::from_str::<SensorConfig>(&json).unwrap(), p);
        }
        assert!(SensorConfig::IDEAL.is_ideal() && !SensorConfig::TYPICAL.is_ideal());
        let bad = SensorConfig {
            delay_cycles: 9,
            ..SensorConfig::IDEAL
        };
        assert!(bad.check().unwrap_err().contains("sensors.delay_cycles"));
        let bad = SensorConfig {
            velocity: Velocity::Difference {
                cutoff_hz: Some(600.0),
            },
            ..SensorConfig::IDEAL
        };
        assert!(bad.check().unwrap_err().contains("velocity.cutoff_hz"));
        assert!(SensorConfig::from_arg("nonsense")
            .unwrap_err()
            .contains("typical"));
    }
}
