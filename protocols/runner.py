"""Headless protocol runs: every condition on its own engine, as fast as the machine allows.

``run_protocol`` expands a protocol file into conditions, runs them (in parallel processes when
asked), and writes ``results.json``, ``report.md`` with its plots, and ``recording.mcap``. Each
condition streams its signals to its own MCAP part while it runs (bounded memory), keeps only
the 200 Hz analysis signals, and the parts are merged into one recording at the end.
"""

from __future__ import annotations

import concurrent.futures
import json
import multiprocessing
import re
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from protocols.analysis import Analysis, analysis_for
from protocols.recording import McapRecorder, merge_recordings
from protocols.schema import Condition, Protocol, load_protocol
from sim.engine import Engine, Snapshot

LOG_RATE_HZ = 200.0
"""The paper's logging rate; analysis signals are kept at this rate."""


@dataclass(frozen=True)
class ConditionResult:
    """What one condition produced: its metrics and its 200 Hz signals (for plots)."""

    condition: Condition
    metrics: dict[str, Any]
    signals: dict[str, np.ndarray]
    sim_time_s: float
    recording: Path


class _Collector:
    """Observer keeping every n-th snapshot's chosen signals and writing them to MCAP."""

    def __init__(self, names: Sequence[str], every: int, recorder: McapRecorder) -> None:
        self.names, self.every, self.recorder = tuple(names), every, recorder
        self.columns: dict[str, list[float]] = {name: [] for name in ("t_s", *self.names)}
        self.trip_index: int | None = None
        self._count = 0

    def __call__(self, snapshot: Snapshot) -> None:
        self._count += 1
        if self._count % self.every:
            return
        if self.trip_index is None and not snapshot.safety.ok:
            self.trip_index = len(self.columns["t_s"])
        self.columns["t_s"].append(snapshot.t_s)
        signals = snapshot.signals
        for name in self.names:
            self.columns[name].append(signals.get(name, float("nan")))
        self.recorder.write_snapshot(snapshot)

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: np.asarray(values, dtype=float) for name, values in self.columns.items()}

    def arrays_before_trip(self) -> dict[str, np.ndarray]:
        """The signals up to the first safety trip (all of them when none happened)."""
        end = self.trip_index
        return {name: values[:end] for name, values in self.arrays().items()}


def _safe_name(condition_id: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", condition_id)


def run_condition(protocol: Protocol, condition: Condition, parts_dir: Path) -> ConditionResult:
    """Run one condition headless and analyse it."""
    analysis = analysis_for(protocol.device)
    device = analysis.build_device(protocol, condition)
    engine = Engine(device, seed=condition.seed)
    recording = parts_dir / f"{_safe_name(condition.id)}.mcap"
    recorder = McapRecorder(recording)
    engine.add_listener(recorder.write_event)
    for command in analysis.setup_commands(protocol, condition):
        result = engine.submit(command, source="protocol")
        if not result.ok:
            recorder.close()
            raise RuntimeError(
                f"{condition.id}: protocol command {command} refused: {result.error}"
            )
    engine.tick()
    every = max(1, round(1.0 / (LOG_RATE_HZ * engine.dt_s)))
    collector = _Collector(analysis.logged_signals(condition), every, recorder)
    engine.add_observer(collector)
    engine.submit({"op": "start"}, source="protocol")
    duration = analysis.duration_s(device, condition)
    try:
        engine.run(duration)
    finally:
        engine.submit({"op": "stop"}, source="protocol")
        engine.tick()
        recorder.close()
    signals = collector.arrays()
    if collector.trip_index is None:
        metrics = analysis.metrics(condition, signals, device)
    else:
        # A tripped run is reported, not scored as if it had finished: metrics come from the
        # part before the trip where they can be computed, and are null otherwise.
        metrics = analysis.partial_metrics(condition, collector.arrays_before_trip(), device)
        metrics["safety_trip"] = engine.supervisor.status.reason
    return ConditionResult(condition, metrics, signals, engine.t_s, recording)


def _run_indexed(args: tuple[Protocol, int, Path]) -> ConditionResult:
    protocol, index, parts_dir = args
    return run_condition(protocol, protocol.conditions[index], parts_dir)


def run_protocol(
    path: str | Path,
    out_dir: str | Path,
    jobs: int = 1,
    progress: Callable[[int, int, str], None] | None = None,
    only: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Run a protocol file; write results.json, report.md (+ PNGs) and recording.mcap into ``out_dir``.

    Args:
        path: protocol TOML file.
        out_dir: output folder (created).
        jobs: parallel processes for independent conditions (1 = in this process).
        progress: called (done, total, condition id) after each condition.
        only: run just the conditions whose id starts with one of these prefixes.

    Returns:
        The results document that was written to results.json.
    """
    protocol = load_protocol(path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    parts_dir = out / "parts"
    parts_dir.mkdir(exist_ok=True)
    indices = [
        i
        for i, c in enumerate(protocol.conditions)
        if not only or any(c.id.startswith(p) for p in only)
    ]
    results: list[ConditionResult] = []
    total = len(indices)
    if jobs <= 1 or total <= 1:
        for i in indices:
            results.append(run_condition(protocol, protocol.conditions[i], parts_dir))
            if progress:
                progress(len(results), total, protocol.conditions[i].id)
    else:
        context = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(max_workers=jobs, mp_context=context) as pool:
            futures = {pool.submit(_run_indexed, (protocol, i, parts_dir)): i for i in indices}
            for future in concurrent.futures.as_completed(futures):
                results.append(future.result())
                if progress:
                    progress(len(results), total, results[-1].condition.id)
    order = {c.id: n for n, c in enumerate(protocol.conditions)}
    results.sort(key=lambda r: order[r.condition.id])

    analysis: Analysis = analysis_for(protocol.device)
    document = {
        "protocol": protocol.name,
        "device": protocol.device,
        "seed": protocol.seed,
        "conditions": [
            {
                "id": r.condition.id,
                "test": r.condition.test,
                "controller": r.condition.controller,
                "participant": r.condition.participant.id if r.condition.participant else None,
                "metrics": r.metrics,
            }
            for r in results
        ]
        + analysis.aggregate(protocol, results),
    }
    document = _finite(document)
    (out / "results.json").write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
    merge_recordings([(r.condition.id, r.recording) for r in results], out / "recording.mcap")
    shutil.rmtree(parts_dir, ignore_errors=True)
    analysis.write_report(protocol, results, document, out)
    return document


def _finite(value: Any) -> Any:
    """JSON has no NaN: undefined metrics are written as null."""
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value
