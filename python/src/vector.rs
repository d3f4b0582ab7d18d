//! `valveless._core.VecTask`: many environments stepped in one call ([`VecTask`]), with the GIL
//! released while the batch runs.
//!
//! **Threads and `fork`.** Each `VecTask` steps on `num_threads` threads (0 = one per core):
//! the calling thread and worker threads of its own (`valveless_env::vector`). A forked child
//! process inherits the batch but not its worker threads, so a `VecTask` built before
//! `os.fork()` would wait forever in the child. `step` checks the process id and raises
//! `RuntimeError` instead (batches that step on the calling thread — fewer than
//! `PARALLEL_MIN_BATCH` environments or one thread — keep working). Build vector environments
//! inside the worker process (SB3's `SubprocVecEnv` and gymnasium's `AsyncVectorEnv` call their
//! env functions there), or use the spawn start method.

use numpy::ndarray::Array2;
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2, PyReadwriteArray1, PyReadwriteArray2, PyUntypedArrayMethods,
};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::{Arc, OnceLock};
use valveless_env::EnvError;
use valveless_env::scenario::Scenario;
use valveless_env::task::ObservationField;
use valveless_env::vector::{AutoReset, BatchOutput, PARALLEL_MIN_BATCH, VecTask};

use crate::errors::{InvalidInputError, guard, guard_py};
use crate::{info, inputs, layout};

/// Most environments one batch may hold: more than a CPU batch steps usefully, and a bound that
/// keeps a mistyped count from allocating the machine away.
pub const MAX_NUM_ENVS: usize = 65_536;

/// Most control periods a batch's episodes may hold together (environments × periods per
/// episode): each task keeps its episode's reference samples, about 24 bytes a period, so the
/// bound is about 2.4 GB.
pub const MAX_BATCH_PERIODS: usize = 100_000_000;

/// Most threads a batch may start (0 = one per core): beyond the cores they only wait.
pub const MAX_NUM_THREADS: usize = 1024;

/// Refuses batch sizes that would exhaust memory or threads (the limits above), before anything
/// is allocated; the message names the argument, its value and the limit.
fn check_sizes(scenario: &Scenario, num_envs: usize, num_threads: usize) -> PyResult<()> {
    let invalid = |field: &str, value: usize, rule: String| {
        Err(InvalidInputError::new_err(format!(
            "invalid input `{field}` = {value}: {rule}"
        )))
    };
    if num_envs > MAX_NUM_ENVS {
        return invalid("num_envs", num_envs, format!("must be ≤ {MAX_NUM_ENVS}"));
    }
    if num_threads > MAX_NUM_THREADS {
        return invalid(
            "num_threads",
            num_threads,
            format!("must be ≤ {MAX_NUM_THREADS} (0 = one per core)"),
        );
    }
    let periods = (scenario.duration_s * scenario.control_rate_hz).round() as usize;
    if num_envs.saturating_mul(periods) > MAX_BATCH_PERIODS {
        return invalid(
            "num_envs",
            num_envs,
            format!(
                "{num_envs} environments × {periods} periods per episode is more than the {MAX_BATCH_PERIODS} \
                 reference samples a batch may hold: fewer environments or shorter episodes"
            ),
        );
    }
    Ok(())
}

/// A batch of tasks on one scenario and configuration, stepped in parallel (DESIGN §4).
#[pyclass(module = "valveless._core", name = "VecTask")]
pub struct PyVecTask {
    inner: VecTask,
    fields: Vec<ObservationField>,
    autoreset: AutoReset,
    num_threads: usize,
    pid: u32,
    /// The dicts `info` copies, without and with masks (made at the first call).
    info_templates: [OnceLock<Arc<info::BatchTemplate>>; 2],
    /// The infos `step_with_info` returned last, released during the next step: when the
    /// caller has dropped them by then, freeing their 40 Python objects overlaps the workers'
    /// stepping instead of following the step in the caller's loop.
    retired_info: Option<Py<PyDict>>,
}

/// The step outputs as owned buffers (filled without the GIL).
struct Outputs {
    observations: Vec<f32>,
    rewards: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    final_observations: Vec<f32>,
}

impl PyVecTask {
    fn check_shape(&self, name: &str, shape: &[usize], expected: &[usize]) -> PyResult<()> {
        if shape == expected {
            Ok(())
        } else {
            Err(InvalidInputError::new_err(format!(
                "invalid input `{name}`: shape {shape:?}, expected {expected:?} (num_envs, size)"
            )))
        }
    }

