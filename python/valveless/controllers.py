"""The thesis' classical controllers in a gymnasium loop.

``valveless.controllers.make(spec, env=None, **config)`` returns a controller with ``reset()``
and ``act(observation) -> action`` for ``valveless/SingleRod-v0``: the Rust controllers of
``valveless-controllers`` (the same code the benchmark ranks and the deployed loop runs), fed
from the observation, which carries position, reference, pressures and shaft speed.

Controllers: ``p`` (Ch. 5), ``pd`` (§7.3), ``sp`` (Ch. 3), ``adaptive`` (§7.2), ``hybrid``
(§7.4), inner loops ``vl`` (§4.4) and ``vl-pump`` (§4.5), composed with ``+`` (e.g.
``"adaptive+vl"``; valve commands reach the plant only when the env has ``valve_actions=True``).
``config`` are the controller's options (for a composite, one dict per part:
``make("adaptive+vl", env, adaptive={"error_pole": 0.85})``).

Example::

    import gymnasium, valveless
    from valveless import controllers
    env = gymnasium.make("valveless/SingleRod-v0", scenario="motor-speed-step")
    controller = controllers.make("adaptive", env)
    obs, info = env.reset(seed=0)
    controller.reset()
    for _ in range(500):
        obs, reward, terminated, truncated, info = env.step(controller.act(obs))
"""

from __future__ import annotations

import json
from typing import Any

import gymnasium
import numpy as np

from valveless import _core

__all__ = ["ClassicalController", "make", "names"]


def names() -> list[str]:
    """The registered controller names (compose them with ``+``)."""
    return list(_core.controller_names())


class ClassicalController:
    """A classical controller acting on a ``SingleRod-v0`` observation."""

    def __init__(self, spec: str, env: gymnasium.Env | None = None, config: dict[str, Any] | None = None) -> None:
        if env is None:
            env = gymnasium.make("valveless/SingleRod-v0")
        core = getattr(env.unwrapped, "_core", None)
        if not isinstance(core, _core.Task):
            raise TypeError(f"env must be a valveless SingleRod environment, got {type(env.unwrapped).__name__}")
        self._controller = _core.Controller(spec, core, json.dumps(config) if config else None)
        self.action_space = env.action_space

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

    def act(self, observation: np.ndarray) -> np.ndarray:
        """The action for ``observation`` (float32 array in the env's action space)."""
        return self._controller.act(np.ascontiguousarray(observation, dtype=np.float32))

    def diagnostics(self) -> dict[str, float]:
        """Internal terms of the last ``act`` (estimates, dead-zone state, …)."""
        return dict(self._controller.diagnostics())


def make(spec: str, env: gymnasium.Env | None = None, **config: Any) -> ClassicalController:
    """A controller ``spec`` (e.g. ``"adaptive+vl"``) for ``env`` (default: a fresh default
    ``valveless/SingleRod-v0``), configured by ``config``; unknown names or options raise
    ``ValueError`` naming them."""
    return ClassicalController(spec, env, config or None)
