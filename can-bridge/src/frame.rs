//! One CAN frame, classic or FD, as plain data: fixed-size, `Copy`, no allocation.

/// Largest standard (11-bit) identifier.
pub const MAX_STANDARD_ID: u32 = 0x7FF;
/// Largest extended (29-bit) identifier.
pub const MAX_EXTENDED_ID: u32 = 0x1FFF_FFFF;
/// Payload lengths a CAN FD frame can have (ISO 11898-1:2015 DLC 0..=15).
pub const FD_LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];
/// Longest classic CAN payload, bytes.
pub const CLASSIC_MAX_LEN: usize = 8;
/// Longest CAN FD payload, bytes.
pub const FD_MAX_LEN: usize = 64;

/// A frame that cannot exist on a CAN bus.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The identifier does not fit its format.
    #[error("CAN id {id:#x} does not fit a {bits}-bit identifier")]
    BadId {
        /// The rejected identifier.
        id: u32,
        /// 11 or 29.
        bits: u8,
    },
    /// The payload length is not a valid length for the frame kind.
    #[error("a {kind} frame cannot carry {len} bytes")]
    BadLength {
        /// `classic` or `FD`.
        kind: &'static str,
        /// The rejected length.
        len: usize,
    },
}

/// One CAN frame: identifier, format flags and up to 64 payload bytes.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct CanFrame {
    id: u32,
    extended: bool,
    fd: bool,
    bit_rate_switch: bool,
    len: u8,
    data: [u8; FD_MAX_LEN],
}

impl CanFrame {
    /// A classic CAN data frame (0..=8 bytes).
    pub fn classic(id: u32, extended: bool, payload: &[u8]) -> Result<Self, FrameError> {
        if payload.len() > CLASSIC_MAX_LEN {
            return Err(FrameError::BadLength {
                kind: "classic",
                len: payload.len(),
            });
        }
        Self::build(id, extended, false, false, payload)
    }

    /// A CAN FD frame; `payload.len()` must be one of [`FD_LENGTHS`]. `bit_rate_switch`
    /// sends the data phase at the data bit rate.
    pub fn fd(
        id: u32,
        extended: bool,
        bit_rate_switch: bool,
        payload: &[u8],
    ) -> Result<Self, FrameError> {
        if !FD_LENGTHS.contains(&payload.len()) {
            return Err(FrameError::BadLength {
                kind: "FD",
                len: payload.len(),
            });
        }
        Self::build(id, extended, true, bit_rate_switch, payload)
    }

    fn build(
        id: u32,
        extended: bool,
        fd: bool,
        bit_rate_switch: bool,
        payload: &[u8],
    ) -> Result<Self, FrameError> {
        let (max, bits) = if extended {
            (MAX_EXTENDED_ID, 29)
        } else {
            (MAX_STANDARD_ID, 11)
        };
        if id > max {
            return Err(FrameError::BadId { id, bits });
        }
        let mut data = [0; FD_MAX_LEN];
        data[..payload.len()].copy_from_slice(payload);
        Ok(Self {
            id,
            extended,
            fd,
            bit_rate_switch,
            // Checked above: at most 64.
            len: payload.len() as u8,
            data,
        })
    }

    /// The identifier (11 or 29 bits, see [`CanFrame::is_extended`]).
    pub fn id(&self) -> u32 {
        self.id
    }

    /// Whether the identifier is a 29-bit extended one.
    pub fn is_extended(&self) -> bool {
        self.extended
    }

    /// Whether this is a CAN FD frame.
    pub fn is_fd(&self) -> bool {
        self.fd
    }

    /// Whether a CAN FD frame switches to the data bit rate (BRS).
    pub fn bit_rate_switch(&self) -> bool {
        self.bit_rate_switch
    }

    /// The payload.
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }

    /// The payload, writable (its length stays).
    pub fn data_mut(&mut self) -> &mut [u8] {
        &mut self.data[..usize::from(self.len)]
    }

    /// Payload length, bytes.
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    /// Whether the payload is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl core::fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{:03X}", self.id)?;
        f.write_str(if self.fd { "##" } else { "#" })?;
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_that_cannot_exist_are_refused() {
        assert!(CanFrame::classic(0x800, false, &[]).is_err());
        assert!(CanFrame::classic(0x800, true, &[]).is_ok());
        assert!(CanFrame::classic(0x2000_0000, true, &[]).is_err());
        assert!(CanFrame::classic(0x100, false, &[0; 9]).is_err());
        assert!(CanFrame::fd(0x100, false, true, &[0; 9]).is_err());
        assert!(CanFrame::fd(0x100, false, true, &[0; 12]).is_ok());
        assert!(CanFrame::fd(0x100, false, true, &[0; 65]).is_err());
    }

    #[test]
    fn the_payload_is_kept_and_the_rest_is_zero() {
        let f = CanFrame::fd(0x123, false, true, &[1; 32]).unwrap();
        assert_eq!(f.len(), 32);
        assert!(f.data().iter().all(|&b| b == 1));
        assert!(f.is_fd() && f.bit_rate_switch() && !f.is_extended());
        assert_eq!(
            format!("{:?}", CanFrame::classic(0x7, false, &[0xAB]).unwrap()),
            "007#AB"
        );
    }
}
