//! The spread file of a campaign: which factors of the true plant are drawn, from which
//! distribution, as a multiplier of the base value or as an absolute value; and the per-draw
//! random numbers (SplitMix64 keyed by seed and draw index, so a draw does not depend on which
//! thread runs it or on how many draws run).

use crate::sim::plant::PlantConfig;
use anyhow::{bail, Context, Result};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;

/// A distribution of one factor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Dist {
    /// Uniform on [lo, hi].
    Uniform {
        /// Lower end.
        lo: f64,
        /// Upper end.
        hi: f64,
    },
    /// Normal with mean and standard deviation.
    Normal {
        /// Mean.
        mean: f64,
        /// Standard deviation (≥ 0).
        sd: f64,
    },
    /// Always `value`.
    Fixed {
        /// The value.
        value: f64,
    },
}

/// The largest |deviate| of a normal draw: the Box–Muller radius √(−2 ln(1 − u1)) with
/// 1 − u1 ≥ 2⁻⁵³ (53 random bits), i.e. √(106 ln 2) ≈ 8.57.
pub fn normal_reach() -> f64 {
    (106.0 * std::f64::consts::LN_2).sqrt()
}

impl Dist {
    /// The smallest and largest value a draw can take ([`Spread::draw`]'s generator): a
    /// uniform's ends, a normal's mean ± [`normal_reach`] standard deviations.
    pub fn range(&self) -> (f64, f64) {
        match *self {
            Dist::Uniform { lo, hi } => (lo, hi),
            Dist::Normal { mean, sd } => (mean - normal_reach() * sd, mean + normal_reach() * sd),
            Dist::Fixed { value } => (value, value),
        }
    }

    /// The distribution as the spread file writes it.
    fn describe(&self) -> String {
        match *self {
            Dist::Uniform { lo, hi } => format!("uniform lo = {lo}, hi = {hi}"),
            Dist::Normal { mean, sd } => format!(
                "normal mean = {mean}, sd = {sd}, which draws up to ±{:.2} sd",
                normal_reach()
            ),
            Dist::Fixed { value } => format!("fixed value = {value}"),
        }
    }
}

/// How a drawn value acts on the base plant.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// The base value times the drawn value.
    Scale,
    /// The drawn value replaces the base value.
    Absolute,
}

/// One factor's distribution and mode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FactorSpec {
    /// The distribution.
    pub dist: Dist,
    /// Multiplier or absolute value.
    pub mode: Mode,
}

/// A factor of the true plant a campaign can vary.
pub struct Factor {
    /// Its key in the spread file and its column in campaign.csv (value in the plant's unit).
    pub name: &'static str,
    /// What it is.
    pub doc: &'static str,
    /// The plant value it sets (`None` when the plant has no such part, e.g. no hysteresis).
    pub field: fn(&mut PlantConfig) -> Option<&mut f64>,
}

macro_rules! factor {
    ($name:literal, $doc:literal, |$c:ident| $e:expr) => {
        Factor {
            name: $name,
            doc: $doc,
            field: |$c: &mut PlantConfig| $e,
        }
    };
}

