"""RAUPEX on the engine: sensors, wearer, exercises, modes, parameters and every safety trip."""

from __future__ import annotations

import math
import re
from typing import Any

import mujoco
import numpy as np
import pytest

from sim.control.raupex_dynamics import (
    JOINT_TORQUE_LIMIT_NM,
    cuff_joint_stiffness,
    gravity_torque_pair,
    static_cuff_deviation,
)
from sim.control.raupex_mode import TrackingGains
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
    **options: object,
) -> tuple[Engine, Raupex, list[Snapshot], list[Event]]:
    device = Raupex(patient, mode=mode, **options)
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
    assert isinstance(device, Raupex)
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


def test_status_names_the_segments_the_links_cannot_match() -> None:
    # Operator D's upper arm (308 mm, Table 4) is beyond the 250-290 mm slider (Table 2): the
    # therapist must learn that before his flexed exercises trip the robot-wearer interrupt.
    operator_d = PatientProfile("D", "male", 1.72, 74.0, upper_arm_m=0.308, forearm_m=0.255)
    misfit = Raupex(operator_d).status_extra()["link_misfit"]
    assert [m["segment"] for m in misfit] == ["upper arm"]
    assert misfit[0]["length_m"] == pytest.approx(0.308)
    assert misfit[0]["link_m"] == pytest.approx(0.290)
    assert misfit[0]["range_m"] == [0.250, 0.290]
    # Within the sliders the links are set to the segments; with the links left at their
    # defaults, a segment far from them is named.
    assert Raupex(INCOMPLETE).status_extra()["link_misfit"] == []
    short = PatientProfile("short", "female", 1.50, 50.0, upper_arm_m=0.250, forearm_m=0.220)
    unfitted = Raupex(short, fit_links=False).status_extra()["link_misfit"]
    assert [m["segment"] for m in unfitted] == ["upper arm", "forearm"]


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
        ({"complexity": 2.0, "speed": 1}, "exercise.complexity"),  # equal to 2, names no Ex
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


def test_a_raised_mode_threshold_returns_automatic_selection_to_active() -> None:
    # The incomplete wearer's effort holds passive mode at the default 3 N (exit below 1 N). At
    # 30 N the exit level is a third of it, 10 N, above the wearer's windowed mean force: the
    # selection returns to active. Same seed, same run, with and without the change.
    def after_change(threshold_n: float | None) -> list[Snapshot]:
        engine, _, snaps, _ = _engine(INCOMPLETE, mode="automatic", exercise={"kind": "random"})
        engine.submit({"op": "start"})
        engine.run(5.0)
        assert snaps[-1].signals["mode_active"] == 0.0
        n = len(snaps)
        if threshold_n is not None:
            params = {"mode_threshold_n": threshold_n}
            assert engine.submit({"op": "set_params", "params": params}).ok
        engine.run(3.0)
        return snaps[n:]

    unchanged = after_change(None)
    assert all(s.signals["mode_active"] == 0.0 for s in unchanged)
    raised = after_change(30.0)
    assert raised[-1].params["mode_threshold_n"] == 30.0
    assert raised[-1].signals["mode_active"] == 1.0 and raised[-1].controller == "fsm"
    assert max(s.signals["mean_interaction_force_n"] for s in raised) < 10.0


