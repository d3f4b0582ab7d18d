"""The leaderboard's controllers in a gymnasium loop.

``valveless.controllers.make(spec, env=None, **config)`` returns a controller wired to a
``valveless/SingleRod-v0`` environment: the Rust controllers of ``valveless-controllers`` (the
same code the benchmark ranks and the deployed loop runs), learned policies (``policy:<dir>``)
included. Like an installed controller it reads the environment's sensors — the measurement,
the reference and its preview at full precision, as ``valveless bench`` feeds them — not the
normalized float32 observation, and answers with a :class:`valveless.Command` (pump current in
mA and both valve openings) that ``env.step`` applies as is. So stepping a controller from
Python gives bitwise the commands and the metrics of the benchmark for the same scenario and
seed (``tests/python/test_controller_parity.py``).

Controllers: ``p`` (Ch. 5), ``pd`` (§7.3), ``sp`` (Ch. 3), ``adaptive`` (§7.2), ``hybrid``
(§7.4), inner loops ``vl`` (§4.4) and ``vl-pump`` (§4.5), composed with ``+`` (e.g.
``"adaptive+vl"``), and ``policy:<dir>`` (an exported policy, ``python -m valveless.train``).
``config`` are the controller's options (for a composite, one dict per part:
``make("adaptive+vl", env, adaptive={"error_pole": 0.85})``).

Example::

    import gymnasium, valveless
    from valveless import controllers
    env = gymnasium.make("valveless/SingleRod-v0", scenario="step", suite="thesis-v1")
    controller = controllers.make("hybrid+vl", env)
    obs, info = env.reset(seed=1)
    controller.reset()
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(controller.act(obs))
        done = terminated or truncated

``env.unwrapped.action_of(command)`` gives the action-space equivalent of a command (for
behaviour cloning or residual policies).
"""

from __future__ import annotations

import json
import math
from typing import Any

import gymnasium

from valveless import _core
from valveless._core import ControllerError

__all__ = ["Controller", "make", "names"]


def names() -> list[str]:
    """The registered controller names (compose them with ``+``; policies are ``policy:<dir>``)."""
    return list(_core.controller_names())


class Controller:
    """A controller of the leaderboard wired to one ``SingleRod-v0`` environment."""

    def __init__(
        self, spec: str, env: gymnasium.Env | None = None, config: dict[str, Any] | None = None
    ) -> None:
        if env is None:
            env = gymnasium.make("valveless/SingleRod-v0")
        core = getattr(env.unwrapped, "_core", None)
        if not isinstance(core, _core.Task):
            raise TypeError(
                f"env must be a valveless SingleRod environment, got {type(env.unwrapped).__name__}"
            )
        if not isinstance(spec, str):
            raise TypeError(
                f"spec must be a controller name such as 'adaptive+vl', not {type(spec).__name__}"
            )
        if config is not None and not isinstance(config, dict):
            raise ControllerError(
                f"controller `{spec}`: config must be a dict of its fields, got {config!r}"
            )
        _check_finite(spec, config or {}, "")
        try:
            text = json.dumps(config) if config else None
        except (TypeError, ValueError) as e:
            raise ControllerError(
                f"controller `{spec}`: configuration is not JSON-serializable: {e}"
            ) from None
        self._controller = _core.Controller(spec, core, text)

    @property
    def name(self) -> str:
        """The registered name, e.g. ``"adaptive+vl"``."""
        return self._controller.name

    @property
    def config(self) -> dict[str, Any]:
        """The full configuration, defaults included."""
        return json.loads(self._controller.config)

    def reset(self) -> None:
        """Forgets the internal state (call with ``env.reset``)."""
        self._controller.reset()

    def act(self, observation: Any = None) -> _core.Command:
        """The command for the env's current period. ``observation`` is accepted so that the
        controller drops into an agent loop, but not read: the controller reads the env's
        sensors at full precision."""
        return self._controller.act()

    def diagnostics(self) -> dict[str, float]:
        """Internal terms of the last ``act`` (estimates, dead-zone state, …)."""
        return dict(self._controller.diagnostics())


def _check_finite(spec: str, config: Any, path: str) -> None:
    """NaN and inf cannot travel through JSON to the controller's own range checks: name the field
    here instead (``controller `p`: invalid configuration: gain_per_m = nan: must be finite``)."""
    if isinstance(config, dict):
        for key, value in config.items():
            _check_finite(spec, value, f"{path}.{key}" if path else str(key))
    elif isinstance(config, (list, tuple)):
        for i, value in enumerate(config):
            _check_finite(spec, value, f"{path}[{i}]")
    elif isinstance(config, float) and not math.isfinite(config):
        raise ControllerError(
            f"controller `{spec}`: invalid configuration: {path} = {config}: must be finite"
        )


def make(spec: str, env: gymnasium.Env | None = None, **config: Any) -> Controller:
    """A controller ``spec`` (e.g. ``"adaptive+vl"``, ``"policy:policies/ppo-vl"``) for ``env``
    (default: a fresh default ``valveless/SingleRod-v0``), configured by ``config``. An unknown
    name, a part named twice, an unknown option or a value out of range raises
    :class:`valveless.ControllerError` (a ``ValueError``) naming the controller, the field and
    the value; a controller that fails in ``act`` raises :class:`valveless.ControllerFailure`
    (a ``RuntimeError``)."""
    return Controller(spec, env, config or None)