/// Every factor, in the order they are drawn and written.
pub const FACTORS: [Factor; 27] = [
    factor!("arm1_m1_kg", "arm 1, link 1 mass", |c| Some(
        &mut c.arms[0].m1_kg
    )),
    factor!("arm1_m2_kg", "arm 1, link 2 mass", |c| Some(
        &mut c.arms[0].m2_kg
    )),
    factor!("arm2_m1_kg", "arm 2, link 1 mass", |c| Some(
        &mut c.arms[1].m1_kg
    )),
    factor!("arm2_m2_kg", "arm 2, link 2 mass", |c| Some(
        &mut c.arms[1].m2_kg
    )),
    factor!("m0_kg", "object mass", |c| Some(&mut c.object.m0_kg)),
    factor!("jm_kg_m2", "motor inertia J_m (all joints)", |c| Some(
        &mut c.jm_kg_m2
    )),
    factor!("km_nm_rad", "joint stiffness K_m (all joints)", |c| Some(
        &mut c.km_nm_rad
    )),
    factor!("hyst_a", "hysteresis a", |c| c
        .hysteresis
        .as_mut()
        .map(|h| &mut h.a)),
    factor!("hyst_b", "hysteresis b", |c| c
        .hysteresis
        .as_mut()
        .map(|h| &mut h.b)),
    factor!("hyst_c", "hysteresis c", |c| c
        .hysteresis
        .as_mut()
        .map(|h| &mut h.c)),
    factor!("dist1_amp_nm", "joint 1 disturbance amplitude", |c| Some(
        &mut c.disturbance.amp_nm[0]
    )),
    factor!("dist2_amp_nm", "joint 2 disturbance amplitude", |c| Some(
        &mut c.disturbance.amp_nm[1]
    )),
    factor!("dist3_amp_nm", "joint 3 disturbance amplitude", |c| Some(
        &mut c.disturbance.amp_nm[2]
    )),
    factor!("dist4_amp_nm", "joint 4 disturbance amplitude", |c| Some(
        &mut c.disturbance.amp_nm[3]
    )),
    factor!("dist1_omega_rad_s", "joint 1 disturbance frequency", |c| {
        Some(&mut c.disturbance.omega_rad_s[0])
    }),
    factor!("dist2_omega_rad_s", "joint 2 disturbance frequency", |c| {
        Some(&mut c.disturbance.omega_rad_s[1])
    }),
    factor!("dist3_omega_rad_s", "joint 3 disturbance frequency", |c| {
        Some(&mut c.disturbance.omega_rad_s[2])
    }),
    factor!("dist4_omega_rad_s", "joint 4 disturbance frequency", |c| {
        Some(&mut c.disturbance.omega_rad_s[3])
    }),
    factor!("x1_0_m", "initial object position x1(0)", |c| Some(
        &mut c.x1_0_m
    )),
    // The sensors' factors act only where the base plant has that sensor model (`--sensors`).
    factor!("link_noise_rad", "link encoder noise σ", |c| c
        .sensors
        .link_encoder
        .as_mut()
        .map(|e| &mut e.noise_rad)),
    factor!("motor_noise_rad", "motor encoder noise σ", |c| c
        .sensors
        .motor_encoder
        .as_mut()
        .map(|e| &mut e.noise_rad)),
    factor!("force_noise_n", "force sensor noise σ", |c| c
        .sensors
        .force
        .as_mut()
        .map(|f| &mut f.noise_n)),
    factor!("force_bias1_n", "bias of the F_e1x sensor", |c| c
        .sensors
        .force
        .as_mut()
        .map(|f| &mut f.bias_n[0])),
    factor!("force_bias2_n", "bias of the F_e1y sensor", |c| c
        .sensors
        .force
        .as_mut()
        .map(|f| &mut f.bias_n[1])),
    factor!("force_bias3_n", "bias of the F_e2x sensor", |c| c
        .sensors
        .force
        .as_mut()
        .map(|f| &mut f.bias_n[2])),
    factor!("force_bias4_n", "bias of the F_e2y sensor", |c| c
        .sensors
        .force
        .as_mut()
        .map(|f| &mut f.bias_n[3])),
    factor!(
        "force_bias5_n",
        "bias of the contact-force (λ) sensor",
        |c| c.sensors.force.as_mut().map(|f| &mut f.bias_n[4])
    ),
];

/// The factors a campaign draws; factors not named keep the base plant's value.
#[derive(Clone, Debug, PartialEq)]
pub struct Spread {
    /// By factor name (only names from [`FACTORS`]).
    pub factors: BTreeMap<String, FactorSpec>,
}

