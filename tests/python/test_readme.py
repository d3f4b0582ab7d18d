"""Every ```python block of README.md and of the guides in docs/ runs (the examples are executed
by the tests, as pydantic-core does), each in a fresh namespace and in a scratch directory; and
every path the README links to exists."""

from __future__ import annotations

import re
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


def python_blocks(path: Path = README) -> list[tuple[int, str]]:
    """(first line number, code) of each ```python block of ``path``."""
    text = path.read_text(encoding="utf-8")
    return [(text.count("\n", 0, m.start()) + 2, m.group(1)) for m in BLOCK.finditer(text)]


def all_blocks() -> list[tuple[str, int, str]]:
    return [(p.name, line, code) for p in DOCUMENTS for line, code in python_blocks(p)]


def test_the_readme_has_its_python_examples():
    # The gymnasium loop, the vector environment and the SB3 training example.
    assert len(python_blocks()) >= 3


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
