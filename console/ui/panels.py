"""One browser's control panel: role, emergency stop, run buttons, session/patient/history tabs.

Every browser gets its own widgets (viser client scope), so an observer's widgets can be
disabled while the operator's are not, and a value an observer's page sends anyway is refused
on the server and put back. The emergency stop is never disabled. Device-specific widgets
(modes, exercise, parameter sliders with a box to type a value and the value in force under
each) are built from what the device declares (``modes``, ``params.specs``) and rebuilt when
the device changes.

Widgets never command the engine directly: values are checked first (``console.ui.inputs``,
``ParamSpec.validate``, ``PatientProfile``, the device's ``validate_exercise``) and only a valid
command is submitted; the engine's refusal (a command that does not fit the state) is shown.
"""

from __future__ import annotations

import contextlib
import datetime
import math
import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import viser
from viser import uplot

from console.profiles import SessionRecord
from console.ui.exercises import (
    NOTE_SEPARATOR,
    ExerciseEditor,
    editor_for,
    element_id,
)
from console.ui.inputs import InputError, format_number, parse_number
from console.ui.labels import (
    device_label,
    device_of_label,
    exercise_text,
    metric_label,
    mode_label,
    mode_name,
    mode_note,
    mode_of_label,
    param_hint,
    param_label,
    screen_name,
    shown_unit,
    with_unit,
)
from console.ui.presets import PRESETS, preset
from console.ui.session import ended_text, exercise_finished
from sim.anthropometry import SEXES
from sim.devices import available_devices
from sim.devices.base import DeviceError
from sim.params import ParamError, ParamSpec
from sim.patient import PATIENT_RANGES, PatientError, PatientProfile

if TYPE_CHECKING:
    from console.ui.app import ConsoleApp
    from sim.engine import Snapshot

# mypy takes viser's handle ``value`` as read-only (viser declares its setter after another
# method, which mypy does not recognise; assigning works), and cannot type a lambda whose
# argument is bound by a default: hence the ``type: ignore[misc]`` comments in this module.

SUPPORT_PARAM = "support_pct"
SUPPORT_LABEL = "Support [% of arm weight]"
"""The support slider's label: the share of the torque the arm's weight puts on the shoulder
that the suit supplies (the paper's share of the gravity torque τg), in a therapist's words."""
NoticeColor = Literal["red", "yellow", "green", "blue"]
"""The notification colours the console uses (a subset of viser's)."""
NEW_PROFILE = "(new profile)"
NO_PRESET = "(choose a preset)"

# Patient form: profile field -> (label, kind); kind "number" fields are typed text.
IMPAIRMENT_LABEL = "Impairment (0 healthy, 1 no movement)"
"""The impairment field's label says which end is which (sim/patient.py: 0 = healthy voluntary
torque, 1 = none); its hint says it in full."""
_PATIENT_FIELDS: tuple[tuple[str, str, str], ...] = (
    ("pseudonym", "Pseudonym", "text"),
    ("sex", "Sex", "choice"),
    ("height_m", "Height [m]", "number"),
    ("mass_kg", "Weight [kg]", "number"),
    ("impairment", IMPAIRMENT_LABEL, "number"),
    ("side", "Side", "choice"),
    ("upper_arm_m", "Upper arm [m]", "optional"),
    ("forearm_m", "Forearm [m]", "optional"),
)
PATIENT_HINTS: dict[str, str] = {
    "pseudonym": "A name that does not identify the patient; stored profiles are listed by it",
    "sex": "Selects the body-segment table the arm's lengths and weights are estimated from",
    "height_m": "The patient's height",
    "mass_kg": "The patient's body weight",
    "impairment": "0 = healthy, full voluntary strength; 1 = no voluntary movement at all "
    "(complete motor loss); in between, strength and voluntary control scaled down",
    "side": "The arm the device is worn on",
    "upper_arm_m": "Measured upper-arm length, shoulder to elbow; empty: estimated from height",
    "forearm_m": "Measured forearm length, elbow to wrist; empty: estimated from height",
}
"""What each patient field means, in the words a therapist uses (the profile's key is for
files and commands)."""
_CHOICES = {"sex": tuple(SEXES), "side": ("right", "left")}
TYPED_SETTLE_S = 1.0
"""A value typed for a parameter is read once its box has not changed for this long [s]: the
box sends every keystroke, and "3" on the way to "35" is not a refusal yet."""
SLIDER_BOX_STYLE = "[id='{id}'] + .mantine-NumberInput-root {{ display: none !important; }}"
"""Hides viser's number box beside a slider: it sends each keystroke as a number and nothing
at all for text that is not one, so a refusal could not be told from typing in progress, and
text the box drops (``abc``) would leave it empty with no word. The console's own box
(``set to``) replaces it."""


ESTOP_STYLE = (
    "<style>[id='{id}'] {{ height: 4.5rem !important; font-size: 1.4rem !important; "
    "font-weight: 800 !important; letter-spacing: 0.05em; }} "
    ".mantine-ScrollArea-content div:has([id='{id}']):not(:has(> [id='{id}'])) "
    "{{ overflow: clip !important; }} "
    "div:has(> [id='{id}']) {{ position: sticky; top: 0; z-index: 5; "
    "background: var(--mantine-color-body); }}</style>"
)
"""The emergency stop is the largest control on the page (viser has no button sizes), and it
stays at the top of the panel however far the panel is scrolled: a therapist tuning the
parameters at its bottom scrolled it out of sight. It sticks to the panel's scrolling view;
``overflow: clip`` on the panel's inner boxes (viser gives one ``hidden``) keeps them from
being the box it would stick to, without letting their contents out."""


