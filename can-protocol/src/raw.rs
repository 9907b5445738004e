//! A raw CAN FD frame: an 11-bit identifier and 0..=64 data bytes of a legal CAN FD length.

/// Largest CAN FD payload.
pub const MAX_DATA_LEN: usize = 64;

/// Why a raw frame could not be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum RawFrameError {
    /// The identifier does not fit in 11 bits.
    IdOutOfRange,
    /// The length is not one of 0..=8, 12, 16, 20, 24, 32, 48, 64.
    IllegalLength,
}

/// Whether `len` is a length a CAN FD frame can have (DLC 0..=15).
pub const fn is_fd_len(len: usize) -> bool {
    matches!(len, 0..=8 | 12 | 16 | 20 | 24 | 32 | 48 | 64)
}

/// A CAN FD frame with a standard (11-bit) identifier, as it crosses any bus.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct RawFrame {
    id: u16,
    len: u8,
    data: [u8; MAX_DATA_LEN],
}

impl RawFrame {
    /// A frame with identifier `id` and payload `data`.
    pub fn new(id: u16, data: &[u8]) -> Result<Self, RawFrameError> {
        if id > 0x7FF {
            return Err(RawFrameError::IdOutOfRange);
        }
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
    pub fn id(&self) -> u16 {
        self.id
    }
    /// The payload (its length is a legal CAN FD length).
    pub fn data(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }
}

impl core::fmt::Debug for RawFrame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "RawFrame({:03X}#", self.id)?;
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        write!(f, ")")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn rejects_bad_id_and_length() {
        assert_eq!(RawFrame::new(0x800, &[]), Err(RawFrameError::IdOutOfRange));
        assert_eq!(
            RawFrame::new(0x10, &[0; 9]),
            Err(RawFrameError::IllegalLength)
        );
        let f = RawFrame::new(0x7FF, &[1; 12]).unwrap();
        assert_eq!(f.data().len(), 12);
        assert_eq!(f.id(), 0x7FF);
    }
}
