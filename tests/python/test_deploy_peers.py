"""The real ``valveless-controller`` binary on an slcan bus whose other end is python-can, with
cantools as the independent decoder and encoder (DESIGN §7): python-can plays the plant, sending
sensor frames that cantools encodes (with the alive counter and the CRC-8 computed here), and
decodes the controller's heartbeat and commands. The controller goes from init to run when the
sensors arrive, commands the pump, and falls back to the safe state (0 mA) when they stop.
"""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import can
import cantools
import pytest
from conftest import frame_crc

ROOT = Path(__file__).resolve().parents[2]
DBC = cantools.database.load_file(ROOT / "deploy" / "valveless.dbc")
PERIOD_S = 0.02


def with_crc(frame_id: int, data: bytes) -> bytes:
    """The frame with its CRC byte (recomputed here, not by the Rust codec)."""
    return bytes([frame_crc(frame_id, data)]) + data[1:]


@pytest.fixture(scope="module")
def controller_binary() -> Path:
    subprocess.run(
        ["cargo", "build", "--release", "--quiet", "-p", "valveless-deploy", "--bin", "valveless-controller"],
        cwd=ROOT, check=True, timeout=1800,
    )
    return ROOT / "target" / "release" / "valveless-controller"


def test_python_can_and_cantools_drive_and_read_the_deployed_controller(controller_binary, null_modem):
    rust_end, python_end = null_modem
    process = subprocess.Popen(
        [str(controller_binary), "--controller", "pd", "--reference", "scenario:step",
         "--bus", f"slcan:{rust_end}", "--duration", "4", "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    bus = can.Bus(interface="slcan", channel=python_end, sleep_after_open=0)
    sensors = {
        "CylinderPosition": {"position_m": 0.1},
        "LinePressures": {"pressure_a_pa": 2.0e6, "pressure_b_pa": 1.0e6},
        "ShaftSpeed": {"shaft_speed_rpm": 1000.0},
    }
    counters = dict.fromkeys(sensors, 0)
    seen: list[tuple[float, str, dict]] = []
    started = time.monotonic()
    next_send = started
    try:
        while time.monotonic() - started < 3.5:
            now = time.monotonic()
            # The plant's sensors for the first 2 s, then silence (a stalled plant).
            if now >= next_send and now - started < 2.0:
                for name, values in sensors.items():
                    message = DBC.get_message_by_name(name)
                    data = message.encode({"crc": 0, "alive_counter": counters[name], **values})
                    counters[name] = (counters[name] + 1) % 16
                    bus.send(can.Message(arbitration_id=message.frame_id, is_extended_id=True,
                                         data=with_crc(message.frame_id, bytes(data))))
                next_send += PERIOD_S
            received = bus.recv(timeout=0.005)
            if received is None or not received.is_extended_id:
                continue
            message = DBC.get_message_by_frame_id(received.arbitration_id)
            data = bytes(received.data)
            assert data == with_crc(received.arbitration_id, data), f"{message.name}: CRC"
            seen.append((time.monotonic() - started, message.name, message.decode(data)))
    finally:
        bus.shutdown()
        process.wait(timeout=15)
    summary = json.loads(process.stdout.read())
    states = [(t, str(d["state"])) for t, name, d in seen if name == "ControllerStatus"]
    pump = [(t, d["pump_current_ma"]) for t, name, d in seen if name == "PumpCommand"]
    assert states and pump, process.stderr.read()[-2000:]
    assert states[0][1] in ("init", "safe"), states[:3]
    running = [t for t, s in states if s == "run"]
    assert running and running[0] < 1.0, "the sensors bring the controller to run"
    assert any(abs(i) > 0 for t, i in pump if 1.2 < t < 2.0), "pd drives the pump after the set-point step at 1 s"
    late = [s for t, s in states if t > 2.3]
    assert late and all(s == "safe" for s in late), "a sensor timeout sends it safe"
    assert all(i == 0 for t, i in pump if t > 2.3), "the safe state commands 0 mA"
    assert summary, "the controller printed its summary"
