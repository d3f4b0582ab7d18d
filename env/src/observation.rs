//! The observation of learning agents and the action that answers it (DESIGN §5), one table for
//! every consumer: the task ([`crate::task`]), the Python spaces, the Python controllers and the
//! policy controller (`policy:<dir>` of `valveless-controllers`), so a policy reads in the
//! deployed loop exactly what it read in training.
//!
//! **Layout** (version [`LAYOUT_VERSION`]): each entry is `(value − offset) / scale` of a
//! physical quantity in SI, with fixed scales: a state reads the same in every scenario (scales
//! taken from a scenario's nominal values made 1200 rpm read 1.5 on one scenario and 1.2 on
//! another). `low`/`high` are generous physical bounds that every reachable value lies inside.
//!
//! | name | unit | offset | scale | bounds |
//! |---|---|---|---|---|
//! | `position` | m | 0.25 | 0.25 | [−1, 2] |
//! | `reference` | m | 0.25 | 0.25 | [−1, 2] |
//! | `reference_preview_k` (k = 1…P, every `preview_stride` periods ahead) | m | 0.25 | 0.25 | [−1, 2] |
//! | `reference_velocity` | m/s | 0 | 0.5 | [−10, 10] |
//! | `error` (x_d − x, measured) | m | 0 | 0.02 | [−3, 3] |
//! | `error_integral` (leaky, time constant [`ERROR_INTEGRAL_TIME_CONSTANT_S`]) | m·s | 0 | 0.005 | [−30, 30] |
//! | `pressure_a`, `pressure_b` (gauge) | Pa | 0 | 10 MPa | [−1 MPa, 100 MPa] |
//! | `shaft_speed` | rpm | 0 | 1000 | [−10 000, 10 000] |
//! | `previous_pump_action` (and `previous_valve_a/b_action`) | 1 | 0 | 1 | [−1, 1] |
//! | `sent_pump_command_k` (k = 1…`command_history`: the pump current sent k periods ago, of i_max) | 1 | 0 | 1 | [−1, 1] |
//! | `position_change_k` (k = 1…`position_history`: x_now − x k periods ago, measured) | m | 0 | 0.01 | [−100, 100] |
//! | `base_pump_command` (with a base controller: its pump current this period, of i_max) | 1 | 0 | 1 | [−10, 10] |
//!
//! **Delay.** A loop whose measurements arrive D periods late is Markov again in the state
//! augmented with the last D commands sent (the delay-augmented state of the control
//! literature): the commands still on their way to the measured output. `sent_pump_command_k`
//! holds them, and `position_change_k` the measured motion, from which a memoryless policy reads
//! velocity and acceleration, which a single position cannot show. Both are off (0) by default;
//! a layout of version 2 is the version-3 layout with both at 0 and no base command, and reads
//! the same.
//!
//! The error integral `I_k = λ·I_(k−1) + e_k·dt`, `λ = exp(−dt/τ)`, is what lets a policy remove
//! a steady-state offset (friction, leakage, a load it cannot see), as the integral action of a
//! classical loop does; the leak bounds it (|I| ≤ τ·max|e|) so it cannot wind up. Every value is
//! what the sensors report (noise, filter, quantization, delay) or the reference: nothing an
//! installed controller could not know.
//!
//! **Action** ([`ActionMapping`], `f32` in [−1, 1], clamped): the pump command — the solenoid
//! current `a·i_max` ([`PumpAction::Current`]) or a displacement demand `a` through the nominal
//! dead-zone inverse of §7.1 ([`PumpAction::Displacement`]) — and optionally the two
//! flow-control valve openings `(a + 1)/2`.

use crate::error::{EnvError, Result};
use crate::params::PlantParams;
use crate::plant::Command;
use crate::reference::Reference;
use crate::sensors::Measurement;
use serde::{Deserialize, Serialize};

