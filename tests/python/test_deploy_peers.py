"""The real ``valveless-controller`` and ``valveless-plant`` binaries on an slcan bus whose other
end is python-can, with cantools as the independent decoder and encoder (DESIGN §7): python-can
plays the plant, sending sensor frames that cantools encodes (with the alive counter and the
CRC-8 computed here), and decodes the controller's heartbeat and commands. The controller goes
from init to run when the sensors arrive, commands the pump, and falls back to the safe state
(0 mA) when they stop. The fault cases: bad CRCs in identifiers the controller does not consume
(a second controller on the bus) trip nothing; a backlog flushed at once after a stall does not
bring it back to run within a tick; and, with python-can playing the controller, the plant's
pump-driver watchdog takes over when that controller dies.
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


# ------------------------------------------------------------------------------------------------
# Fault cases: frames of ids the controller does not consume, a stalled peer that flushes its
# backlog, and the plant's pump-driver watchdog when the controller dies.


@pytest.fixture(scope="module")
def plant_binary() -> Path:
    subprocess.run(
        ["cargo", "build", "--release", "--quiet", "-p", "valveless-deploy", "--bin", "valveless-plant"],
        cwd=ROOT, check=True, timeout=1800,
    )
    return ROOT / "target" / "release" / "valveless-plant"


class Peer:
    """An independent node on the slcan bus: cantools encodes, the CRC and the alive counters
    are computed here."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="slcan", channel=channel, sleep_after_open=0)
        self.counters: dict[str, int] = {}

    def frame(self, name: str, values: dict) -> can.Message:
        message = DBC.get_message_by_name(name)
        counter = self.counters.get(name, 0)
        self.counters[name] = (counter + 1) % 16
        data = bytes(message.encode({"crc": 0, "alive_counter": counter, **values}))
        return can.Message(arbitration_id=message.frame_id, is_extended_id=True,
                           data=with_crc(message.frame_id, data))

    def sensors(self) -> list[can.Message]:
        return [self.frame(name, values) for name, values in SENSORS.items()]

    def send(self, messages: list[can.Message]) -> None:
        for m in messages:
            self.bus.send(m)

    def drain(self, seen: list[tuple[float, str, dict]], started: float) -> None:
        """Decodes what arrived without waiting."""
        while (received := self.bus.recv(timeout=0)) is not None:
            if received.is_extended_id:
                message = DBC.get_message_by_frame_id(received.arbitration_id)
                decoded = message.decode(bytes(received.data))
                seen.append((time.monotonic() - started, message.name, decoded))


HEADER = ("crc", "alive_counter")
SENSORS = {
    "CylinderPosition": {"position_m": 0.1},
    "LinePressures": {"pressure_a_pa": 2.0e6, "pressure_b_pa": 1.0e6},
    "ShaftSpeed": {"shaft_speed_rpm": 1000.0},
}


@pytest.fixture
def lenient(tmp_path) -> Path:
    """A deploy.toml with timeouts of 10 periods (0.2 s): a Python peer on a loaded machine
    keeps its 20 ms period only to within a few tens of milliseconds, and these tests are about
    what the faults do, not about the peer's jitter."""
    config = tmp_path / "deploy.toml"
    config.write_text(
        "[safety]\nsensor_timeout_periods = 10\ncommand_timeout_periods = 10\n"
        "[safe_state]\nvalve_a = 0.2\nvalve_b = 0.1\n"
    )
    return config


