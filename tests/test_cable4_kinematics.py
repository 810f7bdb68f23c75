"""Kinematics, cable geometry and trajectories of the 4-DOF cable exoskeleton (paper 002)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.anthropometry import Person, arm_of
from sim.control.cable4_cables import (
    CABLE_NAMES,
    ELBOW_CABLES,
    SHOULDER_CABLES,
    Cable,
    CableRouting,
    RoutingDesign,
    RoutingError,
    cable_jacobian,
    cable_lengths,
    cuff_jacobian,
    default_routing,
    moment_structure_matrix,
    positive_spanning,
    shoulder_structure_matrix,
)
from sim.control.cable4_kinematics import (
    TABLE_II,
    ArmDynamics,
    Cable4KinematicsError,
    DHParameters,
    RangeOfMotion,
    arm_loads,
    check_trajectory,
    dh_transform,
    forward_kinematics,
    gravity_shoulder_moment,
    gravity_torque,
    inverse_dynamics,
    potential_energy,
)
from sim.control.cable4_trajectory import (
    EXPERIMENT_STROKE_S,
    PAPER_SEGMENTS,
    CubicPath,
    CubicSegment,
    TrajectoryError,
    experiment_path,
)

L1, L2 = 0.30, 0.35
DH = DHParameters(L1, L2)
RNG = np.random.default_rng(7)


def random_q(n: int) -> np.ndarray:
    lo, hi = np.array(TABLE_II.lower_rad), np.array(TABLE_II.upper_rad)
    return lo + (hi - lo) * RNG.random((n, 4))


# -- DH and forward kinematics ----------------------------------------------------------------


def test_dh_transform_matches_eq2_by_hand() -> None:
    t = dh_transform(0.3, -math.pi / 2, 0.0, math.pi / 2)
    expected = np.array([[0, -1, 0, 0.3], [0, 0, 1, 0], [-1, 0, 0, 0], [0, 0, 0, 1]])
    np.testing.assert_allclose(t, expected, atol=1e-15)
    t = dh_transform(0.0, 0.0, 0.2, 0.0)
    np.testing.assert_allclose(t[:3, 3], [0.0, 0.0, 0.2])


def test_zero_pose_arm_hangs_along_x0() -> None:
    frames = forward_kinematics(np.zeros(4), DH)
    assert len(frames) == 5
    np.testing.assert_allclose(frames[3][:3, 3], [L1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(frames[4][:3, 3], [L1 + L2, 0, 0], atol=1e-15)
    np.testing.assert_allclose(frames[2][:3, :3], np.eye(3), atol=1e-15)


@pytest.mark.parametrize(
    ("q_deg", "elbow", "grip"),
    [
        ((90, 0, 0, 0), (0, L1, 0), (0, L1 + L2, 0)),  # flexion: arm forward (+y0)
        ((0, -90, 0, 0), (0, 0, L1), (0, 0, L1 + L2)),  # abduction: arm lateral (+z0)
        ((0, 0, 0, 90), (L1, 0, 0), (L1, 0, -L2)),  # elbow flexion: forearm medial (-z0)
        ((0, 0, 90, 0), (0, L1, 0), (0, L1 + L2, 0)),  # q3 about z3 = z0 at q2 = 0
    ],
)
def test_forward_kinematics_hand_computed(q_deg, elbow, grip) -> None:
    frames = forward_kinematics(np.radians(q_deg), DH)
    np.testing.assert_allclose(frames[3][:3, 3], elbow, atol=1e-12)
    np.testing.assert_allclose(frames[4][:3, 3], grip, atol=1e-12)


def test_shoulder_is_zyz_and_singular_at_q2_zero() -> None:
    def rz(a: float) -> np.ndarray:
        return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])

    def ry(a: float) -> np.ndarray:
        return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])

    q = np.array([0.3, -0.5, 0.2, 0.4])
    np.testing.assert_allclose(forward_kinematics(q, DH)[2][:3, :3], rz(0.3) @ ry(-0.5) @ rz(0.2))
    a = forward_kinematics(np.array([0.3, 0.0, 0.2, 0.4]), DH)[4]
    b = forward_kinematics(np.array([0.1, 0.0, 0.4, 0.4]), DH)[4]
    np.testing.assert_allclose(a, b, atol=1e-14)


def test_dh_parameters_validated_and_from_arm() -> None:
    with pytest.raises(Cable4KinematicsError, match="l1_m"):
        DHParameters(0.05, 0.3)
    with pytest.raises(Cable4KinematicsError, match="l2_m"):
        DHParameters(0.3, 0.9)
    arm = arm_of(Person(1.741, 73.0, "male"))
    dh = DHParameters.of_arm(arm)
    assert dh.l1_m == pytest.approx(0.2817)
    assert dh.l2_m == pytest.approx(0.2689 + 0.862 * 0.79 / 10.0)


def test_table_ii_in_degrees() -> None:
    np.testing.assert_allclose(np.degrees(TABLE_II.lower_rad), [-50, -45, 0, 0])
    np.testing.assert_allclose(np.degrees(TABLE_II.upper_rad), [50, 45, 45, 70])
    with pytest.raises(Cable4KinematicsError, match="lower_rad"):
        RangeOfMotion.from_degrees((0, 0, 0, 10), (1, 1, 1, 5))


# -- trajectory check ---------------------------------------------------------------------------


def test_check_trajectory_accepts_inside_and_names_first_violation() -> None:
    inside = np.radians([[0, 0, 0, 0], [-50, 45, 45, 70], [10, -10, 20, 30]])
    assert check_trajectory(inside) is None
    path = np.radians([[0, 0, 10, 0], [0, 0, 5, 0], [0, 0, -23, 0], [60, 0, -30, 0]])
    refusal = check_trajectory(path)
    assert refusal is not None
    assert (refusal.sample, refusal.joint) == (2, 2)
    assert refusal.value_deg == pytest.approx(-23.0)
    assert (refusal.lower_deg, refusal.upper_deg) == pytest.approx((0.0, 45.0))
    assert "q3" in str(refusal) and "-23.00 deg" in str(refusal) and "[0.0, 45.0]" in str(refusal)


def test_check_trajectory_consults_the_workspace_before_later_rom_samples() -> None:
    class RefuseBigFlexion:
        def refusal(self, q: np.ndarray) -> str | None:
            return "too far" if q[0] > math.radians(20) else None

    path = np.radians([[0, 0, 0, 0], [30, 0, 0, 0], [0, 0, 0, 90]])
    refusal = check_trajectory(path, workspace=RefuseBigFlexion())
    assert refusal is not None and refusal.sample == 1 and refusal.joint is None
    assert "too far" in refusal.message
    refusal = check_trajectory(
        np.radians([[0, 0, 0, 90], [30, 0, 0, 0]]), workspace=RefuseBigFlexion()
    )
    assert refusal is not None and refusal.sample == 0 and refusal.joint == 3


def test_check_trajectory_rejects_bad_shape_and_nan() -> None:
    with pytest.raises(Cable4KinematicsError, match="q_path"):
        check_trajectory(np.zeros((3, 3)))
    refusal = check_trajectory(np.array([[0, 0, 0, 0], [0, np.nan, 0, 0]]))
    assert refusal is not None and refusal.sample == 1


# -- gravity and inverse dynamics ---------------------------------------------------------------

ARM = ArmDynamics.of_arm(arm_of(Person(1.741, 73.0, "male")))


def test_gravity_zero_hanging_and_hand_computed_horizontal() -> None:
    np.testing.assert_allclose(gravity_torque(np.zeros(4), ARM), 0.0, atol=1e-12)
    # Arm straight forward (q1 = 90 deg): every CoM at distance d_b along y0, gravity along x0.
    moment = sum(
        b.mass_kg * 9.81 * b.com_m[0] + (b.mass_kg * 9.81 * ARM.dh.l1_m if b.frame == 4 else 0.0)
        for b in ARM.bodies
    )
    g = gravity_torque(np.radians([90, 0, 0, 0]), ARM)
    np.testing.assert_allclose(g, [moment, 0.0, moment, 0.0], atol=1e-9)


def test_gravity_is_gradient_of_potential_and_equals_static_inverse_dynamics() -> None:
    for q in random_q(20):
        h = 1e-6
        fd = np.array(
            [
                (potential_energy(q + h * e, ARM) - potential_energy(q - h * e, ARM)) / (2 * h)
                for e in np.eye(4)
            ]
        )
        np.testing.assert_allclose(gravity_torque(q, ARM), fd, atol=1e-7)
        np.testing.assert_allclose(
            inverse_dynamics(q, np.zeros(4), np.zeros(4), ARM), gravity_torque(q, ARM), atol=1e-12
        )


def test_inverse_dynamics_elbow_inertia_by_hand() -> None:
    forearm = [b for b in ARM.bodies if b.frame == 4]
    inertia = sum(b.mass_kg * b.com_m[0] ** 2 + b.inertia_kgm2[2] for b in forearm)
    tau = inverse_dynamics(np.zeros(4), np.zeros(4), np.array([0, 0, 0, 2.0]), ARM)
    assert tau[3] == pytest.approx(2.0 * inertia)


# -- cables ---------------------------------------------------------------------------------------

ROUTING = default_routing(ARM.dh)


def test_routing_validates_structure() -> None:
    c = ROUTING.cables
    with pytest.raises(RoutingError, match="named"):
        CableRouting(ROUTING.dh, c[:5])
    swapped = Cable(CABLE_NAMES[0], "upper_arm", c[0].exit_m, "forearm", c[0].anchor_m)
    with pytest.raises(RoutingError, match="base -> upper_arm"):
        CableRouting(ROUTING.dh, (swapped, *c[1:]))
    with pytest.raises(RoutingError, match="cuff_radius_m"):
        RoutingDesign(cuff_radius_m=0.5)


def test_cable_lengths_hand_computed_at_zero() -> None:
    lengths = cable_lengths(np.zeros(4), ROUTING)
    for i, c in enumerate(ROUTING.cables[SHOULDER_CABLES]):
        assert lengths[i] == pytest.approx(np.linalg.norm(np.subtract(c.anchor_m, c.exit_m)))
    # Elbow at q4 = 0: frame 4 = frame 3 turned by -90 deg about x, so (x, y, 0) -> (x, 0, -y).
    for i, c in zip((4, 5), ROUTING.cables[ELBOW_CABLES], strict=True):
        anchor_3 = (ARM.dh.l1_m + c.anchor_m[0], 0.0, -c.anchor_m[1])
        assert lengths[i] == pytest.approx(np.linalg.norm(np.subtract(anchor_3, c.exit_m)))


def test_cable_jacobian_matches_finite_differences_and_decouples() -> None:
    for q in random_q(25):
        jac = cable_jacobian(q, ROUTING)
        h = 1e-7
        fd = np.column_stack(
            [
                (cable_lengths(q + h * e, ROUTING) - cable_lengths(q - h * e, ROUTING)) / (2 * h)
                for e in np.eye(4)
            ]
        )
        np.testing.assert_allclose(jac, fd, atol=1e-8)
        np.testing.assert_allclose(jac[SHOULDER_CABLES, 3], 0.0, atol=1e-15)
        np.testing.assert_allclose(jac[ELBOW_CABLES, :3], 0.0, atol=1e-15)
        assert jac[4, 3] < 0.0 < jac[5, 3]  # flexor shortens, extensor lengthens with flexion


def test_joint_torque_is_moment_through_joint_axes() -> None:
    for q in random_q(10):
        frames = forward_kinematics(q, ROUTING.dh)
        axes = np.array([frames[i][:3, 2] for i in range(3)])
        w = moment_structure_matrix(q, ROUTING)
        np.testing.assert_allclose(shoulder_structure_matrix(q, ROUTING), axes @ w, atol=1e-12)


def test_positive_spanning_by_hand() -> None:
    closed = positive_spanning(np.array([[1.0, -1.0]]))
    assert closed.closed and closed.balance == pytest.approx(1.0)
    open_ = positive_spanning(np.array([[1.0, 2.0]]))
    assert not open_.closed
    tetra = np.array([[1, -1, 0, 0], [0, 0, 1, -1], [1, 1, -1, -1]], float)
    assert positive_spanning(tetra).closed
    assert positive_spanning(tetra[:, [0, 1, 2, 2]]).rank == 3  # duplicate column
    assert not positive_spanning(np.array([[1, 0, 0, 1], [0, 1, 0, 1], [0, 0, 1, 1]], float)).closed


def test_shoulder_matrix_loses_rank_only_at_q2_zero() -> None:
    q = np.radians([10, 0, 20, 30])
    assert np.linalg.matrix_rank(shoulder_structure_matrix(q, ROUTING), tol=1e-9) == 2
    assert np.linalg.matrix_rank(moment_structure_matrix(q, ROUTING), tol=1e-9) == 3


# -- trajectories -------------------------------------------------------------------------------


def test_cubic_segment_eq11_by_hand() -> None:
    seg = CubicSegment(math.radians(24), math.radians(-23), 2.0)
    dq = math.radians(-47)
    np.testing.assert_allclose(
        seg.coefficients()[:, 0], [math.radians(24), 0, 3 * dq / 4, -2 * dq / 8]
    )
    assert seg.position(0.0)[0] == pytest.approx(math.radians(24))
    assert seg.position(2.0)[0] == pytest.approx(math.radians(-23))
    assert seg.position(1.0)[0] == pytest.approx(math.radians(0.5))
    assert seg.velocity(0.0)[0] == 0.0 and seg.velocity(2.0)[0] == 0.0
    assert seg.velocity(1.0)[0] == pytest.approx(1.5 * dq / 2.0)
    assert seg.acceleration(0.0)[0] == pytest.approx(6 * dq / 4)
    assert seg.position(5.0)[0] == pytest.approx(math.radians(-23))
    with pytest.raises(TrajectoryError, match="t_f"):
        CubicSegment(0.0, 1.0, 0.0)


def test_cubic_velocity_and_acceleration_are_derivatives() -> None:
    seg = CubicSegment([0.1, -0.2], [0.5, 0.3], 1.7)
    for t in (0.2, 0.8, 1.5):
        h = 1e-6
        np.testing.assert_allclose(
            seg.velocity(t), (seg.position(t + h) - seg.position(t - h)) / (2 * h), atol=1e-8
        )
        np.testing.assert_allclose(
            seg.acceleration(t), (seg.velocity(t + h) - seg.velocity(t - h)) / (2 * h), atol=1e-6
        )


def test_experiment_segments_and_paths() -> None:
    assert [(s.joint, s.start_deg, s.end_deg) for s in PAPER_SEGMENTS] == [
        (0, 0.0, -28.0),
        (1, 0.0, -43.0),
        (2, 24.0, -23.0),
        (3, 0.0, -38.0),
    ]
    path = experiment_path(PAPER_SEGMENTS[1], repetitions=2)
    assert isinstance(path, CubicPath)
    assert path.duration_s == pytest.approx(4 * EXPERIMENT_STROKE_S)
    np.testing.assert_allclose(
        np.degrees(path.position(EXPERIMENT_STROKE_S)), [0, -43, 0, 0], atol=1e-12
    )
    np.testing.assert_allclose(path.position(2 * EXPERIMENT_STROKE_S), 0.0, atol=1e-12)
    peak = max(
        CubicSegment(math.radians(s.start_deg), math.radians(s.end_deg), s.stroke_s).peak_speed()[0]
        for s in PAPER_SEGMENTS
    )
    assert math.degrees(peak) <= 25.0
    # As printed, the q3 and q4 segments leave Table II.
    refused = []
    for seg in PAPER_SEGMENTS:
        _, q = experiment_path(seg).sample(0.01)
        refusal = check_trajectory(q)
        refused.append(None if refusal is None else refusal.joint)
    assert refused == [None, None, 2, 3]


def test_shoulder_moment_projects_onto_the_joint_torques() -> None:
    for q in random_q(10):
        qd, qdd = RNG.normal(size=4), RNG.normal(size=4)
        loads = arm_loads(q, qd, qdd, ARM)
        frames = forward_kinematics(q, ARM.dh)
        axes = np.array([frames[i][:3, 2] for i in range(3)])
        np.testing.assert_allclose(
            axes @ loads.shoulder_moment_nm, loads.joint_torque_nm[:3], atol=1e-12
        )
        np.testing.assert_allclose(
            arm_loads(q, np.zeros(4), np.zeros(4), ARM).shoulder_moment_nm,
            gravity_shoulder_moment(q, ARM),
            atol=1e-12,
        )


def test_cuff_jacobian_composes_with_the_joint_axes() -> None:
    for q in random_q(10):
        frames = forward_kinematics(q, ROUTING.dh)
        axes = np.array([frames[i][:3, 2] for i in range(3)]).T
        np.testing.assert_allclose(
            cuff_jacobian(q, ROUTING) @ axes,
            cable_jacobian(q, ROUTING)[SHOULDER_CABLES, :3],
            atol=1e-12,
        )
    assert np.linalg.matrix_rank(cuff_jacobian(np.zeros(4), ROUTING), tol=1e-9) == 3
