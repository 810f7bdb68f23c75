"""RAUPEX passive mode: force-based variable impedance control (Tran & Tran, sec. 3.3, eq. 6).

Structure, as Fig. 5 and sec. 3.3 describe it, per joint k (1 shoulder, 2 elbow):

1. Impedance (eq. 6) on the operator-robot deviation Delta theta = theta_O - theta_R (operator
   from the inclinometers, robot from the encoders)::

       tau_I,k = J_k Delta ddtheta_k + D_k Delta dtheta_k + K_k Delta theta_k

2. "The impedance control calculates the desired impedance compared with the quasi-interaction
   force for the inner PD force controller": the quasi-interaction torque tau_O = J_c^T f_q (the
   TIFS cuff forces with the wearer's static arm load removed,
   :func:`~sim.control.raupex_dynamics.quasi_interaction_force`, mapped through the cuff Jacobian
   :func:`~sim.control.raupex_dynamics.cuff_interaction_torque`) is subtracted and the error
   drives a PD law::

       e = tau_I - tau_O,      tau_PD = k_p e + k_d de/dt

3. "The output joint torque tau of RAUPEX equals the sum of an inner PD controlled torque and a
   compensation of gravity and friction"::

       tau = tau_PD + G(theta_R) + tau_F(dtheta_R)        (eq. 4 and eq. 5, combined chain)

The paper does not give the sign convention of the force error nor the gains; the choices and
their consequences (perfect compensation, quasi-interaction tau_q = tau_O,phys + L_O where L_O =
M_O ddtheta + C_O dtheta + G_O is the passive load of the wearer's arm, the operator's share of
eq. 1; cuff torque tau_O,phys = k_c Delta theta):

* Robot closed loop: (M_R + k_p M_O) ddtheta_R + (C_R + k_p C_O) dtheta_R = k_p tau_I +
  (1 - k_p) (tau_O,phys + G_O): the robot (carrying k_p of the arm's inertia) is pulled towards
  the operator by k_p times the virtual impedance and by (1 - k_p) times the physical cuff torque
  plus the arm's weight support. For 0 <= k_p <= 1 every term pulls robot and operator together,
  so the coupling is stable whatever the (unknown) cuff stiffness; that is why k_p stops at 1.
  The other sign (e = tau_O - tau_I, "regulate the felt force") pushes the robot away when the
  wearer sags in the cuffs under their own weight and drifts to the end stop.
* Statics: holding a posture, both balances fix the deviation whatever the wearer does:
  Delta theta = -(k_p / (1 - k_p) K + K_c)^-1 G_O, with K_c the coupled 2x2 joint-space cuff
  stiffness (default device and wearer: about [[440, 145], [145, 52]] N m/rad with the elbow
  straight, [[260, 52], [52, 52]] at 90 deg) and G_O the arm's gravity torque
  (:func:`~sim.control.raupex_dynamics.static_cuff_deviation`); the wearer supplies
  tau_w = G_O + K_c Delta theta. k_p = 1 is a pure virtual coupling (the robot follows but
  carries none of the arm); k_p = 0 is transparent with full weight support and no impedance.
  Default 0.5 with K = 30 N m/rad: K is small against the shoulder's K_c, but through the
  coupling K12 the elbow's k_p / (1 - k_p) K takes up part of the shoulder's sag too. The
  shoulder sags 0.46-0.88 times as far as a relaxed arm held by the robot (0.46 with the arm
  straight forward, 0.7-0.9 in other postures), and the elbow's soft mode is mostly taken up.
  Measured in static holds: the wearer supplies 3-11 % of the shoulder's gravity torque and
  -10 to +13 % of the elbow's. The robot's Coulomb friction stops it short of the predicted
  Delta theta: a relaxed arm held at three postures by an outside spring sits 0.15-0.36 deg
  off at the shoulder and 0.005-0.44 deg at the elbow, inside the friction's band and nearer
  the prediction than the deviation the cuffs alone would leave (tests/test_raupex_device.py).
* A completely relaxed arm sags in the cuffs, reads as Delta theta < 0 and is lowered towards the
  hanging rest posture (the safe direction); the active mode is the one for such patients. Not
  slowly at the elbow, whose cuff is soft (K_c22 about 52 N m/rad): robot and arm accelerate
  together at about k_p K Delta theta_sag / (M_R + M_O) (estimated from the statics, not measured:
  about a tenth of the forearm's free fall), with nothing to brake them but the stops. Measured, a
  relaxed patient switched into passive mode at Ex_13's 45 / 60 deg reached the hanging posture
  within 0.8 s at up to 145 deg/s, and the shoulder swung on into 14 deg of extension (21 deg from
  Ex_11's 34 / 49 deg; the console says so, console/ui/exercises.py). Switched while Ex_13 raised
  it, the arm can coast on upwards instead, swing back through the hanging posture and rise again
  (measured, impairment 1, seed 0: to 60 deg shoulder, 62 deg elbow within 6 s, no trip; in the
  console, to 103 / 130 deg): the same lack of damping to ground as the next point.
* Eq. 6 acts on the operator-robot deviation only. With gravity and the viscous terms of eq. 5
  compensated there is no damping to ground, so robot and arm keep their common momentum when
  the patient relaxes mid-movement (in simulation a 1.3 rad/s movement coasted into the -30 deg
  end stop). Passing a friction estimate with smaller viscous terms leaves some natural damping;
  a speed limit belongs to the safety layer.

Range walls (not in the paper): in passive mode nothing but the wearer brakes robot and arm, and a
healthy wearer following a limit point 5 deg inside a stop (the exercises' edge) overshot it by 2-3
deg into the supervisor's soft limit 2.5 deg inside the stop (a hold trip; at the flexion stops the
robot is 1-2 deg beyond the arm, which sags in the cuffs below it). :class:`RangeWalls` adds a
one-sided virtual spring and damper beyond the exercises' edge, as impedance-controlled exoskeletons
bound their range of motion: 500 N m/rad and 20 N m s/rad stop robot and arm (up to about 0.9 kg m^2
at the shoulder with a wearer) arriving at 1 rad/s within the 2.5 deg before the soft limit (I v^2 /
x^2 = 470 N m/rad) and give 22 N m there, half the shoulder's drive; the soft limit stays the safety
layer behind.

Delta ddtheta and de/dt are first-order-filtered finite differences (cut-off 10 Hz by default: ten
times the 1 Hz maximum operating frequency of Table 2, 6 deg phase lag at 1 Hz), initialised to
zero at :meth:`ImpedanceController.start` so activation causes no derivative kick.

Live parameter changes (the therapist tunes J, D, K on the HMI) pass through a first-order lag
with time constant 0.25 s by default: the value in force moves by at most dt / tau of the
remaining change per tick (0.4 % at 1 kHz), so the commanded torque has no step, and it is within
1 % of the new value after 5 tau = 1.25 s. The value in force is
:attr:`ImpedanceController.params_in_force`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.control.raupex_dynamics import (
    ChainParams,
    CuffGeometry,
    FrictionParams,
    cuff_interaction_torque,
    cuff_interaction_torque_pair,
    friction_torque_pair,
    gravity_torque_pair,
)

FloatArray = NDArray[np.float64]


class ParamError(ValueError):
    """A controller parameter is missing, of the wrong type or outside its declared range."""


@dataclass(frozen=True)
class ParamSpec:
    """Declaration of one tunable parameter.

    Attributes:
        name: field name.
        type: Python type of the value (float for all RAUPEX parameters).
        default: value used when none is given.
        min: lowest valid value (inclusive), in ``unit``.
        max: highest valid value (inclusive), in ``unit``.
        unit: SI unit, e.g. "N m/rad".
        description: what it is and where its range comes from.
    """

    name: str
    type: type
    default: float
    min: float
    max: float
    unit: str
    description: str

    def validate(self, value: Any) -> float:
        """``value`` as ``type`` or :class:`ParamError` naming the field and the valid range."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParamError(f"{self.name} must be a number [{self.unit}], got {value!r}")
        v = self.type(value)
        if not (math.isfinite(v) and self.min <= v <= self.max):
            raise ParamError(
                f"{self.name} must be within {self.min:g}..{self.max:g} {self.unit}, got {value!r}"
            )
        return v