def slider_step(spec: ParamSpec) -> float:
    """A round slider step giving about 200 positions over the parameter's range."""
    span = spec.maximum - spec.minimum
    if span <= 0:
        return 1.0
    raw = span / 200.0
    magnitude = 10 ** math.floor(math.log10(raw))
    for factor in (1, 2, 5, 10):
        if raw <= factor * magnitude:
            return factor * magnitude
    return 10 * magnitude


class ClientPanel:
    """The widgets of one connected browser.

    Args:
        app: the console (engine, store, roles, notifications).
        client: the viser client this panel belongs to.
    """

    def __init__(self, app: ConsoleApp, client: viser.ClientHandle) -> None:
        self.app = app
        self.client = client
        self.id = int(client.client_id)
        self.screen = screen_name(self.id)
        """How this browser is named to the people at the screens (role line, stop reasons)."""
        self.gui = client.gui
        self.controls: list[Any] = []
        self._device_controls: list[Any] = []
        self._device_containers: list[Any] = []
        self.sliders: dict[str, tuple[viser.GuiSliderHandle, viser.GuiTextHandle]] = {}
        self.typed: dict[str, viser.GuiTextHandle] = {}
        """Per parameter, the box a value is typed in (read ``TYPED_SETTLE_S`` after the last
        keystroke)."""
        self._typed_at: dict[str, float] = {}
        self.editor: ExerciseEditor | None = None
        self.built_for: str | None = None
        """The device this page's widgets were last built for (set once the build is done:
        until then the page may still show, and a choice may still read, the last device's)."""
        self.exercise_hint: viser.GuiMarkdownHandle | None = None
        self._hint: str | None = None
        self.mode_dd: viser.GuiDropdownHandle | None = None
        self.mode_md: viser.GuiMarkdownHandle | None = None
        self._overwrite: tuple[PatientProfile, bool] | None = None
        """The profile a question asks to overwrite its stored namesake with, and whether it
        goes to the device too (Apply) or is only saved."""
        self._is_operator = False
        self._status_text = ""
        self._build()

    # -- helpers -------------------------------------------------------------------------------
    def notify(
        self, title: str, body: str, color: NoticeColor = "red", seconds: float = 6.0
    ) -> None:
        with contextlib.suppress(Exception):  # the browser may be gone
            self.client.add_notification(title, body, auto_close_seconds=seconds, color=color)

    def wire(
        self,
        handle: Any,
        action: Callable[[], None],
        revert: Callable[[], None] | None = None,
        operator_only: bool = True,
    ) -> None:
        """Run ``action`` when this browser's person uses ``handle``.

        Programmatic changes (``event.client is None``) are ignored. An observer's use, an
        ``InputError`` (a value refused) and a refused command all call ``revert``, then
        notify: the notice never stands beside the refused value.
        """

        def callback(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            if operator_only and not self.app.arbiter.is_operator(self.id):
                if revert is not None:
                    revert()
                self.notify(
                    "Observer", "This browser observes. Press 'Take control' first.", "yellow"
                )
                return
            try:
                action()
            except InputError as exc:
                if revert is not None:
                    revert()  # first, so the notice never stands beside the refused value
                self.notify("Refused", str(exc))

        if isinstance(handle, viser.GuiButtonHandle | viser.GuiButtonGroupHandle):
            handle.on_click(callback)
        else:
            handle.on_update(callback)

    def command(self, command: dict[str, Any]) -> None:
        """Submit a checked command; a refusal raises InputError with the engine's reason."""
        result = self.app.submit(self, command)
        if not result.ok:
            raise InputError(result.error or "refused")

    # -- layout --------------------------------------------------------------------------------
    def _build(self) -> None:
        # The emergency stop and the run buttons come first, above the shared safety banner
        # (order 0): the banner grows by several lines when something trips, and the largest
        # button on the page must not move at that moment, nor when the role line's "Take
        # control" comes and goes.
        gui = self.gui
        self.role_md = gui.add_markdown("", order=1.0)
        self.take_button = gui.add_button(
            "Take control", icon=viser.Icon.HAND_GRAB, color="blue", order=1.1
        )
        self.wire(self.take_button, lambda: self.app.take_control(self), operator_only=False)
        self.estop_button = gui.add_button(
            "EMERGENCY STOP",
            color="red",
            icon=viser.Icon.HAND_STOP,
            order=-1.0,
            hint="Latched: drives off from the next control tick. Reset to clear.",
        )
        self.wire(self.estop_button, lambda: self.app.emergency_stop(self), operator_only=False)
        gui.add_html(ESTOP_STYLE.format(id=element_id(self.estop_button)), order=-0.99)
        self.start_button = gui.add_button(
            "Start", color="green", icon=viser.Icon.PLAYER_PLAY, order=-0.9
        )
        self.pause_button = gui.add_button(
            "Pause", color="yellow", icon=viser.Icon.PLAYER_PAUSE, order=-0.8
        )
        self.stop_button = gui.add_button(
            "Stop", color="gray", icon=viser.Icon.PLAYER_STOP, order=-0.7
        )
        self.reset_button = gui.add_button("Reset", icon=viser.Icon.REFRESH, order=-0.6)
        # Reset is confirmed in place, below the buttons: a modal dialog covered the emergency
        # stop while it was open.
        self.reset_question = gui.add_markdown(
            "**Reset the device?** Clears a latched emergency stop or trip and returns to "
            "**idle**. Motion does not restart: press Start afterwards.",
            order=-0.59,
            visible=False,
        )
        self.reset_confirm = gui.add_button(
            "Confirm reset", color="red", order=-0.58, visible=False
        )
        self.reset_cancel = gui.add_button("Cancel", order=-0.57, visible=False)
        self.wire(self.start_button, lambda: self.command({"op": "start"}))
        self.wire(self.pause_button, lambda: self.command({"op": "pause"}))
        self.wire(self.stop_button, lambda: self.command({"op": "stop"}))
        self.wire(self.reset_button, self._ask_reset)
        self.wire(self.reset_confirm, self._confirm_reset, self._close_reset_question)
        self.reset_cancel.on_click(lambda _: self._close_reset_question())
        self.controls += [self.start_button, self.pause_button, self.stop_button, self.reset_button]
        self.status_md = gui.add_markdown("", order=4.0)

        tabs = gui.add_tab_group(order=5.0)
        self.session_tab = tabs.add_tab("Session", viser.Icon.ACTIVITY)
        self.patient_tab = tabs.add_tab("Patient", viser.Icon.USER)
        self.history_tab = tabs.add_tab("History", viser.Icon.CHART_LINE)
        with self.session_tab:
            current = self.app.engine.device.name
            self.device_dd = gui.add_dropdown(
                "Device",
                self._device_options(current),
                initial_value=device_label(current),
                order=0.0,
            )
            self.wire(self.device_dd, self._select_device, self._sync_device)
            self.controls.append(self.device_dd)
        self.build_device()
        with self.patient_tab:
            self._build_patient()
        with self.history_tab:
            self._build_history()
        self.set_role(self.app.arbiter.is_operator(self.id))

    def build_device(self) -> None:
        """(Re)build the widgets that depend on the device."""
        for handle in self._device_containers:
            with contextlib.suppress(Exception):
                handle.remove()
        self._device_containers.clear()
        self._device_controls.clear()
        self.sliders.clear()
        self.typed.clear()
        self._typed_at.clear()
        device = self.app.engine.device
        status = self.app.engine.status()
        gui = self.gui
        with self.session_tab:
            mode_folder = gui.add_folder("Control", order=1.0)
            self._device_containers.append(mode_folder)
            with mode_folder:
                self.mode_dd = gui.add_dropdown(
                    "Mode",
                    tuple(mode_label(device.name, m) for m in device.modes),
                    initial_value=mode_label(device.name, device.mode),
                )
                self.wire(self.mode_dd, self._set_mode, self._sync_mode)
                self._device_controls.append(self.mode_dd)
                # What the mode does, in a sentence; the choice above carries only its name.
                self.mode_md = gui.add_markdown(mode_note(device.name, device.mode))
                if SUPPORT_PARAM in device.params.specs:
                    self._add_param_slider(device.params.specs[SUPPORT_PARAM], SUPPORT_LABEL)
            exercise_folder = gui.add_folder("Exercise", order=2.0)
            self._device_containers.append(exercise_folder)
            with exercise_folder:
                self.editor = editor_for(device.name)(
                    gui,
                    status.get("exercise") or {},
                    self._select_exercise,
                    self.wire,
                    self._exercise_refusal,
                    device,
                )
                self._device_controls += self.editor.controls
                self._hint = self.editor.hint(status)
                self.exercise_hint = gui.add_markdown(self._hint or "")
            params_folder = gui.add_folder("Parameters", order=3.0)
            self._device_containers.append(params_folder)
            with params_folder:
                for name, spec in device.params.specs.items():
                    if name != SUPPORT_PARAM:
                        self._add_param_slider(spec, param_label(spec.name, spec.unit))
                styles = (
                    SLIDER_BOX_STYLE.format(id=element_id(h)) for h, _ in self.sliders.values()
                )
                gui.add_html(f"<style>{' '.join(styles)}</style>")
        self.device_dd.options = self._device_options(device.name)
        self.device_dd.value = device_label(device.name)  # type: ignore[misc]
        self.set_role(self._is_operator)
        self.built_for = device.name

    @staticmethod
    def _device_options(current: str) -> tuple[str, ...]:
        """The device choice: each device by its label (commands keep the keys)."""
        devices = available_devices()
        names = devices if current in devices else (current, *devices)
        return tuple(device_label(name) for name in names)

    def _add_param_slider(self, spec: ParamSpec, label: str) -> None:
        targets = self.app.engine.device.params.targets()
        in_force = self.app.engine.device.params.in_force()
        slider = self.gui.add_slider(
            label,
            min=float(spec.minimum),
            max=float(spec.maximum),
            step=slider_step(spec),
            initial_value=float(targets[spec.name]),
            hint=param_hint(spec.description, spec.unit, spec.name),
        )
        typed = self.gui.add_text(
            "set to",
            format_number(targets[spec.name], 4),
            hint=with_unit(f"type a value within {spec.minimum:g}..{spec.maximum:g}", spec.unit)
            + f"; read {TYPED_SETTLE_S:g} s after the last keystroke",
        )
        shown = self.gui.add_text(
            "in force",
            with_unit(format_number(in_force[spec.name], 4), spec.unit),
            disabled=True,
            hint="the value in force (it ramps to the requested value)",
        )
        self.sliders[spec.name] = (slider, shown)
        self.typed[spec.name] = typed
        self._device_controls += [slider, typed]
        self.wire(
            slider,
            lambda n=spec.name: self._set_param(n),  # type: ignore[misc]
            lambda n=spec.name: self._sync_param(n),  # type: ignore[misc]
        )
        self.wire(
            typed,
            lambda n=spec.name: self._typing(n),  # type: ignore[misc]
            lambda n=spec.name: self._sync_param(n),  # type: ignore[misc]
        )

    # -- roles ---------------------------------------------------------------------------------
    def set_role(self, is_operator: bool) -> None:
        self._is_operator = is_operator
        for handle in self.controls + self._device_controls:
            with contextlib.suppress(Exception):
                handle.disabled = not is_operator
        self.take_button.visible = not is_operator
        if not is_operator:
            # A Reset question left open when control passed on must not stay as if it could
            # still be confirmed here.
            self._show_reset_question(False)
        # The page's screen name is how an emergency stop pressed here is reported elsewhere.
        self.role_md.content = (
            f"**Operator** ({self.screen}) — this browser controls the device."
            if is_operator
            else f"**Observer** ({self.screen}) — controls are locked. The emergency stop "
            "works from every browser."
        )
        if not is_operator and self._overwrite is not None:
            # Nor an overwrite question: an observer cannot confirm it.
            self._show_overwrite_question(None)
        if not is_operator:
            self.sync_controls()

    # -- actions -------------------------------------------------------------------------------
    def _ask_reset(self) -> None:
        """Ask for confirmation, unless the engine would refuse the reset anyway."""
        refused = self.app.engine.refusal({"op": "reset"})
        if refused is not None:
            raise InputError(f"{refused} (Reset clears a trip or returns a stopped device to idle)")
        self._show_reset_question(True)

    def _confirm_reset(self) -> None:
        self._close_reset_question()
        self.command({"op": "reset", "confirm": True})

    def _close_reset_question(self) -> None:
        self._show_reset_question(False)

    def _show_reset_question(self, visible: bool) -> None:
        for handle in (self.reset_question, self.reset_confirm, self.reset_cancel):
            handle.visible = visible

    def _select_device(self) -> None:
        # The choice shows labels; the command takes the device's key (a page that sends the
        # key is understood too).
        chosen = self.device_dd.value
        devices = available_devices()
        name = device_of_label(chosen, devices)
        if name is None:
            offered = ", ".join(device_label(d) for d in devices)
            raise InputError(f"device {chosen!r} is not part of this build (offered: {offered})")
        if name == self.app.engine.device.name:
            return
        self.command({"op": "select_device", "device": name})

    def _sync_device(self) -> None:
        self.device_dd.value = device_label(self.app.engine.device.name)  # type: ignore[misc]

    def _set_mode(self) -> None:
        assert self.mode_dd is not None
        device = self.app.engine.device
        mode = mode_of_label(device.name, self.mode_dd.value, device.modes)
        if mode is None:
            offered = ", ".join(mode_label(device.name, m) for m in device.modes)
            raise InputError(f"mode must be one of: {offered}")
        if mode != device.mode:
            self.command({"op": "set_mode", "mode": mode})
        self._show_mode_note(mode)

    def _sync_mode(self) -> None:
        if self.mode_dd is not None:
            device = self.app.engine.device
            self.mode_dd.value = mode_label(device.name, device.mode)  # type: ignore[misc]
            self._show_mode_note(device.mode)

    def _show_mode_note(self, mode: str) -> None:
        note = mode_note(self.app.engine.device.name, mode)
        if self.mode_md is not None and self.mode_md.content != note:
            self.mode_md.content = note

    def _param_spec(self, name: str) -> ParamSpec:
        spec = self.app.engine.device.params.specs.get(name)
        if spec is None:
            raise InputError(f"parameter {name} is not declared by {self.app.engine.device.name}")
        return spec

    def _request_param(self, name: str, value: object) -> None:
        """Ask for ``value`` of parameter ``name``; InputError naming its range if refused."""
        try:
            checked = self._param_spec(name).validate(value)
        except ParamError as exc:
            raise InputError(str(exc)) from None
        if checked != self.app.engine.device.params.targets().get(name):
            self.command({"op": "set_params", "params": {name: checked}})
        # The engine takes the request at its next tick: show it, not the target still in force.
        slider, _ = self.sliders[name]
        slider.value = checked  # type: ignore[misc]
        if name in self.typed:
            self.typed[name].value = format_number(checked, 4)  # type: ignore[misc]

    def _set_param(self, name: str) -> None:
        slider, _ = self.sliders[name]
        self._request_param(name, slider.value)

    def _typing(self, name: str) -> None:
        """A keystroke in the box of ``name``: read it once the typing settles."""
        self._typed_at[name] = time.monotonic()

    def read_typed(self, now: float) -> None:
        """Read the parameter boxes whose typing settled ``TYPED_SETTLE_S`` before ``now``.

        Text that is not a number within the parameter's range is refused with a notification
        naming the parameter as its label does and its range, and the box shows the requested
        value again.
        """
        for name, since in list(self._typed_at.items()):
            if now - since < TYPED_SETTLE_S or self._typed_at.get(name) != since:
                continue  # still typing (or typed again meanwhile)
            self._typed_at.pop(name, None)
            spec = self.app.engine.device.params.specs.get(name)
            box = self.typed.get(name)
            if spec is None or box is None:
                continue
            try:
                if not self.app.arbiter.is_operator(self.id):
                    raise InputError("this browser observes; press 'Take control' first")
                # Named as its slider is labelled (the slider's hint gives more).
                label = str(self.sliders[name][0].label)
                value = parse_number(
                    box.value, label, spec.minimum, spec.maximum, shown_unit(spec.unit)
                )
                self._request_param(name, value)
            except InputError as exc:
                # The box shows the value in force again before the notice says why: a notice
                # beside the refused text read as if it had been taken.
                self._sync_param(name)
                self.notify("Refused", str(exc))

    def _sync_param(self, name: str) -> None:
        """Slider and box of ``name`` to the requested value."""
        slider, _ = self.sliders[name]
        target = self.app.engine.device.params.targets().get(name)
        if target is not None:
            slider.value = float(target)  # type: ignore[misc]
            if name in self.typed:
                self.typed[name].value = format_number(float(target), 4)  # type: ignore[misc]

    def _exercise_refusal(self, exercise: dict[str, Any]) -> str | None:
        try:
            self.app.engine.device.validate_exercise(exercise)
        except DeviceError as exc:
            return str(exc)
        return None

    def _select_exercise(self, exercise: dict[str, Any]) -> None:
        try:
            self.app.engine.device.validate_exercise(exercise)
        except DeviceError as exc:
            raise InputError(str(exc)) from None
        self.command({"op": "select_exercise", "exercise": exercise})

    # -- patient tab ---------------------------------------------------------------------------
    def _build_patient(self) -> None:
        gui = self.gui
        self.current_patient_md = gui.add_markdown("")
        self.profile_dd = gui.add_dropdown("Stored profile", self._profile_options())
        self.wire(self.profile_dd, self._load_profile)
        self.preset_dd = gui.add_dropdown("Preset", (NO_PRESET, *(p.label for p in PRESETS)))
        self.wire(self.preset_dd, self._load_preset)
        self.controls += [self.profile_dd, self.preset_dd]
        base = self.app.engine.patient or {}
        self.form: dict[str, Any] = (
            PatientProfile.from_mapping(base).to_dict() if base else PatientProfile().to_dict()
        )
        self.form_handles: dict[str, Any] = {}
        for key, label, kind in _PATIENT_FIELDS:
            handle: viser.GuiDropdownHandle[str] | viser.GuiTextHandle
            if kind == "choice":
                handle = gui.add_dropdown(label, _CHOICES[key], initial_value=str(self.form[key]))
                self.wire(
                    handle,
                    lambda k=key: self._choice_changed(k),  # type: ignore[misc]
                    lambda k=key: self._revert_field(k),  # type: ignore[misc]
                )
            else:
                handle = gui.add_text(label, self._field_text(key), hint=self._field_hint(key))
            self.form_handles[key] = handle
            self.controls.append(handle)
        self.save_button = gui.add_button("Save profile", icon=viser.Icon.DEVICE_FLOPPY)
        self.apply_patient_button = gui.add_button(
            "Apply to device", icon=viser.Icon.USER_CHECK, color="green"
        )
        # A stored profile is overwritten only once the therapist says so, asked in place
        # below the buttons (as Reset is).
        self.overwrite_question = gui.add_markdown("", visible=False)
        self.overwrite_confirm = gui.add_button(
            "Overwrite stored profile", color="red", icon=viser.Icon.DEVICE_FLOPPY, visible=False
        )
        self.overwrite_cancel = gui.add_button("Keep the stored profile", visible=False)
        self.wire(self.save_button, self._save_profile)
        self.wire(self.apply_patient_button, self._apply_patient)
        self.wire(self.overwrite_confirm, self._confirm_overwrite)
        self.overwrite_cancel.on_click(lambda _: self._cancel_overwrite())
        self.controls += [self.save_button, self.apply_patient_button, self.overwrite_confirm]
        self.refresh_patient()

    @staticmethod
    def _field_hint(key: str) -> str:
        """A patient field's hint: what it means and, for a number, its range."""
        text = PATIENT_HINTS.get(key, "")
        if key in PATIENT_RANGES:
            low, high = PATIENT_RANGES[key]
            unit = " m" if key.endswith("_m") else " kg" if key.endswith("_kg") else ""
            text += f" ({low:g}..{high:g}{unit})"
        return text

    def _field_text(self, key: str) -> str:
        value = self.form.get(key)
        if value is None:
            return ""
        return format_number(value, 4) if isinstance(value, float) else str(value)

    def _profile_options(self) -> tuple[str, ...]:
        return (NEW_PROFILE, *(p.profile.pseudonym for p in self.app.store.patients()))

    def _revert_field(self, key: str) -> None:
        handle = self.form_handles[key]
        handle.value = str(self.form[key]) if key in _CHOICES else self._field_text(key)

    def _choice_changed(self, key: str) -> None:
        value = self.form_handles[key].value
        if value not in _CHOICES[key]:
            raise InputError(f"{key} must be one of {list(_CHOICES[key])}, got {value!r}")
        self.form = {**self.form, key: value}

    def _read_form(self) -> PatientProfile:
        """The typed profile; a field that is not valid is refused by name and put back.

        Text is read when the profile is saved or applied, not per keystroke (a field being
        retyped is briefly empty, which is not an error yet).
        """
        candidate = dict(self.form)
        for key, label, kind in _PATIENT_FIELDS:
            if kind == "choice":
                continue
            raw = str(self.form_handles[key].value).strip()
            try:
                if kind == "text":
                    value: Any = raw
                elif kind == "optional" and not raw:
                    value = None
                else:
                    value = parse_number(raw, label, *PATIENT_RANGES[key])
                candidate[key] = value
                PatientProfile.from_mapping(candidate)
            except (InputError, PatientError) as exc:
                self._revert_field(key)
                raise InputError(str(exc)) from None
        profile = PatientProfile.from_mapping(candidate)
        self.form = profile.to_dict()
        return profile

    def _fill_form(self, profile: PatientProfile) -> None:
        self.form = profile.to_dict()
        for key in self.form_handles:
            self._revert_field(key)

    def _load_profile(self) -> None:
        name = self.profile_dd.value
        if name == NEW_PROFILE:
            return
        stored = self.app.store.find_patient(name)
        if stored is None:
            raise InputError(f"profile {name!r} is no longer stored")
        self._fill_form(stored.profile)

    def _load_preset(self) -> None:
        label = self.preset_dd.value
        if label == NO_PRESET:
            return
        self._fill_form(preset(label).profile)

    def _save_profile(self) -> None:
        profile = self._read_form()
        if self._asks_to_overwrite(profile, apply=False):
            return
        self._store(profile)

    def _store(self, profile: PatientProfile) -> None:
        stored = self.app.store.save_patient(profile)
        self.app.profiles_changed()
        self.profile_dd.value = stored.profile.pseudonym  # type: ignore[misc]
        self.notify("Saved", f"profile {stored.profile.pseudonym} (id {stored.id})", "green", 3.0)

    def _apply_patient(self) -> None:
        profile = self._read_form()
        try:
            self.app.engine.device.validate_patient(profile.to_dict())
        except DeviceError as exc:
            raise InputError(str(exc)) from None
        # Apply saves the profile too: it asks first, as Save does, before overwriting.
        if self._asks_to_overwrite(profile, apply=True):
            return
        self._apply(profile)

    def _apply(self, profile: PatientProfile) -> None:
        self.command({"op": "set_patient", "patient": profile.to_dict()})
        self.app.store.save_patient(profile)
        self.app.profiles_changed()
        self.profile_dd.value = profile.pseudonym  # type: ignore[misc]

    def _asks_to_overwrite(self, profile: PatientProfile, apply: bool) -> bool:
        """True if a profile of that pseudonym is stored with other values: then the question
        is shown (what would change), and nothing is saved until it is confirmed."""
        stored = self.app.store.find_patient(profile.pseudonym)
        if stored is None or stored.profile == profile:
            self._show_overwrite_question(None)
            return False
        self._show_overwrite_question((profile, apply), profile_changes(stored.profile, profile))
        return True

    def _show_overwrite_question(
        self, pending: tuple[PatientProfile, bool] | None, changes: str = ""
    ) -> None:
        """Show the question about ``pending`` (None: hide it)."""
        self._overwrite = pending
        if pending is not None:
            profile, apply = pending
            self.overwrite_question.content = (
                f"**A profile named {profile.pseudonym} is stored already.** Overwrite it"
                + (" and apply it to the device" if apply else "")
                + f"? It would change: {changes}. To keep both, give this one another "
                "pseudonym."
            )
            self.overwrite_confirm.label = (
                "Overwrite and apply" if apply else "Overwrite stored profile"
            )
        for handle in (self.overwrite_question, self.overwrite_confirm, self.overwrite_cancel):
            handle.visible = pending is not None

    def _confirm_overwrite(self) -> None:
        pending = self._overwrite
        self._show_overwrite_question(None)
        if pending is None:
            return
        asked, apply = pending
        profile = self._read_form()
        if profile != asked:
            # The form changed after the question: what was confirmed is not what is typed.
            self._asks_to_overwrite(profile, apply)
            raise InputError("the form changed since the question; confirm again")
        if apply:
            self._apply(profile)
        else:
            self._store(profile)

    def _cancel_overwrite(self) -> None:
        self._show_overwrite_question(None)
        self.notify("Not saved", "the stored profile is kept as it was", "blue", 4.0)

    def refresh_patient(self) -> None:
        patient = self.app.engine.patient
        who = patient.get("pseudonym") if patient else None
        self.current_patient_md.content = (
            f"Patient on the device: **{who}**"
            if who
            else "Patient on the device: (default profile)"
        )

    def show_history_of_patient(self) -> None:
        """History on the patient whose profile the device has now, where that is stored."""
        patient = self.app.engine.patient
        who = patient.get("pseudonym") if patient else None
        if who and who in self.history_patient_dd.options and who != self.history_patient_dd.value:
            self.history_patient_dd.value = who  # type: ignore[misc]
            self.refresh_history()

    def refresh_profiles(self, keep_metric: bool = False) -> None:
        """The stored profiles offered again (another browser or a session stored one)."""
        options = self._profile_options()
        self.profile_dd.options = options
        self.history_patient_dd.options = options[1:] or ("(no profiles)",)
        self.refresh_history(keep_metric)

    # -- history tab ---------------------------------------------------------------------------
    def _build_history(self) -> None:
        gui = self.gui
        names = self._profile_options()[1:] or ("(no profiles)",)
        who = self.app.engine.patient.get("pseudonym") if self.app.engine.patient else None
        self.history_patient_dd = gui.add_dropdown(
            "Patient", names, initial_value=who if who in names else names[0]
        )
        self.history_metric_dd = gui.add_dropdown("Metric", ("(no sessions)",))
        self.history_md = gui.add_markdown("")
        self.history_plot = gui.add_uplot(
            (np.array([0.0]), np.array([0.0])),
            (
                uplot.Series(label="session"),
                uplot.Series(
                    label="metric",
                    stroke="#1f77b4",
                    width=2,
                    points=uplot.Series_Points(show=True, size=7),
                ),
            ),
            title="Metric across sessions",
            scales={"x": uplot.Scale(time=False)},
            aspect=2.0,
        )

        def patient_chosen(event: viser.GuiEvent) -> None:
            if event.client is not None:
                self.refresh_history()

        def metric_chosen(event: viser.GuiEvent) -> None:
            if event.client is not None:
                self.refresh_history(keep_metric=True)

        self.history_patient_dd.on_update(patient_chosen)
        self.history_metric_dd.on_update(metric_chosen)
        refresh = gui.add_button("Refresh history", icon=viser.Icon.REFRESH)
        refresh.on_click(lambda _: self.refresh_history(keep_metric=True))
        self.refresh_history()

    def refresh_history(self, keep_metric: bool = False) -> None:
        stored = self.app.store.find_patient(self.history_patient_dd.value)
        sessions: list[SessionRecord] = [] if stored is None else self.app.store.sessions(stored.id)
        closed = [s for s in sessions if s.stopped_s is not None]
        # The dropdown shows each metric's label; the sessions store it under its name.
        names = {metric_label(m): m for s in closed for m in s.metrics}
        options = tuple(sorted(names)) or ("(no sessions)",)
        shown = (
            self.history_metric_dd.value
            if keep_metric and self.history_metric_dd.value in options
            else options[0]
        )
        self.history_metric_dd.options = options
        self.history_metric_dd.value = shown  # type: ignore[misc]
        self.history_md.content = history_table(closed)
        chosen = names.get(shown, "")
        # A session may store a metric as None (not computable, e.g. cut short): no point, and
        # no None in the chart's data, which must be numbers.
        points = [
            (i + 1, float(s.metrics[chosen]))
            for i, s in enumerate(closed)
            if s.metrics.get(chosen) is not None
        ]
        # Numbers only: a NaN among the values (the empty slots this chart was once padded
        # with) leaves uPlot without a range, and it drew no axis and no line at all. The
        # points are drawn, so a single session shows too.
        self.history_plot.visible = bool(points)  # nothing to chart: no empty chart
        if points:
            x = np.array([float(p[0]) for p in points])
            y = np.array([p[1] for p in points])
            self.history_plot.data = (x, y)

    # -- periodic refresh (console thread) -----------------------------------------------------
    def refresh(self, snapshot: Snapshot | None, status_text: str) -> None:
        """Show the values in force; an observer's widgets follow the engine's settings."""
        if status_text != self._status_text:
            self._status_text = status_text
            self.status_md.content = status_text
        self.read_typed(time.monotonic())
        status = self.app.engine.status()
        self.show_hint(status)
        if snapshot is None:
            return
        specs = self.app.engine.device.params.specs
        for name, (_, shown) in self.sliders.items():
            value = snapshot.params.get(name)
            if value is not None and name in specs:
                shown.value = (  # type: ignore[misc]
                    with_unit(format_number(value, 4), specs[name].unit)  # viser skips equal values
                )
        if not self._is_operator:
            self.sync_controls()
        elif self.editor is not None and self.editor.follows_engine:
            self.editor.show(status.get("exercise") or {})

    def show_hint(self, status: Mapping[str, Any]) -> None:
        """The exercise editor's notes on mode and exercise; a notification for each note when
        it appears (not again while it stays, nor when another note comes or goes beside it)."""
        if self.editor is None or self.exercise_hint is None:
            return
        hint = self.editor.hint(status)
        if hint == self._hint:
            return
        shown = set((self._hint or "").split(NOTE_SEPARATOR))
        fresh = [note for note in (hint or "").split(NOTE_SEPARATOR) if note and note not in shown]
        if fresh:
            body = NOTE_SEPARATOR.join(fresh).replace("**", "")
            self.notify("Mode and exercise", body, "yellow", 12.0)
        self._hint = hint
        self.exercise_hint.content = hint or ""

    def follow_outside_change(self, op: str, args: Mapping[str, Any], source: str) -> None:
        """Put the controls of a setting changed from outside the console (``op``, with its
        ``args``) to the engine's value, and tell the operator what changed and from where."""
        device = self.app.engine.device
        what = ""
        with contextlib.suppress(Exception):
            if op == "set_mode":
                self._sync_mode()
                what = f"Mode is now {mode_label(device.name, device.mode)}"
            elif op == "set_params":
                names = [n for n in args.get("params", {}) if n in self.sliders]
                for name in names:
                    self._sync_param(name)
                specs = device.params.specs
                labels = [
                    SUPPORT_LABEL if n == SUPPORT_PARAM else param_label(n, specs[n].unit)
                    for n in names
                ]
                what = "Changed: " + ", ".join(labels) if labels else ""
            elif op == "select_exercise" and self.editor is not None:
                self.editor.show(self.app.engine.status().get("exercise") or {})
                what = "The exercise changed"
        if what:
            where = "by a client on the bus" if source == "bus" else f"from {source}"
            self.notify(
                "Changed outside this console",
                f"{what} ({where}); the controls show it.",
                "yellow",
                8.0,
            )

    def sync_controls(self) -> None:
        """Put every setting widget to the engine's present value."""
        engine = self.app.engine
        with contextlib.suppress(Exception):
            self._sync_device()
            self._sync_mode()
            for name in self.sliders:
                self._sync_param(name)
            if self.editor is not None:
                self.editor.show(engine.status().get("exercise") or {})


def profile_changes(stored: PatientProfile, new: PatientProfile) -> str:
    """What saving ``new`` over ``stored`` would change, field by field as the form labels
    them, e.g. ``Weight [kg] 80 -> 85; Side right -> left``."""
    labels = {key: label for key, label, _ in _PATIENT_FIELDS}
    old_values, new_values = stored.to_dict(), new.to_dict()

    def shown(value: object) -> str:
        if value is None:
            return "(estimated)"
        return format_number(value, 4) if isinstance(value, float) else str(value)

    return "; ".join(
        f"{labels.get(key, key.replace('_', ' ').capitalize())} "
        f"{shown(old_values.get(key))} -> {shown(value)}"
        for key, value in new_values.items()
        if old_values.get(key) != value
    )


def history_table(sessions: list[SessionRecord]) -> str:
    """The closed sessions (given oldest first) in Markdown, the latest first, one block each:
    number, date and running time, device and mode, exercise, what ended it, the results one a
    line. The number is the session's place in the chart (1 = the oldest).

    A table of six columns did not fit the console's narrow panel: each row wrapped into a
    column of fragments.
    """
    if not sessions:
        return "No finished sessions for this patient yet."
    blocks = []
    for i, s in reversed(list(enumerate(sessions, start=1))):
        date = datetime.datetime.fromtimestamp(s.started_s).strftime("%d %b %Y, %H:%M")
        duration = "-" if s.duration_s is None else f"{s.duration_s:.0f} s"
        lines = [
            f"**Session {i}** · {date} · {duration} running",
            f"- {device_label(s.device)}, mode {mode_label(s.device, s.mode)}",
        ]
        if s.exercise:
            lines.append(f"- Exercise: {exercise_text(s.exercise)}")
        lines.append(f"- Ended: {ended_text(s.end_reason)}")
        if s.metrics:
            lines.append("- Results:")
            lines += [f"    - {metric_label(k)}: {v:.3g}" for k, v in sorted(s.metrics.items())]
        blocks.append("\n".join(lines))
    return "\n\n---\n\n".join(blocks)


def session_summary(record: SessionRecord) -> str:
    """One-line summary of a closed session for a notification."""
    metrics = ", ".join(f"{metric_label(k)} = {v:.3g}" for k, v in sorted(record.metrics.items()))
    duration = 0.0 if record.duration_s is None else record.duration_s
    ended = ended_text(record.end_reason)
    return (
        f"Session #{record.id} ({device_label(record.device)}, mode "
        f"{mode_name(record.device, record.mode)}): {duration:.1f} s running. "
        f"{ended}." + (f" {metrics}" if metrics else "")
    )


SLOW_FACTOR = 0.95
"""Below this real-time factor the status line says the simulation runs slow."""


def status_line(
    snapshot: Snapshot | None,
    patient: Mapping[str, Any],
    session_id: int | None,
    real_time_factor: float | None = None,
) -> str:
    """The console's one-line status; ``real_time_factor`` is the engine's (None: not paced)."""
    if snapshot is None:
        return "waiting for the engine..."
    who = patient.get("pseudonym", "default profile") if patient else "default profile"
    session = f"session #{session_id}" if session_id is not None else "no session"
    state: str = snapshot.run_state
    if state == "running" and exercise_finished(snapshot.signals):
        state = "running · exercise finished"
    elif not snapshot.safety.ok:
        # The engine pauses a tripped session, but "paused" under a red banner reads as if Start
        # would go on; the latched stop has to be reset first.
        state = "emergency stop" if snapshot.safety.state == "estop" else "stopped by safety"
    line = (
        f"**{state}** · {device_label(snapshot.device)} · "
        f"mode {mode_name(snapshot.device, snapshot.mode)} · "
        f"t = {snapshot.t_s:.0f} s · {who} · {session}"
    )
    if real_time_factor is not None and real_time_factor < SLOW_FACTOR:
        line += (
            f" · **simulation at {real_time_factor:.2f}x real time**: the computer is busy "
            "(a browser drawing the 3D view on a machine without a graphics card can be "
            "enough); the device and patient are simulated exactly, only slower"
        )
    return line
