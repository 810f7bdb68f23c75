"""RAUPEX protocols: the active-mode (Table 4) and passive-mode (Table 5) tests of paper 001 sec. 4.

A condition is one (test, controller, participant). In the active test a participant's list of
exercises (``exercises`` in the protocol file, e.g. Ex_32, Ex_22, Ex_13 for operator A) runs
back to back in one condition, each with the participant's ``repetitions`` (the device's
``{"sequence": [...]}`` exercise); the metrics are given for the whole condition and for each
exercise (``metrics["exercises"]``, the rows of Table 4). In the passive test the participant
follows their own random sinusoid-like intention for ``repetitions`` movements.

Metrics (eq. 7, ``protocols.metrics``), over the exercise interval T_c (from start until the last
exercise or the intention is done), from the 200 Hz signals of the measurements the device's
controller sees: theta_O from the inclinometers, theta_R from the encoders, f_O the TIFS
quasi-interaction forces (normal component at each cuff):

* ``AE_1``, ``AE_2``: normalised square sum of the operator-robot error at shoulder and elbow;
* ``AE_k_static``, ``AE_k_beyond_static``, ``AE_k_cross``: the same sum of the deviation the arm's
  weight alone leaves in the cuffs (``static_cuff_deviation`` at each sample's posture), of the
  error beyond it, e - static sag: what movement adds (inertia, damping, the robot dragged by
  the impedance law, the filters' lag), and twice the sum of their product, all normalised as
  AE, so that the three add up to AE. The cross term is negative where movement takes the arm
  out of its sag (the robot leads and the arm's inertia lags it upwards) and positive where it
  deepens it. Absent in an active test whose wearer is not relaxed;
* ``IF_1``, ``IF_2``: square sum of the upper-arm / forearm cuff force normalised by the
  operator's shoulder / elbow angle in radians (SI; ``IF_*_deg`` with the angle in degrees, the
  other reading of the paper, see docs/metrics.md);
* ``peak_interaction_upper_N``, ``peak_interaction_lower_N``: largest |f_O| at each cuff;
* ``max_tracking_error_deg``: largest |theta_O - theta_R| over both joints;
* ``overshoot_pct``: active: the largest excursion of theta_R beyond a state's target in the
  direction of the move, in % of the move, within 0.3 s of the set point's arrival (moves of
  at least 5 deg; sec. 4.2 reports 2-5 %);
  passive: the largest excess of the robot's peak over the operator's peak in a movement, in %
  of the operator's peak;
* ``transition_peak_ratio_upper`` / ``_lower`` (active): largest |f_O| near transitions over
  the largest elsewhere. A transition is a joint leaving or reaching a limit point: the windows
  are where a joint's set point accelerates or brakes, widened by 0.1 s for the arm to settle in
  the cuffs; elsewhere the set points cruise or hold;
* ``transition_outside_peak_gap_upper_s`` / ``_lower_s`` (active): how long after the last sample of a
  transition window the largest force outside the windows comes [s], which tells a transient
  outlasting its window from a cruise or hold force (null if it comes before any window);
* ``interaction_torque_share_k`` (with ``peak_interaction_torque_k_Nm`` and
  ``peak_arm_moment_k_Nm``): the largest quasi-interaction torque J_c^T f_q over the largest
  moment the arm's own dynamics ask for (sec. 4.2 / 4.3's 12-16 % and 15-18 %);
* ``intention_error_rms_deg`` (passive): how closely the simulated wearer follows their own plan.

A run cut short by a safety trip is scored on the part before the trip (``partial_metrics``).
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np

from protocols import metrics as mx
from protocols.analysis import check_exercise_integers, check_variant
from protocols.report_util import figure, markdown_table, report_header, safety_trips_section, save
from protocols.schema import (
    BY_SPEED_ROW_ID,
    MAX_PARTICIPANT_REPETITIONS,
    MEAN_ROW_ID,
    Condition,
    protocol_error,
)
from protocols.schema import Protocol as ProtocolFile
from sim.control.raupex_dynamics import (
    CuffGeometry,
    cuff_interaction_torque_pair,
    cuff_joint_stiffness,
    static_cuff_deviation,
)
from sim.control.raupex_exercises import (
    COMPLEXITY_LEVELS,
    DEFAULT_EXERCISE_FILE,
    SPEED_LEVELS,
    ExerciseFileError,
    load_exercises,
)
from sim.devices.raupex import Raupex
from sim.devices.raupex_wearer import ArmDynamics
from sim.patient import PatientProfile

LOG_HZ = 200.0
TRANSITION_FOLLOW_S = 0.1
"""Added to each side of a transition window [s]: the decay time constant 1 / (zeta omega_n) of
the forearm's resonance in its cuff (4.1-4.8 Hz at a damping ratio of about 0.33 for operators
A-D, 2 I / c with the cuff's rotational damping c: 0.09-0.12 s), by which its transient has
fallen to 1/e. A window of one full period (0.25 s) would cover 63-71 % of a level-1 exercise,
and the comparison would then say little."""
MIN_MOVE_DEG = 5.0
OVERSHOOT_SETTLE_S = 0.3
"""Window after the set point's arrival in which an overshoot belongs to the move: several
periods of the 3-4.5 Hz tracking loop (raupex_mode.TrackingGains)."""
DURATION_MARGIN = 1.2
"""A run lasts the exercise's nominal duration times this, plus ``DURATION_TAIL_S``: the state
machine waits for the measured joints, so it may take longer than its ramps."""
DURATION_TAIL_S = 2.0

_CONTROLLER_MODE = {"fsm": "active", "impedance": "passive"}

# Paper 001 Table 4 (active mode): operator -> exercise -> (AE_1, IF_1, AE_2, IF_2), IF in 1e-3.
PAPER_TABLE_4: dict[str, dict[str, tuple[float, float, float, float]]] = {
    "A": {
        "Ex_32": (0.0229, 6.81, 0.0432, 3.18),
        "Ex_22": (0.0243, 6.72, 0.0441, 2.92),
        "Ex_13": (0.0235, 6.94, 0.0458, 3.02),
    },
    "B": {
        "Ex_12": (0.0212, 6.32, 0.0397, 2.83),
        "Ex_31": (0.0205, 6.17, 0.0411, 2.75),
        "Ex_41": (0.0201, 6.08, 0.0426, 3.06),
    },
    "C": {
        "Ex_23": (0.0219, 6.46, 0.0407, 3.11),
        "Ex_41": (0.0238, 6.58, 0.0415, 3.15),
        "Ex_33": (0.0225, 6.71, 0.0426, 2.89),
    },
    "D": {
        "Ex_41": (0.0259, 6.92, 0.0481, 3.21),
        "Ex_53": (0.0306, 7.16, 0.0492, 3.42),
        "Ex_22": (0.0272, 6.75, 0.0466, 3.04),
    },
}
# Paper 001 Table 5 (passive mode), all four in 1e-3: (AE_1, IF_1, AE_2, IF_2).
PAPER_TABLE_5: dict[str, tuple[float, float, float, float]] = {
    "A": (5.921, 9.632, 4.720, 9.169),
    "B": (5.667, 9.241, 4.513, 8.924),
    "C": (5.752, 9.458, 4.701, 9.127),
    "D": (6.132, 10.202, 4.945, 9.352),
}
PAPER_PEAK_INTERACTION_N = {"active": (7.75, 7.75 / 1.136), "passive": (4.75, 4.53)}
"""Sec. 4.2: 7.75 N at the upper arm, 13.6 % more than at the lower arm; sec. 4.3: 4.75 / 4.53 N."""

_LOGGED = (
    "theta_robot_shoulder_rad",
    "theta_robot_elbow_rad",
    "theta_wearer_shoulder_rad",
    "theta_wearer_elbow_rad",
    "theta_wearer_shoulder_true_rad",
    "theta_wearer_elbow_true_rad",
    "setpoint_shoulder_rad",
    "setpoint_elbow_rad",
    "setpoint_rate_shoulder_rad_s",
    "setpoint_rate_elbow_rad_s",
    "target_shoulder_rad",
    "target_elbow_rad",
    "intention_shoulder_rad",
    "intention_elbow_rad",
    "interaction_upper_n",
    "interaction_lower_n",
    "cuff_force_upper_n",
    "cuff_force_lower_n",
    "fsm_state",
    "repetition",
    "exercise_index",
    "exercise_finished",
    "exercise_time_s",
    "mode_active",
    "tau_cmd_shoulder_nm",
    "tau_cmd_elbow_nm",
)

# Why an ordering of the paper may fail in simulation (physics the report states with the check).
_WHY_NOT = {
    "speed_1": "The shoulder error is mostly the arm's static sag in the cuffs, which depends on "
    "posture, not speed: the forearm cuff, 0.4 m from the axis, couples the shoulder stiffly (about "
    "390 N m/rad). What movement adds beyond the sag grows with j, but the cross term, negative, "
    "grows faster: at the raised end of a move the robot's acceleration points down (braking on "
    "arrival, setting off on the way back), and the relaxed arm's inertia lags it there above the "
    "robot, out of its sag where the sag is largest. The set point's acceleration limit is the "
    "same at every level, so a faster level spends more of each move accelerating and braking",
    "speed_2": "The elbow error is dominated by the forearm's lag and ringing at the ramp's "
    "accelerations; without growth here those are smaller than the static sag and misalignment",
    "passive_1": "The static sag alone is smaller in passive mode: the impedance law adds its "
    "stiffness k_p / (1 - k_p) K to the cuffs' in holding the arm's weight (raupex_impedance.py), "
    "and the random movements dwell lower. The wearer-led movement adds what the state machine's "
    "holds do not: the impedance law drags the robot along only through a deviation, which "
    "follows the robot's acceleration, and a sinusoid-like movement decelerates at its peaks, "
    "where the arm's weight pulls hardest, so there the two add up. The cross term changes sign "
    "with the mode: the arm leads in passive mode and deepens its sag at the peaks, the robot "
    "leads in active mode and its braking lifts the arm out of it",
    "passive_2": "The elbow error is the forearm's static sag and misalignment in both modes",
}

_METRIC_KEYS = (
    "AE_1",
    "AE_2",
    "IF_1",
    "IF_2",
    "peak_interaction_upper_N",
    "peak_interaction_lower_N",
    "max_tracking_error_deg",
    "overshoot_pct",
)
_TORQUE_SHARE_KEYS = tuple(
    f"{name}_{k}{unit}"
    for k in (1, 2)
    for name, unit in (
        ("interaction_torque_share", ""),
        ("peak_interaction_torque", "_Nm"),
        ("peak_arm_moment", "_Nm"),
    )
)
PAPER_TORQUE_SHARE = {"active": (0.12, 0.16), "passive": (0.15, 0.18)}
"""Sec. 4.2 / 4.3: equivalent interaction torques as a share of the arm's musculoskeletal moments."""
_AE_SPLIT_KEYS = tuple(
    f"AE_{k}_{part}" for k in (1, 2) for part in ("static", "beyond_static", "cross")
)


