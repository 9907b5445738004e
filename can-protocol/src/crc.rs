//! CRC-8/SAE-J1850, the CRC of AUTOSAR `Crc_CalculateCRC8` and of E2E profiles 1 and 11.
//!
//! Polynomial 0x1D (x⁸+x⁴+x³+x²+1), initial value 0xFF, no reflection, final XOR 0xFF.
//! Catalogue check value (CRC of ASCII `"123456789"`): 0x4B.

/// Generator polynomial (SAE J1850), normal (MSB-first) form.
pub const POLY: u8 = 0x1D;
/// Initial register value.
pub const INIT: u8 = 0xFF;
/// Final XOR value.
pub const XOR_OUT: u8 = 0xFF;

/// Table-driven CRC, built at compile time from [`POLY`]: T, the register after one byte.
const TABLE: [u8; 256] = build_table();

/// T², T³, T⁴ (T applied 2, 3, 4 times: the register after a byte followed by 1, 2, 3 zero
/// bytes), for slicing by four.
const SLICES: [[u8; 256]; 3] = build_slices();

const fn build_table() -> [u8; 256] {
    let mut t = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u8;
        let mut k = 0;
        while k < 8 {
            c = if c & 0x80 != 0 {
                (c << 1) ^ POLY
            } else {
                c << 1
            };
            k += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
}

const fn build_slices() -> [[u8; 256]; 3] {
    let mut t = [[0u8; 256]; 3];
    let mut n = 0;
    while n < 3 {
        let mut i = 0;
        while i < 256 {
            let prev = if n == 0 { TABLE[i] } else { t[n - 1][i] };
            t[n][i] = TABLE[prev as usize];
            i += 1;
        }
        n += 1;
    }
    t
}

/// Feed `data` into a running (un-finalised) CRC register.
///
/// On hosts four bytes per step (`update_sliced`); on the M4F (`target_arch = "arm"`) byte by
/// byte (`update_bytewise`): there slicing measured more instructions per control step under
/// QEMU (docs/firmware.md), and the 768 bytes of extra tables stay out of its flash. Both give the same
/// value (tested against a bitwise reference).
#[inline]
pub fn update(reg: u8, data: &[u8]) -> u8 {
    if cfg!(target_arch = "arm") {
        update_bytewise(reg, data)
    } else {
        update_sliced(reg, data)
    }
}

/// [`update`] one byte per table load: a chain of dependent loads.
fn update_bytewise(reg: u8, data: &[u8]) -> u8 {
    data.iter().fold(reg, |c, &b| TABLE[(c ^ b) as usize])
}

/// [`update`] four bytes per step: the register update is linear over GF(2), so after bytes
/// b0..b3 it is T⁴(reg ⊕ b0) ⊕ T³(b1) ⊕ T²(b2) ⊕ T(b3), four independent table loads instead
/// of a chain of four dependent ones.
fn update_sliced(reg: u8, data: &[u8]) -> u8 {
    let [t2, t3, t4] = &SLICES;
    let mut words = data.chunks_exact(4);
    let mut c = reg;
    for w in &mut words {
        c = t4[(c ^ w[0]) as usize] ^ t3[w[1] as usize] ^ t2[w[2] as usize] ^ TABLE[w[3] as usize];
    }
    update_bytewise(c, words.remainder())
}

/// CRC-8/SAE-J1850 of `data`.
pub fn crc8(data: &[u8]) -> u8 {
    update(INIT, data) ^ XOR_OUT
}

/// The E2E CRC of a frame: over the 16-bit data ID (low byte first, then high byte, as
/// E2E profile 1 "both bytes" mode) followed by `payload` (every byte but the CRC byte).
pub fn e2e_crc(data_id: u16, payload: &[u8]) -> u8 {
    let reg = update(INIT, &data_id.to_le_bytes());
    update(reg, payload) ^ XOR_OUT
}

/// The E2E CRC of a cycle-bound frame (a sensor part whose alive counter is its cycle's tag,
/// `k mod 256`): over the 16-bit data ID (low byte first), then bits 8..31 of its cycle `k`
/// (three bytes, least significant first; not sent: the receiver knows them), then `payload`.
/// Bits 0..7 of `k` are the alive counter, in `payload`, so the CRC covers all 32 bits of the
/// cycle and a part replayed 256·n cycles late fails it.
pub fn e2e_crc_in_cycle(data_id: u16, cycle: u32, payload: &[u8]) -> u8 {
    let reg = update(INIT, &data_id.to_le_bytes());
    let [_, c8, c16, c24] = cycle.to_le_bytes();
    let reg = update(reg, &[c8, c16, c24]);
    update(reg, payload) ^ XOR_OUT
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bit-by-bit reference, independent of the table.
    fn crc8_bitwise(data: &[u8]) -> u8 {
        let mut c = INIT;
        for &b in data {
            c ^= b;
            for _ in 0..8 {
                c = if c & 0x80 != 0 {
                    (c << 1) ^ POLY
                } else {
                    c << 1
                };
            }
        }
        c ^ XOR_OUT
    }

    #[test]
    fn catalogue_check_value() {
        assert_eq!(crc8(b"123456789"), 0x4B);
    }

    #[test]
    fn autosar_crc_spec_examples() {
        // Examples of Crc_CalculateCRC8 in the AUTOSAR "Specification of CRC Routines".
        let cases: [(&[u8], u8); 7] = [
            (&[0x00, 0x00, 0x00, 0x00], 0x59),
            (&[0xF2, 0x01, 0x83], 0x37),
            (&[0x0F, 0xAA, 0x00, 0x55], 0x79),
            (&[0x00, 0xFF, 0x55, 0x11], 0xB8),
            (
                &[0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF],
                0xCB,
            ),
            (&[0x92, 0x6B, 0x55], 0x8C),
            (&[0xFF, 0xFF, 0xFF, 0xFF], 0x74),
        ];
        for (data, want) in cases {
            assert_eq!(crc8(data), want, "{data:02X?}");
        }
    }

    #[test]
    fn table_matches_bitwise() {
        let data: [u8; 64] = core::array::from_fn(|i| (i as u8).wrapping_mul(37) ^ 0x5A);
        for n in 0..data.len() {
            assert_eq!(crc8(&data[..n]), crc8_bitwise(&data[..n]));
            // Both loops, and a running register fed in pieces (as e2e_crc does) at every split.
            for f in [update_bytewise, update_sliced] {
                for k in 0..=n {
                    let reg = f(f(INIT, &data[..k]), &data[k..n]);
                    assert_eq!(reg ^ XOR_OUT, crc8_bitwise(&data[..n]), "{k}/{n}");
                }
            }
        }
    }

    #[test]
    fn data_id_changes_crc() {
        let p = [1u8, 2, 3, 4];
        assert_ne!(e2e_crc(0xC100, &p), e2e_crc(0xC101, &p));
        let mut joined = [0u8; 6];
        joined[..2].copy_from_slice(&0xC100u16.to_le_bytes());
        joined[2..].copy_from_slice(&p);
        assert_eq!(e2e_crc(0xC100, &p), crc8(&joined));
    }

    /// The smallest n for which a frame of some cycle k − 256·n has the CRC of cycle k (same
    /// tag, same payload `p`), and that k. The CRC difference of two cycles depends only on
    /// d = hi(k) XOR hi(k − 256·n) (linearity), and d only on hi(k)'s bits up to the end of
    /// the borrow chain of the subtraction, so hi(k) = 2^b + lo, lo < 16 (and hi(k) = lo, where
    /// the 24 bits wrap) cover every cycle for n < 16; the search stops at the first hit.
    fn first_undetected_replay(p: &[u8]) -> (u32, u32) {
        let tag = u32::from(p[0]);
        for n in 1..=16u32 {
            for b in 4..=24 {
                for lo in 0..16u32 {
                    let hi = if b < 24 { 1 << b } else { 0 } | lo;
                    let k = hi << 8 | tag;
                    let old = k.wrapping_sub(n << 8);
                    if e2e_crc_in_cycle(0xC101, old, p) == e2e_crc_in_cycle(0xC101, k, p) {
                        return (n, k);
                    }
                }
            }
        }
        (0, 0)
    }

    #[test]
    fn cycle_high_bits_enter_the_crc_after_the_data_id() {
        let p = [7u8, 2, 3, 4];
        let k = 0x1234_5607u32;
        let joined = [0x01, 0xC1, 0x56, 0x34, 0x12, 7, 2, 3, 4];
        assert_eq!(e2e_crc_in_cycle(0xC101, k, &p), crc8(&joined));
        // Only bits 8..31 enter (bits 0..7 are the alive counter in the payload).
        assert_eq!(
            e2e_crc_in_cycle(0xC101, k, &p),
            e2e_crc_in_cycle(0xC101, k ^ 0xFF, &p)
        );
        // A replay 256·n cycles late, n ≤ 15, fails at every cycle; from n = 16 on some cycles
        // let one through (an 8-bit CRC over 24 implicit bits; docs/protocol.md, E2E).
        assert_eq!(first_undetected_replay(&p), (16, 0x40_0007));
    }
}
