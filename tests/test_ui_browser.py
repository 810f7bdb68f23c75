"""The therapist console driven in a real Chromium (Playwright), against an in-process server.

One server (real engine, real Myoshirt, paced to real time) and one browser serve the whole
module; each test continues from the state the previous one left, in file order, as a
therapist would: choose patient, mode and exercise, Start, tune, emergency stop, Reset; then a
second browser observes, takes control, and the operator's tab closes.

The test machine has two cores shared by Chromium's software WebGL and the 1 kHz engine, so
the supervisor's tick-deadline check is switched off: a deadline trip caused by the test's own
browser (or by anything else on a busy machine) would latch and is not what these tests are
about (the deadline itself is tested with the engine). Every other safety path is live.
Waits poll for a condition with a generous bound; nothing asserts on wall-clock durations.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import dataclasses
import math
import time
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("playwright.sync_api")
from playwright.sync_api import Browser, Locator, Page, ViewportSize, expect, sync_playwright
from viser.infra import ClientId

from console.browser import CHROMIUM, CHROMIUM_ARGS
from console.serve import Services, start_services
from console.ui.labels import device_label, mode_label, mode_of_label
from console.ui.panels import ClientPanel, element_id
from sim.devices import available_devices
from tests.support import free_port, wait_until

pytestmark = pytest.mark.browser


SCREENSHOTS = Path(__file__).resolve().parents[1] / "docs" / "screenshots"
VIEWPORT: ViewportSize = {"width": 1280, "height": 820}
TIMEOUT_MS = 60_000

expect.set_options(timeout=TIMEOUT_MS)

if not CHROMIUM.exists():
    pytest.skip("Debian's chromium is not installed", allow_module_level=True)


def _widen_deadline(services: Services) -> None:
    supervisor = services.engine.supervisor
    supervisor.limits = dataclasses.replace(supervisor.limits, deadline_s=math.inf)


class Recorder:
    """The engine's last 30 s of snapshots, every tick (engine-thread observer; appends only)."""

    def __init__(self) -> None:
        self.snapshots: collections.deque = collections.deque(maxlen=30_000)

    def __call__(self, snapshot) -> None:
        self.snapshots.append(snapshot)

    def since(self, seq: int) -> list:
        return [s for s in list(self.snapshots) if s.seq > seq]

    @property
    def seq(self) -> int:
        return self.snapshots[-1].seq


@pytest.fixture(scope="module")
def services(tmp_path_factory):
    data = tmp_path_factory.mktemp("console-data")
    svc = start_services(port=free_port(), data_dir=data, bus=False)

    def widen_on_switch(event) -> None:
        if event.kind == "device_changed":
            _widen_deadline(svc)

    svc.engine.add_listener(widen_on_switch)
    events: collections.deque = collections.deque(maxlen=2_000)
    svc.engine.add_listener(events.append)
    svc.events = events  # type: ignore[attr-defined]  # the tests' own, not a Services field
    _widen_deadline(svc)
    svc.engine.submit({"op": "reset", "confirm": True})  # clear a trip from start-up, if any
    recorder = Recorder()
    svc.engine.add_observer(recorder)
    svc.recorder = recorder  # type: ignore[attr-defined]  # the tests' own, not a Services field
    yield svc
    svc.close()


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=list(CHROMIUM_ARGS))
        yield b
        b.close()


def open_console(browser: Browser, services: Services) -> tuple[Page, ClientPanel]:
    known = set(services.app.panels)
    page = browser.new_page(viewport=VIEWPORT)
    page.set_default_timeout(TIMEOUT_MS)
    assert services.url is not None  # started with the console, not the bus alone
    page.goto(services.url)
    page.get_by_role("button", name="EMERGENCY STOP").wait_for()
    new = wait_until(lambda: set(services.app.panels) - known, what="the page's panel")
    panel = services.app.panels[next(iter(new))]
    return page, panel


