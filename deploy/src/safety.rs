//! The safety state machine of the deployed controller (DESIGN §7), pure: it sees which input
//! frames arrived valid or were rejected, and is asked once per control period (a *tick*)
//! whether the controller may drive the machine.
//!
//! ```text
//!            every input: valid frames spanning R periods
//!   init ──────────────────────────────────────────▶ run ◀──────────────┐
//!    ▲                                                │                 │ every input: valid
//!    │ stall: a tick late by more than T periods      │                 │ frames spanning R
//!    └────────────────────────────────────────────────┤                 │ periods since the
//!      sensor timeout, F rejections in a row,         │                 │ fault; controller reset
//!      non-finite command, transport loss, shutdown   ▼                 │ (not after shutdown)
//!                                                  safe(reason) ────────┘
//! ```
//!
//! With T = [`SafetyConfig::sensor_timeout_periods`], F = [`SafetyConfig::fault_limit`] and
//! R = [`SafetyConfig::recovery_periods`], for every monitored [`Input`] (the three sensor
//! messages, and the set-point under `--reference can`):
//!
//! - **Timeout.** A frame that arrives between ticks n − 1 and n counts for tick n. An input
//!   with no valid frame at ticks n − T + 1 … n (T periods without one) is timed out at tick n:
//!   `run → safe(sensor_timeout)` at that tick, so the safe command goes out in the period the
//!   timeout expires.
//! - **Rejected frames** (CRC, repeated or skipped alive counter, out-of-range or non-finite
//!   signal, wrong length) are counted by class ([`FaultCounts`]) and break the input's run of
//!   valid frames; F rejections of one input without a valid frame of it in between send
//!   `run → safe(frame_faults)`. A rejected frame counts against the message it belongs to
//!   only; frames of messages this node does not consume (its own identifiers echoed, another
//!   controller's, unknown identifiers) never reach the machine: the loop counts them apart.
//! - **Recovery.** Entering safe zeroes every input's run; the machine returns to run (and
//!   leaves init) only when every input has an unbroken run of valid frames (no rejection, no
//!   gap of T periods) that spans R periods, from the tick of its first frame to this one, and
//!   holds at least R frames. The span is what a backlog cannot fake: frames held up and
//!   delivered at once all count for one tick. The caller resets the controller before the
//!   first update after such a transition ([`Tick::reset_controller`]). `safe(shutdown)` is
//!   final.
//! - **Stall.** The caller reports a tick that started late by more than T periods
//!   ([`Safety::stalled`]): whatever arrived meanwhile is stale, so the machine forgets every
//!   input and re-enters init (`init(controller_stall)`), as at start.
//! - The caller reports a non-finite controller command ([`Safety::command_not_finite`]) and a
//!   lost transport ([`Safety::transport_lost`]) in the tick they happen; both go to safe at
//!   once.
//!
//! In init and safe the caller sends the safe command: zero pump current (zero displacement,
//! below the dead zone) and the configured valve openings ([`crate::config::SafeState`]).
//!
//! [`Monitor`] is the per-message rule (timeout, rejections in a row, recovery span) on its
//! own; the plant's pump-driver watchdog ([`crate::plant_loop`]) watches the PumpCommand with it.

use crate::messages::{ControllerState, Decoder, FrameFault, SafeReason};
use serde::{Deserialize, Serialize};

/// The thresholds of the state machine and of the pump driver's watchdog (`[safety]` of
/// `deploy.toml`); [`SafetyConfig::validate`] holds each to its bounds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafetyConfig {
    /// T: control periods without a valid frame of an input before it times out, 1…50.
    /// Default 3.
    pub sensor_timeout_periods: u32,
    /// F: rejected frames of one input in a row (no valid frame of it in between) that send
    /// the machine to safe, 1…T. Default 3.
    pub fault_limit: u32,
    /// R: the periods that every input's run of valid frames must span to leave init or safe,
    /// 1…1000. Default 10 (0.2 s at 50 Hz).
    pub recovery_periods: u32,
    /// The largest alive-counter step accepted (E2E profile 1's `MaxDeltaCounter`), 1…14.
    /// Default 1: a frame after a lost one is rejected; 2 accepts it when one frame was lost.
    pub max_counter_delta: u8,
    /// The pump driver's watchdog (`valveless-plant`): periods without a valid PumpCommand
    /// before it applies its own safe state, 1…50. Default 3.
    pub command_timeout_periods: u32,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            sensor_timeout_periods: 3,
            fault_limit: 3,
            recovery_periods: 10,
            max_counter_delta: 1,
            command_timeout_periods: 3,
        }
    }
}

