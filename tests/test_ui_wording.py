"""The console speaks a therapist's language: devices, modes, joints and exercises by name, hints
without the papers' citations, sessions that say what ended them, stops that say who pressed
them, a stored profile overwritten only when the therapist says so, the exercise in force
highlighted, and a device selected again that says what it took back.

Pure label functions are tested directly; panel behaviour through a console with a viewer
connected over the websocket (``tests.test_serve._console_page``); the RAUPEX grid's layout,
which only a browser draws, in one browser test at the end.
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
from collections.abc import Iterator
from typing import Any, ClassVar, cast

import pytest
import viser

from console.profiles import SessionRecord
from console.ui.app import banner_html
from console.ui.exercises import GridEditor, SegmentEditor, grid_speeds
from console.ui.labels import (
    CABLE4_JOINTS,
    DEVICE_LABELS,
    MODES,
    device_label,
    device_of_label,
    exercise_text,
    joint_label,
    metric_label,
    mode_label,
    mode_note,
    mode_of_label,
    param_hint,
    plain_text,
    restored_settings_text,
    screen_name,
)
from console.ui.panels import (
    _PATIENT_FIELDS,
    IMPAIRMENT_LABEL,
    PATIENT_HINTS,
    SUPPORT_LABEL,
    ClientPanel,
    history_table,
    session_summary,
    status_line,
)
from console.ui.session import ABANDONED_REASON, ended_text
from sim.devices import available_devices, make_device
from sim.devices.raupex import Raupex
from sim.engine import Engine
from sim.patient import PatientProfile
from sim.safety import SafetyReading, SafetyStatus
from tests.support import free_port
from tests.test_serve import (
    FakeDevice,
    _console_page,
    _send_as_page,
    _sessions_of,
    _snapshot,
    _wait_for,
)

CITATION = re.compile(r"\beq\.|\beqs\.|\bsec\.|\bfig\.|\btable\b|\bpaper\b", re.IGNORECASE)
"""What a hint a therapist reads must not cite."""
CODE_NAME = re.compile(r"\b[a-z]+_[a-z0-9_]+\b|\b[A-Za-z]_[A-Za-z]+\b|\bpatient\.|\bexercise\.")
"""Declared keys and symbols (``patient.height_m``, ``tau_g``, ``K_s``)."""


@pytest.fixture
def gui() -> Iterator[viser.GuiApi]:
    """A bare viser server's GUI, for an editor on its own."""
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        yield server.gui
    finally:
        server.stop()


def _record(end_reason: str | None, **fields: Any) -> SessionRecord:
    values: dict[str, Any] = {
        "id": 7,
        "patient_id": 1,
        "device": "myoshirt",
        "mode": "IF",
        "station": "bench",
        "exercise": {"kind": "sine", "frequency_hz": 0.5, "amplitude_deg": 35.0},
        "started_s": 1_700_000_000.0,
        "stopped_s": 1_700_000_060.0,
        "duration_s": 42.0,
        "metrics": {"force_rmse_n": 3.25},
        "end_reason": end_reason,
    }
    return SessionRecord(**{**values, **fields})


# -- 1. jargon -------------------------------------------------------------------------------------


def test_devices_are_offered_by_name_and_commanded_by_key():
    assert device_label("myoshirt") == "Myoshirt: shoulder exosuit"
    assert device_label("raupex") == "RAUPEX: shoulder-elbow exoskeleton"
    assert device_label("cable4") == "Cable-driven arm exoskeleton (4 joints)"
    assert device_label("new_device") == "new_device"  # no label: its key
    devices = available_devices()
    assert set(devices) <= set(DEVICE_LABELS)
    for name in devices:
        assert device_of_label(device_label(name), devices) == name
        assert device_of_label(name, devices) == name  # a page sending the key still works
    assert device_of_label("Myoshirt", devices) is None


