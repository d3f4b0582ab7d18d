"""A benchmark sweep on a Ray cluster: every (controller, scenario, seed) cell of a suite as a
Ray task through the Rust benchmark, gathered into the results file ``valveless bench`` writes.

Each task runs ``_core.bench_cells`` (the benchmark's own ``run_one`` per cell, GIL released)
on ``cells_per_task`` cells; the driver checks that every cell came back exactly once and hands
the runs to ``_core.bench_results``, which orders and ranks them with the benchmark's code. So
the file is the one ``valveless bench --json`` writes for the same suite, controllers and
seeds, timings (``wall_time_s``, ``compute_ns_per_update``) aside.

What travels with the tasks, so that a worker needs only the installed package:

- a suite file's text (a built-in suite travels by name); it is parsed as the file at its
  path, so scenario files it names by a relative path must be there on the workers too (a
  runtime environment's ``working_dir``, or a shared file system);
- the two files of each learned policy (``policy:<dir>``: ``policy.safetensors``,
  ``manifest.json``), put once into Ray's object store; a worker writes them into a folder of
  its temporary directory named by their SHA-256 and runs the policy from there; the results
  name the policy as given.

A task whose worker dies (a killed process, a lost node) is run again by Ray
(``max_retries``); a run's result is the same wherever and however often it runs, and the
driver keeps one result per cell.
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from valveless import _core
from valveless import policy as policy_export
from valveless.distributed import connect, import_ray

#: How many times Ray runs a task again after its worker died.
MAX_RETRIES = 5
#: The Ray task's name (also the worker's process title while it runs: ``ray::<name>``).
TASK_NAME = "valveless_bench_cells"
#: The files of a policy export that a worker needs.
POLICY_FILES = (policy_export.WEIGHTS_FILE, policy_export.MANIFEST_FILE)

#: A cell: (controller spec, scenario name, episode seed).
Cell = tuple[str, str, int]


@dataclass
class Sweep:
    """What a sweep runs: the suite (a built-in name or a file, with the file's text), the
    controllers (checked, ``all`` expanded), the seeds, and the files of the learned policies
    among the controllers (:func:`policy_bundle`, read when the sweep is made)."""

    suite: str
    controllers: list[str]
    seeds: list[int]
    suite_text: str | None
    scenarios: list[str]
    policies: dict[str, dict[str, Any]]
    #: Controllers that run a spec with a configuration: results name → (spec, configuration)
    #: (a tuned controller beside its default).
    configs: dict[str, tuple[str, dict[str, Any]]] = field(default_factory=dict)

    @classmethod
    def of(cls, suite: str, controllers: str | Sequence[str], seeds: str | Sequence[int]) -> Sweep:
        """Reads and checks the suite, the controllers (a comma-separated list or a sequence)
        and the seeds (``--seeds`` syntax or a sequence), as ``valveless bench`` does."""
        info = _core.suite_info(suite)
        text = None if info["builtin"] else Path(suite).read_text(encoding="utf-8")
        spec = controllers if isinstance(controllers, str) else ",".join(controllers)
        seed_list = _core.parse_seeds(seeds) if isinstance(seeds, str) else [int(s) for s in seeds]
        checked = _core.resolve_controllers(spec)
        return cls(suite, checked, seed_list, text, list(info["scenarios"]), policy_bundle(checked))

    def cells(self) -> list[Cell]:
        """Every cell, in the order of the benchmark's results."""
        return [(c, s, seed) for c in self.controllers for s in self.scenarios for seed in self.seeds]

    def results(self, runs: Sequence[Mapping[str, Any]], wall_time_s: float) -> str:
        """The results file's text of the runs of every cell."""
        return _core.bench_results(self.suite, self.controllers, self.seeds, list(runs), wall_time_s,
                                   suite_text=self.suite_text)


@dataclass
class SweepResult:
    """A finished sweep: the results file's text, and for each cell the Ray node and the
    worker process (pid) whose result was kept."""

    text: str
    nodes: dict[Cell, str] = field(default_factory=dict)
    pids: dict[Cell, int] = field(default_factory=dict)
    wall_time_s: float = 0.0
    tasks: int = 0


def policy_bundle(controllers: Sequence[str]) -> dict[str, dict[str, Any]]:
    """For each ``policy:<dir>`` among the controllers' parts: its files' bytes and their
    digest, keyed by the directory as written."""
    bundle: dict[str, dict[str, Any]] = {}
    for spec in controllers:
        for part in spec.split("+"):
            part = part.strip()
            if not part.startswith("policy:") or part[len("policy:"):] in bundle:
                continue
            directory = part[len("policy:"):]
            files = {name: (Path(directory) / name).read_bytes() for name in POLICY_FILES}
            digest = hashlib.sha256()
            for name in POLICY_FILES:
                digest.update(name.encode() + b"\0" + files[name] + b"\0")
            bundle[directory] = {"digest": digest.hexdigest(), "files": files}
    return bundle


def _materialize(directory: str, entry: Mapping[str, Any]) -> str:
    """The folder on this machine holding the policy's files (written once per digest)."""
    root = Path(tempfile.gettempdir()) / "valveless-policies"
    target = root / entry["digest"]
    if not all((target / name).is_file() for name in POLICY_FILES):
        staging = root / f".{entry['digest']}.{os.getpid()}"
        staging.mkdir(parents=True, exist_ok=True)
        for name, data in entry["files"].items():
            (staging / name).write_bytes(data)
        try:
            os.rename(staging, target)
        except OSError:
            # Another worker of this machine wrote the same digest first: same bytes.
            for name in entry["files"]:
                (staging / name).unlink(missing_ok=True)
            staging.rmdir()
    return str(target)


def _local_spec(spec: str, policies: Mapping[str, Mapping[str, Any]]) -> str:
    """``spec`` with each ``policy:<dir>`` part pointing at the policy's local copy."""
    parts = []
    for part in spec.split("+"):
        part = part.strip()
        if part.startswith("policy:"):
            part = "policy:" + _materialize(part[len("policy:"):], policies[part[len("policy:"):]])
        parts.append(part)
    return "+".join(parts)


def run_cells(
    suite: str, suite_text: str | None, cells: Sequence[Cell],
    policies: Mapping[str, Mapping[str, Any]],
    configs: Mapping[str, tuple[str, Mapping[str, Any]]] | None = None,
) -> list[dict[str, Any]]:
    """Runs cells on this machine as the benchmark does, each result named by its cell's
    controller as given (the body of a sweep's task); a controller of ``configs`` runs its
    spec with its configuration."""
    configs = configs or {}
    runs: list[dict[str, Any] | None] = [None] * len(cells)
    for name in dict.fromkeys(c for c, _, _ in cells):
        spec, config = configs.get(name, (name, None))
        mine = [i for i, (c, _, _) in enumerate(cells) if c == name]
        local = [(_local_spec(spec, policies), cells[i][1], cells[i][2]) for i in mine]
        for i, run_result in zip(mine, _core.bench_cells(suite, local, suite_text=suite_text, config=config),
                                 strict=True):
            run_result["controller"] = name
            runs[i] = run_result
    return runs  # type: ignore[return-value]


def valveless_bench_cells(
    suite: str, suite_text: str | None, cells: Sequence[Cell],
    policies: Mapping[str, Mapping[str, Any]],
    configs: Mapping[str, tuple[str, Mapping[str, Any]]] | None = None,
) -> tuple[list[dict[str, Any]], str, int]:
    """The body of a sweep's Ray task: :func:`run_cells`, the id of the node it ran on and the
    worker's pid."""
    ray = import_ray()
    runs = run_cells(suite, suite_text, cells, policies, configs)
    return runs, ray.get_runtime_context().get_node_id(), os.getpid()


def _task(ray: Any) -> Any:
    """The Ray task: one CPU, run again if its worker dies, spread over the nodes (cells are
    CPU-bound and alike)."""
    return ray.remote(num_cpus=1, max_retries=MAX_RETRIES, retry_exceptions=False,
                      scheduling_strategy="SPREAD")(valveless_bench_cells)


def run(
    sweep: Sweep, address: str, *, cells_per_task: int = 1, runtime_env: dict[str, Any] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> SweepResult:
    """Runs every cell of ``sweep`` as Ray tasks on the cluster at ``address`` (see
    :func:`valveless.distributed.connect`) and returns the results file's text and where each
    cell ran. ``progress(done, total)`` is called as cells finish."""
    if cells_per_task < 1:
        raise ValueError(f"cells_per_task must be ≥ 1, got {cells_per_task}")
    ray = connect(address, runtime_env=runtime_env)
    started = time.monotonic()
    cells = sweep.cells()
    policies = ray.put(sweep.policies)
    task = _task(ray)
    chunks = [cells[i:i + cells_per_task] for i in range(0, len(cells), cells_per_task)]
    pending = {task.remote(sweep.suite, sweep.suite_text, chunk, policies, sweep.configs): chunk
               for chunk in chunks}
    by_cell: dict[Cell, dict[str, Any]] = {}
    nodes: dict[Cell, str] = {}
    pids: dict[Cell, int] = {}
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=len(pending), timeout=1.0)
        for ref in ready:
            chunk = pending.pop(ref)
            try:
                runs, node, pid = ray.get(ref)
            except ray.exceptions.RayError as e:
                for other in pending:
                    ray.cancel(other)
                raise RuntimeError(f"the task of cells {chunk} failed: {e}") from None
            for cell, run_result in zip(chunk, runs, strict=True):
                by_cell[cell] = run_result
                nodes[cell] = node
                pids[cell] = pid
        if progress is not None and ready:
            progress(len(by_cell), len(cells))
    wall = time.monotonic() - started
    text = sweep.results([by_cell[c] for c in cells], wall)
    return SweepResult(text=text, nodes=nodes, pids=pids, wall_time_s=wall, tasks=len(chunks))


def print_progress(done: int, total: int) -> None:
    """A one-line progress report on stderr."""
    print(f"\r{done}/{total} runs", end="" if done < total else "\n", file=sys.stderr, flush=True)


__all__ = ["Cell", "Sweep", "SweepResult", "import_ray", "policy_bundle", "run", "run_cells"]