def test_in_passive_mode_the_exercise_goes_on_at_the_rate_it_shows() -> None:
    # A healthy wearer following Ex_33 on the display pushes the automatic selection into
    # passive mode. The exercise goes on there, led by the wearer (the robot follows them), and
    # the set-point rate shown (which the wearer reads as the plan's) is the set point's own:
    # a stale ramp rate beside a waiting set point kept this wearer 25 deg short of it for good.
    engine, _, snaps, _ = _engine(PatientProfile(), mode="automatic", exercise={"name": "Ex_33"})
    engine.submit({"op": "start"})
    engine.run(8.0)
    passive = [i for i, s in enumerate(snaps) if s.signals["passive_weight"] == 1.0]
    assert len(passive) > 2000, "the wearer's effort selects passive mode"

    def progress(s: Snapshot) -> tuple[float, float]:
        return s.signals["repetition"], s.signals["fsm_state"]

    assert progress(snaps[passive[-1]]) > progress(snaps[passive[0]]), "the exercise went on"
    dt = engine.dt_s
    for joint in ("shoulder", "elbow"):
        angle = np.array([snaps[i].signals[f"setpoint_{joint}_rad"] for i in passive])
        rate = np.array([snaps[i].signals[f"setpoint_rate_{joint}_rad_s"] for i in passive])
        moved = np.diff(angle) / dt
        assert np.abs(moved - rate[1:]).max() < 0.05, joint


@pytest.mark.parametrize("goal_deg", [(70.0, 40.0), (100.0, 80.0), (45.0, 90.0)])
def test_in_passive_mode_the_held_arm_keeps_the_deviation_the_statics_predict(
    goal_deg: tuple[float, float],
) -> None:
    # raupex_impedance.py's statics: holding still, the impedance law and the cuffs fix
    # Delta theta = -(r K + K_c)^-1 G_O, r = k_p / (1 - k_p), whatever holds the arm up (the
    # protocols' AE split and the wearer's weight share rest on it). A relaxed arm is lifted to
    # a posture and held there by an outside spring, as a therapist's hand would.
    engine, device, snaps, events = _engine(
        RELAXED, "passive", {"kind": "random", "repetitions": 6}
    )
    dofs = [_dof(device, rm.WEARER_SHOULDER_JOINT), _dof(device, rm.WEARER_ELBOW_JOINT)]
    qpos = [int(device.model.jnt_qposadr[device.model.dof_jntid[i]]) for i in dofs]
    goal = np.radians(goal_deg)

    def hand(snapshot: Snapshot) -> None:  # 80 N m/rad, lifted over 2 s, then held
        x = min(1.0, snapshot.t_s / 2.0)
        target = goal * 0.5 * (1.0 - math.cos(math.pi * x))
        d = device.data
        d.qfrc_applied[dofs] = 80.0 * (target - d.qpos[qpos]) - 8.0 * d.qvel[dofs]

    engine.add_observer(hand)
    assert engine.submit({"op": "start"}).ok
    engine.run(6.0)
    assert not [e for e in events if e.kind == "safety_trip"]
    s = snaps[-1].signals
    arm = np.array([s["theta_wearer_shoulder_true_rad"], s["theta_wearer_elbow_true_rad"]])
    robot = np.array([s["theta_robot_shoulder_true_rad"], s["theta_robot_elbow_true_rad"]])
    assert np.abs(device.data.qvel[dofs]).max() < 0.01  # at rest
    p = device.params
    kp = p["force_kp"]
    stiffness = np.array([p["k_shoulder_nm_rad"], p["k_elbow_nm_rad"]])
    k11, k12, k22 = cuff_joint_stiffness(arm[1], device.cuff, device.spec.cuff_stiffness_n_m)
    gravity = device.wearer_model.gravity(*arm)
    holding = kp / (1.0 - kp) * stiffness
    predicted = np.array(static_cuff_deviation(gravity, (k11, k12, k22), tuple(holding)))
    held_by_cuffs_alone = np.array(static_cuff_deviation(gravity, (k11, k12, k22)))
    deviation = arm - robot
    # The robot's Coulomb friction C_R stops its creep towards the equilibrium early, by up to
    # |P^-1| C_R with P = k_p K + (1 - k_p) K_c the stiffness that pulls it (here 0.5-0.8 deg
    # at the shoulder, 1.4-2.2 deg at the elbow).
    coulomb = np.array([rm.COULOMB_FRACTION * t for t in JOINT_TORQUE_LIMIT_NM])
    pull = kp * np.diag(stiffness) + (1.0 - kp) * np.array([[k11, k12], [k12, k22]])
    band = np.abs(np.linalg.inv(pull)) @ coulomb
    assert np.all(np.abs(deviation - predicted) < band), np.degrees(deviation - predicted)
    # That band is as wide as the law's own share, so the law is seen by where the arm sits:
    # nearer its statics than the deviation the cuffs alone would leave (0.4-1.5 deg apart).
    assert np.linalg.norm(deviation - predicted) < np.linalg.norm(deviation - held_by_cuffs_alone)


