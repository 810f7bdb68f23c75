"""The simulated wearer of RAUPEX: their arm's dynamics and their voluntary joint torques.

The wearer is :class:`sim.patient.ComputedTorqueVolition` (the volitional law of
:class:`sim.patient.VolitionalTorque` in the arm's acceleration coordinates, mapped through its
inertia matrix) on the wearer's shoulder and elbow hinges. Impairment 1 (complete motor injury)
gives no voluntary torque: the arm hangs in the cuffs and the active mode carries it. With some
voluntary torque the person follows a plan: the random sinusoid-like intention of the passive
test (the robot follows them, :class:`~sim.devices.raupex_exercise.RandomIntention`), or the set
point the state machine shows (as a participant follows a display). A ``relaxed`` exercise
makes the wearer relax whatever their capacity (healthy operators playing a complete-injury
patient, sec. 4.1); the device decides that.

Here: the arm's segments at the measured lengths (:func:`measured_arm`), the arm's scalar
two-link dynamics for per-tick use (:class:`ArmDynamics`), the wearer's law sized on that arm
(:func:`make_volition`), the wearer's model of how the passive mode couples them to robot and
arm (:class:`ImpedanceCoupling`: the weight share it leaves them, the inertia they feel), the
effort they add held short of a target (:class:`TargetHoldEffort`), and the torques of a wearer
familiarised with the device (:func:`volitional_torque`). Everything but the law's and the
held effort's state is pure; the device keeps both.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.anthropometry import Arm, Segment, arm_of
from sim.control.raupex_dynamics import GRAVITY_M_S2, ChainParams
from sim.patient import ComputedTorqueVolition, MotorControl, PatientProfile

FloatArray = NDArray[np.float64]


def measured_arm(profile: PatientProfile) -> Arm:
    """De Leva's segments of ``profile``, upper arm and forearm stretched to measured lengths.

    Where a length was measured (RAUPEX operators A-D, Table 4) it replaces the table's; mass
    stays the table's share of body mass, the CoM keeps its fraction of the length, the moments
    of inertia scale with length squared (same radii of gyration in % of length).
    """
    arm = arm_of(profile.person)

    def stretched(seg: Segment, length: float | None) -> Segment:
        if length is None:
            return seg
        f = length / seg.length_m
        return Segment(
            seg.mass_kg,
            length,
            seg.com_m * f,
            tuple(i * f * f for i in seg.inertia_kgm2),  # type: ignore[arg-type]
        )

    return Arm(
        stretched(arm.upper_arm, profile.upper_arm_m),
        stretched(arm.forearm, profile.forearm_m),
        arm.hand,
    )


@dataclass(frozen=True)
class ArmDynamics:
    """A two-link chain's inertia (eq. 2) and an arm's gravity (eq. 4), scalar for per-tick use.

    M(th) = [[alpha + 2 beta cos th2, gamma + beta cos th2], [gamma + beta cos th2, delta]],
    g1 = a1 sin th1 + a2 sin(th1 + th2), g2 = a2 sin(th1 + th2).

    Attributes:
        alpha, beta, gamma, delta: inertia constants [kg m^2] (delta = gamma for a bare arm;
            a reflected rotor inertia adds to alpha and delta only).
        a1, a2: gravity constants [N m].
    """

    alpha: float
    beta: float
    gamma: float
    delta: float
    a1: float
    a2: float

    @classmethod
    def of(cls, arm: Arm) -> ArmDynamics:
        ua, fa, hd = arm.upper_arm, arm.forearm, arm.hand
        m2 = fa.mass_kg + hd.mass_kg
        lc2 = (fa.mass_kg * fa.com_m + hd.mass_kg * (fa.length_m + hd.com_m)) / m2
        i2 = (
            fa.inertia_kgm2[1]
            + fa.mass_kg * (fa.com_m - lc2) ** 2
            + hd.inertia_kgm2[1]
            + hd.mass_kg * (fa.length_m + hd.com_m - lc2) ** 2
        )
        l1 = ua.length_m
        gamma = m2 * lc2**2 + i2
        g = GRAVITY_M_S2
        return cls(
            alpha=ua.inertia_kgm2[1] + ua.mass_kg * ua.com_m**2 + m2 * l1**2 + gamma,
            beta=m2 * l1 * lc2,
            gamma=gamma,
            delta=gamma,
            a1=g * (ua.mass_kg * ua.com_m + m2 * l1),
            a2=g * m2 * lc2,
        )

    def plus_inertia(self, chain: ChainParams) -> ArmDynamics:
        """This gravity with the inertia of ``chain`` (eq. 2, reflected rotor inertia included) added."""
        l1, m2 = chain.l1_m, chain.link2.mass_kg
        lc2 = chain.link2.com_m
        gamma = m2 * lc2**2 + chain.link2.inertia_kgm2
        alpha = chain.link1.mass_kg * chain.link1.com_m**2 + chain.link1.inertia_kgm2
        alpha += m2 * l1**2 + gamma
        r1, r2 = chain.rotor_inertia_kgm2
        return dataclasses.replace(
            self,
            alpha=self.alpha + alpha + r1,
            beta=self.beta + m2 * l1 * lc2,
            gamma=self.gamma + gamma,
            delta=self.delta + gamma + r2,
        )

    def mass_matrix(self, th2: float) -> tuple[float, float, float]:
        """(M11, M12, M22) [kg m^2] at elbow angle ``th2`` [rad]."""
        c = self.beta * math.cos(th2)
        return self.alpha + 2.0 * c, self.gamma + c, self.delta

    def gravity(self, th1: float, th2: float) -> tuple[float, float]:
        """(g1, g2) [N m] of eq. 4 for the arm."""
        s12 = self.a2 * math.sin(th1 + th2)
        return self.a1 * math.sin(th1) + s12, s12

    def joint_torques(
        self, theta: ArrayLike, rate: ArrayLike, accel: ArrayLike
    ) -> tuple[FloatArray, FloatArray]:
        """M ddtheta + C dtheta + G (eq. 1-4 for this chain) at each sample [N m].

        The moments the arm's own dynamics ask for at the shoulder and elbow: for a relaxed
        arm what the cuffs and the passive tissues supply, for a moving wearer what their
        muscles add to that. Coriolis and centrifugal terms as
        :func:`~sim.control.raupex_dynamics.coriolis_matrix`, with h = -beta sin th2.

        Args:
            theta: (shoulder, elbow) angles [rad], shape (2,) or (2, n).
            rate: their rates [rad/s], same shape.
            accel: their accelerations [rad/s^2], same shape.

        Returns:
            (tau_1, tau_2) [N m], each of the samples' shape.
        """
        th, w, a = (np.asarray(x, dtype=np.float64) for x in (theta, rate, accel))
        c2 = np.cos(th[1])
        h = -self.beta * np.sin(th[1])
        m11 = self.alpha + 2.0 * self.beta * c2
        m12 = self.gamma + self.beta * c2
        s12 = self.a2 * np.sin(th[0] + th[1])
        tau1 = m11 * a[0] + m12 * a[1] + h * (2.0 * w[0] * w[1] + w[1] ** 2)
        tau2 = m12 * a[0] + self.delta * a[1] - h * w[0] ** 2
        return tau1 + self.a1 * np.sin(th[0]) + s12, tau2 + s12

    def gravity_acceleration(self, th1: float, th2: float) -> tuple[float, float]:
        """M^-1 G [rad/s^2]: the joint accelerations the arm's weight alone would cause."""
        m11, m12, m22 = self.mass_matrix(th2)
        g1, g2 = self.gravity(th1, th2)
        det = m11 * m22 - m12 * m12
        return (m22 * g1 - m12 * g2) / det, (m11 * g2 - m12 * g1) / det


