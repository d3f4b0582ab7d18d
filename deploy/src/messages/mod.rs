//! The frames of `deploy/valveless.dbc`: what the controller, the plant and a supervisor say to
//! each other, encoded and checked with an alive counter and a CRC per frame.
//!
//! **Identifiers** (J1939-style, 29 bits): priority (bits 26–28), a PGN in the proprietary B
//! range 0xFF00–0xFFFF, and the sender's source address ([`NodeIds`]). With the default node
//! ids (controller 0x80, plant 0x81, supervisor 0x82):
//!
//! | message | id | sender | every | [`Message`] |
//! |---|---|---|---|---|
//! | `PumpCommand` | `0CFF1080` | controller | period | [`Message::PumpCommand`] |
//! | `ValveCommand` | `0CFF1180` | controller | period | [`Message::ValveCommand`] |
//! | `CylinderPosition` | `0CFF2081` | plant | sensor period | [`Message::Position`] |
//! | `LinePressures` | `0CFF2181` | plant | sensor period | [`Message::Pressures`] |
//! | `ShaftSpeed` | `0CFF2281` | plant | sensor period | [`Message::ShaftSpeed`] |
//! | `PositionSetpoint` | `10FF3082` | supervisor | its period | [`Message::Setpoint`] |
//! | `ControllerStatus` | `18FF4080` | controller | period | [`Message::Status`] |
//!
//! (`tests/codec.rs` checks this table against [`MESSAGES`].)
//!
//! **Layout** of every frame (8 bytes, little-endian signals): byte 0 is the CRC, bits 8–11 the
//! alive counter, the signals of [`MESSAGES`] from bit 12 or 16 on, unused bits 0. The
//! signals, their scaling and limits are those of the DBC file ([`DBC`]); `cantools dump
//! deploy/valveless.dbc` prints them.
//!
//! **Protection**, in the style of AUTOSAR E2E profile 1: the CRC-8 SAE J1850 of [`crc`] over
//! the message's data ID (its PGN) and bytes 1–7, and a 4-bit alive counter that the
//! [`Encoder`] advances by one per encoded frame of each message (15 wraps to 0). The
//! [`Decoder`] checks, in this order: a known identifier (from the configured node ids), length
//! 8, the CRC, the counter against the last frame of that message whose CRC passed (a repeat
//! is a fault, and so is a jump past the configured `max_counter_delta`, 1 by default: every
//! lost frame makes the next one a fault; the first frame after [`Decoder::new`] or
//! [`Decoder::reset`] is taken as it is, and after a jump the new counter is the reference, so
//! a single lost frame costs one rejected frame, not a stream of them), then every signal's
//! range.
//!
//! **After a CRC or length reject** (AUTOSAR E2E leaves this to the receiver's
//! configuration): the rejected frame's counter cannot be trusted, but a frame of its message
//! did arrive, so the next one may step the counter by one more than `max_counter_delta`
//! (one more per such reject since the last accepted frame) without a counter fault, and those
//! steps are not counted as lost frames. A corrupted frame therefore costs one rejection, not
//! two; a lost frame still costs the next one unless `max_counter_delta` allows the step.
//!
//! **Quantization**: encoding subtracts the offset, divides by the factor and rounds to the
//! nearest integer (half away from zero), so a decoded value is within half a factor of the
//! encoded one: 0.5 mA, 5·10⁻⁵ (valves), 0.5 µm, 5 Pa, 0.05 rpm, 0.5 µm/s. A value outside
//! its signal's limits or not finite is refused ([`FrameFault::OutOfRange`],
//! [`FrameFault::NotFinite`]), never clamped, except the heartbeat's counts, which saturate at
//! their maximum (127 frames, 4095 µs) as the DBC says.
//!
//! ```
//! use valveless_deploy::messages::{Decoder, Encoder, Message, NodeIds};
//!
//! let mut encoder = Encoder::new(NodeIds::default());
//! let frame = encoder.encode(&Message::PumpCommand { pump_current_ma: 1234.4 })?;
//! assert_eq!(frame.id, 0x0CFF_1080);
//! // CRC, alive counter 0, then 1234 mA as a little-endian i16 (0x04D2)
//! assert_eq!(frame.data, [0xA9, 0x00, 0xD2, 0x04, 0, 0, 0, 0]);
//! let mut decoder = Decoder::new(NodeIds::default());
//! assert_eq!(decoder.decode(&frame)?, Message::PumpCommand { pump_current_ma: 1234.0 });
//! # Ok::<(), valveless_deploy::messages::FrameFault>(())
//! ```

