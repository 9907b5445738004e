//! Signal definitions (the rows of the frame tables in [`crate::frames`] that drive encode,
//! decode, the DBC check and the bus-load budget), frame senders and schedules, and
//! little-endian (Intel) bit packing. This module does not depend on the frame table; the
//! table (and [`crate::FrameDef`]) depends on it.

/// How a signal's raw bits are interpreted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SignalKind {
    /// Fixed-point physical value: `phys = raw · factor + offset`, two's complement when signed.
    /// On signed signals the most negative raw value is the invalid marker (encodes NaN).
    Physical,
    /// Unsigned integer (counters, cycle numbers, times in µs, enum codes, flags).
    Integer,
    /// The E2E CRC byte.
    Crc,
    /// The E2E alive counter.
    AliveCounter,
}

/// One signal of a frame. `start_bit` is the LSB position (Intel/little-endian numbering:
/// bit `b` is bit `b % 8` of byte `b / 8`), as in a DBC `@1` signal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Signal {
    /// Signal name (also the DBC name); the unit is part of it.
    pub name: &'static str,
    /// LSB position in the payload.
    pub start_bit: u16,
    /// Width in bits (1..=32).
    pub bits: u8,
    /// Two's-complement signed raw value.
    pub signed: bool,
    /// Physical value of one raw step.
    pub factor: f64,
    /// Physical value of raw 0.
    pub offset: f64,
    /// Smallest valid physical value (encode saturates here, decode rejects below).
    pub min: f64,
    /// Largest valid physical value.
    pub max: f64,
    /// Unit (SI), empty for dimensionless.
    pub unit: &'static str,
    /// Interpretation.
    pub kind: SignalKind,
    /// Smallest and largest valid raw value, computed once from the table (`raw_min`/`raw_max`).
    raw_lo: i64,
    raw_hi: i64,
    /// The invalid marker (`i64::MIN` for signals without one, which no raw value equals).
    invalid: i64,
    /// `d` when `factor` is 10^-d (d ≤ 6), `offset` is 0, the valid range contains 0, the raw
    /// value has at most 24 bits (exact in f32) and the signal is physical: then
    /// [`Signal::to_raw_f32`] and [`Signal::to_phys_f32`] run in integer and f32 arithmetic
    /// only. [`NO_DEC`] otherwise (the f64 path).
    dec: u8,
}

/// [`Signal`]'s `dec` when the fast codec does not apply.
const NO_DEC: u8 = u8::MAX;

/// 10^d, exact, for d = 0..=6 (< 2^20, so m·10^d < 2^44 for a 24-bit f32 significand m).
const POW10: [u64; 7] = [1, 10, 100, 1_000, 10_000, 100_000, 1_000_000];
/// The f64 literals `1e-d` the frame table uses as factors (each the f64 nearest 10^-d).
const FACTOR_F64: [f64; 7] = [1.0, 1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6];
/// 10^d as f32, exact (10^d < 2^24).
const POW10_F32: [f32; 7] = [1.0, 10.0, 100.0, 1_000.0, 10_000.0, 100_000.0, 1_000_000.0];

/// Round half away from zero without `std` (saturating float→int cast, NaN → 0), at compile time.
const fn round_i64_const(x: f64) -> i64 {
    if x >= 0.0 {
        (x + 0.5) as i64
    } else {
        (x - 0.5) as i64
    }
}

/// Completes a signal from its table fields: raw limits and the fast-codec exponent.
const fn finish(mut s: Signal) -> Signal {
    s.raw_lo = round_i64_const((s.min - s.offset) / s.factor);
    s.raw_hi = round_i64_const((s.max - s.offset) / s.factor);
    s.invalid = if s.signed && matches!(s.kind, SignalKind::Physical) {
        -(1i64 << (s.bits - 1))
    } else {
        i64::MIN
    };
    let mut dec = NO_DEC;
    if matches!(s.kind, SignalKind::Physical)
        && s.offset == 0.0
        && s.bits <= 24
        && s.raw_lo <= 0
        && s.raw_hi >= 0
    {
        let mut d = 0;
        while d < FACTOR_F64.len() {
            if s.factor == FACTOR_F64[d] {
                dec = d as u8;
            }
            d += 1;
        }
    }
    s.dec = dec;
    s
}

