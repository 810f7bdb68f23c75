"""Exercise editors, one per device, each producing the object ``select_exercise`` takes.

Every editor only turns what was typed or clicked into an exercise object; the device's own
``validate_exercise`` decides whether it is valid (and says why not), so ranges live in one
place. A device without an editor here gets the generic one: the exercise as JSON text.
"""

from __future__ import annotations

import html
import json
import math
import re
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from typing import Any, ClassVar, Literal

import viser

from console.ui.inputs import InputError, format_number, parse_number
from console.ui.labels import (
    CABLE4_JOINTS,
    PAPER_SPEEDS_DEG_S,
    SPEED_NAMES,
    exercise_text,
    joint_label,
    joint_phrase,
    joint_words,
    plain_text,
)
from sim.devices.cable4_exercise import EXPERIMENT_JOINT_SIGNS, SEGMENT_LABELS
from sim.devices.myoshirt import SINE_RANGES

# mypy takes viser's handle ``value`` as read-only (viser declares its setter after another
# method, which mypy does not recognise; assigning works), and cannot type a lambda whose
# argument is bound by a default: hence the ``type: ignore[misc]`` comments in this module.

Submit = Callable[[dict[str, Any]], None]
"""Called with a candidate exercise (not yet validated by the device)."""
Validate = Callable[[dict[str, Any]], str | None]
"""The device's verdict on an exercise: None if it would play it, else the reason it refuses."""
Wire = Callable[[Any, Callable[[], None], Callable[[], None] | None], None]
"""wire(handle, action, revert): run ``action`` on the operator's use of ``handle``; on an
InputError or an observer's use, notify and call ``revert``."""


NOTE_SEPARATOR = "\n\n"
"""Between the notes of one :meth:`ExerciseEditor.hint` (a Markdown paragraph break)."""

SELECTED_COLOR: Literal["green"] = "green"
"""The colour of the button of the exercise in force (the others keep viser's default)."""


def element_id(handle: Any) -> str:
    """The DOM id viser gives a widget (its handle's uuid), for styling and browser tests."""
    return str(handle._impl.uuid)


def show_selected(buttons: Mapping[str, viser.GuiButtonHandle], selected: str | None) -> None:
    """Colour the button of ``selected`` (a key of ``buttons``), the others back to the
    default; only what changes is sent (this runs at the panel's refresh rate)."""
    for key, button in buttons.items():
        color: Literal["green"] | None = SELECTED_COLOR if key == selected else None
        if button.color != color:
            button.color = color


class ExerciseEditor(ABC):
    """Widgets for one device's exercise.

    Args:
        gui: the client's GUI API, inside the folder the editor fills.
        current: the exercise in force (from the engine's status), may be empty.
        submit: called with the candidate exercise when the operator applies it.
        wire: registers guarded callbacks (see ``Wire``).
        validate: the device's check (see ``Validate``), for editors that offer a fixed set
            of exercises and should offer only those the device plays; None offers them all.
        device: the device, where the editor shows what it offers (RAUPEX's speeds); None
            uses the papers' values.
    """

    follows_engine: bool = False
    """True if ``show`` only displays (so the operator's editor may follow the engine too);
    False if it would overwrite what the operator is typing."""

    def __init__(
        self,
        gui: viser.GuiApi,
        current: Mapping[str, Any],
        submit: Submit,
        wire: Wire,
        validate: Validate | None = None,
        device: Any = None,
    ) -> None:
        self.gui = gui
        self.submit = submit
        self.wire = wire
        self.validate: Validate = validate or (lambda _exercise: None)
        self.device = device
        """The device the exercise is for (what it offers, e.g. RAUPEX's library), or None."""
        self.controls: list[Any] = []
        self.build(dict(current))

    @abstractmethod
    def build(self, current: dict[str, Any]) -> None:
        """Add the widgets (to ``self.controls`` those an observer may not use)."""

    @abstractmethod
    def show(self, exercise: Mapping[str, Any]) -> None:
        """Display ``exercise`` (the one in force) without submitting it."""

    def hint(self, status: Mapping[str, Any]) -> str | None:
        """Notes on what the mode does with the exercise (``status``: the engine's), in
        Markdown, when that is not what a therapist would expect; None otherwise. Several notes
        are joined by ``NOTE_SEPARATOR``: the panel notifies each one when it appears."""
        return None


