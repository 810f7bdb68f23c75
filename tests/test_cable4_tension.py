"""Tension distribution (eq. 7-8), force-closure workspace and the eq. 9 controller."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import quadprog

from sim.anthropometry import Person, arm_of
from sim.control.cable4_cables import (
    ELBOW_CABLES,
    ELBOW_JOINTS,
    SHOULDER_CABLES,
    SHOULDER_JOINTS,
    ForceClosureWorkspace,
    cable_jacobian,
    cable_lengths,
    cuff_jacobian,
    default_routing,
    elbow_structure_matrix,
    moment_structure_matrix,
    positive_spanning,
    shoulder_closure,
)
from sim.control.cable4_controller import (
    Cable4ControlError,
    Cable4Controller,
    Cable4ControllerConfig,
    Cable4Gains,
    CableMeasurement,
    JointReference,
)
from sim.control.cable4_kinematics import TABLE_II, ArmDynamics, check_trajectory, gravity_torque
from sim.control.cable4_tension import F_MAX_N, F_MIN_N, TensionError, TensionSolver
from sim.control.cable4_trajectory import PAPER_SEGMENTS, experiment_path

RNG = np.random.default_rng(3)
ARM = ArmDynamics.of_arm(arm_of(Person(1.741, 73.0, "male")))
ROUTING = default_routing(ARM.dh)


def quadprog_reference(jac: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """min f.f s.t. J^T f + tau = 0, F_MIN <= f <= F_MAX, solved by Goldfarb-Idnani."""
    m = jac.shape[0]
    constraints = np.hstack([jac, np.eye(m), -np.eye(m)])
    bounds = np.concatenate([-tau, np.full(m, F_MIN_N), np.full(m, -F_MAX_N)])
    return quadprog.solve_qp(np.eye(m), np.zeros(m), constraints, bounds, meq=jac.shape[1])[0]


# -- the QP -------------------------------------------------------------------------------------


def test_elbow_by_hand_feasible_and_infeasible() -> None:
    solver = TensionSolver(2, 1)
    jac = np.array([[-0.05], [0.05]])  # flexor shortens, extensor lengthens with q4
    result = solver.solve(jac, np.array([1.0]))  # 0.05 (f1 - f2) = 1 -> f1 - f2 = 20, f2 at f_min
    assert result.feasible and result.fault is None
    np.testing.assert_allclose(result.tensions_n, [22.0, 2.0], atol=1e-9)
    result = solver.solve(jac, np.array([10.0]))  # would need f1 - f2 = 200
    assert not result.feasible and "not reachable" in (result.fault or "")
    np.testing.assert_allclose(result.tensions_n, [60.0, 2.0], atol=1e-6)
    assert result.residual_nm == pytest.approx(10.0 - 0.05 * 58.0, abs=1e-5)


def test_random_feasible_problems_match_quadprog() -> None:
    solver = TensionSolver(4, 3)
    solved = 0
    for _ in range(200):
        jac = RNG.normal(scale=0.05, size=(4, 3))
        f_true = RNG.uniform(3.0, 55.0, size=4)
        tau = -jac.T @ f_true
        result = solver.solve(jac, tau)
        assert result.feasible, result.fault
        expected = quadprog_reference(jac, tau)
        np.testing.assert_allclose(result.tensions_n, expected, atol=1e-6)
        assert result.residual_nm < 1e-6
        assert np.all(result.tensions_n >= F_MIN_N - 1e-12) and np.all(
            result.tensions_n <= F_MAX_N + 1e-12
        )
        solved += 1
    assert solved == 200


def test_infeasible_returns_nearest_bounded_least_squares() -> None:
    solver = TensionSolver(4, 3)
    for _ in range(20):
        jac = RNG.normal(scale=0.05, size=(4, 3))
        tau = -jac.T @ np.full(4, 200.0)  # needs 200 N per cable
        result = solver.solve(jac, tau)
        assert not result.feasible and result.fault
        f = result.tensions_n
        assert np.all(f >= F_MIN_N) and np.all(f <= F_MAX_N)
        # Independent bounded least squares: KKT of min |J^T f + tau|^2 over the box.
        grad = jac @ (jac.T @ f + tau)
        free = (f > F_MIN_N + 1e-6) & (f < F_MAX_N - 1e-6)
        np.testing.assert_allclose(grad[free], 0.0, atol=1e-5)
        assert np.all(grad[f <= F_MIN_N + 1e-6] >= -1e-5)
        assert np.all(grad[f >= F_MAX_N - 1e-6] <= 1e-5)


def test_rank_deficient_equalities() -> None:
    solver = TensionSolver(4, 3)
    base = RNG.normal(scale=0.05, size=(4, 2))
    jac = np.column_stack([base[:, 0], base[:, 1], base[:, 0]])  # tau1 and tau3 the same
    tau = -jac.T @ np.array([10.0, 20.0, 30.0, 15.0])
    result = solver.solve(jac, tau)
    assert result.feasible, result.fault
    assert result.residual_nm < 1e-6
    bad = solver.solve(jac, tau + np.array([0.5, 0.0, -0.5]))
    assert not bad.feasible and "cannot act on" in (bad.fault or "")


def test_warm_start_reuses_active_set() -> None:
    solver = TensionSolver(4, 3)
    jac = cable_jacobian(np.radians([20, -20, 10, 30]), ROUTING)[SHOULDER_CABLES, SHOULDER_JOINTS]
    tau = gravity_torque(np.radians([20, -20, 10, 30]), ARM)[SHOULDER_JOINTS]
    cold = solver.solve(jac, tau)
    warm = solver.solve(jac, tau)
    assert cold.feasible and warm.feasible
    np.testing.assert_allclose(warm.tensions_n, cold.tensions_n, atol=1e-9)
    assert warm.iterations <= cold.iterations
    assert warm.iterations <= 1


def _line_problems() -> list[tuple[np.ndarray, np.ndarray]]:
    """m = n + 1 problems: random, the controller's cuff and elbow statics, near-singular."""
    problems = []
    for q in table_ii_grid((4, 4, 3, 3)):
        cuff = cuff_jacobian(q, ROUTING)
        moment = RNG.normal(scale=3.0, size=3)
        problems.append((cuff, moment))
        problems.append(
            (cable_jacobian(q, ROUTING)[ELBOW_CABLES, ELBOW_JOINTS], RNG.normal(size=1))
        )
    for k in range(300):
        jac = RNG.normal(scale=0.05, size=(4, 3))
        if k % 10 == 0:
            jac[:, 2] = jac[:, 0] + 1e-7 * RNG.normal(size=4)  # nearly rank 2
        problems.append((jac, -jac.T @ RNG.uniform(-10.0, 70.0, size=4)))
        elbow = RNG.normal(scale=0.05, size=(2, 1))
        problems.append((elbow, -elbow.T @ RNG.uniform(-10.0, 70.0, size=2)))
    return problems


