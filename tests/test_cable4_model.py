"""MuJoCo model of the 4-DOF cable exoskeleton against the pure kinematics and cable geometry."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from sim.anthropometry import Person
from sim.control.cable4_cables import cable_jacobian, cable_lengths
from sim.control.cable4_controller import Cable4Controller, CableMeasurement, JointReference
from sim.control.cable4_kinematics import TABLE_II, forward_kinematics, inverse_dynamics
from sim.control.cable4_trajectory import CubicPath
from sim.devices.cable4_model import (
    ACTUATOR_NAMES,
    JOINT_NAMES,
    TENDON_NAMES,
    Cable4Ids,
    Cable4ModelError,
    build_mjcf,
    compile_model,
    fit,
    tendon_jacobian,
)

ASSET = Path(__file__).resolve().parents[1] / "assets" / "cable4" / "cable4.xml"
RNG = np.random.default_rng(11)
FIT = fit()
MODEL = compile_model(FIT)
IDS = Cable4Ids.of(MODEL)


def random_q(n: int) -> np.ndarray:
    lo, hi = np.array(TABLE_II.lower_rad), np.array(TABLE_II.upper_rad)
    return lo + (hi - lo) * RNG.random((n, 4))


def at(q: np.ndarray, qd: np.ndarray | None = None) -> mujoco.MjData:
    data = mujoco.MjData(MODEL)
    data.qpos[list(IDS.qpos)] = q
    if qd is not None:
        data.qvel[list(IDS.dof)] = qd
    mujoco.mj_forward(MODEL, data)
    return data


def pose_in_base(data: mujoco.MjData, body: int) -> np.ndarray:
    r0 = data.xmat[IDS.base].reshape(3, 3)
    t = np.eye(4)
    t[:3, :3] = r0.T @ data.xmat[body].reshape(3, 3)
    t[:3, 3] = r0.T @ (data.xpos[body] - data.xpos[IDS.base])
    return t


def test_compiles_with_named_elements_and_table_ii_limits() -> None:
    assert (MODEL.nq, MODEL.nv, MODEL.ntendon, MODEL.nu) == (4, 4, 6, 6)
    for j, name in enumerate(JOINT_NAMES):
        jid = mujoco.mj_name2id(MODEL, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert MODEL.jnt_limited[jid]
        np.testing.assert_allclose(
            MODEL.jnt_range[jid], [TABLE_II.lower_rad[j], TABLE_II.upper_rad[j]]
        )
    for a, t in zip(ACTUATOR_NAMES, TENDON_NAMES, strict=True):
        aid = mujoco.mj_name2id(MODEL, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
        assert MODEL.actuator_trnid[aid, 0] == mujoco.mj_name2id(
            MODEL, mujoco.mjtObj.mjOBJ_TENDON, t
        )
        assert MODEL.actuator_gear[aid, 0] == -1.0
        np.testing.assert_allclose(MODEL.actuator_ctrlrange[aid], [0.0, 60.0])


def test_segment_masses_from_anthropometry() -> None:
    arm = FIT.arm
    assert MODEL.body_mass[IDS.upper_arm] == pytest.approx(arm.upper_arm.mass_kg)
    assert MODEL.body_mass[IDS.forearm] == pytest.approx(arm.forearm.mass_kg)
    assert MODEL.body_mass[IDS.hand] == pytest.approx(arm.hand.mass_kg)


def test_body_poses_match_forward_kinematics() -> None:
    for q in random_q(30):
        data = at(q)
        frames = forward_kinematics(q, FIT.dh)
        for body, frame in ((IDS.upper_arm, 3), (IDS.forearm, 4), (IDS.hand, 5)):
            np.testing.assert_allclose(pose_in_base(data, body), frames[frame - 1], atol=1e-12)


def test_tendon_lengths_and_jacobian_match_the_cable_geometry() -> None:
    for q in random_q(30):
        data = at(q)
        np.testing.assert_allclose(data.ten_length, cable_lengths(q, FIT.routing), atol=1e-12)
        ten_j = tendon_jacobian(MODEL, data)[:, list(IDS.dof)]
        np.testing.assert_allclose(ten_j, cable_jacobian(q, FIT.routing), atol=1e-12)
        np.testing.assert_allclose(
            data.sensordata[list(IDS.length_adr)], data.ten_length, atol=1e-15
        )


def test_inverse_dynamics_matches_mujoco_rne() -> None:
    for q in random_q(10):
        qd, qdd = RNG.normal(size=4), RNG.normal(size=4)
        data = at(q, qd)
        data.qacc[list(IDS.dof)] = qdd
        result = np.zeros(MODEL.nv)
        mujoco.mj_rne(MODEL, data, 1, result)
        np.testing.assert_allclose(
            result[list(IDS.dof)], inverse_dynamics(q, qd, qdd, FIT.dynamics), atol=1e-9
        )


def test_one_second_of_random_tensions_without_warnings_and_cables_only_pull() -> None:
    data = mujoco.MjData(MODEL)
    data.qpos[list(IDS.qpos)] = np.radians([10, -20, 10, 30])
    mujoco.mj_forward(MODEL, data)
    steps = round(1.0 / MODEL.opt.timestep)
    for k in range(steps):
        if k % 10 == 0:
            data.ctrl[list(IDS.actuator)] = RNG.uniform(
                -20.0, 80.0, size=6
            )  # includes "push" requests
        mujoco.mj_step(MODEL, data)
        force = data.actuator_force[list(IDS.actuator)]
        assert np.all(force >= 0.0) and np.all(force <= 60.0)
        ten_j = tendon_jacobian(MODEL, data)
        np.testing.assert_allclose(data.qfrc_actuator, -ten_j.T @ force, atol=1e-9)
    assert all(data.warning[i].number == 0 for i in range(len(data.warning)))
    assert np.all(np.isfinite(data.qpos))


def test_other_wearer_and_bad_parameters() -> None:
    small = fit(Person(1.55, 50.0, "female"))
    model = compile_model(small)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(
        data.ten_length, cable_lengths(np.zeros(4), small.routing), atol=1e-12
    )
    with pytest.raises(Cable4ModelError, match="joint_damping_nms_rad"):
        build_mjcf(FIT, joint_damping_nms_rad=-1.0)


def test_checked_in_asset_is_current() -> None:
    assert ASSET.read_text() == build_mjcf()


def test_closed_loop_tracks_an_abduction_stroke() -> None:
    ctrl = Cable4Controller(FIT.routing, FIT.dynamics)
    path = CubicPath(np.radians([[0, 0, 10, 20], [0, -20, 10, 20]]), [1.0])
    data = mujoco.MjData(MODEL)
    data.qpos[list(IDS.qpos)] = path.position(0.0)
    mujoco.mj_forward(MODEL, data)
    worst = 0.0
    while data.time < path.duration_s:
        t = data.time
        ref = JointReference(path.position(t), path.velocity(t), path.acceleration(t))
        meas = CableMeasurement(
            data.sensordata[list(IDS.length_adr)], data.sensordata[list(IDS.velocity_adr)]
        )
        cmd = ctrl.compute(ref, meas)
        assert cmd.feedforward.feasible
        data.ctrl[list(IDS.actuator)] = cmd.tensions_n
        for _ in range(2):  # 500 Hz control
            mujoco.mj_step(MODEL, data)
        worst = max(
            worst, float(np.max(np.abs(data.qpos[list(IDS.qpos)] - path.position(data.time))))
        )
    assert np.degrees(worst) < 1.0
    assert all(data.warning[i].number == 0 for i in range(len(data.warning)))
