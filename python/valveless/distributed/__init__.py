"""Sweeps beyond one machine on Ray (DESIGN §9; ``pip install "valveless[ray]"``).

- :mod:`valveless.distributed.sweep`: a benchmark sweep with every (controller, scenario,
  seed) cell a Ray task through the Rust benchmark, written as the ``valveless.results/2`` file
  that ``valveless bench`` writes (``python -m valveless.bench --ray ...``);
- :mod:`valveless.distributed.tune`: Ray Tune sweeps of the SB3 training
  (``python -m valveless.train ... --ray ... --tune sweep.toml``) and of a classical
  controller's gains on a suite (``python -m valveless.bench ... --tune gains.toml``).

Nothing else in the package imports Ray, and this package imports it only when a sweep is
started, so ``import valveless.distributed`` works without Ray. Guide: ``docs/ray.md``.
"""

from __future__ import annotations

import os
import socket
from typing import Any

#: What ``--ray`` takes besides a cluster address.
LOCAL = "local"


class RayNotInstalled(ImportError):
    """Ray is needed for this (``pip install "valveless[ray]"``)."""


def import_ray() -> Any:
    """``ray``, or :class:`RayNotInstalled` saying how to get it."""
    try:
        import ray
    except ImportError:
        raise RayNotInstalled(
            'this needs Ray: pip install "valveless[ray]" (Ray 2.x with Tune); '
            "without --ray everything runs on this machine"
        ) from None
    return ray


def connect(address: str, *, runtime_env: dict[str, Any] | None = None, flag: str = "--ray") -> Any:
    """Joins the Ray cluster at ``address`` (``auto``: the one this machine belongs to, as
    ``ray start`` left it; ``host:port`` or ``ray://host:port``; ``local``: a new single-machine
    Ray instance for this process). Returns the ``ray`` module. An address that cannot be
    reached is a ``ConnectionError`` naming ``flag`` and the value."""
    ray = import_ray()
    if ray.is_initialized():
        return ray
    # Workers of this driver run the installed valveless; a runtime environment may add files.
    options: dict[str, Any] = {"runtime_env": runtime_env, "log_to_driver": False}
    if address != LOCAL:
        options["address"] = address
    else:
        options["include_dashboard"] = False
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    _check_reachable(address, flag)
    try:
        ray.init(**options)
    except (ConnectionError, RuntimeError, ValueError) as e:
        raise ConnectionError(f"{flag} {address}: cannot join the Ray cluster: {e}") from None
    return ray


def _check_reachable(address: str, flag: str) -> None:
    """A ``HOST:PORT`` that refuses connections fails here at once (Ray itself keeps retrying
    for minutes)."""
    if address in ("auto", LOCAL) or "://" in address:
        return
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise ConnectionError(f"{flag} {address!r}: expected auto, local, HOST:PORT or ray://HOST:PORT")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=10).close()
    except OSError as e:
        raise ConnectionError(f"{flag} {address}: no Ray head answers there: {e}") from None
