//! The signal tables: every frame of `deploy/valveless.dbc` as Rust constants.
//!
//! The DBC file is the interface other tools read (cantools, SavvyCAN, CANalyzer); these tables
//! are what the codec runs on. The integration test `tests/codec.rs` parses the DBC's `BO_` and
//! `SG_` lines and checks every identifier, start bit, length, sign, factor, offset, limit and
//! unit against them, so the two cannot drift apart.

use super::{FrameFault, NodeIds};

/// The DBC file, embedded (see [`MESSAGES`] for the same layout as constants).
pub const DBC: &str = include_str!("../../valveless.dbc");

/// The node that sends a message; its id in [`NodeIds`] is the frame's J1939 source address.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Node {
    /// `valveless-controller` (DBC node `Controller`).
    Controller,
    /// `valveless-plant` or the real pump driver and sensors (DBC node `Plant`).
    Plant,
    /// A set-point supervisor (DBC node `Supervisor`).
    Supervisor,
}

impl NodeIds {
    /// The source address of `node`.
    pub fn address(&self, node: Node) -> u8 {
        match node {
            Node::Controller => self.controller,
            Node::Plant => self.plant,
            Node::Supervisor => self.supervisor,
        }
    }
}

/// The messages of the DBC, in the order of [`MESSAGES`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MessageKind {
    /// `PumpCommand`: [`super::Message::PumpCommand`].
    PumpCommand,
    /// `ValveCommand`: [`super::Message::ValveCommand`].
    ValveCommand,
    /// `CylinderPosition`: [`super::Message::Position`].
    CylinderPosition,
    /// `LinePressures`: [`super::Message::Pressures`].
    LinePressures,
    /// `ShaftSpeed`: [`super::Message::ShaftSpeed`].
    ShaftSpeed,
    /// `PositionSetpoint`: [`super::Message::Setpoint`].
    PositionSetpoint,
    /// `ControllerStatus`: [`super::Message::Status`].
    ControllerStatus,
}

impl MessageKind {
    /// Every message, in the order of [`MESSAGES`].
    pub const ALL: [MessageKind; 7] = [
        MessageKind::PumpCommand,
        MessageKind::ValveCommand,
        MessageKind::CylinderPosition,
        MessageKind::LinePressures,
        MessageKind::ShaftSpeed,
        MessageKind::PositionSetpoint,
        MessageKind::ControllerStatus,
    ];

    /// The message's layout.
    pub fn spec(self) -> &'static MessageSpec {
        &MESSAGES[self as usize]
    }

    /// The message's DBC name, e.g. `PumpCommand`.
    pub fn name(self) -> &'static str {
        self.spec().name
    }
}

/// One message (`BO_` line) of the DBC.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MessageSpec {
    /// Which message this is.
    pub kind: MessageKind,
    /// DBC name.
    pub name: &'static str,
    /// J1939 priority, 0 (highest) … 7.
    pub priority: u8,
    /// J1939 parameter group number, in the proprietary B range 0xFF00…0xFFFF (PDU2 format).
    pub pgn: u16,
    /// The sending node.
    pub sender: Node,
    /// The payload signals, the CRC (byte 0) and the alive counter (bits 8–11) left out.
    pub signals: &'static [SignalSpec],
}

impl MessageSpec {
    /// Data length of every frame [bytes].
    pub const LEN: u8 = 8;
    /// Start bit and length of the CRC-8 (byte 0).
    pub const CRC_BITS: (u8, u8) = (0, 8);
    /// Start bit and length of the alive counter (the low nibble of byte 1).
    pub const COUNTER_BITS: (u8, u8) = (8, 4);

    /// The 16-bit E2E data ID the CRC covers: the PGN.
    pub fn data_id(&self) -> u16 {
        self.pgn
    }

    /// The 29-bit identifier: priority (bits 26–28), PGN (bits 8–25, data page 0), source
    /// address of the sender (bits 0–7).
    pub fn id(&self, nodes: &NodeIds) -> u32 {
        (u32::from(self.priority) << 26) | (u32::from(self.pgn) << 8) | u32::from(nodes.address(self.sender))
    }
}

