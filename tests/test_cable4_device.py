"""The cable exoskeleton on the engine: drives, sensors, exercises, every safety trip."""

from __future__ import annotations

import math
import re

import mujoco
import numpy as np
import pytest

from sim.control.cable4_cables import (
    CABLE_NAMES,
    RoutingKinematics,
    cable_lengths_and_jacobian,
    cuff_jacobian,
)
from sim.control.cable4_kinematics import (
    TABLE_II,
    ArmLoadModel,
    arm_loads,
    chain_frames,
    forward_kinematics,
)
from sim.devices import make_device
from sim.devices.base import DeviceError
from sim.devices.cable4 import (
    ENCODER_COUNTS_PER_M,
    TENSION_CMD_SIGNALS,
    Cable4,
    WinchDrives,
    _encoder_length,
    _quantise,
    _rotation_exp,
    imu_joint_angles,
    table_ii_distance,
)
from sim.devices.cable4_exercise import (
    EXPERIMENT_JOINT_SIGNS,
    PRETENSION_S,
    PathSampler,
    plan_exercise,
)
from sim.devices.cable4_model import fit
from sim.engine import Engine, Event, Snapshot
from sim.patient import PatientProfile

FIT = fit()
RNG = np.random.default_rng(5)
Q1_FAST = {"segment": "q1", "repetitions": 1, "stroke_s": 1.0}


def _engine(
    device: Cable4 | None = None, exercise: dict | None = None, seed: int = 2
) -> tuple[Engine, list[Snapshot], list[Event]]:
    engine = Engine(device or Cable4(), seed=seed)
    snaps: list[Snapshot] = []
    events: list[Event] = []
    engine.add_observer(snaps.append)
    engine.add_listener(events.append)
    if exercise is not None:
        result = engine.submit({"op": "select_exercise", "exercise": exercise})
        assert result.ok, result.error
        engine.tick()
    return engine, snaps, events


def _commanded(snap: Snapshot) -> list[float]:
    return [snap.signals[name] for name in TENSION_CMD_SIGNALS]


def _trip_event(events: list[Event]) -> Event:
    trips = [e for e in events if e.kind == "safety_trip"]
    assert len(trips) == 1, [e.kind for e in events]
    return trips[0]


# -- the pure pieces --------------------------------------------------------------------------------
def test_one_pass_kinematics_equal_the_reference_functions() -> None:
    cables, loads = RoutingKinematics(FIT.routing), ArmLoadModel(FIT.dynamics)
    for _ in range(20):
        q, qd, qdd = RNG.normal(size=(3, 4))
        frames = chain_frames(q, FIT.dh)
        reference = forward_kinematics(q, FIT.dh)
        for i in range(4):
            np.testing.assert_allclose(frames.rotations[i], reference[i][:3, :3], atol=1e-14)
        np.testing.assert_allclose(frames.grip_m, reference[4][:3, 3], atol=1e-14)
        geometry = cables.evaluate(frames)
        lengths, jac = cable_lengths_and_jacobian(q, FIT.routing)
        np.testing.assert_allclose(geometry.lengths_m, lengths, atol=1e-14)
        np.testing.assert_allclose(geometry.jacobian, jac, atol=1e-14)
        np.testing.assert_allclose(
            geometry.cuff_jacobian, cuff_jacobian(q, FIT.routing), atol=1e-14
        )
        fast, slow = loads.loads(qd, qdd, frames), arm_loads(q, qd, qdd, FIT.dynamics)
        np.testing.assert_allclose(fast.joint_torque_nm, slow.joint_torque_nm, atol=1e-10)
        np.testing.assert_allclose(fast.shoulder_moment_nm, slow.shoulder_moment_nm, atol=1e-10)


def test_winch_lag_and_slack_by_hand() -> None:
    drives = WinchDrives(time_constant_s=0.005, reel_speed_m_s=0.1, dt_s=0.001)
    drives.set_command(np.full(6, 10.0), enabled=True)
    alpha = 1.0 - math.exp(-0.2)
    np.testing.assert_allclose(drives.step_tension(), 10.0 * alpha)  # one lag step
    # A span shortening at 0.3 m/s against a 0.1 m/s winch: 0.2 mm of slack per millisecond.
    rate = np.array([-0.3, 0.0, 0.0, 0.0, 0.0, 0.0])
    drives.take_up(rate)
    assert drives.slack_m[0] == pytest.approx(0.2e-3)
    tension = drives.step_tension()
    assert tension[0] == 0.0 and tension[1] > 0.0
    for _ in range(2):  # at rest the winch reels the slack in at 0.1 m/s
        drives.take_up(np.zeros(6))
    assert drives.slack_m[0] == 0.0
    drives.set_command(np.full(6, 10.0), enabled=False)  # disabled: never reels in
    drives.take_up(np.full(6, -0.01))
    np.testing.assert_allclose(drives.slack_m, 1e-5)
    np.testing.assert_allclose(drives.command_n, 0.0)