_EXERCISE_INTEGERS = {
    "repetitions": (1, MAX_PARTICIPANT_REPETITIONS),
    "complexity": (min(COMPLEXITY_LEVELS), max(COMPLEXITY_LEVELS)),
    "speed": (min(SPEED_LEVELS), max(SPEED_LEVELS)),
}
"""A test exercise's counts and levels: whole numbers (``complexity = 2.0`` would name
``Ex_2.01``, an exercise no library has)."""


class RaupexAnalysis:
    """Protocol hooks of RAUPEX."""

    def validate(self, protocol: ProtocolFile) -> None:
        """Refuse, before anything runs, a variant (RAUPEX has none), a count or level that is
        not an integer, and a participant's exercise the device's library lacks.

        Every name in a participant's ``exercises`` must be in the device's exercise library
        (``DEFAULT_EXERCISE_FILE``). Checked here, at the name's own line: the condition's set-up
        command (which the runner validates with the device for every condition) carries the list
        as one sequence, and its refusal could only point at the test.

        Raises:
            ProtocolError: naming the file, line and field, e.g. ``participants[0].exercises[2]``.
        """
        check_variant(protocol, ())
        check_exercise_integers(protocol, _EXERCISE_INTEGERS)
        path = library_file(protocol)
        try:
            library = load_exercises(path)
        except ExerciseFileError as exc:
            raise protocol_error(protocol, ("protocol", "exercise_library"), str(exc)) from None
        for j, participant in enumerate(protocol.participants):
            if participant.exercises and not any(
                _reads_participant_exercises(c) and c.participant is participant
                for c in protocol.conditions
            ):
                # Every active test names its own exercise, so the list would be dropped.
                raise protocol_error(
                    protocol,
                    ("participants", j, "exercises"),
                    "expected no exercises list here: no test reads it (an active test plays "
                    "the participant's list only when its own exercise names none; remove "
                    "exercise.name from the test, or this list)",
                )
            for k, name in enumerate(participant.exercises):
                if name not in library.names:
                    expected = (
                        f"expected an exercise of the device's library "
                        f"({path.name}), one of {list(library.names)}, "
                        f"got {name!r}"
                    )
                    raise protocol_error(protocol, ("participants", j, "exercises", k), expected)

    def build_device(self, protocol: ProtocolFile, condition: Condition) -> Raupex:
        patient = condition.participant.profile if condition.participant else PatientProfile()
        return Raupex(
            patient,
            mode=_CONTROLLER_MODE[condition.controller],
            exercise_file=library_file(protocol),
        )

    def setup_commands(self, protocol: ProtocolFile, condition: Condition) -> list[dict[str, Any]]:
        exercise = dict(condition.exercise)
        participant = condition.participant
        if condition.test == "passive":
            exercise.setdefault("kind", "random")
        elif _reads_participant_exercises(condition):
            if participant is not None and participant.exercises:
                exercise["sequence"] = list(participant.exercises)
            elif not set(exercise) - _EX_OPTIONS:
                raise ValueError(
                    f"{condition.id}: an active test needs an exercise: exercise.name (e.g. "
                    '"Ex_31"), exercise.complexity with exercise.speed, exercise.sequence, or '
                    "the participant's exercises list"
                )
            # Otherwise a key the device does not know (a misspelt "name"): its check names it.
        exercise.setdefault("repetitions", condition.repetitions)
        commands: list[dict[str, Any]] = [{"op": "select_exercise", "exercise": exercise}]
        params = {k: v for k, v in protocol.settings.items() if k != "note"}
        if params:
            commands.append({"op": "set_params", "params": params})
        return commands

    def logged_signals(self, condition: Condition) -> tuple[str, ...]:
        return _LOGGED

    def duration_s(self, device: Any, condition: Condition) -> float:
        return float(device.planned_duration_s()) * DURATION_MARGIN + DURATION_TAIL_S

    # -- metrics ----------------------------------------------------------------------------------
    def metrics(
        self, condition: Condition, signals: dict[str, np.ndarray], device: Any
    ) -> dict[str, Any]:
        window = _exercise_window(signals)
        s = {k: v[window] for k, v in signals.items()}
        sag = _static_sag_rad(condition, s, device)
        if sag is not None:
            s["static_sag_shoulder_rad"], s["static_sag_elbow_rad"] = sag
        out = _indices(s)
        out |= _torque_share_or_none(s, device)
        out["completed"] = bool(np.any(signals["exercise_finished"] > 0.5))
        out["duration_s"] = float(np.sum(window) / LOG_HZ)
        if condition.test == "passive":
            out["overshoot_pct"] = _follower_overshoot_pct(s)
            plan = np.stack([s["intention_shoulder_rad"], s["intention_elbow_rad"]])
            body = np.stack([s["theta_wearer_shoulder_true_rad"], s["theta_wearer_elbow_true_rad"]])
            out["intention_error_rms_deg"] = float(
                math.degrees(float(np.sqrt(np.mean((plan - body) ** 2))))
            )
            return out
        plan = device.exercise_plan
        sequence = plan.sequence or ()
        out["overshoot_pct"] = _fsm_overshoot_pct(s)
        windows = _transition_windows(s, sequence)
        out["transition_peak_ratio_upper"] = _peak_ratio(s["interaction_upper_n"], windows)
        out["transition_peak_ratio_lower"] = _peak_ratio(s["interaction_lower_n"], windows)
        for cuff in ("upper", "lower"):
            out[f"transition_outside_peak_gap_{cuff}_s"] = _outside_peak_gap_s(
                s[f"interaction_{cuff}_n"], windows
            )
        rows = []
        for k, exercise in enumerate(sequence):
            part = s["exercise_index"] == k
            if not np.any(part):
                continue
            sub = {key: v[part] for key, v in s.items()}
            row: dict[str, Any] = {
                "exercise": exercise.name,
                "complexity": exercise.complexity,
                "speed_level": exercise.speed_level,
                **_indices(sub),
                **_torque_share_or_none(sub, device),
                "overshoot_pct": _fsm_overshoot_pct(sub),
                "speed_level_deg_s": math.degrees(exercise.joint_speed_rad_s),
                "peak_setpoint_speed_deg_s": _peak_setpoint_speed_deg_s(sub),
            }
            w = windows[part]
            row["transition_peak_ratio_upper"] = _peak_ratio(sub["interaction_upper_n"], w)
            row["transition_peak_ratio_lower"] = _peak_ratio(sub["interaction_lower_n"], w)
            rows.append(row)
        out["exercises"] = rows
        return out

    def partial_metrics(
        self, condition: Condition, signals: dict[str, np.ndarray], device: Any
    ) -> dict[str, Any]:
        """Metrics of a run cut short by a safety trip; null where the part is too short."""
        try:
            return self.metrics(condition, signals, device)
        except (mx.MetricsError, ValueError, IndexError) as exc:
            return {**{key: None for key in _METRIC_KEYS}, "error": str(exc)}

    def aggregate(self, protocol: ProtocolFile, results: list[Any]) -> list[dict[str, Any]]:
        """Per test: AE and IF by speed level over every exercise run, and mode means."""
        rows: list[dict[str, Any]] = []
        by_speed: dict[int, list[dict[str, Any]]] = {}
        for r in results:
            for row in r.metrics.get("exercises") or []:
                by_speed.setdefault(row["speed_level"], []).append(row)
        if by_speed:
            summary = {
                f"speed_{j}": {
                    key: _mean([row.get(key) for row in runs])
                    for key in ("AE_1", "AE_2", "IF_1", "IF_2")
                }
                | {key: _mean_of_every([row.get(key) for row in runs]) for key in _AE_SPLIT_KEYS}
                | {"n_runs": len(runs)}
                for j, runs in sorted(by_speed.items())
            }
            rows.append(
                {
                    "id": f"active/fsm/{BY_SPEED_ROW_ID}",
                    "test": "active",
                    "controller": "fsm",
                    "participant": None,
                    "metrics": summary,
                }
            )
        for test, controller in (("active", "fsm"), ("passive", "impedance")):
            runs = [r.metrics for r in results if r.condition.test == test]
            if runs:
                rows.append(
                    {
                        "id": f"{test}/{controller}/{MEAN_ROW_ID}",
                        "test": test,
                        "controller": controller,
                        "participant": None,
                        "metrics": {key: _mean([m.get(key) for m in runs]) for key in _METRIC_KEYS}
                        | {
                            key: _mean_of_every([m.get(key) for m in runs])
                            for key in _AE_SPLIT_KEYS
                        },
                    }
                )
        return rows

    # -- report -----------------------------------------------------------------------------------
    def write_report(
        self, protocol: ProtocolFile, results: list[Any], document: dict[str, Any], out: Path
    ) -> None:
        lines = report_header(protocol, results)
        if protocol.exercise_library is not None:
            lines += [
                f"Exercise library: `{protocol.exercise_library}` (the protocol's own, in place "
                f"of the shipped {DEFAULT_EXERCISE_FILE.name}).",
                "",
            ]
        checks: list[tuple[str, bool | None, str]] = []
        lines += safety_trips_section(
            results,
            "A tripped condition is scored on the part before the trip. See the discussion below.",
        )
        active = [r for r in results if r.condition.test == "active"]
        passive = [r for r in results if r.condition.test == "passive"]
        if active:
            lines += _table_4_section(active, out, checks)
        if passive:
            lines += _table_5_section(passive, active, out, checks)
        lines += _torque_share_section(active + passive)
        lines += _differences_section(active, passive, library_file(protocol))
        lines += ["## What must hold", ""]
        lines += markdown_table(
            ["check", "result", "evidence"],
            [
                [name, "n/a" if ok is None else ("holds" if ok else "does NOT hold"), why]
                for name, ok, why in checks
            ],
        )
        lines += [
            "",
            "Metric definitions: protocols/raupex_analysis.py and docs/metrics.md. Recording: "
            "recording.mcap (one topic pair per condition).",
        ]
        (out / "report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")