class SineEditor(ExerciseEditor):
    """Myoshirt: a sinusoidal elevation reference (paper II-F: frequency, amplitude, offset)."""

    FIELDS = (
        ("frequency_hz", "Frequency [Hz]", 0.25),
        ("amplitude_deg", "Amplitude [deg]", 40.0),
        ("offset_deg", "Offset [deg]", 50.0),
    )
    HINTS: ClassVar[dict[str, str]] = {
        "frequency_hz": "How many times a second the arm goes up and down",
        "amplitude_deg": "How far the arm moves above and below the offset",
        "offset_deg": "The arm elevation the movement is centred on (0 = arm hanging); offset "
        "and amplitude together stay within -5..160 deg",
    }

    def build(self, current: dict[str, Any]) -> None:
        self.texts: dict[str, viser.GuiTextHandle] = {}
        self.accepted: dict[str, float] = {}
        for key, label, default in self.FIELDS:
            value = (
                float(current.get(key, default))
                if current.get("kind", "sine") == "sine"
                else default
            )
            self.accepted[key] = value
            low, high = SINE_RANGES[key]
            hint = f"{self.HINTS[key]} ({low:g}..{high:g} {label[label.index('[') + 1 : -1]})"
            text = self.gui.add_text(label, format_number(value), hint=hint)
            self.texts[key] = text
            self.controls.append(text)
        self.apply = self.gui.add_button("Apply exercise", icon=viser.Icon.CHECK)
        self.controls.append(self.apply)
        self.wire(self.apply, self._apply, self.revert)

    def _apply(self) -> None:
        # Typed text is read on Apply, not per keystroke: a field being retyped is briefly
        # empty or "-", which is not garbage yet.
        out: dict[str, Any] = {"kind": "sine"}
        for key, label, _ in self.FIELDS:
            low, high = SINE_RANGES[key]
            unit = label[label.index("[") + 1 : -1]
            try:
                out[key] = parse_number(self.texts[key].value, label, low, high, unit)
            except InputError:
                self.texts[key].value = format_number(self.accepted[key])  # type: ignore[misc]
                raise
        self.submit(out)
        # What is in force now: a later refusal or revert goes back to this, not to the
        # exercise the form was built with.
        self.accepted.update({key: float(out[key]) for key, _, _ in self.FIELDS})

    def revert(self) -> None:
        """Back to the exercise in force."""
        for key, text in self.texts.items():
            text.value = format_number(self.accepted[key])  # type: ignore[misc]

    def show(self, exercise: Mapping[str, Any]) -> None:
        if exercise.get("kind") != "sine":
            return
        for key, text in self.texts.items():
            if key in exercise:
                self.accepted[key] = float(exercise[key])
                text.value = format_number(float(exercise[key]))  # type: ignore[misc]


def grid_speeds(device: Any) -> dict[int, float]:
    """RAUPEX's speed of each level j [deg/s] as ``device``'s exercise library plays it (a
    lab's own library may differ from the paper's); the paper's speeds where the device has
    no library, and none for a level whose exercises differ in speed."""
    library = getattr(device, "library", None)
    if library is None:
        return dict(PAPER_SPEEDS_DEG_S)
    speeds: dict[int, set[float]] = {}
    for exercise in getattr(library, "exercises", ()):
        speed = round(math.degrees(exercise.joint_speed_rad_s), 3)
        speeds.setdefault(exercise.speed_level, set()).add(speed)
    return {level: next(iter(v)) for level, v in speeds.items() if len(v) == 1}