impl SafetyConfig {
    /// The longest timeout, of the sensors and of the commands [periods]: 1 s at 50 Hz.
    pub const MAX_TIMEOUT_PERIODS: u32 = 50;
    /// The longest recovery [periods]: 20 s at 50 Hz.
    pub const MAX_RECOVERY_PERIODS: u32 = 1000;

    /// Checks every threshold against its bounds; the message names the field, its value and
    /// why the bound is there.
    pub fn validate(&self) -> Result<(), String> {
        let delta = self.max_counter_delta;
        if !(1..=Decoder::MAX_COUNTER_DELTA).contains(&delta) {
            return Err(format!(
                "safety.max_counter_delta = {delta}: must be 1…{} (0 would reject every frame; 15 would take a stale frame for a loss)",
                Decoder::MAX_COUNTER_DELTA
            ));
        }
        let max_timeout = Self::MAX_TIMEOUT_PERIODS;
        for (field, value) in [
            ("sensor_timeout_periods", self.sensor_timeout_periods),
            ("command_timeout_periods", self.command_timeout_periods),
        ] {
            if !(1..=max_timeout).contains(&value) {
                return Err(format!(
                    "safety.{field} = {value}: must be 1…{max_timeout} periods (1 s at 50 Hz): a longer \
                     timeout lets the pump drive on stale data while the rod crosses much of its stroke"
                ));
            }
        }
        let (limit, timeout) = (self.fault_limit, self.sensor_timeout_periods);
        if !(1..=timeout).contains(&limit) {
            return Err(format!(
                "safety.fault_limit = {limit}: must be 1…sensor_timeout_periods ({timeout}): with one frame \
                 of a message per period, more rejections in a row take longer than the timeout, so the \
                 limit would never act"
            ));
        }
        let (recovery, max_recovery) = (self.recovery_periods, Self::MAX_RECOVERY_PERIODS);
        if !(1..=max_recovery).contains(&recovery) {
            return Err(format!(
                "safety.recovery_periods = {recovery}: must be 1…{max_recovery} periods (0 would leave safe \
                 without a valid frame; more holds the machine safe for over 20 s at 50 Hz after each fault)"
            ));
        }
        Ok(())
    }
}

/// A monitored input message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Input {
    /// Cylinder position.
    Position,
    /// Line pressures.
    Pressures,
    /// Pump shaft speed.
    ShaftSpeed,
    /// Position set-point from a supervisor (`--reference can`).
    Setpoint,
}

impl Input {
    /// The three sensor messages.
    pub const SENSORS: [Input; 3] = [Input::Position, Input::Pressures, Input::ShaftSpeed];

    /// The name used in logs and summaries.
    pub fn name(self) -> &'static str {
        match self {
            Input::Position => "position",
            Input::Pressures => "pressures",
            Input::ShaftSpeed => "shaft_speed",
            Input::Setpoint => "setpoint",
        }
    }
}

/// The class of a rejected frame, as counted on the heartbeat.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rejection {
    /// CRC mismatch.
    Crc,
    /// Repeated or skipped alive counter.
    Counter,
    /// A signal out of its range or not finite.
    Range,
    /// A known identifier with the wrong data length.
    Length,
    /// An identifier this node does not know (never an input's fault).
    UnknownId,
}

