//! Binary framing of CAN FD frames over a byte stream (the QEMU board's UART0 ↔ host).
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
//! A receiver that sees an identifier above 0x7FF, an illegal length or a CRC mismatch drops what
//! it has and hunts for the next sync byte; it counts each kind of error.
//!
//! The same format is implemented on the host in `host-hil/src/qemu.rs`.

use can_protocol::{raw::is_fd_len, RawFrame, MAX_DATA_LEN};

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
    out[1..3].copy_from_slice(&frame.id().to_le_bytes());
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

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum State {
    Hunt,
    Header,
    Body,
}

/// Streaming decoder: feed it bytes, it yields whole frames. No allocation, bounded state.
#[derive(Clone, Debug)]
pub struct Decoder {
    state: State,
    buf: [u8; MAX_WIRE_LEN],
    have: usize,
    need: usize,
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
            state: State::Hunt,
            buf: [0; MAX_WIRE_LEN],
            have: 0,
            need: 0,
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

    /// Takes one byte; returns a frame when this byte completed a valid one.
    pub fn push(&mut self, b: u8) -> Option<RawFrame> {
        match self.state {
            State::Hunt => {
                if b == SYNC {
                    self.buf[0] = b;
                    self.have = 1;
                    self.state = State::Header;
                } else {
                    self.stats.skipped_bytes = self.stats.skipped_bytes.wrapping_add(1);
                }
                None
            }
            State::Header => {
                self.buf[self.have] = b;
                self.have += 1;
                if self.have == 4 {
                    let id = u16::from_le_bytes([self.buf[1], self.buf[2]]);
                    let len = usize::from(self.buf[3]);
                    if id > 0x7FF || !is_fd_len(len) {
                        self.stats.header_errors = self.stats.header_errors.wrapping_add(1);
                        self.state = State::Hunt;
                    } else {
                        self.need = 4 + len + 2;
                        self.state = State::Body;
                    }
                }
                None
            }
            State::Body => {
                self.buf[self.have] = b;
                self.have += 1;
                if self.have < self.need {
                    return None;
                }
                self.state = State::Hunt;
                let n = self.need - 6;
                let crc = u16::from_le_bytes([self.buf[4 + n], self.buf[5 + n]]);
                if crc != crc16(&self.buf[1..4 + n]) {
                    self.stats.crc_errors = self.stats.crc_errors.wrapping_add(1);
                    return None;
                }
                let id = u16::from_le_bytes([self.buf[1], self.buf[2]]);
                match RawFrame::new(id, &self.buf[4..4 + n]) {
                    Ok(f) => {
                        self.stats.frames = self.stats.frames.wrapping_add(1);
                        Some(f)
                    }
                    Err(_) => {
                        // Unreachable: id and length were checked in the header.
                        self.stats.header_errors = self.stats.header_errors.wrapping_add(1);
                        None
                    }
                }
            }
        }
    }
}
