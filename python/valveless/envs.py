"""The gymnasium environment ``valveless/SingleRod-v0`` (DESIGN §4) over the Rust task.

This module only builds spaces, checks arguments and casts dtypes; the physics, observation,
reward and episode end live in the Rust crate ``valveless-env`` (``env/src/task.rs``), reached
through :class:`valveless._core.Task`.

:func:`core_arguments` and :func:`observation_space` are shared with the vector environment
(:mod:`valveless.vector`) and the stable-baselines3 adapter, so every front end builds the same
task from the same keyword arguments.
"""

from __future__ import annotations

import json
import math
import numbers
import os
import reprlib
import secrets
from collections import deque
from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from valveless import _core
from valveless._core import ConfigError, InvalidInputError

#: Keyword arguments of the environments and their defaults (the ``env_config`` keys).
DEFAULT_OPTIONS: dict[str, Any] = {
    "scenario": "randomized",
    "suite": None,
    "preset": None,
    "control_rate_hz": None,
    "preview_steps": 5,
    "preview_stride": 5,
    "pump_action": "current",
    "valve_actions": False,
    "command_history": 0,
    "position_history": 0,
    "base": None,
    "correction_limit_ma": 400.0,
    "reward_weights": None,
    "terminate_on_safety_event": True,
}

#: Values of the ``pump_action`` option.
PUMP_ACTIONS = ("current", "displacement", "correction")

#: How many past states :meth:`SingleRodEnv.render` draws in the pressure plane (5 s at 50 Hz).
RENDER_TRAIL_LENGTH = 250


def resolve_options(
    env_config: Mapping[str, Any] | None, given: Mapping[str, Any]
) -> dict[str, Any]:
    """Merges an ``env_config`` mapping (DESIGN §9, e.g. RLlib's) with keyword arguments.

    ``given`` holds the keyword values as passed (defaults included); a key set in both
    ``env_config`` and, to a non-default value, as a keyword is an error, as is an unknown key.
    """
    options = dict(given)
    if env_config is None:
        return options
    if not isinstance(env_config, Mapping):
        raise TypeError(
            f"env_config must be a mapping of keyword arguments, not {type(env_config).__name__}"
        )
    allowed = set(given)
    unknown = sorted(str(k) for k in env_config if k not in allowed)
    if unknown:
        raise ConfigError(
            f"env_config: unknown option(s) {', '.join(map(repr, unknown))} "
            f"(known: {', '.join(sorted(allowed))})"
        )
    for key, value in env_config.items():
        default = DEFAULT_OPTIONS.get(key, None)
        if given[key] is not default and given[key] != default:
            raise ConfigError(f"option {key!r} given both in env_config and as a keyword argument")
        options[key] = value
    return options


def check_int(name: str, value: Any, minimum: int, maximum: int | None = None) -> int:
    """``value`` as an int in [minimum, maximum], else a :class:`ConfigError` naming ``name``."""
    if (
        isinstance(value, bool)
        or not isinstance(value, numbers.Integral)
        or value < minimum
        or (maximum is not None and value > maximum)
    ):
        bound = f"≥ {minimum}" if maximum is None else f"≥ {minimum} and ≤ {maximum}"
        raise ConfigError(f"{name} must be an integer {bound}, got {reprlib.repr(value)}")
    return int(value)


def check_bool(name: str, value: Any) -> bool:
    """``value`` as a bool (``bool`` or ``numpy.bool_`` only), else a :class:`ConfigError`."""
    if not isinstance(value, (bool, np.bool_)):
        raise ConfigError(f"{name} must be True or False, got {reprlib.repr(value)}")
    return bool(value)