def test_a_healthy_wearer_in_passive_mode_reaches_the_limit_points_and_finishes() -> None:
    # A healthy wearer following Ex_53 (the most complex exercise at the top speed, limit
    # points 5 deg inside the stops) pushes the automatic selection into passive mode, where
    # they lead. They finish it, without a trip, because they drive the inertia they feel
    # through the impedance law (with the stiff-cuff approximation the elbow overshot into the
    # robot-wearer interrupt), push on when held short of a limit point (otherwise the robot's
    # static friction and the weight they do not carry hold them short for good), and the
    # range walls brake them at the exercises' edge (without: overshoot into a soft limit).
    engine, _, snaps, events = _engine(
        PatientProfile(), mode="automatic", exercise={"name": "Ex_53"}
    )
    engine.submit({"op": "start"})
    engine.run(60.0)  # it takes 48-49 s (seeds 1, 4, 7)
    passive = sum(s.signals["passive_weight"] == 1.0 for s in snaps) * engine.dt_s
    assert passive > 30.0, "the wearer's effort selects passive mode"
    assert not [e for e in events if e.kind == "safety_trip"]
    assert snaps[-1].signals["exercise_finished"] == 1.0
    assert snaps[-1].signals["repetitions"] == 3.0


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
    # the first 10 ticks (later the runs' states drift apart and the difference is theirs: an
    # encoder count one run crosses and the other not yet steps the rate, seen 19 ticks in).
    # The first tick that shows the new value in force is the first whose torque it changed.
    assert np.array_equal(ramped[:change], reference[:change])
    assert ramped[change] != reference[change]
    window = slice(change - 2, change + 10)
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
    **options: Any,
):
    engine, device, snaps, events = _engine(patient, mode, exercise or {"name": "Ex_21"}, **options)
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


def _assert_holds_present_posture(device: Raupex, trip: Snapshot) -> None:
    """On the tick a hold trip is reported, the drives get the documented hold of the posture
    they are at (docs/safety.md): the tracking D gain on the encoder rate plus the gravity
    compensation of robot and arm, no position step; clamped to the drives like any command.
    A device whose hold were missing (torque off) or stepped would fail here."""
    assert trip.safety.state == "tripped" and trip.safety.category == "hold"
    assert trip.run_state == "paused"
    theta = (trip.signals["theta_robot_shoulder_rad"], trip.signals["theta_robot_elbow_rad"])
    rate = (trip.signals["dtheta_robot_shoulder_rad_s"], trip.signals["dtheta_robot_elbow_rad_s"])
    gravity = gravity_torque_pair(theta[0], theta[1], device.chain)
    kd = TrackingGains().kd_nms_rad
    for i, name in enumerate(device.actuator_names):
        limit = JOINT_TORQUE_LIMIT_NM[i]
        expected = min(limit, max(-limit, gravity[i] - kd[i] * rate[i]))
        assert trip.actuators[name] == pytest.approx(expected, abs=1e-9), name
    assert any(abs(v) > 0.5 for v in trip.actuators.values()), "the drives are on, holding"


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