/// When a frame is sent.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Schedule {
    /// Every 1 ms cycle.
    EveryCycle,
    /// In cycles `k` with `k % period == offset` (k = the cycle counter of `CycleStart`).
    Slotted {
        /// Period in cycles.
        period: u32,
        /// Slot inside the period.
        offset: u32,
    },
    /// On an event only (commands, faults).
    Event,
}

impl Schedule {
    /// Whether the frame is due in cycle `k`.
    pub const fn due(self, k: u32) -> bool {
        match self {
            Schedule::EveryCycle => true,
            Schedule::Slotted { period, offset } => k % period == offset,
            Schedule::Event => false,
        }
    }
    /// Period in cycles (`None` for event frames).
    pub const fn period_cycles(self) -> Option<u32> {
        match self {
            Schedule::EveryCycle => Some(1),
            Schedule::Slotted { period, .. } => Some(period),
            Schedule::Event => None,
        }
    }
}

/// Which node transmits a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Sender {
    /// The HIL plant simulator.
    Hil,
    /// The controller node.
    Controller,
}

/// Per payload byte, the bits no signal of `signals` covers (computed at compile time).
pub(crate) const fn reserved_bits(signals: &[Signal]) -> [u8; crate::MAX_DATA_LEN] {
    let mut m = [0xFFu8; crate::MAX_DATA_LEN];
    let mut i = 0;
    while i < signals.len() {
        let s = &signals[i];
        let mut b = s.start_bit as usize;
        while b < s.start_bit as usize + s.bits as usize {
            m[b / 8] &= !(1u8 << (b % 8));
            b += 1;
        }
        i += 1;
    }
    m
}

/// Why a physical value could not be encoded exactly (the value was still encoded).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum EncodeFlag {
    /// Within range, quantised to the nearest raw step.
    Ok,
    /// Outside `[min, max]` (or ±∞): clamped to the nearest limit.
    Saturated,
    /// NaN: written as the invalid marker (signed signals) or as 0 (unsigned), so the receiver
    /// rejects it.
    Nan,
}

/// Round half away from zero without `std` (saturating float→int cast, NaN → 0).
fn round_i64(x: f64) -> i64 {
    if x >= 0.0 {
        (x + 0.5) as i64
    } else {
        (x - 0.5) as i64
    }
}

impl Signal {
    /// Smallest valid raw value.
    #[inline(always)]
    pub fn raw_min(&self) -> i64 {
        self.raw_lo
    }
    /// Largest valid raw value.
    #[inline(always)]
    pub fn raw_max(&self) -> i64 {
        self.raw_hi
    }
    /// The invalid marker of a signed physical signal (most negative raw value).
    pub fn invalid_marker(&self) -> Option<i64> {
        (self.invalid != i64::MIN).then_some(self.invalid)
    }
    /// Whether `raw` is the invalid marker (no `Option` on the decode path).
    #[inline]
    pub(crate) fn is_invalid(&self, raw: i64) -> bool {
        raw == self.invalid
    }
    /// Mask of the signal's `bits` low bits.
    fn mask(&self) -> u64 {
        (1u64 << self.bits) - 1
    }

    /// Physical value → raw integer, saturating at `[min, max]` (f64; the tools and tests use
    /// it, the frames use [`Signal::to_raw_f32`]).
    pub fn to_raw(&self, x: f64) -> (i64, EncodeFlag) {
        if x.is_nan() {
            return (self.invalid_marker().unwrap_or(0), EncodeFlag::Nan);
        }
        let (lo, hi) = (self.raw_min(), self.raw_max());
        let r = (x - self.offset) / self.factor;
        if r < lo as f64 - 0.5 {
            (lo, EncodeFlag::Saturated)
        } else if r > hi as f64 + 0.5 {
            (hi, EncodeFlag::Saturated)
        } else {
            (round_i64(r).clamp(lo, hi), EncodeFlag::Ok)
        }
    }