impl Rejection {
    /// The class of a decoder fault.
    pub fn of(fault: &FrameFault) -> Self {
        match fault {
            FrameFault::Crc { .. } => Rejection::Crc,
            FrameFault::RepeatedCounter { .. } | FrameFault::SkippedCounter { .. } => Rejection::Counter,
            FrameFault::OutOfRange { .. } | FrameFault::NotFinite { .. } => Rejection::Range,
            FrameFault::Length { .. } => Rejection::Length,
            FrameFault::UnknownId { .. } => Rejection::UnknownId,
        }
    }
}

/// Faults of the monitored inputs counted since start.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct FaultCounts {
    /// Frames rejected for their CRC.
    pub crc: u64,
    /// Frames rejected for a repeated or skipped alive counter.
    pub counter: u64,
    /// Frames rejected for an out-of-range or non-finite signal.
    pub range: u64,
    /// Frames with the wrong length.
    pub length: u64,
    /// Times an input timed out (each input counts once per outage).
    pub timeouts: u64,
}

impl FaultCounts {
    fn count(&mut self, rejection: Rejection) {
        match rejection {
            Rejection::Crc => self.crc += 1,
            Rejection::Counter => self.counter += 1,
            Rejection::Range => self.range += 1,
            Rejection::Length => self.length += 1,
            // An unknown identifier belongs to no input (the loop counts it).
            Rejection::UnknownId => {}
        }
    }
}

/// One change of state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Transition {
    /// The tick at which it happened.
    pub tick: u64,
    /// State before.
    pub from: ControllerState,
    /// State after.
    pub to: ControllerState,
    /// Why (`SafeReason::None` for a transition to run).
    pub reason: SafeReason,
    /// The input at fault, for a timeout or persistent rejections.
    pub input: Option<Input>,
}

/// The verdict of one tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tick {
    /// The state for this period: run lets the controller drive; init and safe send the safe
    /// command.
    pub state: ControllerState,
    /// The machine just entered run: reset the controller before this period's update.
    pub reset_controller: bool,
    /// The change of state at this tick, if any.
    pub transition: Option<Transition>,
}

/// The rule for one message (module docs): its timeout, its rejections in a row and the span
/// of its run of valid frames, evaluated at ticks.
#[derive(Clone, Copy, Debug, Default)]
pub struct Monitor {
    /// A valid frame since the last tick.
    pending: bool,
    /// The current run's first frame arrived since the last tick.
    run_begins: bool,
    /// Tick at which the last valid frame counted.
    last_valid_tick: Option<u64>,
    /// Valid frames in the current run (no rejection, no timeout, no break in between).
    run_frames: u32,
    /// Tick of the current run's first frame.
    run_since: Option<u64>,
    /// Rejections in a row (no valid frame in between).
    rejections: u32,
    /// Timed out and not yet back.
    timed_out: bool,
}

/// What a [`Monitor`] found at a tick.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MonitorTick {
    /// T periods or more without a valid frame (never before the first one).
    pub stale: bool,
    /// The timeout began at this tick (counted once per outage).
    pub timed_out_now: bool,
    /// F rejections or more in a row.
    pub faulted: bool,
}

impl Monitor {
    /// A valid frame arrived.
    pub fn valid(&mut self) {
        self.pending = true;
        if self.run_frames == 0 {
            self.run_begins = true;
        }
        self.run_frames = self.run_frames.saturating_add(1);
        self.rejections = 0;
    }

    /// A frame of this message was rejected.
    pub fn rejected(&mut self) {
        self.break_run();
        self.rejections = self.rejections.saturating_add(1);
    }

    /// Ends the current run: recovery starts over with the next valid frame.
    pub fn break_run(&mut self) {
        self.run_frames = 0;
        self.run_since = None;
        self.run_begins = false;
    }

    /// Forgets the message, as if it had never been seen (what arrived since the last tick
    /// included).
    pub fn forget(&mut self) {
        *self = Self::default();
    }

