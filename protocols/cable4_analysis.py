"""Cable exoskeleton protocols: the cubic-trajectory experiment of paper 002, sec. IV-B.

The paper drives a humanoid robotic arm repetitively along four cubic segments (eq. 10-11), one
joint each, and shows the planned and measured joint angles (Fig. 6) and the six cable tensions
(Fig. 7). Here one condition plays the exercise its protocol names (``segment`` or a list of
``segments``). Each segment is checked against Table II and the force-closure workspace before
anything moves, one by one: a refused segment is not played, and its row in results.json carries
``"refused": <reason>`` with null metrics, instead of the whole run being refused. The admissible
segments are played in order in one run, as in the paper.

results.json: the condition's own row holds the metrics over every played segment together; with
``segments``, one more row per segment, id ``<condition id>/<segment>`` (test "cubic",
controller "pd_ff"). Metrics per window of exercise time (signals at 200 Hz, the runner's rate;
the counts are the device's per-tick counters, so they count control ticks):

* ``rmse_q1_deg`` .. ``rmse_q4_deg``: RMS of measured (IMU-derived, unfiltered) minus planned
  joint angle;
* ``max_tension_N`` / ``min_tension_N``: extremes of the six measured (load-cell) tensions, and
  ``max_tension_cmd_N`` / ``min_tension_cmd_N`` of the commanded ones;
* ``tension_violations``: ticks with any commanded tension outside 2..60 N; ``saturated_ticks``:
  ticks where eq. 9 asked more than 60 N of some cable (clamped); ``slack_ticks``: ticks with a
  cable reported slack; ``qp_fault_ticks``: ticks whose QP was infeasible;
* ``qp_solve_p99_us``: 99th percentile of the QP's wall time per tick;
* ``tension_noise_rms_N``: RMS of the measured tensions minus their 10 Hz zero-phase low-pass
  (the fluctuation Fig. 7 shows), and ``max/min_tension_filtered_N`` the extremes of that
  low-pass (the tension a reader sees through the noise).

``qp_solve_p99_us`` is wall time on whatever machine ran the protocol: on a shared host its tail
is the scheduler's, not the solver's (benchmarks/loop_speed.py measures the solver's share).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from protocols import metrics as mx
from protocols.analysis import check_variant
from protocols.report_util import figure, markdown_table, report_header, save
from protocols.schema import Condition, protocol_error
from protocols.schema import Protocol as ProtocolFile
from sim.control.cable4_cables import CABLE_NAMES
from sim.control.cable4_tension import F_MAX_N, F_MIN_N
from sim.control.cable4_trajectory import PAPER_SEGMENTS
from sim.devices.base import DeviceError
from sim.devices.cable4 import (
    JOINT_REF_SIGNALS,
    JOINT_SIGNALS,
    TENSION_CMD_SIGNALS,
    TENSION_SIGNALS,
    Cable4,
)
from sim.devices.cable4_exercise import SEGMENT_LABELS, ExerciseWindow, plan_exercise

LOG_HZ = 200.0
NOISE_FILTER_HZ = 10.0
RUN_OUT_S = 0.5
"""Logged after the exercise ends [s] (the arm settles at rest)."""

TRACKING_FRACTION = 0.10
""""Close to the plan" (Fig. 6): the moved joint's RMSE within this fraction of its excursion."""
OTHER_JOINTS_DEG = 2.0
"""... and every other joint's RMSE within this [deg] (IMU noise near q2 = 0 included)."""
FILTERED_NOISE_SIGMAS = 5.0
"""A 10 Hz-filtered tension may leave 2..60 N by this many standard deviations of the filtered
noise (the extreme of some thousand independent filtered samples is near 4)."""
NOISE_VISIBLE_N = 0.3
"""Fig. 7's fluctuation counts as visible when its RMS reaches this [N]: 0.5 % of the 60 N
scale, a band clearly wider than a plotted line."""