def library_file(protocol: ProtocolFile) -> Path:
    """The exercise library a protocol plays: its ``exercise_library`` or the shipped one."""
    return protocol.exercise_library or DEFAULT_EXERCISE_FILE


_EX_OPTIONS = {"repetitions", "relaxed", "kind"}
"""Keys of an active exercise that do not choose it."""


def _reads_participant_exercises(condition: Condition) -> bool:
    """An active condition whose test names no exercise plays its participant's list."""
    named = {"name", "sequence", "complexity"} & set(condition.exercise)
    return condition.test == "active" and not named


# -- metric helpers ------------------------------------------------------------------------------
def _exercise_window(signals: dict[str, np.ndarray]) -> np.ndarray:
    """Samples of T_c: running (exercise time advancing) and not yet finished."""
    t = signals["exercise_time_s"]
    done = signals["exercise_finished"] > 0.5
    running = np.concatenate([[False], np.diff(t) > 0.0])
    window = running & ~done
    if not np.any(window):
        raise mx.MetricsError("no sample of the exercise interval")
    return window


def _indices(s: dict[str, np.ndarray]) -> dict[str, Any]:
    th_o = (s["theta_wearer_shoulder_rad"], s["theta_wearer_elbow_rad"])
    th_r = (s["theta_robot_shoulder_rad"], s["theta_robot_elbow_rad"])
    force = (s["interaction_upper_n"], s["interaction_lower_n"])
    out: dict[str, Any] = {}
    sag = (s.get("static_sag_shoulder_rad"), s.get("static_sag_elbow_rad"))
    for k in range(2):
        out[f"AE_{k + 1}"] = _safe(mx.absolute_error, th_o[k], th_r[k])
        sag_k = sag[k]
        if sag_k is not None:
            # e = sag alone, and e - sag: absolute_error(theta_O, theta_O - e).
            out[f"AE_{k + 1}_static"] = _safe(mx.absolute_error, th_o[k], th_o[k] - sag_k)
            out[f"AE_{k + 1}_beyond_static"] = _safe(mx.absolute_error, th_o[k], th_r[k] + sag_k)
            out[f"AE_{k + 1}_cross"] = _sag_cross_term(th_o[k], th_o[k] - th_r[k], sag_k)
        out[f"IF_{k + 1}"] = _safe(mx.interaction_force_index, force[k], th_o[k])
        out[f"IF_{k + 1}_deg"] = _safe(mx.interaction_force_index, force[k], th_o[k], "deg")
    out["peak_interaction_upper_N"] = float(np.max(np.abs(force[0])))
    out["peak_interaction_lower_N"] = float(np.max(np.abs(force[1])))
    err = np.abs(np.stack(th_o) - np.stack(th_r))
    out["max_tracking_error_deg"] = float(math.degrees(float(np.max(err))))
    out["max_tracking_error_shoulder_deg"] = float(math.degrees(float(np.max(err[0]))))
    out["max_tracking_error_elbow_deg"] = float(math.degrees(float(np.max(err[1]))))
    return out


