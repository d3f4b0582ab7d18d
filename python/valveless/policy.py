"""Export of a trained actor, stable-baselines3's (torch) or SBX's (JAX/flax), as a policy
directory (DESIGN §5).

A policy directory holds

- ``policy.safetensors``: the actor's linear layers, float32, ``layers.{k}.weight`` ([out, in])
  and ``layers.{k}.bias``;
- ``manifest.json`` (schema ``valveless.policy/1``): the observation layout (version, options,
  field names), the observation normalization (mean, variance, epsilon, clip), the network
  (activation, layer sizes), the action mapping and squashing, the control period, the
  algorithm, the training configuration and seeds, library versions, and golden
  observation → action vectors computed by the trained model itself (its ``predict``, in torch
  or under JAX).

The Rust controller ``policy:<dir>`` (``controllers/src/policy``) loads it, checks the golden
vectors within 1e-5 and runs the network on nalgebra: the same policy file runs in the benchmark,
from Python (``valveless.controllers.make("policy:<dir>", env)``) and in the deployed loop.

Computation: ``x = clip((o − mean)/sqrt(var + epsilon), −clip, clip)``, hidden layers
``h = act(W·h + b)``, a linear output ``y``, then ``a = tanh(y)`` (SAC, TD3) or
``a = clip(y, −1, 1)`` (PPO, whose Gaussian mean SB3 clips to the action space).

A flax ``Dense`` layer computes ``x·K + b`` with the kernel ``K`` [in, out]; it is written
transposed. CrossQ's actor normalizes the input of each of its layers by batch renormalization,
which at inference is the affine map ``x ↦ γ·(x − μ)/√(σ² + ε) + β`` of its running statistics;
the export folds it into the layer that follows (``W' = W·diag(a)``, ``b' = b + W·(β − a·μ)``
with ``a = γ/√(σ² + ε)``), so the Rust network stays a plain MLP. Before writing, the exporter
runs the written layers in numpy on the golden observations and refuses an export that does
not reproduce the model's own actions within 1e-5.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: Schema of ``manifest.json``.
MANIFEST_SCHEMA = "valveless.policy/1"
#: File names inside a policy directory.
WEIGHTS_FILE = "policy.safetensors"
MANIFEST_FILE = "manifest.json"


#: Largest gap between the exported network's actions and the model's own (the Rust loader
#: checks the golden vectors to the same bound).
GOLDEN_TOLERANCE = 1e-5

Layers = list[tuple[np.ndarray, np.ndarray]]


def actor_layers(model: Any) -> tuple[Layers, str, str]:
    """The actor as linear layers ``(weight [out, in], bias)`` in order, its hidden activation
    and its output squashing, for a stable-baselines3 or an SBX model."""
    if type(model).__module__.startswith("sbx."):
        return _flax_layers(model)
    linear, activation, squash = _torch_layers(model)
    layers = [(m.weight.detach().cpu().numpy(), m.bias.detach().cpu().numpy()) for m in linear]
    return layers, activation, squash


def _torch_layers(model: Any) -> tuple[list[Any], str, str]:
    """The SB3 actor's torch linear layers in order, its hidden activation and its squashing."""
    import torch.nn as nn

    algo = type(model).__name__.lower()
    if algo == "sac":
        modules = [*model.actor.latent_pi, model.actor.mu]
        squash = "tanh"
    elif algo == "td3":
        *modules, output = model.actor.mu
        if not isinstance(output, nn.Tanh):
            raise ValueError(f"TD3 actor ends in {type(output).__name__}, expected Tanh")
        squash = "tanh"
    elif algo == "ppo":
        modules = [*model.policy.mlp_extractor.policy_net, model.policy.action_net]
        squash = "clip"
    else:
        raise ValueError(f"cannot export a {type(model).__name__} policy (PPO, SAC and TD3 can be)")
    linear = [m for m in modules if isinstance(m, nn.Linear)]
    hidden = {type(m) for m in modules if not isinstance(m, nn.Linear)}
    names = {nn.ReLU: "relu", nn.Tanh: "tanh"}
    if len(hidden) > 1 or not hidden <= set(names):
        raise ValueError(f"cannot export hidden activations {sorted(h.__name__ for h in hidden)}")
    activation = names[hidden.pop()] if hidden else "tanh"
    return linear, activation, squash


