//! slcan: serial CAN adapters speaking the Lawicel ASCII protocol (CANable, CANUSB, USBtin and
//! their kin), and any peer on a pseudo-terminal: `slcan:PATH[,bitrate=N]`.
//!
//! The codec is our own, a hundred lines: the `slcan` crate has no extended (29-bit) frames,
//! and `serialport` would bring udev and a second terminal layer for what raw termios (`nix`)
//! does in a few calls.
//!
//! **Opening** `PATH` (`O_NOCTTY`, non-blocking): raw mode (`cfmakeraw`, `CLOCAL | CREAD`,
//! 115200 baud, which USB adapters ignore and a pty too), the input queue flushed, then the
//! Lawicel commands `C` (close, in case the channel was left open), `S<n>` (the CAN bitrate,
//! default 500 kbit/s: `S6`) and `O` (open), each ended by `\r`.
//!
//! **Frames**: a data frame with a 29-bit identifier is sent as `T` + 8 hex digits of the
//! identifier + the length digit + 2 hex digits per byte + `\r`, e.g. `T0CFF108080012D204000000000\r`.
//! Received lines end in `\r` (or `\a`, an adapter's error reply); in a `T` line, 4 more hex
//! digits (an adapter's time stamp, `Z1`) are allowed and ignored. Lines that are not
//! extended data frames are not ours and are skipped: standard (`t`), remote (`r`, `R`) and FD
//! (`d`, `D`, `b`, `B`) frames, the adapter's replies (empty, `z`, `Z`, `V…`, `N…`, `F…`) and
//! another host's commands (`O`, `C`, `S6`, … when two hosts share a null modem, as
//! [`NullModem`] makes). Anything else, e.g. a `T` line with a bad digit or length, or a line
//! longer than [`MAX_LINE`], is [`BusError::Malformed`]; the line is dropped and the stream
//! goes on at the next terminator.
//!
//! A pty pair joined like a null-modem cable ([`NullModem`]) lets two processes (or a process
//! and python-can's `slcan` interface) talk slcan without an adapter.

use super::{io_error, malformed, spec_error};
use crate::frame::{Bus, BusError, Frame};
use nix::errno::Errno;
use nix::fcntl::OFlag;
use nix::poll::{PollFd, PollFlags, ppoll};
use nix::sys::termios::{self, BaudRate, ControlFlags, FlushArg, SetArg};
use nix::sys::time::TimeSpec;
use std::fs::{File, OpenOptions};
use std::io::{self, Read, Write};
use std::os::fd::{AsFd, OwnedFd};
use std::os::unix::fs::OpenOptionsExt;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Longest line accepted: `T`, 8 + 1 + 16 digits and a 4-digit time stamp, with margin.
pub const MAX_LINE: usize = 64;
/// CAN bitrate when the spec gives none [bit/s].
pub const DEFAULT_BITRATE: u32 = 500_000;
/// Bytes waiting for the device beyond which `send` fails instead of queueing more.
const MAX_PENDING: usize = 4096;

/// The Lawicel `S<n>` code of each bitrate [bit/s].
const BITRATES: [(u32, u8); 9] = [
    (10_000, 0),
    (20_000, 1),
    (50_000, 2),
    (100_000, 3),
    (125_000, 4),
    (250_000, 5),
    (500_000, 6),
    (800_000, 7),
    (1_000_000, 8),
];

/// An slcan adapter (or pty) opened on its device path.
#[derive(Debug)]
pub struct SlcanBus {
    file: File,
    name: String,
    received: Vec<u8>,
    pending: Vec<u8>,
}