class GridEditor(ExerciseEditor):
    """RAUPEX: the Ex_ij grid, i = complexity 1-5 (rows), j = speed 1-3 (columns) (sec. 3.3),
    and the patient's own movement, which the passive mode follows (sec. 4.3).

    The exercise object is ``{"kind": "Ex", "complexity": i, "speed": j}``, or
    ``{"kind": "random", "repetitions": n}``: the patient's own random sinusoid-like movements.
    Of the random kind's fields only the number of movements is the therapist's; speeds and
    rests are the (simulated) patient's own (the device's defaults, sec. 4.3), and so is the
    seed (drawn from the device's).

    The grid has its headers: a row per complexity, a column per speed level with its name and
    the library's speed. viser lays buttons out one per line; a style sheet puts each row's
    three beside its header (where a browser cannot, they stay one per line, headers and all).
    The button of the exercise in force is coloured (``SELECTED_COLOR``), the own-movement
    button too when that is in force.
    """

    ROWS = 5
    COLUMNS = 3
    OWN_MOVEMENT = "Own movement (passive mode)"
    MOVEMENTS = "Movements"
    MOVEMENTS_RANGE = (1, 100)
    DEFAULT_MOVEMENTS = 6
    """The passive test's six movements (sec. 4.3), the device's default."""
    ROW_HEADER_EM = 6.5
    """Width of the row headers ("Complexity 1") [em]."""
    OWN = "own"
    """The key of the own-movement button among ``buttons``."""
    follows_engine = True

    def build(self, current: dict[str, Any]) -> None:
        self.speeds_deg_s = grid_speeds(self.device)
        self.selected = self.gui.add_markdown(self._text(current, self.speeds_deg_s))
        self.header = self.gui.add_html(self._header_html())
        self.buttons: dict[str, viser.GuiButtonHandle] = {}
        self.row_headers: list[viser.GuiHtmlHandle] = []
        for i in range(1, self.ROWS + 1):
            self.row_headers.append(
                self.gui.add_html(
                    f'<div class="rehab-grid-row" style="padding-left:var(--mantine-spacing-xs);'
                    f'font-size:0.85em;color:var(--mantine-color-dimmed)">Complexity {i}</div>'
                )
            )
            for j in range(1, self.COLUMNS + 1):
                label = f"Ex_{i}{j}"
                button = self.gui.add_button(label, hint=f"complexity {i}, {SPEED_NAMES.get(j, j)}")
                self.buttons[label] = button
                self.controls.append(button)
                self.wire(
                    button,
                    lambda name=label: self.submit(self.exercise_of(name)),  # type: ignore[misc]
                    None,
                )
        self.layout = self.gui.add_html(self._layout_css())
        self._build_own_movement(current)
        self.buttons[self.OWN] = self.own
        self.show(current)

    def _header_html(self) -> str:
        """The column headers: each speed level's name and speed, above its column."""
        cells = "".join(
            f'<div style="flex:1;text-align:center">{html.escape(SPEED_NAMES.get(j, str(j)))}'
            + (
                f"<br>{self.speeds_deg_s[j]:g} deg/s"
                if self.speeds_deg_s.get(j) is not None
                else ""
            )
            + "</div>"
            for j in range(1, self.COLUMNS + 1)
        )
        return (
            '<div class="rehab-grid-head" style="display:flex;font-size:0.8em;line-height:1.2;'
            f"color:var(--mantine-color-dimmed);padding:0 0.15em 0.3em {self.ROW_HEADER_EM}em"
            f'">{cells}</div>'
        )

    def _layout_css(self) -> str:
        """The style sheet that sets each row's buttons beside its header, a third of the
        rest of the width each (a hair less, so that rounding never pushes one to the next
        line)."""
        grid = [label for label in self.buttons if label != self.OWN]
        cells = ", ".join(f"div:has(> button[id='{element_id(self.buttons[b])}'])" for b in grid)
        buttons = ", ".join(f"button[id='{element_id(self.buttons[b])}']" for b in grid)
        return (
            "<style>"
            f"{cells} {{ display: inline-block !important; vertical-align: middle; "
            f"width: calc((100% - {self.ROW_HEADER_EM}em) / {self.COLUMNS} - 0.5px); "
            "margin: 0 !important; padding: 0 0.15em 0.35em !important; "
            "box-sizing: border-box; } "
            f"{buttons} {{ padding-inline: 0.2em !important; font-size: 0.85em; }} "
            "div:has(> .rehab-grid-row) { display: inline-block; vertical-align: middle; "
            f"width: {self.ROW_HEADER_EM}em; padding-bottom: 0.35em; }}"
            "</style>"
        )

    def _build_own_movement(self, current: dict[str, Any]) -> None:
        """The patient's own movement: the number of movements and the button that selects it."""
        count = current.get("repetitions") if current.get("kind") == "random" else None
        self.accepted_movements = format_number(float(count or self.DEFAULT_MOVEMENTS))
        lo, hi = self.MOVEMENTS_RANGE
        self.movements = self.gui.add_text(
            self.MOVEMENTS,
            self.accepted_movements,
            hint=f"how many movements the patient makes on their own ({lo}..{hi})",
        )
        self.own = self.gui.add_button(
            self.OWN_MOVEMENT,
            icon=viser.Icon.WALK,
            hint="The patient moves on their own (random sinusoid-like movements); the "
            "passive mode follows them. The Ex exercises are the active mode's.",
        )
        self.controls += [self.movements, self.own]
        self.wire(self.own, self._apply_own_movement, self._revert_movements)

    def _apply_own_movement(self) -> None:
        exercise = self.own_movement(self.movements.value)  # wire() reverts on InputError
        self.submit(exercise)
        self.accepted_movements = format_number(float(exercise["repetitions"]))
        self.movements.value = self.accepted_movements  # type: ignore[misc]

    def _revert_movements(self) -> None:
        self.movements.value = self.accepted_movements  # type: ignore[misc]

    @classmethod
    def own_movement(cls, text: object) -> dict[str, Any]:
        """The patient's own movement with the typed number of movements, e.g. ``"4"`` ->
        ``{"kind": "random", "repetitions": 4}``; InputError if it is not a whole number in
        ``MOVEMENTS_RANGE``."""
        lo, hi = cls.MOVEMENTS_RANGE
        value = parse_number(text, cls.MOVEMENTS, lo, hi)
        if not value.is_integer():
            raise InputError(
                f"{cls.MOVEMENTS} must be a whole number within {lo}..{hi}, got {text!r}"
            )
        return {"kind": "random", "repetitions": int(value)}

    @staticmethod
    def exercise_of(label: str) -> dict[str, Any]:
        """``"Ex_32"`` -> ``{"kind": "Ex", "complexity": 3, "speed": 2}``."""
        return {"kind": "Ex", "complexity": int(label[3]), "speed": int(label[4])}

    @classmethod
    def selected_key(cls, exercise: Mapping[str, Any]) -> str | None:
        """The button of ``exercise`` (``Ex_ij`` or ``OWN``), None if it has none."""
        if exercise.get("kind") == "random":
            return cls.OWN
        if "complexity" in exercise and "speed" in exercise and "sequence" not in exercise:
            return f"Ex_{exercise['complexity']}{exercise['speed']}"
        return None

    @staticmethod
    def _text(exercise: Mapping[str, Any], speeds_deg_s: Mapping[int, float]) -> str:
        if exercise.get("kind") == "random":
            count = exercise.get("repetitions")
            movements = f", {count} movements" if count is not None else ""
            return f"In force: **the patient's own movement**{movements}"
        if "complexity" in exercise and "speed" in exercise:
            name = f"Ex_{exercise['complexity']}{exercise['speed']}"
            rest = exercise_text(exercise, speeds_deg_s).removeprefix(name).strip()
            return f"In force: **{name}** {rest}"
        if exercise:
            return f"In force: {exercise_text(exercise, speeds_deg_s)}"
        return "In force: (none)"

    def show(self, exercise: Mapping[str, Any]) -> None:
        text = self._text(exercise, self.speeds_deg_s)
        if self.selected.content != text:
            self.selected.content = text
        show_selected(self.buttons, self.selected_key(exercise))

    def hint(self, status: Mapping[str, Any]) -> str | None:
        """Passive mode with an Ex exercise: the patient leads, the robot plays nothing; active
        mode with the patient's own movement: the robot plays its state machine regardless;
        passive mode in force for a patient without voluntary torque; running, a set point that
        has waited ``WAITING_NOTE_S`` at a limit point for the arm; and a patient whose segments
        the robot's links cannot match."""
        notes = [
            n
            for n in (
                self._mode_note(status),
                self._relaxed_note(status),
                self._waiting_note(status),
                self._fit_note(status),
            )
            if n
        ]
        return NOTE_SEPARATOR.join(notes) if notes else None

    @staticmethod
    def _relaxed_note(status: Mapping[str, Any]) -> str | None:
        """Passive mode in force for a patient without voluntary torque (impairment 1)."""
        profile = status.get("patient_profile") or {}
        # Before Start there is no selection yet: the mode fixed by the therapist is the one.
        selected = status.get("selected_mode") or status.get("mode")
        if profile.get("impairment") != 1.0 or selected != "passive":
            return None
        text = (
            "**This patient has no voluntary torque, and passive mode neither holds their arm "
            "up nor brakes it.** The robot follows the arm, and the arm's weight sags it in the "
            "cuffs, which the impedance law reads as a movement: from a raised posture the arm "
            "is lowered and swings past its hanging posture. Robot and arm keep their momentum, "
            "so after a switch mid-movement they can also coast on upwards (measured: to 130 "
            "deg at the elbow), braked only near the stops. "
        )
        if status.get("mode") == "automatic":
            return text + (
                "The automatic selection switched on the arm's own load at this exercise's "
                "transitions, not on an effort: fix the mode to **active**, or raise the "
                "**Mode threshold** above that load."
            )
        return text + "Mode **active** carries such patients."

    @staticmethod
    def _fit_note(status: Mapping[str, Any]) -> str | None:
        """The patient's segments the robot's links cannot match (status ``link_misfit``)."""
        misfit = status.get("link_misfit") or []
        if not misfit:
            return None
        parts = []
        for m in misfit:
            lo, hi = (round(v * 1000.0) for v in m["range_m"])
            parts.append(
                f"{m['segment']} {round(m['length_m'] * 1000.0)} mm, its link "
                f"{round(m['link_m'] * 1000.0)} mm (slider {lo}-{hi} mm)"
            )
        limit = (status.get("params") or {}).get("tracking_error_limit_deg")
        interrupt = "interrupt" if limit is None else f"interrupt ({format_number(limit)} deg)"
        return (
            "**The robot's links do not match this patient's arm**: "
            + "; ".join(parts)
            + ". The robot's joint axes then sit beside the patient's, so flexion turns the limb "
            "against the link: the robot-wearer error grows in flexed postures, and its "
            f"{interrupt} can stop an exercise there."
        )

    WAITING_NOTE_S = 10.0
    """How long the set point may wait at a limit point before the console says so [s]. An
    impaired (0.5) simulated patient leading in passive mode waits 1-15 s at limit points they
    do reach (their effort builds up) and for good at those they do not; 10 s, several times
    the longest move of the library at its set-point ramp (0.3-2.7 s), leaves most of the slow
    arrivals unflagged."""

    def _waiting_note(self, status: Mapping[str, Any]) -> str | None:
        waited = float(status.get("setpoint_waiting_s") or 0.0)
        if status.get("run_state") != "running" or waited < self.WAITING_NOTE_S:
            return None
        state = status.get("fsm_state")
        # The library names states for files and the bus ("upper_arm_up"); a therapist reads
        # words.
        where = f"“{str(state).replace('_', ' ')}”" if state else "a limit point"
        tolerance = format_number(float(status.get("tolerance_deg") or 0.0))
        text = (
            f"**The exercise waits for the patient** at {where}: its set point has stood there "
            f"for over {self.WAITING_NOTE_S:g} s, with the arm not yet within {tolerance} deg "
            "of it. "
        )
        if status.get("selected_mode") == "passive":
            lead = (
                "The automatic selection keeps the device in passive mode"
                if status.get("mode") == "automatic"
                else "In passive mode"
            )
            return text + (
                f"{lead}: the patient leads, and their own effort has not got them there. Mode "
                "**active** has the robot carry the arm there."
            )
        return text + "The robot has not brought the arm there: look at the patient and the arm."

    def _mode_note(self, status: Mapping[str, Any]) -> str | None:
        exercise = status.get("exercise") or {}
        own = exercise.get("kind") == "random"
        mode = status.get("mode")
        if mode == "passive" and not own:
            name = exercise.get("name") or "the exercise"
            return (
                "**Passive mode: the patient leads.** The robot follows the patient and does "
                f"not play {name}: its set point only guides the patient and moves on when the "
                "patient reaches it, so the exercise goes only as far as the patient's own "
                "effort takes it. Choose "
                f"mode **active** for the robot to play it, or **{self.OWN_MOVEMENT}**."
            )
        if mode == "active" and own:
            fsm = status.get("fsm_exercise") or "its last Ex exercise"
            return (
                f"**Active mode plays {fsm}** whatever the patient does; the patient's own "
                "movement is followed in mode **passive** (or **automatic**)."
            )
        return None


