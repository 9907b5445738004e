//! Elementary functions in pure f32 (no f64 anywhere, no `unsafe`): the transcendentals of
//! `impl Real for f32`, i.e. of the controller on the host and on the Cortex-M4F alike.
//!
//! Why not the `libm` crate: its f32 functions (ports of musl) reduce and evaluate in f64, and
//! the M4F has no double-precision FPU, so every f64 operation is a soft-float call (the
//! costs of both: docs/firmware.md). These use f32 and integer arithmetic only.
//!
//! Every function is the same code on every target, and `+ − × ÷ √` are IEEE-exact everywhere
//! (rustc never contracts `a * b + c` into an FMA), so results are bit-identical on the host and
//! the MCU.
//!
//! # Method and ranges
//!
//! | function | fast path (documented range) | outside it | max error (asserted) |
//! |---|---|---|---|
//! | [`sincos`], [`sin`], [`cos`], [`tan`] | 2^-12 ≤ \|x\| ≤ 800 (k = round(x·2/π) ≤ 509): Cody–Waite, π/2 in four f32 parts | \|x\| < 2^-12: x (sin, tan), 1 (cos); above 800: exact Payne–Hanek reduction in integers; ±∞, NaN → NaN | 2.5 ulp (sin), 3 ulp (cos), 3.5 ulp (tan) |
//! | [`exp`] | \|x\| ≤ 87 (the hysteresis needs about [−30, 5]): Cody–Waite with ln 2 in two parts | +∞ above 88.72, gradual underflow to 0 below −87.3 | 1 ulp |
//! | [`ln`] | every positive normal x | subnormals rescaled; 0 → −∞, x < 0 → NaN, +∞ → +∞ | 1 ulp |
//! | [`atan2`] | every finite (y, x) | C99 Annex F special values (±0, ±∞) | 2 ulp |
//! | [`acos`] | \|x\| ≤ 1 | NaN outside | 1.5 ulp |
//!
//! "ulp" is the spacing of f32 at the exact result (2^(e−23) for a result in [2^e, 2^(e+1))),
//! measured against the f64 std functions on dense grids, near every multiple of π/2, and on
//! every f32 of the fast ranges (`exhaustive_fast_ranges`, run once: sin 2.39, cos 2.84,
//! tan 3.47, exp 0.98, ln 0.87, acos 1.14 ulp; atan2 1.85 ulp on its grid).
//!
//! Where the error comes from: the kernels are good to ≤ 0.4·2^-24 and the reduction is exact
//! near multiples of π/2, but the reduced argument r is one f32 that can carry two roundings
//! (½ ulp each) for larger |r|; when sin r falls into the binade below r's, or through tan's
//! slope, that shows as 2–3.5 ulp of the result. Carrying r's rounding error into the kernels (a double-f32 r) would
//! give ≤ 1 ulp for about 13 more instructions per call; the controller does not need it: its
//! angles arrive quantised to 1e-6 rad, 4–8 ulp at |q| ≈ π.
//!
//! The kernels are minimax polynomials (relative error weight) on the reduced intervals; the
//! coefficients and every reduction constant come from `ctrl-core/tools/fit_fmath.py` (Remez
//! exchange in mpmath, 50 digits, coefficients rounded to the nearest f32), which prints them
//! exactly as they appear here, with their bit patterns and the fit error.

use core::f32::consts::{FRAC_2_PI, FRAC_PI_2, FRAC_PI_4, LOG2_E, PI, SQRT_2};

// ---- reduction constants (tools/fit_fmath.py) ----

/// 1.5·2^23: `(v + M) − M` rounds |v| < 2^22 to the nearest integer (ties to even).
const ROUND_MAGIC: f32 = 12_582_912.0;

/// π/2 = PIO2_1 + PIO2_2 + PIO2_3 + PIO2_4 + 9.5e-23. The first three have 15 significant bits,
/// so k·PIO2_i is exact for |k| ≤ 511 (9 bits); PIO2_4 is the rest rounded to f32.
const PIO2_1: f32 = 1.5707397; // 0x3fc90e00
const PIO2_2: f32 = 5.657971e-05; // 0x386d5000
const PIO2_3: f32 = 9.920882e-10; // 0x30885a00
const PIO2_4: f32 = 5.390303e-15; // 0x27c234c5

/// Largest |x| of the Cody–Waite reduction: round(800·2/π) = 509 ≤ 511.
const PIO2_FAST_MAX: f32 = 800.0;

/// 2/π, 256 bits after the binary point (the Payne–Hanek table; fdlibm's `ipio2` has the same
/// digits in 24-bit groups).
const TWO_OVER_PI: [u32; 8] = [
    0xa2f9836e, 0x4e441529, 0xfc2757d1, 0xf534ddc0, 0xdb629599, 0x3c439041, 0xfe5163ab, 0xdebbc561,
];

/// π/2 · 2^63, rounded to the nearest integer.
const PIO2_Q63: u64 = 0xc90fdaa22168c235;

