"""RAUPEX on the engine: sensors, wearer, exercises, modes, parameters and every safety trip."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from sim.devices import make_device
from sim.devices import raupex_model as rm
from sim.devices.base import DeviceError
from sim.devices.raupex import ENCODER_PULSES_PER_REV, ENCODER_QUADRATURE, Raupex
from sim.devices.raupex_exercise import RandomIntention
from sim.engine import Engine, Event, Snapshot
from sim.patient import PatientProfile

RELAXED = PatientProfile(
    "relaxed", "male", 1.70, 72.0, impairment=1.0, upper_arm_m=0.292, forearm_m=0.240
)
INCOMPLETE = PatientProfile(
    "incomplete", "female", 1.61, 62.0, impairment=0.5, upper_arm_m=0.272, forearm_m=0.220
)


def _engine(
    patient: PatientProfile = RELAXED,
    mode: str = "active",
    exercise: dict | None = None,
    seed: int = 4,
) -> tuple[Engine, Raupex, list[Snapshot], list[Event]]:
    device = Raupex(patient, mode=mode)
    engine = Engine(device, seed=seed)
    snaps: list[Snapshot] = []
    events: list[Event] = []
    engine.add_observer(snaps.append)
    engine.add_listener(events.append)
    if exercise is not None:
        assert engine.submit({"op": "select_exercise", "exercise": exercise}).ok
        engine.tick()  # commands apply at the start of a tick
        snaps.clear()
    return engine, device, snaps, events


def _dof(device: Raupex, joint: str) -> int:
    return int(
        device.model.jnt_dofadr[mujoco.mj_name2id(device.model, mujoco.mjtObj.mjOBJ_JOINT, joint)]
    )


def _trip(events: list[Event]) -> Event:
    trips = [e for e in events if e.kind == "safety_trip"]
    assert trips, "a safety_trip event is emitted"
    return trips[0]


def _first_tripped(snaps: list[Snapshot]) -> int:
    return next(i for i, s in enumerate(snaps) if not s.safety.ok)


# -- loading, sensors ---------------------------------------------------------------------------
def test_default_device_loads_and_runs_with_its_signals() -> None:
    device = make_device("raupex")
    assert device.name == "raupex" and device.modes == ("automatic", "active", "passive")
    engine = Engine(device, seed=1)
    assert engine.submit({"op": "start"}).ok
    engine.run(0.5)
    snap = engine.last_snapshot
    assert snap is not None and snap.safety.ok and snap.run_state == "running"
    assert snap.controller in ("fsm", "impedance")
    for name in (
        "theta_robot_shoulder_rad",
        "theta_wearer_elbow_rad",
        "setpoint_shoulder_rad",
        "interaction_upper_n",
        "interaction_lower_n",
        "fsm_state",
        "repetition",
        "mode_active",
        "mean_interaction_force_n",
        "k_shoulder_nm_rad",
        "tau_cmd_elbow_nm",
    ):
        assert math.isfinite(snap.signals[name]), name
    assert set(snap.actuators) == {"shoulder_motor", "elbow_motor"}
    assert snap.params["k_shoulder_nm_rad"] == 30.0
    assert not any(int(w.number) for w in device.data.warning)


def test_encoders_are_quantised_and_inclinometers_filtered() -> None:
    engine, _, snaps, _ = _engine(exercise={"name": "Ex_12"})
    engine.submit({"op": "start"})
    engine.run(1.5)
    counts_per_rad = ENCODER_PULSES_PER_REV * ENCODER_QUADRATURE * 70.0 / (2 * math.pi)
    theta = np.array([s.signals["theta_robot_shoulder_rad"] for s in snaps])
    counts = theta * counts_per_rad
    assert np.allclose(counts, np.round(counts), atol=1e-6)
    true = np.array([s.signals["theta_robot_shoulder_true_rad"] for s in snaps])
    assert np.all(true - theta >= -1e-12) and np.all(true - theta < 1.0 / counts_per_rad + 1e-12)
    # Inclinometer + Kalman: noisy but within a degree of the wearer's true angle.
    meas = np.array([s.signals["theta_wearer_shoulder_rad"] for s in snaps])
    body = np.array([s.signals["theta_wearer_shoulder_true_rad"] for s in snaps])
    err = np.degrees(meas - body)
    assert np.abs(err).max() < 1.5 and 0.02 < np.std(err[200:]) < 0.5
    # Held between samples: the inclinometer reports at 200 Hz into the 1 kHz loop.
    steps = np.count_nonzero(np.diff(meas) != 0.0)
    assert 250 <= steps <= 310


def test_random_intention_is_seeded_and_stays_in_range() -> None:
    a = RandomIntention.draw(np.random.default_rng(3), 6)
    b = RandomIntention.draw(np.random.default_rng(3), 6)
    assert a == b and a != RandomIntention.draw(np.random.default_rng(4), 6)
    t = np.arange(0.0, a.duration_s, 0.01)
    angles = np.array([a.kinematics(x)[0] for x in t])
    assert np.degrees(angles[:, 0]).max() <= 110.0 + 1e-9 and angles.min() >= 0.0
    assert np.degrees(angles[:, 1]).max() <= 100.0 + 1e-9
    rates = np.array([a.kinematics(x)[1] for x in t])
    assert np.abs(rates).max() <= 2.0 + 1e-9  # peak speed within 1.2..2.0 rad/s


# -- exercises ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("exercise", "field"),
    [
        ({"name": "Ex_99"}, "exercise.name"),
        ({"complexity": 6, "speed": 1}, "exercise.complexity"),
        ({"complexity": 2, "speed": 0}, "exercise.speed"),
        ({"sequence": []}, "exercise.sequence"),
        ({"sequence": ["Ex_11", "Ex_70"]}, "exercise.sequence"),
        ({"name": "Ex_11", "repetitions": 0}, "exercise.repetitions"),
        ({"name": "Ex_11", "relaxed": "yes"}, "exercise.relaxed"),
        ({"name": "Ex_11", "frequency_hz": 1.0}, "exercise.frequency_hz"),
        ({"kind": "random", "speed_min_rad_s": 9.0}, "exercise.speed_min_rad_s"),
        ({"kind": "random", "seed": -1}, "exercise.seed"),
        ({"kind": "sine"}, "exercise.kind"),
        ({}, "exercise.name"),
    ],
)
def test_bad_exercise_selection_names_the_field(exercise: dict, field: str) -> None:
    device = Raupex(RELAXED)
    with pytest.raises(DeviceError, match=field.replace(".", r"\.")):
        device.validate_exercise(exercise)
    result = Engine(device).submit({"op": "select_exercise", "exercise": exercise})
    assert not result.ok and field in (result.error or "")


def test_exercise_forms_select_the_same_state_machine() -> None:
    device = Raupex(RELAXED)
    for form in (
        {"name": "Ex_13"},
        {"complexity": 1, "speed": 3},
        {"kind": "Ex", "complexity": 1, "speed": 3},
    ):
        device.select_exercise(form)
        assert [e.name for e in device.exercise_plan.sequence or ()] == ["Ex_13"]
    assert device.status_extra()["exercise"]["complexity"] == 1
    device.select_exercise({"sequence": ["Ex_32", "Ex_22"], "repetitions": 2})
    assert [(e.name, e.repetitions) for e in device.exercise_plan.sequence or ()] == [
        ("Ex_32", 2),
        ("Ex_22", 2),
    ]


def test_every_complexity_stays_within_the_ranges_of_motion() -> None:
    # The top speed gives the largest overshoot; each complexity's targets are the same at the
    # three speeds, and Ex_5j spans the full range.
    names = ["Ex_13", "Ex_23", "Ex_33", "Ex_43", "Ex_53"]
    engine, device, snaps, events = _engine(exercise={"sequence": names, "repetitions": 1})
    engine.submit({"op": "start"})
    for _ in range(round(device.planned_duration_s() * 1.2) + 1):
        engine.run(1.0)
        if snaps[-1].signals["exercise_finished"] == 1.0:
            break
    assert not [e for e in events if e.kind == "safety_trip"]
    assert snaps[-1].signals["exercise_finished"] == 1.0
    index = np.array([s.signals["exercise_index"] for s in snaps])
    assert set(index.tolist()) == set(range(len(names)))
    shoulder = np.degrees([s.signals["theta_robot_shoulder_true_rad"] for s in snaps])
    elbow = np.degrees([s.signals["theta_robot_elbow_true_rad"] for s in snaps])
    margin = 2.0  # the soft limits' 2.5 deg stay untouched
    for k, name in enumerate(names):
        part = index == k
        assert -30.0 + margin < shoulder[part].min() and shoulder[part].max() < 135.0 - margin, name
        assert elbow[part].min() > -0.5 and elbow[part].max() < 135.0 - margin, name


# -- modes ----------------------------------------------------------------------------------------
def test_automatic_mode_keeps_a_relaxed_arm_active_and_follows_effort_into_passive() -> None:
    engine, _, snaps, _ = _engine(mode="automatic", exercise={"name": "Ex_11"})
    engine.submit({"op": "start"})
    engine.run(3.0)
    assert all(s.signals["mode_active"] == 1.0 for s in snaps)
    assert snaps[-1].controller == "fsm"
    engine, _, snaps, events = _engine(INCOMPLETE, mode="automatic", exercise={"kind": "random"})
    engine.submit({"op": "start"})
    engine.run(5.0)
    assert snaps[-1].signals["mode_active"] == 0.0 and snaps[-1].controller == "impedance"
    switched = next(i for i, s in enumerate(snaps) if s.signals["mode_active"] == 0.0)
    assert snaps[switched].signals["mean_interaction_force_n"] > 3.0
    assert not [e for e in events if e.kind == "safety_trip"]


def test_mode_switch_while_running_is_bumpless() -> None:
    engine, _, snaps, _ = _engine(mode="active", exercise={"name": "Ex_11"})
    engine.submit({"op": "start"})
    engine.run(1.5)
    before = np.array([list(s.actuators.values()) for s in snaps[-300:]])
    assert engine.submit({"op": "set_mode", "mode": "passive"}).ok
    engine.run(1.0)
    after = snaps[-1000:]
    torque = np.array([list(s.actuators.values()) for s in after])
    weights = [s.signals["passive_weight"] for s in after]
    # The blend takes 0.5 s; the torque changes no faster than while tracking before it.
    assert weights[0] < 0.01 and 0.2 < weights[250] < 0.8 and weights[-1] == 1.0
    step = np.abs(np.diff(np.vstack([before[-1:], torque]), axis=0)).max()
    assert step < max(0.5, 2.0 * np.abs(np.diff(before, axis=0)).max())
    assert after[-1].controller == "impedance" and after[-1].safety.ok


def _impedance_run(change: str | None) -> tuple[np.ndarray, list[Snapshot]]:
    """Shoulder torque of a seeded passive run; K and D of the shoulder change at 1 s."""
    engine, device, snaps, _ = _engine(INCOMPLETE, mode="passive", exercise={"kind": "random"})
    engine.submit({"op": "start"})
    engine.run(1.0)
    values = {"k_shoulder_nm_rad": 40.0, "d_shoulder_nm_s_rad": 12.0}
    if change == "ramped":
        assert engine.submit({"op": "set_params", "params": values}).ok
    elif change == "at_once":
        device.params.request(values, immediately=True)  # what the ramp prevents
    engine.run(2.5)
    return np.array([s.actuators["shoulder_motor"] for s in snaps]), snaps


def test_impedance_change_while_running_is_ramped_without_a_torque_jump() -> None:
    reference, _ = _impedance_run(None)
    ramped, snaps = _impedance_run("ramped")
    at_once, _ = _impedance_run("at_once")
    k = np.array([s.params["k_shoulder_nm_rad"] for s in snaps])
    change = int(np.argmax(k > 30.0))
    # 20 N m/rad across the 20 N m/rad range in 2 s: 0.01 N m/rad per tick, shown in force.
    assert np.allclose(np.diff(k[change - 1 : change + 1000]), 0.01, atol=1e-9)
    assert k[-1] == 40.0 and snaps[-1].signals["k_shoulder_nm_rad"] == 40.0
    # Same seed, same run until the change: the change's own effect is the difference, over
    # the first 20 ticks (later the runs' states drift apart and the difference is theirs).
    assert np.array_equal(ramped[: change - 1], reference[: change - 1])
    window = slice(change - 2, change + 20)
    ramped_step = np.abs(np.diff(ramped - reference)[window]).max()
    jump = np.abs(np.diff(at_once - reference)[window]).max()
    assert ramped_step < 0.01, f"ramped change moved the torque {ramped_step:.4f} N m in one tick"
    assert jump > 10.0 * ramped_step, "without the ramp the same change steps the torque"


# -- safety ---------------------------------------------------------------------------------------
def _running(
    patient: PatientProfile = RELAXED,
    mode: str = "active",
    exercise: dict | None = None,
    seconds: float = 1.0,
):
    engine, device, snaps, events = _engine(patient, mode, exercise or {"name": "Ex_21"})
    engine.submit({"op": "start"})
    engine.run(seconds)
    return engine, device, snaps, events


def test_setpoint_rate_reads_zero_while_paused() -> None:
    engine, _, snaps, _ = _running(exercise={"name": "Ex_23"}, seconds=0.6)
    assert (
        max(abs(snaps[-1].signals[f"setpoint_rate_{j}_rad_s"]) for j in ("shoulder", "elbow")) > 0.1
    )
    assert engine.submit({"op": "pause"}).ok
    engine.run(0.2)
    for joint in ("shoulder", "elbow"):
        assert snaps[-1].signals[f"setpoint_rate_{joint}_rad_s"] == 0.0


def test_estop_turns_torque_off_at_the_next_tick() -> None:
    engine, _, snaps, events = _running()
    assert max(abs(v) for v in snaps[-1].actuators.values()) > 1.0
    assert engine.submit({"op": "estop", "reason": "test stop"}).ok
    snap = engine.tick()
    assert snap.actuators == {"shoulder_motor": 0.0, "elbow_motor": 0.0}
    assert snap.safety.state == "estop" and snap.safety.reason == "test stop"
    assert _trip(events).data["reason"] == "test stop"
    engine.run(0.3)
    assert all(v == 0.0 for s in snaps[-300:] for v in s.actuators.values())


def _assert_hold(device: Raupex, snaps: list[Snapshot], first: int) -> None:
    """From the trip's own tick the drives hold the posture (gravity-compensated PD)."""
    trip = snaps[first]
    assert trip.safety.category == "hold" and trip.run_state == "paused"
    assert any(abs(v) > 0.5 for v in trip.actuators.values())
    # Within the trip's own tick the hold replaced the controller's command ...
    assert trip.actuators["shoulder_motor"] != trip.signals["tau_cmd_shoulder_nm"]
    # ... and is what the drives get from then on.
    shoulder = np.degrees([s.signals["theta_robot_shoulder_true_rad"] for s in snaps[first:]])
    assert np.ptp(shoulder) < 2.0
    assert all(
        s.signals["tau_cmd_shoulder_nm"] == s.actuators["shoulder_motor"]
        for s in snaps[first + 1 :]
    )


