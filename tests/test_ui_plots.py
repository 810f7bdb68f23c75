"""The live plots as a therapist reads them: axis ranges, reference styling, legends, padding.

The unit tests check the pure parts of ``console.ui.plots`` (chart choice, y-ranges, series
options) on the signals each device really declares. The browser tests (marker ``browser``)
open the console in Debian's Chromium against an in-process server and read each device's
charts at rest as uPlot drew them: the top tick label inside the canvas, no "--" in a legend,
a tension axis from 0 N, an axis no narrower than its minimum span.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, cast

import numpy as np
import pytest
import viser

from console.ui.plots import (
    ANGLE_RANGE_DEG,
    AXIS_HEADROOM,
    PADDING_PX,
    TENSION_RANGE_N,
    TORQUE_RANGE_NM,
    Chart,
    PlotBoard,
    YRange,
    chart_options,
    charts_for,
    is_reference,
    measured_of,
    series_hues,
    series_options,
    y_scale,
)
from sim.devices import available_devices, make_device
from sim.devices.cable4 import LOAD_CELL_NOISE_N
from sim.engine import Engine
from tests.support import free_port, wait_until

AXIS_FONT_PX = 12.0
"""uPlot's axis font size [CSS px] (its default, which viser keeps)."""


@pytest.fixture(scope="module")
def device_signals() -> dict[str, list[str]]:
    """The signal names of one snapshot of every device in the build."""
    return {
        name: list(Engine(make_device(name), seed=0).tick().signals) for name in available_devices()
    }


def _by_title(charts: tuple[Chart, ...]) -> dict[str, Chart]:
    return {c.title: c for c in charts}


# -- y-axis ranges --------------------------------------------------------------------------


def test_cable_tension_axis_starts_at_zero_with_a_span_noise_does_not_fill(device_signals):
    if "cable4" not in device_signals:
        pytest.skip("cable4 is not part of this build")
    tension = _by_title(charts_for("cable4", device_signals["cable4"]))["Cable tensions [N]"]
    low, high = tension.y_range.soft
    assert tension.y_range.floor == 0.0 and low == 0.0  # a cable cannot push
    # At rest the readings are load-cell noise around 0 N: +-4 sigma fills under half the axis.
    assert 0.5 * (high - low) > 8 * LOAD_CELL_NOISE_N
    # uPlot's declarative range: 0 always on the axis and never crossed; the top at least 10 N.
    limits = cast(dict[str, Any], y_scale(tension.y_range)["range"])
    assert limits["min"] == {"soft": 0.0, "hard": 0.0, "mode": 1, "pad": AXIS_HEADROOM}
    assert limits["max"] == {"soft": high, "mode": 1, "pad": AXIS_HEADROOM}


def test_tendon_force_cannot_go_below_zero_either(device_signals):
    if "myoshirt" not in device_signals:
        pytest.skip("myoshirt is not part of this build")
    force = _by_title(charts_for("myoshirt", device_signals["myoshirt"]))["Tendon force [N]"]
    assert force.y_range.floor == 0.0 and force.y_range.soft[0] == 0.0


@pytest.mark.parametrize("device", ["myoshirt", "raupex", "cable4"])
def test_every_chart_of_a_device_has_a_minimum_span_in_its_displayed_unit(device_signals, device):
    """A device at rest (angles still, torques near zero) does not get a chart of noise: each
    axis spans at least a range of the quantity's own scale, in the unit the title names."""
    if device not in device_signals:
        pytest.skip(f"{device} is not part of this build")
    minimum = {"[deg]": 10.0, "[N]": 10.0, "[N m]": 2.0}
    charts = charts_for(device, device_signals[device])
    assert charts
    for chart in charts:
        unit = chart.title[chart.title.index("[") :]
        low, high = chart.y_range.soft
        assert high - low >= minimum[unit], chart.title
        if unit != "[deg]":
            assert low <= 0.0 <= high, chart.title  # a force or torque near 0 stays on the axis


def test_generic_charts_get_ranges_by_quantity_and_tensions_start_at_zero():
    charts = _by_title(
        charts_for("some_new_device", ["hip_rad", "knee_torque_nm", "cuff_n", "rope_tension_n"])
    )
    assert charts["Joint angles [deg]"].y_range == ANGLE_RANGE_DEG
    assert charts["Torques [N m]"].y_range == TORQUE_RANGE_NM
    assert charts["Forces [N]"].y_range.floor is None  # a cuff force pushes either way
    tensions = _by_title(charts_for("other_device", ["tension_1_n", "tension_2_n"]))
    assert tensions["Forces [N]"].y_range == TENSION_RANGE_N


