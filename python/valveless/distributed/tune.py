"""Ray Tune sweeps: of the SB3 training, and of a classical controller's gains on a suite.

**Training** (``python -m valveless.train --algo A --config C --timesteps N --out DIR --ray
ADDRESS --tune sweep.toml``): every trial is one run of :func:`valveless.train.train` on one
CPU, its config the base config ``C`` with the trial's values of the search space, and it
reports after every evaluation: ``eval_score`` (the benchmark's score of the checkpoint on the
config's held-out ``[eval] seeds``, the metric), ``best_eval_score`` and ``timesteps`` (the
scheduler's time). The best trial (highest ``best_eval_score``) is exported to ``DIR`` as a
policy directory like the committed ones (``policy.safetensors``, ``manifest.json``,
``config.toml``, ``curves.json``, ``curves.svg``), with ``tune.json`` (every trial's values and
scores); its files reach the driver through a Ray actor, so no file system is shared between
the nodes.

**Gains** (``python -m valveless.bench --suite S --controllers SPEC --seeds R --ray ADDRESS
--tune gains.toml --out DIR``): every trial runs ``SPEC`` with the trial's configuration on
every scenario of the suite for the ``tuning_seeds``, one seed after the other, and reports the
mean score so far (``score``; time: ``seeds``). The best configuration goes to
``DIR/gains.json``; then the default and the tuned controller (named ``"SPEC tuned"``) run on
the ranking seeds ``R`` as one sweep (:mod:`valveless.distributed.sweep`), written to ``--json``
as a results file, and the report says what tuning changed in the leaderboard.

A sweep file (TOML; examples in ``policies/configs/tune-*.toml``)::

    [tune]
    num_samples = 8          # trials
    max_concurrent = 2       # trials at once (0: as many as the cluster's CPUs allow)
    scheduler = "asha"       # or "fifo" (every trial to the end)
    grace_evaluations = 2    # ASHA: evaluations (seeds, for gains) before a trial can be stopped
    reduction_factor = 3     # ASHA: keep about 1 in reduction_factor at each rung
    search_seed = 0          # draws of the search space (the same seed, the same trials)
    tuning_seeds = "1001..1005"   # gains only: the seeds the gains are tuned on

    [space]                  # dotted keys; each value a constant or one distribution
    "ppo.learning_rate" = { loguniform = [1e-4, 1e-3] }
    "ppo.policy.net_arch" = { choice = [[64, 64], [128, 128]] }
    "env.reward_weights.rate" = { uniform = [2.0, 6.0] }
    seed = { choice = [0, 1, 2] }   # the run seed (training) — `randint = [a, b]` is inclusive

For training, keys name ``seed``, ``env.<option>``, ``env.reward_weights.<weight>``,
``normalize.<key>`` or ``<algo>.<hyperparameter>`` / ``<algo>.policy.<key>``; for gains, the
fields of the controller's configuration (``p.gain_per_m``, or ``gain_per_m`` for a single
controller). Files the configs name (scenario and suite files) are read by the trials at the
paths the driver resolved, so on a cluster they must exist at those paths on every node.
"""

from __future__ import annotations

import copy
import json
import math
import tempfile
import time
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from valveless.distributed import connect

#: Keys of ``[tune]``.
TUNE_KEYS = {"num_samples", "max_concurrent", "scheduler", "grace_evaluations", "reduction_factor",
             "search_seed", "cpus_per_trial", "tuning_seeds"}
SCHEDULERS = ("asha", "fifo")
DISTRIBUTIONS = ("choice", "uniform", "loguniform", "randint")
#: The files of a trial's output that make the exported policy directory.
EXPORT_FILES = ("policy.safetensors", "manifest.json", "config.toml", "curves.json", "curves.svg")


class TuneConfigError(ValueError):
    """A sweep file that cannot be used, naming the file, the key and the value."""


