"""MCAP recording of bus samples: JSON messages with the bus's JSON schemas (Foxglove opens them).

One channel per station and stream, topic ``/<station>/state``, ``/<station>/event`` and
``/<station>/status`` (the naming ``protocols.recording.merge_recordings`` gives multi-part
recordings). ``log_time`` is when the sample was received [ns since the epoch] and
``publish_time`` the station's ``wall_ns`` where the sample has one.

This is its own small writer rather than ``protocols.recording.McapRecorder``: that one records a
single engine on fixed ``/state`` and ``/event`` topics stamped with simulation time and flushes
only when a message arrives; a bus recording holds several stations whose simulation clocks are
unrelated, and must reach the disk on time even when the stream pauses. Recordings of both kinds
read with ``protocols.recording.read_messages``.

Crash safety: the chunk in progress is closed and written at least every ``flush_interval_s``
(``flush`` is also called by the recorder loop when no sample arrives), so a killed recorder
loses at most that much; the file then lacks its summary, and a streaming reader (mcap's
``StreamReader``) still reads every chunk that was written.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import IO

from mcap.writer import CompressionType, Writer

from console.bus.keys import station_of
from console.bus.payloads import BUS_SCHEMA_VERSION
from console.bus.schemas import load_schema, schema_text

KINDS = ("state", "event", "status")
"""The streams recorded; each is also the name of its schema."""


class RecorderError(ValueError):
    """A recorder setting that cannot work; the message names it and the valid range."""


def check_settings(path: str | Path, flush_interval_s: float) -> None:
    """Raise RecorderError if a recorder could not work with these settings (checked before
    anything is connected or created)."""
    if (
        isinstance(flush_interval_s, bool)
        or not isinstance(flush_interval_s, (int, float))
        or not 0.0 < flush_interval_s <= 60.0
    ):
        raise RecorderError(f"flush_interval_s must be within (0, 60] s, got {flush_interval_s!r}")
    folder = Path(path).parent
    if not folder.is_dir():
        raise RecorderError(f"path: folder {str(folder)!r} does not exist")


class BusRecorder:
    """Writes bus samples into one MCAP file.

    Args:
        path: output file [.mcap]; its folder must exist.
        flush_interval_s: longest wall time a written sample may stay off the disk [s], > 0.
    """

    def __init__(self, path: str | Path, flush_interval_s: float = 0.5) -> None:
        check_settings(path, flush_interval_s)
        self.path = Path(path)
        self.flush_interval_s = float(flush_interval_s)
        self._stream: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._stream, compression=CompressionType.ZSTD, chunk_size=512 * 1024)
        self._writer.start(profile="", library="rehab-console bus recorder")
        self._writer.add_metadata("rehab.bus", {"bus_schema_version": str(BUS_SCHEMA_VERSION)})
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence = 0
        self._dirty = False
        self._last_flush = time.monotonic()
        self.messages = 0
        self.skipped = 0
        self.closed = False
        self.flush()

    def _channel(self, topic: str, kind: str) -> int:
        channel = self._channels.get(topic)
        if channel is None:
            if kind not in self._schemas:
                title = load_schema(kind)["title"]
                self._schemas[kind] = self._writer.register_schema(
                    title, "jsonschema", schema_text(kind).encode()
                )
            channel = self._writer.register_channel(topic, "json", self._schemas[kind])
            self._channels[topic] = channel
        return channel

    def write(self, key: str, payload: bytes, receive_ns: int | None = None) -> bool:
        """Record one sample received on ``key``; False (and counted in ``skipped``) when the
        key is not a station's state/event/status or the payload is not a JSON object."""
        if self.closed:
            return False
        station, kind = station_of(key), str(key).rsplit("/", 1)[-1]
        try:
            value = json.loads(payload)
        except (UnicodeDecodeError, ValueError):
            value = None
        if not station or kind not in KINDS or not isinstance(value, dict):
            self.skipped += 1
            return False
        receive_ns = time.time_ns() if receive_ns is None else receive_ns
        wall_ns = value.get("wall_ns")
        publish_ns = wall_ns if isinstance(wall_ns, int) and wall_ns >= 0 else receive_ns
        self._sequence += 1
        self._writer.add_message(
            channel_id=self._channel(f"/{station}/{kind}", kind),
            log_time=receive_ns,
            publish_time=publish_ns,
            data=bytes(payload),
            sequence=self._sequence,
        )
        self.messages += 1
        self._dirty = True
        self.maybe_flush()
        return True

    def maybe_flush(self) -> None:
        """Flush if the oldest unflushed sample is about to exceed ``flush_interval_s``."""
        if self._dirty and time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the operating system."""
        self._writer.flush()
        self._last_flush = time.monotonic()
        self._dirty = False

    def close(self) -> None:
        """Write the summary (indexes, statistics) and close the file."""
        if self.closed:
            return
        self.closed = True
        self._writer.finish()
        self._stream.close()

    def __enter__(self) -> BusRecorder:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