def test_imu_angles_exact_off_the_gimbal_and_keep_the_prior_split_on_it() -> None:
    q = np.radians([20.0, -30.0, 15.0, 40.0])
    frames = chain_frames(q, FIT.dh)
    prior = q + np.radians([4.0, -3.0, 5.0, 0.0])
    estimate = imu_joint_angles(frames.rotations[2], frames.rotations[3], prior, FIT.dh, 1e-3)
    np.testing.assert_allclose(estimate, q, atol=1e-4)
    # At q2 = 0 only q1 + q3 is seen: the split stays where the prior puts it (and the prior
    # pulls the seen sum by the MAP fraction w^2 / (2 + w^2) of 15 deg, 0.01 deg).
    hanging = np.radians([-20.0, 0.0, 0.0, 10.0])
    frames = chain_frames(hanging, FIT.dh)
    prior = np.radians([-5.0, 0.0, 0.0, 0.0])
    estimate = imu_joint_angles(frames.rotations[2], frames.rotations[3], prior, FIT.dh, 0.04)
    assert math.degrees(estimate[0] + estimate[2]) == pytest.approx(-20.0, abs=0.02)
    assert math.degrees(estimate[0] - estimate[2]) == pytest.approx(-5.0, abs=1e-3)


def test_table_ii_distance_is_about_the_pose_not_the_split() -> None:
    # q1 + q3 = -20 deg at q2 = 0 with q3 = -20 deg: outside Table II as angles, inside as a pose.
    r3 = chain_frames(np.radians([0.0, 0.0, -20.0, 0.0]), FIT.dh).rotations[2]
    assert table_ii_distance(r3, np.radians([0.0, 0.0, -20.0, 0.0]), FIT.dh) < 1e-6
    # Flexion 55 deg past Table II's -50 deg (q3 cannot help below 0): 5 deg outside.
    r3 = chain_frames(np.radians([-55.0, 0.0, 0.0, 0.0]), FIT.dh).rotations[2]
    distance = table_ii_distance(r3, np.radians([-55.0, 0.0, 0.0, 0.0]), FIT.dh)
    assert math.degrees(distance) == pytest.approx(5.0, abs=0.05)
    # Noise at the rest pose stays well inside the 2 deg tolerance.
    worst = 0.0
    for _ in range(200):
        noisy = r3 @ _rotation_exp(math.radians(0.2) * RNG.standard_normal(3))
        rest = chain_frames(np.zeros(4), FIT.dh).rotations[2] @ _rotation_exp(
            math.radians(0.2) * RNG.standard_normal(3)
        )
        q = imu_joint_angles(rest, rest, np.zeros(4), FIT.dh, 0.04)
        worst = max(worst, table_ii_distance(rest, q, FIT.dh))
        assert noisy.shape == (3, 3)
    assert math.degrees(worst) < 1.0


def _rotation_log_reference(r: np.ndarray) -> np.ndarray:
    w = 0.5 * np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    s = math.sqrt(float(w @ w))
    c = max(-1.0, min(1.0, (r[0, 0] + r[1, 1] + r[2, 2] - 1.0) / 2.0))
    return w if s < 1e-12 else w * (math.atan2(s, c) / s)


def _imu_joint_angles_reference(
    upper: np.ndarray, fore: np.ndarray, prior: np.ndarray, weight: float
) -> np.ndarray:
    """The numpy form of ``imu_joint_angles`` (its scalar code must give the same numbers)."""
    q = prior.copy()
    w2 = weight * weight
    for _ in range(4):
        frames = chain_frames(q, FIT.dh)
        residual = _rotation_log_reference(upper @ frames.rotations[2].T)
        e = frames.axes[:3].T
        gradient = e.T @ residual - w2 * (q[:3] - prior[:3])
        q[:3] += np.linalg.solve(e.T @ e + w2 * np.eye(3), gradient)
    elbow = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]) @ upper.T @ fore
    q[3] = math.atan2(elbow[1, 0], elbow[0, 0])
    return q


