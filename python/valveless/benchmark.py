"""Step rates of the Python front ends against the targets of DESIGN §8.

Run as ``python -m valveless.benchmark [--seconds S] [--json FILE]``; it prints a Markdown table
(and writes the same numbers as JSON) with

- the single environment through ``gymnasium.make("valveless/SingleRod-v0")`` next to
  gymnasium's ``CartPole-v1``, measured in the same run by the same loop (random actions drawn
  beforehand from a generator seeded with 0, ``reset()`` when an episode ends; ``make``'s
  default wrappers, the passive environment checker included, on both). Target: at least as
  fast as CartPole;
- the Rust-batched vector environment through ``gymnasium.make_vec(...,
  vectorization_mode="vector_entry_point")`` (default options: next-step autoreset, infos on;
  at 64 environments also without the per-step infos) and the raw
  ``valveless._core.VecTask.step`` at 1, 8, 64 and 256 environments on the default threads (one
  per core). Target: ≥ 500 000 env-steps/s at 64 environments;
- the raw batch of 64 environments on 1 and 2 threads. Target: 2 threads ≥ 1.7 × 1 thread.
  Next to it, the machine's own ceiling for that ratio: two 1-thread batches stepping at once in
  two processes, which share nothing but the hardware (on a VM whose two cores slow each other
  down, they step slower together than one alone);
- ``valveless.sb3.VecEnv`` with 64 environments (stable-baselines3, if installed).

Each rate is environment steps (resets included) per second of wall time, over at least
``--seconds`` after one warm-up block. This module measures; the tests only check that it
runs (they never assert wall time).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

import valveless
from valveless import _core

#: Environment counts of the vector rows.
BATCH_SIZES = (1, 8, 64, 256)
#: The batch of the vector target and of the thread-scaling rows.
TARGET_BATCH = 64
#: DESIGN §8: env-steps/s of the vector environment at 64 environments.
VECTOR_TARGET_STEPS_PER_S = 500_000.0
#: DESIGN §8: speed-up of 2 threads over 1 at 64 environments.
SCALING_TARGET = 1.7
#: Steps of the single-environment loop between two clock reads.
SINGLE_BLOCK = 1000
#: Pre-drawn action batches that the vector loops cycle through.
VECTOR_BLOCK = 32


@dataclass
class Row:
    """One line of the table."""

    key: str
    what: str
    num_envs: int
    num_threads: int | None
    steps_per_s: float
    target: str = ""
    met: bool | None = None


def random_actions(space: spaces.Space, count: int, rng: np.random.Generator) -> list[Any]:
    """``count`` actions of ``space`` drawn from ``rng`` (ints for ``Discrete``, arrays of the
    space's dtype for ``Box``), so the timed loops do no sampling."""
    if isinstance(space, spaces.Discrete):
        return [int(space.start + a) for a in rng.integers(space.n, size=count)]
    if isinstance(space, spaces.Box):
        draws = rng.uniform(space.low, space.high, size=(count, *space.shape))
        return list(draws.astype(space.dtype))
    raise TypeError(f"no random actions for {space}")


def timed(block: Callable[[], int], seconds: float) -> float:
    """Runs ``block`` (which returns the environment steps it took) once to warm up, then
    until ``seconds`` have passed; returns steps per second."""
    block()
    steps = 0
    start = time.perf_counter()
    while True:
        steps += block()
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return steps / elapsed


def single_env_rate(env_id: str, seconds: float, **kwargs: Any) -> float:
    """Steps/s of one ``gymnasium.make(env_id, **kwargs)`` under random actions, resetting
    when an episode ends."""
    env = gymnasium.make(env_id, **kwargs)
    actions = random_actions(env.action_space, SINGLE_BLOCK, np.random.default_rng(0))
    env.reset(seed=0)

    def block() -> int:
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        return len(actions)

    try:
        return timed(block, seconds)
    finally:
        env.close()


def batch_rate(
    step: Callable[[np.ndarray], Any], num_envs: int, action_size: int, seconds: float
) -> float:
    """Env-steps/s of ``step`` on batches of ``num_envs`` random actions (drawn beforehand from a
    generator seeded with 0 and cycled)."""
    rng = np.random.default_rng(0)
    draws = rng.uniform(-1.0, 1.0, size=(VECTOR_BLOCK, num_envs, action_size))
    actions = list(draws.astype(np.float32))

    def block() -> int:
        for a in actions:
            step(a)
        return len(actions) * num_envs

    return timed(block, seconds)


def make_vec_rate(num_envs: int, seconds: float, include_info: bool = True) -> float:
    """Env-steps/s of ``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``."""
    env = gymnasium.make_vec(
        valveless.ENV_ID,
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        include_info=include_info,
    )
    env.reset(seed=0)
    try:
        return batch_rate(env.step, num_envs, env.single_action_space.shape[0], seconds)
    finally:
        env.close()


def core_rate(num_envs: int, seconds: float, num_threads: int = 0) -> float:
    """Env-steps/s of the raw ``valveless._core.VecTask.step`` (same-step autoreset)."""
    task = _core.VecTask(
        seeds=list(range(num_envs)), autoreset="same-step", num_threads=num_threads
    )
    task.reset()
    return batch_rate(task.step, num_envs, task.action_size, seconds)


def _solo_core_rate(num_envs: int, seconds: float, start: Any, rates: Any) -> None:
    """One process of :func:`two_process_rate`: a 1-thread batch, timed from ``start``."""
    task = _core.VecTask(seeds=list(range(num_envs)), autoreset="same-step", num_threads=1)
    task.reset()
    batch_rate(task.step, num_envs, task.action_size, 0.2)  # warm up before the others wait
    start.wait(timeout=120)  # the other process failed if it never comes
    rates.put(batch_rate(task.step, num_envs, task.action_size, seconds))


def two_process_rate(num_envs: int, seconds: float) -> float:
    """Summed env-steps/s of two 1-thread batches of ``num_envs`` stepping at the same time in
    two processes (started with ``spawn``): what two cores give with no thread sharing work."""
    context = multiprocessing.get_context("spawn")
    start, rates = context.Barrier(2), context.Queue()
    processes = [
        context.Process(target=_solo_core_rate, args=(num_envs, seconds, start, rates))
        for _ in range(2)
    ]
    for p in processes:
        p.start()
    try:
        total = sum(rates.get(timeout=120 + 10 * seconds) for _ in processes)
    finally:
        for p in processes:
            p.join(timeout=10)
            if p.is_alive():
                p.kill()
    return total


def sb3_rate(num_envs: int, seconds: float) -> float:
    """Env-steps/s of ``valveless.sb3.VecEnv`` (``step`` = ``step_async`` + ``step_wait``)."""
    from valveless.sb3 import VecEnv

    env = VecEnv(num_envs, seed=0)
    env.reset()
    try:
        return batch_rate(env.step, num_envs, env.action_space.shape[0], seconds)
    finally:
        env.close()


def run(seconds: float, batch_sizes: Sequence[int] = BATCH_SIZES) -> list[Row]:
    """Measures every row (about ``seconds`` each)."""
    rows: list[Row] = []
    ours = single_env_rate(valveless.ENV_ID, seconds)
    cartpole = single_env_rate("CartPole-v1", seconds)
    rows.append(
        Row(
            "single",
            'single env, `gymnasium.make("valveless/SingleRod-v0")`',
            1,
            None,
            ours,
            f"≥ CartPole-v1 ({cartpole:,.0f})",
            ours >= cartpole,
        )
    )
    rows.append(
        Row(
            "cartpole", 'single env, `gymnasium.make("CartPole-v1")` (reference)', 1, None, cartpole
        )
    )

    def vector_target(n: int, rate: float) -> tuple[str, bool | None]:
        if n != TARGET_BATCH:
            return "", None
        return f"≥ {VECTOR_TARGET_STEPS_PER_S:,.0f}", rate >= VECTOR_TARGET_STEPS_PER_S

    for n in batch_sizes:
        rate = make_vec_rate(n, seconds)
        rows.append(
            Row(
                f"make_vec_{n}",
                'vector env, `gymnasium.make_vec(..., "vector_entry_point")`',
                n,
                0,
                rate,
                *vector_target(n, rate),
            )
        )
    if TARGET_BATCH in batch_sizes:
        rate = make_vec_rate(TARGET_BATCH, seconds, include_info=False)
        rows.append(
            Row(
                f"make_vec_{TARGET_BATCH}_without_info",
                'vector env, `gymnasium.make_vec(..., include_info=False)`',
                TARGET_BATCH,
                0,
                rate,
            )
        )
    for n in batch_sizes:
        rate = core_rate(n, seconds)
        rows.append(
            Row(
                f"core_{n}",
                "raw `valveless._core.VecTask.step`",
                n,
                0,
                rate,
                *vector_target(n, rate),
            )
        )
    one = core_rate(TARGET_BATCH, seconds, num_threads=1)
    two = core_rate(TARGET_BATCH, seconds, num_threads=2)
    apart = two_process_rate(TARGET_BATCH, seconds)
    rows.append(
        Row(f"core_{TARGET_BATCH}_threads_1", "raw `VecTask.step`, 1 thread", TARGET_BATCH, 1, one)
    )
    rows.append(
        Row(
            f"core_{TARGET_BATCH}_threads_2",
            f"raw `VecTask.step`, 2 threads (scaling {two / one:.2f}×)",
            TARGET_BATCH,
            2,
            two,
            f"≥ {SCALING_TARGET}× 1 thread",
            two >= SCALING_TARGET * one,
        )
    )
    rows.append(
        Row(
            f"core_{TARGET_BATCH}_two_processes",
            "two 1-thread batches at once, one per process "
            f"(the cores' ceiling: {apart / one:.2f}×)",
            2 * TARGET_BATCH,
            2,
            apart,
        )
    )
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        pass
    else:
        rate = sb3_rate(TARGET_BATCH, seconds)
        rows.append(
            Row(
                f"sb3_{TARGET_BATCH}",
                "`valveless.sb3.VecEnv` (stable-baselines3)",
                TARGET_BATCH,
                0,
                rate,
            )
        )
    return rows


def markdown(rows: Sequence[Row]) -> str:
    """The rows as a Markdown table (threads 0 = one per core)."""
    lines = [
        "| what | envs | threads | env-steps/s | target (DESIGN §8) | met |",
        "|---|---:|---:|---:|---|:---:|",
    ]
    for r in rows:
        threads = (
            "—"
            if r.num_threads is None
            else ("per core" if r.num_threads == 0 else str(r.num_threads))
        )
        met = "" if r.met is None else ("yes" if r.met else "**no**")
        lines.append(
            f"| {r.what} | {r.num_envs} | {threads} | {r.steps_per_s:,.0f} | {r.target} | {met} |"
        )
    return "\n".join(lines)


def machine() -> dict[str, Any]:
    """What the numbers were measured on."""
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "valveless": valveless.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": np.__version__,
    }


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (see the module docs)."""
    parser = argparse.ArgumentParser(
        prog="python -m valveless.benchmark",
        description="Step rates of the valveless Python front ends against DESIGN §8.",
    )
    parser.add_argument(
        "--seconds", type=float, default=2.0, help="minimum wall time per row [s] (default 2)"
    )
    parser.add_argument(
        "--json", metavar="FILE", help="also write the results as JSON to FILE ('-' = stdout)"
    )
    args = parser.parse_args(argv)
    if not args.seconds > 0:
        parser.error(f"--seconds must be > 0, got {args.seconds}")
    rows = run(args.seconds)
    print(markdown(rows))
    if args.json:
        document = {
            "seconds_per_row": args.seconds,
            "machine": machine(),
            "rows": [asdict(r) for r in rows],
        }
        text = json.dumps(document, indent=2)
        if args.json == "-":
            print(text)
        else:
            os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
            with open(args.json, "w", encoding="utf-8") as f:
                f.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