def make_volition(
    arm: ArmDynamics, impairment: float, dt_s: float, rng: np.random.Generator
) -> ComputedTorqueVolition:
    """The wearer's volitional law on ``arm``, at rest at (0, 0) (computed-torque form).

    On the two-joint arm the inertia matrix is strongly coupled (M12 is about twice M22: the
    elbow is three times more mobile when the shoulder moves too), and per-joint gains sized on
    M11 and M22 with the 40 ms feedback delay make the free arm unstable (a simulated arm
    holding a posture diverges within two seconds), so the law runs with unit inertia per joint
    and its acceleration command is mapped through the arm's inertia matrix
    (:class:`~sim.patient.ComputedTorqueVolition`, :func:`volitional_torque`): feed-forward,
    feedback and the gravity model are all M-weighted and each joint's loop has the law's 1 Hz
    design bandwidth. Strength is clipped in torque (50 N m x capacity), motor noise set so the
    elbow gets the law's 0.15 N m (referred to its inertia, delta), and the gravity-adaptation
    normalisers are the arm's largest gravity torques divided by the diagonal inertia with the
    elbow at 90 deg. With a gravity scale a joint adapts through its gravity gain only (no
    integral), and :func:`volitional_torque` gives the law no gravity, so as configured the
    wearer does not adapt. Nor do they learn a viscous load (``learns_velocity_loads`` off): the
    rule's gradient is a forward model of the person's own arm under their feedback, but in passive
    mode the arm feels the coupled inertia of :class:`ImpedanceCoupling` and the feedback map is not
    scaled to it, so the gradient is wrong there. Measured with it on: the learned shoulder gain
    grew to 16 1/s and drove robot and arm past every operator's plan into a soft joint limit
    (passive protocol, operators A-D at impairment 0.5).

    Args:
        arm: the wearer's true arm.
        impairment: 0..1 (the patient profile's).
        dt_s: control period [s].
        rng: the wearer's random stream (seeded by the device).
    """
    m11, _, m22 = arm.mass_matrix(math.pi / 2.0)
    volition = ComputedTorqueVolition(
        2,
        impairment,
        dt_s,
        rng,
        MotorControl(learns_velocity_loads=False),
        noise_inertia_kgm2=arm.delta,
        gravity_scale_rad_s2=((arm.a1 + arm.a2) / m11, arm.a2 / m22),
    )
    volition.reset((0.0, 0.0), (0.0, 0.0))
    return volition