def _table_ii_distance_reference(upper: np.ndarray, q_rad: np.ndarray) -> float:
    """The numpy form of ``table_ii_distance``."""
    lo, hi = np.asarray(TABLE_II.lower_rad[:3]), np.asarray(TABLE_II.upper_rad[:3])
    q = np.array(q_rad, dtype=float)
    q3 = min(max(q[2], lo[2]), hi[2])
    q[0] += (q[2] - q3) * math.cos(q[1])
    q[2] = q3
    q[:3] = np.clip(q[:3], lo, hi)
    best = math.inf
    for k in range(7):
        frames = chain_frames(q, FIT.dh)
        residual = _rotation_log_reference(upper @ frames.rotations[2].T)
        best = min(best, math.sqrt(float(residual @ residual)))
        if k == 6:
            break
        e = frames.axes[:3].T
        free = np.ones(3, dtype=bool)
        step = np.zeros(3)
        for _ in range(3):
            ef = e[:, free]
            step[:] = 0.0
            step[free] = np.linalg.solve(
                ef.T @ ef + 4e-4 * np.eye(int(free.sum())), ef.T @ residual
            )
            blocked = ((q[:3] <= lo) & (step < 0.0)) | ((q[:3] >= hi) & (step > 0.0))
            if not (blocked & free).any():
                break
            free &= ~blocked
            if not free.any():
                step[:] = 0.0
                break
        q[:3] = np.clip(q[:3] + step, lo, hi)
    return best


def test_imu_estimators_equal_their_numpy_reference_forms() -> None:
    lo, hi = np.asarray(TABLE_II.lower_rad), np.asarray(TABLE_II.upper_rad)
    for k in range(200):
        q = RNG.uniform(lo - 0.3, hi + 0.3)
        if k % 4 == 0:
            q[1] = 0.0  # the gimbal, where the prior decides the split
        frames = chain_frames(q, FIT.dh)
        upper = frames.rotations[2] @ _rotation_exp(0.01 * RNG.standard_normal(3))
        fore = frames.rotations[3] @ _rotation_exp(0.01 * RNG.standard_normal(3))
        prior = q + 0.05 * RNG.standard_normal(4)
        fast = imu_joint_angles(upper, fore, prior, FIT.dh, 0.04)
        np.testing.assert_allclose(
            fast, _imu_joint_angles_reference(upper, fore, prior, 0.04), atol=1e-9
        )
        assert table_ii_distance(upper, fast, FIT.dh) == pytest.approx(
            _table_ii_distance_reference(upper, fast), abs=1e-9
        )


def test_sensor_quantisation_equals_the_array_form() -> None:
    lsb = 200.0 / 2**12
    raw = np.concatenate([RNG.uniform(-150.0, 150.0, 500), [np.nan, np.inf, -np.inf, 2.5 * lsb]])
    expected = np.clip(np.round(raw / lsb) * lsb, -100.0, 100.0)
    np.testing.assert_array_equal([_quantise(x, lsb, 100.0) for x in raw.tolist()], expected)
    origin = 0.3
    paid = np.concatenate([origin + RNG.uniform(-0.01, 0.01, 500), [np.nan, np.inf]])
    counts = np.floor((paid - origin) * ENCODER_COUNTS_PER_M)
    np.testing.assert_array_equal(
        [_encoder_length(x, origin) for x in paid.tolist()], origin + counts / ENCODER_COUNTS_PER_M
    )


def test_path_sampler_equals_the_path_methods() -> None:
    plan = plan_exercise({"segment": "q2", "repetitions": 2})
    sampler = PathSampler(plan.path)
    for t in np.concatenate([np.linspace(-1.0, plan.duration_s + 1.0, 997), plan.path.starts_s]):
        q, qd, qdd = sampler.at(float(t))
        np.testing.assert_allclose(q, plan.path.position(float(t)), rtol=0, atol=1e-12)
        np.testing.assert_allclose(qd, plan.path.velocity(float(t)), rtol=0, atol=1e-12)
        np.testing.assert_allclose(qdd, plan.path.acceleration(float(t)), rtol=0, atol=1e-12)


