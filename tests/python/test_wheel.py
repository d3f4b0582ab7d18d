"""The wheel of ``scripts/build-wheel`` for users without Rust: its tags and contents, that it is
what the project's .venv runs, and that installed into a fresh virtual environment with no Rust
toolchain in reach it passes gymnasium's env checker and trains one SB3 step.

The fresh environment gets the wheel alone (``pip install --no-deps``): installing torch into it
would download gigabytes. Its other packages (gymnasium, numpy, torch, stable-baselines3) come
from the project's .venv through a ``.pth`` file, which appends that site-packages after the
fresh one, so the fresh ``valveless`` wins. Because ``--no-deps`` would hide a dependency the
wheel forgot to declare, or one it declares that is missing, the wheel's ``Requires-Dist`` is
checked against what the fresh environment can import.

``scripts/setup-python`` builds the wheel (it installs that very file into .venv)."""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import subprocess
import sys
import sysconfig
import textwrap
import zipfile
from base64 import urlsafe_b64encode
from email.message import Message
from email.parser import Parser
from pathlib import Path

import pytest

import valveless

ROOT = Path(__file__).resolve().parents[2]
WHEELS = ROOT / "target" / "wheels"
VERSION = importlib.metadata.version("valveless")


@pytest.fixture(scope="module")
def wheel() -> Path:
    """The wheel of the installed version that scripts/build-wheel left in target/wheels (a
    PEP 517 build, e.g. ``pip install .``, leaves one tagged linux_* there too)."""
    found = sorted(WHEELS.glob(f"valveless-{VERSION}-*-manylinux_*.whl"))
    assert found, f"no valveless-{VERSION}-*-manylinux_*.whl in {WHEELS}: run ./scripts/build-wheel"
    assert len(found) == 1, f"more than one valveless {VERSION} wheel in {WHEELS}: {found}"
    return found[0]


def wheel_metadata(wheel: Path, name: str) -> Message:
    with zipfile.ZipFile(wheel) as archive:
        text = archive.read(f"valveless-{VERSION}.dist-info/{name}").decode()
    return Parser().parsestr(text)


def test_the_wheel_is_abi3_for_cpython_3_11_and_later_on_manylinux(wheel):
    tags = wheel_metadata(wheel, "WHEEL").get_all("Tag")
    assert len(tags) == 1
    python, abi, platform = tags[0].split("-")
    assert (python, abi) == ("cp311", "abi3")
    assert platform.startswith("manylinux_"), platform
    assert wheel.name == f"valveless-{VERSION}-{tags[0]}.whl"


def test_the_wheel_holds_the_package_the_stubs_and_one_stable_abi_extension(wheel):
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
    package = {name for name in names if name.startswith("valveless/")}
    sources = {f"valveless/{p.name}" for p in (ROOT / "python" / "valveless").glob("*.py")}
    assert sources <= package
    assert {"valveless/_core.pyi", "valveless/py.typed", "valveless/_core.abi3.so"} <= package
    assert [name for name in package if name.endswith(".so")] == ["valveless/_core.abi3.so"]


def record_hash(path: Path) -> str:
    digest = hashlib.sha256(path.read_bytes()).digest()
    return "sha256=" + urlsafe_b64encode(digest).rstrip(b"=").decode()


def test_the_project_venv_runs_the_extension_of_the_wheel(wheel):
    # One build per change: scripts/setup-python installs the file scripts/build-wheel wrote, so
    # the other tests exercise the extension that users get.
    with zipfile.ZipFile(wheel) as archive:
        record = archive.read(f"valveless-{VERSION}.dist-info/RECORD").decode()
    hashes = dict(line.split(",")[:2] for line in record.splitlines() if line)
    installed = Path(valveless._core.__file__)
    assert installed.name == "_core.abi3.so"
    assert record_hash(installed) == hashes["valveless/_core.abi3.so"], (
        f"{installed} is not the extension of {wheel.name}: run ./scripts/setup-python"
    )