def test_a_range_must_be_ordered_and_its_floor_below_it():
    with pytest.raises(ValueError, match="low < high"):
        YRange((1.0, 1.0))
    with pytest.raises(ValueError, match="floor"):
        YRange((0.0, 10.0), floor=1.0)


# -- references ---------------------------------------------------------------------------


def test_references_are_paired_with_the_signal_that_tracks_them():
    assert measured_of("force_ref_n", ["force_ref_n", "force_meas_n"]) == "force_meas_n"
    assert measured_of("q3_ref_rad", ["q3_ref_rad", "q3_rad"]) == "q3_rad"
    assert (
        measured_of("setpoint_elbow_rad", ["setpoint_elbow_rad", "theta_robot_elbow_rad"])
        == "theta_robot_elbow_rad"
    )
    assert measured_of("q3_ref_rad", ["q3_ref_rad"]) is None  # its partner is not on the chart
    assert not is_reference("force_meas_n") and not is_reference("prefix_n")


@pytest.mark.parametrize("device", ["myoshirt", "raupex", "cable4"])
def test_a_reference_is_a_band_beneath_its_measured_line_in_the_same_colour(device_signals, device):
    if device not in device_signals:
        pytest.skip(f"{device} is not part of this build")
    pairs = 0
    for chart in charts_for(device, device_signals[device]):
        series = series_options(chart)[1:]  # after time
        hues = series_hues(chart)
        for i, name in enumerate(chart.signals):
            partner = measured_of(name, chart.signals)
            if not is_reference(name):
                assert series[i]["stroke"] == hues[i]
                continue
            assert partner is not None, f"{name} has no measured signal on {chart.title}"
            j = chart.signals.index(partner)
            ref, meas = series[i], series[j]
            assert i < j, "uPlot draws in order: the band must come before the line"
            assert ref["width"] >= 3 * meas["width"]  # shows on both sides of the line
            assert ref["stroke"] != meas["stroke"]
            assert ref["stroke"].startswith("rgba(") and ref["stroke"].endswith(" 0.3)")
            assert hues[i] == hues[j] == meas["stroke"]
            pairs += 1
        measured = [h for n, h in zip(chart.signals, hues, strict=True) if not is_reference(n)]
        assert len(set(measured)) == len(measured), f"two lines share a colour on {chart.title}"
    assert pairs >= {"myoshirt": 2, "raupex": 2, "cable4": 4}[device]


# -- legend, padding, the options given to viser --------------------------------------------


def test_chart_options_hide_the_legend_values_and_pad_the_top_tick_label():
    chart = charts_for("cable4", ["q1_ref_rad", "q1_rad"])[0]
    options = chart_options(chart)
    assert options["legend"] == {"show": True, "live": False}
    top, right, _bottom, _left = options["padding"]
    assert top >= AXIS_FONT_PX / 2 + 2  # half the label above its tick, and a margin
    assert right > 0  # the last time label is centred on the right edge
    assert options["scales"]["y"] == y_scale(ANGLE_RANGE_DEG)
    assert [s["label"] for s in options["series"]] == ["t [s]", "q1 reference", "q1"]


class _FakeGui:
    """Records what ``PlotBoard`` asks viser for (``add_uplot`` keyword arguments)."""

    def __init__(self) -> None:
        self.calls: list[dict[str, Any]] = []

    def add_uplot(self, data: tuple[np.ndarray, ...], **kwargs: Any) -> object:
        self.calls.append({"data": data, **kwargs})
        return object()


def test_the_plot_board_hands_each_charts_options_to_viser():
    charts = charts_for("myoshirt", ["force_ref_n", "force_meas_n", "theta_ref_rad"])
    gui = _FakeGui()
    PlotBoard(cast(viser.GuiApi, gui), charts)
    assert [c["title"] for c in gui.calls] == ["Tendon force [N]", "Shoulder elevation [deg]"]
    for call, chart in zip(gui.calls, charts, strict=True):
        assert call["padding"] == PADDING_PX
        assert call["legend"]["live"] is False
        assert call["scales"]["y"] == y_scale(chart.y_range)
        assert len(call["data"]) == len(call["series"]) == 1 + len(chart.signals)


# -- in the browser ---------------------------------------------------------------------------

