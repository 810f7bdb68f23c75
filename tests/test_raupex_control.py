"""RAUPEX control side: dynamics (eq. 1-5), exercises, impedance (eq. 6), mode selection, KF."""

from __future__ import annotations

import dataclasses
import itertools
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from sim.control import raupex_dynamics as rd
from sim.control.kalman import ConstantVelocityKalman, KalmanConfig, KalmanError
from sim.control.raupex_exercises import (
    COMPLEXITY_LEVELS,
    DEFAULT_EXERCISE_FILE,
    SPEED_LEVELS,
    TARGET_MARGIN_DEG,
    Exercise,
    ExerciseError,
    ExerciseFileError,
    ExerciseLibrary,
    ExerciseSetpoint,
    ExerciseState,
    ExerciseStateMachine,
    load_exercises,
    parse_exercises,
    peak_ramp_speed_rad_s,
    ramp_step,
)
from sim.control.raupex_impedance import (
    IMPEDANCE_PARAM_SPECS,
    ImpedanceController,
    ImpedanceParams,
    ParamError,
    RaupexMeasurement,
)
from sim.control.raupex_mode import (
    ModeError,
    ModeSelector,
    ModeSelectorParams,
    ModeSetting,
    PatientOrientedController,
    TrackingGains,
    tracking_torque,
)

# A plain chain with round numbers for hand computation.
CHAIN = rd.ChainParams(
    l1_m=0.3,
    link1=rd.MassProps(2.0, 0.1, 0.01),
    link2=rd.MassProps(1.0, 0.2, 0.02),
)
NO_GRAVITY = dataclasses.replace(CHAIN, gravity_m_s2=0.0)
NO_FRICTION = rd.FrictionParams()
CUFF = rd.CuffGeometry(l1_m=0.3, upper_cuff_m=0.15, fore_cuff_m=0.12)
DT = 0.001


def meas(
    theta_r=(0.0, 0.0),
    dtheta_r=(0.0, 0.0),
    theta_o=None,
    dtheta_o=None,
    force=((0.0, 0.0), (0.0, 0.0)),
) -> RaupexMeasurement:
    return RaupexMeasurement(
        theta_robot_rad=np.array(theta_r, dtype=float),
        dtheta_robot_rad_s=np.array(dtheta_r, dtype=float),
        theta_operator_rad=np.array(theta_r if theta_o is None else theta_o, dtype=float),
        dtheta_operator_rad_s=np.array(dtheta_r if dtheta_o is None else dtheta_o, dtype=float),
        cuff_force_n=np.array(force, dtype=float),
    )


# --------------------------------------------------------------------------------- dynamics


def test_mass_matrix_hand_computed():
    # theta2 = 0: M11 = 2*0.01 + 1*(0.09 + 0.04 + 2*0.3*0.2) + 0.01 + 0.02 = 0.30
    m = rd.mass_matrix([0.3, 0.0], CHAIN)
    assert m == pytest.approx(np.array([[0.30, 0.12], [0.12, 0.06]]))
    # theta2 = 90 deg: the cos terms vanish.
    m = rd.mass_matrix([0.0, math.pi / 2], CHAIN)
    assert m == pytest.approx(np.array([[0.18, 0.06], [0.06, 0.06]]))


def test_mass_matrix_symmetric_and_rotor_inertia_on_diagonal():
    chain = dataclasses.replace(CHAIN, rotor_inertia_kgm2=(0.1, 0.05))
    m0 = rd.mass_matrix([0.2, 1.1], CHAIN)
    m = rd.mass_matrix([0.2, 1.1], chain)
    assert m[0, 1] == m[1, 0]
    assert m - m0 == pytest.approx(np.diag([0.1, 0.05]))
    assert np.all(np.linalg.eigvalsh(m0) > 0.0)


def test_gravity_hand_computed():
    assert rd.gravity_torque([0.0, 0.0], CHAIN) == pytest.approx([0.0, 0.0], abs=1e-12)
    # Upper arm horizontal, elbow straight: g1 = (2*0.1 + 1*0.3) g + 1*0.2 g, g2 = 0.2 g.
    g = 9.81
    assert rd.gravity_torque([math.pi / 2, 0.0], CHAIN) == pytest.approx([0.7 * g, 0.2 * g])
    # Forearm pointing up (th1 + th2 = 180 deg): its gravity moment vanishes.
    assert rd.gravity_torque([math.pi / 2, math.pi / 2], CHAIN) == pytest.approx(
        [0.5 * g, 0.0], abs=1e-12
    )


def test_gravity_is_gradient_of_potential():
    def potential(th):
        m1, lc1 = CHAIN.link1.mass_kg, CHAIN.link1.com_m
        m2, lc2 = CHAIN.link2.mass_kg, CHAIN.link2.com_m
        h1 = -lc1 * math.cos(th[0])
        h2 = -CHAIN.l1_m * math.cos(th[0]) - lc2 * math.cos(th[0] + th[1])
        return 9.81 * (m1 * h1 + m2 * h2)

    th = np.array([0.7, 1.2])
    eps = 1e-6
    grad = [(potential(th + eps * e) - potential(th - eps * e)) / (2 * eps) for e in np.eye(2)]
    assert rd.gravity_torque(th, CHAIN) == pytest.approx(grad, rel=1e-6)


def test_coriolis_makes_mdot_minus_2c_skew():
    rng = np.random.default_rng(3)
    for _ in range(5):
        th, dth = rng.uniform(-1, 2, 2), rng.uniform(-3, 3, 2)
        eps = 1e-6
        mdot = (rd.mass_matrix(th + eps * dth, CHAIN) - rd.mass_matrix(th - eps * dth, CHAIN)) / (
            2 * eps
        )
        n = mdot - 2.0 * rd.coriolis_matrix(th, dth, CHAIN)
        assert n + n.T == pytest.approx(np.zeros((2, 2)), abs=1e-8)


def test_forward_and_inverse_dynamics_are_inverse():
    th, dth, tau = np.array([0.4, 0.9]), np.array([1.0, -0.5]), np.array([3.0, 1.0])
    acc = rd.forward_dynamics(th, dth, tau, CHAIN)
    assert rd.inverse_dynamics(th, dth, acc, CHAIN) == pytest.approx(tau)


def test_combine_parallel_axis():
    c = rd.combine(rd.MassProps(1.0, 0.1, 0.0), rd.MassProps(1.0, 0.3, 0.0))
    assert (c.mass_kg, c.com_m, c.inertia_kgm2) == pytest.approx((2.0, 0.2, 0.02))


def test_friction_eq5():
    f = rd.FrictionParams((0.2, 0.1), (1.0, 0.5), (0.3, 0.1), smoothing_velocity_rad_s=0.0)
    assert rd.friction_torque([0.5, -0.2], f) == pytest.approx([1.25, -0.54])
    smooth = dataclasses.replace(f, smoothing_velocity_rad_s=0.05)
    assert rd.friction_torque([0.0, 0.0], smooth) == pytest.approx([0.0, 0.0])
    assert rd.friction_torque([1.0, -1.0], smooth) == pytest.approx([1.5, -0.7], rel=1e-6)


def test_cuff_torque_hand_computed_and_virtual_work():
    f = np.array([[10.0, 5.0], [4.0, 3.0]])
    # theta2 = 0: tau1 = 0.15*10 + (0.12 + 0.3)*4, tau2 = 0.12*4; axial forces give no torque.
    assert rd.cuff_interaction_torque([0.3, 0.0], f, CUFF) == pytest.approx([3.18, 0.48])
    # theta2 = 90 deg: the forearm cuff's axial force acts on lever l1.
    assert rd.cuff_interaction_torque([0.3, math.pi / 2], f, CUFF) == pytest.approx([2.88, 0.48])

    def cuff_points(th):
        e1 = np.array([math.sin(th[0]), -math.cos(th[0])])
        e2 = np.array([math.sin(th[0] + th[1]), -math.cos(th[0] + th[1])])
        return CUFF.upper_cuff_m * e1, CUFF.l1_m * e1 + CUFF.fore_cuff_m * e2

    th = np.array([0.8, 1.1])
    n1 = np.array([math.cos(th[0]), math.sin(th[0])])
    a1 = np.array([math.sin(th[0]), -math.cos(th[0])])
    n2 = np.array([math.cos(th[0] + th[1]), math.sin(th[0] + th[1])])
    a2 = np.array([math.sin(th[0] + th[1]), -math.cos(th[0] + th[1])])
    world_f = (f[0, 0] * n1 + f[0, 1] * a1, f[1, 0] * n2 + f[1, 1] * a2)
    eps = 1e-7
    tau = []
    for e in np.eye(2):
        p_plus, p_minus = cuff_points(th + eps * e), cuff_points(th - eps * e)
        tau.append(
            sum(
                fw @ (pp - pm) / (2 * eps)
                for fw, pp, pm in zip(world_f, p_plus, p_minus, strict=True)
            )
        )
    assert rd.cuff_interaction_torque(th, f, CUFF) == pytest.approx(tau, rel=1e-6)