def press_start(page: Page, services: Services, what: str = "running") -> None:
    """Press Start and wait for the session to run; if it does not, fail saying why: the
    engine's state, the safety latch, this page's role, the events around and the notices."""
    events = services.events  # type: ignore[attr-defined]
    before = list(events)
    page.get_by_role("button", name="Start").click()
    try:
        wait_until(lambda: services.engine.run_state == "running", what=what)
    except AssertionError as exc:
        since = [e for e in list(events) if e not in before]
        notices = page.locator(".mantine-Notification-root").all_inner_texts()
        raise AssertionError(
            f"{exc}: run state {services.engine.run_state}, safety "
            f"{services.engine.supervisor.status}, operator "
            f"{services.app.arbiter.operator} (panels {sorted(services.app.panels)}), events "
            f"since Start {[(e.kind, dict(e.data)) for e in since]}, the last before it "
            f"{[(e.kind, dict(e.data)) for e in before[-15:]]}, notices {notices}"
        ) from None


def row(page: Page, handle) -> Locator:
    """The label + input row of a viser widget (the label's ``for`` is the widget's uuid)."""
    return page.locator(f"label[for='{element_id(handle)}']").locator(
        "xpath=ancestor::div[contains(@class,'mantine-Flex-root')][1]"
    )


def choose(page: Page, handle, option: str) -> None:
    page.locator(f"[id='{element_id(handle)}']").click()
    page.get_by_role("option", name=option, exact=True).click()


def button(page: Page, handle) -> Locator:
    return page.locator(f"button[id='{element_id(handle)}']")


def expect_notification(page: Page, text: str) -> None:
    expect(page.locator(".mantine-Notification-root").filter(has_text=text).first).to_be_visible()


def screenshot_for_docs(page: Page, name: str) -> None:
    """The page as docs/screenshots shows it, without viser's notice that this headless
    browser renders WebGL in software (a test machine's trait, not the console's)."""
    notices = page.locator(".mantine-Notification-root").filter(has_text="Software WebGL")
    for k in range(notices.count()):
        with contextlib.suppress(Exception):
            notices.nth(k).locator("button").first.click(timeout=2000)
    # A notice that came back meanwhile (or whose close click missed) is hidden, not removed:
    # the page's own code still owns the element.
    page.evaluate(
        """() => document.querySelectorAll('.mantine-Notification-root').forEach(n => {
            if (n.textContent.includes('Software WebGL')) n.style.visibility = 'hidden';
        })"""
    )
    page.screenshot(path=str(SCREENSHOTS / name))


def send_as_page(services: Services, panel: ClientPanel, handle, value) -> None:
    """Deliver a widget update exactly as viser receives one from that browser's page."""
    from viser._messages import GuiUpdateMessage

    api = panel.gui
    future = asyncio.run_coroutine_threadsafe(
        api._handle_gui_updates(
            ClientId(panel.client.client_id),
            GuiUpdateMessage(element_id(handle), {"value": value}),
        ),
        services.app.server._event_loop,
    )
    future.result(timeout=5)


def pixels(locator: Locator) -> bytes:
    return locator.screenshot(animations="disabled")


@pytest.fixture(scope="module")
def operator(browser, services):
    page, panel = open_console(browser, services)
    # A page opened while the server has not yet seen the last test's page go connects as an
    # observer and is handed control a moment later; a click before that is refused.
    wait_until(lambda: services.app.arbiter.is_operator(panel.id), what="the page operating")
    expect(page.get_by_role("button", name="Start")).to_be_enabled()
    yield page, panel
    with contextlib.suppress(Exception):
        page.close()


def clipped_buttons(page: Page) -> list[str]:
    """The labels of the page's buttons whose text does not fit them (cut off at the edge)."""
    return page.evaluate(
        """() => [...document.querySelectorAll('button')]
            .filter(b => { const l = b.querySelector('.mantine-Button-label') || b;
                           return l.scrollWidth > l.clientWidth; })
            .map(b => b.innerText.trim())"""
    )


# -- the operator's session ------------------------------------------------------------------


def test_page_opens_as_operator_with_banner_and_estop(operator, services):
    page, panel = operator
    assert services.app.arbiter.is_operator(panel.id)
    expect(page.get_by_text("Operator", exact=True)).to_be_visible()
    assert services.engine.supervisor.status.ok, services.engine.supervisor.status
    expect(page.locator("#safety-banner")).to_have_attribute("data-state", "ok")
    estop = page.get_by_role("button", name="EMERGENCY STOP")
    expect(estop).to_be_enabled()
    assert (
        estop.bounding_box()["height"]
        > 2 * page.get_by_role("button", name="Start").bounding_box()["height"]
    )
    assert services.app.server.share_requests_refused == 0
    assert clipped_buttons(page) == []