@dataclass(frozen=True)
class ImpedanceCoupling:
    """How the passive mode's impedance law couples the wearer to robot and arm, per tick.

    From raupex_impedance.py's closed loop (robot torque k_p (tau_I - tau_q) + G + tau_F, the
    quasi-interaction tau_q = K_c Delta theta + L_O, tau_I ~ K Delta theta with the cuffs'
    joint-space stiffness K_c): the robot is pulled by A K_c Delta theta with

        A = (1 - k_p) I + k_p K K_c^-1,

    and the wearer's arm by their torque less the cuff's, M_O ddtheta = tau_w - K_c Delta theta
    (its weight left aside). Eliminating Delta theta (the arm and robot accelerate together),
    the inertia the wearer drives is

        M_felt = A^-1 (M_R + k_p M_O) + M_O,

    (M_R + M_O) / (1 - k_p) where the cuffs are stiff against K (the shoulder, K_c about 400
    N m/rad) but much less at the elbow, whose cuff stiffness (40-55 N m/rad, with the
    wearer's forearm cuff radius) is of the order of K and carries the wearer's push on to
    the robot. Holding a posture they carry S G_O of the arm's weight (Statics:
    Delta theta = -(r K + K_c)^-1 G_O, r = k_p / (1 - k_p), and tau_w = G_O + K_c Delta theta),
    with

        S = k_p K (k_p K + (1 - k_p) K_c)^-1 = I - (1 - k_p) A^-1,

    0 at k_p = 0 (the device carries the whole arm), the identity at k_p = 1. At the default
    k_p = 0.5 and K = 30 N m/rad, for the default wearer: S11 0.12-0.17 and S22 0.37-0.78
    (elbow at 130..0 deg), S12 -0.24..0.01: they carry 5-18 % of the shoulder's gravity
    torque and 37-78 % of the elbow's.

    Attributes:
        force_kp: the inner force loop's gain k_p, 0..1 [-].
        drive_inverse: A^-1 as (i11, i12, i21, i22) [-].
    """

    force_kp: float
    drive_inverse: tuple[float, float, float, float]

    @classmethod
    def of(
        cls,
        cuff_stiffness: tuple[float, float, float],
        stiffness_nm: tuple[float, float],
        force_kp: float,
    ) -> ImpedanceCoupling:
        """The coupling of impedance stiffness ``stiffness_nm`` (K_1, K_2) [N m/rad] and gain
        ``force_kp`` through cuffs of joint-space stiffness (K11, K12, K22) [N m/rad]
        (:func:`~sim.control.raupex_dynamics.cuff_joint_stiffness`)."""
        c11, c12, c22 = cuff_stiffness
        q = force_kp
        det_c = c11 * c22 - c12 * c12
        k1, k2 = q * stiffness_nm[0] / det_c, q * stiffness_nm[1] / det_c
        a11, a12 = 1.0 - q + k1 * c22, -k1 * c12
        a21, a22 = -k2 * c12, 1.0 - q + k2 * c11
        det = a11 * a22 - a12 * a21
        return cls(q, (a22 / det, -a12 / det, -a21 / det, a11 / det))

    @property
    def weight_share(self) -> tuple[float, float, float, float]:
        """S = I - (1 - k_p) A^-1 as (S11, S12, S21, S22) [-]."""
        r = 1.0 - self.force_kp
        i11, i12, i21, i22 = self.drive_inverse
        return 1.0 - r * i11, -r * i12, -r * i21, 1.0 - r * i22

    def felt_inertia(
        self, arm: tuple[float, float, float], worn: tuple[float, float, float]
    ) -> tuple[float, float, float, float]:
        """M_felt = A^-1 (M_R + k_p M_O) + M_O as (F11, F12, F21, F22) [kg m^2], from the
        arm's (M11, M12, M22) and arm plus device's, ``worn``."""
        o11, o12, o22 = arm
        r = 1.0 - self.force_kp
        n11, n12, n22 = worn[0] - r * o11, worn[1] - r * o12, worn[2] - r * o22
        i11, i12, i21, i22 = self.drive_inverse
        return (
            i11 * n11 + i12 * n12 + o11,
            i11 * n12 + i12 * n22 + o12,
            i21 * n11 + i22 * n12 + o12,
            i21 * n12 + i22 * n22 + o22,
        )


