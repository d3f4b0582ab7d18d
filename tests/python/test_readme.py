"""Every ```python block of README.md and of the guides in docs/ runs (the examples are executed
by the tests, as pydantic-core does), each in a fresh namespace and in a scratch directory; every
command of the README's ```sh blocks runs; and every path the README links to exists."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import torch

# The SB3 example's network is tiny: one torch thread is faster than two that contend with the
# batch's worker threads (test_sb3.py sets the same).
torch.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
#: Documents whose examples run.
DOCUMENTS = [README, ROOT / "docs/python.md", ROOT / "docs/policies.md"]
BLOCK = re.compile(r"^```python\n(.*?)^```$", re.DOTALL | re.MULTILINE)
SHELL_BLOCK = re.compile(r"^```sh\n(.*?)^```$", re.DOTALL | re.MULTILINE)
#: The set-up-and-run-everything commands: they are what CI runs, so the test only checks that
#: they are there (`.ci/run` runs the test command itself).
TOP_LEVEL = {"./scripts/main", "./scripts/test"}
#: How the commands run here: the release binary for `cargo run` (built by the test command),
#: this interpreter for the project's, and a training budget of one PPO rollout (16 × 512 steps)
#: instead of the documented 4 M steps, which take 20 minutes.
SUBSTITUTIONS = [
    ("cargo run --release --bin valveless --", str(ROOT / "target" / "release" / "valveless")),
    (".venv/bin/python", sys.executable),
    ("--timesteps 4000000", "--timesteps 8192"),
]


def python_blocks(path: Path = README) -> list[tuple[int, str]]:
    """(first line number, code) of each ```python block of ``path``."""
    text = path.read_text(encoding="utf-8")
    return [(text.count("\n", 0, m.start()) + 2, m.group(1)) for m in BLOCK.finditer(text)]


def all_blocks() -> list[tuple[str, int, str]]:
    return [(p.name, line, code) for p in DOCUMENTS for line, code in python_blocks(p)]


def test_the_readme_has_its_python_examples():
    # The gymnasium loop with a controller and the SB3 training example.
    assert len(python_blocks()) >= 2


@pytest.mark.parametrize(
    ("document", "line", "code"),
    all_blocks(),
    ids=[f"{name}-line-{line}" for name, line, _ in all_blocks()],
)
def test_documented_example_runs(document, line, code, tmp_path, monkeypatch):
    # A scratch directory that sees the committed policies at their documented paths.
    (tmp_path / "policies").symlink_to(ROOT / "policies")
    monkeypatch.chdir(tmp_path)
    exec(compile(code, f"{document}:{line}", "exec"), {"__name__": f"example_line_{line}"})


def test_every_linked_path_exists():
    text = README.read_text(encoding="utf-8")
    links = re.findall(r"\]\(([^)#]+)\)", text) + re.findall(r"`((?:env|controllers|benchmarks|python|policies|docs|scripts|tests)/[^`*{ ]+)`", text)
    missing = [link for link in links if not link.startswith("http") and not (ROOT / link).exists()]
    assert not missing, missing


def readme_commands() -> list[str]:
    """The README's shell commands, one per line, comments stripped."""
    text = README.read_text(encoding="utf-8")
    lines = [line.split("  #")[0].strip() for m in SHELL_BLOCK.finditer(text) for line in m.group(1).splitlines()]
    return [line for line in lines if line and not line.startswith("#")]


def test_the_readme_shows_the_two_commands_and_ci_runs_the_test_command():
    commands = readme_commands()
    assert TOP_LEVEL <= set(commands), commands
    for command in TOP_LEVEL:
        assert os.access(ROOT / command, os.X_OK), command
    ci = [line for line in (ROOT / ".ci/run").read_text().splitlines() if line.strip() and not line.startswith("#")]
    assert any(line.split() == ["exec", "./scripts/test"] or line.strip() == "./scripts/test" for line in ci), ci


def test_every_readme_command_runs(tmp_path):
    (tmp_path / "policies").symlink_to(ROOT / "policies")
    ran = []
    for command in readme_commands():
        if command in TOP_LEVEL:
            continue
        for documented, here in SUBSTITUTIONS:
            command = command.replace(documented, here)
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        done = subprocess.run(shlex.split(command), cwd=tmp_path, capture_output=True, text=True, env=env)
        assert done.returncode == 0, f"{command}\n{done.stdout[-2000:]}\n{done.stderr[-4000:]}"
        ran.append(command)
    # The CLI quick start, training and ranking a policy.
    assert len(ran) >= 6, ran