def test_plan_windows_by_hand() -> None:
    plan = plan_exercise({"segment": "q3", "repetitions": 2, "stroke_s": 2.0})
    labels = [(w.label, w.start_s, w.end_s) for w in plan.windows]
    assert labels == [
        ("pretension", 0.0, PRETENSION_S),
        ("lead-in to q3", 0.5, 2.5),
        ("q3", 2.5, 10.5),  # 2 x (out + back) x 2 s
        ("return to rest", 10.5, 12.5),
    ]
    assert plan.duration_s == pytest.approx(12.5)
    np.testing.assert_allclose(np.degrees(plan.path.position(2.5)), [0, 0, 24, 0], atol=1e-12)
    np.testing.assert_allclose(np.degrees(plan.path.position(4.5)), [0, 0, -23, 0], atol=1e-12)
    flipped = plan_exercise({"segment": "q4", "joint_signs": [1, 1, 1, -1]})
    q4 = next(w for w in flipped.windows if w.label == "q4")
    assert (q4.start_deg, q4.end_deg, q4.printed_deg) == (0.0, 38.0, (0.0, -38.0))


@pytest.mark.parametrize(
    ("exercise", "fragment"),
    [
        ({"segment": "q5"}, "segment must be one of"),
        ({"segment": "q1", "segments": ["q2"]}, "exactly one of"),
        ({"segment": "q1", "repetitions": 0}, "repetitions must be an integer within 1..100"),
        ({"segment": "q1", "joint_signs": [1, 1, 1]}, "joint_signs"),
        ({"waypoints_deg": [[0, 0, 0, 0]], "durations_s": []}, "waypoints_deg"),
        ({"waypoints_deg": [[0, 0, 0, 0], [1, 1, 1, 1]], "durations_s": [0.1]}, "0.5..600"),
        ({"segment": "q1", "speed": 3}, "exercise.speed is not an exercise field"),
        ({"waypoint_deg": [[0, 0, 0, 0]]}, "did you mean .waypoints_deg.?"),
        ({"kind": "sine"}, "exercise.kind"),
    ],
)
def test_bad_exercises_name_the_field(exercise: dict, fragment: str) -> None:
    with pytest.raises(DeviceError, match=fragment):
        plan_exercise(exercise)


# -- the device on the engine ------------------------------------------------------------------------
def test_device_loads_tracks_and_reports_its_signals() -> None:
    device = make_device("cable4")
    assert isinstance(device, Cable4) and device.control_dt_s == 0.001
    engine, snaps, _ = _engine(device, Q1_FAST)
    assert engine.submit({"op": "start"}).ok
    engine.run(1.5)
    last = snaps[-1]
    assert last.safety.ok and last.run_state == "running"
    for name in CABLE_NAMES:
        for key in (f"tension_{name}_n", f"tension_cmd_{name}_n"):
            assert key in last.signals
    for key in ("q1_rad", "q4_ref_rad", "qp_solve_us", "qp_fault"):
        assert key in last.signals
    running = [s for s in snaps if s.run_state == "running"][5:]
    commanded = np.array([_commanded(s) for s in running])
    assert commanded.min() >= 2.0 and commanded.max() <= 60.0
    # Half way down the stroke: the IMU angle follows the plan.
    errors = [abs(s.signals["q1_rad"] - s.signals["q1_ref_rad"]) for s in running]
    assert math.degrees(max(errors)) < 2.0
    assert min(s.signals["q1_ref_rad"] for s in running) < math.radians(-27.0)
    measured = np.array([s.signals["tension_shoulder_4_n"] for s in running])
    true = np.array([s.signals["tension_true_shoulder_4_n"] for s in running])
    assert 0.3 < float(np.std(measured - true)) < 0.8, "load-cell noise, as in Fig. 7"
    assert all(device.data.warning[i].number == 0 for i in range(len(device.data.warning)))


def test_drives_are_off_until_start_and_after_stop_and_a_pause_keeps_them_on() -> None:
    engine, snaps, _ = _engine()
    engine.run(0.2)
    assert all(max(_commanded(s)) == 0.0 for s in snaps)
    engine.submit({"op": "start"})
    engine.run(0.2)
    assert min(_commanded(snaps[-1])) >= 2.0
    engine.submit({"op": "pause"})
    snap = engine.tick()
    assert min(_commanded(snap)) >= 2.0 and snap.run_state == "paused", "holding the arm"
    engine.submit({"op": "stop"})
    snap = engine.tick()
    assert max(_commanded(snap)) == 0.0 and snap.run_state == "idle"