def validate_against(obj: Any, specs: tuple[ParamSpec, ...]) -> None:
    """Validate every field of the dataclass ``obj`` against its spec (for ``__post_init__``)."""
    for spec in specs:
        spec.validate(getattr(obj, spec.name))


_J_DESC = "impedance inertia J_k of eq. 6; the paper fixes it within 0.05..0.25 kg m^2 (sec. 4.1)"
_K_DESC = "impedance stiffness K_k of eq. 6; the paper fixes it within 20..40 N m/rad (sec. 4.1)"
_D_DESC = (
    "impedance damping D_k of eq. 6, tuned by the therapist (sec. 4.1, no range given). With the "
    "estimated chain inertia (0.5..0.9 kg m^2 shoulder, about 0.2 kg m^2 elbow incl. reflected "
    "rotor inertia and a wearer's arm, plus J) and K = 20..40 N m/rad, 0.5..15 N m s/rad spans "
    "damping ratios from about 0.05 (barely damped) to above 1 (overdamped)"
)

IMPEDANCE_PARAM_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("inertia_shoulder_kgm2", float, 0.10, 0.05, 0.25, "kg m^2", _J_DESC + " (shoulder)"),
    ParamSpec("inertia_elbow_kgm2", float, 0.10, 0.05, 0.25, "kg m^2", _J_DESC + " (elbow)"),
    ParamSpec("damping_shoulder_nms", float, 5.0, 0.5, 15.0, "N m s/rad", _D_DESC + " (shoulder)"),
    ParamSpec("damping_elbow_nms", float, 3.0, 0.5, 15.0, "N m s/rad", _D_DESC + " (elbow)"),
    ParamSpec("stiffness_shoulder_nm", float, 30.0, 20.0, 40.0, "N m/rad", _K_DESC + " (shoulder)"),
    ParamSpec("stiffness_elbow_nm", float, 30.0, 20.0, 40.0, "N m/rad", _K_DESC + " (elbow)"),
    ParamSpec(
        "force_kp",
        float,
        0.5,
        0.0,
        1.0,
        "1",
        "proportional gain of the inner PD force loop on e = tau_I - tau_O; 1 = pure virtual "
        "coupling (the wearer carries their arm), 0 = transparent with full weight support; "
        "values above 1 would push against the operator's own cuff force",
    ),
    ParamSpec(
        "force_kd_s",
        float,
        0.005,
        0.0,
        0.05,
        "s",
        "derivative gain of the inner PD force loop; small because de/dt contains the third "
        "derivative of the measured deviation",
    ),
)


