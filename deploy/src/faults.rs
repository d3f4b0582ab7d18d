//! Fault injection on the plant's sensor frames (`valveless-plant --faults …`), for tests and
//! demonstrations of the controller's protection (DESIGN §7).
//!
//! `--faults drop=0.05,corrupt=0.01,delay-ms=30,stall-at-s=10,stall-for-s=2`:
//!
//! | item | meaning |
//! |---|---|
//! | `drop=p` | each sensor frame is not sent with probability p (0…1) |
//! | `corrupt=p` | each sent frame has one payload bit flipped with probability p (its CRC then fails) |
//! | `delay-ms=d` | every sensor frame leaves d ms after its period (a transport delay, 0…10 000) |
//! | `stall-at-s=t` | from plant time t on, no sensor frame is sent (the simulated machine goes on under the commands it receives) |
//! | `stall-for-s=s` | the stall ends after s seconds (default: it never ends) |
//!
//! The draws come from a PCG stream of the plant's `--seed` (jumped away from the episode's
//! streams), one `drop` draw and then one `corrupt` draw per frame, and for a corrupted frame
//! the bit: the same seed and frame sequence inject the same faults.

use crate::frame::Frame;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::Serialize;
use std::time::Duration;

/// The faults to inject (module docs); the default injects none.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct FaultSpec {
    /// Probability of dropping a sensor frame.
    pub drop: f64,
    /// Probability of flipping one payload bit of a sent frame.
    pub corrupt: f64,
    /// Transport delay of every sensor frame [ms].
    pub delay_ms: u64,
    /// Plant time at which the sensor frames stop [s].
    pub stall_at_s: Option<f64>,
    /// Length of the stall [s] (`None`: to the end).
    pub stall_for_s: Option<f64>,
}

/// Most delay `delay-ms` accepts [ms].
pub const MAX_DELAY_MS: u64 = 10_000;

impl FaultSpec {
    /// Parses `item=value,…`; an error names the item and the rule it breaks.
    pub fn parse(text: &str) -> Result<Self, String> {
        let mut spec = FaultSpec::default();
        for item in text.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let (key, value) = item
                .split_once('=')
                .ok_or_else(|| format!("`{item}`: expected key=value (e.g. drop=0.05)"))?;
            let number = || -> Result<f64, String> {
                value
                    .trim()
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| format!("`{item}`: `{value}` is not a finite number"))
            };
            let probability = || -> Result<f64, String> {
                let p = number()?;
                if (0.0..=1.0).contains(&p) {
                    Ok(p)
                } else {
                    Err(format!("`{item}`: a probability must be 0…1"))
                }
            };
            let time = || -> Result<f64, String> {
                let t = number()?;
                if t >= 0.0 {
                    Ok(t)
                } else {
                    Err(format!("`{item}`: must be ≥ 0 s"))
                }
            };
            match key.trim() {
                "drop" => spec.drop = probability()?,
                "corrupt" => spec.corrupt = probability()?,
                "delay-ms" => {
                    spec.delay_ms = value
                        .trim()
                        .parse::<u64>()
                        .ok()
                        .filter(|d| *d <= MAX_DELAY_MS)
                        .ok_or_else(|| format!("`{item}`: expected whole milliseconds 0…{MAX_DELAY_MS}"))?;
                }
                "stall-at-s" => spec.stall_at_s = Some(time()?),
                "stall-for-s" => spec.stall_for_s = Some(time()?),
                other => {
                    return Err(format!(
                        "`{item}`: unknown fault `{other}` (known: drop, corrupt, delay-ms, stall-at-s, stall-for-s)"
                    ));
                }
            }
        }
        if spec.stall_for_s.is_some() && spec.stall_at_s.is_none() {
            return Err("`stall-for-s` needs `stall-at-s`".into());
        }
        Ok(spec)
    }

    /// Whether the sensor frames are stalled at plant time `time_s`.
    pub fn stalled(&self, time_s: f64) -> bool {
        match self.stall_at_s {
            Some(at) => time_s >= at && self.stall_for_s.is_none_or(|len| time_s < at + len),
            None => false,
        }
    }
}

/// What was injected.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct FaultCounts {
    /// Frames dropped.
    pub dropped: u64,
    /// Frames corrupted.
    pub corrupted: u64,
    /// Frames held back by a stall.
    pub stalled: u64,
}

/// Applies a [`FaultSpec`] to outgoing frames.
#[derive(Clone, Debug)]
pub struct FaultInjector {
    spec: FaultSpec,
    rng: Pcg64Mcg,
    counts: FaultCounts,
}

/// Offset of the fault stream from the episode's seed (the episode draws from the seed
/// itself, module docs of `valveless_env::scenario`).
const FAULT_STREAM: u64 = 0x6661_756c_7473_2121;

impl FaultInjector {
    /// An injector for `spec` drawing from the stream of `seed`.
    pub fn new(spec: FaultSpec, seed: u64) -> Self {
        Self {
            spec,
            rng: Pcg64Mcg::seed_from_u64(seed ^ FAULT_STREAM),
            counts: FaultCounts::default(),
        }
    }