@pytest.mark.parametrize("seed", [4, 7, 8])
def test_a_wearer_leaving_the_set_point_as_the_mode_blends_into_passive_is_not_stopped(
    seed: int,
) -> None:
    # A healthy wearer moving on their own in automatic mode: once the selection's 1 s window
    # holds their effort it blends into passive, the robot follows them and leaves the state
    # machine's set point behind. The set point no longer drives the robot, so leaving it is
    # no stall (these seeds tripped the set-point error 0.5 s into the blend when it was
    # read unweighted).
    engine, _, snaps, events = _engine(
        PatientProfile(), mode="automatic", exercise={"kind": "random"}, seed=seed
    )
    engine.submit({"op": "start"})
    engine.run(5.0)
    assert not [e.data["reason"] for e in events if e.kind == "safety_trip"]
    assert snaps[-1].signals["passive_weight"] == 1.0 and snaps[-1].controller == "impedance"
    # Nothing had switched before, so no dwell holds them in active mode: the switch comes
    # with the first full window (1 s), not after 2 s of fighting the state machine.
    start = snaps[0].t_s
    switch = next(s.t_s for s in snaps if s.signals["passive_weight"] > 0.0)
    assert switch - start < 1.5


def test_deadline_miss_trips_to_a_posture_hold() -> None:
    engine, device, snaps, events = _running(seconds=2.0)
    snap = engine.tick(late_s=0.02)
    assert snap.safety.state == "tripped" and "late" in (snap.safety.reason or "")
    assert _trip(events).data["category"] == "hold"
    engine.run(0.5)
    _assert_hold(device, snaps, len(snaps) - 501)


def _tracking_loop_rates(device: Raupex, posture_rad: tuple[float, float]) -> np.ndarray:
    """|eigenvalues| [1/s] of the tracking PD on the robot's joint-space inertia at a posture,
    alone (cuffs infinitely soft: the fastest case) and with the arm's added (cuffs rigid).

    The roots of det(M s^2 + K_d s + K_p) = 0, as the cable exoskeleton's deadline is argued from
    eig(M^-1 J^T K_d J). The passive joints' own modes (wrist, abduction) are left out: no
    controller acts on them, so a late tick does not change them."""
    m = device.model
    d = mujoco.MjData(m)
    for joints in (rm.ACTUATED_JOINTS, rm.WEARER_FLEXION_JOINTS):
        for joint, angle in zip(joints, posture_rad, strict=True):
            d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, joint)]] = angle
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    robot = [_dof(device, j) for j in rm.ACTUATED_JOINTS]
    arm = [_dof(device, j) for j in rm.WEARER_FLEXION_JOINTS]
    gains = TrackingGains()
    kp, kd = np.diag(gains.kp_nm_rad), np.diag(gains.kd_nms_rad)
    rates = []
    for inertia in (
        full[np.ix_(robot, robot)],
        full[np.ix_(robot, robot)] + full[np.ix_(arm, arm)],
    ):
        inv = np.linalg.inv(inertia)
        state_matrix = np.block([[np.zeros((2, 2)), np.eye(2)], [-inv @ kp, -inv @ kd]])
        rates.append(np.abs(np.linalg.eigvals(state_matrix)))
    return np.concatenate(rates)


@pytest.mark.parametrize(
    "patient", [RELAXED, PatientProfile(sex="female", height_m=1.55, mass_kg=50.0)]
)
def test_the_deadline_is_short_against_the_loops_fastest_mode(patient: PatientProfile) -> None:
    """While ticks are late the drives hold their last torque: within the deadline the loop's
    fastest mode acts at most twice unobserved (the rule of the cable exoskeleton's deadline).
    Over postures across the exercises' range, for a large and a small wearer."""
    device = Raupex(patient, mode="active")
    fastest = max(
        float(np.max(_tracking_loop_rates(device, (math.radians(s), math.radians(e)))))
        for s in (0.0, 45.0, 90.0, 125.0)
        for e in (0.0, 60.0, 125.0)
    )
    assert 50.0 < fastest < 200.0
    assert device.limits.deadline_s * fastest <= 2.0, fastest


