//! The CAN transports behind [`Bus`], chosen by a `--bus` specification ([`open`]):
//!
//! | spec | transport | module |
//! |---|---|---|
//! | `slcan:PATH[,bitrate=N]` | a serial CAN adapter speaking the Lawicel ASCII protocol (a pty in tests) | [`slcan`] |
//! | `udp:LOCAL=REMOTE` | CAN over UDP in the cannelloni wire format, unicast between two explicit addresses | [`udp`] |
//! | `socketcan:IFACE` | Linux SocketCAN (`--features socketcan`) | `socketcan` |
//! | `memory[:NAME]` | two ends in one process, joined by name (refused by the binaries, [`open_standalone`]) | [`memory`] |
//!
//! Every transport carries classic frames with 29-bit identifiers ([`Frame`]); standard
//! (11-bit), remote, error and CAN FD frames from other nodes of a shared bus are not ours and
//! are skipped on receive. Bytes from a peer that are not a frame of the transport's wire
//! format are [`BusError::Malformed`] (the frame is lost, the transport goes on); a transport
//! that failed is [`BusError::Io`], and the caller may [`open`] it again.
//!
//! [`Frame`]: crate::frame::Frame

pub mod memory;
pub mod slcan;
#[cfg(feature = "socketcan")]
pub mod socketcan;
pub mod udp;

use crate::frame::{Bus, BusError};

/// The transport a `--bus` specification names, opened (see the [module docs](self)).
///
/// ```
/// use std::time::Duration;
/// use valveless_deploy::bus;
/// use valveless_deploy::frame::Frame;
///
/// let mut a = bus::open("memory:doc")?;
/// let mut b = bus::open("memory:doc")?; // the other end of the same name
/// a.send(&Frame { id: 0x18FF_4080, len: 1, data: [7, 0, 0, 0, 0, 0, 0, 0] })?;
/// assert_eq!(b.recv(Duration::from_millis(100))?.map(|f| f.data[0]), Some(7));
/// assert!(bus::open("can:0").is_err());
/// # Ok::<(), valveless_deploy::frame::BusError>(())
/// ```
pub fn open(spec: &str) -> Result<Box<dyn Bus>, BusError> {
    let (kind, rest) = spec.split_once(':').unwrap_or((spec, ""));
    match kind {
        "memory" => Ok(Box::new(memory::open(rest))),
        "udp" => Ok(Box::new(udp::UdpBus::open_spec(spec, rest)?)),
        "slcan" => Ok(Box::new(slcan::SlcanBus::open_spec(spec, rest)?)),
        "socketcan" => open_socketcan(spec, rest),
        _ => Err(spec_error(
            spec,
            format!(
                "unknown transport `{kind}`: expected slcan:PATH, udp:LOCAL=REMOTE, \
                 socketcan:IFACE or memory[:NAME]"
            ),
        )),
    }
}

/// [`open`] for a binary on its own: `memory:` is refused, since its other end can only be in
/// the same process.
pub fn open_standalone(spec: &str) -> Result<Box<dyn Bus>, BusError> {
    if spec.split(':').next() == Some("memory") {
        return Err(spec_error(
            spec,
            "the in-memory bus joins two ends in one process, and this process has no peer on it: \
             use udp:LOCAL=REMOTE, slcan:PATH or socketcan:IFACE"
                .to_owned(),
        ));
    }
    open(spec)
}

#[cfg(feature = "socketcan")]
fn open_socketcan(spec: &str, iface: &str) -> Result<Box<dyn Bus>, BusError> {
    Ok(Box::new(socketcan::SocketCanBus::open_spec(spec, iface)?))
}

#[cfg(not(feature = "socketcan"))]
fn open_socketcan(spec: &str, _iface: &str) -> Result<Box<dyn Bus>, BusError> {
    Err(spec_error(
        spec,
        "this build has no SocketCAN transport: rebuild with `--features socketcan`".to_owned(),
    ))
}

/// A [`BusError::Spec`] for `spec`.
fn spec_error(spec: &str, reason: String) -> BusError {
    BusError::Spec {
        spec: spec.to_owned(),
        reason,
    }
}

/// A [`BusError::Io`] of the bus described as `bus`.
fn io_error(bus: &str, source: std::io::Error) -> BusError {
    BusError::Io {
        bus: bus.to_owned(),
        source,
    }
}

/// A [`BusError::Malformed`] of the bus described as `bus`.
fn malformed(bus: &str, reason: String) -> BusError {
    BusError::Malformed {
        bus: bus.to_owned(),
        reason,
    }
}