mod codec;
pub mod crc;
mod spec;

pub use codec::{Decoder, Encoder};
pub use crc::{crc8_sae_j1850, e2e_crc};
pub use spec::{DBC, MESSAGES, MessageKind, MessageSpec, Node, SignalSpec};

use serde::{Deserialize, Serialize};

/// The J1939 source addresses of the nodes (`[nodes]` of `deploy.toml`); each frame's
/// identifier ends in its sender's address.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NodeIds {
    /// `valveless-controller`; default 0x80 (128).
    pub controller: u8,
    /// `valveless-plant` or the pump driver and sensors; default 0x81 (129).
    pub plant: u8,
    /// The set-point supervisor; default 0x82 (130).
    pub supervisor: u8,
}

impl Default for NodeIds {
    fn default() -> Self {
        Self {
            controller: 0x80,
            plant: 0x81,
            supervisor: 0x82,
        }
    }
}

/// The controller's safety state machine: init → run → safe(reason) → run (DBC signal
/// `ControllerStatus.state`, raw value in brackets).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerState {
    /// Waiting for the first valid sensor frames (0).
    #[default]
    Init,
    /// Closing the loop (1).
    Run,
    /// Sending the safe command: zero pump current, the configured valve openings (2).
    Safe,
}

/// Why the controller is (or last was) in the safe state (DBC signal
/// `ControllerStatus.safe_reason`, raw value in brackets).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SafeReason {
    /// Never safe (0).
    #[default]
    None,
    /// No valid sensor frame for the configured number of periods (1).
    SensorTimeout,
    /// Persistent CRC, counter or range faults (2).
    FrameFaults,
    /// The transport failed; reconnecting (3).
    TransportLoss,
    /// SIGINT/SIGTERM or the end of the run (4).
    Shutdown,
    /// The controller produced a non-finite command (5).
    NonFiniteCommand,
    /// The controller's own loop stalled (a tick late by more than the sensor timeout): it
    /// re-enters init, as at start (6).
    ControllerStall,
}

impl ControllerState {
    /// Every state, in raw-value order.
    pub const ALL: [ControllerState; 3] = [ControllerState::Init, ControllerState::Run, ControllerState::Safe];

    /// The DBC value-table name (`init`, `run`, `safe`).
    pub fn name(self) -> &'static str {
        ["init", "run", "safe"][self as usize]
    }
}

impl SafeReason {
    /// Every reason, in raw-value order.
    pub const ALL: [SafeReason; 7] = [
        SafeReason::None,
        SafeReason::SensorTimeout,
        SafeReason::FrameFaults,
        SafeReason::TransportLoss,
        SafeReason::Shutdown,
        SafeReason::NonFiniteCommand,
        SafeReason::ControllerStall,
    ];

    /// The DBC value-table name (`none`, `sensor_timeout`, …).
    pub fn name(self) -> &'static str {
        [
            "none",
            "sensor_timeout",
            "frame_faults",
            "transport_loss",
            "shutdown",
            "non_finite_command",
            "controller_stall",
        ][self as usize]
    }
}

impl std::fmt::Display for ControllerState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::fmt::Display for SafeReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The controller's heartbeat (`ControllerStatus`). The counts are totals since start; on the
/// bus they saturate at 127 (`compute_us` at 4095), so a decoded 127 means "127 or more".
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Status {
    /// State of the safety state machine.
    pub state: ControllerState,
    /// Why it is (or last was) safe.
    pub reason: SafeReason,
    /// Received frames rejected for their CRC.
    pub crc_faults: u16,
    /// Received frames rejected for a repeated or skipped alive counter.
    pub counter_faults: u16,
    /// Received frames rejected for an out-of-range or non-finite signal.
    pub range_faults: u16,
    /// Sensor timeouts.
    pub timeouts: u16,
    /// Control periods that ended past their deadline.
    pub deadline_misses: u16,
    /// Compute time of the last tick [µs].
    pub compute_us: u16,
}