/// Version of the layout; a policy trained on another version is refused, but for
/// [`READABLE_LAYOUT_VERSIONS`].
pub const LAYOUT_VERSION: u32 = 3;
/// Versions whose layouts this build reads: version 2 is version 3 without command history,
/// position history and base command ([`ObservationLayout::is_version_2`]).
pub const READABLE_LAYOUT_VERSIONS: [u32; 2] = [2, 3];
/// Most periods of command or position history an observation may hold.
pub const MAX_HISTORY: usize = 16;
/// Time constant τ of the leaky error integral [s].
pub const ERROR_INTEGRAL_TIME_CONSTANT_S: f64 = 2.0;

/// One quantity of the table: `(value − offset) / scale`, physical bounds `[low, high]`.
#[derive(Clone, Copy, Debug)]
struct Quantity {
    unit: &'static str,
    offset: f64,
    scale: f64,
    low: f64,
    high: f64,
}

const POSITION: Quantity = Quantity {
    unit: "m",
    offset: 0.25,
    scale: 0.25,
    low: -1.0,
    high: 2.0,
};
const VELOCITY: Quantity = Quantity {
    unit: "m/s",
    offset: 0.0,
    scale: 0.5,
    low: -10.0,
    high: 10.0,
};
const ERROR: Quantity = Quantity {
    unit: "m",
    offset: 0.0,
    scale: 0.02,
    low: -3.0,
    high: 3.0,
};
const ERROR_INTEGRAL: Quantity = Quantity {
    unit: "m·s",
    offset: 0.0,
    scale: 0.005,
    low: -3.0 * 10.0,
    high: 3.0 * 10.0,
};
const PRESSURE: Quantity = Quantity {
    unit: "Pa",
    offset: 0.0,
    scale: 1e7,
    low: -1e6,
    high: 1e8,
};
const SHAFT_SPEED: Quantity = Quantity {
    unit: "rpm",
    offset: 0.0,
    scale: 1000.0,
    low: -1e4,
    high: 1e4,
};
const ACTION: Quantity = Quantity {
    unit: "1",
    offset: 0.0,
    scale: 1.0,
    low: -1.0,
    high: 1.0,
};
const POSITION_CHANGE: Quantity = Quantity {
    unit: "m",
    offset: 0.0,
    scale: 0.01,
    low: -1.0,
    high: 1.0,
};
/// A base controller's command may ask for more than the driver gives (it saturates at i_max).
const BASE_COMMAND: Quantity = Quantity {
    unit: "1",
    offset: 0.0,
    scale: 1.0,
    low: -10.0,
    high: 10.0,
};

impl Quantity {
    fn normalize(&self, value: f64) -> f32 {
        ((value - self.offset) / self.scale) as f32
    }

    fn field(&self, name: String) -> ObservationField {
        ObservationField {
            name,
            unit: self.unit.into(),
            offset: self.offset,
            scale: self.scale,
            low: self.low,
            high: self.high,
        }
    }
}

/// One entry of the observation layout: `observation = (value − offset) / scale`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObservationField {
    /// Name, e.g. `"pressure_a"`.
    pub name: String,
    /// SI unit of the physical value, e.g. `"Pa"`.
    pub unit: String,
    /// Offset subtracted before scaling [unit].
    pub offset: f64,
    /// Scale divided by [unit].
    pub scale: f64,
    /// Lowest physically reachable value [unit].
    pub low: f64,
    /// Highest physically reachable value [unit].
    pub high: f64,
}

/// How the first action entry drives the pump.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PumpAction {
    /// Solenoid current a·i_max [mA] (the raw actuator, dead zone included).
    #[default]
    Current,
    /// Displacement demand a, sent through the nominal dead-zone inverse (§7.1).
    Displacement,
    /// A bounded correction a·`correction_limit_ma` [mA] of a base controller's current (a
    /// residual policy): no dead-zone inverse, since the base already compensates it.
    Correction,
}

/// The action: its size and how it maps to a [`Command`] and back.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActionMapping {
    /// Pump action mapping.
    pub pump_action: PumpAction,
    /// Also act on the two flow-control valves (action size 3 instead of 1).
    pub valve_actions: bool,
    /// Largest correction of [`PumpAction::Correction`] [mA]; unused by the other mappings.
    pub correction_limit_ma: f64,
}

impl ActionMapping {
    /// Number of action entries (1 or 3).
    pub fn size(&self) -> usize {
        if self.valve_actions { 3 } else { 1 }
    }