def load_sweep(path: str | Path, *, gains: bool) -> dict[str, Any]:
    """Reads and checks a sweep file (module docs); distributions stay as ``(kind, args)``."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise TuneConfigError(f"--tune {path}: not valid TOML: {e}") from None
    unknown = sorted(set(doc) - {"tune", "space"})
    if unknown:
        raise TuneConfigError(f"--tune {path}: unknown table(s) {unknown} (known: tune, space)")
    settings = dict(doc.get("tune", {}))
    bad = sorted(set(settings) - TUNE_KEYS)
    if bad:
        raise TuneConfigError(f"--tune {path}: unknown key(s) {bad} in [tune] (known: {', '.join(sorted(TUNE_KEYS))})")

    def integer(key: str, default: int, low: int) -> int:
        value = settings.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise TuneConfigError(f"--tune {path}: [tune] {key} = {value!r}: must be a whole number ≥ {low}")
        return value

    out: dict[str, Any] = {
        "num_samples": integer("num_samples", 8, 1),
        "max_concurrent": integer("max_concurrent", 0, 0),
        "grace_evaluations": integer("grace_evaluations", 1, 1),
        "search_seed": integer("search_seed", 0, 0),
        "cpus_per_trial": integer("cpus_per_trial", 1, 1),
        "scheduler": settings.get("scheduler", "asha"),
        "reduction_factor": settings.get("reduction_factor", 3),
    }
    if out["scheduler"] not in SCHEDULERS:
        raise TuneConfigError(f"--tune {path}: [tune] scheduler = {out['scheduler']!r}: use one of {SCHEDULERS}")
    rf = out["reduction_factor"]
    if isinstance(rf, bool) or not isinstance(rf, (int, float)) or not rf > 1:
        raise TuneConfigError(f"--tune {path}: [tune] reduction_factor = {rf!r}: must be a number > 1")
    if gains:
        from valveless import _core

        text = settings.get("tuning_seeds", "1001..1005")
        try:
            out["tuning_seeds"] = _core.parse_seeds(str(text))
        except ValueError as e:
            raise TuneConfigError(f"--tune {path}: [tune] tuning_seeds = {text!r}: {e}") from None
    elif "tuning_seeds" in settings:
        raise TuneConfigError(f"--tune {path}: [tune] tuning_seeds is for tuning gains (python -m valveless.bench --tune)")
    space: dict[str, Any] = {}
    for key, value in doc.get("space", {}).items():
        where = f"--tune {path}: [space] {key!r}"
        if isinstance(value, Mapping):
            if len(value) != 1 or next(iter(value)) not in DISTRIBUTIONS:
                raise TuneConfigError(f"{where} = {value!r}: give one of {', '.join(DISTRIBUTIONS)} (or a constant)")
            kind, args = next(iter(value.items()))
            if kind == "choice":
                if not isinstance(args, list) or not args:
                    raise TuneConfigError(f"{where}: choice = {args!r}: must be a non-empty list")
            else:
                if (not isinstance(args, list) or len(args) != 2
                        or not all(isinstance(a, (int, float)) and not isinstance(a, bool) for a in args)
                        or not args[0] < args[1] or (kind == "loguniform" and args[0] <= 0)
                        or (kind == "randint" and not all(isinstance(a, int) for a in args))):
                    raise TuneConfigError(
                        f"{where}: {kind} = {args!r}: must be [low, high] with low < high"
                        + (" and low > 0" if kind == "loguniform" else "")
                        + (", whole numbers" if kind == "randint" else "")
                    )
            space[key] = (kind, args)
        else:
            space[key] = ("constant", value)
    if not space:
        raise TuneConfigError(f"--tune {path}: [space] is empty: nothing to tune")
    out["space"] = space
    out["path"] = str(path)
    return out


def _search_space(space: Mapping[str, tuple[str, Any]]) -> dict[str, Any]:
    from ray import tune

    make = {
        "choice": lambda a: tune.choice(a),
        "uniform": lambda a: tune.uniform(a[0], a[1]),
        "loguniform": lambda a: tune.loguniform(a[0], a[1]),
        "randint": lambda a: tune.randint(a[0], a[1] + 1),
        "constant": lambda a: a,
    }
    return {key: make[kind](args) for key, (kind, args) in space.items()}


def _scheduler(sweep: Mapping[str, Any], time_attr: str, max_t: int, grace: int) -> Any:
    from ray.tune.schedulers import ASHAScheduler, FIFOScheduler

    if sweep["scheduler"] == "fifo":
        return FIFOScheduler()
    return ASHAScheduler(time_attr=time_attr, max_t=max(max_t, grace), grace_period=grace,
                         reduction_factor=sweep["reduction_factor"])


def apply_training_overrides(config: Mapping[str, Any], params: Mapping[str, Any], seed: int) -> tuple[dict[str, Any], int]:
    """The training config and run seed of a trial: ``config`` with ``params`` (dotted keys,
    module docs) set."""
    from valveless import train

    out = copy.deepcopy(dict(config))
    algo = out["algorithm"]
    for key, value in params.items():
        parts = key.split(".")
        if key == "seed":
            seed = int(value)
        elif parts[0] == "env" and len(parts) == 2 and parts[1] in train.ENV_KEYS:
            out["env"][parts[1]] = value
        elif parts[0] == "env" and len(parts) == 3 and parts[1] == "reward_weights":
            out["env"].setdefault("reward_weights", {})[parts[2]] = value
        elif parts[0] == "normalize" and len(parts) == 2 and parts[1] in train.NORMALIZE_KEYS:
            out["normalize"][parts[1]] = value
        elif parts[0] == algo and len(parts) == 3 and parts[1] == "policy" and parts[2] in train.POLICY_KEYS:
            out["policy"][parts[2]] = value
        elif parts[0] == algo and len(parts) == 2 and parts[1] != "policy":
            out["hyperparameters"][parts[1]] = value
        else:
            raise TuneConfigError(
                f"[space] {key!r}: not a key of the {algo} training (seed, env.<option>, "
                f"env.reward_weights.<weight>, normalize.<key>, {algo}.<hyperparameter>, {algo}.policy.<key>)"
            )
    return out, seed


def _policy_store(ray: Any) -> Any:
    """An actor keeping each trial's best export, so the driver gets it from any node."""

    class PolicyStore:
        def __init__(self) -> None:
            self.best: dict[str, tuple[float, dict[str, bytes]]] = {}

        def put(self, trial: str, score: float, files: dict[str, bytes]) -> None:
            if trial not in self.best or score > self.best[trial][0]:
                self.best[trial] = (score, files)

        def get(self, trial: str) -> tuple[float, dict[str, bytes]] | None:
            return self.best.get(trial)

    return ray.remote(num_cpus=0)(PolicyStore).remote()