def start_controller(binary: Path, channel: str, duration_s: float, config: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [str(binary), "--controller", "pd", "--reference", "scenario:step", "--config", str(config),
         "--bus", f"slcan:{channel}", "--duration", str(duration_s), "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def settle(peer: "Peer", seconds: float = 0.5) -> None:
    """Reads and drops what the other node sent so far (python-can's slcan reads a large
    backlog slowly, which would make the peer late for its first periods)."""
    until = time.monotonic() + seconds
    while time.monotonic() < until:
        peer.bus.recv(timeout=0.01)


def heartbeats(seen: list[tuple[float, str, dict]]) -> list[tuple[float, str, str]]:
    return [(t, str(d["state"]), str(d["safe_reason"])) for t, name, d in seen if name == "ControllerStatus"]


def test_bad_crcs_in_ids_the_controller_does_not_consume_never_trip_a_sensor(
    controller_binary, null_modem, lenient,
):
    # Between every two periods of valid sensor frames, the commands and heartbeat of a second
    # controller with this one's address: bad CRCs and a cut-short frame, four rejected frames
    # per period. Counted against the sensors, they would trip `fault_limit` (3) every period.
    rust_end, python_end = null_modem
    process = start_controller(controller_binary, rust_end, 3.0, lenient)
    peer = Peer(python_end)
    settle(peer, 0.1)
    seen: list[tuple[float, str, dict]] = []
    foreign = ["PumpCommand", "ValveCommand", "ControllerStatus"]
    started = time.monotonic()
    next_send = started
    try:
        while time.monotonic() - started < 3.4:
            if time.monotonic() < next_send:
                time.sleep(0.002)
                continue
            next_send += PERIOD_S
            peer.send(peer.sensors())
            for name in foreign:
                message = DBC.get_message_by_name(name)
                zeros = {s.name: 0 for s in message.signals if s.name not in HEADER}
                bad = bytearray(peer.frame(name, zeros).data)
                bad[0] ^= 0x5A
                peer.bus.send(can.Message(arbitration_id=message.frame_id, is_extended_id=True,
                                          data=bytes(bad)))
            peer.bus.send(can.Message(arbitration_id=DBC.get_message_by_name("PumpCommand").frame_id,
                                      is_extended_id=True, data=b"\x00\x00\x00"))
            peer.drain(seen, started)
    finally:
        peer.bus.shutdown()
        process.wait(timeout=15)
    summary = json.loads(process.stdout.read())
    transitions = [(t["to"], t["reason"]) for t in summary["transitions"]]
    assert transitions == [("run", "none"), ("safe", "shutdown")], process.stderr.read()[-2000:]
    faults = summary["faults"]
    assert (faults["crc"], faults["counter"], faults["length"], faults["timeouts"]) == (0, 0, 0, 0), faults
    assert summary["foreign_rejected"] >= 200, summary["foreign_rejected"]
    assert any(state == "run" for _, state, _ in heartbeats(seen))


def test_a_backlog_flushed_at_once_after_a_stall_does_not_bring_the_controller_back_within_a_tick(
    controller_binary, null_modem, lenient,
):
    # The peer sends its sensors for 1.5 s, holds them back for 1 s, then sends the 50 periods
    # of frames it held (in order, counters intact) at once and goes on at its pace.
    rust_end, python_end = null_modem
    process = start_controller(controller_binary, rust_end, 4.5, lenient)
    peer = Peer(python_end)
    settle(peer, 0.1)
    seen: list[tuple[float, str, dict]] = []
    held: list[can.Message] = []
    flushed_at = None
    started = time.monotonic()
    next_send = started
    try:
        while time.monotonic() - started < 4.0:
            now = time.monotonic() - started
            if time.monotonic() >= next_send:
                frames = peer.sensors()
                if 1.5 <= now < 2.5:
                    held.extend(frames)
                else:
                    if held:
                        peer.send(held)
                        held = []
                        flushed_at = time.monotonic() - started
                    peer.send(frames)
                next_send += PERIOD_S
            peer.drain(seen, started)
            time.sleep(0.002)
    finally:
        peer.bus.shutdown()
        process.wait(timeout=15)
    summary = json.loads(process.stdout.read())
    transitions = [(t["to"], t["reason"]) for t in summary["transitions"]]
    assert transitions[:3] == [("run", "none"), ("safe", "sensor_timeout"), ("run", "none")], transitions
    beats = heartbeats(seen)
    back = [t for t, state, _ in beats if state == "run" and t > flushed_at]
    assert back, beats[-10:]
    # Ten periods of fresh frames after the burst, not the first tick after it.
    assert back[0] - flushed_at >= 8 * PERIOD_S, (flushed_at, back[0])
    assert back[0] - flushed_at < 0.6, (flushed_at, back[0])


def test_the_plant_driver_watchdog_takes_over_when_its_controller_dies(plant_binary, null_modem, lenient):
    # The peer plays the controller against the real valveless-plant: heartbeat in run and a
    # command every period for 2 s, then nothing, as after a kill -9.
    rust_end, python_end = null_modem
    process = subprocess.Popen(
        [str(plant_binary), "--scenario", "step", "--bus", f"slcan:{rust_end}", "--duration", "3",
         "--wait-s", "10", "--config", str(lenient), "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    peer = Peer(python_end)
    seen: list[tuple[float, str, dict]] = []
    settle(peer)
    started = time.monotonic()
    next_send = started
    last_command = started
    try:
        while time.monotonic() - started < 2.0:
            if time.monotonic() >= next_send:
                peer.send([
                    peer.frame("PumpCommand", {"pump_current_ma": 700.0}),
                    peer.frame("ValveCommand", {"valve_a": 0.5, "valve_b": 0.5}),
                    peer.frame("ControllerStatus", {"state": 1, "safe_reason": 0, "crc_faults": 0,
                                                    "counter_faults": 0, "range_faults": 0, "timeouts": 0,
                                                    "deadline_misses": 0, "compute_us": 10}),
                ])
                last_command = time.monotonic()
                next_send += PERIOD_S
            peer.drain(seen, started)
            time.sleep(0.002)
        # Killed: the plant goes on alone.
        time.sleep(1.5)
        peer.drain(seen, started)
    finally:
        peer.bus.shutdown()
        process.wait(timeout=20)
    summary = json.loads(process.stdout.read())
    assert summary["started"], process.stderr.read()[-2000:]
    driver = [(d["state"], d["reason"]) for d in summary["driver"]]
    assert driver == [("safe", "command_timeout")], summary["driver"]
    # The episode began half a period after the first heartbeat; the driver took over within
    # the ten periods of the timeout and the one it is checked in.
    commanded_s = last_command - started
    safe_s = summary["driver"][0]["plant_time_s"]
    assert commanded_s + 8 * PERIOD_S < safe_s < commanded_s + 12 * PERIOD_S + 0.05, (
        commanded_s, safe_s)
    assert summary["last_command"]["pump_current_ma"] == 700.0
    applied = summary["applied_command"]
    assert (applied["pump_current_ma"], applied["valve_a"], applied["valve_b"]) == (0.0, 0.2, 0.1)
    assert any(name == "CylinderPosition" for _, name, _ in seen), "the plant's sensors went out"
