"""Headless protocol runs: every condition on its own engine, as fast as the machine allows.

``run_protocol`` expands a protocol file into conditions, runs them (in parallel processes when
asked), and writes ``results.json``, ``report.md`` with its plots, and ``recording.mcap``. Each
condition streams its signals to its own MCAP part while it runs (bounded memory), keeps only
the 200 Hz analysis signals, and the parts are merged into one recording at the end.

Before anything runs or is written, ``check_protocol`` refuses what a condition would only fail
on later: the device's own ``validate(protocol)`` hook (where its analysis has one, naming the
field and line) and every condition's set-up, each device built and its set-up commands
validated by an engine without running it. A condition that fails while it runs raises
``ConditionError`` naming it; what the run recorded so far stays in ``parts/``.

The outputs are written to ``.incoming`` in the output folder and moved into place, each by
one rename, only once all are complete, ``results.json`` last: a run stopped or failing while
it writes them leaves an earlier run's outputs as they were.

Each part ends with a marker saying how its condition ended (finished, interrupted by SIGINT
or SIGTERM, failed; ``protocols.recording.part_end``). An earlier run's ``parts/`` in the output
folder is moved aside (``parts.previous-N``) before a run starts, never mixed with the new
parts nor deleted.
"""

from __future__ import annotations

import concurrent.futures
import hashlib
import json
import multiprocessing
import os
import re
import shutil
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from protocols import worker_processes
from protocols.analysis import Analysis, analysis_for
from protocols.recording import McapRecorder, PartEnd, merge_recordings
from protocols.schema import Condition, Protocol, ProtocolError, load_protocol, protocol_error
from sim.engine import Engine, Snapshot

LOG_RATE_HZ = 200.0
"""The paper's logging rate; analysis signals are kept at this rate."""
STAGING = ".incoming"
"""The folder in ``out`` where a run writes its outputs before they replace an earlier run's."""
SET_ASIDE = "parts.previous-{n}"
"""Where an earlier run's ``parts/`` goes when a run starts in its folder (first free n >= 1)."""


class ConditionError(RuntimeError):
    """A condition failed while it ran; the message names the condition and the error."""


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
    """The file name of a condition's part: its id with "/" as "_" (``ramp/IF`` ->
    ``ramp_IF``), and where the id holds other characters no file name should (a participant
    "P 1"), those as "_" too and a short digest of the id after it, so that "P 1" and "P_1"
    do not write one file."""
    name = condition_id.replace("/", "_")
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", name)
    if safe == name:
        return name
    return f"{safe}-{hashlib.sha256(condition_id.encode()).hexdigest()[:8]}"


def run_condition(protocol: Protocol, condition: Condition, parts_dir: Path) -> ConditionResult:
    """Run one condition headless and analyse it."""
    analysis = analysis_for(protocol.device)
    device = analysis.build_device(protocol, condition)
    engine = Engine(device, seed=condition.seed)
    recording = parts_dir / f"{_safe_name(condition.id)}.mcap"
    recorder = McapRecorder(recording)
    # From here on the recording is closed whatever ends the run, an interrupt during the
    # set-up included, so that what it holds is complete, and it says what ended it.
    ended: BaseException | None = None
    try:
        engine.add_listener(recorder.write_event)
        for command in analysis.setup_commands(protocol, condition):
            result = engine.submit(command, source="protocol")
            if not result.ok:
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
    except BaseException as exc:
        ended = exc
        raise
    finally:
        recorder.close(_part_end(ended))
    signals = collector.arrays()
    if collector.trip_index is None:
        metrics = analysis.metrics(condition, signals, device)
    else:
        # A tripped run is reported, not scored as if it had finished: metrics come from the
        # part before the trip where they can be computed, and are null otherwise.
        metrics = analysis.partial_metrics(condition, collector.arrays_before_trip(), device)
        metrics["safety_trip"] = engine.supervisor.status.reason
    return ConditionResult(condition, metrics, signals, engine.t_s, recording)


def _part_end(ended: BaseException | None) -> PartEnd:
    """How a condition's recording ended, from what ended it (None: the exercise ran out).

    The stop events of an interrupted condition are those of a finished one; the marker tells
    them apart, with the signal that interrupted it.
    """
    if ended is None:
        return PartEnd("finished")
    if isinstance(ended, KeyboardInterrupt):
        return PartEnd("interrupted", worker_processes.interrupt_signal().name)
    return PartEnd("failed", f"{type(ended).__name__}: {ended}")


def _run_indexed(args: tuple[Protocol, int, Path]) -> ConditionResult:
    protocol, index, parts_dir = args
    with worker_processes.busy():
        return run_condition(protocol, protocol.conditions[index], parts_dir)