/// π, π/2, π/4, 3π/4 as the nearest f32 (`core` constants: 0x40490fdb, 0x3fc90fdb, 0x3f490fdb) plus
/// the rest rounded to f32, for results like π/2 − a with one rounding.
const PI_HI: f32 = PI;
const PI_LO: f32 = -8.742278e-8; // 0xb3bbbd2e
const PI_2_HI: f32 = FRAC_PI_2;
const PI_2_LO: f32 = -4.371139e-8; // 0xb33bbd2e
const PI_4_HI: f32 = FRAC_PI_4;
const PI_4_LO: f32 = -2.1855694e-8; // 0xb2bbbd2e
const PI_3_4_HI: f32 = 2.3561945; // 0x4016cbe4
const PI_3_4_LO: f32 = -5.9624403e-9; // 0xb1ccde2e

/// ln 2 = LN2_HI + LN2_LO + 1.6e-12; LN2_HI = 355/512 has 9 significant bits, so k·LN2_HI is
/// exact for |k| < 2^15 (Cody and Waite's split, as in Cephes).
const LN2_HI: f32 = 0.6933594; // 0x3f318000
const LN2_LO: f32 = -0.00021219444; // 0xb95e8083

/// tan(π/8) rounded to f32: the atan reduction threshold.
const TAN_PI_8: f32 = 0.41421357; // 0x3ed413cd

// ---- kernels: minimax polynomials (tools/fit_fmath.py) ----
// Errors are relative, in units of 2^-24, of the whole kernel with the f32 coefficients.

// sin r = r + r³·S(r²), r² ∈ [0, (π/4·(1 + 1e-4))²]: 0.137.
const SIN_0: f32 = -0.16666655; // 0xbe2aaaa3
const SIN_1: f32 = 0.00833216; // 0x3c08839d
const SIN_2: f32 = -0.00019515218; // 0xb94ca1c4
                                   // cos r = 1 − r²/2 + r⁴·C(r²), same interval: 0.0026.
const COS_0: f32 = 0.041666646; // 0x3d2aaaa5
const COS_1: f32 = -0.0013887315; // 0xbab60619
const COS_2: f32 = 2.4433082e-05; // 0x37ccf5a5
                                  // tan r = r + r³·T(r²), same interval: 0.368.
const TAN_0: f32 = 0.33333156; // 0x3eaaaa6f
const TAN_1: f32 = 0.13338807; // 0x3e0896e2
const TAN_2: f32 = 0.053410646; // 0x3d5ac51f
const TAN_3: f32 = 0.024432441; // 0x3cc8268b
const TAN_4: f32 = 0.0031161644; // 0x3b4c3890
const TAN_5: f32 = 0.009387659; // 0x3c19ceb2
                                // eʳ = 1 + r + r²·E(r), r ∈ ±ln2/2·1.01: 0.080.
const EXP_0: f32 = 0.49999994; // 0x3efffffe
const EXP_1: f32 = 0.16666515; // 0x3e2aaa45
const EXP_2: f32 = 0.041668456; // 0x3d2aac8b
const EXP_3: f32 = 0.008369419; // 0x3c091fe3
const EXP_4: f32 = 0.0013813145; // 0x3ab50d39
                                 // ln(1 + f) = f − f²/2 + f³·L(f), f ∈ [√½ − 1, √2 − 1]·1.0001: 0.122.
const LOG_0: f32 = 0.3333333; // 0x3eaaaaaa
const LOG_1: f32 = -0.25000823; // 0xbe800114
const LOG_2: f32 = 0.20001228; // 0x3e4cd005
const LOG_3: f32 = -0.16623336; // 0xbe2a3914
const LOG_4: f32 = 0.14201719; // 0x3e116cf4
const LOG_5: f32 = -0.13160364; // 0xbe06c31b
const LOG_6: f32 = 0.12761962; // 0x3e02aeb8
const LOG_7: f32 = -0.07634487; // 0xbd9c5ab3
                                // atan t = t + t³·A(t²), t² ∈ [0, tan²(π/8)·1.0001]: 0.047.
const ATAN_0: f32 = -0.33333316; // 0xbeaaaaa5
const ATAN_1: f32 = 0.19998471; // 0x3e4cc8cb
const ATAN_2: f32 = -0.14243522; // 0xbe11da8a
const ATAN_3: f32 = 0.10593727; // 0x3dd8f5a4
const ATAN_4: f32 = -0.06077991; // 0xbd78f45b
                                 // asin s = s + s³·P(s²), s² ∈ [0, 1/4]: 0.098.
const ASIN_0: f32 = 0.16666752; // 0x3e2aaae4
const ASIN_1: f32 = 0.074952975; // 0x3d9980f2
const ASIN_2: f32 = 0.045470376; // 0x3d3a3f25
const ASIN_3: f32 = 0.024179513; // 0x3cc6141d
const ASIN_4: f32 = 0.04216631; // 0x3d2cb695

// ---- helpers ----

#[inline(always)]
fn fabs(x: f32) -> f32 {
    f32::from_bits(x.to_bits() & 0x7fff_ffff)
}

#[inline(always)]
fn sign_bit(x: f32) -> bool {
    x.to_bits() >> 31 != 0
}

/// |a| with the sign of `s`.
#[inline(always)]
fn with_sign_of(a: f32, s: f32) -> f32 {
    f32::from_bits((a.to_bits() & 0x7fff_ffff) | (s.to_bits() & 0x8000_0000))
}

