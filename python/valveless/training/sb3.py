"""The stable-baselines3 backend of ``python -m valveless.train`` (torch; PPO, SAC, TD3).

Reproducible from the run seed on one torch thread: two torch threads were 4–16× slower than
one for these small networks on the reference machine, and they change the summation order.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any



def configure(threads: int) -> None:
    """Sets torch's intra-op threads (1: the run is reproducible from its seed)."""
    import torch

    torch.set_num_threads(threads)


def _classes() -> dict[str, type]:
    from stable_baselines3 import PPO, SAC, TD3

    return {"ppo": PPO, "sac": SAC, "td3": TD3}


def policy_kwargs(algo: str, policy: Mapping[str, Any]) -> dict[str, Any]:
    """SB3's ``policy_kwargs`` for the ``[ALGO.policy]`` table (its keys checked by the caller
    against ``training.POLICY_KEYS``; ``activation`` already resolved to ``relu`` or ``tanh``)."""
    import torch

    net_arch: Any = list(policy.get("net_arch", [64, 64]))
    if "critic_net_arch" in policy:
        net_arch = {"pi": net_arch, ("vf" if algo == "ppo" else "qf"): list(policy["critic_net_arch"])}
    kwargs: dict[str, Any] = {
        "net_arch": net_arch,
        "activation_fn": {"relu": torch.nn.ReLU, "tanh": torch.nn.Tanh}[policy["activation"]],
    }
    if "log_std_init" in policy:
        kwargs["log_std_init"] = float(policy["log_std_init"])
    return kwargs


def make_model(algo: str, env: Any, *, seed: int, policy: Mapping[str, Any],
               hyperparameters: Mapping[str, Any], tensorboard: str | None = None) -> Any:
    """The SB3 model of ``algo`` on ``env``; a hyperparameter SB3 does not know raises
    ``TypeError`` naming it."""
    return _classes()[algo](
        "MlpPolicy", env, seed=seed, device="cpu", verbose=0, policy_kwargs=policy_kwargs(algo, policy),
        tensorboard_log=tensorboard, **hyperparameters,
    )


def load_model(algo: str, path: Any) -> Any:
    """A model saved by :meth:`model.save` (``DIR/checkpoints/*.zip``)."""
    return _classes()[algo].load(path, device="cpu")


def versions() -> dict[str, str]:
    """The libraries a run's numbers depend on, as the manifest records them."""
    import gymnasium
    import numpy
    import stable_baselines3
    import torch

    return {
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": numpy.__version__,
    }