    /// Physical f32 → raw integer, the encoder of every frame: the raw value is the *exact*
    /// round(x·10^d), half away from zero, and it saturates exactly when |x·10^d| exceeds the
    /// limit by more than ½ — the rule of [`Signal::to_raw`], without its f64 rounding of
    /// x/factor (and f64 is soft-float on the M4F). An f32 fast path settles every value that
    /// is not within an ulp of a half-integer; the rest goes to an exact integer computation
    /// (x = m·2^e, so 2·|x|·10^d = m·10^d·2^(e+1) with m·10^d < 2^44). Both are checked
    /// against the exact rule for every one of the 2^32 f32 values and every codec of the
    /// table (`encode_is_exact_for_every_f32`, run once). NaN → invalid marker, ±∞ saturate.
    /// Signals outside the fast codec (see `dec`) take the f64 path.
    #[inline(always)]
    pub fn to_raw_f32(&self, x: f32) -> (i64, EncodeFlag) {
        if self.dec == NO_DEC {
            return self.raw_from_f32_via_f64(x);
        }
        // Fast path, f32 only: y = fl(x·10^d) is within ½ ulp(y) ≤ |y|·2^-24 of x·10^d, so
        // where y is farther than that from a half-integer, x·10^d rounds to the same integer
        // n as y does. n comes from the 1.5·2^23 trick (|y| < 2^22), d = |y − n| is exact
        // (Sterbenz), and n must be inside the range. Everything else — ties, values within
        // an ulp of one, the range edges, NaN, ±∞ — takes the exact integer path below.
        let y = x * POW10_F32[self.dec as usize];
        let ay = f32::from_bits(y.to_bits() & 0x7fff_ffff);
        if ay < 4_194_304.0 {
            let n = (y + 12_582_912.0) - 12_582_912.0;
            let d = f32::from_bits((y - n).to_bits() & 0x7fff_ffff);
            let k = n as i32 as i64;
            if 0.5 - d > ay * (1.0 / 16_777_216.0) && k >= self.raw_lo && k <= self.raw_hi {
                return (k, EncodeFlag::Ok);
            }
        }
        self.raw_exact_from_f32(x)
    }

    /// The exact integer encoder behind [`Signal::to_raw_f32`] (`dec` must be set).
    #[inline(never)]
    fn raw_exact_from_f32(&self, x: f32) -> (i64, EncodeFlag) {
        let bits = x.to_bits();
        let neg = bits >> 31 != 0;
        let (lo, hi) = (self.raw_lo, self.raw_hi);
        let lim = if neg { -lo } else { hi } as u64;
        let sat = (if neg { lo } else { hi }, EncodeFlag::Saturated);
        let ex = ((bits >> 23) & 0xff) as i32;
        let frac = bits & 0x007f_ffff;
        if ex == 0xff {
            return if frac != 0 {
                (self.invalid_marker().unwrap_or(0), EncodeFlag::Nan)
            } else {
                sat
            };
        }
        let (m, e) = if ex == 0 {
            (frac, -149)
        } else {
            (frac | 0x0080_0000, ex - 150)
        };
        // n2 = floor(2·|x|·10^d), sticky = whether that floor dropped a fraction.
        let p = u64::from(m) * POW10[self.dec as usize];
        let sh = e + 1;
        let (n2, sticky) = if sh >= 0 {
            if sh >= 20 {
                // ≥ 2^43: beyond every raw range (a raw value has at most 32 bits).
                return sat;
            }
            (p << sh, false)
        } else if sh > -64 {
            let s = (-sh) as u32;
            (p >> s, p & ((1u64 << s) - 1) != 0)
        } else {
            (0, p != 0)
        };
        // |r| > lim + ½  ⇔  2|r| > 2·lim + 1.
        let edge = 2 * lim + 1;
        if n2 > edge || (n2 == edge && sticky) {
            return sat;
        }
        let n = ((n2 + 1) >> 1).min(lim) as i64; // floor(|r| + ½)
        (if neg { -n } else { n }, EncodeFlag::Ok)
    }