def _training_trial(params: Mapping[str, Any], *, base: Mapping[str, Any], seed: int, timesteps: int,
                    store: Any, command: str) -> None:
    import ray
    from ray import tune

    from valveless import train

    config, run_seed = apply_training_overrides(base, params, seed)
    trial = tune.get_context().get_trial_id()
    with tempfile.TemporaryDirectory(prefix="valveless-trial-") as tmp:
        out = Path(tmp)

        def report(point: Mapping[str, Any], best: Mapping[str, Any]) -> None:
            if best["timesteps"] == point["timesteps"]:
                files = {name: (out / name).read_bytes() for name in EXPORT_FILES if (out / name).exists()}
                ray.get(store.put.remote(trial, float(best["score"]), files))
            tune.report({"eval_score": point["eval_score"], "best_eval_score": best["score"],
                         "eval_rms_error_m": point["eval_rms_error_m"], "timesteps": point["timesteps"]})

        train.train(config, timesteps=timesteps, seed=run_seed, out=out, threads=1, progress=False,
                    command=f"{command} (trial {trial}: {json.dumps(dict(params), sort_keys=True)})",
                    on_evaluation=report)


def _fit(ray: Any, trainable: Any, sweep: Mapping[str, Any], metric: str, scheduler: Any, name: str,
         storage: Path) -> Any:
    from ray import tune
    from ray.tune.search.basic_variant import BasicVariantGenerator

    tuner = tune.Tuner(
        tune.with_resources(trainable, {"cpu": sweep["cpus_per_trial"]}),
        param_space=_search_space(sweep["space"]),
        tune_config=tune.TuneConfig(
            metric=metric, mode="max", scheduler=scheduler, num_samples=sweep["num_samples"],
            search_alg=BasicVariantGenerator(max_concurrent=sweep["max_concurrent"],
                                             random_state=sweep["search_seed"]),
        ),
        run_config=tune.RunConfig(name=name, storage_path=str(storage.resolve()), verbose=0),
    )
    return tuner.fit()


def _trials(grid: Any, metric: str, params: Sequence[str]) -> list[dict[str, Any]]:
    trials = []
    for result in grid:
        if result.metrics is None or metric not in result.metrics:
            trials.append({"trial_id": None, "error": str(result.error), "params": {}})
            continue
        best = max((row[metric] for row in result.metrics_dataframe.to_dict("records")
                    if row.get(metric) is not None), default=result.metrics[metric])
        trials.append({
            "trial_id": result.metrics["trial_id"],
            "params": {k: result.config.get(k) for k in params},
            metric: float(best),
            "reported": int(result.metrics.get("training_iteration", 0)),
        })
    trials.sort(key=lambda t: -t.get(metric, -math.inf))
    return trials


