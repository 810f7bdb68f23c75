"""The simulated wearer (sim/patient.py): profile, internal model, adaptation, reproducibility."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sim.devices.myoshirt import Myoshirt
from sim.engine import Engine
from sim.patient import (
    ComputedTorqueVolition,
    MotorControl,
    PatientError,
    PatientProfile,
    VolitionalTorque,
)

DT = 0.001
QUIET = MotorControl(noise_nm=0.0, signal_noise_fraction=0.0)


def _wearer(
    seed: int = 0, impairment: float = 0.0, params: MotorControl | None = None, scale=None
) -> VolitionalTorque:
    rng = np.random.default_rng(seed)
    return VolitionalTorque((0.5,), impairment, DT, rng, params, gravity_scale_nm=scale)


def _run(wearer: VolitionalTorque, n: int, error: float = 0.0) -> list[float]:
    """n ticks of a 1 Hz, 0.5 rad sine plan with the arm ``error`` below it."""
    w = 2 * math.pi
    out = []
    for i in range(n):
        t = i * DT
        target, rate, accel = (
            0.8 + 0.5 * math.sin(w * t),
            0.5 * w * math.cos(w * t),
            -0.5 * w * w * math.sin(w * t),
        )
        gravity = 10.0 * math.sin(target)
        out.append(
            wearer.step((target - error,), (rate,), (target,), (rate,), (accel,), (gravity,))[0]
        )
    return out


# -- profile ------------------------------------------------------------------------------------
def test_profile_fields_are_validated_by_name() -> None:
    with pytest.raises(PatientError, match="height_m"):
        PatientProfile(height_m=3.0)
    with pytest.raises(PatientError, match="unknown patient field"):
        PatientProfile.from_mapping({"heigth_m": 1.7})
    with pytest.raises(PatientError, match="impairment"):
        PatientProfile.from_mapping({"impairment": "high"})
    assert PatientProfile.from_mapping({"height_m": 1.8}).height_m == 1.8


def test_motor_control_parameters_are_validated() -> None:
    with pytest.raises(PatientError, match="damping_ratio"):
        MotorControl(damping_ratio=-1.0)
    with pytest.raises(PatientError, match="inertia_kgm2"):
        VolitionalTorque((0.0,), 0.0, DT, np.random.default_rng(0))


# -- behaviour ------------------------------------------------------------------------------------
def test_reproducible_by_seed() -> None:
    assert _run(_wearer(seed=4), 300) == _run(_wearer(seed=4), 300)
    assert _run(_wearer(seed=4), 300) != _run(_wearer(seed=5), 300)


def test_full_impairment_gives_zero_voluntary_torque() -> None:
    wearer = _wearer(impairment=1.0)
    wearer.reset((0.8,), (10.0 * math.sin(0.8),))
    assert wearer.torque == (0.0,)
    assert all(t == 0.0 for t in _run(wearer, 500, error=0.3))


def test_starts_holding_the_posture() -> None:
    wearer = _wearer(params=QUIET)
    wearer.reset((0.8,), (7.0,))
    assert wearer.torque[0] == pytest.approx(1.05 * 7.0)


def test_feed_forward_is_the_plan_inverse_dynamics_on_time() -> None:
    """Arm exactly on the plan, no noise: tau_b = (1 + eps)(I accel + gravity), the activation
    lag inverted (no residual delay)."""
    wearer = _wearer(params=QUIET)
    w = 2 * math.pi
    wearer.reset((0.8,), (10.0 * math.sin(0.8),))
    torques = _run(wearer, 1000)
    for i in (250, 500, 900):
        t = i * DT
        target = 0.8 + 0.5 * math.sin(w * t)
        expected = 1.05 * (0.5 * -0.5 * w * w * math.sin(w * t) + 10.0 * math.sin(target))
        assert torques[i] == pytest.approx(expected, abs=1e-6)


def test_feedback_corrects_a_sensed_error_after_the_delay() -> None:
    quiet = _run(_wearer(params=QUIET), 100)
    low = _run(_wearer(params=QUIET), 100, error=0.1)
    delay = round(QUIET.feedback_delay_s / DT)
    assert low[delay - 2] == pytest.approx(quiet[delay - 2])  # not yet sensed
    assert low[99] > quiet[99]  # the arm is low: more torque


def test_gravity_gain_learns_a_posture_dependent_load() -> None:
    wearer = _wearer(params=QUIET, scale=(10.0,))
    _run(wearer, 1500, error=0.05)  # arm persistently low: the weight is underestimated
    assert wearer.gravity_gain[0] > 0.0
    without = _wearer(params=QUIET)
    _run(without, 1500, error=0.05)
    assert without.gravity_gain[0] == 0.0  # no scale: a constant load is learned instead


def _arm_in_field(
    wearer: VolitionalTorque,
    seconds: float,
    frequency_hz: float,
    field_nms: float,
    field_off_s: float = math.inf,
) -> tuple[np.ndarray, float]:
    """A 1-DOF arm (the wearer's 0.5 kg m^2, no weight) in a viscous field -b dtheta, tracking a
    0.5 rad sine at ``frequency_hz``; the field is switched off at ``field_off_s``. The tracking
    error per tick [rad] (plan minus arm) and the learned velocity gain when the field went
    off (or at the end)."""
    w = 2 * math.pi * frequency_hz
    theta = rate = 0.0
    errors = []
    learned = math.nan
    for i in range(round(seconds / DT)):
        t = i * DT
        target = 0.5 * math.sin(w * t)
        plan_rate = 0.5 * w * math.cos(w * t)
        tau = wearer.step((theta,), (rate,), (target,), (plan_rate,), (-w * w * target,), (0.0,))
        if t < field_off_s:
            field, learned = field_nms * rate, wearer.velocity_gain[0]
        else:
            field = 0.0
        rate += (tau[0] - field) / 0.5 * DT
        theta += rate * DT
        errors.append(target - theta)
    return np.array(errors), learned


def _rms_per_period(errors: np.ndarray, frequency_hz: float) -> list[float]:
    n = round(1.0 / frequency_hz / DT)
    return [float(np.sqrt(np.mean(errors[k : k + n] ** 2))) for k in range(0, len(errors), n)]


def test_learns_a_viscous_force_field_and_shows_its_after_effect() -> None:
    """Shadmehr and Mussa-Ivaldi's experiment on one joint: in a 2 N m s/rad field the wearer
    learns the field and tracks as well as without it, far better than a wearer who learns no
    velocity load; removed, the learned field pushes the arm ahead of the plan (after-effect)."""
    errors, learned = _arm_in_field(_wearer(params=QUIET), 34.0, 0.5, 2.0, field_off_s=30.0)
    fixed = _wearer(params=replace(QUIET, learns_velocity_loads=False))
    unlearned = _rms_per_period(_arm_in_field(fixed, 30.0, 0.5, 2.0)[0], 0.5)
    per_period = _rms_per_period(errors, 0.5)
    assert learned == pytest.approx(2.0, rel=0.05)
    assert per_period[14] < 0.1 * unlearned[14]  # the last field period
    plan_rate = np.cos(np.pi * np.arange(len(errors)) * DT)
    lag = errors * plan_rate  # > 0: the arm behind the plan
    assert float(np.mean(lag[:2_000])) > 0.0  # first field period: the arm lags
    assert float(np.mean(lag[30_000:32_000])) < 0.0  # first period after: it leads
    assert per_period[15] > 5.0 * per_period[14]


@pytest.mark.parametrize("frequency_hz", [0.1, 1.0, 2.0])
def test_velocity_learning_without_a_field_does_not_degrade_tracking(frequency_hz: float) -> None:
    """No field: what the velocity gain picks up (the plan's start, the 5 % inertia error) must
    not make tracking worse than a wearer who learns no velocity load, up to 2 Hz."""
    learning = _wearer(params=QUIET)
    fixed = _wearer(params=replace(QUIET, learns_velocity_loads=False))
    seconds = 20.0 / min(frequency_hz, 1.0)
    late = round(seconds / DT) - round(2.0 / frequency_hz / DT)
    with_learning = _arm_in_field(learning, seconds, frequency_hz, field_nms=0.0)[0][late:]
    without = _arm_in_field(fixed, seconds, frequency_hz, field_nms=0.0)[0][late:]
    assert np.sqrt(np.mean(with_learning**2)) < 1.2 * np.sqrt(np.mean(without**2)) + 1e-3


def test_an_impaired_wearer_learns_what_their_weaker_drive_must_add() -> None:
    """Impairment scales the whole drive, the learned load too: at capacity 0.5 the wearer
    needs twice the gain for the same field, and learns it."""
    wearer = _wearer(impairment=0.5, params=replace(QUIET, strength_nm=500.0))
    _, learned = _arm_in_field(wearer, 60.0, 0.5, 2.0)
    assert 0.5 * learned == pytest.approx(2.0, rel=0.15)


def test_velocity_learning_holds_while_the_drive_is_at_full_strength() -> None:
    """At 3 Hz the plan asks more torque than the 50 N m strength: the error then says nothing
    about the field, and the gain must not wind up (with ample strength it learns it)."""
    _, learned_weak = _arm_in_field(_wearer(params=QUIET), 30.0, 3.0, 2.0)
    strong = _wearer(params=replace(QUIET, strength_nm=500.0))
    _, learned_strong = _arm_in_field(strong, 30.0, 3.0, 2.0)
    assert abs(learned_weak) < 0.5
    assert learned_strong == pytest.approx(2.0, rel=0.1)


def test_two_joints_learn_as_two_single_joints() -> None:
    """The learner keeps one delay line per joint: a two-joint wearer on two motions gives the
    torques of two one-joint wearers on each."""
    pair = VolitionalTorque((0.5, 0.2), 0.0, DT, np.random.default_rng(0), QUIET)
    singles = [VolitionalTorque((i,), 0.0, DT, np.random.default_rng(0), QUIET) for i in (0.5, 0.2)]
    for k in range(3000):
        t = k * DT
        plan = [(0.5 * math.sin(w * t), 0.5 * w * math.cos(w * t)) for w in (2.0, 9.0)]
        # The arm lags its plan by a velocity-shaped error: something to learn.
        lag = (0.02 * plan[0][1], 0.01 * plan[1][1])
        theta = [q - e for (q, _), e in zip(plan, lag, strict=True)]
        rates = [v for _, v in plan]
        accels = [-(w**2) * q for (q, _), w in zip(plan, (2.0, 9.0), strict=True)]
        both = pair.step(theta, rates, [q for q, _ in plan], rates, accels, (0.0, 0.0))
        for j, single in enumerate(singles):
            one = single.step(
                (theta[j],), (rates[j],), (plan[j][0],), (rates[j],), (accels[j],), (0.0,)
            )
            assert both[j] == pytest.approx(one[0], abs=1e-12)
    assert all(abs(g) > 0.01 for g in pair.velocity_gain)


def test_reset_forgets_the_learned_field() -> None:
    wearer = _wearer(params=QUIET)
    _arm_in_field(wearer, 5.0, 1.0, 2.0)
    assert wearer.velocity_gain[0] > 0.5
    wearer.reset((0.0,))
    assert wearer.velocity_gain == (0.0,)
    fresh = _wearer(params=QUIET)
    fresh.reset((0.0,))
    assert _arm_in_field(wearer, 2.0, 1.0, 2.0)[0].tolist() == (
        _arm_in_field(fresh, 2.0, 1.0, 2.0)[0].tolist()
    )


# -- computed-torque form ------------------------------------------------------------------------
M = ((2.0, 0.5), (0.5, 1.0))
"""A coupled two-joint inertia matrix [kg m^2]."""


def _limb(
    seed: int = 0, impairment: float = 0.0, params: MotorControl | None = QUIET
) -> ComputedTorqueVolition:
    rng = np.random.default_rng(seed)
    return ComputedTorqueVolition(2, impairment, DT, rng, params, noise_inertia_kgm2=0.5)


def _accelerate(
    limb: ComputedTorqueVolition, n: int, accel: tuple[float, float]
) -> list[tuple[float, ...]]:
    """n ticks of a constant-acceleration plan from rest, the arm exactly on it."""
    out = []
    for i in range(n):
        t = i * DT
        q = (0.5 * accel[0] * t * t, 0.5 * accel[1] * t * t)
        v = (accel[0] * t, accel[1] * t)
        out.append(limb.step(M, q, v, q, v, accel))
    return out


def test_computed_torque_is_the_inertia_matrix_times_the_acceleration_command() -> None:
    """No noise, on the plan: u settles to (1 + eps) ddtheta_plan = 1.05 (1, -2) rad/s^2, so
    tau = M u = (2 x 1.05 - 0.5 x 2.1, 0.5 x 1.05 - 2.1) = (1.05, -1.575) N m."""
    limb = _limb()
    torques = _accelerate(limb, 1000, (1.0, -2.0))
    assert limb.acceleration == pytest.approx((1.05, -2.1), abs=1e-9)
    assert torques[-1] == pytest.approx((1.05, -1.575), abs=1e-9)


def test_computed_torque_maps_the_unit_inertia_law_exactly() -> None:
    """With noise: the same seed gives the unit-inertia law's output, mapped by M; the torque
    noise is referred to the law through noise_inertia_kgm2 (0.15 N m / 0.5 kg m^2)."""
    limb = _limb(seed=3, params=None)
    base = MotorControl()
    law = VolitionalTorque(
        (1.0, 1.0),
        0.0,
        DT,
        np.random.default_rng(3),
        MotorControl(strength_nm=500.0, noise_nm=base.noise_nm / 0.5),
    )
    assert limb.law.params.noise_nm == pytest.approx(0.3)
    for i in range(300):
        theta = (0.1 * math.sin(i * DT), 0.2)
        plan = ((0.3, 0.4), (0.0, 0.0), (0.0, 0.0))
        tau = limb.step(M, theta, (0.0, 0.0), *plan)
        u = law.step(theta, (0.0, 0.0), *plan, (0.0, 0.0))
        assert limb.acceleration == u
        assert tau == (2.0 * u[0] + 0.5 * u[1], 0.5 * u[0] + 1.0 * u[1])


def test_computed_torque_is_clipped_to_strength_times_capacity() -> None:
    limb = _limb(impairment=0.5)  # 50 N m healthy: 25 N m left
    assert limb.strength_nm == 25.0
    assert limb.clip((30.0, -10.0)) == (25.0, -10.0)
    # 100 rad/s^2 on M: about 260 N m asked at the shoulder, far beyond the 25 N m.
    torques = _accelerate(limb, 200, (100.0, 100.0))
    assert torques[-1] == (25.0, 25.0)
    assert limb.torque(M, (-100.0, 0.0)) == (-25.0, -25.0)


def test_computed_torque_with_full_impairment_is_zero() -> None:
    limb = _limb(impairment=1.0)
    assert limb.capacity == 0.0 and limb.strength_nm == 0.0
    torques = _accelerate(limb, 200, (50.0, -50.0))
    assert all(t == (0.0, 0.0) for t in torques)


def test_computed_torque_arguments_are_validated() -> None:
    with pytest.raises(PatientError, match="noise_inertia_kgm2"):
        ComputedTorqueVolition(2, 0.0, DT, np.random.default_rng(0), noise_inertia_kgm2=0.0)
    with pytest.raises(PatientError, match="n must be"):
        ComputedTorqueVolition(0, 0.0, DT, np.random.default_rng(0), noise_inertia_kgm2=1.0)
    with pytest.raises(PatientError, match="gravity_scale_rad_s2"):
        ComputedTorqueVolition(
            2,
            0.0,
            DT,
            np.random.default_rng(0),
            noise_inertia_kgm2=1.0,
            gravity_scale_rad_s2=(1.0,),
        )
    with pytest.raises(PatientError, match="mass_matrix"):
        _limb().torque(((1.0, 0.0),), (0.0, 0.0))


# -- on the Myoshirt, unpowered ----------------------------------------------------------------------
def test_unpowered_wearer_tracks_without_overshooting_the_amplitude() -> None:
    device = Myoshirt("wearable", mode="unpowered")
    engine = Engine(device, seed=1)
    engine.submit({"op": "select_exercise", "exercise": {"kind": "sine", "frequency_hz": 0.5}})
    engine.tick()
    engine.submit({"op": "start"})
    rows: list[tuple[float, float]] = []
    engine.add_observer(lambda s: rows.append((s.signals["theta_rad"], s.signals["theta_ref_rad"])))
    engine.run(6.0)
    theta, ref = np.array(rows[2000:]).T
    assert math.degrees(theta.max()) < 90.0 + 3.0  # the reference peaks at 90 deg
    assert math.degrees(theta.min()) > 10.0 - 3.0
    assert math.degrees(np.sqrt(np.mean((theta - ref) ** 2))) < 6.0