def test_closed_form_line_equals_the_svd_route() -> None:
    fast_solvers = {4: TensionSolver(4, 3), 2: TensionSolver(2, 1)}
    reference = {4: TensionSolver(4, 3), 2: TensionSolver(2, 1)}
    closed_form = 0
    for jac, tau in _line_problems():
        m = jac.shape[0]
        fast = fast_solvers[m].solve(jac, tau)
        slow = reference[m]._solve_general(jac, tau)
        assert fast.feasible == slow.feasible and fast.iterations == slow.iterations
        np.testing.assert_allclose(fast.tensions_n, slow.tensions_n, rtol=0.0, atol=1e-9)
        closed_form += fast.feasible and fast.iterations == 0
    assert closed_form > 300  # the closed form did run


def test_shoulder_closure_equals_positive_spanning() -> None:
    for q in table_ii_grid((5, 5, 4, 2)):
        cuff = cuff_jacobian(q, ROUTING)
        for rows in (cuff, cuff * np.array([1.0, 1.0, 1e-7])):  # and a near rank-2 one
            fast, slow = shoulder_closure(rows.tolist()), positive_spanning(-rows.T)
            assert (fast.closed, fast.rank) == (slow.closed, slow.rank)
            if slow.null_vector is not None:
                assert fast.null_vector is not None
                np.testing.assert_allclose(fast.null_vector, slow.null_vector, atol=1e-12)
                assert fast.balance == pytest.approx(slow.balance, abs=1e-12)


def test_bad_inputs_never_raise_for_numbers_but_do_for_shapes() -> None:
    solver = TensionSolver(2, 1)
    result = solver.solve(np.array([[np.nan], [0.05]]), np.array([1.0]))
    assert not result.feasible and "non-finite" in (result.fault or "")
    np.testing.assert_allclose(result.tensions_n, F_MIN_N)
    with pytest.raises(TensionError, match="jacobian"):
        solver.solve(np.zeros((3, 1)), np.zeros(1))
    with pytest.raises(TensionError, match="f_max_n"):
        TensionSolver(4, 3, f_min_n=5.0, f_max_n=5.0)
    with pytest.raises(TensionError, match="n_cables"):
        TensionSolver(3, 3)


