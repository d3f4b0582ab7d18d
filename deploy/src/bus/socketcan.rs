//! Linux SocketCAN (`socketcan:IFACE`, e.g. `socketcan:can0` or `socketcan:vcan0`), with the
//! `socketcan` crate; compiled with `--features socketcan`. The interface must be up with its
//! bitrate set (`ip link set can0 up type can bitrate 500000`).
//!
//! Extended data frames are sent and received as they are; standard, remote and error frames
//! on the interface are skipped on receive.

use super::{io_error, spec_error};
use crate::frame::{Bus, BusError, Frame};
use socketcan::{CanFrame, CanSocket, EmbeddedFrame, ExtendedId, Id, Socket};
use std::io;
use std::time::{Duration, Instant};

/// A raw CAN socket bound to one interface.
#[derive(Debug)]
pub struct SocketCanBus {
    socket: CanSocket,
    name: String,
}

impl SocketCanBus {
    /// Opens a raw CAN socket on `iface`.
    pub fn open(iface: &str) -> Result<Self, BusError> {
        let name = format!("socketcan:{iface}");
        let socket = CanSocket::open(iface).map_err(|e| io_error(&name, e))?;
        // A full transmit queue fails the send instead of blocking the control loop.
        socket.set_nonblocking(true).map_err(|e| io_error(&name, e))?;
        Ok(Self { socket, name })
    }

    /// The `IFACE` part of a `socketcan:` spec.
    pub(crate) fn open_spec(spec: &str, iface: &str) -> Result<Self, BusError> {
        if iface.is_empty() || iface.len() > 15 || iface.contains(['/', ' ']) {
            return Err(spec_error(
                spec,
                format!("`{iface}` is not a network interface name (e.g. can0, vcan0)"),
            ));
        }
        Self::open(iface)
    }
}

impl Bus for SocketCanBus {
    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        let invalid = |what: String| io_error(&self.name, io::Error::new(io::ErrorKind::InvalidInput, what));
        let id =
            ExtendedId::new(frame.id).ok_or_else(|| invalid(format!("identifier {:08X} exceeds 29 bits", frame.id)))?;
        let can_frame =
            CanFrame::new(id, frame.payload()).ok_or_else(|| invalid(format!("length {} exceeds 8", frame.len)))?;
        self.socket.write_frame(&can_frame).map_err(|e| io_error(&self.name, e))
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Frame>, BusError> {
        let deadline = Instant::now() + timeout;
        loop {
            let remaining = deadline.saturating_duration_since(Instant::now());
            let received = if remaining.is_zero() {
                self.socket.read_frame()
            } else {
                self.socket.read_frame_timeout(remaining)
            };
            match received {
                Ok(CanFrame::Data(data)) => {
                    if let Id::Extended(id) = data.id() {
                        let mut bytes = [0u8; 8];
                        bytes[..data.data().len()].copy_from_slice(data.data());
                        return Ok(Some(Frame {
                            id: id.as_raw(),
                            len: data.data().len() as u8,
                            data: bytes,
                        }));
                    }
                }
                Ok(_) => {} // remote or error frame: not ours
                Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) => {
                    if remaining.is_zero() {
                        return Ok(None);
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(io_error(&self.name, e)),
            }
            if Instant::now() >= deadline && remaining.is_zero() {
                return Ok(None);
            }
        }
    }

    fn describe(&self) -> String {
        self.name.clone()
    }
}