def test_a_late_tick_leaves_a_limp_robot_that_nothing_runs_limp() -> None:
    engine, _, _, events = _engine(RELAXED, "active", {"name": "Ex_21"})
    snap = engine.tick(late_s=0.02)
    assert snap.safety.ok and all(v == 0.0 for v in snap.actuators.values())
    assert not [e for e in events if e.kind == "safety_trip"]


# Soft limits exist at shoulder extension, shoulder flexion and elbow flexion only
# (Raupex._soft_deg and the three soft readings of Raupex.safety_readings): the elbow's home,
# 0 deg, is on its extension end stop, where the arm hangs at rest, so there is no elbow-extension
# soft limit (and its switch is the homing switch, not a trip).
def test_stopping_a_moving_arm_latches_nothing_and_the_next_start_waits_for_the_arm() -> None:
    """Stopped mid-movement, the robot holds where it is while a heavy wearer's forearm swings
    on in its cuff, past the 10 deg tracking limit for a moment. That is no control interrupt
    (nothing is tracked while the drives hold; the cuff force is still watched): it used to
    latch a hold trip, so that the next Start was refused until a reset. A Start while the arm
    is beyond the limit is refused with the angle; once it has settled, it runs."""
    heavy = {"pseudonym": "heavy", "sex": "male", "height_m": 1.90, "mass_kg": 80.0}
    engine = Engine(make_device("raupex"), seed=0)
    assert engine.submit({"op": "set_patient", "patient": heavy}).ok
    assert engine.submit({"op": "select_exercise", "exercise": {"name": "Ex_12"}}).ok
    engine.tick()
    assert engine.submit({"op": "start"}).ok
    engine.run(4.25)  # automatic mode, in passive, the elbow moving
    assert engine.submit({"op": "stop"}).ok
    beyond = None
    for _ in range(500):
        snap = engine.tick()
        assert snap.safety.ok, snap.safety.reason
        error = abs(snap.signals["theta_wearer_elbow_rad"] - snap.signals["theta_robot_elbow_rad"])
        if math.degrees(error) > 10.0:
            beyond = error
            break
    assert beyond is not None, "the forearm swings past the limit in this stop"
    refused = engine.submit({"op": "start"})
    assert not refused.ok
    assert re.fullmatch(
        r"start refused: the wearer's elbow is 1\d\.\d deg from the robot's, beyond the 10 deg "
        r"tracking limit; let the arm settle in the cuffs \(or check how they are fitted\) and "
        r"start again",
        refused.error or "",
    ), refused.error
    engine.run(1.0)
    assert engine.last_snapshot is not None and engine.last_snapshot.safety.ok
    assert engine.submit({"op": "start"}).ok
    engine.run(0.5)
    assert engine.run_state == "running" and engine.last_snapshot.safety.ok


