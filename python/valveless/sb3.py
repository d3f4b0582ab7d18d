"""A stable-baselines3 ``VecEnv`` over the Rust batch of ``valveless/SingleRod-v0`` (DESIGN §4).

SB3 does not take a gymnasium ``VectorEnv``; its own vector interface steps with SB3's
autoreset rule, which is gymnasium's same-step mode: an environment whose episode ends resets
within that step, the returned observation is the first one of the new episode, and the last
observation of the ended episode travels in ``infos[i]["terminal_observation"]``.
:class:`VecEnv` is that interface over one :class:`valveless.vector.SingleRodVectorEnv` in
same-step mode, so all environments step in one Rust call with the GIL released::

    from stable_baselines3 import PPO
    from valveless.sb3 import VecEnv

    env = VecEnv(num_envs=8, seed=0, scenario="randomized")
    model = PPO("MlpPolicy", env).learn(100_000)

It works under SB3's wrappers (``VecNormalize``, ``VecMonitor``) and algorithms for ``Box``
actions (``tests/python/test_sb3.py`` trains PPO).

Conventions (those of SB3's ``DummyVecEnv`` over gymnasium environments):

- ``step`` returns ``(obs, rewards, dones, infos)``: obs float32 ``(num_envs, obs_size)``,
  rewards float32, ``dones = terminated | truncated``, and ``infos`` a list of dicts, empty
  except for the environments whose episode ended in the step, which carry the ended episode's
  final info (true state, ``energy``, ``safety_events``, ``reward_terms`` of its last period),
  ``terminal_observation`` and ``TimeLimit.truncated`` (``truncated and not terminated``: the
  scenario's duration was reached without a safety event, so the value of the last state must be
  bootstrapped).
- Environment i with seed ``s`` (``seed(s)`` before ``reset()``, or ``seed=s`` in the
  constructor) plays the episodes of ``gymnasium.make("valveless/SingleRod-v0", ...)`` reset
  with ``seed=s + i``, and then reset without a seed after each ended episode, bitwise.
- There are no Python environment objects per index: ``get_attr``, ``set_attr`` and
  ``env_method`` act on light views of the batch that answer like ``env.unwrapped`` of a single
  environment (spaces, ``render_mode``, ``observation_names``, ``observation_units``,
  ``max_episode_steps``, ``control_period_s``, ``episode``, ``options``; methods ``render`` and
  ``get_wrapper_attr``). ``set_attr`` stores a value on a view; it does not reconfigure the
  Rust batch, whose options are fixed at construction.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv as _SB3VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from valveless._core import InvalidInputError
from valveless.envs import RENDER_TRAIL_LENGTH, random_seed, reject_options
from valveless.vector import SingleRodVectorEnv

__all__ = ["VecEnv"]

#: Render modes of :class:`VecEnv` (SB3 also accepts ``render("human")`` for them, through
#: OpenCV).
RENDER_MODES = ("rgb_array",)


class _EnvView:
    """Environment ``index`` of a :class:`VecEnv`, as ``get_attr``/``env_method`` see it.

    Answers like ``env.unwrapped`` of a single :class:`valveless.envs.SingleRodEnv`, from the
    batch; attributes assigned with ``set_attr`` are stored on the view.
    """

    def __init__(self, owner: VecEnv, index: int) -> None:
        self._owner = owner
        self._index = index

    @property
    def observation_space(self) -> spaces.Box:
        """The single environment's observation space."""
        return self._owner.observation_space

    @property
    def action_space(self) -> spaces.Box:
        """The single environment's action space."""
        return self._owner.action_space

    @property
    def render_mode(self) -> str | None:
        """``None`` or ``"rgb_array"``, as given to the :class:`VecEnv`."""
        return self._owner._render_mode

    @property
    def metadata(self) -> dict[str, Any]:
        """The single environment's metadata (render modes and frame rate)."""
        return {
            "render_modes": list(RENDER_MODES),
            "render_fps": self._owner._batch.metadata["render_fps"],
        }

    @property
    def spec(self) -> gymnasium.envs.registration.EnvSpec:
        """The registration of ``valveless/SingleRod-v0``."""
        return gymnasium.spec("valveless/SingleRod-v0")

    @property
    def unwrapped(self) -> _EnvView:
        """The view itself (there is no wrapper)."""
        return self

    @property
    def observation_names(self) -> list[str]:
        """Observation entry names, in order."""
        return self._owner._batch.observation_names

    @property
    def observation_units(self) -> list[str]:
        """SI unit of each observation entry's physical value."""
        return self._owner._batch.observation_units

    @property
    def max_episode_steps(self) -> int:
        """Control periods per episode of the scenario."""
        return self._owner._batch.max_episode_steps

    @property
    def control_period_s(self) -> float:
        """Control period [s]."""
        return self._owner._control_period_s

    @property
    def episode(self) -> dict[str, Any]:
        """This environment's current episode as drawn (seed, true and nominal parameters,
        reference, schedules)."""
        return self._owner._batch.episode(self._index)

    @property
    def options(self) -> dict[str, Any]:
        """The environment options of the batch (its ``env_config``)."""
        return self._owner._batch.options

    def render(self) -> np.ndarray | None:
        """This environment's frame (``render_mode="rgb_array"``), else None."""
        return self._owner._frame(self._index)

    def get_wrapper_attr(self, name: str) -> Any:
        """``getattr(view, name)`` (gymnasium's name; SB3's ``DummyVecEnv`` calls it)."""
        return getattr(self, name)

    def __repr__(self) -> str:
        return f"<valveless.sb3 environment {self._index} of {self._owner!r}>"