def test_robot_wearer_error_trips_to_a_posture_hold() -> None:
    engine, device, snaps, events = _running(seconds=1.5)
    # A spasm: 12 N m of elbow flexion by the wearer's own muscles.
    device.data.qfrc_applied[_dof(device, rm.WEARER_ELBOW_JOINT)] = 12.0
    for _ in range(1000):
        if not engine.tick().safety.ok:
            break
    # The spasm passes; a spasm that went on would push the cuff past its force limit and
    # escalate the hold to torque off (tested in test_engine_safety).
    device.data.qfrc_applied[_dof(device, rm.WEARER_ELBOW_JOINT)] = 0.0
    engine.run(0.5)
    first = _first_tripped(snaps)
    assert "elbow robot-wearer error" in (snaps[first].safety.reason or "")
    assert _trip(events).data["category"] == "hold"
    held = device.hold_command()
    assert held is not None and snaps[-1].actuators["elbow_motor"] == pytest.approx(held.values[1])
    _assert_hold(device, snaps, first)


def test_set_point_error_trips_to_a_posture_hold() -> None:
    engine, device, snaps, events = _running(seconds=1.0)
    # An obstacle blocking the robot's elbow: the set point runs away from it.
    device.data.qfrc_applied[_dof(device, rm.ELBOW_JOINT)] = -30.0
    engine.run(2.0)
    first = _first_tripped(snaps)
    assert "set-point error" in (snaps[first].safety.reason or "")
    assert "set-point error" in _trip(events).data["reason"]
    _assert_hold(device, snaps, first)