    #[cold]
    #[inline(never)]
    fn raw_from_f32_via_f64(&self, x: f32) -> (i64, EncodeFlag) {
        self.to_raw(f64::from(x))
    }

    #[cold]
    #[inline(never)]
    fn phys_f32_via_f64(&self, raw: i64) -> f32 {
        self.to_phys(raw) as f32
    }

    /// Raw integer → physical value (f64).
    pub fn to_phys(&self, raw: i64) -> f64 {
        raw as f64 * self.factor + self.offset
    }

    /// Raw integer → physical f32, the decoder of every frame: `raw` (|raw| < 2^24, exact in
    /// f32) divided by 10^d (exact in f32), one IEEE division, so the result is raw·10^-d
    /// correctly rounded to f32: error ≤ ½ ulp — 0.24 of a resolution step for the angles,
    /// ≤ 0.05 for rates, forces, torques and the errors, 0.31 for the adaptive gains (f32's
    /// spacing at 838 is 6.1e-5 against the 1e-4 step) — and bit-identical to the f64 path
    /// `to_phys(raw) as f32` (tested for every raw value). A multiplication by the f32 constant 10^-d would save the
    /// division's 14 cycles (which overlap the surrounding integer work on the M4F) but adds
    /// the constant's own error (4.7e-8 relative for 1e-3): 1000 N would decode as
    /// 1000.00006.
    #[inline(always)]
    pub fn to_phys_f32(&self, raw: i64) -> f32 {
        if self.dec == NO_DEC {
            return self.phys_f32_via_f64(raw);
        }
        (raw as i32 as f32) / POW10_F32[self.dec as usize]
    }

    /// Write raw integer `raw` (two's complement, truncated to `bits`) into `buf`.
    #[inline(always)]
    pub fn write_raw(&self, buf: &mut [u8], raw: i64) {
        let start = self.start_bit as usize;
        let (first, shift) = (start / 8, (start % 8) as u32);
        let bits = u32::from(self.bits);
        if shift + bits <= 32 {
            // Every signal of the table: at most four bytes, in u32 arithmetic (u64 shifts
            // by a variable amount are a dozen instructions each on a 32-bit core).
            let m = (u32::MAX >> (32 - bits)) << shift;
            let v = ((raw as u32) << shift) & m;
            if let Some(w) = buf.get_mut(first..first + 4) {
                // One 32-bit read-modify-write (the bytes outside `m` are written back as read).
                let old = u32::from_le_bytes([w[0], w[1], w[2], w[3]]);
                w.copy_from_slice(&((old & !m) | v).to_le_bytes());
                return;
            }
            let n = (shift + bits).div_ceil(8) as usize;
            for (i, byte) in buf[first..first + n].iter_mut().enumerate() {
                let bm = (m >> (8 * i)) as u8;
                *byte = (*byte & !bm) | (v >> (8 * i)) as u8;
            }
            return;
        }
        let last = (start + self.bits as usize - 1) / 8;
        let v = ((raw as u64) & self.mask()) << shift;
        let m = self.mask() << shift;
        for (i, byte) in buf[first..=last].iter_mut().enumerate() {
            let bm = (m >> (8 * i)) as u8;
            *byte = (*byte & !bm) | ((v >> (8 * i)) as u8 & bm);
        }
    }

