//! The deployed controller's loop (DESIGN §7, `valveless-controller`): any controller of the
//! registry at a fixed rate against a CAN bus, behind the [`crate::safety`] state machine.
//!
//! **One period** (tick n, due at t₀ + n·T on the monotonic clock):
//!
//! 1. Until the tick is due, frames are received with the time that remains, never past the
//!    deadline ([`receive_until`]), and decoded; a valid sensor or set-point frame replaces the
//!    latest value of its message, a rejected one is counted ([`crate::safety`]).
//! 2. At the tick the state machine decides: in run the controller computes the command with
//!    [`Controller::update_with_preview`] from the latest valid frames (measurement time n·T)
//!    and the reference (with the preview it asks for); in init and safe the command is the
//!    safe one (0 mA, the configured valve openings). A controller is reset before the first
//!    update after entering run.
//! 3. PumpCommand, ValveCommand and ControllerStatus go out, in that order, every tick.
//!
//! The reference is the scenario's trajectory sampled at T from the first entry into run
//! (`--reference scenario:…`; its last sample holds past the end, and time goes on while the
//! machine is safe), or the latest valid Setpoint frame (`--reference can`, monitored like a
//! sensor; a policy's preview holds it). Valve commands are clamped to 0…1 and the pump
//! current to the prior's ±i_max before encoding, as the plant would saturate them.
//!
//! **Timing.** A tick that wakes a whole period late or more skips the periods it missed (each
//! counts as a deadline miss, and the reference skips with them); a tick whose frames go out
//! after the next tick is due is a miss too. The compute time of a tick is decoding aside, the
//! state machine, the controller and encoding; the send latency is from the tick's due time to
//! its last frame sent (wake-up jitter included). Both are summarized as percentiles.
//!
//! **Stall.** A tick that starts late by more than the sensor timeout (the process was stopped,
//! or starved) finds a backlog of stale frames: the state machine forgets every input and
//! re-enters init ([`Safety::stalled`]), the decoder's alive counters restart, and the
//! controller is reset before it drives again.
//!
//! **Frames of other messages.** A frame of a message this controller does not consume (its
//! own commands and heartbeat echoed or sent by a second controller, a set-point without
//! `--reference can`) is counted apart, `foreign_frames` if valid and `foreign_rejected` if not,
//! and never counts against a sensor; so are unknown identifiers (`unknown_id`).
//!
//! **Transport loss** ([`BusError::Io`]) sends the machine safe; the bus is opened again after
//! a wait that doubles with every loss or failed open, from `reconnect.initial_backoff_ms` to
//! `max_backoff_ms`, and the decoder's alive counters restart. The wait returns to its first
//! value only once a connection has carried traffic (valid input frames received, every send
//! accepted) for as long as the longest wait: a device that opens but fails a moment later
//! is retried ever more slowly, not every 100 ms. **Stop** (SIGINT/SIGTERM, or `--duration`
//! reached): the safe command goes out, the bus log is flushed, and the summary is returned.

use crate::candump::CandumpLog;
use crate::config::{ReconnectConfig, SafeState};
use crate::event_log::EventLog;
use crate::frame::{Bus, BusError, Frame};
use crate::messages::{
    ControllerState, Decoder, Encoder, FrameFault, Message, MessageKind, NodeIds, SafeReason, Status,
};
use crate::safety::{FaultCounts, Input, Rejection, Safety, SafetyConfig, Transition};
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use valveless_controllers::Controller;
use valveless_env::plant::Command;
use valveless_env::reference::Reference;
use valveless_env::sensors::Measurement;

/// Slowest and fastest control rates `--rate-hz` accepts [Hz].
pub const RATE_RANGE_HZ: (f64, f64) = (1.0, 200.0);

/// Where the reference comes from.
#[derive(Clone, Debug)]
pub enum ReferenceSource {
    /// A trajectory sampled at the control period, from the first entry into run.
    Trajectory(Vec<Reference>),
    /// Setpoint frames from a supervisor.
    Can,
}

/// The settings of a loop.
#[derive(Clone, Debug)]
pub struct LoopSettings {
    /// Control rate [Hz], within [`RATE_RANGE_HZ`].
    pub rate_hz: f64,
    /// Node addresses.
    pub nodes: NodeIds,
    /// Valve openings of the safe state.
    pub safe_state: SafeState,
    /// Safety thresholds.
    pub safety: SafetyConfig,
    /// Reconnection after a transport loss.
    pub reconnect: ReconnectConfig,
    /// Pump current saturation of the driver [mA] (the prior's i_max).
    pub max_current_ma: f64,
    /// Stop after this long [s] (`None`: until SIGINT/SIGTERM; a duration past what the
    /// monotonic clock can hold is taken as none).
    pub duration_s: Option<f64>,
}

/// The latest valid value of each input message.
#[derive(Clone, Copy, Debug, Default)]
struct Latest {
    position_m: f64,
    pressure_a_pa: f64,
    pressure_b_pa: f64,
    shaft_speed_rpm: f64,
    setpoint: Reference,
}

/// The frames of one tick and what the tick decided.
#[derive(Clone, Copy, Debug)]
pub struct TickOutput {
    /// PumpCommand, ValveCommand, ControllerStatus (in sending order).
    pub frames: [Frame; 3],
    /// The command they carry.
    pub command: Command,
    /// The state of this tick.
    pub state: ControllerState,
    /// A change of state at this tick.
    pub transition: Option<Transition>,
    /// Compute time of the tick [ns].
    pub compute_ns: u64,
}

/// The controller side of the bus, without a clock: frames in ([`ControlLoop::receive`]),
/// one tick at a time out ([`ControlLoop::tick`]). [`ControlLoop::run`] drives it in real time.
pub struct ControlLoop {
    settings: LoopSettings,
    controller: Box<dyn Controller>,
    reference: ReferenceSource,
    preview: Vec<Reference>,
    safety: Safety,
    encoder: Encoder,
    decoder: Decoder,
    latest: Latest,
    run_start_tick: Option<u64>,
    deadline_misses: u64,
    last_compute_us: u16,
    frames_received: u64,
    valid_input_frames: u64,
    foreign_frames: u64,
    foreign_rejected: u64,
    unknown_id: u64,
    encode_errors: u64,
    events: EventLog,
}