# -- force closure over Table II ------------------------------------------------------------------


def table_ii_grid(n: tuple[int, int, int, int]) -> list[np.ndarray]:
    lo, hi = np.array(TABLE_II.lower_rad), np.array(TABLE_II.upper_rad)
    axes = [np.linspace(lo[i], hi[i], n[i]) for i in range(4)]
    return [np.array(q) for q in itertools.product(*axes)]


def test_elbow_closure_everywhere_and_gravity_qp_feasible() -> None:
    solver = TensionSolver(2, 1)
    for q in table_ii_grid((5, 5, 3, 8)):
        a = elbow_structure_matrix(q, ROUTING)
        assert positive_spanning(a).closed
        jac = cable_jacobian(q, ROUTING)[ELBOW_CABLES, ELBOW_JOINTS]
        assert solver.solve(jac, gravity_torque(q, ARM)[ELBOW_JOINTS]).feasible


def test_shoulder_closure_and_gravity_on_the_workspace_grid() -> None:
    workspace = ForceClosureWorkspace(ROUTING, ARM)
    grid = table_ii_grid((6, 6, 4, 3))
    inside = [q for q in grid if workspace.refusal(q) is None]
    assert len(inside) >= 0.9 * len(grid)
    solver = TensionSolver(4, 3)
    for q in inside:
        closure = positive_spanning(moment_structure_matrix(q, ROUTING))
        assert closure.closed and closure.null_vector is not None
        assert np.all(closure.null_vector > 0.0)
        jac = cable_jacobian(q, ROUTING)[SHOULDER_CABLES, SHOULDER_JOINTS]
        result = solver.solve(jac, gravity_torque(q, ARM)[SHOULDER_JOINTS])
        assert result.feasible and result.residual_nm < 1e-6
        if abs(q[1]) > 1e-3:  # quadprog needs independent equalities
            expected = quadprog_reference(jac, gravity_torque(q, ARM)[SHOULDER_JOINTS])
            np.testing.assert_allclose(result.tensions_n, expected, atol=1e-5)


def test_workspace_covers_the_paper_segments_inside_table_ii() -> None:
    workspace = ForceClosureWorkspace(ROUTING, ARM)
    for seg in PAPER_SEGMENTS[:2]:
        _, q = experiment_path(seg).sample(0.1)
        assert check_trajectory(q, workspace=workspace) is None


# -- controller (eq. 9) ---------------------------------------------------------------------------


def test_controller_at_reference_outputs_feedforward() -> None:
    ctrl = Cable4Controller(ROUTING, ARM, Cable4ControllerConfig(feedforward="gravity"))
    q = np.radians([20, -20, 10, 30])
    ref = JointReference.at_rest(q)
    meas = CableMeasurement(cable_lengths(q, ROUTING), np.zeros(6))
    cmd = ctrl.compute(ref, meas)
    assert cmd.feedforward.feasible
    np.testing.assert_allclose(cmd.tensions_n, cmd.feedforward.tensions_n)
    tau = -cable_jacobian(q, ROUTING).T @ cmd.tensions_n
    np.testing.assert_allclose(tau, gravity_torque(q, ARM), atol=1e-6)
    assert not cmd.any_clamped


def test_controller_pd_sign_pulls_a_long_cable_harder_and_clamps() -> None:
    gains = Cable4Gains.uniform(1000.0, 100.0)
    ctrl = Cable4Controller(ROUTING, ARM, Cable4ControllerConfig(gains=gains, feedforward="none"))
    q = np.zeros(4)
    ref = JointReference.at_rest(q)
    ff = ctrl.feedforward(ref)
    lengths = cable_lengths(q, ROUTING).copy()
    lengths[0] += 0.005  # 5 mm too long -> +5 N
    velocity = np.zeros(6)
    velocity[4] = -0.01  # flexor shortening 10 mm/s faster than planned -> -1 N
    cmd = ctrl.compute(ref, CableMeasurement(lengths, velocity))
    assert cmd.unclamped_n[0] == pytest.approx(ff.tensions_n[0] + 5.0)
    assert cmd.unclamped_n[4] == pytest.approx(ff.tensions_n[4] - 1.0)
    lengths[1] += 1.0
    lengths[2] -= 1.0
    cmd = ctrl.compute(ref, CableMeasurement(lengths, np.zeros(6)))
    assert cmd.tensions_n[1] == F_MAX_N and cmd.tensions_n[2] == F_MIN_N
    assert list(cmd.clamped) == [False, True, True, False, False, False]
    assert list(cmd.saturated) == [False, True, False, False, False, False]


