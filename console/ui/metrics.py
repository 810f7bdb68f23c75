"""Summary metrics of one session, from the signals sampled while it was running.

The pairing follows the signal naming every device uses (unit suffix last): a reference
``<stem>_ref_<unit>`` is compared with ``<stem>_meas_<unit>`` (what the device's sensors
report, as the papers evaluate) or, without one, ``<stem>_<unit>``. Each pair gives an RMSE
(Myoshirt paper eq. 19), angles reported in degrees as the papers tabulate them
(``theta_rmse_deg``). Where both angle pairs and an interaction force exist for a joint, the
RAUPEX indices AE and IF of its eq. 7 are added (``protocols.metrics``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from protocols.metrics import MetricsError, absolute_error, interaction_force_index, rmse

UNITS = ("_rad", "_nm", "_n", "_m")
_DEG = 180.0 / math.pi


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


def needed_signals(signal_names: Sequence[str]) -> tuple[str, ...]:
    """The signals ``session_metrics`` reads, so a session keeps only those."""
    names: list[str] = []
    for _, _, ref, meas in reference_pairs(signal_names):
        names += [ref, meas]
    names += [n for n in signal_names if _is_interaction_force(n)]
    return tuple(dict.fromkeys(names))


def _is_interaction_force(name: str) -> bool:
    return name.endswith("_n") and ("interaction" in name or name.startswith("if_"))


def session_metrics(samples: Mapping[str, np.ndarray]) -> dict[str, float]:
    """Summary of a session from equally spaced samples of its signals.

    Args:
        samples: signal name -> values while running, shape (n,) each, SI units.

    Returns:
        metric name (unit suffix last) -> value; metrics that cannot be computed (too few
        samples, a non-finite value) are left out.
    """
    names = list(samples)
    raupex_style = any(_is_interaction_force(n) for n in names)
    out: dict[str, float] = {}
    for stem, unit, ref, meas in reference_pairs(names):
        try:
            value = rmse(samples[ref], samples[meas])
        except MetricsError:
            continue
        if unit == "_rad":
            out[f"{stem}_rmse_deg"] = value * _DEG
        else:
            out[f"{stem}_rmse{unit}"] = value
        if unit == "_rad" and raupex_style:
            try:
                out[f"{stem}_ae"] = absolute_error(samples[ref], samples[meas])
            except MetricsError:
                pass
    for name in names:
        if not _is_interaction_force(name):
            continue
        # The angle that normalises IF is the joint's reference (RAUPEX eq. 7); a force is
        # tied to a joint by a shared stem prefix ("shoulder_interaction_n" -> "shoulder").
        joint = name.split("_", 1)[0]
        for stem, unit, ref, _ in reference_pairs(names):
            if unit == "_rad" and stem.startswith(joint):
                try:
                    out[f"{joint}_if"] = interaction_force_index(samples[name], samples[ref])
                except MetricsError:
                    pass
                break
    return {k: v for k, v in out.items() if math.isfinite(v)}
