"""Myoshirt protocols: the testbench (paper 000 II-E) and movement tracking (II-F), scored as II-G.

Signals are logged at 200 Hz and the measured angle and force are low-pass filtered at 10 Hz
(2nd-order Butterworth) before any metric, as the paper's analysis does. Metric definitions:
docs/metrics.md; the results layout: docs/protocols.md.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from protocols import metrics as mx
from protocols.analysis import check_exercise_integers, check_variant
from protocols.report_util import figure, markdown_table, report_header, safety_trips_section, save
from protocols.schema import Condition
from protocols.schema import Protocol as ProtocolFile
from sim.control.myoshirt import DEADBAND_N
from sim.devices.myoshirt import Myoshirt
from sim.devices.myoshirt_model import Plant
from sim.patient import MotorControl, PatientProfile

FILTER_HZ = 10.0
LOG_HZ = 200.0
REQUIRED_BANDWIDTH_HZ = 0.67
"""Minimum movement bandwidth for daily-life assistance (paper II-A)."""

PAPER_TABLE_I: dict[str, dict[str, float | None]] = {
    "DF": {
        "overshoot_pct": None,
        "rise_time_s": 0.63,
        "settling_time_s": 1.59,
        "rmse_N": 27.61,
        "sd_N": 9.38,
    },
    "DFF": {
        "overshoot_pct": None,
        "rise_time_s": 0.71,
        "settling_time_s": 1.44,
        "rmse_N": 32.75,
        "sd_N": 10.95,
    },
    "IF": {
        "overshoot_pct": 18.6,
        "rise_time_s": 0.27,
        "settling_time_s": 0.68,
        "rmse_N": 17.12,
        "sd_N": 0.99,
    },
}
PAPER_TESTBENCH_CUTOFF_HZ = {"DF": None, "DFF": None, "IF": 2.35}
PAPER_TRACKING_CUTOFF_HZ = {
    "DF": "0.63 (text) / 0.68 (Fig. 4)",
    "IF": "0.78 (text) / 0.82 (Fig. 4)",
}
PAPER_FIG5_MEDIANS: dict[str, dict[str, float | None]] = {
    "DF": {"pos_rmse_deg": 3.9, "pos_sparc": -4.3, "force_rmse_N": 10.4, "force_sparc": -6.6},
    "IF": {"pos_rmse_deg": 3.4, "pos_sparc": -4.1, "force_rmse_N": 3.4, "force_sparc": -4.5},
    "unpowered": {
        "pos_rmse_deg": 3.7,
        "pos_sparc": -4.2,
        "force_rmse_N": None,
        "force_sparc": None,
    },
}

# Why a check of the paper's orderings can fail in this simulation: the physical reason, printed
# under the table whenever that check does not hold (assets/myoshirt/README.md has the numbers).
WHY_NOT = {
    "IF rises faster than DF": (
        "DF applies each step as motor current at once: the spool's reflected inertia "
        "(about 15 kg at the cable) on the stiff testbench tendon reaches the new force within a "
        "quarter period of that resonance (tens of ms) and overshoots, while IF's rise is set by "
        "its outer force loop, designed a decade below the speed loop. DF's mean is slow only "
        "where stiction holds a step until DF's integral breaks it loose (see the medians)."
    ),
    "IF settles faster than DF": (
        "DF's force-source step reaches its level at once and rings out on the spool/tendon "
        "resonance within a few tenths of a second. IF settles as soon as it enters its 3 N "
        "deadband, where it is deactivated; anything that makes it overshoot past the band "
        "leaves it to come back through its outer loop's integral."
    ),
    "IF meets the 0.67 Hz bandwidth requirement": (
        "IF's force error on the wearer is mostly what its velocity feed-forward K_s theta_a dot "
        "leaves: any lag in the elevation rate, and the single K_s (the paper's one gain) against "
        "a posture-dependent ideal of 3.8-5.0. On the soft wearer (about 4 kN/m) the outer loop "
        "crosses over below 1 Hz and corrects little of it, so the force magnitude passes +3 dB "
        "early (assets/myoshirt/README.md, elevation rate)."
    ),
    "DF does not meet the 0.67 Hz requirement": (
        "DF's cut-off would have to lie below 0.67 Hz; see the Bode plot for where its magnitude crosses +3 dB."
    ),
    "DF position RMSE close to unpowered (within 1.5 deg or 40 %)": (
        "DF's force error pushes the arm: the Bowden friction, amplified by the capstan effect, "
        "flips sign with the direction of movement and holds the spool at reversals. The "
        "simulated person learns that push only as a viscous load (its least-squares fit, "
        "sim/patient.py) and corrects the rest with modest, delayed feedback; see the position "
        "cost of force errors above."
    ),
    "IF force RMSE well below DF (< 0.7 x)": "",
    "ramp RMSE IF < DF < DFF": "",
}

_METRIC_KEYS = {
    "step": ("overshoot_pct", "rise_time_s", "settling_time_s"),
    "ramp": ("rmse_N", "sd_N"),
    "sine": ("cutoff_hz",),
    "tracking": ("pos_rmse_deg", "pos_sparc", "force_rmse_N", "force_sparc"),
}

_LOGGED = (
    "force_ref_n",
    "force_meas_n",
    "theta_rad",
    "theta_ref_rad",
    "theta_meas_rad",
    "exercise_time_s",
)


PERIODS_RANGE = (1, 100)
"""The periods a step, sweep or force-sweep exercise may have (the device's range)."""


class MyoshirtAnalysis:
    """Protocol hooks of the Myoshirt."""

    def validate(self, protocol: ProtocolFile) -> None:
        """Refuse, before anything runs, a variant the Myoshirt lacks and a fractional count.

        The device takes ``periods`` as any number within 1..100 and plays its whole part
        (2.5 as 2), so a count is required to be an integer here, at its own line.

        Raises:
            ProtocolError: naming the file, line and field, e.g. ``tests[0].exercise.periods``.
        """
        check_variant(protocol, Myoshirt.variants)
        check_exercise_integers(protocol, {"periods": PERIODS_RANGE})

    def build_device(self, protocol: ProtocolFile, condition: Condition) -> Myoshirt:
        variant = protocol.variant or "wearable"
        patient = condition.participant.profile if condition.participant else PatientProfile()
        return Myoshirt(variant=variant, patient=patient, mode=condition.controller)

    def setup_commands(self, protocol: ProtocolFile, condition: Condition) -> list[dict[str, Any]]:
        commands: list[dict[str, Any]] = [
            {"op": "select_exercise", "exercise": dict(condition.exercise)}
        ]
        if protocol.settings:
            # Every setting goes to the device, which refuses an unknown name or a value out
            # of range (the check before running reports it at its line); passing only the
            # names known here would run a misspelt gain with the default in silence.
            commands.append({"op": "set_params", "params": dict(protocol.settings)})
        return commands

    def logged_signals(self, condition: Condition) -> tuple[str, ...]:
        return _LOGGED

    def duration_s(self, device: Any, condition: Condition) -> float:
        return float(device.reference.duration_s) + 0.5

    # -- metrics ------------------------------------------------------------------------------------
    def metrics(
        self, condition: Condition, signals: dict[str, np.ndarray], device: Any
    ) -> dict[str, Any]:
        t = signals["exercise_time_s"]
        ref = signals["force_ref_n"]
        measured = signals["force_meas_n"]
        if condition.test == "step":
            # Eq. 15 jumps to 15 N at the start tick, before the first logged sample: without
            # the state before the start (reference 0 N, tendon just taut at 0 N) that first
            # rising step is never detected and 9 of the 10 steps are scored.
            t, ref, measured = np.r_[0.0, t], np.r_[0.0, ref], np.r_[0.0, measured]
        force = mx.butter_lowpass(measured, LOG_HZ, FILTER_HZ)
        if condition.test == "step":
            # Settling is judged in a band no narrower than the controllers' 3 N deadband.
            pre_echo_s = mx.zero_phase_pre_echo_s(LOG_HZ, FILTER_HZ)
            s = mx.step_summary(
                t,
                ref,
                force,
                band_abs=DEADBAND_N,
                end_guard_s=pre_echo_s,
                start_guard_s=pre_echo_s,
            )
            return {
                "overshoot_pct": s["overshoot_pct_mean"],
                "rise_time_s": s["rise_time_s_mean"],
                "settling_time_s": s["settling_time_s_mean"],
                "overshoot_pct_sd": s["overshoot_pct_sd"],
                "rise_time_s_sd": s["rise_time_s_sd"],
                "settling_time_s_sd": s["settling_time_s_sd"],
                "rise_time_s_median": s["rise_time_s_median"],
                "settling_time_s_median": s["settling_time_s_median"],
                "n_steps": s["n_steps"],
            }
        if condition.test == "ramp":
            window = t <= device.reference.duration_s
            rmse_n, sd_n = mx.ramp_metrics(ref[window], force[window])
            return {"rmse_N": rmse_n, "sd_N": sd_n}
        if condition.test == "sine":
            points = self._bode(t, ref, force, device)
            found = mx.find_cutoff(
                [p.freq_hz for p in points], [p.gain_db for p in points], -3.0, "below"
            )
            return {
                "cutoff_hz": found.freq_hz,
                "cutoff_status": found.status,
                "bode": [_point(p) for p in points],
            }
        if condition.test == "tracking":
            return self._tracking(t, signals, ref, force, device, condition)
        raise ValueError(f"myoshirt has no test {condition.test!r}")

    def partial_metrics(
        self, condition: Condition, signals: dict[str, np.ndarray], device: Any
    ) -> dict[str, Any]:
        """Metrics of a run cut short by a safety trip; null where the part is too short."""
        try:
            return self.metrics(condition, signals, device)
        except mx.MetricsError as exc:
            return {**{key: None for key in _METRIC_KEYS[condition.test]}, "error": str(exc)}

    @staticmethod
    def _bode(
        t: np.ndarray, ref: np.ndarray, measured: np.ndarray, device: Any
    ) -> list[mx.BodePoint]:
        # The first period after each change of frequency is a transient; it is left out
        # when the segment has at least three periods.
        segments = []
        for seg in device.reference.segments:
            period = 1.0 / seg.frequency_hz
            n_periods = round((seg.end_s - seg.start_s) / period)
            start = seg.start_s + (period if n_periods >= 3 else 0.0)
            segments.append((seg.frequency_hz, start, seg.end_s))
        return mx.sweep_gains(t, ref, measured, segments)

    def _tracking(
        self,
        t: np.ndarray,
        signals: dict[str, np.ndarray],
        ref: np.ndarray,
        force: np.ndarray,
        device: Any,
        condition: Condition,
    ) -> dict[str, Any]:
        segments = device.reference.segments
        window = (t >= segments[0].start_s) & (t <= segments[-1].end_s)
        theta = mx.butter_lowpass(signals["theta_meas_rad"], LOG_HZ, FILTER_HZ)
        theta_ref = signals["theta_ref_rad"]
        out: dict[str, Any] = {
            "pos_rmse_deg": math.degrees(mx.rmse(theta_ref[window], theta[window])),
            "pos_sparc": _segment_sparc(t, theta, segments),
            "force_rmse_N": None,
            "force_sparc": None,
        }
        if condition.controller != "unpowered":
            out["force_rmse_N"] = mx.rmse(ref[window], force[window])
            out["force_sparc"] = _segment_sparc(t, force, segments)
            out["bode"] = [_point(p) for p in self._bode(t, ref, force, device)]
        return out

    def aggregate(self, protocol: ProtocolFile, results: list[Any]) -> list[dict[str, Any]]:
        """Per controller over all participants: the inverted +3 dB cut-off (paper III-B)."""
        rows = []
        by_controller: dict[str, list[list[dict[str, float]]]] = {}
        for r in results:
            if r.condition.test == "tracking" and "bode" in r.metrics:
                by_controller.setdefault(r.condition.controller, []).append(r.metrics["bode"])
        for controller, bodes in by_controller.items():
            freqs = [p["freq_hz"] for p in bodes[0]]
            median_db = [
                float(np.median([b[i]["gain_db"] for b in bodes])) for i in range(len(freqs))
            ]
            rows.append(
                {
                    "id": f"tracking/{controller}",
                    "test": "tracking",
                    "controller": controller,
                    "participant": None,
                    "metrics": {
                        "cutoff_hz": (
                            found := mx.find_cutoff(freqs, median_db, 3.0, "above")
                        ).freq_hz,
                        "cutoff_status": found.status,
                        "bode_median": [
                            {"freq_hz": f, "gain_db": g}
                            for f, g in zip(freqs, median_db, strict=True)
                        ],
                    },
                }
            )
        return rows

    # -- report -------------------------------------------------------------------------------------
    def write_report(
        self, protocol: ProtocolFile, results: list[Any], document: dict[str, Any], out: Path
    ) -> None:
        lines = report_header(protocol, results)
        tests = {r.condition.test for r in results}
        checks: list[tuple[str, bool | None]] = []
        by = {
            (c["test"], c["controller"], c["participant"]): c["metrics"]
            for c in document["conditions"]
        }
        lines += safety_trips_section(
            results,
            "A tripped condition is scored on the part before the trip; a step the trip cut "
            "short counts with the overshoot and rise it reached.",
        )
        if tests & {"step", "ramp", "sine"}:
            lines += self._testbench_section(results, by, out, checks)
        if "tracking" in tests:
            lines += self._tracking_section(results, document, by, out, checks)
        lines += ["## What must hold", ""]
        lines += markdown_table(
            ["check", "result"],
            [
                [name, "n/a" if ok is None else ("holds" if ok else "does NOT hold")]
                for name, ok in checks
            ],
        )
        failed = [name for name, ok in checks if ok is False and WHY_NOT.get(name)]
        if failed:
            lines += ["", "### Why these do not hold here", ""]
            lines += [f"- **{name}**: {WHY_NOT[name]}" for name in failed]
        lines += [
            "",
            "Metric definitions: docs/metrics.md. Recording: recording.mcap (one topic pair per condition).",
        ]
        (out / "report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")

    def _testbench_section(
        self, results: list[Any], by: dict, out: Path, checks: list
    ) -> list[str]:
        lines = ["## Testbench: force tracking (paper Table I, Fig. 3)", ""]
        rows = []
        for controller in ("DF", "DFF", "IF"):
            step = by.get(("step", controller, None), {})
            ramp = by.get(("ramp", controller, None), {})
            sine = by.get(("sine", controller, None), {})
            paper = PAPER_TABLE_I[controller]
            rows.append(
                [
                    controller,
                    _pair(step.get("overshoot_pct"), paper["overshoot_pct"]),
                    _pair(step.get("rise_time_s"), paper["rise_time_s"]),
                    _pair(step.get("settling_time_s"), paper["settling_time_s"]),
                    _pair(ramp.get("rmse_N"), paper["rmse_N"]),
                    _pair(ramp.get("sd_N"), paper["sd_N"]),
                    _pair(
                        sine.get("cutoff_hz"),
                        PAPER_TESTBENCH_CUTOFF_HZ[controller],
                        none_text="not reached",
                    ),
                ]
            )
        lines += [
            "Each cell: simulated / paper (mean over rising steps for the step response).",
            "",
        ]
        lines += markdown_table(
            [
                "controller",
                "overshoot %",
                "rise time s",
                "settling time s",
                "ramp RMSE N",
                "ramp SD N",
                "-3 dB cut-off Hz",
            ],
            rows,
        )
        ramp = {c: by.get(("ramp", c, None), {}).get("rmse_N") for c in ("DF", "DFF", "IF")}
        if all(v is not None for v in ramp.values()):
            checks.append(("ramp RMSE IF < DF < DFF", ramp["IF"] < ramp["DF"] < ramp["DFF"]))
        step_df, step_if = by.get(("step", "DF", None), {}), by.get(("step", "IF", None), {})
        for key, label in (("rise_time_s", "rises"), ("settling_time_s", "settles")):
            a, b = step_if.get(key), step_df.get(key)
            if a is not None and b is not None:
                checks.append((f"IF {label} faster than DF", bool(a < b)))
        medians = [
            f"{c} rise {_fmt(m.get('rise_time_s_median'))} s, settling "
            f"{_fmt(m.get('settling_time_s_median'))} s"
            for c, m in (("DF", step_df), ("IF", step_if))
            if m
        ]
        if medians:
            lines += [
                "",
                "Medians over the steps (the table gives means, as Table I does): "
                + "; ".join(medians)
                + ". Where a mean and its median differ a lot, a few steps carry the mean: DF's "
                "first, smallest step is held by stiction until its integral breaks it loose, and "
                "the paper's DF rise time, with a standard deviation above its mean, has the same "
                "shape.",
            ]
        fig, axes = figure(3, 1, (10, 9))
        for ax, test in zip(axes, ("step", "ramp", "sine"), strict=True):
            for r in results:
                if r.condition.test != test:
                    continue
                s = r.signals
                ax.plot(
                    s["exercise_time_s"], s["force_meas_n"], lw=0.8, label=r.condition.controller
                )
                ref_t, ref_f = s["exercise_time_s"], s["force_ref_n"]
            if any(r.condition.test == test for r in results):
                ax.plot(ref_t, ref_f, "k--", lw=0.8, label="reference")
            ax.set_title(f"{test} response (testbench)")
            ax.set_xlabel("time [s]")
            ax.set_ylabel("force [N]")
            if ax.get_lines():
                ax.legend(loc="upper right", fontsize=8)
        save(fig, out / "testbench_responses.png")
        lines += ["", "![testbench responses](testbench_responses.png)", ""]
        lines += [
            "Where the simulated values differ from the paper: the simulated plant's friction, inertia and",
            "stiffness are data-sheet class values and stated estimates (assets/myoshirt/README.md), not the",
            "identified hardware, and the gains follow a stated design rule rather than the paper's unpublished",
            "tuning; the comparison is of orderings and magnitudes, not of digits.",
            "",
        ]
        return lines

    def _tracking_section(
        self, results: list[Any], document: dict, by: dict, out: Path, checks: list
    ) -> list[str]:
        lines = ["## Movement tracking (paper Fig. 4 and Fig. 5)", ""]
        controllers = [
            c
            for c in ("DF", "IF", "unpowered")
            if any(r.condition.controller == c for r in results if r.condition.test == "tracking")
        ]
        medians: dict[str, dict[str, float | None]] = {}
        for controller in controllers:
            rows = [
                r.metrics
                for r in results
                if r.condition.test == "tracking" and r.condition.controller == controller
            ]
            medians[controller] = participant_medians(rows, TRACKING_MEDIAN_KEYS)
        table = []
        for controller in controllers:
            paper = PAPER_FIG5_MEDIANS[controller]
            table.append(
                [controller]
                + [
                    _pair(medians[controller][k], paper[k])
                    for k in ("pos_rmse_deg", "pos_sparc", "force_rmse_N", "force_sparc")
                ]
            )
        lines += ["Medians over participants, simulated / paper:", ""]
        lines += markdown_table(
            ["controller", "position RMSE deg", "position SPARC", "force RMSE N", "force SPARC"],
            table,
        )
        if "unpowered" in medians:
            lines += ["", *_displacement_lines(medians), "", *_tracking_difference_lines(medians)]
        cut = {
            c["controller"]: (c["metrics"]["cutoff_hz"], c["metrics"].get("cutoff_status"))
            for c in document["conditions"]
            if c["test"] == "tracking" and c["participant"] is None
        }
        lines += [
            "",
            "Inverted +3 dB cut-off of the force transfer over participants (paper III-B):",
            "",
        ]
        lines += markdown_table(
            ["controller", "simulated Hz", "paper Hz", f"meets {REQUIRED_BANDWIDTH_HZ} Hz"],
            [
                [
                    c,
                    _cutoff_text(*cut[c]),
                    PAPER_TRACKING_CUTOFF_HZ.get(c, "-"),
                    _meets(*cut[c]),
                ]
                for c in ("DF", "IF")
                if c in cut
            ],
        )
        if "IF" in cut:
            checks.append(
                (
                    f"IF meets the {REQUIRED_BANDWIDTH_HZ} Hz bandwidth requirement",
                    _meets_bool(*cut["IF"]),
                )
            )
        if "DF" in cut:
            checks.append(
                (
                    f"DF does not meet the {REQUIRED_BANDWIDTH_HZ} Hz requirement",
                    not _meets_bool(*cut["DF"]),
                )
            )
        # The checks compare two controllers over the participants both ran (a run with
        # --only may have left some out), so that neither median is over other people.
        if_force, df_force = paired_medians(results, "IF", "DF", "force_rmse_N")
        if if_force is not None and df_force:
            checks.append(("IF force RMSE well below DF (< 0.7 x)", if_force < 0.7 * df_force))
        if "unpowered" in medians:
            for c in ("DF", "IF"):
                value, base = paired_medians(results, c, "unpowered", "pos_rmse_deg")
                # None when the controller's runs were cut short by a safety trip.
                if base and value is not None:
                    checks.append(
                        (
                            f"{c} position RMSE close to unpowered (within 1.5 deg or 40 %)",
                            abs(value - base) <= max(1.5, 0.4 * base),
                        )
                    )
        fig, axes = figure(1, 1, (8, 5))
        ax = axes[0]
        for c in document["conditions"]:
            if c["test"] == "tracking" and c["participant"] is None:
                pts = c["metrics"]["bode_median"]
                ax.semilogx(
                    [p["freq_hz"] for p in pts],
                    [p["gain_db"] for p in pts],
                    "-o",
                    label=f"{c['controller']} median",
                )
        for r in results:
            if r.condition.test == "tracking" and "bode" in r.metrics:
                pts = r.metrics["bode"]
                ax.semilogx(
                    [p["freq_hz"] for p in pts],
                    [p["gain_db"] for p in pts],
                    ".",
                    alpha=0.4,
                    color="C0" if r.condition.controller == "DF" else "C1",
                )
        ax.axhline(3.0, color="k", ls="--", lw=0.8)
        ax.axvline(REQUIRED_BANDWIDTH_HZ, color="r", ls=":", lw=0.8)
        ax.set_xlabel("movement frequency [Hz]")
        ax.set_ylabel("force magnitude F_a / F_ga [dB]")
        ax.set_title("Bode magnitude of the assistive force (cf. paper Fig. 4)")
        ax.legend()
        save(fig, out / "tracking_bode.png")
        fig, axes = figure(1, 4, (14, 4))
        for ax, key, label in zip(
            axes,
            ("pos_rmse_deg", "pos_sparc", "force_rmse_N", "force_sparc"),
            ("position RMSE [deg]", "position SPARC", "force RMSE [N]", "force SPARC"),
            strict=True,
        ):
            data, names = [], []
            for controller in controllers:
                values = [
                    r.metrics[key]
                    for r in results
                    if r.condition.test == "tracking"
                    and r.condition.controller == controller
                    and r.metrics.get(key) is not None
                ]
                if values:
                    data.append(values)
                    names.append(controller)
            if data:
                ax.boxplot(data, tick_labels=names)
            ax.set_title(label)
        save(fig, out / "tracking_metrics.png")
        lines += [
            "",
            "![Bode](tracking_bode.png)",
            "",
            "![Fig. 5 metrics](tracking_metrics.png)",
            "",
        ]
        return lines


def _segment_sparc(t: np.ndarray, x: np.ndarray, segments: Any) -> float:
    """Mean SPARC over the frequencies of a sweep.

    SPARC measures the smoothness of one movement; a record that strings ten frequencies
    together has a speed spectrum spread over all of them, which says little about any one
    movement. Each frequency's periods are scored on their own and the scores averaged, so the
    value describes the movements the participant made (the paper does not say how it pooled).
    """
    scores = []
    for seg in segments:
        part = (t >= seg.start_s) & (t <= seg.end_s)
        if np.count_nonzero(part) >= 16:
            scores.append(mx.sparc_of_signal(x[part], LOG_HZ))
    return float(np.mean(scores)) if scores else math.nan


def _point(p: mx.BodePoint) -> dict[str, float]:
    return {"freq_hz": p.freq_hz, "gain_db": p.gain_db, "phase_rad": p.phase_rad}


def _fmt(value: Any, none_text: str = "-") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return none_text
    return f"{value:.3g}" if isinstance(value, float) else str(value)


def _pair(sim: Any, paper: Any, none_text: str = "-") -> str:
    return f"{_fmt(sim, none_text)} / {_fmt(paper, none_text)}"


def excess_deg_per_newton(
    pos_rmse_deg: float | None, unpowered_deg: float | None, force_rmse_n: float | None
) -> float | None:
    """Position error a controller adds over unpowered, per newton of its force error [deg/N].

    The added error is taken in quadrature (independent sources add as variances):
    sqrt(max(0, pos^2 - unpowered^2)) / force RMSE. None where an input is missing or the force
    error is zero.
    """
    if pos_rmse_deg is None or unpowered_deg is None or not force_rmse_n:
        return None
    return math.sqrt(max(0.0, pos_rmse_deg**2 - unpowered_deg**2)) / force_rmse_n


def _displacement_lines(medians: dict[str, dict[str, float | None]]) -> list[str]:
    """How much each controller's force error costs in position, simulated against the paper."""
    base = medians["unpowered"]["pos_rmse_deg"]
    paper_base = PAPER_FIG5_MEDIANS["unpowered"]["pos_rmse_deg"]
    parts = []
    for c in ("DF", "IF"):
        if c not in medians:
            continue
        sim = excess_deg_per_newton(medians[c]["pos_rmse_deg"], base, medians[c]["force_rmse_N"])
        paper = PAPER_FIG5_MEDIANS[c]
        ref = excess_deg_per_newton(paper["pos_rmse_deg"], paper_base, paper["force_rmse_N"])
        parts.append(f"{c} {_fmt(sim)} / {_fmt(ref)}")
    if not parts:
        return []
    return [
        "Position cost of force errors (median position RMSE added over unpowered, in "
        "quadrature, per newton of median force RMSE), simulated / paper [deg/N]: "
        + ", ".join(parts)
        + "."
    ]


TRACKING_MEDIAN_KEYS = ("pos_rmse_deg", "pos_sparc", "force_rmse_N", "force_sparc")
"""The Fig. 5 metrics whose medians over participants the report compares with the paper's."""


def paired_medians(
    results: list[Any], first: str, second: str, key: str
) -> tuple[float | None, float | None]:
    """Medians of ``key`` for two controllers' tracking runs over the participants both have.

    None for a controller without the metric on any common participant.
    """

    def by_participant(controller: str) -> dict[str, float]:
        return {
            r.condition.participant.id: float(r.metrics[key])
            for r in results
            if r.condition.test == "tracking"
            and r.condition.controller == controller
            and r.condition.participant is not None
            and r.metrics.get(key) is not None
        }

    a, b = by_participant(first), by_participant(second)
    common = sorted(a.keys() & b.keys())
    if not common:
        return None, None
    return float(np.median([a[p] for p in common])), float(np.median([b[p] for p in common]))


def participant_medians(
    rows: list[dict[str, Any]], keys: tuple[str, ...]
) -> dict[str, float | None]:
    """Each metric's median over the participants' runs that have it; None where none has.

    A run cut short by a safety trip is scored on its part before the trip, where a metric may
    not be computable (None): the median is then over the other participants.
    """
    medians: dict[str, float | None] = {}
    for key in keys:
        values = [float(m[key]) for m in rows if m.get(key) is not None]
        medians[key] = float(np.median(values)) if values else None
    return medians


def _tracking_difference_lines(medians: dict[str, dict[str, float | None]]) -> list[str]:
    """Why the simulated Fig. 5 medians differ from the paper's, with this run's numbers."""
    unpowered = medians["unpowered"]["pos_rmse_deg"]
    paper_unpowered = PAPER_FIG5_MEDIANS["unpowered"]["pos_rmse_deg"]
    paper_df_force = PAPER_FIG5_MEDIANS["DF"]["force_rmse_N"]
    # Only the unpowered condition's force entries are missing from the paper's table.
    assert paper_unpowered is not None and paper_df_force is not None
    lines = []
    if unpowered is not None and unpowered < paper_unpowered:
        lines.append(
            f"- **Position RMSE** is below the paper's in the unpowered condition too "
            f"({_fmt(unpowered)} against {_fmt(paper_unpowered)} deg), so the "
            "gap is the simulated person's, not a controller's: their errors against the screen "
            f"are the {MotorControl().anticipation_error_s * 1e3:.0f} ms residual lag of their "
            "plan, motor noise and what their delayed feedback leaves (sim/patient.py); "
            "visual-motor noise, attention and fatigue are not modelled. "
            "The familiarised person has learned the device's loads, a viscous one included, "
            "so what a controller adds over unpowered is what its force error still does to them."
        )
    df = medians.get("DF", {}).get("force_rmse_N")
    if df is not None and df > paper_df_force:
        plant = Plant()
        winding = 100.0 * plant.capstan_factor("wearable")
        paying_out = 100.0 * plant.capstan_factor_paying_out("wearable")
        lines.append(
            f"- **DF's force RMSE** ({_fmt(df)} against {_fmt(paper_df_force)} N) "
            "is mostly the Bowden friction that DF, without a model of it, leaves in the force: "
            "eq. 11's levels plus the capstan share that grows with tension "
            f"({winding:.1f} % of the tension winding, {paying_out:.1f} % paying out, "
            "assets/myoshirt/README.md). The paper's cable routing, and so its wrap angle, is "
            "not given."
        )
    return lines


def _meets_bool(cutoff: float | None, status: str | None = "crossed") -> bool:
    """Whether a movement cut-off satisfies the 0.67 Hz requirement.

    Never crossed in the sweep ("not_reached") puts the cut-off above the top frequency;
    already past at the lowest frequency ("already_past") puts it below the sweep.
    """
    if status == "not_reached":
        return True
    if status == "already_past" or cutoff is None:
        return False
    return cutoff >= REQUIRED_BANDWIDTH_HZ


def _meets(cutoff: float | None, status: str | None = "crossed") -> str:
    return "yes" if _meets_bool(cutoff, status) else "no"


def _cutoff_text(cutoff: float | None, status: str | None) -> str:
    if status == "not_reached":
        return "above the sweep"
    if status == "already_past":
        return "below the sweep"
    return _fmt(cutoff)


ANALYSIS = MyoshirtAnalysis()