    /// Checks an action's length and finiteness, naming the problem.
    pub fn check(&self, action: &[f32]) -> Result<()> {
        let n = self.size();
        if action.len() != n {
            return Err(EnvError::InvalidInput {
                field: "action",
                value: action.len() as f64,
                reason: if n == 1 {
                    "expected 1 entry (pump)"
                } else {
                    "expected 3 entries (pump, valve a, valve b)"
                },
            });
        }
        if let Some(&bad) = action.iter().find(|a| !a.is_finite()) {
            return Err(EnvError::InvalidInput {
                field: "action",
                value: f64::from(bad),
                reason: "actions must be finite",
            });
        }
        Ok(())
    }

    /// The command of a checked action (entries clamped to [−1, 1]) for the nominal plant `prior`.
    pub fn command(&self, action: &[f32], prior: &PlantParams) -> Command {
        let a = |k: usize| f64::from(action[k]).clamp(-1.0, 1.0);
        let pump_current_ma = match self.pump_action {
            PumpAction::Current => a(0) * prior.pump.max_current_ma,
            PumpAction::Displacement => {
                let (i_a, i_b) = (prior.pump.dead_zone_start_ma, prior.pump.full_displacement_current_ma);
                if a(0) == 0.0 {
                    0.0
                } else {
                    a(0).signum() * (i_a + a(0).abs() * (i_b - i_a))
                }
            }
            PumpAction::Correction => a(0) * self.correction_limit_ma,
        };
        let valve = |k: usize| if self.valve_actions { 0.5 * (a(k) + 1.0) } else { 0.0 };
        Command {
            pump_current_ma,
            valve_a: valve(1),
            valve_b: valve(2),
        }
    }

    /// The action (clamped to [−1, 1]) that asks for `command`, as far as the mapping can say it:
    /// valve openings are dropped without valve actions, and displacement actions see the
    /// current through the nominal dead zone.
    pub fn action(&self, command: &Command, prior: &PlantParams) -> [f64; 3] {
        let pump = match self.pump_action {
            PumpAction::Current => command.pump_current_ma / prior.pump.max_current_ma,
            PumpAction::Displacement => prior.pump_dead_zone(command.pump_current_ma),
            PumpAction::Correction if self.correction_limit_ma > 0.0 => {
                command.pump_current_ma / self.correction_limit_ma
            }
            PumpAction::Correction => 0.0,
        };
        let valve = |w: f64| if self.valve_actions { 2.0 * w - 1.0 } else { 0.0 };
        [pump, valve(command.valve_a), valve(command.valve_b)].map(|a| a.clamp(-1.0, 1.0))
    }
}

/// Which entries the observation holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObservationLayout {
    /// Number of future reference samples. Default 5.
    pub preview_steps: usize,
    /// Periods between preview samples. Default 5 (0.1 s at 50 Hz).
    pub preview_stride: usize,
    /// Whether the previous valve actions are observed (the task acts on the valves).
    pub valve_actions: bool,
    /// Pump commands sent in the last periods, newest first (≤ [`MAX_HISTORY`]). Default 0.
    pub command_history: usize,
    /// Changes of the measured position over the last periods (≤ [`MAX_HISTORY`]). Default 0.
    pub position_history: usize,
    /// Whether the base controller's pump command of the period is observed (a policy with a
    /// base). Default false.
    pub base_command: bool,
}

impl Default for ObservationLayout {
    fn default() -> Self {
        Self {
            preview_steps: 5,
            preview_stride: 5,
            valve_actions: false,
            command_history: 0,
            position_history: 0,
            base_command: false,
        }
    }
}

impl ObservationLayout {
    /// Number of observation entries.
    pub fn size(&self) -> usize {
        8 + self.preview_steps
            + if self.valve_actions { 3 } else { 1 }
            + self.command_history
            + self.position_history
            + usize::from(self.base_command)
    }

    /// Whether this layout is also a layout of version 2 (no history, no base command).
    pub fn is_version_2(&self) -> bool {
        self.command_history == 0 && self.position_history == 0 && !self.base_command
    }

    /// Future reference samples (one per period) the observation needs.
    pub fn preview_periods(&self) -> usize {
        self.preview_steps * self.preview_stride
    }

