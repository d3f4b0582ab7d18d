"""The Rust-batched vector environment of ``valveless/SingleRod-v0``.

``gymnasium.make_vec("valveless/SingleRod-v0", num_envs=N,
vectorization_mode="vector_entry_point")`` returns a :class:`SingleRodVectorEnv`: all ``N``
environments step in one call into Rust (:class:`valveless._core.VecTask`), split over
``num_threads`` threads with the GIL released. Results are bitwise identical for any
thread count and equal, environment by environment, to :class:`valveless.envs.SingleRodEnv`
with the same seeds and actions.
"""

from __future__ import annotations

import os
import reprlib
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from valveless import _core
from valveless._core import ConfigError, InvalidInputError
from valveless.envs import (
    action_space,
    as_actions,
    check_bool,
    check_seed,
    core_arguments,
    observation_space,
    random_seed,
    reject_options,
    resolve_options,
)


def episode_seeds(seed: int | Sequence[int | None] | None, num_envs: int) -> list[int] | None:
    """Rust episode seeds for ``reset(seed=...)``, the same as ``num_envs`` single environments
    would take: environment i gets ``seed + i`` (gymnasium's rule) or ``seed[i]``, the
    benchmark's episode of that seed, as :meth:`SingleRodEnv.reset` does. ``None`` (or a list of
    only ``None``) continues every environment's seed stream."""
    if seed is None:
        return None
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        seeds: list[int | None] = [int(seed) + i for i in range(num_envs)]
    elif isinstance(seed, (str, bytes)) or not isinstance(seed, Iterable):
        raise InvalidInputError(
            f"invalid input `seed`: an integer, a list of {num_envs} integers or None, "
            f"got {reprlib.repr(seed)}"
        )
    else:
        seeds = list(seed)
        if len(seeds) != num_envs:
            raise InvalidInputError(
                f"invalid input `seed`: {len(seeds)} seeds for {num_envs} environments"
            )
    if all(s is None for s in seeds):
        return None
    if any(s is None for s in seeds):
        raise InvalidInputError(
            "invalid input `seed`: a seed list must give a seed for every environment or none "
            "(the batch resets all environments together)"
        )
    return [check_seed(s) for s in seeds]  # type: ignore[misc]


def _check_count(name: str, value: Any, minimum: int, maximum: int | None, note: str) -> int:
    """``value`` as an int in [minimum, maximum], else an :class:`InvalidInputError` naming it."""
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, np.integer))
        or value < minimum
        or (maximum is not None and value > maximum)
    ):
        bound = f"≥ {minimum}" if maximum is None else f"≥ {minimum} and ≤ {maximum}"
        raise InvalidInputError(
            f"invalid input `{name}` = {reprlib.repr(value)}: must be an integer {bound}{note}"
        )
    return int(value)


def _autoreset_mode(mode: AutoresetMode | str) -> AutoresetMode:
    if isinstance(mode, str):
        by_name = {m.name.lower(): m for m in AutoresetMode} | {m.value.lower(): m for m in AutoresetMode}
        key = mode.lower().replace("-", "_")
        mode = by_name.get(key, by_name.get(key.replace("_", ""), mode))  # type: ignore[arg-type]
    if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
        raise ConfigError(
            f"autoreset_mode must be AutoresetMode.NEXT_STEP or AutoresetMode.SAME_STEP, got {mode!r}"
        )
    return mode  # type: ignore[return-value]


class SingleRodVectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`valveless.envs.SingleRodEnv` stepped in one Rust call.

    Arguments: those of :class:`~valveless.envs.SingleRodEnv` (also as an ``env_config`` dict),
    plus

    - ``num_envs=1``: at most ``valveless._core.MAX_NUM_ENVS``, and at most
      ``MAX_BATCH_PERIODS`` control periods in all episodes together (each environment holds its
      episode's reference);
    - ``autoreset_mode=AutoresetMode.NEXT_STEP``: gymnasium's default — the step after an
      episode ends resets that environment, ignores its action and returns its first
      observation with reward 0 and both flags false. ``SAME_STEP`` resets within the ending
      step; the ended episode's last observation is in ``infos["final_obs"]`` (an object array,
      with the ``infos["_final_obs"]`` mask), as gymnasium's ``SyncVectorEnv`` reports it, and
      its last info (true state, energy, the safety event that ended it) in
      ``infos["final_info"]`` (an object array of dicts, mask ``infos["_final_info"]``);
    - ``num_threads=0``: threads that step the batch, the calling one included (0 = one per
      core, at most ``MAX_NUM_THREADS``); batches below ``valveless._core.PARALLEL_MIN_BATCH``
      environments step on the calling thread.
      Build the vector environment inside the process that steps it (not before an
      ``os.fork()``: a forked child has no worker threads, and ``step`` then raises
      ``RuntimeError`` rather than hang);
    - ``include_info=True``: ``False`` returns empty infos (faster for large batches);
    - ``max_episode_steps=None``: the batch truncates episodes at the scenario's duration
      (``max_episode_steps`` attribute); a smaller limit is an error, since the Rust batch
      cannot cut episodes short.

    ``reset(seed=s)`` seeds environment i with ``s + i`` (or ``seed=[s_0, …]``), each as a
    single environment's ``reset(seed=s_i)`` would. Infos are gymnasium's vector format: every
    key of the single environment's info maps to an array with one entry per environment, with
    its ``_key`` mask (every environment reports every key: one shared, read-only all-true
    array).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        env_config: Mapping[str, Any] | None = None,
        *,
        scenario: str | os.PathLike[str] | Mapping[str, Any] = "randomized",
        suite: str | os.PathLike[str] | None = None,
        preset: str | None = None,
        control_rate_hz: float | None = None,
        preview_steps: int = 5,
        preview_stride: int = 5,
        pump_action: str = "current",
        valve_actions: bool = False,
        command_history: int = 0,
        position_history: int = 0,
        base: str | None = None,
        correction_limit_ma: float = 400.0,
        reward_weights: Mapping[str, float] | None = None,
        terminate_on_safety_event: bool = True,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        num_threads: int = 0,
        include_info: bool = True,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        # Before the seed list is made: a mistyped count must not build a billion seeds.
        num_envs = _check_count("num_envs", num_envs, 1, _core.MAX_NUM_ENVS, "")
        num_threads = _check_count(
            "num_threads", num_threads, 0, _core.MAX_NUM_THREADS, " (0 = one per core)"
        )
        include_info = check_bool("include_info", include_info)
        if max_episode_steps is not None:
            max_episode_steps = _check_count(
                "max_episode_steps", max_episode_steps, 1, None, " or None"
            )
        if render_mode is not None:
            raise ConfigError(
                "the vector environment does not render: render single environments "
                "(gymnasium.make('valveless/SingleRod-v0', render_mode='rgb_array'))"
            )
        given = {
            "scenario": scenario,
            "suite": suite,
            "preset": preset,
            "control_rate_hz": control_rate_hz,
            "preview_steps": preview_steps,
            "preview_stride": preview_stride,
            "pump_action": pump_action,
            "valve_actions": valve_actions,
            "command_history": command_history,
            "position_history": position_history,
            "base": base,
            "correction_limit_ma": correction_limit_ma,
            "reward_weights": reward_weights,
            "terminate_on_safety_event": terminate_on_safety_event,
        }
        self._options = resolve_options(env_config, given)
        mode = _autoreset_mode(autoreset_mode)
        self._init_args = {
            "num_envs": int(num_envs),
            "autoreset_mode": mode,
            "num_threads": int(num_threads),
            "include_info": bool(include_info),
            "max_episode_steps": max_episode_steps,
        }
        self._core = _core.VecTask(
            **core_arguments(self._options),
            seeds=[random_seed() for _ in range(num_envs)],
            autoreset="next-step" if mode is AutoresetMode.NEXT_STEP else "same-step",
            num_threads=int(num_threads),
        )
        if max_episode_steps is not None and max_episode_steps < self._core.max_episode_steps:
            raise ConfigError(
                f"max_episode_steps={max_episode_steps} is below the scenario's episode length "
                f"({self._core.max_episode_steps} periods): the Rust batch truncates at the "
                "scenario's duration; shorten duration_s in the scenario or pass "
                "max_episode_steps=None"
            )
        self.num_envs = int(num_envs)
        self.autoreset_mode = mode
        self.include_info = bool(include_info)
        self.render_mode = None
        self.metadata = {
            **self.metadata,
            "autoreset_mode": mode,
            "render_fps": round(1.0 / self._core.control_period_s),
        }
        self.single_observation_space = observation_space(self._core)
        self.single_action_space = action_space(self._core.action_size)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._action_shape = (self.num_envs, self._core.action_size)

    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        seeds = episode_seeds(seed, self.num_envs)
        reject_options(options)
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            super().reset(seed=int(seed))
        obs = self._core.reset(seeds)
        return obs, self._infos()

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        a = as_actions(actions, self._action_shape, "actions")
        if self.include_info:
            obs, rewards, terminated, truncated, final_obs, infos = self._core.step_with_info(a)
        else:
            obs, rewards, terminated, truncated, final_obs = self._core.step(a)
            infos = {}
        if self.autoreset_mode is AutoresetMode.SAME_STEP:
            ended = terminated | truncated
            if ended.any():
                boxed = np.full(self.num_envs, None, dtype=object)
                final_infos = np.full(self.num_envs, None, dtype=object)
                for i in np.flatnonzero(ended):
                    boxed[i] = final_obs[i]
                    final_infos[i] = self._core.final_info(int(i))
                infos["final_obs"] = boxed
                infos["_final_obs"] = ended
                infos["final_info"] = final_infos
                infos["_final_info"] = ended
        return obs, rewards, terminated, truncated, infos

    def _infos(self) -> dict[str, Any]:
        return self._core.info() if self.include_info else {}

    # ------------------------------------------------------------------ layout and extras

    @property
    def observation_names(self) -> list[str]:
        """Observation entry names, in order (as the single environment's)."""
        return self._core.observation_names

    @property
    def observation_units(self) -> list[str]:
        """SI unit of each observation entry's physical value."""
        return self._core.observation_units

    @property
    def max_episode_steps(self) -> int:
        """Control periods per episode of the scenario."""
        return self._core.max_episode_steps

    @property
    def num_threads(self) -> int:
        """Threads that step the batch (0 = one per core)."""
        return self._core.num_threads

    def episode(self, index: int) -> dict[str, Any]:
        """The current episode of environment ``index`` as drawn (see ``SingleRodEnv.episode``)."""
        return self._core.episode(_check_count("index", index, 0, self.num_envs - 1, ""))

    @property
    def options(self) -> dict[str, Any]:
        """The environment options (``env_config``)."""
        return dict(self._options)

    # ------------------------------------------------------------------ pickling

    def __getstate__(self) -> dict[str, Any]:
        """Pickles the constructor arguments: the copy starts afresh (call ``reset``)."""
        return {"options": self._options, "init": self._init_args, "spec": self.spec}

    def __setstate__(self, state: dict[str, Any]) -> None:
        init = dict(state["init"])
        num_envs = init.pop("num_envs")
        self.__init__(num_envs, state["options"], **init)  # type: ignore[misc]
        self.spec = state["spec"]