def _torque_share_or_none(s: dict[str, np.ndarray], device: Any) -> dict[str, float | None]:
    """:func:`_interaction_torque_share` of the device's wearer, or nulls for a part too short."""
    try:
        return _interaction_torque_share(s, device.wearer_model, device.cuff)
    except mx.MetricsError:
        return {key: None for key in _TORQUE_SHARE_KEYS}


def _interaction_torque_share(
    s: dict[str, np.ndarray], arm: ArmDynamics, cuff: CuffGeometry
) -> dict[str, float | None]:
    """Peak equivalent interaction torque over the peak moment of the arm, per joint.

    Sec. 4.2 and 4.3 state "the equivalent resulting interaction torques ... are from 12 % to
    16 % [active; 15 % to 18 % passive] of musculoskeletal moments of human arm" without a
    formula. Read here as: the TIFS quasi-interaction forces (normal components, what the sensors
    give) through the cuff Jacobian, tau_q = J_c^T f_q at the robot's elbow angle
    (:func:`~sim.control.raupex_dynamics.cuff_interaction_torque_pair`, no axial force), against
    the joint moments the arm's own dynamics ask for, M_O ddtheta_O + C_O dtheta_O + G_O at the
    wearer's true angles (:meth:`ArmDynamics.joint_torques`), the largest magnitude of each over
    the interval ("as discussed above" points at the peak forces). The angles are smoothed by
    the 10 Hz zero-phase low-pass of the analysis before they are differentiated twice, ten times
    the 1 Hz operating band of Table 2, so the forearm's ringing in its cuff (4.1-4.8 Hz,
    ``TRANSITION_FOLLOW_S``) stays in the moment.
    """
    fs = LOG_HZ
    theta = [mx.butter_lowpass(s[f"theta_wearer_{j}_true_rad"], fs) for j in ("shoulder", "elbow")]
    rate = [np.gradient(t, 1.0 / fs) for t in theta]
    accel = [np.gradient(w, 1.0 / fs) for w in rate]
    moment = arm.joint_torques(theta, rate, accel)
    interaction = np.array(
        [
            cuff_interaction_torque_pair(t2, fu, fl, 0.0, cuff)
            for t2, fu, fl in zip(
                s["theta_robot_elbow_rad"],
                s["interaction_upper_n"],
                s["interaction_lower_n"],
                strict=True,
            )
        ]
    ).reshape(-1, 2)
    out: dict[str, float | None] = {}
    for k in range(2):
        peak_q = float(np.max(np.abs(interaction[:, k])))
        peak_arm = float(np.max(np.abs(moment[k])))
        out[f"peak_interaction_torque_{k + 1}_Nm"] = peak_q
        out[f"peak_arm_moment_{k + 1}_Nm"] = peak_arm
        out[f"interaction_torque_share_{k + 1}"] = peak_q / peak_arm if peak_arm > 0.0 else None
    return out


def _sag_cross_term(theta_operator: np.ndarray, error: np.ndarray, sag: np.ndarray) -> float | None:
    """2 sum(sag (e - sag)) / sum(theta_O^2): what AE holds beyond its two parts (dimensionless).

    With e = sag + d, AE = static + beyond + this. Negative where the error beyond the sag,
    d, points against the sag (the arm above where its weight alone would leave it).

    Args:
        theta_operator: the operator's joint angle theta_O [rad], the normaliser of eq. 7.
        error: e = theta_O - theta_R [rad].
        sag: the static deviation the arm's weight leaves at each sample [rad].
    """
    norm = float(np.sum(theta_operator**2))
    if norm == 0.0:
        return None
    return float(2.0 * np.sum(sag * (error - sag)) / norm)


def _static_sag_rad(
    condition: Condition, s: dict[str, np.ndarray], device: Any
) -> tuple[np.ndarray, np.ndarray] | None:
    """The deviation theta_O - theta_R the arm's weight alone would leave at each sample [rad].

    :func:`~sim.control.raupex_dynamics.static_cuff_deviation` at the wearer's posture (the
    model's true angles), with the wearer's arm and the device's cuffs: in the active test the
    relaxed arm of a complete motor injury hangs in the cuffs of a robot holding its posture; in
    the passive test the impedance law holds it with k_p / (1 - k_p) K, the gains in force at
    the end of the run (a protocol sets them before the start). None for an active-test wearer
    who is not relaxed: the statics do not know their own effort.
    """
    passive = condition.test == "passive"
    relaxed = device.exercise_plan.relaxed or device.wearer.capacity == 0.0
    if not passive and not relaxed:
        return None
    holding = (0.0, 0.0)
    if passive:
        p = device.params
        kp = p["force_kp"]
        if kp >= 1.0:  # a pure virtual coupling: the robot carries none of the arm
            zero = np.zeros_like(s["theta_wearer_shoulder_true_rad"])
            return zero, zero.copy()
        r = kp / (1.0 - kp)
        holding = (r * p["k_shoulder_nm_rad"], r * p["k_elbow_nm_rad"])
    arm, cuff, k = device.wearer_model, device.cuff, device.spec.cuff_stiffness_n_m
    postures = zip(
        s["theta_wearer_shoulder_true_rad"], s["theta_wearer_elbow_true_rad"], strict=True
    )
    sag = [
        static_cuff_deviation(arm.gravity(t1, t2), cuff_joint_stiffness(t2, cuff, k), holding)
        for t1, t2 in postures
    ]
    both = np.array(sag, dtype=np.float64).reshape(-1, 2)
    return both[:, 0], both[:, 1]