def test_cuff_force_from_torque_round_trip():
    tau = np.array([2.5, -0.7])
    f = rd.cuff_force_from_torque([0.4, 1.3], tau, CUFF)
    assert f[:, 1] == pytest.approx([0.0, 0.0])
    assert rd.cuff_interaction_torque([0.4, 1.3], f, CUFF) == pytest.approx(tau)


def test_quasi_interaction_removes_passive_arm_load_only():
    robot = rd.ChainParams(0.3, rd.MassProps(2.0, 0.12, 0.01), rd.MassProps(1.5, 0.11, 0.008))
    wearer1, wearer2 = rd.MassProps(2.0, 0.16, 0.012), rd.MassProps(1.7, 0.17, 0.02)
    combined = rd.ChainParams(
        0.3, rd.combine(robot.link1, wearer1), rd.combine(robot.link2, wearer2)
    )
    th, dth, acc = np.array([1.0, 0.8]), np.array([0.5, -1.0]), np.array([2.0, 3.0])
    passive = rd.inverse_dynamics(th, dth, acc, combined) - rd.inverse_dynamics(th, dth, acc, robot)
    # A relaxed arm moving with the robot pulls on the cuffs with -passive.
    relaxed = rd.cuff_force_from_torque(th, -passive, CUFF)
    q = rd.quasi_interaction_force(relaxed, th, combined, robot, CUFF, dth, acc)
    assert q == pytest.approx(np.zeros((2, 2)), abs=1e-9)
    # A voluntary torque on top comes through exactly.
    voluntary = np.array([1.5, -0.4])
    pushed = relaxed + rd.cuff_force_from_torque(th, voluntary, CUFF)
    q = rd.quasi_interaction_force(pushed, th, combined, robot, CUFF, dth, acc)
    assert rd.cuff_interaction_torque(th, q, CUFF) == pytest.approx(voluntary)


def test_drivetrain_numbers():
    shoulder = rd.MOTOR_CONTINUOUS_TORQUE_NM * rd.HARMONIC_DRIVE_RATIO * rd.SHOULDER_CABLE_RATIO
    assert shoulder == pytest.approx(44.8)
    limits = rd.JOINT_TORQUE_LIMIT_NM
    assert limits == pytest.approx((44.8, 32.5))
    elbow_ratio = rd.ELBOW_CABLE_RATIO
    assert elbow_ratio == pytest.approx(1.2695, abs=1e-4)


def test_segment_angle_conversion():
    th = np.array([0.6, 1.1])
    phi = rd.segment_angles_from_joints(th)
    assert phi == pytest.approx([0.6, 1.7])
    assert rd.joint_angles_from_segments(phi) == pytest.approx(th)


def test_dynamics_validation_names_field():
    with pytest.raises(rd.RaupexDynamicsError, match="mass_kg"):
        rd.MassProps(-1.0, 0.1, 0.0)
    with pytest.raises(rd.RaupexDynamicsError, match="l1_m"):
        dataclasses.replace(CHAIN, l1_m=0.0)
    with pytest.raises(rd.RaupexDynamicsError, match=r"shape \(2,\)"):
        rd.gravity_torque([0.0, 0.0, 0.0], CHAIN)


# The per-tick controllers use scalar fast paths of the array functions (numpy's per-call cost
# dominates on 2-vectors); the array functions are the references the hand-computed tests check.
GRID_ANGLES_RAD = tuple(math.radians(d) for d in (-30.0, -7.5, 0.0, 22.5, 90.0, 111.0, 135.0))
GRID_RATES_RAD_S = (-2.0, -0.05, -1e-3, 0.0, 1e-3, 0.05, 0.3, 2.0)
GRID_CHAINS = (
    CHAIN,
    rd.ChainParams(
        0.28,
        rd.MassProps(3.1, 0.13, 0.015),
        rd.MassProps(1.6, 0.17, 0.009),
        gravity_m_s2=9.6,
        rotor_inertia_kgm2=(0.09, 0.04),
    ),
)
GRID_FRICTIONS = (
    rd.FrictionParams((0.2, 0.1), (1.0, 0.5), (0.3, 0.1), smoothing_velocity_rad_s=0.0),
    rd.FrictionParams((0.2, 0.1), (1.0, 0.5), (0.3, 0.1)),
    rd.FrictionParams((0.0, 0.7), (0.4, 0.0), (0.15, 0.0), smoothing_velocity_rad_s=0.2),
)


@pytest.mark.parametrize("friction", GRID_FRICTIONS)
def test_per_tick_friction_matches_eq5_reference(friction: rd.FrictionParams) -> None:
    for v1, v2 in itertools.product(GRID_RATES_RAD_S, repeat=2):
        pair = rd.friction_torque_pair(v1, v2, friction)
        assert pair == pytest.approx(tuple(rd.friction_torque([v1, v2], friction)), abs=1e-12)


@pytest.mark.parametrize("chain", GRID_CHAINS)
def test_per_tick_gravity_matches_eq4_reference(chain: rd.ChainParams) -> None:
    for t1, t2 in itertools.product(GRID_ANGLES_RAD, repeat=2):
        pair = rd.gravity_torque_pair(t1, t2, chain)
        assert pair == pytest.approx(tuple(rd.gravity_torque([t1, t2], chain)), abs=1e-12)


@pytest.mark.parametrize(
    "cuff", [CUFF, rd.CuffGeometry(l1_m=0.27, upper_cuff_m=0.11, fore_cuff_m=0.19)]
)
def test_per_tick_cuff_torque_matches_jacobian_reference(cuff: rd.CuffGeometry) -> None:
    forces_n = (-12.0, 0.0, 3.5, 20.0)
    for t2, f1n, f1a, f2n, f2a in itertools.product(GRID_ANGLES_RAD, *[forces_n] * 4):
        # The upper cuff's axial force passes through the shoulder axis: the pair omits it.
        reference = rd.cuff_interaction_torque([0.4, t2], [[f1n, f1a], [f2n, f2a]], cuff)
        pair = rd.cuff_interaction_torque_pair(t2, f1n, f2n, f2a, cuff)
        assert pair == pytest.approx(tuple(reference), abs=1e-12)


@pytest.mark.parametrize("chain", GRID_CHAINS)
def test_per_tick_inverse_dynamics_matches_eq1_reference(chain: rd.ChainParams) -> None:
    angles = GRID_ANGLES_RAD[::2]
    rates, accs = (-2.0, 0.0, 1.5), (-3.0, 0.0, 5.0)
    for t1, t2, v1, v2, a1, a2 in itertools.product(angles, angles, rates, rates, accs, accs):
        scalar = rd._inverse_dynamics_scalar(t1, t2, v1, v2, a1, a2, chain)
        reference = rd.inverse_dynamics([t1, t2], [v1, v2], [a1, a2], chain)
        assert scalar == pytest.approx(tuple(reference), abs=1e-12)


# -------------------------------------------------------------------------------- exercises


@pytest.fixture(scope="module")
def library():
    return load_exercises(DEFAULT_EXERCISE_FILE)


def test_library_has_fifteen_exercises_at_three_speeds(library):
    assert len(library) == 15
    assert library.names == tuple(f"Ex_{i}{j}" for i in COMPLEXITY_LEVELS for j in SPEED_LEVELS)
    speeds = [library.get(1, j).joint_speed_rad_s for j in SPEED_LEVELS]
    assert speeds == pytest.approx([math.pi / 4, 5 * math.pi / 8, 3 * math.pi / 2])
    assert library.get(3, 2).states == library.get(3, 1).states


