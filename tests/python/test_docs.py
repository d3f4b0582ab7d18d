"""The guides' file-and-command examples run: in each document below, every ```toml block whose
first line is a comment naming a file (``# heavy-lift.toml``) is written to that file in a
scratch directory, then every ```sh block runs there, in order, with ``valveless`` the release
binary of this checkout. A command that fails fails the test with its output."""

from __future__ import annotations

import re
import shlex
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
VALVELESS = ROOT / "target" / "release" / "valveless"
#: Guides whose TOML files and shell commands run as written.
GUIDES = [ROOT / "docs/scenarios.md"]
BLOCK = re.compile(r"^```(toml|sh)\n(.*?)^```$", re.DOTALL | re.MULTILINE)
FILE_NAME = re.compile(r"#\s*([\w.-]+\.toml)\s*$")


def blocks(path: Path) -> list[tuple[str, int, str]]:
    """(kind, first line number, text) of each ```toml and ```sh block of ``path``."""
    text = path.read_text(encoding="utf-8")
    return [(m.group(1), text.count("\n", 0, m.start()) + 2, m.group(2)) for m in BLOCK.finditer(text)]


def commands(text: str) -> list[list[str]]:
    """The commands of a shell block: one per line, backslash continuations joined."""
    joined = re.sub(r"\\\n\s*", " ", text)
    return [shlex.split(line) for line in joined.splitlines() if line.strip() and not line.lstrip().startswith("#")]


def test_every_guide_has_files_and_commands():
    for guide in GUIDES:
        kinds = [kind for kind, _, _ in blocks(guide)]
        assert "toml" in kinds and "sh" in kinds, guide


@pytest.mark.parametrize("guide", GUIDES, ids=[g.name for g in GUIDES])
def test_guide_files_and_commands_run(guide, tmp_path):
    assert VALVELESS.exists(), f"{VALVELESS}: build it with `cargo build --release --bin valveless`"
    ran = 0
    for kind, line, text in blocks(guide):
        if kind == "toml":
            name = FILE_NAME.match(text.splitlines()[0])
            assert name, f"{guide.name}:{line}: a TOML example starts with `# <file name>.toml`"
            (tmp_path / name.group(1)).write_text(text, encoding="utf-8")
            continue
        for argv in commands(text):
            assert argv[0] == "valveless", f"{guide.name}:{line}: `{argv[0]}` is not the valveless CLI"
            done = subprocess.run([str(VALVELESS), *argv[1:]], cwd=tmp_path, capture_output=True, text=True)
            assert done.returncode == 0, f"{guide.name}:{line}: {shlex.join(argv)}\n{done.stdout}\n{done.stderr}"
            ran += 1
    assert ran > 0
