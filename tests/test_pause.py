"""Pause holds the patient's arm on every device: nothing falls, and Start goes on from there.

RAUPEX's hold after a pause is tested with its safety layers (tests/test_raupex_device.py);
here the Myoshirt, whose released tendon would drop the arm onto the wearer's muscles, and the
cable exoskeleton, whose released cables would let it fall to hanging.
"""

from __future__ import annotations

import math

import numpy as np

from sim.devices import make_device
from sim.devices.myoshirt import Myoshirt
from sim.engine import Engine, Snapshot


def _run(engine: Engine, seconds: float) -> list[Snapshot]:
    return [engine.tick() for _ in range(round(seconds / engine.dt_s))]


def _myoshirt_paused_mid_movement(mode: str = "IF") -> tuple[Engine, Snapshot]:
    """The wearable Myoshirt 6 s into its sine (arm swinging down through about 54 deg)."""
    engine = Engine(Myoshirt(mode=mode), seed=0)
    assert engine.submit({"op": "start"}).ok
    at_pause = _run(engine, 6.0)[-1]
    assert math.degrees(at_pause.signals["theta_meas_rad"]) > 40.0
    assert engine.submit({"op": "pause"}).ok
    return engine, at_pause


def test_a_paused_myoshirt_keeps_supporting_the_arm_where_it_is() -> None:
    engine, at_pause = _myoshirt_paused_mid_movement()
    paused = _run(engine, 3.0)
    assert all(s.run_state == "paused" and s.safety.ok for s in paused)
    force_at_pause = at_pause.signals["force_meas_n"]
    settled = paused[len(paused) // 2 :]
    # Released, the tendon went slack (0 N) and the arm fell 27 deg onto the wearer's muscles.
    assert min(s.signals["force_meas_n"] for s in settled) > 0.7 * force_at_pause
    angle_at_pause = math.degrees(at_pause.signals["theta_meas_rad"])
    drift = [abs(math.degrees(s.signals["theta_meas_rad"]) - angle_at_pause) for s in paused]
    assert max(drift) < 10.0, "the arm's momentum carries it a little, it does not fall"
    frozen = {s.signals["exercise_time_s"] for s in paused}
    assert len(frozen) == 1, "the exercise stands still"
    assert engine.submit({"op": "start"}).ok
    resumed = _run(engine, 0.3)
    # The force loop never stopped, so a resume does not restart its integrator from zero.
    assert min(s.signals["force_meas_n"] for s in resumed) > 0.7 * force_at_pause
    assert resumed[-1].signals["exercise_time_s"] > frozen.pop()


def test_an_emergency_stop_in_a_pause_cuts_the_support_within_one_tick() -> None:
    engine, _ = _myoshirt_paused_mid_movement()
    _run(engine, 0.5)
    assert engine.last_snapshot is not None and engine.last_snapshot.actuators["motor"] != 0.0
    assert engine.submit({"op": "estop"}).ok
    after = _run(engine, 0.5)
    assert after[0].safety.state == "estop"
    assert all(s.actuators["motor"] == 0.0 for s in after)
    assert engine.submit({"op": "reset", "confirm": True}).ok
    idle = _run(engine, 0.5)
    assert idle[-1].run_state == "idle"
    assert all(s.actuators["motor"] == 0.0 for s in idle), "a reset never re-energises the drive"


def test_stopped_the_myoshirt_releases_the_tendon_and_shows_no_reference() -> None:
    engine, _ = _myoshirt_paused_mid_movement()
    _run(engine, 0.2)
    assert engine.submit({"op": "stop"}).ok
    idle = _run(engine, 0.5)
    assert all(s.actuators["motor"] == 0.0 for s in idle)
    # Idle nothing is asked of the tendon; a reference shown then read as a force not delivered.
    assert all(s.signals["force_ref_n"] == 0.0 for s in idle)


def test_paused_unpowered_the_tendon_stays_unhooked() -> None:
    engine, _ = _myoshirt_paused_mid_movement("unpowered")
    paused = _run(engine, 1.0)
    assert all(s.actuators["motor"] == 0.0 for s in paused)
    assert all(abs(s.signals["force_meas_n"]) < 1.0 for s in paused)


def test_an_exercise_chosen_in_a_pause_starts_from_its_beginning() -> None:
    engine, _ = _myoshirt_paused_mid_movement()
    _run(engine, 0.1)
    exercise = {"kind": "sine", "amplitude_deg": 30.0}
    assert engine.submit({"op": "select_exercise", "exercise": exercise}).ok
    engine.tick()
    assert engine.submit({"op": "start"}).ok
    assert engine.tick().signals["exercise_time_s"] <= 2 * engine.dt_s


def test_a_paused_cable_exoskeleton_holds_the_arm_on_its_path() -> None:
    engine = Engine(make_device("cable4"), seed=0)
    assert engine.submit({"op": "start"}).ok
    at_pause = _run(engine, 2.0)[-1]
    held_q1 = at_pause.signals["q1_ref_rad"]
    assert math.degrees(held_q1) < -10.0, "the arm is raised along the path"
    assert engine.submit({"op": "pause"}).ok
    paused = _run(engine, 2.0)
    assert all(s.safety.ok and s.run_state == "paused" for s in paused)
    # Released, the arm fell back to hanging (q1 from -14 deg to -1 deg).
    assert abs(math.degrees(paused[-1].signals["q1_rad"] - held_q1)) < 2.0
    assert all(s.signals["q1_ref_rad"] == held_q1 for s in paused)
    refused = engine.submit({"op": "select_exercise", "exercise": {"kind": "rest"}})
    assert not refused.ok and "stop first" in (refused.error or "")
    assert engine.submit({"op": "start"}).ok
    resumed = _run(engine, 0.2)
    time_at_pause = at_pause.signals["exercise_time_s"]
    assert resumed[-1].signals["exercise_time_s"] > time_at_pause, "a resume goes on"
    steps = np.diff([s.signals["q1_ref_rad"] for s in resumed])
    assert np.max(np.abs(steps)) < math.radians(0.5), "along the path, without a jump"


def test_a_controller_chosen_in_a_pause_takes_the_support_over() -> None:
    engine, _ = _myoshirt_paused_mid_movement()
    held = _run(engine, 1.0)[-1].signals["force_meas_n"]
    assert engine.submit({"op": "set_mode", "mode": "DF"}).ok
    after = _run(engine, 1.0)
    forces = [s.signals["force_meas_n"] for s in after]
    assert all(s.safety.ok and s.controller == "DF" for s in after)
    assert min(forces) > 0.8 * held and max(forces) < 1.2 * held


def test_an_exercise_that_plays_to_its_end_says_so_once() -> None:
    """Bus clients learn the end from an event, as the console's notice does."""
    engine = Engine(make_device("cable4"), seed=0)
    events: list = []
    engine.add_listener(events.append)
    exercise = {"kind": "cubic", "segment": "q1", "repetitions": 1, "stroke_s": 1.0}
    assert engine.submit({"op": "select_exercise", "exercise": exercise}).ok
    assert engine.submit({"op": "start"}).ok
    snapshot = engine.tick()
    while not snapshot.signals["exercise_finished"]:
        snapshot = engine.tick()
    _run(engine, 1.0)
    ends = [e for e in events if e.kind == "exercise_finished"]
    assert len(ends) == 1 and ends[0].data["exercise_time_s"] > 1.0
    assert snapshot.run_state == "running", "the device holds its last posture until Stop"
    # The Myoshirt's sweep ends too; its endless default sine never does.
    engine = Engine(Myoshirt(mode="IF"), seed=0)
    engine.add_listener(events.append)
    sweep = {"kind": "sweep", "frequencies_hz": [2.0], "periods": 2}
    assert engine.submit({"op": "select_exercise", "exercise": sweep}).ok
    assert engine.submit({"op": "start"}).ok
    _run(engine, 4.5)  # a 3 s lead-in, then two periods at 2 Hz
    assert len([e for e in events if e.kind == "exercise_finished"]) == 2