impl ControlLoop {
    /// A loop in init around `controller`.
    pub fn new(settings: LoopSettings, controller: Box<dyn Controller>, reference: ReferenceSource) -> Self {
        let inputs: Vec<Input> = match reference {
            ReferenceSource::Trajectory(_) => Input::SENSORS.to_vec(),
            ReferenceSource::Can => Input::SENSORS.into_iter().chain([Input::Setpoint]).collect(),
        };
        Self {
            safety: Safety::new(settings.safety, &inputs),
            encoder: Encoder::new(settings.nodes),
            decoder: Decoder::new(settings.nodes).with_max_counter_delta(settings.safety.max_counter_delta),
            preview: Vec::with_capacity(controller.preview_periods()),
            settings,
            controller,
            reference,
            latest: Latest::default(),
            run_start_tick: None,
            deadline_misses: 0,
            last_compute_us: 0,
            frames_received: 0,
            valid_input_frames: 0,
            foreign_frames: 0,
            foreign_rejected: 0,
            unknown_id: 0,
            encode_errors: 0,
            events: EventLog::new(Instant::now()),
        }
    }

    /// The control period [s].
    pub fn period_s(&self) -> f64 {
        1.0 / self.settings.rate_hz
    }

    /// The state machine.
    pub fn safety(&self) -> &Safety {
        &self.safety
    }

    /// Takes in one received frame.
    pub fn receive(&mut self, frame: &Frame) {
        self.frames_received += 1;
        match self.decoder.decode(frame) {
            Ok(message) => {
                let l = &mut self.latest;
                let input = match message {
                    Message::Position { position_m } => {
                        l.position_m = position_m;
                        Input::Position
                    }
                    Message::Pressures {
                        pressure_a_pa,
                        pressure_b_pa,
                    } => {
                        (l.pressure_a_pa, l.pressure_b_pa) = (pressure_a_pa, pressure_b_pa);
                        Input::Pressures
                    }
                    Message::ShaftSpeed { shaft_speed_rpm } => {
                        l.shaft_speed_rpm = shaft_speed_rpm;
                        Input::ShaftSpeed
                    }
                    Message::Setpoint {
                        position_m,
                        velocity_m_per_s,
                    } if self.safety.monitors(Input::Setpoint) => {
                        l.setpoint = Reference {
                            position_m,
                            velocity_m_per_s,
                            acceleration_m_per_s2: 0.0,
                        };
                        Input::Setpoint
                    }
                    // Commands and heartbeats of another controller on the bus (or our own,
                    // echoed), a set-point nobody asked for.
                    _ => {
                        self.foreign_frames += 1;
                        return;
                    }
                };
                self.valid_input_frames += 1;
                self.safety.valid(input);
            }
            Err(fault) => match fault.message().and_then(input_of) {
                Some(input) if self.safety.monitors(input) => self.safety.rejected(input, Rejection::of(&fault)),
                _ if matches!(fault, FrameFault::UnknownId { .. }) => self.unknown_id += 1,
                _ => self.foreign_rejected += 1,
            },
        }
    }

    /// This tick started late by more than the sensor timeout (module docs): what arrived
    /// meanwhile is stale; the machine re-enters init and the decoder's counters restart.
    pub fn stalled(&mut self) -> Option<Transition> {
        self.decoder.reset();
        self.safety.stalled()
    }

    /// Counts missed deadlines (reported on the heartbeat).
    pub fn count_deadline_misses(&mut self, misses: u64) {
        self.deadline_misses += misses;
    }

    /// The transport failed: safe at once; the decoder's counters restart with the next bus.
    pub fn transport_lost(&mut self) -> Option<Transition> {
        self.decoder.reset();
        self.safety.transport_lost()
    }

    /// Runs tick `tick` (module docs) and returns its frames.
    pub fn tick(&mut self, tick: u64) -> TickOutput {
        let started = Instant::now();
        let verdict = self.safety.tick(tick);
        let mut transition = verdict.transition;
        let mut command = self.safe_command();
        if verdict.state == ControllerState::Run {
            if verdict.reset_controller {
                self.controller.reset();
            }
            let start = *self.run_start_tick.get_or_insert(tick);
            let reference = self.reference_at(tick.saturating_sub(start) as usize);
            let measurement = Measurement {
                time_s: tick as f64 * self.period_s(),
                position_m: self.latest.position_m,
                pressure_a_pa: self.latest.pressure_a_pa,
                pressure_b_pa: self.latest.pressure_b_pa,
                shaft_speed_rpm: self.latest.shaft_speed_rpm,
            };
            let u = self
                .controller
                .update_with_preview(&measurement, &reference, &self.preview, self.period_s());
            if [u.pump_current_ma, u.valve_a, u.valve_b].iter().all(|v| v.is_finite()) {
                let i_max = self.settings.max_current_ma;
                command = Command {
                    pump_current_ma: u.pump_current_ma.clamp(-i_max, i_max),
                    valve_a: u.valve_a.clamp(0.0, 1.0),
                    valve_b: u.valve_b.clamp(0.0, 1.0),
                };
            } else {
                transition = self.safety.command_not_finite().or(transition);
            }
        }
        self.finish(command, transition, started)
    }

    /// The frames of a stop: the machine goes safe for good and the safe command goes out.
    pub fn shutdown(&mut self) -> TickOutput {
        let started = Instant::now();
        let transition = self.safety.shutdown();
        self.finish(self.safe_command(), transition, started)
    }

    fn finish(&mut self, mut command: Command, transition: Option<Transition>, started: Instant) -> TickOutput {
        let state = self.safety.state();
        let frames = match self.encode(&command, state) {
            Ok(frames) => frames,
            Err(fault) => {
                self.encode_errors += 1;
                self.events.throttled("encode_error", &[("error", &fault.to_string())]);
                command = self.safe_command();
                self.encode(&command, state).unwrap_or_default()
            }
        };
        let compute_ns = started.elapsed().as_nanos().min(u128::from(u64::MAX)) as u64;
        self.last_compute_us = (compute_ns / 1000).min(u64::from(u16::MAX)) as u16;
        TickOutput {
            frames,
            command,
            state,
            transition,
            compute_ns,
        }
    }

    fn encode(&mut self, command: &Command, state: ControllerState) -> Result<[Frame; 3], FrameFault> {
        let c = self.safety.counts();
        let saturate = |n: u64| n.min(u64::from(u16::MAX)) as u16;
        let status = Status {
            state,
            reason: self.safety.reason(),
            crc_faults: saturate(c.crc),
            counter_faults: saturate(c.counter),
            range_faults: saturate(c.range + c.length),
            timeouts: saturate(c.timeouts),
            deadline_misses: saturate(self.deadline_misses),
            compute_us: self.last_compute_us,
        };
        Ok([
            self.encoder.encode(&Message::PumpCommand {
                pump_current_ma: command.pump_current_ma,
            })?,
            self.encoder.encode(&Message::ValveCommand {
                valve_a: command.valve_a,
                valve_b: command.valve_b,
            })?,
            self.encoder.encode(&Message::Status(status))?,
        ])
    }