def core_arguments(options: Mapping[str, Any]) -> dict[str, Any]:
    """Checks the environment options and turns them into :class:`valveless._core.Task` /
    :class:`valveless._core.VecTask` keyword arguments (``scenario``, ``suite``, ``preset``,
    ``control_rate_hz``, ``config`` as JSON). Errors name the offending option."""
    unknown = sorted(set(options) - set(DEFAULT_OPTIONS))
    if unknown:
        raise ConfigError(f"unknown option(s) {', '.join(map(repr, unknown))}")
    o = {**DEFAULT_OPTIONS, **options}
    scenario = o["scenario"]
    if isinstance(scenario, Mapping):
        scenario = dict(scenario)
    elif isinstance(scenario, os.PathLike):
        scenario = os.fspath(scenario)
    elif not isinstance(scenario, str):
        raise TypeError(
            "scenario must be a built-in name, a path to a scenario .toml file or a dict, "
            f"not {type(scenario).__name__}"
        )
    suite = o["suite"]
    if isinstance(suite, os.PathLike):
        suite = os.fspath(suite)
    if suite is not None and not isinstance(suite, str):
        raise TypeError(f"suite must be a suite name, a path to a suite file or None, not {type(suite).__name__}")
    preset = o["preset"]
    if preset is not None and not isinstance(preset, str):
        raise TypeError(f"preset must be a preset name or None, not {type(preset).__name__}")
    rate = o["control_rate_hz"]
    if rate is not None:
        if isinstance(rate, bool) or not isinstance(rate, numbers.Real):
            raise ConfigError(f"control_rate_hz must be a number, got {reprlib.repr(rate)}")
        rate = _as_float(rate)
        if not (math.isfinite(rate) and rate > 0):
            raise ConfigError(f"control_rate_hz must be finite and > 0, got {rate!r}")
    if not isinstance(o["pump_action"], str) or o["pump_action"] not in PUMP_ACTIONS:
        raise ConfigError(
            f"pump_action must be one of {', '.join(map(repr, PUMP_ACTIONS))}, "
            f"got {reprlib.repr(o['pump_action'])}"
        )
    base = o["base"]
    if base is not None and not isinstance(base, str):
        raise TypeError(f"base must be a controller spec (e.g. 'vl', 'hybrid+vl') or None, not {type(base).__name__}")
    limit = o["correction_limit_ma"]
    if isinstance(limit, bool) or not isinstance(limit, numbers.Real):
        raise ConfigError(f"correction_limit_ma must be a number, got {reprlib.repr(limit)}")
    weights = o["reward_weights"]
    if weights is None:
        weights = {}
    elif not isinstance(weights, Mapping):
        raise TypeError(f"reward_weights must be a dict or None, not {type(weights).__name__}")
    unknown = sorted(str(k) for k in weights if k not in _core.DEFAULT_REWARD_WEIGHTS)
    if unknown:
        raise ConfigError(
            f"reward_weights: unknown key(s) {', '.join(map(repr, unknown))} "
            f"(known: {', '.join(_core.DEFAULT_REWARD_WEIGHTS)})"
        )
    for key, value in weights.items():
        if (
            isinstance(value, bool)
            or not isinstance(value, numbers.Real)
            or not math.isfinite(_as_float(value))
        ):
            raise ConfigError(
                f"reward_weights[{key!r}] must be a finite number, got {reprlib.repr(value)}"
            )
    config = {
        "preview_steps": check_int("preview_steps", o["preview_steps"], 0, _core.MAX_PREVIEW_STEPS),
        "preview_stride": check_int("preview_stride", o["preview_stride"], 1),
        "pump_action": o["pump_action"],
        "valve_actions": check_bool("valve_actions", o["valve_actions"]),
        "command_history": check_int("command_history", o["command_history"], 0, _core.MAX_HISTORY),
        "position_history": check_int("position_history", o["position_history"], 0, _core.MAX_HISTORY),
        "base": base,
        "correction_limit_ma": _as_float(limit),
        "reward": {str(k): float(v) for k, v in weights.items()},
        "terminate_on_safety_event": check_bool(
            "terminate_on_safety_event", o["terminate_on_safety_event"]
        ),
    }
    return {
        "scenario": scenario,
        "suite": suite,
        "preset": preset,
        "control_rate_hz": rate,
        "config": json.dumps(config, allow_nan=False),
    }


def _as_float(value: numbers.Real) -> float:
    """``float(value)``, with an int too large for a float as infinity."""
    try:
        return float(value)
    except OverflowError:
        return math.inf


