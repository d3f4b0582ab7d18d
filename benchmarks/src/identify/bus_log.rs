//! A [`Recording`] from a candump log of the deployed loop (`valveless-controller --log`),
//! decoded with the project's DBC, `deploy/valveless.dbc`.
//!
//! The controller logs every frame it receives and sends, in order: each tick's sensor frames
//! (CylinderPosition, LinePressures, ShaftSpeed) arrive before its PumpCommand, ValveCommand and
//! ControllerStatus go out. A tick whose heartbeat says `run` is one [`Sample`]: the latest
//! sensor values and that tick's commands. Messages are told apart by their J1939 parameter group
//! number (bits 8–25 of the identifier), so a deployment with other node addresses reads the
//! same; signals are decoded from the DBC's `SG_` lines (little-endian, `raw·factor + offset`)
//! and refused outside the DBC's `[min|max]`.
//!
//! The alive counter of each message must advance by one from frame to frame; a frame that
//! repeats or skips is not used (the deployed controller's safety checks the CRC as well; that
//! check lives with the codec in `valveless-deploy`, which this crate cannot call, so a log of a
//! link that corrupts frames should be taken from the controller side of a healthy link).
//!
//! The longest stretch of consecutive `run` ticks is the recording; a tick without fresh
//! position and pressure frames reuses the last ones and is counted, ticks missed by the
//! controller (a gap in the heartbeat's times) are filled with the held command, and both are
//! refused beyond [`MAX_STALE_FRACTION`] of the stretch. Trailing stale ticks (the plant has
//! stopped) are dropped.

use super::recording::{Recording, Sample, Sensed};
use crate::error::{BenchError, Result};
use std::collections::HashMap;
use valveless_env::plant::Command;

/// The DBC of the deployed loop.
pub const DBC: &str = include_str!("../../../deploy/valveless.dbc");

/// Largest fraction of a run's ticks that may lack fresh sensor frames or be missed.
pub const MAX_STALE_FRACTION: f64 = 0.02;

/// One `SG_` line.
#[derive(Clone, Debug)]
struct Signal {
    name: String,
    start: u32,
    length: u32,
    signed: bool,
    factor: f64,
    offset: f64,
    min: f64,
    max: f64,
}

impl Signal {
    /// The physical value in `data`, or `None` outside the DBC's range.
    fn decode(&self, data: u64) -> Option<f64> {
        let raw = (data >> self.start) & ((1u64 << self.length) - 1);
        let raw = if self.signed && raw >> (self.length - 1) == 1 {
            raw as i64 - (1i64 << self.length)
        } else {
            raw as i64
        };
        let x = raw as f64 * self.factor + self.offset;
        (x >= self.min - 0.5 * self.factor.abs() && x <= self.max + 0.5 * self.factor.abs()).then_some(x)
    }
}

/// One `BO_` message.
#[derive(Clone, Debug)]
struct Message {
    name: String,
    signals: Vec<Signal>,
}

/// The messages of a DBC by parameter group number.
fn parse_dbc(text: &str) -> HashMap<u32, Message> {
    let mut messages: HashMap<u32, Message> = HashMap::new();
    let mut current: Option<u32> = None;
    for line in text.lines() {
        let fields: Vec<&str> = line.split_whitespace().collect();
        match fields.first() {
            Some(&"BO_") if fields.len() >= 3 => {
                let id = fields[1].parse::<u32>().unwrap_or_default() & 0x1FFF_FFFF;
                let pgn = pgn(id);
                messages.insert(
                    pgn,
                    Message {
                        name: fields[2].trim_end_matches(':').to_owned(),
                        signals: Vec::new(),
                    },
                );
                current = Some(pgn);
            }
            Some(&"SG_") if fields.len() >= 6 => {
                let Some(message) = current.and_then(|p| messages.get_mut(&p)) else {
                    continue;
                };
                // SG_ name : start|length@1± (factor,offset) [min|max] "unit" receivers
                let layout = fields[3];
                let (start, rest) = layout.split_once('|').unwrap_or(("0", "0@1+"));
                let (length, order) = rest.split_once('@').unwrap_or(("0", "1+"));
                let numbers = |s: &str, open: char, close: char, sep: char| -> (f64, f64) {
                    let inner = s.trim_start_matches(open).trim_end_matches(close);
                    let (a, b) = inner.split_once(sep).unwrap_or(("0", "0"));
                    (a.parse().unwrap_or(0.0), b.parse().unwrap_or(0.0))
                };
                let (factor, offset) = numbers(fields[4], '(', ')', ',');
                let (min, max) = numbers(fields[5], '[', ']', '|');
                message.signals.push(Signal {
                    name: fields[1].to_owned(),
                    start: start.parse().unwrap_or(0),
                    length: length.parse().unwrap_or(0).clamp(1, 63),
                    signed: order.ends_with('-'),
                    factor,
                    offset,
                    min,
                    max,
                });
            }
            _ => {}
        }
    }
    messages
}