def test_every_controller_keeps_its_short_name_and_says_what_it_is():
    assert mode_label("myoshirt", "DF") == "DF (direct force control)"
    assert mode_label("myoshirt", "DFF") == "DFF (DF with friction compensation)"
    assert mode_label("myoshirt", "IF") == "IF (indirect force control)"
    assert mode_label("cable4", "pd_ff") == "PD + feed-forward"
    assert "friction compensation" in mode_note("myoshirt", "DFF")
    assert "motor's speed" in mode_note("myoshirt", "IF")
    assert "inverse-dynamics feed-forward" in mode_note("cable4", "pd_ff")
    for name in available_devices():
        device = make_device(name)
        assert set(device.modes) == set(MODES[name]), name
        for mode in device.modes:
            label = mode_label(name, mode)
            assert "_" not in label and mode_note(name, mode), (name, mode)
            assert mode_of_label(name, label, device.modes) == mode
            assert mode_of_label(name, mode, device.modes) == mode
            # The mode choice is narrow: its labels must fit it (the note says the rest).
            assert len(label) <= 36, label


def test_the_cable_exoskeletons_joints_are_named():
    assert CABLE4_JOINTS == {
        "q1": "shoulder flexion/extension",
        "q2": "shoulder adduction/abduction",
        "q3": "shoulder lateral/medial rotation",
        "q4": "elbow flexion/extension",
    }
    assert joint_label("q4") == "Elbow flexion/extension (q4)"
    assert metric_label("q2_rmse_deg") == "Shoulder adduction/abduction (q2) RMSE [deg]"
    assert exercise_text({"segment": "q1", "repetitions": 5}) == (
        "shoulder flexion/extension (q1), 5 repetitions"
    )


def test_the_segment_buttons_name_the_joint_they_move(gui):
    device = make_device("cable4")

    def refusal(exercise: dict[str, Any]) -> str | None:
        try:
            device.validate_exercise(exercise)
        except Exception as exc:
            return str(exc)
        return None

    editor = SegmentEditor(gui, {}, lambda _e: None, lambda *_a: None, refusal)
    assert [b.label for b in editor.buttons.values()] == [
        "Shoulder flexion/extension (q1)",
        "Shoulder adduction/abduction (q2)",
        "Elbow flexion/extension (q4)",
        "All in turn: q1, q2, q4",
    ]
    editor.show({"segment": "q2", "repetitions": 5})
    assert "shoulder adduction/abduction (q2)" in editor.selected.content
    assert editor.buttons["q2"].color == "green"
    assert {editor.buttons[k].color for k in ("q1", "q4", "all")} == {None}


def test_the_raupex_grid_has_row_and_column_headers(gui):
    editor = GridEditor(gui, {}, lambda _e: None, lambda *_a: None, device=make_device("raupex"))
    head = editor.header.content
    for name, speed in (("slow", "45 deg/s"), ("medium", "112.5 deg/s"), ("fast", "270 deg/s")):
        assert name in head and speed in head
    assert head.index("slow") < head.index("medium") < head.index("fast")
    assert [h.content.count(f"Complexity {i}<") for i, h in enumerate(editor.row_headers, 1)] == [
        1
    ] * 5
    assert list(editor.buttons)[:3] == ["Ex_11", "Ex_12", "Ex_13"]
    assert exercise_text({"kind": "Ex", "name": "Ex_32", "complexity": 3, "speed": 2}) == (
        "Ex_32 (complexity 3, medium, 112.5 deg/s)"
    )


def test_a_labs_own_speeds_head_the_columns():
    """The headers follow the exercise library the device plays, not the paper's numbers."""
    device = make_device("raupex")
    assert isinstance(device, Raupex)
    library = device.library
    faster = [
        dataclasses.replace(e, joint_speed_rad_s=math.radians(60.0)) for e in library.exercises
    ]
    device.library = dataclasses.replace(library, exercises=tuple(faster))
    assert grid_speeds(device) == {1: 60.0, 2: 60.0, 3: 60.0}
    assert grid_speeds(None) == {1: 45.0, 2: 112.5, 3: 270.0}


