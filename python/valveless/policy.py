"""Export of a trained stable-baselines3 actor as a policy directory (DESIGN §5).

A policy directory holds

- ``policy.safetensors``: the actor's linear layers, float32, ``layers.{k}.weight`` ([out, in])
  and ``layers.{k}.bias``;
- ``manifest.json`` (schema ``valveless.policy/1``): the observation layout (version, options,
  field names), the observation normalization (mean, variance, epsilon, clip), the network
  (activation, layer sizes), the action mapping and squashing, the control period, the
  algorithm, the training configuration and seeds, library versions, and golden
  observation → action vectors computed by stable-baselines3 itself.

The Rust controller ``policy:<dir>`` (``controllers/src/policy``) loads it, checks the golden
vectors within 1e-5 and runs the network on nalgebra: the same policy file runs in the benchmark,
from Python (``valveless.controllers.make("policy:<dir>", env)``) and in the deployed loop.

Computation: ``x = clip((o − mean)/sqrt(var + epsilon), −clip, clip)``, hidden layers
``h = act(W·h + b)``, a linear output ``y``, then ``a = tanh(y)`` (SAC, TD3) or
``a = clip(y, −1, 1)`` (PPO, whose Gaussian mean SB3 clips to the action space).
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


def _linear_layers(model: Any) -> tuple[list[Any], str, str]:
    """The actor's linear layers in order, its hidden activation and its output squashing."""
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


def golden_actions(model: Any, normalize: Any | None, observations: np.ndarray) -> np.ndarray:
    """The deterministic actions SB3 takes for raw ``observations`` (normalized first by the
    ``VecNormalize`` wrapper ``normalize``, if any)."""
    obs = np.asarray(observations, dtype=np.float32)
    if normalize is not None and normalize.norm_obs:
        obs = normalize.normalize_obs(obs).astype(np.float32)
    actions, _ = model.predict(obs, deterministic=True)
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
) -> Path:
    """Writes the policy directory ``out`` for ``model`` (PPO, SAC or TD3 of stable-baselines3)
    and its observation normalization ``normalize`` (a ``VecNormalize`` or None).

    ``observation``: ``{"layout_version", "layout": {...}, "fields": [...]}``; ``action``:
    ``{"pump_action", "valve_actions"}``; ``training``: free-form (config, seeds, versions).
    Each file is replaced atomically; the weights are written before the manifest that
    describes them."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    linear, activation, squash = _linear_layers(model)
    tensors: dict[str, np.ndarray] = {}
    sizes = []
    for k, layer in enumerate(linear):
        w = layer.weight.detach().cpu().numpy()
        tensors[f"layers.{k}.weight"] = w
        tensors[f"layers.{k}.bias"] = layer.bias.detach().cpu().numpy()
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
    manifest = {
        "schema": MANIFEST_SCHEMA,
        "name": name,
        "algorithm": type(model).__name__.lower(),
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