/// 2^n for −126 ≤ n ≤ 127 (exact).
#[inline(always)]
fn pow2(n: i32) -> f32 {
    f32::from_bits(((n + 127) as u32) << 23)
}

/// The nearest integer to `v`, |v| < 2^22, as an f32.
#[inline(always)]
fn round_small(v: f32) -> f32 {
    (v + ROUND_MAGIC) - ROUND_MAGIC
}

// ---- argument reduction modulo π/2 ----

/// Bit pattern of 2^-12: below it sin x and tan x round to x and cos x to 1.
const TINY_BITS: u32 = 0x3980_0000;
const FAST_MAX_BITS: u32 = PIO2_FAST_MAX.to_bits();

/// Whether |x| (bits `ix`, sign cleared) is in [2^-12, 800]: one subtraction and one unsigned
/// compare. NaN and ±∞ are not.
#[inline(always)]
fn in_fast_range(ix: u32) -> bool {
    ix.wrapping_sub(TINY_BITS) <= FAST_MAX_BITS - TINY_BITS
}

/// `(k, r)` with x = k·π/2 + r, |r| ≤ π/4 (a hair more when k is off by one at a half-way
/// point), for 2^-12 ≤ |x| ≤ 800; only k mod 4 is used.
///
/// Cody–Waite: k·PIO2_1..3 are exact and so is x − k·PIO2_1 (Sterbenz). Every later difference
/// is exact while it is small, so r near a multiple of π/2 keeps its relative accuracy (the last
/// part and the rounding of k·PIO2_4 add ≲ 2^-58 absolute). For larger r each of the last
/// steps rounds r to the nearest f32 (up to 2 × ½ ulp of r in all).
#[inline(always)]
fn rem_pio2_fast(x: f32) -> (i32, f32) {
    let k = round_small(x * FRAC_2_PI);
    let r = (((x - k * PIO2_1) - k * PIO2_2) - k * PIO2_3) - k * PIO2_4;
    (k as i32, r)
}

/// 96 bits of 2/π starting with bit `p` after the binary point (bit 1 is the first; bits at
/// p ≤ 0 are zero), in the low 96 bits of the result, first bit most significant.
fn two_over_pi_bits(p: i32) -> u128 {
    if p < 1 {
        let sh = (1 - p) as u32;
        return if sh >= 96 {
            0
        } else {
            two_over_pi_bits(1) >> sh
        };
    }
    let q = (p - 1) as usize;
    let (w, sh) = (q / 32, q % 32);
    // p ≤ 104 for every finite f32, so w + 3 ≤ 6: the table covers it (get() keeps this panic-free).
    let word = |i: usize| u128::from(TWO_OVER_PI.get(i).copied().unwrap_or(0));
    let x = (word(w) << 96) | (word(w + 1) << 64) | (word(w + 2) << 32) | word(w + 3);
    (x << sh) >> 32
}

/// Payne–Hanek reduction in integer arithmetic, for |x| ≥ 1 (used above [`PIO2_FAST_MAX`];
/// NaN and ±∞ give r = NaN):
/// x = m·2^e exactly, and x·2/π mod 4 = (m·W mod 2^96)/2^94 where W is 96 bits of 2/π starting
/// at bit e − 1; the neglected bits add < 2^-70 (the closest an f32 comes to a multiple of π/2
/// is far above that). r is rounded to f32 once from a 64-bit product.
#[cold]
#[inline(never)]
fn rem_pio2_large(x: f32) -> (i32, f32) {
    let ix = x.to_bits() & 0x7fff_ffff;
    if ix >= 0x7f80_0000 {
        return (0, f32::NAN); // ±∞ → NaN (domain error), NaN → NaN
    }
    let exp = (ix >> 23) as i32;
    let (m, e) = if exp == 0 {
        (ix, -149)
    } else {
        ((ix & 0x007f_ffff) | 0x0080_0000, exp - 150)
    };
    let w = two_over_pi_bits(e - 1);
    let f = (u128::from(m) * w) & ((1u128 << 96) - 1); // Q2.94: quadrant and fraction
    let mut q = (f >> 94) as i32;
    let mut fr = f & ((1u128 << 94) - 1);
    let neg = fr >= 1u128 << 93;
    if neg {
        q += 1;
        fr = (1u128 << 94) - fr;
    }
    let r = if fr == 0 {
        0.0
    } else {
        // |r| = fr·2^-94·π/2 = hi·PIO2_Q63·2^(−93−lz) with hi the top 64 bits of fr.
        let lz = fr.leading_zeros(); // ≥ 35
        let hi = ((fr << lz) >> 64) as u64;
        let top = ((u128::from(hi) * u128::from(PIO2_Q63)) >> 64) as u64; // ≥ 2^62
        (top as f32) * pow2(-64) * pow2(35 - lz as i32)
    };
    let r = if neg { -r } else { r };
    if sign_bit(x) {
        (-q, -r)
    } else {
        (q, r)
    }
}

// ---- kernels ----

#[inline(always)]
fn sin_k(r: f32) -> f32 {
    let t = r * r;
    r + r * t * (SIN_0 + t * (SIN_1 + t * SIN_2))
}