class TargetHoldEffort:
    """The effort a wearer adds while they hold still short of a target they see.

    Someone following the state machine's set point on the display and stopped short of its
    limit point keeps pushing until they get there (a terminal correction); their delayed feedback
    alone, about 3 N m/rad at the elbow (the 1 Hz loop on the forearm's inertia), does not overcome
    the robot's static friction through the impedance law, and the exercise would wait for good.
    While the plan holds still the feedback torque K_fb e is integrated with the law's adaptation
    time (k_i = k_p / adaptation_time_s, the gain of the law's own integral, which
    :func:`make_volition` leaves unused) and capacity; when the plan moves on the integral is
    released with ``RELEASE_TIME_S``. Only while holding: integrating during movement reads the
    wearer's lag as a load, and robot and arm coasted past the plan into a soft limit.
    """

    RELEASE_TIME_S = 0.2
    """Time constant [s] of letting the held effort go once the plan moves on."""

    def __init__(self, volition: ComputedTorqueVolition) -> None:
        self._volition = volition
        self._effort = [0.0, 0.0]

    @property
    def effort_nm(self) -> tuple[float, float]:
        """The held effort [N m] (shoulder, elbow)."""
        return self._effort[0], self._effort[1]

    def reset(self) -> None:
        self._effort = [0.0, 0.0]

    def step(
        self,
        feedback_torque_nm: tuple[float, float],
        holding: bool,
        dt_s: float,
    ) -> tuple[float, float]:
        """Advance one tick; the held effort [N m].

        Args:
            feedback_torque_nm: K_fb e, the wearer's proportional feedback torque [N m].
            holding: the plan holds still at a target the wearer sees.
            dt_s: tick [s].
        """
        law = self._volition
        limit = law.strength_nm
        if holding:
            rate = law.capacity * dt_s / law.params.adaptation_time_s
            for i in range(2):
                value = self._effort[i] + rate * feedback_torque_nm[i]
                self._effort[i] = max(-limit, min(limit, value))
        else:
            keep = math.exp(-dt_s / self.RELEASE_TIME_S)
            self._effort = [self._effort[0] * keep, self._effort[1] * keep]
        return self._effort[0], self._effort[1]


