//! The hardware-in-the-loop plant (DESIGN §7, `valveless-plant`): the test-bed simulated by
//! [`valveless_env::env::Env`] on the other end of the bus, in real time.
//!
//! **Start.** The plant stands at the episode's initial state and sends its sensor frames
//! every period until it hears the controller's heartbeat in run. The episode starts half a
//! period after that heartbeat, so that each period's step falls midway between two controller
//! ticks: the command computed from the measurement of period k (and the reference of period
//! k) is the one held over period k, as in the benchmark's loop
//! ([`valveless_bench::runner`]), with half a period of margin against jitter either way.
//!
//! **Each period** k (due at t₀ + k·T on the monotonic clock): the latest received pump and
//! valve commands are applied (zero-order hold: the last one if none arrived), `Env` steps one
//! period, and Position, Pressures and ShaftSpeed frames of the new measurement go out through
//! the fault injector ([`crate::faults`]). Heartbeats are decoded and every change of the
//! controller's state is recorded.
//!
//! **Pump-driver watchdog.** As a real pump driver does, the plant watches the PumpCommand
//! with the rule the controller applies to its sensors ([`Monitor`]): after
//! `safety.command_timeout_periods` periods without a valid one (or `safety.fault_limit`
//! rejected in a row) it applies its own safe state, 0 mA and the `[safe_state]` valve
//! openings, and records `safe(command_timeout)` (or `safe(command_faults)`); it follows the
//! commands again once valid ones span `safety.recovery_periods` periods. A killed or stopped
//! controller thus leaves the pump at zero displacement within the timeout, not at its last
//! command.
//!
//! **End** at `--duration` (default: the episode's), on SIGINT/SIGTERM, or when no heartbeat in
//! run arrived within the wait: the summary holds the tracking metrics computed as the
//! benchmark computes them ([`valveless_bench::metrics::compute`] on a
//! [`valveless_bench::trace::Trace`] of the periods stepped), the benchmark's failure verdict,
//! the heartbeat's changes, the frames seen and rejected, and the faults injected.

use crate::candump::CandumpLog;
use crate::config::SafeState;
use crate::control_loop::receive_until;
use crate::event_log::EventLog;
use crate::faults::{FaultCounts as InjectedFaults, FaultInjector, FaultSpec};
use crate::frame::{Bus, Frame};
use crate::messages::{ControllerState, Decoder, Encoder, Message, MessageKind, NodeIds, SafeReason, Status};
use crate::safety::{Monitor, Rejection, SafetyConfig};
use serde::Serialize;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use valveless_bench::metrics::{Metrics, compute};
use valveless_bench::trace::Trace;
use valveless_env::env::{Env, Observation};
use valveless_env::plant::Command;
use valveless_env::scenario::Episode;

/// How finely the plant times the frames it receives during the episode (the heartbeat's
/// changes in the summary).
const HEARTBEAT_RESOLUTION: Duration = Duration::from_millis(1);

/// The settings of a plant run.
#[derive(Clone, Debug)]
pub struct PlantSettings {
    /// Scenario name (for the summary).
    pub scenario: String,
    /// Episode seed (also seeds the faults).
    pub seed: u64,
    /// Node addresses.
    pub nodes: NodeIds,
    /// Run length after the start [s] (`None`: the episode's duration).
    pub duration_s: Option<f64>,
    /// Longest wait for the controller's heartbeat in run [s].
    pub wait_s: f64,
    /// Faults to inject on the sensor frames (and set-points).
    pub faults: FaultSpec,
    /// The safety thresholds: the alive-counter step accepted on received frames and the
    /// watchdog's timeout, fault limit and recovery (module docs).
    pub safety: SafetyConfig,
    /// The valve openings of the watchdog's safe state.
    pub safe_state: SafeState,
    /// Also play the supervisor: send the scenario's reference as PositionSetpoint frames
    /// with each period's sensor frames (for a controller run with `--reference can`).
    pub setpoints: bool,
}

/// One change of the controller's heartbeat, as the plant heard it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct HeartbeatRecord {
    /// Wall time since the plant started [s].
    pub wall_s: f64,
    /// Episode time [s] (`None` before the start).
    pub plant_time_s: Option<f64>,
    /// The state it reported.
    pub state: ControllerState,
    /// The reason it reported.
    pub reason: SafeReason,
}

/// Whether the pump driver follows the controller's commands.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DriverState {
    /// Applying the latest command.
    #[default]
    Follow,
    /// Applying its own safe state: 0 mA, the configured valve openings.
    Safe,
}