    /// Evaluates tick `tick` against timeout `timeout_periods` and fault limit `fault_limit`.
    pub fn tick(&mut self, tick: u64, timeout_periods: u32, fault_limit: u32) -> MonitorTick {
        if std::mem::take(&mut self.pending) {
            self.last_valid_tick = Some(tick);
            self.timed_out = false;
        }
        if std::mem::take(&mut self.run_begins) {
            self.run_since = Some(tick);
        }
        let stale = self
            .last_valid_tick
            .is_some_and(|last| tick.saturating_sub(last) >= u64::from(timeout_periods));
        let mut timed_out_now = false;
        if stale {
            self.break_run();
            timed_out_now = !self.timed_out;
            self.timed_out = true;
        }
        MonitorTick {
            stale,
            timed_out_now,
            faulted: self.rejections >= fault_limit,
        }
    }

    /// Whether the run of valid frames, as of tick `tick` (after [`Monitor::tick`]), spans
    /// `periods` periods and holds as many frames, with the message not timed out.
    pub fn recovered(&self, tick: u64, periods: u32) -> bool {
        !self.timed_out
            && self.run_frames >= periods
            && self
                .run_since
                .is_some_and(|since| tick.saturating_sub(since) + 1 >= u64::from(periods))
    }
}

/// The state machine (module docs).
#[derive(Clone, Debug)]
pub struct Safety {
    config: SafetyConfig,
    monitors: Vec<(Input, Monitor)>,
    state: ControllerState,
    reason: SafeReason,
    counts: FaultCounts,
    tick: u64,
}

impl Safety {
    /// A machine in init monitoring `inputs`.
    pub fn new(config: SafetyConfig, inputs: &[Input]) -> Self {
        Self {
            config,
            monitors: inputs.iter().map(|&input| (input, Monitor::default())).collect(),
            state: ControllerState::Init,
            reason: SafeReason::None,
            counts: FaultCounts::default(),
            tick: 0,
        }
    }

    /// The current state.
    pub fn state(&self) -> ControllerState {
        self.state
    }

    /// Why the machine is safe, or in init after a stall (`SafeReason::None` in run and at
    /// start).
    pub fn reason(&self) -> SafeReason {
        self.reason
    }

    /// Faults counted so far.
    pub fn counts(&self) -> &FaultCounts {
        &self.counts
    }

    /// Whether `input` is monitored.
    pub fn monitors(&self, input: Input) -> bool {
        self.monitors.iter().any(|(i, _)| *i == input)
    }

    fn monitor(&mut self, input: Input) -> Option<&mut Monitor> {
        self.monitors.iter_mut().find(|(i, _)| *i == input).map(|(_, m)| m)
    }

    /// A valid frame of `input` arrived (inputs not monitored are ignored).
    pub fn valid(&mut self, input: Input) {
        if let Some(m) = self.monitor(input) {
            m.valid();
        }
    }

    /// A frame of the monitored `input` was rejected (inputs not monitored are ignored, and
    /// not counted).
    pub fn rejected(&mut self, input: Input, rejection: Rejection) {
        if let Some(m) = self.monitor(input) {
            m.rejected();
            self.counts.count(rejection);
        }
    }

    /// Evaluates tick `tick` (ticks increase by one per control period; a skipped period may
    /// skip numbers) with the frames reported since the last tick.
    pub fn tick(&mut self, tick: u64) -> Tick {
        self.tick = tick;
        let (timeout, limit) = (self.config.sensor_timeout_periods, self.config.fault_limit);
        let mut timed_out = None;
        let mut faulted = None;
        for (input, m) in &mut self.monitors {
            let t = m.tick(tick, timeout, limit);
            if t.timed_out_now {
                self.counts.timeouts += 1;
            }
            if t.stale {
                timed_out = timed_out.or(Some(*input));
            }
            if t.faulted {
                faulted = faulted.or(Some(*input));
            }
        }
        if self.state == ControllerState::Run {
            // Frames that arrive but are rejected name the cause better than the timeout
            // they also cause.
            let fault = faulted
                .map(|i| (SafeReason::FrameFaults, i))
                .or(timed_out.map(|i| (SafeReason::SensorTimeout, i)));
            if let Some((reason, input)) = fault {
                let transition = self.enter_safe(reason, Some(input));
                return Tick {
                    state: self.state,
                    reset_controller: false,
                    transition,
                };
            }
        }
        let recovery = self.config.recovery_periods;
        let recovered = self.state != ControllerState::Run
            && self.reason != SafeReason::Shutdown
            && self.monitors.iter().all(|(_, m)| m.recovered(tick, recovery));
        if recovered {
            let transition = self.transition(ControllerState::Run, SafeReason::None, None);
            return Tick {
                state: self.state,
                reset_controller: true,
                transition,
            };
        }
        Tick {
            state: self.state,
            reset_controller: false,
            transition: None,
        }
    }

