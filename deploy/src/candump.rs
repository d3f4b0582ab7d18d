//! Bus logs in the candump log format (`candump -L`), which can-utils (`canplayer`,
//! `log2asc`, `canlogserver`) and python-can's `can.LogReader` (a `.log` file) read:
//!
//! ```text
//! (1702466400.123456) can0 0CFF1080#A900D20400000000
//! ```
//!
//! one line per frame: the wall-clock time of the log call in seconds since the Unix epoch with
//! six decimals in parentheses, the interface name, then the identifier (8 hex digits for our
//! 29-bit identifiers), `#` and the data bytes in hex (none for a zero-length frame).

use crate::frame::{BusError, Frame};
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

/// A candump log being written; frames are buffered until [`CandumpLog::flush`] (or drop).
#[derive(Debug)]
pub struct CandumpLog {
    writer: BufWriter<File>,
    interface: String,
    path: PathBuf,
}

impl CandumpLog {
    /// Creates (or truncates) `path`; every line names `interface_name` (e.g. `can0`, or the
    /// bus's spec without spaces).
    pub fn create(path: impl AsRef<Path>, interface_name: &str) -> Result<Self, BusError> {
        let path = path.as_ref().to_path_buf();
        let bus = format!("candump log {}", path.display());
        if interface_name.is_empty() || interface_name.contains(|c: char| c.is_whitespace() || c == '#') {
            return Err(BusError::Spec {
                spec: bus,
                reason: format!("interface name `{interface_name}`: must be non-empty, without spaces or `#`"),
            });
        }
        let file = File::create(&path).map_err(|source| BusError::Io { bus, source })?;
        Ok(Self {
            writer: BufWriter::new(file),
            interface: interface_name.to_owned(),
            path,
        })
    }

    /// Logs `frame` at the current wall-clock time.
    pub fn log(&mut self, frame: &Frame) -> Result<(), BusError> {
        let now = SystemTime::now()
            .duration_since(SystemTime::UNIX_EPOCH)
            .unwrap_or_default();
        self.log_at(frame, now)
    }

    /// Logs `frame` at `since_epoch` after the Unix epoch.
    pub fn log_at(&mut self, frame: &Frame, since_epoch: Duration) -> Result<(), BusError> {
        let line = format_line(since_epoch, &self.interface, frame);
        writeln!(self.writer, "{line}").map_err(|e| self.io_error(e))
    }

    /// Writes the buffered lines to the file.
    pub fn flush(&mut self) -> Result<(), BusError> {
        self.writer.flush().map_err(|e| self.io_error(e))
    }

    fn io_error(&self, source: io::Error) -> BusError {
        BusError::Io {
            bus: format!("candump log {}", self.path.display()),
            source,
        }
    }
}

/// One line of a candump log.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LogLine {
    /// Time since the Unix epoch (microsecond resolution).
    pub since_epoch: Duration,
    /// The interface name.
    pub interface: String,
    /// The frame.
    pub frame: Frame,
}

/// The candump log line of `frame` (without the newline).
pub fn format_line(since_epoch: Duration, interface: &str, frame: &Frame) -> String {
    let mut line = format!(
        "({}.{:06}) {interface} {:08X}#",
        since_epoch.as_secs(),
        since_epoch.subsec_micros(),
        frame.id & Frame::MAX_ID
    );
    for byte in frame.payload() {
        line.push_str(&format!("{byte:02X}"));
    }
    line
}