def _moving(exercise):
    prev = (0.0, 0.0)
    out = []
    for s in exercise.states:
        out.append(tuple(abs(a - b) > 1e-12 for a, b in zip(s.target_rad, prev, strict=True)))
        prev = s.target_rad
    return out


def test_ex13_follows_fig6(library):
    ex = library["Ex_13"]
    assert len(ex.states) == 6
    # State 1 upper arm only, 2 both, 3 forearm only, 4 both, 5-6 back to zero.
    assert _moving(ex)[:4] == [(True, False), (True, True), (False, True), (True, True)]
    assert ex.states[-1].target_rad == (0.0, 0.0)


def test_targets_in_range_and_complexity_grows(library):
    lo_s, hi_s = rd.SHOULDER_FLEXION_RANGE_DEG
    lo_e, hi_e = rd.ELBOW_FLEXION_RANGE_DEG
    metrics = []
    for i in COMPLEXITY_LEVELS:
        ex = library.get(i, 1)
        for s in ex.states:
            sh, el = s.target_deg
            assert lo_s <= sh <= hi_s and lo_e <= el <= hi_e
        both = sum(all(m) for m in _moving(ex))
        span = max(s.target_deg[0] for s in ex.states) - min(s.target_deg[0] for s in ex.states)
        span += max(s.target_deg[1] for s in ex.states)
        metrics.append((len(ex.states), both, span))
    for lower, higher in itertools.pairwise(metrics):
        assert all(h >= lw for lw, h in zip(lower, higher, strict=True))
        assert any(h > lw for lw, h in zip(lower, higher, strict=True))


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "ex.toml"
    p.write_text(text, encoding="utf-8")
    return p


def test_parser_reports_syntax_error_with_line(tmp_path):
    p = _write(tmp_path, "schema_version = 1\nrepetitions = \n")
    with pytest.raises(ExerciseFileError) as err:
        load_exercises(p)
    assert str(err.value).startswith(f"{p}:2: TOML syntax error: ")
    assert "line 2" in str(err.value)


def test_a_library_saved_with_a_byte_order_mark_loads(tmp_path):
    """Some editors start a UTF-8 file with a byte-order mark; it was refused as a TOML
    syntax error on line 1, where nothing visible is wrong."""
    p = tmp_path / "bom.toml"
    p.write_bytes(b"\xef\xbb\xbf" + DEFAULT_EXERCISE_FILE.read_bytes())
    assert load_exercises(p).names == load_exercises(DEFAULT_EXERCISE_FILE).names


def test_parser_names_file_exercise_field_and_expectation(tmp_path):
    text = DEFAULT_EXERCISE_FILE.read_text(encoding="utf-8")
    # Complexity 2, state 3 ("forearm_up", elbow 90) -> out of range.
    bad = text.replace(
        'name = "forearm_up"\nshoulder_deg = 75.0\nelbow_deg = 90.0',
        'name = "forearm_up"\nshoulder_deg = 75.0\nelbow_deg = 150.0',
    )
    assert bad != text
    with pytest.raises(ExerciseFileError) as err:
        load_exercises(_write(tmp_path, bad))
    msg = str(err.value)
    for part in (
        str(tmp_path / "ex.toml"),
        "Ex_2j",
        "state 3",
        "forearm_up",
        "elbow_deg",
        "0..130",
        "150",
    ):
        assert part in msg


def test_limit_points_stay_clear_of_the_soft_limits(tmp_path):
    """A limit point within Table 2 but inside the supervisor's soft-limit zone was accepted,
    and playing it tripped the device (shoulder 134 deg against the 132.5 deg soft limit)."""
    from sim.devices.raupex import SOFT_LIMIT_MARGIN_DEG

    # Sec. 4.2's 5 % overshoot on a 50 deg move must fit between a target and a soft limit.
    assert TARGET_MARGIN_DEG >= SOFT_LIMIT_MARGIN_DEG + 0.05 * 50.0
    text = DEFAULT_EXERCISE_FILE.read_text(encoding="utf-8")
    old = 'name = "forearm_up"\nshoulder_deg = 75.0'
    assert old in text
    for shoulder in ("134.0", "-28.0"):
        bad = text.replace(old, f'name = "forearm_up"\nshoulder_deg = {shoulder}', 1)
        with pytest.raises(ExerciseFileError, match=r"shoulder_deg.*-25\.\.130 deg"):
            load_exercises(_write(tmp_path, bad))
    edge = text.replace(old, 'name = "forearm_up"\nshoulder_deg = 130.0', 1)
    assert load_exercises(_write(tmp_path, edge)).get(2, 1) is not None


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        (
            "elbow_deg = 60.0",
            "elbow_dge = 60.0",
            r"'elbow_dge': unknown field \(did you mean 'elbow_deg'\?\)",
        ),
        ("level = 4\n", "level = 2\n", "each complexity level once"),
        ("joint_speed_deg_s = 270.0", "joint_speed_deg_s = -1.0", "joint_speed_deg_s"),
        ("tolerance_deg = 3.0", "tolerance_deg = 12.0", "tolerance_deg"),
        ("repetitions = 3", "repetitions = 0", "repetitions"),
    ],
)
def test_parser_rejects_malformed_values(tmp_path, old, new, expected):
    text = DEFAULT_EXERCISE_FILE.read_text(encoding="utf-8")
    assert old in text
    with pytest.raises(ExerciseFileError, match=expected):
        load_exercises(_write(tmp_path, text.replace(old, new, 1)))


def test_parser_requires_return_to_zero(tmp_path):
    text = DEFAULT_EXERCISE_FILE.read_text(encoding="utf-8")
    tail = 'name = "upper_arm_to_zero"\nshoulder_deg = 0.0\nelbow_deg = 0.0\n'
    assert text.endswith(tail)
    bad = text[: -len(tail)] + 'name = "upper_arm_to_zero"\nshoulder_deg = 5.0\nelbow_deg = 0.0\n'
    with pytest.raises(ExerciseFileError, match=r"Ex_5j.*\(0, 0\)"):
        load_exercises(_write(tmp_path, bad))


def _edited_file_error(tmp_path: Path, old: str, new: str) -> tuple[Path, str]:
    """Write the default file with ``old`` replaced by ``new``; return the path and the error."""
    text = DEFAULT_EXERCISE_FILE.read_text(encoding="utf-8")
    assert old in text
    path = _write(tmp_path, text.replace(old, new, 1))
    with pytest.raises(ExerciseFileError) as err:
        load_exercises(path)
    return path, str(err.value)


# Value errors name file, place and field, as test_parser_names_file_exercise_field_and_expectation
# asserts; the line they name is test_a_library_error_names_the_line_a_user_looks_at's.
@pytest.mark.parametrize(
    ("old", "new", "parts"),
    [
        pytest.param(
            'name = "forearm_up"\nshoulder_deg = 75.0\n',
            'name = "forearm_up"\n',
            ("exercise Ex_2j", "state 3", "field 'shoulder_deg'", "missing"),
            id="state-without-shoulder_deg",
        ),
        pytest.param(
            'name = "forearm_up"\nshoulder_deg = 75.0\nelbow_deg = 90.0',
            'name = "forearm_up"\nshoulder_deg = 75.0\nelbow_deg = "90.0"',
            (
                "exercise Ex_2j",
                "state 3",
                "'forearm_up'",
                "field 'elbow_deg'",
                "a number",
                "'90.0'",
            ),
            id="string-for-elbow_deg",
        ),
        pytest.param(
            "joint_speed_deg_s = 112.5",
            'joint_speed_deg_s = "112.5"',
            ("speed level 2", "field 'joint_speed_deg_s'", "a number", "'112.5'"),
            id="string-for-joint_speed",
        ),
        pytest.param(
            "level = 4\n",
            'level = "4"\n',
            ("complexity entry 4", "field 'level'", "an integer", "'4'"),
            id="string-for-level",
        ),
        pytest.param(
            "repetitions = 3 ",
            "repetitions = 3.0 ",
            ("field 'repetitions'", "an integer", "3.0"),
            id="float-for-repetitions",
        ),
    ],
)
def test_loader_names_the_field_of_a_missing_or_wrongly_typed_value(
    tmp_path: Path, old: str, new: str, parts: tuple[str, ...]
) -> None:
    path, msg = _edited_file_error(tmp_path, old, new)
    for part in (str(path), *parts):
        assert part in msg


