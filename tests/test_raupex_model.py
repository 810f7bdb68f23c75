"""RAUPEX MuJoCo model: compiles, steps cleanly, and agrees with eq. 2-4 and the cuff Jacobian."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from sim.anthropometry import Arm, Person, arm_of
from sim.control import raupex_dynamics as rd
from sim.devices import raupex_model as rm
from sim.devices.raupex_wearer import ArmDynamics

MALE = arm_of(Person(1.75, 75.0, "male"))
FEMALE = arm_of(Person(1.60, 58.0, "female"))


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    i = mujoco.mj_name2id(model, kind, name)
    assert i >= 0, name
    return i


def _qadr(model: mujoco.MjModel, joint: str) -> int:
    return int(model.jnt_qposadr[_id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)])


def _sensor(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> np.ndarray:
    i = _id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)
    adr, dim = model.sensor_adr[i], model.sensor_dim[i]
    return data.sensordata[adr : adr + dim].copy()


def _warnings(data: mujoco.MjData) -> list[int]:
    return [int(w.number) for w in data.warning]


@pytest.mark.parametrize("attachment", rm.ATTACHMENTS)
@pytest.mark.parametrize("passive_joints", [True, False])
@pytest.mark.parametrize(("arm", "lengths"), [(MALE, (0.290, 0.270)), (FEMALE, (0.250, 0.220))])
def test_compiles_and_names_resolve(
    attachment: rm.Attachment, passive_joints: bool, arm: Arm, lengths: tuple[float, float]
) -> None:
    spec = rm.RaupexModelSpec(*lengths, attachment=attachment, passive_joints=passive_joints)
    model = rm.compile_model(spec, arm)
    for j in rm.ACTUATED_JOINTS:
        _id(model, mujoco.mjtObj.mjOBJ_JOINT, j)
    for a in rm.ACTUATORS:
        _id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
    for s in (*rm.ENCODER_SENSORS, *rm.VELOCITY_SENSORS, *rm.TORQUE_SENSORS):
        _id(model, mujoco.mjtObj.mjOBJ_SENSOR, s)
    if passive_joints:
        for j in rm.PASSIVE_JOINTS:
            _id(model, mujoco.mjtObj.mjOBJ_JOINT, j)
    if attachment == "cuffs":
        for s in (
            *rm.CUFF_DEFORMATION_SENSORS,
            *rm.WEARER_ANGLE_SENSORS,
            *rm.INCLINOMETER_AXIS_SENSORS,
        ):
            _id(model, mujoco.mjtObj.mjOBJ_SENSOR, s)
        for t in rm.CUFF_TENDONS:
            _id(model, mujoco.mjtObj.mjOBJ_TENDON, t)
        assert model.nu == (5 if passive_joints else 4)
    else:
        assert model.nu == 2


def test_joint_ranges_limits_and_drive_train_follow_table_2():
    model = rm.compile_model(rm.RaupexModelSpec(), MALE)
    ranges = {
        rm.SHOULDER_JOINT: (-30.0, 135.0),
        rm.ELBOW_JOINT: (0.0, 135.0),
        rm.ABDUCTION_JOINT: (-5.0, 90.0),
        rm.WRIST_JOINT: (-45.0, 45.0),
    }
    for joint, (lo, hi) in ranges.items():
        j = _id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)
        assert model.jnt_limited[j] == 1
        assert np.degrees(model.jnt_range[j]) == pytest.approx([lo, hi])
    for act, limit in zip(rm.ACTUATORS, (44.8, 32.5), strict=True):
        a = _id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, act)
        assert model.actuator_ctrlrange[a] == pytest.approx([-limit, limit])
        assert model.actuator_forcerange[a] == pytest.approx([-limit, limit])
    fric = rm.robot_friction_params()
    for k, joint in enumerate(rm.ACTUATED_JOINTS):
        dof = model.jnt_dofadr[_id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)]
        # Reflected rotor inertia J N^2 with N = 40 * 1.75 (shoulder), 40 * 1.27 (elbow).
        assert model.dof_armature[dof] == pytest.approx(
            rm.ROTOR_INERTIA_KGM2 * (70.0, 32.5 / 0.64)[k] ** 2
        )
        assert model.dof_damping[dof] == pytest.approx(fric.viscous_robot_nms[k])
        assert model.dof_frictionloss[dof] == pytest.approx(fric.coulomb_robot_nm[k])


def test_one_second_of_random_torques_without_warnings():
    spec = rm.RaupexModelSpec(0.29, 0.27)
    model = rm.compile_model(spec, FEMALE)  # robot links longer than the wearer's: misaligned cuffs
    data = mujoco.MjData(model)
    rng = np.random.default_rng(11)
    lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    for k in range(round(1.0 / model.opt.timestep)):
        if k % 20 == 0:
            data.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(model, data)
    assert not any(_warnings(data))
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    moved = np.abs(data.qpos[[_qadr(model, j) for j in rm.ACTUATED_JOINTS]])
    assert moved.max() > 0.1  # the torques did something


def _chain_dofs(model):
    return list(rm.actuated_dof_indices(model))


@pytest.mark.parametrize("attachment", ["none", "rigid"])
def test_mass_matrix_gravity_and_coriolis_match_eq_2_to_4(attachment):
    spec = rm.RaupexModelSpec(0.275, 0.255, attachment=attachment, passive_joints=False)
    model = rm.compile_model(spec, MALE)
    data = mujoco.MjData(model)
    chain = (
        rm.robot_chain_params(spec)
        if attachment == "none"
        else rm.combined_chain_params(spec, MALE)
    )
    assert model.nv == 2
    rng = np.random.default_rng(5)
    lo, hi = np.radians(rd.SHOULDER_FLEXION_RANGE_DEG), np.radians(rd.ELBOW_FLEXION_RANGE_DEG)
    full = np.zeros((2, 2))
    for _ in range(20):
        q = np.array([rng.uniform(*lo), rng.uniform(*hi)])
        data.qpos[:] = q
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, full)
        assert full == pytest.approx(rd.mass_matrix(q, chain), rel=1e-6, abs=1e-9)
        assert data.qfrc_bias == pytest.approx(rd.gravity_torque(q, chain), rel=1e-6, abs=1e-8)
        dq = rng.uniform(-3.0, 3.0, 2)
        data.qvel[:] = dq
        mujoco.mj_forward(model, data)
        coriolis = data.qfrc_bias - rd.gravity_torque(q, chain)
        assert coriolis == pytest.approx(rd.coriolis_matrix(q, dq, chain) @ dq, rel=1e-6, abs=1e-8)


def test_full_model_restricted_to_actuated_dofs_matches_chain():
    spec = rm.RaupexModelSpec(attachment="none", passive_joints=True)
    model = rm.compile_model(spec)
    data = mujoco.MjData(model)
    chain = rm.robot_chain_params(spec)
    dofs = _chain_dofs(model)
    full = np.zeros((model.nv, model.nv))
    rng = np.random.default_rng(8)
    for _ in range(10):
        q = np.radians([rng.uniform(-30, 135), rng.uniform(0, 135)])
        data.qpos[:] = 0.0  # passive abduction and wrist at 0
        data.qpos[[_qadr(model, j) for j in rm.ACTUATED_JOINTS]] = q
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, full)
        assert full[np.ix_(dofs, dofs)] == pytest.approx(rd.mass_matrix(q, chain), rel=1e-6)
        assert data.qfrc_bias[dofs] == pytest.approx(
            rd.gravity_torque(q, chain), rel=1e-6, abs=1e-8
        )


def test_cuff_deformation_sensors_give_the_cuff_torque_on_the_robot():
    spec = rm.RaupexModelSpec(0.29, 0.25)  # misaligned with the wearer on purpose
    model = rm.compile_model(spec, MALE)
    data = mujoco.MjData(model)
    dofs = _chain_dofs(model)
    rng = np.random.default_rng(2)
    for _ in range(10):
        data.qpos[:] = 0.0
        q_r = np.radians([rng.uniform(-20, 120), rng.uniform(5, 120)])
        q_o = q_r + np.radians(rng.uniform(-8, 8, 2))
        data.qpos[[_qadr(model, j) for j in rm.ACTUATED_JOINTS]] = q_r
        data.qpos[[_qadr(model, j) for j in rm.WEARER_FLEXION_JOINTS]] = q_o
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        deformation = np.array([_sensor(model, data, s) for s in rm.CUFF_DEFORMATION_SENSORS])
        assert deformation[:, 1] == pytest.approx([0.0, 0.0], abs=1e-12)  # planar: no lateral part
        f = rm.tifs_force_n(deformation, spec)
        tau = rd.cuff_interaction_torque(q_r, f, rm.cuff_geometry(spec))
        assert tau == pytest.approx(data.qfrc_spring[dofs], rel=1e-6, abs=1e-9)
        assert np.abs(tau).max() > 0.1


def test_cuff_joint_stiffness_is_the_models_spring_stiffness_in_joint_space():
    # The wearer's weight share in passive mode is derived from K_c; it must be the stiffness
    # the model's cuff springs actually have: d(robot cuff torque) / d(operator-robot deviation).
    spec = rm.RaupexModelSpec(*rm.fitted_link_lengths(MALE), cuff_stiffness_n_m=3000.0)
    model = rm.compile_model(spec, MALE)
    data = mujoco.MjData(model)
    dofs = _chain_dofs(model)
    step = 1e-5
    for q_r in np.radians([[0.0, 0.0], [60.0, 30.0], [110.0, 90.0], [-20.0, 130.0]]):
        measured = np.zeros((2, 2))
        for j in range(2):
            data.qpos[:] = 0.0
            data.qpos[[_qadr(model, n) for n in rm.ACTUATED_JOINTS]] = q_r
            data.qpos[[_qadr(model, n) for n in rm.WEARER_FLEXION_JOINTS]] = (
                q_r + step * np.eye(2)[j]
            )
            mujoco.mj_forward(model, data)
            measured[:, j] = data.qfrc_spring[dofs] / step
        k11, k12, k22 = rd.cuff_joint_stiffness(q_r[1], rm.cuff_geometry(spec), 3000.0)
        assert measured == pytest.approx(np.array([[k11, k12], [k12, k22]]), rel=1e-3, abs=1e-3)


@pytest.mark.parametrize("holding", [(0.0, 0.0), (30.0, 5.0)])
def test_the_static_cuff_deviation_balances_the_arms_weight_in_the_model(holding):
    # The protocols split AE into this static sag and the rest; it must be the deviation at
    # which the model's cuff springs (plus the holding stiffness H) carry the arm's weight:
    # with the robot at q_R and the arm at q_R + Delta theta, the arm's gravity, its cuff torque
    # and -H Delta theta (what the impedance law adds in passive mode) sum to nothing.
    spec = rm.RaupexModelSpec(*rm.fitted_link_lengths(MALE), passive_joints=False)
    model = rm.compile_model(spec, MALE)
    data = mujoco.MjData(model)
    wearer_dofs = [
        int(model.jnt_dofadr[_id(model, mujoco.mjtObj.mjOBJ_JOINT, n)])
        for n in rm.WEARER_FLEXION_JOINTS
    ]
    arm = ArmDynamics.of(MALE)
    for q_r in np.radians([[40.0, 10.0], [90.0, 0.0], [110.0, 90.0], [20.0, 120.0]]):
        gravity = arm.gravity(*q_r)
        sag = np.array(
            rd.static_cuff_deviation(
                gravity, rd.cuff_joint_stiffness(q_r[1], rm.cuff_geometry(spec), 2000.0), holding
            )
        )
        data.qpos[:] = 0.0
        data.qvel[:] = 0.0
        data.qpos[[_qadr(model, n) for n in rm.ACTUATED_JOINTS]] = q_r
        data.qpos[[_qadr(model, n) for n in rm.WEARER_FLEXION_JOINTS]] = q_r + sag
        mujoco.mj_forward(model, data)
        on_arm = data.qfrc_spring[wearer_dofs] - data.qfrc_bias[wearer_dofs]
        residual = on_arm - np.asarray(holding) * sag
        # Linearised at q_R, so a few per cent of the weight at a 2-5 deg deflection.
        assert np.abs(residual).max() < 0.05 * np.abs(gravity).max(), (np.degrees(q_r), residual)
        assert np.abs(sag).max() > math.radians(0.3)  # a sag that matters, not a vacuous zero


def test_the_static_cuff_deviation_refuses_a_stiffness_that_holds_nothing():
    with pytest.raises(rd.RaupexDynamicsError, match="positive definite"):
        rd.static_cuff_deviation((1.0, 1.0), (100.0, 50.0, 20.0))  # det < 0


def test_cuffs_are_relaxed_at_qpos0_and_inclinometer_axes():
    model = rm.compile_model(rm.RaupexModelSpec(0.25, 0.22), MALE)  # links shorter than the arm
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for s in rm.CUFF_DEFORMATION_SENSORS:
        assert _sensor(model, data, s) == pytest.approx(np.zeros(3), abs=1e-12)
    data.qpos[[_qadr(model, j) for j in rm.WEARER_FLEXION_JOINTS]] = [0.7, 0.9]
    mujoco.mj_forward(model, data)
    phi = [rm.inclination_from_axis(_sensor(model, data, s)) for s in rm.INCLINOMETER_AXIS_SENSORS]
    assert phi == pytest.approx(rd.segment_angles_from_joints([0.7, 0.9]))
    assert _sensor(model, data, rm.WEARER_ANGLE_SENSORS[1]) == pytest.approx([0.9])


def test_spec_validation_and_fitting():
    with pytest.raises(
        rm.RaupexModelError, match=r"upper_arm_link_m must be within 0\.25\.\.0\.29"
    ):
        rm.RaupexModelSpec(upper_arm_link_m=0.30)
    # Table 2's sliders: every end of both ranges is accepted, a millimetre beyond is not.
    for upper, fore in ((0.25, 0.22), (0.29, 0.27)):
        rm.RaupexModelSpec(upper_arm_link_m=upper, forearm_link_m=fore)
    for name, value in (
        ("upper_arm_link_m", 0.249),
        ("forearm_link_m", 0.219),
        ("forearm_link_m", 0.271),
    ):
        with pytest.raises(rm.RaupexModelError, match=rf"{name} must be within"):
            rm.RaupexModelSpec(**{name: value})  # type: ignore[arg-type]  # any field by name
    with pytest.raises(rm.RaupexModelError, match="attachment"):
        rm.RaupexModelSpec(attachment="glued")  # type: ignore[arg-type]  # not an attachment
    with pytest.raises(rm.RaupexModelError, match="needs the wearer"):
        rm.build_mjcf(rm.RaupexModelSpec())
    assert rm.fitted_link_lengths(MALE) == pytest.approx((MALE.upper_arm.length_m, 0.27))
    small = arm_of(Person(1.50, 50.0, "female"))  # upper arm about 0.24 m
    assert rm.fitted_link_lengths(small) == pytest.approx((0.25, small.forearm.length_m))
    assert math.isclose(rm.RaupexModelSpec().upper_cuff_m, 0.55 * 0.27)
