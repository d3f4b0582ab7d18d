//! CAN over UDP in the cannelloni wire format (version 2), unicast between two explicit
//! addresses: `udp:LOCAL=REMOTE`, e.g. `udp:127.0.0.1:20000=127.0.0.1:20001` on one end and
//! `udp:127.0.0.1:20001=127.0.0.1:20000` on the other (IPv6: `udp:[::1]:20000=[::1]:20001`).
//! A `cannelloni -I can0 -R HOST -r PORT -l PORT` on a machine with a real bus is a peer too.
//!
//! **Packet** (all integers big-endian):
//!
//! | bytes | field | value |
//! |---|---|---|
//! | 1 | version | 2 |
//! | 1 | op code | 0 (`DATA`) |
//! | 1 | sequence number | +1 per packet sent, wrapping |
//! | 2 | count | frames that follow |
//!
//! then per frame: `can_id` (4 bytes, `<linux/can.h>` encoding: bit 31 `CAN_EFF_FLAG` for a
//! 29-bit identifier, bit 30 `CAN_RTR_FLAG`, bit 29 `CAN_ERR_FLAG`), `len` (1 byte; bit 7 set
//! marks a CAN FD frame, followed by a flags byte), then `len` data bytes (none for a remote
//! frame). This transport sends one frame per packet, as soon as it is sent; it receives any
//! number per packet and skips the frames that are not extended data frames (standard, remote,
//! error, FD). Datagrams from addresses other than `REMOTE` are ignored; a datagram from
//! `REMOTE` that does not parse is [`BusError::Malformed`] and dropped whole.
//!
//! Multicast and broadcast addresses are refused: the pair talks to one peer only.

use super::{io_error, malformed, spec_error};
use crate::frame::{Bus, BusError, Frame};
use nix::errno::Errno;
use nix::poll::{PollFd, PollFlags, ppoll};
use nix::sys::time::TimeSpec;
use std::collections::VecDeque;
use std::io;
use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::os::fd::AsFd;
use std::time::{Duration, Instant};

/// Protocol version of the cannelloni UDP format.
pub const VERSION: u8 = 2;
/// Op code of a data packet.
pub const OP_DATA: u8 = 0;
/// `<linux/can.h>` flag of a 29-bit identifier.
pub const CAN_EFF_FLAG: u32 = 0x8000_0000;
/// `<linux/can.h>` flag of a remote frame.
pub const CAN_RTR_FLAG: u32 = 0x4000_0000;
/// `<linux/can.h>` flag of an error frame.
pub const CAN_ERR_FLAG: u32 = 0x2000_0000;
/// Bit of `len` marking a CAN FD frame in cannelloni's format.
const CANFD_FRAME: u8 = 0x80;
/// Header length [bytes].
const HEADER: usize = 5;

/// A UDP socket bound to `LOCAL` exchanging cannelloni packets with `REMOTE`.
#[derive(Debug)]
pub struct UdpBus {
    socket: UdpSocket,
    local: SocketAddr,
    remote: SocketAddr,
    sequence: u8,
    received: VecDeque<Frame>,
    buffer: Box<[u8; 65536]>,
}

impl UdpBus {
    /// Binds `local` and sends to `remote` (both unicast; `remote` not unspecified).
    pub fn open(local: SocketAddr, remote: SocketAddr) -> Result<Self, BusError> {
        let spec = format!("udp:{local}={remote}");
        check_address(&spec, "LOCAL", local, true)?;
        check_address(&spec, "REMOTE", remote, false)?;
        let socket = UdpSocket::bind(local).map_err(|e| io_error(&spec, e))?;
        let local = socket.local_addr().map_err(|e| io_error(&spec, e))?;
        socket.set_nonblocking(true).map_err(|e| io_error(&spec, e))?;
        Ok(Self {
            socket,
            local,
            remote,
            sequence: 0,
            received: VecDeque::new(),
            buffer: Box::new([0; 65536]),
        })
    }

    /// The `LOCAL=REMOTE` part of a `udp:` spec.
    pub(crate) fn open_spec(spec: &str, addresses: &str) -> Result<Self, BusError> {
        let Some((local, remote)) = addresses.split_once('=') else {
            return Err(spec_error(
                spec,
                format!("`{addresses}`: expected LOCAL=REMOTE, e.g. 127.0.0.1:20000=127.0.0.1:20001"),
            ));
        };
        let parse = |what: &str, text: &str| {
            text.parse::<SocketAddr>().map_err(|_| {
                spec_error(
                    spec,
                    format!("{what} `{text}` is not an address with a port (e.g. 127.0.0.1:20000 or [::1]:20000)"),
                )
            })
        };
        Self::open(parse("LOCAL", local)?, parse("REMOTE", remote)?)
    }

