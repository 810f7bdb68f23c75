"""The 4-DOF cable-driven exoskeleton (paper 002) on the engine: drives, sensors, wearer, eq. 9.

Wang, Li, Chen, Zhang: six cables, four from the shoulder cuff to the upper-arm cuff (3-DOF
shoulder), two from the upper-arm cuff to the forearm cuff (elbow). MJCF, names and the fitting
to a body: :mod:`sim.devices.cable4_model`; routing, kinematics, QP and control law:
``sim/control/cable4_*.py``; numbers and sources: assets/cable4/README.md ("On the engine").

Wearer: by default the passive humanoid robotic arm of the paper's experiments (sec. IV-A; the de
Leva reference male's segments, zero voluntary torque). A :class:`~sim.patient.PatientProfile` puts
the simulated person of :mod:`sim.patient` in the exoskeleton instead; with impairment < 1 they
follow the exercise with their own joint torques (:class:`~sim.patient.ComputedTorqueVolition` on
the four hinges, mapped through the arm's joint-space inertia, :meth:`Cable4._arm_mass_matrix`). The
true body may differ from the anthropometric estimate the controller uses by the profile's
``body_error`` (mass, as for the other devices).

Drives (:class:`WinchDrives`, one per cable, tension-only). The paper commands motor torques
(eq. 9) and measures the tensions with load cells, but closes no tension loop on them, so a drive
is modelled as a current-controlled geared motor on a winch: the delivered tension follows the
command through a first-order lag (``TENSION_TIME_CONSTANT_S``, electrical and Bowden-cable
dynamics lumped) and is never negative. Chosen over an explicit rotor inertia: the reflected
rotor inertia of a geared winch (order 10 kg at the cable) with a stiff steel cable makes a
spring-mass mode near 5 Hz whose parameters the paper gives no hint of, while the lag keeps what
matters for eq. 9 (a torque source with finite bandwidth). The winch reels in at most
``REEL_SPEED_M_S``; when a span shortens faster, or while the drive is disabled (a back-drivable
gear-motor pays cable out but never reels it in), the cable goes slack: it delivers no tension
until the winch has taken the slack up. The supervised command is what each drive receives;
disabling the drives commands zero at once, and the tension decays with the lag.

Sensors (each with its rate and noise, the controller sees only these):

* a load cell per cable (``LOAD_CELL_*``), every 1 kHz tick, white noise and the acquisition
  card's quantisation: the fluctuation the paper reports in Fig. 7;
* an encoder per winch motor (``ENCODER_COUNTS_PER_M``): the cable paid out from the spool,
  whole counts, so the measured free length is the span plus any slack, and its rate is the
  difference quotient through a ``CABLE_SPEED_FILTER_HZ`` low-pass. These feed eq. 9 (the paper
  controls in cable-length coordinates and deliberately does without the pose);
* two IMUs on the upper-arm and forearm cuffs (``IMU_*``), as in sec. IV-A: cuff orientation
  with white rotation noise at 100 Hz. The joint angles q1..q4 (signals, safety, the figures)
  follow from Table I's inverse kinematics of the two orientations (:func:`imu_joint_angles`):
  the maximum a-posteriori shoulder angles under the IMU noise and a Gaussian prior at the plan
  (``IMU_PRIOR_DEG``; the rest posture while idle), q4 in closed form. At q2 = 0 the cuff
  orientation fixes only q1 + q3 (Table I's gimbal), so no pose sensor can tell how the
  humanoid's hinges share a rotation about that axis (the simulated hinges do share it, and
  drift apart along it with nothing but joint damping to stop them); the estimate keeps the
  plan's split there and puts the pose error in the observable directions. Away from q2 = 0 it
  is the pose's own angles (the prior shifts them by a fraction (noise / prior / sin q2)^2).
  The Table II safety test is therefore on the pose (:func:`table_ii_distance`), not on the
  split.

Exercises (``select_exercise``): :mod:`sim.devices.cable4_exercise` turns the request into a
plan (paper segments, waypoints or rest, with the pretension hold, lead-in and return) and
refuses it before anything moves, against Table II at the control period and this wearer's
force-closure workspace (DeviceError names the joint, the sample, its time and the range). Plans
are cached per request, since the engine validates twice before it selects. ``start`` plays the
exercise from its beginning (after a pause too: a paused exoskeleton has let the arm down); the
reference holds the end pose afterwards.

Safety (docs/safety.md, "Cable exoskeleton"): over-tension on the filtered load cells trips
torque off; a slack cable is reported, not tripped (turning every drive off would slacken all
of them); a measured joint outside Table II, or a measured pose outside the force-closure
workspace for longer than ``CLOSURE_DEBOUNCE_S``, trips torque off; an encoder length far from
the plan trips torque off (a slipped cable or a broken encoder); NaN guard, e-stop and the loop
deadline are the engine's. No trip holds: with cables only, there is no posture to hold that the
controller could not; torque off lets the arm hang.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from typing import Any, ClassVar

import mujoco
import numpy as np

from sim.anthropometry import GRAVITY_M_S2, Arm, arm_of, scaled_arm
from sim.control.cable4_cables import CABLE_NAMES, N_CABLES, ForceClosureWorkspace
from sim.control.cable4_controller import (
    Cable4Command,
    Cable4ControlError,
    Cable4Controller,
    Cable4Gains,
    CableMeasurement,
    JointReference,
)
from sim.control.cable4_kinematics import (
    JOINT_LABELS,
    N_JOINTS,
    TABLE_II,
    ArmDynamics,
    ArmLoadModel,
    chain_frames,
)
from sim.control.cable4_tension import F_MAX_N, F_MIN_N
from sim.devices import cable4_model as mdl
from sim.devices.base import Device, DeviceError
from sim.devices.cable4_exercise import (
    REST_EXERCISE,
    REST_Q,
    ExercisePlan,
    PathSampler,
    check_plan,
    completed_repetitions,
    plan_exercise,
)
from sim.params import ParamSpec, ParamTable
from sim.patient import ComputedTorqueVolition, PatientError, PatientProfile
from sim.safety import ActuatorCommand, CommandKind, SafetyLimits, SafetyReading

# -- drives -----------------------------------------------------------------------------------------
TENSION_TIME_CONSTANT_S = 0.005
"""Lag of the delivered tension behind the command [s] (about 30 Hz): a current-controlled geared
DC motor (current loop near 1 kHz) pulling a steel cable through a Bowden sheath, whose
compliance and friction set the slower part (stated estimate; the paper gives no drive data)."""
REEL_SPEED_M_S = 0.4
"""Fastest reel-in of a winch [m/s]: a 15 mm spool behind 20:1 on a motor near 5000 rpm under
load (stated estimate); the experiment's cable speeds stay below 0.05 m/s."""
DRIVE_LIMIT_N = F_MAX_N
"""Largest tension a drive is allowed to command [N]: the paper's cable limit (sec. III)."""

