"""Shared fixtures of the Python tests: short scenarios (so episodes end within a test) built
from the built-in ``randomized`` scenario as a dict; for the deployed loop's CAN tests, a
null-modem pair of ptys and the E2E CRC recomputed independently of the Rust one."""

from __future__ import annotations

import os
import pty
import select
import threading
import tomllib
import tty
from collections.abc import Iterator
from typing import Any

import pytest

import valveless


def short_scenario(duration_s: float = 1.0) -> dict[str, Any]:
    """The built-in ``randomized`` scenario as a dict, cut to ``duration_s`` (its mid-run shaft
    speed step dropped, since it would fall after the end)."""
    scenario = tomllib.loads(valveless.scenario_text("randomized"))
    scenario["duration_s"] = duration_s
    scenario.pop("shaft_speed_steps", None)
    return scenario


@pytest.fixture
def short() -> dict[str, Any]:
    """A 1 s (50-period) randomized scenario."""
    return short_scenario(1.0)


def crc8_sae_j1850(data: bytes) -> int:
    """CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xorout 0xFF), bit by bit."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def frame_crc(frame_id: int, data: bytes) -> int:
    """The CRC byte: over the data ID (the PGN, low byte first) and bytes 1-7."""
    pgn = (frame_id >> 8) & 0xFFFF
    return crc8_sae_j1850(pgn.to_bytes(2, "little") + data[1:])


@pytest.fixture
def null_modem() -> Iterator[tuple[str, str]]:
    """Two ptys joined like a null-modem cable by a thread copying between their masters."""
    ends = [pty.openpty() for _ in range(2)]
    for _, slave in ends:
        tty.setraw(slave)
    masters = [master for master, _ in ends]
    stop = threading.Event()

    def copy() -> None:
        while not stop.is_set():
            ready, _, _ = select.select(masters, [], [], 0.05)
            for fd in ready:
                data = os.read(fd, 4096)
                os.write(masters[1 - masters.index(fd)], data)

    thread = threading.Thread(target=copy, daemon=True)
    thread.start()
    try:
        yield os.ttyname(ends[0][1]), os.ttyname(ends[1][1])
    finally:
        stop.set()
        thread.join(timeout=5)
        for master, slave in ends:
            os.close(master)
            os.close(slave)
