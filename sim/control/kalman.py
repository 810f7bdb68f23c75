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
        # x = F x, P = F P F^T + Q with F = [[1, dt], [0, 1]], written out: the filter runs at
        # the sensor rate on a 2-state vector, where numpy's per-call overhead would dominate.
        q = self._config.accel_psd_rad2_s3
        (p00, p01), (p10, p11) = self._p
        x0, x1 = self._x
        a = p00 + dt_s * p10
        b = p01 + dt_s * p11
        self._x = np.array([x0 + dt_s * x1, x1])
        self._p = np.array(
            [
                [a + dt_s * b + q * dt_s**3 / 3.0, b + q * dt_s**2 / 2.0],
                [p10 + dt_s * p11 + q * dt_s**2 / 2.0, p11 + q * dt_s],
            ]
        )

    def update(self, angle_rad: float | None, rate_rad_s: float | None = None) -> None:
        """Correct with a measured angle [rad] and optionally a gyroscope rate [rad/s].

        ``angle_rad=None`` with no rate is a dropped sample (no correction).
        """
        c = self._config
        if angle_rad is None and rate_rad_s is None:
            return
        for v in (angle_rad, rate_rad_s):
            if v is not None and not math.isfinite(v):
                raise KalmanError(f"measurement must be finite, got {v}")
        (p00, p01), (p10, p11) = self._p
        x0, x1 = float(self._x[0]), float(self._x[1])
        if angle_rad is not None and rate_rad_s is not None:
            # H = I: K = P (P + R)^-1, closed-form 2x2 inverse.
            ra, rr = c.angle_noise_std_rad**2, c.rate_noise_std_rad_s**2
            s00, s01, s10, s11 = p00 + ra, p01, p10, p11 + rr
            det = s00 * s11 - s01 * s10
            i00, i01, i10, i11 = s11 / det, -s01 / det, -s10 / det, s00 / det
            k00 = p00 * i00 + p01 * i10
            k01 = p00 * i01 + p01 * i11
            k10 = p10 * i00 + p11 * i10
            k11 = p10 * i01 + p11 * i11
            e0, e1 = angle_rad - x0, rate_rad_s - x1
            self._x = np.array([x0 + k00 * e0 + k01 * e1, x1 + k10 * e0 + k11 * e1])
            k = ((k00, k01), (k10, k11))
            r = ((ra, 0.0), (0.0, rr))
        else:
            # One row of H: index j, scalar innovation variance.
            j = 0 if angle_rad is not None else 1
            z = angle_rad if angle_rad is not None else rate_rad_s
            assert z is not None  # both None returned above
            var = c.angle_noise_std_rad**2 if j == 0 else c.rate_noise_std_rad_s**2
            pj = ((p00, p10), (p01, p11))[j]  # column j of P
            sj = (p00, p11)[j] + var
            g0, g1 = pj[0] / sj, pj[1] / sj
            e = float(z) - (x0, x1)[j]
            self._x = np.array([x0 + g0 * e, x1 + g1 * e])
            k = ((g0, 0.0), (g1, 0.0)) if j == 0 else ((0.0, g0), (0.0, g1))
            r = ((var, 0.0), (0.0, 0.0)) if j == 0 else ((0.0, 0.0), (0.0, var))
        # Joseph form P = (I - K H) P (I - K H)^T + K R K^T (H = I restricted to the rows
        # measured; K's unmeasured columns are zero, so K H = K) keeps P symmetric positive
        # definite under rounding.
        (k00, k01), (k10, k11) = k
        a00, a01, a10, a11 = 1.0 - k00, -k01, -k10, 1.0 - k11
        b00 = a00 * p00 + a01 * p10
        b01 = a00 * p01 + a01 * p11
        b10 = a10 * p00 + a11 * p10
        b11 = a10 * p01 + a11 * p11
        (r00, r01), (r10, r11) = r
        kr00 = k00 * r00 + k01 * r10
        kr01 = k00 * r01 + k01 * r11
        kr10 = k10 * r00 + k11 * r10
        kr11 = k10 * r01 + k11 * r11
        self._p = np.array(
            [
                [
                    b00 * a00 + b01 * a01 + kr00 * k00 + kr01 * k01,
                    b00 * a10 + b01 * a11 + kr00 * k10 + kr01 * k11,
                ],
                [
                    b10 * a00 + b11 * a01 + kr10 * k00 + kr11 * k01,
                    b10 * a10 + b11 * a11 + kr10 * k10 + kr11 * k11,
                ],
            ]
        )

    def step(
        self, dt_s: float, angle_rad: float | None, rate_rad_s: float | None = None
    ) -> tuple[float, float]:
        """Predict over ``dt_s`` [s], correct, and return (angle [rad], rate [rad/s])."""
        self.predict(dt_s)
        self.update(angle_rad, rate_rad_s)
        return self.angle_rad, self.rate_rad_s