def _flax_layers(model: Any) -> tuple[Layers, str, str]:
    """The SBX actor's dense layers (batch renormalization folded in), activation and squashing."""
    import flax.linen as nn
    import jax
    from sbx.common.jax_layers import BatchRenorm

    algo = type(model).__name__.lower()
    squash = {"sac": "tanh", "tqc": "tanh", "crossq": "tanh", "td3": "tanh", "ppo": "clip"}.get(algo)
    if squash is None:
        raise ValueError(f"cannot export an SBX {type(model).__name__} policy (PPO, SAC, TD3, TQC and CrossQ can be)")
    policy = model.policy
    names = {nn.relu: "relu", nn.tanh: "tanh", jax.nn.relu: "relu", jax.numpy.tanh: "tanh"}
    activation = names.get(policy.activation_fn)
    if activation is None:
        raise ValueError(f"cannot export the hidden activation {policy.activation_fn!r} (relu and tanh can be)")
    state = policy.actor_state
    params = jax.device_get(state.params)
    params = params.get("params", params)
    stats = jax.device_get(getattr(state, "batch_stats", None) or {})
    hidden = len(policy.net_arch_pi)
    # SAC, TQC and CrossQ end in a mean and a log-std head (the deterministic action is the
    # mean's), TD3 and PPO in one output layer; PPO's state-independent log-std is a parameter.
    dense = [f"Dense_{k}" for k in range(hidden + 1)]
    dropped = {f"Dense_{hidden + 1}"} if squash == "tanh" and algo != "td3" else set()
    renorm = {f"BatchRenorm_{k}" for k in range(hidden + 1)} if stats else set()
    unknown = sorted(set(params) - set(dense) - dropped - renorm - {"log_std"})
    if unknown or any(name not in params for name in dense):
        raise ValueError(f"cannot export the SBX {algo} actor: layers {sorted(params)} are not an MLP "
                         f"of {hidden} hidden layers (unknown: {unknown})")
    layers = []
    for k, name in enumerate(dense):
        kernel = np.asarray(params[name]["kernel"], dtype=np.float64)  # [in, out]
        bias = np.asarray(params[name]["bias"], dtype=np.float64)
        bn = f"BatchRenorm_{k}"
        if bn in renorm:
            # At inference: γ·(x − μ)/√(σ² + ε) + β on the running statistics (SBX's actor
            # keeps BatchRenorm's default ε).
            epsilon = float(BatchRenorm.epsilon)
            scale = np.asarray(params[bn].get("scale", 1.0), dtype=np.float64)
            shift = np.asarray(params[bn].get("bias", 0.0), dtype=np.float64)
            a = scale / np.sqrt(np.asarray(stats[bn]["var"], dtype=np.float64) + epsilon)
            bias = bias + (shift - a * np.asarray(stats[bn]["mean"], dtype=np.float64)) @ kernel
            kernel = a[:, None] * kernel
        layers.append((kernel.T.astype(np.float32), bias.astype(np.float32)))
    return layers, activation, squash


def forward(layers: Layers, activation: str, squash: str, x: np.ndarray) -> np.ndarray:
    """The exported network on normalized observations ``x`` [n, in], in float64 (the check
    of an export against the model's own actions)."""
    h = np.asarray(x, dtype=np.float64)
    act = {"relu": lambda v: np.maximum(v, 0.0), "tanh": np.tanh}[activation]
    for k, (w, b) in enumerate(layers):
        h = h @ np.asarray(w, dtype=np.float64).T + b
        if k < len(layers) - 1:
            h = act(h)
    return np.tanh(h) if squash == "tanh" else np.clip(h, -1.0, 1.0)


