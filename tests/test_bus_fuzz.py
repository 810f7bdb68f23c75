"""Thousands of random payloads at a live station's command channel (real sessions, the engine
paced to real time on its own thread): the station always answers, never accepts a command
outside the command schema, and the drives stay within their limits and off after a trip."""

from __future__ import annotations

import json
import math
import shutil
import socket
import threading
import time
from pathlib import Path
from typing import Any

import jsonschema
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from console.bus import BusStation
from console.bus.client import get_status, open_session, send_command
from console.bus.schemas import load_schema
from sim.devices import make_device
from sim.engine import Engine, Snapshot
from sim.patient import PatientError, PatientProfile

EXAMPLES = Path(__file__).resolve().parents[1] / "docs" / "zenoh"

# The command schema as docs/bus.md states it (op -> required and optional fields), written out
# here rather than imported so that the validator is checked against an independent statement.
FIELDS: dict[str, tuple[set[str], set[str]]] = {
    "start": (set(), set()),
    "pause": (set(), set()),
    "stop": (set(), set()),
    "estop": (set(), {"reason"}),
    "reset": (set(), {"confirm"}),
    "set_mode": ({"mode"}, set()),
    "set_params": ({"params"}, set()),
    "select_exercise": ({"exercise"}, set()),
    "select_device": ({"device"}, set()),
    "set_patient": ({"patient"}, set()),
}
TYPES: dict[str, tuple[type, ...]] = {
    "reason": (str,),
    "confirm": (bool,),
    "mode": (str,),
    "params": (dict,),
    "exercise": (dict,),
    "device": (str,),
    "patient": (dict,),
    "source": (str,),
    "id": (str, int),
}
DEVICE = make_device("myoshirt")
PARAMS = DEVICE.params.specs


def _typed(name: str, value: Any) -> bool:
    types = TYPES[name]
    return isinstance(value, types) and (bool in types or not isinstance(value, bool))


def _number_in(value: Any, lo: float, hi: float) -> bool:
    return (
        not isinstance(value, bool)
        and isinstance(value, (int, float))
        and math.isfinite(value)
        and lo <= value <= hi
    )


def valid_by_schema(payload: bytes) -> bool:
    """Whether a payload may be accepted at all, whatever the device's state."""
    if len(payload) > 16_384:
        return False
    try:
        command = json.loads(payload.decode("utf-8", errors="replace"))
    except (ValueError, RecursionError):
        return False
    if isinstance(command, dict) and command.get("op") == "estop":
        return True  # docs/bus.md: an e-stop stops whatever else is wrong with its request
    try:
        payload.decode("utf-8")
    except UnicodeDecodeError:
        return False
    if not isinstance(command, dict) or command.get("op") not in FIELDS:
        return False
    op = command["op"]
    required, optional = FIELDS[op]
    fields = set(command) - {"op"}
    if not required <= fields or not fields <= required | optional | {"source", "id"}:
        return False
    if not all(_typed(name, command[name]) for name in fields):
        return False
    ident = command.get("id")
    if (isinstance(ident, str) and len(ident) > 128) or (
        isinstance(ident, int) and abs(ident) >= 2**53
    ):
        return False  # docs/bus.md: an id is a tag every JSON reader holds exactly
    if op == "set_mode":
        return command["mode"] in DEVICE.modes
    if op == "set_params":
        params = command["params"]
        return bool(params) and all(
            n in PARAMS and _number_in(v, PARAMS[n].minimum, PARAMS[n].maximum)
            for n, v in params.items()
        )
    if op == "select_device":
        return False  # the station's engine runs a fixed device
    if op == "set_patient":
        try:
            PatientProfile.from_mapping(command["patient"])
        except (PatientError, TypeError, ValueError):
            return False
    return True


# -- payloads -----------------------------------------------------------------------------------------
numbers = st.one_of(
    st.integers(min_value=-(10**6), max_value=10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 1, -1, 0.5, 100.0, 1e308, -1e-308]),
)
scalars = st.one_of(st.none(), st.booleans(), numbers, st.text(max_size=12))
values = st.recursive(
    scalars,
    lambda children: st.one_of(
        st.lists(children, max_size=4), st.dictionaries(st.text(max_size=8), children, max_size=4)
    ),
    max_leaves=12,
)
field_names = st.one_of(st.sampled_from(sorted(TYPES)), st.text(max_size=8))