impl SlcanBus {
    /// Opens the device at `path` and the CAN channel at `bitrate` [bit/s] (one of 10 k, 20 k,
    /// 50 k, 100 k, 125 k, 250 k, 500 k, 800 k, 1 M).
    pub fn open(path: &str, bitrate: u32) -> Result<Self, BusError> {
        let name = format!("slcan:{path}");
        let Some(&(_, code)) = BITRATES.iter().find(|(rate, _)| *rate == bitrate) else {
            return Err(spec_error(&name, bitrate_reason(bitrate)));
        };
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags((OFlag::O_NOCTTY | OFlag::O_NONBLOCK).bits())
            .open(path)
            .map_err(|e| io_error(&name, e))?;
        let mut settings = termios::tcgetattr(&file).map_err(|errno| match errno {
            Errno::ENOTTY => spec_error(&name, format!("{path} is not a serial device (a tty)")),
            errno => io_error(&name, errno.into()),
        })?;
        termios::cfmakeraw(&mut settings);
        settings.control_flags |= ControlFlags::CLOCAL | ControlFlags::CREAD;
        termios::cfsetspeed(&mut settings, BaudRate::B115200).map_err(|e| io_error(&name, e.into()))?;
        termios::tcsetattr(&file, SetArg::TCSANOW, &settings).map_err(|e| io_error(&name, e.into()))?;
        termios::tcflush(&file, FlushArg::TCIFLUSH).map_err(|e| io_error(&name, e.into()))?;
        let mut bus = Self {
            file,
            name,
            received: Vec::new(),
            pending: Vec::new(),
        };
        bus.pending.extend_from_slice(format!("C\rS{code}\rO\r").as_bytes());
        bus.write_pending()?;
        Ok(bus)
    }

    /// The `PATH[,bitrate=N]` part of an `slcan:` spec.
    pub(crate) fn open_spec(spec: &str, rest: &str) -> Result<Self, BusError> {
        let (path, options) = rest.split_once(',').unwrap_or((rest, ""));
        if path.is_empty() {
            return Err(spec_error(
                spec,
                "no device path: expected slcan:PATH[,bitrate=N]".to_owned(),
            ));
        }
        let mut bitrate = DEFAULT_BITRATE;
        for option in options.split(',').filter(|o| !o.is_empty()) {
            bitrate = match option.split_once('=') {
                Some(("bitrate", value)) => value
                    .parse()
                    .map_err(|_| spec_error(spec, bitrate_reason_text(value)))?,
                _ => {
                    return Err(spec_error(
                        spec,
                        format!("unknown option `{option}`: the only option is bitrate=N"),
                    ));
                }
            };
        }
        Self::open(path, bitrate).map_err(|error| match error {
            BusError::Spec { reason, .. } => spec_error(spec, reason),
            other => other,
        })
    }

    /// Writes what the device accepts of the pending bytes without blocking.
    fn write_pending(&mut self) -> Result<(), BusError> {
        while !self.pending.is_empty() {
            match self.file.write(&self.pending) {
                Ok(0) => break,
                Ok(n) => {
                    self.pending.drain(..n);
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(io_error(&self.name, e)),
            }
        }
        Ok(())
    }

    /// Reads what the device has without blocking; an end of file is a lost device.
    fn read_available(&mut self) -> Result<(), BusError> {
        let mut chunk = [0u8; 512];
        for _ in 0..16 {
            match self.file.read(&mut chunk) {
                Ok(0) => {
                    return Err(io_error(
                        &self.name,
                        io::Error::new(io::ErrorKind::UnexpectedEof, "the device was closed"),
                    ));
                }
                Ok(n) => self.received.extend_from_slice(&chunk[..n]),
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(io_error(&self.name, e)),
            }
        }
        Ok(())
    }

    /// The next frame among the complete lines received; skipped lines are consumed.
    fn next_buffered_frame(&mut self) -> Result<Option<Frame>, BusError> {
        while let Some(end) = self.received.iter().position(|&b| b == b'\r' || b == b'\x07') {
            let line: Vec<u8> = self.received.drain(..=end).collect();
            let (terminator, line) = line.split_last().expect("the line holds its terminator");
            let line = trim_newlines(line);
            if *terminator == b'\x07' || line.is_empty() {
                continue; // an adapter's error or OK reply to a command
            }
            match parse_line(line) {
                Ok(Some(frame)) => return Ok(Some(frame)),
                Ok(None) => {}
                Err(reason) => {
                    return Err(malformed(
                        &self.name,
                        format!("line `{}`: {reason}", line.escape_ascii()),
                    ));
                }
            }
        }
        if self.received.len() > MAX_LINE {
            let length = self.received.len();
            self.received.clear();
            return Err(malformed(
                &self.name,
                format!("{length} bytes without a line terminator"),
            ));
        }
        Ok(None)
    }

    /// Waits up to `timeout` for input (and for room to write what is pending); `true` when the
    /// device has something to read (or has failed, which the read then reports).
    fn wait(&mut self, timeout: Duration) -> Result<bool, BusError> {
        let mut events = PollFlags::POLLIN;
        if !self.pending.is_empty() {
            events |= PollFlags::POLLOUT;
        }
        let mut fds = [PollFd::new(self.file.as_fd(), events)];
        match ppoll(&mut fds, Some(TimeSpec::from(timeout)), None) {
            Ok(0) | Err(Errno::EINTR) => return Ok(false),
            Ok(_) => {}
            Err(errno) => return Err(io_error(&self.name, errno.into())),
        }
        let revents = fds[0].revents().unwrap_or(PollFlags::empty());
        if revents.contains(PollFlags::POLLOUT) {
            self.write_pending()?;
        }
        Ok(revents.intersects(PollFlags::POLLIN | PollFlags::POLLHUP | PollFlags::POLLERR))
    }
}

impl Bus for SlcanBus {
    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        self.write_pending()?;
        if self.pending.len() > MAX_PENDING {
            return Err(io_error(
                &self.name,
                io::Error::new(
                    io::ErrorKind::WouldBlock,
                    format!("the device is not taking data ({} bytes waiting)", self.pending.len()),
                ),
            ));
        }
        self.pending.extend_from_slice(&format_frame(frame));
        self.write_pending()
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Frame>, BusError> {
        let deadline = Instant::now() + timeout;
        // Past the deadline, input already there is still read, a bounded number of times.
        let mut late_reads = 0;
        loop {
            if let Some(frame) = self.next_buffered_frame()? {
                return Ok(Some(frame));
            }
            let remaining = deadline.saturating_duration_since(Instant::now());
            if remaining.is_zero() {
                late_reads += 1;
                if late_reads > 16 {
                    return Ok(None);
                }
            }
            if self.wait(remaining)? {
                self.read_available()?;
            } else if remaining.is_zero() {
                return Ok(None);
            }
        }
    }

