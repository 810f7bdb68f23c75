"""Live plots: which signals go on which chart, a rolling window of samples, and the uPlot charts.

Charts are chosen from the signal names a device declares (unit suffix in the name, as
``sim.devices.base.Device.signals`` requires), so a new device's signals appear without UI
changes: angles ``*_rad`` on one chart (shown in degrees), forces and tensions ``*_n`` on
another, torques ``*_nm`` on a third. A device may have a curated choice in
``DEVICE_CHARTS`` (the Myoshirt's reference vs measured force and angle, paper fig. 5).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import viser
from viser import uplot

from sim.control.cable4_cables import CABLE_NAMES

WINDOW_S = 10.0
"""Rolling window of every chart [s]."""
SAMPLE_PERIOD_S = 0.02
"""Chart sample period [s] (50 Hz: smooth at the 10 Hz redraw, 500 points per series)."""
MAX_SERIES = 8

_DEG = 180.0 / math.pi


@dataclass(frozen=True)
class Chart:
    """One chart.

    Attributes:
        title: chart title with unit.
        signals: snapshot signal names drawn, in legend order.
        labels: legend label of each signal.
        scale: factor from the signal's SI unit to the displayed unit.
    """

    title: str
    signals: tuple[str, ...]
    labels: tuple[str, ...]
    scale: float = 1.0


SIGNAL_LABELS: dict[str, str] = {
    "force_ref_n": "reference",
    "force_meas_n": "measured",
    "theta_ref_rad": "reference",
    "theta_meas_rad": "measured",
    "setpoint_shoulder_rad": "shoulder set point",
    "theta_robot_shoulder_rad": "shoulder (robot)",
    "setpoint_elbow_rad": "elbow set point",
    "theta_robot_elbow_rad": "elbow (robot)",
    "interaction_upper_n": "upper-arm cuff",
    "interaction_lower_n": "forearm cuff",
    "tau_cmd_shoulder_nm": "shoulder",
    "tau_cmd_elbow_nm": "elbow",
    **{f"q{j}_ref_rad": f"q{j} reference" for j in range(1, 5)},
    **{f"q{j}_rad": f"q{j}" for j in range(1, 5)},
    **{f"tension_{cable}_n": cable.replace("_", " ") for cable in CABLE_NAMES},
}
"""Legend labels of the curated charts' signals (the chart's title carries the quantity and
unit); any other signal is labelled by its name without the unit suffix, in words."""


def _label(name: str) -> str:
    if name in SIGNAL_LABELS:
        return SIGNAL_LABELS[name]
    for suffix in ("_rad", "_nm", "_n"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
            break
    return name.replace("_", " ")


def _chart(title: str, names: Sequence[str], scale: float = 1.0) -> Chart:
    return Chart(title, tuple(names), tuple(_label(n) for n in names), scale)


DEVICE_CHARTS: dict[str, tuple[Chart, ...]] = {
    "myoshirt": (
        _chart("Tendon force [N]", ("force_ref_n", "force_meas_n")),
        _chart("Shoulder elevation [deg]", ("theta_ref_rad", "theta_meas_rad"), _DEG),
    ),
    "raupex": (
        _chart(
            "Joint angles [deg]",
            (
                "setpoint_shoulder_rad",
                "theta_robot_shoulder_rad",
                "setpoint_elbow_rad",
                "theta_robot_elbow_rad",
            ),
            _DEG,
        ),
        _chart("Interaction forces [N]", ("interaction_upper_n", "interaction_lower_n")),
        _chart("Joint torques [N m]", ("tau_cmd_shoulder_nm", "tau_cmd_elbow_nm")),
    ),
    "cable4": (
        _chart(
            "Joint angles [deg]",
            tuple(f"q{j}{kind}_rad" for j in range(1, 5) for kind in ("_ref", "")),
            _DEG,
        ),
        _chart(
            "Cable tensions [N]",
            tuple(f"tension_{name}_n" for name in CABLE_NAMES),
        ),
    ),
}

# (suffix, chart title, scale); the order is the chart order. "_rad_s" etc. are rates and
# are left out on purpose: they are noisy and add little for the therapist.
_GENERIC = (
    ("_rad", "Joint angles [deg]", _DEG),
    ("_n", "Forces [N]", 1.0),
    ("_nm", "Torques [N m]", 1.0),
)


def charts_for(device: str, signal_names: Sequence[str]) -> tuple[Chart, ...]:
    """The charts for ``device`` given the signals its snapshots carry."""
    present = set(signal_names)
    curated = DEVICE_CHARTS.get(device)
    if curated is not None:
        charts = tuple(
            _chart(c.title, [s for s in c.signals if s in present], c.scale) for c in curated
        )
        return tuple(c for c in charts if c.signals)
    generic: list[Chart] = []
    for suffix, title, scale in _GENERIC:
        names = [
            n
            for n in signal_names
            if n.endswith(suffix) and not (suffix == "_n" and n.endswith("_nm"))
        ]
        if names:
            generic.append(_chart(title, names[:MAX_SERIES], scale))
    return tuple(generic)


class RollingWindow:
    """Last ``capacity`` samples of time and named series (ring buffer, NaN where missing).

    Args:
        names: series names.
        capacity: samples kept.
    """

    def __init__(self, names: Sequence[str], capacity: int) -> None:
        if capacity < 2:
            raise ValueError(f"capacity must be >= 2, got {capacity}")
        self.names = tuple(names)
        self.capacity = capacity
        self._data = np.full((capacity, 1 + len(self.names)), np.nan)
        self._count = 0
        self._next = 0

    def __len__(self) -> int:
        return min(self._count, self.capacity)

    def clear(self) -> None:
        self._data[:] = np.nan
        self._count = 0
        self._next = 0

    def append(self, t_s: float, values: Mapping[str, float]) -> None:
        row = self._data[self._next]
        row[0] = t_s
        for i, name in enumerate(self.names, start=1):
            value = values.get(name)
            row[i] = float(value) if value is not None else np.nan
        self._next = (self._next + 1) % self.capacity
        self._count += 1

    def arrays(self) -> tuple[np.ndarray, ...]:
        """(t, series...) oldest first, each of length ``len(self)``."""
        n = len(self)
        if self._count <= self.capacity:
            block = self._data[:n]
        else:
            block = np.concatenate([self._data[self._next :], self._data[: self._next]])
        return tuple(block[:, i].copy() for i in range(block.shape[1]))


_COLORS = ("#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2")


class PlotBoard:
    """The live charts of one device, shared by every browser (server-scope uPlot handles).

    Args:
        gui: the GUI API to add the charts to (the server's, inside a panel tab).
        charts: from ``charts_for``.
    """

    def __init__(self, gui: viser.GuiApi, charts: Sequence[Chart]) -> None:
        self.charts = tuple(charts)
        names = [s for c in self.charts for s in c.signals]
        self.window = RollingWindow(names, round(WINDOW_S / SAMPLE_PERIOD_S))
        self._last_t: float | None = None
        self.handles: list[viser.GuiUplotHandle] = []
        empty = np.zeros(2)
        for order, chart in enumerate(self.charts):
            series = [uplot.Series(label="t [s]")]
            for i, label in enumerate(chart.labels):
                series.append(
                    uplot.Series(label=label, stroke=_COLORS[i % len(_COLORS)], width=1.5)
                )
            self.handles.append(
                gui.add_uplot(
                    (np.array([0.0, WINDOW_S]),) + (empty,) * len(chart.signals),
                    tuple(series),
                    title=chart.title,
                    scales={"x": uplot.Scale(time=False, auto=True)},
                    legend=uplot.Legend(show=True),
                    aspect=2.2,
                    order=float(order),
                )
            )

    def add_sample(self, t_s: float, signals: Mapping[str, float]) -> None:
        """One snapshot's signals; a time going backwards (device reset) clears the window."""
        if self._last_t is not None and t_s < self._last_t:
            self.window.clear()
        self._last_t = t_s
        self.window.append(t_s, signals)

    def redraw(self) -> None:
        arrays = self.window.arrays()
        if len(arrays[0]) < 2:
            return
        t = arrays[0]
        column = 1
        for chart, handle in zip(self.charts, self.handles, strict=True):
            n = len(chart.signals)
            series = tuple(a * chart.scale for a in arrays[column : column + n])
            column += n
            handle.data = (t, *series)

    def remove(self) -> None:
        for handle in self.handles:
            handle.remove()
        self.handles.clear()
