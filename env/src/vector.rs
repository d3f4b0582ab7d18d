//! Many [`Task`]s stepped in one call (DESIGN §4: the Rust-batched vector environment).
//!
//! Environments are independent, so a batch of at least [`PARALLEL_MIN_BATCH`] environments
//! is split over the calling thread and the batch's worker threads (`workers.rs`); every
//! environment owns its seeds and noise streams, which makes results bitwise identical for any
//! thread count. Finished episodes reset automatically by one of gymnasium's two rules
//! ([`AutoReset`]).
//!
//! The calling thread steps a part of the batch itself, instead of handing the whole batch to a
//! sleeping worker and sleeping until it is done (two thread wake-ups per step, which cost a
//! quarter of the 2-thread speed-up at 64 environments); its share follows the workers' finish
//! times (`CallerShare`). Each batch has its own workers, so it steps alike from any thread.

use crate::base::{BaseFactory, no_base_controllers};
use crate::error::{EnvError, Result};
use crate::info::StepInfo;
use crate::scenario::Scenario;
use crate::task::{Task, TaskConfig};
use crate::workers::Workers;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, PoisonError};
use std::time::Instant;

/// Below this many environments the batch steps on the calling thread.
pub const PARALLEL_MIN_BATCH: usize = 8;

/// What happens to an environment whose episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AutoReset {
    /// gymnasium's `NEXT_STEP`: the step after the end resets it, ignores its action and
    /// reports the first observation with reward 0.
    NextStep,
    /// gymnasium's `SAME_STEP` (and SB3's rule): it resets within the step that ended it; the
    /// last observation of the ended episode goes to the `final_observations` buffer.
    SameStep,
}

/// Output buffers of [`VecTask::step`], each with one row per environment.
pub struct BatchOutput<'a> {
    /// Observations, `num_envs × observation_size`.
    pub observations: &'a mut [f32],
    /// Rewards.
    pub rewards: &'a mut [f64],
    /// Terminated flags (safety events).
    pub terminated: &'a mut [bool],
    /// Truncated flags (duration reached).
    pub truncated: &'a mut [bool],
    /// With [`AutoReset::SameStep`]: the last observation of an episode that ended in this step
    /// (rows of other environments are left untouched). `num_envs × observation_size`.
    pub final_observations: &'a mut [f32],
}

/// A batch of tasks on one scenario and configuration.
pub struct VecTask {
    tasks: Vec<Task>,
    /// With [`AutoReset::SameStep`]: the info of an episode that ended in the last step, taken
    /// before the reset; `None` for the others.
    final_infos: Vec<Option<StepInfo>>,
    pending_reset: Vec<bool>,
    /// Every task's info after the last step or reset, taken where it stepped ([`crate::info`]).
    infos: Vec<StepInfo>,
    autoreset: AutoReset,
    workers: Workers,
    caller_share: CallerShare,
    observation_size: usize,
}

/// How many environments the calling thread steps in a parallel step, tuned from step to step
/// so that the other workers finish a little before it: the caller then rarely idles on the join,
/// and a worker that wakes late (5–10 µs when it slept between two steps) gets fewer
/// environments. The share moves by one
/// environment per step at most, so the environments stay on their cores.
#[derive(Clone, Copy, Debug, Default)]
struct CallerShare {
    /// 0 until the first parallel step.
    envs: usize,
}

impl CallerShare {
    /// The caller's environments out of `n` on `threads` threads (an equal part at first).
    fn get(&mut self, n: usize, threads: usize) -> usize {
        if self.envs == 0 {
            self.envs = n.div_ceil(threads);
        }
        self.envs
    }

    /// One environment more when the caller finished before the last worker, one fewer when
    /// the last worker finished more than one of the caller's environments before it (end times
    /// in ns since the step started; `caller_own_ns` the time the caller spent on its own
    /// environments; every thread keeps at least one environment).
    fn adjust(&mut self, caller_end_ns: u64, caller_own_ns: u64, workers_end_ns: u64, n: usize, threads: usize) {
        let per_env_ns = caller_own_ns / self.envs as u64;
        if workers_end_ns > caller_end_ns {
            self.envs = (self.envs + 1).min((n + 1).saturating_sub(threads).max(1));
        } else if caller_end_ns - workers_end_ns > per_env_ns && self.envs > 1 {
            self.envs -= 1;
        }
    }
}