    /// The entries, in order.
    pub fn fields(&self) -> Vec<ObservationField> {
        let mut fields = vec![POSITION.field("position".into()), POSITION.field("reference".into())];
        for k in 1..=self.preview_steps {
            fields.push(POSITION.field(format!("reference_preview_{k}")));
        }
        fields.push(VELOCITY.field("reference_velocity".into()));
        fields.push(ERROR.field("error".into()));
        fields.push(ERROR_INTEGRAL.field("error_integral".into()));
        fields.push(PRESSURE.field("pressure_a".into()));
        fields.push(PRESSURE.field("pressure_b".into()));
        fields.push(SHAFT_SPEED.field("shaft_speed".into()));
        fields.push(ACTION.field("previous_pump_action".into()));
        if self.valve_actions {
            fields.push(ACTION.field("previous_valve_a_action".into()));
            fields.push(ACTION.field("previous_valve_b_action".into()));
        }
        for k in 1..=self.command_history {
            fields.push(ACTION.field(format!("sent_pump_command_{k}")));
        }
        for k in 1..=self.position_history {
            fields.push(POSITION_CHANGE.field(format!("position_change_{k}")));
        }
        if self.base_command {
            fields.push(BASE_COMMAND.field("base_pump_command".into()));
        }
        fields
    }
}

/// The state behind an observation (previous action, error integral) and its writer: one per
/// task or policy controller, fed the same way by both.
#[derive(Clone, Debug, PartialEq)]
pub struct Observer {
    layout: ObservationLayout,
    decay: f64,
    period_s: f64,
    error_integral_m_s: f64,
    previous_action: [f64; 3],
    /// Pump commands sent, of i_max, newest first.
    sent_commands: [f64; MAX_HISTORY],
    /// Measured positions [m], newest first; `None` before the first measurement of an episode.
    positions: Option<[f64; MAX_HISTORY + 1]>,
    /// The base controller's pump command of the period, of i_max.
    base_pump_command: f64,
}

impl Observer {
    /// An observer at rest for control period `period_s`.
    pub fn new(layout: ObservationLayout, period_s: f64) -> Self {
        Self {
            layout,
            decay: (-period_s / ERROR_INTEGRAL_TIME_CONSTANT_S).exp(),
            period_s,
            error_integral_m_s: 0.0,
            previous_action: [0.0; 3],
            sent_commands: [0.0; MAX_HISTORY],
            positions: None,
            base_pump_command: 0.0,
        }
    }

    /// The layout.
    pub fn layout(&self) -> &ObservationLayout {
        &self.layout
    }

    /// Back to rest (start of an episode).
    pub fn reset(&mut self) {
        self.error_integral_m_s = 0.0;
        self.previous_action = [0.0; 3];
        self.sent_commands = [0.0; MAX_HISTORY];
        self.positions = None;
        self.base_pump_command = 0.0;
    }

    /// Takes in the measurement of a new period (once per period, before [`Observer::write`]).
    /// Before the first measurement of an episode the rod counts as having rested there.
    pub fn sense(&mut self, measurement: &Measurement, reference: &Reference) {
        let error = reference.position_m - measurement.position_m;
        self.error_integral_m_s = self.decay * self.error_integral_m_s + error * self.period_s;
        let x = measurement.position_m;
        let positions = self.positions.get_or_insert([x; MAX_HISTORY + 1]);
        positions.copy_within(..MAX_HISTORY, 1);
        positions[0] = x;
    }

    /// Remembers the action taken (clamped to [−1, 1]; entries past the action size ignored)
    /// and the pump current sent for it, `sent_pump_command` of i_max (clamped to [−1, 1], the
    /// driver's saturation).
    pub fn acted(&mut self, action: &[f64], sent_pump_command: f64) {
        let n = if self.layout.valve_actions { 3 } else { 1 };
        for (slot, &a) in self.previous_action[..n].iter_mut().zip(action) {
            *slot = a.clamp(-1.0, 1.0);
        }
        self.sent_commands.copy_within(..MAX_HISTORY - 1, 1);
        self.sent_commands[0] = sent_pump_command.clamp(-1.0, 1.0);
    }