def select_conditions(protocol: Protocol, only: Sequence[str] | None) -> list[int]:
    """Indices of the conditions whose id starts with one of ``only`` (all when None).

    Raises:
        ProtocolError: when ``only`` matches no condition; the message lists the ids.
    """
    indices = [
        i
        for i, c in enumerate(protocol.conditions)
        if not only or any(c.id.startswith(p) for p in only)
    ]
    if not indices:
        ids = [c.id for c in protocol.conditions]
        raise ProtocolError(
            f"{protocol.path}: no condition id starts with {', '.join(map(repr, only or []))}; "
            f"the conditions are {ids}"
        )
    return indices


def check_protocol(protocol: Protocol) -> None:
    """Refuse, before anything runs, what a condition would fail on at its set-up.

    Runs the device analysis' ``validate(protocol)`` hook where it has one, then builds every
    condition's device and validates its set-up commands with an engine that never runs.

    Raises:
        ProtocolError: naming the file, the field (and its line where known) and the condition.
    """
    analysis = analysis_for(protocol.device)
    validate = getattr(analysis, "validate", None)
    if validate is not None:
        validate(protocol)
    for condition in protocol.conditions:
        _check_setup(protocol, analysis, condition)


def _check_setup(protocol: Protocol, analysis: Analysis, condition: Condition) -> None:
    """Build ``condition``'s device and engine and validate its set-up commands, running nothing."""
    test = ("tests", condition.test_index)
    try:
        device = analysis.build_device(protocol, condition)
        engine = Engine(device, seed=condition.seed)
    except ValueError as exc:  # DeviceError, PatientError, ParamError
        where: tuple[str | int, ...] = test
        if protocol.variant is not None and re.match(r"variant\b", str(exc)):
            where = ("protocol", "variant")
        profile_field = re.match(r"patient\.(\w+)", str(exc))
        if profile_field and condition.participant is not None:
            # The device refuses the participant's body (e.g. a left arm on a right-arm
            # device): point at the participant's key, not the test.
            j = [p.id for p in protocol.participants].index(condition.participant.id)
            where = ("participants", j, profile_field.group(1))
        raise protocol_error(protocol, where, _refused(protocol, condition, str(exc))) from None
    try:
        commands = analysis.setup_commands(protocol, condition)
    except ValueError as exc:  # the hook's own check of what the test's exercise asks for
        raise protocol_error(protocol, (*test, "exercise"), str(exc)) from None
    for command in commands:
        result = engine.submit(command, source="protocol")
        if not result.ok:
            where = _field_of_command(protocol, condition, command, result.error or "")
            message = _refused(protocol, condition, f"{command.get('op')}: {result.error}")
            raise protocol_error(protocol, where, message)


def _refused(protocol: Protocol, condition: Condition, reason: str) -> str:
    return f"refused by the {protocol.device} device in condition {condition.id!r}: {reason}"


def _field_of_command(
    protocol: Protocol, condition: Condition, command: dict[str, Any], error: str
) -> tuple[str | int, ...]:
    """The protocol field a refused set-up command most likely comes from (for its line)."""
    if command.get("op") == "set_params":
        named = [k for k in protocol.settings if re.search(rf"\b{re.escape(k)}\b", error)]
        return ("settings", named[0]) if named else ("settings",)
    test: tuple[str | int, ...] = ("tests", condition.test_index)
    if command.get("op") != "select_exercise":
        return test
    match = re.search(r"exercise\.(\w+)", error)
    key = match.group(1) if match else None
    if key is not None and key in condition.exercise:
        return (*test, "exercise", key)
    if key == "repetitions" and condition.participant is not None:
        # Not in the test's exercise table: the device's analysis filled it in from the
        # participant's repetitions (RAUPEX's setup_commands does).
        j = [p.id for p in protocol.participants].index(condition.participant.id)
        return ("participants", j, "repetitions")
    return (*test, "exercise")


