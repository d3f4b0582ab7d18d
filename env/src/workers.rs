//! The threads of a parallel vector step ([`crate::vector`]): a fixed set of workers that each
//! run one borrowed job per step next to the calling thread, which runs it too.
//!
//! A step of 64 environments lasts about 110 µs on two cores, so what a pool costs per step
//! counts. Here a step is a counter the workers watch: starting one is a store, which the other
//! worker sees 0.7–0.9 µs later (a rayon pool's wake-up takes 1.7–2.5 µs here), and joining it is
//! a load the caller spins on until the workers' parts are done.
//!
//! **Waiting between steps.** A worker that finished its part watches for the next step,
//! yielding its core to any thread that wants it, while steps follow each other within
//! [`KEEP_AWAKE`]/2 on average (`make_vec` with its infos: 10–20 µs of Python between two
//! steps), and for up to [`KEEP_AWAKE`]; then it sleeps until the next step wakes it (5–10 µs
//! on a 2-vCPU VM). Between steps further apart (a policy's forward pass in a training loop,
//! where a waiting worker would only compete with the policy's threads) it sleeps after a 2 µs
//! spin.
//!
//! The threads belong to the process that made the pool: a child made by `fork` has none, so
//! a step there would wait forever (the Python binding refuses to step in a forked child).

use std::any::Any;
use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long a worker watches for the next step before it sleeps, while steps come soon.
pub const KEEP_AWAKE: Duration = Duration::from_micros(100);

/// How long a worker watches for the next step before it sleeps otherwise.
const BRIEF_WAIT: Duration = Duration::from_micros(2);

/// A step's job, shared by the caller with the workers for the length of [`Workers::run`].
type Job<'a> = dyn Fn(usize) + Sync + 'a;

/// `threads − 1` worker threads; the thread that calls [`Workers::run`] is the other one.
pub struct Workers {
    shared: Arc<Shared>,
    handles: Vec<JoinHandle<()>>,
    /// When the last step ended, `None` before the first.
    last_end: Option<Instant>,
    /// Moving average of the time between the end of a step and the start of the next [ns].
    mean_gap_ns: u64,
}

/// What the caller and the workers share.
struct Shared {
    /// Number of the current step; a worker runs the job once for each new number.
    step: AtomicU64,
    /// The current step's job while a step runs, with its lifetime erased ([`Workers::run`]).
    job: Mutex<Option<&'static Job<'static>>>,
    /// Workers that have not finished the current step's job.
    unfinished: AtomicUsize,
    /// The first panic of a worker's part in the current step.
    panic: Mutex<Option<Box<dyn Any + Send>>>,
    /// Whether workers watch for the next step for up to [`KEEP_AWAKE`].
    keep_awake: AtomicBool,
    /// Workers asleep (or about to be) on `wake`.
    sleepers: AtomicUsize,
    sleep: Mutex<()>,
    wake: Condvar,
    shutdown: AtomicBool,
}

/// Locks `m`, ignoring poisoning: every value behind these locks is valid at all times.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

impl Workers {
    /// A pool of `threads` threads in all (the caller and `threads − 1` workers).
    pub fn new(threads: usize) -> std::io::Result<Self> {
        let shared = Arc::new(Shared {
            step: AtomicU64::new(0),
            job: Mutex::new(None),
            unfinished: AtomicUsize::new(0),
            panic: Mutex::new(None),
            keep_awake: AtomicBool::new(false),
            sleepers: AtomicUsize::new(0),
            sleep: Mutex::new(()),
            wake: Condvar::new(),
            shutdown: AtomicBool::new(false),
        });
        let mut workers = Self {
            shared,
            handles: Vec::new(),
            last_end: None,
            mean_gap_ns: 0,
        };
        for index in 1..threads.max(1) {
            let shared = Arc::clone(&workers.shared);
            let handle = std::thread::Builder::new()
                .name(format!("valveless-worker-{index}"))
                .spawn(move || shared.work(index))?;
            // Pushed at once, so that a later failure still shuts the earlier ones down (Drop).
            workers.handles.push(handle);
        }
        Ok(workers)
    }