class VecEnv(_SB3VecEnv):
    """``num_envs`` environments of ``valveless/SingleRod-v0`` as one SB3 ``VecEnv``.

    Arguments:

    - ``num_envs=1``: number of environments.
    - ``env_config=None`` and ``**env_kwargs``: the options of
      :class:`valveless.envs.SingleRodEnv` (``scenario``, ``preset``, ``control_rate_hz``,
      ``preview_steps``, ``preview_stride``, ``pump_action``, ``valve_actions``,
      ``reward_weights``, ``terminate_on_safety_event``), as a dict or as keywords; unknown or
      invalid ones raise an error naming them.
    - ``seed=None``: seeds of the first ``reset()``, as ``seed(seed)`` would set them
      (environment i gets ``seed + i``). Unseeded environments start from random seeds, as
      gymnasium's do.
    - ``num_threads=0``: threads that step the batch (0 = one per core; results are
      identical for any count). Build the environment inside the process that steps it.
    - ``step_infos=False``: with True, ``infos[i]`` of every step holds environment i's info
      (true state, ``energy``, ``reward_terms``, ``safety_events``; e.g. to log the tracking
      error ``reference_position_m − position_m`` during training); without, only the steps
      that end an episode carry one (SB3's convention, and faster).
    - ``render_mode=None``: or ``"rgb_array"``: ``render()`` tiles the frames of
      ``SingleRodEnv.render`` (cylinder and pressure plane) of all environments, and
      ``get_images()`` returns them one by one. Rendering reads the batch's info every step.

    Attributes beyond SB3's: :attr:`observation_names`, :attr:`observation_units`,
    :attr:`max_episode_steps`.
    """

    def __init__(
        self,
        num_envs: int = 1,
        env_config: Mapping[str, Any] | None = None,
        *,
        seed: int | None = None,
        num_threads: int = 0,
        step_infos: bool = False,
        render_mode: str | None = None,
        **env_kwargs: Any,
    ) -> None:
        if not isinstance(step_infos, bool):
            raise ValueError(f"step_infos must be True or False, got {step_infos!r}")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(
                f"render_mode must be None or one of {list(RENDER_MODES)}, got {render_mode!r}"
            )
        self._render_mode = render_mode
        self._step_infos = step_infos
        self._batch = SingleRodVectorEnv(
            num_envs,
            env_config,
            autoreset_mode=AutoresetMode.SAME_STEP,
            num_threads=num_threads,
            include_info=render_mode is not None or step_infos,
            **env_kwargs,
        )
        self._control_period_s = 1.0 / self._batch.episode(0)["control_rate_hz"]
        self._views = [_EnvView(self, i) for i in range(self._batch.num_envs)]
        self._action_size = self._batch.single_action_space.shape[0]
        self._actions: np.ndarray | None = None
        self._closed = False
        # Rendering: the last info arrays and each environment's recent (p_a, p_b) states.
        self._last_info: dict[str, Any] | None = None
        self._trails = [deque(maxlen=RENDER_TRAIL_LENGTH) for _ in range(self._batch.num_envs)]
        super().__init__(
            self._batch.num_envs,
            self._batch.single_observation_space,
            self._batch.single_action_space,
        )
        if seed is not None:
            self.seed(seed)

    # ------------------------------------------------------------------ SB3 VecEnv API

    def reset(self) -> np.ndarray:
        """Resets every environment (with the seeds and options set since the last reset) and
        returns the first observations, float32 ``(num_envs, observation_size)``.

        The batch resets all environments together: when only some seeds are set, the others
        get fresh random seeds. No reset option is supported (an option raises ``ValueError``).
        """
        seeds: list[int] | None = None
        if any(s is not None for s in self._seeds):
            seeds = [int(s) if s is not None else random_seed() for s in self._seeds]
        for options in self._options:
            reject_options(options)
        obs, info = self._batch.reset(seed=seeds)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._actions = None
        if self._render_mode is not None:
            for trail in self._trails:
                trail.clear()
            self._remember(info)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Stores the actions, float ``(num_envs, action_size)`` (or ``(num_envs,)`` with one
        action entry), for :meth:`step_wait`."""
        a = np.asarray(actions, dtype=np.float32)
        if a.shape == (self.num_envs,) and self._action_size == 1:
            a = a.reshape(self.num_envs, 1)
        if a.shape != (self.num_envs, self._action_size):
            raise InvalidInputError(
                f"invalid input `actions`: shape {a.shape}, expected "
                f"{(self.num_envs, self._action_size)} (num_envs, action size)"
            )
        self._actions = a

    def step_wait(self) -> VecEnvStepReturn:
        """Steps all environments in one Rust call; see the module docs for the returns."""
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async(actions)")
        actions, self._actions = self._actions, None
        obs, rewards, terminated, truncated, batch_info = self._batch.step(actions)
        dones = terminated | truncated
        if self._step_infos:
            infos = [_env_info(batch_info, i) for i in range(self.num_envs)]
        else:
            infos = [{} for _ in range(self.num_envs)]
        if dones.any():
            final_obs = batch_info["final_obs"]
            for i in np.flatnonzero(dones):
                # The ended episode's last info (true state, energy, the safety event that
                # terminated it), as SB3's DummyVecEnv returns the final step's info.
                infos[i] = dict(self._batch._core.final_info(int(i)) or {})
                infos[i]["terminal_observation"] = final_obs[i]
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        if self._render_mode is not None:
            for i in np.flatnonzero(dones):
                self._trails[i].clear()
            self._remember(batch_info)
        return obs, rewards.astype(np.float32), dones, infos

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Sets the seeds of the next :meth:`reset`: environment i gets ``seed + i`` (a random
        ``seed`` if None); returns them. As in SB3, nothing changes before that reset."""
        return super().seed(seed)

    def close(self) -> None:
        """Releases the batch; calling it again does nothing."""
        if not self._closed:
            self._batch.close()
            self._trails = [deque(maxlen=RENDER_TRAIL_LENGTH) for _ in range(self.num_envs)]
            self._last_info = None
            self._closed = True

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute of each selected environment's view (see the module docs); raises
        ``AttributeError`` for an attribute a single environment would not have."""
        return [getattr(self._views[i], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Stores ``value`` on the selected views (``get_attr`` then returns it). The batch's
        options are fixed at construction: build a new ``VecEnv`` to change them."""
        for i in self._get_indices(indices):
            view = self._views[i]
            if isinstance(getattr(type(view), attr_name, None), property):
                raise AttributeError(
                    f"{attr_name!r} is read-only on valveless.sb3.VecEnv environments: it comes "
                    "from the Rust batch, whose options are fixed at construction"
                )
            setattr(view, attr_name, value)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Calls the method of each selected view (``render``, ``get_wrapper_attr`` or one set
        with ``set_attr``)."""
        return [
            getattr(self._views[i], method_name)(*method_args, **method_kwargs)
            for i in self._get_indices(indices)
        ]

    def env_is_wrapped(
        self, wrapper_class: type[gymnasium.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        """False for every environment: the batch has no per-environment wrappers."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One ``rgb_array`` frame per environment (``render_mode="rgb_array"``), else Nones."""
        return [self._frame(i) for i in range(self.num_envs)]

    # ------------------------------------------------------------------ extras

    @property
    def observation_names(self) -> list[str]:
        """Observation entry names, in order (those of the single environment)."""
        return self._batch.observation_names

    @property
    def observation_units(self) -> list[str]:
        """SI unit of each observation entry's physical value."""
        return self._batch.observation_units

    @property
    def max_episode_steps(self) -> int:
        """Control periods per episode of the scenario (episodes end truncated there)."""
        return self._batch.max_episode_steps

    def __repr__(self) -> str:
        return (
            f"valveless.sb3.VecEnv(num_envs={self.num_envs}, num_threads={self._batch.num_threads})"
        )

    # ------------------------------------------------------------------ rendering

    def _remember(self, info: Mapping[str, Any]) -> None:
        self._last_info = {key: info[key] for key in _FRAME_KEYS}
        for trail, pa, pb in zip(
            self._trails, info["pressure_a_pa"], info["pressure_b_pa"], strict=True
        ):
            trail.append((float(pa), float(pb)))

    def _frame(self, index: int) -> np.ndarray | None:
        if self._render_mode is None or self._last_info is None:
            return None
        from valveless.render import draw_frame

        params = self._batch.episode(index)["params"]
        state = {key: float(values[index]) for key, values in self._last_info.items()}
        return draw_frame(
            position_m=state["position_m"],
            reference_m=state["reference_position_m"],
            pressure_a_pa=state["pressure_a_pa"],
            pressure_b_pa=state["pressure_b_pa"],
            stroke_m=params["cylinder"]["stroke_m"],
            charge_pressure_pa=params["valves"]["charge_pressure_pa"],
            relief_pressure_pa=params["valves"]["relief_pressure_pa"],
            trail=list(self._trails[index]),
        )


def _env_info(batch_info: Mapping[str, Any], index: int) -> dict[str, Any]:
    """Environment ``index``'s entries of a gymnasium vector info (masks and final entries left
    out), as Python scalars and dicts."""
    out: dict[str, Any] = {}
    for key, value in batch_info.items():
        if key.startswith("_") or key in ("final_obs", "final_info"):
            continue
        if isinstance(value, Mapping):
            out[key] = _env_info(value, index)
        else:
            out[key] = value[index].item()
    return out


#: The info entries a frame needs.
_FRAME_KEYS = ("position_m", "reference_position_m", "pressure_a_pa", "pressure_b_pa")
