"""Myoshirt controllers (eq. 7-14), GA estimator (eq. 1-6), filters, profiles and sensor rates."""

from __future__ import annotations

import itertools
import math

import pytest

from sim.anthropometry import Person, arm_of
from sim.control.filters import FilterError, LowPass
from sim.control.ga_estimator import (
    AnchorGeometry,
    GaEstimator,
    GeometryError,
    gravity_torque,
    lever_arm,
    tendon_angle,
    tendon_length,
)
from sim.control.myoshirt import (
    PI,
    DirectForce,
    DirectForceFriction,
    ForceGains,
    ForceInput,
    GainError,
    IndirectForce,
    deadband,
    friction_feedforward,
)
from sim.devices.myoshirt import HARNESS, Myoshirt
from sim.engine import Engine
from sim.references import ProfileError, RampProfile, SineSweep, StepProfile

DT = 0.001


def _x(ref: float, meas: float, spool: float = 0.0, rate: float = 0.0, arm: float = 0.05):
    return ForceInput(ref, meas, spool, rate, arm)


# -- eq. 7-8: deadband and PI ---------------------------------------------------------------------
def test_deadband_shifts_the_error_by_3_newtons() -> None:
    assert [deadband(e) for e in (-10.0, -3.0, -1.0, 0.0, 2.9, 3.0, 5.5)] == [
        -7.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        2.5,
    ]


def test_pi_integrates_a_known_error_sequence() -> None:
    pi = PI(kp=0.5, ki=2.0, output_limit=100.0)
    outputs = [pi.step(e, DT) for e in (10.0, 10.0, -4.0, 0.0)]
    # u = kp e + ki sum(e dt): 5 + 0.02, 5 + 0.04, -2 + 0.032, 0 + 0.032
    assert outputs == pytest.approx([5.02, 5.04, -1.968, 0.032])
    pi.reset()
    assert pi.step(0.0, DT) == 0.0


def test_pi_anti_windup_stops_the_integral_at_the_bounds() -> None:
    pi = PI(kp=1.0, ki=100.0, output_limit=10.0, output_floor=-10.0)
    for _ in range(1000):
        pi.step(20.0, DT)  # kp e alone is beyond the limit: the integral must not grow
    assert pi.integral == 0.0
    assert pi.step(-1.0, DT) == pytest.approx(-1.0 - 0.1)  # so it answers a reversal at once
    for _ in range(100):
        pi.step(-5.0, DT)  # integral -0.1 - 0.5 k until -5 + integral would pass -10
    assert pi.integral == pytest.approx(-4.6)
    floored = PI(kp=1.0, ki=100.0, output_limit=10.0, output_floor=0.0)
    floored.step(-1.0, DT)  # a tension controller at its zero floor does not wind down
    assert floored.integral == 0.0


def test_gains_are_validated() -> None:
    with pytest.raises(GainError, match="kp"):
        ForceGains(-1.0, 1.0)
    with pytest.raises(ValueError, match="feedforward_gain"):
        IndirectForce(ForceGains(1.0, 1.0), math.nan, 30.0)


# -- eq. 9-14: each controller on a known error sequence -------------------------------------------
def test_df_adds_the_pi_to_the_reference_and_never_pushes() -> None:
    df = DirectForce(ForceGains(0.5, 2.0), force_limit_n=250.0)
    first = df.step(_x(100.0, 90.0), DT)  # e = 10 N, 7 N past the deadband
    second = df.step(_x(100.0, 90.0), DT)
    assert first.kind == "effort"
    assert first.value == pytest.approx(100.0 + 3.5 + 0.014)
    assert second.value == pytest.approx(100.0 + 3.5 + 0.028)
    assert df.step(_x(0.0, 80.0), DT).value == 0.0  # a tension command is never negative
    assert df.step(_x(240.0, 0.0), DT).value == 250.0  # nor above the drive


def test_dff_uses_the_friction_model_instead_of_the_reference() -> None:
    dff = DirectForceFriction(ForceGains(0.5, 2.0), force_limit_n=250.0)
    assert dff.step(_x(50.0, 49.0, spool=0.0), DT).value == pytest.approx(20.0)  # in band
    moving = dff.step(_x(50.0, 49.0, spool=2.0), DT).value
    assert moving == pytest.approx(0.93 * 2.0 + 10.6)