def test_hints_say_in_words_what_a_parameter_does_without_citing_the_papers():
    for name in available_devices():
        for spec in make_device(name).params.specs.values():
            hint = param_hint(spec.description, spec.unit, spec.name)
            assert not CITATION.search(hint), (spec.name, hint)
            assert not CODE_NAME.search(hint), (spec.name, hint)
    # A parameter the console has no words for: its description without the citations.
    assert param_hint("K_p of eq. 9, every cable (sec. III)", "N/m") == "K_p, every cable [N/m]"
    assert SUPPORT_LABEL == "Support [% of arm weight]"


def test_the_patient_fields_say_what_they_mean():
    hints = [ClientPanel._field_hint(key) for key, _, _ in _PATIENT_FIELDS]
    for hint in hints:
        assert hint and not CODE_NAME.search(hint), hint
    assert ClientPanel._field_hint("height_m") == "The patient's height (1.2..2.2 m)"
    # Impairment: which end is healthy, in the label itself and in full in its hint.
    assert ("impairment", IMPAIRMENT_LABEL, "number") in _PATIENT_FIELDS
    assert "0 healthy" in IMPAIRMENT_LABEL and "1 no movement" in IMPAIRMENT_LABEL
    assert PATIENT_HINTS["impairment"].startswith(
        "0 = healthy, full voluntary strength; 1 = no voluntary movement"
    )


def test_safety_reasons_and_refusals_are_said_without_the_papers_tables():
    reason = (
        "measured pose outside Table II (q1 shoulder_flexion_extension = 55.0 deg, "
        "range [-50, 50] deg) by 3.2 deg beyond limit 2.0 deg"
    )
    assert plain_text(reason).startswith(
        "measured pose outside the range of motion (q1 shoulder flexion/extension = 55.0 deg"
    )
    text = banner_html(
        _snapshot(run_state="paused", safety=SafetyStatus("tripped", reason, "torque_off"))
    )
    assert "Table II" not in text and "shoulder flexion/extension" in text


def test_the_status_line_names_the_device():
    line = status_line(_snapshot(run_state="idle", device="cable4", mode="pd_ff"), {}, None)
    assert "Cable-driven arm exoskeleton (4 joints) · mode PD + feed-forward" in line
    assert "cable4" not in line and "pd_ff" not in line


def test_applying_a_patient_says_which_profile_the_device_has(tmp_path, monkeypatch):
    with _console_page(tmp_path, monkeypatch) as (services, _panel, notes):
        assert services.engine.submit({"op": "set_patient", "patient": {"pseudonym": "P-7"}}).ok
        _wait_for(
            lambda: ("Patient applied", "The patient profile on the device is now P-7.") in notes
        )
        assert not [body for _, body in notes if "wears" in body]


# -- 2. history --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("end_reason", "text"),
    [
        (
            "reset after emergency stop: emergency stop pressed in the console by the operator "
            "(screen 1)",
            "Emergency stop pressed in the console by the operator (screen 1); then reset",
        ),
        # Stored before emergency stops were told apart from trips: still an emergency stop.
        (
            "reset after trip: emergency stop pressed in the console (browser 0)",
            "Emergency stop pressed in the console (browser 0); then reset",
        ),
        ("stop after emergency stop: pressed", "Emergency stop: pressed; then stopped"),
        (
            "reset after trip: tendon force 310.0 N beyond limit 300.0 N",
            "Safety limit: tendon force 310.0 N beyond limit 300.0 N; then reset",
        ),
        (
            "reset after trip: control tick 7.4 ms late (deadline 5.0 ms)",
            "Safety stop: control tick 7.4 ms late (deadline 5.0 ms); then reset",
        ),
        (
            "shutdown after trip: shoulder flexion 132.6 deg beyond limit 132.5 deg",
            "Safety limit: shoulder flexion 132.6 deg beyond limit 132.5 deg; then the console "
            "was shut down",
        ),
        ("stop", "Stopped by the therapist"),
        ("finished", "Finished: the exercise played to its end"),
        ("reset", "Reset by the therapist"),
        ("shutdown", "The console was shut down"),
        (None, "not recorded"),
    ],
)
def test_history_names_what_ended_a_session(end_reason: str | None, text: str):
    assert ended_text(end_reason) == text


