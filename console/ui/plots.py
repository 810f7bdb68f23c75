"""Live plots: which signals go on which chart, a rolling window of samples, and the uPlot charts.

Charts are chosen from the signal names a device declares (unit suffix in the name, as
``sim.devices.base.Device.signals`` requires), so a new device's signals appear without UI
changes: angles ``*_rad`` on one chart (shown in degrees), forces and tensions ``*_n`` on
another, torques ``*_nm`` on a third. A device may have a curated choice in
``DEVICE_CHARTS`` (the Myoshirt's reference vs measured force and angle, paper fig. 5).

How the charts read (``series_options``, ``y_scale``, ``PADDING_PX``):

- a reference or set point is a wide translucent band in the hue of the signal that follows
  it, drawn beneath that signal's thin solid line: where the robot tracks it exactly both
  stay visible, the line inside the band;
- the y-axis always spans a chart's ``YRange.soft`` and grows past it to fit larger values,
  so that sensor noise around a device at rest, or a torque near zero, fills only part of the
  chart; tensions start at 0 (a cable or tendon cannot push; a reading below 0 is noise);
- the legend names the series without a value column: uPlot's legend shows the value under
  the cursor, and "--" while the cursor is elsewhere, which reads as a missing value;
- a top padding keeps the top tick label inside the chart (uPlot centres a label on its tick,
  and viser's default padding puts the top tick on the canvas edge).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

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
class YRange:
    """How a chart's y-axis is ranged, in the chart's displayed unit.

    Attributes:
        soft: (low, high) the axis always spans, whatever the data; data beyond it widens the
            axis (with ``AXIS_HEADROOM`` of the data's span). It is the minimum span that keeps
            a signal at rest from being blown up to fill the chart.
        floor: lowest value the axis ever shows (0 for tensions), or None.
    """

    soft: tuple[float, float]
    floor: float | None = None

    def __post_init__(self) -> None:
        low, high = self.soft
        if not low < high:
            raise ValueError(f"soft range must have low < high, got {self.soft}")
        if self.floor is not None and self.floor > low:
            raise ValueError(f"floor {self.floor} lies above the soft range {self.soft}")


ANGLE_RANGE_DEG = YRange((-10.0, 10.0))
"""Joint angles [deg]: a joint at rest sits near 0, its estimate's noise within about 1 deg."""
ELEVATION_RANGE_DEG = YRange((0.0, 90.0))
"""Shoulder elevation [deg]: the arm's working range, hanging (0) to horizontal (90)."""
TENSION_RANGE_N = YRange((0.0, 10.0), floor=0.0)
"""Cable tensions [N]: from 0 (a cable cannot push); up to at least 10 N, so that the +-2 N of
load-cell noise of a cable at rest and the 2 N preload read as small (an exercise's larger
tensions, some 20 N, widen the axis)."""
TENDON_FORCE_RANGE_N = YRange((0.0, 20.0), floor=0.0)
"""Tendon force [N]: from 0 (a tendon cannot push)."""
FORCE_RANGE_N = YRange((-10.0, 10.0))
"""Signed forces [N] (interaction forces at a cuff push either way)."""
TORQUE_RANGE_NM = YRange((-2.0, 2.0))
"""Joint torques [N m]: near 0 at rest (uPlot alone ranged an all-zero torque 0..100 N m)."""
AXIS_HEADROOM = 0.1
"""Margin past data beyond the soft range, as a fraction of the data's span."""


@dataclass(frozen=True)
class Chart:
    """One chart.

    Attributes:
        title: chart title with unit.
        signals: snapshot signal names drawn, in legend order.
        labels: legend label of each signal.
        scale: factor from the signal's SI unit to the displayed unit.
        y_range: y-axis range in the displayed unit.
    """

    title: str
    signals: tuple[str, ...]
    labels: tuple[str, ...]
    scale: float = 1.0
    y_range: YRange = FORCE_RANGE_N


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


def _chart(
    title: str, names: Sequence[str], scale: float = 1.0, y_range: YRange = FORCE_RANGE_N
) -> Chart:
    return Chart(title, tuple(names), tuple(_label(n) for n in names), scale, y_range)


REFERENCE_OF: dict[str, str] = {
    "setpoint_shoulder_rad": "theta_robot_shoulder_rad",
    "setpoint_elbow_rad": "theta_robot_elbow_rad",
}
"""References whose measured signal is not named by the rule of ``measured_of``."""


def is_reference(name: str) -> bool:
    """Whether ``name`` is a reference or set point (``*_ref_*``, ``setpoint_*``)."""
    return name in REFERENCE_OF or "ref" in name.split("_") or name.startswith("setpoint_")


def measured_of(reference: str, names: Sequence[str]) -> str | None:
    """The signal among ``names`` that tracks ``reference`` (``x_ref_n`` -> ``x_meas_n`` or
    ``x_n``), or None."""
    if not is_reference(reference):
        return None
    candidates = [REFERENCE_OF.get(reference, "")]
    if "_ref" in reference:
        candidates += [reference.replace("_ref", "_meas", 1), reference.replace("_ref", "", 1)]
    return next((c for c in candidates if c and c != reference and c in names), None)


DEVICE_CHARTS: dict[str, tuple[Chart, ...]] = {
    "myoshirt": (
        _chart("Tendon force [N]", ("force_ref_n", "force_meas_n"), 1.0, TENDON_FORCE_RANGE_N),
        _chart(
            "Shoulder elevation [deg]",
            ("theta_ref_rad", "theta_meas_rad"),
            _DEG,
            ELEVATION_RANGE_DEG,
        ),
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
            ANGLE_RANGE_DEG,
        ),
        _chart("Interaction forces [N]", ("interaction_upper_n", "interaction_lower_n")),
        _chart(
            "Joint torques [N m]",
            ("tau_cmd_shoulder_nm", "tau_cmd_elbow_nm"),
            1.0,
            TORQUE_RANGE_NM,
        ),
    ),
    "cable4": (
        _chart(
            "Joint angles [deg]",
            tuple(f"q{j}{kind}_rad" for j in range(1, 5) for kind in ("_ref", "")),
            _DEG,
            ANGLE_RANGE_DEG,
        ),
        _chart(
            "Cable tensions [N]",
            tuple(f"tension_{name}_n" for name in CABLE_NAMES),
            1.0,
            TENSION_RANGE_N,
        ),
    ),
}

