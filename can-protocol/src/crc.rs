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

/// Table-driven CRC, built at compile time from [`POLY`]: `TABLES[0]` is the byte table T
/// (register after one byte), `TABLES[k]` is T applied k + 1 times (the register after a byte
/// followed by k zero bytes), for slicing by four.
const TABLES: [[u8; 256]; 4] = build_tables();

const fn build_tables() -> [[u8; 256]; 4] {
    let mut t = [[0u8; 256]; 4];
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
        t[0][i] = c;
        i += 1;
    }
    let mut n = 1;
    while n < 4 {
        let mut i = 0;
        while i < 256 {
            t[n][i] = t[0][t[n - 1][i] as usize];
            i += 1;
        }
        n += 1;
    }
    t
}

/// Feed `data` into a running (un-finalised) CRC register.
///
/// Four bytes per step: the register update is linear over GF(2), so after bytes b0..b3 it
/// is T⁴(reg ⊕ b0) ⊕ T³(b1) ⊕ T²(b2) ⊕ T(b3), four independent table loads instead of a
/// chain of four dependent ones (the same value as byte by byte, tested against a bitwise
/// reference for every length up to 64).
pub fn update(reg: u8, data: &[u8]) -> u8 {
    let [t1, t2, t3, t4] = &TABLES;
    let mut words = data.chunks_exact(4);
    let mut c = reg;
    for w in &mut words {
        c = t4[(c ^ w[0]) as usize] ^ t3[w[1] as usize] ^ t2[w[2] as usize] ^ t1[w[3] as usize];
    }
    words
        .remainder()
        .iter()
        .fold(c, |c, &b| t1[(c ^ b) as usize])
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
            // Every start offset too: a running register fed in pieces (as e2e_crc does).
            for k in 0..=n {
                let reg = update(update(INIT, &data[..k]), &data[k..n]);
                assert_eq!(reg ^ XOR_OUT, crc8_bitwise(&data[..n]), "{k}/{n}");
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
}