def as_actions(action: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``action`` as the float32 array of ``shape`` that the Rust task takes, or an
    :class:`InvalidInputError` naming ``name``: not numbers (strings, None, ragged lists,
    complex), or the wrong shape. A float32 array passes as is; anything else is read as float64
    and clipped to [−1, 1] before the cast, so a large finite entry clips as documented instead
    of overflowing to inf. NaN and inf pass through, for the task to reject by index and value."""
    if isinstance(action, np.ndarray) and action.dtype == np.float32:
        a = action
    else:
        try:
            raw = np.asarray(action)
            if raw.dtype.kind not in "biufO":
                raise TypeError(f"dtype {raw.dtype}")
            if raw.dtype.kind == "O" and not all(isinstance(x, numbers.Real) for x in raw.flat):
                # astype would read None as NaN and a numeric string as its number.
                raise TypeError("entries that are not numbers")
            values = raw.astype(np.float64)
        except (TypeError, ValueError, OverflowError) as e:
            raise InvalidInputError(
                f"invalid input `{name}`: {reprlib.repr(action)} is not an array of real numbers ({e})"
            ) from None
        a = np.where(np.isfinite(values), np.clip(values, -1.0, 1.0), values).astype(np.float32)
    if a.shape != shape:
        if len(shape) == 2:
            layout = "(num_envs, action size)"
        elif shape == (1,):
            layout = "(pump)"
        else:
            layout = "(pump, valve a, valve b)"
        raise InvalidInputError(f"invalid input `{name}`: shape {a.shape}, expected {shape} {layout}")
    return a


def observation_space(core: _core.Task | _core.VecTask) -> spaces.Box:
    """The float32 Box of one observation: the normalized generous physical limits of each entry
    (the layout table of ``env/src/observation.rs``)."""
    return spaces.Box(
        np.array(core.observation_lows, np.float32),
        np.array(core.observation_highs, np.float32),
        dtype=np.float32,
    )


def action_space(action_size: int) -> spaces.Box:
    """Box(−1, 1) of the pump command (and the two valve commands)."""
    return spaces.Box(-1.0, 1.0, shape=(action_size,), dtype=np.float32)


def check_seed(seed: Any) -> int | None:
    """A ``reset(seed=...)`` as the Rust episode seed (``None`` stays ``None``): a non-negative
    integer, taken modulo 2⁶⁴; the episode is the benchmark's episode of that seed."""
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise InvalidInputError(
            f"invalid input `seed`: must be a non-negative integer, got {reprlib.repr(seed)}"
        )
    return int(seed) % 2**64


def random_seed() -> int:
    """A fresh 63-bit seed for a task nobody seeded (gymnasium: unseeded means random)."""
    return secrets.randbits(63)


def reject_options(options: Mapping[str, Any] | None) -> None:
    """``reset(options=...)``: no option is supported; an unknown one is an error naming it."""
    if options:
        names = ", ".join(repr(k) for k in options)
        raise ConfigError(
            f"unknown reset option(s) {names}: valveless/SingleRod-v0 takes no reset options; "
            "change the episodes through the scenario (its [randomize] and [overrides] tables)"
        )


class SingleRodEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """Position tracking with a pump displacement-controlled single-rod cylinder.

    ## Description

    A vertical single-rod cylinder lifts a load (the hydraulic lifter test-bed of the thesis
    *Adaptive Control of Variable Displacement Pumps*, Ch. 5 and 7). There is no control valve:
    a variable displacement pump between the two cylinder lines moves the rod, a charge pump
    holds the charge line at ``P0``, and a shuttle valve connects the lower-pressure line to it
    (circuit of Fig. 4.1). The agent commands the pump (and optionally the two flow-control
    valves, the "virtual leakage" of §4.4) once per control period (50 Hz by default, §7.2) to
    follow a reference trajectory. Near the critical mass (Eq. 4.2) the uncompensated circuit
    falls into a pressure limit cycle (Table 5.2); the reward penalizes it.

    The simulation is the Rust crate ``valveless-env`` (plant of DESIGN §2, sensors with noise,
    filter, quantization and delay, seeded domain randomization of §2.5). The default scenario
    ``randomized`` draws load mass (15…157.8 kg total), shaft speed (800…1200 rpm, with a step
    at 20 s), bulk modulus (×0.5…1), friction, pump lag, dead zone, sensor noise and delay per
    episode, and tracks the two-sine reference of §7.2.

    ## Action Space

    ``Box(-1, 1, (1,), float32)``, or ``(3,)`` with ``valve_actions=True``; entries outside
    [−1, 1] are clipped, NaN/inf are an error. Held over the control period (ZOH).

    | Index | Action | Meaning |
    |---|---|---|
    | 0 | pump | ``pump_action="current"``: solenoid current ``a·i_max`` (1800 mA on the testbed; the dead zone of Fig. 7.2 is part of the plant). ``"displacement"``: displacement demand ``a``, sent through the nominal dead-zone inverse (§7.1) |
    | 1 | valve a | flow-control valve 4a opening ``(a + 1)/2`` (only with ``valve_actions``) |
    | 2 | valve b | flow-control valve 4b opening ``(a + 1)/2`` (only with ``valve_actions``) |

    ## Observation Space

    ``Box(low, high, (8 + P + A,), float32)`` with ``P = preview_steps`` and ``A`` the action
    size. Each entry is ``(value − offset)/scale`` of a measured or reference quantity (SI unit
    below) with fixed scales, so a physical state reads the same in every scenario and preset.
    The layout is one table in Rust (``env/src/observation.rs``, version
    ``env.unwrapped.observation_layout_version``), shared with the policy controller that runs a
    trained policy in the benchmark; as data: ``observation_names``, ``observation_units``,
    ``observation_offsets`` and ``observation_scales`` of ``env.unwrapped``. The bounds are the
    normalized generous physical limits.

    | Index | Name | Unit | Value | Offset | Scale | Physical limits |
    |---|---|---|---|---|---|---|
    | 0 | position | m | measured rod position x (0 = retracted) | 0.25 | 0.25 | [−1, 2] |
    | 1 | reference | m | desired position x_d now | 0.25 | 0.25 | [−1, 2] |
    | 2…1+P | reference_preview_{k} | m | x_d ``k·preview_stride`` periods ahead, k = 1…P | 0.25 | 0.25 | [−1, 2] |
    | 2+P | reference_velocity | m/s | desired velocity now | 0 | 0.5 | [−10, 10] |
    | 3+P | error | m | x_d − x (measured) | 0 | 0.02 | [−3, 3] |
    | 4+P | error_integral | m·s | leaky integral of the error, time constant 2 s | 0 | 0.005 | [−30, 30] |
    | 5+P | pressure_a | Pa | measured cap-side line pressure p_a (gauge) | 0 | 1e7 | [−1e6, 1e8] |
    | 6+P | pressure_b | Pa | measured rod-side line pressure p_b (gauge) | 0 | 1e7 | [−1e6, 1e8] |
    | 7+P | shaft_speed | rpm | measured pump shaft speed | 0 | 1000 | [−1e4, 1e4] |
    | 8+P | previous_pump_action | 1 | pump action of the last step (clipped) | 0 | 1 | [−1, 1] |
    | 9+P | previous_valve_a_action | 1 | valve a action of the last step (``valve_actions``) | 0 | 1 | [−1, 1] |
    | 10+P | previous_valve_b_action | 1 | valve b action of the last step (``valve_actions``) | 0 | 1 | [−1, 1] |
    | … | sent_pump_command_{k} | 1 | pump current sent k periods ago, of i_max, k = 1…``command_history`` | 0 | 1 | [−1, 1] |
    | … | position_change_{k} | m | measured x now − x k periods ago, k = 1…``position_history`` | 0 | 0.01 | [−1, 1] |
    | … | base_pump_command | 1 | the base controller's pump current this period, of i_max (with ``base``) | 0 | 1 | [−10, 10] |

    The last three groups follow in this order (their indices continue after the previous
    action's). Under a transport delay of D periods the commands of the last D periods have not
    reached the measurement yet: with ``command_history`` ≥ D the observation is a Markov state
    again (the delay-augmented state), and the position changes show velocity and acceleration.

    Position, pressures and speed are what the sensors report (noise, low-pass, quantization and
    transport delay of the episode); the true state is in ``info``.

    ## Rewards

    Minus a cost per period, each term weighted (``reward_weights``, keys and defaults below;
    ``info["reward_terms"]`` reports the weighted terms of the last step):

    ``r = −(tracking·ln(1 + |e|/error_scale_m) + effort·a² + rate·|Δi|/i_max + chatter·c_k
    + oscillation·min(Δp_pp/1 MPa, 1) + oscillation_flag·[Δp_pp > 0.5 MPa]
    + energy·min(E_pump/(power_scale_w·dt), 1) + safety)``

    with e = x_d − x (true position), a the pump action, Δi the change of the commanded pump
    current (the total variation that the benchmark's smoothness criterion charges; on the
    current, since through the dead-zone inverse a tiny action crossing zero jumps it by
    ±630 mA), Δp_pp the largest peak-to-peak line
    pressure inside the period (limit cycles run at 12–42 Hz, above the sampling rate) and
    E_pump the pump energy delivered in the period. The logarithm is sharp at zero and keeps a
    gradient at large errors.

    | Key | Default | Meaning |
    |---|---|---|
    | tracking | 1.0 | weight of the logarithmic tracking error |
    | error_scale_m | 0.01 | error scale [m] |
    | effort | 0.01 | weight of the squared pump action |
    | rate | 1.0 | weight of the pump current's change \|Δi\|/i_max |
    | chatter | 0.0 | weight of c_k, the period's share of the benchmark's ``command_chatter_per_s`` (the current's travel the true pump's lag does not follow, in full scales) |
    | oscillation | 0.5 | weight of the in-period pressure oscillation |
    | oscillation_flag | 0.0 | weight of a period above the oscillation criterion's 0.5 MPa peak to peak |
    | energy | 0.01 | weight of the pump energy |
    | power_scale_w | 1000.0 | power scale of the energy term [W] |
    | safety_penalty_per_step | 7.0 | on a safety event: penalty × (remaining periods + 1), more than the rest of the episode could cost |

    ## Starting State

    The rod rests at the scenario's initial position (0.25 m for ``randomized``), pump at zero
    displacement, line pressures at the static force balance (one line at charge pressure, the
    other carrying the load). The episode's true parameters, reference and sensor noise are
    drawn from the scenario with the episode seed: ``reset(seed=s)`` runs the episode that
    ``valveless bench`` runs for seed ``s`` (bitwise), ``reset()`` draws the next episode of
    the current seed stream.

    ## Episode End

    - Termination: a safety event in the period — a relief valve opened, a line hit the
      cavitation floor, or the rod touched an end stop — when ``terminate_on_safety_event``
      (the default); the last reward carries the safety penalty. ``info["safety_events"]``
      tells which.
    - Truncation: the scenario's duration is reached (``randomized``: 40 s = 2000 periods at
      50 Hz; ``env.unwrapped.max_episode_steps``). The environment truncates by itself, so the
      registration sets no ``max_episode_steps`` (a fixed ``TimeLimit`` would cut a longer
      scenario short).

    ## Arguments

    ``gymnasium.make("valveless/SingleRod-v0", **kwargs)`` (after ``import valveless``), or
    ``SingleRodEnv(env_config, **kwargs)`` with ``env_config`` a dict of the same keywords
    (RLlib style).

    - ``scenario="randomized"``: a built-in name (``valveless.scenario_names()``), a path to
      a scenario ``.toml`` (format: ``env/src/scenario.rs``) or a dict of the same content;
      with ``suite``, the name of one of the suite's scenarios.
    - ``suite=None``: a benchmark suite (``"thesis-v1"``, ``"robustness-v1"`` or a suite
      file): ``scenario="step", suite="thesis-v1"`` is the suite's ``step`` exactly as
      ``valveless bench`` runs it (not the built-in scenario of a similar name).
    - ``preset=None``: a built-in plant preset (``testbed``, ``ch3``, ``backhoe``) replacing the
      scenario's; the scenario is checked again against it.
    - ``control_rate_hz=None``: replaces the scenario's control rate.
    - ``preview_steps=5``, ``preview_stride=5``: reference preview entries and their spacing in
      periods.
    - ``pump_action="current"``: or ``"displacement"`` (see Action Space).
    - ``valve_actions=False``: also command the two flow-control valves.
    - ``command_history=0``, ``position_history=0``: past pump commands sent and measured
      position changes in the observation (each ≤ ``MAX_HISTORY`` periods).
    - ``base=None``: a classical controller that runs beside the agent in the same loop
      (``"vl"``: the valve loop of §4.4 while the agent drives the pump, as ``policy+vl`` runs
      deployed; ``"hybrid+vl"`` with ``pump_action="correction"``: a residual agent whose action
      ``a`` adds ``a·correction_limit_ma`` to the base's pump current). The commands add, as
      composed controllers' do.
    - ``correction_limit_ma=400``: the largest correction of ``pump_action="correction"``.
    - ``reward_weights=None``: a dict overriding some of the reward weights (keys above);
      unknown keys are an error.
    - ``terminate_on_safety_event=True``.
    - ``render_mode=None``: or ``"rgb_array"``: an image of the cylinder (rod in its stroke,
      chambers coloured by pressure, the reference mark, pressure bars with the charge and relief
      levels) next to the pressure plane p_a–p_b with the diagonal p_a = p_b and the trajectory
      of the last 5 s (thesis Fig. 4.12).

    Bad arguments raise ``valveless.ConfigError`` (a ``ValueError``) naming the option, its
    value and the rule (a wrong type for ``scenario``, ``suite`` or ``preset``: ``TypeError``),
    as do scenario and preset problems (unknown names: ``valveless.UnknownNameError``); a
    missing file raises ``FileNotFoundError``, a bad action or seed
    ``valveless.InvalidInputError`` (a ``ValueError``), and stepping a finished episode
    ``valveless.ResetNeeded`` (a ``RuntimeError``). Sizes are bounded (constants of
    ``valveless._core``): ``control_rate_hz`` in [``MIN_CONTROL_RATE_HZ``,
    ``MAX_CONTROL_RATE_HZ``] (1 Hz … 10 kHz), at least one period per episode,
    ``preview_steps`` ≤ ``MAX_PREVIEW_STEPS`` (1000), an episode ≤ ``MAX_EPISODE_PERIODS``
    (10⁶) control periods.

    The environment pickles: the copy is rebuilt from the constructor arguments and brought to
    the same state (same episode, same step, same ``np_random``) by replaying the episode's
    seed and actions, so it steps identically. A scenario given as a path must be readable where
    it is unpickled; a dict scenario travels inside the pickle.

    ## Version History

    - v0: observation layout version 2 (fixed physical scales, error integral), the reward
      above, ``reset(seed=s)`` = the benchmark's episode ``s``, and ``step`` accepting a
      ``valveless.Command``. Observation layout version 3 adds, off by default, the command
      and position histories, the ``base`` controller and the ``correction`` pump action, and
      the ``chatter`` and ``oscillation_flag`` reward weights (0 by default): with the
      defaults every observation and reward is the version-2 one.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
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
        render_mode: str | None = None,
    ) -> None:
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
            "render_mode": render_mode,
        }
        options = resolve_options(env_config, given)
        render_mode = options.pop("render_mode")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        self._options = options
        self.render_mode = render_mode
        self._core = _core.Task(**core_arguments(options), seed=random_seed())
        self.observation_space = observation_space(self._core)
        self.action_space = action_space(self._core.action_size)
        self._action_shape = (self._core.action_size,)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self._core.control_period_s)}
        self._trail: deque[tuple[float, float]] = deque(maxlen=RENDER_TRAIL_LENGTH)
        self._last_info: dict[str, Any] | None = None

    # ------------------------------------------------------------------ gymnasium API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        episode_seed = check_seed(seed)
        reject_options(options)
        super().reset(seed=None if seed is None else int(seed))
        self._core.reset(episode_seed)
        info = self._core.info()
        if self.render_mode is not None:
            self._trail.clear()
            self._remember(info)
        return self._core.observe(), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One control period with ``action`` (an array in the action space), or with a
        :class:`valveless.Command` applied as is: what a controller of
        :mod:`valveless.controllers` answers, valves included."""
        if isinstance(action, _core.Command):
            obs, reward, terminated, truncated, info = self._core.transition_command(action)
            if self.render_mode is not None:
                self._remember(info)
            return obs, reward, terminated, truncated, info
        a = as_actions(action, self._action_shape, "action")
        obs, reward, terminated, truncated, info = self._core.transition(a)
        if self.render_mode is not None:
            self._remember(info)
        return obs, reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gymnasium.logger.warn(
                "render() called without a render mode: pass render_mode='rgb_array' to "
                "gymnasium.make('valveless/SingleRod-v0', render_mode='rgb_array')"
            )
            return None
        from valveless.render import draw_frame

        info = self._last_info if self._last_info is not None else self._core.info()
        params = self._core.episode()["params"]
        return draw_frame(
            position_m=info["position_m"],
            reference_m=info["reference_position_m"],
            pressure_a_pa=info["pressure_a_pa"],
            pressure_b_pa=info["pressure_b_pa"],
            stroke_m=params["cylinder"]["stroke_m"],
            charge_pressure_pa=params["valves"]["charge_pressure_pa"],
            relief_pressure_pa=params["valves"]["relief_pressure_pa"],
            trail=list(self._trail),
        )

    def close(self) -> None:
        """Releases the render buffers; calling it again does nothing."""
        self._trail.clear()
        self._last_info = None

    # ------------------------------------------------------------------ layout and extras

    @property
    def observation_names(self) -> list[str]:
        """Observation entry names, in order (the Observation Space table)."""
        return self._core.observation_names

    @property
    def observation_units(self) -> list[str]:
        """SI unit of each observation entry's physical value."""
        return self._core.observation_units

    @property
    def observation_offsets(self) -> list[float]:
        """observation = (value − offset)/scale."""
        return self._core.observation_offsets

    @property
    def observation_scales(self) -> list[float]:
        """observation = (value − offset)/scale."""
        return self._core.observation_scales

    @property
    def observation_layout_version(self) -> int:
        """Version of the observation layout (a policy records the one it was trained on)."""
        return _core.OBSERVATION_LAYOUT_VERSION

    def action_of(self, command: _core.Command) -> np.ndarray:
        """The action (float32, clipped) that asks for ``command`` under this env's action
        mapping; valve openings are dropped without ``valve_actions``; with a ``base``, the action
        for what ``command`` adds to the base's command of this period."""
        return self._core.action_of(command)

    @property
    def max_episode_steps(self) -> int:
        """Control periods per episode of the scenario (its duration × control rate)."""
        return self._core.max_episode_steps

    @property
    def control_period_s(self) -> float:
        """Control period [s]."""
        return self._core.control_period_s

    @property
    def episode(self) -> dict[str, Any]:
        """The current episode as drawn: seed, true ``params`` and ``nominal`` parameters,
        reference, shaft-speed steps and force pulses."""
        return self._core.episode()

    @property
    def options(self) -> dict[str, Any]:
        """The constructor options (the ``env_config`` that rebuilds this environment)."""
        return dict(self._options)

    @classmethod
    def from_config(cls, env_config: Mapping[str, Any]) -> SingleRodEnv:
        """``SingleRodEnv(**env_config)``; ``render_mode`` may be one of the keys."""
        return cls(env_config)

    def _remember(self, info: dict[str, Any]) -> None:
        self._last_info = info
        self._trail.append((info["pressure_a_pa"], info["pressure_b_pa"]))

    # ------------------------------------------------------------------ pickling

    def __getstate__(self) -> dict[str, Any]:
        seed, resets, actions = self._core.replay_state()
        rng = self._np_random
        return {
            "options": self._options,
            "render_mode": self.render_mode,
            "spec": self.spec,
            "np_random_state": None if rng is None else rng.bit_generator.state,
            "np_random_seed": self._np_random_seed,
            "replay": (seed, resets, actions),
            "trail": list(self._trail),
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["options"], render_mode=state["render_mode"])  # type: ignore[misc]
        self.spec = state["spec"]
        if state["np_random_state"] is not None:
            rng = np.random.Generator(np.random.PCG64())
            rng.bit_generator.state = state["np_random_state"]
            self._np_random = rng
            self._np_random_seed = state["np_random_seed"]
        self._core.restore(*state["replay"])
        self._trail.extend(state["trail"])
        if state["trail"]:
            self._last_info = self._core.info()