/// One signal (`SG_` line) of the DBC: little-endian (Intel), `physical = raw · factor + offset`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SignalSpec {
    /// DBC name.
    pub name: &'static str,
    /// `Message.signal`, as [`FrameFault`]s name it.
    pub path: &'static str,
    /// Position of the least significant bit in the 64-bit little-endian payload.
    pub start_bit: u8,
    /// Width [bits].
    pub length: u8,
    /// Two's complement raw value.
    pub signed: bool,
    /// Physical value of one raw step (the resolution).
    pub factor: f64,
    /// Physical value of raw 0.
    pub offset: f64,
    /// Smallest valid physical value.
    pub minimum: f64,
    /// Largest valid physical value.
    pub maximum: f64,
    /// Unit of the physical value (`""` when dimensionless).
    pub unit: &'static str,
    /// A count that encodes as its maximum when larger (the heartbeat's counters); every other
    /// signal refuses values outside its limits.
    pub saturating: bool,
}

impl SignalSpec {
    /// The raw values of [`Self::minimum`] and [`Self::maximum`].
    pub fn raw_limits(&self) -> (i64, i64) {
        (self.raw_of(self.minimum), self.raw_of(self.maximum))
    }

    /// The raw value nearest to `value` (no range check).
    fn raw_of(&self, value: f64) -> i64 {
        // Limits are multiples of the factor and values are range-checked first, so the cast
        // never saturates.
        ((value - self.offset) / self.factor).round() as i64
    }

    /// The physical value of `raw`.
    pub fn physical(&self, raw: i64) -> f64 {
        raw as f64 * self.factor + self.offset
    }

    /// The raw value that encodes `value`: rounded to the nearest step; a saturating count
    /// above its maximum becomes the maximum; anything else outside the limits is refused.
    pub fn encode(&self, value: f64) -> Result<i64, FrameFault> {
        if !value.is_finite() {
            return Err(FrameFault::NotFinite { signal: self.path });
        }
        let value = if self.saturating {
            value.min(self.maximum)
        } else {
            value
        };
        if value < self.minimum || value > self.maximum {
            return Err(FrameFault::OutOfRange {
                signal: self.path,
                value,
            });
        }
        Ok(self.raw_of(value))
    }

    /// The physical value of the raw bits of this signal in `word`, if within the limits.
    pub fn decode(&self, word: u64) -> Result<f64, FrameFault> {
        let raw = self.extract(word);
        let (low, high) = self.raw_limits();
        if raw < low || raw > high {
            return Err(FrameFault::OutOfRange {
                signal: self.path,
                value: self.physical(raw),
            });
        }
        Ok(self.physical(raw))
    }

    /// `word` with this signal's bits set to `raw` (two's complement for signed signals).
    pub fn insert(&self, word: u64, raw: i64) -> u64 {
        word | ((raw as u64 & self.mask()) << self.start_bit)
    }

    /// The raw value of this signal's bits in `word`, sign-extended for signed signals.
    pub fn extract(&self, word: u64) -> i64 {
        let bits = (word >> self.start_bit) & self.mask();
        let unused = 64 - u32::from(self.length);
        if self.signed {
            ((bits << unused) as i64) >> unused
        } else {
            bits as i64
        }
    }

    fn mask(&self) -> u64 {
        u64::MAX >> (64 - u32::from(self.length))
    }
}

/// A [`SignalSpec`] with its path `Message.signal` spelled once.
macro_rules! signal {
    ($message:ident . $name:ident : $start:literal | $length:literal, $sign:ident,
     ($factor:expr, $offset:expr) [$min:expr, $max:expr] $unit:literal $(, $saturating:ident)?) => {
        SignalSpec {
            name: stringify!($name),
            path: concat!(stringify!($message), ".", stringify!($name)),
            start_bit: $start,
            length: $length,
            signed: signal!(@signed $sign),
            factor: $factor,
            offset: $offset,
            minimum: $min,
            maximum: $max,
            unit: $unit,
            saturating: signal!(@saturating $($saturating)?),
        }
    };
    (@signed signed) => { true };
    (@signed unsigned) => { false };
    (@saturating saturating) => { true };
    (@saturating) => { false };
}

