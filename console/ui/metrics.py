"""Summary metrics of one session, from the signals sampled while it was running.

Two sources of metrics, both computed by ``protocols.metrics``:

- a device's own table (``DEVICE_METRICS``): the Myoshirt's SPARC of the measured elevation
  and force (its paper's smoothness measure, II-G, after the 10 Hz Butterworth filter);
  RAUPEX's AE and IF of its eq. 7 per joint, the operator's (wearer's) measured angle as the
  reference and the robot's as the response, and the interaction force at the cuff normalised
  by the operator's angle [N^2/rad^2]; the cable exoskeleton's RMSE of measured against
  commanded tension per cable;
- the naming rule every device follows (unit suffix last): a reference ``<stem>_ref_<unit>``
  is compared with ``<stem>_meas_<unit>`` (what the sensors report, as the papers evaluate)
  or, without one, ``<stem>_<unit>``, giving an RMSE (Myoshirt paper eq. 19), angles in
  degrees as the papers tabulate them (``theta_rmse_deg``, ``force_rmse_n``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from protocols.metrics import (
    MetricsError,
    absolute_error,
    butter_lowpass,
    interaction_force_index,
    rmse,
    sparc_of_signal,
)

SAMPLE_RATE_HZ = 200.0
"""Rate of the samples a session keeps for its metrics (and records) [Hz]: the Myoshirt paper's
logging rate (II-G)."""
UNITS = ("_rad", "_nm", "_n", "_m")
_DEG = 180.0 / math.pi


@dataclass(frozen=True)
class MetricSpec:
    """One summary metric.

    Attributes:
        name: metric name, unit suffix last.
        signals: the two signals it reads (reference first).
        compute: (reference, response) -> value.
        only_when: a signal that is 1 in the samples the metric is about (None: all), e.g.
            RAUPEX's ``mode_active``: its set point leads only in the active mode; in the
            passive mode it waits while the robot follows the patient.
    """

    name: str
    signals: tuple[str, str]
    compute: Callable[[np.ndarray, np.ndarray], float]
    only_when: str | None = None


def _rmse_deg(a: np.ndarray, b: np.ndarray) -> float:
    return rmse(a, b) * _DEG


def _if(force: np.ndarray, theta: np.ndarray) -> float:
    return interaction_force_index(force, theta)


def _sparc_of_response(_reference: np.ndarray, response: np.ndarray) -> float:
    """SPARC of the measured signal, filtered as the Myoshirt paper's analysis (II-G)."""
    return sparc_of_signal(butter_lowpass(response, SAMPLE_RATE_HZ), SAMPLE_RATE_HZ)


_CABLES = ("shoulder_1", "shoulder_2", "shoulder_3", "shoulder_4", "elbow_flexor", "elbow_extensor")

DEVICE_METRICS: dict[str, tuple[MetricSpec, ...]] = {
    # Myoshirt: smoothness of the movement and of the assistance (the tracking protocol's
    # pos_sparc and force_sparc); the reference is named only to pair the signals.
    "myoshirt": (
        MetricSpec("pos_sparc", ("theta_ref_rad", "theta_meas_rad"), _sparc_of_response),
        MetricSpec("force_sparc", ("force_ref_n", "force_meas_n"), _sparc_of_response),
    ),
    # Cable exoskeleton: how well each cable delivers the tension the QP asked for (eq. 7-8).
    "cable4": tuple(
        MetricSpec(f"tension_{c}_rmse_n", (f"tension_cmd_{c}_n", f"tension_{c}_n"), rmse)
        for c in _CABLES
    ),
    "raupex": (
        MetricSpec(
            "ae_shoulder", ("theta_wearer_shoulder_rad", "theta_robot_shoulder_rad"), absolute_error
        ),
        MetricSpec("ae_elbow", ("theta_wearer_elbow_rad", "theta_robot_elbow_rad"), absolute_error),
        MetricSpec(
            "if_shoulder_n2_rad2", ("interaction_upper_n", "theta_wearer_shoulder_rad"), _if
        ),
        MetricSpec("if_elbow_n2_rad2", ("interaction_lower_n", "theta_wearer_elbow_rad"), _if),
        MetricSpec(
            "shoulder_tracking_rmse_deg",
            ("setpoint_shoulder_rad", "theta_robot_shoulder_rad"),
            _rmse_deg,
            only_when="mode_active",
        ),
        MetricSpec(
            "elbow_tracking_rmse_deg",
            ("setpoint_elbow_rad", "theta_robot_elbow_rad"),
            _rmse_deg,
            only_when="mode_active",
        ),
    ),
}


