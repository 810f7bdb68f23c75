"""The simulated wearer (sim/patient.py): profile, internal model, adaptation, reproducibility."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.devices.myoshirt import Myoshirt
from sim.engine import Engine
from sim.patient import MotorControl, PatientError, PatientProfile, VolitionalTorque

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