    /// Number of threads, the caller included.
    pub fn threads(&self) -> usize {
        self.handles.len() + 1
    }

    /// Runs `job(0)` on this thread after `meanwhile`, and `job(k)` on worker k = 1 … threads − 1,
    /// returning when all are done. A panic of any part is resumed here, after every part ended.
    #[allow(unsafe_code)]
    pub fn run(&mut self, job: &Job<'_>, meanwhile: impl FnOnce()) {
        if let Some(last_end) = self.last_end {
            let gap_ns = u64::try_from(last_end.elapsed().as_nanos()).unwrap_or(u64::MAX);
            self.mean_gap_ns = mean_gap_after(self.mean_gap_ns, gap_ns);
        }
        let shared = &*self.shared;
        shared
            .keep_awake
            .store(keeps_awake(self.mean_gap_ns), Ordering::Relaxed);
        // SAFETY: the workers use the job only between the increment of `step` below and their
        // decrement of `unfinished`, and `Join` (dropped on every way out of this function,
        // unwinding included) waits until every worker has decremented it and then takes the job
        // back out of `shared`. So no worker uses `job` after this call returns: the erased
        // lifetime is never outlived.
        let job_for_workers = unsafe { std::mem::transmute::<&Job<'_>, &'static Job<'static>>(job) };
        *lock(&shared.job) = Some(job_for_workers);
        shared.unfinished.store(self.handles.len(), Ordering::SeqCst);
        shared.step.fetch_add(1, Ordering::SeqCst);
        if shared.sleepers.load(Ordering::SeqCst) > 0 {
            let _sleep = lock(&shared.sleep);
            shared.wake.notify_all();
        }
        let join = Join(shared);
        let own = catch_unwind(AssertUnwindSafe(|| {
            meanwhile();
            job(0)
        }));
        drop(join);
        self.last_end = Some(Instant::now());
        let workers_panic = lock(&shared.panic).take();
        if let Some(payload) = own.err().or(workers_panic) {
            resume_unwind(payload);
        }
    }
}

/// Waits for the workers' parts of the current step, then takes its job back.
struct Join<'a>(&'a Shared);