def _line_at(text: str, fragment: str) -> int:
    """The 1-based line where ``fragment`` (found once in ``text``) begins, counted here."""
    assert text.count(fragment) == 1, fragment
    return text[: text.index(fragment)].count("\n") + 1


@pytest.mark.parametrize(
    ("old", "new", "at", "message"),
    [
        pytest.param(
            'name = "hand_to_shoulder"\n',
            'name = "hand_to_shoulder"\nhold_sec = 0.5\n',
            "hold_sec = 0.5",
            "exercise Ex_5j (complexity 5), state 9: field 'hold_sec': unknown field "
            "(did you mean 'hold_s'?); known fields: "
            "['elbow_deg', 'hold_s', 'name', 'shoulder_deg']",
            id="unknown-key-in-a-state-deep-in-the-file",
        ),
        pytest.param(
            # "elbow_deg = 130.0" is in four states; the one at fault is Ex_5j's fourth.
            "shoulder_deg = 130.0\nelbow_deg = 130.0\n",
            "shoulder_deg = 130.0\nelbow_deg = 134.0\n",
            "elbow_deg = 134.0",
            "exercise Ex_5j (complexity 5), state 4 ('forearm_up'): field 'elbow_deg': "
            "expected a number within 0..130 deg",
            id="target-beyond-the-margin",
        ),
        pytest.param(
            "joint_speed_deg_s = 112.5",
            'joint_speed_deg_s = "112.5"',
            'joint_speed_deg_s = "112.5"',
            "speed level 2: field 'joint_speed_deg_s': expected a number in (0, 360.0] deg/s, "
            "got '112.5'",
            id="string-in-a-speed-table",
        ),
        pytest.param(
            "[[speed]]\nlevel = 3\n",
            '[[speed]]\nlevel = "3"\n',
            'level = "3"',
            "speed entry 3: field 'level': expected an integer in (1, 2, 3), got '3'",
            id="string-for-a-speed-level",
        ),
        pytest.param(
            # A missing key is at the header of the table lacking it, not at the next state's
            # elbow_deg two lines further down.
            'name = "both_down"\nshoulder_deg = 60.0\nelbow_deg = 90.0\n',
            'name = "both_down"\nshoulder_deg = 60.0\n',
            '[[complexity.state]]\nname = "both_down"\nshoulder_deg = 60.0\n\n',
            "exercise Ex_5j (complexity 5), state 6: field 'elbow_deg': expected a value, "
            "got 'missing'",
            id="missing-key-in-a-state",
        ),
        pytest.param(
            "level = 3\njoint_speed_deg_s = 270.0    # 3pi/2 rad/s\n",
            "level = 3\n",
            "[[speed]]\nlevel = 3\n",
            "speed entry 3: field 'joint_speed_deg_s': expected a value, got 'missing'",
            id="missing-key-in-a-speed-table",
        ),
        pytest.param(
            "level = 4\n",
            "level = 2\n",
            'level = 2\ndescription = "coordinated',
            "complexity entry 4: field 'level': expected each complexity level once, got 2",
            id="duplicate-complexity-level",
        ),
        pytest.param(
            "tolerance_deg = 3.0",
            "tolerance_deg = 12.0",
            "tolerance_deg = 12.0",
            "field 'tolerance_deg': expected a number in (0, 10) deg",
            id="top-level-value",
        ),
        pytest.param(
            # The root table, which has no header, begins at the top of the file.
            "schema_version = 1\n",
            "",
            "# RAUPEX active-mode exercise library",
            "field 'schema_version': expected a value, got 'missing'",
            id="missing-top-level-key",
        ),
    ],
)
def test_a_library_error_names_the_line_a_user_looks_at(
    tmp_path: Path, old: str, new: str, at: str, message: str
) -> None:
    """Every value error is ``FILE:LINE: ...``, as a protocol file's: the line of the field, or
    for a missing key that of the table lacking it (its header)."""
    path, msg = _edited_file_error(tmp_path, old, new)
    line = _line_at(path.read_text(encoding="utf-8"), at)
    assert msg.startswith(f"{path}:{line}: {message}"), msg


def test_a_library_parsed_without_its_text_names_no_line() -> None:
    """``parse_exercises`` on decoded data alone has no lines to give; the message is the same."""
    data = tomllib.loads(DEFAULT_EXERCISE_FILE.read_text(encoding="utf-8"))
    data["speed"][1]["joint_speed_deg_s"] = "112.5"
    with pytest.raises(ExerciseFileError) as err:
        parse_exercises(data, source="ours.toml")
    assert str(err.value).startswith("ours.toml: speed level 2: field 'joint_speed_deg_s'")


@pytest.mark.parametrize(
    ("start", "end", "parts"),
    [
        pytest.param(
            "[[speed]]\nlevel = 2\n",
            "[[speed]]\nlevel = 3\n",
            ("field 'speed'", "every speed level", "missing [2]"),
            id="no-speed-level-2",
        ),
        pytest.param(
            "# --- complexity 4",
            "# --- complexity 5",
            ("field 'complexity'", "every complexity level", "missing [4]"),
            id="no-complexity-level-4",
        ),
    ],
)
def test_loader_names_a_missing_level(
    tmp_path: Path, start: str, end: str, parts: tuple[str, ...]
) -> None:
    text = DEFAULT_EXERCISE_FILE.read_text(encoding="utf-8")
    i, j = text.index(start), text.index(end)
    path, msg = _edited_file_error(tmp_path, text[i:j], "")
    for part in (str(path), *parts):
        assert part in msg


@pytest.mark.parametrize(
    ("new", "got"),
    [
        ("schema_version = 2\n", "got 2"),
        ('schema_version = "1"\n', "got '1'"),
        ("schema_version = true\n", "got True"),
        ("", "got 'missing'"),
    ],
)
def test_loader_rejects_other_schema_versions(tmp_path: Path, new: str, got: str) -> None:
    path, msg = _edited_file_error(tmp_path, "schema_version = 1\n", new)
    for part in (str(path), "field 'schema_version'", got):
        assert part in msg
    if new:
        assert "expected 1" in msg


@pytest.mark.parametrize("kind", ["missing", "directory", "not-utf8"])
def test_loader_reports_unreadable_file_by_name(tmp_path: Path, kind: str) -> None:
    path = tmp_path / "ex.toml"
    if kind == "directory":
        path.mkdir()
    elif kind == "not-utf8":
        # A description saved in a legacy encoding (cp1252 e-grave is not valid UTF-8).
        text = DEFAULT_EXERCISE_FILE.read_text(encoding="utf-8")
        path.write_bytes(
            text.replace("slow (pi/4 rad/s)", "lent (pi/4 rad/s, tr\xe8s)").encode("cp1252")
        )
    with pytest.raises(ExerciseFileError) as err:
        load_exercises(path)
    assert str(path) in str(err.value) and "cannot read exercise file" in str(err.value)


END_STOP_MARGIN_DEG = 5.0


def test_every_exercise_keeps_5_deg_from_end_stops_except_elbow_home(
    library: ExerciseLibrary,
) -> None:
    ranges = (("shoulder", rd.SHOULDER_FLEXION_RANGE_DEG), ("elbow", rd.ELBOW_FLEXION_RANGE_DEG))
    at_elbow_home: set[str] = set()
    assert len(library.exercises) == len(COMPLEXITY_LEVELS) * len(SPEED_LEVELS)
    for ex in library.exercises:
        for k, state in enumerate(ex.states, start=1):
            for (joint, (lo, hi)), value in zip(ranges, state.target_deg, strict=True):
                where = f"{ex.name} state {k} ({state.name}): {joint} {value!r} deg"
                assert lo <= value <= hi, where
                if joint == "elbow" and value == 0.0:
                    at_elbow_home.add(ex.name)
                    continue
                margin = END_STOP_MARGIN_DEG - 1e-9  # degrees(radians(x)) may round below x
                assert lo + margin <= value <= hi - margin, where
    # The one exception: elbow 0 deg is full extension, its end stop and the home position the
    # elbow's home limit switch marks (the arm hangs there at rest). Every exercise returns there.
    assert rd.ELBOW_FLEXION_RANGE_DEG[0] == 0.0
    assert at_elbow_home == set(library.names)


