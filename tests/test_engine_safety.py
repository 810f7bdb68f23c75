"""The engine's command entry, its lifecycle and every trip of the safety supervisor (Myoshirt)."""

from __future__ import annotations

import math
import threading
import time

import pytest

from sim.commands import CommandError, parse_command
from sim.devices import make_device
from sim.devices.myoshirt import Myoshirt
from sim.engine import Engine, Event, Snapshot, _RealTimeMeter
from sim.safety import (
    ActuatorCommand,
    SafetyLimits,
    SafetyReading,
    SafetyStatus,
    SafetySupervisor,
)


def _running_engine(
    mode: str = "IF", variant: str = "wearable", seconds: float = 1.0
) -> tuple[Engine, list[Snapshot]]:
    engine = Engine(Myoshirt(variant, mode=mode), seed=3)
    snapshots: list[Snapshot] = []
    engine.add_observer(snapshots.append)
    assert engine.submit({"op": "start"}).ok
    engine.run(seconds)
    return engine, snapshots


# -- command schema ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("raw", "fragment"),
    [
        ("not json", "not valid JSON"),
        ("[1, 2]", "JSON object"),
        ({"op": "fly"}, "'op' must be one of"),
        ({}, "command has no 'op'; it must be one of"),
        ({"op": "set_mode"}, "missing field 'mode'"),
        ({"op": "set_mode", "mode": 3}, "must be text, got an integer"),
        ({"op": "start", "speed": 2}, "unexpected field 'speed'"),
        ({"op": "select_device", "device": "toaster"}, "device must be one of"),
        ({"op": "set_params", "params": True}, "must be an object, got true or false"),
        (b"\xff\xfe", "not UTF-8"),
        ("x" * 20000, "limit"),
    ],
)
def test_malformed_commands_are_refused_with_a_reason(raw: object, fragment: str) -> None:
    with pytest.raises(CommandError, match=fragment):
        parse_command(raw)


class _ParamSpy(Myoshirt):
    """A Myoshirt that notes the support its controller used in each tick."""

    def __init__(self) -> None:
        super().__init__(mode="IF")
        self.support_used: list[float] = []

    def control(self, t_s: float, running: bool):
        self.support_used.append(self.params["support_pct"])
        return super().control(t_s, running)


def test_a_snapshot_reports_the_parameter_values_its_tick_used() -> None:
    device = _ParamSpy()
    engine = Engine(device, seed=3)
    snapshots: list[Snapshot] = []
    engine.add_observer(snapshots.append)
    assert engine.submit({"op": "start"}).ok
    engine.run(0.1)
    assert engine.submit({"op": "set_params", "params": {"support_pct": 30.0}}).ok
    engine.run(0.5)
    shown = [s.params["support_pct"] for s in snapshots]
    assert shown == device.support_used
    assert shown[0] == 70.0 and 30.0 < shown[-1] < 70.0, "the change is ramping"


def test_state_dependent_refusals_name_the_reason() -> None:
    engine = Engine(Myoshirt(mode="IF"), seed=0)
    assert "not running" in (engine.submit({"op": "pause"}).error or "")
    assert "mode must be one of" in (engine.submit({"op": "set_mode", "mode": "XYZ"}).error or "")
    result = engine.submit({"op": "set_params", "params": {"support_pct": 150}})
    assert not result.ok and "support_pct must be within 0.0..100.0" in (result.error or "")
    result = engine.submit({"op": "set_params", "params": {"no_such": 1}})
    assert not result.ok and "unknown parameter" in (result.error or "")
    assert engine.submit({"op": "start"}).ok
    engine.tick()
    assert "stop first" in (
        engine.submit({"op": "select_device", "device": "myoshirt"}).error or ""
    )
    assert "already running" in (engine.submit({"op": "start"}).error or "")


