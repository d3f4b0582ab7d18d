"""``valveless bench`` from Python, on this machine or as Ray tasks on a cluster (DESIGN §6, §9).

Run as::

    python -m valveless.bench --suite thesis-v1 --controllers hybrid+vl,policy:policies/ppo-vl \\
        --seeds 5 [--ray auto|HOST:PORT|local] --json results.json

Without ``--ray`` the suite runs on this machine's threads through the benchmark's own
``run_suite``, as ``valveless bench`` runs it, and Ray is not needed. With ``--ray`` every
(controller, scenario, seed) cell is a Ray task on the cluster (:mod:`valveless.distributed.sweep`).
Either way the ``--json`` file is a ``valveless.results/2`` file that ``valveless leaderboard``
reads and merges, identical to the local ``valveless bench --json`` file for the same suite,
controllers and seeds but for the timings (``wall_time_s``, ``compute_ns_per_update``).

``--tune gains.toml`` tunes the gains of the one classical controller of ``--controllers`` on
the suite with Ray Tune instead (:mod:`valveless.distributed.tune`), and writes the results of
the default and the tuned gains side by side. Guide: ``docs/ray.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from valveless import _core


def write_atomically(path: Path, text: str) -> None:
    """Writes through a temporary file and a rename, so a reader never sees half a file."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m valveless.bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("--suite", default="thesis-v1", help="a built-in suite (thesis-v1, robustness-v1) or a suite file")
    parser.add_argument("--controllers", default="all",
                        help="comma-separated controller specs (policy:<dir> too); all = every classical one")
    parser.add_argument("--seeds", default="5", help="a count 5 (seeds 1…5), a range 101..105 or a list 1,7,9")
    parser.add_argument("--json", type=Path, default=None, help="write the results (valveless.results/2) here")
    parser.add_argument("--markdown", type=Path, default=None, help="write the leaderboard as Markdown here")
    parser.add_argument("--ray", default=None, metavar="ADDRESS",
                        help="run the cells as Ray tasks: auto (the cluster this machine joined), "
                             "HOST:PORT, ray://HOST:PORT, or local (a Ray instance for this run)")
    parser.add_argument("--runtime-env", default=None, metavar="JSON",
                        help='Ray runtime environment of the tasks, e.g. \'{"working_dir": "."}\'')
    parser.add_argument("--cells-per-task", type=int, default=1,
                        help="cells each Ray task runs one after the other (fewer, longer tasks)")
    parser.add_argument("--tune", type=Path, default=None, metavar="GAINS_TOML",
                        help="tune the gains of the one controller of --controllers on the suite (Ray Tune)")
    parser.add_argument("--out", type=Path, default=None,
                        help="with --tune: folder for the tuned gains and the tuning report")
    parser.add_argument("--quiet", action="store_true", help="no progress")
    args = parser.parse_args(argv)
    if args.cells_per_task < 1:
        parser.error(f"--cells-per-task must be ≥ 1, got {args.cells_per_task}")
    if args.runtime_env is not None and args.ray is None:
        parser.error("--runtime-env is for Ray tasks: give --ray ADDRESS too")
    runtime_env = None
    if args.runtime_env is not None:
        try:
            runtime_env = json.loads(args.runtime_env)
        except json.JSONDecodeError as e:
            parser.error(f"--runtime-env {args.runtime_env!r}: not JSON: {e}")
        if not isinstance(runtime_env, dict):
            parser.error(f"--runtime-env {args.runtime_env!r}: must be a JSON object")
    try:
        seeds = _core.parse_seeds(args.seeds)
    except ValueError as e:
        parser.error(f"--seeds {args.seeds!r}: {e}")
    try:
        _core.suite_info(args.suite)
    except (ValueError, OSError) as e:
        parser.error(f"--suite {args.suite!r}: {e}")
    try:
        controllers = _core.resolve_controllers(args.controllers)
    except ValueError as e:
        parser.error(f"--controllers {args.controllers!r}: {e}")
    for warning in _core.seed_overlap_warnings(controllers, seeds):
        print(warning, file=sys.stderr)

    if args.tune is not None:
        from valveless.distributed import tune

        if args.out is None:
            parser.error("--tune needs --out DIR (the tuned gains and the report go there)")
        try:
            report = tune.tune_gains(args.tune, suite=args.suite, controllers=controllers, seeds=seeds,
                                     address=args.ray or "local", runtime_env=runtime_env, out=args.out,
                                     results=args.json)
        except (tune.TuneConfigError, ImportError, ConnectionError) as e:
            parser.error(str(e))
        print(report)
        return 0

    started = time.monotonic()
    if args.ray is None:
        from valveless.distributed.sweep import Sweep

        sweep = Sweep.of(args.suite, controllers, seeds)
        text = _core.bench_suite(args.suite, controllers, seeds, suite_text=sweep.suite_text)
        where = "on this machine"
    else:
        from valveless.distributed import RayNotInstalled, sweep as distributed

        try:
            swept = distributed.run(
                distributed.Sweep.of(args.suite, controllers, seeds), args.ray,
                cells_per_task=args.cells_per_task, runtime_env=runtime_env,
                progress=None if args.quiet else distributed.print_progress,
            )
        except (RayNotInstalled, ConnectionError) as e:
            parser.error(str(e))
        except RuntimeError as e:
            # A task that failed for good (Ray's error names the cell and the worker's reason).
            print(f"error: {e}", file=sys.stderr)
            return 1
        text = swept.text
        where = f"as {swept.tasks} Ray tasks on {len(set(swept.nodes.values()))} nodes"
    results = json.loads(text)
    print(
        f"suite `{results['suite']['name']}` v{results['suite']['version']}: {len(controllers)} controllers × "
        f"{len(results['presets'])} scenarios × {len(seeds)} seeds = {len(results['runs'])} runs "
        f"in {time.monotonic() - started:.1f} s {where}\n"
    )
    print(_core.leaderboard_markdown(text))
    for r in results["runs"]:
        if r["failed"]:
            print(f"failed: {r['controller']} on {r['scenario']} seed {r['seed']}: {r['failure'] or ''}")
    if args.json is not None:
        write_atomically(args.json, text)
    if args.markdown is not None:
        write_atomically(args.markdown, _core.leaderboard_markdown(text, scenarios=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