    /// Read the raw integer from `buf` (sign-extended when signed). `buf` must cover the signal.
    #[inline(always)]
    pub fn read_raw(&self, buf: &[u8]) -> i64 {
        let start = self.start_bit as usize;
        let (first, shift) = (start / 8, (start % 8) as u32);
        let bits = u32::from(self.bits);
        if shift + bits <= 32 {
            let v = if let Some(w) = buf.get(first..first + 4) {
                u32::from_le_bytes([w[0], w[1], w[2], w[3]])
            } else {
                // Near the end of the payload: only the bytes the signal covers.
                let n = (shift + bits).div_ceil(8) as usize;
                let mut v = 0u32;
                for (i, &b) in buf[first..first + n].iter().enumerate() {
                    v |= u32::from(b) << (8 * i);
                }
                v
            };
            // Drop the bits above the signal, then shift it down (arithmetic when signed:
            // that is the sign extension).
            let v = v << (32 - shift - bits);
            return if self.signed {
                i64::from((v as i32) >> (32 - bits))
            } else {
                i64::from(v >> (32 - bits))
            };
        }
        let last = (start + self.bits as usize - 1) / 8;
        let mut v = 0u64;
        for (i, &b) in buf[first..=last].iter().enumerate() {
            v |= u64::from(b) << (8 * i);
        }
        let v = (v >> shift) & self.mask();
        if self.signed && (v >> (self.bits - 1)) & 1 == 1 {
            (v | !self.mask()) as i64
        } else {
            v as i64
        }
    }

    /// Resolution (one raw step) in physical units.
    pub fn resolution(&self) -> f64 {
        self.factor
    }
}

/// A physical fixed-point signal whose valid range is `[min, max]`.
pub(crate) const fn phys(
    name: &'static str,
    start_bit: u16,
    bits: u8,
    factor: f64,
    min: f64,
    max: f64,
    unit: &'static str,
) -> Signal {
    finish(Signal {
        name,
        start_bit,
        bits,
        signed: true,
        factor,
        offset: 0.0,
        min,
        max,
        unit,
        kind: SignalKind::Physical,
        raw_lo: 0,
        raw_hi: 0,
        invalid: i64::MIN,
        dec: NO_DEC,
    })
}

/// A signed physical signal using its whole raw range except the invalid marker:
/// `±(2^(bits−1) − 1) · factor`.
pub(crate) const fn phys_full(
    name: &'static str,
    start_bit: u16,
    bits: u8,
    factor: f64,
    unit: &'static str,
) -> Signal {
    // Divide by the exact reciprocal so that the limit prints as a short decimal (4.194303).
    let lim = ((1u64 << (bits - 1)) - 1) as f64 / (1.0 / factor);
    phys(name, start_bit, bits, factor, -lim, lim, unit)
}

/// An unsigned integer signal with valid range `0..=max`.
pub(crate) const fn uint(
    name: &'static str,
    start_bit: u16,
    bits: u8,
    max: u32,
    unit: &'static str,
) -> Signal {
    finish(Signal {
        name,
        start_bit,
        bits,
        signed: false,
        factor: 1.0,
        offset: 0.0,
        min: 0.0,
        max: max as f64,
        unit,
        kind: SignalKind::Integer,
        raw_lo: 0,
        raw_hi: 0,
        invalid: i64::MIN,
        dec: NO_DEC,
    })
}

/// The E2E CRC byte (byte 0).
pub(crate) const fn crc_sig(name: &'static str) -> Signal {
    finish(Signal {
        kind: SignalKind::Crc,
        ..uint(name, 0, 8, 255, "")
    })
}

