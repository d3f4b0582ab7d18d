//! `valveless._core.Task`: one environment ([`Task`]) for Python.
//!
//! It also records what is needed to rebuild its exact state elsewhere (for pickling): the last
//! explicit seed, the number of unseeded resets since, and the actions of the current episode.
//! Replaying them on a task built from the same arguments gives a bitwise identical state,
//! because every draw comes from those seeds (DESIGN §2.5).

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use valveless_env::info::StepInfo;
use valveless_env::task::{ObservationField, Task};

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
    /// Actions of the current episode, row after row.
    actions: Vec<f32>,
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

    fn step_inner(&mut self, action: &[f32]) -> PyResult<(f64, bool, bool)> {
        let task = &mut self.task;
        let t = guard(|| task.step(action))?;
        self.actions.extend_from_slice(action);
        Ok((t.reward, t.terminated, t.truncated))
    }

    fn reset_inner(&mut self, seed: Option<u64>) -> PyResult<()> {
        let task = &mut self.task;
        guard(|| task.reset(seed))?;
        match seed {
            Some(s) => (self.seed, self.resets) = (s, 0),
            None => self.resets += 1,
        }
        self.actions.clear();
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
    /// Builds the task; the first episode is drawn from `seed`.
    ///
    /// `scenario`: a built-in name, a path to a scenario `.toml` or a dict of its content;
    /// `preset`: a built-in preset replacing the scenario's plant; `control_rate_hz`: replaces
    /// the scenario's rate; `config`: the task options (`TaskConfig`) as a JSON string.
    #[new]
    #[pyo3(signature = (scenario=None, *, preset=None, control_rate_hz=None, config=None, seed=0))]
    fn new(
        py: Python<'_>,
        scenario: Option<&Bound<'_, PyAny>>,
        preset: Option<&str>,
        control_rate_hz: Option<f64>,
        config: Option<&str>,
        seed: u64,
    ) -> PyResult<Self> {
        let scenario = inputs::scenario(py, scenario, preset, control_rate_hz)?;
        let config = inputs::task_config(config)?;
        let task = guard(|| Task::new(scenario, config, seed))?;
        Ok(Self {
            fields: task.observation_fields(),
            task,
            seed,
            resets: 0,
            actions: Vec::new(),
        })
    }

    /// Starts a new episode: with a seed the episode-seed stream restarts from it, without one
    /// it continues (a seeded sequence of episodes is reproducible).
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
        let action = entries(&action);
        self.step_inner(&action)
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
        let action = entries(&action);
        let (reward, terminated, truncated) = self.step_inner(&action)?;
        let info = if with_info { Some(self.info(py)?) } else { None };
        Ok((self.observation(py), reward, terminated, truncated, info))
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
    fn observation_units(&self) -> Vec<&'static str> {
        layout::units(&self.fields)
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

    /// `(seed, resets, actions)`: replaying them with `restore` on a task built from the same
    /// arguments reproduces the current state exactly.
    fn replay_state<'py>(&self, py: Python<'py>) -> PyResult<(u64, u64, Bound<'py, PyArray2<f32>>)> {
        let n = self.task.config().action_size();
        let actions = PyArray1::from_slice(py, &self.actions).reshape([self.actions.len() / n, n])?;
        Ok((self.seed, self.resets, actions))
    }

    /// Replays a `replay_state`: reset with `seed`, `resets` unseeded resets, then the actions.
    fn restore(&mut self, seed: u64, resets: u64, actions: PyReadonlyArray2<'_, f32>) -> PyResult<()> {
        self.reset_inner(Some(seed))?;
        for _ in 0..resets {
            self.reset_inner(None)?;
        }
        let actions = actions.as_array();
        for row in actions.rows() {
            let row = row.to_vec();
            self.step_inner(&row)?;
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
