//! `valveless._core.Task`: one environment ([`Task`]) for Python.
//!
//! It also records what is needed to rebuild its exact state elsewhere (for pickling): the last
//! explicit seed, the number of unseeded resets since, and the steps (actions or commands) of the
//! current episode.
//! Replaying them on a task built from the same arguments gives a bitwise identical state,
//! because every draw comes from those seeds (DESIGN §2.5).

use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use valveless_env::info::StepInfo;
use valveless_env::plant::Command;
use valveless_env::task::{ObservationField, Task, Transition};

use crate::errors::{guard, guard_py};
use crate::{info, inputs, layout};

/// One tracking task on a scenario: observation, action, reward and episode end (DESIGN §4).
#[pyclass(module = "valveless._core", name = "Task")]
pub struct PyTask {
    task: Task,
    fields: Vec<ObservationField>,
    /// The seed of the last explicit reset (or of the constructor).
    seed: u64,
    /// Resets without a seed since then.
    resets: u64,
    /// Steps of the current episode.
    steps: Vec<Taken>,
}

/// One step as it was asked for, to replay it the same way.
#[derive(Clone, Debug)]
enum Taken {
    Action(Vec<f32>),
    Command(Command),
}

/// `valveless._core.Command`: a physical command applied as is — pump solenoid current [mA]
/// and the two flow-control valve openings [0, 1] — what a classical controller answers.
#[pyclass(module = "valveless._core", name = "Command", frozen, eq, from_py_object)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PyCommand(pub Command);

#[pymethods]
impl PyCommand {
    /// A command; the valves default to closed.
    #[new]
    #[pyo3(signature = (pump_current_ma, valve_a=0.0, valve_b=0.0))]
    fn new(pump_current_ma: f64, valve_a: f64, valve_b: f64) -> Self {
        Self(Command {
            pump_current_ma,
            valve_a,
            valve_b,
        })
    }

    /// Pump solenoid current [mA].
    #[getter]
    fn pump_current_ma(&self) -> f64 {
        self.0.pump_current_ma
    }

    /// Opening of flow-control valve 4a, 0…1.
    #[getter]
    fn valve_a(&self) -> f64 {
        self.0.valve_a
    }

    /// Opening of flow-control valve 4b, 0…1.
    #[getter]
    fn valve_b(&self) -> f64 {
        self.0.valve_b
    }

    fn __repr__(&self) -> String {
        format!(
            "Command(pump_current_ma={:?}, valve_a={:?}, valve_b={:?})",
            self.0.pump_current_ma, self.0.valve_a, self.0.valve_b
        )
    }

    fn __getnewargs__(&self) -> (f64, f64, f64) {
        (self.0.pump_current_ma, self.0.valve_a, self.0.valve_b)
    }
}

/// The entries of a 1-D float32 array (copied only if it is not contiguous).
pub fn entries(action: &PyReadonlyArray1<'_, f32>) -> Vec<f32> {
    match action.as_slice() {
        Ok(s) => s.to_vec(),
        Err(_) => action.as_array().to_vec(),
    }
}

impl PyTask {
    /// The Rust task (for the controllers' binding).
    pub(crate) fn inner(&self) -> &Task {
        &self.task
    }

    fn step_inner(&mut self, taken: Taken) -> PyResult<(f64, bool, bool)> {
        let task = &mut self.task;
        let t: Transition = guard(|| match &taken {
            Taken::Action(action) => task.step(action),
            Taken::Command(command) => task.step_command(command),
        })?;
        self.steps.push(taken);
        Ok((t.reward, t.terminated, t.truncated))
    }

    fn reset_inner(&mut self, seed: Option<u64>) -> PyResult<()> {
        let task = &mut self.task;
        guard(|| task.reset(seed))?;
        match seed {
            Some(s) => (self.seed, self.resets) = (s, 0),
            None => self.resets += 1,
        }
        self.steps.clear();
        Ok(())
    }