# -- sensors ----------------------------------------------------------------------------------------
LOAD_CELL_FULL_SCALE_N = 100.0
"""Load-cell range [N] (a 10 kg S-beam class cell, above the 60 N cable limit)."""
LOAD_CELL_NOISE_N = 0.5
"""White noise of a load-cell reading [N], 0.5 % of full scale: strain-gauge amplifier noise plus
the vibration of a cable running through a sheath (stated estimate; the paper: "the sensor data
will fluctuate greatly", Fig. 7)."""
LOAD_CELL_ADC_BITS = 12
"""Resolution of the tension acquisition card over +-full scale (a 12-bit PCI card, sec. IV-A)."""
ENCODER_COUNTS_PER_M = 2000.0 * 20.0 / (2.0 * math.pi * 0.015)
"""Encoder counts per metre of cable: 500-line quadrature encoder (2000 counts per motor turn),
20:1 gear, 15 mm spool radius (stated estimates): about 2.4 um per count."""
CABLE_SPEED_FILTER_HZ = 100.0
"""Low-pass on the encoders' 1 ms difference quotient (the ldot of eq. 9)."""
IMU_PERIOD_S = 0.01
"""IMU orientation output period [s] (100 Hz, a common AHRS rate; the paper gives none)."""
IMU_NOISE_DEG = 0.2
"""White rotation noise of each IMU's orientation, per axis [deg] (MEMS AHRS class)."""
IMU_PRIOR_DEG = 5.0
"""Spread of the joint-angle estimator's prior around the plan [deg]: the scale of a tracking
error (the estimator's weight is IMU noise / this, floored at 0.01 for a noiseless IMU)."""
TENSION_MONITOR_HZ = 50.0
"""First-order low-pass of the load cells that the safety readings use: it keeps one noisy
sample from tripping (its noise is 0.4 x the raw) and delays a real overload by ~3 ms."""

# -- safety -----------------------------------------------------------------------------------------
OVER_TENSION_TRIP_N = 61.5
"""Default trip level of the filtered load cells [N]: the 60 N cable limit plus 1.5 N, the
filtered noise's 7 sigma, so that a cable commanded at its limit does not trip on noise."""
SLACK_REPORT_N = 1.0
"""A cable commanded at least the 2 N preload whose filtered load cell reads below this [N] is
reported slack (half the preload: five sigma of the filtered noise below it)."""
WORKSPACE_TOLERANCE_DEG = 2.0
"""A measured pose this far (rotation angle) from the nearest pose inside Table II trips [deg]:
ten sigma of the IMU noise; the noisy rest pose, on two Table II limits at once, stays within
0.8 deg (tested)."""
CLOSURE_DEBOUNCE_S = 0.02
"""A measured pose outside the force-closure workspace for longer than this trips [s] (two IMU
samples, so one noisy sample at the boundary does not)."""
LENGTH_ERROR_TRIP_MM = 100.0
"""An encoder length this far from the planned length trips [mm]: far beyond any tracking error
(eq. 9 saturates at 30 mm), so it means a slipped cable or a broken encoder."""
DEADLINE_S = 0.010
"""A tick this late trips torque off [s]: the drives hold their last tension meanwhile, and ten
periods is where the loop's fastest mode (about 200 1/s) would have acted twice unobserved."""

CONTROL_PERIODS_S = (0.001, 0.002)
"""Control periods the device runs at [s]: 1 kHz (default) or 500 Hz."""

_FAULT_KINDS = ("load_cell_nan", "encoder_nan")
_OPTION_RANGES: dict[str, tuple[float, float]] = {
    "tension_time_constant_s": (0.0005, 0.1),
    "reel_speed_m_s": (0.001, 5.0),
    "load_cell_noise_n": (0.0, 10.0),
    "imu_noise_deg": (0.0, 5.0),
}
_OPTIONS = (*_OPTION_RANGES, "control_dt_s", "sensor_noise")
HUMANOID_ARM = "humanoid_arm"
"""``set_patient({"id": "humanoid_arm"})`` puts the passive humanoid arm back in."""

TENSION_SIGNALS = tuple(f"tension_{n}_n" for n in CABLE_NAMES)
TENSION_CMD_SIGNALS = tuple(f"tension_cmd_{n}_n" for n in CABLE_NAMES)
TENSION_TRUE_SIGNALS = tuple(f"tension_true_{n}_n" for n in CABLE_NAMES)
JOINT_SIGNALS = tuple(f"q{j + 1}_rad" for j in range(N_JOINTS))
JOINT_REF_SIGNALS = tuple(f"q{j + 1}_ref_rad" for j in range(N_JOINTS))
JOINT_TRUE_SIGNALS = tuple(f"q{j + 1}_true_rad" for j in range(N_JOINTS))

_EFFORT: tuple[CommandKind, ...] = tuple("effort" for _ in range(N_CABLES))
_TENSION_READING_NAMES = tuple(
    f"tension of cable {name} (load cell, {TENSION_MONITOR_HZ:g} Hz low-pass)"
    for name in CABLE_NAMES
)
_LENGTH_READING_NAMES = tuple(
    f"length error of cable {name} (encoder vs plan)" for name in CABLE_NAMES
)
_IDLE_COMMAND = ActuatorCommand((0.0,) * N_CABLES, _EFFORT, enabled=False)


def _specs() -> list[ParamSpec]:
    return [
        ParamSpec("kp_n_m", 2000.0, 0.0, 10000.0, "N/m", "K_p of eq. 9, every cable", 1.0),
        ParamSpec("kd_ns_m", 200.0, 0.0, 1000.0, "N s/m", "K_d of eq. 9, every cable", 1.0),
        ParamSpec(
            "tension_trip_n",
            OVER_TENSION_TRIP_N,
            5.0,
            LOAD_CELL_FULL_SCALE_N,
            "N",
            "filtered load-cell tension that trips torque off",
            0.0,
        ),
        ParamSpec(
            "workspace_tolerance_deg",
            WORKSPACE_TOLERANCE_DEG,
            0.0,
            10.0,
            "deg",
            "measured joint excess beyond Table II that trips torque off",
            0.0,
        ),
    ]


# -- the drives ---------------------------------------------------------------------------------------