def test_a_commands_events_carry_its_id() -> None:
    """A client with several commands in flight tells which one an event answers by its own
    id: accepted at the tick, refused at once, or refused at the tick after the state changed.
    An id no JSON reader holds exactly, or a long text, is refused naming the field."""
    engine = Engine(Myoshirt(mode="IF"), seed=0)
    events: list[Event] = []
    engine.add_listener(events.append)
    assert engine.submit({"op": "start", "id": "go-1"}).ok
    assert engine.submit({"op": "start", "id": 2}).ok  # valid now, refused at the tick
    assert not engine.submit({"op": "set_mode", "mode": "XYZ", "id": "m"}).ok
    engine.tick()
    answered = [(e.kind, e.data.get("op"), e.data.get("id")) for e in events]
    assert ("command_rejected", "set_mode", "m") in answered
    assert ("command_accepted", "start", "go-1") in answered
    assert ("command_rejected", "start", 2) in answered
    untagged = engine.submit({"op": "pause"})
    engine.tick()
    assert untagged.ok and "id" not in events[-1].data
    too_large = engine.submit({"op": "stop", "id": 2**53})
    assert too_large.error == (
        "stop: field 'id' must be an integer within ±9007199254740991 (2^53 - 1), "
        "got one of 16 digits"
    )
    too_long = engine.submit({"op": "stop", "id": "x" * 129})
    assert too_long.error == "stop: field 'id' must be at most 128 characters, got 129"
    assert "id" not in events[-1].data  # not echoed either
    assert engine.submit({"op": "stop", "id": -(2**53 - 1)}).ok


def test_the_patient_goes_with_a_device_switch_or_its_refusal_is_said() -> None:
    """The new device simulates the patient the console names; one it cannot wear is dropped
    with the reason, not kept as a name over the default person."""
    engine = Engine(make_device("myoshirt"), seed=0, device_factory=make_device)
    events: list[Event] = []
    engine.add_listener(events.append)
    long_arm = {
        "pseudonym": "D",
        "sex": "male",
        "height_m": 1.72,
        "mass_kg": 74.0,
        "upper_arm_m": 0.308,
        "forearm_m": 0.255,
    }
    assert engine.submit({"op": "set_patient", "patient": long_arm}).ok
    assert engine.submit({"op": "select_device", "device": "raupex"}).ok
    engine.tick()
    worn = engine.status()["patient_profile"]
    assert worn["pseudonym"] == "D" and worn["upper_arm_m"] == pytest.approx(0.308)
    assert [e.data["patient"]["pseudonym"] for e in events if e.kind == "patient_changed"][
        -1
    ] == "D"
    left = {**long_arm, "pseudonym": "L", "side": "left"}
    assert engine.submit({"op": "set_patient", "patient": left}).ok
    assert engine.submit({"op": "select_device", "device": "cable4"}).ok
    engine.tick()
    dropped = [e for e in events if e.kind == "patient_changed"][-1]
    assert dropped.data["patient"] == {} and "right" in dropped.data["reason"]
    assert engine.patient == {}
    assert engine.status()["patient_profile"] is None


def test_a_latched_stop_survives_a_device_switch() -> None:
    """Choosing another device does not clear an emergency stop: the switch is refused until
    a deliberate reset, and an e-stop pressed while the new device is being built stays
    latched on it (a new device came with a cleared supervisor)."""
    engine = Engine(make_device("myoshirt"), seed=0, device_factory=make_device)
    assert engine.submit({"op": "estop", "reason": "pressed"}).ok
    engine.tick()
    refused = engine.submit({"op": "select_device", "device": "raupex"})
    assert not refused.ok
    assert refused.error == "device change refused: safety estop (pressed); reset first"
    assert engine.device.name == "myoshirt"
    assert engine.submit({"op": "reset"}).ok
    engine.tick()

    def build_while_pressed(name: str):
        device = make_device(name)
        assert engine.submit({"op": "estop", "reason": "pressed during the switch"}).ok
        return device

    engine._factory = build_while_pressed
    assert engine.submit({"op": "select_device", "device": "raupex"}).ok
    snapshot = engine.tick()
    assert engine.device.name == "raupex"
    assert snapshot.safety.state == "estop"
    assert snapshot.safety.reason == "pressed during the switch"
    assert engine.submit({"op": "start"}).error == (
        "start refused: safety estop (pressed during the switch); reset first"
    )
    assert engine.tick().safety.state == "estop"