@dataclass(frozen=True)
class ImpedanceParams:
    """Therapist-tunable parameters of the passive mode; ranges in :data:`IMPEDANCE_PARAM_SPECS`."""

    inertia_shoulder_kgm2: float = 0.10
    inertia_elbow_kgm2: float = 0.10
    damping_shoulder_nms: float = 5.0
    damping_elbow_nms: float = 3.0
    stiffness_shoulder_nm: float = 30.0
    stiffness_elbow_nm: float = 30.0
    force_kp: float = 0.5
    force_kd_s: float = 0.005

    def __post_init__(self) -> None:
        validate_against(self, IMPEDANCE_PARAM_SPECS)

    @property
    def inertia_kgm2(self) -> FloatArray:
        """(J_1, J_2) [kg m^2]."""
        return np.array([self.inertia_shoulder_kgm2, self.inertia_elbow_kgm2])

    @property
    def damping_nms(self) -> FloatArray:
        """(D_1, D_2) [N m s/rad]."""
        return np.array([self.damping_shoulder_nms, self.damping_elbow_nms])

    @property
    def stiffness_nm(self) -> FloatArray:
        """(K_1, K_2) [N m/rad]."""
        return np.array([self.stiffness_shoulder_nm, self.stiffness_elbow_nm])

    def as_array(self) -> FloatArray:
        """All values in field order, shape (8,)."""
        return np.array([getattr(self, f.name) for f in fields(self)])

    @classmethod
    def from_array(cls, values: ArrayLike) -> ImpedanceParams:
        """Inverse of :meth:`as_array` (validated)."""
        v = np.asarray(values, dtype=np.float64)
        names = [f.name for f in fields(cls)]
        if v.shape != (len(names),):
            raise ParamError(f"expected {len(names)} values {names}, got shape {v.shape}")
        return cls(**{n: float(x) for n, x in zip(names, v, strict=True)})


