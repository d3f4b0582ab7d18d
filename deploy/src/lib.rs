//! # valveless-deploy
//!
//! The deployed loop of DESIGN §7: `valveless-controller` runs any controller of the leaderboard
//! (the `Controller` trait and registry of `valveless-controllers`, learned policies included)
//! at a fixed rate against a CAN bus, and `valveless-plant` simulates the test-bed on the other
//! end of the bus in real time (hardware-in-the-loop).
//!
//! - [`frame`]: the CAN frame and the [`frame::Bus`] transport trait;
//! - [`messages`]: the frames of `deploy/valveless.dbc` with their alive counters and CRC-8
//!   (AUTOSAR E2E profile 1 style), encoded and checked;
//! - [`bus`]: the transports (slcan, CAN over UDP in the cannelloni format, SocketCAN, memory);
//! - [`candump`]: bus logs in candump format;
//! - [`safety`]: the state machine init → run → safe(reason) → run of the deployed controller;
//! - [`config`]: `deploy.toml`, scenario and prior look-ups, the top controller of a leaderboard;
//! - [`event_log`]: the event lines on stderr, one format, floods throttled;
//! - [`control_loop`]: the fixed-rate controller loop on a monotonic clock (`valveless-controller`);
//! - [`plant_loop`]: the real-time hardware-in-the-loop plant (`valveless-plant`);
//! - [`faults`]: fault injection on the plant's sensor frames.

pub mod bus;
pub mod candump;
pub mod config;
pub mod control_loop;
pub mod event_log;
pub mod faults;
pub mod frame;
pub mod messages;
pub mod plant_loop;
pub mod safety;