/// Reads one line of a candump log back. Lines with a direction suffix (` R`, ` T`, as
/// python-can writes them) are accepted; standard (11-bit), remote and CAN FD frames are
/// [`BusError::Malformed`], since [`Frame`] holds extended data frames only.
pub fn parse_line(line: &str) -> Result<LogLine, BusError> {
    let fail = |reason: String| BusError::Malformed {
        bus: "candump log".to_owned(),
        reason: format!("line `{}`: {reason}", line.trim_end()),
    };
    let mut fields = line.split_whitespace();
    let (Some(time), Some(interface), Some(frame)) = (fields.next(), fields.next(), fields.next()) else {
        return Err(fail("expected `(SECONDS) INTERFACE ID#DATA`".to_owned()));
    };
    match fields.next() {
        None | Some("R" | "T") if fields.next().is_none() => {}
        _ => return Err(fail("text after `ID#DATA`".to_owned())),
    }
    let since_epoch = time
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .and_then(parse_time)
        .ok_or_else(|| fail(format!("time stamp `{time}`: expected (SECONDS.MICROSECONDS)")))?;
    let (id, data) = frame
        .split_once('#')
        .ok_or_else(|| fail(format!("`{frame}`: expected ID#DATA")))?;
    if id.len() != 8 {
        return Err(fail(format!(
            "identifier `{id}`: expected 8 hex digits (an extended frame)"
        )));
    }
    let id = u32::from_str_radix(id, 16)
        .ok()
        .filter(|id| *id <= Frame::MAX_ID)
        .ok_or_else(|| fail(format!("identifier `{id}`: not a 29-bit hexadecimal number")))?;
    if data.len() % 2 != 0 || data.len() > 16 || !data.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(fail(format!(
            "data `{data}`: expected 0…8 bytes in hex (no remote or FD frames)"
        )));
    }
    let mut bytes = [0u8; 8];
    for (byte, pair) in bytes.iter_mut().zip(data.as_bytes().chunks(2)) {
        // Two checked hex digits.
        *byte = u8::from_str_radix(std::str::from_utf8(pair).unwrap_or("00"), 16).unwrap_or(0);
    }
    Ok(LogLine {
        since_epoch,
        interface: interface.to_owned(),
        frame: Frame {
            id,
            len: (data.len() / 2) as u8,
            data: bytes,
        },
    })
}

/// `SECONDS.FRACTION` (up to 9 decimals) as a duration.
fn parse_time(text: &str) -> Option<Duration> {
    let (seconds, fraction) = text.split_once('.').unwrap_or((text, ""));
    if seconds.is_empty() || fraction.len() > 9 || !fraction.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let nanos = if fraction.is_empty() {
        0
    } else {
        format!("{fraction:0<9}").parse().ok()?
    };
    Some(Duration::new(seconds.parse().ok()?, nanos))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_is_candump_l_with_an_8_digit_identifier_and_reads_back() {
        let frame = Frame {
            id: 0x18FF_1234,
            len: 2,
            data: [1, 2, 0, 0, 0, 0, 0, 0],
        };
        let at = Duration::new(1_702_466_400, 123_456_000);
        let line = format_line(at, "can0", &frame);
        assert_eq!(line, "(1702466400.123456) can0 18FF1234#0102");
        let read = parse_line(&line).unwrap();
        assert_eq!(
            (read.since_epoch, read.interface.as_str(), read.frame),
            (at, "can0", frame)
        );
        let empty = Frame {
            id: 0x123,
            ..Frame::default()
        };
        assert_eq!(format_line(Duration::ZERO, "x", &empty), "(0.000000) x 00000123#");
        assert_eq!(parse_line("(0.000000) x 00000123# R").unwrap().frame, empty);
    }

    #[test]
    fn lines_that_are_not_extended_data_frames_are_malformed() {
        for line in [
            "",
            "(1.0) can0",
            "1.0 can0 18FF1234#01",
            "(1.0) can0 123#01",
            "(1.0) can0 18FF1234#R",
            "(1.0) can0 18FF1234##10102",
            "(1.0) can0 18FF1234#012",
            "(1.0) can0 3FFFFFFF#01",
            "(1.0) can0 18FF1234#010203040506070809",
            "(1.0) can0 18FF1234#01 extra",
            "(x.0) can0 18FF1234#01",
        ] {
            assert!(matches!(parse_line(line), Err(BusError::Malformed { .. })), "{line:?}");
        }
    }
}
