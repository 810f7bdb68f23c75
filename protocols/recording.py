"""MCAP recordings of snapshots and events: JSON messages with JSON schemas (Foxglove opens them).

The writer finishes a chunk and flushes it to disk at least every ``flush_interval_s`` of wall
time, so a killed process loses at most that much and everything before it stays readable with
a streaming reader (the summary section is only written on ``close``).

A protocol condition's recording (a part) says how it ended: ``close(PartEnd(...))`` writes a
last ``condition_end`` event and an MCAP metadata record ``rehab.condition_end`` with the
outcome (finished, interrupted, failed) and its reason; ``part_end`` reads it back. A part whose
writer was killed before it could close has neither: :func:`finish_cut_part` (run by the
guardian of :func:`guard_parts`) rewrites it from what reached the disk, with outcome "killed",
so that any MCAP reader opens it.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mcap.records import Channel, Message, Metadata
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

STATE_TOPIC = "/state"
EVENT_TOPIC = "/event"

STATE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "rehab.State",
    "type": "object",
    "required": ["seq", "t", "device", "mode", "controller", "run_state", "safety", "actuators"],
    "properties": {
        "seq": {"type": "integer", "description": "tick counter"},
        "t": {"type": "number", "description": "simulation time [s]"},
        "device": {"type": "string"},
        "mode": {"type": "string"},
        "controller": {"type": "string"},
        "run_state": {"type": "string", "enum": ["idle", "running", "paused"]},
        "safety": {
            "type": "object",
            "properties": {
                "state": {"type": "string"},
                "reason": {"type": ["string", "null"]},
                "category": {"type": ["string", "null"]},
                "clamped": {"type": "array", "items": {"type": "string"}},
            },
        },
        "actuators": {"type": "object", "additionalProperties": {"type": "number"}},
    },
    "additionalProperties": {"type": "number"},
}

EVENT_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "rehab.Event",
    "type": "object",
    "required": ["kind", "t"],
    "properties": {"kind": {"type": "string"}, "t": {"type": "number"}, "data": {"type": "object"}},
}


MCAP_MAGIC = b"\x89MCAP0\r\n"
"""The bytes an MCAP file starts and, once closed (summary and footer written), ends with."""
END_EVENT = "condition_end"
"""Kind of the last event of a part that says how its condition ended."""
END_METADATA = "rehab.condition_end"
"""Name of the MCAP metadata record that says how a part's condition ended."""
OUTCOMES = ("finished", "interrupted", "failed", "killed")
"""How a condition's recording can end: its exercise ran to the end (a safety trip included);
a signal stopped it (reason SIGINT or SIGTERM); an error did (reason the error); its writer was
killed and the part was finished afterwards from what had reached the disk."""
KILLED_REASON = "the process recording it ended without closing it (e.g. SIGKILL)"


@dataclass(frozen=True)
class PartEnd:
    """How a condition's recording ended: ``outcome`` one of :data:`OUTCOMES`, and why
    (``"SIGINT"``/``"SIGTERM"`` for an interruption, the error for a failure; empty when it
    finished)."""

    outcome: str
    reason: str = ""

    def __post_init__(self) -> None:
        if self.outcome not in OUTCOMES:
            raise ValueError(f"outcome must be one of {OUTCOMES}, got {self.outcome!r}")

    def record(self) -> dict[str, str]:
        """The text fields of the end marker (MCAP metadata is text to text)."""
        return {"outcome": self.outcome, "reason": self.reason}


def snapshot_record(snapshot: Any) -> dict[str, Any]:
    """The flat JSON form of a snapshot shared by recordings and the bus."""
    record: dict[str, Any] = {
        "seq": snapshot.seq,
        "t": snapshot.t_s,
        "device": snapshot.device,
        "mode": snapshot.mode,
        "controller": snapshot.controller,
        "run_state": snapshot.run_state,
        "safety": {
            "state": snapshot.safety.state,
            "reason": snapshot.safety.reason,
            "category": snapshot.safety.category,
            "clamped": list(snapshot.safety.clamped),
        },
        "actuators": dict(snapshot.actuators),
    }
    record.update(snapshot.signals)
    return record


