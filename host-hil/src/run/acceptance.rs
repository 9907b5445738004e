//! The acceptance thresholds of a run, defined once: the closed-loop tests, the fault tests and
//! `hil campaign` all judge metrics (over the settled window t ≥ 5 s of a 20 s run) with these.

use crate::run::session::Metrics;

/// Which side of the bound passes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Bound {
    /// metric ≤ limit passes.
    AtMost,
    /// metric > limit passes (strictly).
    Above,
    /// metric < limit passes (strictly).
    Below,
}

impl Bound {
    /// The comparison as printed: `≤`, `>` or `<`.
    pub fn symbol(self) -> &'static str {
        match self {
            Bound::AtMost => "≤",
            Bound::Above => ">",
            Bound::Below => "<",
        }
    }
}

/// The unit a metric is shown in, and how many of it make one SI unit of the metric (a metric
/// in m shown in mm: 1e3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Unit {
    /// The unit's symbol.
    pub symbol: &'static str,
    /// Display units per SI unit.
    pub per_si: f64,
}

/// Millimetres, for metrics in m.
pub const MM: Unit = Unit {
    symbol: "mm",
    per_si: 1e3,
};
/// Newtons.
pub const N: Unit = Unit {
    symbol: "N",
    per_si: 1.0,
};
/// Newton-metres.
pub const NM: Unit = Unit {
    symbol: "N·m",
    per_si: 1.0,
};
/// Newton-metres per second.
pub const NM_PER_S: Unit = Unit {
    symbol: "N·m/s",
    per_si: 1.0,
};

/// One acceptance threshold on one metric.
#[derive(Clone, Copy, Debug)]
pub struct Threshold {
    /// The metric's name, as in metrics.json.
    pub metric: &'static str,
    /// What the metric is, for people: "max position error".
    pub label: &'static str,
    /// The unit the metric and its limit are shown in.
    pub unit: Unit,
    /// Which side passes.
    pub bound: Bound,
    /// The limit, in the metric's unit.
    pub limit: f64,
    /// Reads the metric.
    pub get: fn(&Metrics) -> f64,
}

/// Every acceptance threshold, in report order.
pub const THRESHOLDS: [Threshold; 5] = [
    Threshold {
        metric: "pos_err_max_m",
        label: "max position error",
        unit: MM,
        bound: Bound::AtMost,
        limit: 1e-3,
        get: |m| m.pos_err_max_m,
    },
    Threshold {
        metric: "contact_force_err_rms_n",
        label: "RMS contact-force error",
        unit: N,
        bound: Bound::AtMost,
        limit: 0.1,
        get: |m| m.contact_force_err_rms_n,
    },
    Threshold {
        metric: "contact_force_err_max_n",
        label: "max contact-force error",
        unit: N,
        bound: Bound::AtMost,
        limit: 1.0,
        get: |m| m.contact_force_err_max_n,
    },
    Threshold {
        metric: "internal_force_err_max_n",
        label: "max internal-force error",
        unit: N,
        bound: Bound::AtMost,
        limit: 1.0,
        get: |m| m.internal_force_err_max_n,
    },
    Threshold {
        metric: "lambda_min_n",
        label: "minimum contact force λ",
        unit: N,
        bound: Bound::Above,
        limit: 0.0,
        get: |m| m.lambda_min_n,
    },
];

/// Largest distance of the object from the constraint line over a run, m. The plant enforces the
/// constraint algebraically, so this bounds rounding (f64 on a 1 m geometry is ~1e-16 m) with
/// room, far below any physical gap; it is a check of the plant, not of the controller, and so
/// not one of [`THRESHOLDS`] (which the campaign reports per threshold).
pub const CONSTRAINT_RESIDUAL_MAX_M: f64 = 1e-9;

/// Largest total variation of the compensated motor torque (`u_tv_nm_per_s`, worst joint) in
/// the default scenario, with ideal and with `typical` sensors, N·m/s: three times the
/// noise-free compensated run of the controller before the sensor model (1 987 N·m/s),
/// rounded. (It replaces a bound relative to the uncompensated run, whose effort fell to a
/// fifth once its command filter was bounded in jerk: docs/results.md, "Effort".)
pub const U_TV_MAX_NM_PER_S: f64 = 6000.0;

/// Largest one-cycle change of any motor torque (`du_max_nm`) in the same runs, as a share of
/// the torque limit.
pub const DU_MAX_FRAC: f64 = 0.5;

/// No motor torque in the same runs reaches this share of the torque limit (`u_peak_nm`).
pub const U_PEAK_FRAC: f64 = 0.9;

/// The effort bounds of a controller whose torque limit is `u_max_nm`, as thresholds (the
/// limits [`U_TV_MAX_NM_PER_S`], [`DU_MAX_FRAC`] and [`U_PEAK_FRAC`] of that limit): what the
/// compensated runs of the default scenario meet. Not part of [`judge`], which the campaign's
/// pass rates count.
pub fn effort_bounds(u_max_nm: f64) -> [Threshold; 3] {
    [
        Threshold {
            metric: "u_tv_nm_per_s",
            label: "total variation of u, worst joint",
            unit: NM_PER_S,
            bound: Bound::AtMost,
            limit: U_TV_MAX_NM_PER_S,
            get: |m| m.u_tv_nm_per_s,
        },
        Threshold {
            metric: "du_max_nm",
            label: "largest one-cycle change of u",
            unit: NM,
            bound: Bound::AtMost,
            limit: DU_MAX_FRAC * u_max_nm,
            get: |m| m.du_max_nm,
        },
        Threshold {
            metric: "u_peak_nm",
            label: "largest motor torque |u|",
            unit: NM,
            bound: Bound::Below,
            limit: U_PEAK_FRAC * u_max_nm,
            get: |m| m.u_peak_nm,
        },
    ]
}