def test_friction_feedforward_is_eq_11() -> None:
    assert friction_feedforward(-5.0) == 20.0
    assert friction_feedforward(0.0) == 20.0
    assert friction_feedforward(0.59) == 20.0
    assert friction_feedforward(1.0) == pytest.approx(11.53)
    assert friction_feedforward(10.0) == pytest.approx(19.9)


def test_if_commands_a_speed_from_the_torque_error_plus_k_s() -> None:
    controller = IndirectForce(ForceGains(1.2, 3.0), feedforward_gain=4.0, speed_limit_rad_s=30.0)
    out = controller.step(_x(100.0, 90.0, rate=0.5, arm=0.05), DT)
    torque_error = 0.05 * 7.0
    assert out.kind == "velocity"
    assert out.value == pytest.approx(1.2 * torque_error + 3.0 * torque_error * DT + 4.0 * 0.5)


def test_if_does_not_pay_out_slack_cable() -> None:
    controller = IndirectForce(ForceGains(1.2, 3.0), feedforward_gain=4.0, speed_limit_rad_s=30.0)
    for _ in range(200):
        controller.step(_x(0.0, 60.0), DT)  # reference dropped: unwind
    assert controller.pi.integral < 0.0
    slack = controller.step(_x(0.0, 0.5), DT)  # tendon now slack, error inside the band
    assert slack.value == 0.0


def test_if_is_deactivated_inside_the_deadband() -> None:
    # Paper Fig. 5: inside the 3 N deadband the controller is deactivated. IF's integral is a
    # spool speed, so a held one would go on winding; inside the band only K_s remains.
    controller = IndirectForce(ForceGains(1.2, 3.0), feedforward_gain=4.0, speed_limit_rad_s=30.0)
    for _ in range(200):
        controller.step(_x(100.0, 80.0), DT)  # 20 N short: the integral winds up
    assert controller.pi.integral > 0.0
    inside = controller.step(_x(100.0, 98.0, rate=0.25), DT)
    assert inside.value == pytest.approx(4.0 * 0.25)
    still = controller.step(_x(100.0, 98.0), DT)
    assert still.value == 0.0  # the spool holds: the force stays where it entered the band


def test_the_device_hands_controllers_only_force_inputs() -> None:
    device = Myoshirt("wearable", mode="IF")
    engine = Engine(device, seed=0)
    seen: list[ForceInput] = []
    real = device._controllers["IF"].step

    def recording(x: ForceInput, dt_s: float):
        seen.append(x)
        return real(x, dt_s)

    device._controllers["IF"].step = recording
    engine.submit({"op": "start"})
    engine.run(0.05)
    assert len(seen) == 50
    for x in seen:
        assert type(x) is ForceInput
        assert all(type(getattr(x, f)) is float for f in x.__dataclass_fields__)


# -- eq. 1-6: GA estimator ------------------------------------------------------------------------
def test_tendon_geometry_by_hand() -> None:
    g = AnchorGeometry(h_m=0.25, k_m=0.08, phi_rad=0.0)
    # theta = 90 deg, phi = 0: A-R-U is a right angle, l = sqrt(h^2 + k^2).
    assert tendon_length(math.pi / 2, g) == pytest.approx(math.hypot(0.25, 0.08))
    assert tendon_angle(math.pi / 2, g) == pytest.approx(math.atan2(0.08, 0.25))
    assert lever_arm(math.pi / 2, g) == pytest.approx(0.25 * 0.08 / math.hypot(0.25, 0.08))
    assert gravity_torque(math.pi / 6, 4.0, 0.3) == pytest.approx(4.0 * 9.81 * 0.3 * 0.5)