    fn check_index(&self, index: usize) -> PyResult<()> {
        if index < self.inner.num_envs() {
            Ok(())
        } else {
            Err(crate::errors::to_py(EnvError::InvalidInput {
                field: "index",
                value: index as f64,
                reason: "no such environment",
            }))
        }
    }

    /// Refuses to wait on a thread pool that a `fork` left without threads (module docs).
    fn check_process(&self) -> PyResult<()> {
        let parallel = self.inner.num_envs() >= PARALLEL_MIN_BATCH && self.num_threads != 1;
        if parallel && std::process::id() != self.pid {
            return Err(PyRuntimeError::new_err(
                "this VecTask was built before os.fork(): its thread pool has no threads in the child \
                 process. Build the vector environment inside the worker process (SubprocVecEnv and \
                 AsyncVectorEnv env functions run there), use the 'spawn' start method, or num_threads=1",
            ));
        }
        Ok(())
    }

    /// Steps the batch into the given slices, without the GIL, running `meanwhile` on this
    /// thread while the other workers step ([`VecTask::step_with`]).
    fn step_slices(
        &mut self,
        py: Python<'_>,
        actions: &[f32],
        out: BatchOutput<'_>,
        meanwhile: impl FnOnce() + Send,
    ) -> PyResult<()> {
        self.check_process()?;
        let inner = &mut self.inner;
        let outcome = py.detach(|| {
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                inner.step_with(actions, out, meanwhile)
            }))
        });
        guard(|| match outcome {
            Ok(result) => result,
            Err(payload) => std::panic::resume_unwind(payload),
        })
    }

    /// The template of the batch's infos, with or without masks (made at the first call).
    fn info_template(&self, py: Python<'_>, masks: bool) -> PyResult<Arc<info::BatchTemplate>> {
        let template = &self.info_templates[usize::from(masks)];
        if let Some(t) = template.get() {
            return Ok(Arc::clone(t));
        }
        let made = Arc::new(info::BatchTemplate::new(py, self.inner.num_envs(), masks)?);
        Ok(Arc::clone(template.get_or_init(|| made)))
    }

    /// `step` with fresh output arrays, running `meanwhile` while the other workers step.
    fn step_arrays<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'_, f32>,
        meanwhile: impl FnOnce() + Send,
    ) -> PyResult<StepArrays<'py>> {
        let (n, o, a) = (
            self.inner.num_envs(),
            self.inner.observation_size(),
            self.inner.action_size(),
        );
        self.check_shape("actions", actions.shape(), &[n, a])?;
        let actions = actions_of(&actions);
        let mut out = Outputs {
            observations: vec![0.0; n * o],
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            final_observations: vec![0.0; n * o],
        };
        self.step_slices(
            py,
            &actions,
            BatchOutput {
                observations: &mut out.observations,
                rewards: &mut out.rewards,
                terminated: &mut out.terminated,
                truncated: &mut out.truncated,
                final_observations: &mut out.final_observations,
            },
            meanwhile,
        )?;
        let matrix = |v: Vec<f32>| {
            Array2::from_shape_vec((n, o), v)
                .expect("n × o entries")
                .into_pyarray(py)
        };
        Ok((
            matrix(out.observations),
            PyArray1::from_vec(py, out.rewards),
            PyArray1::from_vec(py, out.terminated),
            PyArray1::from_vec(py, out.truncated),
            matrix(out.final_observations),
        ))
    }
}

/// `(observations, rewards, terminated, truncated, final_observations)` of a step.
type StepArrays<'py> = (
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray2<f32>>,
);

/// [`StepArrays`] and the step's infos.
type StepArraysWithInfo<'py> = (
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyDict>,
);

fn actions_of(actions: &PyReadonlyArray2<'_, f32>) -> Vec<f32> {
    match actions.as_slice() {
        Ok(s) => s.to_vec(),
        Err(_) => actions.as_array().iter().copied().collect(),
    }
}