impl Default for Spread {
    /// The default study: masses, J_m, K_m ×U(0.7, 1.3); hysteresis a, b, c ×U(0.8, 1.2);
    /// disturbance amplitudes ×U(0, 2) at U(1.5, 4) rad/s; x1(0) U(0, 0.15) m; with force
    /// sensors, their noise ×U(0.5, 1.5) and biases U(−0.1, 0.1) N.
    fn default() -> Self {
        let u = |lo, hi, mode| FactorSpec {
            dist: Dist::Uniform { lo, hi },
            mode,
        };
        let mut f = BTreeMap::new();
        for n in [
            "arm1_m1_kg",
            "arm1_m2_kg",
            "arm2_m1_kg",
            "arm2_m2_kg",
            "m0_kg",
            "jm_kg_m2",
            "km_nm_rad",
        ] {
            f.insert(n.to_string(), u(0.7, 1.3, Mode::Scale));
        }
        for n in ["hyst_a", "hyst_b", "hyst_c"] {
            f.insert(n.to_string(), u(0.8, 1.2, Mode::Scale));
        }
        for j in 1..=4 {
            f.insert(format!("dist{j}_amp_nm"), u(0.0, 2.0, Mode::Scale));
            f.insert(format!("dist{j}_omega_rad_s"), u(1.5, 4.0, Mode::Absolute));
        }
        f.insert("x1_0_m".into(), u(0.0, 0.15, Mode::Absolute));
        // With a sensor model (`--sensors typical`): force noise ×U(0.5, 1.5) and every force
        // bias drawn within the presets' tolerance.
        f.insert("force_noise_n".into(), u(0.5, 1.5, Mode::Scale));
        let b = crate::sim::sensors::PRESET_FORCE_BIAS_MAX_N;
        for i in 1..=5 {
            f.insert(format!("force_bias{i}_n"), u(-b, b, Mode::Absolute));
        }
        Self { factors: f }
    }
}

fn num(v: &Value, key: &str) -> Result<f64> {
    let x = v
        .as_f64()
        .with_context(|| format!("`{key}` must be a number, got {v}"))?;
    if !x.is_finite() {
        bail!("`{key}` must be finite, got {x}");
    }
    Ok(x)
}