def _exercise(targets_deg, hold_s=0.0, repetitions=2, speed=1.0, accel=1e6) -> Exercise:
    return Exercise(
        complexity=1,
        speed_level=1,
        joint_speed_rad_s=speed,
        states=tuple(
            ExerciseState(f"s{k}", (math.radians(a), math.radians(b)), hold_s)
            for k, (a, b) in enumerate(targets_deg)
        ),
        repetitions=repetitions,
        tolerance_rad=math.radians(3.0),
        joint_acceleration_rad_s2=accel,
    )


def test_fsm_ramps_at_speed_and_transitions_on_measured_arrival():
    # 0.5 rad at 1 rad/s with dt = 0.01 s: 50 ticks; acceleration effectively unlimited.
    ex = _exercise([(math.degrees(0.5), 0.0), (0.0, 0.0)])
    fsm = ExerciseStateMachine(ex)
    out = None
    for _ in range(10):
        out = fsm.step(fsm.setpoint_rad, 0.01)
    assert out is not None
    assert out.theta_rad == pytest.approx([0.1, 0.0])
    assert out.dtheta_rad_s == pytest.approx([1.0, 0.0])
    assert out.state_index == 0
    for _ in range(39):
        out = fsm.step(out.theta_rad, 0.01)
    assert out.state_index == 0
    out = fsm.step(out.theta_rad, 0.01)  # tick 50: set point lands on 0.5, measured follows
    assert out.theta_rad == pytest.approx([0.5, 0.0])
    assert (out.state_index, out.state_name) == (1, "s1")


def test_fsm_waits_for_measured_joints():
    ex = _exercise([(10.0, 0.0), (0.0, 0.0)])
    fsm = ExerciseStateMachine(ex)
    for _ in range(500):
        out = fsm.step([0.0, 0.0], 0.01)  # the arm does not move
    assert out.theta_rad == pytest.approx([math.radians(10.0), 0.0])
    assert out.state_index == 0
    # 10 deg at 1 rad/s (0.01 rad a tick): the set point lands on the 18th tick and has waited
    # from that one on, 483 ticks.
    assert fsm.waiting_s == pytest.approx(483 * 0.01)
    out = fsm.step([math.radians(7.5), 0.0], 0.01)  # 2.5 deg short: within the 3 deg tolerance
    assert out.state_index == 1
    assert fsm.waiting_s == 0.0
    fsm.step([math.radians(7.5), 0.0], 0.01)
    assert fsm.waiting_s == 0.0  # ramping towards the next target is not waiting
    fsm.reset()
    fsm.step([0.0, 0.0], 0.01)
    out = fsm.step([math.radians(6.5), 0.0], 0.01)  # set point not yet there
    assert out.state_index == 0


def test_fsm_hold_repetitions_finish_and_reset():
    ex = _exercise([(5.0, 5.0), (0.0, 0.0)], hold_s=0.1, repetitions=2)
    fsm = ExerciseStateMachine(ex)
    ticks_at = {}
    out = fsm.step([0.0, 0.0], 0.01)
    for k in range(1, 2000):
        before = (out.state_index, out.repetition)
        out = fsm.step(out.theta_rad, 0.01)
        if (out.state_index, out.repetition) != before:
            ticks_at[(out.state_index, out.repetition)] = k
        if out.finished:
            break
    # 5 deg at 1 rad/s = 9 ticks (8.73), then 0.1 s hold = 10 more ticks.
    assert ticks_at[(1, 0)] == 8 + 10
    assert out.finished and out.repetition == 2 and out.state_index == 1
    held = fsm.step([0.3, 0.3], 0.01)
    assert held.theta_rad == pytest.approx([0.0, 0.0]) and held.dtheta_rad_s == pytest.approx(
        [0.0, 0.0]
    )
    fsm.reset()
    assert (fsm.state_index, fsm.repetition, fsm.finished) == (0, 0, False)


def test_fsm_resync_keeps_progress_and_starts_at_measured_state():
    ex = _exercise([(20.0, 0.0), (20.0, 40.0), (0.0, 0.0)])
    fsm = ExerciseStateMachine(ex)
    out = fsm.step([0.0, 0.0], 0.01)
    while out.state_index == 0:
        out = fsm.step(out.theta_rad, 0.01)
    fsm.resync([0.1, 0.2], [0.3, 0.0])
    assert fsm.state_index == 1
    assert fsm.setpoint_rad == pytest.approx([0.1, 0.2])


def test_ramp_is_acceleration_limited_and_lands_exactly():
    a, v_max, dt = math.radians(600.0), 3 * math.pi / 2, 0.001
    p, v = np.zeros(2), np.zeros(2)
    target = np.array([math.radians(130.0), math.radians(2.0)])
    dv_max = 0.0
    for _ in range(5000):
        p_new, v_new = ramp_step(p, v, target, v_max, a, dt)
        dv_max = max(dv_max, float(np.max(np.abs(v_new - v))))
        assert np.all(np.abs(v_new) <= v_max + 1e-12)
        p, v = p_new, v_new
    assert np.array_equal(p, target) and np.array_equal(v, np.zeros(2))
    assert dv_max <= 2.0 * a * dt


def test_peak_ramp_speed_trapezoid_and_triangle():
    # 2 rad/s at 10 rad/s^2 needs 0.4 rad to reach full speed.
    assert peak_ramp_speed_rad_s(1.0, 2.0, 10.0) == 2.0
    assert peak_ramp_speed_rad_s(0.4, 2.0, 10.0) == pytest.approx(2.0)
    assert peak_ramp_speed_rad_s(0.1, 2.0, 10.0) == pytest.approx(1.0)  # sqrt(10 * 0.1)
    assert peak_ramp_speed_rad_s(0.0, 2.0, 10.0) == 0.0
    with pytest.raises(ExerciseError):
        peak_ramp_speed_rad_s(0.1, 0.0, 10.0)


def test_state_machine_reaches_the_planned_move_speeds():
    # Shoulder 60 deg alone, then both joints (shoulder 60 -> 30, elbow 0 -> 90), then home:
    # at 270 deg/s and 600 deg/s^2 no move is long enough (122 deg) to reach the speed.
    accel, speed = math.radians(600.0), math.radians(270.0)
    ex = _exercise([(60.0, 0.0), (30.0, 90.0), (0.0, 0.0)], repetitions=1, speed=speed, accel=accel)
    assert ex.move_distances_rad() == pytest.approx(
        [math.radians(d) for d in (60.0, 30.0, 90.0, 30.0, 90.0)]
    )
    planned = ex.move_peak_speeds_rad_s()
    assert planned[0] == pytest.approx(math.sqrt(accel * math.radians(60.0)))
    assert max(planned) < speed
    fsm = ExerciseStateMachine(ex)
    out, fastest, dt = fsm.step([0.0, 0.0], 0.001), [0.0, 0.0], 0.001
    while not out.finished:
        out = fsm.step(out.theta_rad, dt)
        fastest = [max(f, abs(float(r))) for f, r in zip(fastest, out.dtheta_rad_s, strict=True)]
    assert fastest[0] == pytest.approx(planned[0], rel=0.01)
    assert fastest[1] == pytest.approx(planned[2], rel=0.01)


def test_exercise_validation():
    with pytest.raises(ExerciseError, match=r"elbow target must be within 0\.0\.\.135\.0"):
        ExerciseState("x", (0.0, math.radians(140.0)))
    with pytest.raises(ExerciseError, match="last state must return"):
        _exercise([(10.0, 0.0), (5.0, 0.0)])


# -------------------------------------------------------------------------------- impedance


def test_param_specs_declare_paper_ranges():
    specs = {s.name: s for s in IMPEDANCE_PARAM_SPECS}
    assert (specs["inertia_shoulder_kgm2"].min, specs["inertia_shoulder_kgm2"].max) == (0.05, 0.25)
    assert (specs["stiffness_elbow_nm"].min, specs["stiffness_elbow_nm"].max) == (20.0, 40.0)
    for s in IMPEDANCE_PARAM_SPECS:
        assert s.min <= s.default <= s.max and s.type is float and s.description and s.unit
    with pytest.raises(ParamError, match=r"stiffness_shoulder_nm must be within 20\.\.40 N m/rad"):
        ImpedanceParams(stiffness_shoulder_nm=50.0)
    with pytest.raises(ParamError, match="damping_elbow_nms"):
        ImpedanceParams(damping_elbow_nms="3")  # type: ignore[arg-type]  # a str, refused


