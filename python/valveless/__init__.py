"""valveless: gymnasium environments for pump displacement-controlled ("valve-less") single-rod
hydraulic cylinders, on the Rust simulation of the ``valveless-env`` crate.

>>> import gymnasium, valveless
>>> env = gymnasium.make("valveless/SingleRod-v0")
>>> obs, info = env.reset(seed=0)
>>> obs.shape, env.action_space.shape
((14,), (1,))

- :class:`SingleRodEnv` (``valveless/SingleRod-v0``) and its Rust-batched vector environment
  :class:`SingleRodVectorEnv` (``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``);
- the exceptions of the Rust core (``docs/python.md``, "Errors"): :class:`ConfigError` (a
  ``ValueError``: scenario, preset or option problems, naming the field), :class:`UnknownNameError`
  (an unknown preset or scenario name), :class:`InvalidInputError` (a ``ValueError``: bad
  actions, seeds, sizes), :class:`ResetNeeded` (a ``RuntimeError``: stepping a finished
  episode), :class:`ControllerError` (a ``ValueError``: a controller that cannot be built) and
  :class:`ControllerFailure` (a ``RuntimeError``: a controller that failed while acting);
- :class:`Command`: a physical command (pump current, valve openings) that ``env.step`` applies
  as is — what the controllers of :mod:`valveless.controllers` answer;
- :func:`scenario_names`, :func:`preset_names`, :func:`scenario_text`, :func:`preset_text`: the
  built-in data files.
"""

import gymnasium

from valveless._core import (
    Command,
    ConfigError,
    ControllerError,
    ControllerFailure,
    InvalidInputError,
    ResetNeeded,
    UnknownNameError,
    __version__,
    preset_names,
    preset_text,
    scenario_names,
    scenario_text,
)
from valveless.envs import SingleRodEnv
from valveless.vector import SingleRodVectorEnv

#: The gymnasium id of the single-rod cylinder tracking task.
ENV_ID = "valveless/SingleRod-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID,
        entry_point="valveless.envs:SingleRodEnv",
        vector_entry_point="valveless.vector:SingleRodVectorEnv",
    )

__all__ = [
    "ENV_ID",
    "Command",
    "ConfigError",
    "ControllerError",
    "ControllerFailure",
    "InvalidInputError",
    "ResetNeeded",
    "SingleRodEnv",
    "SingleRodVectorEnv",
    "UnknownNameError",
    "__version__",
    "preset_names",
    "preset_text",
    "scenario_names",
    "scenario_text",
]
