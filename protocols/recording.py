"""MCAP recordings of snapshots and events: JSON messages with JSON schemas (Foxglove opens them).

The writer finishes a chunk and flushes it to disk at least every ``flush_interval_s`` of wall
time, so a killed process loses at most that much and everything before it stays readable with
a streaming reader (the summary section is only written on ``close``).
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO, Any

from mcap.records import Channel, Message, Schema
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
        self.closed = False

    def write(self, topic: str, t_s: float, message: Mapping[str, Any]) -> None:
        """Write one JSON message on ``topic`` at simulation time ``t_s``."""
        if self.closed:
            return
        stamp = int(t_s * 1e9)
        self._sequence += 1
        self._writer.add_message(
            channel_id=self._channels[topic],
            log_time=stamp,
            publish_time=stamp,
            data=json.dumps(message, separators=(",", ":")).encode(),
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

    def close(self) -> None:
        """Write the summary and close the file."""
        if self.closed:
            return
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
    channels: dict[int, str] = {}
    with open(path, "rb") as stream:
        reader = StreamReader(stream, skip_magic=False)
        try:
            for record in reader.records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    yield channels.get(record.channel_id, "?"), json.loads(record.data)
                elif isinstance(record, Schema):
                    continue
        except Exception:
            return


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