class McapRecorder:
    """Streams state and events into an MCAP file.

    Args:
        path: output file [.mcap]; its folder is created.
        flush_interval_s: longest wall time between flushes to disk [s].
    """

    def __init__(self, path: str | Path, flush_interval_s: float = 1.0) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._stream: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._stream, compression=CompressionType.ZSTD, chunk_size=256 * 1024)
        self._writer.start(profile="", library="rehab-console")
        self._channels: dict[str, int] = {}
        for topic, schema in ((STATE_TOPIC, STATE_SCHEMA), (EVENT_TOPIC, EVENT_SCHEMA)):
            schema_id = self._writer.register_schema(
                schema["title"], "jsonschema", json.dumps(schema).encode()
            )
            self._channels[topic] = self._writer.register_channel(topic, "json", schema_id)
        self._flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        self._sequence = 0
        self._last_t_s = 0.0
        self.closed = False

    def write(self, topic: str, t_s: float, message: Mapping[str, Any]) -> None:
        """Write one JSON message on ``topic`` at simulation time ``t_s`` [s]."""
        self.write_encoded(topic, int(t_s * 1e9), json.dumps(message, separators=(",", ":")))

    def write_encoded(self, topic: str, stamp_ns: int, data: str | bytes) -> None:
        """Write one message already encoded as JSON on ``topic`` at ``stamp_ns`` [ns]."""
        if self.closed:
            return
        self._sequence += 1
        self._last_t_s = stamp_ns / 1e9
        self._writer.add_message(
            channel_id=self._channels[topic],
            log_time=stamp_ns,
            publish_time=stamp_ns,
            data=data.encode() if isinstance(data, str) else data,
            sequence=self._sequence,
        )
        now = time.monotonic()
        if now - self._last_flush >= self._flush_interval_s:
            self._writer.flush()
            self._last_flush = now

    def write_snapshot(self, snapshot: Any) -> None:
        self.write(STATE_TOPIC, snapshot.t_s, snapshot_record(snapshot))

    def write_event(self, event: Any) -> None:
        self.write(
            EVENT_TOPIC,
            event.t_s,
            {"kind": event.kind, "t": event.t_s, "data": _jsonable(event.data)},
        )

    def close(self, end: PartEnd | None = None) -> None:
        """Write the summary and close the file; with ``end``, first the end marker: a last
        ``condition_end`` event (at the last message's time) and a ``rehab.condition_end``
        metadata record, both with ``end``'s outcome and reason."""
        if self.closed:
            return
        if end is not None:
            data = {"kind": END_EVENT, "t": self._last_t_s, "data": end.record()}
            self.write(EVENT_TOPIC, self._last_t_s, data)
            # The chunk holding that event first, so that the metadata is the file's last
            # data record, after every message.
            self._writer.flush()
            self._writer.add_metadata(END_METADATA, end.record())
        self.closed = True
        self._writer.finish()
        self._stream.close()


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return str(value)


def read_messages(path: str | Path) -> Iterator[tuple[str, dict[str, Any]]]:
    """(topic, message) pairs of a recording, also of one cut short by a crash.

    Reads records in file order and stops quietly at a truncated tail, so every chunk that
    reached the disk is returned.
    """
    for topic, _, data in _raw_messages(Path(path)):
        yield topic, json.loads(data)


def part_end(path: str | Path) -> PartEnd | None:
    """How the condition recorded in ``path`` ended (its end marker), or None when the part has
    none: it was cut short (its writer killed; read it with :func:`read_messages`) or it is not
    a condition's recording. Reads a cut file too, up to its truncated tail."""
    end: PartEnd | None = None
    with open(path, "rb") as stream:
        # Chunks are skipped, not decompressed: the marker is a record of its own.
        reader = StreamReader(stream, skip_magic=False, emit_chunks=True)
        try:
            for record in reader.records:
                if isinstance(record, Metadata) and record.name == END_METADATA:
                    fields = record.metadata
                    end = PartEnd(fields.get("outcome", ""), fields.get("reason", ""))
        except Exception:
            pass  # a truncated tail: the marker, written last, is not in it
    return end


