"""Typed interface of the extension module ``valveless._core`` (crate ``python/``, PyO3).

Scenario inputs: a built-in name (:func:`scenario_names`), a path to a scenario ``.toml`` (a
``str`` ending in ``.toml`` or containing a path separator, or an ``os.PathLike``), or a dict of
the same content; with ``suite`` (a built-in suite name or a suite file), the name of one of the
suite's scenarios, exactly as ``valveless bench`` runs it. ``preset`` replaces the scenario's
plant preset and ``control_rate_hz`` its rate; the scenario is then checked again. ``config`` is a JSON object of the task options
(``TaskConfig`` of ``env/src/task.rs``: ``preview_steps``, ``preview_stride``, ``pump_action``
``"current"``/``"displacement"``/``"correction"``, ``valve_actions``, ``command_history``,
``position_history``, ``base`` (a classical controller spec run beside the agent),
``correction_limit_ma``, ``reward`` {weights}, ``terminate_on_safety_event``); unknown keys are
a :class:`ConfigError`.
"""

import os
from typing import Any, Final, Literal

import numpy as np
import numpy.typing as npt

__version__: Final[str]
#: Below this many environments a :class:`VecTask` steps on the calling thread.
PARALLEL_MIN_BATCH: Final[int]
#: Most environments of a :class:`VecTask`.
MAX_NUM_ENVS: Final[int]
#: Most control periods of all episodes of a :class:`VecTask` together (environments × periods).
MAX_BATCH_PERIODS: Final[int]
#: Most threads of a :class:`VecTask` (``num_threads``).
MAX_NUM_THREADS: Final[int]
#: Most reference preview samples in an observation (``preview_steps``).
MAX_PREVIEW_STEPS: Final[int]
MAX_HISTORY: Final[int]
#: The reward weights of ``TaskConfig`` and their defaults (``reward_weights`` keys).
DEFAULT_REWARD_WEIGHTS: Final[dict[str, float]]
#: Lowest control rate of a scenario [Hz].
MIN_CONTROL_RATE_HZ: Final[float]
#: Highest control rate of a scenario [Hz].
MAX_CONTROL_RATE_HZ: Final[float]
#: Most control periods of one episode (duration × rate).
MAX_EPISODE_PERIODS: Final[float]

#: Version of the observation layout (``env/src/observation.rs``).
OBSERVATION_LAYOUT_VERSION: Final[int]

class ConfigError(ValueError):
    """Invalid scenario, preset or task option (syntax, missing/unknown field, unit, range)."""

class UnknownNameError(ConfigError):
    """A preset or scenario name that is not built in."""

class InvalidInputError(ValueError):
    """An unusable runtime input: action size, NaN/inf action, seed count, thread count."""

class ResetNeeded(RuntimeError):
    """``step`` on an episode that has ended: call ``reset`` first."""

class ControllerError(ValueError):
    """A controller that cannot be built: unknown name, a part named twice, a configuration that
    is not a JSON object, has unknown fields or a value out of range, an unreadable policy."""

class ControllerFailure(RuntimeError):
    """A controller that failed in ``act``: a panic in its update or a non-finite command."""

ScenarioInput = str | os.PathLike[str] | dict[str, Any]
Info = dict[str, Any]
#: ``(obs, rewards, terminated, truncated, final_obs)`` of a :meth:`VecTask.step`.
BatchStep = tuple[
    npt.NDArray[np.float32],
    npt.NDArray[np.float64],
    npt.NDArray[np.bool_],
    npt.NDArray[np.bool_],
    npt.NDArray[np.float32],
]

def preset_names() -> list[str]: ...
def scenario_names() -> list[str]: ...
def scenario_text(name: str) -> str: ...
def preset_text(name: str) -> str: ...