def _safe(fn: Any, *args: Any) -> float | None:
    try:
        return float(fn(*args))
    except mx.MetricsError:
        return None


def _fsm_overshoot_pct(s: dict[str, np.ndarray]) -> float | None:
    """Largest overshoot of theta_R beyond a state target, in % of the move (>= 5 deg moves)."""
    best: float | None = None
    for joint in ("shoulder", "elbow"):
        target = s[f"target_{joint}_rad"]
        theta = s[f"theta_robot_{joint}_rad"]
        change = np.flatnonzero(np.diff(target) != 0.0) + 1
        bounds = np.concatenate([[0], change, [len(target)]])
        setpoint = s[f"setpoint_{joint}_rad"]
        settle = round(OVERSHOOT_SETTLE_S * LOG_HZ)
        for a, b in itertools.pairwise(bounds.tolist()):
            if a == 0:
                continue  # the move into the first target starts from wherever the arm was
            move = target[a] - target[a - 1]
            if abs(move) < math.radians(MIN_MOVE_DEG):
                continue
            # The step response of this move: until the set point has arrived, and the
            # settling time after it (later excursions are disturbances by the other joint).
            arrived = np.flatnonzero(np.abs(setpoint[a:b] - target[a]) < 1e-9)
            end = b if not len(arrived) else min(b, a + int(arrived[0]) + settle)
            excess = float(np.max(np.sign(move) * (theta[a:end] - target[a])))
            pct = max(0.0, excess) / abs(move) * 100.0
            best = pct if best is None else max(best, pct)
    return best


def _follower_overshoot_pct(s: dict[str, np.ndarray]) -> float | None:
    """Passive: the robot's peak beyond the operator's in each movement, in % of the operator's."""
    best: float | None = None
    reps = s["repetition"]
    for joint in ("shoulder", "elbow"):
        robot, wearer = s[f"theta_robot_{joint}_rad"], s[f"theta_wearer_{joint}_rad"]
        for rep in np.unique(reps):
            part = reps == rep
            peak = float(np.max(wearer[part]))
            if peak < math.radians(MIN_MOVE_DEG):
                continue
            pct = max(0.0, float(np.max(robot[part])) - peak) / peak * 100.0
            best = pct if best is None else max(best, pct)
    return best


def _transition_windows(s: dict[str, np.ndarray], sequence: Any) -> np.ndarray:
    """Boolean mask of the samples near a transition (see module docstring).

    A transition is where a joint's set point changes its rate: leaving a limit point and
    arriving at the next (sec. 3.3: "transitions are triggered by limit points on the desired
    trajectories"). In a two-joint state the joint with the shorter way arrives before the state
    ends, so the state machine's own state changes miss half of them. The ramp accelerates at
    +-a or not at all; samples with more than a quarter of it, widened by the arm's settling
    time in the cuffs, are the windows.
    """
    n = len(s["fsm_state"])
    if not len(sequence) or n < 3:
        return np.zeros(n, dtype=bool)
    a_max = max(e.joint_acceleration_rad_s2 for e in sequence)
    dt = 1.0 / LOG_HZ
    accelerating = np.zeros(n, dtype=bool)
    for joint in ("shoulder", "elbow"):
        rate = np.gradient(s[f"setpoint_{joint}_rad"], dt)
        accelerating |= np.abs(np.gradient(rate, dt)) > 0.25 * a_max
    half = round(TRANSITION_FOLLOW_S * LOG_HZ)
    kernel = np.ones(2 * half + 1)
    return np.convolve(accelerating.astype(float), kernel, mode="same") > 0.0


def _peak_setpoint_speed_deg_s(s: dict[str, np.ndarray]) -> float | None:
    """Fastest set-point speed [deg/s] of either joint: what the speed level delivered.

    Taken from the ramp's own rate, not from differencing the set point, which would read the
    re-synchronisation to the measured arm at an exercise's start as a speed.
    """
    rates = [np.abs(s[f"setpoint_rate_{joint}_rad_s"]) for joint in ("shoulder", "elbow")]
    if not len(rates[0]):
        return None
    return float(math.degrees(float(max(np.max(r) for r in rates))))


def _peak_ratio(force: np.ndarray, windows: np.ndarray) -> float | None:
    inside, outside = np.abs(force[windows]), np.abs(force[~windows])
    if not len(inside) or not len(outside) or float(np.max(outside)) == 0.0:
        return None
    return float(np.max(inside) / np.max(outside))


def _outside_peak_gap_s(force: np.ndarray, windows: np.ndarray) -> float | None:
    """Time [s] from the last sample of the transition window before the largest |force|
    outside the windows to that sample.

    Tells a transient that outlasts its window (a short gap) from a cruise or hold force. None
    if there is no window, or no sample outside one, or the largest force comes before any.
    """
    inside, outside = np.flatnonzero(windows), np.flatnonzero(~windows)
    if not len(inside) or not len(outside):
        return None
    peak = outside[int(np.argmax(np.abs(force[outside])))]
    before = inside[inside < peak]
    if not len(before):
        return None
    return float((peak - before[-1]) / LOG_HZ)


def _mean(values: list[Any]) -> float | None:
    numbers = [float(v) for v in values if isinstance(v, (int, float)) and math.isfinite(v)]
    return float(np.mean(numbers)) if numbers else None


# -- report helpers ------------------------------------------------------------------------------
def _mean_of_every(values: list[Any]) -> float | None:
    """The mean, or None unless every run has a value (a part of a split averaged over fewer
    runs than the whole would not compare with it)."""
    return None if not values or any(v is None for v in values) else _mean(values)


def _fmt(value: Any, scale: float = 1.0, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value * scale:.{digits}g}"


def _percent(share: Any) -> str:
    return "-" if share is None else f"{share * 100.0:.0f} %"


def _operator(participant: str | None) -> str:
    return (participant or "").split("-", 1)[0]