_REFUSAL_PREFIX = re.compile(
    r"^exercise refused before motion: [^:]+: sample \d+ \(t = (?P<t>[-+.\deE]+) s\): "
)
_OUT_OF_RANGE = re.compile(
    r"^(?P<q>q\d) \((?P<joint>\w+)\) = (?P<value>[-+.\d]+) deg is outside the Table II range "
    r"\[(?P<lo>[-+.\d]+), (?P<hi>[-+.\d]+)\] deg(?: \(segment (?P<seg>q\d) runs q\d "
    r"(?P<start>[-+.\d]+) -> (?P<end>[-+.\d]+) deg\))?$"
)


def plain_refusal(reason: str) -> str:
    """A cable4 exercise refusal as a therapist reads it: the device's "exercise refused
    before motion: q3: sample 5022 (t = 5.022 s): q3 (shoulder_lateral_medial_rotation) =
    -0.02 deg is outside the Table II range [0.0, 45.0] deg (segment q3 runs q3 24 -> -23 deg)"
    becomes "the experiment's movement runs 24 -> -23 deg, outside the exoskeleton's range of
    motion for shoulder lateral/medial rotation (q3), 0..45 deg (it would leave that range 5.0
    s in)". The
    control sample's index, the repeated label and the paper's table are for a developer; the
    joint, its range and when the path leaves it are what tells a therapist why."""
    match = _REFUSAL_PREFIX.match(reason)
    if match is None:
        return plain_text(reason)
    when = f"{float(match['t']):.1f} s in"
    rest = reason[match.end() :]
    out = _OUT_OF_RANGE.match(rest)
    if out is None:
        return f"{when}, {plain_text(rest)}"
    joint = f"{joint_words(out['joint'])} ({out['q']})"
    span = f"{float(out['lo']):g}..{float(out['hi']):g} deg"
    if out["seg"]:
        return (
            f"the experiment's movement runs {float(out['start']):g} -> {float(out['end']):g} "
            f"deg, outside the exoskeleton's range of motion for {joint}, {span} (it would "
            f"leave that range {when})"
        )
    return (
        f"{when}, {joint} would reach {out['value']} deg, beyond the exoskeleton's range of "
        f"motion for it, {span}"
    )