def test_person_wearer_runs_with_voluntary_torque() -> None:
    device = Cable4(patient=PatientProfile(impairment=0.5, height_m=1.7, mass_kg=70.0))
    engine, snaps, _ = _engine(device, Q1_FAST)
    engine.submit({"op": "start"})
    engine.run(1.0)
    assert snaps[-1].safety.ok
    assert np.any(np.abs(device._tau_b) > 0.1)
    with pytest.raises(DeviceError, match="side"):
        device.validate_patient({"side": "left"})
    device.validate_patient({"id": "humanoid_arm"})


@pytest.mark.parametrize("impairment", [0.0, 0.5])
def test_a_person_holds_the_rest_posture_and_follows_the_segments_without_a_trip(
    impairment: float,
) -> None:
    # The Z-Y-Z shoulder makes the arm's inertia strongly coupled (and singular at rest, where
    # q1 and q3 share an axis). A person's per-joint law sized on its diagonal made the arm
    # flail up to +-90 deg within 2 s with the drives off, and tripped every segment in
    # under a second; in computed-torque form on the arm's inertia they hold and follow.
    device = Cable4(patient=PatientProfile(impairment=impairment))
    engine, snaps, events = _engine(
        device, {"segments": ["q1", "q2"], "joint_signs": list(EXPERIMENT_JOINT_SIGNS)}
    )
    engine.run(2.0)  # idle: the drives are off, the person holds their arm at rest
    assert np.degrees(np.abs(device.data.qpos[device._qpos])).max() < 3.0
    engine.submit({"op": "start"})
    engine.run(device.plan.duration_s + 1.0)
    assert not [e.data["reason"] for e in events if e.kind == "safety_trip"]
    assert snaps[-1].safety.ok and np.any(np.abs(device._tau_b) > 0.1)


def test_500_hz_option_runs_two_physics_steps_per_tick() -> None:
    device = Cable4(control_dt_s=0.002)
    engine, snaps, _ = _engine(device, Q1_FAST)
    engine.submit({"op": "start"})
    engine.run(0.4)
    assert len(snaps) == 1 + 200 and snaps[-1].safety.ok
    with pytest.raises(DeviceError, match="control_dt_s"):
        Cable4(control_dt_s=0.005)
    with pytest.raises(DeviceError, match="unknown option"):
        Cable4(gain=3)


# -- refusal before motion -----------------------------------------------------------------------------
def test_exercises_outside_table_ii_are_refused_before_anything_moves() -> None:
    engine, snaps, events = _engine()
    qpos = engine.device.qpos()
    result = engine.submit({"op": "select_exercise", "exercise": {"segment": "q3"}})
    assert not result.ok
    reason = result.error or ""
    assert "q3" in reason and "sample" in reason and "[0.0, 45.0] deg" in reason
    assert "24 -> -23" in reason
    refusal = [e for e in events if e.kind == "command_rejected"]
    assert refusal and refusal[0].data["reason"] == reason
    printed = engine.submit({"op": "select_exercise", "exercise": {"segment": "q4"}})
    assert not printed.ok and "[0.0, 70.0] deg" in (printed.error or "")
    flipped = {"segment": "q4", "joint_signs": [1, 1, 1, -1]}
    assert engine.submit({"op": "select_exercise", "exercise": flipped}).ok
    engine.run(0.1)
    assert all(max(_commanded(s)) == 0.0 for s in snaps)
    np.testing.assert_allclose(engine.device.qpos(), qpos, atol=1e-9)


def test_paths_outside_the_force_closure_workspace_are_refused() -> None:
    device = Cable4()
    corner = {"waypoints_deg": [[0, 0, 0, 0], [-50, -30, 0, 0]], "durations_s": [3.0]}
    with pytest.raises(DeviceError, match="force closure") as info:
        device.validate_exercise(corner)
    assert "waypoints" in str(info.value) and "sample" in str(info.value)