/// One frame's content, in SI units (and mA, rpm as their names say).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// Pump solenoid current [mA], −3000…3000 (`PumpCommand`).
    PumpCommand {
        /// Signed solenoid current [mA].
        pump_current_ma: f64,
    },
    /// Flow-control valve openings, 0 (closed)…1 (`ValveCommand`).
    ValveCommand {
        /// Opening of valve 4a (line A).
        valve_a: f64,
        /// Opening of valve 4b (line B).
        valve_b: f64,
    },
    /// Rod position [m], −0.1…1.3 (`CylinderPosition`).
    Position {
        /// Rod position [m].
        position_m: f64,
    },
    /// Gauge line pressures [Pa], −0.2…60 MPa (`LinePressures`).
    Pressures {
        /// Line A (cap side) [Pa].
        pressure_a_pa: f64,
        /// Line B (rod side) [Pa].
        pressure_b_pa: f64,
    },
    /// Pump shaft speed [rpm], −10 000…10 000 (`ShaftSpeed`).
    ShaftSpeed {
        /// Shaft speed [rpm].
        shaft_speed_rpm: f64,
    },
    /// A supervisor's position set-point (`PositionSetpoint`).
    Setpoint {
        /// Reference position [m], −0.1…1.3.
        position_m: f64,
        /// Reference velocity [m/s], −2…2.
        velocity_m_per_s: f64,
    },
    /// The controller's heartbeat (`ControllerStatus`).
    Status(Status),
}

impl Message {
    /// Which DBC message this is.
    pub fn kind(&self) -> MessageKind {
        match self {
            Message::PumpCommand { .. } => MessageKind::PumpCommand,
            Message::ValveCommand { .. } => MessageKind::ValveCommand,
            Message::Position { .. } => MessageKind::CylinderPosition,
            Message::Pressures { .. } => MessageKind::LinePressures,
            Message::ShaftSpeed { .. } => MessageKind::ShaftSpeed,
            Message::Setpoint { .. } => MessageKind::PositionSetpoint,
            Message::Status(_) => MessageKind::ControllerStatus,
        }
    }
}

/// Why a frame was not encoded or was rejected.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FrameFault {
    /// No message of the DBC has this identifier (with the configured node ids).
    #[error("frame id {id:08X}: not a message of valveless.dbc for the configured node ids")]
    UnknownId {
        /// The 29-bit identifier.
        id: u32,
    },
    /// A known identifier with a data length other than 8.
    #[error("{message} (frame id {id:08X}): data length {len}, must be 8")]
    Length {
        /// The DBC message name.
        message: &'static str,
        /// The 29-bit identifier.
        id: u32,
        /// The received length.
        len: u8,
    },
    /// The CRC byte does not match the payload.
    #[error("{message}: CRC mismatch")]
    Crc {
        /// The DBC message name.
        message: &'static str,
    },
    /// The alive counter repeats the last accepted frame's.
    #[error("{message}: alive counter {counter} repeated")]
    RepeatedCounter {
        /// The DBC message name.
        message: &'static str,
        /// The repeated counter.
        counter: u8,
    },
    /// The alive counter is further ahead of the last accepted one than the decoder accepts
    /// (by default: not the last plus 1, mod 16).
    #[error("{message}: alive counter {got}, expected {expected}")]
    SkippedCounter {
        /// The DBC message name.
        message: &'static str,
        /// The counter that should have come.
        expected: u8,
        /// The counter that came.
        got: u8,
    },
    /// A signal outside its DBC limits.
    #[error("{signal} = {value}: outside its limits in valveless.dbc")]
    OutOfRange {
        /// `Message.signal`.
        signal: &'static str,
        /// The physical value.
        value: f64,
    },
    /// A NaN or infinite value to encode.
    #[error("{signal}: not a finite value")]
    NotFinite {
        /// `Message.signal`.
        signal: &'static str,
    },
}

impl FrameFault {
    /// The message the rejected frame belongs to (`None` for an unknown identifier).
    pub fn message(&self) -> Option<MessageKind> {
        let name = match self {
            FrameFault::UnknownId { .. } => return None,
            FrameFault::Length { message, .. }
            | FrameFault::Crc { message }
            | FrameFault::RepeatedCounter { message, .. }
            | FrameFault::SkippedCounter { message, .. } => message,
            FrameFault::OutOfRange { signal, .. } | FrameFault::NotFinite { signal } => {
                signal.split('.').next().unwrap_or(signal)
            }
        };
        MessageKind::ALL.into_iter().find(|kind| kind.name() == name)
    }
}