_METRIC_KEYS = (
    "rmse_q1_deg",
    "rmse_q2_deg",
    "rmse_q3_deg",
    "rmse_q4_deg",
    "max_tension_N",
    "min_tension_N",
    "max_tension_cmd_N",
    "min_tension_cmd_N",
    "tension_violations",
    "saturated_ticks",
    "slack_ticks",
    "qp_fault_ticks",
    "qp_solve_p99_us",
    "tension_noise_rms_N",
    "max_tension_filtered_N",
    "min_tension_filtered_N",
)
_COUNTERS = {
    "tension_violations": "tension_violations_count",
    "saturated_ticks": "saturated_count",
    "slack_ticks": "slack_count",
    "qp_fault_ticks": "qp_fault_count",
}
_LOGGED = (
    *JOINT_SIGNALS,
    *JOINT_REF_SIGNALS,
    *TENSION_SIGNALS,
    *TENSION_CMD_SIGNALS,
    "qp_solve_us",
    "qp_fault",
    "exercise_time_s",
    *_COUNTERS.values(),
)


def requested_segments(exercise: dict[str, Any]) -> list[str]:
    """The paper segments a condition's exercise names, in order ([] for waypoints)."""
    if "segment" in exercise:
        return [str(exercise["segment"])]
    return [str(s) for s in exercise.get("segments", [])]