def test_estimator_scales_with_support_and_never_asks_for_a_push() -> None:
    g = AnchorGeometry(h_m=0.25, k_m=0.08, phi_rad=0.0)
    half = GaEstimator(4.0, 0.3, g, 0.5)
    full = GaEstimator(4.0, 0.3, g, 1.0)
    assert half.reference_force(1.0) == pytest.approx(0.5 * full.reference_force(1.0))
    force, arm = full.reference(math.pi / 2)
    assert force == pytest.approx(4.0 * 9.81 * 0.3 / lever_arm(math.pi / 2, g))
    assert arm == pytest.approx(lever_arm(math.pi / 2, g))
    assert full.reference_force(-0.2) == 0.0


def test_259_5_newtons_for_the_95th_percentile_male() -> None:
    arm = arm_of(Person(1.87, 128.8, "male"))
    tau = gravity_torque(math.pi / 2, arm.mass_kg, arm.extended_com_m)
    assert tau == pytest.approx(20.0, abs=0.3)  # paper II-A: tau_a = 20 N m
    force = GaEstimator(arm.mass_kg, arm.extended_com_m, HARNESS, 1.0).reference_force(math.pi / 2)
    assert force == pytest.approx(259.5, abs=0.01)


def test_geometry_is_validated() -> None:
    with pytest.raises(GeometryError, match="k_m"):
        AnchorGeometry(0.25, 0.5, 0.0)
    with pytest.raises(GeometryError, match="support_fraction"):
        GaEstimator(4.0, 0.3, HARNESS, 1.5)


# -- filters and profiles ---------------------------------------------------------------------------
def test_low_pass_step_response_is_exact() -> None:
    lp = LowPass(10.0, DT)
    y = [lp.step(1.0) for _ in range(100)]
    assert y[-1] == pytest.approx(1.0 - math.exp(-2 * math.pi * 10.0 * 0.1))


def test_filter_arguments_are_validated() -> None:
    with pytest.raises(FilterError, match="cutoff_hz"):
        LowPass(0.0, DT)


def test_sine_sweep_acceleration_is_the_second_derivative() -> None:
    sweep = SineSweep((0.5, 1.0), offset=0.8, amplitude=0.7, periods=2, lead_in_s=1.0)
    h = 1e-4
    for t in (0.5, 1.3, 2.9, 5.2, 5.9):
        value, rate, accel = sweep.kinematics(t)
        assert value == pytest.approx(sweep.value(t))
        assert rate == pytest.approx((sweep.value(t + h) - sweep.value(t - h)) / (2 * h), abs=1e-6)
        numeric = (sweep.value(t + h) - 2 * sweep.value(t) + sweep.value(t - h)) / h**2
        assert accel == pytest.approx(numeric, abs=1e-3)
        assert sweep.accel(t) == pytest.approx(accel)
    assert sweep.kinematics(0.5) == (0.8, 0.0, 0.0)  # lead-in holds the offset
    with pytest.raises(ProfileError, match="lead_in_s"):
        SineSweep((1.0,), 0.0, 1.0, lead_in_s=-1.0)


def test_testbench_profiles_eq_15_and_16() -> None:
    step, ramp = StepProfile(), RampProfile()
    assert [step.value(t) for t in (1.0, 5.0, 9.0, 13.0, 73.0)] == [15.0, 0.0, 30.0, 0.0, 150.0]
    assert [ramp.value(t) for t in (-1.0, 1.0, 3.0, 6.0, 6.5)] == [0.0, 50.0, 150.0, 150.0, 0.0]


# -- sensor rates -----------------------------------------------------------------------------------
def test_imu_updates_every_2_5_ms_and_the_load_cell_every_tick() -> None:
    device = Myoshirt("wearable", mode="IF")
    engine = Engine(device, seed=5)
    rows: list[dict[str, float]] = []
    engine.add_observer(lambda s: rows.append(dict(s.signals)))
    engine.run(1.0)
    imu = [r["theta_meas_rad"] for r in rows]
    load = [r["force_meas_n"] for r in rows]
    imu_updates = sum(1 for a, b in itertools.pairwise(imu) if a != b)
    load_updates = sum(1 for a, b in itertools.pairwise(load) if a != b)
    assert imu_updates == pytest.approx(400, abs=1)
    assert load_updates == len(rows) - 1