class SegmentEditor(ExerciseEditor):
    """Cable exoskeleton: the experiment's cubic segments (one joint each), or all of them.

    The exercise object is ``{"kind": "cubic", "segment": "q2", "joint_signs": [...]}`` or, for
    several, ``{"kind": "cubic", "segments": ["q1", "q2", "q4"], "joint_signs": [...]}``, with
    the signs that play the printed segments in the model's convention
    (``EXPERIMENT_JOINT_SIGNS``). Only the segments the device plays are offered, one button
    each named by its joint's motion (``Shoulder flexion/extension (q1)``); those it refuses
    (the printed q3 leaves Table II's range) are listed with its reason, so a therapist never
    meets a button that can only be refused. The button of the segment in force is coloured.
    """

    SEGMENTS = SEGMENT_LABELS
    ALL = "all"
    follows_engine = True

    def build(self, current: dict[str, Any]) -> None:
        self.selected = self.gui.add_markdown(self._text(current))
        refused = {label: self.validate(self.exercise_of(label)) for label in self.SEGMENTS}
        self.offered = tuple(label for label in self.SEGMENTS if refused[label] is None)
        withheld = [
            f"- **{joint_label(label)}**: {plain_refusal(why)}"
            for label, why in refused.items()
            if why is not None
        ]
        self.withheld = (
            self.gui.add_markdown("Not offered (the device refuses them):\n" + "\n".join(withheld))
            if withheld
            else None
        )
        self.buttons: dict[str, viser.GuiButtonHandle] = {}
        for label in self.offered:
            self.buttons[label] = self.gui.add_button(
                joint_label(label), hint=f"the experiment's {joint_phrase(label)} movement"
            )
        if len(self.offered) > 1:
            self.buttons[self.ALL] = self.gui.add_button(
                self.all_label(self.offered),
                hint="the segments above one after the other",
            )
        for key, button in self.buttons.items():
            self.controls.append(button)
            self.wire(
                button,
                lambda k=key: self.submit(self.exercise_of(k)),  # type: ignore[misc]
                None,
            )
        self.show(current)

    @staticmethod
    def all_label(offered: tuple[str, ...]) -> str:
        """The button of every offered segment, e.g. ``All in turn: q1, q2, q4``."""
        return f"All in turn: {', '.join(offered)}"

    def exercise_of(self, label: str) -> dict[str, Any]:
        signs = list(EXPERIMENT_JOINT_SIGNS)
        if label == self.ALL:
            return {"kind": "cubic", "segments": list(self.offered), "joint_signs": signs}
        return {"kind": "cubic", "segment": label, "joint_signs": signs}

    def selected_key(self, exercise: Mapping[str, Any]) -> str | None:
        """The button of ``exercise`` (a segment or ``ALL``), None if it has none."""
        if exercise.get("segment") in CABLE4_JOINTS:
            return str(exercise["segment"])
        if list(exercise.get("segments") or ()) == list(self.offered):
            return self.ALL
        return None

    @staticmethod
    def _text(exercise: Mapping[str, Any]) -> str:
        return f"In force: {exercise_text(exercise)}" if exercise else "In force: (none)"

    def show(self, exercise: Mapping[str, Any]) -> None:
        text = self._text(exercise)
        if self.selected.content != text:
            self.selected.content = text
        show_selected(self.buttons, self.selected_key(exercise))