class Cable4Analysis:
    """Protocol hooks of the cable-driven exoskeleton."""

    def __init__(self) -> None:
        # condition id -> (segments to play, {segment: refusal}); filled by build_device.
        self._plans: dict[str, tuple[list[str], dict[str, str]]] = {}

    def validate(self, protocol: ProtocolFile) -> None:
        """Refuse, before anything runs, what the file gets wrong about the exercise: a variant
        (the cable exoskeleton has none), a participant id that is a segment's, a segment name
        the paper lacks or one named twice, and a value of the exercise the device refuses
        whatever the pose (``repetitions``, ``stroke_s``, ``joint_signs``, an unknown key).

        The segments are screened one by one against Table II and the workspace when a
        condition's device is built, and a segment the device refuses there is reported as
        not played; a misspelt name ("q5", "Q1") or a bad value of the exercise must not pass
        as such a refusal, of every segment at once. A segment named twice would give two rows
        of one id, of which only one could be kept.

        Raises:
            ProtocolError: naming the file, line and field, e.g. ``tests[0].exercise.segments``.
        """
        check_variant(protocol, ())
        for j, participant in enumerate(protocol.participants):
            if participant.id in SEGMENT_LABELS:
                raise protocol_error(
                    protocol,
                    ("participants", j, "id"),
                    f"expected a participant id other than the segments' {list(SEGMENT_LABELS)} "
                    f"(a segment's results row is '<condition id>/<segment>'), "
                    f"got {participant.id!r}",
                )
        for condition in protocol.conditions:
            self._check_segments(protocol, condition)
            _check_exercise_form(protocol, condition)

    @staticmethod
    def _check_segments(protocol: ProtocolFile, condition: Condition) -> None:
        """Refuse a segment name the paper lacks, or one named twice, at the segments' line."""
        exercise = dict(condition.exercise)
        key = "segment" if "segment" in exercise else "segments"
        if key not in exercise:
            return
        where = ("tests", condition.test_index, "exercise", key)
        names = exercise[key] if key == "segments" else [exercise[key]]
        if not isinstance(names, list) or not names:
            raise protocol_error(
                protocol, where, f"expected a non-empty list from {list(SEGMENT_LABELS)}"
            )
        for name in names:
            if name not in SEGMENT_LABELS:
                raise protocol_error(
                    protocol,
                    where,
                    f"expected segments from {list(SEGMENT_LABELS)}, got {name!r}",
                )
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise protocol_error(
                protocol,
                where,
                f"expected each segment once, got {', '.join(map(repr, repeated))} more "
                "than once (use repetitions to play a segment again)",
            )

    def build_device(self, protocol: ProtocolFile, condition: Condition) -> Cable4:
        patient = condition.participant.profile if condition.participant else None
        device = Cable4(patient=patient, mode=condition.controller)
        self._plans[condition.id] = self._screen(device, dict(condition.exercise))
        return device

    @staticmethod
    def _screen(device: Cable4, exercise: dict[str, Any]) -> tuple[list[str], dict[str, str]]:
        """Check each segment on its own, before anything moves: (admissible, refused)."""
        segments = requested_segments(exercise)
        if not segments:
            return [], {}
        common = {k: v for k, v in exercise.items() if k not in ("segment", "segments")}
        played: list[str] = []
        refused: dict[str, str] = {}
        for label in segments:
            try:
                device.validate_exercise({**common, "segment": label})
            except DeviceError as exc:
                refused[label] = str(exc)
            else:
                played.append(label)
        return played, refused

    def _plan(self, condition: Condition) -> tuple[list[str], dict[str, str]]:
        return self._plans.get(condition.id, (requested_segments(dict(condition.exercise)), {}))

    def setup_commands(self, protocol: ProtocolFile, condition: Condition) -> list[dict[str, Any]]:
        exercise = dict(condition.exercise)
        played, _ = self._plan(condition)
        commands: list[dict[str, Any]] = []
        if requested_segments(exercise):
            if played:
                common = {k: v for k, v in exercise.items() if k not in ("segment", "segments")}
                commands.append(
                    {"op": "select_exercise", "exercise": {**common, "segments": played}}
                )
        else:
            commands.append({"op": "select_exercise", "exercise": exercise})
        if protocol.settings:
            commands.append({"op": "set_params", "params": dict(protocol.settings)})
        return commands

    def logged_signals(self, condition: Condition) -> tuple[str, ...]:
        return _LOGGED

    def duration_s(self, device: Any, condition: Condition) -> float:
        played, _ = self._plan(condition)
        if requested_segments(dict(condition.exercise)) and not played:
            return 0.0
        return float(device.plan.duration_s) + RUN_OUT_S

    # -- metrics ------------------------------------------------------------------------------------
    def metrics(
        self, condition: Condition, signals: dict[str, np.ndarray], device: Any
    ) -> dict[str, Any]:
        return self._scored(condition, signals, device, partial=False)

    def partial_metrics(
        self, condition: Condition, signals: dict[str, np.ndarray], device: Any
    ) -> dict[str, Any]:
        """Metrics of a run cut short by a safety trip: windows not finished are null."""
        return self._scored(condition, signals, device, partial=True)

    def _scored(
        self, condition: Condition, signals: dict[str, np.ndarray], device: Any, partial: bool
    ) -> dict[str, Any]:
        played, refused = self._plan(condition)
        labels = requested_segments(dict(condition.exercise))
        motion = [w for w in device.plan.windows if w.is_motion] if played or not labels else []
        per_segment: dict[str, dict[str, Any]] = {}
        for label in labels:
            if label in refused:
                printed = PAPER_SEGMENTS[SEGMENT_LABELS.index(label)]
                per_segment[label] = {
                    **_nulls(),
                    "joint": printed.joint,
                    "printed_deg": [printed.start_deg, printed.end_deg],
                    "played_deg": None,
                    "refused": refused[label],
                }
        t = signals["exercise_time_s"]
        for window in motion:
            entry = window_metrics(signals, window.start_s, window.end_s)
            if entry is None or (partial and (t.size == 0 or t[-1] < window.end_s)):
                entry = {**(entry or _nulls()), "error": "not completed before the safety trip"}
            entry.update(_describe(window))
            printed = window.printed_deg
            if printed is not None and (window.start_deg, window.end_deg) != printed:
                entry["refused_as_printed"] = _printed_refusal(device, condition, window)
            per_segment[window.label] = entry
        # In the order the protocol names them (refused ones were entered first).
        per_segment = {k: per_segment[k] for k in [*labels, *per_segment] if k in per_segment}
        if len(labels) == 1 and labels[0] in per_segment:
            out = dict(per_segment[labels[0]])
        else:
            # From the first played segment's start to the last one's end, transitions included.
            found = window_metrics(signals, motion[0].start_s, motion[-1].end_s) if motion else None
            out = found or _nulls()
            if len(labels) > 1:
                out["segments"] = per_segment
        out["segments_played"] = played if labels else []
        out["segments_refused"] = refused
        return out

    def aggregate(self, protocol: ProtocolFile, results: list[Any]) -> list[dict[str, Any]]:
        """One row per paper segment of a multi-segment condition (results.json)."""
        rows = []
        for r in results:
            segments = r.metrics.get("segments")
            if not isinstance(segments, dict):
                continue
            for label, metrics in segments.items():
                rows.append(
                    {
                        "id": f"{r.condition.id}/{label}",
                        "test": r.condition.test,
                        "controller": r.condition.controller,
                        "participant": r.condition.participant.id
                        if r.condition.participant
                        else None,
                        "metrics": {**metrics, "safety_trip": r.metrics.get("safety_trip")},
                    }
                )
        return rows

    # -- report -------------------------------------------------------------------------------------
    def write_report(
        self, protocol: ProtocolFile, results: list[Any], document: dict[str, Any], out: Path
    ) -> None:
        lines = report_header(protocol, results)
        checks: list[tuple[str, bool | None]] = []
        for r in results:
            lines += self._condition_section(r, out, checks)
        lines += ["## What must hold", ""]
        lines += markdown_table(
            ["check", "result"],
            [
                [name, "n/a" if ok is None else ("holds" if ok else "does NOT hold")]
                for name, ok in checks
            ],
        )
        lines += [
            "",
            "Metric definitions: protocols/cable4_analysis.py. Sign convention and refusals:",
            'assets/cable4/README.md ("On the engine"). Recording: recording.mcap.',
        ]
        (out / "report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")

    def _condition_section(self, result: Any, out: Path, checks: list) -> list[str]:
        cond = result.condition
        m = result.metrics
        labels = requested_segments(dict(cond.exercise)) or ["waypoints"]
        rows_of = m.get("segments") or {labels[0]: m}
        lines = [f"## {cond.id}", ""]
        if m.get("safety_trip"):
            lines += [f"Safety trip: {m['safety_trip']}", ""]
        table = []
        for label, s in rows_of.items():
            table.append(
                [
                    label,
                    _deg_pair(s.get("printed_deg")),
                    "refused" if s.get("refused") else _deg_pair(s.get("played_deg")),
                    *[_fmt(s.get(f"rmse_q{j}_deg")) for j in range(1, 5)],
                    f"{_fmt(s.get('min_tension_N'))} .. {_fmt(s.get('max_tension_N'))}",
                    f"{_fmt(s.get('min_tension_cmd_N'))} .. {_fmt(s.get('max_tension_cmd_N'))}",
                    _fmt(s.get("tension_violations")),
                    _fmt(s.get("qp_solve_p99_us")),
                ]
            )
        lines += markdown_table(
            [
                "segment",
                "printed deg",
                "played deg",
                "RMSE q1 deg",
                "RMSE q2 deg",
                "RMSE q3 deg",
                "RMSE q4 deg",
                "measured N",
                "commanded N",
                "violations",
                "QP p99 us",
            ],
            table,
        )
        notes = []
        for label, s in rows_of.items():
            if s.get("refused"):
                notes.append(f"- {label}: {s['refused']}")
            if s.get("refused_as_printed"):
                notes.append(
                    f"- {label} as printed: {s['refused_as_printed']}; played with the sign "
                    "convention of assets/cable4/README.md"
                )
        lines += ["", *notes, ""] if notes else [""]
        safe = cond.id.replace("/", "_")
        spans = [(label, s["window_s"]) for label, s in rows_of.items() if s.get("window_s")]
        lines += self._figures(result, spans, safe, out)
        for label, s in rows_of.items():
            if s.get("refused") or s.get("rmse_q1_deg") is None:
                continue
            joint = s.get("joint")
            played = s.get("played_deg")
            if joint is None or played is None:
                continue
            excursion = abs(played[1] - played[0])
            moved = s[f"rmse_q{joint + 1}_deg"]
            others = max(s[f"rmse_q{j}_deg"] for j in range(1, 5) if j != joint + 1)
            checks.append(
                (
                    f"{cond.id} {label}: tracking close to the plan (Fig. 6): moved joint RMSE "
                    f"{moved:.2f} deg <= {TRACKING_FRACTION:.0%} of {excursion:g} deg, others "
                    f"{others:.2f} <= {OTHER_JOINTS_DEG:g} deg",
                    moved <= TRACKING_FRACTION * excursion and others <= OTHER_JOINTS_DEG,
                )
            )
        if m.get("tension_violations") is not None:
            checks.append(
                (
                    f"{cond.id}: every commanded tension within {F_MIN_N:g}-{F_MAX_N:g} N "
                    f"(violations {m['tension_violations']}, commanded "
                    f"{_fmt(m['min_tension_cmd_N'])}..{_fmt(m['max_tension_cmd_N'])} N)",
                    m["tension_violations"] == 0,
                )
            )
            checks.append(
                (
                    f"{cond.id}: measured tensions within the {F_MAX_N:g} N maximum, as the "
                    f"paper reads Fig. 7 (raw max {_fmt(m['max_tension_N'])} N)",
                    bool(m["max_tension_N"] <= F_MAX_N),
                )
            )
            lo, hi = m.get("min_tension_filtered_N"), m.get("max_tension_filtered_N")
            noise = m.get("tension_noise_rms_N")
            if lo is not None and hi is not None and noise is not None:
                band = FILTERED_NOISE_SIGMAS * noise * filtered_noise_gain()
                checks.append(
                    (
                        f"{cond.id}: measured tensions within {F_MIN_N:g}-{F_MAX_N:g} N through "
                        f"the noise (10 Hz low-pass {_fmt(lo)}..{_fmt(hi)} N, within "
                        f"{FILTERED_NOISE_SIGMAS:g} sigma = {band:.2f} N of the filtered noise; "
                        f"raw {_fmt(m['min_tension_N'])}..{_fmt(m['max_tension_N'])} N)",
                        bool(lo >= F_MIN_N - band and hi <= F_MAX_N + band),
                    )
                )
            noise = m.get("tension_noise_rms_N")
            checks.append(
                (
                    f"{cond.id}: sensor noise visible in the tensions (Fig. 7): RMS "
                    f"{_fmt(noise)} N >= {NOISE_VISIBLE_N:g} N",
                    None if noise is None else noise >= NOISE_VISIBLE_N,
                )
            )
        for label, s in rows_of.items():
            if s.get("refused"):
                checks.append((f"{cond.id} {label}: refused before motion, not played", True))
        return lines

    @staticmethod
    def _figures(
        result: Any, spans: list[tuple[str, list[float]]], safe: str, out: Path
    ) -> list[str]:
        s = result.signals
        t = s.get("exercise_time_s")
        if t is None or t.size < 2 or t[-1] <= 0.0:
            return ["No motion was played.", ""]
        fig, axes = figure(4, 1, (10, 10))
        for j, ax in enumerate(axes):
            ax.plot(t, np.degrees(s[JOINT_REF_SIGNALS[j]]), "k--", lw=1.0, label="planned")
            ax.plot(t, np.degrees(s[JOINT_SIGNALS[j]]), lw=0.8, label="measured (IMU)")
            ax.set_ylabel(f"q{j + 1} [deg]")
            ax.legend(loc="upper right", fontsize=8)
            for k, (label, (start, end)) in enumerate(spans):
                ax.axvspan(start, end, color=f"C{k + 2}", alpha=0.08)
                if j == 0:
                    ax.text(start, 1.02, label, transform=ax.get_xaxis_transform(), fontsize=8)
        axes[0].set_title("Planned and measured joint angles (cf. paper Fig. 6)")
        axes[-1].set_xlabel("exercise time [s]")
        save(fig, out / f"{safe}_fig6_joints.png")
        fig, axes = figure(3, 2, (12, 9))
        for i, ax in enumerate(axes):
            ax.plot(t, s[TENSION_SIGNALS[i]], lw=0.6, label="measured (load cell)")
            ax.plot(t, s[TENSION_CMD_SIGNALS[i]], "k", lw=0.8, alpha=0.6, label="commanded")
            ax.axhline(F_MIN_N, color="r", ls=":", lw=0.8)
            ax.axhline(F_MAX_N, color="r", ls=":", lw=0.8)
            ax.set_title(CABLE_NAMES[i])
            ax.set_ylabel("tension [N]")
            ax.set_ylim(0.0, F_MAX_N + 5.0)
        axes[0].legend(loc="upper right", fontsize=8)
        for ax in axes[-2:]:
            ax.set_xlabel("exercise time [s]")
        save(fig, out / f"{safe}_fig7_tensions.png")
        return [
            f"![Fig. 6-like joint angles]({safe}_fig6_joints.png)",
            "",
            f"![Fig. 7-like tensions]({safe}_fig7_tensions.png)",
            "",
        ]