def test_a_device_selected_again_takes_back_its_settings() -> None:
    """Switching away and back returned the Myoshirt to IF / 70 % support in silence; now it
    comes back with the mode, support and exercise it was left with, and the event says so."""
    engine = Engine(make_device("myoshirt"), seed=0, device_factory=make_device)
    events: list[Event] = []
    engine.add_listener(events.append)
    sine = {"kind": "sine", "frequency_hz": 0.5, "amplitude_deg": 30.0, "offset_deg": 45.0}
    for command in (
        {"op": "set_mode", "mode": "DF"},
        {"op": "set_params", "params": {"support_pct": 10.0}},
        {"op": "select_exercise", "exercise": sine},
        {"op": "select_device", "device": "raupex"},
    ):
        assert engine.submit(command).ok
    engine.tick()
    assert engine.device.name == "raupex" and engine.device.mode == "automatic"
    first = [e for e in events if e.kind == "device_changed"][-1]
    assert "restored" not in first.data  # first selection: the device's defaults
    assert engine.submit({"op": "select_device", "device": "myoshirt"}).ok
    engine.tick()
    status = engine.status()
    assert status["mode"] == "DF"
    assert status["param_targets"]["support_pct"] == 10.0
    assert status["params"]["support_pct"] == 10.0  # in force at once: the device is idle
    assert status["exercise"] == sine
    back = [e for e in events if e.kind == "device_changed"][-1]
    assert back.data["restored"] == {
        "mode": "DF",
        "params": {"support_pct": 10.0},
        "exercise": sine,
    }


def test_the_real_time_factor_restarts_with_the_simulated_clock() -> None:
    """A device switch restarts simulated time at 0; the factor was differenced across it and
    read "-311x real time"."""
    meter = _RealTimeMeter(0.0, 0.0)
    for k in range(1, 40):
        factor = meter.update(0.1 * k, 0.1 * k)
    assert factor == pytest.approx(1.0)
    factor = meter.update(4.0, 0.0)  # new device: t = 0
    for k in range(1, 40):
        factor = meter.update(4.0 + 0.1 * k, 0.05 * k)
        assert factor >= 0.0
    assert factor == pytest.approx(0.5)


def test_a_misspelled_exercise_field_is_refused_not_ignored() -> None:
    engine = Engine(Myoshirt(mode="IF"), seed=0)
    sweep = {"kind": "sweep", "frequencies_hz": [0.5], "periods": 2}
    assert engine.submit({"op": "select_exercise", "exercise": sweep}).ok
    result = engine.submit({"op": "select_exercise", "exercise": {**sweep, "periodz": 5}})
    assert not result.ok
    assert "exercise.periodz is not a field of a sweep exercise" in (result.error or "")
    assert "'periods'" in (result.error or ""), "the valid fields are listed"
    sine = {"kind": "sine", "frequency_hz": 0.5, "amplitude_deg": 20.0, "offset_deg": 40.0}
    assert engine.submit({"op": "select_exercise", "exercise": {**sine, "lead_in_s": 1.0}}).ok
    # A count is a whole number: 2.5 periods used to play 2 without a word.
    halves = engine.submit({"op": "select_exercise", "exercise": {**sweep, "periods": 2.5}})
    assert halves.error == "exercise.periods must be an integer within 1..100, got 2.5"


def test_a_refusal_can_be_asked_for_without_sending_the_command() -> None:
    engine = Engine(Myoshirt(mode="IF"), seed=0)
    events: list = []
    engine.add_listener(events.append)
    assert "pause refused: not running" in (engine.refusal({"op": "pause"}) or "")
    assert engine.refusal({"op": "fly"}) is not None
    assert engine.refusal({"op": "start"}) is None
    engine.tick()
    assert engine.run_state == "idle" and not events, "nothing was queued or reported"


def test_rejections_are_events_and_the_loop_keeps_running() -> None:
    engine = Engine(Myoshirt(mode="IF"), seed=0)
    events: list[Event] = []
    engine.add_listener(events.append)
    engine.submit({"op": "start"})
    engine.run(0.2)
    engine.submit({"op": "set_params", "params": {"if_kp": "fast"}})
    before = engine.seq
    engine.run(0.2)
    assert engine.seq == before + 200
    assert engine.run_state == "running"
    assert any(
        e.kind == "command_rejected" and "if_kp must be a number" in e.data["reason"]
        for e in events
    )


# -- the loop ------------------------------------------------------------------------------------------
def test_snapshots_are_immutable_and_sequential() -> None:
    _, snaps = _running_engine(seconds=0.05)
    assert [s.seq for s in snaps] == list(range(snaps[0].seq, snaps[0].seq + len(snaps)))
    with pytest.raises(AttributeError):
        snaps[0].seq = 5  # type: ignore[misc]
    assert math.isclose(snaps[-1].t_s - snaps[0].t_s, 0.049, abs_tol=1e-9)