def _table_4_section(active: list[Any], out: Path, checks: list) -> list[str]:
    lines = [
        "## Active mode, finite-state machine (paper Table 4, Fig. 7-8)",
        "",
        "Each cell: simulated / paper. IF in 1e-3: simulated with theta in rad | in deg; the "
        "paper does not state its unit.",
        "",
    ]
    rows = []
    for r in active:
        pid = r.condition.participant.id if r.condition.participant else "-"
        paper_rows = PAPER_TABLE_4.get(pid, {})
        for row in r.metrics.get("exercises") or []:
            paper = paper_rows.get(row["exercise"])
            rows.append(
                [
                    pid,
                    row["exercise"],
                    f"{_fmt(row['AE_1'])} / {_fmt(paper[0]) if paper else '-'}",
                    f"{_fmt(row['IF_1'], 1e3)} \\| {_fmt(row['IF_1_deg'], 1e3)} / "
                    f"{_fmt(paper[1]) if paper else '-'}",
                    f"{_fmt(row['AE_2'])} / {_fmt(paper[2]) if paper else '-'}",
                    f"{_fmt(row['IF_2'], 1e3)} \\| {_fmt(row['IF_2_deg'], 1e3)} / "
                    f"{_fmt(paper[3]) if paper else '-'}",
                    f"{_fmt(row['peak_interaction_upper_N'])} / {_fmt(row['peak_interaction_lower_N'])}",
                    _fmt(row["max_tracking_error_deg"]),
                    _fmt(row["overshoot_pct"]),
                    f"{_fmt(row.get('peak_setpoint_speed_deg_s'))} / "
                    f"{_fmt(row.get('speed_level_deg_s'))}",
                ]
            )
    lines += markdown_table(
        [
            "operator",
            "exercise",
            "AE_1",
            "IF_1 (1e-3)",
            "AE_2",
            "IF_2 (1e-3)",
            "peak f upper / lower N",
            "max error deg",
            "overshoot %",
            "set-point speed reached / level deg/s",
        ],
        rows,
    )
    lines += [
        "",
        f"Paper, sec. 4.2: peak interaction {PAPER_PEAK_INTERACTION_N['active'][0]} N at the upper arm "
        "(13.6 % above the lower arm), overshoot 2-5 %, AE_1 < 30.6e-3, AE_2 < 49.2e-3.",
        "",
    ]
    # AE grows with the speed level j: same operator, same sequence, the three speeds.
    sweeps: dict[tuple[str, int], dict[int, dict[str, Any]]] = {}
    for r in active:
        pid = r.condition.participant.id if r.condition.participant else "-"
        for row in r.metrics.get("exercises") or []:
            sweeps.setdefault((pid, row["complexity"]), {})[row["speed_level"]] = row
    full = {key: v for key, v in sweeps.items() if len(v) == 3}
    for (pid, complexity), by_j in sorted(full.items()):
        for k in (1, 2):
            values = [by_j[j][f"AE_{k}"] for j in (1, 2, 3)]
            if any(v is None for v in values):
                continue
            grows = values[0] < values[1] < values[2]
            joint = "shoulder" if k == 1 else "elbow"
            evidence = "j = 1, 2, 3: " + ", ".join(_fmt(v) for v in values)
            evidence += _static_split_text([by_j[j] for j in (1, 2, 3)], k)
            if not grows:
                evidence += f". {_WHY_NOT[f'speed_{k}']}"
            checks.append(
                (
                    f"AE_{k} ({joint}) grows with speed level j (participant {pid}, Ex_{complexity}1..3)",
                    grows,
                    evidence,
                )
            )
    if not full:
        checks.append(
            (
                "AE grows with speed level j",
                None,
                "no participant ran one complexity at all three speeds",
            )
        )
    for cuff in ("upper", "lower"):
        ratios = [(r.condition.id, r.metrics.get(f"transition_peak_ratio_{cuff}")) for r in active]
        known = [(cid, v) for cid, v in ratios if v is not None]
        if known:
            holds = all(v > 1.0 for _, v in known)
            evidence = "peak in transition windows / peak outside: " + ", ".join(
                f"{cid.split('/')[-1]} {v:.2f}" for cid, v in known
            )
            if not holds:
                evidence += ". " + _outside_peak_text(active, cuff)
            checks.append(
                (
                    f"{cuff}-cuff interaction force peaks at state transitions (active)",
                    holds,
                    evidence,
                )
            )
    _plot_active(active, out)
    lines += ["![active mode](active_mode.png)", ""]
    return lines


def _outside_peak_text(active: list[Any], cuff: str) -> str:
    """Why a condition's largest force lies outside the transition windows, from its gap."""
    parts = []
    for r in active:
        ratio = r.metrics.get(f"transition_peak_ratio_{cuff}")
        gap = r.metrics.get(f"transition_outside_peak_gap_{cuff}_s")
        if ratio is None or ratio > 1.0 or gap is None:
            continue
        cause = (
            "a transient outlasting its window (the arm still ringing in the cuffs after the "
            f"window's {TRANSITION_FOLLOW_S:g} s; the tracking loop settles within "
            f"{OVERSHOOT_SETTLE_S:g} s)"
            if gap <= OVERSHOOT_SETTLE_S
            else "a cruise or hold force larger than the transients"
        )
        text = (
            f"{r.condition.id.split('/')[-1]}: the largest force outside comes {gap:.2f} s after "
            f"a window's end, {cause}"
        )
        trip = r.metrics.get("safety_trip")
        if trip and not r.metrics.get("completed"):
            duration = r.metrics.get("duration_s")
            text += (
                f"; its run ended {_fmt(duration)} s in with a safety trip ({trip}), so the "
                "transitions after that, the return to zero among them, are not in its windows"
            )
        parts.append(text)
    return "; ".join(parts) + " (see the recording)"


def _table_5_section(passive: list[Any], active: list[Any], out: Path, checks: list) -> list[str]:
    lines = [
        "## Passive mode, variable impedance (paper Table 5, Fig. 9-10)",
        "",
        "Each cell: simulated / paper, all in 1e-3 (IF simulated with theta in rad | in deg).",
        "",
    ]
    rows = []
    for r in passive:
        m = r.metrics
        pid = r.condition.participant.id if r.condition.participant else "-"
        paper = PAPER_TABLE_5.get(_operator(pid))
        rows.append(
            [
                pid,
                f"{_fmt(m.get('AE_1'), 1e3)} / {_fmt(paper[0]) if paper else '-'}",
                f"{_fmt(m.get('IF_1'), 1e3)} \\| {_fmt(m.get('IF_1_deg'), 1e3)} / {_fmt(paper[1]) if paper else '-'}",
                f"{_fmt(m.get('AE_2'), 1e3)} / {_fmt(paper[2]) if paper else '-'}",
                f"{_fmt(m.get('IF_2'), 1e3)} \\| {_fmt(m.get('IF_2_deg'), 1e3)} / {_fmt(paper[3]) if paper else '-'}",
                f"{_fmt(m.get('peak_interaction_upper_N'))} / {_fmt(m.get('peak_interaction_lower_N'))}",
                _fmt(m.get("max_tracking_error_deg")),
                _fmt(m.get("intention_error_rms_deg")),
            ]
        )
    lines += markdown_table(
        [
            "operator",
            "AE_1",
            "IF_1",
            "AE_2",
            "IF_2",
            "peak f upper / lower N",
            "max error deg",
            "wearer vs own plan, RMS deg",
        ],
        rows,
    )
    lines += [
        "",
        f"Paper, sec. 4.3: interaction force within about +-{PAPER_PEAK_INTERACTION_N['passive'][0]} N "
        f"(upper) and +-{PAPER_PEAK_INTERACTION_N['passive'][1]} N (lower).",
        "",
    ]
    if active:
        for k in (1, 2):
            a = _mean([r.metrics.get(f"AE_{k}") for r in active])
            p = _mean([r.metrics.get(f"AE_{k}") for r in passive])
            if a is None or p is None:
                continue
            holds = p < 0.5 * a
            paper_ratio = (
                PAPER_TABLE_5["A"][k * 2 - 2] * 1e-3 / PAPER_TABLE_4["A"]["Ex_32"][k * 2 - 2]
            )
            evidence = (
                f"passive {_fmt(p)} vs active {_fmt(a)} "
                f"(ratio {p / a:.2f}; paper {paper_ratio:.2f} for A)"
            )
            evidence += _static_split_ratio_text(passive, active, k)
            if not holds:
                evidence += f". {_WHY_NOT[f'passive_{k}']}"
            checks.append(
                (f"passive-mode AE_{k} well below active-mode AE_{k} (< 0.5 x)", holds, evidence)
            )
    else:
        checks.append(
            ("passive-mode AE well below active-mode AE", None, "no active run in this protocol")
        )
    _plot_passive(passive, out)
    lines += ["![passive mode](passive_mode.png)", ""]
    return lines