def test_impedance_torque_eq6_hand_computed():
    p = ImpedanceParams(
        damping_shoulder_nms=5.0,
        damping_elbow_nms=3.0,
        stiffness_shoulder_nm=30.0,
        stiffness_elbow_nm=25.0,
        force_kp=1.0,
        force_kd_s=0.0,
    )
    ctrl = ImpedanceController(NO_GRAVITY, NO_FRICTION, CUFF, p)
    m = meas(theta_r=(0.5, 0.5), theta_o=(0.6, 0.45), dtheta_o=(0.2, 0.1))
    out = ctrl.step(m, DT)
    # Delta theta = (0.1, -0.05), rate (0.2, 0.1); no acceleration history yet.
    assert out.impedance_torque_nm == pytest.approx([30 * 0.1 + 5 * 0.2, -25 * 0.05 + 3 * 0.1])
    assert out.torque_nm == pytest.approx([4.0, -0.95])
    # The measured interaction torque is subtracted (e = tau_I - tau_O); gravity is added.
    ctrl = ImpedanceController(CHAIN, NO_FRICTION, CUFF, p)
    f = ((2.0, 0.0), (1.0, 0.0))
    out = ctrl.step(meas(theta_r=(0.5, 0.5), theta_o=(0.6, 0.45), dtheta_o=(0.2, 0.1), force=f), DT)
    tau_o = rd.cuff_interaction_torque([0.5, 0.5], f, CUFF)
    expected = np.array([4.0, -0.95]) - tau_o + rd.gravity_torque([0.5, 0.5], CHAIN)
    assert out.torque_nm == pytest.approx(expected)


def test_impedance_inertia_term_uses_filtered_deviation_acceleration():
    p = ImpedanceParams(
        inertia_shoulder_kgm2=0.2, inertia_elbow_kgm2=0.1, force_kp=1.0, force_kd_s=0.0
    )
    ctrl = ImpedanceController(NO_GRAVITY, NO_FRICTION, CUFF, p)
    out = None
    for k in range(1000):  # deviation accelerates at 2 rad/s^2 for 1 s (>> 1 / (2 pi 10 Hz))
        t = k * DT
        out = ctrl.step(meas(theta_o=(t * t, 0.0), dtheta_o=(2 * t, 0.0)), DT)
    assert out is not None
    t = 999 * DT
    expected = 0.2 * 2.0 + p.damping_shoulder_nms * 2 * t + p.stiffness_shoulder_nm * t * t
    assert out.impedance_torque_nm[0] == pytest.approx(expected, rel=1e-3)


def _stiffness_step_run(force_kd_s: float):
    p20 = ImpedanceParams(
        stiffness_shoulder_nm=20.0, stiffness_elbow_nm=20.0, force_kd_s=force_kd_s
    )
    ctrl = ImpedanceController(
        CHAIN, rd.FrictionParams((0.2, 0.1), (0.9, 0.6), (0.3, 0.15)), CUFF, p20
    )
    m = meas(theta_r=(0.8, 0.6), theta_o=(0.9, 0.7))  # Delta theta = 0.1 rad, at rest
    torques = [ctrl.step(m, DT).torque_nm for _ in range(100)]
    ctrl.set_params(dataclasses.replace(p20, stiffness_shoulder_nm=40.0, stiffness_elbow_nm=40.0))
    assert ctrl.params_in_force.stiffness_shoulder_nm == 20.0
    torques += [ctrl.step(m, DT).torque_nm for _ in range(250)]
    # After one time constant (0.25 s) K has covered 1 - 1/e of the way.
    k_after_tau = ctrl.params_in_force.stiffness_shoulder_nm
    torques += [ctrl.step(m, DT).torque_nm for _ in range(1750)]  # 8 time constants in all
    return ctrl, np.array(torques), k_after_tau


def test_stiffness_change_ramps_without_torque_jump():
    ctrl, torques, k_after_tau = _stiffness_step_run(force_kd_s=0.0)
    assert k_after_tau == pytest.approx(20 + 20 * (1 - math.exp(-1)), rel=1e-3)
    steps = np.abs(np.diff(torques, axis=0))
    # Without the ramp the torque would jump by the full k_p * 20 N m/rad * 0.1 rad = 1 N m.
    assert torques[-1] - torques[0] == pytest.approx([1.0, 1.0], rel=1e-3)
    assert steps.max() <= 1.0 * (1 - math.exp(-DT / 0.25)) * 1.001
    assert ctrl.params_in_force.stiffness_elbow_nm == pytest.approx(40.0, rel=1e-3)
    assert ctrl.params_target.stiffness_elbow_nm == 40.0
    # With the default derivative gain the force loop adds its own smooth share.
    _, torques, _ = _stiffness_step_run(force_kd_s=ImpedanceParams().force_kd_s)
    assert np.abs(np.diff(torques, axis=0)).max() < 0.01


def test_start_gives_no_derivative_kick():
    ctrl = ImpedanceController(
        NO_GRAVITY, NO_FRICTION, CUFF, ImpedanceParams(force_kp=1.0, force_kd_s=0.05)
    )
    ctrl.step(meas(dtheta_o=(0.0, 0.0)), DT)
    m = meas(theta_o=(0.05, 0.0), dtheta_o=(1.0, 0.0))
    ctrl.start(m)
    out = ctrl.step(m, DT)
    assert out.torque_nm == pytest.approx(out.impedance_torque_nm)  # no J or k_d contribution
    assert out.impedance_torque_nm == pytest.approx([30 * 0.05 + 5 * 1.0, 0.0])


@pytest.mark.parametrize("force_kd_s", [0.01, 0.05])
def test_force_loop_adds_kd_times_filtered_rate_of_force_error(force_kd_s: float) -> None:
    # Robot and operator at rest together; the forearm cuff's normal force ramps at 100 N/s, so
    # e = -tau_O ramps at -(r2 + l1, r2) * 100 N/s. de/dt is the finite difference through the
    # first-order 10 Hz low-pass, started at zero: rate * (1 - a^n) after n ticks,
    # a = exp(-2 pi 10 Hz dt).
    kp = 0.5
    params = ImpedanceParams(force_kp=kp, force_kd_s=force_kd_s)
    ctrl = ImpedanceController(NO_GRAVITY, NO_FRICTION, CUFF, params)
    rate = -100.0 * np.array([CUFF.fore_cuff_m + CUFF.l1_m, CUFF.fore_cuff_m])
    a = math.exp(-2.0 * math.pi * 10.0 * DT)
    out = None
    for n in range(300):
        out = ctrl.step(meas(force=((0.0, 0.0), (100.0 * n * DT, 0.0))), DT)
        assert out.force_error_nm == pytest.approx(rate * n * DT, abs=1e-12)
        expected = kp * out.force_error_nm + force_kd_s * rate * (1.0 - a**n)
        assert out.torque_nm == pytest.approx(expected, rel=1e-9, abs=1e-12)
    # 300 ticks are 19 filter time constants: the derivative share is k_d de/dt itself.
    assert out is not None
    assert out.torque_nm - kp * out.force_error_nm == pytest.approx(force_kd_s * rate, rel=1e-6)


def test_measurement_validation():
    with pytest.raises(ParamError, match="cuff_force_n"):
        RaupexMeasurement(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2))
    with pytest.raises(ParamError, match="theta_robot_rad"):
        RaupexMeasurement(
            np.array([0.0, np.nan]), np.zeros(2), np.zeros(2), np.zeros(2), np.zeros((2, 2))
        )


# ------------------------------------------------------------------------------ mode select


def _forces(n: float) -> np.ndarray:
    return np.array([[n, 0.0], [n, 0.0]])