def test_motor_is_off_until_started() -> None:
    engine = Engine(Myoshirt(mode="IF"), seed=0)
    snaps: list[Snapshot] = []
    engine.add_observer(snaps.append)
    engine.run(0.2)
    assert all(s.actuators["motor"] == 0.0 for s in snaps)
    assert all(s.run_state == "idle" for s in snaps)


# -- emergency stop --------------------------------------------------------------------------------------
def test_estop_zeroes_effort_from_the_next_tick_and_latches() -> None:
    engine, snaps = _running_engine(seconds=1.0)
    assert any(abs(s.actuators["motor"]) > 1.0 for s in snaps[-200:]), (
        "the drive should be working before the stop"
    )
    assert engine.submit({"op": "estop"}).ok
    next_tick = engine.tick()
    assert next_tick.actuators["motor"] == 0.0
    assert next_tick.safety.state == "estop"
    engine.run(0.5)
    assert engine.last_snapshot is not None and engine.last_snapshot.actuators["motor"] == 0.0
    refused = engine.submit({"op": "start"})
    assert not refused.ok and "reset first" in (refused.error or "")
    paused = engine.submit({"op": "pause"})
    assert paused.error == "pause refused: not running (emergency stop latched)"


@pytest.mark.parametrize(
    ("raw", "said"),
    [
        ('{"op": "estop", "reason": 5}', "field 'reason' must be text"),
        ('{"op": "estop", "id": 1.5}', "field 'id' must be text or an integer, got a number"),
        ('{"op": "estop", "reason": "x", "why": "typo"}', "emergency stop (x)"),
        (b'{"op": "estop", "reason": "\xff"}', "not UTF-8"),
        ('{"op": "start", "op": "estop"}', "'op' appears more than once"),
        ('{"op": "estop", "op": "start"}', "'op' appears more than once"),
    ],
)
def test_a_malformed_estop_still_stops_and_says_what_was_wrong(raw: object, said: str) -> None:
    """A buggy client's emergency stop used to be refused for its form, the device running on."""
    engine, _ = _running_engine(seconds=0.3)
    assert engine.submit(raw, source="bus").ok
    after = [engine.tick() for _ in range(5)]
    assert all(s.safety.state == "estop" and s.actuators["motor"] == 0.0 for s in after)
    assert said in (after[-1].safety.reason or "")


def test_a_command_with_a_repeated_field_is_refused() -> None:
    """JSON parsers keep the last of repeated keys; a log or proxy reading the first would see
    another command than the engine ran."""
    engine = Engine(Myoshirt(mode="IF"), seed=0)
    refused = engine.submit('{"op": "start", "op": "stop"}')
    assert not refused.ok and "'op' appears more than once" in (refused.error or "")
    refused = engine.submit(
        '{"op": "set_params", "params": {"support_pct": 10, "support_pct": 90}}'
    )
    assert not refused.ok and "'support_pct' appears more than once" in (refused.error or "")
    assert engine.tick().run_state == "idle"


def test_the_first_reason_for_a_stop_is_kept() -> None:
    engine, _ = _running_engine(seconds=0.3)
    assert engine.submit({"op": "estop", "reason": "first press"}).ok
    engine.tick()
    assert engine.submit({"op": "estop", "reason": "second press"}).ok
    assert engine.tick().safety.reason == "first press"
    # A trip followed by an e-stop: the drives stay off, and the trip is still named.
    engine = Engine(Myoshirt("testbench", mode="DF"), seed=1)
    engine.submit({"op": "start"})
    engine.run(0.5)
    engine.submit({"op": "set_params", "params": {"tendon_force_limit_n": 10.0}})
    engine.run(0.5)
    assert engine.supervisor.status.state == "tripped"
    events: list[Event] = []
    engine.add_listener(events.append)
    assert engine.submit({"op": "estop", "reason": "pressed"}).ok
    snap = engine.tick()
    assert snap.safety.state == "estop" and snap.actuators["motor"] == 0.0
    assert snap.safety.reason is not None and snap.safety.reason.startswith("pressed; latched")
    assert "tendon force" in snap.safety.reason
    trip = [e for e in events if e.kind == "safety_trip"]
    assert trip and trip[-1].data["category"] == "torque_off"