def _static_split_text(rows: list[dict[str, Any]], k: int) -> str:
    """``rows``' AE_k split into the cuffs' static sag, the error beyond it and their cross term."""
    static = [row.get(f"AE_{k}_static") for row in rows]
    beyond = [row.get(f"AE_{k}_beyond_static") for row in rows]
    cross = [row.get(f"AE_{k}_cross") for row in rows]
    if any(v is None for v in static + beyond + cross):
        return ""
    return (
        f"; the arm's static sag in the cuffs alone gives {', '.join(_fmt(v) for v in static)}, "
        f"the error beyond it {', '.join(_fmt(v) for v in beyond)}, "
        f"their cross term {', '.join(_fmt(v) for v in cross)}"
    )


def _static_split_ratio_text(passive: list[Any], active: list[Any], k: int) -> str:
    """The passive / active comparison of AE_k's three parts, as text."""
    parts = []
    for key, label in (
        (f"AE_{k}_static", "static sag alone"),
        (f"AE_{k}_beyond_static", "beyond it"),
        (f"AE_{k}_cross", "cross term"),
    ):
        p = _mean_of_every([r.metrics.get(key) for r in passive])
        a = _mean_of_every([r.metrics.get(key) for r in active])
        if p is None or a is None or a == 0.0:
            return ""
        # A ratio of two cross terms of opposite sign would say nothing.
        ratio = f" (ratio {p / a:.2f})" if p * a > 0.0 else ""
        parts.append(f"{label}: passive {_fmt(p)} vs active {_fmt(a)}{ratio}")
    return "; " + ", ".join(parts)


def _torque_share_section(results: list[Any]) -> list[str]:
    """Sec. 4.2 / 4.3's interaction torques as a share of the arm's moments, per condition."""
    rows = []
    for r in results:
        m = r.metrics
        low, high = PAPER_TORQUE_SHARE[r.condition.test]
        rows.append(
            [
                r.condition.test,
                r.condition.participant.id if r.condition.participant else "-",
                *(
                    f"{_fmt(m.get(f'peak_interaction_torque_{k}_Nm'))} / "
                    f"{_fmt(m.get(f'peak_arm_moment_{k}_Nm'))} = "
                    f"{_percent(m.get(f'interaction_torque_share_{k}'))}"
                    for k in (1, 2)
                ),
                f"{low * 100:.0f}-{high * 100:.0f} %",
            ]
        )
    if not rows:
        return []
    return [
        "## Interaction torques against the arm's moments (sec. 4.2, 4.3)",
        "",
        "The paper: the equivalent interaction torques are 12-16 % (active) and 15-18 % "
        "(passive) of the arm's musculoskeletal moments. Simulated: the largest quasi-"
        "interaction torque J_c^T f_q over the largest moment the arm's own dynamics ask for, "
        "M_O ddtheta_O + C_O dtheta_O + G_O (docs/metrics.md).",
        "",
        *markdown_table(
            [
                "test",
                "participant",
                "shoulder: peak N m / arm's peak N m",
                "elbow: peak N m / arm's peak N m",
                "paper",
            ],
            rows,
        ),
        "",
        "In active mode the quasi-interaction is what the relaxed arm's load model leaves of the "
        "cuff forces, its inertia lagging in the cuffs at the transitions. In passive mode it is "
        "the wearer's own effort, and the impedance law makes the wearer carry more than their "
        "arm: it passes on (1 - k_p) of the cuff torque and adds k_p K of the deviation, so a "
        "wearer accelerating arm and robot together at a feels about (M_O + M_R) / (1 - k_p) a, "
        "twice the arm's and the robot's inertia at the default k_p = 0.5 "
        "(raupex_impedance.py); docs/metrics.md gives the share measured at other k_p. Either "
        "the paper's device helps its wearers more than that (its inner force loop's gains and "
        "sign are not published) or its TIFS read only part of the force (sec. 3.1).",
        "",
    ]


def _shown_path(path: Path) -> str:
    """``path`` as the report names it: relative to the repository for the shipped library,
    as given otherwise (a lab's own file)."""
    root = DEFAULT_EXERCISE_FILE.parents[2]
    try:
        return str(path.resolve().relative_to(root))
    except ValueError:
        return str(path)


def _speed_levels_text(library_path: Path) -> str:
    """What the set-point ramp lets each speed level reach on the exercise library played."""
    library = load_exercises(library_path)
    levels = sorted({e.speed_level for e in library.exercises})
    one_level = [e for e in library.exercises if e.speed_level == levels[0]]
    n_moves = sum(len(e.move_distances_rad()) for e in one_level)
    accel = max(e.joint_acceleration_rad_s2 for e in library.exercises)
    needed, reached = [], []
    for j in levels:
        runs = [e for e in library.exercises if e.speed_level == j]
        v = runs[0].joint_speed_rad_s
        needed.append(f"{math.degrees(v * v / accel):.3g} deg at level {j}")
        count = sum(p >= v * (1.0 - 1e-9) for e in runs for p in e.move_peak_speeds_rad_s())
        reached.append(f"{count} reach level {j}")
    top = [e for e in library.exercises if e.speed_level == levels[-1]]
    means = [math.degrees(float(np.mean(e.move_peak_speeds_rad_s()))) for e in top]
    fastest = max(top, key=lambda e: max(e.move_peak_speeds_rad_s()))
    return (
        f"- **Speed levels**: the set point ramps with an acceleration limit "
        f"({math.degrees(accel):.0f} deg/s^2, {_shown_path(library_path)}), so a move reaches its "
        f"level's speed only if it is at least speed^2 / acceleration long: {', '.join(needed)}. "
        f"Of the library's {n_moves} moves {', '.join(reached)}; the top level peaks at "
        f"{min(means):.0f}-{max(means):.0f} deg/s on average over a sequence and at "
        f"{math.degrees(max(fastest.move_peak_speeds_rad_s())):.0f} deg/s at most "
        f"({fastest.name}; last column of the table: the fastest set point measured). Measured "
        "with a 0.2 s ramp instead (1350 deg/s^2 at level 3, enough for Ex_3j's 30 -> 90 deg "
        "move): operator A's Ex_33 tripped the 10 deg robot-wearer interrupt at the elbow "
        "(10.1 deg; the forearm lags in its cuff), so the fast level stays acceleration-limited "
        "and the table says what it delivered."
    )