def test_deadline_miss_trips_to_a_posture_hold() -> None:
    engine, device, snaps, events = _running(seconds=2.0)
    snap = engine.tick(late_s=0.02)
    assert snap.safety.state == "tripped" and "late" in (snap.safety.reason or "")
    assert _trip(events).data["category"] == "hold"
    engine.run(0.5)
    _assert_hold(device, snaps, len(snaps) - 501)


def test_soft_joint_limit_trips_before_the_end_stop() -> None:
    engine, device, snaps, events = _running(
        INCOMPLETE, "passive", {"kind": "random", "repetitions": 1}, 0.2
    )
    # The wearer pushes 10 N m beyond their plan; the passive mode follows them upwards.
    device.data.qfrc_applied[_dof(device, rm.WEARER_SHOULDER_JOINT)] = 10.0
    engine.run(3.0)
    first = _first_tripped(snaps)
    assert snaps[first].safety.reason.startswith("shoulder flexion")
    assert "beyond limit 132.5 deg" in _trip(events).data["reason"]
    assert snaps[first].safety.category == "hold"
    shoulder = np.degrees([s.signals["theta_robot_shoulder_true_rad"] for s in snaps])
    assert shoulder[first] < 133.5
    # Arriving at about 4 rad/s no drive stops robot and arm within 2.5 deg: the mechanical
    # stop at 135 deg (the first safety layer) ends the excursion, the hold keeps it there.
    assert shoulder.max() < 136.5 and shoulder[-1] < 135.0