#: Runs inside the fresh environment; every check is an assert, so a failure exits non-zero
#: with its traceback on stderr.
CHILD = textwrap.dedent(
    """
    import importlib.metadata, json, shutil, sys, warnings
    from pathlib import Path

    assert shutil.which("cargo") is None, shutil.which("cargo")
    assert shutil.which("rustc") is None, shutil.which("rustc")

    import valveless, valveless._core
    prefix = Path(sys.prefix)
    assert Path(valveless.__file__).is_relative_to(prefix), valveless.__file__
    assert Path(valveless._core.__file__).is_relative_to(prefix), valveless._core.__file__

    # The no-deps install must not hide a dependency: every Requires-Dist of the base package
    # and of its sb3 extra (used below) has to be importable here at a version it accepts.
    from packaging.requirements import Requirement
    unmet = []
    for spec in importlib.metadata.requires("valveless"):
        requirement = Requirement(spec)
        wanted = [
            extra for extra in ("", "sb3")
            if requirement.marker is None or requirement.marker.evaluate({"extra": extra})
        ]
        if not wanted:
            continue
        try:
            version = importlib.metadata.version(requirement.name)
        except importlib.metadata.PackageNotFoundError:
            unmet.append(f"{spec}: not installed")
            continue
        if not requirement.specifier.contains(version, prereleases=True):
            unmet.append(f"{spec}: {version} installed")
    assert unmet == [], unmet

    import gymnasium
    from gymnasium.utils.env_checker import check_env
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gymnasium.make("valveless/SingleRod-v0").unwrapped)
    assert [str(w.message) for w in caught] == []

    import torch
    from stable_baselines3 import PPO
    torch.set_num_threads(1)
    env = gymnasium.make("valveless/SingleRod-v0")
    model = PPO("MlpPolicy", env, n_steps=16, batch_size=16, n_epochs=1, seed=0, device="cpu")
    model.learn(16)

    print(json.dumps({
        "prefix": sys.prefix,
        "valveless": valveless.__file__,
        "core": valveless._core.__file__,
        "timesteps": model.num_timesteps,
        "action_shape": list(model.predict(env.reset(seed=0)[0], deterministic=True)[0].shape),
    }))
    """
)


def without_rust(environ: dict[str, str]) -> dict[str, str]:
    """``environ`` with no Rust toolchain in reach and no pointer back to the project's venv."""
    env = {
        key: value
        for key, value in environ.items()
        if not key.startswith(("CARGO", "RUSTUP", "PYO3_"))
        and key not in {"RUSTC", "RUSTFLAGS", "VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME"}
    }
    kept = []
    for entry in environ.get("PATH", os.defpath).split(os.pathsep):
        directory = Path(entry)
        if ".cargo" in directory.parts or ".rustup" in directory.parts:
            continue
        if any((directory / tool).exists() for tool in ("cargo", "rustc")):
            continue
        kept.append(entry)
    env["PATH"] = os.pathsep.join(kept)
    return env


def test_the_wheel_installed_where_there_is_no_rust_passes_check_env_and_trains_ppo(
    wheel, tmp_path
):
    fresh = tmp_path / "venv"
    # The project venv's interpreter makes a venv on the same base Python, so the site-packages
    # appended below is one this interpreter can load.
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", fresh], check=True)
    python = fresh / "bin" / "python"
    env = without_rust(os.environ)
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    # pip of the project venv installs into the fresh one (--python): no pip to bootstrap there.
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", python, "install", "--quiet", "--no-index",
         "--no-deps", wheel],
        check=True, env=env, cwd=tmp_path,
    )
    site_packages = Path(
        subprocess.run(
            [python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
            check=True, capture_output=True, text=True, env=env,
        ).stdout.strip()
    )
    assert (site_packages / "valveless" / "_core.abi3.so").is_file()
    # Lines of a .pth file are appended to sys.path after the directory holding it.
    (site_packages / "zz_project_venv.pth").write_text(sysconfig.get_path("purelib") + "\n")

    result = subprocess.run(
        [python, "-I", "-c", CHILD], capture_output=True, text=True, env=env, cwd=tmp_path
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert Path(report["prefix"]) == fresh
    assert Path(report["core"]) == site_packages / "valveless" / "_core.abi3.so"
    assert report["timesteps"] == 16
    assert report["action_shape"] == [1]