# -- safety -------------------------------------------------------------------------------------------
def test_estop_commands_zero_within_one_tick_and_the_tension_decays() -> None:
    engine, snaps, events = _engine(exercise=Q1_FAST)
    engine.submit({"op": "start"})
    engine.run(1.0)
    assert max(_commanded(snaps[-1])) > 5.0
    assert engine.submit({"op": "estop"}).ok
    snap = engine.tick()
    assert max(_commanded(snap)) == 0.0 and snap.safety.state == "estop"
    assert snap.safety.reason == "emergency stop pressed"
    engine.run(0.05)  # ten lag time constants
    assert max(engine.last_snapshot.actuators.values()) < 0.01  # type: ignore[union-attr]
    event = _trip_event(events)
    assert (event.data["state"], event.data["reason"]) == ("estop", snap.safety.reason)


def test_over_tension_trips_torque_off() -> None:
    engine, snaps, events = _engine(exercise=Q1_FAST)
    engine.submit({"op": "set_params", "params": {"tension_trip_n": 12.0}})
    engine.submit({"op": "start"})
    engine.run(2.0)
    tripped = [i for i, s in enumerate(snaps) if not s.safety.ok]
    assert tripped, "the q1 stroke needs more than 12 N in shoulder_4"
    first = snaps[tripped[0]]
    assert "tension of cable" in (first.safety.reason or "")
    assert re.search(r"beyond limit 12\.0+ N", first.safety.reason or "")
    assert first.safety.category == "torque_off"
    assert max(_commanded(first)) == 0.0, "zero from the tripping tick"
    before = snaps[tripped[0] - 1]
    assert before.safety.ok and max(_commanded(before)) > 10.0, "the filtered load cell crossed"
    event = _trip_event(events)
    assert event.data["reason"] == first.safety.reason and snaps[-1].run_state == "paused"


def test_a_slack_cable_is_reported_not_tripped() -> None:
    # A winch reeling at 3 cm/s cannot keep up with a 1 s stroke: cables go slack.
    device = Cable4(reel_speed_m_s=0.03)
    engine, snaps, _ = _engine(device, Q1_FAST)
    engine.submit({"op": "start"})
    engine.run(2.0)
    slack = [s for s in snaps if s.signals["slack_cables"] > 0]
    assert slack, "a slack cable must be reported"
    assert snaps[-1].signals["slack_count"] > 0
    assert all(s.safety.ok for s in snaps), "slack is reported, not tripped"
    assert all(min(_commanded(s)) >= 2.0 for s in slack), "its drive keeps pulling"
    extra = device.status_extra()
    assert isinstance(extra["slack_cables"], list)


def _hold_pose(engine: Engine, q_deg: list[float], ticks: int) -> list[Snapshot]:
    """Hold the arm in a pose against the drives for ``ticks`` (an external push or a jam)."""
    device = engine.device
    assert isinstance(device, Cable4)
    out = []
    for _ in range(ticks):
        device.data.qpos[list(device.ids.qpos)] = np.radians(q_deg)
        device.data.qvel[:] = 0.0
        mujoco.mj_forward(device.model, device.data)
        out.append(engine.tick())
    return out


def test_a_measured_joint_outside_table_ii_trips() -> None:
    engine, _, events = _engine(exercise={"segment": "q2", "stroke_s": 1.0})
    engine.submit({"op": "start"})
    engine.run(1.5)  # at the end of the abduction stroke, q2 = -43 deg
    snaps = _hold_pose(engine, [0.0, -50.0, 0.0, 0.0], 15)
    tripped = [s for s in snaps if not s.safety.ok]
    assert tripped and len(tripped) >= len(snaps) - 11, "within one IMU period"
    reason = tripped[0].safety.reason or ""
    assert "outside Table II" in reason and "q2" in reason and "[-45, 45]" in reason
    assert max(_commanded(tripped[0])) == 0.0
    event = _trip_event(events)
    assert (event.data["category"], event.data["reason"]) == ("torque_off", reason)


def test_a_measured_pose_outside_the_closure_workspace_trips() -> None:
    corner = {"waypoints_deg": [[0, 0, 0, 0], [-45, -20, 0, 0]], "durations_s": [1.0]}
    engine, _, events = _engine(exercise=corner)
    engine.submit({"op": "start"})
    engine.run(1.6)  # at rest in the corner, inside the workspace
    assert engine.supervisor.status.ok
    snaps = _hold_pose(engine, [-48.0, -28.0, 0.0, 0.0], 60)
    tripped = [s for s in snaps if not s.safety.ok]
    assert tripped, "three IMU samples outside the closure workspace trip"
    assert len(tripped) <= len(snaps) - 20, "one sample at the boundary does not"
    reason = tripped[0].safety.reason or ""
    assert "force-closure workspace (shoulder cables lose force closure" in reason
    assert max(_commanded(tripped[0])) == 0.0
    assert _trip_event(events).data["reason"] == reason