class Task:
    """One environment: the tracking task of DESIGN §4 on a scenario."""

    def __init__(
        self,
        scenario: ScenarioInput | None = None,
        *,
        suite: str | None = None,
        preset: str | None = None,
        control_rate_hz: float | None = None,
        config: str | None = None,
        seed: int = 0,
    ) -> None: ...
    def reset(self, seed: int | None = None) -> None:
        """New episode: a seed gives the benchmark's episode of that seed and restarts the
        episode-seed stream, None continues it."""
    def observe(self) -> npt.NDArray[np.float32]: ...
    def step(self, action: npt.NDArray[np.float32]) -> tuple[float, bool, bool]:
        """One control period: ``(reward, terminated, truncated)``."""
    def transition(
        self, action: npt.NDArray[np.float32], with_info: bool = True
    ) -> tuple[npt.NDArray[np.float32], float, bool, bool, Info | None]:
        """``step`` + ``observe`` (+ ``info``) in one call."""
    def transition_command(
        self, command: Command, with_info: bool = True
    ) -> tuple[npt.NDArray[np.float32], float, bool, bool, Info | None]:
        """``transition`` with a :class:`Command` applied as is (valves included)."""
    def action_of(self, command: Command) -> npt.NDArray[np.float32]:
        """The action that asks for ``command`` under this task's action mapping."""
    def info(self) -> Info:
        """``time_s``, true state, reference, ``episode_seed``, and the dicts ``energy`` [J],
        ``reward_terms`` and ``safety_events`` (see ``env/src/info.rs``)."""
    def episode(self) -> dict[str, Any]:
        """The drawn episode: seed, true ``params``, ``nominal`` params, reference, schedules."""
    @property
    def config(self) -> dict[str, Any]: ...
    @property
    def observation_names(self) -> list[str]: ...
    @property
    def observation_units(self) -> list[str]: ...
    @property
    def observation_offsets(self) -> list[float]: ...
    @property
    def observation_scales(self) -> list[float]: ...
    @property
    def observation_lows(self) -> list[float]: ...
    @property
    def observation_highs(self) -> list[float]: ...
    @property
    def observation_size(self) -> int: ...
    @property
    def action_size(self) -> int: ...
    @property
    def max_episode_steps(self) -> int: ...
    @property
    def control_period_s(self) -> float: ...
    @property
    def is_done(self) -> bool: ...
    def replay_state(self) -> tuple[int, int, list[npt.NDArray[np.float32] | Command]]:
        """``(seed, resets, steps)`` of the current state, for :meth:`restore`."""
    def restore(self, seed: int, resets: int, steps: list[npt.NDArray[np.float32] | Command]) -> None:
        """Rebuilds the state of a :meth:`replay_state` on a task with the same arguments."""

class VecTask:
    """``len(seeds)`` environments stepped in one call on ``num_threads`` threads, GIL released.

    Sizes beyond :data:`MAX_NUM_ENVS`, :data:`MAX_BATCH_PERIODS` or :data:`MAX_NUM_THREADS` are an
    :class:`InvalidInputError` before anything is allocated."""

    def __init__(
        self,
        scenario: ScenarioInput | None = None,
        *,
        seeds: list[int],
        suite: str | None = None,
        preset: str | None = None,
        control_rate_hz: float | None = None,
        config: str | None = None,
        autoreset: Literal["next-step", "same-step"] = "next-step",
        num_threads: int = 0,
    ) -> None: ...
    def reset(self, seeds: list[int] | None = None) -> npt.NDArray[np.float32]:
        """Resets every environment; returns observations ``(num_envs, observation_size)``."""
    def observe(self) -> npt.NDArray[np.float32]: ...
    def step(self, actions: npt.NDArray[np.float32]) -> BatchStep:
        """``actions`` ``(num_envs, action_size)`` → ``(obs, rewards, terminated, truncated,
        final_obs)``; ``final_obs`` rows only meaningful where an episode ended (same-step)."""
    def step_into(
        self,
        actions: npt.NDArray[np.float32],
        observations: npt.NDArray[np.float32],
        rewards: npt.NDArray[np.float64],
        terminated: npt.NDArray[np.bool_],
        truncated: npt.NDArray[np.bool_],
        final_observations: npt.NDArray[np.float32],
    ) -> None:
        """``step`` into preallocated C-contiguous arrays."""
    def step_with_info(
        self, actions: npt.NDArray[np.float32], masks: bool = True
    ) -> tuple[
        npt.NDArray[np.float32],
        npt.NDArray[np.float64],
        npt.NDArray[np.bool_],
        npt.NDArray[np.bool_],
        npt.NDArray[np.float32],
        Info,
    ]:
        """``step`` with ``info(masks)`` after it as a sixth element; the info's arrays are made
        while the other workers step (faster than ``step`` then ``info``)."""
    def info(self, masks: bool = True) -> Info:
        """Infos in gymnasium's vector format (arrays, with ``_key`` masks if ``masks``)."""
    def final_info(self, index: int) -> dict[str, Any] | None: ...
    def episode(self, index: int) -> dict[str, Any]: ...
    @property
    def config(self) -> dict[str, Any]: ...
    @property
    def num_envs(self) -> int: ...
    @property
    def num_threads(self) -> int: ...
    @property
    def autoreset(self) -> Literal["next-step", "same-step"]: ...
    @property
    def observation_names(self) -> list[str]: ...
    @property
    def observation_units(self) -> list[str]: ...
    @property
    def observation_offsets(self) -> list[float]: ...
    @property
    def observation_scales(self) -> list[float]: ...
    @property
    def observation_lows(self) -> list[float]: ...
    @property
    def observation_highs(self) -> list[float]: ...
    @property
    def observation_size(self) -> int: ...
    @property
    def action_size(self) -> int: ...
    @property
    def max_episode_steps(self) -> int: ...
    @property
    def control_period_s(self) -> float: ...
    def __len__(self) -> int: ...