def run_protocol(
    path: str | Path,
    out_dir: str | Path,
    jobs: int = 1,
    progress: Callable[[int, int, str], None] | None = None,
    only: Sequence[str] | None = None,
    notice: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run a protocol file; write results.json, report.md (+ PNGs), recording.mcap in ``out_dir``.

    The file is parsed and checked (``check_protocol``) and the conditions selected before
    anything is written, so a bad file or an ``only`` matching nothing leaves ``out_dir`` as it
    was.

    Args:
        path: protocol TOML file.
        out_dir: output folder (created).
        jobs: parallel processes for independent conditions (1 = in this process, beside a
            guardian process that finishes a recording a SIGKILL of this process cut).
        progress: called (done, total, condition id) after each condition.
        only: run just the conditions whose id starts with one of these prefixes.
        notice: called with a one-line notice (an earlier run's ``parts/`` moved aside);
            printed to standard error by default.

    Returns:
        The results document that was written to results.json.

    Raises:
        ProtocolError: a bad file, or ``only`` matching no condition (nothing written).
        ConditionError: a condition failed while it ran (what was recorded stays in parts/).
        KeyboardInterrupt: SIGINT (however the process was started: SIGINT ignored by its
            parent included), or SIGTERM where the caller makes it one (``rehab run`` does).
    """
    with worker_processes.run_signals():
        return _run_protocol(path, Path(out_dir), jobs, progress, only, notice or _print_notice)


def _print_notice(line: str) -> None:
    print(line, file=sys.stderr)


def _run_protocol(
    path: str | Path,
    out: Path,
    jobs: int,
    progress: Callable[[int, int, str], None] | None,
    only: Sequence[str] | None,
    notice: Callable[[str], None],
) -> dict[str, Any]:
    """``run_protocol`` once its signals are set up."""
    protocol = load_protocol(path)
    check_protocol(protocol)
    indices = select_conditions(protocol, only)
    with _parts_dir(out, notice) as parts_dir:
        results = _run_conditions(protocol, indices, parts_dir, jobs, progress)
        order = {c.id: n for n, c in enumerate(protocol.conditions)}
        results.sort(key=lambda r: order[r.condition.id])
        analysis: Analysis = analysis_for(protocol.device)
        document = _finite(_document(protocol, analysis, results))
        with _staging(out) as staging:
            merge_recordings(
                [(r.condition.id, r.recording) for r in results], staging / "recording.mcap"
            )
            analysis.write_report(protocol, results, document, staging)
            (staging / "results.json").write_text(
                json.dumps(document, indent=2) + "\n", encoding="utf-8"
            )
            _move_into_place(staging, out)
    return document


@contextmanager
def _staging(out: Path) -> Iterator[Path]:
    """``out/.incoming``, where the outputs are written before they replace an earlier run's.

    Interrupted or failed while writing them (a stop in the last seconds, when the recording
    is merged and the plots are drawn), the run removes the folder and leaves ``out`` as it
    was: an earlier run's results, report and recording stay whole, and no new results.json
    stands beside an old report. One left by a killed run is incomplete and is removed first.
    """
    staging = out / STAGING
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    try:
        yield staging
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    shutil.rmtree(staging, ignore_errors=True)


def _move_into_place(staging: Path, out: Path) -> None:
    """Move the finished outputs from ``staging`` to ``out``, each by one atomic rename,
    ``results.json`` last: it is the sign of a complete run.

    A SIGINT or SIGTERM during the moves (a few milliseconds) is dropped: the outputs are
    complete by then, the run ends as a finished one, and a stop between two moves would
    leave the new report beside the old results.
    """
    names = sorted(p.name for p in staging.iterdir() if p.name != "results.json")
    with worker_processes.stops_ignored():
        for name in [*names, "results.json"]:
            os.replace(staging / name, out / name)


@contextmanager
def _parts_dir(out: Path, notice: Callable[[str], None]) -> Iterator[Path]:
    """``out/parts`` for the conditions' recordings, merged into ``recording.mcap`` and removed
    after a complete run.

    An earlier run's ``parts`` (an interrupted or failed run's only recordings) is moved aside
    first (``_set_aside``), so that this run neither mixes its parts with those nor deletes them.
    A failed or interrupted run keeps what it recorded (the finished conditions' recordings and
    the readable part of the one that failed: MCAP chunks reach the disk as they fill); only an
    empty ``parts`` is removed, and ``out`` too if the run created it and it stays empty.
    """
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    parts_dir = out / "parts"
    aside = _set_aside(parts_dir)
    if aside is not None:
        notice(f"{parts_dir} held an earlier run's recordings: moved them to {aside}")
    parts_dir.mkdir(exist_ok=True)  # an empty one left by an earlier run is used as it is
    try:
        yield parts_dir
    except BaseException:
        if not any(parts_dir.iterdir()):
            parts_dir.rmdir()
            if created and not any(out.iterdir()):
                out.rmdir()
        raise
    shutil.rmtree(parts_dir, ignore_errors=True)


def _set_aside(parts_dir: Path) -> Path | None:
    """Move an earlier run's ``parts_dir`` whole to the first ``parts.previous-N`` that does not
    exist; return where it went (None when there was none, or an empty folder, kept for use)."""
    if not os.path.lexists(parts_dir):
        return None
    if parts_dir.is_dir() and not parts_dir.is_symlink() and not any(parts_dir.iterdir()):
        return None
    n = 1
    while os.path.lexists(aside := parts_dir.with_name(SET_ASIDE.format(n=n))):
        n += 1
    parts_dir.rename(aside)
    return aside


def _run_conditions(
    protocol: Protocol,
    indices: list[int],
    parts_dir: Path,
    jobs: int,
    progress: Callable[[int, int, str], None] | None,
) -> list[ConditionResult]:
    """Run the selected conditions, in this process or in ``jobs`` processes."""
    if jobs <= 1 or len(indices) <= 1:
        # A worker closes its recording when the run's process dies (the kernel's SIGTERM);
        # here a guardian process finishes the recording a SIGKILL of this process cut.
        with worker_processes.guarded_parts(parts_dir):
            return _run_here(protocol, indices, parts_dir, progress)
    return _run_in_pool(protocol, indices, parts_dir, jobs, progress)


def _run_here(
    protocol: Protocol,
    indices: list[int],
    parts_dir: Path,
    progress: Callable[[int, int, str], None] | None,
) -> list[ConditionResult]:
    """Run the selected conditions one after the other in this process."""
    results: list[ConditionResult] = []
    for i in indices:
        condition = protocol.conditions[i]
        try:
            results.append(run_condition(protocol, condition, parts_dir))
        except Exception as exc:
            raise _condition_error(condition, exc, parts_dir) from exc
        if progress:
            progress(len(results), len(indices), condition.id)
    return results


def _run_in_pool(
    protocol: Protocol,
    indices: list[int],
    parts_dir: Path,
    jobs: int,
    progress: Callable[[int, int, str], None] | None,
) -> list[ConditionResult]:
    """Run the selected conditions in ``jobs`` worker processes, one handed to each at a time."""
    results: list[ConditionResult] = []
    total = len(indices)
    context = multiprocessing.get_context("spawn")
    waiting = iter(indices)
    before = multiprocessing.active_children()
    with concurrent.futures.ProcessPoolExecutor(
        max_workers=jobs,
        mp_context=context,
        initializer=worker_processes.init_worker,
        initargs=(os.getpid(),),
    ) as pool:
        # At most one condition per worker is handed to the pool: the pool queues what it is
        # given ahead of its workers, and a queued condition can no longer be cancelled.
        running: dict[concurrent.futures.Future[ConditionResult], int] = {}

        def hand_on_next() -> None:
            i = next(waiting, None)
            if i is not None:
                running[pool.submit(_run_indexed, (protocol, i, parts_dir))] = i

        for _ in range(jobs):
            hand_on_next()
        try:
            while running:
                done, _ = concurrent.futures.wait(
                    running, return_when=concurrent.futures.FIRST_COMPLETED
                )
                for future in done:
                    condition = protocol.conditions[running.pop(future)]
                    try:
                        results.append(future.result())
                    except Exception as exc:
                        raise _condition_error(condition, exc, parts_dir) from exc
                    if progress:
                        progress(len(results), total, condition.id)
                    hand_on_next()
        except BaseException as exc:
            # A failed condition or an interruption: no further condition starts. After a
            # failure the running ones end first; an interruption (Ctrl-C reaches them too,
            # a signal to this process only does not) stops them, and their recordings close.
            if isinstance(exc, KeyboardInterrupt):
                workers = worker_processes.workers_since(before)
                worker_processes.interrupt(running, workers, worker_processes.interrupt_signal())
            pool.shutdown(wait=True, cancel_futures=True)
            raise
    return results


def _condition_error(condition: Condition, exc: BaseException, parts_dir: Path) -> ConditionError:
    kept = sorted(parts_dir.glob("*.mcap")) if parts_dir.is_dir() else []
    where = f"; recordings so far in {parts_dir}" if kept else ""
    return ConditionError(f"condition {condition.id!r} failed: {type(exc).__name__}: {exc}{where}")


def _document(
    protocol: Protocol, analysis: Analysis, results: list[ConditionResult]
) -> dict[str, Any]:
    """The results document: one row per condition, then the analysis' aggregate rows."""
    rows = [
        {
            "id": r.condition.id,
            "test": r.condition.test,
            "controller": r.condition.controller,
            "participant": r.condition.participant.id if r.condition.participant else None,
            "metrics": r.metrics,
        }
        for r in results
    ]
    return {
        "protocol": protocol.name,
        "device": protocol.device,
        "seed": protocol.seed,
        "variant": protocol.variant,
        "settings": dict(protocol.settings),
        "exercise_library": (
            None if protocol.exercise_library is None else str(protocol.exercise_library)
        ),
        "conditions": rows + analysis.aggregate(protocol, results),
    }


def _finite(value: Any) -> Any:
    """JSON has no NaN: undefined metrics are written as null."""
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value