def test_nan_load_cell_trips_the_engine_guard() -> None:
    engine, _, events = _engine(exercise=Q1_FAST)
    engine.submit({"op": "start"})
    engine.run(0.3)
    engine.device.inject_fault("load_cell_nan", "shoulder_2")  # type: ignore[attr-defined]
    snap = engine.tick()
    assert snap.safety.state == "tripped"
    assert "non-finite tension of cable shoulder_2" in (snap.safety.reason or "")
    assert max(_commanded(snap)) == 0.0
    assert _trip_event(events).data["reason"] == snap.safety.reason


def test_nan_encoder_never_reaches_a_drive() -> None:
    engine, _, events = _engine(exercise=Q1_FAST)
    engine.submit({"op": "start"})
    engine.run(0.3)
    engine.device.inject_fault("encoder_nan", "elbow_flexor")  # type: ignore[attr-defined]
    snap = engine.tick()
    assert snap.safety.state == "tripped" and "non-finite command" in (snap.safety.reason or "")
    assert max(_commanded(snap)) == 0.0
    assert _trip_event(events).data["reason"] == snap.safety.reason


def test_a_late_tick_trips() -> None:
    engine, _, events = _engine(exercise=Q1_FAST)
    engine.submit({"op": "start"})
    engine.run(0.3)
    assert engine.tick(late_s=0.005).safety.ok, "the 10 ms deadline is not 5 ms"
    snap = engine.tick(late_s=0.02)
    assert snap.safety.state == "tripped" and "late" in (snap.safety.reason or "")
    assert max(_commanded(snap)) == 0.0
    assert "deadline 10.0 ms" in _trip_event(events).data["reason"]


def test_an_infeasible_qp_is_a_reported_fault_not_an_exception() -> None:
    # A heavy arm swung 45 deg in half a second: its inverse-dynamics load leaves the 2..60 N
    # set, though every pose's gravity load (what is checked before motion) is inside.
    heavy = Cable4(patient=PatientProfile(height_m=1.95, mass_kg=110.0, impairment=1.0))
    swing = {
        "waypoints_deg": [[0, 0, 0, 0], [45, 0, 0, 0], [0, 0, 0, 0]],
        "durations_s": [0.5, 0.5],
    }
    engine, snaps, _ = _engine(heavy, swing)
    engine.submit({"op": "start"})
    engine.run(1.6)
    faults = [s for s in snaps if s.signals["qp_fault"] == 1.0]
    assert faults, "the fast stroke must overload the QP somewhere"
    assert snaps[-1].signals["qp_fault_count"] == len(faults) or not snaps[-1].safety.ok
    for s in faults:
        assert min(_commanded(s)) >= 2.0 and max(_commanded(s)) <= 60.0
    assert engine.device.status_extra()["qp_fault"] is not None


def test_the_device_says_when_its_exercise_is_over() -> None:
    """A segment played once left the console 'running' for good, its idle time counted in
    the session; RAUPEX reported its end, the cable exoskeleton did not."""
    engine = Engine(make_device("cable4"), seed=0)
    assert engine.submit(
        {"op": "select_exercise", "exercise": {"segment": "q1", "stroke_s": 1.0}}
    ).ok
    assert engine.submit({"op": "start"}).ok
    snaps = [engine.tick() for _ in range(3000)]
    device = engine.device
    assert isinstance(device, Cable4)
    duration = device.plan.duration_s  # of the selected segment, applied at tick 1
    ended = [s.signals["exercise_finished"] for s in snaps]
    first = ended.index(1.0)
    assert snaps[first].signals["exercise_time_s"] >= duration
    assert snaps[first - 1].signals["exercise_time_s"] < duration
    assert all(v == 0.0 for v in ended[:first]) and all(v == 1.0 for v in ended[first:])
    resting = Engine(make_device("cable4"), seed=0)
    assert resting.submit({"op": "select_exercise", "exercise": {"kind": "rest"}}).ok
    assert resting.submit({"op": "start"}).ok
    assert all(resting.tick().signals["exercise_finished"] == 0.0 for _ in range(1500))