/// Nanoseconds since `start` (saturating; steps last microseconds).
fn nanos_since(start: Instant) -> u64 {
    u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX)
}

impl VecTask {
    /// `seeds.len()` tasks, task i first seeded with `seeds[i]`, stepping on `threads` threads
    /// (0 = one per core).
    pub fn new(
        scenario: &Scenario,
        config: TaskConfig,
        seeds: &[u64],
        autoreset: AutoReset,
        threads: usize,
    ) -> Result<Self> {
        Self::with_bases(scenario, config, seeds, autoreset, threads, &no_base_controllers)
    }

    /// [`VecTask::new`], each task building the config's `base` controller with `bases`
    /// ([`Task::with_bases`]).
    pub fn with_bases(
        scenario: &Scenario,
        config: TaskConfig,
        seeds: &[u64],
        autoreset: AutoReset,
        threads: usize,
        bases: &BaseFactory,
    ) -> Result<Self> {
        if seeds.is_empty() {
            return Err(EnvError::InvalidInput {
                field: "num_envs",
                value: 0.0,
                reason: "a vector environment needs at least one environment",
            });
        }
        let tasks = seeds
            .iter()
            .map(|&seed| Task::with_bases(scenario.clone(), config.clone(), seed, bases))
            .collect::<Result<Vec<_>>>()?;
        let threads = if threads == 0 {
            std::thread::available_parallelism().map_or(1, usize::from)
        } else {
            threads
        };
        let workers = Workers::new(threads).map_err(|_| EnvError::InvalidInput {
            field: "num_threads",
            value: threads as f64,
            reason: "cannot start this many worker threads",
        })?;
        let observation_size = tasks[0].observation_size();
        Ok(Self {
            final_infos: vec![None; tasks.len()],
            pending_reset: vec![false; tasks.len()],
            infos: tasks.iter().map(StepInfo::of).collect(),
            tasks,
            autoreset,
            workers,
            caller_share: CallerShare::default(),
            observation_size,
        })
    }

    /// Number of environments.
    pub fn num_envs(&self) -> usize {
        self.tasks.len()
    }

    /// Entries per observation row.
    pub fn observation_size(&self) -> usize {
        self.observation_size
    }

    /// Entries per action row.
    pub fn action_size(&self) -> usize {
        self.tasks[0].config().action_size()
    }

    /// The tasks (for `info`, layouts, attributes).
    pub fn tasks(&self) -> &[Task] {
        &self.tasks
    }

    /// Every task's info after the last [`step`](Self::step) or [`reset`](Self::reset).
    pub fn infos(&self) -> &[StepInfo] {
        &self.infos
    }

    /// With [`AutoReset::SameStep`]: environment `i`'s info as its episode ended in the last
    /// step (true state, energy, events and reward terms of the final period), if it ended.
    pub fn final_info(&self, i: usize) -> Option<&StepInfo> {
        self.final_infos.get(i).and_then(Option::as_ref)
    }

    /// Resets every environment (restarting task i's seed stream at `seeds[i]` if given) and
    /// writes the first observations.
    pub fn reset(&mut self, seeds: Option<&[u64]>, observations: &mut [f32]) -> Result<()> {
        self.check_rows("observations", observations.len(), self.observation_size)?;
        if let Some(seeds) = seeds {
            self.check_rows("seeds", seeds.len(), 1)?;
        }
        let n = self.observation_size;
        let rows = self
            .tasks
            .iter_mut()
            .zip(observations.chunks_mut(n))
            .zip(&mut self.infos);
        for (i, ((task, row), info)) in rows.enumerate() {
            task.reset(seeds.map(|s| s[i]))?;
            task.observe(row);
            *info = StepInfo::of(task);
        }
        self.pending_reset.iter_mut().for_each(|p| *p = false);
        Ok(())
    }

    /// Steps every environment with its row of `actions`, auto-resetting per [`AutoReset`].
    /// On an invalid action (a NaN or infinite entry) nothing is stepped and the error names the
    /// environment.
    pub fn step(&mut self, actions: &[f32], out: BatchOutput<'_>) -> Result<()> {
        self.step_with(actions, out, || ())
    }

