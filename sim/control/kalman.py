"""Constant-velocity Kalman filter for one inclinometer angle (RAUPEX sec. 3.1).

RAUPEX's inclinometers (MPU-6500 accelerometer + gyroscope on an STM32F405) deliver the
inclination of the operator's upper arm and forearm after Kalman filtering on the micro-controller;
the paper does not give the filter. This is the usual two-state choice: state x = (angle, rate),
motion model "constant rate driven by white angular acceleration"::

    x_k+1 = F x_k + w,   F = [[1, dt], [0, 1]],
    Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]      (q: acceleration PSD [rad^2/s^3])
    z = angle (+ optionally the gyroscope rate),  R = diag(sigma_angle^2, sigma_rate^2)

Default noise parameters (stated estimates, see :class:`KalmanConfig`): sigma_angle = 0.5 deg,
sigma_rate = 0.5 deg/s, q = 10 rad^2/s^3. With angle-only updates the steady-state filter's natural
frequency is about (q / (sigma_angle^2 dt))^(1/4): at 1 kHz sampling 17 Hz (-3 dB at 34 Hz),
angle noise reduced to 0.33 of the raw sigma, 0.4 deg phase lag at 1 Hz; at 100 Hz sampling
10 Hz (-3 dB at 17 Hz), noise 0.69 of raw, 3.7 deg lag at 1 Hz. Both are well above the 1 Hz
maximum operating frequency of Table 2, so the filter lag stays small.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


class KalmanError(ValueError):
    """A Kalman filter parameter or input is invalid."""


@dataclass(frozen=True)
class KalmanConfig:
    """Noise parameters of :class:`ConstantVelocityKalman`.

    Attributes:
        angle_noise_std_rad: sigma of the measured angle [rad], > 0. Default 0.5 deg: the
            MPU-6500 accelerometer noise (300 ug/sqrt(Hz), about 0.1 deg at tens of Hz) plus
            strap movement of a segment-mounted sensor, which dominates.
        rate_noise_std_rad_s: sigma of the gyroscope rate [rad/s], > 0; used only when a rate is
            passed to :meth:`ConstantVelocityKalman.update`. Default 0.5 deg/s (gyro noise
            0.01 deg/s/sqrt(Hz) is far smaller; strap vibration dominates).
        accel_psd_rad2_s3: q, PSD of the white angular acceleration [rad^2/s^3], > 0. Default 10:
            an arm swinging at 1 Hz through about 1 rad sees tens of rad/s^2, concentrated below
            a few Hz.
        initial_angle_std_rad: sigma of the angle after :meth:`~ConstantVelocityKalman.reset`
            [rad], > 0.
        initial_rate_std_rad_s: sigma of the rate after reset [rad/s], > 0.
    """

    angle_noise_std_rad: float = math.radians(0.5)
    rate_noise_std_rad_s: float = math.radians(0.5)
    accel_psd_rad2_s3: float = 10.0
    initial_angle_std_rad: float = math.radians(5.0)
    initial_rate_std_rad_s: float = 1.0

    def __post_init__(self) -> None:
        for name in (
            "angle_noise_std_rad",
            "rate_noise_std_rad_s",
            "accel_psd_rad2_s3",
            "initial_angle_std_rad",
            "initial_rate_std_rad_s",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise KalmanError(f"{name} must be finite and > 0, got {v}")


class ConstantVelocityKalman:
    """Two-state (angle [rad], rate [rad/s]) Kalman filter for one segment inclination.

    Call :meth:`step` once per sample, or :meth:`predict` and :meth:`update` separately (e.g.
    predict every control tick, update when a sample arrives).
    """

    def __init__(
        self, config: KalmanConfig | None = None, angle_rad: float = 0.0, rate_rad_s: float = 0.0
    ) -> None:
        self._config = config if config is not None else KalmanConfig()
        self._x = np.zeros(2)
        self._p = np.eye(2)
        self.reset(angle_rad, rate_rad_s)

    @property
    def config(self) -> KalmanConfig:
        return self._config

    @property
    def angle_rad(self) -> float:
        """Filtered angle [rad]."""
        return float(self._x[0])

    @property
    def rate_rad_s(self) -> float:
        """Filtered rate [rad/s]."""
        return float(self._x[1])

    @property
    def covariance(self) -> NDArray[np.float64]:
        """State covariance, shape (2, 2) [rad^2, rad^2/s; rad^2/s, rad^2/s^2] (a copy)."""
        return self._p.copy()

    def reset(self, angle_rad: float = 0.0, rate_rad_s: float = 0.0) -> None:
        """Restart from the given state with the configured initial uncertainty."""
        if not (math.isfinite(angle_rad) and math.isfinite(rate_rad_s)):
            raise KalmanError("reset state must be finite")
        c = self._config
        self._x = np.array([angle_rad, rate_rad_s], dtype=np.float64)
        self._p = np.diag([c.initial_angle_std_rad**2, c.initial_rate_std_rad_s**2])

    def predict(self, dt_s: float) -> None:
        """Propagate the state over ``dt_s`` [s], > 0."""
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise KalmanError(f"dt_s must be finite and > 0, got {dt_s}")
        f = np.array([[1.0, dt_s], [0.0, 1.0]])
        q = self._config.accel_psd_rad2_s3 * np.array(
            [[dt_s**3 / 3.0, dt_s**2 / 2.0], [dt_s**2 / 2.0, dt_s]]
        )
        self._x = f @ self._x
        self._p = f @ self._p @ f.T + q

    def update(self, angle_rad: float | None, rate_rad_s: float | None = None) -> None:
        """Correct with a measured angle [rad] and optionally a gyroscope rate [rad/s].

        ``angle_rad=None`` with no rate is a dropped sample (no correction).
        """
        rows: list[int] = []
        z: list[float] = []
        r: list[float] = []
        c = self._config
        if angle_rad is not None:
            rows.append(0)
            z.append(angle_rad)
            r.append(c.angle_noise_std_rad**2)
        if rate_rad_s is not None:
            rows.append(1)
            z.append(rate_rad_s)
            r.append(c.rate_noise_std_rad_s**2)
        if not rows:
            return
        if not all(math.isfinite(v) for v in z):
            raise KalmanError(f"measurement must be finite, got {z}")
        h = np.eye(2)[rows]
        innovation = np.asarray(z) - h @ self._x
        s = h @ self._p @ h.T + np.diag(r)
        k = self._p @ h.T @ np.linalg.inv(s)
        self._x = self._x + k @ innovation
        # Joseph form keeps P symmetric positive definite under rounding.
        i_kh = np.eye(2) - k @ h
        self._p = i_kh @ self._p @ i_kh.T + k @ np.diag(r) @ k.T

    def step(
        self, dt_s: float, angle_rad: float | None, rate_rad_s: float | None = None
    ) -> tuple[float, float]:
        """Predict over ``dt_s`` [s], correct, and return (angle [rad], rate [rad/s])."""
        self.predict(dt_s)
        self.update(angle_rad, rate_rad_s)
        return self.angle_rad, self.rate_rad_s
