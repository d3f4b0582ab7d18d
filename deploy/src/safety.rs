//! The safety state machine of the deployed controller (DESIGN §7), pure: it sees which input
//! frames arrived valid or were rejected, and is asked once per control period (a *tick*)
//! whether the controller may drive the machine.
//!
//! ```text
//!            every input: a run of R valid frames
//!   init ──────────────────────────────────────────▶ run ◀──────────────┐
//!                                                     │                 │ every input: a run of R
//!      sensor timeout, F rejections in a row,         │                 │ valid frames since the
//!      non-finite command, transport loss, shutdown   ▼                 │ fault; controller reset
//!                                                  safe(reason) ────────┘   (not after shutdown)
//! ```
//!
//! With T = [`SafetyConfig::sensor_timeout_periods`], F = [`SafetyConfig::fault_limit`] and
//! R = [`SafetyConfig::recovery_frames`], for every monitored [`Input`] (the three sensor
//! messages, and the set-point under `--reference can`):
//!
//! - **Timeout.** A frame that arrives between ticks n − 1 and n counts for tick n. An input
//!   with no valid frame at ticks n − T + 1 … n (T periods without one) is timed out at tick n:
//!   `run → safe(sensor_timeout)` at that tick, so the safe command goes out in the period the
//!   timeout expires.
//! - **Rejected frames** (CRC, repeated or skipped alive counter, out-of-range or non-finite
//!   signal, wrong length) are counted by class ([`FaultCounts`]) and break the input's run of
//!   valid frames; F rejections of one input without a valid frame of it in between send
//!   `run → safe(frame_faults)`. A fault the decoder cannot attribute to an input counts
//!   against every input. Frames of identifiers this node does not know (other nodes on a
//!   shared bus) are counted and otherwise ignored.
//! - **Recovery.** Entering safe zeroes every input's run; the machine returns to run (and
//!   leaves init) only when every input has R valid frames in a row and none is timed out.
//!   The caller resets the controller before the first update after such a transition
//!   ([`Tick::reset_controller`]). `safe(shutdown)` is final.
//! - The caller reports a non-finite controller command ([`Safety::command_not_finite`]) and a
//!   lost transport ([`Safety::transport_lost`]) in the tick they happen; both go to safe at
//!   once.
//!
//! In init and safe the caller sends the safe command: zero pump current (zero displacement,
//! below the dead zone) and the configured valve openings ([`crate::config::SafeState`]).

use crate::messages::{ControllerState, Decoder, FrameFault, SafeReason};
use serde::{Deserialize, Serialize};

/// The thresholds of the state machine (`[safety]` of `deploy.toml`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafetyConfig {
    /// T: control periods without a valid frame of an input before it times out. Default 3.
    pub sensor_timeout_periods: u32,
    /// F: rejected frames of one input in a row (no valid frame of it in between) that send
    /// the machine to safe. Default 3.
    pub fault_limit: u32,
    /// R: valid frames in a row of every input needed to leave init or safe. Default 10
    /// (0.2 s at 50 Hz).
    pub recovery_frames: u32,
    /// The largest alive-counter step accepted (E2E profile 1's `MaxDeltaCounter`), 1…14.
    /// Default 1: a frame after a lost one is rejected; 2 accepts it when one frame was lost.
    pub max_counter_delta: u8,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            sensor_timeout_periods: 3,
            fault_limit: 3,
            recovery_frames: 10,
            max_counter_delta: 1,
        }
    }
}

