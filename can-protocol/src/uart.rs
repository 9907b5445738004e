//! Binary framing of CAN FD frames over a byte stream (a UART; the QEMU board's UART0 ↔ host).
//!
//! One frame on the wire, `4 + len + 2` bytes:
//!
//! | offset      | size | field                                                                |
//! |-------------|------|----------------------------------------------------------------------|
//! | 0           | 1    | sync byte `0xA5`                                                     |
//! | 1           | 2    | CAN identifier, u16 little-endian; 11-bit, bits 11..15 must be 0     |
//! | 3           | 1    | data length in bytes, a legal CAN FD length (0..=8,12,16,20,24,32,48,64) |
//! | 4           | len  | data                                                                 |
//! | 4 + len     | 2    | CRC-16/CCITT-FALSE over bytes 1 .. 4+len, little-endian              |
//!
//! CRC-16/CCITT-FALSE: polynomial 0x1021, initial value 0xFFFF, no reflection, no final XOR
//! (check value of `"123456789"` is 0x29B1). Every frame is a CAN FD frame with bit-rate switch,
//! as on the real bus; the framing carries no FDF/BRS bits because there is nothing else.
//! A receiver that sees an identifier above 0x7FF, an illegal length or a CRC mismatch drops that
//! sync byte and rescans the bytes after it for the next one; it counts each kind of error.
//!
//! Used by the firmware's QEMU board (`firmware/src/board/qemu.rs`) and by the host's
//! `host-hil/src/bus/qemu.rs`: one definition for both ends.

use crate::{raw::is_fd_len, RawFrame, StandardId, MAX_DATA_LEN};

/// The byte that starts every frame.
pub const SYNC: u8 = 0xA5;
/// Largest encoded frame: sync + id + len + 64 data + CRC.
pub const MAX_WIRE_LEN: usize = 4 + MAX_DATA_LEN + 2;