impl Spread {
    /// Read a spread file: `.json` as JSON, anything else as TOML. Errors name the file and
    /// the offending key.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read spread file {}", path.display()))?;
        let is_json = path.extension().is_some_and(|e| e == "json");
        Self::parse(&text, is_json)
            .with_context(|| format!("invalid spread file {}", path.display()))
    }

    /// Parse spread text (JSON or TOML): a table of factor name → `{ dist, mode, ... }` with
    /// `dist = "uniform"` (`lo`, `hi`), `"normal"` (`mean`, `sd`) or `"fixed"` (`value`) and
    /// `mode = "scale"` (multiplier of the base plant's value) or `"absolute"`.
    pub fn parse(text: &str, json: bool) -> Result<Self> {
        let v: Value = if json {
            serde_json::from_str(text).context("not valid JSON")?
        } else {
            let t: toml::Table = toml::from_str(text).context("not valid TOML")?;
            serde_json::to_value(t).context("TOML value")?
        };
        let Value::Object(map) = v else {
            bail!("the top level must be a table of factors");
        };
        let mut factors = BTreeMap::new();
        for (name, spec) in &map {
            if !FACTORS.iter().any(|f| f.name == name) {
                let known: Vec<&str> = FACTORS.iter().map(|f| f.name).collect();
                bail!("unknown factor `{name}` (known: {})", known.join(", "));
            }
            let Value::Object(s) = spec else {
                bail!("`{name}` must be a table like {{ dist = \"uniform\", lo = 0.7, hi = 1.3, mode = \"scale\" }}");
            };
            let key = |k: &str| format!("{name}.{k}");
            let get = |k: &str| -> Result<&Value> {
                s.get(k).with_context(|| format!("`{}` is missing", key(k)))
            };
            let dist_name = get("dist")?
                .as_str()
                .with_context(|| format!("`{}` must be a string", key("dist")))?;
            let allowed: &[&str] = match dist_name {
                "uniform" => &["dist", "mode", "lo", "hi"],
                "normal" => &["dist", "mode", "mean", "sd"],
                "fixed" => &["dist", "mode", "value"],
                other => bail!(
                    "`{}` = \"{other}\": expected \"uniform\", \"normal\" or \"fixed\"",
                    key("dist")
                ),
            };
            for k in s.keys() {
                if !allowed.contains(&k.as_str()) {
                    bail!(
                        "unknown key `{}` (a {dist_name} factor has {})",
                        key(k),
                        allowed.join(", ")
                    );
                }
            }
            let dist = match dist_name {
                "uniform" => {
                    let lo = num(get("lo")?, &key("lo"))?;
                    let hi = num(get("hi")?, &key("hi"))?;
                    if lo > hi {
                        bail!("`{}` = {lo} is above `{}` = {hi}", key("lo"), key("hi"));
                    }
                    Dist::Uniform { lo, hi }
                }
                "normal" => {
                    let mean = num(get("mean")?, &key("mean"))?;
                    let sd = num(get("sd")?, &key("sd"))?;
                    if sd < 0.0 {
                        bail!("`{}` must be ≥ 0, got {sd}", key("sd"));
                    }
                    Dist::Normal { mean, sd }
                }
                _ => Dist::Fixed {
                    value: num(get("value")?, &key("value"))?,
                },
            };
            let mode = match get("mode")?.as_str() {
                Some("scale") => Mode::Scale,
                Some("absolute") => Mode::Absolute,
                _ => bail!(
                    "`{}` must be \"scale\" (multiplier of the base value) or \"absolute\"",
                    key("mode")
                ),
            };
            factors.insert(name.clone(), FactorSpec { dist, mode });
        }
        Ok(Self { factors })
    }

    /// The spread as TOML, one line per factor in [`FACTORS`] order (what `DIR/spread.toml`
    /// holds; `--spread DIR/spread.toml` repeats the campaign).
    pub fn to_toml(&self) -> String {
        let mut s = String::from(
            "# hil campaign spread: factor = { dist, mode, parameters }; docs/campaign.md\n",
        );
        for f in &FACTORS {
            let Some(spec) = self.factors.get(f.name) else {
                continue;
            };
            let mode = match spec.mode {
                Mode::Scale => "scale",
                Mode::Absolute => "absolute",
            };
            let dist = match spec.dist {
                Dist::Uniform { lo, hi } => format!("dist = \"uniform\", lo = {lo:?}, hi = {hi:?}"),
                Dist::Normal { mean, sd } => {
                    format!("dist = \"normal\", mean = {mean:?}, sd = {sd:?}")
                }
                Dist::Fixed { value } => format!("dist = \"fixed\", value = {value:?}"),
            };
            s.push_str(&format!(
                "{} = {{ {dist}, mode = \"{mode}\" }}  # {}\n",
                f.name, f.doc
            ));
        }
        s
    }

    /// Draw `index` of a campaign seeded with `seed`: the true plant and the value of every
    /// factor in it (in [`FACTORS`] order; a factor the plant lacks is NaN). Every factor
    /// consumes the same random numbers whether it is drawn or not, so the draws do not move
    /// when a factor is added to or removed from the spread.
    pub fn draw(&self, base: &PlantConfig, seed: u64, index: u64) -> (PlantConfig, Vec<f64>) {
        let mut rng = DrawRng::new(seed, index);
        let mut plant = *base;
        let mut values = Vec::with_capacity(FACTORS.len());
        for f in &FACTORS {
            let (u1, u2) = (rng.unit(), rng.unit());
            let spec = self.factors.get(f.name);
            match ((f.field)(&mut plant), spec) {
                (Some(field), Some(spec)) => {
                    let x = match spec.dist {
                        Dist::Uniform { lo, hi } => lo + (hi - lo) * u1,
                        Dist::Normal { mean, sd } => {
                            // Box–Muller: u1 in [0, 1) → 1 − u1 in (0, 1].
                            let r = (-2.0 * (1.0 - u1).ln()).sqrt();
                            mean + sd * r * (std::f64::consts::TAU * u2).cos()
                        }
                        Dist::Fixed { value } => value,
                    };
                    *field = match spec.mode {
                        Mode::Scale => *field * x,
                        Mode::Absolute => x,
                    };
                    values.push(*field);
                }
                (Some(field), None) => values.push(*field),
                (None, _) => values.push(f64::NAN),
            }
        }
        (plant, values)
    }
}

pub use crate::sim::rng::DrawRng;