def test_the_3d_view_lies_between_the_plots_and_the_controls(operator):
    """Neither panel covers the 3D view, so the device and patient the camera centres on are
    in sight. The control panel used to float over the right of the view, where the arm sat
    half behind it."""
    page, _ = operator
    boxes = [box for box in (c.bounding_box() for c in page.locator("canvas").all()) if box]
    view = max(boxes, key=lambda box: box["width"] * box["height"])  # the charts' are smaller
    plots = page.locator(".uplot").first.bounding_box()
    controls = page.get_by_role("button", name="EMERGENCY STOP").bounding_box()
    assert plots is not None and controls is not None
    assert plots["x"] + plots["width"] <= view["x"] + 1.0
    assert view["x"] + view["width"] <= controls["x"] + 1.0
    assert view["width"] >= 0.3 * VIEWPORT["width"]


def test_the_emergency_stop_stays_in_sight_when_the_panel_is_scrolled(operator):
    """A therapist tuning the parameters at the bottom of the control panel scrolled the
    emergency stop out of the window. It stays at the panel's top, uncovered, however far the
    panel is scrolled."""
    page, _ = operator
    estop = page.get_by_role("button", name="EMERGENCY STOP")
    scroll_panel = """(to) => {
        const b = [...document.querySelectorAll('button')]
            .find(x => x.innerText.includes('EMERGENCY STOP'));
        const view = b.closest('.mantine-ScrollArea-viewport');
        view.scrollTop = to === 'bottom' ? view.scrollHeight : 0;
        return view.scrollHeight - view.clientHeight;
    }"""
    assert page.evaluate(scroll_panel, "bottom") > 200, "the panel is taller than the window"
    try:
        expect(estop).to_be_in_viewport(ratio=1.0)
        box = estop.bounding_box()
        assert box is not None
        on_top = page.evaluate(
            "([x, y]) => document.elementFromPoint(x, y).closest('button').innerText",
            [box["x"] + box["width"] / 2, box["y"] + box["height"] / 2],
        )
        assert "EMERGENCY STOP" in on_top, "nothing scrolls over it"
    finally:
        page.evaluate(scroll_panel, "top")


def test_choose_patient_from_a_preset(operator, services):
    page, panel = operator
    page.get_by_role("tab", name="Patient").click()
    choose(page, panel.preset_dd, "Myoshirt participant, heavy end (1.90 m, 80 kg)")
    expect(row(page, panel.form_handles["mass_kg"]).locator("input")).to_have_value("80")
    button(page, panel.apply_patient_button).click()
    wait_until(
        lambda: services.engine.patient.get("pseudonym") == "myoshirt-heavy", what="set_patient"
    )
    assert services.engine.patient["height_m"] == 1.90
    assert services.store.find_patient("myoshirt-heavy") is not None
    expect_notification(page, "The patient profile on the device is now myoshirt-heavy")


def test_typed_garbage_is_refused_and_the_previous_value_kept(operator, services):
    page, panel = operator
    height = row(page, panel.form_handles["height_m"]).locator("input")
    height.fill("tall")
    button(page, panel.save_button).click()
    expect_notification(page, "Height [m] must be a number within 1.2..2.2")  # the real range
    expect(height).to_have_value("1.9")
    height.fill("3.5")  # a number, but no one is 3.5 m tall
    button(page, panel.save_button).click()
    expect_notification(page, "Height [m] must be within 1.2..2.2, got 3.5")
    expect(height).to_have_value("1.9")
    assert services.store.find_patient("myoshirt-heavy").profile.height_m == 1.90

    page.get_by_role("tab", name="Session").click()
    amplitude = row(page, panel.editor.texts["amplitude_deg"]).locator("input")
    amplitude.fill("forty")
    button(page, panel.editor.apply).click()
    expect_notification(page, "Amplitude [deg] must be a number")
    expect(amplitude).to_have_value("40")
    amplitude.fill("95")  # beyond the device's range
    button(page, panel.editor.apply).click()
    expect_notification(page, "Amplitude [deg] must be within 0..80 deg, got 95")
    expect(amplitude).to_have_value("40")
    assert services.engine.status()["exercise"]["amplitude_deg"] == 40.0


