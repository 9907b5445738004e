//! The 11-bit standard CAN identifier as a type (after embedded-can's `StandardId`): a value
//! of [`StandardId`] is always in `0..=0x7FF`, so nothing downstream checks it again.

/// A standard (11-bit) CAN identifier, `0..=0x7FF`; lower is higher priority.
///
/// The only constructor is [`StandardId::new`], which refuses anything wider than 11 bits.
/// In a `const`, `StandardId::new(raw).unwrap()` makes an out-of-range literal a compile
/// error (the frame table builds its identifiers so). Identifiers from outside (a bus, a log,
/// a byte stream) are converted once, where they enter, and a `None` is handled there as a
/// bad frame.
///
/// ```
/// use can_protocol::StandardId;
/// const TOP: StandardId = StandardId::new(0x7FF).unwrap();
/// assert_eq!(TOP, StandardId::MAX);
/// assert_eq!(StandardId::new(0x800), None);
/// ```
///
/// An identifier beyond 11 bits in a `const` does not compile:
///
/// ```compile_fail
/// use can_protocol::StandardId;
/// const WIDE: StandardId = StandardId::new(0x800).unwrap();
/// let _ = WIDE;
/// ```
#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Debug)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct StandardId(u16);

impl StandardId {
    /// Identifier 0 (the highest priority).
    pub const ZERO: StandardId = StandardId(0);
    /// Identifier 0x7FF (the lowest priority, the largest 11-bit value).
    pub const MAX: StandardId = StandardId(0x7FF);

    /// `raw` as an identifier, or `None` if it does not fit in 11 bits.
    #[inline]
    pub const fn new(raw: u16) -> Option<Self> {
        if raw <= Self::MAX.0 {
            Some(StandardId(raw))
        } else {
            None
        }
    }

    /// The identifier as a number, `0..=0x7FF`.
    #[inline]
    pub const fn as_raw(self) -> u16 {
        self.0
    }
}

impl core::fmt::UpperHex for StandardId {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        core::fmt::UpperHex::fmt(&self.0, f)
    }
}

impl core::fmt::LowerHex for StandardId {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        core::fmt::LowerHex::fmt(&self.0, f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn new_accepts_exactly_the_11_bit_range() {
        assert_eq!(StandardId::new(0), Some(StandardId::ZERO));
        assert_eq!(StandardId::new(0x7FF), Some(StandardId::MAX));
        assert_eq!(StandardId::new(0x800), None);
        assert_eq!(StandardId::new(u16::MAX), None);
        assert_eq!(StandardId::new(0x123).map(StandardId::as_raw), Some(0x123));
    }

    #[test]
    fn hex_formatting_is_the_raw_value() {
        let id = StandardId::new(0x1A).unwrap();
        assert_eq!(format!("{id:03X} {id:x}"), "01A 1a");
    }
}