def test_reset_clears_the_latch_but_never_restarts_motion() -> None:
    engine, _ = _running_engine(seconds=0.3)
    engine.submit({"op": "estop"})
    engine.tick()
    assert engine.submit({"op": "reset", "confirm": True}).ok
    snaps: list[Snapshot] = []
    engine.add_observer(snaps.append)
    engine.run(0.5)
    assert engine.supervisor.status.ok
    assert engine.run_state == "idle"
    assert all(s.actuators["motor"] == 0.0 for s in snaps)
    assert engine.submit({"op": "start"}).ok


def test_a_reset_that_ends_a_tripped_session_reports_it_ended() -> None:
    """A bus client following sessions by their events sees the session end at the reset; a
    reset with confirm false clears nothing."""
    engine, _ = _running_engine(seconds=0.1)
    events: list[Event] = []
    engine.add_listener(events.append)
    engine.submit({"op": "estop"})
    engine.tick()
    refused = engine.submit({"op": "reset", "confirm": False})
    assert not refused.ok and "not confirmed" in (refused.error or "")
    assert engine.submit({"op": "reset", "confirm": True}).ok
    engine.tick()
    kinds = [e.kind for e in events if e.kind != "command_accepted"]
    assert kinds == ["safety_trip", "command_rejected", "safety_reset", "session_stopped"]
    # Pressed while idle, nothing was running: its reset ends no session.
    events.clear()
    engine.submit({"op": "estop"})
    engine.tick()
    engine.submit({"op": "reset"})
    engine.tick()
    assert "session_stopped" not in [e.kind for e in events]


# -- other trips ------------------------------------------------------------------------------------------
def test_tendon_force_limit_trips_and_turns_torque_off() -> None:
    engine = Engine(Myoshirt("testbench", mode="DF"), seed=1)
    engine.submit({"op": "select_exercise", "exercise": {"kind": "ramp"}})
    engine.submit({"op": "start"})
    snaps: list[Snapshot] = []
    engine.add_observer(snaps.append)
    engine.run(0.5)
    # Lowered while running (a limit applies at once, unramped).
    assert engine.submit({"op": "set_params", "params": {"tendon_force_limit_n": 60.0}}).ok
    engine.run(3.5)
    tripped = [i for i, s in enumerate(snaps) if s.safety.state == "tripped"]
    assert tripped, "a 150 N ramp must exceed a 60 N limit"
    first = tripped[0]
    assert "tendon force" in (snaps[first].safety.reason or "")
    assert all(s.actuators["motor"] == 0.0 for s in snaps[first:])
    assert snaps[-1].run_state == "paused"


@pytest.mark.parametrize("variant", ["wearable", "testbench"])
def test_a_start_certain_to_trip_the_tendon_limit_is_refused_with_its_numbers(
    variant: str,
) -> None:
    """A limit below the force the exercise's reference asks for: refused before anything
    moves (it used to be accepted and trip once the arm got there)."""
    engine = Engine(Myoshirt(variant, mode="IF"), seed=1)
    assert engine.submit({"op": "set_params", "params": {"tendon_force_limit_n": 80.0}}).ok
    engine.tick()
    refused = engine.submit({"op": "start"})
    assert not refused.ok
    # The default sine (10..90 deg) at 70 % support asks for 101 N at 69 deg; the testbench
    # ramp for 150 N.
    expected = "101 N the reference asks for at 69 deg" if variant == "wearable" else "150 N"
    assert "tendon force limit (80 N)" in (refused.error or "")
    assert expected in (refused.error or "")
    snap = engine.tick()
    assert snap.run_state == "idle" and snap.actuators["motor"] == 0.0
    if variant == "wearable":
        # Less support asks for less force: 30 % needs about 43 N.
        assert engine.submit({"op": "set_params", "params": {"support_pct": 30.0}}).ok
    else:
        assert engine.submit({"op": "set_params", "params": {"tendon_force_limit_n": 160.0}}).ok
    engine.tick()
    assert engine.submit({"op": "start"}).ok
    assert engine.tick().run_state == "running"