/// Why the pump driver is (or last was) in its safe state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DriverReason {
    /// Never safe.
    #[default]
    None,
    /// No valid PumpCommand for `safety.command_timeout_periods` periods.
    CommandTimeout,
    /// `safety.fault_limit` rejected PumpCommands in a row.
    CommandFaults,
}

impl DriverState {
    /// The name in logs and summaries.
    pub fn name(self) -> &'static str {
        match self {
            DriverState::Follow => "follow",
            DriverState::Safe => "safe",
        }
    }
}

impl DriverReason {
    /// The name in logs and summaries.
    pub fn name(self) -> &'static str {
        match self {
            DriverReason::None => "none",
            DriverReason::CommandTimeout => "command_timeout",
            DriverReason::CommandFaults => "command_faults",
        }
    }
}

/// One change of the pump driver's state.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DriverRecord {
    /// Wall time since the plant started [s].
    pub wall_s: f64,
    /// Episode time [s].
    pub plant_time_s: f64,
    /// The new state.
    pub state: DriverState,
    /// Why (`none` when it follows again).
    pub reason: DriverReason,
}

/// The pump driver's command watchdog (module docs).
#[derive(Clone, Debug)]
struct CommandWatchdog {
    config: SafetyConfig,
    monitor: Monitor,
    state: DriverState,
    reason: DriverReason,
}

impl CommandWatchdog {
    fn new(config: SafetyConfig) -> Self {
        Self {
            config,
            monitor: Monitor::default(),
            state: DriverState::Follow,
            reason: DriverReason::None,
        }
    }

    /// Evaluates plant period `period` with the commands since the last; the new state and
    /// reason if it changed.
    fn tick(&mut self, period: u64) -> Option<(DriverState, DriverReason)> {
        let c = &self.config;
        let t = self.monitor.tick(period, c.command_timeout_periods, c.fault_limit);
        let (state, reason) = match self.state {
            DriverState::Follow if t.faulted => (DriverState::Safe, DriverReason::CommandFaults),
            DriverState::Follow if t.stale => (DriverState::Safe, DriverReason::CommandTimeout),
            DriverState::Safe if self.monitor.recovered(period, c.recovery_periods) => {
                (DriverState::Follow, DriverReason::None)
            }
            _ => return None,
        };
        if state == DriverState::Safe {
            self.monitor.break_run();
        }
        (self.state, self.reason) = (state, reason);
        Some((state, reason))
    }
}

/// Frames the plant received.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct PlantFrames {
    /// All frames received.
    pub received: u64,
    /// Pump commands decoded.
    pub pump_commands: u64,
    /// Valve commands decoded.
    pub valve_commands: u64,
    /// Heartbeats decoded.
    pub heartbeats: u64,
    /// Rejected for their CRC.
    pub crc_rejected: u64,
    /// Rejected for their alive counter.
    pub counter_rejected: u64,
    /// Rejected for a signal out of range or not finite.
    pub range_rejected: u64,
    /// Rejected for their length.
    pub length_rejected: u64,
    /// Unknown identifiers.
    pub unknown_id: u64,
    /// Frames lost before accepted ones, from their alive-counter steps.
    pub lost: u64,
    /// Sensor (and set-point) frames sent.
    pub sent: u64,
    /// Sends or receives the transport refused.
    pub bus_errors: u64,
}