    fn describe(&self) -> String {
        self.name.clone()
    }
}

fn bitrate_reason(bitrate: u32) -> String {
    bitrate_reason_text(&bitrate.to_string())
}

fn bitrate_reason_text(value: &str) -> String {
    let rates: Vec<String> = BITRATES.iter().map(|(rate, _)| rate.to_string()).collect();
    format!("bitrate {value}: must be one of {} bit/s", rates.join(", "))
}

fn trim_newlines(mut line: &[u8]) -> &[u8] {
    while let [b'\n' | b' ', rest @ ..] = line {
        line = rest;
    }
    while let [rest @ .., b'\n' | b' '] = line {
        line = rest;
    }
    line
}

/// The Lawicel line of an extended data frame: `T` + id (8 hex) + length + data (hex) + `\r`.
fn format_frame(frame: &Frame) -> Vec<u8> {
    let mut line = format!("T{:08X}{}", frame.id & Frame::MAX_ID, frame.len.min(8));
    for byte in frame.payload() {
        line.push_str(&format!("{byte:02X}"));
    }
    line.push('\r');
    line.into_bytes()
}

/// The frame of one received line (without its terminator): `Some` for an extended data
/// frame, `None` for a line that is not ours (see the [module docs](self)), an error naming
/// what is wrong otherwise.
fn parse_line(line: &[u8]) -> Result<Option<Frame>, String> {
    let Some((&kind, rest)) = line.split_first() else {
        return Ok(None);
    };
    match kind {
        b'T' => parse_extended(rest).map(Some),
        b't' => parse_data(rest, 3).map(|_| None),
        b'r' | b'R' | b'd' | b'D' | b'b' | b'B' if rest.iter().all(u8::is_ascii_hexdigit) => Ok(None),
        _ if kind.is_ascii_alphabetic() && rest.iter().all(u8::is_ascii_alphanumeric) => Ok(None),
        _ => Err("not an slcan frame, reply or command".to_owned()),
    }
}

fn parse_extended(rest: &[u8]) -> Result<Frame, String> {
    let (id, len, data) = parse_data(rest, 8)?;
    if id > Frame::MAX_ID {
        return Err(format!("identifier {id:08X} exceeds 29 bits"));
    }
    Ok(Frame { id, len, data })
}

/// Identifier (`id_digits` hex digits), length digit and data of a data frame line after its
/// kind letter, with an optional 4-digit time stamp after the data.
fn parse_data(rest: &[u8], id_digits: usize) -> Result<(u32, u8, [u8; 8]), String> {
    if rest.len() < id_digits + 1 {
        return Err("too short for an identifier and a length".to_owned());
    }
    let id = hex(&rest[..id_digits]).ok_or("the identifier is not hexadecimal")?;
    let len = match rest[id_digits] {
        digit @ b'0'..=b'8' => digit - b'0',
        other => return Err(format!("length `{}` is not 0…8", other.escape_ascii())),
    };
    let digits = &rest[id_digits + 1..];
    let data_digits = 2 * usize::from(len);
    if digits.len() != data_digits && digits.len() != data_digits + 4 {
        return Err(format!(
            "{} digits after the length {len}: expected {data_digits} (or {} with a time stamp)",
            digits.len(),
            data_digits + 4
        ));
    }
    if !digits.iter().all(u8::is_ascii_hexdigit) {
        return Err("the data is not hexadecimal".to_owned());
    }
    let mut data = [0u8; 8];
    for (byte, pair) in data.iter_mut().zip(digits[..data_digits].chunks(2)) {
        // Two hex digits always fit a byte.
        *byte = hex(pair).ok_or("the data is not hexadecimal")? as u8;
    }
    Ok((id, len, data))
}

fn hex(digits: &[u8]) -> Option<u32> {
    let text = std::str::from_utf8(digits).ok()?;
    if !digits.iter().all(u8::is_ascii_hexdigit) {
        return None;
    }
    u32::from_str_radix(text, 16).ok()
}

/// Two pseudo-terminals joined like a null-modem cable: what is written to one's path is read
/// from the other's, both ways, by a thread that copies between the two masters until the
/// `NullModem` is dropped. Both ends start in raw mode (no echo), so nothing is mangled before
/// a peer opens its end.
///
/// ```no_run
/// # fn main() -> Result<(), valveless_deploy::frame::BusError> {
/// use valveless_deploy::bus::slcan::NullModem;
/// let modem = NullModem::new()?;
/// let [controller, plant] = modem.paths();
/// println!("valveless-controller --bus slcan:{controller}  /  valveless-plant --bus slcan:{plant}");
/// # Ok(()) }
/// ```
#[derive(Debug)]
pub struct NullModem {
    paths: [String; 2],
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl NullModem {
    /// Bytes queued toward one end beyond which more are dropped, as a serial line overruns.
    pub const BUFFER: usize = 65536;

    /// Two fresh ptys and the thread that joins them.
    pub fn new() -> Result<Self, BusError> {
        let name = "slcan null modem";
        let fail = |errno: Errno| io_error(name, errno.into());
        let mut ends = Vec::new();
        let mut paths = Vec::new();
        for _ in 0..2 {
            let pty = nix::pty::openpty(None, None).map_err(fail)?;
            let mut settings = termios::tcgetattr(&pty.slave).map_err(fail)?;
            termios::cfmakeraw(&mut settings);
            termios::tcsetattr(&pty.slave, SetArg::TCSANOW, &settings).map_err(fail)?;
            paths.push(nix::unistd::ttyname(&pty.slave).map_err(fail)?.display().to_string());
            set_nonblocking(&pty.master).map_err(fail)?;
            ends.push((File::from(pty.master), pty.slave));
        }
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("slcan-null-modem".into())
                .spawn(move || bridge(ends, &stop))
                .map_err(|e| io_error(name, e))?
        };
        let [a, b]: [String; 2] = paths.try_into().expect("two ptys were opened");
        Ok(Self {
            paths: [a, b],
            stop,
            thread: Some(thread),
        })
    }

