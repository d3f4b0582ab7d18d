//! The first-order low-pass f_τ(s) = 1/(τs + 1) of Eq. 4.18, discretized exactly for a signal
//! held over the control period: y ← y + (1 − e^(−dt/τ))·(u − y).

use serde::{Deserialize, Serialize};

/// First-order low-pass filter state (Eq. 4.18).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LowPass {
    time_constant_s: f64,
    output: Option<f64>,
}

impl LowPass {
    /// A filter with time constant τ [s]; the first input initializes the output.
    pub fn new(time_constant_s: f64) -> Self {
        Self {
            time_constant_s,
            output: None,
        }
    }

    /// Feeds `input` held for `dt_s` and returns the new output.
    pub fn update(&mut self, input: f64, dt_s: f64) -> f64 {
        let y = match self.output {
            None => input,
            Some(y) if self.time_constant_s > 0.0 => y - (-dt_s / self.time_constant_s).exp_m1() * (input - y),
            Some(_) => input,
        };
        self.output = Some(y);
        y
    }

    /// Starts the filter at `value`, as if it had seen it forever.
    pub fn preset(&mut self, value: f64) {
        self.output = Some(value);
    }

    /// The output (0 before the first input).
    pub fn output(&self) -> f64 {
        self.output.unwrap_or(0.0)
    }

    /// Forgets the state.
    pub fn reset(&mut self) {
        self.output = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_response_reaches_63_percent_after_one_time_constant() {
        let mut f = LowPass::new(0.1);
        f.preset(0.0);
        let mut y = 0.0;
        for _ in 0..10 {
            y = f.update(1.0, 0.01);
        }
        assert!((y - (1.0 - (-1.0f64).exp())).abs() < 1e-12, "{y}");
    }
}