def test_a_mode_change_certain_to_trip_the_tendon_limit_is_refused_too() -> None:
    """Running unpowered the tendon carries nothing, so a 50 N limit is taken; switching to a
    force controller then tripped at once (50.1 N beyond 50 N). The change is refused with the
    numbers Start gives, and the session runs on unpowered."""
    engine = Engine(Myoshirt(mode="unpowered"), seed=1)
    assert engine.submit({"op": "start"}).ok
    engine.run(0.5)
    assert engine.submit({"op": "set_params", "params": {"tendon_force_limit_n": 50.0}}).ok
    engine.run(0.1)
    refused = engine.submit({"op": "set_mode", "mode": "IF"})
    assert refused.error == (
        "mode change refused: the tendon force limit (50 N) is below the 101 N the reference "
        "asks for at 69 deg of elevation; raise the limit or lower the support"
    )
    engine.run(0.5)
    snap = engine.last_snapshot
    assert snap is not None and snap.safety.ok
    assert snap.mode == "unpowered" and snap.run_state == "running"
    assert engine.submit({"op": "pause"}).ok
    engine.tick()
    assert not engine.submit({"op": "set_mode", "mode": "DF"}).ok, "nor into a resume"
    assert engine.submit({"op": "stop"}).ok
    engine.tick()
    assert engine.submit({"op": "set_mode", "mode": "DF"}).ok, "idle, Start checks"


def test_deadline_miss_trips() -> None:
    engine, _ = _running_engine(seconds=0.1)
    snap = engine.tick(late_s=0.05)
    assert snap.safety.state == "tripped"
    assert "late" in (snap.safety.reason or "")
    assert snap.actuators["motor"] == 0.0


def test_a_late_tick_counts_only_while_a_session_runs() -> None:
    # Idle or paused no controller acts on time; a loaded machine must not latch a trip there.
    engine = Engine(Myoshirt(mode="IF"), seed=3)
    assert engine.tick(late_s=0.05).safety.ok
    assert engine.submit({"op": "start"}).ok
    engine.run(0.1)
    assert engine.submit({"op": "pause"}).ok
    assert engine.tick(late_s=0.05).safety.ok
    assert engine.submit({"op": "start"}).ok
    assert engine.tick(late_s=0.05).safety.state == "tripped"


def _spend_cpu(seconds: float) -> None:
    start = time.thread_time()
    while time.thread_time() - start < seconds:
        pass


def test_a_controller_whose_own_computation_outgrows_the_deadline_trips() -> None:
    # A timed tick (the real-time loop's) counts the CPU time of sensing and control: a
    # controller that needs 15 ms of it for one 1 ms tick misses its 10 ms deadline whatever
    # the computer around it does. Untimed ticks (protocols) do not depend on the computer.
    engine, _ = _running_engine(seconds=0.1)
    device = engine.device
    control = device.control

    def slow_control(t_s: float, running: bool) -> ActuatorCommand:
        _spend_cpu(0.015)
        return control(t_s, running)

    device.control = slow_control  # type: ignore[method-assign]
    assert engine.tick().safety.ok
    snap = engine.tick(timed=True)
    assert engine.response_s > 0.015
    assert snap.safety.state == "tripped" and "late" in (snap.safety.reason or "")
    assert snap.actuators["motor"] == 0.0


def test_a_computer_that_makes_the_loop_wait_is_no_deadline_miss() -> None:
    # Waiting is not computing: in simulation the plant waits with the loop. A controller that
    # is descheduled for 0.3 s (sleeping here, as a busy host or another thread holding the
    # interpreter would make it wait) does not trip; the real-time loop reports the time lost.
    engine, _ = _running_engine(seconds=0.1)
    device = engine.device
    control = device.control
    calls = {"n": 0}

    def waiting_control(t_s: float, running: bool) -> ActuatorCommand:
        calls["n"] += 1
        if calls["n"] == 100:
            time.sleep(0.3)
        return control(t_s, running)

    device.control = waiting_control  # type: ignore[method-assign]
    events: list = []
    engine.add_listener(events.append)
    engine.run(duration_s=0.5, realtime=True)
    assert engine.last_snapshot is not None and engine.last_snapshot.safety.ok
    behind = [e for e in events if e.kind == "behind_real_time"]
    assert len(behind) == 1 and behind[0].data["behind_s"] >= 0.2
    assert behind[0].data["real_time_factor"] < 1.0
    assert engine.real_time_factor is None  # only while a real-time loop runs