    /// The bound local address (with the port the system chose for port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// Waits up to `timeout` for one datagram from the remote and queues its frames; `false`
    /// when none came. The wait is a `ppoll` on a non-blocking socket: it ends within the
    /// timer slack of `timeout`, where a socket receive timeout (`SO_RCVTIMEO`) is rounded up
    /// to whole kernel ticks.
    fn receive_datagram(&mut self, timeout: Duration) -> Result<bool, BusError> {
        let bus = self.describe();
        if !timeout.is_zero() {
            let mut fds = [PollFd::new(self.socket.as_fd(), PollFlags::POLLIN)];
            match ppoll(&mut fds, Some(TimeSpec::from(timeout)), None) {
                Ok(0) | Err(Errno::EINTR) => return Ok(false),
                Ok(_) => {}
                Err(errno) => return Err(io_error(&bus, errno.into())),
            }
        }
        let result = self.socket.recv_from(&mut self.buffer[..]);
        match result {
            Ok((len, from)) if from == self.remote => {
                parse_packet(&self.buffer[..len], &mut self.received).map_err(|reason| malformed(&bus, reason))?;
                Ok(true)
            }
            Ok(_) => Ok(true), // another sender: not our peer
            Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) => Ok(false),
            // A connection-refused report of an earlier send (ICMP port unreachable) only says
            // that the peer is not up yet; UDP has no connection to lose.
            Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => Ok(true),
            Err(e) if e.kind() == io::ErrorKind::Interrupted => Ok(true),
            Err(e) => Err(io_error(&bus, e)),
        }
    }
}

impl Bus for UdpBus {
    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        let packet = encode_packet(self.sequence, std::slice::from_ref(frame));
        self.sequence = self.sequence.wrapping_add(1);
        match self.socket.send_to(&packet, self.remote) {
            Ok(_) => Ok(()),
            // A full socket buffer drops the datagram, as a saturated bus drops a frame: the
            // peer's timeout and alive counter see the loss, and the loop never blocks on it.
            Err(e) if matches!(e.kind(), io::ErrorKind::ConnectionRefused | io::ErrorKind::WouldBlock) => Ok(()),
            Err(e) => Err(io_error(&self.describe(), e)),
        }
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Frame>, BusError> {
        let deadline = Instant::now() + timeout;
        // Past the deadline, datagrams already queued are still read, a bounded number of them.
        let mut late_reads = 0;
        loop {
            if let Some(frame) = self.received.pop_front() {
                return Ok(Some(frame));
            }
            let remaining = deadline.saturating_duration_since(Instant::now());
            if remaining.is_zero() {
                late_reads += 1;
                if late_reads > 64 {
                    return Ok(None);
                }
            }
            if !self.receive_datagram(remaining)? && remaining.is_zero() {
                return Ok(None);
            }
        }
    }

    fn describe(&self) -> String {
        format!("udp:{}={}", self.local, self.remote)
    }
}

/// Refuses multicast and broadcast addresses (and an unspecified remote).
fn check_address(spec: &str, what: &str, address: SocketAddr, local: bool) -> Result<(), BusError> {
    let ip = address.ip();
    let broadcast = matches!(ip, IpAddr::V4(v4) if v4.is_broadcast());
    let reason = if ip.is_multicast() {
        Some("a multicast address: this transport is unicast between two peers")
    } else if broadcast {
        Some("a broadcast address: this transport is unicast between two peers")
    } else if !local && ip.is_unspecified() {
        Some("unspecified: the remote must be the peer's address")
    } else if !local && address.port() == 0 {
        Some("port 0: the remote must be the peer's port")
    } else {
        None
    };
    match reason {
        Some(reason) => Err(spec_error(spec, format!("{what} {address} is {reason}"))),
        None => Ok(()),
    }
}

/// The cannelloni packet with sequence number `sequence` carrying `frames` (extended data
/// frames).
fn encode_packet(sequence: u8, frames: &[Frame]) -> Vec<u8> {
    let mut packet = Vec::with_capacity(HEADER + frames.len() * 13);
    packet.extend_from_slice(&[VERSION, OP_DATA, sequence]);
    // Callers send one frame per packet; a u16 count covers anything a datagram can hold.
    packet.extend_from_slice(&(frames.len() as u16).to_be_bytes());
    for frame in frames {
        packet.extend_from_slice(&((frame.id & Frame::MAX_ID) | CAN_EFF_FLAG).to_be_bytes());
        packet.push(frame.len.min(8));
        packet.extend_from_slice(frame.payload());
    }
    packet
}

