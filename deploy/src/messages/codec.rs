//! [`Encoder`] and [`Decoder`]: [`Message`] ↔ [`Frame`] through the tables of [`super::spec`].

use super::spec::MessageKind;
use super::{ControllerState, FrameFault, Message, MessageSpec, NodeIds, SafeReason, Status, e2e_crc};
use crate::frame::Frame;

/// The most signals a message has (`ControllerStatus`).
const MAX_SIGNALS: usize = 8;

/// Turns messages into frames, advancing each message's alive counter.
#[derive(Clone, Debug)]
pub struct Encoder {
    ids: [u32; 7],
    counters: [u8; 7],
}

impl Encoder {
    /// An encoder for frames sent with `nodes`' source addresses; every counter starts at 0.
    pub fn new(nodes: NodeIds) -> Self {
        Self {
            ids: ids(&nodes),
            counters: [0; 7],
        }
    }

    /// The frame of `message`, with the next alive counter of its message and the CRC. A
    /// non-finite or out-of-range value is refused and the counter is not advanced, so a
    /// receiver sees no gap.
    pub fn encode(&mut self, message: &Message) -> Result<Frame, FrameFault> {
        let kind = message.kind();
        let spec = kind.spec();
        let (values, count) = values(message);
        let mut word = 0u64;
        for (signal, &value) in spec.signals.iter().zip(&values[..count]) {
            word = signal.insert(word, signal.encode(value)?);
        }
        let k = kind as usize;
        word |= u64::from(self.counters[k]) << MessageSpec::COUNTER_BITS.0;
        let mut data = word.to_le_bytes();
        data[0] = e2e_crc(spec.data_id(), &data);
        self.counters[k] = (self.counters[k] + 1) & 0x0F;
        Ok(Frame {
            id: self.ids[k],
            len: MessageSpec::LEN,
            data,
        })
    }
}

/// Checks and decodes received frames, remembering each message's last alive counter.
#[derive(Clone, Debug)]
pub struct Decoder {
    ids: [u32; 7],
    counters: [Option<u8>; 7],
    /// Frames of each message rejected before their counter was read (CRC, length) since
    /// its last accepted counter.
    unread: [u8; 7],
    max_counter_delta: u8,
    frames_lost: u64,
}

impl Decoder {
    /// The largest `max_counter_delta` ([`Decoder::with_max_counter_delta`]): a delta of 15
    /// is one step back, a stale frame, never a loss.
    pub const MAX_COUNTER_DELTA: u8 = 14;

    /// A decoder for frames whose identifiers carry `nodes`' source addresses; it accepts only
    /// the next alive counter (a counter delta of 1).
    pub fn new(nodes: NodeIds) -> Self {
        Self {
            ids: ids(&nodes),
            counters: [None; 7],
            unread: [0; 7],
            max_counter_delta: 1,
            frames_lost: 0,
        }
    }

    /// Also accepts a frame whose alive counter is up to `delta` ahead of the last accepted
    /// one (E2E profile 1's `MaxDeltaCounter`): `delta − 1` frames may be lost in between.
    /// `delta` is clamped to 1…[`Decoder::MAX_COUNTER_DELTA`].
    pub fn with_max_counter_delta(mut self, delta: u8) -> Self {
        self.max_counter_delta = delta.clamp(1, Self::MAX_COUNTER_DELTA);
        self
    }

    /// Frames lost before accepted frames (from their counter deltas), since [`Decoder::new`].
    pub fn frames_lost(&self) -> u64 {
        self.frames_lost
    }

    /// Forgets every message's last alive counter: the next frame of each is taken as it is.
    pub fn reset(&mut self) {
        self.counters = [None; 7];
        self.unread = [0; 7];
    }

    /// The message of `frame` if its identifier, length, CRC, alive counter and signal ranges
    /// are right (checked in this order; see the [module docs](super)).
    pub fn decode(&mut self, frame: &Frame) -> Result<Message, FrameFault> {
        let k = self
            .ids
            .iter()
            .position(|&id| id == frame.id)
            .ok_or(FrameFault::UnknownId { id: frame.id })?;
        let kind = MessageKind::ALL[k];
        let spec = kind.spec();
        if frame.len != MessageSpec::LEN {
            self.unread[k] = self.unread[k].saturating_add(1);
            return Err(FrameFault::Length {
                message: spec.name,
                id: frame.id,
                len: frame.len,
            });
        }
        if e2e_crc(spec.data_id(), &frame.data) != frame.data[0] {
            self.unread[k] = self.unread[k].saturating_add(1);
            return Err(FrameFault::Crc { message: spec.name });
        }
        let counter = frame.data[1] & 0x0F;
        let last = self.counters[k].replace(counter);
        let unread = std::mem::take(&mut self.unread[k]);
        if let Some(last) = last {
            let expected = (last + 1) & 0x0F;
            if counter == last {
                return Err(FrameFault::RepeatedCounter {
                    message: spec.name,
                    counter,
                });
            }
            let delta = counter.wrapping_sub(last) & 0x0F;
            // Each frame rejected unread may have taken one step (module docs); a step back
            // (15) stays a fault.
            let allowed = self
                .max_counter_delta
                .saturating_add(unread)
                .min(Self::MAX_COUNTER_DELTA);
            if delta > allowed {
                return Err(FrameFault::SkippedCounter {
                    message: spec.name,
                    expected,
                    got: counter,
                });
            }
            self.frames_lost += u64::from(delta.saturating_sub(1 + unread.min(delta - 1)));
        }
        let word = u64::from_le_bytes(frame.data);
        let mut values = [0.0; MAX_SIGNALS];
        for (signal, value) in spec.signals.iter().zip(&mut values) {
            *value = signal.decode(word)?;
        }
        Ok(message(kind, &values))
    }
}

