"""The deployed loop's CAN layer against independent tools (DESIGN §7).

- cantools reads ``deploy/valveless.dbc`` and decodes the frames the Rust codec encodes, and the
  Rust codec decodes the frames cantools encodes, for every signal at its limits and in between;
  both refuse the same values past the limits.
- python-can's ``slcan`` interface on a pty exchanges extended frames with the Rust slcan
  transport, and python-can's ``LogReader`` reads the candump log the Rust side writes.
- A cannelloni packet built here from the format's description reaches the Rust UDP transport,
  and the packet it sends back parses the same way.

The Rust side runs as the examples ``codec_roundtrip`` (JSON lines in, JSON lines out) and
``bus_peer`` (one bus end driven by ``send``/``recv`` lines), built by the fixture. The CRC is
recomputed here bit by bit, independently of the Rust table-driven one.
"""

from __future__ import annotations

import json
import random
import select
import socket
import struct
import subprocess
from pathlib import Path
from typing import Any

import can
import cantools
import pytest
from conftest import crc8_sae_j1850, frame_crc

ROOT = Path(__file__).resolve().parents[2]
DBC_PATH = ROOT / "deploy" / "valveless.dbc"
WAIT_S = 10.0

# DBC message -> (Rust `Message` variant, {DBC signal: Rust field}).
RUST_NAMES: dict[str, tuple[str, dict[str, str]]] = {
    "PumpCommand": ("PumpCommand", {"pump_current_ma": "pump_current_ma"}),
    "ValveCommand": ("ValveCommand", {"valve_a": "valve_a", "valve_b": "valve_b"}),
    "CylinderPosition": ("Position", {"position_m": "position_m"}),
    "LinePressures": (
        "Pressures",
        {"pressure_a_pa": "pressure_a_pa", "pressure_b_pa": "pressure_b_pa"},
    ),
    "ShaftSpeed": ("ShaftSpeed", {"shaft_speed_rpm": "shaft_speed_rpm"}),
    "PositionSetpoint": (
        "Setpoint",
        {"position_m": "position_m", "velocity_m_per_s": "velocity_m_per_s"},
    ),
    "ControllerStatus": (
        "Status",
        {
            "state": "state",
            "safe_reason": "reason",
            "crc_faults": "crc_faults",
            "counter_faults": "counter_faults",
            "range_faults": "range_faults",
            "timeouts": "timeouts",
            "deadline_misses": "deadline_misses",
            "compute_us": "compute_us",
        },
    ),
}
HEADER = ("crc", "alive_counter")


def test_the_independent_crc_matches_the_catalogue_check_value() -> None:
    assert crc8_sae_j1850(b"123456789") == 0x4B


# ------------------------------------------------------------------------------------------------
# Fixtures