/// Appends the extended data frames of a cannelloni packet to `frames`; the others are
/// skipped. Nothing is appended when the packet is malformed.
fn parse_packet(packet: &[u8], frames: &mut VecDeque<Frame>) -> Result<(), String> {
    let [version, op_code, _sequence, count_high, count_low, ref body @ ..] = *packet else {
        return Err(format!("{} bytes: shorter than the 5-byte header", packet.len()));
    };
    if version != VERSION {
        return Err(format!("version {version}, expected {VERSION}"));
    }
    if op_code != OP_DATA {
        return Err(format!("op code {op_code}, expected {OP_DATA} (data)"));
    }
    let count = u16::from_be_bytes([count_high, count_low]);
    let mut parsed = Vec::new();
    let mut rest = body;
    for index in 0..count {
        let truncated = || format!("frame {index} of {count}: truncated");
        let [a, b, c, d, len, ref tail @ ..] = *rest else {
            return Err(truncated());
        };
        let can_id = u32::from_be_bytes([a, b, c, d]);
        let fd = len & CANFD_FRAME != 0;
        let (len, tail) = if fd {
            let [_flags, ref tail @ ..] = *tail else {
                return Err(truncated());
            };
            (len & !CANFD_FRAME, tail)
        } else {
            (len, tail)
        };
        if len > if fd { 64 } else { 8 } {
            return Err(format!("frame {index}: length {len}"));
        }
        let remote = can_id & CAN_RTR_FLAG != 0;
        let data_len = if remote { 0 } else { usize::from(len) };
        if tail.len() < data_len {
            return Err(truncated());
        }
        let (payload, tail) = tail.split_at(data_len);
        rest = tail;
        let extended_data = can_id & CAN_EFF_FLAG != 0 && !remote && can_id & CAN_ERR_FLAG == 0;
        if extended_data && !fd {
            let mut data = [0; 8];
            data[..payload.len()].copy_from_slice(payload);
            parsed.push(Frame {
                id: can_id & Frame::MAX_ID,
                len,
                data,
            });
        }
    }
    if !rest.is_empty() {
        return Err(format!("{} bytes after the {count} frames of the header", rest.len()));
    }
    frames.extend(parsed);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> Frame {
        Frame {
            id: 0x0CFF_1080,
            len: 3,
            data: [1, 2, 3, 0, 0, 0, 0, 0],
        }
    }

    #[test]
    fn a_packet_is_the_cannelloni_header_then_the_frame_with_its_eff_flag() {
        assert_eq!(
            encode_packet(7, &[frame()]),
            [2, 0, 7, 0, 1, 0x8C, 0xFF, 0x10, 0x80, 3, 1, 2, 3]
        );
        let mut frames = VecDeque::new();
        parse_packet(&encode_packet(7, &[frame(), frame()]), &mut frames).unwrap();
        assert_eq!(frames, [frame(), frame()]);
    }

    #[test]
    fn standard_remote_error_and_fd_frames_are_skipped_not_errors() {
        let mut packet = vec![2, 0, 0, 0, 5];
        packet.extend_from_slice(&[0, 0, 0x01, 0x23, 1, 0xAA]); // standard 0x123
        packet.extend_from_slice(&[0xC0, 0, 0, 1, 4]); // extended remote, no data
        packet.extend_from_slice(&[0x20, 0, 0, 4, 8, 0, 0, 0, 0, 0, 0, 0, 0]); // error frame
        packet.extend_from_slice(&[0x80, 0, 0, 2, 0x82, 0x01, 9, 9]); // FD, 2 bytes
        packet.extend_from_slice(&[0x8C, 0xFF, 0x10, 0x80, 3, 1, 2, 3]); // ours
        let mut frames = VecDeque::new();
        parse_packet(&packet, &mut frames).unwrap();
        assert_eq!(frames, [frame()]);
    }

    #[test]
    fn malformed_packets_are_errors_that_name_the_problem() {
        let good = encode_packet(0, &[frame()]);
        let cases: [(Vec<u8>, &str); 6] = [
            (vec![2, 0, 0], "header"),
            ([&[3u8][..], &good[1..]].concat(), "version 3"),
            ([&good[..1], &[1u8][..], &good[2..]].concat(), "op code 1"),
            (good[..good.len() - 1].to_vec(), "truncated"),
            ([&good[..], &[0u8][..]].concat(), "1 bytes after"),
            ([&good[..9], &[9u8, 0, 0, 0, 0, 0, 0, 0, 0, 0][..]].concat(), "length 9"),
        ];
        for (packet, expected) in cases {
            let mut frames = VecDeque::new();
            let error = parse_packet(&packet, &mut frames).unwrap_err();
            assert!(error.contains(expected), "{packet:02X?}: {error}");
            assert!(frames.is_empty());
        }
    }
}