    fn safe_command(&self) -> Command {
        Command {
            pump_current_ma: 0.0,
            valve_a: self.settings.safe_state.valve_a,
            valve_b: self.settings.safe_state.valve_b,
        }
    }

    /// The reference `k` periods after the first entry into run, with the preview filled in.
    fn reference_at(&mut self, k: usize) -> Reference {
        let wanted = self.controller.preview_periods();
        self.preview.clear();
        match &self.reference {
            ReferenceSource::Trajectory(samples) => {
                let last = samples.len().saturating_sub(1);
                let start = (k + 1).min(samples.len());
                self.preview
                    .extend_from_slice(&samples[start..(start + wanted).min(samples.len())]);
                samples.get(k.min(last)).copied().unwrap_or_default()
            }
            ReferenceSource::Can => {
                let held = self.latest.setpoint;
                self.preview.extend(std::iter::repeat_n(held, wanted));
                held
            }
        }
    }

    /// Drives the loop in real time on `open`'s bus until `stop` is set or the duration is
    /// reached, logging every frame to `log`; the summary of the run. An error only if the bus
    /// cannot be opened at start.
    pub fn run(
        mut self,
        open: &mut dyn FnMut() -> Result<Box<dyn Bus>, BusError>,
        mut log: Option<CandumpLog>,
        stop: &AtomicBool,
    ) -> Result<ControllerSummary, BusError> {
        let period = Duration::from_secs_f64(self.period_s());
        let mut summary = ControllerSummary {
            controller: self.controller.name(),
            rate_hz: self.settings.rate_hz,
            ..ControllerSummary::default()
        };
        let mut bus = Some(open()?);
        summary.bus = bus.as_ref().map(|b| b.describe()).unwrap_or_default();
        let mut backoff = Backoff::new(&self.settings.reconnect);
        let mut reconnect_at = Instant::now();
        // Since when the current connection has been up, and the valid frames before it: the
        // back-off restarts once it has carried traffic for the longest wait.
        let mut connection: Option<(Instant, u64)> = None;
        // Fixed-size histograms: a controller that runs for months keeps the same memory.
        let mut compute_ns = Histogram::new();
        let mut latency_ns = Histogram::new();
        let start = Instant::now();
        self.events = EventLog::new(start);
        let end = self
            .settings
            .duration_s
            .and_then(|d| Duration::try_from_secs_f64(d).ok())
            .and_then(|d| start.checked_add(d));
        let stall_after = period.mul_f64(f64::from(self.settings.safety.sensor_timeout_periods));
        let mut tick: u64 = 0;
        self.events
            .event("start", &[("controller", &summary.controller), ("bus", &summary.bus)]);
        loop {
            let due = start + period.mul_f64(tick as f64);
            let until = end.map_or(due, |e| e.min(due));
            // 1. Receive until the tick is due, or a stop.
            let stopping = loop {
                if stop.load(Ordering::Relaxed) || end.is_some_and(|e| Instant::now() >= e) {
                    break true;
                }
                let Some(b) = bus.as_mut() else {
                    let now = Instant::now();
                    if now >= reconnect_at {
                        match open() {
                            Ok(b) => {
                                summary.reconnects += 1;
                                self.events.event("reconnected", &[("bus", &b.describe())]);
                                connection = Some((Instant::now(), self.valid_input_frames));
                                bus = Some(b);
                                continue;
                            }
                            Err(e) => {
                                let wait = backoff.next();
                                self.events.event(
                                    "reconnect_failed",
                                    &[("error", &e.to_string()), ("retry_ms", &wait.as_millis().to_string())],
                                );
                                reconnect_at = now + wait;
                            }
                        }
                    }
                    let now = Instant::now();
                    if now >= until {
                        break false;
                    }
                    std::thread::sleep(reconnect_at.min(until).saturating_duration_since(now));
                    continue;
                };
                let received = receive_until(b.as_mut(), until, stop, |frame| {
                    if let Some(log) = log.as_mut() {
                        let _ = log.log(frame);
                    }
                    self.receive(frame);
                });
                match received {
                    Ok(true) => continue,
                    Ok(false) => break false,
                    Err(BusError::Malformed { reason, .. }) => {
                        summary.malformed_input += 1;
                        self.events.throttled("malformed_input", &[("reason", &reason)]);
                    }
                    Err(e) => {
                        bus = None;
                        connection = None;
                        reconnect_at = Instant::now() + self.lose_transport(&e.to_string(), &mut backoff, &mut summary);
                    }
                }
            };
            if stopping {
                let out = self.shutdown();
                if let Some(t) = out.transition {
                    self.log_transition(&t, &mut summary);
                }
                // A bus that fails now has nothing more to carry.
                let _ = self.send(&mut bus, &out.frames, &mut log, &mut summary);
                summary.ticks = tick;
                break;
            }
            // 2. The tick, skipping any periods missed; past the sensor timeout, a stall.
            let late = Instant::now().saturating_duration_since(due);
            let behind = (late.as_secs_f64() / period.as_secs_f64()) as u64;
            if behind > 0 {
                self.count_deadline_misses(behind);
                summary.deadline_misses += behind;
                tick += behind;
            }
            if late > stall_after {
                let late_ms = format!("{:.1}", late.as_secs_f64() * 1e3);
                self.events
                    .event("stall", &[("tick", &tick.to_string()), ("late_ms", &late_ms)]);
                summary.stalls += 1;
                if let Some(t) = self.stalled() {
                    self.log_transition(&t, &mut summary);
                }
            }
            if let Some((since, valid_before)) = connection {
                if since.elapsed() >= backoff.longest() && self.valid_input_frames > valid_before {
                    backoff.restart();
                    connection = None;
                }
            }
            let out = self.tick(tick);
            if let Some(t) = out.transition {
                self.log_transition(&t, &mut summary);
            }
            if out.state == ControllerState::Run {
                summary.run_ticks += 1;
            }
            if let Err(error) = self.send(&mut bus, &out.frames, &mut log, &mut summary) {
                connection = None;
                reconnect_at = Instant::now() + self.lose_transport(&error, &mut backoff, &mut summary);
            }
            let sent = Instant::now();
            let due_now = start + period.mul_f64(tick as f64);
            if sent >= due_now + period {
                self.count_deadline_misses(1);
                summary.deadline_misses += 1;
            }
            compute_ns.record(out.compute_ns);
            latency_ns.record(
                sent.saturating_duration_since(due_now)
                    .as_nanos()
                    .min(u128::from(u64::MAX)) as u64,
            );
            tick += 1;
        }
        if let Some(log) = log.as_mut() {
            if let Err(e) = log.flush() {
                self.events.event("log_error", &[("error", &e.to_string())]);
            }
        }
        summary.elapsed_s = start.elapsed().as_secs_f64();
        summary.state = self.safety.state();
        summary.reason = self.safety.reason();
        summary.faults = *self.safety.counts();
        summary.frames_received = self.frames_received;
        summary.foreign_frames = self.foreign_frames;
        summary.foreign_rejected = self.foreign_rejected;
        summary.unknown_id = self.unknown_id;
        summary.frames_lost = self.decoder.frames_lost();
        summary.encode_errors = self.encode_errors;
        summary.compute_us = compute_ns.percentiles();
        summary.send_latency_us = latency_ns.percentiles();
        let (ticks, misses) = (summary.ticks.to_string(), summary.deadline_misses.to_string());
        self.events.flush_suppressed();
        self.events
            .event("stop", &[("ticks", &ticks), ("deadline_misses", &misses)]);
        Ok(summary)
    }