def test_controller_command_equals_the_array_form_of_eq_9() -> None:
    gains = Cable4Gains((900.0, 1000.0, 1100.0, 1200.0, 1300.0, 1400.0), (50.0,) * 6)
    ctrl = Cable4Controller(ROUTING, ARM, Cable4ControllerConfig(gains=gains))
    kp, kd = np.asarray(gains.kp_n_m), np.asarray(gains.kd_ns_m)
    for _ in range(50):
        q = RNG.uniform(TABLE_II.lower_rad, TABLE_II.upper_rad)
        ref = JointReference(q, RNG.normal(scale=0.3, size=4), RNG.normal(size=4))
        meas = CableMeasurement(
            cable_lengths(q, ROUTING) + RNG.normal(scale=0.02, size=6),
            RNG.normal(scale=0.05, size=6),
        )
        cmd = ctrl.compute(ref, meas)
        ff = cmd.feedforward
        u = (
            ff.tensions_n
            + kp * (meas.length_m - ff.length_m)
            + kd * (meas.velocity_m_s - ff.velocity_m_s)
        )
        np.testing.assert_array_equal(cmd.unclamped_n, u)
        np.testing.assert_array_equal(cmd.tensions_n, np.clip(u, F_MIN_N, F_MAX_N))
        np.testing.assert_array_equal(cmd.clamped, (u < F_MIN_N) | (u > F_MAX_N))


def test_closed_loop_stiffness_is_positive_definite() -> None:
    # The eq. 9 sign used: tau = -J^T (Kp (l - l_d)) ~ -J^T Kp J dq, a restoring torque.
    q = np.radians([10, -20, 10, 30])
    jac = cable_jacobian(q, ROUTING)
    stiffness = jac.T @ np.diag(Cable4ControllerConfig().gains.kp_n_m) @ jac
    assert np.all(np.linalg.eigvalsh(stiffness) > 0.0)


def test_inverse_dynamics_feedforward_adds_inertia() -> None:
    ctrl = Cable4Controller(ROUTING, ARM)
    q = np.radians([0, -20, 10, 30])
    still = ctrl.feedforward(JointReference.at_rest(q))
    moving = ctrl.feedforward(JointReference(q, np.zeros(4), np.array([0, 0, 0, 5.0])))
    assert moving.torque_nm[3] > still.torque_nm[3]
    assert moving.tensions_n[4] > still.tensions_n[4]  # the flexor takes the acceleration


def test_controller_config_validated() -> None:
    with pytest.raises(Cable4ControlError, match="feedforward"):
        Cable4ControllerConfig(feedforward="lqr")  # type: ignore[arg-type]
    with pytest.raises(Cable4ControlError, match="kp_n_m"):
        Cable4Gains((1.0,) * 5, (1.0,) * 6)
    with pytest.raises(Cable4ControlError, match="q_rad"):
        JointReference(np.zeros(3), np.zeros(4), np.zeros(4))
    assert math.isfinite(Cable4ControllerConfig().f_max_n)


def test_shoulder_feedforward_is_continuous_through_the_gimbal_singularity() -> None:
    ctrl = Cable4Controller(ROUTING, ARM)
    accel = np.array([0.0, -0.5, 0.0, 0.0])
    tensions = []
    for q2 in (0.0, -1e-9, -1e-6, -1e-3):
        q = np.array([0.0, q2, math.radians(10), math.radians(20)])
        ff = ctrl.feedforward(JointReference(q, np.zeros(4), accel))
        assert ff.feasible, (ff.shoulder_fault, ff.elbow_fault)
        tau = -cable_jacobian(q, ROUTING).T @ ff.tensions_n
        np.testing.assert_allclose(tau, ff.torque_nm, atol=1e-6)
        tensions.append(ff.tensions_n)
    np.testing.assert_allclose(tensions[0], tensions[-1], atol=0.5)
    np.testing.assert_allclose(tensions[0], tensions[1], atol=1e-6)