@pytest.mark.parametrize(
    ("wearer_joint", "push_nm", "joint", "reason", "limit_deg", "stop_deg"),
    [
        pytest.param(
            rm.WEARER_SHOULDER_JOINT,
            10.0,
            "shoulder",
            "shoulder flexion",
            132.5,
            135.0,
            id="shoulder-flexion",
        ),
        pytest.param(
            rm.WEARER_SHOULDER_JOINT,
            -8.0,
            "shoulder",
            "shoulder extension",
            -27.5,
            -30.0,
            id="shoulder-extension",
        ),
        pytest.param(
            rm.WEARER_ELBOW_JOINT,
            2.0,
            "elbow",
            "elbow flexion",
            132.5,
            135.0,
            id="elbow-flexion",
        ),
    ],
)
def test_soft_joint_limit_trips_to_a_posture_hold_before_the_end_stop(
    wearer_joint: str, push_nm: float, joint: str, reason: str, limit_deg: float, stop_deg: float
) -> None:
    # The range walls stop these pushes short of the soft limits (the next test), except the
    # shoulder's flexion push, which arrives too fast for them; the soft limits stand behind.
    walls = joint == "shoulder" and stop_deg > 0.0
    engine, device, snaps, events = _running(
        INCOMPLETE, "passive", {"kind": "random", "repetitions": 1}, 0.2, range_walls=walls
    )
    # The wearer pushes beyond their plan; the passive mode follows them towards the stop.
    device.data.qfrc_applied[_dof(device, wearer_joint)] = push_nm
    engine.run(3.0)
    first = _first_tripped(snaps)
    trip = snaps[first]
    shown = re.fullmatch(
        rf"{reason} (-?\d+\.\d+) deg beyond limit (-?\d+\.\d+) deg", trip.safety.reason or ""
    )
    assert shown, trip.safety.reason
    assert float(shown[2]) == limit_deg and abs(float(shown[1])) > abs(limit_deg)
    event = _trip(events)
    assert event.data["reason"] == trip.safety.reason and event.data["category"] == "hold"
    # The documented stop category, hold, acts on the very tick the trip is reported.
    _assert_holds_present_posture(device, trip)
    side = math.copysign(1.0, stop_deg)  # +1 towards a flexion stop, -1 towards extension
    beyond = side * (
        np.degrees([s.signals[f"theta_robot_{joint}_true_rad"] for s in snaps]) - limit_deg
    )
    assert np.all(beyond[:first] <= 0.0) and beyond[first] < 1.0
    # Arriving at speed no drive stops robot and arm within 2.5 deg: the mechanical stop (the
    # first safety layer) ends the excursion within the model's soft stop contact.
    assert beyond.max() < abs(stop_deg - limit_deg) + 1.5


@pytest.mark.parametrize(
    ("wearer_joint", "push_nm", "joint", "wall_deg", "limit_deg"),
    [
        pytest.param(rm.WEARER_SHOULDER_JOINT, -8.0, "shoulder", -25.0, -27.5, id="shoulder"),
        pytest.param(rm.WEARER_ELBOW_JOINT, 2.0, "elbow", 130.0, 132.5, id="elbow"),
    ],
)
def test_in_passive_mode_a_range_wall_holds_a_push_short_of_the_soft_limit(
    wearer_joint: str, push_nm: float, joint: str, wall_deg: float, limit_deg: float
) -> None:
    # The pushes that trip the soft limits with the walls off (test above) meet the wall at
    # the exercises' edge, 5 deg inside the stop: the robot stays between wall and soft limit,
    # the wall pushing back, and nothing trips.
    engine, device, snaps, events = _running(
        INCOMPLETE, "passive", {"kind": "random", "repetitions": 1}, 0.2
    )
    device.data.qfrc_applied[_dof(device, wearer_joint)] = push_nm
    engine.run(3.0)
    assert not [e for e in events if e.kind == "safety_trip"]
    angle = np.degrees([s.signals[f"theta_robot_{joint}_true_rad"] for s in snaps])
    side = math.copysign(1.0, wall_deg)
    assert side * (angle.max() if side > 0 else angle.min()) > abs(wall_deg), "it met the wall"
    assert np.all(side * angle < abs(limit_deg))
    assert snaps[-1].safety.ok