/// The J1939 parameter group number of a 29-bit identifier (PDU2: bits 8–25).
fn pgn(id: u32) -> u32 {
    (id >> 8) & 0x3_FFFF
}

/// One frame of a candump line: time [s], identifier, data (little-endian in a u64).
fn parse_candump_line(line: &str) -> Option<(f64, u32, u64)> {
    let mut fields = line.split_whitespace();
    let time = fields
        .next()?
        .strip_prefix('(')?
        .strip_suffix(')')?
        .parse::<f64>()
        .ok()?;
    let _interface = fields.next()?;
    let (id, data) = fields.next()?.split_once('#')?;
    let id = u32::from_str_radix(id, 16).ok()?;
    if data.len() % 2 != 0 || data.len() > 16 {
        return None;
    }
    let mut bytes = [0u8; 8];
    for (k, byte) in bytes.iter_mut().enumerate().take(data.len() / 2) {
        *byte = u8::from_str_radix(data.get(2 * k..2 * k + 2)?, 16).ok()?;
    }
    Some((time, id, u64::from_le_bytes(bytes)))
}

/// A tick of the controller, as the log shows it.
#[derive(Clone, Copy, Debug)]
struct Tick {
    time_s: f64,
    run: bool,
    sample: Sample,
    fresh: bool,
}