#[inline(always)]
fn cos_k(r: f32) -> f32 {
    let t = r * r;
    let hz = 0.5 * t;
    let w = 1.0 - hz;
    // fdlibm's __cos: ((1 − w) − hz) is the rounding error of w, exactly (Sterbenz).
    w + (((1.0 - w) - hz) + t * t * (COS_0 + t * (COS_1 + t * COS_2)))
}

#[inline(always)]
fn tan_k(r: f32) -> f32 {
    let t = r * r;
    r + r * t * (TAN_0 + t * (TAN_1 + t * (TAN_2 + t * (TAN_3 + t * (TAN_4 + t * TAN_5)))))
}

#[inline(always)]
fn exp_k(r: f32) -> f32 {
    let p = EXP_0 + r * (EXP_1 + r * (EXP_2 + r * (EXP_3 + r * EXP_4)));
    1.0 + (r + r * r * p)
}

/// asin s for s² = z ≤ 1/4.
#[inline(always)]
fn asin_k(s: f32, z: f32) -> f32 {
    s + s * z * (ASIN_0 + z * (ASIN_1 + z * (ASIN_2 + z * (ASIN_3 + z * ASIN_4))))
}

// ---- public functions ----

/// (sin x, cos x). Fast for 2^-12 ≤ |x| ≤ 800; exact reduction beyond; NaN for NaN and ±∞.
#[inline]
pub fn sincos(x: f32) -> (f32, f32) {
    let ix = x.to_bits() & 0x7fff_ffff;
    let (k, r) = if in_fast_range(ix) {
        rem_pio2_fast(x)
    } else if ix < TINY_BITS {
        return (x, 1.0);
    } else {
        rem_pio2_large(x)
    };
    let (s, c) = (sin_k(r), cos_k(r));
    match k & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// sin x (see [`sincos`]).
#[inline]
pub fn sin(x: f32) -> f32 {
    let ix = x.to_bits() & 0x7fff_ffff;
    let (k, r) = if in_fast_range(ix) {
        rem_pio2_fast(x)
    } else if ix < TINY_BITS {
        return x;
    } else {
        rem_pio2_large(x)
    };
    match k & 3 {
        0 => sin_k(r),
        1 => cos_k(r),
        2 => -sin_k(r),
        _ => -cos_k(r),
    }
}

/// cos x (see [`sincos`]).
#[inline]
pub fn cos(x: f32) -> f32 {
    let ix = x.to_bits() & 0x7fff_ffff;
    let (k, r) = if in_fast_range(ix) {
        rem_pio2_fast(x)
    } else if ix < TINY_BITS {
        return 1.0;
    } else {
        rem_pio2_large(x)
    };
    match k & 3 {
        0 => cos_k(r),
        1 => -sin_k(r),
        2 => -cos_k(r),
        _ => sin_k(r),
    }
}

/// tan x (see [`sincos`]); in odd quadrants −1/tan r.
#[inline]
pub fn tan(x: f32) -> f32 {
    let ix = x.to_bits() & 0x7fff_ffff;
    let (k, r) = if in_fast_range(ix) {
        rem_pio2_fast(x)
    } else if ix < TINY_BITS {
        return x;
    } else {
        rem_pio2_large(x)
    };
    let t = tan_k(r);
    if k & 1 == 0 {
        t
    } else {
        -1.0 / t
    }
}

/// eˣ. Fast for |x| ≤ 87; +∞ above 88.72, gradual underflow to 0 below −87.3, NaN → NaN.
#[inline]
pub fn exp(x: f32) -> f32 {
    if fabs(x) <= 87.0 {
        // |k| ≤ 126: k·LN2_HI and x − k·LN2_HI are exact; 2^k is a normal number.
        let k = round_small(x * LOG2_E);
        let r = (x - k * LN2_HI) - k * LN2_LO;
        exp_k(r) * pow2(k as i32)
    } else {
        exp_large(x)
    }
}

#[cold]
#[inline(never)]
fn exp_large(x: f32) -> f32 {
    if x.is_nan() {
        return x + x;
    }
    if x > 89.0 {
        return f32::INFINITY;
    }
    if x < -104.0 {
        return 0.0; // e^-104 < 2^-150, half the smallest subnormal
    }
    let kf = round_small(x * LOG2_E); // |k| ≤ 150
    let r = (x - kf * LN2_HI) - kf * LN2_LO;
    let k = kf as i32;
    let k1 = k / 2;
    // p·2^k1 is exact; the second scaling rounds once (into the subnormals, or to +∞).
    exp_k(r) * pow2(k1) * pow2(k - k1)
}

/// ln x. 0 → −∞, x < 0 → NaN, +∞ → +∞, NaN → NaN; subnormals are exact inputs too.
#[inline]
pub fn ln(x: f32) -> f32 {
    let mut ix = x.to_bits();
    let mut e: i32 = -127;
    if !(0x0080_0000..0x7f80_0000).contains(&ix) {
        if ix & 0x7fff_ffff == 0 {
            return f32::NEG_INFINITY;
        }
        if x.is_nan() || ix == 0x7f80_0000 {
            return x + x;
        }
        if sign_bit(x) {
            return f32::NAN;
        }
        // Positive subnormal: scale by 2^25 (exact).
        ix = (x * 33_554_432.0).to_bits();
        e -= 25;
    }
    e += (ix >> 23) as i32;
    // m ∈ [√½, √2): f = m − 1 is exact (Sterbenz).
    let mut mb = (ix & 0x007f_ffff) | 0x3f80_0000;
    if mb > SQRT_2.to_bits() {
        mb -= 0x0080_0000;
        e += 1;
    }
    let f = f32::from_bits(mb) - 1.0;
    let ef = e as f32;
    let t = f * f;
    let l = LOG_0
        + f * (LOG_1
            + f * (LOG_2 + f * (LOG_3 + f * (LOG_4 + f * (LOG_5 + f * (LOG_6 + f * LOG_7))))));
    // Cephes logf's order: small terms first, e·LN2_HI (exact) last.
    let y = f * t * l + ef * LN2_LO;
    let y = y - 0.5 * t;
    (f + y) + ef * LN2_HI
}

/// atan2(y, x) ∈ [−π, π], with the C99 Annex F special values (signed zeros, infinities);
/// NaN if either argument is NaN.
pub fn atan2(y: f32, x: f32) -> f32 {
    if x.is_nan() || y.is_nan() {
        return x + y;
    }
    let (ax, ay) = (fabs(x), fabs(y));
    let x_neg = sign_bit(x);
    let a = if ay == 0.0 {
        if x_neg {
            PI_HI
        } else {
            0.0
        }
    } else if ax == f32::INFINITY {
        match (ay == f32::INFINITY, x_neg) {
            (true, false) => PI_4_HI,
            (true, true) => PI_3_4_HI,
            (false, false) => 0.0,
            (false, true) => PI_HI,
        }
    } else if ay == f32::INFINITY || ax == 0.0 {
        PI_2_HI
    } else {
        // With n ≤ d the smaller and larger of |y|, |x|: atan(n/d) = b + v + c with
        //   b = 0,   v = n/d                  for n/d ≤ tan(π/8),
        //   b = π/4, v = (n − d)/(n + d)      otherwise (one division either way; n − d is
        //                                     exact when n ≥ d/2),
        // c = v³·A(v²). The angle is then B ± (v + c) with B ∈ {0, π/4, π/2, 3π/4, π} from b,
        // the swap and the sign of x, summed as (B_hi ± v) + (B_lo ± c).
        let swap = ay > ax;
        let (n, d) = if swap { (ax, ay) } else { (ay, ax) };
        let reduce = n > TAN_PI_8 * d;
        let v = if reduce {
            // Scale (exactly) so that n + d cannot overflow.
            let (n, d) = if d > 1e38 {
                (n * 0.25, d * 0.25)
            } else {
                (n, d)
            };
            (n - d) / (n + d)
        } else {
            n / d
        };
        let w = v * v;
        let c = v * w * (ATAN_0 + w * (ATAN_1 + w * (ATAN_2 + w * (ATAN_3 + w * ATAN_4))));
        let (b_hi, b_lo, neg) = match (reduce, swap, x_neg) {
            (false, false, false) => (0.0, 0.0, false),
            (true, false, false) => (PI_4_HI, PI_4_LO, false),
            (false, true, false) => (PI_2_HI, PI_2_LO, true),
            (true, true, false) => (PI_4_HI, PI_4_LO, true),
            (false, false, true) => (PI_HI, PI_LO, true),
            (true, false, true) => (PI_3_4_HI, PI_3_4_LO, true),
            (false, true, true) => (PI_2_HI, PI_2_LO, false),
            (true, true, true) => (PI_3_4_HI, PI_3_4_LO, false),
        };
        if neg {
            (b_hi - v) + (b_lo - c)
        } else {
            (b_hi + v) + (b_lo + c)
        }
    };
    with_sign_of(a, y)
}

/// arccos x ∈ [0, π] for |x| ≤ 1, NaN otherwise.
pub fn acos(x: f32) -> f32 {
    let ax = fabs(x);
    if ax > 1.0 || x.is_nan() {
        return f32::NAN;
    }
    if ax <= 0.5 {
        return PI_2_HI + (PI_2_LO - asin_k(x, x * x));
    }
    // acos |x| = 2·asin √((1 − |x|)/2); 1 − |x| is exact. sqrtf is IEEE-exact on every target
    // (the `libm` crate's integer algorithm, or the SSE instruction on x86).
    let z = (1.0 - ax) * 0.5;
    let a = 2.0 * asin_k(libm::sqrtf(z), z);
    if sign_bit(x) {
        PI_HI + (PI_LO - a)
    } else {
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// |got − want| in f32 ulps of `want` (2^(e−23) for want in [2^e, 2^(e+1)), e ≥ −126).
    fn ulps(got: f32, want: f64) -> f64 {
        if got.is_nan() || want.is_nan() {
            return if got.is_nan() && want.is_nan() {
                0.0
            } else {
                f64::INFINITY
            };
        }
        let e = ((want.to_bits() >> 52) & 0x7ff) as i32 - 1023;
        let ulp = 2f64.powi(e.max(-126) - 23);
        (f64::from(got) - want).abs() / ulp
    }

    /// Every `stride`-th f32 in [lo, hi] (both ≥ 0), by bit pattern, and its negative.
    fn floats(lo: f32, hi: f32, stride: u32) -> impl Iterator<Item = f32> {
        (lo.to_bits()..=hi.to_bits())
            .step_by(stride as usize)
            .map(f32::from_bits)
            .flat_map(|x| [x, -x])
    }

    /// The f32s within `n` ulps of k·π/2 for every k with |k·π/2| ≤ lim (the near-zeros of sin,
    /// cos and tan, where an inexact reduction would show).
    fn near_multiples_of_pio2(lim: f64, n: i32) -> Vec<f32> {
        let mut v = Vec::new();
        let kmax = (lim / core::f64::consts::FRAC_PI_2) as i64;
        for k in 1..=kmax {
            let c = (k as f64 * core::f64::consts::FRAC_PI_2) as f32;
            for d in -n..=n {
                let x = f32::from_bits((c.to_bits() as i32 + d) as u32);
                v.push(x);
                v.push(-x);
            }
        }
        v
    }

    struct Worst {
        name: &'static str,
        ulps: f64,
        at: f32,
    }
    impl Worst {
        fn new(name: &'static str) -> Self {
            Self {
                name,
                ulps: 0.0,
                at: 0.0,
            }
        }
        fn add(&mut self, x: f32, got: f32, want: f64) {
            let u = ulps(got, want);
            if u > self.ulps || u.is_nan() {
                self.ulps = u;
                self.at = x;
            }
        }
        fn check(&self, bound: f64) {
            eprintln!("{}: max {:.3} ulp at {:e}", self.name, self.ulps, self.at);
            assert!(
                self.ulps <= bound,
                "{}: {} ulp at {:e} (bound {bound})",
                self.name,
                self.ulps,
                self.at
            );
        }
    }

    #[test]
    fn constants_are_the_fitted_ones() {
        // The `core` constants stand for the script's nearest-f32 values.
        assert_eq!(PI_HI.to_bits(), 0x40490fdb);
        assert_eq!(PI_2_HI.to_bits(), 0x3fc90fdb);
        assert_eq!(PI_4_HI.to_bits(), 0x3f490fdb);
        assert_eq!(FRAC_2_PI.to_bits(), 0x3f22f983);
        assert_eq!(LOG2_E.to_bits(), 0x3fb8aa3b);
        assert_eq!(SQRT_2.to_bits(), 0x3fb504f3);
        // The Cody–Waite parts: 15 significant bits, and they add up to π/2.
        for p in [PIO2_1, PIO2_2, PIO2_3] {
            assert_eq!(p.to_bits() & 0x1ff, 0, "{p:e} has more than 15 bits");
        }
        let sum = f64::from(PIO2_1) + f64::from(PIO2_2) + f64::from(PIO2_3) + f64::from(PIO2_4);
        assert!((sum - core::f64::consts::FRAC_PI_2).abs() < 1e-16);
        assert_eq!(LN2_HI.to_bits() & 0x7fff, 0);
        assert!((f64::from(LN2_HI) + f64::from(LN2_LO) - core::f64::consts::LN_2).abs() < 2e-12);
        // The table: 2/π to 2^-64 from its first two words.
        let hi = (u64::from(TWO_OVER_PI[0]) << 32) | u64::from(TWO_OVER_PI[1]);
        assert!((hi as f64 / 2f64.powi(64) - core::f64::consts::FRAC_2_PI).abs() < 1e-16);
        assert!((PIO2_Q63 as f64 / 2f64.powi(63) - core::f64::consts::FRAC_PI_2).abs() < 1e-16);
    }

    #[test]
    fn sin_cos_tan_on_dense_grids() {
        let (mut s, mut c, mut sc, mut t) = (
            Worst::new("sin"),
            Worst::new("cos"),
            Worst::new("sincos"),
            Worst::new("tan"),
        );
        let mut xs: Vec<f32> = floats(1e-30, 800.0, 1013).collect();
        xs.extend(near_multiples_of_pio2(800.0, 3));
        // Beyond the fast path: the integer reduction.
        xs.extend(floats(800.0, 1e38, 100_003));
        xs.extend(
            near_multiples_of_pio2(2e4, 1)
                .iter()
                .filter(|x| x.abs() > 800.0),
        );
        for &x in &xs {
            let xd = f64::from(x);
            let (sv, cv) = sincos(x);
            s.add(x, sin(x), xd.sin());
            c.add(x, cos(x), xd.cos());
            sc.add(x, sv, xd.sin());
            sc.add(x, cv, xd.cos());
            assert_eq!(
                (sv.to_bits(), cv.to_bits()),
                (sin(x).to_bits(), cos(x).to_bits())
            );
            t.add(x, tan(x), xd.tan());
        }
        s.check(2.5);
        c.check(3.0);
        sc.check(3.0);
        t.check(3.5);
    }

    #[test]
    fn both_reductions_agree_where_they_overlap() {
        // [1, 800]: the Cody–Waite path against the integer one (|Δr| ≤ 1 ulp of r, same k).
        let mut worst = 0.0f64;
        for x in floats(1.0, 800.0, 211).chain(near_multiples_of_pio2(800.0, 2)) {
            if x.abs() < 1.0 {
                continue;
            }
            let (k1, r1) = rem_pio2_fast(x);
            let (k2, r2) = rem_pio2_large(x);
            let exact = f64::from(x) - f64::from(k1) * core::f64::consts::FRAC_PI_2;
            if (k1 - k2) & 3 != 0 {
                // Only at a half-way point may the two pick neighbouring quadrants.
                assert!(
                    r1.abs() > 0.785 && r2.abs() > 0.785,
                    "{x}: {k1} {r1} vs {k2} {r2}"
                );
                continue;
            }
            worst = worst.max(ulps(r1, f64::from(r2)));
            // Where r is tiny, f64 cannot be the reference; the two f32 paths check each other.
            if exact.abs() > 1e-3 {
                assert!(ulps(r1, exact) <= 1.0, "{x}: {r1} vs {exact}");
            }
        }
        eprintln!("Cody–Waite vs Payne–Hanek: max {worst:.3} ulp of r");
        assert!(worst <= 1.0);
    }

    #[test]
    fn exp_and_ln_on_dense_grids() {
        let mut e = Worst::new("exp");
        for x in floats(1e-30, 104.0, 307).filter(|x| *x <= 88.72) {
            e.add(x, exp(x), f64::from(x).exp());
        }
        e.check(1.0);
        let mut l = Worst::new("ln");
        // Every binade from the subnormals to f32::MAX, densely around 1.
        for x in (1u32..0x7f80_0000)
            .step_by(1021)
            .map(f32::from_bits)
            .chain(floats(0.5, 2.0, 13).filter(|x| *x > 0.0))
        {
            l.add(x, ln(x), f64::from(x).ln());
        }
        l.check(1.0);
    }

    #[test]
    fn atan2_and_acos_on_dense_grids() {
        let mut a = Worst::new("atan2");
        let grid: Vec<f32> = floats(1e-6, 1e6, 400_009).chain([0.0, -0.0]).collect();
        for &y in &grid {
            for &x in &grid {
                a.add(y, atan2(y, x), f64::from(y).atan2(f64::from(x)));
            }
        }
        // Angles all round the circle, radius 1.
        for i in 0..200_000 {
            let th = -3.2 + 6.4 * i as f64 / 200_000.0;
            let (y, x) = (th.sin() as f32, th.cos() as f32);
            a.add(y, atan2(y, x), f64::from(y).atan2(f64::from(x)));
        }
        a.check(2.0);
        let mut c = Worst::new("acos");
        for x in floats(1e-30, 1.0, 997) {
            c.add(x, acos(x), f64::from(x).acos());
        }
        c.check(1.5);
    }

    #[test]
    fn special_values() {
        let pi = core::f32::consts::PI;
        // Signed zeros, exact values.
        assert_eq!(sin(0.0).to_bits(), 0.0f32.to_bits());
        assert_eq!(sin(-0.0).to_bits(), (-0.0f32).to_bits());
        assert_eq!(sincos(-0.0).0.to_bits(), (-0.0f32).to_bits());
        assert_eq!(tan(-0.0).to_bits(), (-0.0f32).to_bits());
        assert_eq!(cos(0.0), 1.0);
        assert_eq!(cos(-0.0), 1.0);
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(-0.0), 1.0);
        assert_eq!(ln(1.0).to_bits(), 0);
        assert_eq!(acos(1.0).to_bits(), 0);
        assert_eq!(acos(-1.0), pi);
        assert_eq!(acos(0.0), core::f32::consts::FRAC_PI_2);
        // ±π (the f32 nearest π is 8.7e-8 below π: sin of it is that, not 0).
        for x in [pi, -pi] {
            assert!(ulps(sin(x), f64::from(x).sin()) <= 0.5, "{}", sin(x));
            assert_eq!(cos(x), -1.0);
        }
        assert!(
            ulps(
                tan(core::f32::consts::FRAC_PI_2),
                f64::from(core::f32::consts::FRAC_PI_2).tan()
            ) <= 1.0
        );
        // NaN propagates; ±∞ is a domain error for the trig functions.
        for x in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            assert!(sin(x).is_nan() && cos(x).is_nan() && tan(x).is_nan());
            let (s, c) = sincos(x);
            assert!(s.is_nan() && c.is_nan());
        }
        assert!(exp(f32::NAN).is_nan() && ln(f32::NAN).is_nan() && acos(f32::NAN).is_nan());
        assert!(atan2(f32::NAN, 1.0).is_nan() && atan2(1.0, f32::NAN).is_nan());
        // exp: overflow, underflow, subnormal results.
        assert_eq!(exp(f32::INFINITY), f32::INFINITY);
        assert_eq!(exp(f32::NEG_INFINITY), 0.0);
        assert_eq!(exp(89.0), f32::INFINITY);
        assert_eq!(exp(88.8), f32::INFINITY);
        assert!(exp(88.72).is_finite());
        assert_eq!(exp(-104.0), 0.0);
        for x in [88.0f32, 88.7, -87.5, -90.0, -100.0, -103.0] {
            let want = f64::from(x).exp();
            assert!(
                (f64::from(exp(x)) - want).abs() <= want * 2e-7 + 2f64.powi(-150),
                "{x}"
            );
        }
        // ln: zeros, negatives, infinity, subnormals.
        assert_eq!(ln(0.0), f32::NEG_INFINITY);
        assert_eq!(ln(-0.0), f32::NEG_INFINITY);
        assert!(ln(-1.0).is_nan() && ln(f32::NEG_INFINITY).is_nan() && ln(-1e-40).is_nan());
        assert_eq!(ln(f32::INFINITY), f32::INFINITY);
        for x in [1e-45f32, 1e-40, 1e-38, f32::MIN_POSITIVE, f32::MAX] {
            assert!(ulps(ln(x), f64::from(x).ln()) <= 1.0, "ln {x:e}");
        }
        // acos outside [−1, 1].
        assert!(acos(1.0000001).is_nan() && acos(-2.0).is_nan() && acos(f32::INFINITY).is_nan());
        // atan2: C99 Annex F.
        let inf = f32::INFINITY;
        let cases: [(f32, f32, f32); 16] = [
            (0.0, 0.0, 0.0),
            (-0.0, 0.0, -0.0),
            (0.0, -0.0, pi),
            (-0.0, -0.0, -pi),
            (0.0, -1.0, pi),
            (-0.0, -1.0, -pi),
            (0.0, 1.0, 0.0),
            (-0.0, 1.0, -0.0),
            (1.0, 0.0, core::f32::consts::FRAC_PI_2),
            (-1.0, -0.0, -core::f32::consts::FRAC_PI_2),
            (inf, inf, core::f32::consts::FRAC_PI_4),
            (-inf, inf, -core::f32::consts::FRAC_PI_4),
            (inf, -inf, 3.0 * core::f32::consts::FRAC_PI_4),
            (1.0, -inf, pi),
            (-1.0, inf, -0.0),
            (inf, 5.0, core::f32::consts::FRAC_PI_2),
        ];
        for (y, x, want) in cases {
            assert_eq!(atan2(y, x).to_bits(), want.to_bits(), "atan2({y}, {x})");
        }
        // Extreme magnitudes.
        assert!(ulps(atan2(f32::MAX, f32::MAX), core::f64::consts::FRAC_PI_4) <= 1.0);
        assert!(ulps(atan2(1e-45, f32::MAX), 0.0) <= 1.0 || atan2(1e-45, f32::MAX) == 0.0);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(20_000))]

        #[test]
        fn sincos_within_bound(x in -1e4f32..1e4) {
            let (s, c) = sincos(x);
            prop_assert!(ulps(s, f64::from(x).sin()) <= 2.5);
            prop_assert!(ulps(c, f64::from(x).cos()) <= 3.0);
        }

        #[test]
        fn sincos_of_any_float(bits in any::<u32>()) {
            let x = f32::from_bits(bits);
            let (s, c) = sincos(x);
            if x.is_finite() {
                prop_assert!(ulps(s, f64::from(x).sin()) <= 2.5, "sin {:e}", x);
                prop_assert!(ulps(c, f64::from(x).cos()) <= 3.0, "cos {:e}", x);
            } else {
                prop_assert!(s.is_nan() && c.is_nan());
            }
        }

        #[test]
        fn exp_ln_within_bound(x in -87.0f32..87.0, y in 1e-30f32..1e30) {
            prop_assert!(ulps(exp(x), f64::from(x).exp()) <= 1.0);
            prop_assert!(ulps(ln(y), f64::from(y).ln()) <= 1.0);
        }

        #[test]
        fn atan2_within_bound(y in -1e3f32..1e3, x in -1e3f32..1e3) {
            prop_assert!(ulps(atan2(y, x), f64::from(y).atan2(f64::from(x))) <= 2.0);
        }
    }

    /// Every f32 of the fast ranges (about 2·10^9 evaluations; run once in release with
    /// `cargo test -p ctrl-core --release fmath -- --ignored --nocapture`).
    #[test]
    #[ignore]
    fn exhaustive_fast_ranges() {
        let mut s = Worst::new("sin, |x| <= 800, every f32");
        let mut c = Worst::new("cos, |x| <= 800, every f32");
        let mut t = Worst::new("tan, |x| <= 800, every f32");
        for x in floats(2f32.powi(-12), 800.0, 1) {
            let xd = f64::from(x);
            let (sv, cv) = sincos(x);
            s.add(x, sv, xd.sin());
            c.add(x, cv, xd.cos());
            t.add(x, tan(x), xd.tan());
        }
        let mut e = Worst::new("exp, every f32 in [-104, 89]");
        for x in floats(2f32.powi(-25), 104.0, 1) {
            if x <= 88.72 {
                e.add(x, exp(x), f64::from(x).exp());
            }
        }
        let mut l = Worst::new("ln, every positive f32");
        for x in (1u32..0x7f80_0000).map(f32::from_bits) {
            l.add(x, ln(x), f64::from(x).ln());
        }
        let mut a = Worst::new("acos, every f32 in [-1, 1]");
        for x in floats(2f32.powi(-30), 1.0, 1) {
            a.add(x, acos(x), f64::from(x).acos());
        }
        // Observed (once, release): sin 2.387, cos 2.841, tan 3.467, exp 0.977, ln 0.868,
        // acos 1.142 ulp.
        s.check(2.5);
        c.check(3.0);
        t.check(3.5);
        e.check(1.0);
        l.check(1.0);
        a.check(1.5);
    }
}
