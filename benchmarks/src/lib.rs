//! # valveless-bench
//!
//! Closed-loop episodes, the criteria that judge them, the thesis reproductions and the
//! `valveless` command line (DESIGN §6).
//!
//! - [`runner`]: one episode of a controller on an environment, recorded as a [`trace::Trace`];
//! - [`criteria`]: the documented oscillation and energy-efficiency criteria of Tables 5.2/5.3;
//! - [`reproduce`]: the reproductions `table-5.2` and `table-5.3`;
//! - [`plot`]: SVG plots (time series and the pressure plane).

pub mod criteria;
pub mod plot;
pub mod reproduce;
pub mod runner;
pub mod trace;