def reference_pairs(signal_names: Sequence[str]) -> list[tuple[str, str, str, str]]:
    """(stem, unit suffix, reference name, measured name) for each pairable reference."""
    present = set(signal_names)
    pairs = []
    for name in signal_names:
        for unit in UNITS:
            marker = f"_ref{unit}"
            if name.endswith(marker):
                stem = name[: -len(marker)]
                for measured in (f"{stem}_meas{unit}", f"{stem}{unit}"):
                    if measured in present:
                        pairs.append((stem, unit, name, measured))
                        break
                break
    return pairs


def metric_specs(device: str, signal_names: Sequence[str]) -> tuple[MetricSpec, ...]:
    """The metrics a session of ``device`` with these signals gets."""
    present = set(signal_names)
    specs = [
        s
        for s in DEVICE_METRICS.get(device, ())
        if set(s.signals) <= present and s.only_when in present | {None}
    ]
    for stem, unit, ref, meas in reference_pairs(signal_names):
        if unit == "_rad":
            specs.append(MetricSpec(f"{stem}_rmse_deg", (ref, meas), _rmse_deg))
        else:
            specs.append(MetricSpec(f"{stem}_rmse{unit}", (ref, meas), rmse))
    return tuple(specs)


def needed_signals(specs: Sequence[MetricSpec]) -> tuple[str, ...]:
    """The signals the metrics read, so a session keeps only those."""
    names = (n for s in specs for n in (*s.signals, s.only_when) if n is not None)
    return tuple(dict.fromkeys(names))


def session_metrics(
    specs: Sequence[MetricSpec], samples: Mapping[str, np.ndarray]
) -> dict[str, float]:
    """Each metric from equally spaced samples taken while running.

    Args:
        specs: from ``metric_specs``.
        samples: signal name -> values, shape (n,) each, SI units.

    Returns:
        metric name -> value; a metric that cannot be computed (too few samples, a
        non-finite or all-zero reference, no sample where ``only_when`` holds) is left out.
    """
    out: dict[str, float] = {}
    for spec in specs:
        a, b = (samples.get(n) for n in spec.signals)
        if a is None or b is None:
            continue
        if spec.only_when is not None:
            when = samples.get(spec.only_when)
            if when is None or len(when) != len(a):
                continue
            keep = when >= 0.5
            if np.count_nonzero(keep) < 2:
                continue
            a, b = a[keep], b[keep]
        try:
            value = float(spec.compute(a, b))
        except MetricsError:
            continue
        if math.isfinite(value):
            out[spec.name] = value
    return out


@dataclass
class RepetitionCounter:
    """Repetitions a session completed, from the devices' ``repetitions`` signal (repetitions
    of the exercise completed) in the samples taken while running.

    A device's count restarts with its exercise (a start after a pause may replay it, or a
    finished exercise play again): the counter adds up what was completed between restarts.

    Attributes:
        total: repetitions completed so far.
        counted: True once a sample reported the signal (a device without it gets no count).
    """

    total: int = 0
    counted: bool = False
    _last: float | None = field(default=None, repr=False)

    def add(self, signals: Mapping[str, float]) -> None:
        """Count the progress of the next sample."""
        now = signals.get("repetitions", math.nan)
        if not math.isfinite(now):
            return
        if self._last is not None:
            self.total += max(0, round(now - self._last))
        self._last = now
        self.counted = True
