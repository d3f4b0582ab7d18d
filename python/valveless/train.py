"""Training learned policies with stable-baselines3 (or its JAX implementation SBX) on the Rust
vector environment (DESIGN §5).

Run as::

    python -m valveless.train --algo sac --config policies/configs/sac.toml \\
        --timesteps 300000 --seed 0 --out runs/sac [--backend sb3|sbx]

It trains on ``valveless.sb3.VecEnv`` (all environments in one Rust batch) with the domain
randomization of the config's training scenario, normalizes observations (and optionally
rewards) with SB3's ``VecNormalize``, and every ``eval.every_steps`` exports the actor and runs
it through the Rust benchmark (``policy:<dir>``, the leaderboard's score) on held-out episode
seeds; the best evaluation is kept as the policy directory ``--out`` (``policy.safetensors``,
``manifest.json``, see :mod:`valveless.policy`), next to ``config.toml`` (the config as used),
``curves.json`` and ``curves.svg`` (training return and evaluation score against steps).
Checkpoints of the model go to ``--out/checkpoints/``. ``--backend`` picks the learner
(:mod:`valveless.training`): ``sb3`` (torch, the default) or ``sbx`` (JAX).

The run is reproducible from ``--seed`` with ``--threads 1`` (the learner and the batch on one
thread). The record of a run (``manifest.json``, ``config.toml``) holds the paths inside the
repository relative to its root, never a path of the machine. Config format:
``policies/configs/README.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import time
import tomllib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from valveless import _core
from valveless import policy as policy_export
from valveless import training

#: Algorithms this entry point trains (each backend trains some: ``training.ALGORITHMS``).
ALGORITHMS = tuple(dict.fromkeys(a for algos in training.ALGORITHMS.values() for a in algos))
#: Training environment i of run seed S is first seeded with TRAINING_SEED_BASE·(S + 1) + i, far
#: from the small seeds that benchmark suites and evaluations use.
TRAINING_SEED_BASE = 1_000_000
#: Config sections and their keys (anything else is an error naming it).
ENV_KEYS = {
    "scenario", "num_envs", "preview_steps", "preview_stride", "pump_action", "valve_actions",
    "command_history", "position_history", "base", "correction_limit_ma",
    "reward_weights", "terminate_on_safety_event",
}
SECTIONS = {"name", "env", "normalize", "eval", *ALGORITHMS}
NORMALIZE_KEYS = {"observation", "reward", "clip_observation", "clip_reward"}
EVAL_KEYS = {"scenario", "suite", "seeds", "every_steps"}
POLICY_KEYS = set().union(*training.POLICY_KEYS.values())


class ConfigError(ValueError):
    """A training config that cannot be used, naming the file and the key."""


def parse_seeds(text: str | Sequence[int]) -> list[int]:
    """Seeds as a list: ``[1, 2]``, ``"1,2,5"`` or the inclusive range ``"101..105"``."""
    if not isinstance(text, str):
        seeds = [int(s) for s in text]
    elif ".." in text:
        first, _, last = text.partition("..")
        a, b = int(first), int(last)
        if b < a:
            raise ValueError(f"seed range {text!r} is empty (the end is before the start)")
        seeds = list(range(a, b + 1))
    else:
        seeds = [int(s) for s in text.split(",") if s.strip()]
    if not seeds or any(s < 0 for s in seeds):
        raise ValueError(f"seeds {text!r}: need at least one seed, all ≥ 0")
    return seeds


def _check_keys(table: Mapping[str, Any], allowed: set[str], where: str, path: Path) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(
            f"{path}: unknown key(s) {', '.join(map(repr, unknown))} in {where} "
            f"(known: {', '.join(sorted(allowed))})"
        )


def load_config(path: str | os.PathLike[str], algo: str, backend: str = training.DEFAULT_BACKEND) -> dict[str, Any]:
    """Reads a training config for ``algo`` on ``backend``, resolving scenario paths against the
    file's folder."""
    path = Path(path)
    if backend not in training.ALGORITHMS:
        raise ConfigError(f"unknown backend {backend!r} (known: {', '.join(training.ALGORITHMS)})")
    if algo not in training.ALGORITHMS[backend]:
        others = [b for b, algos in training.ALGORITHMS.items() if algo in algos]
        raise ConfigError(
            f"the {backend} backend does not train {algo!r} (it trains {', '.join(training.ALGORITHMS[backend])}"
            + (f"; {algo} is on --backend {others[0]}" if others else "") + ")"
        )
    try:
        with open(path, "rb") as f:
            config = tomllib.load(f)
    except FileNotFoundError:
        raise
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None
    _check_keys(config, SECTIONS, "the top level", path)
    if algo not in config:
        raise ConfigError(f"{path}: no [{algo}] section (the {algo.upper()} hyperparameters)")
    env = dict(config.get("env", {}))
    _check_keys(env, ENV_KEYS, "[env]", path)
    normalize = dict(config.get("normalize", {}))
    _check_keys(normalize, NORMALIZE_KEYS, "[normalize]", path)
    evaluation = dict(config.get("eval", {}))
    _check_keys(evaluation, EVAL_KEYS, "[eval]", path)
    hyper = dict(config[algo])
    policy = dict(hyper.pop("policy", {}))
    _check_keys(policy, POLICY_KEYS, f"[{algo}.policy]", path)
    _check_keys(policy, set(training.POLICY_KEYS[backend]), f"[{algo}.policy] (the {backend} backend)", path)
    policy.setdefault("activation", "tanh" if algo == "ppo" else "relu")
    for key, value in training.POLICY_DEFAULTS.get(algo, {}).items():
        policy.setdefault(key, value)
    if policy["activation"] not in ("relu", "tanh"):
        raise ConfigError(f"{path}: [{algo}.policy] activation {policy['activation']!r}: use relu or tanh")

    def resolve(value: str) -> str:
        candidate = path.parent / value
        return str(candidate.resolve()) if candidate.exists() else value

    if "scenario" not in env:
        raise ConfigError(f"{path}: [env] needs scenario = <a scenario file or built-in name>")
    env["scenario"] = resolve(env["scenario"])
    evaluation.setdefault("scenario", env["scenario"])
    if "suite" in evaluation:
        evaluation["suite"] = resolve(evaluation["suite"])
    else:
        evaluation["scenario"] = resolve(evaluation["scenario"])
    try:
        evaluation["seeds"] = parse_seeds(evaluation.get("seeds", "9001..9008"))
    except ValueError as e:
        raise ConfigError(f"{path}: [eval] seeds: {e}") from None
    evaluation.setdefault("every_steps", 20_000)
    return {
        "name": config.get("name", path.stem),
        "env": env,
        "normalize": normalize,
        "eval": evaluation,
        "algorithm": algo,
        "backend": backend,
        "hyperparameters": hyper,
        "policy": policy,
    }