    /// The device paths of the two ends, e.g. `["/dev/pts/3", "/dev/pts/4"]`.
    pub fn paths(&self) -> [&str; 2] {
        [&self.paths[0], &self.paths[1]]
    }
}

impl Drop for NullModem {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

fn set_nonblocking(fd: &OwnedFd) -> nix::Result<()> {
    use std::os::fd::AsRawFd;
    let flags = OFlag::from_bits_truncate(nix::fcntl::fcntl(fd.as_raw_fd(), nix::fcntl::F_GETFL)?);
    nix::fcntl::fcntl(fd.as_raw_fd(), nix::fcntl::F_SETFL(flags | OFlag::O_NONBLOCK)).map(|_| ())
}

/// Copies between the two masters until `stop`; the slaves stay open here so that a peer
/// closing its end never hangs the master up.
fn bridge(mut ends: Vec<(File, OwnedFd)>, stop: &AtomicBool) {
    let mut queued: [Vec<u8>; 2] = [Vec::new(), Vec::new()];
    let mut chunk = [0u8; 4096];
    while !stop.load(Ordering::Relaxed) {
        let ready = {
            let mut fds: Vec<PollFd> = ends
                .iter()
                .zip(&queued)
                .map(|((master, _), toward)| {
                    let events = if toward.is_empty() {
                        PollFlags::POLLIN
                    } else {
                        PollFlags::POLLIN | PollFlags::POLLOUT
                    };
                    PollFd::new(master.as_fd(), events)
                })
                .collect();
            match ppoll(&mut fds, Some(TimeSpec::from(Duration::from_millis(20))), None) {
                Ok(n) if n > 0 => {}
                _ => continue,
            }
            fds.iter()
                .map(|fd| fd.revents().unwrap_or(PollFlags::empty()))
                .collect::<Vec<_>>()
        };
        for side in (0..2).filter(|&side| ready[side].contains(PollFlags::POLLIN)) {
            let Ok(n) = ends[side].0.read(&mut chunk) else { continue };
            let toward = &mut queued[1 - side];
            let room = NullModem::BUFFER.saturating_sub(toward.len());
            toward.extend_from_slice(&chunk[..n.min(room)]);
        }
        for (toward, (master, _)) in queued
            .iter_mut()
            .zip(&mut ends)
            .filter(|(toward, _)| !toward.is_empty())
        {
            if let Ok(n) = master.write(toward) {
                toward.drain(..n);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_extended_frame_is_a_t_line_and_parses_back_with_or_without_a_time_stamp() {
        let frame = Frame {
            id: 0x0CFF_1080,
            len: 3,
            data: [0xA9, 0, 0xD2, 0, 0, 0, 0, 0],
        };
        assert_eq!(format_frame(&frame), b"T0CFF10803A900D2\r");
        assert_eq!(parse_line(b"T0CFF10803A900D2"), Ok(Some(frame)));
        assert_eq!(parse_line(b"T0cff10803a900d2"), Ok(Some(frame)));
        assert_eq!(parse_line(b"T0CFF10803A900D21A2B"), Ok(Some(frame)));
        let empty = Frame {
            id: 0x1FFF_FFFF,
            ..Frame::default()
        };
        assert_eq!(parse_line(b"T1FFFFFFF0"), Ok(Some(empty)));
    }

    #[test]
    fn replies_commands_and_other_kinds_of_frame_are_skipped() {
        for line in [
            &b"z"[..],
            b"Z",
            b"V1013",
            b"N1234",
            b"F00",
            b"O",
            b"C",
            b"S6",
            b"L",
            b"t1232AABB",
            b"r1230",
            b"R0CFF10800",
            b"D0CFF1080F",
            b"b1231AA",
        ] {
            assert_eq!(parse_line(line), Ok(None), "{}", line.escape_ascii());
        }
    }

    #[test]
    fn broken_frame_lines_are_errors_that_say_what_is_wrong() {
        for (line, expected) in [
            (&b"T0CFF1080"[..], "too short"),
            (b"T0CFG10801AA", "identifier"),
            (b"T0CFF10809AA", "length"),
            (b"T0CFF10802AA", "digits after the length 2"),
            (b"T0CFF10801AAB", "digits after the length 1"),
            (b"T0CFF10801XY", "data"),
            (b"T2FFFFFFF0", "29 bits"),
            (b"t12", "too short"),
            (b"\xFFT", "not an slcan"),
            (b"?", "not an slcan"),
        ] {
            let error = parse_line(line).unwrap_err();
            assert!(error.contains(expected), "{}: {error}", line.escape_ascii());
        }
    }
}
