//! # valveless-env
//!
//! A simulation of the pump displacement-controlled single-rod cylinder circuit of the thesis
//! *Adaptive Control of Variable Displacement Pumps* (Fig. 4.1): a variable displacement pump
//! between the two lines of a vertical single-rod cylinder, a charge line at `P0` with check
//! valves (3a/3b), flow-control valves (4a/4b, the "virtual leakage"), relief valves (5a/5b) and
//! a 3-position 3-way shuttle valve that connects the lower-pressure line to the charge line.
//!
//! - [`params`]: physical parameters in SI; [`config`]: presets and their data files;
//! - [`plant`]: the equations of DESIGN §2.2 and their integrators (§2.6);
//! - [`sensors`]: noise, low-pass, quantization and delay (§2.4);
//! - [`reference`]: desired trajectories (Eq. 3.13 shaping);
//! - [`scenario`]: scenario files and seeded randomization (§2.5);
//! - [`env`]: one control period = ZOH command → plant → sensors, with energy accounting;
//! - [`observation`]: the observation and action table of learning agents (DESIGN §5);
//! - [`task`]: observation, action, reward and episode end for learning agents (DESIGN §4);
//! - [`base`]: a classical controller inside the task (the `vl` loop or a residual's base);
//! - [`info`]: the true state, energy account, reward terms and safety events of a step;
//! - [`vector`]: many tasks stepped in one call, in parallel (on its own worker threads).
//!
//! ```
//! use valveless_env::{config, plant::{Plant, Command}};
//! let params = config::preset("testbed").unwrap();
//! // Critical mass (Eq. 4.2) of the testbed: 53.4 kg of total moving mass.
//! assert!((params.critical_mass_kg() - 53.4).abs() < 0.1);
//! let mut plant = Plant::new(params, 0.25);
//! plant.advance(&Command::default(), 0.02);
//! ```

pub mod base;
pub mod config;
pub mod env;
pub mod error;
mod exp;
pub mod info;
pub mod observation;
pub mod params;
pub mod plant;
pub mod reference;
pub mod scenario;
pub mod sensors;
pub mod task;
pub mod units;
pub mod vector;
mod workers;

pub use error::{EnvError, Result};