def test_choose_mode_and_exercise(operator, services):
    page, panel = operator
    choose(page, panel.mode_dd, "DF (direct force control)")
    wait_until(lambda: services.engine.device.mode == "DF", what="mode DF")
    choose(page, panel.mode_dd, "IF (indirect force control)")
    wait_until(lambda: services.engine.device.mode == "IF", what="mode IF")
    row(page, panel.editor.texts["frequency_hz"]).locator("input").fill("0.5")
    row(page, panel.editor.texts["amplitude_deg"]).locator("input").fill("35")
    button(page, panel.editor.apply).click()
    wait_until(
        lambda: services.engine.status()["exercise"].get("frequency_hz") == 0.5, what="exercise"
    )
    assert services.engine.status()["exercise"]["amplitude_deg"] == 35.0


def test_start_updates_plots_and_scene(operator, services):
    page, _ = operator
    press_start(page, services, what="running")
    expect(page.locator("#safety-banner")).to_contain_text("SAFETY OK · running")
    frames = services.app.scene_view.frames
    chart = page.locator(".uplot").first
    expect(chart).to_be_visible()
    before_chart, before_scene = pixels(chart), pixels(page.locator("canvas").first)
    time.sleep(1.0)
    wait_until(lambda: pixels(chart) != before_chart, what="the chart to change")
    wait_until(
        lambda: pixels(page.locator("canvas").first) != before_scene, what="the 3D view to change"
    )
    assert services.app.scene_view.frames > frames
    assert services.sessions.open_session_id is not None
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    screenshot_for_docs(page, "myoshirt.png")


def test_parameter_change_ramps_the_value_in_force(operator, services):
    page, panel = operator
    slider, shown = panel.sliders["support_pct"]
    expect(row(page, slider).locator("input").last).to_be_hidden()  # viser's box: see below
    start = services.recorder.seq
    requests: list[Any] = []  # who asked for which value, should the ramp not fall throughout

    def record_request(event: Any) -> None:
        if event.kind == "command_accepted" and event.data.get("op") == "set_params":
            requests.append((event.t_s, event.data.get("source"), event.data.get("args")))

    services.engine.add_listener(record_request)
    try:
        box = row(page, panel.typed["support_pct"]).locator("input")
        box.fill("30")
        wait_until(
            lambda: services.engine.device.params.in_force()["support_pct"] == 30.0,
            what="support 30 %",
        )
    finally:
        services.engine.remove_listener(record_request)
    seen = [s.params["support_pct"] for s in services.recorder.since(start)]
    assert any(30.0 < v < 70.0 for v in seen), "the value in force jumped instead of ramping"
    assert seen == sorted(seen, reverse=True), requests
    expect(row(page, shown).locator("input")).to_have_value("30 %")
    assert slider.value == 30.0

    box.fill("250")  # beyond the parameter's range: refused on the server, value kept
    expect_notification(page, "Support [% of arm weight] must be within 0..100 %, got 250")
    expect(box).to_have_value("30")
    assert services.engine.device.params.targets()["support_pct"] == 30.0


def test_typed_parameters_are_read_when_the_typing_settles(operator, services):
    """Keystroke by keystroke, as a person types: "3" on the way to "35" is not refused, and
    text that is not a number is (viser's own box beside the slider drops it silently)."""
    page, panel = operator
    box = row(page, panel.typed["support_pct"]).locator("input")
    box.click()
    box.press("Control+a")
    box.press_sequentially("35", delay=150)
    wait_until(lambda: services.engine.device.params.targets()["support_pct"] == 35.0, what="35 %")
    box.click()
    box.press("Control+a")
    box.press_sequentially("abc", delay=150)
    expect_notification(
        page, "Support [% of arm weight] must be a number within 0..100 %, got 'abc'"
    )
    expect(box).to_have_value("35")
    assert services.engine.device.params.targets()["support_pct"] == 35.0


def test_reset_while_running_is_refused_without_asking(operator, services):
    page, _ = operator
    assert services.engine.run_state == "running"
    page.get_by_role("button", name="Reset", exact=True).click()
    expect_notification(page, "reset refused: running; stop first")
    expect(page.get_by_role("button", name="Confirm reset")).to_have_count(0)
    assert services.engine.run_state == "running"


