//! The simulator's random numbers: SplitMix64 keyed by (seed, stream index), so a draw of a
//! campaign or a sensor's noise does not depend on which thread runs it or on how many
//! others run.

/// SplitMix64 step.
fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A stream of random numbers: SplitMix64 started from a key that hashes (seed, index).
#[derive(Clone, Debug)]
pub struct DrawRng(u64);

impl DrawRng {
    /// The generator of stream `index` of the family seeded `seed` (a campaign's draw `index`).
    pub fn new(seed: u64, index: u64) -> Self {
        let mut s = seed;
        let mut k = splitmix(&mut s) ^ index;
        Self(splitmix(&mut k))
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        splitmix(&mut self.0)
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// A standard normal number from two uniforms (Box–Muller; 1 − u1 is in (0, 1]).
    pub fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.unit(), self.unit());
        (-2.0 * (1.0 - u1).ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_depend_on_seed_and_index_only() {
        let a: Vec<u64> = (0..4).map(|_| DrawRng::new(1, 5).next_u64()).collect();
        assert!(a.windows(2).all(|w| w[0] == w[1]));
        assert_ne!(DrawRng::new(1, 5).next_u64(), DrawRng::new(1, 6).next_u64());
        assert_ne!(DrawRng::new(1, 5).next_u64(), DrawRng::new(2, 5).next_u64());
    }

    #[test]
    fn normal_has_unit_variance() {
        let mut r = DrawRng::new(7, 0);
        let n = 200_000;
        let (mut s1, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let x = r.normal();
            s1 += x;
            s2 += x * x;
        }
        let mean = s1 / n as f64;
        let var = s2 / n as f64 - mean * mean;
        // Standard errors: 1/√n = 0.0022 for the mean, √(2/n) = 0.0032 for the variance.
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.015, "variance {var}");
    }
}