# (suffix, chart title, scale, y-range); the order is the chart order. "_rad_s" etc. are
# rates and are left out on purpose: they are noisy and add little for the therapist.
_GENERIC = (
    ("_rad", "Joint angles [deg]", _DEG, ANGLE_RANGE_DEG),
    ("_n", "Forces [N]", 1.0, FORCE_RANGE_N),
    ("_nm", "Torques [N m]", 1.0, TORQUE_RANGE_NM),
)


def charts_for(device: str, signal_names: Sequence[str]) -> tuple[Chart, ...]:
    """The charts for ``device`` given the signals its snapshots carry."""
    present = set(signal_names)
    curated = DEVICE_CHARTS.get(device)
    if curated is not None:
        charts = tuple(
            _chart(c.title, [s for s in c.signals if s in present], c.scale, c.y_range)
            for c in curated
        )
        return tuple(c for c in charts if c.signals)
    generic: list[Chart] = []
    for suffix, title, scale, y_range in _GENERIC:
        names = [
            n
            for n in signal_names
            if n.endswith(suffix) and not (suffix == "_n" and n.endswith("_nm"))
        ][:MAX_SERIES]
        if not names:
            continue
        # Forces that are all tensions cannot be negative: their axis starts at 0.
        if suffix == "_n" and all("tension" in n.split("_") for n in names):
            y_range = TENSION_RANGE_N
        generic.append(_chart(title, names, scale, y_range))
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