    /// The bus failed with `error` (it is dropped): safe at once, and the wait before the
    /// next open.
    fn lose_transport(&mut self, error: &str, backoff: &mut Backoff, summary: &mut ControllerSummary) -> Duration {
        let wait = backoff.next();
        self.events.event(
            "transport_lost",
            &[("error", error), ("retry_ms", &wait.as_millis().to_string())],
        );
        if let Some(t) = self.transport_lost() {
            self.log_transition(&t, summary);
        }
        wait
    }

    /// Sends `frames` and logs them; the error if the transport failed (the bus is dropped).
    fn send(
        &mut self,
        bus: &mut Option<Box<dyn Bus>>,
        frames: &[Frame],
        log: &mut Option<CandumpLog>,
        summary: &mut ControllerSummary,
    ) -> Result<(), String> {
        let Some(b) = bus.as_mut() else {
            return Ok(());
        };
        for frame in frames {
            match b.send(frame) {
                Ok(()) => {
                    summary.frames_sent += 1;
                    if let Some(log) = log.as_mut() {
                        let _ = log.log(frame);
                    }
                }
                Err(BusError::Io { source, .. }) => {
                    *bus = None;
                    return Err(source.to_string());
                }
                Err(e) => {
                    summary.send_errors += 1;
                    self.events.throttled("send_error", &[("error", &e.to_string())]);
                }
            }
        }
        Ok(())
    }

    fn log_transition(&self, t: &Transition, summary: &mut ControllerSummary) {
        let record = TransitionRecord {
            tick: t.tick,
            time_s: t.tick as f64 * self.period_s(),
            from: t.from,
            to: t.to,
            reason: t.reason,
            input: t.input.map(Input::name),
        };
        self.events.event(
            "state",
            &[
                ("tick", &t.tick.to_string()),
                ("from", t.from.name()),
                ("to", t.to.name()),
                ("reason", t.reason.name()),
                ("input", t.input.map_or("-", Input::name)),
            ],
        );
        summary.transitions.push(record);
    }
}

/// The wait before reopening a lost bus: doubles with each loss or failed open, from the first
/// to the longest wait, until [`Backoff::restart`].
#[derive(Clone, Copy, Debug)]
struct Backoff {
    first: Duration,
    longest: Duration,
    next: Duration,
}

impl Backoff {
    fn new(config: &ReconnectConfig) -> Self {
        let first = Duration::from_millis(config.initial_backoff_ms);
        Self {
            first,
            longest: Duration::from_millis(config.max_backoff_ms),
            next: first,
        }
    }

    /// The wait now; the one after is twice as long (up to the longest).
    fn next(&mut self) -> Duration {
        let wait = self.next;
        self.next = (wait * 2).min(self.longest);
        wait
    }

    fn longest(&self) -> Duration {
        self.longest
    }

    fn restart(&mut self) {
        self.next = self.first;
    }
}

/// How long before a deadline a blocking receive hands over to a precise sleep: longer than
/// the rounding of a receive timeout to whole milliseconds (`poll(2)`, which the SocketCAN
/// crate's timed read uses); the UDP and slcan transports wait on `ppoll` with nanosecond
/// timeouts, and sleeps run on high-resolution timers.
pub const RECEIVE_GUARD: Duration = Duration::from_millis(2);

/// Receives frames from `bus` into `on_frame` until `due`, never past it: blocking receives
/// while more than [`RECEIVE_GUARD`] remains, then a sleep to `due` and a non-blocking drain
/// of what arrived meanwhile. `Ok(true)` if `stop` was set first (checked between receives).
pub fn receive_until(
    bus: &mut dyn Bus,
    due: Instant,
    stop: &AtomicBool,
    mut on_frame: impl FnMut(&Frame),
) -> Result<bool, BusError> {
    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(true);
        }
        let remaining = due.saturating_duration_since(Instant::now());
        if remaining > RECEIVE_GUARD {
            if let Some(frame) = bus.recv(remaining - RECEIVE_GUARD)? {
                on_frame(&frame);
            }
            continue;
        }
        std::thread::sleep(remaining);
        while let Some(frame) = bus.recv(Duration::ZERO)? {
            on_frame(&frame);
        }
        return Ok(false);
    }
}

/// The monitored input a message is, if it is one.
fn input_of(kind: MessageKind) -> Option<Input> {
    match kind {
        MessageKind::CylinderPosition => Some(Input::Position),
        MessageKind::LinePressures => Some(Input::Pressures),
        MessageKind::ShaftSpeed => Some(Input::ShaftSpeed),
        MessageKind::PositionSetpoint => Some(Input::Setpoint),
        MessageKind::PumpCommand | MessageKind::ValveCommand | MessageKind::ControllerStatus => None,
    }
}

/// p50, p99, p99.9 and the largest of a sample [µs].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest.
    pub max: f64,
}

