//! A CAN frame with a 29-bit (extended, J1939-style) identifier, and the transport trait every
//! bus implements ([`crate::bus`]).

use std::time::Duration;

/// One classic CAN frame with an extended identifier.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct Frame {
    /// The 29-bit identifier (bits above 28 are zero).
    pub id: u32,
    /// Data length, 0…8.
    pub len: u8,
    /// Payload; bytes past `len` are zero.
    pub data: [u8; 8],
}

impl Frame {
    /// Largest extended identifier.
    pub const MAX_ID: u32 = 0x1FFF_FFFF;

    /// The payload bytes.
    pub fn payload(&self) -> &[u8] {
        &self.data[..usize::from(self.len.min(8))]
    }
}

/// Errors of a transport.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The `--bus` specification cannot be used.
    #[error("bus `{spec}`: {reason}")]
    Spec {
        /// The specification as given.
        spec: String,
        /// What is wrong.
        reason: String,
    },
    /// The transport failed (device gone, socket closed, …); a caller may reconnect.
    #[error("bus `{bus}`: {source}")]
    Io {
        /// The bus's description.
        bus: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The peer sent bytes that are not a frame of this transport's wire format.
    #[error("bus `{bus}`: malformed input: {reason}")]
    Malformed {
        /// The bus's description.
        bus: String,
        /// What was wrong.
        reason: String,
    },
}

/// A CAN transport: slcan, CAN over UDP, SocketCAN or in-memory.
pub trait Bus: Send {
    /// Sends one frame without blocking past the transport's own buffering.
    fn send(&mut self, frame: &Frame) -> Result<(), BusError>;
    /// The next received frame, waiting at most `timeout`; `Ok(None)` when none arrived.
    fn recv(&mut self, timeout: Duration) -> Result<Option<Frame>, BusError>;
    /// A short description for logs, e.g. `udp:127.0.0.1:20000=127.0.0.1:20001`.
    fn describe(&self) -> String;
}