@st.composite
def commands(draw: st.DrawFn) -> dict[str, Any]:
    op = draw(st.one_of(st.sampled_from(sorted(FIELDS)), st.text(max_size=10)))
    command: dict[str, Any] = {"op": op}
    if op == "set_params":
        names = st.one_of(st.sampled_from(sorted(PARAMS)), st.text(max_size=8))
        command["params"] = draw(st.dictionaries(names, st.one_of(numbers, scalars), max_size=3))
    elif op == "set_mode":
        command["mode"] = draw(st.one_of(st.sampled_from([*DEVICE.modes, "turbo"]), values))
    elif op == "select_exercise":
        kinds = st.sampled_from(["sine", "sweep", "step", "ramp", "force_sweep", "spin"])
        command["exercise"] = draw(
            st.fixed_dictionaries(
                {"kind": kinds},
                optional={
                    "frequency_hz": numbers,
                    "amplitude_deg": numbers,
                    "offset_deg": numbers,
                    "periods": numbers,
                },
            )
        )
    elif op == "set_patient":
        command["patient"] = draw(
            st.fixed_dictionaries(
                {},
                optional={
                    "pseudonym": st.text(max_size=70),
                    "sex": st.sampled_from(["male", "female", "x"]),
                    "height_m": numbers,
                    "mass_kg": numbers,
                    "impairment": numbers,
                    "side": st.sampled_from(["left", "right", "up"]),
                },
            )
        )
    command.update(draw(st.dictionaries(field_names, values, max_size=2)))
    return command


payloads = st.one_of(
    st.binary(max_size=64),
    values.map(lambda v: json.dumps(v).encode()),
    commands().map(lambda c: json.dumps(c).encode()),
    commands().map(lambda c: json.dumps(c).encode()),
    commands().map(lambda c: json.dumps(c).encode()[:-1]),  # cut short
)


class Guard:
    """Engine observer: records every tick whose drive output breaks the supervisor's promise."""

    def __init__(self, engine: Engine) -> None:
        self.limits = engine.device.limits.effort_limits
        self.ticks = 0
        self.violations: list[Snapshot] = []

    def __call__(self, snapshot: Snapshot) -> None:
        self.ticks += 1
        efforts = tuple(snapshot.actuators.values())
        within = all(
            math.isfinite(e) and abs(e) <= 1.001 * lim
            for e, lim in zip(efforts, self.limits, strict=True)
        )
        off = (
            snapshot.safety.ok
            or snapshot.safety.category != "torque_off"
            or all(e == 0.0 for e in efforts)
        )
        if not (within and off) and len(self.violations) < 10:
            self.violations.append(snapshot)


def test_random_payloads_never_crash_the_station_nor_pass_the_validator(tmp_path):
    port = socket.socket()
    port.bind(("127.0.0.1", 0))
    endpoint = f"tcp/127.0.0.1:{port.getsockname()[1]}"
    port.close()
    text = (EXAMPLES / "station.json5").read_text().replace("tcp/127.0.0.1:7447", endpoint)
    (tmp_path / "station.json5").write_text(text)
    shutil.copy(EXAMPLES / "credentials.txt", tmp_path / "credentials.txt")

    engine = Engine(make_device("myoshirt"), seed=0)
    guard = Guard(engine)
    engine.add_observer(guard)
    station = BusStation(
        engine, "fuzz", zenoh_config=str(tmp_path / "station.json5"), commands_enabled=True
    )
    station.start()
    engine.start_thread(realtime=True)
    session = open_session([endpoint], EXAMPLES / "therapist.json5")
    check_reply = jsonschema.Draft202012Validator(load_schema("command_reply"))
    counts = {"sent": 0, "accepted": 0}
    started = time.monotonic()

    @settings(
        max_examples=500,
        deadline=None,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(st.lists(payloads, min_size=1, max_size=10))
    @example([b"x" * 20_000, json.dumps({"op": "estop", "reason": "y" * 17_000}).encode()])
    @example(
        [
            b'{"op": "set_params", "params": {"support_pct": NaN}}',
            b'{"op": "set_params", "params": {}}',
        ]
    )
    @example([b"[" * 10_000 + b"]" * 10_000, b"\xff\xfe", b'{"op": "start", "op": "stop"}'])
    @example(
        [
            b'{"op": "reset", "confirm": 1}',
            b'{"op": "set_mode", "mode": true}',
            b'{"op": "stop", "id": true}',
        ]
    )
    def run(batch: list[bytes]) -> None:
        for payload in batch:
            reply = send_command(session, "fuzz", payload, timeout_s=5.0)
            counts["sent"] += 1
            check_reply.validate(reply)
            assert not reply.get("error", "").startswith("no reply"), payload
            if reply["ok"]:
                counts["accepted"] += 1
                assert valid_by_schema(payload), payload

    try:
        run()
        elapsed = time.monotonic() - started
        assert engine._thread is not None and engine._thread.is_alive()
        status = get_status(session, "fuzz")
        assert status is not None and status["station"] == "fuzz"
        assert guard.violations == []
        assert send_command(session, "fuzz", {"op": "estop", "reason": "end of fuzz"}) == {
            "ok": True
        }
        done = threading.Event()
        after = engine.seq + 1
        engine.add_observer(lambda s: done.set() if s.seq > after else None)
        assert done.wait(5.0)
        assert engine.last_snapshot is not None and engine.last_snapshot.actuators["motor"] == 0.0
        assert engine.supervisor.status.state == "estop"
    finally:
        engine.stop_loop()
        session.close()
        station.close()
    assert counts["sent"] >= 1000 and counts["accepted"] > 0
    print(
        f"{counts['sent']} payloads ({counts['accepted']} accepted) in {elapsed:.1f} s; "
        f"the engine ran {guard.ticks} ticks meanwhile"
    )
