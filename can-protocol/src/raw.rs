//! A raw CAN FD frame: an 11-bit identifier and 0..=64 data bytes of a legal CAN FD length.

use crate::StandardId;

/// Largest CAN FD payload.
pub const MAX_DATA_LEN: usize = 64;

/// Why a raw frame could not be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum RawFrameError {
    /// The length is not one of 0..=8, 12, 16, 20, 24, 32, 48, 64.
    IllegalLength,
}

/// Whether `len` is a length a CAN FD frame can have (DLC 0..=15).
pub const fn is_fd_len(len: usize) -> bool {
    matches!(len, 0..=8 | 12 | 16 | 20 | 24 | 32 | 48 | 64)
}

/// A CAN FD frame with a standard (11-bit) identifier, as it crosses any bus.
///
/// Invariant: the identifier fits in 11 bits (it is a [`StandardId`]), the length is a legal CAN FD length and every
/// data byte beyond the length is zero (so the derived `PartialEq` compares frames). Aligned to
/// 4 bytes so that copies and clears of a frame run word by word.
#[derive(Clone, Copy, PartialEq, Eq)]
#[repr(C, align(4))]
pub struct RawFrame {
    // The data first, at offset 0: word-aligned for copies from and into aligned buffers.
    data: [u8; MAX_DATA_LEN],
    id: StandardId,
    len: u8,
}

impl RawFrame {
    /// Identifier 0 with no data (a legal frame; the starting value of frame buffers).
    pub const EMPTY: RawFrame = RawFrame {
        data: [0; MAX_DATA_LEN],
        id: StandardId::ZERO,
        len: 0,
    };

    /// A frame with identifier `id` and payload `data`; fails only on an illegal length.
    pub fn new(id: StandardId, data: &[u8]) -> Result<Self, RawFrameError> {
        if !is_fd_len(data.len()) {
            return Err(RawFrameError::IllegalLength);
        }
        let mut buf = [0u8; MAX_DATA_LEN];
        buf[..data.len()].copy_from_slice(data);
        Ok(Self {
            id,
            len: data.len() as u8,
            data: buf,
        })
    }
    /// The 11-bit identifier.
    pub fn id(&self) -> StandardId {
        self.id
    }
    /// The payload (its length is a legal CAN FD length).
    pub fn data(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }

    /// For the encoder, which builds frames in place: makes `self` a frame `id` of `len` zero
    /// bytes and returns its whole data array. The caller may write only `..len` (the bytes
    /// beyond must stay zero). The first `CLEAR` bytes are cleared with a fixed-size store;
    /// bytes from `CLEAR` on only up to the old or new length, whichever is longer (beyond the
    /// old length they are zero already).
    #[inline(always)]
    pub(crate) fn reset<const CLEAR: usize>(
        &mut self,
        id: StandardId,
        len: usize,
    ) -> Result<&mut [u8; MAX_DATA_LEN], RawFrameError> {
        if !is_fd_len(len) {
            return Err(RawFrameError::IllegalLength);
        }
        let end = (self.len as usize).max(len);
        self.data[..CLEAR].fill(0);
        if end > CLEAR {
            self.data[CLEAR..end].fill(0);
        }
        self.id = id;
        self.len = len as u8;
        Ok(&mut self.data)
    }
}

impl core::fmt::Debug for RawFrame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "RawFrame({:03X}#", self.id.as_raw())?;
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        write!(f, ")")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn id(raw: u16) -> StandardId {
        StandardId::new(raw).unwrap()
    }

    #[test]
    fn rejects_bad_length() {
        assert_eq!(
            RawFrame::new(id(0x10), &[0; 9]),
            Err(RawFrameError::IllegalLength)
        );
        let f = RawFrame::new(StandardId::MAX, &[1; 12]).unwrap();
        assert_eq!(f.data().len(), 12);
        assert_eq!(f.id(), StandardId::MAX);
    }

    #[test]
    fn reset_clears_what_the_old_frame_held() {
        let mut f = RawFrame::new(id(0x10), &[0xFF; 64]).unwrap();
        assert_eq!(f.reset::<8>(id(0x10), 9), Err(RawFrameError::IllegalLength));
        f.reset::<8>(id(0x20), 12).unwrap()[..12].fill(7);
        assert_eq!(f, RawFrame::new(id(0x20), &[7; 12]).unwrap());
        // Longer than CLEAR and than the old frame.
        f.reset::<8>(id(0x30), 48).unwrap();
        assert_eq!(f, RawFrame::new(id(0x30), &[0; 48]).unwrap());
        f.reset::<8>(StandardId::MAX, 0).unwrap();
        assert_eq!(f, RawFrame::new(StandardId::MAX, &[]).unwrap());
        assert_eq!(
            RawFrame::EMPTY,
            RawFrame::new(StandardId::ZERO, &[]).unwrap()
        );
    }
}