    /// The base controller's pump command of this period, of i_max (after [`Observer::sense`],
    /// before [`Observer::write`]).
    pub fn set_base_command(&mut self, base_pump_command: f64) {
        self.base_pump_command = base_pump_command;
    }

    /// Writes the observation into `out` (length [`ObservationLayout::size`]). `preview[j]` is the
    /// reference `j + 1` periods ahead; past its end the last sample (or the current reference)
    /// is held.
    pub fn write(&self, measurement: &Measurement, reference: &Reference, preview: &[Reference], out: &mut [f32]) {
        let mut entries = out.iter_mut();
        let mut push = |v: f32| {
            if let Some(slot) = entries.next() {
                *slot = v;
            }
        };
        push(POSITION.normalize(measurement.position_m));
        push(POSITION.normalize(reference.position_m));
        for k in 1..=self.layout.preview_steps {
            let ahead = preview
                .get(k * self.layout.preview_stride - 1)
                .or(preview.last())
                .unwrap_or(reference);
            push(POSITION.normalize(ahead.position_m));
        }
        push(VELOCITY.normalize(reference.velocity_m_per_s));
        push(ERROR.normalize(reference.position_m - measurement.position_m));
        push(ERROR_INTEGRAL.normalize(self.error_integral_m_s));
        push(PRESSURE.normalize(measurement.pressure_a_pa));
        push(PRESSURE.normalize(measurement.pressure_b_pa));
        push(SHAFT_SPEED.normalize(measurement.shaft_speed_rpm));
        let n = if self.layout.valve_actions { 3 } else { 1 };
        for &a in &self.previous_action[..n] {
            push(ACTION.normalize(a));
        }
        for &c in &self.sent_commands[..self.layout.command_history] {
            push(ACTION.normalize(c));
        }
        let x = measurement.position_m;
        let positions = self.positions.unwrap_or([x; MAX_HISTORY + 1]);
        for &past in &positions[1..=self.layout.position_history] {
            push(POSITION_CHANGE.normalize(x - past));
        }
        if self.layout.base_command {
            push(BASE_COMMAND.normalize(self.base_pump_command));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entries_denormalize_to_the_values_written() {
        let layout = ObservationLayout {
            preview_steps: 2,
            preview_stride: 3,
            valve_actions: true,
            ..Default::default()
        };
        let mut observer = Observer::new(layout, 0.02);
        let m = Measurement {
            position_m: 0.12,
            pressure_a_pa: 2.5e6,
            pressure_b_pa: 1.0e6,
            shaft_speed_rpm: 1200.0,
            ..Default::default()
        };
        let r = Reference {
            position_m: 0.2,
            velocity_m_per_s: 0.05,
            ..Default::default()
        };
        let preview: Vec<Reference> = (1..=6)
            .map(|k| Reference {
                position_m: 0.2 + 0.01 * k as f64,
                ..Default::default()
            })
            .collect();
        observer.sense(&m, &r);
        observer.acted(&[0.4, -0.2, 2.0], 0.3);
        let mut out = vec![0.0; layout.size()];
        observer.write(&m, &r, &preview, &mut out);
        let fields = layout.fields();
        assert_eq!(fields.len(), out.len());
        let value = |name: &str| {
            let (i, f) = fields.iter().enumerate().find(|(_, f)| f.name == name).unwrap();
            f64::from(out[i]) * f.scale + f.offset
        };
        assert!((value("position") - 0.12).abs() < 1e-7);
        assert!((value("reference_preview_1") - 0.23).abs() < 1e-7, "3 periods ahead");
        assert!((value("reference_preview_2") - 0.26).abs() < 1e-7, "6 periods ahead");
        assert!((value("error") - 0.08).abs() < 1e-8);
        assert!((value("error_integral") - 0.08 * 0.02).abs() < 1e-9);
        assert!((value("pressure_a") - 2.5e6).abs() < 1.0);
        assert!(
            (value("shaft_speed") - 1200.0).abs() < 1e-3,
            "a fixed scale, not the nominal speed"
        );
        assert_eq!(value("previous_valve_b_action"), 1.0, "clamped");
    }

    #[test]
    fn histories_hold_the_commands_sent_and_the_measured_motion_newest_first() {
        let layout = ObservationLayout {
            command_history: 3,
            position_history: 2,
            base_command: true,
            ..Default::default()
        };
        let mut observer = Observer::new(layout, 0.02);
        let r = Reference::default();
        let at = |x: f64| Measurement {
            position_m: x,
            ..Default::default()
        };
        let fields = layout.fields();
        let mut out = vec![0.0; layout.size()];
        let value = |out: &[f32], name: &str| {
            let (i, f) = fields.iter().enumerate().find(|(_, f)| f.name == name).unwrap();
            f64::from(out[i]) * f.scale + f.offset
        };
        observer.sense(&at(0.10), &r);
        observer.write(&at(0.10), &r, &[], &mut out);
        assert_eq!(value(&out, "position_change_2"), 0.0, "at rest before the first period");
        for (x, sent) in [(0.11, 0.5), (0.13, -2.0), (0.16, 0.25)] {
            observer.acted(&[0.0], sent);
            observer.sense(&at(x), &r);
        }
        observer.set_base_command(-1.5);
        observer.write(&at(0.16), &r, &[], &mut out);
        assert_eq!(value(&out, "sent_pump_command_1"), 0.25);
        assert_eq!(
            value(&out, "sent_pump_command_2"),
            -1.0,
            "clamped: the driver saturates"
        );
        assert_eq!(value(&out, "sent_pump_command_3"), 0.5);
        assert!((value(&out, "position_change_1") - 0.03).abs() < 1e-8);
        assert!((value(&out, "position_change_2") - 0.05).abs() < 1e-8);
        assert_eq!(
            value(&out, "base_pump_command"),
            -1.5,
            "not clamped: what the base asked"
        );
        observer.reset();
        observer.sense(&at(0.2), &r);
        observer.write(&at(0.2), &r, &[], &mut out);
        assert_eq!(value(&out, "sent_pump_command_1"), 0.0, "a reset forgets the commands");
        assert_eq!(value(&out, "position_change_1"), 0.0);
        assert!(!layout.is_version_2() && ObservationLayout::default().is_version_2());
    }

    #[test]
    fn short_previews_hold_their_last_sample() {
        let layout = ObservationLayout::default();
        let observer = Observer::new(layout, 0.02);
        let r = Reference {
            position_m: 0.3,
            ..Default::default()
        };
        let mut out = vec![0.0; layout.size()];
        observer.write(&Measurement::default(), &r, &[], &mut out);
        assert!(out[2..7].iter().all(|&v| v == out[1]), "no preview: the reference held");
    }

    #[test]
    fn the_error_integral_leaks_to_tau_times_a_constant_error() {
        let mut observer = Observer::new(ObservationLayout::default(), 0.02);
        let r = Reference {
            position_m: 0.001,
            ..Default::default()
        };
        for _ in 0..5000 {
            observer.sense(&Measurement::default(), &r);
        }
        let settled = observer.error_integral_m_s;
        // e·dt/(1 − λ) = τ·e to first order in dt/τ.
        let tau_e = 0.001 * ERROR_INTEGRAL_TIME_CONSTANT_S;
        assert!((settled - tau_e).abs() < 0.01 * tau_e, "{settled}");
    }

    #[test]
    fn actions_map_to_commands_and_back() {
        let prior = crate::config::preset("testbed").unwrap();
        for pump_action in [PumpAction::Current, PumpAction::Displacement] {
            let mapping = ActionMapping {
                pump_action,
                valve_actions: true,
                correction_limit_ma: 0.0,
            };
            let command = mapping.command(&[0.5, -0.5, 3.0], &prior);
            assert_eq!(command.valve_b, 1.0, "clamped to fully open");
            let back = mapping.action(&command, &prior);
            assert!(
                (back[0] - 0.5).abs() < 1e-12 && (back[1] + 0.5).abs() < 1e-12,
                "{back:?}"
            );
        }
        let e = ActionMapping::default().check(&[f32::NAN]).unwrap_err().to_string();
        assert!(e.contains("finite"), "{e}");
    }
}