def test_emergency_stop_zeroes_effort_from_the_next_tick(operator, services):
    page, _ = operator
    wait_until(
        lambda: any(abs(v) > 1.0 for v in services.engine.last_snapshot.actuators.values()),
        what="effort",
    )
    estop = page.get_by_role("button", name="EMERGENCY STOP")
    banner = page.locator("#safety-banner")
    # The steps before scrolled the panel down to the widgets they used, which left the button
    # half under the panel's title bar, and a click there scrolls it first: that move is the
    # click's, not the banner's.
    estop.evaluate("button => button.scrollIntoView({block: 'center'})")
    before = estop.bounding_box(), banner.bounding_box()
    estop.click()
    wait_until(lambda: services.app.last_estop is not None, what="e-stop")
    _, after = services.app.last_estop
    wait_until(lambda: services.recorder.seq > after + 50, what="ticks after the e-stop")
    snaps = {s.seq: s for s in services.recorder.since(after - 10)}
    # Tick after+1 may have been computing when the button was pressed; every tick that began
    # after the press has zero effort and the latched e-stop.
    for seq in range(after + 2, after + 50):
        assert all(v == 0.0 for v in snaps[seq].actuators.values()), seq
        assert snaps[seq].safety.state == "estop"
    if snaps[after + 1].safety.state == "estop":
        assert all(v == 0.0 for v in snaps[after + 1].actuators.values())
    expect(banner).to_have_attribute("data-state", "estop")
    expect(banner).to_contain_text("STOPPED")
    # The banner grew with the reason, and the emergency stop did not move: it sits above it.
    estop_box, banner_box = estop.bounding_box(), banner.bounding_box()
    assert banner_box["height"] > before[1]["height"]
    assert estop_box["y"] == before[0]["y"] and estop_box["y"] < banner_box["y"]
    page.get_by_role("button", name="Start").click()
    expect_notification(page, "start refused: safety estop")


def test_reset_asks_for_confirmation_and_returns_to_idle(operator, services):
    page, _ = operator
    page.get_by_role("button", name="Reset", exact=True).click()
    expect(page.get_by_role("button", name="Confirm reset")).to_be_visible()
    # While the question is open the emergency stop stays reachable (a dialog covered it).
    page.get_by_role("button", name="EMERGENCY STOP").click(trial=True)
    page.get_by_role("button", name="Cancel").click()
    time.sleep(0.3)
    assert services.engine.supervisor.status.state == "estop"
    page.get_by_role("button", name="Reset", exact=True).click()
    page.get_by_role("button", name="Confirm reset").click()
    wait_until(lambda: services.engine.supervisor.status.ok, what="reset")
    assert services.engine.run_state == "idle"
    expect(page.locator("#safety-banner")).to_have_attribute("data-state", "ok")
    mark = services.recorder.seq
    wait_until(lambda: services.recorder.seq > mark + 100, what="ticks after reset")
    after = services.recorder.since(mark)
    assert all(s.run_state == "idle" for s in after)
    assert all(v == 0.0 for s in after for v in s.actuators.values())


def test_the_session_is_stored_and_listed_in_history(operator, services):
    page, panel = operator
    wait_until(lambda: services.sessions.last_closed is not None, what="the session to close")
    record = services.sessions.last_closed
    assert record.end_reason == (
        "reset after emergency stop: emergency stop pressed in the console by the operator "
        f"({panel.screen})"
    )
    assert record.duration_s > 0.5 and "force_rmse_n" in record.metrics
    assert Path(record.mcap_path).is_file()
    page.get_by_role("tab", name="History").click()
    choose(page, panel.history_patient_dd, "myoshirt-heavy")
    expect(
        page.get_by_text("Emergency stop pressed in the console by the operator", exact=False).first
    ).to_be_visible()
    # The metrics read in words with their unit, not as the keys they are stored under.
    expect(page.get_by_text("Force RMSE [N]", exact=False).first).to_be_visible()
    screenshot_for_docs(page, "history.png")
    page.get_by_role("tab", name="Session").click()


# -- a second browser --------------------------------------------------------------------------