    fn observation<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        let mut obs = vec![0.0f32; self.task.observation_size()];
        self.task.observe(&mut obs);
        PyArray1::from_vec(py, obs)
    }
}

#[pymethods]
impl PyTask {
    /// Builds the task; the first episode is the one the benchmark draws for `seed`.
    ///
    /// `scenario`: a built-in name, a path to a scenario `.toml` or a dict of its content, or
    /// with `suite` (a built-in suite name or a suite file) the name of one of the suite's
    /// scenarios; `preset`: a built-in preset replacing the scenario's plant;
    /// `control_rate_hz`: replaces the scenario's rate; `config`: the task options
    /// (`TaskConfig`) as a JSON string.
    #[new]
    #[pyo3(signature = (scenario=None, *, suite=None, preset=None, control_rate_hz=None, config=None, seed=0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        scenario: Option<&Bound<'_, PyAny>>,
        suite: Option<&str>,
        preset: Option<&str>,
        control_rate_hz: Option<f64>,
        config: Option<&str>,
        seed: u64,
    ) -> PyResult<Self> {
        let scenario = inputs::scenario(py, scenario, suite, preset, control_rate_hz)?;
        let config = inputs::task_config(config)?;
        let task = guard(|| Task::with_bases(scenario, config, seed, &valveless_controllers::base_factory))?;
        Ok(Self {
            fields: task.observation_fields(),
            task,
            seed,
            resets: 0,
            steps: Vec::new(),
        })
    }

    /// Starts a new episode: with a seed the benchmark's episode for that seed (and the
    /// episode-seed stream restarts from it), without one the next episode of the stream.
    #[pyo3(signature = (seed=None))]
    fn reset(&mut self, seed: Option<u64>) -> PyResult<()> {
        self.reset_inner(seed)
    }

    /// The current observation (float32, normalized; layout: `observation_names`).
    fn observe<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        self.observation(py)
    }

    /// Runs one control period; returns `(reward, terminated, truncated)`.
    fn step(&mut self, action: PyReadonlyArray1<'_, f32>) -> PyResult<(f64, bool, bool)> {
        self.step_inner(Taken::Action(entries(&action)))
    }

    /// `step`, then the new observation and (with `with_info`) the info, in one call:
    /// `(observation, reward, terminated, truncated, info or None)`.
    #[pyo3(signature = (action, with_info=true))]
    #[allow(clippy::type_complexity)]
    fn transition<'py>(
        &mut self,
        py: Python<'py>,
        action: PyReadonlyArray1<'_, f32>,
        with_info: bool,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, f64, bool, bool, Option<Bound<'py, PyDict>>)> {
        let (reward, terminated, truncated) = self.step_inner(Taken::Action(entries(&action)))?;
        let info = if with_info { Some(self.info(py)?) } else { None };
        Ok((self.observation(py), reward, terminated, truncated, info))
    }

    /// `transition` with a `Command` applied as is (valves included whatever the action size);
    /// the observation's previous action records the action that asks for it.
    #[pyo3(signature = (command, with_info=true))]
    #[allow(clippy::type_complexity)]
    fn transition_command<'py>(
        &mut self,
        py: Python<'py>,
        command: PyCommand,
        with_info: bool,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, f64, bool, bool, Option<Bound<'py, PyDict>>)> {
        let (reward, terminated, truncated) = self.step_inner(Taken::Command(command.0))?;
        let info = if with_info { Some(self.info(py)?) } else { None };
        Ok((self.observation(py), reward, terminated, truncated, info))
    }

    /// The action (float32, clamped) that asks for `command` under this task's action mapping
    /// (valve openings dropped without valve actions; with a base, for what `command` adds to
    /// the base's command of this period).
    fn action_of<'py>(&self, py: Python<'py>, command: PyCommand) -> Bound<'py, PyArray1<f32>> {
        let action = self.task.action_of(&command.0);
        let size = self.task.config().action_size();
        PyArray1::from_iter(py, action[..size].iter().map(|&a| a as f32))
    }

    /// True state, energy account, reward terms and safety events of the last step.
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        guard_py(|| info::single(py, &StepInfo::of(&self.task)))
    }

    /// The drawn episode (true and nominal parameters, reference, schedules, seeds) as a dict.
    fn episode<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        layout::to_python(py, self.task.env().episode())
    }

    /// The task options in effect, as a dict (`TaskConfig`).
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        layout::to_python(py, self.task.config())
    }

    /// Observation entry names, in order.
    #[getter]
    fn observation_names(&self) -> Vec<String> {
        layout::names(&self.fields)
    }

    /// SI unit of each observation entry's physical value.
    #[getter]
    fn observation_units(&self) -> Vec<String> {
        layout::units(&self.fields)
    }

    /// Normalized lower bounds of the entries (generous physical limits).
    #[getter]
    fn observation_lows(&self) -> Vec<f64> {
        layout::lows(&self.fields)
    }

    /// Normalized upper bounds of the entries (generous physical limits).
    #[getter]
    fn observation_highs(&self) -> Vec<f64> {
        layout::highs(&self.fields)
    }

    /// Offsets: observation = (value − offset) / scale.
    #[getter]
    fn observation_offsets(&self) -> Vec<f64> {
        self.fields.iter().map(|f| f.offset).collect()
    }

    /// Scales: observation = (value − offset) / scale.
    #[getter]
    fn observation_scales(&self) -> Vec<f64> {
        self.fields.iter().map(|f| f.scale).collect()
    }

    /// Entries per observation.
    #[getter]
    fn observation_size(&self) -> usize {
        self.task.observation_size()
    }

    /// Entries per action (1: pump; 3: pump, valve a, valve b).
    #[getter]
    fn action_size(&self) -> usize {
        self.task.config().action_size()
    }

    /// Control periods per episode (the scenario's duration × control rate).
    #[getter]
    fn max_episode_steps(&self) -> usize {
        self.task.max_episode_steps()
    }

    /// Control period [s].
    #[getter]
    fn control_period_s(&self) -> f64 {
        self.task.env().period_s()
    }

    /// Whether the episode has ended (terminated or truncated).
    #[getter]
    fn is_done(&self) -> bool {
        self.task.is_done()
    }

    /// `(seed, resets, steps)`: replaying them with `restore` on a task built from the same
    /// arguments reproduces the current state exactly. A step is a float32 action array or a
    /// `Command`.
    fn replay_state<'py>(&self, py: Python<'py>) -> PyResult<(u64, u64, Vec<Bound<'py, PyAny>>)> {
        let steps = self
            .steps
            .iter()
            .map(|taken| match taken {
                Taken::Action(a) => Ok(PyArray1::from_slice(py, a).into_any()),
                Taken::Command(c) => Ok(Bound::new(py, PyCommand(*c))?.into_any()),
            })
            .collect::<PyResult<_>>()?;
        Ok((self.seed, self.resets, steps))
    }

    /// Replays a `replay_state`: reset with `seed`, `resets` unseeded resets, then the steps.
    fn restore(&mut self, seed: u64, resets: u64, steps: Vec<Bound<'_, PyAny>>) -> PyResult<()> {
        self.reset_inner(Some(seed))?;
        for _ in 0..resets {
            self.reset_inner(None)?;
        }
        for step in steps {
            let taken = match step.extract::<PyCommand>() {
                Ok(c) => Taken::Command(c.0),
                Err(_) => Taken::Action(entries(&step.extract::<PyReadonlyArray1<'_, f32>>()?)),
            };
            self.step_inner(taken)?;
        }
        Ok(())
    }

    fn __repr__(&self) -> String {
        let e = self.task.env().episode();
        format!(
            "Task(observation_size={}, action_size={}, max_episode_steps={}, control_rate_hz={}, episode_seed={})",
            self.task.observation_size(),
            self.task.config().action_size(),
            self.task.max_episode_steps(),
            e.control_rate_hz,
            e.seed
        )
    }
}