#[pymethods]
impl PyVecTask {
    /// `len(seeds)` tasks, task i first seeded with `seeds[i]` (at most `MAX_NUM_ENVS`, and
    /// at most `MAX_BATCH_PERIODS` control periods in all the episodes together).
    ///
    /// `autoreset`: `"next-step"` (gymnasium's default: the step after an episode ends resets
    /// that environment, ignores its action and returns reward 0) or `"same-step"` (it resets
    /// within the step that ended it; the last observation goes to `final_obs`).
    /// `num_threads`: threads of this batch's pool (0 = one per core, at most
    /// `MAX_NUM_THREADS`).
    #[new]
    #[pyo3(signature = (scenario=None, *, seeds, suite=None, preset=None, control_rate_hz=None, config=None, autoreset="next-step", num_threads=0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        scenario: Option<&Bound<'_, PyAny>>,
        seeds: Vec<u64>,
        suite: Option<&str>,
        preset: Option<&str>,
        control_rate_hz: Option<f64>,
        config: Option<&str>,
        autoreset: &str,
        num_threads: usize,
    ) -> PyResult<Self> {
        let autoreset = match autoreset {
            "next-step" => AutoReset::NextStep,
            "same-step" => AutoReset::SameStep,
            other => {
                return Err(InvalidInputError::new_err(format!(
                    "invalid input `autoreset` = {other:?}: expected \"next-step\" or \"same-step\""
                )));
            }
        };
        let scenario = inputs::scenario(py, scenario, suite, preset, control_rate_hz)?;
        check_sizes(&scenario, seeds.len(), num_threads)?;
        let config = inputs::task_config(config)?;
        let inner = py.detach(|| {
            std::panic::catch_unwind(|| {
                let bases = &valveless_controllers::base_factory;
                VecTask::with_bases(&scenario, config, &seeds, autoreset, num_threads, bases)
            })
        });
        let inner = guard(|| inner.unwrap_or_else(|payload| std::panic::resume_unwind(payload)))?;
        Ok(Self {
            fields: inner.tasks()[0].observation_fields(),
            inner,
            autoreset,
            num_threads,
            pid: std::process::id(),
            info_templates: Default::default(),
            retired_info: None,
        })
    }

    /// Resets every environment (task i's seed stream restarting at `seeds[i]` if given) and
    /// returns the first observations, shape `(num_envs, observation_size)`.
    #[pyo3(signature = (seeds=None))]
    fn reset<'py>(&mut self, py: Python<'py>, seeds: Option<Vec<u64>>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let (n, o) = (self.inner.num_envs(), self.inner.observation_size());
        let mut obs = vec![0.0f32; n * o];
        let inner = &mut self.inner;
        guard(|| inner.reset(seeds.as_deref(), &mut obs))?;
        Ok(Array2::from_shape_vec((n, o), obs)
            .expect("n × o entries")
            .into_pyarray(py))
    }

    /// The current observations, shape `(num_envs, observation_size)`.
    fn observe<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        let o = self.inner.observation_size();
        let mut obs = vec![0.0f32; self.inner.num_envs() * o];
        for (task, row) in self.inner.tasks().iter().zip(obs.chunks_mut(o)) {
            task.observe(row);
        }
        Array2::from_shape_vec((self.inner.num_envs(), o), obs)
            .expect("n × o entries")
            .into_pyarray(py)
    }

    /// Steps every environment with its row of `actions` (float32, `(num_envs, action_size)`);
    /// returns `(observations, rewards, terminated, truncated, final_observations)` as new
    /// arrays. `final_observations` rows are meaningful only where an episode ended in this step
    /// in same-step mode (zeros elsewhere).
    fn step<'py>(&mut self, py: Python<'py>, actions: PyReadonlyArray2<'_, f32>) -> PyResult<StepArrays<'py>> {
        self.step_arrays(py, actions, || ())
    }

    /// `step`, returning the infos after the step as a sixth element (as `info(masks)` would).
    /// Faster than `step` then `info`: the info's arrays and dicts are made while the other
    /// workers step.
    #[pyo3(signature = (actions, masks=true))]
    fn step_with_info<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'_, f32>,
        masks: bool,
    ) -> PyResult<StepArraysWithInfo<'py>> {
        let template = self.info_template(py, masks)?;
        let n = self.inner.num_envs();
        let mut frame = None;
        let mut retired = self.retired_info.take();
        let (obs, rewards, terminated, truncated, final_obs) = self.step_arrays(py, actions, || {
            frame = Some(Python::attach(|py| {
                drop(retired.take());
                info::BatchFrame::new(py, &template, n)
            }));
        })?;
        // A step that succeeded ran `meanwhile`.
        let frame = frame.ok_or_else(|| PyRuntimeError::new_err("the step made no info frame"))??;
        let infos = guard_py(|| frame.fill(py, self.inner.infos()))?;
        self.retired_info = Some(infos.clone().unbind());
        Ok((obs, rewards, terminated, truncated, final_obs, infos))
    }

    /// `step` writing into preallocated C-contiguous arrays (no allocation per step):
    /// observations and final_observations float32 `(num_envs, observation_size)`, rewards
    /// float64 `(num_envs,)`, terminated and truncated bool `(num_envs,)`. Rows of
    /// `final_observations` are written only where an episode ended (same-step mode).
    #[allow(clippy::too_many_arguments)]
    fn step_into(
        &mut self,
        py: Python<'_>,
        actions: PyReadonlyArray2<'_, f32>,
        mut observations: PyReadwriteArray2<'_, f32>,
        mut rewards: PyReadwriteArray1<'_, f64>,
        mut terminated: PyReadwriteArray1<'_, bool>,
        mut truncated: PyReadwriteArray1<'_, bool>,
        mut final_observations: PyReadwriteArray2<'_, f32>,
    ) -> PyResult<()> {
        let (n, o, a) = (
            self.inner.num_envs(),
            self.inner.observation_size(),
            self.inner.action_size(),
        );
        self.check_shape("actions", actions.shape(), &[n, a])?;
        self.check_shape("observations", observations.shape(), &[n, o])?;
        self.check_shape("final_observations", final_observations.shape(), &[n, o])?;
        self.check_shape("rewards", rewards.shape(), &[n])?;
        self.check_shape("terminated", terminated.shape(), &[n])?;
        self.check_shape("truncated", truncated.shape(), &[n])?;
        let actions = actions_of(&actions);
        let contiguous =
            |name: &str| InvalidInputError::new_err(format!("invalid input `{name}`: must be a C-contiguous array"));
        let out = BatchOutput {
            observations: observations.as_slice_mut().map_err(|_| contiguous("observations"))?,
            rewards: rewards.as_slice_mut().map_err(|_| contiguous("rewards"))?,
            terminated: terminated.as_slice_mut().map_err(|_| contiguous("terminated"))?,
            truncated: truncated.as_slice_mut().map_err(|_| contiguous("truncated"))?,
            final_observations: final_observations
                .as_slice_mut()
                .map_err(|_| contiguous("final_observations"))?,
        };
        self.step_slices(py, &actions, out, || ())
    }

    /// Infos of every environment in gymnasium's vector format (arrays with one entry per
    /// environment; with `masks`, each key paired with an all-true `_key` array).
    #[pyo3(signature = (masks=true))]
    fn info<'py>(&self, py: Python<'py>, masks: bool) -> PyResult<Bound<'py, PyDict>> {
        let template = self.info_template(py, masks)?;
        guard_py(|| info::batch(py, self.inner.infos(), &template))
    }

    /// In same-step mode: the `info` of environment `index`'s episode as it ended in the last
    /// step (true state, energy account, safety events, reward terms of its final period), or
    /// `None` if it did not end then.
    fn final_info<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.check_index(index)?;
        match self.inner.final_info(index) {
            Some(ended) => guard_py(|| info::single(py, ended)).map(Some),
            None => Ok(None),
        }
    }

    /// The drawn episode of environment `index`, as a dict.
    fn episode<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyAny>> {
        self.check_index(index)?;
        layout::to_python(py, self.inner.tasks()[index].env().episode())
    }

    /// The task options in effect, as a dict (`TaskConfig`).
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        layout::to_python(py, self.inner.tasks()[0].config())
    }

    /// Number of environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.inner.num_envs()
    }

    /// Threads asked for (0 = one per core).
    #[getter]
    fn num_threads(&self) -> usize {
        self.num_threads
    }

    /// `"next-step"` or `"same-step"`.
    #[getter]
    fn autoreset(&self) -> &'static str {
        match self.autoreset {
            AutoReset::NextStep => "next-step",
            AutoReset::SameStep => "same-step",
        }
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

    /// Entries per observation row.
    #[getter]
    fn observation_size(&self) -> usize {
        self.inner.observation_size()
    }

    /// Entries per action row.
    #[getter]
    fn action_size(&self) -> usize {
        self.inner.action_size()
    }

    /// Control periods per episode.
    #[getter]
    fn max_episode_steps(&self) -> usize {
        self.inner.tasks()[0].max_episode_steps()
    }

    /// Control period [s].
    #[getter]
    fn control_period_s(&self) -> f64 {
        self.inner.tasks()[0].env().period_s()
    }

    fn __len__(&self) -> usize {
        self.inner.num_envs()
    }

    fn __repr__(&self) -> String {
        format!(
            "VecTask(num_envs={}, observation_size={}, action_size={}, autoreset={:?}, num_threads={})",
            self.inner.num_envs(),
            self.inner.observation_size(),
            self.inner.action_size(),
            self.autoreset(),
            self.num_threads
        )
    }
}