@pytest.mark.parametrize(
    ("joints", "angle_deg", "reason"),
    [
        pytest.param(
            (rm.SHOULDER_JOINT, rm.WEARER_SHOULDER_JOINT),
            134.5,
            "shoulder flexion",
            id="shoulder-flexion",
        ),
        pytest.param(
            (rm.SHOULDER_JOINT, rm.WEARER_SHOULDER_JOINT),
            -29.5,
            "shoulder extension",
            id="shoulder-extension",
        ),
        pytest.param(
            (rm.ELBOW_JOINT, rm.WEARER_ELBOW_JOINT), 134.5, "elbow flexion", id="elbow-flexion"
        ),
    ],
)
def test_limit_switch_turns_torque_off(
    joints: tuple[str, str], angle_deg: float, reason: str
) -> None:
    engine, device, snaps, events = _running(seconds=0.2)
    # Place robot and wearer inside the switch's last degree before the stop (the soft limit and
    # the encoder speed are beyond theirs too: the torque-off switch must win).
    for joint in joints:
        jid = mujoco.mj_name2id(device.model, mujoco.mjtObj.mjOBJ_JOINT, joint)
        device.data.qpos[device.model.jnt_qposadr[jid]] = math.radians(angle_deg)
    mujoco.mj_forward(device.model, device.data)
    snap = engine.tick()
    expected = f"{reason} limit switch 1.0 beyond limit 0.5"
    assert snap.safety.state == "tripped" and snap.safety.reason == expected
    assert snap.safety.category == "torque_off"
    # Torque off on the trip's own tick, and it stays off.
    assert snap.actuators == {"shoulder_motor": 0.0, "elbow_motor": 0.0}
    assert _trip(events).data == {"state": "tripped", "reason": expected, "category": "torque_off"}
    engine.run(0.2)
    assert all(v == 0.0 for s in snaps[-200:] for v in s.actuators.values())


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
    reason = trip.safety.reason or ""
    assert "speed" in reason and "beyond limit 90.0 deg/s" in reason
    assert trip.safety.category == "hold" and _trip(events).data["category"] == "hold"
    _assert_holds_present_posture(device, trip)  # braking from the trip's own tick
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


def _signal_pair(snap: Snapshot, stem: str) -> tuple[float, float]:
    return snap.signals[f"{stem}_shoulder_rad"], snap.signals[f"{stem}_elbow_rad"]


def _assert_exercise_stands_still(snaps: list[Snapshot], at: Snapshot) -> None:
    """Idle, nothing tripped, and the exercise where it was stopped: time, state, set point."""
    for s in snaps:
        assert s.run_state == "idle" and s.safety.ok
        assert s.signals["exercise_time_s"] == at.signals["exercise_time_s"]
        assert s.signals["fsm_state"] == at.signals["fsm_state"]
        assert _signal_pair(s, "setpoint") == _signal_pair(at, "setpoint")


def _assert_reset_started_nothing(events: list) -> None:
    kinds = {e.kind for e in events}
    assert "safety_reset" in kinds and not {"safety_trip", "session_started", "resumed"} & kinds


def test_reset_after_an_estop_keeps_the_exercise_stopped_and_the_drives_off() -> None:
    engine, _, snaps, events = _running(seconds=2.0)  # Ex_21, the arm raised to 75 deg
    stopped = snaps[-1]
    assert math.degrees(stopped.signals["setpoint_shoulder_rad"]) > 70.0
    assert engine.submit({"op": "estop"}).ok
    # The limp robot and the relaxed arm come down together and settle hanging (a reset while
    # they still swing: the next test).
    engine.run(4.0)
    assert not engine.submit({"op": "start"}).ok, "start is refused while the e-stop is latched"
    assert engine.submit({"op": "reset"}).ok
    since, n = len(events), len(snaps)
    engine.run(2.0)
    after = snaps[n:]
    _assert_exercise_stands_still(after, stopped)
    # A torque-off trip leaves the drives off after the reset too, until the next start.
    assert all(v == 0.0 for s in after for v in s.actuators.values())
    shoulder = np.degrees([s.signals["theta_robot_shoulder_true_rad"] for s in after])
    assert np.abs(shoulder).max() < 10.0, "the arm stays hanging, far below its set point"
    _assert_reset_started_nothing(events[since:])
    # Only a new start moves it again.
    assert engine.submit({"op": "start"}).ok
    engine.run(0.5)
    assert snaps[-1].run_state == "running" and snaps[-1].safety.ok
    assert snaps[-1].signals["exercise_time_s"] > stopped.signals["exercise_time_s"]
    assert max(abs(v) for v in snaps[-1].actuators.values()) > 1.0


