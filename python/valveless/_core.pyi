"""Typed interface of the extension module ``valveless._core`` (crate ``python/``, PyO3).

Scenario inputs: a built-in name (:func:`scenario_names`), a path to a scenario ``.toml`` (a
``str`` ending in ``.toml`` or containing a path separator, or an ``os.PathLike``), or a dict of
the same content; with ``suite`` (a built-in suite name or a suite file), the name of one of the
suite's scenarios, exactly as ``valveless bench`` runs it. ``preset`` replaces the scenario's
plant preset and ``control_rate_hz`` its rate; the scenario is then checked again. ``config`` is a JSON object of the task options
(``TaskConfig`` of ``env/src/task.rs``: ``preview_steps``, ``preview_stride``, ``pump_action``
``"current"``/``"displacement"``, ``valve_actions``, ``reward`` {weights},
``terminate_on_safety_event``); unknown keys are a :class:`ConfigError`.
"""

import os
from typing import Any, Final, Literal

import numpy as np
import numpy.typing as npt

__version__: Final[str]
#: Below this many environments a :class:`VecTask` steps on the calling thread.
PARALLEL_MIN_BATCH: Final[int]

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
    """``len(seeds)`` environments stepped in one call on ``num_threads`` threads, GIL released."""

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

    def __init__(self, spec: str, task: Task, config: str | None = None) -> None: ...
    def reset(self) -> None: ...
    def act(self) -> Command:
        """The command for the task's current period, from its measurement and reference."""
    @property
    def name(self) -> str: ...
    @property
    def config(self) -> str: ...
    def diagnostics(self) -> dict[str, float]: ...

def bench_run(
    scenario: ScenarioInput, controller: str, seed: int, *, suite: str | None = None
) -> dict[str, Any]:
    """One benchmark cell: ``{"result": run entry of a results file, "trace": {column: array}}``."""