    /// The caller's tick started late by more than T periods: every input is forgotten (what
    /// arrived meanwhile included) and the machine re-enters init, as at start (not after
    /// shutdown, and not out of safe, whose reason stands).
    pub fn stalled(&mut self) -> Option<Transition> {
        for (_, m) in &mut self.monitors {
            m.forget();
        }
        match (self.state, self.reason) {
            (ControllerState::Safe, _) | (ControllerState::Init, SafeReason::ControllerStall) => None,
            _ => self.transition(ControllerState::Init, SafeReason::ControllerStall, None),
        }
    }

    /// The controller returned a non-finite command in this tick: safe at once.
    pub fn command_not_finite(&mut self) -> Option<Transition> {
        self.enter_safe(SafeReason::NonFiniteCommand, None)
    }

    /// The transport failed: safe at once (recovery after reconnecting, as after any fault).
    pub fn transport_lost(&mut self) -> Option<Transition> {
        self.enter_safe(SafeReason::TransportLoss, None)
    }

    /// SIGINT/SIGTERM: safe for good.
    pub fn shutdown(&mut self) -> Option<Transition> {
        self.enter_safe(SafeReason::Shutdown, None)
    }

    fn enter_safe(&mut self, reason: SafeReason, input: Option<Input>) -> Option<Transition> {
        if self.state == ControllerState::Safe && (self.reason == reason || self.reason == SafeReason::Shutdown) {
            return None;
        }
        for (_, m) in &mut self.monitors {
            m.break_run();
        }
        self.transition(ControllerState::Safe, reason, input)
    }