/// A histogram of durations [ns] in a fixed number of buckets: exact below 1024 ns, then 512
/// buckets per power of two, so a percentile is the lower edge of its bucket, within 0.2% of
/// the nearest-rank value (the largest is kept exactly).
#[derive(Clone, Debug)]
pub struct Histogram {
    counts: Vec<u64>,
    total: u64,
    max: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl Histogram {
    /// Sub-buckets per power of two, as a power of two.
    const SUB_BITS: u32 = 9;
    const EXACT: u64 = 2 << Self::SUB_BITS;

    /// An empty histogram.
    pub fn new() -> Self {
        Self {
            counts: vec![0; Self::bucket(u64::MAX) + 1],
            total: 0,
            max: 0,
        }
    }

    fn bucket(ns: u64) -> usize {
        if ns < Self::EXACT {
            return ns as usize;
        }
        let exponent = 63 - ns.leading_zeros();
        let shift = exponent - Self::SUB_BITS;
        let sub = (ns >> shift) - (1 << Self::SUB_BITS);
        (Self::EXACT + u64::from(shift - 1) * (1 << Self::SUB_BITS) + sub) as usize
    }

    fn lower_edge(bucket: usize) -> u64 {
        let b = bucket as u64;
        if b < Self::EXACT {
            return b;
        }
        let per = 1u64 << Self::SUB_BITS;
        let (shift, sub) = ((b - Self::EXACT) / per + 1, (b - Self::EXACT) % per);
        (per + sub) << shift
    }

    /// Counts one sample.
    pub fn record(&mut self, ns: u64) {
        self.counts[Self::bucket(ns)] += 1;
        self.total += 1;
        self.max = self.max.max(ns);
    }

    /// The percentiles (nearest rank, to the bucket) in µs; zeros for no sample.
    pub fn percentiles(&self) -> Percentiles {
        if self.total == 0 {
            return Percentiles::default();
        }
        let at = |q: f64| {
            let rank = ((q * self.total as f64).ceil() as u64).clamp(1, self.total);
            let mut seen = 0;
            for (bucket, &count) in self.counts.iter().enumerate() {
                seen += count;
                if seen >= rank {
                    return Self::lower_edge(bucket).min(self.max) as f64 / 1e3;
                }
            }
            self.max as f64 / 1e3
        };
        Percentiles {
            p50: at(0.5),
            p99: at(0.99),
            p999: at(0.999),
            max: self.max as f64 / 1e3,
        }
    }
}

/// One change of state, as summarized.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TransitionRecord {
    /// Tick of the change.
    pub tick: u64,
    /// Its time since start [s].
    pub time_s: f64,
    /// State before.
    pub from: ControllerState,
    /// State after.
    pub to: ControllerState,
    /// Why.
    pub reason: SafeReason,
    /// The input at fault.
    pub input: Option<&'static str>,
}

/// The summary of a run of the controller (`--json`).
#[derive(Clone, Debug, Default, Serialize)]
pub struct ControllerSummary {
    /// Controller name.
    pub controller: String,
    /// The bus.
    pub bus: String,
    /// Control rate [Hz].
    pub rate_hz: f64,
    /// Ticks run (periods since start).
    pub ticks: u64,
    /// Ticks in run.
    pub run_ticks: u64,
    /// Wall time [s].
    pub elapsed_s: f64,
    /// Final state (safe after a stop).
    pub state: ControllerState,
    /// Final reason.
    pub reason: SafeReason,
    /// Every change of state.
    pub transitions: Vec<TransitionRecord>,
    /// Rejected frames of the monitored inputs by class, and their timeouts.
    pub faults: FaultCounts,
    /// Frames received.
    pub frames_received: u64,
    /// Frames sent.
    pub frames_sent: u64,
    /// Valid frames of messages this controller does not consume: commands and heartbeats of
    /// another controller (or its own, echoed), set-points without `--reference can`.
    pub foreign_frames: u64,
    /// Rejected frames of those messages (never counted against an input).
    pub foreign_rejected: u64,
    /// Frames of identifiers that are no message of the DBC with the configured node ids.
    pub unknown_id: u64,
    /// Frames lost before accepted ones, from their alive-counter steps (always 0 with the
    /// default `safety.max_counter_delta` = 1, where such frames are rejected instead).
    pub frames_lost: u64,
    /// Input the transport could not read as frames.
    pub malformed_input: u64,
    /// Sends refused without a transport loss.
    pub send_errors: u64,
    /// Commands the encoder refused (the safe command went out instead).
    pub encode_errors: u64,
    /// Deadline misses (module docs).
    pub deadline_misses: u64,
    /// Transport reconnections.
    pub reconnects: u64,
    /// Ticks that started late by more than the sensor timeout (each re-entered init).
    pub stalls: u64,
    /// Per-tick compute time [µs].
    pub compute_us: Percentiles,
    /// From each tick's due time to its last frame sent [µs].
    pub send_latency_us: Percentiles,
}

#[cfg(test)]
mod tests {
    use super::*;
    use valveless_env::config;

    fn settings() -> LoopSettings {
        LoopSettings {
            rate_hz: 50.0,
            nodes: NodeIds::default(),
            safe_state: SafeState {
                valve_a: 0.25,
                valve_b: 0.5,
            },
            safety: SafetyConfig {
                sensor_timeout_periods: 3,
                fault_limit: 3,
                recovery_periods: 4,
                max_counter_delta: 1,
                command_timeout_periods: 3,
            },
            reconnect: ReconnectConfig::default(),
            max_current_ma: 1800.0,
            duration_s: None,
        }
    }

    /// A `pd` loop tracking a reference at 0.3 m.
    fn pd_loop() -> ControlLoop {
        let prior = config::preset("testbed").unwrap();
        let c = valveless_controllers::make("pd", &prior, &serde_json::Value::Null).unwrap();
        let target = Reference {
            position_m: 0.3,
            ..Reference::default()
        };
        ControlLoop::new(settings(), c, ReferenceSource::Trajectory(vec![target; 100]))
    }

    /// The plant's frames of one period at `position_m`.
    fn sensors(encoder: &mut Encoder, position_m: f64) -> Vec<Frame> {
        [
            Message::Position { position_m },
            Message::Pressures {
                pressure_a_pa: 2.0e6,
                pressure_b_pa: 1.0e6,
            },
            Message::ShaftSpeed {
                shaft_speed_rpm: 1000.0,
            },
        ]
        .iter()
        .map(|m| encoder.encode(m).unwrap())
        .collect()
    }