def _write_atomically(path: Path, data: bytes) -> None:
    """Writes ``data`` to ``path`` through a temporary file and a rename, so a reader never sees
    a half-written file."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)  # mkstemp makes it private; an export is meant to be shared
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _safetensors_bytes(tensors: Mapping[str, np.ndarray]) -> bytes:
    from safetensors.numpy import save

    return save({k: np.ascontiguousarray(v, dtype=np.float32) for k, v in tensors.items()})


def _normalized(normalize: Any | None, observations: np.ndarray) -> np.ndarray:
    obs = np.asarray(observations, dtype=np.float32)
    if normalize is not None and normalize.norm_obs:
        obs = normalize.normalize_obs(obs).astype(np.float32)
    return obs


def golden_actions(model: Any, normalize: Any | None, observations: np.ndarray) -> np.ndarray:
    """The deterministic actions the model takes for raw ``observations`` (normalized first by
    the ``VecNormalize`` wrapper ``normalize``, if any): SB3's or SBX's ``predict``."""
    actions, _ = model.predict(_normalized(normalize, observations), deterministic=True)
    return np.asarray(actions, dtype=np.float32).reshape(len(observations), -1)


def export(
    model: Any,
    normalize: Any | None,
    out: str | os.PathLike[str],
    *,
    name: str,
    observation: Mapping[str, Any],
    action: Mapping[str, Any],
    control_period_s: float,
    training: Mapping[str, Any],
    golden_observations: Sequence[Sequence[float]] | np.ndarray,
    algorithm: str | None = None,
    base: str | None = None,
) -> Path:
    """Writes the policy directory ``out`` for ``model`` (PPO, SAC or TD3 of stable-baselines3;
    PPO, SAC, TD3, TQC or CrossQ of SBX) and its observation normalization ``normalize`` (a
    ``VecNormalize`` or None). ``algorithm`` names it in the manifest (default: the model's
    class, e.g. ``"sac"``; DroQ is SBX's SAC with other settings).

    ``observation``: ``{"layout_version", "layout": {...}, "fields": [...]}``; ``action``:
    ``{"pump_action", "valve_actions"}`` (and ``correction_limit_ma`` for a correction);
    ``training``: free-form (config, seeds, versions); ``base``: the classical controller the
    policy ran beside in training (``"vl"``, ``"hybrid+vl"``), which ``policy:<dir>`` then runs
    too.
    Each file is replaced atomically; the weights are written before the manifest that
    describes them."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    layers, activation, squash = actor_layers(model)
    tensors: dict[str, np.ndarray] = {}
    sizes = []
    for k, (w, b) in enumerate(layers):
        tensors[f"layers.{k}.weight"] = w
        tensors[f"layers.{k}.bias"] = b
        sizes.append([int(w.shape[1]), int(w.shape[0])])
    norm = None
    if normalize is not None and normalize.norm_obs:
        rms = normalize.obs_rms
        norm = {
            "mean": [float(x) for x in rms.mean],
            "var": [float(x) for x in rms.var],
            "epsilon": float(normalize.epsilon),
            "clip": float(normalize.clip_obs),
        }
    golden_obs = np.asarray(golden_observations, dtype=np.float32)
    golden = golden_actions(model, normalize, golden_obs)
    gap = float(np.max(np.abs(forward(layers, activation, squash, _normalized(normalize, golden_obs)) - golden)))
    if not gap <= GOLDEN_TOLERANCE:
        raise ValueError(f"the exported layers of {type(model).__name__} give actions {gap:.3g} away from the "
                         f"model's own (more than {GOLDEN_TOLERANCE}): refusing to write {out}")
    manifest = {
        "schema": MANIFEST_SCHEMA,
        "name": name,
        "algorithm": algorithm or type(model).__name__.lower(),
        **({"base": base} if base is not None else {}),
        "observation": dict(observation),
        "normalization": norm,
        "network": {"activation": activation, "layers": sizes},
        "action": {**dict(action), "squash": squash},
        "control_period_s": float(control_period_s),
        "training": dict(training),
        "golden": [
            {"observation": [float(x) for x in o], "action": [float(x) for x in a]}
            for o, a in zip(golden_obs, golden, strict=True)
        ],
    }
    _write_atomically(out / WEIGHTS_FILE, _safetensors_bytes(tensors))
    _write_atomically(out / MANIFEST_FILE, (json.dumps(manifest, indent=1, allow_nan=False) + "\n").encode())
    return out


def read_manifest(policy_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The manifest of a policy directory."""
    path = Path(policy_dir) / MANIFEST_FILE
    with open(path, encoding="utf-8") as f:
        manifest = json.load(f)
    if manifest.get("schema") != MANIFEST_SCHEMA:
        raise ValueError(f"{path}: schema {manifest.get('schema')!r}, expected {MANIFEST_SCHEMA!r}")
    return manifest