impl Spread {
    /// Reject a spread that can draw a plant `hil run` would reject, before anything runs: for
    /// every factor, both ends of the values it can draw ([`Dist::range`], × the base value in
    /// `scale` mode) are put into the base plant and checked as a config is
    /// (`validate::check_plant`: a mass, stiffness or inertia ≤ 0, ...). For x1(0) also every
    /// point where an arm's reach could end between the two (the ends, and each arm base's
    /// closest approach to the constraint line) must start (`validate::check_plant_start`).
    /// The error names the factor, its distribution, the value and the bound.
    pub fn check(&self, base: &PlantConfig) -> Result<()> {
        for f in &FACTORS {
            let Some(spec) = self.factors.get(f.name) else {
                continue;
            };
            let mut probe = *base;
            let Some(&mut b) = (f.field)(&mut probe) else {
                continue;
            };
            let (lo, hi) = spec.dist.range();
            let (lo, hi) = match spec.mode {
                Mode::Scale => (b * lo, b * hi),
                Mode::Absolute => (lo, hi),
            };
            let mut points = vec![lo.min(hi), lo.max(hi)];
            if f.name == "x1_0_m" {
                points.extend(
                    closest_approach(base)
                        .into_iter()
                        .filter(|x| (lo..=hi).contains(x)),
                );
            }
            let how = match spec.mode {
                Mode::Scale => format!("{}, × the base value {b}", spec.dist.describe()),
                Mode::Absolute => spec.dist.describe(),
            };
            for x in points {
                let mut p = *base;
                if let Some(field) = (f.field)(&mut p) {
                    *field = x;
                }
                let bad = crate::run::validate::check_plant(&p).err().or_else(|| {
                    (f.name == "x1_0_m")
                        .then(|| crate::run::validate::check_plant_start(&p).err())
                        .flatten()
                });
                if let Some(why) = bad {
                    bail!(
                        "spread factor `{}` ({how}) can draw {x}, which no run accepts: {why}",
                        f.name
                    );
                }
            }
        }
        Ok(())
    }
}

/// The x1 at which each arm's base is closest to the constraint line the object moves on
/// (where the distance from an arm's base can pass its smallest reach between two points).
fn closest_approach(p: &PlantConfig) -> Vec<f64> {
    let o = &p.object;
    // The object centre is (x1, ω(x1)), ω linear in x1: ω(x1) = ω(0) + x1 tan α.
    let (c0, t) = (o.omega(0.0), o.alpha_rad.tan());
    p.arms
        .iter()
        .map(|a| (a.base_m[0] - t * (c0 - a.base_m[1])) / (1.0 + t * t))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_round_trips_through_toml() {
        let s = Spread::default();
        assert_eq!(Spread::parse(&s.to_toml(), false).unwrap(), s);
        // Every factor but the encoders' noise (the presets have none to scale).
        assert_eq!(s.factors.len(), FACTORS.len() - 2);
        assert!(!s.factors.contains_key("link_noise_rad"));
    }

    #[test]
    fn draws_depend_on_seed_and_index_only() {
        let s = Spread::default();
        let base = PlantConfig::default();
        let (_, a) = s.draw(&base, 1, 5);
        let (_, b) = s.draw(&base, 1, 5);
        let (_, c) = s.draw(&base, 1, 6);
        let (_, d) = s.draw(&base, 2, 5);
        // Bit for bit (the sensor factors of ideal sensors are NaN).
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a), bits(&b));
        // Ideal sensors: no sensor factor acts.
        assert!(a[19..].iter().all(|x| x.is_nan()));
        // With a sensor model the biases are drawn within their tolerance, the draws before
        // them unchanged.
        let typical = PlantConfig {
            sensors: crate::sim::sensors::SensorConfig::TYPICAL,
            ..base
        };
        let (p, t) = s.draw(&typical, 1, 5);
        assert_eq!(bits(&t[..19]), bits(&a[..19]));
        let bias = p.sensors.force.unwrap().bias_n;
        assert!(bias
            .iter()
            .all(|b| b.abs() <= crate::sim::sensors::PRESET_FORCE_BIAS_MAX_N));
        assert_ne!(bias, crate::sim::sensors::PRESET_FORCE_BIAS_N);
        assert_ne!(a, c);
        assert_ne!(a, d);
        // Within the default ranges.
        assert!((0.7..=1.3).contains(&a[0]) && (0.0..=0.15).contains(&a[18]));
        assert!((1.5..=4.0).contains(&a[14]) && (0.0..=1.0).contains(&a[10]));
    }
}
