"""The simulated RAUPEX wearer's model of the passive mode (the weight it leaves them, the
inertia they drive through it, the effort held short of a target) and the range walls."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sim.control.raupex_impedance import ParamError, RangeWalls
from sim.devices.raupex_wearer import (
    ArmDynamics,
    ImpedanceCoupling,
    TargetHoldEffort,
    make_volition,
    measured_arm,
    volitional_torque,
)
from sim.patient import ComputedTorqueVolition, MotorControl, PatientProfile

CUFF = np.array([[420.0, 115.0], [115.0, 40.0]])  # about the model's K_c [N m/rad]
STIFFNESS = np.array([30.0, 25.0])  # impedance K [N m/rad]


def _coupling(force_kp: float) -> ImpedanceCoupling:
    return ImpedanceCoupling.of(
        (CUFF[0, 0], CUFF[0, 1], CUFF[1, 1]), (STIFFNESS[0], STIFFNESS[1]), force_kp
    )


@pytest.mark.parametrize("force_kp", [0.2, 0.5, 0.8])
def test_the_weight_share_is_what_holding_a_posture_in_passive_mode_takes(force_kp: float) -> None:
    # Statics of the impedance law (raupex_impedance.py): the robot settles at
    # Delta theta = -(r K + K_c)^-1 G_O, r = k_p / (1 - k_p), and the wearer's arm then needs
    # tau_w = G_O + K_c Delta theta of their own. The share must give exactly that.
    r = force_kp / (1.0 - force_kp)
    s11, s12, s21, s22 = _coupling(force_kp).weight_share
    share = np.array([[s11, s12], [s21, s22]])
    for gravity in (np.array([8.0, 2.5]), np.array([-3.0, 1.0]), np.array([0.5, -2.0])):
        deviation = -np.linalg.solve(r * np.diag(STIFFNESS) + CUFF, gravity)
        assert share @ gravity == pytest.approx(gravity + CUFF @ deviation, rel=1e-12)
    # The soft elbow cuff leaves the wearer far more of the forearm than the stiff shoulder.
    assert s22 > 3.0 * s11


def test_the_weight_share_ends_in_full_support_and_in_none() -> None:
    assert _coupling(0.0).weight_share == pytest.approx((0.0, 0.0, 0.0, 0.0))
    assert _coupling(1.0).weight_share == pytest.approx((1.0, 0.0, 0.0, 1.0), abs=1e-12)


@pytest.mark.parametrize("force_kp", [0.0, 0.5, 0.9])
def test_the_felt_inertia_is_what_the_coupled_robot_and_arm_answer_a_push_with(
    force_kp: float,
) -> None:
    # The linearised closed loop, solved as it stands for the accelerations a and the cuff
    # deflection d under a wearer torque tau (weight and velocity terms aside):
    #   robot: (M_R + k_p M_O) a = (k_p K + (1 - k_p) K_c) d
    #   arm:   M_O a = tau - K_c d
    # The wearer who drives M_felt a = tau gets the acceleration they plan.
    arm = np.array([[0.30, 0.10], [0.10, 0.06]])
    worn = np.array([[0.95, 0.22], [0.22, 0.14]])
    robot = worn - arm
    pull = force_kp * np.diag(STIFFNESS) + (1.0 - force_kp) * CUFF
    system = np.block([[robot + force_kp * arm, -pull], [arm, CUFF]])
    f11, f12, f21, f22 = _coupling(force_kp).felt_inertia(
        (arm[0, 0], arm[0, 1], arm[1, 1]), (worn[0, 0], worn[0, 1], worn[1, 1])
    )
    felt = np.array([[f11, f12], [f21, f22]])
    for tau in (np.array([1.0, 0.0]), np.array([0.0, 1.0]), np.array([2.0, -0.7])):
        accel = np.linalg.solve(system, np.concatenate([np.zeros(2), tau]))[:2]
        assert felt @ accel == pytest.approx(tau, rel=1e-9)
    if force_kp == 0.0:
        assert felt == pytest.approx(worn)  # transparent: robot and arm as they are
    if force_kp == 0.5:
        # The shoulder's cuffs are stiff against K: it feels about (M_R + M_O) / (1 - k_p).
        # The soft elbow cuff passes the push on, and the elbow feels much less than that.
        assert f11 == pytest.approx(worn[0, 0] / (1.0 - force_kp), rel=0.1)
        assert f22 < 0.75 * worn[1, 1] / (1.0 - force_kp)


def test_the_held_effort_grows_only_while_holding_and_lets_go_when_the_plan_moves() -> None:
    volition = make_volition(
        ArmDynamics.of(measured_arm(PatientProfile())), 0.0, 0.001, np.random.default_rng(1)
    )
    hold = TargetHoldEffort(volition)
    for _ in range(1000):  # 1 s held 0.5 N m short: the law's 1 s adaptation time
        hold.step((0.5, -0.2), True, 0.001)
    assert hold.effort_nm == pytest.approx((0.5, -0.2), rel=1e-9)
    for _ in range(200):  # the plan moves on: released with 0.2 s
        hold.step((0.5, -0.2), False, 0.001)
    assert hold.effort_nm == pytest.approx((0.5 / math.e, -0.2 / math.e), rel=1e-6)
    for _ in range(100_000):  # never beyond the wearer's strength
        hold.step((5.0, 0.0), True, 0.001)
    assert hold.effort_nm[0] == pytest.approx(volition.strength_nm)


def test_the_passive_torque_is_the_felt_inertia_times_the_plan_plus_the_weight_share() -> None:
    # Held at their plan (no feedback error) with a steady planned acceleration, the wearer's
    # torque is gain (M_felt a + S G_O), gain = capacity (1 + model error): the feed-forward
    # rows and columns as the coupling gives them (K_1 != K_2 makes S non-symmetric too).
    arm = ArmDynamics.of(measured_arm(PatientProfile()))
    worn = dataclasses.replace(
        arm,
        alpha=arm.alpha + 0.6,
        beta=arm.beta + 0.1,
        gamma=arm.gamma + 0.08,
        delta=arm.delta + 0.09,
    )
    params = MotorControl(learns_velocity_loads=False, noise_nm=0.0, signal_noise_fraction=0.0)
    volition = ComputedTorqueVolition(
        2, 0.2, 0.001, np.random.default_rng(3), params, noise_inertia_kgm2=arm.delta
    )
    theta, accel = (1.1, 0.7), (0.8, -1.5)
    volition.reset(theta)
    coupling = _coupling(0.5)
    for _ in range(2000):
        tau = volitional_torque(
            volition, arm, worn, theta, (0.0, 0.0), theta, (0.0, 0.0), accel, 1.0, coupling
        )
    f11, f12, f21, f22 = coupling.felt_inertia(
        arm.mass_matrix(theta[1]), worn.mass_matrix(theta[1])
    )
    s11, s12, s21, s22 = coupling.weight_share
    gravity = np.array(arm.gravity(*theta))
    gain = volition.capacity * (1.0 + params.internal_model_error)
    expected = gain * (
        np.array([[f11, f12], [f21, f22]]) @ accel + np.array([[s11, s12], [s21, s22]]) @ gravity
    )
    assert tau == pytest.approx(expected, rel=1e-6)


def test_a_range_wall_pushes_back_beyond_it_and_brakes_only_outwards() -> None:
    walls = RangeWalls((math.radians(-25.0), None), (math.radians(130.0), math.radians(130.0)))
    inside = math.radians(100.0)
    assert walls.torque(0, inside, 3.0) == 0.0 and walls.torque(1, math.radians(-40.0), -3.0) == 0.0
    beyond = math.radians(132.0)  # 2 deg in: the full damping
    spring = -500.0 * math.radians(2.0)
    assert walls.torque(0, beyond, 0.0) == pytest.approx(spring)
    assert walls.torque(0, beyond, 1.0) == pytest.approx(spring - 20.0)  # moving on out: braked
    assert walls.torque(0, beyond, -1.0) == pytest.approx(spring)  # leaving: not braked
    below = math.radians(-27.0)
    assert walls.torque(0, below, -1.0) == pytest.approx(500.0 * math.radians(2.0) + 20.0)
    # The damping grows over the first 0.5 deg: no step as the wall is crossed.
    assert walls.torque(0, math.radians(130.25), 1.0) == pytest.approx(
        -500.0 * math.radians(0.25) - 10.0
    )
    with pytest.raises(ParamError, match="lower wall"):
        RangeWalls((1.0, None), (0.5, None))
    with pytest.raises(ParamError, match="damping_nms"):
        RangeWalls((None, None), (None, None), damping_nms=-1.0)


def test_the_arms_joint_torques_are_eq_1_to_4_of_its_own_chain() -> None:
    # The scalar arm model against the chain of eq. 2-4 built from the same segments (the
    # paper's M, C and G, tested against MuJoCo in test_raupex_dynamics), at random states.
    from sim.control.raupex_dynamics import ChainParams, MassProps, combine, inverse_dynamics

    segments = measured_arm(PatientProfile())
    ua, fa, hd = segments.upper_arm, segments.forearm, segments.hand
    chain = ChainParams(
        l1_m=ua.length_m,
        link1=MassProps(ua.mass_kg, ua.com_m, ua.inertia_kgm2[1]),
        link2=combine(
            MassProps(fa.mass_kg, fa.com_m, fa.inertia_kgm2[1]),
            MassProps(hd.mass_kg, fa.length_m + hd.com_m, hd.inertia_kgm2[1]),
        ),
    )
    arm = ArmDynamics.of(segments)
    rng = np.random.default_rng(5)
    theta, rate, accel = (rng.uniform(-2.0, 2.0, (2, 50)) for _ in range(3))
    tau1, tau2 = arm.joint_torques(theta, rate, accel)
    expected = np.array(
        [inverse_dynamics(theta[:, i], rate[:, i], accel[:, i], chain) for i in range(50)]
    )
    np.testing.assert_allclose(np.stack([tau1, tau2], axis=1), expected, rtol=1e-9, atol=1e-9)
    # Held still, only the weight remains.
    still = arm.joint_torques((0.7, 0.4), (0.0, 0.0), (0.0, 0.0))
    assert still == pytest.approx(arm.gravity(0.7, 0.4))