# Positions in ImpedanceParams.as_array() (the per-tick code works on the ramped vector).
_J = slice(0, 2)
_D = slice(2, 4)
_K = slice(4, 6)
_KP = 6
_KD = 7

# Spec and dataclass must declare the same fields with the same defaults (one source of truth
# checked at import, so they cannot drift apart silently).
assert tuple(s.name for s in IMPEDANCE_PARAM_SPECS) == tuple(
    f.name for f in fields(ImpedanceParams)
)
assert all(
    s.default == f.default
    for s, f in zip(IMPEDANCE_PARAM_SPECS, fields(ImpedanceParams), strict=True)
)


def _vec(name: str, value: ArrayLike, shape: tuple[int, ...]) -> FloatArray:
    arr = np.array(value, dtype=np.float64)
    # A sum is finite only if every element is; summed as a Python list because a numpy
    # reduction on 2 or 4 elements costs several microseconds at 1 kHz.
    if arr.shape != shape or not math.isfinite(sum(arr.ravel().tolist())):
        raise ParamError(f"{name} must be finite with shape {shape}, got {arr!r}")
    return arr


@dataclass(frozen=True)
class RaupexMeasurement:
    """What the RAUPEX controllers see each tick (after sensor noise and filtering).

    Attributes:
        theta_robot_rad: encoder joint angles theta_R (shoulder, elbow) [rad], shape (2,).
        dtheta_robot_rad_s: robot joint velocities [rad/s], shape (2,).
        theta_operator_rad: operator joint angles theta_O from the inclinometers [rad], shape (2,)
            (see :func:`~sim.control.raupex_dynamics.joint_angles_from_segments`).
        dtheta_operator_rad_s: operator joint velocities [rad/s], shape (2,).
        cuff_force_n: TIFS forces of the operator on the robot [N], shape (2, 2): rows
            (upper-arm cuff, forearm cuff), columns (normal, axial) in the link frame, as in
            :func:`~sim.control.raupex_dynamics.cuff_interaction_torque`. The impedance
            controller and the mode selector expect quasi-interaction forces (static arm load
            removed); :class:`~sim.control.raupex_mode.PatientOrientedController` removes it
            from the raw reading when given the robot-only chain.
    """

    theta_robot_rad: FloatArray
    dtheta_robot_rad_s: FloatArray
    theta_operator_rad: FloatArray
    dtheta_operator_rad_s: FloatArray
    cuff_force_n: FloatArray

    def __post_init__(self) -> None:
        for name in (
            "theta_robot_rad",
            "dtheta_robot_rad_s",
            "theta_operator_rad",
            "dtheta_operator_rad_s",
        ):
            object.__setattr__(self, name, _vec(name, getattr(self, name), (2,)))
        object.__setattr__(self, "cuff_force_n", _vec("cuff_force_n", self.cuff_force_n, (2, 2)))

    def with_cuff_force(self, cuff_force_n: ArrayLike) -> RaupexMeasurement:
        """A copy with other cuff forces [N], shape (2, 2) (validated)."""
        return RaupexMeasurement(
            self.theta_robot_rad,
            self.dtheta_robot_rad_s,
            self.theta_operator_rad,
            self.dtheta_operator_rad_s,
            # __post_init__ converts and checks it; validating here too would do it twice
            # on every control tick.
            cast(FloatArray, cuff_force_n),
        )