def is_closed(path: str | Path) -> bool:
    """Whether the MCAP file ``path`` was closed by its writer (it ends with the magic that
    follows the footer), so that a seeking reader (``mcap.reader.make_reader``) opens it."""
    with open(path, "rb") as stream:
        if stream.seek(0, os.SEEK_END) < 2 * len(MCAP_MAGIC):
            return False
        stream.seek(-len(MCAP_MAGIC), os.SEEK_END)
        return stream.read() == MCAP_MAGIC


def finish_cut_part(path: str | Path) -> bool:
    """Make a part whose writer was killed before closing it readable by any MCAP reader.

    Copies every message that reached the disk (up to the truncated tail; the chunk in progress
    at the kill had not) into a new recording ended with outcome "killed", which then replaces
    ``path``: until that replacement the cut file stays as it was, so an interruption of this
    function loses nothing.

    Returns:
        Whether the part needed finishing (False for a closed one, left untouched).
    """
    path = Path(path)
    if is_closed(path):
        return False
    # Killed while closing, after its end marker: that marker still says how it ended.
    end = part_end(path) or PartEnd("killed", KILLED_REASON)
    finishing = path.with_name(path.name + ".finishing")
    recorder = McapRecorder(finishing)
    try:
        for topic, stamp_ns, data in _raw_messages(path):
            if topic == STATE_TOPIC or (topic == EVENT_TOPIC and not _is_end_event(data)):
                recorder.write_encoded(topic, stamp_ns, data)
        recorder.close(end)
    except BaseException:
        recorder.close()
        finishing.unlink(missing_ok=True)
        raise
    os.replace(finishing, path)
    return True


def _raw_messages(path: Path) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time [ns], encoded data) of every message of ``path`` that is whole on
    disk, in file order; stops quietly at a truncated tail (or a file cut inside its header)."""
    channels: dict[int, str] = {}
    with open(path, "rb") as stream:
        reader = StreamReader(stream, skip_magic=False)
        try:
            for record in reader.records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    yield channels.get(record.channel_id, "?"), record.log_time, record.data
        except Exception:
            return


def _is_end_event(data: bytes) -> bool:
    """Whether an encoded event is an end marker (``condition_end``)."""
    try:
        return bool(json.loads(data).get("kind") == END_EVENT)
    except (ValueError, AttributeError):
        return False


def guard_parts(parts_dir: str | Path) -> None:
    """The guardian of a run that records conditions in its own process: waits until its
    standard input ends, which it does when the run's process ends however it ends (SIGKILL
    included), then finishes the parts in ``parts_dir`` left unclosed (:func:`finish_cut_part`).

    The run starts it in a session of its own, so that a signal to the run's process group does
    not reach it; it ignores SIGINT and SIGHUP besides, should one meant for the run reach it.
    """
    for sig in (signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    sys.stdin.buffer.read()  # returns at end of file: the run has ended
    parts = Path(parts_dir)
    for part in sorted(parts.glob("*.mcap")) if parts.is_dir() else []:
        if finish_cut_part(part):
            print(
                f"rehab: {part} was left unclosed when the run ended; finished it from what "
                "had reached the disk",
                file=sys.stderr,
            )


def merge_recordings(parts: list[tuple[str, Path]], out: str | Path) -> None:
    """One recording from several: each part's topics prefixed with its name (``/<name>/state``).

    Streams message by message, so merging costs no more memory than one chunk.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "wb") as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start(profile="", library="rehab-console")
        schema_ids = {
            topic: writer.register_schema(
                schema["title"], "jsonschema", json.dumps(schema).encode()
            )
            for topic, schema in ((STATE_TOPIC, STATE_SCHEMA), (EVENT_TOPIC, EVENT_SCHEMA))
        }
        sequence = 0
        for name, path in parts:
            channels = {
                topic: writer.register_channel(f"/{name}{topic}", "json", schema_ids[topic])
                for topic in (STATE_TOPIC, EVENT_TOPIC)
            }
            for topic, message in read_messages(path):
                if topic not in channels:
                    continue
                stamp = int(float(message.get("t", 0.0)) * 1e9)
                sequence += 1
                writer.add_message(
                    channel_id=channels[topic],
                    log_time=stamp,
                    publish_time=stamp,
                    data=json.dumps(message, separators=(",", ":")).encode(),
                    sequence=sequence,
                )
        writer.finish()