class JsonEditor(ExerciseEditor):
    """Any other device: the exercise object as JSON text."""

    def build(self, current: dict[str, Any]) -> None:
        self.text = self.gui.add_text("Exercise (JSON)", json.dumps(current), multiline=True)
        self.accepted = json.dumps(current)
        self.apply = self.gui.add_button("Apply exercise", icon=viser.Icon.CHECK)
        self.controls += [self.text, self.apply]
        self.wire(self.apply, lambda: self.submit(self.candidate()), self.revert)

    def candidate(self) -> dict[str, Any]:
        try:
            value = json.loads(self.text.value)
        except json.JSONDecodeError as exc:
            raise InputError(f"exercise is not valid JSON: {exc}") from None
        if not isinstance(value, dict):
            raise InputError("exercise must be a JSON object")
        return value

    def revert(self) -> None:
        self.text.value = self.accepted  # type: ignore[misc]

    def show(self, exercise: Mapping[str, Any]) -> None:
        self.accepted = json.dumps(dict(exercise))
        self.text.value = self.accepted  # type: ignore[misc]


EDITORS: dict[str, type[ExerciseEditor]] = {
    "myoshirt": SineEditor,
    "raupex": GridEditor,
    "cable4": SegmentEditor,
}


def editor_for(device: str) -> type[ExerciseEditor]:
    return EDITORS.get(device, JsonEditor)