class FirstOrderRamp:
    """First-order lag of a parameter vector towards a target: x += (1 - exp(-dt/tau)) (x* - x).

    ``time_constant_s = 0`` applies a new target at the next step (no lag), for callers that
    ramp the parameters upstream (a device's declared-parameter table), so the values are not
    ramped twice.
    """

    def __init__(self, initial: ArrayLike, time_constant_s: float) -> None:
        if not (math.isfinite(time_constant_s) and time_constant_s >= 0.0):
            raise ParamError(f"time_constant_s must be >= 0, got {time_constant_s}")
        self._tau = time_constant_s
        self._x = np.array(initial, dtype=np.float64)
        self._target = self._x.copy()

    @property
    def value(self) -> FloatArray:
        return self._x.copy()

    @property
    def target(self) -> FloatArray:
        return self._target.copy()

    def set_target(self, target: ArrayLike) -> None:
        t = np.array(target, dtype=np.float64)
        if t.shape != self._x.shape:
            raise ParamError(f"target must have shape {self._x.shape}, got {t.shape}")
        self._target = t

    def jump_to_target(self) -> None:
        self._x = self._target.copy()

    def step(self, dt_s: float) -> FloatArray:
        if self._tau == 0.0:
            self._x = self._target.copy()
            return self._x.copy()
        x = self._x + (1.0 - math.exp(-dt_s / self._tau)) * (self._target - self._x)
        # Clamped between old value and target so rounding never leaves a declared range.
        lo, hi = np.minimum(self._x, self._target), np.maximum(self._x, self._target)
        self._x = np.clip(x, lo, hi)
        return self._x.copy()


class FilteredDerivative:
    """d/dt of a vector signal through a first-order low-pass with cut-off ``cutoff_hz``."""

    def __init__(self, cutoff_hz: float) -> None:
        if not (math.isfinite(cutoff_hz) and cutoff_hz > 0.0):
            raise ParamError(f"cutoff_hz must be > 0, got {cutoff_hz}")
        self._wc = 2.0 * math.pi * cutoff_hz
        self._prev: FloatArray | None = None
        self._y = np.zeros(0)
        self._dt_s = -1.0
        self._a = 0.0

    def reset(self, u: ArrayLike | None = None) -> None:
        """Forget history; with ``u`` the next derivative starts from zero at that value."""
        self._prev = None if u is None else np.array(u, dtype=np.float64)
        self._y = np.zeros(0) if u is None else np.zeros_like(self._prev)

    def step_pair(self, u0: float, u1: float, dt_s: float) -> tuple[float, float]:
        """:meth:`step` for a 2-vector given as scalars (the per-tick path)."""
        if self._prev is None:
            self._prev = np.array([u0, u1])
            self._y = np.zeros(2)
            return 0.0, 0.0
        if dt_s != self._dt_s:
            self._dt_s, self._a = dt_s, math.exp(-self._wc * dt_s)
        a = self._a
        p0, p1 = self._prev.tolist()
        y0, y1 = self._y.tolist()
        y0 = a * y0 + (1.0 - a) * (u0 - p0) / dt_s
        y1 = a * y1 + (1.0 - a) * (u1 - p1) / dt_s
        self._prev = np.array([u0, u1])
        self._y = np.array([y0, y1])
        return y0, y1

    def step(self, u: ArrayLike, dt_s: float) -> FloatArray:
        x = np.array(u, dtype=np.float64)
        if self._prev is None:
            self._prev = x
            self._y = np.zeros_like(x)
            return self._y.copy()
        if dt_s != self._dt_s:
            self._dt_s, self._a = dt_s, math.exp(-self._wc * dt_s)
        a = self._a
        self._y = a * self._y + (1.0 - a) * (x - self._prev) / dt_s
        self._prev = x
        return self._y.copy()