@pytest.fixture(scope="module")
def examples() -> dict[str, Path]:
    """The example binaries, built on the release profile the Rust tests use."""
    done = subprocess.run(
        [
            "cargo",
            "build",
            "--release",
            "--quiet",
            "--message-format=json",
            "-p",
            "valveless-deploy",
            "--example",
            "codec_roundtrip",
            "--example",
            "bus_peer",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=1800,
        check=True,
    )
    paths = {}
    for line in done.stdout.splitlines():
        artifact = json.loads(line)
        if artifact.get("reason") == "compiler-artifact" and artifact.get("executable"):
            paths[artifact["target"]["name"]] = Path(artifact["executable"])
    assert set(paths) == {"codec_roundtrip", "bus_peer"}, done.stdout[-2000:]
    return paths


@pytest.fixture(scope="module")
def db() -> cantools.database.can.Database:
    return cantools.database.load_file(DBC_PATH)


def run_codec(examples: dict[str, Path], mode: str, lines: list[dict[str, Any]]) -> list[dict]:
    """One `codec_roundtrip` run over `lines`, one answer per line."""
    done = subprocess.run(
        [examples["codec_roundtrip"], mode],
        input="".join(json.dumps(line) + "\n" for line in lines),
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    answers = [json.loads(line) for line in done.stdout.splitlines()]
    assert len(answers) == len(lines), done.stderr
    return answers


# ------------------------------------------------------------------------------------------------
# Codec against cantools


def payload_signals(message: cantools.database.can.Message) -> list:
    return [s for s in message.signals if s.name not in HEADER]


def samples(signal, rng: random.Random) -> list[float]:
    """Both limits, the middle, values just inside the limits off the grid, random values."""
    low, high, step = signal.minimum, signal.maximum, signal.scale
    values = [low, high, (low + high) / 2, low + 0.37 * step, high - 0.61 * step]
    values += [rng.uniform(low, high) for _ in range(20)]
    if signal.choices or step == 1:  # enums and counts are integers
        values = sorted({round(v) for v in values})
    return values


def middle(signal) -> float:
    raw = round(((signal.minimum + signal.maximum) / 2 - signal.offset) / signal.scale)
    return raw * signal.scale + signal.offset


def rust_message(message_name: str, values: dict[str, float], db) -> dict[str, Any]:
    """The Rust `Message` JSON of DBC signal values."""
    variant, fields = RUST_NAMES[message_name]
    message = db.get_message_by_name(message_name)
    body: dict[str, Any] = {}
    for signal, field in fields.items():
        value = values[signal]
        choices = message.get_signal_by_name(signal).choices
        if choices:
            body[field] = str(choices[round(value)])
        elif message_name == "ControllerStatus":
            body[field] = round(value)
        else:
            body[field] = value
    return {variant: body}


def rust_values(message_name: str, rust: dict[str, Any], db) -> dict[str, float]:
    """DBC signal values of a Rust `Message` JSON."""
    variant, fields = RUST_NAMES[message_name]
    (got_variant, body), = rust.items()
    assert got_variant == variant
    message = db.get_message_by_name(message_name)
    values = {}
    for signal, field in fields.items():
        choices = message.get_signal_by_name(signal).choices
        if choices:
            names = {str(name): raw for raw, name in choices.items()}
            values[signal] = names[body[field]]
        else:
            values[signal] = body[field]
    return values


def cases(db) -> list[tuple[str, dict[str, float]]]:
    """Per message, per signal, per sample: all signal values (the others in the middle)."""
    rng = random.Random(13)
    out = []
    for message in db.messages:
        signals = payload_signals(message)
        for signal in signals:
            for value in samples(signal, rng):
                values = {s.name: middle(s) for s in signals}
                values[signal.name] = value
                out.append((message.name, values))
    return out


def test_the_dbc_has_the_messages_the_rust_codec_knows_as_extended_j1939_frames(db) -> None:
    assert sorted(m.name for m in db.messages) == sorted(RUST_NAMES)
    for message in db.messages:
        assert message.is_extended_frame and message.length == 8
        assert message.protocol == "j1939"
        assert (message.frame_id >> 16) & 0xFF == 0xFF  # proprietary B PGN
        assert [s.name for s in message.signals[:2]] == list(HEADER)
        assert all(s.byte_order == "little_endian" for s in message.signals)
        assert set(s.name for s in payload_signals(message)) == set(RUST_NAMES[message.name][1])
        assert message.comment and all(s.comment for s in message.signals)


def test_cantools_decodes_every_signal_the_rust_codec_encodes(examples, db) -> None:
    sent = cases(db)
    answers = run_codec(examples, "encode", [rust_message(n, v, db) for n, v in sent])
    counters: dict[str, int] = {}
    for (name, values), answer in zip(sent, answers):
        assert "id" in answer, (name, values, answer)
        message = db.get_message_by_frame_id(answer["id"])
        assert message.name == name
        data = bytes.fromhex(answer["data"])
        assert len(data) == 8
        decoded = db.decode_message(answer["id"], data, decode_choices=False)
        assert decoded["crc"] == frame_crc(answer["id"], data)
        assert decoded["alive_counter"] == counters.get(name, 0), name
        counters[name] = (counters.get(name, 0) + 1) % 16
        for signal in payload_signals(message):
            got, want = decoded[signal.name], values[signal.name]
            assert abs(got - want) <= signal.scale * (0.5 + 1e-9), (name, signal.name, want, got)
    assert len(counters) == len(RUST_NAMES)


def test_the_rust_codec_decodes_every_signal_cantools_encodes(examples, db) -> None:
    sent = cases(db)
    frames = []
    counters: dict[str, int] = {}
    for name, values in sent:
        message = db.get_message_by_name(name)
        counter = counters.get(name, 0)
        counters[name] = (counter + 1) % 16
        data = bytearray(message.encode({"crc": 0, "alive_counter": counter, **values}))
        data[0] = frame_crc(message.frame_id, bytes(data))
        frames.append({"id": message.frame_id, "data": data.hex().upper()})
    answers = run_codec(examples, "decode", frames)
    for (name, values), frame, answer in zip(sent, frames, answers):
        assert "message" in answer, (name, values, answer)
        got = rust_values(name, answer["message"], db)
        by_cantools = db.decode_message(
            frame["id"], bytes.fromhex(frame["data"]), decode_choices=False
        )
        for signal in payload_signals(db.get_message_by_name(name)):
            want = values[signal.name]
            assert abs(got[signal.name] - want) <= signal.scale * (0.5 + 1e-9), (name, signal.name)
            assert got[signal.name] == pytest.approx(by_cantools[signal.name], rel=1e-12, abs=1e-12)


def test_both_sides_refuse_values_past_the_limits(examples, db) -> None:
    too_far = []
    for message in db.messages:
        if message.name == "ControllerStatus":
            continue  # enums (the Rust types cannot hold more) and saturating counts
        signals = payload_signals(message)
        for signal in signals:
            for value in (signal.minimum - signal.scale, signal.maximum + signal.scale):
                values = {s.name: middle(s) for s in signals} | {signal.name: value}
                with pytest.raises(cantools.database.errors.EncodeError):
                    message.encode({"crc": 0, "alive_counter": 0, **values})
                too_far.append((f"{message.name}.{signal.name}", message.name, values))
    answers = run_codec(examples, "encode", [rust_message(n, v, db) for _, n, v in too_far])
    for (path, _, _), answer in zip(too_far, answers):
        assert answer.get("fault") == "OutOfRange", (path, answer)
        assert path in answer["error"]


def test_the_rust_codec_rejects_raw_values_past_the_limits_that_cantools_writes_unchecked(
    examples, db
) -> None:
    frames, expected = [], []
    for message in db.messages:
        for signal in payload_signals(message):
            raw = round((signal.maximum + signal.scale - signal.offset) / signal.scale)
            if raw >= 2 ** (signal.length - int(signal.is_signed)):
                continue  # the limit is the end of the bits (the heartbeat's counts)
            values = {s.name: middle(s) for s in payload_signals(message)}
            values[signal.name] = signal.maximum + signal.scale
            data = bytearray(
                message.encode({"crc": 0, "alive_counter": 0, **values}, strict=False)
            )
            data[0] = frame_crc(message.frame_id, bytes(data))
            frames.append({"id": message.frame_id, "data": data.hex()})
            expected.append(f"{message.name}.{signal.name}")
    # Each frame on a fresh decoder, so that none is rejected for its counter instead.
    for frame, path in zip(frames, expected):
        (answer,) = run_codec(examples, "decode", [frame])
        assert answer.get("fault") == "OutOfRange" and path in answer["error"], (path, answer)
    assert len(expected) == 11  # all but six counts of the heartbeat


def test_the_heartbeat_counts_saturate_as_the_dbc_says(examples, db) -> None:
    status = {
        "Status": {
            "state": "safe",
            "reason": "transport_loss",
            "crc_faults": 1000,
            "counter_faults": 5,
            "range_faults": 127,
            "timeouts": 128,
            "deadline_misses": 0,
            "compute_us": 65535,
        }
    }
    (answer,) = run_codec(examples, "encode", [status])
    decoded = db.decode_message(answer["id"], bytes.fromhex(answer["data"]))
    assert str(decoded["state"]) == "safe" and str(decoded["safe_reason"]) == "transport_loss"
    assert [decoded[k] for k in ("crc_faults", "counter_faults", "range_faults", "timeouts")] == [
        127,
        5,
        127,
        127,
    ]
    assert decoded["compute_us"] == 4095


def test_crc_and_counter_faults_of_cantools_frames_are_rejected_by_the_rust_decoder(
    examples, db
) -> None:
    message = db.get_message_by_name("PumpCommand")

    def frame(counter: int, current: float, corrupt: bool = False) -> dict[str, Any]:
        values = {"crc": 0, "alive_counter": counter, "pump_current_ma": current}
        data = bytearray(message.encode(values))
        data[0] = frame_crc(message.frame_id, bytes(data)) ^ (0x01 if corrupt else 0)
        return {"id": message.frame_id, "data": data.hex()}

    answers = run_codec(
        examples,
        "decode",
        [
            frame(14, 1.0),
            frame(15, 2.0),
            frame(0, 3.0),
            frame(0, 3.0),
            frame(2, 4.0),
            frame(3, 5.0, corrupt=True),
            frame(3, 6.0),
        ],
    )
    assert [a.get("fault") for a in answers] == [
        None,
        None,
        None,  # 15 -> 0 wraps
        "RepeatedCounter",
        "SkippedCounter",
        "Crc",
        None,
    ]
    assert answers[2]["message"] == {"PumpCommand": {"pump_current_ma": 3.0}}


# ------------------------------------------------------------------------------------------------
# slcan with python-can, candump log with python-can's LogReader


class BusPeer:
    """The `bus_peer` example, one command and one answer at a time."""

    def __init__(self, binary: Path, spec: str, log: Path | None = None) -> None:
        args = [str(binary), spec] + (["--log", str(log)] if log else [])
        self.process = subprocess.Popen(
            args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        # The first answer says the bus is open (the socket bound, the device set up).
        assert self.command("recv 0") == "none"

    def command(self, line: str) -> str:
        assert self.process.stdin and self.process.stdout
        self.process.stdin.write(line + "\n")
        self.process.stdin.flush()
        ready, _, _ = select.select([self.process.stdout], [], [], WAIT_S)
        assert ready, f"bus_peer gave no answer to {line!r}"
        return self.process.stdout.readline().strip()

    def close(self) -> None:
        try:
            if self.process.poll() is None:
                assert self.process.stdin
                self.process.stdin.write("quit\n")
                self.process.stdin.close()
                self.process.wait(timeout=WAIT_S)
        finally:
            if self.process.poll() is None:
                self.process.kill()
                self.process.wait()


def test_python_can_slcan_and_the_rust_slcan_transport_exchange_extended_frames(
    examples, db, null_modem, tmp_path
) -> None:
    rust_end, python_end = null_modem
    log = tmp_path / "bus.log"
    peer = BusPeer(examples["bus_peer"], f"slcan:{rust_end}", log)
    bus = can.Bus(interface="slcan", channel=python_end, sleep_after_open=0)
    try:
        # Rust encodes and sends; python-can receives; cantools decodes.
        rust_messages = [
            {"PumpCommand": {"pump_current_ma": -2999.0}},
            {"ValveCommand": {"valve_a": 0.0, "valve_b": 0.75}},
            {
                "Status": {
                    "state": "run",
                    "reason": "none",
                    "crc_faults": 3,
                    "counter_faults": 0,
                    "range_faults": 1,
                    "timeouts": 0,
                    "deadline_misses": 2,
                    "compute_us": 17,
                }
            },
        ]
        frames = run_codec(examples, "encode", rust_messages)
        logged = []
        for frame in frames:
            line = f"{frame['id']:08X}#{frame['data']}"
            assert peer.command(f"send {line}") == "sent"
            logged.append((frame["id"], bytes.fromhex(frame["data"])))
            received = bus.recv(timeout=WAIT_S)
            assert received is not None, line
            assert received.is_extended_id and not received.is_remote_frame
            assert (received.arbitration_id, bytes(received.data)) == logged[-1]
        first = db.decode_message(*logged[0])
        assert first["pump_current_ma"] == -2999
        status = db.decode_message(*logged[2])
        assert str(status["state"]) == "run" and status["deadline_misses"] == 2

        # cantools encodes; python-can sends; Rust receives and decodes.
        position = db.get_message_by_name("CylinderPosition")
        pressures = db.get_message_by_name("LinePressures")
        sent = []
        for counter, (message, values) in enumerate(
            [
                (position, {"position_m": 0.123456}),
                (pressures, {"pressure_a_pa": 12_345_670.0, "pressure_b_pa": -150_000.0}),
                (position, {"position_m": 1.3}),
            ]
        ):
            data = bytearray(message.encode({"crc": 0, "alive_counter": counter // 2, **values}))
            data[0] = frame_crc(message.frame_id, bytes(data))
            bus.send(can.Message(arbitration_id=message.frame_id, is_extended_id=True, data=data))
            line = peer.command("recv 5000")
            assert line == f"{message.frame_id:08X}#{data.hex().upper()}"
            logged.append((message.frame_id, bytes(data)))
            sent.append({"id": message.frame_id, "data": data.hex()})
        decoded = run_codec(examples, "decode", sent)
        assert decoded[0]["message"]["Position"]["position_m"] == pytest.approx(0.123456, abs=5e-7)
        assert decoded[1]["message"]["Pressures"]["pressure_b_pa"] == pytest.approx(-150_000.0)
        assert decoded[2]["message"]["Position"]["position_m"] == pytest.approx(1.3, abs=5e-7)

        # Standard frames are not ours: skipped, not an error.
        bus.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x01"))
        assert peer.command("recv 200") == "none"
    finally:
        bus.shutdown()
        peer.close()

    with can.LogReader(log) as reader:
        read = [(m.arbitration_id, bytes(m.data), m.is_extended_id, m.channel) for m in reader]
    assert read == [(i, d, True, "can0") for i, d in logged]


# ------------------------------------------------------------------------------------------------
# CAN over UDP (cannelloni)


def test_the_rust_udp_transport_speaks_the_cannelloni_format(examples) -> None:
    python = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    python.bind(("127.0.0.1", 0))
    python.settimeout(WAIT_S)
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    rust_port = probe.getsockname()[1]
    probe.close()
    peer = BusPeer(
        examples["bus_peer"], f"udp:127.0.0.1:{rust_port}=127.0.0.1:{python.getsockname()[1]}"
    )
    try:
        # version 2, op code DATA, sequence 7, two frames: a standard one (skipped), ours.
        packet = struct.pack(">BBBH", 2, 0, 7, 2)
        packet += struct.pack(">IB", 0x123, 2) + b"\xAA\xBB"
        packet += struct.pack(">IB", 0x80000000 | 0x0CFF1080, 3) + b"\x01\x02\x03"
        python.sendto(packet, ("127.0.0.1", rust_port))
        assert peer.command("recv 5000") == "0CFF1080#010203"
        assert peer.command("send 18FF4080#0102030405060708") == "sent"
        reply, _ = python.recvfrom(2048)
        version, op_code, _sequence, count = struct.unpack(">BBBH", reply[:5])
        can_id, length = struct.unpack(">IB", reply[5:10])
        assert (version, op_code, count) == (2, 0, 1)
        assert can_id == 0x80000000 | 0x18FF4080 and reply[10 : 10 + length] == bytes(range(1, 9))
        assert len(reply) == 10 + length
        python.sendto(b"\x02\x00", ("127.0.0.1", rust_port))
        assert peer.command("recv 5000").startswith("error: bus `udp:")
    finally:
        peer.close()
        python.close()