def tune_training(sweep_path: str | Path, config: Mapping[str, Any], *, timesteps: int, seed: int, out: Path,
                  address: str, command: str = "") -> str:
    """Runs a Tune sweep of the training ``config`` (as :func:`valveless.train.load_config`
    returns it) and exports the best trial to ``out``; returns the report."""
    sweep = load_sweep(sweep_path, gains=False)
    # Every key is checked before the cluster is asked for anything.
    probe = {k: (a if kind == "constant" else a[0]) for k, (kind, a) in sweep["space"].items()}
    try:
        apply_training_overrides(config, probe, seed)
    except TuneConfigError as e:
        raise TuneConfigError(f"--tune {sweep_path}: {e}") from None
    ray = connect(address)
    from ray import tune

    store = _policy_store(ray)
    every = int(config["eval"]["every_steps"])
    scheduler = _scheduler(sweep, "timesteps", timesteps, every * sweep["grace_evaluations"])
    trainable = tune.with_parameters(_training_trial, base=dict(config), seed=seed, timesteps=timesteps,
                                     store=store, command=command)
    started = time.monotonic()
    out.mkdir(parents=True, exist_ok=True)
    grid = _fit(ray, trainable, sweep, "best_eval_score", scheduler, f"valveless-{config['name']}",
                out / "tune-runs")
    trials = _trials(grid, "best_eval_score", list(sweep["space"]))
    finished = [t for t in trials if t["trial_id"] is not None]
    if not finished:
        raise RuntimeError(f"--tune {sweep_path}: no trial reported an evaluation: {trials}")
    best = finished[0]
    stored = ray.get(store.get.remote(best["trial_id"]))
    if stored is None:
        raise RuntimeError(f"--tune {sweep_path}: the best trial {best['trial_id']} left no export")
    for name, data in stored[1].items():
        tmp = out / f".{name}.tmp"
        tmp.write_bytes(data)
        tmp.replace(out / name)
    summary = {
        "metric": "best_eval_score (the benchmark's mean score on [eval] seeds, best checkpoint)",
        "sweep": sweep["path"], "command": command, "timesteps": timesteps,
        "evaluation_seeds": list(config["eval"]["seeds"]), "best": best, "trials": trials,
        "wall_time_s": round(time.monotonic() - started, 1),
    }
    (out / "tune.json").write_text(json.dumps(summary, indent=1) + "\n")
    lines = [f"{len(finished)} trials of {config['algorithm']} ({sweep['scheduler']}), "
             f"best_eval_score per trial (on eval seeds {config['eval']['seeds'][0]}…{config['eval']['seeds'][-1]}):"]
    lines += [f"  {t['best_eval_score']:7.2f}  {json.dumps(t['params'], sort_keys=True)}" for t in finished]
    lines.append(f"best trial {best['trial_id']} -> {out} (policy.safetensors, manifest.json, tune.json); "
                 f"rank it on other seeds: valveless bench --controllers policy:{out} --seeds 1..5")
    return "\n".join(lines)


def _gains_config(spec: str, params: Mapping[str, Any]) -> dict[str, Any]:
    """A controller configuration (``valveless.controllers.make``'s) from dotted keys."""
    parts = [p.strip() for p in spec.split("+")]
    config: dict[str, Any] = {}
    for key, value in params.items():
        head, _, field = key.partition(".")
        if field and len(parts) > 1:
            if head not in parts:
                raise TuneConfigError(f"[space] {key!r}: `{head}` is not a part of `{spec}` (parts: {', '.join(parts)})")
            config.setdefault(head, {})[field] = value
        elif not field and len(parts) == 1:
            config[key] = value
        else:
            raise TuneConfigError(
                f"[space] {key!r}: name a field of `{spec}`'s configuration "
                + ("as <part>.<field>" if len(parts) > 1 else "as <field>")
            )
    return config


def _gains_trial(params: Mapping[str, Any], *, suite: str, suite_text: str | None, spec: str,
                 scenarios: Sequence[str], seeds: Sequence[int]) -> None:
    from ray import tune

    from valveless import _core

    config = _gains_config(spec, params)
    scores: list[float] = []
    for done, seed in enumerate(seeds, start=1):
        runs = _core.bench_cells(suite, [(spec, s, seed) for s in scenarios], suite_text=suite_text, config=config)
        scores += [r["score"] for r in runs]
        tune.report({"score": sum(scores) / len(scores), "seeds": done,
                     "failed": sum(1 for r in runs if r["failed"])})