def test_limit_switch_turns_torque_off() -> None:
    engine, device, _, events = _running(seconds=0.2)
    # Place robot and wearer at 134.5 deg shoulder flexion (inside the switch's last degree).
    for joint in (rm.SHOULDER_JOINT, rm.WEARER_SHOULDER_JOINT):
        jid = mujoco.mj_name2id(device.model, mujoco.mjtObj.mjOBJ_JOINT, joint)
        device.data.qpos[device.model.jnt_qposadr[jid]] = math.radians(134.5)
    mujoco.mj_forward(device.model, device.data)
    snap = engine.tick()
    assert snap.safety.reason == "shoulder flexion limit switch 1.0  beyond limit 0.5 "
    assert snap.safety.category == "torque_off"
    assert snap.actuators == {"shoulder_motor": 0.0, "elbow_motor": 0.0}
    assert _trip(events).data["category"] == "torque_off"


def test_interaction_force_limit_turns_torque_off() -> None:
    engine, _, snaps, events = _running(seconds=1.5)
    peak = max(s.signals["cuff_force_lower_n"] for s in snaps)
    assert 5.0 < peak < 80.0
    assert engine.submit({"op": "set_params", "params": {"interaction_force_limit_n": 10.0}}).ok
    engine.run(3.0)
    first = _first_tripped(snaps)
    assert "cuff force" in (snaps[first].safety.reason or "")
    assert snaps[first].safety.category == "torque_off"
    assert all(v == 0.0 for s in snaps[first:] for v in s.actuators.values())
    assert "cuff force" in _trip(events).data["reason"]


