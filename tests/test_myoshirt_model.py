"""The Myoshirt MJCF, its plant parameters, the tendon and the drive (sim/devices/myoshirt*.py)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from sim.anthropometry import arm_of
from sim.control.ga_estimator import GaEstimator, lever_arm
from sim.devices import myoshirt_model as mdl
from sim.devices.myoshirt import GAINS, HARNESS, Myoshirt
from sim.safety import ActuatorCommand, CommandKind

VARIANTS = ("wearable", "testbench")


def _device(variant: str, mode: str = "DF", seed: int = 3) -> Myoshirt:
    device = Myoshirt(variant, mode=mode)
    device.reset(seed)
    return device


def _tick(device: Myoshirt, command: ActuatorCommand, t_s: float) -> None:
    device.sense(t_s)
    device.drive_wearer(t_s)
    device.actuate(command)
    device.advance()


# -- loading -------------------------------------------------------------------------------------
@pytest.mark.parametrize("variant", VARIANTS)
def test_both_variants_load_with_their_names(variant: str) -> None:
    model = _device(variant).model
    names = [
        mdl.SPOOL_JOINT,
        mdl.TENDON,
        mdl.DRIVE_CURRENT,
        mdl.DRIVE_SPEED,
        mdl.DRIVE_SPEED_INTEGRAL,
    ]
    kinds = [mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_TENDON] + [
        mujoco.mjtObj.mjOBJ_ACTUATOR
    ] * 3
    for name, kind in zip(names, kinds, strict=True):
        assert mujoco.mj_name2id(model, kind, name) >= 0, name
    assert model.opt.timestep == pytest.approx(0.001)


def test_asset_files_load_and_match_the_generator() -> None:
    texts = mdl.asset_texts()
    for name, text in texts.items():
        path = mdl.ASSET_DIR / name
        assert path.read_text() == text, (
            f"{name} is stale: run python -m sim.devices.myoshirt_model"
        )
        model = mujoco.MjModel.from_xml_path(str(path))
        assert model.ntendon == 1


# -- noisy drive: no warnings, the tendon never pushes ------------------------------------------
@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("kind", ["effort", "velocity"])
def test_one_second_of_noisy_commands_raises_no_warning_and_never_pushes(
    variant: str, kind: CommandKind
) -> None:
    device = _device(variant)
    limit = device.plant.force_limit_n if kind == "effort" else device.plant.max_spool_speed_rad_s
    rng = np.random.default_rng(0)
    d = device.data
    for i in range(1000):
        value = float(np.clip(rng.normal(0.3 * limit, 0.5 * limit), -limit, limit))
        _tick(device, ActuatorCommand((value,), (kind,), True), i * 1e-3)
        assert device.signals()["force_true_n"] >= 0.0
        # The tendon's pull on the spool points back towards the acromion (negative along the
        # slide), never away from it: elastic part from MuJoCo plus the viscous part applied.
        assert d.qfrc_spring[device._spool_dof] + d.qfrc_applied[device._spool_dof] <= 1e-9
    assert [w.number for w in d.warning] == [0] * len(d.warning)
    assert np.all(np.isfinite(d.qpos))


def test_viscous_part_acts_only_while_taut_and_never_makes_tension_negative() -> None:
    device = _device("testbench")
    d, tendon = device.data, device._tendon
    rest = device._rest_m
    # Slack and lengthening fast: no force at all (MuJoCo's own tendon damping would pull here).
    d.qpos[device._spool_qpos] = -0.01
    d.qvel[device._spool_dof] = 1.0
    mujoco.mj_forward(device.model, d)
    assert d.ten_length[tendon] < rest
    assert device._tension_now() == 0.0
    assert device._damping_force == 0.0
    # Barely taut and shortening fast: the damper would push; the total is held at zero.
    d.qpos[device._spool_qpos] = 1e-4
    d.qvel[device._spool_dof] = -1.0
    mujoco.mj_forward(device.model, d)
    stretch = d.ten_length[tendon] - rest
    assert stretch > 0.0
    assert device._tension_now() == pytest.approx(0.0, abs=1e-9)
    assert device._damping_force == pytest.approx(-device._stiffness * stretch)
    # Taut and lengthening: Kelvin-Voigt k s + c ds/dt.
    d.qvel[device._spool_dof] = 0.1
    mujoco.mj_forward(device.model, d)
    expected = device._stiffness * stretch + device._damping * d.ten_velocity[tendon]
    assert device._tension_now() == pytest.approx(expected)


# -- start-up and the unpowered condition ------------------------------------------------------
@pytest.mark.parametrize("variant", VARIANTS)
def test_reset_winds_the_tendon_just_taut(variant: str) -> None:
    device = _device(variant)
    d = device.data
    assert d.ten_length[device._tendon] == pytest.approx(device._rest_m, abs=1e-9)
    assert device.signals()["force_true_n"] == pytest.approx(0.0, abs=1e-6)
    if variant == "wearable":
        assert d.qpos[device._shoulder_qpos] == pytest.approx(math.radians(50.0))
        assert d.qpos[device._spool_qpos] > 0.01  # slack of the hanging-arm rest length wound in


def test_unpowered_wearer_has_the_tendon_unhooked() -> None:
    device = _device("wearable", mode="unpowered")
    for i in range(500):
        # Winding hard would pull a hooked tendon to hundreds of newtons.
        _tick(device, ActuatorCommand((10.0,), ("velocity",), True), i * 1e-3)
        assert device.signals()["force_true_n"] == 0.0


# -- the drive ------------------------------------------------------------------------------------
def test_speed_loop_reaches_its_set_point_against_friction() -> None:
    device = _device("wearable", mode="unpowered")  # unhooked: only friction and inertia load it
    for i in range(200):
        _tick(device, ActuatorCommand((5.0,), ("velocity",), True), i * 1e-3)
    spool_speed = device.data.qvel[device._spool_dof] / device.plant.spool_radius_m
    assert spool_speed == pytest.approx(5.0, abs=0.05)  # the integral removes the friction droop


def test_current_loop_is_a_first_order_lag() -> None:
    device = _device("testbench")
    _tick(device, ActuatorCommand((100.0,), ("effort",), True), 0.0)
    tau = device.plant.current_time_constant_s
    expected = 100.0 * (1.0 - math.exp(-device.control_dt_s / tau))
    assert device.applied_efforts()[0] == pytest.approx(expected, rel=1e-6)


# -- plant numbers and gain rules ----------------------------------------------------------------
def test_plant_derived_values_by_hand() -> None:
    plant = mdl.Plant()
    assert plant.force_limit_n == pytest.approx(5.0 * 0.0369 * 26.0 * 0.81 / 0.015)  # 259.06 N
    assert plant.reflected_mass_kg == pytest.approx((4.9e-6 * 676 + 2.3e-6) / 0.015**2)  # 14.73 kg
    j = plant.reflected_mass_kg * 0.015**2
    omega = 2 * math.pi * 40.0
    assert plant.speed_gain == pytest.approx(j * omega)
    assert plant.speed_integral_gain == pytest.approx(j * omega**2 / 4)
    assert plant.damping_n_s_m("wearable") == pytest.approx(0.1 * 3950.0 / (2 * math.pi))
    assert plant.capstan_factor("testbench") == pytest.approx(math.exp(0.05 * math.pi) - 1)
    # Paying out, the arm end is the high-tension end: T_drive = T_arm e^(-mu beta).
    assert plant.capstan_factor_paying_out("testbench") == pytest.approx(
        1 - math.exp(-0.05 * math.pi)
    )
    static, kinetic = plant.friction_base_n("testbench")
    assert static - kinetic == pytest.approx(20.0 - 10.6)


def test_plant_rejects_unphysical_values() -> None:
    with pytest.raises(mdl.PlantError, match="gear_efficiency"):
        mdl.Plant(gear_efficiency=1.5)
    with pytest.raises(ValueError, match="spool_radius_m"):
        mdl.Plant(spool_radius_m=0.0)


def test_if_gains_follow_the_decade_rule() -> None:
    plant = mdl.Plant()
    omega_c = 2 * math.pi * plant.speed_bandwidth_hz / 10
    bench_arm = lever_arm(math.pi / 2, HARNESS)
    crossover = plant.stiffness_testbench_n_m * plant.spool_radius_m * GAINS.if_kp * bench_arm
    assert crossover == pytest.approx(omega_c)
    assert GAINS.if_ki == pytest.approx(GAINS.if_kp * omega_c / 10)
    # K_s holds F_ga while the arm moves: about the tendon kinematics at mid-range, plus the
    # compliance share (h sin(rho) / r alone is 3.96 at 50 deg).
    assert 3.5 < GAINS.if_ks < 5.5


def test_df_gains_keep_their_phase_margin_on_both_plants() -> None:
    plant = mdl.Plant()
    omega_n = math.sqrt(plant.stiffness_wearable_n_m / plant.reflected_mass_kg)
    assert GAINS.resonance_wearable_hz == pytest.approx(omega_n / (2 * math.pi))
    assert GAINS.df_ki / GAINS.df_kp == pytest.approx(omega_n / 10)
    assert GAINS.df_phase_margin_deg >= 45.0
    stiffer = mdl.design_gains(
        mdl.Plant(loss_factor_testbench=0.3), HARNESS, arm_of(mdl.SIZING_PERSON)
    )
    assert stiffer.df_kp > GAINS.df_kp  # more damping on the bench allows more gain


def test_harness_is_sized_for_259_5_newtons() -> None:
    arm = arm_of(mdl.SIZING_PERSON)
    assert HARNESS.h_m == pytest.approx(arm.upper_arm.length_m - 0.05)
    estimator = GaEstimator(arm.mass_kg, arm.extended_com_m, HARNESS, 1.0)
    assert estimator.reference_force(math.pi / 2) == pytest.approx(259.5, abs=0.01)


def test_hooking_the_tendon_attaches_it_just_taut() -> None:
    device = _device("wearable", mode="unpowered")
    device.data.qpos[device._shoulder_qpos] = math.radians(15.0)  # arm lowered: path longer
    mujoco.mj_step1(device.model, device.data)
    device.set_mode("IF")
    assert device.data.ten_length[device._tendon] == pytest.approx(device._rest_m, abs=1e-9)
    assert device.signals()["force_true_n"] == pytest.approx(0.0, abs=1e-6)