/// The summary of a plant run (`--json`).
#[derive(Clone, Debug, Default, Serialize)]
pub struct PlantSummary {
    /// Scenario name.
    pub scenario: String,
    /// Episode seed.
    pub seed: u64,
    /// Control (and sensor) rate [Hz].
    pub rate_hz: f64,
    /// Whether the episode started (a heartbeat in run arrived in time).
    pub started: bool,
    /// Wall time of the start since the plant started [s].
    pub start_wall_s: Option<f64>,
    /// Periods stepped.
    pub periods: usize,
    /// RMS tracking error over the periods stepped [m] (= `metrics.rms_error_m`).
    pub rms_error_m: f64,
    /// The benchmark's metrics of the periods stepped.
    pub metrics: Metrics,
    /// The benchmark's failure verdict of the run, if it failed.
    pub failure: Option<String>,
    /// Every change of the controller's heartbeat.
    pub heartbeat: Vec<HeartbeatRecord>,
    /// The last heartbeat.
    pub last_status: Option<Status>,
    /// The last command received.
    pub last_command: Command,
    /// The command the pump driver applied in the last period (the watchdog's safe state
    /// when it had taken over).
    pub applied_command: Command,
    /// The pump driver's state at the end.
    pub driver_state: DriverState,
    /// Why it is (or last was) safe.
    pub driver_reason: DriverReason,
    /// Every change of the pump driver's state.
    pub driver: Vec<DriverRecord>,
    /// Periods stepped under the watchdog's safe state.
    pub driver_safe_periods: u64,
    /// Wall time at which the sensor frames stalled [s].
    pub stall_wall_s: Option<f64>,
    /// Heartbeats in init or safe whose tick's pump command was not 0 mA (the controller sends
    /// the command before the heartbeat of each tick, so this stays 0).
    pub nonzero_pump_outside_run: u64,
    /// Periods stepped without a new pump command since the previous period.
    pub held_periods: u64,
    /// Periods the plant itself stepped a whole period late.
    pub late_periods: u64,
    /// Frames received and sent.
    pub frames: PlantFrames,
    /// Faults injected.
    pub injected: InjectedFaults,
    /// The fault specification.
    pub faults: FaultSpec,
}

/// The plant side of the bus.
pub struct PlantLoop {
    settings: PlantSettings,
    env: Env,
    encoder: Encoder,
    decoder: Decoder,
    injector: FaultInjector,
    trace: Trace,
    command: Command,
    new_pump_command: bool,
    watchdog: CommandWatchdog,
    applied: Command,
    summary: PlantSummary,
    observation: Observation,
    events: EventLog,
}

impl PlantLoop {
    /// A plant for `episode`, at rest at its initial state.
    pub fn new(settings: PlantSettings, episode: Episode) -> Self {
        let env = Env::new(episode);
        let trace = Trace {
            period_s: env.period_s(),
            charge_pressure_pa: env.plant().params().valves.charge_pressure_pa,
            rows: Vec::with_capacity(env.periods()),
            compute_ns: Vec::new(),
        };
        let summary = PlantSummary {
            scenario: settings.scenario.clone(),
            seed: settings.seed,
            rate_hz: 1.0 / env.period_s(),
            faults: settings.faults,
            ..PlantSummary::default()
        };
        Self {
            injector: FaultInjector::new(settings.faults, settings.seed),
            encoder: Encoder::new(settings.nodes),
            decoder: Decoder::new(settings.nodes).with_max_counter_delta(settings.safety.max_counter_delta),
            watchdog: CommandWatchdog::new(settings.safety),
            applied: Command::default(),
            observation: *env.observation(),
            events: EventLog::new(Instant::now()),
            settings,
            env,
            trace,
            command: Command::default(),
            new_pump_command: false,
            summary,
        }
    }

    /// Logs and takes in one received frame; `true` if it is a heartbeat in run.
    fn on_frame(&mut self, frame: &Frame, log: &mut Option<CandumpLog>, wall_s: f64, started: bool) -> bool {
        if let Some(log) = log.as_mut() {
            let _ = log.log(frame);
        }
        let f = &mut self.summary.frames;
        f.received += 1;
        match self.decoder.decode(frame) {
            Ok(Message::PumpCommand { pump_current_ma }) => {
                f.pump_commands += 1;
                self.watchdog.monitor.valid();
                self.command.pump_current_ma = pump_current_ma;
                self.new_pump_command = true;
            }
            Ok(Message::ValveCommand { valve_a, valve_b }) => {
                f.valve_commands += 1;
                (self.command.valve_a, self.command.valve_b) = (valve_a, valve_b);
            }
            Ok(Message::Status(status)) => {
                f.heartbeats += 1;
                let changed = self
                    .summary
                    .last_status
                    .is_none_or(|s| (s.state, s.reason) != (status.state, status.reason));
                if changed {
                    self.summary.heartbeat.push(HeartbeatRecord {
                        wall_s,
                        plant_time_s: started.then(|| self.env.observation().period as f64 * self.env.period_s()),
                        state: status.state,
                        reason: status.reason,
                    });
                    self.events.event(
                        "heartbeat",
                        &[("state", status.state.name()), ("reason", status.reason.name())],
                    );
                }
                if status.state != ControllerState::Run && self.command.pump_current_ma != 0.0 {
                    self.summary.nonzero_pump_outside_run += 1;
                }
                self.summary.last_status = Some(status);
                return status.state == ControllerState::Run;
            }
            Ok(_) => {}
            Err(fault) => {
                match Rejection::of(&fault) {
                    Rejection::Crc => f.crc_rejected += 1,
                    Rejection::Counter => f.counter_rejected += 1,
                    Rejection::Range => f.range_rejected += 1,
                    Rejection::Length => f.length_rejected += 1,
                    Rejection::UnknownId => f.unknown_id += 1,
                }
                if fault.message() == Some(MessageKind::PumpCommand) {
                    self.watchdog.monitor.rejected();
                }
            }
        }
        false
    }