/// The E2E alive counter (byte 1).
pub(crate) const fn counter_sig(name: &'static str) -> Signal {
    finish(Signal {
        kind: SignalKind::AliveCounter,
        ..uint(name, 8, 8, 255, "")
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pack_unpack_unaligned_signed() {
        let s = phys_full("x", 13, 21, 1e-3, "N");
        let mut buf = [0u8; 8];
        for raw in [-1_048_575i64, -1, 0, 1, 12345, 1_048_575] {
            s.write_raw(&mut buf, raw);
            assert_eq!(s.read_raw(&buf), raw);
        }
        // Neighbouring bits are untouched.
        let mut buf = [0xFFu8; 8];
        s.write_raw(&mut buf, 0);
        assert_eq!(buf[1] & 0x1F, 0x1F);
        assert_eq!(buf[4] & 0xFC, 0xFC);
    }

    #[test]
    fn wide_unaligned_signals_take_the_u64_path() {
        // 32 bits at bit offset 5 span five bytes.
        let s = uint("w", 5, 32, u32::MAX, "");
        let t = phys_full("x", 13, 30, 1e-3, "N");
        for raw in [0i64, 1, 0x1234_5678, 0xFFFF_FFFF, 0x8000_0001] {
            let mut buf = [0xA5u8; 8];
            s.write_raw(&mut buf, raw);
            assert_eq!(s.read_raw(&buf), raw);
            assert_eq!(buf[0] & 0x1F, 0xA5 & 0x1F, "bits below untouched");
            assert_eq!(buf[4] & 0xE0, 0xA5 & 0xE0, "bits above untouched");
        }
        for raw in [-(1i64 << 29) + 1, -1, 0, 1, (1 << 29) - 1] {
            let mut buf = [0u8; 8];
            t.write_raw(&mut buf, raw);
            assert_eq!(t.read_raw(&buf), raw);
        }
    }

    #[test]
    fn little_endian_layout() {
        let s = uint("c", 16, 32, u32::MAX, "");
        let mut buf = [0u8; 8];
        s.write_raw(&mut buf, 0x1234_5678);
        assert_eq!(&buf[2..6], &[0x78, 0x56, 0x34, 0x12]);
    }

    /// Every physical signal of the frame table, one per distinct codec (bits, factor, range).
    fn codecs() -> Vec<Signal> {
        let mut v: Vec<Signal> = Vec::new();
        for d in &crate::DEFS {
            for s in d.signals {
                if s.kind == SignalKind::Physical
                    && !v.iter().any(|t| {
                        (t.bits, t.factor, t.raw_lo, t.raw_hi)
                            == (s.bits, s.factor, s.raw_lo, s.raw_hi)
                    })
                {
                    v.push(*s);
                }
            }
        }
        v
    }

    #[test]
    fn every_table_signal_takes_the_fast_codec() {
        let c = codecs();
        assert_eq!(
            c.len(),
            7,
            "angle, rate, force, torque, position, velocity, gain"
        );
        for s in &c {
            assert_ne!(s.dec, NO_DEC, "{}", s.name);
            assert_eq!(s.factor, FACTOR_F64[s.dec as usize]);
        }
    }

    /// The exact rule, from the f64 product x·10^d (exact: ≤ 24 × 20 bits < 53).
    fn reference_to_raw(s: &Signal, x: f32) -> (i64, EncodeFlag) {
        if x.is_nan() {
            return (s.invalid_marker().unwrap_or(0), EncodeFlag::Nan);
        }
        let r = f64::from(x) * POW10[s.dec as usize] as f64;
        let neg = x.is_sign_negative();
        let lim = if neg { -s.raw_lo } else { s.raw_hi };
        let sat = (if neg { s.raw_lo } else { s.raw_hi }, EncodeFlag::Saturated);
        let a = r.abs();
        if a.is_infinite() {
            return sat;
        }
        let n = a.floor();
        let frac = a - n; // exact
        if n > lim as f64 || (n == lim as f64 && frac > 0.5) {
            return sat;
        }
        let k = (n as i64 + i64::from(frac >= 0.5)).min(lim);
        (if neg { -k } else { k }, EncodeFlag::Ok)
    }

    #[test]
    fn decode_is_correctly_rounded_and_identical_to_the_f64_path_for_every_raw_value() {
        for s in codecs() {
            let res = s.factor;
            let mut worst = 0.0f64;
            for raw in s.raw_lo..=s.raw_hi {
                let y = s.to_phys_f32(raw);
                assert_eq!(
                    y.to_bits(),
                    (s.to_phys(raw) as f32).to_bits(),
                    "{} raw {raw}",
                    s.name
                );
                let exact = raw as f64 / POW10[s.dec as usize] as f64;
                worst = worst.max((f64::from(y) - exact).abs() / res);
                assert_eq!(
                    s.to_raw_f32(y),
                    (raw, EncodeFlag::Ok),
                    "{} raw {raw}",
                    s.name
                );
            }
            // ½ ulp of the largest value against the step: 0.24 (angles, ulp 4.8e-7 at 4.19),
            // 0.048 (rates), 0.031 (forces), 0.015 (torques), 0.015 (position), 0.012
            // (velocity), 0.31 (gains, ulp 6.1e-5 at 838.86 against 1e-4).
            eprintln!("{}: decode error <= {worst:.3} of a step", s.name);
            assert!(worst < 0.32, "{}: {worst} of a step", s.name);
        }
    }

    #[test]
    fn encode_is_exact_near_every_rounding_boundary_and_on_a_dense_grid() {
        for s in codecs() {
            let step = POW10[s.dec as usize] as f64;
            let check = |x: f32| {
                assert_eq!(
                    s.to_raw_f32(x),
                    reference_to_raw(&s, x),
                    "{} x {x:e}",
                    s.name
                );
            };
            // The f32s within 3 ulps of every (n + ½)·10^-d, n = lo − 2 ..= hi + 1, sampled.
            for n in (s.raw_lo - 2..=s.raw_hi + 1).step_by(7) {
                let b = ((n as f64 + 0.5) / step) as f32;
                for k in -3i32..=3 {
                    check(f32::from_bits((b.to_bits() as i32 + k) as u32));
                }
            }
            // Every 1009th f32 of both signs up to twice the range, and the specials.
            let top = (2.0 * s.raw_hi as f64 / step) as f32;
            for b in (0..=top.to_bits()).step_by(1009) {
                check(f32::from_bits(b));
                check(-f32::from_bits(b));
            }
            for x in [
                0.0,
                -0.0,
                f32::INFINITY,
                f32::NEG_INFINITY,
                f32::NAN,
                f32::MAX,
                f32::MIN,
                f32::MIN_POSITIVE,
                1e-45,
                -1e-45,
            ] {
                check(x);
            }
        }
    }

    /// Every f32 (2^32 values) against the exact rule, for every codec of the table. Run once in
    /// release: `cargo test -p can-protocol --release -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn encode_is_exact_for_every_f32() {
        for s in codecs() {
            for b in 0..=u32::MAX {
                let x = f32::from_bits(b);
                let (got, want) = (s.to_raw_f32(x), reference_to_raw(&s, x));
                assert!(
                    got == want || (x.is_nan() && got.1 == EncodeFlag::Nan),
                    "{} x {x:e}: {got:?} vs {want:?}",
                    s.name
                );
            }
            eprintln!("{}: every f32 encodes exactly", s.name);
        }
    }

    #[test]
    fn saturates_and_flags() {
        let s = phys("f", 0, 21, 1e-3, -1000.0, 1000.0, "N");
        assert_eq!(s.to_raw(999.9994), (999_999, EncodeFlag::Ok));
        assert_eq!(s.to_raw(1000.0004), (1_000_000, EncodeFlag::Ok));
        assert_eq!(s.to_raw(1000.2), (1_000_000, EncodeFlag::Saturated));
        assert_eq!(s.to_raw(-5e9), (-1_000_000, EncodeFlag::Saturated));
        assert_eq!(s.to_raw(f64::INFINITY), (1_000_000, EncodeFlag::Saturated));
        assert_eq!(
            s.to_raw(f64::NEG_INFINITY),
            (-1_000_000, EncodeFlag::Saturated)
        );
        assert_eq!(s.to_raw(f64::NAN), (-(1 << 20), EncodeFlag::Nan));
        assert_eq!(s.to_raw(-0.0004), (0, EncodeFlag::Ok));
        assert_eq!(s.to_raw(-0.0006), (-1, EncodeFlag::Ok));
    }
}