def _check_exercise_form(protocol: ProtocolFile, condition: Condition) -> None:
    """Refuse what the device refuses in the form of ``condition``'s exercise, at its field.

    ``plan_exercise`` checks the request (its keys, counts, stroke time, joint signs) without
    the workspace, the same way for every segment: what it refuses, ``_screen`` would find in
    each segment alone and report every segment as not played, the run going on with none.

    Raises:
        ProtocolError: at ``tests[i].exercise.KEY`` (the key the device names, if the test's
            exercise has it; else the exercise), with the device's reason.
    """
    exercise = dict(condition.exercise)
    try:
        plan_exercise(exercise)
    except DeviceError as exc:
        where: tuple[str | int, ...] = ("tests", condition.test_index, "exercise")
        named = re.match(r"exercise\.(\w+)", str(exc))
        if named and named.group(1) in exercise:
            where = (*where, named.group(1))
        reason = (
            f"refused by the cable4 device in condition {condition.id!r}: select_exercise: {exc}"
        )
        raise protocol_error(protocol, where, reason) from None


def window_metrics(
    signals: dict[str, np.ndarray], start_s: float, end_s: float
) -> dict[str, Any] | None:
    """The metrics of one window of exercise time [start_s, end_s]; None if it has no samples."""
    t = signals["exercise_time_s"]
    mask = (t >= start_s - 1e-9) & (t <= end_s + 1e-9)
    if int(mask.sum()) < 2:
        return None
    idx = np.flatnonzero(mask)
    out: dict[str, Any] = {}
    for j in range(4):
        error = signals[JOINT_SIGNALS[j]][mask] - signals[JOINT_REF_SIGNALS[j]][mask]
        out[f"rmse_q{j + 1}_deg"] = math.degrees(math.sqrt(float(np.mean(error**2))))
    measured = np.stack([signals[n][mask] for n in TENSION_SIGNALS])
    commanded = np.stack([signals[n][mask] for n in TENSION_CMD_SIGNALS])
    out["max_tension_N"] = float(measured.max())
    out["min_tension_N"] = float(measured.min())
    out["max_tension_cmd_N"] = float(commanded.max())
    out["min_tension_cmd_N"] = float(commanded.min())
    before = idx[0] - 1
    for key, counter in _COUNTERS.items():
        c = signals[counter]
        out[key] = int(c[idx[-1]] - (c[before] if before >= 0 else 0.0))
    out["qp_solve_p99_us"] = float(np.percentile(signals["qp_solve_us"][mask], 99))
    try:
        # Filtered over the whole run, then windowed: no filter edge inside the run.
        smooth = np.stack(
            [mx.butter_lowpass(signals[n], LOG_HZ, NOISE_FILTER_HZ)[mask] for n in TENSION_SIGNALS]
        )
    except mx.MetricsError:
        out["tension_noise_rms_N"] = None
        out["max_tension_filtered_N"] = out["min_tension_filtered_N"] = None
    else:
        out["tension_noise_rms_N"] = float(np.sqrt(np.mean(np.square(measured - smooth))))
        out["max_tension_filtered_N"] = float(smooth.max())
        out["min_tension_filtered_N"] = float(smooth.min())
    return out