/// The identifiers of [`MessageKind::ALL`] with `nodes`' addresses.
fn ids(nodes: &NodeIds) -> [u32; 7] {
    MessageKind::ALL.map(|kind| kind.spec().id(nodes))
}

/// The physical values of `message`, in the order of its [`MessageSpec::signals`].
fn values(message: &Message) -> ([f64; MAX_SIGNALS], usize) {
    let mut values = [0.0; MAX_SIGNALS];
    let given: &[f64] = match *message {
        Message::PumpCommand { pump_current_ma } => &[pump_current_ma],
        Message::ValveCommand { valve_a, valve_b } => &[valve_a, valve_b],
        Message::Position { position_m } => &[position_m],
        Message::Pressures {
            pressure_a_pa,
            pressure_b_pa,
        } => &[pressure_a_pa, pressure_b_pa],
        Message::ShaftSpeed { shaft_speed_rpm } => &[shaft_speed_rpm],
        Message::Setpoint {
            position_m,
            velocity_m_per_s,
        } => &[position_m, velocity_m_per_s],
        Message::Status(s) => &[
            f64::from(s.state as u8),
            f64::from(s.reason as u8),
            f64::from(s.crc_faults),
            f64::from(s.counter_faults),
            f64::from(s.range_faults),
            f64::from(s.timeouts),
            f64::from(s.deadline_misses),
            f64::from(s.compute_us),
        ],
    };
    values[..given.len()].copy_from_slice(given);
    (values, given.len())
}

/// The message of `kind` with the physical values `v` (range-checked, so the enum and count
/// conversions are exact).
fn message(kind: MessageKind, v: &[f64; MAX_SIGNALS]) -> Message {
    let count = |x: f64| x as u16;
    match kind {
        MessageKind::PumpCommand => Message::PumpCommand { pump_current_ma: v[0] },
        MessageKind::ValveCommand => Message::ValveCommand {
            valve_a: v[0],
            valve_b: v[1],
        },
        MessageKind::CylinderPosition => Message::Position { position_m: v[0] },
        MessageKind::LinePressures => Message::Pressures {
            pressure_a_pa: v[0],
            pressure_b_pa: v[1],
        },
        MessageKind::ShaftSpeed => Message::ShaftSpeed { shaft_speed_rpm: v[0] },
        MessageKind::PositionSetpoint => Message::Setpoint {
            position_m: v[0],
            velocity_m_per_s: v[1],
        },
        MessageKind::ControllerStatus => Message::Status(Status {
            state: ControllerState::ALL[usize::from(count(v[0]))],
            reason: SafeReason::ALL[usize::from(count(v[1]))],
            crc_faults: count(v[2]),
            counter_faults: count(v[3]),
            range_faults: count(v[4]),
            timeouts: count(v[5]),
            deadline_misses: count(v[6]),
            compute_us: count(v[7]),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::super::MESSAGES;

    #[test]
    fn every_signal_fits_its_bits_and_avoids_the_crc_the_counter_and_the_others() {
        for spec in &MESSAGES {
            let mut used = 0xFFFu64; // CRC (bits 0–7) and alive counter (8–11)
            for signal in spec.signals {
                let bits = (u64::MAX >> (64 - u32::from(signal.length))) << signal.start_bit;
                assert_eq!(used & bits, 0, "{} overlaps", signal.path);
                assert!(
                    u32::from(signal.start_bit) + u32::from(signal.length) <= 64,
                    "{}",
                    signal.path
                );
                used |= bits;
                let (low, high) = signal.raw_limits();
                let (min, max) = if signal.signed {
                    (-(1i64 << (signal.length - 1)), (1i64 << (signal.length - 1)) - 1)
                } else {
                    (0, (1i64 << signal.length) - 1)
                };
                assert!(
                    min <= low && high <= max,
                    "{}: raw {low}…{high} in {min}…{max}",
                    signal.path
                );
                for limit in [signal.minimum, signal.maximum] {
                    let steps = (limit - signal.offset) / signal.factor;
                    assert!(
                        (steps - steps.round()).abs() < 1e-6,
                        "{} = {limit}: off the grid",
                        signal.path
                    );
                }
            }
        }
    }
}