def volitional_torque(
    volition: ComputedTorqueVolition,
    arm: ArmDynamics,
    worn: ArmDynamics,
    theta: tuple[float, float],
    dtheta: tuple[float, float],
    target: tuple[float, float],
    rate: tuple[float, float],
    accel: tuple[float, float],
    passive_weight: float = 0.0,
    coupling: ImpedanceCoupling | None = None,
    hold: TargetHoldEffort | None = None,
    holding: bool = False,
    dt_s: float = 0.0,
) -> tuple[float, float]:
    """The familiarised wearer's joint torques [N m]; advances ``volition`` one tick.

    The device compensates the arm's weight (eq. 4 on the combined chain), and in active mode
    the robot's position control carries it, so there a familiarised wearer issues no weight
    torque (the law gets no gravity) and drives their own arm's inertia M_O (the robot moves
    itself). In passive mode they have learned the coupling (:class:`ImpedanceCoupling`): the
    share of their weight the impedance law leaves them, issued at the posture they plan
    (left to their delayed feedback it kept them 4-10 deg short of a held plan), and the
    inertia M_felt they drive. M_ff blends M_O and M_felt with the passive weight.

    Torque = M_fb u + (M_ff - M_fb) ddtheta_plan + weight, u the volitional law's
    acceleration command (feed-forward and delayed feedback). The feedback map M_fb is M_ff
    scaled so that its elbow entry is the bare arm's: it has the coupling of the plant the
    wearer drives (so a shoulder correction does not move the elbow), and the loop gain
    the law was designed for at the joint whose arm-in-cuff resonance (several Hz) is
    nearest the 75 ms of feedback delay and activation; scaled to the felt inertia
    instead, the delayed feedback destabilises that resonance when the robot holds still.
    With no passive weight M_ff = M_fb = M_O: the plain computed-torque map.

    Args:
        volition: the wearer's law (:func:`make_volition`).
        arm: the wearer's own arm (M_O).
        worn: arm plus device (M_O + M_R, :meth:`ArmDynamics.plus_inertia`).
        theta, dtheta: the wearer's true joint angles [rad] and rates [rad/s].
        target, rate, accel: the wearer's plan [rad], [rad/s], [rad/s^2].
        passive_weight: 0..1, the controller's blend towards the passive mode (0 when the
            device is not running).
        coupling: the impedance law's coupling this tick (needed when ``passive_weight`` > 0).
        hold: the wearer's :class:`TargetHoldEffort`, None for none.
        holding: the plan holds still at a target the wearer sees.
        dt_s: tick [s] (for ``hold``).
    """
    if hold is not None and not dt_s > 0.0:
        raise ValueError(f"dt_s must be > 0 with a hold effort, got {dt_s}")
    if passive_weight > 0.0 and coupling is None:
        raise ValueError("a passive weight needs the impedance coupling")
    o = arm.mass_matrix(theta[1])
    o11, o12, o22 = o
    if passive_weight <= 0.0 or coupling is None:
        if hold is not None:  # the robot carries them: nothing to push on for
            hold.step((0.0, 0.0), False, dt_s)
        u = volition.acceleration_command(theta, dtheta, target, rate, accel)
        tau0, tau1 = volition.torque(((o11, o12), (o12, o22)), u)
        return tau0, tau1
    felt11, felt12, felt21, felt22 = coupling.felt_inertia(o, worn.mass_matrix(theta[1]))
    f11 = o11 + passive_weight * (felt11 - o11)
    f12 = o12 + passive_weight * (felt12 - o12)
    f21 = o12 + passive_weight * (felt21 - o12)
    f22 = o22 + passive_weight * (felt22 - o22)
    c = o22 / f22
    b11, b12, b21, b22 = c * f11, c * f12, c * f21, o22
    u = volition.acceleration_command(theta, dtheta, target, rate, accel)
    # u's feed-forward is capacity (1 + eps) ddtheta_plan (eps: the law's internal-model
    # error), so the inertia M_ff - M_fb that M_fb u leaves out gets the same factor, and so
    # does the weight they have learned to carry, S G_O at the posture they plan. Not through
    # the law's gravity adaptation: adapting while they move (their lag reads as a weight
    # error) drove robot and arm past their plan into a soft limit.
    gain = volition.capacity * (1.0 + volition.params.internal_model_error)
    e11, e12 = gain * (f11 - b11), gain * (f12 - b12)
    e21, e22 = gain * (f21 - b21), gain * (f22 - b22)
    g0, g1 = arm.gravity(target[0], target[1])
    s11, s12, s21, s22 = coupling.weight_share
    w = passive_weight * gain
    tau0 = b11 * u[0] + b12 * u[1] + e11 * accel[0] + e12 * accel[1] + w * (s11 * g0 + s12 * g1)
    tau1 = b21 * u[0] + b22 * u[1] + e21 * accel[0] + e22 * accel[1] + w * (s21 * g0 + s22 * g1)
    if hold is not None:
        kp0, kp1 = volition.law.kp
        err0, err1 = kp0 * (target[0] - theta[0]), kp1 * (target[1] - theta[1])
        h0, h1 = hold.step((b11 * err0 + b12 * err1, b21 * err0 + b22 * err1), holding, dt_s)
        tau0 += passive_weight * h0
        tau1 += passive_weight * h1
    clipped0, clipped1 = volition.clip((tau0, tau1))
    return clipped0, clipped1


__all__ = [
    "ArmDynamics",
    "ImpedanceCoupling",
    "TargetHoldEffort",
    "make_volition",
    "measured_arm",
    "volitional_torque",
]