def test_selector_threshold_hysteresis_and_dwell():
    params = ModeSelectorParams(
        window_s=1.0,
        enter_passive_force_n=3.0,
        exit_passive_force_n=1.0,
        exit_delay_s=2.0,
        min_dwell_s=2.0,
    )
    sel = ModeSelector(params)
    dt = 0.004
    schedule = [(3.0, 0.0), (3.0, 4.0), (3.0, 2.0), (4.0, 0.0)]
    switches = []
    t, mode = 0.0, sel.mode
    for duration, force in schedule:
        for _ in range(round(duration / dt)):
            t += dt
            new = sel.step(_forces(force), dt)
            if new != mode:
                switches.append((t, new))
                mode = new
    # 4 N from t = 3 s: the 1 s mean passes 3 N after 0.75 s. 2 N sits inside the hysteresis band.
    # 0 N from t = 9 s: the mean falls below 1 N after 0.5 s, then the 2 s exit delay.
    assert [m for _, m in switches] == ["passive", "active"]
    assert switches[0][0] == pytest.approx(3.75, abs=1.5 * dt)
    assert switches[1][0] == pytest.approx(11.5, abs=1.5 * dt)


def test_selector_dwell_blocks_quick_return():
    sel = ModeSelector(ModeSelectorParams(window_s=0.1, exit_delay_s=0.0, min_dwell_s=2.0))
    for _ in range(300):  # passive once the window is full, 0.1 s in
        sel.step(_forces(10.0), DT)
    assert sel.mode == "passive"
    for _ in range(1700):  # relaxed from 0.3 s: the dwell holds passive until 2.1 s
        assert sel.step(_forces(0.0), DT) == "passive"
    for _ in range(200):
        sel.step(_forces(0.0), DT)
    assert sel.mode == "active"


def test_selector_exit_needs_the_force_below_the_exit_threshold_even_without_delay():
    # With no exit delay the quiet time is zero at once; an effort above the exit threshold
    # must still keep passive mode (it returned to active when the dwell ran out).
    sel = ModeSelector(ModeSelectorParams(window_s=0.1, exit_delay_s=0.0, min_dwell_s=0.5))
    steps = [sel.step(_forces(10.0), DT) for _ in range(3000)]
    first = steps.index("passive")
    assert set(steps[first:]) == {"passive"}


def test_selector_decides_on_a_full_window_and_the_dwell_counts_from_a_switch():
    # At the start nothing has switched: a patient pushing from the first instant gets passive
    # mode as soon as the 1 s window holds their effort, not after the 2 s dwell; before the
    # window is full even a large force decides nothing.
    sel = ModeSelector(ModeSelectorParams(window_s=1.0, exit_delay_s=0.0, min_dwell_s=2.0))
    steps = [sel.step(_forces(40.0), DT) for _ in range(1200)]
    assert steps.index("passive") == pytest.approx(999, abs=1)
    # After that switch the dwell holds: relaxed 0.2 s after it (the mean below 1 N 0.975 s
    # later), passive stays until 2 s after the switch.
    steps = [sel.step(_forces(0.0), DT) for _ in range(3000)]
    assert steps.index("active") == pytest.approx(2000 - 201, abs=2)


def test_selector_exit_delay_keeps_passive_through_movement_reversals():
    sel = ModeSelector(ModeSelectorParams(window_s=0.5, exit_delay_s=2.0, min_dwell_s=0.0))
    for _ in range(1000):
        sel.step(_forces(5.0), DT)
    assert sel.mode == "passive"
    # The patient moves back and forth (4 s period): the signed mean dips below 1 N at each
    # reversal but never for 2 s.
    for k in range(8000):
        sel.step(_forces(5.0 * math.sin(2 * math.pi * 0.25 * k * DT)), DT)
        assert sel.mode == "passive"
    for _ in range(2600):  # relaxed: below 1 N after about 0.4 s, plus the 2 s delay
        sel.step(_forces(0.0), DT)
    assert sel.mode == "active"


def test_selector_signed_mean_ignores_alternating_forces():
    sel = ModeSelector(ModeSelectorParams(min_dwell_s=0.0))
    for k in range(3000):
        sel.step(_forces(20.0 if k % 2 else -20.0), DT)
    assert sel.mode == "active" and sel.mean_force_n < 0.1


def test_selector_fixed_settings_and_validation():
    sel = ModeSelector(setting="active")
    for _ in range(3000):
        assert sel.step(_forces(50.0), DT) == "active"
    sel.set_setting("passive")
    assert sel.step(_forces(0.0), DT) == "passive"
    with pytest.raises(ModeError, match=r"one of \('active', 'passive', 'automatic'\)"):
        sel.set_setting("manual")  # type: ignore[arg-type]  # not a setting: refused
    with pytest.raises(ModeError, match="hysteresis"):
        ModeSelectorParams(enter_passive_force_n=2.0, exit_passive_force_n=2.0)
    with pytest.raises(ParamError, match="window_s must be within"):
        ModeSelectorParams(window_s=0.0)


def _slow_exercise() -> Exercise:
    # Slow ramp so the active torque changes by only ~1e-3 N m per tick on its own.
    return _exercise([(90.0, 60.0), (0.0, 0.0)], speed=0.01, accel=0.1)


def _poc(blend_time_s: float, setting: ModeSetting = "active") -> PatientOrientedController:
    return PatientOrientedController(
        CHAIN,
        rd.FrictionParams((0.2, 0.1), (0.9, 0.6), (0.3, 0.15)),
        CUFF,
        _slow_exercise(),
        impedance_params=ImpedanceParams(force_kd_s=0.0),
        setting=setting,
        blend_time_s=blend_time_s,
    )


def _switch_run(blend_time_s: float):
    poc = _poc(blend_time_s)
    m = meas(theta_r=(0.5, 0.8), theta_o=(0.6, 0.85))  # operator 0.1 / 0.05 rad ahead
    torques, weights = [], []
    for k in range(1500):
        if k == 500:
            poc.set_mode_setting("passive")
        if k == 750:
            poc.set_mode_setting("active")  # reversal in the middle of the blend
        if k == 1000:
            poc.set_mode_setting("passive")
        cmd = poc.step(m, DT)
        torques.append(cmd.torque_nm)
        weights.append(cmd.passive_weight)
    return np.array(torques), np.array(weights)


def test_mode_switch_is_bumpless():
    hard, _ = _switch_run(0.0)
    # Without blending the torque steps by the difference of the two laws (k_p K dtheta ~ 1.5 N m).
    assert np.abs(np.diff(hard, axis=0)).max() > 1.0
    torques, weights = _switch_run(0.5)
    steps = np.abs(np.diff(torques, axis=0))
    assert steps.max() < 0.01
    assert weights[499] == 0.0 and 0.0 < weights[600] < 1.0 and weights[-1] == 1.0
    # Blend complete: the command is the impedance law alone (hard switch gives the same value).
    assert torques[-1] == pytest.approx(hard[-1])


def test_active_mode_starts_from_measured_posture():
    poc = _poc(0.5, setting="passive")
    m = meas(theta_r=(0.7, 0.3), dtheta_r=(0.0, 0.0))
    for _ in range(100):
        poc.step(m, DT)
    poc.set_mode_setting("active")
    cmd = poc.step(m, DT)
    assert cmd.setpoint is not None
    assert cmd.setpoint.theta_rad == pytest.approx([0.7, 0.3], abs=1e-6)
    assert cmd.setpoint.state_index == 0


def test_automatic_switch_on_effort_and_relaxed_arm_load_is_ignored():
    robot = rd.ChainParams(0.3, rd.MassProps(2.0, 0.12, 0.01), rd.MassProps(1.5, 0.11, 0.008))
    combined = rd.ChainParams(
        0.3,
        rd.combine(robot.link1, rd.MassProps(2.0, 0.16, 0.012)),
        rd.combine(robot.link2, rd.MassProps(1.7, 0.17, 0.02)),
    )
    poc = PatientOrientedController(
        combined,
        NO_FRICTION,
        CUFF,
        _slow_exercise(),
        robot_chain=robot,
        selector_params=ModeSelectorParams(window_s=0.2, min_dwell_s=0.3),
    )
    th = np.array([1.2, 0.9])
    g_arm = rd.gravity_torque(th, combined) - rd.gravity_torque(th, robot)
    relaxed = rd.cuff_force_from_torque(th, -g_arm, CUFF)  # tens of N of pure arm weight
    assert np.abs(relaxed).max() > 10.0
    for _ in range(800):
        cmd = poc.step(meas(theta_r=th, force=relaxed), DT)
    assert cmd.mode == "active" and cmd.mean_force_n < 0.1
    push = relaxed + rd.cuff_force_from_torque(th, np.array([2.0, 0.8]), CUFF)
    for _ in range(1000):
        cmd = poc.step(meas(theta_r=th, force=push), DT)
    assert cmd.mode == "passive" and cmd.passive_weight == 1.0


