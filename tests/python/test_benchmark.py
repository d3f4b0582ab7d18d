"""`python -m valveless.benchmark` runs and reports every row (numbers are not checked: tests
never assert wall time)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from valveless import benchmark

ROW_KEYS = [
    "single",
    "cartpole",
    *(f"make_vec_{n}" for n in benchmark.BATCH_SIZES),
    "make_vec_64_without_info",
    *(f"core_{n}" for n in benchmark.BATCH_SIZES),
    "core_64_threads_1",
    "core_64_threads_2",
    "core_64_two_processes",
    "sb3_64",
]


def test_the_command_prints_the_table_and_writes_json_with_every_row(tmp_path):
    out = tmp_path / "out" / "bench.json"  # the folder is created
    done = subprocess.run(
        [sys.executable, "-m", "valveless.benchmark", "--seconds", "0.01", "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    table = [line for line in done.stdout.splitlines() if line.startswith("|")]
    assert len(table) == 2 + len(ROW_KEYS), done.stdout
    assert "CartPole-v1" in table[2] and "≥ CartPole-v1" in table[2]
    assert sum("≥ 500,000" in line for line in table) == 2  # make_vec and raw at 64 envs
    assert "≥ 1.7× 1 thread" in table[-3]
    assert "ceiling" in table[-2]
    document = json.loads(out.read_text())
    rows = document["rows"]
    assert [r["key"] for r in rows] == ROW_KEYS
    assert all(r["steps_per_s"] > 0 for r in rows)
    assert [r["num_envs"] for r in rows if r["key"].startswith("make_vec_")] == [
        *benchmark.BATCH_SIZES,
        benchmark.TARGET_BATCH,
    ]
    by_key = {r["key"]: r for r in rows}
    assert by_key["single"]["met"] == (
        by_key["single"]["steps_per_s"] >= by_key["cartpole"]["steps_per_s"]
    )
    assert by_key["core_64_threads_2"]["met"] == (
        by_key["core_64_threads_2"]["steps_per_s"]
        >= 1.7 * by_key["core_64_threads_1"]["steps_per_s"]
    )
    assert document["machine"]["cpu_count"] >= 1


@pytest.mark.parametrize("seconds", ["0", "-1", "nan"])
def test_a_non_positive_duration_is_a_usage_error(seconds, capsys):
    with pytest.raises(SystemExit) as exit_:
        benchmark.main(["--seconds", seconds])
    assert exit_.value.code == 2
    assert "--seconds" in capsys.readouterr().err
