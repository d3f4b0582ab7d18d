//! The event lines both binaries write on stderr, in one format:
//! `t=6.267 event=state tick=313 from=run to=safe reason=sensor_timeout input=position`, with
//! `t` the seconds since the binary started, snake_case names and values, and a value that
//! holds a space or a quote in double quotes (`error="connection refused"`).
//!
//! Events that a peer can cause at its own rate (malformed input, bus errors) are throttled:
//! at most one line per [`THROTTLE_INTERVAL`] per event, and the next line written carries
//! `suppressed=N`, the lines left out since the one before; at the end of a run,
//! [`EventLog::flush_suppressed`] writes the count of those still left out.

use std::time::{Duration, Instant};

/// The shortest interval between two lines of a throttled event.
pub const THROTTLE_INTERVAL: Duration = Duration::from_secs(1);

/// The event lines of one run.
#[derive(Clone, Debug)]
pub struct EventLog {
    start: Instant,
    throttles: Vec<Throttle>,
}

#[derive(Clone, Debug)]
struct Throttle {
    event: &'static str,
    last: Instant,
    suppressed: u64,
}

impl EventLog {
    /// A log whose times count from `start`.
    pub fn new(start: Instant) -> Self {
        Self {
            start,
            throttles: Vec::new(),
        }
    }

    /// The time since the start [s].
    pub fn elapsed_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// Writes one line now.
    pub fn event(&self, event: &str, fields: &[(&str, &str)]) {
        eprintln!("{}", line(self.elapsed_s(), event, fields));
    }

    /// Writes one line unless a line of `event` went out less than [`THROTTLE_INTERVAL`] ago;
    /// the lines left out are counted into the next one written (`suppressed=N`).
    pub fn throttled(&mut self, event: &'static str, fields: &[(&str, &str)]) {
        if let Some(line) = self.throttle(event, fields, Instant::now()) {
            eprintln!("{line}");
        }
    }

    /// Writes, for each throttled event with lines left out since its last line, one line with
    /// their count (`suppressed=N`): at the end of a run no count is lost.
    pub fn flush_suppressed(&mut self) {
        for line in self.take_suppressed(Instant::now()) {
            eprintln!("{line}");
        }
    }

    fn take_suppressed(&mut self, now: Instant) -> Vec<String> {
        let t_s = now.saturating_duration_since(self.start).as_secs_f64();
        self.throttles
            .iter_mut()
            .filter(|t| t.suppressed > 0)
            .map(|t| {
                let count = std::mem::take(&mut t.suppressed).to_string();
                line(t_s, t.event, &[("suppressed", &count)])
            })
            .collect()
    }

    /// The line [`EventLog::throttled`] writes at `now`, if any.
    fn throttle(&mut self, event: &'static str, fields: &[(&str, &str)], now: Instant) -> Option<String> {
        let t_s = now.saturating_duration_since(self.start).as_secs_f64();
        let Some(throttle) = self.throttles.iter_mut().find(|t| t.event == event) else {
            self.throttles.push(Throttle {
                event,
                last: now,
                suppressed: 0,
            });
            return Some(line(t_s, event, fields));
        };
        if now.saturating_duration_since(throttle.last) < THROTTLE_INTERVAL {
            throttle.suppressed += 1;
            return None;
        }
        throttle.last = now;
        let suppressed = std::mem::take(&mut throttle.suppressed);
        if suppressed == 0 {
            return Some(line(t_s, event, fields));
        }
        let count = suppressed.to_string();
        let mut all = fields.to_vec();
        all.push(("suppressed", &count));
        Some(line(t_s, event, &all))
    }
}

/// One line: `t=1.234 event=NAME key=value …`.
pub fn line(t_s: f64, event: &str, fields: &[(&str, &str)]) -> String {
    let mut line = format!("t={t_s:.3} event={event}");
    for (key, value) in fields {
        if value.is_empty() || value.contains([' ', '"', '=']) {
            line += &format!(" {key}=\"{}\"", value.replace('\\', "\\\\").replace('"', "\\\""));
        } else {
            line += &format!(" {key}={value}");
        }
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_has_the_time_the_event_and_quoted_values_where_needed() {
        assert_eq!(
            line(
                6.2671,
                "state",
                &[("from", "run"), ("error", "no \"peer\" here"), ("x", "")]
            ),
            r#"t=6.267 event=state from=run error="no \"peer\" here" x="""#
        );
    }

    #[test]
    fn a_flood_writes_one_line_per_interval_and_counts_the_rest() {
        let start = Instant::now();
        let mut log = EventLog::new(start);
        let mut written = Vec::new();
        // 1000 events a second for 3 s.
        for k in 0..3000u64 {
            let now = start + Duration::from_millis(k);
            if let Some(line) = log.throttle("malformed_input", &[("reason", "bad")], now) {
                written.push(line);
            }
        }
        assert_eq!(
            written,
            [
                "t=0.000 event=malformed_input reason=bad",
                "t=1.000 event=malformed_input reason=bad suppressed=999",
                "t=2.000 event=malformed_input reason=bad suppressed=999",
            ]
        );
        // Another event has its own budget.
        assert!(
            log.throttle("bus_error", &[], start + Duration::from_millis(2500))
                .is_some()
        );
        // The end of the run writes what is still left out, once.
        let end = start + Duration::from_secs(3);
        assert_eq!(
            log.take_suppressed(end),
            ["t=3.000 event=malformed_input suppressed=999"]
        );
        assert!(log.take_suppressed(end).is_empty());
    }
}