def filtered_noise_gain() -> float:
    """Standard deviation of unit white noise (at LOG_HZ) after the 10 Hz zero-phase filter."""
    impulse = np.zeros(2001)
    impulse[1000] = 1.0
    response = mx.butter_lowpass(impulse, LOG_HZ, NOISE_FILTER_HZ)
    return math.sqrt(float(response @ response))


def _nulls() -> dict[str, Any]:
    return {key: None for key in _METRIC_KEYS}


def _describe(window: ExerciseWindow) -> dict[str, Any]:
    return {
        "joint": window.joint,
        "printed_deg": list(window.printed_deg) if window.printed_deg else None,
        "played_deg": [window.start_deg, window.end_deg] if window.start_deg is not None else None,
        "window_s": [window.start_s, window.end_s],
    }


def _printed_refusal(device: Cable4, condition: Condition, window: ExerciseWindow) -> str:
    """Why the segment would have been refused with the paper's printed signs."""
    keep = ("repetitions", "stroke_s")
    common = {k: v for k, v in condition.exercise.items() if k in keep}
    try:
        device.validate_exercise({**common, "segment": window.label})
    except DeviceError as exc:
        return str(exc)
    return "admissible as printed too"


def _fmt(value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.3g}" if isinstance(value, float) else str(value)


def _deg_pair(pair: Any) -> str:
    if not pair:
        return "-"
    return f"{pair[0]:g} -> {pair[1]:g}"


ANALYSIS = Cable4Analysis()