    /// What the plant decodes of a tick's frames: (pump current, valves, status).
    fn decoded(decoder: &mut Decoder, out: &TickOutput) -> (f64, (f64, f64), Status) {
        let mut pump = f64::NAN;
        let mut valves = (f64::NAN, f64::NAN);
        let mut status = Status::default();
        for f in &out.frames {
            match decoder.decode(f).unwrap() {
                Message::PumpCommand { pump_current_ma } => pump = pump_current_ma,
                Message::ValveCommand { valve_a, valve_b } => valves = (valve_a, valve_b),
                Message::Status(s) => status = s,
                other => panic!("{other:?}"),
            }
        }
        (pump, valves, status)
    }

    #[test]
    fn init_sends_the_safe_command_then_run_drives_the_pump() {
        let mut l = pd_loop();
        let (mut plant, mut seen) = (Encoder::new(NodeIds::default()), Decoder::new(NodeIds::default()));
        for tick in 0..3 {
            sensors(&mut plant, 0.1).iter().for_each(|f| l.receive(f));
            let out = l.tick(tick);
            let (pump, valves, status) = decoded(&mut seen, &out);
            assert_eq!((pump, valves), (0.0, (0.25, 0.5)), "tick {tick}: safe command in init");
            assert_eq!(status.state, ControllerState::Init);
        }
        sensors(&mut plant, 0.1).iter().for_each(|f| l.receive(f));
        let out = l.tick(3);
        let (pump, _, status) = decoded(&mut seen, &out);
        assert_eq!(status.state, ControllerState::Run);
        assert!(pump > 630.0, "0.2 m short: extend past the dead zone, {pump} mA");
        assert_eq!(out.transition.unwrap().to, ControllerState::Run);
    }

    #[test]
    fn a_sensor_timeout_sends_the_safe_command_in_the_period_it_expires() {
        let mut l = pd_loop();
        let (mut plant, mut seen) = (Encoder::new(NodeIds::default()), Decoder::new(NodeIds::default()));
        for tick in 0..6 {
            sensors(&mut plant, 0.1).iter().for_each(|f| l.receive(f));
            l.tick(tick);
        }
        assert_eq!(l.safety().state(), ControllerState::Run);
        // The plant falls silent after tick 5: ticks 6, 7 and 8 see nothing.
        assert_eq!(decoded(&mut seen, &l.tick(6)).2.state, ControllerState::Run);
        assert_eq!(decoded(&mut seen, &l.tick(7)).2.state, ControllerState::Run);
        let (pump, valves, status) = decoded(&mut seen, &l.tick(8));
        assert_eq!((pump, valves), (0.0, (0.25, 0.5)));
        assert_eq!(
            (status.state, status.reason),
            (ControllerState::Safe, SafeReason::SensorTimeout)
        );
        assert_eq!(status.timeouts, 3, "each of the three sensor messages timed out once");
    }

    #[test]
    fn corrupted_frames_are_counted_on_the_heartbeat_and_trip_safe_when_they_persist() {
        let mut l = pd_loop();
        let (mut plant, mut seen) = (Encoder::new(NodeIds::default()), Decoder::new(NodeIds::default()));
        for tick in 0..5 {
            sensors(&mut plant, 0.1).iter().for_each(|f| l.receive(f));
            l.tick(tick);
        }
        for tick in 5..8 {
            let mut frames = sensors(&mut plant, 0.1);
            frames[0].data[0] ^= 0x10;
            frames.iter().for_each(|f| l.receive(f));
            let (_, _, status) = decoded(&mut seen, &l.tick(tick));
            assert!(status.crc_faults >= (tick - 4) as u16, "{status:?}");
        }
        assert_eq!(l.safety().state(), ControllerState::Safe);
        assert_eq!(l.safety().reason(), SafeReason::FrameFaults);
    }

    #[test]
    fn faults_in_frames_the_controller_does_not_consume_are_counted_apart_and_trip_nothing() {
        let mut l = pd_loop();
        let (mut plant, mut other) = (Encoder::new(NodeIds::default()), Encoder::new(NodeIds::default()));
        for tick in 0..5 {
            sensors(&mut plant, 0.1).iter().for_each(|f| l.receive(f));
            l.tick(tick);
        }
        assert_eq!(l.safety().state(), ControllerState::Run);
        // A second controller (or an echo) on the bus: its commands and heartbeats with bad
        // CRCs, wrong lengths and repeated counters, three of each between two sensor periods.
        let foreign = [
            Message::PumpCommand { pump_current_ma: 5.0 },
            Message::ValveCommand {
                valve_a: 0.5,
                valve_b: 0.5,
            },
            Message::Status(Status::default()),
        ];
        for tick in 5..15 {
            for m in &foreign {
                let f = other.encode(m).unwrap();
                let mut bad_crc = f;
                bad_crc.data[0] ^= 0xFF;
                l.receive(&bad_crc);
                l.receive(&Frame { len: 6, ..f });
                l.receive(&f);
                l.receive(&f);
            }
            // A set-point nobody asked for (the reference is a trajectory), corrupted.
            let mut setpoint = other
                .encode(&Message::Setpoint {
                    position_m: 0.2,
                    velocity_m_per_s: 0.0,
                })
                .unwrap();
            setpoint.data[3] ^= 1;
            l.receive(&setpoint);
            sensors(&mut plant, 0.1).iter().for_each(|f| l.receive(f));
            assert_eq!(l.tick(tick).state, ControllerState::Run, "tick {tick}");
        }
        assert_eq!(*l.safety().counts(), FaultCounts::default(), "nothing against a sensor");
        assert_eq!((l.foreign_rejected, l.foreign_frames), (10 * (3 * 3 + 1), 10 * 3));
        // A sensor frame of the wrong length counts against its own message only.
        for tick in 15..18 {
            let frames = sensors(&mut plant, 0.1);
            l.receive(&Frame { len: 7, ..frames[1] });
            l.receive(&frames[0]);
            l.receive(&frames[2]);
            l.tick(tick);
        }
        let c = *l.safety().counts();
        assert_eq!((c.length, l.safety().state()), (3, ControllerState::Safe));
        assert_eq!(l.safety().reason(), SafeReason::FrameFaults);
    }

