//! A histogram of latencies in constant memory: a run of any length keeps its p50/p99 without
//! keeping every sample.

/// Lower edge of the finest bin, µs (below: the first bin).
const LO_US: f64 = 0.1;
/// Ratio of consecutive bin edges: a percentile is reported to within ±0.5 %.
const RATIO: f64 = 1.01;
/// Bins: 0.1 µs · 1.01^2100 ≈ 120 s, far beyond any round trip the link waits for.
const BINS: usize = 2100;

/// Log-spaced latency histogram (bin k ≥ 1 holds (LO·rᵏ⁻¹, LO·rᵏ] µs) and the exact maximum.
#[derive(Clone, Debug)]
pub struct LatencyHist {
    counts: Vec<u64>,
    n: u64,
    max_us: f64,
}

impl Default for LatencyHist {
    fn default() -> Self {
        Self {
            counts: vec![0; BINS],
            n: 0,
            max_us: f64::NAN,
        }
    }
}

impl LatencyHist {
    fn bin(v_us: f64) -> usize {
        if v_us.is_nan() || v_us <= LO_US {
            return 0;
        }
        let k = ((v_us / LO_US).ln() / RATIO.ln()).ceil();
        (k as usize).min(BINS - 1)
    }

    /// One sample, µs.
    pub fn add(&mut self, v_us: f64) {
        self.counts[Self::bin(v_us)] += 1;
        self.n += 1;
        // f64::max ignores a NaN on either side: the first sample replaces the initial NaN.
        self.max_us = self.max_us.max(v_us);
    }

    /// Samples so far.
    pub fn len(&self) -> u64 {
        self.n
    }

    /// No samples yet.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The largest sample (NaN when empty).
    pub fn max_us(&self) -> f64 {
        self.max_us
    }

    /// The fraction of samples above `v_us` (to within a bin, ±1 %; NaN when empty).
    pub fn fraction_above(&self, v_us: f64) -> f64 {
        if self.n == 0 {
            return f64::NAN;
        }
        let above: u64 = self.counts[Self::bin(v_us) + 1..].iter().sum();
        above as f64 / self.n as f64
    }

    /// Nearest-rank percentile `p` ∈ [0, 1], to within half a bin (±0.5 %) of the exact one;
    /// NaN when empty.
    pub fn percentile(&self, p: f64) -> f64 {
        if self.n == 0 {
            return f64::NAN;
        }
        let rank = ((self.n - 1) as f64 * p).round() as u64;
        let mut seen = 0;
        for (k, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen > rank {
                let mid = if k == 0 {
                    LO_US
                } else {
                    LO_US * RATIO.powf(k as f64 - 0.5)
                };
                return mid.min(self.max_us);
            }
        }
        self.max_us
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_within_half_a_percent_of_the_exact_ones() {
        let mut h = LatencyHist::default();
        let mut v = Vec::new();
        let mut x: u64 = 12345;
        for _ in 0..20_000 {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = (x >> 11) as f64 / (1u64 << 53) as f64;
            let s = 20.0 + 500.0 * u * u * u;
            h.add(s);
            v.push(s);
        }
        v.sort_by(f64::total_cmp);
        for p in [0.0, 0.5, 0.99, 1.0] {
            let exact = v[((v.len() - 1) as f64 * p).round() as usize];
            let got = h.percentile(p);
            assert!(
                (got - exact).abs() <= 0.006 * exact,
                "p{p}: {got} vs {exact}"
            );
        }
        assert_eq!(h.max_us(), v[v.len() - 1]);
        let exact = v.iter().filter(|&&x| x > 300.0).count() as f64 / v.len() as f64;
        assert!((h.fraction_above(300.0) - exact).abs() < 0.01, "{exact}");
        assert_eq!(h.fraction_above(1e9), 0.0);
        assert!(LatencyHist::default().percentile(0.5).is_nan());
    }
}