class WinchDrives:
    """Six tension-only winch drives: a first-order tension loop, a reel-in speed limit, slack.

    Per cable, with L the cable paid out beyond the sheath (what the encoder sees) and l the
    free span (MuJoCo's tendon length), the slack is s = L - l >= 0. The winch reels in at
    v_in = ``reel_speed_m_s`` while driven (0 while disabled) and pays out as pulled, so
    ``s <- max(0, s - (ldot + v_in) dt)``: taut and driven, s stays 0 unless the span shortens
    faster than the winch reels. The delivered tension is the lagged command while taut and 0
    while slack.

    Args:
        time_constant_s: tension-loop lag [s], > 0.
        reel_speed_m_s: fastest reel-in [m/s], > 0.
        dt_s: physics step [s].
    """

    SLACK_M = 1e-6
    """Slack above this counts (one micrometre; float noise of a resting span stays below)."""

    def __init__(self, time_constant_s: float, reel_speed_m_s: float, dt_s: float) -> None:
        self.alpha = 1.0 - math.exp(-dt_s / time_constant_s)
        self.reel_speed_m_s = reel_speed_m_s
        self.dt_s = dt_s
        self.reset()

    def reset(self) -> None:
        """Disabled, no tension, no slack."""
        self.command_n = np.zeros(N_CABLES)
        self.enabled = False
        self.loop_n = np.zeros(N_CABLES)
        self.slack_m = np.zeros(N_CABLES)

    def set_command(self, tensions_n: np.ndarray, enabled: bool) -> None:
        """The supervised command [N] (6,); disabled drives are commanded zero."""
        self.enabled = enabled
        if enabled:
            # maximum/minimum: the same as np.clip (NaN passes through), without its wrapper.
            np.minimum(np.maximum(tensions_n, 0.0), DRIVE_LIMIT_N, out=self.command_n)
        else:
            self.command_n[:] = 0.0

    def step_tension(self) -> np.ndarray:
        """Advance the tension loops one physics step; the tension each cable delivers [N] (6,)."""
        self.loop_n += self.alpha * (self.command_n - self.loop_n)
        return np.where(self.slack_m > self.SLACK_M, 0.0, self.loop_n)

    def take_up(self, span_rate_m_s: np.ndarray) -> None:
        """Update the slack after a physics step in which the spans moved at ``span_rate_m_s``."""
        reel = self.reel_speed_m_s if self.enabled else 0.0
        self.slack_m = np.maximum(0.0, self.slack_m - (span_rate_m_s + reel) * self.dt_s)


def _quantise(raw_n: float, lsb_n: float, full_scale_n: float) -> float:
    """A load-cell reading [N]: whole ADC steps (half to even, as np.round), clipped to the
    range; non-finite values pass through as np.rint and np.clip would pass them."""
    steps = float(round(raw_n / lsb_n)) if math.isfinite(raw_n) else raw_n / lsb_n
    return min(max(steps * lsb_n, -full_scale_n), full_scale_n)


def _encoder_length(paid_out_m: float, origin_m: float) -> float:
    """The length an encoder reports [m]: whole counts of the cable paid out since ``origin_m``
    (np.floor semantics; a non-finite length passes through)."""
    x = (paid_out_m - origin_m) * ENCODER_COUNTS_PER_M
    counts = float(math.floor(x)) if math.isfinite(x) else x
    return origin_m + counts / ENCODER_COUNTS_PER_M


def _low_pass(state: list[float], value: list[float], alpha: float) -> list[float]:
    """One step of the first-order low-pass y += alpha (x - y), per entry."""
    return [y + alpha * (x - y) for y, x in zip(state, value, strict=True)]


def _restart_broken(state: list[float], reading: list[float]) -> None:
    """Restart the non-finite filter entries whose reading is finite again, in place."""
    for i, (y, x) in enumerate(zip(state, reading, strict=True)):
        if not math.isfinite(y) and math.isfinite(x):
            state[i] = x


def _as_index(ids: tuple[int, ...]) -> slice | np.ndarray:
    """MuJoCo ids as an index: a slice where they are consecutive (a view, several times cheaper
    per tick than fancy indexing), else an integer array."""
    if list(ids) == list(range(ids[0], ids[0] + len(ids))):
        return slice(ids[0], ids[0] + len(ids))
    return np.array(ids)


# -- the IMU joint angles -------------------------------------------------------------------------------


def _residual_rotation(
    measured: Sequence[Sequence[float]], model: Sequence[Sequence[float]]
) -> tuple[float, float, float]:
    """Rotation vector of measured model^T [rad] (angles below pi), both given as rows.

    On Python floats: the estimators below call it a few times per IMU sample, where a numpy
    call per 3 x 3 product costs more than the arithmetic.
    """
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = measured
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = model
    # Entries of P = M R^T that the logarithm reads: its skew part and its trace.
    p01 = m00 * r10 + m01 * r11 + m02 * r12
    p02 = m00 * r20 + m01 * r21 + m02 * r22
    p10 = m10 * r00 + m11 * r01 + m12 * r02
    p12 = m10 * r20 + m11 * r21 + m12 * r22
    p20 = m20 * r00 + m21 * r01 + m22 * r02
    p21 = m20 * r10 + m21 * r11 + m22 * r12
    trace = (
        (m00 * r00 + m01 * r01 + m02 * r02)
        + (m10 * r10 + m11 * r11 + m12 * r12)
        + (m20 * r20 + m21 * r21 + m22 * r22)
    )
    wx, wy, wz = 0.5 * (p21 - p12), 0.5 * (p02 - p20), 0.5 * (p10 - p01)
    s = math.sqrt(wx * wx + wy * wy + wz * wz)
    if s < 1e-12:
        return wx, wy, wz
    c = max(-1.0, min(1.0, (trace - 1.0) / 2.0))
    k = math.atan2(s, c) / s
    return wx * k, wy * k, wz * k