CHARTS_JS = """() => {
  const registry = (window.__viserTestpoints || {}).uplots;
  if (!registry) return null;
  return Object.values(registry).map(({chart: u}) => {
    const canvas = u.root.querySelector('canvas').getBoundingClientRect();
    const axis = u.axes[1];
    const drawn = (axis._splits || []).filter((v, i) => v != null && axis._values[i] != null);
    const top = Math.max(...drawn);
    const centre = u.bbox.top / devicePixelRatio + u.valToPos(top, 'y');
    const fontPx = axis.font[1];
    return {
      title: u.root.querySelector('.u-title').innerText,
      samples: u.data[0].length, ticks: drawn.length,
      yMin: u.scales.y.min, yMax: u.scales.y.max,
      canvasHeight: canvas.height,
      topLabelTop: centre - fontPx / 2, topLabelBottom: centre + fontPx / 2,
      legend: u.root.querySelector('.u-legend').innerText,
      valueCells: u.root.querySelectorAll('.u-legend .u-value').length,
    };
  });
}"""


@pytest.fixture(scope="module")
def console_page(tmp_path_factory) -> Iterator[tuple[Any, Any]]:
    """(services, page): the console on the cable exoskeleton, idle, in headless Chromium."""
    playwright = pytest.importorskip("playwright.sync_api")
    from console.browser import CHROMIUM, CHROMIUM_ARGS
    from console.serve import start_services

    if not CHROMIUM.exists():
        pytest.skip("Debian's chromium is not installed")
    data: Path = tmp_path_factory.mktemp("plots-console")
    device = "cable4" if "cable4" in available_devices() else available_devices()[0]
    services = start_services(device=device, port=free_port(), data_dir=data, bus=False)

    def widen_deadline(*_: object) -> None:
        # Chromium's software rendering shares two cores with the engine; a tick-deadline
        # trip is not what these tests are about (as in test_ui_browser.py).
        supervisor = services.engine.supervisor
        supervisor.limits = dataclasses.replace(supervisor.limits, deadline_s=math.inf)

    services.engine.add_listener(
        lambda event: widen_deadline() if event.kind == "device_changed" else None
    )
    widen_deadline()
    try:
        with playwright.sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=list(CHROMIUM_ARGS))
            page = browser.new_page(viewport={"width": 1280, "height": 820})
            page.set_default_timeout(60_000)
            assert services.url is not None
            page.goto(services.url)
            page.get_by_role("button", name="EMERGENCY STOP").wait_for()
            yield services, page
            with contextlib.suppress(Exception):
                browser.close()
    finally:
        services.close()


def _charts_at_rest(services: Any, page: Any, device: str) -> dict[str, Mapping[str, Any]]:
    """``device``'s charts as drawn, once each holds 2 s of samples of the device at rest."""
    if services.engine.device.name != device:
        services.engine.submit({"op": "select_device", "device": device})
    wait_until(lambda: services.app._device == device, 30.0, what=f"{device} built")
    expected = {c.title for c in services.app.board.charts}

    def drawn() -> dict[str, Mapping[str, Any]] | None:
        charts = page.evaluate(CHARTS_JS)
        assert charts is not None, "viser's uPlot testpoints are missing"
        by_title = {c["title"]: c for c in charts}
        # uPlot computes an axis's ticks when it draws it, a frame after the data arrive.
        full = set(by_title) == expected and all(
            c["samples"] >= 100 and c["ticks"] > 0 for c in charts
        )
        return by_title if full else None

    return wait_until(drawn, 30.0, what=f"{device}'s charts with 2 s of samples")


@pytest.mark.browser
@pytest.mark.parametrize("device", ["cable4", "raupex", "myoshirt"])
def test_charts_at_rest_as_the_therapist_sees_them(console_page, device):
    if device not in available_devices():
        pytest.skip(f"{device} is not part of this build")
    services, page = console_page
    charts = _charts_at_rest(services, page, device)
    for title, chart in _by_title(services.app.board.charts).items():
        seen = charts[title]
        # The top tick label lies inside the canvas (it was cut off at its top edge).
        assert seen["topLabelTop"] >= 0.0, title
        assert seen["topLabelBottom"] <= seen["canvasHeight"], title
        # The legend names every series and shows no "--" (no value column at all).
        assert "--" not in seen["legend"] and seen["valueCells"] == 0, title
        for label in chart.labels:
            assert label in seen["legend"], (title, label)
        # At rest the axis spans at least its soft range, and a tension axis starts at 0.
        low, high = chart.y_range.soft
        assert seen["yMin"] <= low and seen["yMax"] >= high, (title, seen["yMin"], seen["yMax"])
        if chart.y_range.floor is not None:
            assert seen["yMin"] == chart.y_range.floor, title