def test_building_a_new_device_is_not_reported_as_the_loop_falling_behind() -> None:
    """The tick that builds the selected device takes long (0.3 s more here); the new device
    starts at t = 0, so no simulated time was lost, and a client must not read it as the
    computer failing to keep up. The same delay in an ordinary tick is reported (above)."""

    def slow_factory(name: str):
        time.sleep(0.3)
        return make_device(name)

    engine = Engine(make_device("myoshirt"), seed=0, device_factory=slow_factory)
    events: list = []
    engine.add_listener(events.append)
    assert engine.submit({"op": "select_device", "device": "myoshirt"}).ok
    engine.run(duration_s=0.3, realtime=True)
    assert [e.kind for e in events if e.kind in ("device_changed", "behind_real_time")] == [
        "device_changed"
    ]


def test_a_trip_reason_tells_the_reading_from_its_limit() -> None:
    supervisor = SafetySupervisor(("a",), SafetyLimits((10.0,), (1.0,)))
    reading = SafetyReading("elbow flexion", 132.54, 132.5, "deg", category="hold")
    _, status = supervisor.filter(ActuatorCommand((1.0,), ("effort",)), (reading,), 0.0, None)
    assert status.reason == "elbow flexion 132.54 deg beyond limit 132.50 deg"
    supervisor.reset()
    reading = SafetyReading("shoulder extension", -27.61, 27.5, "deg", category="hold")
    _, status = supervisor.filter(ActuatorCommand((1.0,), ("effort",)), (reading,), 0.0, None)
    assert status.reason == "shoulder extension -27.6 deg beyond limit -27.5 deg"


def test_nan_command_trips_before_reaching_the_drive() -> None:
    supervisor = SafetySupervisor(("a",), SafetyLimits((10.0,), (1.0,)))
    out, status = supervisor.filter(ActuatorCommand((math.nan,), ("effort",)), (), 0.0, None)
    assert not out.enabled and out.values == (0.0,)
    assert status.state == "tripped" and "non-finite" in (status.reason or "")


def test_nan_reading_trips() -> None:
    supervisor = SafetySupervisor(("a",), SafetyLimits((10.0,), (1.0,)))
    reading = SafetyReading("force", math.inf, 5.0, "N")
    _, status = supervisor.filter(ActuatorCommand((1.0,), ("effort",)), (reading,), 0.0, None)
    assert status.state == "tripped"


def test_commands_beyond_the_drive_are_clamped_and_reported() -> None:
    supervisor = SafetySupervisor(("a", "b"), SafetyLimits((10.0, 10.0), (1.0, 1.0)))
    out, status = supervisor.filter(
        ActuatorCommand((25.0, -3.0), ("effort", "velocity")), (), 0.0, None
    )
    assert out.values == (10.0, -1.0)
    assert status.ok and status.clamped == ("a", "b")


class _Overdriven(Myoshirt):
    """A Myoshirt whose controller asks a thousand times its drive's limit, unwinding (the tendon
    goes slack, so nothing trips)."""

    def control(self, t_s: float, running: bool) -> ActuatorCommand:
        command = super().control(t_s, running)
        limits = self.limits.effort_limits, self.limits.velocity_limits
        values = tuple(
            -1e3 * (limits[0][i] if kind == "effort" else limits[1][i])
            for i, kind in enumerate(command.kinds)
        )
        return ActuatorCommand(values, command.kinds, command.enabled)


def test_a_clamped_drive_is_an_event_once_a_second_and_in_every_snapshot() -> None:
    engine = Engine(_Overdriven(mode="IF"), seed=3)
    snapshots: list[Snapshot] = []
    events: list = []
    engine.add_observer(snapshots.append)
    engine.add_listener(events.append)
    assert engine.submit({"op": "start"}).ok
    engine.run(2.5)
    names = engine.device.actuator_names
    assert all(s.safety.clamped == names for s in snapshots[1:])
    clamps = [e for e in events if e.kind == "drive_limit"]
    assert [round(e.t_s) for e in clamps] == [0, 1, 2]
    (first,) = clamps[0].data["clamped"]
    assert first["actuator"] == names[0] and first["limit"] > 0.0
    assert engine.supervisor.status.ok, "a clamp is reported, not a trip"


class _PressedMidDecision(SafetySupervisor):
    """A supervisor whose e-stop button is pressed on another thread (the console's or the
    bus's) just after a tick has decided its command, before it reports it."""

    presser: threading.Thread | None = None

    def _clamp(self, command: ActuatorCommand) -> tuple[ActuatorCommand, SafetyStatus]:
        if self.presser is None:
            self.presser = threading.Thread(target=self.estop, args=("pressed",))
            self.presser.start()
            self.presser.join(0.05)  # give the press every chance to land here
        return super()._clamp(command)