    fn transition(&mut self, to: ControllerState, reason: SafeReason, input: Option<Input>) -> Option<Transition> {
        let from = self.state;
        self.state = to;
        self.reason = reason;
        Some(Transition {
            tick: self.tick,
            from,
            to,
            reason,
            input,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CONFIG: SafetyConfig = SafetyConfig {
        sensor_timeout_periods: 3,
        fault_limit: 3,
        recovery_periods: 5,
        max_counter_delta: 1,
        command_timeout_periods: 3,
    };

    /// One period in which every sensor message arrives valid, except those in `missing`.
    fn period(s: &mut Safety, tick: u64, missing: &[Input]) -> Tick {
        for input in Input::SENSORS.into_iter().filter(|i| !missing.contains(i)) {
            s.valid(input);
        }
        s.tick(tick)
    }

    /// A machine brought to run at tick 4 (five valid periods).
    fn running() -> Safety {
        let mut s = Safety::new(CONFIG, &Input::SENSORS);
        for tick in 0..5 {
            period(&mut s, tick, &[]);
        }
        assert_eq!(s.state(), ControllerState::Run);
        s
    }

    #[test]
    fn init_waits_for_a_run_of_valid_frames_of_every_input_then_resets_the_controller() {
        let mut s = Safety::new(CONFIG, &Input::SENSORS);
        // Shaft speed never arrives: init, not a timeout (it was never seen).
        for tick in 0..20 {
            let t = period(&mut s, tick, &[Input::ShaftSpeed]);
            assert_eq!(t.state, ControllerState::Init, "tick {tick}");
        }
        assert_eq!(s.counts().timeouts, 0);
        let mut s = Safety::new(CONFIG, &Input::SENSORS);
        for tick in 0..4 {
            assert_eq!(period(&mut s, tick, &[]).state, ControllerState::Init);
        }
        let t = period(&mut s, 4, &[]);
        assert_eq!(t.state, ControllerState::Run, "the fifth valid period");
        assert!(t.reset_controller);
        let tr = t.transition.unwrap();
        assert_eq!(
            (tr.from, tr.to, tr.reason, tr.tick),
            (ControllerState::Init, ControllerState::Run, SafeReason::None, 4)
        );
        let t = period(&mut s, 5, &[]);
        assert!(!t.reset_controller && t.transition.is_none(), "reset once");
    }

    #[test]
    fn three_periods_without_a_position_frame_send_safe_at_the_third() {
        let mut s = running();
        // Position frames stop after tick 4: ticks 5 and 6 are one and two periods without.
        assert_eq!(period(&mut s, 5, &[Input::Position]).state, ControllerState::Run);
        assert_eq!(period(&mut s, 6, &[Input::Position]).state, ControllerState::Run);
        let t = period(&mut s, 7, &[Input::Position]);
        assert_eq!(t.state, ControllerState::Safe, "the third period without one");
        let tr = t.transition.unwrap();
        assert_eq!(
            (tr.reason, tr.input),
            (SafeReason::SensorTimeout, Some(Input::Position))
        );
        assert_eq!(s.reason(), SafeReason::SensorTimeout);
        assert_eq!(s.counts().timeouts, 1);
        for tick in 8..30 {
            let t = period(&mut s, tick, &[Input::Position]);
            assert_eq!(t.state, ControllerState::Safe);
            assert!(t.transition.is_none());
        }
        assert_eq!(s.counts().timeouts, 1, "one outage, one count");
    }

    #[test]
    fn two_missed_periods_do_not_trip_the_timeout() {
        let mut s = running();
        for round in 0..10 {
            let base = 5 + round * 3;
            period(&mut s, base, &[Input::Pressures]);
            period(&mut s, base + 1, &[Input::Pressures]);
            assert_eq!(period(&mut s, base + 2, &[]).state, ControllerState::Run);
        }
        assert_eq!(s.counts().timeouts, 0);
    }

    #[test]
    fn a_skipped_tick_number_counts_as_periods_without_frames() {
        // A loop that fell behind skips tick numbers; the gap is measured in periods.
        let mut s = running();
        assert_eq!(period(&mut s, 5, &[Input::ShaftSpeed]).state, ControllerState::Run);
        assert_eq!(period(&mut s, 7, &[Input::ShaftSpeed]).state, ControllerState::Safe);
    }

    #[test]
    fn rejections_are_counted_by_class_and_trip_safe_only_when_they_persist() {
        let mut s = running();
        // Isolated rejections, each followed by a valid frame: counted, still run.
        for (k, class) in [Rejection::Crc, Rejection::Counter, Rejection::Range, Rejection::Length]
            .into_iter()
            .enumerate()
        {
            s.rejected(Input::Position, class);
            s.rejected(Input::Position, class);
            assert_eq!(period(&mut s, 5 + k as u64, &[]).state, ControllerState::Run);
        }
        assert_eq!(
            (s.counts().crc, s.counts().counter, s.counts().range, s.counts().length),
            (2, 2, 2, 2)
        );
        // A message that is not monitored (the set-point without `--reference can`) neither
        // matters nor counts.
        for _ in 0..100 {
            s.rejected(Input::Setpoint, Rejection::Crc);
        }
        assert_eq!(period(&mut s, 9, &[]).state, ControllerState::Run);
        assert_eq!(s.counts().crc, 2);
        // Three rejections of the position frame in a row: safe, even with the other frames valid.
        for _ in 0..3 {
            s.rejected(Input::Position, Rejection::Crc);
        }
        let t = period(&mut s, 10, &[Input::Position]);
        assert_eq!(t.state, ControllerState::Safe);
        assert_eq!(t.transition.unwrap().reason, SafeReason::FrameFaults);
        assert_eq!(t.transition.unwrap().input, Some(Input::Position));
    }

    #[test]
    fn rejections_of_one_input_never_count_against_another() {
        let mut s = running();
        // Two rejections of each sensor every period, each followed by a valid frame of it:
        // six rejections a period in all, never F of one input in a row.
        for tick in 5..20 {
            for input in Input::SENSORS {
                s.rejected(input, Rejection::Crc);
                s.rejected(input, Rejection::Length);
            }
            assert_eq!(period(&mut s, tick, &[]).state, ControllerState::Run, "tick {tick}");
        }
        assert_eq!((s.counts().crc, s.counts().length), (45, 45));
        // Three of the pressures in a row trip the pressures, not the position.
        for _ in 0..3 {
            s.rejected(Input::Pressures, Rejection::Length);
        }
        let t = period(&mut s, 20, &[Input::Pressures]);
        assert_eq!(t.state, ControllerState::Safe);
        assert_eq!(t.transition.unwrap().input, Some(Input::Pressures));
    }

    #[test]
    fn recovery_needs_a_fresh_run_of_valid_frames_and_resets_the_controller() {
        let mut s = running();
        for tick in 5..8 {
            period(&mut s, tick, &[Input::Position]);
        }
        assert_eq!(s.state(), ControllerState::Safe);
        // Frames return at tick 8; a rejection at tick 10 restarts the run.
        for tick in 8..10 {
            assert_eq!(period(&mut s, tick, &[]).state, ControllerState::Safe);
        }
        s.rejected(Input::Position, Rejection::Counter);
        assert_eq!(period(&mut s, 10, &[Input::Position]).state, ControllerState::Safe);
        for tick in 11..15 {
            assert_eq!(period(&mut s, tick, &[]).state, ControllerState::Safe, "tick {tick}");
        }
        let t = period(&mut s, 15, &[]);
        assert_eq!(t.state, ControllerState::Run, "five valid in a row: ticks 11…15");
        assert!(t.reset_controller);
        assert_eq!(t.transition.unwrap().from, ControllerState::Safe);
        assert_eq!(s.reason(), SafeReason::None);
    }

    #[test]
    fn a_run_that_began_before_the_fault_does_not_count_toward_recovery() {
        // Valid pressures throughout: entering safe still zeroes their run.
        let mut s = running();
        s.command_not_finite();
        for tick in 5..9 {
            assert_eq!(period(&mut s, tick, &[]).state, ControllerState::Safe, "tick {tick}");
        }
        assert_eq!(period(&mut s, 9, &[]).state, ControllerState::Run);
    }

    #[test]
    fn non_finite_commands_and_transport_loss_go_safe_at_once() {
        let mut s = running();
        let tr = s.command_not_finite().unwrap();
        assert_eq!(
            (tr.from, tr.to, tr.reason),
            (
                ControllerState::Run,
                ControllerState::Safe,
                SafeReason::NonFiniteCommand
            )
        );
        assert!(
            s.command_not_finite().is_none(),
            "no second transition for the same reason"
        );
        let tr = s.transport_lost().unwrap();
        assert_eq!((tr.from, tr.reason), (ControllerState::Safe, SafeReason::TransportLoss));
        assert_eq!(s.state(), ControllerState::Safe);
    }

    #[test]
    fn shutdown_is_final() {
        let mut s = running();
        s.shutdown().unwrap();
        for tick in 5..40 {
            assert_eq!(period(&mut s, tick, &[]).state, ControllerState::Safe);
        }
        assert!(s.transport_lost().is_none() && s.command_not_finite().is_none());
        assert_eq!(s.reason(), SafeReason::Shutdown);
    }

    #[test]
    fn the_setpoint_is_monitored_like_a_sensor_when_asked_for() {
        let inputs = [Input::Position, Input::Pressures, Input::ShaftSpeed, Input::Setpoint];
        let mut s = Safety::new(CONFIG, &inputs);
        for tick in 0..10 {
            assert_eq!(
                period(&mut s, tick, &[]).state,
                ControllerState::Init,
                "no set-point yet"
            );
        }
        for tick in 10..15 {
            s.valid(Input::Setpoint);
            period(&mut s, tick, &[]);
        }
        assert_eq!(s.state(), ControllerState::Run);
        for tick in 15..18 {
            period(&mut s, tick, &[]);
        }
        assert_eq!(s.state(), ControllerState::Safe);
    }

    #[test]
    fn a_backlog_delivered_at_once_does_not_meet_the_recovery_span() {
        let mut s = running();
        for tick in 5..8 {
            period(&mut s, tick, &[Input::Position]);
        }
        assert_eq!(s.state(), ControllerState::Safe);
        // A stalled sender flushes 100 periods of frames before tick 8: five times the frames,
        // one period of span.
        for _ in 0..100 {
            period_frames(&mut s);
        }
        for tick in 8..12 {
            assert_eq!(period(&mut s, tick, &[]).state, ControllerState::Safe, "tick {tick}");
        }
        let t = period(&mut s, 12, &[]);
        assert_eq!(t.state, ControllerState::Run, "the span 8…12 is five periods");
        // A backlog followed by silence never recovers: the silence times the run out.
        let mut s = running();
        s.transport_lost();
        for _ in 0..100 {
            period_frames(&mut s);
        }
        for tick in 5..40 {
            assert_eq!(s.tick(tick).state, ControllerState::Safe, "tick {tick}");
        }
    }

    /// One valid frame of every sensor message, without a tick.
    fn period_frames(s: &mut Safety) {
        for input in Input::SENSORS {
            s.valid(input);
        }
    }

    #[test]
    fn a_stall_forgets_every_input_and_re_enters_through_init() {
        let mut s = running();
        // The stalled loop wakes at tick 60 with a backlog of frames: stale, forgotten.
        period_frames(&mut s);
        let tr = s.stalled().unwrap();
        assert_eq!(
            (tr.from, tr.to, tr.reason),
            (ControllerState::Run, ControllerState::Init, SafeReason::ControllerStall)
        );
        assert!(s.stalled().is_none(), "one transition per stall");
        assert_eq!(s.tick(60).state, ControllerState::Init);
        assert_eq!(s.counts().timeouts, 0, "a stall is not a sensor timeout");
        for tick in 61..65 {
            assert_eq!(period(&mut s, tick, &[]).state, ControllerState::Init, "tick {tick}");
        }
        let t = period(&mut s, 65, &[]);
        assert_eq!((t.state, t.reset_controller), (ControllerState::Run, true));
        assert_eq!(t.transition.unwrap().from, ControllerState::Init);
        // Out of safe, a stall keeps the reason and forgets the inputs.
        s.transport_lost();
        assert!(s.stalled().is_none());
        assert_eq!(
            (s.state(), s.reason()),
            (ControllerState::Safe, SafeReason::TransportLoss)
        );
    }

    #[test]
    fn thresholds_out_of_their_bounds_are_refused_naming_the_field_and_why() {
        let refused = |config: SafetyConfig| config.validate().unwrap_err();
        let d = SafetyConfig::default();
        for (config, needle) in [
            (
                SafetyConfig {
                    recovery_periods: 0,
                    ..d
                },
                "safety.recovery_periods = 0: must be 1…1000",
            ),
            (
                SafetyConfig {
                    sensor_timeout_periods: 100_000,
                    ..d
                },
                "safety.sensor_timeout_periods = 100000: must be 1…50 periods",
            ),
            (
                SafetyConfig {
                    command_timeout_periods: 0,
                    ..d
                },
                "safety.command_timeout_periods = 0",
            ),
            (
                SafetyConfig { fault_limit: 4, ..d },
                "safety.fault_limit = 4: must be 1…sensor_timeout_periods (3)",
            ),
            (
                SafetyConfig {
                    max_counter_delta: 15,
                    ..d
                },
                "safety.max_counter_delta = 15: must be 1…14",
            ),
        ] {
            let e = refused(config);
            assert!(e.contains(needle), "{e}");
        }
        assert!(d.validate().is_ok());
        assert!(
            SafetyConfig {
                sensor_timeout_periods: 50,
                fault_limit: 50,
                recovery_periods: 1000,
                max_counter_delta: 14,
                command_timeout_periods: 50,
            }
            .validate()
            .is_ok(),
            "the bounds themselves are accepted"
        );
    }
}
