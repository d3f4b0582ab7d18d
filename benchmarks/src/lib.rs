//! # valveless-bench
//!
//! Closed-loop episodes, the criteria that judge them, the thesis reproductions and the
//! `valveless` command line (DESIGN §6).
//!
//! - [`bench`]: running a suite in parallel, scoring and ranking (the leaderboard);
//! - [`statistics`]: the leaderboard's confidence intervals, IQM and probability of improvement;
//! - [`runner`]: one episode of a controller on an environment, recorded as a [`trace::Trace`];
//! - [`criteria`]: the documented oscillation and energy-efficiency criteria of Tables 5.2/5.3;
//! - [`metrics`]: the benchmark metrics of DESIGN §6, defined once;
//! - [`report`]: the static report site of results files (`valveless report`);
//! - [`reproduce`]: the reproductions `table-5.2` and `table-5.3`;
//! - [`suite`]: benchmark suites as versioned data files;
//! - [`plot`]: SVG plots (time series and the pressure plane);
//! - [`export`]: an episode's trace as CSV or JSON (`valveless show --csv/--json`);
//! - [`identify`]: a rig's parameters from a recorded run (`valveless identify`);
//! - [`output`]: writing output files atomically;
//! - [`error`]: the crate's one error type, [`BenchError`].

pub mod bench;
pub mod criteria;
pub mod error;
pub mod export;
pub mod identify;
pub mod metrics;
pub mod output;
pub mod plot;
pub mod regions;
pub mod report;
pub mod reproduce;
pub mod runner;
pub mod statistics;
pub mod suite;
pub mod trace;

pub use error::BenchError;

/// The guide to writing a controller (`docs/controllers.md`): its examples run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../../docs/controllers.md")]
pub struct ControllerGuide;