impl Drop for Join<'_> {
    fn drop(&mut self) {
        let started = Instant::now();
        while self.0.unfinished.load(Ordering::Acquire) != 0 {
            if started.elapsed() < BRIEF_WAIT {
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
        *lock(&self.0.job) = None;
    }
}

impl Drop for Workers {
    fn drop(&mut self) {
        self.shared.shutdown.store(true, Ordering::SeqCst);
        {
            let _sleep = lock(&self.shared.sleep);
            self.shared.wake.notify_all();
        }
        for handle in self.handles.drain(..) {
            // A worker's panics are caught around each job, so a join error cannot carry one.
            let _ = handle.join();
        }
    }
}

impl Shared {
    /// Worker `index`'s loop: the job of each new step, until the pool is dropped.
    fn work(&self, index: usize) {
        let mut seen = 0;
        while let Some(step) = self.next_step(seen) {
            seen = step;
            let job = *lock(&self.job);
            if let Some(job) = job {
                if let Err(payload) = catch_unwind(AssertUnwindSafe(|| job(index))) {
                    lock(&self.panic).get_or_insert(payload);
                }
            }
            self.unfinished.fetch_sub(1, Ordering::Release);
        }
    }

    /// Waits for a step after step `seen` and returns its number; `None` at shutdown.
    fn next_step(&self, seen: u64) -> Option<u64> {
        let started = Instant::now();
        let watch = if self.keep_awake.load(Ordering::Relaxed) {
            KEEP_AWAKE
        } else {
            BRIEF_WAIT
        };
        loop {
            let step = self.step.load(Ordering::Acquire);
            if step != seen {
                return Some(step);
            }
            if self.shutdown.load(Ordering::Relaxed) {
                return None;
            }
            let waited = started.elapsed();
            if waited >= watch {
                break;
            }
            if waited < BRIEF_WAIT {
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
        // Asleep until a step or the shutdown: `run` stores the step before it reads `sleepers`,
        // and this thread counts itself in `sleepers` before it reads the step (both SeqCst),
        // so either `run` sees a sleeper and wakes it or this thread sees the new step.
        let mut guard = lock(&self.sleep);
        self.sleepers.fetch_add(1, Ordering::SeqCst);
        loop {
            let step = self.step.load(Ordering::SeqCst);
            if step != seen || self.shutdown.load(Ordering::SeqCst) {
                self.sleepers.fetch_sub(1, Ordering::SeqCst);
                return (step != seen).then_some(step);
            }
            guard = self.wake.wait(guard).unwrap_or_else(PoisonError::into_inner);
        }
    }
}

/// The moving average of the gaps between steps [ns] after one more gap (weight ¼; gaps count at
/// most 10 ms, so that a long pause is forgotten within 20 steps).
fn mean_gap_after(mean_ns: u64, gap_ns: u64) -> u64 {
    (3 * mean_ns + gap_ns.min(10_000_000)) / 4
}

/// Whether steps that follow each other `mean_gap_ns` apart on average come soon enough for the
/// workers to watch for the next one.
fn keeps_awake(mean_gap_ns: u64) -> bool {
    u128::from(mean_gap_ns) < KEEP_AWAKE.as_nanos() / 2
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_thread_runs_its_part_once_per_step() {
        for threads in [1, 2, 5] {
            let mut workers = Workers::new(threads).unwrap();
            assert_eq!(workers.threads(), threads);
            let counts: Vec<AtomicUsize> = (0..threads).map(|_| AtomicUsize::new(0)).collect();
            for step in 1..=200 {
                let before = AtomicUsize::new(0);
                workers.run(
                    &|k| {
                        counts[k].fetch_add(1, Ordering::Relaxed);
                    },
                    || {
                        before.fetch_add(1, Ordering::Relaxed);
                    },
                );
                assert_eq!(before.into_inner(), 1);
                // Every part ended before `run` returned.
                assert!(counts.iter().all(|c| c.load(Ordering::Relaxed) == step));
                if step == 100 {
                    // Steps far apart: the workers sleep, and the next step wakes them.
                    std::thread::sleep(Duration::from_millis(20));
                }
            }
        }
    }

    #[test]
    fn a_panicking_part_panics_the_caller_after_every_part_ended() {
        let mut workers = Workers::new(3).unwrap();
        let ended = AtomicUsize::new(0);
        let outcome = catch_unwind(AssertUnwindSafe(|| {
            workers.run(
                &|k| {
                    std::thread::sleep(Duration::from_millis(5));
                    ended.fetch_add(1, Ordering::SeqCst);
                    assert!(k != 2, "part {k} failed");
                },
                || (),
            )
        }));
        let message = outcome.unwrap_err();
        assert_eq!(message.downcast_ref::<String>().unwrap(), "part 2 failed");
        assert_eq!(ended.load(Ordering::SeqCst), 3);
        // The pool still works.
        let sum = AtomicUsize::new(0);
        workers.run(
            &|k| {
                sum.fetch_add(k, Ordering::SeqCst);
            },
            || (),
        );
        assert_eq!(sum.into_inner(), 1 + 2);
    }

    #[test]
    fn workers_watch_for_the_next_step_only_while_steps_come_soon() {
        let mut mean = 0;
        assert!(keeps_awake(mean), "from the first step");
        // `make_vec` with infos: about 15 µs between steps.
        for _ in 0..20 {
            mean = mean_gap_after(mean, 15_000);
        }
        assert!(keeps_awake(mean));
        // A training loop: about 1 ms of policy between steps. One such gap switches it off.
        mean = mean_gap_after(mean, 1_000_000);
        assert!(!keeps_awake(mean));
        // A pause of an hour counts as 10 ms: a tight loop afterwards waits again within 20 steps.
        mean = mean_gap_after(mean, 3_600_000_000_000);
        let steps = (1..=20).find(|_| {
            mean = mean_gap_after(mean, 15_000);
            keeps_awake(mean)
        });
        assert!(steps.is_some(), "mean gap {mean} ns");
    }
}