@pytest.mark.parametrize("exercise", ["Ex_21", "Ex_33", "Ex_53"])
def test_a_reset_while_the_limp_arm_still_falls_never_energises_the_drives(exercise: str) -> None:
    # Robot and arm swing down through the hanging posture past the soft limits and faster than
    # the speed limit: readings whose reaction is a hold. A hold would switch the drives on by
    # itself and lift the arm; a limp robot that nobody started watches only the torque-off ones.
    engine, _, snaps, events = _running(exercise={"name": exercise}, seconds=2.0)
    assert max(abs(v) for v in snaps[-1].actuators.values()) > 5.0
    assert engine.submit({"op": "estop"}).ok
    engine.tick()
    assert engine.submit({"op": "reset"}).ok
    since, n = len(events), len(snaps)
    engine.run(3.0)
    after = snaps[n:]
    assert all(s.run_state == "idle" for s in after)
    assert all(v == 0.0 for s in after for v in s.actuators.values()), "drives energised"
    trips = [e.data for e in events[since:] if e.kind == "safety_trip"]
    assert all(t["category"] == "torque_off" for t in trips), trips


def test_reset_after_a_hold_trip_keeps_holding_and_leaves_the_exercise_stopped() -> None:
    engine, device, snaps, events = _running(seconds=1.0)
    # An obstacle blocks the robot's elbow until the set-point error trips the hold.
    obstacle = _dof(device, rm.ELBOW_JOINT)
    device.data.qfrc_applied[obstacle] = -30.0
    for _ in range(3000):
        if not engine.tick().safety.ok:
            break
    assert "elbow set-point error" in (snaps[-1].safety.reason or "")
    device.data.qfrc_applied[obstacle] = 0.0  # the obstacle is taken away
    engine.run(1.0)
    stopped = snaps[-1]
    set_elbow = math.degrees(stopped.signals["setpoint_elbow_rad"])
    held_shoulder = math.degrees(stopped.signals["theta_robot_shoulder_true_rad"])
    held_elbow = math.degrees(stopped.signals["theta_robot_elbow_true_rad"])
    assert held_shoulder > 60.0 and set_elbow - held_elbow > 9.0
    assert engine.submit({"op": "reset"}).ok
    since, n = len(events), len(snaps)
    engine.run(2.0)
    after = snaps[n:]
    _assert_exercise_stands_still(after, stopped)
    # After a hold trip the drives keep holding the raised arm where it was (docs/safety.md:
    # a stopped session keeps holding): the device's own hold, gravity-compensated ...
    for s in after:
        assert s.actuators["shoulder_motor"] == s.signals["tau_cmd_shoulder_nm"]
        assert s.actuators["elbow_motor"] == s.signals["tau_cmd_elbow_nm"]
        gravity = gravity_torque_pair(*_signal_pair(s, "theta_robot"), device.chain)
        assert s.actuators["shoulder_motor"] == pytest.approx(gravity[0], abs=1.0)
        assert s.actuators["elbow_motor"] == pytest.approx(gravity[1], abs=1.0)
    assert min(s.actuators["shoulder_motor"] for s in after) > 5.0
    # ... and push neither towards the set point nor anywhere else.
    for joint, held in (("shoulder", held_shoulder), ("elbow", held_elbow)):
        angle = np.degrees([s.signals[f"theta_robot_{joint}_true_rad"] for s in after])
        assert np.abs(angle - held).max() < 0.5, joint
    _assert_reset_started_nothing(events[since:])
    # A new start resumes the exercise, and the elbow goes on to its set point.
    assert engine.submit({"op": "start"}).ok
    engine.run(1.0)
    assert snaps[-1].run_state == "running" and snaps[-1].safety.ok
    assert snaps[-1].signals["exercise_time_s"] > stopped.signals["exercise_time_s"]
    assert math.degrees(snaps[-1].signals["theta_robot_elbow_true_rad"]) > held_elbow + 5.0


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