def test_a_killed_server_is_said_in_words():
    assert ended_text(ABANDONED_REASON).startswith("The console ended without closing it")


def test_sessions_store_an_emergency_stop_a_safety_limit_and_a_finished_exercise_apart(
    tmp_path,
):
    estop = Engine(FakeDevice())
    with _sessions_of(estop, tmp_path / "a") as sessions:
        estop.submit({"op": "start"})
        for _ in range(20):
            estop.tick()
        estop.submit({"op": "estop", "reason": "emergency stop pressed by hand"})
        estop.tick()
        estop.submit({"op": "reset", "confirm": True})
        estop.tick()
        assert sessions.flush() and sessions.last_closed is not None
        assert sessions.last_closed.end_reason == (
            "reset after emergency stop: emergency stop pressed by hand"
        )

    class Pulling(FakeDevice):
        """Its tendon pulls beyond the limit after 0.02 s."""

        name: ClassVar[str] = "myoshirt"

        def safety_readings(self) -> tuple[SafetyReading, ...]:
            force = 310.0 if self.t > 0.02 else 0.0
            return (SafetyReading("tendon force", force, 300.0, "N"),)

    limit = Engine(Pulling())
    with _sessions_of(limit, tmp_path / "b") as sessions:
        limit.submit({"op": "start"})
        for _ in range(50):
            limit.tick()
        assert limit.supervisor.status.state == "tripped"
        limit.submit({"op": "reset", "confirm": True})
        limit.tick()
        assert sessions.flush() and sessions.last_closed is not None
        assert sessions.last_closed.end_reason == (
            "reset after trip: tendon force 310.0 N beyond limit 300.0 N"
        )
        assert ended_text(sessions.last_closed.end_reason) == (
            "Safety limit: tendon force 310.0 N beyond limit 300.0 N; then reset"
        )

    class Finishing(FakeDevice):
        """Reports its exercise over after 0.05 s."""

        name: ClassVar[str] = "myoshirt"

        def signals(self) -> dict[str, float]:
            return {**super().signals(), "exercise_finished": float(self.t > 0.05)}

    done = Engine(Finishing())
    with _sessions_of(done, tmp_path / "c") as sessions:
        done.submit({"op": "start"})
        for _ in range(100):
            done.tick()
        done.submit({"op": "stop"})
        done.tick()
        assert sessions.flush() and sessions.last_closed is not None
        assert sessions.last_closed.end_reason == "finished"


def test_history_rows_are_readable_blocks_latest_first():
    older = _record("stop", id=1, started_s=1_700_000_000.0)
    newer = _record(
        "reset after emergency stop: emergency stop pressed in the console by an observer "
        "(screen 2)",
        id=2,
        started_s=1_700_100_000.0,
        device="cable4",
        mode="pd_ff",
        exercise={"segment": "q2", "repetitions": 5},
        metrics={"q2_rmse_deg": 1.5},
    )
    table = history_table([older, newer])
    assert "|" not in table  # no table: six columns did not fit the panel
    first, second = table.split("\n\n---\n\n")
    assert first.startswith("**Session 2** · ") and second.startswith("**Session 1** · ")
    assert "- Cable-driven arm exoskeleton (4 joints), mode PD + feed-forward" in first
    assert "- Exercise: shoulder adduction/abduction (q2), 5 repetitions" in first
    assert "- Ended: Emergency stop pressed in the console by an observer (screen 2)" in first
    assert "    - Shoulder adduction/abduction (q2) RMSE [deg]: 1.5" in first
    assert "- Myoshirt: shoulder exosuit, mode IF (indirect force control)" in second
    assert "- Exercise: sine 0.5 Hz, amplitude 35 deg" in second
    assert "- Ended: Stopped by the therapist" in second
    assert "42 s running" in second