def repository_root(path: Path) -> Path | None:
    """The valveless checkout holding ``path`` (the nearest folder at or above it whose
    ``pyproject.toml`` is valveless'), or None."""
    for folder in (path, *path.parents):
        try:
            with open(folder / "pyproject.toml", "rb") as f:
                if tomllib.load(f).get("project", {}).get("name") == "valveless":
                    return folder
        except (OSError, tomllib.TOMLDecodeError):
            continue
    return None


def portable(value: Any) -> Any:
    """``value`` with every string that is an absolute path inside a valveless checkout made
    relative to that checkout's root (lists and tables too), so a record names no path of the
    machine it was made on; other strings stay as they are."""
    if isinstance(value, Mapping):
        return {k: portable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [portable(v) for v in value]
    if isinstance(value, str) and os.path.isabs(value):
        root = repository_root(Path(value).parent)
        if root is not None:
            return Path(os.path.relpath(value, root)).as_posix()
    return value


def _portable_command(argv: Sequence[str]) -> str:
    """The command line with absolute paths inside the checkout made relative (``--out=PATH``
    too)."""
    words = []
    for word in argv:
        flag, eq, value = word.partition("=")
        words.append(f"{flag}={portable(value)}" if eq and flag.startswith("--") else portable(word))
    return " ".join(words)




def _svg_curves(curves: Sequence[Mapping[str, Any]], title: str) -> str:
    """Two panels: mean training episode return and evaluation score against steps."""
    width, height, pad = 720, 300, 50
    panels = [("training return (mean of the last episodes)", "train_return"),
              ("evaluation score (benchmark, held-out seeds)", "eval_score")]
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{2 * height}" '
             'font-family="sans-serif" font-size="12">',
             f'<rect width="100%" height="100%" fill="white"/><text x="{pad}" y="18">{title}</text>']
    steps = [c["timesteps"] for c in curves]
    x_max = max(steps) if steps else 1
    for row, (label, key) in enumerate(panels):
        points = [(c["timesteps"], c[key]) for c in curves if c.get(key) is not None]
        top = row * height + 30
        inner_h = height - 70
        parts.append(f'<text x="{pad}" y="{top + 4}">{label}</text>')
        parts.append(f'<rect x="{pad}" y="{top + 10}" width="{width - 2 * pad}" height="{inner_h}" '
                     'fill="none" stroke="#999"/>')
        if not points:
            continue
        ys = [y for _, y in points]
        lo, hi = min(ys), max(ys)
        if hi - lo < 1e-9:
            lo, hi = lo - 1.0, hi + 1.0
        def sx(x: float) -> float:
            return pad + (width - 2 * pad) * x / x_max
        def sy(y: float) -> float:
            return top + 10 + inner_h * (1.0 - (y - lo) / (hi - lo))
        line = " ".join(f"{sx(x):.1f},{sy(y):.1f}" for x, y in points)
        parts.append(f'<polyline points="{line}" fill="none" stroke="#1f77b4" stroke-width="1.5"/>')
        parts.append(f'<text x="4" y="{sy(hi) + 4:.1f}">{hi:.4g}</text>')
        parts.append(f'<text x="4" y="{sy(lo) + 4:.1f}">{lo:.4g}</text>')
        parts.append(f'<text x="{width - pad - 60}" y="{top + inner_h + 26}">{x_max:,} steps</text>')
    parts.append("</svg>")
    return "\n".join(parts) + "\n"