    #[test]
    fn a_stalled_tick_re_enters_init_and_the_reset_controller_drives_after_a_fresh_span() {
        let mut l = pd_loop();
        let mut plant = Encoder::new(NodeIds::default());
        for tick in 0..5 {
            sensors(&mut plant, 0.1).iter().for_each(|f| l.receive(f));
            l.tick(tick);
        }
        assert_eq!(l.safety().state(), ControllerState::Run);
        // The process was stopped for 50 periods: the backlog arrives (the last 30 periods
        // of it lost to a full socket buffer), then the late tick.
        for k in 0..50 {
            let frames = sensors(&mut plant, 0.1);
            if k < 20 {
                frames.iter().for_each(|f| l.receive(f));
            }
        }
        let t = l.stalled().unwrap();
        assert_eq!((t.to, t.reason), (ControllerState::Init, SafeReason::ControllerStall));
        let out = l.tick(55);
        assert_eq!((out.state, out.command.pump_current_ma), (ControllerState::Init, 0.0));
        // Fresh frames (the plant's counters went on) span four periods: run again.
        let states: Vec<ControllerState> = (56..60)
            .map(|tick| {
                sensors(&mut plant, 0.1).iter().for_each(|f| l.receive(f));
                l.tick(tick).state
            })
            .collect();
        use ControllerState::{Init, Run};
        assert_eq!(states, [Init, Init, Init, Run]);
        assert_eq!(l.safety().counts().counter, 0, "the decoder restarted with the stall");
    }

    /// A controller that returns NaN once it is past `after` updates.
    struct Nan {
        updates: usize,
        after: usize,
    }

    impl Controller for Nan {
        fn name(&self) -> String {
            "nan".into()
        }
        fn reset(&mut self) {
            self.updates = 0;
        }
        fn update(&mut self, _: &Measurement, _: &Reference, _: f64) -> Command {
            self.updates += 1;
            Command {
                pump_current_ma: if self.updates > self.after { f64::NAN } else { 100.0 },
                ..Command::default()
            }
        }
        fn config(&self) -> serde_json::Value {
            serde_json::Value::Null
        }
        fn diagnostics(&self, _: &mut Vec<valveless_controllers::Diagnostic>) {}
    }

    #[test]
    fn a_non_finite_command_sends_safe_in_the_same_tick_and_recovery_resets_the_controller() {
        let c = Box::new(Nan { updates: 0, after: 2 });
        let mut l = ControlLoop::new(settings(), c, ReferenceSource::Trajectory(vec![Reference::default()]));
        let (mut plant, mut seen) = (Encoder::new(NodeIds::default()), Decoder::new(NodeIds::default()));
        let mut pumps = Vec::new();
        let mut states = Vec::new();
        for tick in 0..14 {
            sensors(&mut plant, 0.1).iter().for_each(|f| l.receive(f));
            let (pump, _, status) = decoded(&mut seen, &l.tick(tick));
            pumps.push(pump);
            states.push((status.state, status.reason));
        }
        // Run at tick 3; updates 1 and 2 drive, the third is NaN → safe at once (tick 5);
        // four valid periods later (ticks 6…9) the reset controller drives again.
        assert_eq!(
            &pumps[3..],
            [100.0, 100.0, 0.0, 0.0, 0.0, 0.0, 100.0, 100.0, 0.0, 0.0, 0.0]
        );
        assert_eq!(states[5], (ControllerState::Safe, SafeReason::NonFiniteCommand));
        assert_eq!(states[9].0, ControllerState::Run);
    }

    #[test]
    fn a_can_reference_is_a_monitored_input_and_drives_the_controller() {
        let prior = config::preset("testbed").unwrap();
        let c = valveless_controllers::make("pd", &prior, &serde_json::Value::Null).unwrap();
        let mut l = ControlLoop::new(settings(), c, ReferenceSource::Can);
        let (mut plant, mut supervisor) = (Encoder::new(NodeIds::default()), Encoder::new(NodeIds::default()));
        for tick in 0..10 {
            sensors(&mut plant, 0.25).iter().for_each(|f| l.receive(f));
            assert_eq!(l.tick(tick).state, ControllerState::Init, "no set-point yet");
        }
        let mut pumps = Vec::new();
        for (tick, target) in (10..20).zip([0.4, 0.4, 0.4, 0.4, 0.4, 0.1, 0.1, 0.1, 0.1, 0.1]) {
            sensors(&mut plant, 0.25).iter().for_each(|f| l.receive(f));
            let setpoint = Message::Setpoint {
                position_m: target,
                velocity_m_per_s: 0.0,
            };
            l.receive(&supervisor.encode(&setpoint).unwrap());
            pumps.push(l.tick(tick).command.pump_current_ma);
        }
        assert_eq!(&pumps[..3], [0.0; 3], "init until four set-points");
        assert!(pumps[3] > 630.0 && pumps[4] > 630.0, "extend toward 0.4 m: {pumps:?}");
        assert!(
            pumps[6..].iter().all(|&i| i < -630.0),
            "retract toward 0.1 m: {pumps:?}"
        );
        // The supervisor falls silent: three periods later, safe.
        for tick in 20..23 {
            sensors(&mut plant, 0.25).iter().for_each(|f| l.receive(f));
            l.tick(tick);
        }
        assert_eq!(l.safety().reason(), SafeReason::SensorTimeout);
    }

    #[test]
    fn commands_are_clamped_to_what_the_plant_would_saturate_to() {
        let mut l = pd_loop();
        let mut plant = Encoder::new(NodeIds::default());
        for tick in 0..5 {
            // 0.3 m short of the reference with K_p = 6 /m: δ = 1, i = i_max, not more.
            sensors(&mut plant, 0.0).iter().for_each(|f| l.receive(f));
            let out = l.tick(tick);
            assert!(out.command.pump_current_ma <= 1800.0);
        }
    }

    /// A device that opens, then refuses every send from `fails_at` on; with `sensors`, it
    /// delivers a period of valid sensor frames every 20 ms until then.
    struct Flaky {
        fails_at: Instant,
        sensors: Option<(Encoder, Instant)>,
        pending: Vec<Frame>,
        losses: std::sync::Arc<std::sync::Mutex<Vec<Instant>>>,
        lost: bool,
    }

    impl Bus for Flaky {
        fn send(&mut self, _: &Frame) -> Result<(), BusError> {
            if Instant::now() < self.fails_at {
                return Ok(());
            }
            if !std::mem::replace(&mut self.lost, true) {
                self.losses.lock().unwrap().push(Instant::now());
            }
            Err(BusError::Io {
                bus: "flaky".into(),
                source: std::io::Error::new(std::io::ErrorKind::WouldBlock, "not taking data"),
            })
        }
        fn recv(&mut self, timeout: Duration) -> Result<Option<Frame>, BusError> {
            if let Some((encoder, next)) = self.sensors.as_mut() {
                if Instant::now() >= *next && Instant::now() < self.fails_at {
                    *next += Duration::from_millis(20);
                    self.pending.extend(sensors(encoder, 0.1));
                }
            }
            if let Some(frame) = self.pending.pop() {
                return Ok(Some(frame));
            }
            std::thread::sleep(timeout.min(Duration::from_millis(1)));
            Ok(None)
        }
        fn describe(&self) -> String {
            "flaky".into()
        }
    }