def test_joint_speed_limit_trips_to_a_posture_hold() -> None:
    """Faster than the therapist's speed limit: the robot stops and holds where it is."""
    engine, device, snaps, events = _engine(exercise={"complexity": 2, "speed": 2})
    assert engine.submit({"op": "set_params", "params": {"joint_speed_limit_deg_s": 90.0}}).ok
    engine.submit({"op": "start"})
    engine.run(4.0)  # Ex_22 moves at 5 pi / 8 rad/s = 112.5 deg/s
    first = _first_tripped(snaps)
    trip = snaps[first]
    assert "speed" in (trip.safety.reason or "") and "beyond limit 90.0 deg/s" in trip.safety.reason
    assert trip.safety.category == "hold" and _trip(events).data["category"] == "hold"
    held = device.hold_command()
    assert held is not None
    assert snaps[-1].actuators["shoulder_motor"] == pytest.approx(held.values[0])
    # Braked from full speed, the robot comes to rest within a few degrees of the trip.
    tail = snaps[-200:]
    for joint in ("shoulder", "elbow"):
        speeds = [abs(s.signals[f"dtheta_robot_{joint}_rad_s"]) for s in tail]
        assert max(speeds) < math.radians(2.0), joint
        drift = abs(
            tail[-1].signals[f"theta_robot_{joint}_true_rad"]
            - trip.signals[f"theta_robot_{joint}_true_rad"]
        )
        assert math.degrees(drift) < 8.0, joint


def test_default_speed_limit_lets_the_fastest_exercise_run() -> None:
    engine, _, snaps, _ = _engine(exercise={"complexity": 5, "speed": 3})
    engine.submit({"op": "start"})
    engine.run(8.0)
    peak = max(abs(s.signals["dtheta_robot_shoulder_rad_s"]) for s in snaps)
    assert peak > math.radians(200.0)  # it did move fast ...
    assert all(s.safety.ok for s in snaps)  # ... and nothing tripped


def test_drive_limits_are_clamped_and_reported() -> None:
    engine, device, snaps, _ = _running(seconds=1.0)
    # A load the shoulder cannot hold: the PD asks for more than 44.8 N m.
    device.data.qfrc_applied[_dof(device, rm.SHOULDER_JOINT)] = -80.0
    engine.run(0.3)
    clamped = [s for s in snaps if s.safety.clamped]
    assert clamped, "the command beyond the drive was clamped"
    snap = clamped[0]
    assert snap.safety.ok and "shoulder_motor" in snap.safety.clamped
    assert snap.actuators["shoulder_motor"] == pytest.approx(44.8)
    assert snap.signals["tau_cmd_shoulder_nm"] > 44.8
