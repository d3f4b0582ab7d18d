"""The SBX backend of ``python -m valveless.train``: stable-baselines3's JAX implementation
(``sbx-rl``), whose updates XLA compiles, with SB3's replay and rollout buffers, callbacks and
``VecNormalize``; needs ``pip install "valveless[sbx]"``.

Algorithms: ``ppo``, ``sac``, ``td3``, ``tqc`` (truncated quantile critics), ``crossq``
(batch-renormalized critics without target networks) and ``droq`` (SAC whose critics have
dropout 0.01 and layer normalization, the DroQ paper's settings, made for many updates per
environment step; ``training.POLICY_DEFAULTS``). SBX runs the ``gradient_steps`` of one
``train_freq`` in one compiled call, so ``train_freq = gradient_steps = k`` keeps one update per
batch step while paying the Python overhead once per k updates (docs/performance.md).

On one thread (``configure(1)``, before JAX computes anything) XLA runs its operations without
intra-op parallelism and a run is reproducible from its seed; XLA still dispatches to a few
threads of its own, so a run meant to hold one core is pinned to it (``taskset -c N``, as
scripts/train-policies and scripts/bench-learners do).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping
from typing import Any

#: XLA's options for one thread: no Eigen thread pool, one intra-op thread.
ONE_THREAD_XLA_FLAGS = ("--xla_cpu_multi_thread_eigen=false", "intra_op_parallelism_threads=1")


def configure(threads: int) -> None:
    """Puts JAX on the CPU and, for ``threads = 1``, XLA on one thread. XLA reads its flags when
    JAX first computes; after that they cannot change and a warning says so."""
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    if threads != 1:
        return
    flags = os.environ.get("XLA_FLAGS", "").split()
    missing = [flag for flag in ONE_THREAD_XLA_FLAGS if flag not in flags]
    if not missing:
        return
    os.environ["XLA_FLAGS"] = " ".join([*flags, *missing])
    if _jax_started():
        warnings.warn(
            "JAX already computed in this process, so XLA keeps the threads it started with; "
            f"set XLA_FLAGS={os.environ['XLA_FLAGS']!r} before the first JAX computation for one thread",
            RuntimeWarning, stacklevel=2,
        )


def _jax_started() -> bool:
    import sys

    if "jax" not in sys.modules:
        return False
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge._backends)
    except (ImportError, AttributeError):
        return True


def _classes() -> dict[str, type]:
    from sbx import PPO, SAC, TD3, TQC, CrossQ

    return {"ppo": PPO, "sac": SAC, "td3": TD3, "tqc": TQC, "crossq": CrossQ, "droq": SAC}


def policy_kwargs(algo: str, policy: Mapping[str, Any]) -> dict[str, Any]:
    """SBX's ``policy_kwargs`` for the ``[ALGO.policy]`` table (keys checked by the caller
    against ``training.POLICY_KEYS``; ``activation`` resolved to ``relu`` or ``tanh``)."""
    import flax.linen as nn

    table = dict(policy)
    net_arch: Any = list(table.pop("net_arch", [64, 64]))
    if "critic_net_arch" in table:
        net_arch = {"pi": net_arch, ("vf" if algo == "ppo" else "qf"): list(table.pop("critic_net_arch"))}
    elif algo == "crossq":
        # SBX's CrossQ default is a 1024-wide critic; the config's net_arch means both networks.
        net_arch = {"pi": net_arch, "qf": list(net_arch)}
    kwargs: dict[str, Any] = {
        "net_arch": net_arch,
        "activation_fn": {"relu": nn.relu, "tanh": nn.tanh}[table.pop("activation")],
    }
    for key, value in table.items():
        kwargs[key] = value
    return kwargs


def make_model(algo: str, env: Any, *, seed: int, policy: Mapping[str, Any],
               hyperparameters: Mapping[str, Any], tensorboard: str | None = None) -> Any:
    """The SBX model of ``algo`` on ``env``; a hyperparameter or network option SBX does not
    know raises ``TypeError`` naming it."""
    return _classes()[algo](
        "MlpPolicy", env, seed=seed, verbose=0, policy_kwargs=policy_kwargs(algo, policy),
        tensorboard_log=tensorboard, **hyperparameters,
    )


def load_model(algo: str, path: Any) -> Any:
    """A model saved by :meth:`model.save` (``DIR/checkpoints/*.zip``)."""
    return _classes()[algo].load(path)


def versions() -> dict[str, str]:
    """The libraries a run's numbers depend on, as the manifest records them (torch too: SB3's
    buffers hand the samples over as torch tensors)."""
    import importlib.metadata

    import flax
    import gymnasium
    import jax
    import jaxlib
    import numpy
    import optax
    import sbx
    import stable_baselines3
    import torch

    return {
        "sbx": sbx.__version__,
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "flax": flax.__version__,
        "optax": optax.__version__,
        "tfp_nightly": importlib.metadata.version("tfp-nightly"),
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": numpy.__version__,
    }
