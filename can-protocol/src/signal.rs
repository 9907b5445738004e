//! Signal and frame definitions (the tables that drive encode, decode, the DBC check and the
//! bus-load budget), and little-endian (Intel) bit packing.

use crate::FrameKind;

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

/// One frame: identifier, length, E2E data ID, schedule and signal table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameDef {
    /// Which frame this is.
    pub kind: FrameKind,
    /// Frame name (also the DBC message name).
    pub name: &'static str,
    /// 11-bit identifier (lower = higher priority).
    pub id: u16,
    /// Payload length in bytes (a legal CAN FD length).
    pub len: u8,
    /// 16-bit E2E data ID that enters the CRC.
    pub data_id: u16,
    /// Transmitting node.
    pub sender: Sender,
    /// When it is sent.
    pub schedule: Schedule,
    /// Signals, `[0]` is the CRC and `[1]` the alive counter.
    pub signals: &'static [Signal],
    /// Per payload byte, the bits no signal covers (derived from `signals`).
    pub reserved: [u8; crate::MAX_DATA_LEN],
}

impl FrameDef {
    /// Bit mask of the bits of payload byte `byte` that no signal covers; they must be zero.
    pub fn reserved_mask(&self, byte: usize) -> u8 {
        self.reserved.get(byte).copied().unwrap_or(0xFF)
    }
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
    pub fn raw_min(&self) -> i64 {
        round_i64((self.min - self.offset) / self.factor)
    }
    /// Largest valid raw value.
    pub fn raw_max(&self) -> i64 {
        round_i64((self.max - self.offset) / self.factor)
    }
    /// The invalid marker of a signed physical signal (most negative raw value).
    pub fn invalid_marker(&self) -> Option<i64> {
        (self.signed && self.kind == SignalKind::Physical).then(|| -(1i64 << (self.bits - 1)))
    }
    /// Mask of the signal's `bits` low bits.
    fn mask(&self) -> u64 {
        (1u64 << self.bits) - 1
    }

    /// Physical value → raw integer, saturating at `[min, max]`.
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

    /// Raw integer → physical value.
    pub fn to_phys(&self, raw: i64) -> f64 {
        raw as f64 * self.factor + self.offset
    }

    /// Write raw integer `raw` (two's complement, truncated to `bits`) into `buf`.
    pub fn write_raw(&self, buf: &mut [u8], raw: i64) {
        let bits = (raw as u64) & self.mask();
        let start = self.start_bit as usize;
        for (i, b) in (start..start + self.bits as usize).enumerate() {
            let bit = 1u8 << (b % 8);
            if (bits >> i) & 1 == 1 {
                buf[b / 8] |= bit;
            } else {
                buf[b / 8] &= !bit;
            }
        }
    }

    /// Read the raw integer from `buf` (sign-extended when signed). `buf` must cover the signal.
    pub fn read_raw(&self, buf: &[u8]) -> i64 {
        let mut v = 0u64;
        let start = self.start_bit as usize;
        for (i, b) in (start..start + self.bits as usize).enumerate() {
            if (buf[b / 8] >> (b % 8)) & 1 == 1 {
                v |= 1 << i;
            }
        }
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
    Signal {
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
    }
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
    Signal {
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
    }
}

/// The E2E CRC byte (byte 0).
pub(crate) const fn crc_sig(name: &'static str) -> Signal {
    Signal {
        kind: SignalKind::Crc,
        ..uint(name, 0, 8, 255, "")
    }
}

/// The E2E alive counter (byte 1).
pub(crate) const fn counter_sig(name: &'static str) -> Signal {
    Signal {
        kind: SignalKind::AliveCounter,
        ..uint(name, 8, 8, 255, "")
    }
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
    fn little_endian_layout() {
        let s = uint("c", 16, 32, u32::MAX, "");
        let mut buf = [0u8; 8];
        s.write_raw(&mut buf, 0x1234_5678);
        assert_eq!(&buf[2..6], &[0x78, 0x56, 0x34, 0x12]);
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