def test_the_session_notice_says_what_ended_it():
    text = session_summary(_record("reset after trip: tendon force 310.0 N beyond limit 300.0 N"))
    assert "(Myoshirt: shoulder exosuit, mode IF)" in text
    assert "Safety limit: tendon force 310.0 N beyond limit 300.0 N; then reset." in text
    assert "Force RMSE [N] = 3.25" in text


# -- 3. who pressed the emergency stop ---------------------------------------------------------


def test_the_emergency_stop_says_who_pressed_it(tmp_path, monkeypatch):
    with _console_page(tmp_path, monkeypatch) as (services, panel, _notes):
        assert panel.screen == screen_name(panel.id) == f"screen {panel.id + 1}"
        assert f"**Operator** ({panel.screen})" in panel.role_md.content
        _send_as_page(services, panel, panel.estop_button, True)
        _wait_for(lambda: services.engine.supervisor.status.state == "estop")
        assert services.engine.supervisor.status.reason == (
            f"emergency stop pressed in the console by the operator ({panel.screen})"
        )
        # Another page (one that observes) is named as such, with its own screen.
        other = cast(ClientPanel, types.SimpleNamespace(id=panel.id + 5, screen="screen 9"))
        assert services.app.estop_reason(other) == (
            "emergency stop pressed in the console by an observer (screen 9)"
        )
        assert "browser" not in str(services.engine.supervisor.status.reason)
        panel.set_role(False)
        assert f"**Observer** ({panel.screen})" in panel.role_md.content


# -- 4. overwriting a stored profile -----------------------------------------------------------


def _stored(services: Any, pseudonym: str) -> PatientProfile:
    """The stored profile of ``pseudonym`` (it must be stored)."""
    stored = services.store.find_patient(pseudonym)
    assert stored is not None, pseudonym
    return cast(PatientProfile, stored.profile)


def _fill(services: Any, panel: ClientPanel, **values: str) -> None:
    for key, text in values.items():
        _send_as_page(services, panel, panel.form_handles[key], text)


def test_saving_over_a_stored_profile_asks_first(tmp_path, monkeypatch):
    with _console_page(tmp_path, monkeypatch) as (services, panel, notes):
        services.store.save_patient({"pseudonym": "P-1", "mass_kg": 70.0})
        _fill(services, panel, pseudonym="P-1", mass_kg="80")
        _send_as_page(services, panel, panel.save_button, True)
        _wait_for(lambda: panel.overwrite_confirm.visible)
        question = panel.overwrite_question.content
        assert "A profile named P-1 is stored already" in question
        assert "Weight [kg] 70 -> 80" in question and "another pseudonym" in question
        assert _stored(services, "P-1").mass_kg == 70.0  # not yet
        _send_as_page(services, panel, panel.overwrite_confirm, True)
        _wait_for(lambda: _stored(services, "P-1").mass_kg == 80.0)
        assert not panel.overwrite_confirm.visible

        # Kept: the question goes, the stored profile stays.
        _fill(services, panel, mass_kg="90")
        _send_as_page(services, panel, panel.save_button, True)
        _wait_for(lambda: panel.overwrite_cancel.visible)
        _send_as_page(services, panel, panel.overwrite_cancel, True)
        _wait_for(lambda: not panel.overwrite_question.visible)
        assert _stored(services, "P-1").mass_kg == 80.0
        assert ("Not saved", "the stored profile is kept as it was") in notes

        # The same values again, or a new pseudonym: saved without a question.
        _fill(services, panel, mass_kg="80")
        notes.clear()
        _send_as_page(services, panel, panel.save_button, True)
        _wait_for(lambda: any(title == "Saved" for title, _ in notes))
        assert not panel.overwrite_question.visible