def test_second_browser_observes_and_can_only_press_the_estop(browser, operator, services):
    page, panel = operator
    press_start(page, services, what="running again")
    other, other_panel = open_console(browser, services)
    try:
        assert not services.app.arbiter.is_operator(other_panel.id)
        expect(other.get_by_text("Observer", exact=True)).to_be_visible()
        expect(other.get_by_role("button", name="Stop", exact=True)).to_be_disabled()
        slider, _ = other_panel.sliders["support_pct"]
        expect(row(other, slider).locator(".mantine-Slider-thumb")).to_have_attribute(
            "aria-disabled", "true"
        )
        target = services.engine.device.params.targets()["support_pct"]
        send_as_page(services, other_panel, slider, 55.0)  # as if the page sent it anyway
        expect_notification(other, "Take control")
        assert services.engine.device.params.targets()["support_pct"] == target
        assert slider.value == target
        expect(other.get_by_role("button", name="EMERGENCY STOP")).to_be_enabled()
        screenshot_for_docs(other, "observer.png")
        other.get_by_role("button", name="EMERGENCY STOP").click()
        wait_until(
            lambda: services.engine.supervisor.status.state == "estop", what="observer e-stop"
        )
        expect(page.locator("#safety-banner")).to_have_attribute("data-state", "estop")
        # The operator's banner says which page stopped it.
        expect(page.locator("#safety-banner")).to_contain_text(
            f"by an observer ({other_panel.screen})"
        )

        # Reset by the operator, restart, then the observer takes control.
        page.get_by_role("button", name="Reset", exact=True).click()
        page.get_by_role("button", name="Confirm reset").click()
        wait_until(lambda: services.engine.supervisor.status.ok, what="reset")
        press_start(page, services, what="running")
        other.get_by_role("button", name="Take control").click()
        wait_until(lambda: services.app.arbiter.is_operator(other_panel.id), what="take control")
        expect(page.get_by_text("Observer", exact=True)).to_be_visible()
        expect(other.get_by_role("button", name="Stop", exact=True)).to_be_enabled()
        expect(page.get_by_role("button", name="Stop", exact=True)).to_be_disabled()
    finally:
        other.close()
    # The operator's tab closed: the session runs on and the first browser is operator again.
    wait_until(lambda: services.app.arbiter.is_operator(panel.id), what="hand-over")
    assert services.engine.run_state == "running"
    expect(page.get_by_text("Operator", exact=True)).to_be_visible()
    page.get_by_role("button", name="Stop", exact=True).click()
    wait_until(lambda: services.engine.run_state == "idle", what="stopped")


# -- the other devices ---------------------------------------------------------------------------


EXERCISE_BUTTON: dict[str, tuple[str, dict[str, object]]] = {
    "raupex": ("Ex_12", {"complexity": 1, "speed": 2}),
    # q4 is played with the experiment's sign (elbow flexion); printed as is it is refused.
    "cable4": ("Elbow flexion/extension (q4)", {"segment": "q4", "joint_signs": [1, 1, 1, -1]}),
}


@pytest.mark.parametrize("device", ["raupex", "cable4"])
def test_other_device_runs_and_is_shown(operator, services, device):
    if device not in available_devices():
        pytest.skip(f"{device} is not part of this build")
    page, panel = operator
    press_start(page, services, what="running")
    choose(page, panel.device_dd, device_label(device))  # refused while running
    expect_notification(page, "device change refused")
    assert services.engine.device.name != device
    page.get_by_role("button", name="Stop", exact=True).click()
    wait_until(lambda: services.engine.run_state == "idle", what="stopped")
    choose(page, panel.device_dd, device_label(device))
    wait_until(
        lambda: (
            services.app._device == device
            and panel.built_for == device
            and mode_of_label(device, panel.mode_dd.value, services.engine.device.modes) is not None
        ),
        what=f"{device} built",
    )
    expect(page.locator(f"[id='{element_id(panel.mode_dd)}']")).to_have_value(
        mode_label(device, services.engine.device.mode)
    )
    label, expected = EXERCISE_BUTTON[device]
    expect(page.get_by_role("button", name=label, exact=True)).to_be_visible()
    assert clipped_buttons(page) == []  # e.g. RAUPEX's own-movement button, cut off before
    page.get_by_role("button", name=label, exact=True).click()
    wait_until(
        lambda: expected.items() <= services.engine.status()["exercise"].items(),
        what=f"{device} exercise {label}",
    )
    press_start(page, services, what=f"{device} running")
    mark = services.recorder.seq
    wait_until(lambda: services.recorder.seq > mark + 2500, what="2.5 s of motion")
    screenshot_for_docs(page, f"{device}.png")
    page.get_by_role("button", name="Stop", exact=True).click()
    wait_until(lambda: services.engine.run_state == "idle", what="stopped")


