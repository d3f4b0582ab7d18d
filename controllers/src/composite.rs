//! Composition of an outer loop and inner loops (`adaptive+vl`, DESIGN §3).
//!
//! The parts run in order on the same measurement; the pump currents add, and so do the valve
//! openings (clamped to [0, 1]). Outer loops command only the pump and `vl` only the valves, so
//! the sum is the natural two-loop structure of Fig. 7.1 ("we assume two loops are decoupled").

use crate::{Command, Controller, Diagnostic, Measurement, Reference};

/// Several controllers acting together.
pub struct Composite {
    parts: Vec<Box<dyn Controller>>,
}

impl Composite {
    /// Composes `parts` (at least one).
    pub fn new(parts: Vec<Box<dyn Controller>>) -> Self {
        Self { parts }
    }
}

impl Controller for Composite {
    fn name(&self) -> String {
        self.parts.iter().map(|p| p.name()).collect::<Vec<_>>().join("+")
    }

    fn reset(&mut self) {
        self.parts.iter_mut().for_each(|p| p.reset());
    }

    fn update(&mut self, measurement: &Measurement, reference: &Reference, dt_s: f64) -> Command {
        self.update_with_preview(measurement, reference, &[], dt_s)
    }

    fn preview_periods(&self) -> usize {
        self.parts.iter().map(|p| p.preview_periods()).max().unwrap_or(0)
    }

    fn update_with_preview(
        &mut self,
        measurement: &Measurement,
        reference: &Reference,
        preview: &[Reference],
        dt_s: f64,
    ) -> Command {
        let mut sum = Command::default();
        for part in &mut self.parts {
            let u = part.update_with_preview(measurement, reference, preview, dt_s);
            sum.pump_current_ma += u.pump_current_ma;
            sum.valve_a += u.valve_a;
            sum.valve_b += u.valve_b;
        }
        sum.valve_a = sum.valve_a.clamp(0.0, 1.0);
        sum.valve_b = sum.valve_b.clamp(0.0, 1.0);
        sum
    }

    fn config(&self) -> serde_json::Value {
        self.parts
            .iter()
            .map(|p| (p.name(), p.config()))
            .collect::<serde_json::Map<_, _>>()
            .into()
    }

    fn diagnostics(&self, out: &mut Vec<Diagnostic>) {
        self.parts.iter().for_each(|p| p.diagnostics(out));
    }
}