    /// The sensor frames of the current observation, and its set-point if the plant plays
    /// the supervisor.
    fn sensor_frames(&mut self) -> Vec<Frame> {
        let (m, r) = (self.observation.measurement, self.observation.reference);
        let setpoint = Message::Setpoint {
            position_m: r.position_m,
            velocity_m_per_s: r.velocity_m_per_s,
        };
        [
            Message::Position {
                position_m: m.position_m,
            },
            Message::Pressures {
                pressure_a_pa: m.pressure_a_pa,
                pressure_b_pa: m.pressure_b_pa,
            },
            Message::ShaftSpeed {
                shaft_speed_rpm: m.shaft_speed_rpm,
            },
        ]
        .iter()
        .chain(self.settings.setpoints.then_some(&setpoint))
        .filter_map(|message| match self.encoder.encode(message) {
            Ok(frame) => Some(frame),
            Err(e) => {
                self.events.throttled("encode_error", &[("error", &e.to_string())]);
                None
            }
        })
        .collect()
    }

    /// Steps one period with the held command, or the watchdog's safe state; `false` once
    /// the run is over.
    fn step(&mut self, wall_s: f64) -> bool {
        if !self.new_pump_command {
            self.summary.held_periods += 1;
        }
        self.new_pump_command = false;
        let before = self.observation;
        let plant_time_s = before.period as f64 * self.env.period_s();
        if let Some((state, reason)) = self.watchdog.tick(before.period as u64) {
            self.summary.driver.push(DriverRecord {
                wall_s,
                plant_time_s,
                state,
                reason,
            });
            self.events.event(
                "driver",
                &[
                    ("state", state.name()),
                    ("reason", reason.name()),
                    ("plant_time_s", &format!("{plant_time_s:.3}")),
                ],
            );
        }
        self.applied = match self.watchdog.state {
            DriverState::Follow => self.command,
            DriverState::Safe => {
                self.summary.driver_safe_periods += 1;
                let safe = self.settings.safe_state;
                Command {
                    pump_current_ma: 0.0,
                    valve_a: safe.valve_a,
                    valve_b: safe.valve_b,
                }
            }
        };
        match self.env.step(&self.applied) {
            Ok(step) => {
                self.trace.record(&step);
                self.observation = step.observation;
                true
            }
            Err(e) => {
                self.summary.failure = Some(format!("period {}: {e}", before.period));
                false
            }
        }
    }