    #[test]
    fn the_back_off_doubles_across_opens_and_restarts_only_after_a_connection_carried_traffic() {
        use std::sync::{Arc, Mutex};
        let (opens, losses) = (Arc::new(Mutex::new(Vec::new())), Arc::new(Mutex::new(Vec::new())));
        let stop = Arc::new(AtomicBool::new(false));
        let controller = std::thread::spawn({
            let (opens, losses, stop) = (Arc::clone(&opens), Arc::clone(&losses), Arc::clone(&stop));
            move || {
                // Connections 0…3 and 5 fail 30 ms after opening, with no traffic; connection 4
                // carries valid sensor frames for 0.6 s, longer than the longest wait.
                let mut open = || {
                    let mut opens = opens.lock().unwrap();
                    let now = Instant::now();
                    opens.push(now);
                    let traffic = opens.len() == 5;
                    let up = Duration::from_millis(if traffic { 600 } else { 30 });
                    Ok(Box::new(Flaky {
                        fails_at: now + up,
                        sensors: traffic.then(|| (Encoder::new(NodeIds::default()), now)),
                        pending: Vec::new(),
                        losses: Arc::clone(&losses),
                        lost: false,
                    }) as Box<dyn Bus>)
                };
                let mut l = pd_loop();
                l.settings.reconnect = ReconnectConfig {
                    initial_backoff_ms: 50,
                    max_backoff_ms: 400,
                };
                l.run(&mut open, None, &stop).unwrap()
            }
        });
        while opens.lock().unwrap().len() < 7 {
            std::thread::sleep(Duration::from_millis(5));
        }
        stop.store(true, Ordering::Relaxed);
        let summary = controller.join().unwrap();
        let (opens, losses) = (opens.lock().unwrap().clone(), losses.lock().unwrap().clone());
        let waits_ms: Vec<f64> = losses
            .iter()
            .zip(&opens[1..])
            .map(|(lost, opened)| opened.duration_since(*lost).as_secs_f64() * 1e3)
            .collect();
        println!("waits between a loss and the next open: {waits_ms:.0?} ms");
        for (k, (&wait, expected)) in waits_ms
            .iter()
            .zip([50.0, 100.0, 200.0, 400.0, 50.0, 100.0])
            .enumerate()
        {
            assert!(
                wait >= expected - 1.0 && wait < expected + 40.0,
                "wait {k}: {wait:.1} ms, expected {expected} ms ({waits_ms:.0?})"
            );
        }
        assert!(summary.reconnects >= 6);
    }

    #[test]
    fn a_lost_transport_sends_safe_then_the_loop_reconnects_and_recovers() {
        use crate::bus::memory::{MemoryBus, pair};
        use std::sync::{Arc, mpsc};
        // Real time, 50 Hz: the "plant" is this thread, on a fresh in-memory bus per connection.
        let (ends, waiting) = mpsc::channel::<MemoryBus>();
        let stop = Arc::new(AtomicBool::new(false));
        let controller = std::thread::spawn({
            let stop = Arc::clone(&stop);
            move || {
                let mut open = || match waiting.try_recv() {
                    Ok(end) => Ok(Box::new(end) as Box<dyn Bus>),
                    Err(_) => Err(BusError::Io {
                        bus: "memory:test".into(),
                        source: std::io::Error::new(std::io::ErrorKind::NotConnected, "no bus yet"),
                    }),
                };
                let mut l = pd_loop();
                l.settings.reconnect = ReconnectConfig {
                    initial_backoff_ms: 10,
                    max_backoff_ms: 20,
                };
                l.run(&mut open, None, &stop).unwrap()
            }
        });
        for _connection in 0..2 {
            let (end, mut plant_end) = pair();
            ends.send(end).unwrap();
            // A restarted plant's alive counters start over: the decoder restarts with the bus.
            let mut plant = Encoder::new(NodeIds::default());
            for _ in 0..25 {
                for f in sensors(&mut plant, 0.1) {
                    let _ = plant_end.send(&f);
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            drop(plant_end);
            std::thread::sleep(Duration::from_millis(100));
        }
        stop.store(true, Ordering::Relaxed);
        let summary = controller.join().unwrap();
        let reasons: Vec<(ControllerState, SafeReason)> =
            summary.transitions.iter().map(|t| (t.to, t.reason)).collect();
        use ControllerState::{Run, Safe};
        assert_eq!(
            reasons,
            [
                (Run, SafeReason::None),
                (Safe, SafeReason::TransportLoss),
                (Run, SafeReason::None),
                (Safe, SafeReason::TransportLoss),
                (Safe, SafeReason::Shutdown)
            ]
        );
        assert_eq!(summary.reconnects, 1);
        assert_eq!(summary.faults.counter, 0, "no counter fault across the reconnection");
    }

    #[test]
    fn percentiles_are_nearest_rank_within_the_bucket_width() {
        let mut h = Histogram::new();
        for k in 1..=1000u64 {
            h.record(k * 1000);
        }
        let p = h.percentiles();
        for (got, exact) in [(p.p50, 500.0), (p.p99, 990.0), (p.p999, 999.0)] {
            assert!(got <= exact && got >= exact * (1.0 - 1.0 / 512.0), "{got} for {exact}");
        }
        assert_eq!(p.max, 1000.0, "the largest exactly");
        // Below 1024 ns every value has its own bucket; every bucket edge maps back to itself.
        let mut small = Histogram::new();
        (1..=100).for_each(|ns| small.record(ns));
        assert_eq!(small.percentiles().p50, 0.05);
        for ns in [0, 1023, 1024, 1025, 2047, 2048, 123_456_789, u64::MAX / 3, u64::MAX] {
            let edge = Histogram::lower_edge(Histogram::bucket(ns));
            assert!(edge <= ns && ns - edge <= ns / 512, "{ns}: edge {edge}");
            assert_eq!(Histogram::bucket(edge), Histogram::bucket(ns), "{ns}");
        }
        assert_eq!(Histogram::new().percentiles(), Percentiles::default());
    }
}
