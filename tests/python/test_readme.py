"""Every ```python block of README.md runs (the README's examples are executed by the tests, as
pydantic-core does), each in a fresh namespace and in a scratch directory."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch

# The SB3 example's network is tiny: one torch thread is faster than two that contend with the
# batch's worker threads (test_sb3.py sets the same).
torch.set_num_threads(1)

README = Path(__file__).resolve().parents[2] / "README.md"
BLOCK = re.compile(r"^```python\n(.*?)^```$", re.DOTALL | re.MULTILINE)


def python_blocks() -> list[tuple[int, str]]:
    """(first line number, code) of each ```python block."""
    text = README.read_text(encoding="utf-8")
    return [(text.count("\n", 0, m.start()) + 2, m.group(1)) for m in BLOCK.finditer(text)]


def test_the_readme_has_its_python_examples():
    # The gymnasium loop, the vector environment and the SB3 training example.
    assert len(python_blocks()) >= 3


@pytest.mark.parametrize(
    ("line", "code"),
    python_blocks(),
    ids=lambda v: f"line-{v}" if isinstance(v, int) else "example",
)
def test_readme_example_runs(line, code, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    exec(compile(code, f"{README}:{line}", "exec"), {"__name__": f"readme_line_{line}"})
