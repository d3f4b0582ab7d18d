"""Sweeps on a real Ray cluster (docs/ray.md): a head and a second node started on this machine,
inside a network namespace that has only loopback, so that every packet stays on 127.0.0.1 (Ray
takes another interface's address as its node address whenever one exists).

The cluster is started once for the module (``ray start --head`` and ``ray start --address``,
one CPU each) in a namespace made by ``unshare -n``; every Ray driver of the tests runs in it
through ``nsenter``. Teardown stops it with ``ray stop --force`` and checks that no Ray process
is left. The local comparison runs (and the CLI parity test) need no Ray.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from valveless import _core

ROOT = Path(__file__).resolve().parents[2]
PYTHON = sys.executable
RAY = str(Path(sys.executable).parent / "ray")
try:
    import ray  # noqa: F401

    HAVE_RAY = True
except ImportError:
    HAVE_RAY = False
needs_ray = pytest.mark.skipif(not HAVE_RAY, reason='Ray is not installed (pip install "valveless[ray]")')

#: Every process of the cluster and its drivers: the same authentication mode (loopback inside a
#: private namespace needs no token) and no usage statistics.
RAY_ENV = {"RAY_AUTH_MODE": "disabled", "RAY_USAGE_STATS_ENABLED": "0", "RAY_ADDRESS": "127.0.0.1:6379"}

#: Two built-in scenarios as a suite file (it travels to the workers as text).
TINY_SUITE = """\
schema = "valveless.suite/1"
name = "tiny"
version = "1.0.0"
description = "Two built-in scenarios, for the cluster tests"

[[scenarios]]
name = "step"
scenario = "step-143kg"