@pytest.mark.parametrize("command", [5.0, 25.0], ids=["within", "clamped"])
def test_an_estop_from_another_thread_is_never_half_applied(command: float) -> None:
    """A tick reports the status its command was decided under (never "estop" beside a command
    it did not stop), and the latch is never lost (the clamped path rewrites the status)."""
    supervisor = _PressedMidDecision(("a",), SafetyLimits((10.0,), (1.0,)))
    out, status = supervisor.filter(ActuatorCommand((command,), ("effort",)), (), 0.0, None)
    assert supervisor.presser is not None
    supervisor.presser.join()
    if status.state == "estop":
        assert not out.enabled and out.values == (0.0,)
    else:
        assert status.ok and out.values == (min(command, 10.0),)
    assert supervisor.status.state == "estop"
    out, status = supervisor.filter(ActuatorCommand((command,), ("effort",)), (), 0.0, None)
    assert status.state == "estop" and out.values == (0.0,)


def test_hold_trips_use_the_hold_command() -> None:
    supervisor = SafetySupervisor(("a",), SafetyLimits((10.0,), (1.0,)))
    hold = ActuatorCommand((2.0,), ("effort",))
    reading = SafetyReading("tracking error", 0.3, 0.17, "rad", category="hold")
    out, status = supervisor.filter(ActuatorCommand((5.0,), ("effort",)), (reading,), 0.0, hold)
    assert status.category == "hold" and out == hold
    out, status = supervisor.filter(ActuatorCommand((5.0,), ("effort",)), (), 0.0, hold)
    assert out == hold, "a hold trip stays latched"
    supervisor.estop()
    out, _ = supervisor.filter(ActuatorCommand((5.0,), ("effort",)), (), 0.0, hold)
    assert not out.enabled, "the e-stop overrides a hold"


def test_a_hold_escalates_to_torque_off_when_a_torque_off_limit_is_crossed() -> None:
    supervisor = SafetySupervisor(("a",), SafetyLimits((10.0,), (1.0,)))
    hold = ActuatorCommand((2.0,), ("effort",))
    soft = SafetyReading("soft limit margin", 0.1, 0.05, "rad", category="hold")
    supervisor.filter(ActuatorCommand((5.0,), ("effort",)), (soft,), 0.0, hold)
    switch = SafetyReading("limit switch", 1.0, 0.5, "", category="torque_off")
    out, status = supervisor.filter(ActuatorCommand((5.0,), ("effort",)), (switch,), 0.0, hold)
    assert not out.enabled and status.category == "torque_off"
    assert "soft limit margin" in (status.reason or "") and "limit switch" in (status.reason or "")


@pytest.mark.parametrize("device_name", ["myoshirt", "cable4"])
def test_a_new_session_plays_its_exercise_from_the_beginning(device_name: str) -> None:
    """After Stop, Start began the Myoshirt's sine mid-cycle where the last session stopped; a
    resume after Pause still goes on where it was (the cable exoskeleton's path began again)."""
    engine = Engine(make_device(device_name), seed=0)
    assert engine.submit({"op": "start"}).ok
    engine.run(1.5)
    assert engine.submit({"op": "pause"}).ok
    engine.tick()
    paused_at = engine.device.signals()["exercise_time_s"]
    assert paused_at > 1.0
    assert engine.submit({"op": "start"}).ok  # resume
    resumed = engine.tick().signals["exercise_time_s"]
    assert paused_at <= resumed <= paused_at + 2 * engine.dt_s
    assert engine.submit({"op": "stop"}).ok
    engine.tick()
    assert engine.submit({"op": "start"}).ok  # a new session
    assert engine.tick().signals["exercise_time_s"] <= 2 * engine.dt_s


def test_an_estop_is_latched_and_answered_while_the_engine_checks_another_command() -> None:
    """The e-stop waited for the engine's lock, held while a command is checked (planning a
    path can take long); a stalled check made the sender's e-stop time out."""
    engine = Engine(Myoshirt(mode="IF"), seed=0)
    engine.submit({"op": "start"})
    engine.run(0.2)
    with engine._lock:  # the engine thread in the middle of a long check
        result = engine.submit({"op": "estop", "reason": "while checking"})
        assert result.ok and engine.supervisor.status.state == "estop"
    snap = engine.tick()
    assert snap.safety.reason == "while checking" and snap.actuators["motor"] == 0.0