/// Reads a candump log of the deployed loop into a [`Recording`] (module doc); `origin` names
/// it.
pub fn recording_from_candump(text: &str, origin: &str) -> Result<Recording> {
    let fail = |reason: String| BenchError::Identify {
        origin: origin.to_owned(),
        reason,
    };
    let dbc = parse_dbc(DBC);
    let by_name = |name: &str| dbc.iter().find(|(_, m)| m.name == name).map(|(p, _)| *p);
    let [position, pressures, speed, pump, valves, status] = [
        "CylinderPosition",
        "LinePressures",
        "ShaftSpeed",
        "PumpCommand",
        "ValveCommand",
        "ControllerStatus",
    ]
    .map(|n| by_name(n).unwrap_or(u32::MAX));
    let mut counters: HashMap<u32, u64> = HashMap::new();
    let mut sensed = Sensed::default();
    let mut seen = [false; 3];
    let mut fresh = [false; 2];
    let mut command = Command::default();
    let mut ticks: Vec<Tick> = Vec::new();
    let mut frames = 0usize;
    for (number, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let (time_s, id, data) = parse_candump_line(line)
            .ok_or_else(|| fail(format!("line {}: not a candump frame `{}`", number + 1, line.trim())))?;
        frames += 1;
        let pgn = pgn(id);
        let Some(message) = dbc.get(&pgn) else { continue };
        let counter = (data >> 8) & 0xF;
        if let Some(last) = counters.insert(pgn, counter) {
            if (last + 1) % 16 != counter {
                continue;
            }
        }
        let signal = |name: &str| {
            message
                .signals
                .iter()
                .find(|s| s.name == name)
                .and_then(|s| s.decode(data))
        };
        match pgn {
            p if p == position => {
                if let Some(x) = signal("position_m") {
                    sensed.position_m = x;
                    seen[0] = true;
                    fresh[0] = true;
                }
            }
            p if p == pressures => {
                if let (Some(a), Some(b)) = (signal("pressure_a_pa"), signal("pressure_b_pa")) {
                    sensed.pressure_a_pa = a;
                    sensed.pressure_b_pa = b;
                    seen[1] = true;
                    fresh[1] = true;
                }
            }
            p if p == speed => {
                if let Some(n) = signal("shaft_speed_rpm") {
                    sensed.shaft_speed_rpm = n;
                    seen[2] = true;
                }
            }
            p if p == pump => {
                if let Some(i) = signal("pump_current_ma") {
                    command.pump_current_ma = i;
                }
            }
            p if p == valves => {
                if let (Some(a), Some(b)) = (signal("valve_a"), signal("valve_b")) {
                    command.valve_a = a;
                    command.valve_b = b;
                }
            }
            p if p == status => {
                let run = signal("state") == Some(1.0) && seen.iter().all(|s| *s);
                ticks.push(Tick {
                    time_s,
                    run,
                    sample: Sample { sensed, command },
                    fresh: fresh[0] && fresh[1],
                });
                fresh = [false; 2];
            }
            _ => {}
        }
    }
    if frames == 0 {
        return Err(fail(
            "no frames: expected a candump log of valveless-controller --log".to_owned(),
        ));
    }
    let missing: Vec<&str> = [
        ("CylinderPosition", seen[0]),
        ("LinePressures", seen[1]),
        ("ShaftSpeed", seen[2]),
        ("ControllerStatus", !ticks.is_empty()),
    ]
    .iter()
    .filter(|(_, ok)| !ok)
    .map(|(n, _)| *n)
    .collect();
    if !missing.is_empty() {
        return Err(fail(format!(
            "no valid {} frames: identification needs the sensor frames and the controller's heartbeat \
             (log on the controller's side, `valveless-controller --log`)",
            missing.join(", ")
        )));
    }
    // The longest stretch of run ticks, trailing stale ticks dropped.
    let mut best = (0, 0);
    let mut begin = None;
    for (k, t) in ticks
        .iter()
        .enumerate()
        .chain(std::iter::once((ticks.len(), &ticks[0])))
    {
        let running = k < ticks.len() && t.run;
        match (running, begin) {
            (true, None) => begin = Some(k),
            (false, Some(b)) => {
                if k - b > best.1 - best.0 {
                    best = (b, k);
                }
                begin = None;
            }
            _ => {}
        }
    }
    let mut stretch = &ticks[best.0..best.1];
    while stretch.last().is_some_and(|t| !t.fresh) {
        stretch = &stretch[..stretch.len() - 1];
    }
    if stretch.len() < 3 {
        return Err(fail(format!(
            "{} ticks in run: the controller never closed the loop for long (the heartbeat never said run)",
            stretch.len()
        )));
    }
    let mut spacing: Vec<f64> = stretch.windows(2).map(|w| w[1].time_s - w[0].time_s).collect();
    spacing.sort_by(f64::total_cmp);
    let period_s = spacing[spacing.len() / 2];
    if period_s.is_nan() || period_s <= 0.0 {
        return Err(fail("the heartbeat's time stamps do not increase".to_owned()));
    }
    // The controller ticks on a fixed grid; a tick that came a whole period late skipped periods.
    let mut samples = Vec::with_capacity(stretch.len());
    let mut stale = 0usize;
    for (k, t) in stretch.iter().enumerate() {
        if k > 0 {
            let periods = ((t.time_s - stretch[k - 1].time_s) / period_s).round() as usize;
            for _ in 1..periods.max(1) {
                samples.push(*samples.last().unwrap_or(&t.sample));
                stale += 1;
            }
        }
        stale += usize::from(!t.fresh && k > 0);
        samples.push(t.sample);
    }
    if stale as f64 > MAX_STALE_FRACTION * samples.len() as f64 {
        return Err(fail(format!(
            "{stale} of {} ticks in run without fresh sensor frames or missed: a log with gaps (at most {:.0}% \
             can be bridged)",
            samples.len(),
            100.0 * MAX_STALE_FRACTION
        )));
    }
    let recording = Recording {
        origin: origin.to_owned(),
        period_s,
        samples,
    };
    recording.check()?;
    Ok(recording)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_dbc_names_every_message_the_recording_needs() {
        let dbc = parse_dbc(DBC);
        for (name, signal) in [
            ("CylinderPosition", "position_m"),
            ("LinePressures", "pressure_b_pa"),
            ("ShaftSpeed", "shaft_speed_rpm"),
            ("PumpCommand", "pump_current_ma"),
            ("ValveCommand", "valve_b"),
            ("ControllerStatus", "state"),
        ] {
            let m = dbc
                .values()
                .find(|m| m.name == name)
                .unwrap_or_else(|| panic!("{name}"));
            assert!(m.signals.iter().any(|s| s.name == signal), "{name}.{signal}");
        }
        // The README's example frame: PumpCommand 1234 mA (little-endian i16 at bit 16).
        let (_, id, data) = parse_candump_line("(1702466400.123456) can0 0CFF1080#A900D20400000000").unwrap();
        let pump = &dbc[&pgn(id)];
        let current = pump.signals.iter().find(|s| s.name == "pump_current_ma").unwrap();
        assert_eq!(current.decode(data), Some(1234.0));
    }

    #[test]
    fn a_log_without_sensor_frames_names_them() {
        let log = "(1.000000) can0 0CFF1080#A900D20400000000\n";
        let e = recording_from_candump(log, "rig.log").unwrap_err().to_string();
        assert!(
            e.contains("rig.log") && e.contains("CylinderPosition, LinePressures, ShaftSpeed"),
            "{e}"
        );
        let e = recording_from_candump("not a frame\n", "x.log")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 1: not a candump frame"), "{e}");
    }
}