    /// [`step`](Self::step), running `meanwhile` on the calling thread while the other workers
    /// step their environments (before the caller steps its own; first, if the batch steps on
    /// one thread). Work that does not need the step's results, such as allocating the Python
    /// objects of its `info`, then overlaps the stepping, and the caller's share of the batch
    /// shrinks to make room for it ([`CallerShare`]). It does not run if the actions are invalid.
    pub fn step_with(&mut self, actions: &[f32], out: BatchOutput<'_>, meanwhile: impl FnOnce() + Send) -> Result<()> {
        let (n_obs, n_act) = (self.observation_size, self.action_size());
        self.check_rows("actions", actions.len(), n_act)?;
        self.check_rows("observations", out.observations.len(), n_obs)?;
        self.check_rows("final_observations", out.final_observations.len(), n_obs)?;
        for (name, len) in [
            ("rewards", out.rewards.len()),
            ("terminated", out.terminated.len()),
            ("truncated", out.truncated.len()),
        ] {
            self.check_rows(name, len, 1)?;
        }
        // The rows have the action size (checked above), so an action is valid when its entries
        // are finite (`Task::command`); checked here without reading the tasks, which the other
        // cores stepped last.
        if let Some(k) = actions.iter().position(|a| !a.is_finite()) {
            return Err(EnvError::InvalidInput {
                field: "actions",
                value: (k / n_act) as f64,
                reason: "actions must be finite",
            });
        }
        let autoreset = self.autoreset;
        let step_task = |task: &mut Task,
                         final_info: &mut Option<StepInfo>,
                         pending: &mut bool,
                         action: &[f32],
                         obs: &mut [f32],
                         final_obs: &mut [f32]| {
            *final_info = None;
            if *pending {
                task.reset(None)?;
                task.observe(obs);
                *pending = false;
                return Ok((0.0, false, false));
            }
            let t = task.step(action)?;
            task.observe(obs);
            if t.terminated || t.truncated {
                match autoreset {
                    AutoReset::NextStep => *pending = true,
                    AutoReset::SameStep => {
                        final_obs.copy_from_slice(obs);
                        *final_info = Some(StepInfo::of(task));
                        task.reset(None)?;
                        task.observe(obs);
                    }
                }
            }
            Ok((t.reward, t.terminated, t.truncated))
        };
        let n = self.tasks.len();
        let mut results: Vec<Result<(f64, bool, bool)>> = Vec::with_capacity(n);
        results.resize_with(n, || Ok((0.0, false, false)));
        let step_range = |part: Part<'_>| {
            let rows = part
                .tasks
                .iter_mut()
                .zip(part.finals.iter_mut())
                .zip(part.pending.iter_mut())
                .zip(part.actions.chunks(n_act))
                .zip(part.observations.chunks_mut(n_obs))
                .zip(part.final_observations.chunks_mut(n_obs))
                .zip(part.infos.iter_mut());
            for (((((((t, ft), p), a), o), f), info), result) in rows.zip(part.results.iter_mut()) {
                *result = step_task(t, ft, p, a, o, f);
                *info = StepInfo::of(t);
            }
        };
        let whole = Part {
            tasks: &mut self.tasks,
            finals: &mut self.final_infos,
            pending: &mut self.pending_reset,
            actions,
            observations: out.observations,
            final_observations: out.final_observations,
            infos: &mut self.infos,
            results: &mut results,
        };
        let threads = self.workers.threads();
        if n >= PARALLEL_MIN_BATCH && threads > 1 {
            // One contiguous part per thread: the calling thread steps the first (its size tuned
            // by `CallerShare`) and the workers the rest, so environment i usually steps on the
            // same core from step to step and its state stays in that core's cache (handing out
            // environments one by one, or letting a thread done early take another's last ones,
            // moved environments between the cores and gained nothing).
            let caller_share = self.caller_share.get(n, threads);
            let parts: Vec<Mutex<Option<Part<'_>>>> = whole
                .split_first(caller_share, threads - 1, n_act, n_obs)
                .into_iter()
                .map(|part| Mutex::new(Some(part)))
                .collect();
            let start = Instant::now();
            let [own_start_ns, caller_end_ns, workers_end_ns] = [(); 3].map(|()| AtomicU64::new(0));
            self.workers.run(
                &|k| {
                    if k == 0 {
                        own_start_ns.store(nanos_since(start), Ordering::Relaxed);
                    }
                    let part = parts
                        .get(k)
                        .and_then(|p| p.lock().unwrap_or_else(PoisonError::into_inner).take());
                    if let Some(part) = part {
                        step_range(part);
                    }
                    let end = if k == 0 { &caller_end_ns } else { &workers_end_ns };
                    end.fetch_max(nanos_since(start), Ordering::Relaxed);
                },
                meanwhile,
            );
            let [own_start_ns, caller_end_ns, workers_end_ns] =
                [own_start_ns, caller_end_ns, workers_end_ns].map(AtomicU64::into_inner);
            self.caller_share
                .adjust(caller_end_ns, caller_end_ns - own_start_ns, workers_end_ns, n, threads);
        } else {
            meanwhile();
            step_range(whole);
        }
        for (i, result) in results.into_iter().enumerate() {
            (out.rewards[i], out.terminated[i], out.truncated[i]) = result?;
        }
        Ok(())
    }

    fn check_rows(&self, name: &'static str, len: usize, row: usize) -> Result<()> {
        if len == self.tasks.len() * row {
            Ok(())
        } else {
            Err(EnvError::InvalidInput {
                field: name,
                value: len as f64,
                reason: "buffer length must be num_envs × row size",
            })
        }
    }
}