def tune_gains(sweep_path: str | Path, *, suite: str, controllers: Sequence[str], seeds: Sequence[int],
               address: str, out: Path, runtime_env: dict[str, Any] | None = None,
               results: Path | None = None) -> str:
    """Tunes the configuration of the one controller of ``controllers`` on ``suite`` (module
    docs), writes ``out/gains.json`` and, ranked on ``seeds``, the results of the default and
    the tuned controller to ``results``; returns the report."""
    from valveless import _core
    from valveless.distributed import sweep as distributed

    sweep = load_sweep(sweep_path, gains=True)
    if len(controllers) != 1 or "policy:" in controllers[0]:
        raise TuneConfigError(f"--tune {sweep_path}: tune one classical controller at a time (--controllers {','.join(controllers)})")
    spec = controllers[0]
    # The lower end of every range (the first choice): one cell checks that the controller
    # takes every key, before the cluster is asked for anything.
    probe = {k: (a if kind == "constant" else a[0]) for k, (kind, a) in sweep["space"].items()}
    try:
        base = distributed.Sweep.of(suite, [spec], list(seeds))
        _core.bench_cells(suite, [(spec, base.scenarios[0], sweep["tuning_seeds"][0])],
                          suite_text=base.suite_text, config=_gains_config(spec, probe))
    except ValueError as e:
        raise TuneConfigError(f"--tune {sweep_path}: {e}") from None
    ray = connect(address, runtime_env=runtime_env)
    from ray import tune

    tuning_seeds = sweep["tuning_seeds"]
    scheduler = _scheduler(sweep, "seeds", len(tuning_seeds), sweep["grace_evaluations"])
    trainable = tune.with_parameters(_gains_trial, suite=suite, suite_text=base.suite_text, spec=spec,
                                     scenarios=base.scenarios, seeds=tuning_seeds)
    out.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    grid = _fit(ray, trainable, sweep, "score", scheduler, f"valveless-gains-{spec.replace('+', '_')}",
                out / "tune-runs")
    trials = _trials(grid, "score", list(sweep["space"]))
    finished = [t for t in trials if t["trial_id"] is not None and t["reported"] == len(tuning_seeds)]
    if not finished:
        raise RuntimeError(f"--tune {sweep_path}: no trial ran every tuning seed: {trials}")
    best = finished[0]
    gains = _gains_config(spec, best["params"])
    tuned_name = f"{spec} tuned"
    (out / "gains.json").write_text(json.dumps({
        "controller": spec, "config": gains, "suite": suite, "tuning_seeds": tuning_seeds,
        "tuning_score": best["score"], "trials": trials, "sweep": sweep["path"],
        "wall_time_s": round(time.monotonic() - started, 1),
    }, indent=1) + "\n")
    # The default and the tuned controller on the ranking seeds, as one results file.
    ranked = distributed.Sweep(suite, [spec, tuned_name], list(seeds), base.suite_text, base.scenarios,
                               base.policies, configs={tuned_name: (spec, gains)})
    swept = distributed.run(ranked, address, runtime_env=runtime_env)
    if results is not None:
        tmp = results.with_name(results.name + ".tmp")
        tmp.write_text(swept.text)
        tmp.replace(results)
    board = json.loads(swept.text)["leaderboard"]
    rows = {row["controller"]: row for row in board}
    before, after = rows[spec], rows[tuned_name]
    changed = [f"{s}: {a:.1f} → {b:.1f}" for (s, a), (_, b) in zip(before["scenario_scores"], after["scenario_scores"])]
    lines = [
        f"tuned `{spec}` on suite {suite} (tuning seeds {tuning_seeds[0]}…{tuning_seeds[-1]}, "
        f"{len(finished)} complete trials of {len(trials)}): {json.dumps(gains, sort_keys=True)} -> {out / 'gains.json'}",
        f"ranked on seeds {', '.join(map(str, seeds))}: score {before['score']:.1f} → {after['score']:.1f}, "
        f"rank {before['rank']} → {after['rank']} of {len(board)}, mean RMS error "
        f"{1e3 * before['mean_rms_error_m']:.2f} → {1e3 * after['mean_rms_error_m']:.2f} mm, "
        f"failed runs {before['failed_runs']} → {after['failed_runs']}",
        "per scenario: " + "; ".join(changed),
        "",
        _core.leaderboard_markdown(swept.text),
    ]
    return "\n".join(lines)