@dataclass(frozen=True)
class RangeWalls:
    """Virtual walls of the passive mode at the edge of the exercise range (module docstring).

    Beyond a wall the joint gets -k p - d min(1, p / p_d) dtheta at penetration p, the damping
    only while it moves on outwards (leaving the wall is not braked) and growing over the
    first p_d so that it does not step in (20 N m at 1 rad/s otherwise, in one tick).

    Attributes:
        lower_rad: per joint (shoulder, elbow) the lower wall [rad], None for none.
        upper_rad: per joint the upper wall [rad], None for none.
        stiffness_nm_rad: k [N m/rad], >= 0.
        damping_nms: d [N m s/rad], >= 0.
        damping_depth_rad: p_d [rad], > 0 (0.5 deg: a fifth of the 2.5 deg to the soft limit).
    """

    lower_rad: tuple[float | None, float | None]
    upper_rad: tuple[float | None, float | None]
    stiffness_nm_rad: float = 500.0
    damping_nms: float = 20.0
    damping_depth_rad: float = math.radians(0.5)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.damping_depth_rad) and self.damping_depth_rad > 0.0):
            raise ParamError(
                f"damping_depth_rad must be finite and > 0, got {self.damping_depth_rad}"
            )
        for name in ("stiffness_nm_rad", "damping_nms"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ParamError(f"{name} must be finite and >= 0, got {v}")
        for k in range(2):
            lo, hi = self.lower_rad[k], self.upper_rad[k]
            if lo is not None and hi is not None and not lo < hi:
                raise ParamError(f"joint {k}: lower wall {lo} rad must be below upper {hi} rad")

    def torque(self, joint: int, theta_rad: float, rate_rad_s: float) -> float:
        """The wall's torque on ``joint`` at angle ``theta_rad`` and rate ``rate_rad_s`` [N m]."""
        hi, lo = self.upper_rad[joint], self.lower_rad[joint]
        if hi is not None and theta_rad > hi:
            depth, outwards = theta_rad - hi, max(rate_rad_s, 0.0)
        elif lo is not None and theta_rad < lo:
            depth, outwards = theta_rad - lo, min(rate_rad_s, 0.0)
        else:
            return 0.0
        damping = self.damping_nms * min(1.0, abs(depth) / self.damping_depth_rad)
        return -self.stiffness_nm_rad * depth - damping * outwards


@dataclass(frozen=True)
class ImpedanceOutput:
    """One tick of :class:`ImpedanceController` (all [N m], shape (2,)).

    Attributes:
        torque_nm: commanded joint torque tau = tau_PD + compensation.
        impedance_torque_nm: tau_I of eq. 6.
        interaction_torque_nm: tau_O = J_c^T f from the (quasi-interaction) cuff forces.
        force_error_nm: e = tau_I - tau_O.
        compensation_nm: G(theta_R) + tau_F(dtheta_R) (eq. 4, eq. 5).
        wall_torque_nm: the range walls' torque (zero inside the range or without walls).
    """

    torque_nm: FloatArray
    impedance_torque_nm: FloatArray
    interaction_torque_nm: FloatArray
    force_error_nm: FloatArray
    compensation_nm: FloatArray
    wall_torque_nm: FloatArray


class ImpedanceController:
    """Variable impedance control of the passive mode (see module docstring).

    Args:
        chain: combined operator + robot chain used for the gravity compensation (eq. 4).
        friction: friction model used for the compensation (eq. 5).
        cuff: cuff positions on the robot links, for tau_O = J_c^T f_O.
        params: initial therapist parameters (in force immediately).
        ramp_time_constant_s: time constant of the parameter ramp [s], >= 0; 0 applies new
            parameters at the next tick (the caller ramps them, see :class:`FirstOrderRamp`).
        derivative_cutoff_hz: cut-off of the filtered derivatives [Hz], > 0.
        walls: range walls on the robot's joints, None for none.
    """

    def __init__(
        self,
        chain: ChainParams,
        friction: FrictionParams,
        cuff: CuffGeometry,
        params: ImpedanceParams | None = None,
        ramp_time_constant_s: float = 0.25,
        derivative_cutoff_hz: float = 10.0,
        walls: RangeWalls | None = None,
    ) -> None:
        self._chain = chain
        self._walls = walls
        self._friction = friction
        self._cuff = cuff
        p = params if params is not None else ImpedanceParams()
        self._ramp = FirstOrderRamp(p.as_array(), ramp_time_constant_s)
        self._d_dev = FilteredDerivative(derivative_cutoff_hz)
        self._d_err = FilteredDerivative(derivative_cutoff_hz)
        self._started = False

    @property
    def params_target(self) -> ImpedanceParams:
        """The parameters last set (what the value in force ramps towards)."""
        return ImpedanceParams.from_array(self._ramp.target)

    @property
    def params_in_force(self) -> ImpedanceParams:
        """The parameters the last tick used."""
        return ImpedanceParams.from_array(self._ramp.value)

    def set_params(self, params: ImpedanceParams) -> None:
        """New therapist parameters; they take effect through the ramp."""
        if not isinstance(params, ImpedanceParams):
            raise ParamError(f"params must be ImpedanceParams, got {type(params).__name__}")
        self._ramp.set_target(params.as_array())

    def reset(self) -> None:
        """Fresh start: no derivative history, parameters in force = target."""
        self._ramp.jump_to_target()
        self._d_dev.reset()
        self._d_err.reset()
        self._started = False

    def start(self, meas: RaupexMeasurement) -> None:
        """Activate from the current measurement: derivatives start at zero (no kick).

        Parameters keep their ramp state, so activation never steps a parameter.
        """
        dev_rate = meas.dtheta_operator_rad_s - meas.dtheta_robot_rad_s
        self._d_dev.reset(dev_rate)
        self._d_err.reset(self._force_error(meas, self._ramp.value, np.zeros(2)))
        self._started = True

    def _force_error(
        self, meas: RaupexMeasurement, p: FloatArray, dev_acc: FloatArray
    ) -> FloatArray:
        return self._impedance_torque(meas, p, dev_acc) - cuff_interaction_torque(
            meas.theta_robot_rad, meas.cuff_force_n, self._cuff
        )

    @staticmethod
    def _impedance_torque(
        meas: RaupexMeasurement, p: FloatArray, dev_acc: FloatArray
    ) -> FloatArray:
        """Eq. 6 with ``p`` in :meth:`ImpedanceParams.as_array` order."""
        dev = meas.theta_operator_rad - meas.theta_robot_rad
        dev_rate = meas.dtheta_operator_rad_s - meas.dtheta_robot_rad_s
        return p[_J] * dev_acc + p[_D] * dev_rate + p[_K] * dev

    def step(self, meas: RaupexMeasurement, dt_s: float) -> ImpedanceOutput:
        """One control tick of length ``dt_s`` [s]."""
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ParamError(f"dt_s must be finite and > 0, got {dt_s}")
        if not self._started:
            self.start(meas)
        # Scalars per joint: the same expressions as _impedance_torque and
        # cuff_interaction_torque, without numpy's per-call cost on 2-vectors.
        j0, j1, d0, d1, k0, k1, kp, kd = self._ramp.step(dt_s).tolist()
        tr0, tr1 = meas.theta_robot_rad.tolist()
        vr0, vr1 = meas.dtheta_robot_rad_s.tolist()
        to0, to1 = meas.theta_operator_rad.tolist()
        vo0, vo1 = meas.dtheta_operator_rad_s.tolist()
        (f1n, _), (f2n, f2a) = meas.cuff_force_n.tolist()
        r0, r1 = vo0 - vr0, vo1 - vr1
        a0, a1 = self._d_dev.step_pair(r0, r1, dt_s)
        ti0 = j0 * a0 + d0 * r0 + k0 * (to0 - tr0)
        ti1 = j1 * a1 + d1 * r1 + k1 * (to1 - tr1)
        io0, io1 = cuff_interaction_torque_pair(tr1, f1n, f2n, f2a, self._cuff)
        e0, e1 = ti0 - io0, ti1 - io1
        de0, de1 = self._d_err.step_pair(e0, e1, dt_s)
        g0, g1 = gravity_torque_pair(tr0, tr1, self._chain)
        fr0, fr1 = friction_torque_pair(vr0, vr1, self._friction)
        c0, c1 = g0 + fr0, g1 + fr1
        w0 = w1 = 0.0
        if self._walls is not None:
            w0, w1 = self._walls.torque(0, tr0, vr0), self._walls.torque(1, tr1, vr1)
        return ImpedanceOutput(
            torque_nm=np.array([kp * e0 + kd * de0 + c0 + w0, kp * e1 + kd * de1 + c1 + w1]),
            impedance_torque_nm=np.array([ti0, ti1]),
            interaction_torque_nm=np.array([io0, io1]),
            force_error_nm=np.array([e0, e1]),
            compensation_nm=np.array([c0, c1]),
            wall_torque_nm=np.array([w0, w1]),
        )