/// Largest drift of a long run (`hil soak`): the last window's metrics, length-matched, within
/// this fraction of the reference window's.
pub const SOAK_DRIFT_MAX: f64 = 0.10;

/// The contact force the lower bound on λ is measured against in [`Threshold::ratio_value`], N
/// (the scenario's λ_d).
pub const LAMBDA_REF_N: f64 = 10.0;

impl Threshold {
    /// The metric passes this threshold (NaN fails).
    pub fn passes_value(&self, v: f64) -> bool {
        match self.bound {
            Bound::AtMost => v <= self.limit,
            Bound::Above => v > self.limit,
            Bound::Below => v < self.limit,
        }
    }

    /// The run's metric passes this threshold.
    pub fn passes(&self, m: &Metrics) -> bool {
        self.passes_value((self.get)(m))
    }

    /// The threshold for people, in its display unit: "max position error ≤ 1 mm".
    pub fn describe(&self) -> String {
        format!("{} {}", self.label, self.describe_limit())
    }

    /// The bound alone, in the display unit: "≤ 1 mm", "> 0 N".
    pub fn describe_limit(&self) -> String {
        format!(
            "{} {} {}",
            self.bound.symbol(),
            crate::run::display::number(self.limit * self.unit.per_si),
            self.unit.symbol
        )
    }

    /// How much of the allowance the value uses: for `≤ limit` (and `< limit`), value / limit; for `> limit`,
    /// (λ_ref − value) / (λ_ref − limit) with λ_ref = [`LAMBDA_REF_N`] (0 at λ_ref, 1 at the
    /// limit). Below 1 passes; exactly 1 passes a `≤` bound and fails the strict `>` bound.
    pub fn ratio_value(&self, v: f64) -> f64 {
        match self.bound {
            Bound::AtMost | Bound::Below => v / self.limit,
            Bound::Above => (LAMBDA_REF_N - v) / (LAMBDA_REF_N - self.limit),
        }
    }
}

/// The verdict on one run.
#[derive(Clone, Debug, PartialEq)]
pub struct Verdict {
    /// Pass per threshold, in [`THRESHOLDS`] order.
    pub per_threshold: [bool; 5],
    /// Ratio per threshold ([`Threshold::ratio_value`]).
    pub ratios: [f64; 5],
    /// The largest ratio (NaN when a metric is NaN).
    pub worst_ratio: f64,
    /// Every threshold passed and the run completed.
    pub pass: bool,
}

/// Judge a run from its metrics; a run that did not complete fails whatever its metrics say.
pub fn judge(m: &Metrics) -> Verdict {
    judge_values(&THRESHOLDS.map(|t| (t.get)(m)), m.completed)
}

/// Judge from the threshold metrics' values (in [`THRESHOLDS`] order) and completion.
pub fn judge_values(values: &[f64; 5], completed: bool) -> Verdict {
    let per_threshold = core::array::from_fn(|i| THRESHOLDS[i].passes_value(values[i]));
    let ratios = core::array::from_fn(|i| THRESHOLDS[i].ratio_value(values[i]));
    let worst_ratio = ratios.iter().copied().fold(f64::NEG_INFINITY, |a, r| {
        if a.is_nan() || r.is_nan() {
            f64::NAN
        } else {
            a.max(r)
        }
    });
    Verdict {
        per_threshold,
        ratios,
        worst_ratio,
        pass: completed && per_threshold.iter().all(|&p| p),
    }
}

/// Check the thresholds, returning the failed ones as "metric value (limit)" for a message.
pub fn failures(m: &Metrics) -> Vec<String> {
    let mut out: Vec<String> = THRESHOLDS
        .iter()
        .filter(|t| !t.passes(m))
        .map(|t| {
            format!(
                "{} = {} (needs {} {})",
                t.metric,
                (t.get)(m),
                t.bound.symbol(),
                t.limit
            )
        })
        .collect();
    if !m.completed {
        out.push(format!(
            "run did not complete: {}",
            m.stop_cause.as_deref().unwrap_or("unknown cause")
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thresholds_and_ratios() {
        let m = Metrics {
            pos_err_max_m: 0.5e-3,
            contact_force_err_rms_n: 0.1,
            contact_force_err_max_n: 0.2,
            internal_force_err_max_n: 0.3,
            lambda_min_n: 5.0,
            completed: true,
            ..Default::default()
        };
        let v = judge(&m);
        assert!(v.pass);
        assert_eq!(v.ratios, [0.5, 1.0, 0.2, 0.3, 0.5]);
        assert_eq!(v.worst_ratio, 1.0);
        let lifted = Metrics {
            lambda_min_n: 0.0,
            ..m.clone()
        };
        let v = judge(&lifted);
        assert!(!v.pass && !v.per_threshold[4] && v.per_threshold[0]);
        assert_eq!(failures(&lifted).len(), 1);
        let stopped = Metrics {
            completed: false,
            ..m
        };
        assert!(!judge(&stopped).pass);
        assert!(judge(&stopped).per_threshold.iter().all(|&p| p));
    }

    #[test]
    fn nan_fails() {
        let v = judge_values(&[f64::NAN, 0.0, 0.0, 0.0, 5.0], true);
        assert!(!v.pass && v.worst_ratio.is_nan());
    }
}