def test_applying_over_a_stored_profile_asks_first_too(tmp_path, monkeypatch):
    with _console_page(tmp_path, monkeypatch) as (services, panel, _notes):
        services.store.save_patient({"pseudonym": "P-2", "height_m": 1.6})
        _fill(services, panel, pseudonym="P-2", height_m="1.8")
        _send_as_page(services, panel, panel.apply_patient_button, True)
        _wait_for(lambda: panel.overwrite_confirm.visible)
        assert panel.overwrite_confirm.label == "Overwrite and apply"
        assert services.engine.patient.get("pseudonym") != "P-2"
        _send_as_page(services, panel, panel.overwrite_confirm, True)
        _wait_for(lambda: services.engine.patient.get("height_m") == 1.8)
        assert _stored(services, "P-2").height_m == 1.8


# -- 5. the exercise in force is highlighted ---------------------------------------------------


def test_the_exercise_in_force_is_coloured(gui):
    editor = GridEditor(
        gui,
        {"kind": "Ex", "name": "Ex_11", "complexity": 1, "speed": 1},
        lambda _e: None,
        lambda *_a: None,
    )
    assert editor.buttons["Ex_11"].color == "green"
    editor.show({"kind": "Ex", "name": "Ex_32", "complexity": 3, "speed": 2})
    coloured = [key for key, button in editor.buttons.items() if button.color is not None]
    assert coloured == ["Ex_32"]
    assert "In force: **Ex_32** (complexity 3, medium, 112.5 deg/s)" in editor.selected.content
    editor.show({"kind": "random", "repetitions": 4})
    coloured = [key for key, button in editor.buttons.items() if button.color is not None]
    assert coloured == [GridEditor.OWN] and editor.own.color == "green"


def test_clicking_an_exercise_colours_its_button(tmp_path, monkeypatch):
    with _console_page(tmp_path, monkeypatch, device="raupex") as (services, panel, _notes):
        editor = panel.editor
        assert isinstance(editor, GridEditor)
        _send_as_page(services, panel, editor.buttons["Ex_23"], True)
        _wait_for(lambda: editor.buttons["Ex_23"].color == "green")
        assert services.engine.status()["exercise"]["name"] == "Ex_23"
        assert editor.buttons["Ex_11"].color is None


# -- 6. a device selected again says what it took back -----------------------------------------


def test_the_settings_notice_names_the_exercise_and_its_values():
    restored = {
        "mode": "DF",
        "exercise": {"kind": "sine", "frequency_hz": 0.5, "amplitude_deg": 35.0, "offset_deg": 60},
    }
    assert restored_settings_text(restored, {}, device="myoshirt") == (
        "mode DF (direct force control); exercise sine 0.5 Hz, amplitude 35 deg, offset 60 deg"
    )
    own = {"exercise": {"kind": "random", "repetitions": 4}}
    assert restored_settings_text(own, {}) == "exercise the patient's own movement, 4 movements"


def test_a_device_selected_again_says_its_exercise(tmp_path, monkeypatch):
    with _console_page(tmp_path, monkeypatch, device="myoshirt") as (services, panel, notes):
        engine = services.engine
        sine = {"kind": "sine", "frequency_hz": 0.4, "amplitude_deg": 30.0, "offset_deg": 55.0}
        assert engine.submit({"op": "select_exercise", "exercise": sine}).ok
        assert engine.submit({"op": "set_mode", "mode": "DF"}).ok
        _wait_for(lambda: engine.device.mode == "DF")
        # The device choice offers names; the one chosen is sent as the page sends it.
        assert device_label("raupex") in panel.device_dd.options
        _send_as_page(services, panel, panel.device_dd, device_label("raupex"))
        _wait_for(lambda: engine.device.name == "raupex", 60.0)
        # Built to its end: a choice sent before the build has set the device choice to the
        # new device is overwritten by it (the choice then reads RAUPEX again).
        _wait_for(lambda: panel.built_for == "raupex", 60.0)
        _send_as_page(services, panel, panel.device_dd, device_label("myoshirt"))
        _wait_for(lambda: any(t == "Settings as you left them" for t, _ in notes), 60.0)
        body = next(b for t, b in notes if t == "Settings as you left them")
        assert body.startswith("Myoshirt: shoulder exosuit is back as you left it: ")
        assert "mode DF (direct force control)" in body
        assert "exercise sine 0.4 Hz, amplitude 30 deg, offset 55 deg" in body