[[scenarios]]
name = "motor-speed-step"
scenario = "motor-speed-step"
"""


def timing_free(text: str) -> dict[str, Any]:
    """A results file without its timings (wall time, controller compute times)."""
    results = json.loads(text)
    results.pop("wall_time_s")
    for run in results["runs"]:
        run["metrics"].pop("compute_ns_per_update")
    for row in results["leaderboard"]:
        row.pop("compute_ns_per_update")
    return results


@dataclass
class Cluster:
    """A two-node Ray cluster inside the network namespace of process ``holder``."""

    holder: int
    temp_dir: str

    def enter(self) -> list[str]:
        return ["nsenter", "-t", str(self.holder), "-n"]

    def env(self) -> dict[str, str]:
        # TMPDIR: the workers' copies of shipped policies and the trials' folders go with the
        # cluster's files, removed at teardown.
        return {**os.environ, **RAY_ENV, "TMPDIR": self.temp_dir}

    def python(self, code: str, cwd: Path, timeout: float = 240) -> dict[str, Any]:
        """Runs ``code`` as a Ray driver in the namespace; it prints one JSON line last."""
        done = subprocess.run(
            [*self.enter(), PYTHON, "-c", textwrap.dedent(code)], cwd=cwd, env=self.env(),
            capture_output=True, text=True, timeout=timeout,
        )
        assert done.returncode == 0, f"{done.stdout[-3000:]}\n{done.stderr[-5000:]}"
        return json.loads(done.stdout.strip().splitlines()[-1])

    def run(self, argv: list[str], cwd: Path, timeout: float = 240) -> subprocess.CompletedProcess[str]:
        done = subprocess.run([*self.enter(), *argv], cwd=cwd, env=self.env(), capture_output=True,
                              text=True, timeout=timeout)
        assert done.returncode == 0, f"{argv}\n{done.stdout[-3000:]}\n{done.stderr[-5000:]}"
        return done


def _ray_processes(pattern: str) -> list[str]:
    found = subprocess.run(["pgrep", "-fa", pattern], capture_output=True, text=True)
    return [line for line in found.stdout.splitlines() if line.strip()]


@pytest.fixture(scope="module")
def cluster() -> Iterator[Cluster]:
    if not HAVE_RAY:
        pytest.skip('Ray is not installed (pip install "valveless[ray]")')
    # A short temp dir: Ray's socket paths must stay under the 107-byte limit.
    temp_dir = tempfile.mkdtemp(prefix="vlray-", dir="/tmp")
    holder = subprocess.Popen(["unshare", "-n", "sleep", "3600"])
    ours = os.readlink("/proc/self/ns/net")
    deadline = time.monotonic() + 10
    while os.readlink(f"/proc/{holder.pid}/ns/net") == ours:
        assert time.monotonic() < deadline, "unshare -n did not make a network namespace"
        time.sleep(0.01)
    c = Cluster(holder.pid, temp_dir)
    try:
        c.run(["ip", "link", "set", "lo", "up"], ROOT, timeout=10)
        c.run([RAY, "start", "--head", "--port=6379", "--num-cpus=1", "--disable-usage-stats",
               "--include-dashboard=false", f"--temp-dir={temp_dir}"], ROOT, timeout=180)
        c.run([RAY, "start", "--address=127.0.0.1:6379", "--num-cpus=1", "--disable-usage-stats"],
              ROOT, timeout=180)
        # A worker process on each node before the first sweep (a sweep of short cells could
        # otherwise finish on the head while the second node is still starting its worker).
        warm = c.python("""
            import json, ray
            from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy
            ray.init()
            nodes = [n["NodeID"] for n in ray.nodes() if n["Alive"]]
            ping = ray.remote(num_cpus=1)(lambda: ray.get_runtime_context().get_node_id())
            print(json.dumps(sorted(ray.get([
                ping.options(scheduling_strategy=NodeAffinitySchedulingStrategy(n, soft=False)).remote()
                for n in nodes]))))
        """, ROOT)
        assert len(warm) == 2, warm
        yield c
    finally:
        subprocess.run([*c.enter(), RAY, "stop", "--force"], env=c.env(), capture_output=True, timeout=180)
        holder.kill()
        holder.wait(timeout=10)
        left = _ray_processes(temp_dir) + _ray_processes("raylet")
        shutil.rmtree(temp_dir, ignore_errors=True)
        assert not left, f"Ray processes left behind: {left}"


@pytest.fixture
def tiny_suite(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY_SUITE)
    return path


def test_python_bench_without_ray_writes_what_valveless_bench_writes(tmp_path, tiny_suite):
    subprocess.run(["cargo", "build", "--release", "--quiet", "--bin", "valveless"], cwd=ROOT, check=True,
                   timeout=1800)
    cli = tmp_path / "cli.json"
    py = tmp_path / "py.json"
    args = ["--suite", str(tiny_suite), "--controllers", "p+vl,policy:policies/ppo-vl", "--seeds", "2"]
    subprocess.run([ROOT / "target/release/valveless", "bench", *args, "--json", cli, "--quiet"], cwd=ROOT,
                   check=True, capture_output=True, timeout=300)
    subprocess.run([PYTHON, "-m", "valveless.bench", *args, "--json", py, "--quiet"], cwd=ROOT, check=True,
                   capture_output=True, timeout=300)
    assert timing_free(py.read_text()) == timing_free(cli.read_text())
    assert "ray" not in subprocess.run(
        [PYTHON, "-c", "import sys, valveless.bench, valveless.distributed.sweep; print(*sys.modules)"],
        capture_output=True, text=True, check=True).stdout.split(), "the local path must not import Ray"


@needs_ray
def test_sweep_runs_on_both_nodes_with_the_local_results_and_ships_the_policy(cluster, tmp_path, tiny_suite):
    # A policy in a folder that is gone before any task runs: its files travel with the tasks.
    policy = tmp_path / "ppo-copy"
    shutil.copytree(ROOT / "policies/ppo-vl", policy, ignore=shutil.ignore_patterns("checkpoints"))
    controllers = ["p+vl", f"policy:{policy}"]
    local = _core.bench_suite(str(tiny_suite), controllers, [1, 2], suite_text=tiny_suite.read_text())
    out = cluster.python(f"""
        import json, shutil
        import ray
        from valveless.distributed import sweep
        s = sweep.Sweep.of({str(tiny_suite)!r}, {controllers!r}, "2")
        shutil.rmtree({str(policy)!r})
        result = sweep.run(s, "auto")
        nodes = sorted(n["NodeID"] for n in ray.nodes() if n["Alive"])
        print(json.dumps({{"text": result.text, "ran_on": sorted(set(result.nodes.values())),
                           "cells": len(result.nodes), "nodes": nodes}}))
    """, cwd=tmp_path)
    assert out["cells"] == 8
    assert len(out["nodes"]) == 2
    assert out["ran_on"] == out["nodes"], "every node ran cells"
    assert timing_free(out["text"]) == timing_free(local)


@needs_ray
def test_cli_sweep_writes_a_file_the_leaderboard_reads(cluster, tmp_path, tiny_suite):
    args = ["--suite", str(tiny_suite), "--controllers", "p+vl,policy:policies/ppo-vl", "--seeds", "1..2"]
    cluster.run([PYTHON, "-m", "valveless.bench", *args, "--ray", "auto", "--json", str(tmp_path / "ray.json"),
                 "--quiet"], cwd=ROOT)
    local = _core.bench_suite(str(tiny_suite), ["p+vl", "policy:policies/ppo-vl"], [1, 2],
                              suite_text=tiny_suite.read_text())
    text = (tmp_path / "ray.json").read_text()
    assert timing_free(text) == timing_free(local)
    subprocess.run(["cargo", "build", "--release", "--quiet", "--bin", "valveless"], cwd=ROOT, check=True,
                   timeout=1800)
    board = subprocess.run([ROOT / "target/release/valveless", "leaderboard", tmp_path / "ray.json"],
                           capture_output=True, text=True, check=True, timeout=60).stdout
    assert "`policy:policies/ppo-vl`" in board and "`p+vl`" in board


@needs_ray
def test_a_worker_killed_mid_sweep_is_retried_and_nothing_is_lost_or_counted_twice(cluster, tmp_path, tiny_suite):
    controllers = ["p+vl", "policy:policies/ppo-vl"]
    seeds = list(range(1, 7))
    local = _core.bench_suite(str(tiny_suite), controllers, seeds, suite_text=tiny_suite.read_text())
    out = cluster.python(f"""
        import json, os, signal, subprocess, threading, time
        from valveless.distributed import sweep
        s = sweep.Sweep.of({str(tiny_suite)!r}, {controllers!r}, {seeds!r})
        killed = []

        def kill_one():
            deadline = time.monotonic() + 120
            while not killed and time.monotonic() < deadline:
                found = subprocess.run(["pgrep", "-f", "ray::" + sweep.TASK_NAME], capture_output=True, text=True)
                pids = [int(p) for p in found.stdout.split()]
                if pids:
                    os.kill(pids[0], signal.SIGKILL)
                    killed.append(pids[0])
                time.sleep(0.005)

        killer = threading.Thread(target=kill_one)
        killer.start()
        result = sweep.run(s, "auto", cells_per_task=6)
        killer.join()
        print(json.dumps({{"text": result.text, "killed": killed, "pids": sorted(set(result.pids.values())),
                           "tasks": result.tasks}}))
    """, cwd=ROOT)
    assert len(out["killed"]) == 1, "a worker was killed while it ran a sweep task"
    assert out["killed"][0] not in out["pids"], "the killed worker's task ran again on another worker"
    assert out["tasks"] == 4
    results = json.loads(out["text"])
    cells = [(r["controller"], r["scenario"], r["seed"]) for r in results["runs"]]
    assert len(cells) == len(set(cells)) == 2 * 2 * 6
    assert timing_free(out["text"]) == timing_free(local)


#: A training that ends within seconds: 2 environments, 4 evaluations on 2 held-out seeds.
TINY_TRAINING = """\
name = "tiny"
[env]
scenario = "randomized"
num_envs = 2
pump_action = "displacement"
[eval]
scenario = "step-143kg"
seeds = "9001..9002"
every_steps = 512
[ppo]
n_steps = 128
batch_size = 128
n_epochs = 1
"""

TINY_SWEEP = """\
[tune]
num_samples = 2
max_concurrent = 2
scheduler = "asha"
grace_evaluations = 1
reduction_factor = 2
[space]
"ppo.learning_rate" = { loguniform = [1e-4, 1e-3] }
"env.reward_weights.rate" = { uniform = [2.0, 6.0] }
seed = { choice = [0, 1] }
"""


@needs_ray
def test_a_tune_sweep_of_the_training_exports_its_best_trial_as_a_policy_the_benchmark_ranks(
        cluster, tmp_path, tiny_suite):
    (tmp_path / "train.toml").write_text(TINY_TRAINING)
    (tmp_path / "sweep.toml").write_text(TINY_SWEEP)
    out = tmp_path / "best"
    cluster.run([PYTHON, "-m", "valveless.train", "--algo", "ppo", "--config", "train.toml", "--timesteps", "2048",
                 "--out", str(out), "--ray", "auto", "--tune", "sweep.toml"], cwd=tmp_path, timeout=600)
    summary = json.loads((out / "tune.json").read_text())
    assert len(summary["trials"]) == 2
    scores = [t["best_eval_score"] for t in summary["trials"]]
    assert summary["best"]["best_eval_score"] == max(scores)
    curves = json.loads((out / "curves.json").read_text())
    assert curves["best"]["score"] == summary["best"]["best_eval_score"], "the export is the best trial's"
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["training"]["evaluation_seeds"] == [9001, 9002]
    # Ranked right away, on seeds no trial trained or was selected on.
    results = json.loads(_core.bench_suite(str(tiny_suite), [f"policy:{out}"], [1, 2],
                                           suite_text=tiny_suite.read_text()))
    assert [row["controller"] for row in results["leaderboard"]] == [f"policy:{out}"]
    assert results["leaderboard"][0]["runs"] == 4


@needs_ray
def test_tuning_gains_ranks_the_tuned_controller_beside_its_default(cluster, tmp_path, tiny_suite):
    (tmp_path / "gains.toml").write_text(
        '[tune]\nnum_samples = 3\nscheduler = "fifo"\ntuning_seeds = "1001..1002"\n'
        '[space]\n"p.gain_per_m" = { loguniform = [1.0, 10.0] }\n'
    )
    done = cluster.run([PYTHON, "-m", "valveless.bench", "--suite", str(tiny_suite), "--controllers", "p+vl",
                        "--seeds", "1..2", "--ray", "auto", "--tune", "gains.toml", "--out", "tuned",
                        "--json", "tuned.json"], cwd=tmp_path, timeout=600)
    gains = json.loads((tmp_path / "tuned/gains.json").read_text())
    assert set(gains["config"]) == {"p"} and 1.0 <= gains["config"]["p"]["gain_per_m"] <= 10.0
    assert gains["tuning_score"] == max(t["score"] for t in gains["trials"])
    results = json.loads((tmp_path / "tuned.json").read_text())
    assert sorted(row["controller"] for row in results["leaderboard"]) == ["p+vl", "p+vl tuned"]
    assert "p+vl tuned" in done.stdout and "score" in done.stdout
    # Both halves are what the benchmark computes here: the default as `valveless bench` runs
    # it, the tuned one with its gains.
    default = timing_free(_core.bench_suite(str(tiny_suite), ["p+vl"], [1, 2], suite_text=tiny_suite.read_text()))
    swept = timing_free((tmp_path / "tuned.json").read_text())
    assert [r for r in swept["runs"] if r["controller"] == "p+vl"] == default["runs"]
    tuned = _core.bench_cells(str(tiny_suite), [("p+vl", s, seed) for s in ("step", "motor-speed-step")
                                                for seed in (1, 2)],
                              suite_text=tiny_suite.read_text(), config=gains["config"])
    for run in tuned:
        run["controller"] = "p+vl tuned"
        run["metrics"].pop("compute_ns_per_update")
    assert [r for r in swept["runs"] if r["controller"] == "p+vl tuned"] == tuned