def _differences_section(active: list[Any], passive: list[Any], library_path: Path) -> list[str]:
    return [
        "## Where and why the simulation differs from the paper",
        "",
        "The figures quoted in this section were measured on the shipped protocols "
        "(raupex_active.toml, raupex_passive.toml, operators A-D); this run's own are in the "
        "tables above.",
        "",
        "- **AE is an operator-robot error (eq. 7)**: in the simulation it comes from the arm's "
        "sag in the compliant cuffs (its weight on a 2000 N/m strap; `AE_k_static` in results.json "
        "is what the sag alone gives, `AE_k_beyond_static` what remains beyond it, `AE_k_cross` "
        "their cross term, and the three add up to AE), the arm "
        "lagging and ringing in them at every acceleration, in passive mode the deviation through "
        "which the impedance law drags the robot, the inclinometers' noise and filter lag, and the "
        "kinematic misalignment where a wearer's upper arm is longer than the 290 mm slider "
        "allows (operator "
        "D: 308 mm; the 18 mm offset turns his forearm against the link by up to about 6 deg in "
        "flexed postures). The paper's shoulder AE of about 0.02 corresponds to errors of 10-15 % "
        "of the angle, far more than cuff compliance gives; its hardware sources (strap slip, "
        "inclinometer mounting, backlash, manufacturing error named in its conclusion) are not "
        "modelled, so the simulated shoulder AE is one to two orders of magnitude smaller; the "
        "elbow, where the misalignment acts, comes closer. The inclinometers' accelerometers, "
        "which read the limb's linear acceleration as tilt, are not the source either: "
        "modelled, they raised passive AE more than active (assets/raupex/README.md, "
        "Sensors as the controllers see them).",
        "- **IF's unit**: eq. 7 divides a squared force by a squared angle. With theta in degrees "
        "the simulated IF is of the paper's 10^-3 order (passive shoulder about 8-18e-3 against "
        "the paper's 9-10e-3); in radians it is (180/pi)^2 = 3283 times larger. The degree "
        "reading is therefore the likelier one (docs/metrics.md); both columns are shown.",
        "- **Peak interaction forces** are 2-4 times the paper's 7.75 N (active) and 4.75 N "
        "(passive). The simulated TIFS signal is the cuff force minus a model of the relaxed "
        "arm's load; its residuals (the arm's lag in the cuffs, the 10 Hz acceleration estimate "
        "the model uses, misalignment) are what the paper calls the 'representative change', and "
        "the paper's belts measured only part of the force (sec. 3.1).",
        _speed_levels_text(library_path),
        "- **Transition windows**: a transition is a joint leaving or reaching a limit point "
        "(its set point accelerating or braking). Taken as the state machine's state changes "
        "instead, the upper-cuff check failed for operators A, B and D (ratios 1.02, 1.07, 0.88): "
        "in a two-joint state the joint with the shorter way arrives mid-state, and its braking "
        "peak then fell outside; the recording shows those peaks at the per-joint arrivals.",
        "- **Overshoot**: 2-5 % at the slowest speed as in sec. 4.2, about 10-13 % at the faster "
        "speeds: the tracking gains (3-4.5 Hz, damping 0.6-0.8, raupex_mode.TrackingGains) and "
        "the 600 deg/s^2 ramp are the model's estimates, not the paper's unpublished tuning.",
        "- **Interaction forces** are the TIFS quasi-interaction forces: the cuff force minus the "
        "modelled load of the relaxed arm (the controllers' signal). Their peaks at transitions come "
        "from the arm's inertia in the cuffs and from the 10 Hz acceleration estimate the load "
        "model uses lagging the set point's acceleration steps.",
        "- **Passive mode**: the simulated wearer is familiarised with the device (their "
        "feed-forward knows the inertia they drive through the impedance law, their feedback is "
        "their own arm's), but follows their own plan only loosely (last column of the passive "
        "table): the impedance law cancels part of the wearer's effort (k_p of it, "
        "raupex_impedance.py), so what they move is heavier than their arm and their delayed "
        "feedback is slow against it. The robot follows the wearer closely regardless, which is "
        "what AE measures.",
        "- **Safety trips** (listed above, if any) are reported, not tuned away. Operator D's "
        "upper arm exceeds the slider range, and the misalignment plus sag reaches the 10 deg "
        "robot-wearer interrupt in flexed states. In passive mode the impedance law cancels k_p of "
        "the wearer's braking effort too, so robot and arm coast past the plan near its peaks "
        "(the forearm flung by the decelerating upper arm) and can reach a soft joint limit.",
        "",
    ]


def _plot_active(active: list[Any], out: Path) -> None:
    # The paper's Fig. 7-8 show Ex_31; take the first run that has it, else the first run.
    chosen, part = active[0], None
    for r in active:
        for k, row in enumerate(r.metrics.get("exercises") or []):
            if row["exercise"] == "Ex_31":
                chosen, part = r, k
                break
        if part is not None:
            break
    s = chosen.signals
    mask = np.ones(len(s["t_s"]), dtype=bool) if part is None else s["exercise_index"] == part
    t = s["t_s"][mask]
    fig, axes = figure(2, 2, (13, 7))
    for col, joint, cuff in ((0, "shoulder", "upper"), (1, "elbow", "lower")):
        ax = axes[col]
        ax.plot(t, np.degrees(s[f"setpoint_{joint}_rad"][mask]), "k--", lw=0.8, label="set point")
        ax.plot(
            t, np.degrees(s[f"theta_robot_{joint}_rad"][mask]), lw=0.9, label="RAUPEX (encoder)"
        )
        ax.plot(
            t,
            np.degrees(s[f"theta_wearer_{joint}_rad"][mask]),
            lw=0.9,
            label="operator (inclinometer)",
        )
        ax.set_ylabel(f"{joint} angle [deg]")
        ax.set_title(f"{chosen.condition.id}: {joint} (cf. Fig. {7 + col})")
        ax.legend(fontsize=8)
        ax2 = axes[2 + col]
        ax2.plot(t, s[f"interaction_{cuff}_n"][mask], lw=0.8)
        ax2.set_ylabel(f"{cuff} cuff interaction [N]")
        ax2.set_xlabel("time [s]")
    save(fig, out / "active_mode.png")


def _plot_passive(passive: list[Any], out: Path) -> None:
    chosen = next(
        (
            r
            for r in passive
            if r.condition.participant and _operator(r.condition.participant.id) == "B"
        ),
        passive[0],
    )
    s = chosen.signals
    t = s["t_s"]
    fig, axes = figure(2, 2, (13, 7))
    for col, joint, cuff in ((0, "shoulder", "upper"), (1, "elbow", "lower")):
        ax = axes[col]
        ax.plot(t, np.degrees(s[f"intention_{joint}_rad"]), "k:", lw=0.8, label="operator's plan")
        ax.plot(
            t, np.degrees(s[f"theta_wearer_{joint}_rad"]), lw=0.9, label="operator (inclinometer)"
        )
        ax.plot(t, np.degrees(s[f"theta_robot_{joint}_rad"]), lw=0.9, label="RAUPEX (encoder)")
        ax.set_ylabel(f"{joint} angle [deg]")
        ax.set_title(f"{chosen.condition.id}: {joint} (cf. Fig. {9 + col})")
        ax.legend(fontsize=8)
        ax2 = axes[2 + col]
        ax2.plot(t, s[f"interaction_{cuff}_n"], lw=0.8)
        ax2.set_ylabel(f"{cuff} cuff interaction [N]")
        ax2.set_xlabel("time [s]")
    save(fig, out / "passive_mode.png")


ANALYSIS = RaupexAnalysis()