    /// The spec.
    pub fn spec(&self) -> &FaultSpec {
        &self.spec
    }

    /// What was injected so far.
    pub fn counts(&self) -> &FaultCounts {
        &self.counts
    }

    /// The frame to send for `frame` at plant time `time_s` and its delay, or `None` if it is
    /// dropped or stalled.
    pub fn apply(&mut self, frame: &Frame, time_s: f64) -> Option<(Frame, Duration)> {
        if self.spec.stalled(time_s) {
            self.counts.stalled += 1;
            return None;
        }
        let (drop, corrupt): (f64, f64) = (self.rng.random(), self.rng.random());
        if drop < self.spec.drop {
            self.counts.dropped += 1;
            return None;
        }
        let mut out = *frame;
        if corrupt < self.spec.corrupt && out.len > 0 {
            let bit = self.rng.random_range(0..u32::from(out.len.min(8)) * 8);
            out.data[(bit / 8) as usize] ^= 1 << (bit % 8);
            self.counts.corrupted += 1;
        }
        Some((out, Duration::from_millis(self.spec.delay_ms)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_issue_example_parses() {
        let spec = FaultSpec::parse("drop=0.05,corrupt=0.01,delay-ms=30,stall-at-s=10").unwrap();
        assert_eq!(
            spec,
            FaultSpec {
                drop: 0.05,
                corrupt: 0.01,
                delay_ms: 30,
                stall_at_s: Some(10.0),
                stall_for_s: None,
            }
        );
        assert!(!spec.stalled(9.99) && spec.stalled(10.0) && spec.stalled(1e6));
        let resumed = FaultSpec::parse("stall-at-s=2,stall-for-s=0.5").unwrap();
        assert!(resumed.stalled(2.2) && !resumed.stalled(2.5));
        assert_eq!(FaultSpec::parse("").unwrap(), FaultSpec::default());
    }

    #[test]
    fn bad_items_are_refused_naming_the_item() {
        for (text, needle) in [
            ("drop=1.5", "`drop=1.5`: a probability must be 0…1"),
            ("drop=0.1,corupt=0.1", "`corupt=0.1`: unknown fault `corupt`"),
            ("delay-ms=2.5", "`delay-ms=2.5`: expected whole milliseconds"),
            ("stall-at-s=-1", "`stall-at-s=-1`: must be ≥ 0 s"),
            ("corrupt", "`corrupt`: expected key=value"),
            ("drop=nan", "`drop=nan`: `nan` is not a finite number"),
            ("stall-for-s=1", "needs `stall-at-s`"),
        ] {
            let e = FaultSpec::parse(text).unwrap_err();
            assert!(e.contains(needle), "{text}: {e}");
        }
    }

    fn frame(k: u8) -> Frame {
        Frame {
            id: 0x18FF_0081,
            len: 8,
            data: [k, 1, 2, 3, 4, 5, 6, 7],
        }
    }

    #[test]
    fn drops_and_corruptions_occur_at_their_rates_and_flip_one_bit() {
        let spec = FaultSpec::parse("drop=0.1,corrupt=0.2").unwrap();
        let mut f = FaultInjector::new(spec, 7);
        let n = 20_000;
        let mut sent = 0;
        for k in 0..n {
            if let Some((out, delay)) = f.apply(&frame(k as u8), 0.0) {
                sent += 1;
                assert_eq!(delay, Duration::ZERO);
                let flipped: u32 = out
                    .data
                    .iter()
                    .zip(frame(k as u8).data)
                    .map(|(a, b)| (a ^ b).count_ones())
                    .sum();
                assert!(flipped <= 1);
            }
        }
        let c = *f.counts();
        assert_eq!(sent as u64 + c.dropped, n);
        assert!((c.dropped as f64 / n as f64 - 0.1).abs() < 0.01, "{c:?}");
        assert!((c.corrupted as f64 / sent as f64 - 0.2).abs() < 0.015, "{c:?}");
    }

    #[test]
    fn a_seed_fixes_the_faults_and_another_seed_differs() {
        let spec = FaultSpec::parse("drop=0.3,corrupt=0.3").unwrap();
        let run = |seed| {
            let mut f = FaultInjector::new(spec, seed);
            (0..200).map(|k| f.apply(&frame(k), 0.0)).collect::<Vec<_>>()
        };
        assert_eq!(run(1), run(1));
        assert_ne!(run(1), run(2));
    }

    #[test]
    fn a_stall_holds_every_frame_back() {
        let mut f = FaultInjector::new(FaultSpec::parse("stall-at-s=1,delay-ms=30").unwrap(), 1);
        assert_eq!(f.apply(&frame(0), 0.5), Some((frame(0), Duration::from_millis(30))));
        assert_eq!(f.apply(&frame(1), 1.5), None);
        assert_eq!(f.counts().stalled, 1);
    }
}