/// A contiguous range of a batch's environments with their rows of the buffers.
struct Part<'a> {
    tasks: &'a mut [Task],
    finals: &'a mut [Option<StepInfo>],
    pending: &'a mut [bool],
    actions: &'a [f32],
    observations: &'a mut [f32],
    final_observations: &'a mut [f32],
    infos: &'a mut [StepInfo],
    results: &'a mut [Result<(f64, bool, bool)>],
}

impl<'a> Part<'a> {
    /// The first `first` environments, then the rest in `others` parts of (nearly) equal size.
    fn split_first(self, first: usize, others: usize, n_act: usize, n_obs: usize) -> Vec<Part<'a>> {
        let (head, rest) = self.split_at(first, n_act, n_obs);
        let size = rest.tasks.len().div_ceil(others.max(1)).max(1);
        let mut parts = vec![head];
        let mut rest = rest;
        while !rest.tasks.is_empty() {
            let k = size.min(rest.tasks.len());
            let (part, tail) = rest.split_at(k, n_act, n_obs);
            parts.push(part);
            rest = tail;
        }
        parts
    }

    /// The first `k` environments and the others.
    fn split_at(self, k: usize, n_act: usize, n_obs: usize) -> (Part<'a>, Part<'a>) {
        let (tasks, tasks_rest) = self.tasks.split_at_mut(k);
        let (finals, finals_rest) = self.finals.split_at_mut(k);
        let (pending, pending_rest) = self.pending.split_at_mut(k);
        let (actions, actions_rest) = self.actions.split_at(k * n_act);
        let (observations, observations_rest) = self.observations.split_at_mut(k * n_obs);
        let (final_observations, final_rest) = self.final_observations.split_at_mut(k * n_obs);
        let (infos, infos_rest) = self.infos.split_at_mut(k);
        let (results, results_rest) = self.results.split_at_mut(k);
        (
            Part {
                tasks,
                finals,
                pending,
                actions,
                observations,
                final_observations,
                infos,
                results,
            },
            Part {
                tasks: tasks_rest,
                finals: finals_rest,
                pending: pending_rest,
                actions: actions_rest,
                observations: observations_rest,
                final_observations: final_rest,
                infos: infos_rest,
                results: results_rest,
            },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::info::STATE;

    type Row = (Vec<f32>, f64, bool, bool);

    /// A reset batch of the `randomized` scenario, task i seeded with `seeds[i]`.
    fn batch(threads: usize, autoreset: AutoReset, seeds: &[u64]) -> VecTask {
        let scenario = Scenario::builtin("randomized").unwrap();
        let mut v = VecTask::new(&scenario, TaskConfig::default(), seeds, autoreset, threads).unwrap();
        let mut obs = vec![0.0; v.num_envs() * v.observation_size()];
        v.reset(Some(seeds), &mut obs).unwrap();
        v
    }

    /// Steps `v` once with `actions`; the output rows.
    fn step_once(v: &mut VecTask, actions: &[f32]) -> Result<Vec<Row>> {
        let (n, o) = (v.num_envs(), v.observation_size());
        let (mut obs, mut fin) = (vec![0.0; n * o], vec![0.0; n * o]);
        let (mut r, mut te, mut tr) = (vec![0.0; n], vec![false; n], vec![false; n]);
        let out = BatchOutput {
            observations: &mut obs,
            rewards: &mut r,
            terminated: &mut te,
            truncated: &mut tr,
            final_observations: &mut fin,
        };
        v.step(actions, out)?;
        Ok((0..n)
            .map(|i| (obs[i * o..(i + 1) * o].to_vec(), r[i], te[i], tr[i]))
            .collect())
    }

    /// Steps `v` `steps` periods with a fixed action pattern and returns every output row.
    fn rollout(v: &mut VecTask, steps: usize) -> Vec<Row> {
        let n = v.num_envs();
        (0..steps)
            .flat_map(|k| {
                let actions: Vec<f32> = (0..n).map(|i| (0.37 * (k + i) as f32).sin()).collect();
                step_once(v, &actions).unwrap()
            })
            .collect()
    }

    fn run(threads: usize, autoreset: AutoReset, seeds: &[u64], steps: usize) -> Vec<Row> {
        rollout(&mut batch(threads, autoreset, seeds), steps)
    }

    #[test]
    fn the_caller_share_follows_the_waits_within_bounds() {
        let mut share = CallerShare::default();
        assert_eq!(share.get(64, 2), 32, "an equal part at first");
        // 32 envs in 96 µs: 3 µs each. The caller waited for a worker: one more.
        share.adjust(96_000, 96_000, 100_000, 64, 2);
        assert_eq!(share.get(64, 2), 33);
        // The worker finished 2 µs early (less than an environment): unchanged.
        share.adjust(99_000, 99_000, 97_000, 64, 2);
        assert_eq!(share.get(64, 2), 33);
        // The worker idled 10 µs: one fewer.
        share.adjust(99_000, 99_000, 89_000, 64, 2);
        assert_eq!(share.get(64, 2), 32);
        // The caller spent 40 µs of 100 on other work (2 µs per environment) and waited: one more.
        share.adjust(100_000, 60_000, 101_000, 64, 2);
        assert_eq!(share.get(64, 2), 33);
        // ... and the worker idled 3 µs, more than one of the caller's environments: one fewer.
        share.adjust(100_000, 60_000, 97_000, 64, 2);
        assert_eq!(share.get(64, 2), 32);
        // Bounds: every worker keeps an environment, and so does the caller.
        let mut share = CallerShare { envs: 61 };
        share.adjust(1_000, 1_000, 2_000, 64, 4);
        assert_eq!(share.get(64, 4), 61);
        let mut share = CallerShare { envs: 1 };
        share.adjust(3_000, 3_000, 0, 64, 2);
        assert_eq!(share.get(64, 2), 1);
        // More threads than environments: the caller keeps one.
        let mut share = CallerShare::default();
        assert_eq!(share.get(8, 16), 1);
        share.adjust(1_000, 1_000, 2_000, 8, 16);
        assert_eq!(share.get(8, 16), 1);
    }

    #[test]
    fn results_are_identical_on_one_and_two_threads() {
        let seeds: Vec<u64> = (0..16).collect();
        assert_eq!(
            run(1, AutoReset::SameStep, &seeds, 300),
            run(2, AutoReset::SameStep, &seeds, 300)
        );
    }

    /// Any thread count, more threads than environments included, and a batch stepped from
    /// another thread than the one that built it give the same results.
    #[test]
    fn batches_step_alike_on_any_thread_count_and_from_any_thread() {
        let seeds: Vec<u64> = (0..16).collect();
        let one = run(1, AutoReset::SameStep, &seeds, 120);
        assert_eq!(run(2, AutoReset::SameStep, &seeds, 120), one, "2 threads");
        assert_eq!(run(3, AutoReset::SameStep, &seeds, 120), one, "3 threads");
        assert_eq!(
            run(24, AutoReset::SameStep, &seeds, 120),
            one,
            "more threads than environments"
        );
        let mut v = batch(2, AutoReset::SameStep, &seeds);
        let elsewhere = std::thread::scope(|scope| scope.spawn(|| rollout(&mut v, 120)).join().unwrap());
        assert_eq!(elsewhere, one, "stepped from another thread");
    }

    /// The infos taken on the worker threads are those of the tasks as they are after the step,
    /// resets (both rules) included.
    #[test]
    fn infos_are_the_tasks_after_each_step() {
        let seeds: Vec<u64> = (0..16).collect();
        for autoreset in [AutoReset::NextStep, AutoReset::SameStep] {
            let mut v = batch(2, autoreset, &seeds);
            let mut resets = 0;
            for k in 0..300 {
                let ended = rollout(&mut v, 1).iter().filter(|row| row.2 || row.3).count();
                resets += ended;
                for (i, task) in v.tasks().iter().enumerate() {
                    assert_eq!(v.infos()[i], StepInfo::of(task), "{autoreset:?} env {i} step {k}");
                }
            }
            assert!(resets > 0, "{autoreset:?}: the rollout must cross episode ends");
        }
    }

    #[test]
    fn vector_equals_single_tasks_env_by_env() {
        let seeds = [5, 9];
        let batch = run(2, AutoReset::NextStep, &seeds, 120);
        for (i, &seed) in seeds.iter().enumerate() {
            let mut t = Task::new(Scenario::builtin("randomized").unwrap(), TaskConfig::default(), seed).unwrap();
            t.reset(Some(seed)).unwrap();
            let mut obs = vec![0.0; t.observation_size()];
            for k in 0..120 {
                let tr = t.step(&[(0.37 * (k + i) as f32).sin()]).unwrap();
                t.observe(&mut obs);
                let row = &batch[k * seeds.len() + i];
                assert_eq!(
                    (&row.0, row.1, row.2, row.3),
                    (&obs, tr.reward, tr.terminated, tr.truncated),
                    "env {i} step {k}"
                );
                if tr.terminated || tr.truncated {
                    break;
                }
            }
        }
    }

    #[test]
    fn same_step_keeps_the_ended_episode_for_its_info() {
        // Full extension ends the episode by a safety event (end stop or relief valve): the
        // final task carries that event and the period it ended at; the task itself restarted.
        let scenario = Scenario::builtin("randomized").unwrap();
        let mut v = VecTask::new(&scenario, TaskConfig::default(), &[1, 2], AutoReset::SameStep, 1).unwrap();
        let mut obs = vec![0.0; v.num_envs() * v.observation_size()];
        v.reset(Some(&[1, 2]), &mut obs).unwrap();
        for _ in 0..500 {
            let rows = step_once(&mut v, &[1.0, 0.0]).unwrap();
            if rows[0].2 {
                let ended = v.final_info(0).expect("the ended episode is kept");
                let time_s = |info: &StepInfo| info.state[STATE.iter().position(|e| e.0 == "time_s").unwrap()];
                assert!(ended.safety_events.iter().any(|&event| event), "{ended:?}");
                assert!(time_s(ended) > 0.0);
                assert_eq!(v.tasks()[0].env().observation().period, 0, "env 0 restarted");
                assert_eq!(time_s(&v.infos()[0]), 0.0, "env 0's info is its new episode's");
                assert!(v.final_info(1).is_none(), "env 1 did not end");
                return;
            }
            assert!(v.final_info(0).is_none());
        }
        panic!("full extension never ended the episode");
    }

    #[test]
    fn wrong_buffer_sizes_and_actions_are_errors() {
        let scenario = Scenario::builtin("randomized").unwrap();
        let mut v = VecTask::new(&scenario, TaskConfig::default(), &[1, 2], AutoReset::SameStep, 1).unwrap();
        let mut obs = vec![0.0; 3];
        let e = v.reset(None, &mut obs).unwrap_err().to_string();
        assert!(e.contains("observations"), "{e}");
        assert!(VecTask::new(&scenario, TaskConfig::default(), &[], AutoReset::SameStep, 1).is_err());
    }

    /// A NaN or infinite action entry names its environment, and no environment steps.
    #[test]
    fn a_non_finite_action_is_an_error_naming_the_environment_and_steps_nothing() {
        let seeds: Vec<u64> = (0..16).collect();
        let mut v = batch(2, AutoReset::NextStep, &seeds);
        rollout(&mut v, 3);
        let before: Vec<StepInfo> = v.infos().to_vec();
        let times = |v: &VecTask| -> Vec<f64> { v.tasks().iter().map(|t| t.env().plant().time_s()).collect() };
        let times_before = times(&v);
        let n = v.num_envs();
        for (env, bad) in [(11, f32::NAN), (0, f32::INFINITY), (15, f32::NEG_INFINITY)] {
            let mut actions = vec![0.2; n];
            actions[env] = bad;
            let e = step_once(&mut v, &actions).unwrap_err();
            assert!(
                matches!(e, EnvError::InvalidInput { field: "actions", value, reason: "actions must be finite" } if value == env as f64),
                "{e:?}"
            );
            assert_eq!(v.infos(), &before[..], "nothing stepped");
            assert_eq!(times(&v), times_before, "nothing stepped");
        }
    }
}