def test_active_tracking_torque_follows_its_pd_law_with_eq4_eq5_feedforward() -> None:
    # tau = K_p (theta* - theta_R) + K_d (dtheta* - dtheta_R) + G(theta_R) + tau_F(dtheta*),
    # built from the array references.
    gains = TrackingGains()
    kp, kd = np.array(gains.kp_nm_rad), np.array(gains.kd_nms_rad)
    angles = GRID_ANGLES_RAD[::3]
    # Set-point rates across the Coulomb smoothing; the measured rate enters linearly only.
    sp_rates = tuple(itertools.product((-1.5, 0.0, 0.02, 0.8), repeat=2))
    robot_rates = tuple(itertools.product((0.0, 0.8), repeat=2))
    # Exact-sign friction on the round-number chain, tanh-smoothed on the one with rotors.
    for chain, friction in (
        (GRID_CHAINS[0], GRID_FRICTIONS[0]),
        (GRID_CHAINS[1], GRID_FRICTIONS[1]),
    ):
        for sp, th in itertools.product(itertools.product(angles, repeat=2), repeat=2):
            for dsp, dth in itertools.product(sp_rates, robot_rates):
                setpoint = ExerciseSetpoint(np.array(sp), np.array(dsp), 0, "s0", 0, False)
                m = meas(theta_r=th, dtheta_r=dth)
                expected = (
                    kp * (np.array(sp) - th)
                    + kd * (np.array(dsp) - dth)
                    + rd.gravity_torque(th, chain)
                    + rd.friction_torque(dsp, friction)
                )
                tau = tracking_torque(setpoint, m, gains, chain, friction)
                assert tau == pytest.approx(expected, abs=1e-9)


def test_passive_mode_torque_contains_eq5_friction_at_the_robot_rate() -> None:
    friction = rd.FrictionParams((0.2, 0.1), (1.0, 0.5), (0.3, 0.1), smoothing_velocity_rad_s=0.0)

    def passive_torque(rate: tuple[float, float]) -> np.ndarray:
        poc = PatientOrientedController(CHAIN, friction, CUFF, _slow_exercise(), setting="passive")
        # Operator ahead of the robot and pushing; same rates, so eq. 6 sees no deviation rate.
        m = meas(theta_r=(0.5, 0.8), dtheta_r=rate, theta_o=(0.6, 0.85), force=_forces(2.0))
        cmd = poc.step(m, DT)
        assert (cmd.mode, cmd.passive_weight, cmd.setpoint) == ("passive", 1.0, None)
        return cmd.torque_nm

    # Eq. 5 at (0.5, -0.2) rad/s: (D_R + D_O) v + C_R sign(v) (as in test_friction_eq5).
    friction_nm = passive_torque((0.5, -0.2)) - passive_torque((0.0, 0.0))
    assert friction_nm == pytest.approx([1.25, -0.54])


# ---------------------------------------------------------------------------------- Kalman


def test_kalman_tracks_constant_rate_exactly_without_noise():
    kf = ConstantVelocityKalman()
    for k in range(1, 1501):
        kf.step(DT, 0.2 + 0.5 * k * DT)
    assert kf.angle_rad == pytest.approx(0.2 + 0.5 * 1.5, abs=1e-6)
    assert kf.rate_rad_s == pytest.approx(0.5, abs=1e-4)


def test_kalman_reduces_angle_noise_and_gyro_helps_rate():
    rng = np.random.default_rng(7)
    cfg = KalmanConfig()
    n = 2500
    t = np.arange(1, n + 1) * DT
    truth = 0.6 * np.sin(2 * math.pi * 1.0 * t)
    rate = 0.6 * 2 * math.pi * 1.0 * np.cos(2 * math.pi * 1.0 * t)
    z = truth + rng.normal(0.0, cfg.angle_noise_std_rad, n)
    gyro = rate + rng.normal(0.0, cfg.rate_noise_std_rad_s, n)
    a, b = ConstantVelocityKalman(cfg), ConstantVelocityKalman(cfg)
    est_a, est_b = [], []
    for k in range(n):
        est_a.append(a.step(DT, z[k]))
        est_b.append(b.step(DT, z[k], gyro[k]))
    ea, eb = np.array(est_a)[500:], np.array(est_b)[500:]
    angle_err = np.std(ea[:, 0] - truth[500:])
    assert angle_err < 0.5 * cfg.angle_noise_std_rad
    rate_err_a = np.sqrt(np.mean((ea[:, 1] - rate[500:]) ** 2))
    rate_err_b = np.sqrt(np.mean((eb[:, 1] - rate[500:]) ** 2))
    assert rate_err_b < 0.5 * rate_err_a
    p = b.covariance
    assert p == pytest.approx(p.T) and np.all(np.linalg.eigvalsh(p) > 0)


def test_kalman_dropout_predicts_and_validation():
    kf = ConstantVelocityKalman(angle_rad=1.0, rate_rad_s=2.0)
    kf.step(0.01, None)
    assert (kf.angle_rad, kf.rate_rad_s) == pytest.approx((1.02, 2.0))
    with pytest.raises(KalmanError, match="dt_s"):
        kf.predict(0.0)
    with pytest.raises(KalmanError, match="angle_noise_std_rad"):
        KalmanConfig(angle_noise_std_rad=-1.0)
    kf.reset(0.5)
    assert (kf.angle_rad, kf.rate_rad_s) == (0.5, 0.0)


@pytest.mark.parametrize("guide_in_passive", [False, True])
def test_passive_mode_guides_the_patient_through_the_exercise_only_when_asked(
    guide_in_passive: bool,
) -> None:
    # Fixed passive mode on a two-state exercise (30 deg, then back to 0 deg at the shoulder):
    # the robot never tracks a set point, but with the guide on the exercise goes on as the
    # patient's movement reaches each limit point.
    exercise = _exercise([(30.0, 0.0), (0.0, 0.0)], repetitions=1, speed=1.0, accel=10.0)
    poc = PatientOrientedController(
        CHAIN,
        rd.FrictionParams(),
        CUFF,
        exercise,
        setting="passive",
        guide_in_passive=guide_in_passive,
    )
    shoulder, guides = 0.0, []
    for _ in range(2000):
        cmd = poc.step(meas(theta_r=(shoulder, 0.0)), DT)
        assert cmd.mode == "passive" and cmd.setpoint is None, "passive mode tracks nothing"
        if cmd.guide is not None:
            guides.append(cmd.guide)
            shoulder = float(cmd.guide.theta_rad[0])  # the patient follows it; the robot, them
    if not guide_in_passive:
        assert not guides, "without the guide the exercise waits"
        return
    assert max(math.degrees(g.theta_rad[0]) for g in guides) == pytest.approx(30.0)
    assert guides[-1].finished, "reaching each limit point moved the exercise on to its end"
    assert math.degrees(guides[-1].theta_rad[0]) == pytest.approx(0.0, abs=1e-9)


def test_the_passive_guide_resumes_where_the_arm_is() -> None:
    # After a reset (a start after a pause, a new exercise) the guide's ramp starts at the
    # measured posture, as active mode's does: a wearer following it is not sent back to rest.
    exercise = _exercise([(30.0, 0.0), (0.0, 0.0)], repetitions=1, speed=1.0, accel=10.0)
    poc = PatientOrientedController(
        CHAIN, rd.FrictionParams(), CUFF, exercise, setting="passive", guide_in_passive=True
    )
    arm = (math.radians(33.8), math.radians(5.0))
    for _ in range(3):
        poc.step(meas(theta_r=arm), DT)
    poc.reset()
    cmd = poc.step(meas(theta_r=arm), DT)
    assert cmd.guide is not None
    assert cmd.guide.theta_rad == pytest.approx(arm, abs=math.radians(0.1))
