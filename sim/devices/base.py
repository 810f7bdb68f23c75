"""The interface every simulated device implements for the engine.

A device owns its MuJoCo model and data, its sensors (with their noise and rates), its actuator
plant, its simulated wearer and its pure controller objects. The engine calls, once per control
tick and in this order: ``sense``, ``drive_wearer``, ``control``, (safety supervisor),
``actuate``, ``advance``; then ``signals`` for the snapshot. Nothing outside ``sim/`` touches the
device's ``MjData``: observers get ``qpos`` copies in snapshots and the model XML to build their own.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from sim.params import ParamTable
from sim.patient import PatientError, PatientProfile
from sim.safety import ActuatorCommand, SafetyLimits, SafetyReading


class DeviceError(ValueError):
    """A request the device cannot take; the message says why and what is valid."""


def parse_patient(patient: Mapping[str, Any]) -> PatientProfile:
    """A PatientProfile from a command's mapping; DeviceError names the bad field."""
    try:
        return PatientProfile.from_mapping(patient)
    except PatientError as exc:
        raise DeviceError(str(exc)) from None


class Device(ABC):
    """One simulated device worn by one simulated person."""

    name: ClassVar[str]
    #: Operating modes the console offers; the first is the default.
    modes: ClassVar[tuple[str, ...]]
    #: Name of each drive, in command order.
    actuator_names: tuple[str, ...]
    params: ParamTable
    limits: SafetyLimits
    control_dt_s: float = 0.001

    def __init__(self) -> None:
        self.mode: str = self.modes[0]

    # -- configuration (engine calls these only between ticks) ------------------------------
    def set_mode(self, mode: str) -> None:
        """Select an operating mode; DeviceError lists the valid ones."""
        if mode not in self.modes:
            raise DeviceError(
                f"mode must be one of {list(self.modes)} for {self.name}, got {mode!r}"
            )
        self.mode = mode

    @abstractmethod
    def validate_exercise(self, exercise: Mapping[str, Any]) -> None:
        """Raise DeviceError naming the field if ``exercise`` is not valid for this device."""

    @abstractmethod
    def select_exercise(self, exercise: Mapping[str, Any]) -> None:
        """Choose the reference the wearer follows / the device plays (validated first)."""

    def validate_patient(self, patient: Mapping[str, Any]) -> None:
        """Raise DeviceError naming the field if ``patient`` is not a valid profile."""
        parse_patient(patient)

    @abstractmethod
    def set_patient(self, patient: Mapping[str, Any]) -> None:
        """Rebuild the wearer from a profile (only while idle; validated first)."""

    @abstractmethod
    def reset(self, seed: int) -> None:
        """Back to the initial posture with every random stream reseeded."""

    def begin_session(self) -> None:
        """Called on a start from idle (a new session), before ``activate``; a resume after a
        pause does not call it. A device whose exercise starts again with each session resets
        it here (the Myoshirt's sine); the default keeps the exercise where it was."""

    def start_refusal(self) -> str | None:
        """Why the selected exercise cannot start with the present settings, found before
        anything moves (a safety limit the exercise is certain to trip); None if it can.
        The engine refuses Start (from idle or a pause) with this reason."""
        return None

    def mode_refusal(self, mode: str) -> str | None:
        """Why ``mode`` cannot take over the session running or paused now (a safety limit it
        is certain to trip, as ``start_refusal`` finds for a start); None if it can. The
        engine refuses such a ``set_mode`` with this reason; idle, Start checks."""
        return None

    def activate(self) -> None:
        """Called on start: controllers begin from the present measurement."""

    def deactivate(self) -> None:
        """Called on stop/trip/reset: controllers drop their references and integrators."""

    def pause(self) -> None:
        """Called on pause: the exercise stands still until the next start (a resume).

        The default is ``deactivate``. A device whose drives would let the arm fall keeps
        holding it instead (the Myoshirt's support, the cable exoskeleton's posture; RAUPEX
        holds through its own deactivate), so that a pause never drops the patient's arm.
        """
        self.deactivate()

    # -- the tick -----------------------------------------------------------------------------
    @abstractmethod
    def sense(self, t_s: float) -> None:
        """Sample the sensors due at ``t_s`` (each at its own rate, with noise)."""

    @abstractmethod
    def drive_wearer(self, t_s: float) -> None:
        """Set the simulated person's voluntary torques for this tick."""

    @abstractmethod
    def control(self, t_s: float, running: bool) -> ActuatorCommand:
        """The controller's command from the measurements (an idle command when not running)."""

    @abstractmethod
    def safety_readings(self) -> tuple[SafetyReading, ...]:
        """Monitored quantities with their limits, from measurements."""

    def hold_command(self) -> ActuatorCommand | None:
        """Posture-holding command for ``hold`` trips; None if the device has none."""
        return None

    @abstractmethod
    def actuate(self, command: ActuatorCommand) -> None:
        """Hand the supervised command to the drives."""

    @abstractmethod
    def advance(self) -> None:
        """Integrate the physics over one control period."""

    @abstractmethod
    def applied_efforts(self) -> tuple[float, ...]:
        """Effort each drive actually applied in the last period [N or N m]."""

    @abstractmethod
    def signals(self) -> dict[str, float]:
        """Named signals for observers (units in the names)."""

    @abstractmethod
    def qpos(self) -> np.ndarray:
        """Copy of the generalized positions, for drawing the scene."""

    @property
    @abstractmethod
    def model_xml(self) -> str:
        """The MJCF of the current model, for observers that draw it."""

    @property
    def controller_name(self) -> str:
        """Name of the controller in use (the mode, unless a device maps modes otherwise)."""
        return self.mode

    def status_extra(self) -> dict[str, Any]:
        """Device-specific fields for the status query (exercise, patient, ...)."""
        return {}