/// Every message, in the order of [`MessageKind::ALL`].
pub static MESSAGES: [MessageSpec; 7] = [
    MessageSpec {
        kind: MessageKind::PumpCommand,
        name: "PumpCommand",
        priority: 3,
        pgn: 0xFF10,
        sender: Node::Controller,
        signals: &[signal!(PumpCommand.pump_current_ma: 16 | 16, signed, (1.0, 0.0) [-3000.0, 3000.0] "mA")],
    },
    MessageSpec {
        kind: MessageKind::ValveCommand,
        name: "ValveCommand",
        priority: 3,
        pgn: 0xFF11,
        sender: Node::Controller,
        signals: &[
            signal!(ValveCommand.valve_a: 16 | 16, unsigned, (1e-4, 0.0) [0.0, 1.0] ""),
            signal!(ValveCommand.valve_b: 32 | 16, unsigned, (1e-4, 0.0) [0.0, 1.0] ""),
        ],
    },
    MessageSpec {
        kind: MessageKind::CylinderPosition,
        name: "CylinderPosition",
        priority: 3,
        pgn: 0xFF20,
        sender: Node::Plant,
        signals: &[signal!(CylinderPosition.position_m: 16 | 24, signed, (1e-6, 0.0) [-0.1, 1.3] "m")],
    },
    MessageSpec {
        kind: MessageKind::LinePressures,
        name: "LinePressures",
        priority: 3,
        pgn: 0xFF21,
        sender: Node::Plant,
        signals: &[
            signal!(LinePressures.pressure_a_pa: 16 | 24, unsigned, (10.0, -2e5) [-2e5, 6e7] "Pa"),
            signal!(LinePressures.pressure_b_pa: 40 | 24, unsigned, (10.0, -2e5) [-2e5, 6e7] "Pa"),
        ],
    },
    MessageSpec {
        kind: MessageKind::ShaftSpeed,
        name: "ShaftSpeed",
        priority: 3,
        pgn: 0xFF22,
        sender: Node::Plant,
        signals: &[signal!(ShaftSpeed.shaft_speed_rpm: 16 | 24, signed, (0.1, 0.0) [-1e4, 1e4] "rpm")],
    },
    MessageSpec {
        kind: MessageKind::PositionSetpoint,
        name: "PositionSetpoint",
        priority: 4,
        pgn: 0xFF30,
        sender: Node::Supervisor,
        signals: &[
            signal!(PositionSetpoint.position_m: 16 | 24, signed, (1e-6, 0.0) [-0.1, 1.3] "m"),
            signal!(PositionSetpoint.velocity_m_per_s: 40 | 24, signed, (1e-6, 0.0) [-2.0, 2.0] "m/s"),
        ],
    },
    MessageSpec {
        kind: MessageKind::ControllerStatus,
        name: "ControllerStatus",
        priority: 6,
        pgn: 0xFF40,
        sender: Node::Controller,
        signals: &[
            signal!(ControllerStatus.state: 12 | 2, unsigned, (1.0, 0.0) [0.0, 2.0] ""),
            signal!(ControllerStatus.safe_reason: 14 | 3, unsigned, (1.0, 0.0) [0.0, 6.0] ""),
            signal!(ControllerStatus.crc_faults: 17 | 7, unsigned, (1.0, 0.0) [0.0, 127.0] "", saturating),
            signal!(ControllerStatus.counter_faults: 24 | 7, unsigned, (1.0, 0.0) [0.0, 127.0] "", saturating),
            signal!(ControllerStatus.range_faults: 31 | 7, unsigned, (1.0, 0.0) [0.0, 127.0] "", saturating),
            signal!(ControllerStatus.timeouts: 38 | 7, unsigned, (1.0, 0.0) [0.0, 127.0] "", saturating),
            signal!(ControllerStatus.deadline_misses: 45 | 7, unsigned, (1.0, 0.0) [0.0, 127.0] "", saturating),
            signal!(ControllerStatus.compute_us: 52 | 12, unsigned, (1.0, 0.0) [0.0, 4095.0] "us", saturating),
        ],
    },
];