def test_modes_are_chosen_by_their_label(tmp_path, monkeypatch):
    with _console_page(tmp_path, monkeypatch, device="myoshirt") as (services, panel, _notes):
        assert panel.mode_dd is not None and panel.mode_md is not None
        assert "IF (indirect force control)" in panel.mode_dd.options
        _send_as_page(services, panel, panel.mode_dd, "DFF (DF with friction compensation)")
        _wait_for(lambda: services.engine.device.mode == "DFF")
        assert panel.mode_md.content == mode_note("myoshirt", "DFF")


# -- the grid as a browser draws it ------------------------------------------------------------


@pytest.mark.browser
def test_the_raupex_grid_is_drawn_as_a_grid_with_the_selection_coloured(tmp_path):
    """Each complexity's three buttons side by side right of its header, under the speeds'
    column headers; the exercise in force in its own colour; no label cut off."""
    sync_api = pytest.importorskip("playwright.sync_api")
    from console.browser import CHROMIUM, CHROMIUM_ARGS
    from console.serve import start_services

    if not CHROMIUM.exists():
        pytest.skip("Debian's chromium is not installed")
    services = start_services(port=free_port(), data_dir=tmp_path, bus=False, device="raupex")
    supervisor = services.engine.supervisor
    # A deadline trip caused by this test's own browser is not what it is about.
    supervisor.limits = dataclasses.replace(supervisor.limits, deadline_s=math.inf)
    try:
        with sync_api.sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=list(CHROMIUM_ARGS))
            try:
                page = browser.new_page(viewport={"width": 1280, "height": 1000})
                page.set_default_timeout(120_000)
                assert services.url is not None
                page.goto(services.url)
                page.get_by_role("button", name="EMERGENCY STOP").wait_for()
                page.get_by_role("button", name="Ex_22", exact=True).click()
                _wait_for(lambda: services.engine.status()["exercise"].get("name") == "Ex_22", 60)

                def box(name: str) -> dict[str, float]:
                    found = page.get_by_role("button", name=name, exact=True).bounding_box()
                    assert found is not None, name
                    return found

                row = [box(f"Ex_2{j}") for j in (1, 2, 3)]
                assert max(b["y"] for b in row) - min(b["y"] for b in row) < 2.0
                assert row[0]["x"] < row[1]["x"] < row[2]["x"]
                header = page.get_by_text("Complexity 2", exact=True).bounding_box()
                assert header is not None and header["x"] + header["width"] <= row[0]["x"] + 1
                assert (
                    abs(header["y"] + header["height"] / 2 - row[0]["y"] - row[0]["height"] / 2) < 8
                )
                assert box("Ex_32")["y"] > row[0]["y"] + row[0]["height"] - 1  # the next row
                for speed in ("45 deg/s", "112.5 deg/s", "270 deg/s"):
                    assert page.get_by_text(speed).first.is_visible()

                def background(name: str) -> str:
                    button = page.get_by_role("button", name=name, exact=True)
                    return str(button.evaluate("b => getComputedStyle(b).backgroundColor"))

                sync_api.expect(page.get_by_role("button", name="Ex_22", exact=True)).to_have_css(
                    "background-color", re.compile(r"rgb\(\d+, \d+, \d+\)")
                )
                _wait_for(lambda: background("Ex_22") != background("Ex_21"), 60)
                assert background("Ex_21") == background("Ex_23") == background("Ex_53")
                clipped = page.evaluate(
                    """() => [...document.querySelectorAll('button')]
                        .filter(b => { const l = b.querySelector('.mantine-Button-label') || b;
                                       return l.scrollWidth > l.clientWidth; })
                        .map(b => b.innerText.trim())"""
                )
                assert clipped == []
            finally:
                browser.close()
    finally:
        services.close()