def evaluate(policy_dir: Path, evaluation: Mapping[str, Any]) -> dict[str, float]:
    """Runs the exported policy through the Rust benchmark on the evaluation seeds; the mean
    score, RMS error and failures."""
    spec = f"policy:{policy_dir}"
    runs = [
        _core.bench_run(evaluation["scenario"], spec, seed, suite=evaluation.get("suite"))["result"]
        for seed in evaluation["seeds"]
    ]
    return {
        "score": float(np.mean([r["score"] for r in runs])),
        "rms_error_m": float(np.mean([r["metrics"]["rms_error_m"] for r in runs])),
        "failed": int(sum(r["failed"] for r in runs)),
    }


def train(
    config: Mapping[str, Any], *, timesteps: int, seed: int, out: Path, threads: int = 1,
    progress: bool = True, tensorboard: str | None = None, command: str = "",
    on_evaluation: Callable[[Mapping[str, Any], Mapping[str, Any]], None] | None = None,
    on_step: Callable[[Callable[[Path], None]], bool] | None = None,
) -> dict[str, Any]:
    """Trains, evaluates and exports; returns the summary written to ``curves.json``.
    ``command`` is recorded in the manifest (how the run was started). ``on_evaluation(point,
    best)`` is called after each evaluation, once ``out`` holds its files (a sweep reports the
    score from there). ``on_step(snapshot)`` is called after every batch step; ``snapshot(dir)``
    exports the current actor (not the best) to ``dir``, and returning False ends the training
    (with its last evaluation, as at the end of the budget). The learner is ``config["backend"]`` (:mod:`valveless.training`)."""
    algo = config["algorithm"]
    backend_name = config.get("backend", training.DEFAULT_BACKEND)
    backend = training.backend(backend_name)
    backend.configure(threads)
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from valveless.sb3 import VecEnv

    env_options = {k: v for k, v in config["env"].items() if k != "num_envs"}
    num_envs = int(config["env"].get("num_envs", 8))
    seed_root = TRAINING_SEED_BASE * (seed + 1)
    venv = VecEnv(num_envs, seed=seed_root, num_threads=threads, **env_options)
    layout = venv._batch._core
    observation = {
        "layout_version": _core.OBSERVATION_LAYOUT_VERSION,
        "layout": {
            "preview_steps": int(env_options.get("preview_steps", 5)),
            "preview_stride": int(env_options.get("preview_stride", 5)),
            "valve_actions": bool(env_options.get("valve_actions", False)),
            "command_history": int(env_options.get("command_history", 0)),
            "position_history": int(env_options.get("position_history", 0)),
            "base_command": env_options.get("base") is not None,
        },
        "fields": list(venv.observation_names),
    }
    action = {
        "pump_action": env_options.get("pump_action", "current"),
        "valve_actions": bool(env_options.get("valve_actions", False)),
    }
    if action["pump_action"] == "correction":
        action["correction_limit_ma"] = float(env_options.get("correction_limit_ma", 400.0))
    control_period_s = float(layout.control_period_s)
    norm = config["normalize"]
    gamma = float(config["hyperparameters"].get("gamma", 0.99))
    monitored = VecMonitor(venv)
    normalized = VecNormalize(
        monitored,
        norm_obs=bool(norm.get("observation", True)),
        norm_reward=bool(norm.get("reward", False)),
        clip_obs=float(norm.get("clip_observation", 10.0)),
        clip_reward=float(norm.get("clip_reward", 10.0)),
        gamma=gamma,
    )
    try:
        model = backend.make_model(algo, normalized, seed=seed, policy=config["policy"],
                                   hyperparameters=config["hyperparameters"], tensorboard=tensorboard)
    except TypeError as e:
        venv.close()
        raise ConfigError(f"[{algo}] or [{algo}.policy] for the {backend_name} backend: {e}") from None
    out.mkdir(parents=True, exist_ok=True)
    checkpoints = out / "checkpoints"
    checkpoints.mkdir(exist_ok=True)
    candidate = checkpoints / "candidate"
    record = {
        "config": portable(config),
        "backend": backend_name,
        "timesteps": timesteps,
        "seed": seed,
        "training_seed_roots": [seed_root + i for i in range(num_envs)],
        "evaluation_seeds": list(config["eval"]["seeds"]),
        "versions": training.versions(backend_name),
        "command": command,
    }
    curves: list[dict[str, Any]] = []
    best: dict[str, Any] = {"score": -math.inf}
    started = time.monotonic()

    def export_to(directory: Path, golden: np.ndarray) -> None:
        policy_export.export(
            model, normalized, directory, name=config["name"], observation=observation,
            action=action, control_period_s=control_period_s, algorithm=algo,
            training={**record, "trained_timesteps": int(model.num_timesteps),
                      "wall_time_s": round(time.monotonic() - started, 1)},
            golden_observations=golden, base=env_options.get("base"),
        )

    def golden() -> np.ndarray:
        # Golden inputs: the batch's current raw observations and the all-zero observation.
        raw = np.asarray(normalized.get_original_obs(), dtype=np.float32)[:8]
        return np.concatenate([raw, np.zeros((1, raw.shape[1]), np.float32)])

    def snapshot(directory: Path) -> None:
        export_to(directory, golden())

    def checkpoint() -> None:
        nonlocal best
        export_to(candidate, golden())
        result = evaluate(candidate, config["eval"])
        returns = [e["r"] for e in model.ep_info_buffer] if model.ep_info_buffer else []
        point = {
            "timesteps": int(model.num_timesteps),
            "wall_time_s": round(time.monotonic() - started, 1),
            "train_return": float(np.mean(returns)) if returns else None,
            "eval_score": result["score"],
            "eval_rms_error_m": result["rms_error_m"],
            "eval_failed": result["failed"],
        }
        curves.append(point)
        if result["score"] > best["score"]:
            best = {**point, "score": result["score"]}
            for name in (policy_export.WEIGHTS_FILE, policy_export.MANIFEST_FILE):
                shutil.copyfile(candidate / name, checkpoints / f".{name}")
            for name in (policy_export.WEIGHTS_FILE, policy_export.MANIFEST_FILE):
                os.replace(checkpoints / f".{name}", out / name)
            model.save(checkpoints / "best_model.zip")
            normalized.save(str(checkpoints / "best_vecnormalize.pkl"))
        summary = {"best": best, "curves": curves}
        (out / "curves.json").write_text(json.dumps(summary, indent=1) + "\n")
        (out / "curves.svg").write_text(_svg_curves(curves, f"{config['name']} ({config['algorithm']})"))
        print(
            f"[{point['timesteps']:>9} steps, {point['wall_time_s']:>7.0f} s] eval score "
            f"{result['score']:6.2f} (rms {1e3 * result['rms_error_m']:.2f} mm, "
            f"{result['failed']} failed), best {best['score']:.2f}",
            flush=True,
        )
        if on_evaluation is not None:
            on_evaluation(point, best)

    every = int(config["eval"]["every_steps"])

    class Evaluation(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next_at = every

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_at:
                self.next_at += every
                checkpoint()
            return on_step is None or on_step(snapshot) is not False

    (out / "config.toml").write_text(_toml_of(portable(config)))
    model.learn(total_timesteps=timesteps, callback=Evaluation(), progress_bar=progress)
    if not curves or curves[-1]["timesteps"] != model.num_timesteps:
        checkpoint()
    model.save(checkpoints / "last_model.zip")
    normalized.save(str(checkpoints / "last_vecnormalize.pkl"))
    shutil.rmtree(candidate, ignore_errors=True)
    venv.close()
    return {"best": best, "curves": curves}


def _toml_of(config: Mapping[str, Any]) -> str:
    """The resolved config as TOML (scalars, lists and one level of tables), for the record."""
    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    lines = ["# The configuration of this training run, as resolved by valveless.train (paths relative",
             "# to the repository's root), for the backend "
             f"{config.get('backend', training.DEFAULT_BACKEND)} (--backend).",
             f"name = {value(config['name'])}", ""]
    for section in ("env", "normalize", "eval"):
        table = config[section]
        lines.append(f"[{section}]")
        lines += [f"{k} = {value(v)}" for k, v in table.items() if not isinstance(v, Mapping)]
        for k, v in table.items():
            if isinstance(v, Mapping):
                lines.append(f"[{section}.{k}]")
                lines += [f"{kk} = {value(vv)}" for kk, vv in v.items()]
        lines.append("")
    algo = config["algorithm"]
    lines.append(f"[{algo}]")
    lines += [f"{k} = {value(v)}" for k, v in config["hyperparameters"].items()]
    lines.append(f"[{algo}.policy]")
    lines += [f"{k} = {value(v)}" for k, v in config["policy"].items()]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m valveless.train", description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", choices=ALGORITHMS, required=True,
                        help="; ".join(f"{b}: {', '.join(a)}" for b, a in training.ALGORITHMS.items()))
    parser.add_argument("--backend", choices=tuple(training.ALGORITHMS), default=training.DEFAULT_BACKEND,
                        help="the learner: sb3 (stable-baselines3 on torch, default) or sbx (its JAX implementation)")
    parser.add_argument("--config", required=True, help="training config (policies/configs/*.toml)")
    parser.add_argument("--timesteps", type=int, required=True, help="environment steps to train")
    parser.add_argument("--seed", type=int, default=0, help="run seed (learner, environments)")
    parser.add_argument("--out", required=True, help="policy directory to write")
    parser.add_argument("--threads", type=int, default=1, help="learner and batch threads (1 = reproducible)")
    parser.add_argument("--tensorboard", default=None, help="TensorBoard log folder (needs tensorboard)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--tune", default=None, metavar="SWEEP_TOML",
                        help="a Ray Tune sweep of this training (valveless.distributed.tune); the best trial goes to --out")
    parser.add_argument("--ray", default=None, metavar="ADDRESS",
                        help="with --tune: the Ray cluster (auto, HOST:PORT, ray://HOST:PORT; default local)")
    args = parser.parse_args(argv)
    if args.ray is not None and args.tune is None:
        parser.error(f"--ray {args.ray}: a single training runs here; --ray is for a sweep (--tune SWEEP_TOML)")
    if args.timesteps < 1:
        parser.error(f"--timesteps must be ≥ 1, got {args.timesteps}")
    if args.seed < 0:
        parser.error(f"--seed must be ≥ 0, got {args.seed}")
    if args.threads < 1:
        parser.error(f"--threads must be ≥ 1, got {args.threads}")
    try:
        config = load_config(args.config, args.algo, args.backend)
    except (ConfigError, FileNotFoundError) as e:
        parser.error(str(e))
    if args.tensorboard is not None:
        try:
            import tensorboard  # noqa: F401
        except ImportError:
            parser.error("--tensorboard needs the tensorboard package (pip install tensorboard)")
    progress = not args.no_progress
    if progress:
        try:
            import rich  # noqa: F401
            import tqdm  # noqa: F401
        except ImportError:
            progress = False
    command = _portable_command(["python -m valveless.train", *(argv if argv is not None else sys.argv[1:])])
    if args.tune is not None:
        from valveless.distributed import tune

        try:
            report = tune.tune_training(args.tune, config, timesteps=args.timesteps, seed=args.seed,
                                        out=Path(args.out), address=args.ray or "local", command=command)
        except (tune.TuneConfigError, FileNotFoundError, ImportError, ConnectionError) as e:
            parser.error(str(e))
        print(report)
        return 0
    try:
        summary = train(config, timesteps=args.timesteps, seed=args.seed, out=Path(args.out),
                        threads=args.threads, progress=progress, tensorboard=args.tensorboard,
                        command=command)
    except ConfigError as e:
        parser.error(str(e))
    best = summary["best"]
    print(f"best evaluation score {best['score']:.2f} at {best['timesteps']} steps -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