def controller_names() -> list[str]: ...

class Command:
    """A physical command: pump solenoid current [mA], flow-control valve openings 0…1."""

    def __init__(self, pump_current_ma: float, valve_a: float = 0.0, valve_b: float = 0.0) -> None: ...
    @property
    def pump_current_ma(self) -> float: ...
    @property
    def valve_a(self) -> float: ...
    @property
    def valve_b(self) -> float: ...

class Controller:
    """A controller of the leaderboard reading a Task's sensors (``policy:<dir>`` included)."""

    def __init__(self, spec: str, task: Task, config: str | None = None) -> None:
        """Raises :class:`ControllerError` naming the controller, field and value."""
    def reset(self) -> None: ...
    def act(self) -> Command:
        """The command for the task's current period, from its measurement and reference;
        :class:`ControllerFailure` if the controller panics or answers a non-finite command."""
    @property
    def name(self) -> str: ...
    @property
    def config(self) -> str: ...
    def diagnostics(self) -> dict[str, float]: ...

def bench_run(
    scenario: ScenarioInput, controller: str, seed: int, *, suite: str | None = None
) -> dict[str, Any]:
    """One benchmark cell: ``{"result": run entry of a results file, "trace": {column: array}}``."""

# Sweeps (python/src/results.rs): the benchmark's cells one at a time and its results file.
def suite_info(suite: str, *, suite_text: str | None = None) -> dict[str, Any]:
    """``name``, ``version``, ``origin``, ``builtin`` and the ``scenarios`` (names, in order)."""
def parse_seeds(text: str) -> list[int]:
    """``--seeds`` as ``valveless bench`` reads it (``5``, ``101..105``, ``1,7,9``)."""
def resolve_controllers(controllers: str) -> list[str]:
    """A comma-separated list checked (each built once), ``all`` expanded."""
def seed_overlap_warnings(controllers: list[str], seeds: list[int]) -> list[str]: ...
def bench_cells(
    suite: str, cells: list[tuple[str, str, int]], *, suite_text: str | None = None,
    config: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """The run entries of (controller, scenario, seed) cells, as ``valveless bench`` runs them."""
def bench_suite(suite: str, controllers: list[str], seeds: list[int], *, suite_text: str | None = None) -> str:
    """``valveless bench --json``'s file text, run on this machine's threads."""
def bench_results(
    suite: str, controllers: list[str], seeds: list[int], runs: list[dict[str, Any]], wall_time_s: float,
    *, suite_text: str | None = None,
) -> str:
    """The results file's text of runs made elsewhere (every cell exactly once)."""
def leaderboard_markdown(results: str, *, scenarios: bool = False) -> str: ...
