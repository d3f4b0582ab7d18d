"""The learners behind ``python -m valveless.train``, one module per backend:

- :mod:`valveless.training.sb3`: stable-baselines3 on torch, the default (PPO, SAC, TD3);
- :mod:`valveless.training.sbx`: SBX, stable-baselines3's JAX implementation, whose updates XLA
  compiles (PPO, SAC, TD3, TQC, CrossQ, and DroQ: SAC with dropout and layer normalization in
  the critics, meant for many updates per environment step).

Both train on the same :class:`valveless.sb3.VecEnv` under SB3's ``VecNormalize``, read the
same configs and export the same policy directory (:mod:`valveless.policy`). A backend module
offers ``configure(threads)`` (called before the learner's library computes anything),
``make_model(algo, env, seed=…, policy=…, hyperparameters=…, tensorboard=…)``,
``load_model(algo, path)`` and ``versions()`` (the libraries a run's numbers depend on).
"""

from __future__ import annotations

import importlib
from types import ModuleType

#: The algorithms each backend trains (``--backend`` → ``--algo``).
ALGORITHMS: dict[str, tuple[str, ...]] = {
    "sb3": ("ppo", "sac", "td3"),
    "sbx": ("ppo", "sac", "td3", "tqc", "crossq", "droq"),
}
#: The ``[ALGO.policy]`` keys each backend takes (its policies' network options).
POLICY_KEYS: dict[str, frozenset[str]] = {
    "sb3": frozenset({"net_arch", "critic_net_arch", "activation", "log_std_init"}),
    "sbx": frozenset({
        "net_arch", "critic_net_arch", "activation", "log_std_init", "n_critics", "n_quantiles",
        "dropout_rate", "layer_norm", "batch_norm", "batch_norm_actor", "batch_norm_momentum",
        "renorm_warmup_steps",
    }),
}
#: Network options an algorithm implies unless its ``[ALGO.policy]`` sets them: DroQ's critics
#: have dropout 0.01 and layer normalization (Hiraoka et al., ICLR 2022).
POLICY_DEFAULTS: dict[str, dict[str, object]] = {"droq": {"dropout_rate": 0.01, "layer_norm": True}}
#: The default backend.
DEFAULT_BACKEND = "sb3"


def backend(name: str) -> ModuleType:
    """The backend module ``name`` (``"sb3"`` or ``"sbx"``); importing it imports its library."""
    if name not in ALGORITHMS:
        raise ValueError(f"unknown training backend {name!r} (known: {', '.join(ALGORITHMS)})")
    return importlib.import_module(f"valveless.training.{name}")


def versions(name: str) -> dict[str, str]:
    """The versions a run on backend ``name`` depends on, as a manifest's ``training.versions``
    records them: valveless, the backend's libraries, Python."""
    import platform

    import valveless

    return {"valveless": valveless.__version__, **backend(name).versions(), "python": platform.python_version()}


def version_differences(recorded: dict[str, str], installed: dict[str, str]) -> list[str]:
    """One line per library whose installed version is not the recorded one."""
    return [
        f"{lib} {installed.get(lib, 'not installed')} (trained with {was})"
        for lib, was in recorded.items()
        if installed.get(lib) != was
    ]