def _switch_to(page: Page, panel: ClientPanel, services: Services, device: str) -> None:
    if services.engine.run_state != "idle":
        page.get_by_role("button", name="Stop", exact=True).click()
        wait_until(lambda: services.engine.run_state == "idle", what="stopped")
    if services.engine.device.name != device:
        choose(page, panel.device_dd, device_label(device))
    wait_until(
        lambda: (
            services.app._device == device
            and panel.built_for == device
            and panel.mode_dd is not None
            and mode_of_label(device, panel.mode_dd.value, services.engine.device.modes) is not None
        ),
        what=f"{device} built",
    )


def test_raupex_passive_mode_follows_the_patients_own_movement(operator, services):
    """Passive mode with an Ex exercise says the patient leads; the patient's own movement is
    offered, played to its end (a notice says so), and its movements are counted."""
    if "raupex" not in available_devices():
        pytest.skip("raupex is not part of this build")
    page, panel = operator
    _switch_to(page, panel, services, "raupex")
    page.get_by_role("button", name="Ex_13", exact=True).click()
    wait_until(lambda: services.engine.status()["exercise"].get("name") == "Ex_13", what="Ex_13")
    choose(page, panel.mode_dd, "passive (the patient leads)")
    wait_until(lambda: services.engine.device.mode == "passive", what="passive")
    hint = page.locator("strong", has_text="Passive mode: the patient leads.")
    expect_notification(page, "Passive mode: the patient leads")
    expect(hint).to_be_visible()

    k = row(page, panel.typed["k_shoulder_nm_rad"]).locator("input")
    for typed, shown in (("100", "100"), ("-5", "-5"), ("1e9", "1e+09")):
        k.fill(typed)
        expect_notification(
            page, f"K shoulder [N m/rad] must be within 20..40 N m/rad, got {shown}"
        )
        expect(k).to_have_value("30")
    assert services.engine.device.params.targets()["k_shoulder_nm_rad"] == 30.0

    movements = row(page, panel.editor.movements).locator("input")
    movements.fill("1")
    page.get_by_role("button", name="Own movement (passive mode)").click()
    wait_until(
        lambda: services.engine.status()["exercise"].get("kind") == "random", what="own movement"
    )
    assert services.engine.status()["exercise"]["repetitions"] == 1
    expect(hint).to_have_count(0)
    press_start(page, services, what="running")
    expect_notification(page, "Exercise finished")
    expect(page.get_by_text("running · exercise finished")).to_be_visible()
    page.get_by_role("button", name="Stop", exact=True).click()
    wait_until(lambda: services.engine.run_state == "idle", what="stopped")
    wait_until(
        lambda: (
            services.sessions.last_closed is not None
            and services.sessions.last_closed.device == "raupex"
        ),
        what="the session stored",
    )
    record = services.sessions.last_closed
    # The own movement played to its end before Stop: the session finished.
    assert record.metrics["repetitions"] == 1 and record.end_reason == "finished"


def test_a_device_selected_again_comes_back_as_it_was_left(operator, services):
    """The Myoshirt's exercise set in the first tests is back, shown and said, after RAUPEX and
    the cable exoskeleton ran; it used to return to its defaults without a word."""
    page, panel = operator
    _switch_to(page, panel, services, "myoshirt")
    expect_notification(page, "Myoshirt: shoulder exosuit is back as you left it")
    expect_notification(page, "exercise sine 0.5 Hz, amplitude 35 deg")
    assert services.engine.status()["exercise"]["frequency_hz"] == 0.5
    expect(row(page, panel.editor.texts["frequency_hz"]).locator("input")).to_have_value("0.5")