impl SafetyConfig {
    /// Checks that every threshold is at least 1 and the counter step at most 14; the message
    /// names the field and its value.
    pub fn validate(&self) -> Result<(), String> {
        let delta = self.max_counter_delta;
        if !(1..=Decoder::MAX_COUNTER_DELTA).contains(&delta) {
            return Err(format!(
                "safety.max_counter_delta = {delta}: must be 1…{} (15 would take a stale frame for a loss)",
                Decoder::MAX_COUNTER_DELTA
            ));
        }
        for (field, value) in [
            ("sensor_timeout_periods", self.sensor_timeout_periods),
            ("fault_limit", self.fault_limit),
            ("recovery_frames", self.recovery_frames),
        ] {
            if value == 0 {
                return Err(format!("safety.{field} = 0: must be ≥ 1"));
            }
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
    /// An identifier this node does not know (ignored by the state machine).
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

/// Counted faults since start.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct FaultCounts {
    /// Frames rejected for their CRC.
    pub crc: u64,
    /// Frames rejected for a repeated or skipped alive counter.
    pub counter: u64,
    /// Frames rejected for an out-of-range or non-finite signal.
    pub range: u64,
    /// Frames of a known identifier with the wrong length.
    pub length: u64,
    /// Frames of unknown identifiers (ignored).
    pub unknown_id: u64,
    /// Times an input timed out (each input counts once per outage).
    pub timeouts: u64,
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

#[derive(Clone, Copy, Debug)]
struct Monitor {
    input: Input,
    /// Valid frames since the last tick.
    pending: bool,
    /// Tick at which the last valid frame counted.
    last_valid_tick: Option<u64>,
    /// Valid frames in a row (no rejection, no timeout, no entry into safe in between).
    run: u32,
    /// Rejections in a row (no valid frame in between).
    rejections: u32,
    /// Timed out and not yet back.
    timed_out: bool,
}

/// The state machine (module docs).
#[derive(Clone, Debug)]
pub struct Safety {
    config: SafetyConfig,
    monitors: Vec<Monitor>,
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
            monitors: inputs
                .iter()
                .map(|&input| Monitor {
                    input,
                    pending: false,
                    last_valid_tick: None,
                    run: 0,
                    rejections: 0,
                    timed_out: false,
                })
                .collect(),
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

    /// Why the machine is safe (`SafeReason::None` in init and run).
    pub fn reason(&self) -> SafeReason {
        self.reason
    }

    /// Faults counted so far.
    pub fn counts(&self) -> &FaultCounts {
        &self.counts
    }

    /// The monitored inputs.
    pub fn inputs(&self) -> impl Iterator<Item = Input> + '_ {
        self.monitors.iter().map(|m| m.input)
    }

    /// A valid frame of `input` arrived (inputs not monitored are ignored).
    pub fn valid(&mut self, input: Input) {
        if let Some(m) = self.monitors.iter_mut().find(|m| m.input == input) {
            m.pending = true;
            m.run = m.run.saturating_add(1);
            m.rejections = 0;
        }
    }

    /// A frame was rejected; `input` is the message it claimed to be, `None` if the decoder
    /// could not tell (then it counts against every input).
    pub fn rejected(&mut self, input: Option<Input>, rejection: Rejection) {
        let counter = match rejection {
            Rejection::Crc => &mut self.counts.crc,
            Rejection::Counter => &mut self.counts.counter,
            Rejection::Range => &mut self.counts.range,
            Rejection::Length => &mut self.counts.length,
            Rejection::UnknownId => {
                self.counts.unknown_id += 1;
                return;
            }
        };
        *counter += 1;
        for m in self.monitors.iter_mut().filter(|m| input.is_none_or(|i| i == m.input)) {
            m.run = 0;
            m.rejections = m.rejections.saturating_add(1);
        }
    }

    /// Evaluates tick `tick` (ticks increase by one per control period; a skipped period may
    /// skip numbers) with the frames reported since the last tick.
    pub fn tick(&mut self, tick: u64) -> Tick {
        self.tick = tick;
        let timeout = u64::from(self.config.sensor_timeout_periods);
        let mut timed_out = None;
        let mut faulted = None;
        for m in &mut self.monitors {
            if std::mem::take(&mut m.pending) {
                m.last_valid_tick = Some(tick);
                m.timed_out = false;
            }
            // An input never seen is not timed out: it keeps the machine in init.
            let stale = m
                .last_valid_tick
                .is_some_and(|last| tick.saturating_sub(last) >= timeout);
            if stale {
                m.run = 0;
                if !m.timed_out {
                    m.timed_out = true;
                    self.counts.timeouts += 1;
                }
                timed_out = timed_out.or(Some(m.input));
            }
            if m.rejections >= self.config.fault_limit {
                faulted = faulted.or(Some(m.input));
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
        let recovered = self.state != ControllerState::Run
            && self.reason != SafeReason::Shutdown
            && self
                .monitors
                .iter()
                .all(|m| !m.timed_out && m.run >= self.config.recovery_frames);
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
        for m in &mut self.monitors {
            m.run = 0;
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
        recovery_frames: 5,
        max_counter_delta: 1,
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
            s.rejected(Some(Input::Position), class);
            s.rejected(Some(Input::Position), class);
            assert_eq!(period(&mut s, 5 + k as u64, &[]).state, ControllerState::Run);
        }
        assert_eq!(
            (s.counts().crc, s.counts().counter, s.counts().range, s.counts().length),
            (2, 2, 2, 2)
        );
        // Unknown identifiers (other nodes) never matter.
        for _ in 0..100 {
            s.rejected(None, Rejection::UnknownId);
        }
        assert_eq!(period(&mut s, 9, &[]).state, ControllerState::Run);
        assert_eq!(s.counts().unknown_id, 100);
        // Three rejections of the position frame in a row: safe, even with the other frames valid.
        for _ in 0..3 {
            s.rejected(Some(Input::Position), Rejection::Crc);
        }
        let t = period(&mut s, 10, &[Input::Position]);
        assert_eq!(t.state, ControllerState::Safe);
        assert_eq!(t.transition.unwrap().reason, SafeReason::FrameFaults);
        assert_eq!(t.transition.unwrap().input, Some(Input::Position));
    }

    #[test]
    fn a_fault_without_an_input_counts_against_every_input() {
        let mut s = running();
        for _ in 0..3 {
            s.rejected(None, Rejection::Crc);
        }
        s.valid(Input::Position);
        s.valid(Input::Pressures);
        let t = s.tick(5);
        assert_eq!(
            t.state,
            ControllerState::Safe,
            "shaft speed saw three rejections in a row"
        );
        assert_eq!(t.transition.unwrap().input, Some(Input::ShaftSpeed));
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
        s.rejected(Some(Input::Position), Rejection::Counter);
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
    fn zero_thresholds_are_refused_naming_the_field() {
        let e = SafetyConfig {
            recovery_frames: 0,
            ..SafetyConfig::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.contains("safety.recovery_frames = 0"), "{e}");
    }
}