_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2")
MEASURED_WIDTH_PX = 1.5
"""Line width of a measured signal [CSS px]."""
REFERENCE_WIDTH_PX = 7.0
"""Width of a reference's band [CSS px]: wide enough to show on both sides of the measured
line drawn over it, so that a reference tracked exactly is not hidden under that line."""
REFERENCE_ALPHA = 0.3
"""Opacity of a reference's band (the measured line over it keeps its full colour)."""
PADDING_PX = (12, 24, 0, 0)
"""Chart padding (top, right, bottom, left) [CSS px]. uPlot centres each tick label on its tick
and its axis font is 12 px: without a top padding (viser's default is 0) the label of a tick at
the top of the axis is cut in half by the canvas edge. The right padding is viser's default,
room for the last time label."""


def _rgba(color: str, alpha: float) -> str:
    """``#rrggbb`` with opacity ``alpha`` (0..1) as a CSS ``rgba()`` colour."""
    r, g, b = (int(color[k : k + 2], 16) for k in (1, 3, 5))
    return f"rgba({r}, {g}, {b}, {alpha:g})"


def series_hues(chart: Chart) -> tuple[str, ...]:
    """Colour of each of ``chart``'s signals: a reference takes the colour of the signal that
    tracks it, so that the pair reads as one; every other signal has its own."""
    hue: dict[str, str] = {}
    for name in chart.signals:
        if measured_of(name, chart.signals) is None:
            hue[name] = _COLORS[len(hue) % len(_COLORS)]
    return tuple(hue[measured_of(n, chart.signals) or n] for n in chart.signals)


def series_options(chart: Chart) -> tuple[uplot.Series, ...]:
    """uPlot series of ``chart``: time, then each signal in legend order.

    A measured signal is a thin solid line; a reference or set point a wide translucent band
    of the same colour. uPlot draws the series in order, and the curated charts list each
    reference before its measured signal, so the band lies beneath the line.
    """
    series = [uplot.Series(label="t [s]")]
    for name, label, color in zip(chart.signals, chart.labels, series_hues(chart), strict=True):
        if is_reference(name):
            series.append(
                uplot.Series(
                    label=label,
                    stroke=_rgba(color, REFERENCE_ALPHA),
                    width=REFERENCE_WIDTH_PX,
                    cap="round",
                )
            )
        else:
            series.append(uplot.Series(label=label, stroke=color, width=MEASURED_WIDTH_PX))
    return tuple(series)


def y_scale(y_range: YRange) -> uplot.Scale:
    """uPlot's y scale for ``y_range``, as its declarative range configuration.

    Soft limits in mode 1 are always part of the range while the data lie within them and
    give way to the data (padded by ``AXIS_HEADROOM``) beyond; a hard limit is never crossed.
    uPlot evaluates it in the browser at every redraw, so the axis follows the data without
    the chart being rebuilt (viser rebuilds a chart whose options change).
    """
    low, high = y_range.soft
    lower: dict[str, float] = {"soft": low, "mode": 1, "pad": AXIS_HEADROOM}
    if y_range.floor is not None:
        lower["hard"] = y_range.floor
    upper: dict[str, float] = {"soft": high, "mode": 1, "pad": AXIS_HEADROOM}
    return uplot.Scale(auto=True, range={"min": lower, "max": upper})


def chart_options(chart: Chart) -> dict[str, Any]:
    """Keyword arguments of ``GuiApi.add_uplot`` for ``chart`` other than its data and order."""
    return {
        "series": series_options(chart),
        "title": chart.title,
        "scales": {"x": uplot.Scale(time=False, auto=True), "y": y_scale(chart.y_range)},
        # Names and markers only: the live value column shows "--" unless the cursor is over
        # the chart, and a value formatter (the latest value with its unit) would be a
        # JavaScript function, which viser's uPlot options cannot carry.
        "legend": uplot.Legend(show=True, live=False),
        "padding": PADDING_PX,
        "aspect": 2.2,
    }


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
            self.handles.append(
                gui.add_uplot(
                    (np.array([0.0, WINDOW_S]),) + (empty,) * len(chart.signals),
                    order=float(order),
                    **chart_options(chart),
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