/// CRC-16/CCITT-FALSE, bitwise (no table: 70 bytes per frame, flash matters more than cycles here).
pub fn crc16(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &b in bytes {
        crc ^= u16::from(b) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// Encodes `frame` into `out`; returns the number of bytes written.
pub fn encode(frame: &RawFrame, out: &mut [u8; MAX_WIRE_LEN]) -> usize {
    let data = frame.data();
    let n = data.len();
    out[0] = SYNC;
    out[1..3].copy_from_slice(&frame.id().as_raw().to_le_bytes());
    out[3] = n as u8;
    out[4..4 + n].copy_from_slice(data);
    let crc = crc16(&out[1..4 + n]);
    out[4 + n..6 + n].copy_from_slice(&crc.to_le_bytes());
    6 + n
}

/// Error counters of a [`Decoder`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DecodeStats {
    /// Frames decoded with a good CRC.
    pub frames: u32,
    /// Frames dropped for a CRC mismatch.
    pub crc_errors: u32,
    /// Headers dropped for an identifier above 0x7FF or an illegal length.
    pub header_errors: u32,
    /// Bytes skipped while hunting for a sync byte.
    pub skipped_bytes: u32,
}

/// Streaming decoder: feed it bytes, it yields whole frames. No allocation, bounded state.
///
/// On a bad header or CRC it drops only the sync byte and rescans what it holds, so a frame that
/// starts inside a damaged one is still found.
#[derive(Clone, Debug)]
pub struct Decoder {
    buf: [u8; MAX_WIRE_LEN],
    have: usize,
    /// [`Decoder::next_frame`] returned `None` and no frame came out since: then `buf` is
    /// empty, or starts with a sync byte and holds less than a header, or a valid header and
    /// less than its frame.
    settled: bool,
    stats: DecodeStats,
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Decoder {
    /// A decoder hunting for the first sync byte.
    pub const fn new() -> Self {
        Self {
            buf: [0; MAX_WIRE_LEN],
            have: 0,
            settled: true,
            stats: DecodeStats {
                frames: 0,
                crc_errors: 0,
                header_errors: 0,
                skipped_bytes: 0,
            },
        }
    }

    /// Error and frame counters so far.
    pub fn stats(&self) -> DecodeStats {
        self.stats
    }

    /// Takes one byte; returns a frame when one is complete. Call [`Decoder::next_frame`] until
    /// it returns `None` before pushing more, since a rescan can complete a second frame.
    pub fn push(&mut self, b: u8) -> Option<RawFrame> {
        if self.have == 0 && b != SYNC {
            self.stats.skipped_bytes = self.stats.skipped_bytes.wrapping_add(1);
            return None;
        }
        if self.have == MAX_WIRE_LEN {
            // Unreachable: a full buffer is always decided by next_frame. Stay bounded anyway.
            self.shift(1);
        }
        self.buf[self.have] = b;
        self.have += 1;
        if self.settled
            && (self.have < 4 || (self.have > 4 && self.have < 6 + usize::from(self.buf[3])))
        {
            // What next_frame would find, without rescanning: no header yet, or a header that
            // was already checked and a frame that is not complete.
            return None;
        }
        self.next_frame()
    }

    /// Takes a run of bytes and calls `out` with every frame they complete, in order.
    pub fn feed(&mut self, bytes: &[u8], mut out: impl FnMut(RawFrame)) {
        for &b in bytes {
            if let Some(f) = self.push(b) {
                out(f);
            }
            while let Some(f) = self.next_frame() {
                out(f);
            }
        }
    }

    /// A frame already complete in the buffer, if any.
    pub fn next_frame(&mut self) -> Option<RawFrame> {
        let f = self.scan();
        self.settled = f.is_none();
        f
    }

    fn scan(&mut self) -> Option<RawFrame> {
        loop {
            let start = self.buf[..self.have]
                .iter()
                .position(|&x| x == SYNC)
                .unwrap_or(self.have);
            if start > 0 {
                self.stats.skipped_bytes = self.stats.skipped_bytes.wrapping_add(start as u32);
                self.shift(start);
            }
            if self.have < 4 {
                return None;
            }
            // The identifier enters here: one beyond 11 bits is a header error.
            let id = StandardId::new(u16::from_le_bytes([self.buf[1], self.buf[2]]));
            let len = usize::from(self.buf[3]);
            let (Some(id), true) = (id, is_fd_len(len)) else {
                self.stats.header_errors = self.stats.header_errors.wrapping_add(1);
                self.shift(1);
                continue;
            };
            let need = 4 + len + 2;
            if self.have < need {
                return None;
            }
            let crc = u16::from_le_bytes([self.buf[4 + len], self.buf[5 + len]]);
            if crc != crc16(&self.buf[1..4 + len]) {
                self.stats.crc_errors = self.stats.crc_errors.wrapping_add(1);
                self.shift(1);
                continue;
            }
            let frame = RawFrame::new(id, &self.buf[4..4 + len]);
            self.shift(need);
            if let Ok(f) = frame {
                self.stats.frames = self.stats.frames.wrapping_add(1);
                return Some(f);
            }
        }
    }

    fn shift(&mut self, n: usize) {
        self.buf.copy_within(n..self.have, 0);
        self.have -= n;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn id(raw: u16) -> StandardId {
        StandardId::new(raw).unwrap()
    }

    fn wire(f: &RawFrame) -> ([u8; MAX_WIRE_LEN], usize) {
        let mut b = [0u8; MAX_WIRE_LEN];
        let n = encode(f, &mut b);
        (b, n)
    }

    /// The push fast path finds the same frames and counts the same errors as rescanning after
    /// every byte (the decoder before it), whether or not the caller drains `next_frame`.
    #[test]
    fn fast_path_equals_full_rescan() {
        let frames = [
            RawFrame::new(id(0x123), &[SYNC; 12]).unwrap(),
            RawFrame::new(id(0x7FF), &[]).unwrap(),
            RawFrame::new(id(0x10), &[1, 2, 3, SYNC, 5, 6, 7, 8]).unwrap(),
            RawFrame::new(id(0x20), &[0x5A; 64]).unwrap(),
        ];
        let mut bytes = std::vec::Vec::new();
        let mut seed = 12345u32;
        for i in 0..200 {
            let (mut w, n) = wire(&frames[i % frames.len()]);
            seed = seed.wrapping_mul(1_103_515_245).wrapping_add(12345);
            match seed >> 28 {
                0 => w[(seed as usize >> 8) % n] ^= 1 << (seed % 8),
                1 => bytes.extend_from_slice(&[SYNC, 0xFF, 0x07, 3]),
                2 => bytes.push(SYNC),
                _ => {}
            }
            bytes.extend_from_slice(&w[..n]);
        }
        let mut fast = Decoder::new();
        let mut got = std::vec::Vec::new();
        fast.feed(&bytes, |f| got.push(f));
        // Reference: a full rescan after every byte.
        let mut slow = Decoder::new();
        let mut want = std::vec::Vec::new();
        for &b in &bytes {
            if slow.have == 0 && b != SYNC {
                slow.stats.skipped_bytes += 1;
                continue;
            }
            slow.buf[slow.have] = b;
            slow.have += 1;
            while let Some(f) = slow.scan() {
                want.push(f);
            }
        }
        assert!(want.len() > 150, "{}", want.len());
        assert_eq!(got, want);
        assert_eq!(fast.stats(), slow.stats());
        // A caller that does not drain next_frame before pushing more.
        let mut lazy = Decoder::new();
        let mut got = std::vec::Vec::new();
        for &b in &bytes {
            if let Some(f) = lazy.push(b) {
                got.push(f);
            }
        }
        while let Some(f) = lazy.next_frame() {
            got.push(f);
        }
        assert!(got.len() > 150);
    }

    #[test]
    fn crc_check_value() {
        assert_eq!(crc16(b"123456789"), 0x29B1);
    }

    #[test]
    fn round_trip_and_resync() {
        let a = RawFrame::new(id(0x123), &[7; 12]).unwrap();
        let b = RawFrame::new(id(0x7FF), &[]).unwrap();
        let mut bytes = std::vec![0x00, SYNC, 0xFF, 0xFF];
        let (w, n) = wire(&a);
        bytes.extend_from_slice(&w[..n]);
        let (mut w, n) = wire(&b);
        w[4] ^= 1;
        bytes.extend_from_slice(&w[..n]);
        let (w, n) = wire(&b);
        bytes.extend_from_slice(&w[..n]);
        let mut d = Decoder::new();
        let mut got = std::vec::Vec::new();
        for x in bytes {
            if let Some(f) = d.push(x) {
                got.push(f);
            }
            while let Some(f) = d.next_frame() {
                got.push(f);
            }
        }
        assert_eq!(got, std::vec![a, b]);
        assert_eq!(
            (
                d.stats().header_errors,
                d.stats().crc_errors,
                d.stats().frames
            ),
            (1, 1, 2)
        );
    }
}