    /// Runs in real time on `bus` until the end (module docs) or `stop`; the summary.
    pub fn run(mut self, bus: &mut dyn Bus, mut log: Option<CandumpLog>, stop: &AtomicBool) -> PlantSummary {
        let period = Duration::from_secs_f64(self.env.period_s());
        let periods = self
            .settings
            .duration_s
            .map_or(self.env.periods(), |d| (d / self.env.period_s()).round() as usize);
        let began = Instant::now();
        self.events = EventLog::new(began);
        let wall = |at: Instant| at.duration_since(began).as_secs_f64();
        // A wait past what the clock can hold is a wait without end.
        let wait_until = Duration::try_from_secs_f64(self.settings.wait_s)
            .ok()
            .and_then(|wait| began.checked_add(wait));
        let mut queue: VecDeque<(Instant, Frame)> = VecDeque::new();
        // Before the start: ticks on the plant's own grid; after: t₀ + k·T.
        let mut t0: Option<Instant> = None;
        let mut k: usize = 0;
        let mut next = began;
        self.events.event(
            "start",
            &[
                ("scenario", &self.settings.scenario),
                ("seed", &self.settings.seed.to_string()),
                ("rate_hz", &self.summary.rate_hz.to_string()),
                ("bus", &bus.describe()),
            ],
        );
        loop {
            if stop.load(Ordering::Relaxed) {
                break;
            }
            let now = Instant::now();
            if t0.is_none() && wait_until.is_some_and(|w| now >= w) {
                self.events
                    .event("no_controller", &[("waited_s", &self.settings.wait_s.to_string())]);
                break;
            }
            // Frames due out.
            while queue.front().is_some_and(|(due, _)| *due <= now) {
                let (_, frame) = queue.pop_front().expect("checked");
                self.send(bus, &frame, &mut log);
            }
            if now >= next {
                match t0 {
                    None => next += period,
                    Some(t0) => {
                        if k >= periods || !self.step(wall(now)) {
                            break;
                        }
                        k += 1;
                        let due = t0 + period.mul_f64(k as f64);
                        next = due;
                        if now >= due + period {
                            self.summary.late_periods += 1;
                        }
                    }
                }
                let time_s = self.observation.period as f64 * self.env.period_s();
                if self.settings.faults.stalled(time_s) && t0.is_some() && self.summary.stall_wall_s.is_none() {
                    self.summary.stall_wall_s = Some(wall(now));
                    self.events.event("stall", &[("plant_time_s", &format!("{time_s:.3}"))]);
                }
                for frame in self.sensor_frames() {
                    // Faults act on the episode's frames, not on the wait before it.
                    let out = if t0.is_some() {
                        self.injector.apply(&frame, time_s)
                    } else {
                        Some((frame, Duration::ZERO))
                    };
                    if let Some((frame, delay)) = out {
                        if delay.is_zero() {
                            self.send(bus, &frame, &mut log);
                        } else {
                            queue.push_back((now + delay, frame));
                        }
                    }
                }
                continue;
            }
            let until = queue.front().map_or(next, |(due, _)| (*due).min(next));
            let received = match t0 {
                // Before the start, a blocking receive: the heartbeat's arrival time sets the
                // phase of the episode (a receive timeout may overrun by a kernel tick, which
                // only delays the next frames of the wait).
                None => bus.recv(until.saturating_duration_since(now)).map(|frame| {
                    let Some(frame) = frame else { return };
                    let at = Instant::now();
                    if self.on_frame(&frame, &mut log, wall(at), false) {
                        let start = at + period / 2;
                        t0 = Some(start);
                        next = start;
                        self.summary.started = true;
                        self.summary.start_wall_s = Some(wall(start));
                        self.events.event("episode_start", &[]);
                    }
                }),
                // In the episode, receive up to the next step, never past it, in slices that
                // time the heartbeat's changes to within HEARTBEAT_RESOLUTION.
                Some(_) => receive_until(bus, until.min(now + HEARTBEAT_RESOLUTION), stop, |frame| {
                    let at = wall(Instant::now());
                    self.on_frame(frame, &mut log, at, true);
                })
                .map(|_| ()),
            };
            if let Err(e) = received {
                self.summary.frames.bus_errors += 1;
                self.events.throttled("bus_error", &[("error", &e.to_string())]);
                std::thread::sleep(Duration::from_millis(1).min(until.saturating_duration_since(Instant::now())));
            }
        }
        if let Some(log) = log.as_mut() {
            let _ = log.flush();
        }
        self.events.flush_suppressed();
        self.finish()
    }

    fn send(&mut self, bus: &mut dyn Bus, frame: &Frame, log: &mut Option<CandumpLog>) {
        match bus.send(frame) {
            Ok(()) => {
                self.summary.frames.sent += 1;
                if let Some(log) = log.as_mut() {
                    let _ = log.log(frame);
                }
            }
            Err(e) => {
                self.summary.frames.bus_errors += 1;
                self.events.throttled("bus_error", &[("error", &e.to_string())]);
            }
        }
    }

    /// The summary of the periods stepped.
    fn finish(mut self) -> PlantSummary {
        let plant = self.env.plant();
        let metrics = compute(
            &self.trace,
            plant.energy(),
            plant.event_counts(),
            &self.env.episode().params,
        );
        if self.summary.failure.is_none() && !self.trace.rows.is_empty() {
            self.summary.failure = valveless_bench::bench::failure_of(&self.trace, &metrics);
        }
        self.summary.periods = self.trace.rows.len();
        self.summary.frames.lost = self.decoder.frames_lost();
        self.summary.rms_error_m = metrics.rms_error_m;
        self.summary.metrics = metrics;
        self.summary.last_command = self.command;
        self.summary.applied_command = self.applied;
        (self.summary.driver_state, self.summary.driver_reason) = (self.watchdog.state, self.watchdog.reason);
        self.summary.injected = *self.injector.counts();
        self.summary
    }
}