def _rotation_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector [rad] (Rodrigues)."""
    angle = math.sqrt(float(w @ w))
    if angle < 1e-12:
        return np.eye(3)
    k = w / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * kx + (1.0 - math.cos(angle)) * (kx @ kx)


def _solve_small(a: list[list[float]], b: list[float]) -> list[float]:
    """x with a x = b for a non-singular 1 x 1 .. 3 x 3 matrix (Cramer's rule)."""
    if len(b) == 1:
        return [b[0] / a[0][0]]
    if len(b) == 2:
        (a00, a01), (a10, a11) = a
        det = a00 * a11 - a01 * a10
        return [(b[0] * a11 - a01 * b[1]) / det, (a00 * b[1] - b[0] * a10) / det]
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    b0, b1, b2 = b
    # Cofactors of the first column, reused for det and x0.
    c00, c10, c20 = a11 * a22 - a12 * a21, a02 * a21 - a01 * a22, a01 * a12 - a02 * a11
    det = a00 * c00 + a10 * c10 + a20 * c20
    x0 = (b0 * c00 + b1 * c10 + b2 * c20) / det
    x1 = a00 * (b1 * a22 - a12 * b2) - b0 * (a10 * a22 - a12 * a20) + a02 * (a10 * b2 - b1 * a20)
    x2 = a00 * (a11 * b2 - b1 * a21) - a01 * (a10 * b2 - b1 * a20) + b0 * (a10 * a21 - a11 * a20)
    return [x0, x1 / det, x2 / det]


def _normal_matrix(
    axes: Sequence[Sequence[float]], residual: Sequence[float], damping: float
) -> tuple[list[list[float]], list[float]]:
    """(E^T E + damping I, E^T residual) for E with the given columns (the joint axes)."""
    dots = [[zi[0] * zj[0] + zi[1] * zj[1] + zi[2] * zj[2] for zj in axes] for zi in axes]
    for i in range(len(axes)):
        dots[i][i] += damping
    rx, ry, rz = residual
    return dots, [z[0] * rx + z[1] * ry + z[2] * rz for z in axes]


def imu_joint_angles(
    upper_arm_rot: np.ndarray,
    forearm_rot: np.ndarray,
    prior_rad: np.ndarray,
    dh: Any,
    weight: float,
    iterations: int = 4,
) -> np.ndarray:
    """Table I joint angles q1..q4 [rad] (4,) from the cuff orientations in frame 0 (eq. 1-3).

    Shoulder: the maximum a-posteriori angles for a measured R_3 with white rotation noise and a
    Gaussian prior at ``prior_rad``, i.e. the minimiser of ||log(R_3,meas R_3(q)^T)||^2 +
    weight^2 ||q - prior||^2 (weight = noise / prior spread), by Gauss-Newton steps
    dq = (E^T E + weight^2 I)^-1 (E^T w - weight^2 (q - prior)), w the rotation vector of the
    residual in frame 0, E = [z_1 z_2 z_3]. Where the pose pins q down (|q2| well above the
    weight) the prior shifts it by a fraction (weight / sin q2)^2; at q2 = 0, where E loses rank
    (z_1 = z_3), the unobservable q1 - q3 direction stays at the prior instead of following the
    noise. Elbow: R_3^T R_4 = Rx(-pi/2) Rz(q4), so q4 follows in closed form.

    Args:
        upper_arm_rot: measured R_3 (3, 3). forearm_rot: measured R_4 (3, 3).
        prior_rad: the prior's centre (4,) [rad]; only q1..q3 are used.
        dh: Table I lengths (``DHParameters``); the rotations do not depend on them.
        weight: noise-to-prior ratio, > 0 [-].
        iterations: Gauss-Newton steps, >= 1.
    """
    measured = np.asarray(upper_arm_rot, dtype=float).tolist()
    prior = np.asarray(prior_rad, dtype=float).tolist()
    q = list(prior)
    w2 = weight * weight
    for _ in range(iterations):
        frames = chain_frames(q, dh)
        residual = _residual_rotation(measured, frames.rotation_rows[2])
        gram, gradient = _normal_matrix(frames.axis_rows[:3], residual, w2)
        for j in range(3):
            gradient[j] -= w2 * (q[j] - prior[j])
        step = _solve_small(gram, gradient)
        for j in range(3):
            q[j] += step[j]
    # R_3^T R_4's first column, rotated by Rx(+pi/2): (cos q4, sin q4, 0).
    fore = np.asarray(forearm_rot, dtype=float).tolist()
    col = [sum(measured[i][k] * fore[i][0] for i in range(3)) for k in range(3)]
    q[3] = math.atan2(-col[2], col[0])
    return np.array(q)


def table_ii_distance(
    upper_arm_rot: np.ndarray, q_rad: np.ndarray, dh: Any, iterations: int = 6
) -> float:
    """Rotation angle from a measured R_3 to the nearest shoulder pose inside Table II [rad].

    Table II bounds the exoskeleton's mechanism, i.e. the cuff's pose, not the angles one
    parametrisation gives it: near q2 = 0 a measured pose fixes little more than q1 + q3, and
    the estimated split scatters with the IMU noise (std about noise / |sin q2|). So a pose
    counts as inside if some q1..q3 within Table II reproduces it. From the estimate ``q_rad``
    (q3 clipped into its range with q1 taking the difference, which keeps the pose at q2 = 0):
    damped Gauss-Newton steps on the joints not pressed against a bound, clipped into the box.
    Every iterate lies in the box, so the smallest residual angle is an upper bound on the
    distance (within the IMU noise of it inside Table II, tested).
    """
    lo = TABLE_II.lower_rad[:3]
    hi = TABLE_II.upper_rad[:3]
    measured = np.asarray(upper_arm_rot, dtype=float).tolist()
    q = np.asarray(q_rad, dtype=float).tolist()
    q3 = min(max(q[2], lo[2]), hi[2])
    q[0] += (q[2] - q3) * math.cos(q[1])
    q[2] = q3
    q[:3] = [min(max(q[j], lo[j]), hi[j]) for j in range(3)]
    best = math.inf
    for k in range(iterations + 1):
        frames = chain_frames(q, dh)
        residual = _residual_rotation(measured, frames.rotation_rows[2])
        best = min(best, math.sqrt(sum(x * x for x in residual)))
        if k == iterations:
            break
        step = _bounded_step(frames.axis_rows[:3], residual, q, lo, hi)
        q[:3] = [min(max(q[j] + step[j], lo[j]), hi[j]) for j in range(3)]
    return best


def _bounded_step(
    axes: Sequence[Sequence[float]],
    residual: Sequence[float],
    q: Sequence[float],
    lo: Sequence[float],
    hi: Sequence[float],
) -> list[float]:
    """Damped Gauss-Newton step of q1..q3 [rad] on the joints not pressed against a bound."""
    free = [True, True, True]
    step = [0.0, 0.0, 0.0]
    for _ in range(3):
        idx = [j for j in range(3) if free[j]]
        gram, rhs = _normal_matrix([axes[j] for j in idx], residual, 4e-4)
        step = [0.0, 0.0, 0.0]
        for j, x in zip(idx, _solve_small(gram, rhs), strict=True):
            step[j] = x
        blocked = [
            (q[j] <= lo[j] and step[j] < 0.0) or (q[j] >= hi[j] and step[j] > 0.0) for j in range(3)
        ]
        if not any(b and f for b, f in zip(blocked, free, strict=True)):
            break
        free = [f and not b for b, f in zip(blocked, free, strict=True)]
        if not any(free):
            return [0.0, 0.0, 0.0]
    return step


# -- the device ----------------------------------------------------------------------------------------


class Cable4(Device):
    """The 4-DOF cable-driven exoskeleton on a passive humanoid arm or a simulated person.

    Args:
        patient: None for the passive humanoid robotic arm (the paper's set-up), else the
            simulated person wearing it (right arm).
        mode: "pd_ff" (eq. 9: PD in cable-length coordinates + QP feedforward tensions).
        **options: ``control_dt_s`` (0.001 default, or 0.002), ``tension_time_constant_s``,
            ``reel_speed_m_s``, ``load_cell_noise_n``, ``imu_noise_deg`` (ranges in
            ``_OPTION_RANGES``; defaults the module constants), ``sensor_noise`` (bool, default
            True; False zeroes the load-cell and IMU noise).
    """

    name: ClassVar[str] = "cable4"
    modes: ClassVar[tuple[str, ...]] = ("pd_ff",)

    def __init__(
        self, patient: PatientProfile | None = None, mode: str = "pd_ff", **options: Any
    ) -> None:
        super().__init__()
        if patient is not None and not isinstance(patient, PatientProfile):
            raise DeviceError(f"patient must be a PatientProfile, got {type(patient).__name__}")
        self._configure(options)
        self.actuator_names = mdl.ACTUATOR_NAMES
        self.params = ParamTable(_specs())
        self.limits = SafetyLimits(
            effort_limits=(DRIVE_LIMIT_N,) * N_CABLES,
            velocity_limits=(self.reel_speed_m_s,) * N_CABLES,
            deadline_s=DEADLINE_S,
            deadline_category="torque_off",
        )
        if patient is not None:
            self._check_profile(patient)
        self.patient: PatientProfile | None = patient
        self._exercise: dict[str, Any] = {"segment": "q1", "repetitions": 5}
        self._plans: dict[str, ExercisePlan | DeviceError] = {}
        self._faults: dict[int, str] = {}
        self._build()
        self.set_mode(mode)
        self.reset(0)

    def _configure(self, options: Mapping[str, Any]) -> None:
        for key, value in options.items():
            if key not in _OPTIONS:
                raise DeviceError(f"unknown option {key!r}; valid: {sorted(_OPTIONS)}")
            if key == "sensor_noise":
                if not isinstance(value, bool):
                    raise DeviceError(f"option sensor_noise must be true or false, got {value!r}")
            elif key == "control_dt_s":
                if value not in CONTROL_PERIODS_S:
                    raise DeviceError(
                        f"option control_dt_s must be one of {list(CONTROL_PERIODS_S)}, got {value!r}"
                    )
            else:
                lo, hi = _OPTION_RANGES[key]
                bad = isinstance(value, bool) or not isinstance(value, (int, float))
                if bad or not (math.isfinite(value) and lo <= value <= hi):
                    raise DeviceError(f"option {key} must be within {lo}..{hi}, got {value!r}")
        self.control_dt_s = float(options.get("control_dt_s", CONTROL_PERIODS_S[0]))
        self.tension_time_constant_s = float(
            options.get("tension_time_constant_s", TENSION_TIME_CONSTANT_S)
        )
        self.reel_speed_m_s = float(options.get("reel_speed_m_s", REEL_SPEED_M_S))
        noise = bool(options.get("sensor_noise", True))
        self.load_cell_noise_n = float(options.get("load_cell_noise_n", LOAD_CELL_NOISE_N)) * noise
        self.imu_noise_rad = (
            math.radians(float(options.get("imu_noise_deg", IMU_NOISE_DEG))) * noise
        )
        self._imu_weight = max(0.01, self.imu_noise_rad / math.radians(IMU_PRIOR_DEG))

    # -- model ------------------------------------------------------------------------------------
    def _build(self) -> None:
        profile = self.patient
        person = mdl.DEFAULT_WEARER if profile is None else profile.person
        estimate: Arm = arm_of(person)
        body_error = 0.0 if profile is None else profile.body_error
        self.true_arm: Arm = scaled_arm(estimate, 1.0 + body_error, 1.0)
        self.fitted = mdl.fit(person, arm=self.true_arm)
        self.estimated_dynamics = ArmDynamics.of_arm(estimate)
        self._xml = mdl.build_mjcf(self.fitted)
        self.model = mujoco.MjModel.from_xml_string(self._xml)
        self.data = mujoco.MjData(self.model)
        self.ids = mdl.Cable4Ids.of(self.model)
        self._substeps = max(1, round(self.control_dt_s / self.model.opt.timestep))
        self._qpos = np.array(self.ids.qpos)
        self._dof = np.array(self.ids.dof)
        self._act = _as_index(self.ids.actuator)
        self._tendon = _as_index(self.ids.tendon)
        self.workspace = ForceClosureWorkspace(self.fitted.routing, self.estimated_dynamics)
        self.drives = WinchDrives(
            self.tension_time_constant_s, self.reel_speed_m_s, float(self.model.opt.timestep)
        )
        self._true_loads = ArmLoadModel(self.fitted.dynamics)
        self._plans.clear()
        self._wearer_inertia = self._joint_inertia()
        self._full_mass = np.zeros((self.model.nv, self.model.nv))

    def _arm_mass_matrix(self) -> np.ndarray:
        """The joint-space inertia the arm's joint torques act on, at the present posture
        [kg m^2], (4, 4). The joints' armature is in it: with the arm hanging (q2 = 0) the Z-Y-Z
        gimbal's q1 and q3 share an axis and the arm's own inertia is singular, so without the
        armature the person's law could neither see nor correct q1 turning against q3."""
        m, d = self.model, self.data
        full = self._full_mass
        mujoco.mj_fullM(m, d, full)
        dof = self._dof
        return full[np.ix_(dof, dof)]

    def _joint_inertia(self) -> tuple[float, ...]:
        """Diagonal of the arm's joint-space inertia at rest [kg m^2], without the armature (what
        the person's motor noise and gravity adaptation are scaled to)."""
        m, d = self.model, mujoco.MjData(self.model)
        mujoco.mj_forward(m, d)
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, full)
        return tuple(float(full[i, i] - m.dof_armature[i]) for i in self.ids.dof)

    @property
    def model_xml(self) -> str:
        return self._xml

    # -- configuration ----------------------------------------------------------------------------
    @staticmethod
    def _check_profile(profile: PatientProfile) -> None:
        if profile.side != "right":
            raise DeviceError(
                f"patient.side must be 'right', got {profile.side!r}: the cable exoskeleton "
                "is built for the right arm"
            )

    def _profile_of(self, patient: Mapping[str, Any]) -> PatientProfile | None:
        if isinstance(patient, Mapping) and dict(patient) == {"id": HUMANOID_ARM}:
            return None
        try:
            profile = PatientProfile.from_mapping(patient)
        except PatientError as exc:
            raise DeviceError(str(exc)) from None
        self._check_profile(profile)
        return profile

    def validate_patient(self, patient: Mapping[str, Any]) -> None:
        self._profile_of(patient)

    def set_patient(self, patient: Mapping[str, Any]) -> None:
        self.patient = self._profile_of(patient)
        self._build()

    def validate_exercise(self, exercise: Mapping[str, Any]) -> None:
        if self._holding is not None:
            # Every path starts at rest: from the held posture the reference would jump there.
            raise DeviceError(
                "exercise change refused: paused with the arm held on the path; "
                "stop first (a new path starts with the arm at rest)"
            )
        self._plan_of(exercise)

    def select_exercise(self, exercise: Mapping[str, Any]) -> None:
        self._plan = self._plan_of(exercise)
        self._exercise = dict(exercise)
        self._sampler = PathSampler(self._plan.path)

    def _plan_of(self, exercise: Mapping[str, Any]) -> ExercisePlan:
        """Plan and check ``exercise`` (cached: the engine validates twice before it selects)."""
        try:
            key = json.dumps(exercise, sort_keys=True)
        except (TypeError, ValueError):
            raise DeviceError("exercise must be an object of numbers, text and lists") from None
        cached = self._plans.get(key)
        if cached is None:
            try:
                cached = plan_exercise(exercise)
                check_plan(cached, self.workspace, self.control_dt_s)
            except DeviceError as exc:
                cached = exc
            if len(self._plans) > 16:
                self._plans.clear()
            self._plans[key] = cached
        if isinstance(cached, DeviceError):
            raise DeviceError(str(cached))
        return cached

    @property
    def plan(self) -> ExercisePlan:
        """The selected exercise's path and windows."""
        return self._plan

    @property
    def exercise_time_s(self) -> float:
        return self._exercise_time

    def status_extra(self) -> dict[str, Any]:
        return {
            "exercise": self._exercise,
            "exercise_duration_s": self._plan.duration_s,
            "exercise_note": self.exercise_note,
            "windows": [asdict(w) for w in self._plan.windows],
            "wearer": HUMANOID_ARM if self.patient is None else "person",
            "patient_profile": None if self.patient is None else self.patient.to_dict(),
            "slack_cables": [n for n, s in zip(CABLE_NAMES, self._slack, strict=True) if s],
            "qp_fault": self._qp_fault_text,
            "closure": self._closure_reason,
            "faults": {CABLE_NAMES[i]: k for i, k in self._faults.items()},
        }

    # -- fault injection (console training, tests) -----------------------------------------------------
    def inject_fault(self, kind: str, cable: str) -> None:
        """Make one cable's sensor fail from the next tick: ``kind`` in ("load_cell_nan",
        "encoder_nan"). Cleared by ``clear_faults`` or ``reset``."""
        if kind not in _FAULT_KINDS:
            raise DeviceError(f"fault kind must be one of {list(_FAULT_KINDS)}, got {kind!r}")
        if cable not in CABLE_NAMES:
            raise DeviceError(f"cable must be one of {list(CABLE_NAMES)}, got {cable!r}")
        # Copy on write: the status (another thread) iterates the dict it last saw.
        self._faults = {**self._faults, CABLE_NAMES.index(cable): kind}

    def clear_faults(self) -> None:
        self._faults = {}

    # -- lifecycle --------------------------------------------------------------------------------
    def reset(self, seed: int) -> None:
        m, d = self.model, self.data
        seeds = np.random.SeedSequence(seed).spawn(3)
        self._load_rng = np.random.default_rng(seeds[0])
        self._imu_rng = np.random.default_rng(seeds[1])
        mujoco.mj_resetData(m, d)
        d.qpos[self._qpos] = REST_Q
        mujoco.mj_forward(m, d)
        self._faults = {}
        self.exercise_note: str | None = None
        try:
            self.select_exercise(self._exercise)
        except DeviceError as exc:
            # A new wearer's workspace may not admit the old exercise: hold at rest instead.
            self.exercise_note = f"exercise {self._exercise} dropped at reset: {exc}"
            self.select_exercise(REST_EXERCISE)
        self.drives.reset()
        dt = self.control_dt_s
        self._speed_alpha = 1.0 - math.exp(-2.0 * math.pi * CABLE_SPEED_FILTER_HZ * dt)
        self._monitor_alpha = 1.0 - math.exp(-2.0 * math.pi * TENSION_MONITOR_HZ * dt)
        self._adc_lsb = 2.0 * LOAD_CELL_FULL_SCALE_N / 2**LOAD_CELL_ADC_BITS
        self._lengths0 = d.ten_length[self._tendon].copy()
        self._length_meas = self._lengths0.copy()
        self._speed_meas = np.zeros(N_CABLES)
        self._tension_true = np.zeros(N_CABLES)
        self._tension_meas = np.zeros(N_CABLES)
        self._tension_filtered = np.zeros(N_CABLES)
        self._expected_filtered = np.zeros(N_CABLES)
        self._tension_cmd = np.zeros(N_CABLES)
        self._q_meas = REST_Q.copy()
        self._imu_next_s = 0.0
        self._rom_lo_deg = np.degrees(TABLE_II.lower_rad)
        self._rom_hi_deg = np.degrees(TABLE_II.upper_rad)
        self._rom_joint = 0
        self._rom_excess_deg = 0.0
        self._closure_reason: str | None = None
        self._closure_outside_s = 0.0
        self._running = False
        self._holding: np.ndarray | None = None
        self._exercise_time = 0.0
        self._q_ref, self._qd_ref, self._qdd_ref = REST_Q.copy(), np.zeros(4), np.zeros(4)
        self._controller = Cable4Controller(self.fitted.routing, self.estimated_dynamics)
        self._gains_in_use = (self.params["kp_n_m"], self.params["kd_ns_m"])
        self._controller.set_gains(Cable4Gains.uniform(*self._gains_in_use))
        self._command: Cable4Command | None = None
        self._qp_us = 0.0
        self._qp_fault = False
        self._qp_fault_text: str | None = None
        self._slack = np.zeros(N_CABLES, dtype=bool)
        self._reset_counters()
        self.qp_time_total_s = 0.0
        """Wall time spent in the tension QP since reset [s] (benchmarks)."""
        self._wearer: ComputedTorqueVolition | None = None
        self._tau_b = np.zeros(N_JOINTS)
        if self.patient is not None:
            arm = self.true_arm
            shoulder_scale = GRAVITY_M_S2 * arm.mass_kg * arm.extended_com_m
            fore, hand = arm.forearm, arm.hand
            elbow_scale = GRAVITY_M_S2 * (
                fore.mass_kg * fore.com_m + hand.mass_kg * (fore.length_m + hand.com_m)
            )
            # In computed-torque form, as on RAUPEX: the arm's joint-space inertia is strongly
            # coupled, and per-joint gains sized on its diagonal with the 40 ms feedback delay
            # made the free arm flail (up to +-90 deg within 2 s, even with the drives off).
            inertia = self._wearer_inertia
            scales = (shoulder_scale,) * 3 + (elbow_scale,)
            self._wearer = ComputedTorqueVolition(
                N_JOINTS,
                self.patient.impairment,
                self.control_dt_s,
                np.random.default_rng(seeds[2]),
                noise_inertia_kgm2=inertia[3],
                gravity_scale_rad_s2=tuple(g / i for g, i in zip(scales, inertia, strict=True)),
            )
            self._wearer.reset(tuple(REST_Q))
            self._anticipation_s = self._wearer.params.anticipation_error_s
        d.qfrc_applied[:] = 0.0

    def _reset_counters(self) -> None:
        self.tension_violation_ticks = 0
        self.saturated_ticks = 0
        self.slack_ticks = 0
        self.qp_fault_ticks = 0

    def begin_session(self) -> None:
        # A new session plays the path from its start, and counts its own ticks.
        self._exercise_time = 0.0
        self._reset_counters()

    def activate(self) -> None:
        self._running = True
        if self._holding is not None:
            # A resume from the held posture, which is where the path stood: the controller
            # never stopped.
            self._holding = None
            if self._path_finished():
                # A finished path (back at rest) plays again, as RAUPEX's exercise does.
                self._exercise_time = 0.0
            return
        self._controller.reset()

    def pause(self) -> None:
        """The path stands still where it is and the controller holds the arm there.

        With the cables released the arm would fall to hanging; a resume then goes on along
        the path from the held point.
        """
        self._running = False
        self._holding = np.array(self._q_ref, dtype=float)

    def deactivate(self) -> None:
        self._running = False
        self._holding = None
        self._controller.reset()

    # -- the tick -----------------------------------------------------------------------------------
    def sense(self, t_s: float) -> None:
        # Per cable on Python floats, the same operations as on arrays: six values, where each
        # numpy call costs more than its arithmetic. The filter states stay arrays, in place.
        d = self.data
        # Load cells: the delivered tension, noise, the card's quantisation.
        sigma = self.load_cell_noise_n
        noise = self._load_rng.standard_normal(N_CABLES).tolist()
        meas = [
            _quantise(t + sigma * n, self._adc_lsb, LOAD_CELL_FULL_SCALE_N)
            for t, n in zip(self._tension_true.tolist(), noise, strict=True)
        ]
        # Encoders: cable paid out from the spool (span + slack), whole counts.
        length = [
            _encoder_length(span + slack, origin)
            for span, slack, origin in zip(
                d.ten_length[self._tendon].tolist(),
                self.drives.slack_m.tolist(),
                self._lengths0.tolist(),
                strict=True,
            )
        ]
        for i, kind in self._faults.items():
            if kind == "load_cell_nan":
                meas[i] = math.nan
            else:
                length[i] = math.nan
        dt, a_speed, a_monitor = self.control_dt_s, self._speed_alpha, self._monitor_alpha
        speed = [
            v + a_speed * ((x - x_old) / dt - v)
            for v, x, x_old in zip(
                self._speed_meas.tolist(), length, self._length_meas.tolist(), strict=True
            )
        ]
        filtered = _low_pass(self._tension_filtered.tolist(), meas, a_monitor)
        # What the drives are producing, through the same filter: slack is a load cell far
        # below it, not the start-up lag of a tension that is still rising.
        expected = _low_pass(
            self._expected_filtered.tolist(), self.drives.loop_n.tolist(), a_monitor
        )
        # A sensor back from a fault restarts its filters from the present reading.
        _restart_broken(filtered, meas)
        _restart_broken(speed, [0.0] * N_CABLES)
        self._length_meas = np.array(length)
        self._tension_meas = np.array(meas)
        self._speed_meas[:] = speed
        self._tension_filtered[:] = filtered
        self._expected_filtered[:] = expected
        if t_s + 1e-9 >= self._imu_next_s:
            self._imu_next_s += IMU_PERIOD_S
            self._sample_imus()

    def _sample_imus(self) -> None:
        d, ids = self.data, self.ids
        base = d.xmat[ids.base].reshape(3, 3)
        rots = []
        for body in (ids.upper_arm, ids.forearm):
            r = base.T @ d.xmat[body].reshape(3, 3)
            noise = self.imu_noise_rad * self._imu_rng.standard_normal(3)
            rots.append(r @ _rotation_exp(noise))
        # The prior is the plan (the rest posture while idle): see imu_joint_angles.
        self._q_meas = imu_joint_angles(
            rots[0], rots[1], self._q_ref, self.fitted.dh, self._imu_weight
        )
        q_deg = np.degrees(self._q_meas)
        excess = np.maximum(self._rom_lo_deg - q_deg, q_deg - self._rom_hi_deg)
        self._rom_joint = int(np.argmax(excess))
        if excess[3] > 0.0 and self._rom_joint == 3:
            self._rom_excess_deg = float(excess[3])
        elif np.any(excess[:3] > 0.0):
            distance = math.degrees(table_ii_distance(rots[0], self._q_meas, self.fitted.dh))
            self._rom_excess_deg = max(distance, float(excess[3]), 0.0)
        else:
            self._rom_excess_deg = max(0.0, float(excess[3]))
        self._closure_reason = self.workspace.refusal(self._q_meas)
        if self._closure_reason is None:
            self._closure_outside_s = 0.0
        else:
            self._closure_outside_s += IMU_PERIOD_S

    def drive_wearer(self, t_s: float) -> None:
        still = REST_Q if self._holding is None else self._holding
        if self._running:
            self._exercise_time += self.control_dt_s
            self._q_ref, self._qd_ref, self._qdd_ref = self._sampler.at(self._exercise_time)
        else:
            self._q_ref, self._qd_ref, self._qdd_ref = still, np.zeros(4), np.zeros(4)
        if self._wearer is None:
            return
        d = self.data
        if self._running:
            plan = self._sampler.at(max(0.0, self._exercise_time - self._anticipation_s))
        else:
            plan = (still, np.zeros(4), np.zeros(4))
        target = plan[0]
        gravity = self._true_loads.gravity(chain_frames(target, self.fitted.dh)).joint_torque_nm
        mass = self._arm_mass_matrix()
        tau = self._wearer.step(
            mass.tolist(),
            d.qpos[self._qpos].tolist(),
            d.qvel[self._dof].tolist(),
            np.asarray(target).tolist(),
            np.asarray(plan[1]).tolist(),
            np.asarray(plan[2]).tolist(),
            np.linalg.solve(mass, gravity).tolist(),
        )
        self._tau_b = np.asarray(tau)
        d.qfrc_applied[self._dof] = self._tau_b

    def _update_gains(self) -> None:
        gains = (self.params["kp_n_m"], self.params["kd_ns_m"])
        if gains != self._gains_in_use:
            self._controller.set_gains(Cable4Gains.uniform(*gains))
            self._gains_in_use = gains

    def control(self, t_s: float, running: bool) -> ActuatorCommand:
        if not running and self._holding is None:
            self._command = None
            self._qp_us = 0.0
            self._qp_fault = False
            return _IDLE_COMMAND
        self._update_gains()
        reference = JointReference(self._q_ref, self._qd_ref, self._qdd_ref)
        try:
            measurement = CableMeasurement(self._length_meas, self._speed_meas)
        except Cable4ControlError:
            # A broken encoder: hand the supervisor a command its NaN guard refuses.
            self._command = None
            return ActuatorCommand((math.nan,) * N_CABLES, _EFFORT, enabled=True)
        command = self._controller.compute(reference, measurement)
        self._qp_us = self._controller.qp_time_s * 1e6
        self.qp_time_total_s += self._controller.qp_time_s
        ff = command.feedforward
        self._command = command
        self._qp_fault = not ff.feasible
        if self._qp_fault:
            self.qp_fault_ticks += 1
            self._qp_fault_text = ff.shoulder_fault or ff.elbow_fault
        if bool(command.saturated.any()):
            self.saturated_ticks += 1
        return ActuatorCommand(tuple(command.tensions_n.tolist()), _EFFORT, True)

    def safety_readings(self) -> tuple[SafetyReading, ...]:
        # On Python floats: six values, where each numpy call costs more than the comparison.
        filtered = self._tension_filtered.tolist()
        bad = [not math.isfinite(x) for x in filtered]
        # The first maximum (np.argmax), or the first non-finite value.
        i = bad.index(True) if any(bad) else filtered.index(max(filtered))
        readings = [
            SafetyReading(
                _TENSION_READING_NAMES[i], filtered[i], self.params["tension_trip_n"], "N"
            )
        ]
        j = self._rom_joint
        lo, hi = self._rom_lo_deg[j], self._rom_hi_deg[j]
        readings.append(
            SafetyReading(
                f"measured pose outside Table II (q{j + 1} {JOINT_LABELS[j]} = "
                f"{math.degrees(self._q_meas[j]):.1f} deg, range [{lo:g}, {hi:g}] deg) by",
                self._rom_excess_deg,
                self.params["workspace_tolerance_deg"],
                "deg",
            )
        )
        why = self._closure_reason or "inside"
        readings.append(
            SafetyReading(
                f"pose outside the force-closure workspace ({why}) for",
                self._closure_outside_s * 1e3,
                CLOSURE_DEBOUNCE_S * 1e3,
                "ms",
            )
        )
        planned = (
            self._command.feedforward.length_m if self._command is not None else self._lengths0
        )
        error_mm = [
            abs(x - y) * 1e3
            for x, y in zip(self._length_meas.tolist(), planned.tolist(), strict=True)
        ]
        # A NaN counts as the largest error (np.argmax over NaN -> inf).
        ranked = [x if math.isfinite(x) else math.inf for x in error_mm]
        k = ranked.index(max(ranked))
        readings.append(
            SafetyReading(_LENGTH_READING_NAMES[k], error_mm[k], LENGTH_ERROR_TRIP_MM, "mm")
        )
        return tuple(readings)

    def actuate(self, command: ActuatorCommand) -> None:
        values = np.asarray(command.values, dtype=float)
        self.drives.set_command(values, command.enabled)
        self._tension_cmd = self.drives.command_n.copy()
        commanded = self._tension_cmd
        self._slack = (
            (commanded >= F_MIN_N)
            & (self._expected_filtered >= F_MIN_N)
            & (self._tension_filtered < SLACK_REPORT_N)
            if command.enabled
            else np.zeros(N_CABLES, dtype=bool)
        )
        if self._running:
            if bool(((commanded < F_MIN_N) | (commanded > F_MAX_N)).any()):
                self.tension_violation_ticks += 1
            if bool(self._slack.any()):
                self.slack_ticks += 1

    def advance(self) -> None:
        m, d = self.model, self.data
        for _ in range(self._substeps):
            tension = self.drives.step_tension()
            d.ctrl[self._act] = tension
            mujoco.mj_step(m, d)
            self.drives.take_up(d.ten_velocity[self._tendon])
        self._tension_true = tension

    def applied_efforts(self) -> tuple[float, ...]:
        """Tension each cable delivered in the last period [N]."""
        return tuple(self._tension_true.tolist())

    def signals(self) -> dict[str, float]:
        d = self.data
        out = dict(zip(JOINT_SIGNALS, self._q_meas.tolist(), strict=True))
        out.update(zip(JOINT_REF_SIGNALS, np.asarray(self._q_ref).tolist(), strict=True))
        out.update(zip(JOINT_TRUE_SIGNALS, d.qpos[self._qpos].tolist(), strict=True))
        out.update(zip(TENSION_SIGNALS, self._tension_meas.tolist(), strict=True))
        out.update(zip(TENSION_CMD_SIGNALS, self._tension_cmd.tolist(), strict=True))
        out.update(zip(TENSION_TRUE_SIGNALS, self._tension_true.tolist(), strict=True))
        out["qp_solve_us"] = self._qp_us
        out["qp_fault"] = float(self._qp_fault)
        out["exercise_time_s"] = self._exercise_time
        out["slack_cables"] = float(self._slack.sum())
        out["slack_count"] = float(self.slack_ticks)
        out["saturated_count"] = float(self.saturated_ticks)
        out["tension_violations_count"] = float(self.tension_violation_ticks)
        out["qp_fault_count"] = float(self.qp_fault_ticks)
        out["closure_outside"] = float(self._closure_reason is not None)
        out["repetitions"] = float(completed_repetitions(self._plan, self._exercise_time))
        # Over once the path has returned to rest, as RAUPEX reports its own; a rest exercise
        # (holding the preload) has no end. The console then says so and leaves the idle time
        # out of the session's metrics.
        out["exercise_finished"] = float(self._path_finished())
        return out

    def _path_finished(self) -> bool:
        """The path has played to its end (a rest exercise, holding the preload, has none)."""
        resting = self._plan.exercise.get("kind") == "rest"
        return not resting and self._exercise_time >= self._plan.duration_s

    def qpos(self) -> np.ndarray:
        return self.data.qpos.copy()
