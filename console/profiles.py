"""SQLite store of patient profiles and therapy sessions, one file in the data directory.

Tables:
- ``patients``: one row per pseudonymised profile (the fields of ``sim.patient.PatientProfile``).
- ``sessions``: one row per session (Start from idle until the device is idle again) with its
  device, mode, station, wall-clock times [s since the epoch], duration [s], summary metrics
  (JSON object name -> number) and the path of its MCAP recording.

The store is used from several threads (console callbacks, the session worker); every call opens
its own short transaction on one connection guarded by a lock, so calls never interleave.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sqlite3
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sim.patient import PatientError, PatientProfile

DB_FILENAME = "rehab.sqlite3"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS patients (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    pseudonym TEXT NOT NULL UNIQUE,
    profile TEXT NOT NULL,
    created_s REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS sessions (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    patient_id INTEGER REFERENCES patients(id),
    device TEXT NOT NULL,
    mode TEXT NOT NULL,
    station TEXT NOT NULL,
    exercise TEXT NOT NULL,
    started_s REAL NOT NULL,
    stopped_s REAL,
    duration_s REAL,
    metrics TEXT,
    mcap_path TEXT,
    end_reason TEXT
);
CREATE INDEX IF NOT EXISTS sessions_by_patient ON sessions(patient_id, started_s);
"""


class ProfileStoreError(ValueError):
    """A profile or session request the store refuses; the message names the field."""


@dataclass(frozen=True)
class StoredPatient:
    """A profile with its database id."""

    id: int
    profile: PatientProfile
    created_s: float


@dataclass(frozen=True)
class SessionRecord:
    """One stored session.

    Attributes:
        id: database id.
        patient_id: the patient's id, None if no profile was chosen.
        device, mode, station: what ran and where.
        exercise: the exercise at start (device-specific object).
        started_s, stopped_s: wall clock [s since the epoch]; stopped_s None while open.
        duration_s: simulated running time [s]; None while open.
        metrics: summary metrics (name with unit suffix -> value).
        mcap_path: the recording, None if none was written.
        end_reason: why it ended ("stop", "reset", "shutdown", ...).
    """

    id: int
    patient_id: int | None
    device: str
    mode: str
    station: str
    exercise: Mapping[str, Any]
    started_s: float
    stopped_s: float | None
    duration_s: float | None
    metrics: Mapping[str, float] = field(default_factory=dict)
    mcap_path: str | None = None
    end_reason: str | None = None


class ProfileStore:
    """Patients and sessions in ``<data_dir>/rehab.sqlite3``.

    Args:
        data_dir: folder of the database (created if missing).
    """

    def __init__(self, data_dir: str | Path) -> None:
        self.data_dir = Path(data_dir)
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.path = self.data_dir / DB_FILENAME
        self._lock = threading.Lock()
        self._db = sqlite3.connect(self.path, check_same_thread=False)
        self._db.row_factory = sqlite3.Row
        with self._lock, self._db:
            self._db.executescript(_SCHEMA)

    def close(self) -> None:
        with self._lock:
            self._db.close()

    # -- patients --------------------------------------------------------------------------------
    def save_patient(self, profile: PatientProfile | Mapping[str, Any]) -> StoredPatient:
        """Insert a profile, or update the one with the same pseudonym; returns it with its id."""
        profile = _as_profile(profile)
        text = json.dumps(profile.to_dict(), sort_keys=True)
        with self._lock, self._db:
            row = self._db.execute(
                "SELECT id, created_s FROM patients WHERE pseudonym = ?", (profile.pseudonym,)
            ).fetchone()
            if row is None:
                created = time.time()
                cursor = self._db.execute(
                    "INSERT INTO patients (pseudonym, profile, created_s) VALUES (?, ?, ?)",
                    (profile.pseudonym, text, created),
                )
                return StoredPatient(int(cursor.lastrowid or 0), profile, created)
            self._db.execute("UPDATE patients SET profile = ? WHERE id = ?", (text, row["id"]))
            return StoredPatient(int(row["id"]), profile, float(row["created_s"]))

    def patients(self) -> list[StoredPatient]:
        """Every profile, by pseudonym."""
        with self._lock:
            rows = self._db.execute("SELECT * FROM patients ORDER BY pseudonym").fetchall()
        return [_patient_of(row) for row in rows]

    def patient(self, patient_id: int) -> StoredPatient:
        with self._lock:
            row = self._db.execute("SELECT * FROM patients WHERE id = ?", (patient_id,)).fetchone()
        if row is None:
            raise ProfileStoreError(f"patient_id {patient_id} does not exist")
        return _patient_of(row)

    def find_patient(self, pseudonym: str) -> StoredPatient | None:
        with self._lock:
            row = self._db.execute(
                "SELECT * FROM patients WHERE pseudonym = ?", (pseudonym,)
            ).fetchone()
        return None if row is None else _patient_of(row)

    # -- sessions --------------------------------------------------------------------------------
    def open_session(
        self,
        *,
        patient_id: int | None,
        device: str,
        mode: str,
        station: str,
        exercise: Mapping[str, Any],
        mcap_path: str | None,
        started_s: float | None = None,
    ) -> int:
        """Insert an open session; returns its id."""
        if patient_id is not None:
            self.patient(patient_id)  # refuses an unknown id by name
        with self._lock, self._db:
            cursor = self._db.execute(
                "INSERT INTO sessions (patient_id, device, mode, station, exercise, started_s,"
                " mcap_path) VALUES (?, ?, ?, ?, ?, ?, ?)",
                (
                    patient_id,
                    device,
                    mode,
                    station,
                    json.dumps(dict(exercise), sort_keys=True, default=str),
                    time.time() if started_s is None else started_s,
                    mcap_path,
                ),
            )
            return int(cursor.lastrowid or 0)

    def close_session(
        self,
        session_id: int,
        *,
        duration_s: float,
        metrics: Mapping[str, float],
        end_reason: str,
        stopped_s: float | None = None,
    ) -> SessionRecord:
        """Store a session's summary; non-finite metrics are dropped (JSON has no NaN)."""
        if not (math.isfinite(duration_s) and duration_s >= 0.0):
            raise ProfileStoreError(f"duration_s must be a finite number >= 0, got {duration_s}")
        clean = {str(k): float(v) for k, v in metrics.items() if math.isfinite(float(v))}
        with self._lock, self._db:
            cursor = self._db.execute(
                "UPDATE sessions SET stopped_s = ?, duration_s = ?, metrics = ?, end_reason = ?"
                " WHERE id = ?",
                (
                    time.time() if stopped_s is None else stopped_s,
                    duration_s,
                    json.dumps(clean, sort_keys=True),
                    end_reason,
                    session_id,
                ),
            )
            if cursor.rowcount != 1:
                raise ProfileStoreError(f"session_id {session_id} does not exist")
        return self.session(session_id)

    def close_abandoned_sessions(self, station: str, end_reason: str) -> list[int]:
        """Close the sessions of ``station`` a server left open (it was killed or crashed) and
        return their ids.

        Their end is taken as the recording's last write (its file's modification time; the
        recorder flushes at least every second), or the start where there is no recording.
        The running duration and metrics are unknown and stay empty; the recording is readable
        up to where it stopped. Call it at start-up, before this station opens a session.
        """
        with self._lock, self._db:
            rows = self._db.execute(
                "SELECT id, started_s, mcap_path FROM sessions"
                " WHERE stopped_s IS NULL AND station = ?",
                (station,),
            ).fetchall()
            for row in rows:
                stopped_s = float(row["started_s"])
                if row["mcap_path"]:
                    with contextlib.suppress(OSError):
                        stopped_s = max(stopped_s, os.stat(row["mcap_path"]).st_mtime)
                self._db.execute(
                    "UPDATE sessions SET stopped_s = ?, end_reason = ? WHERE id = ?",
                    (stopped_s, end_reason, row["id"]),
                )
        return [int(row["id"]) for row in rows]

    def session(self, session_id: int) -> SessionRecord:
        with self._lock:
            row = self._db.execute("SELECT * FROM sessions WHERE id = ?", (session_id,)).fetchone()
        if row is None:
            raise ProfileStoreError(f"session_id {session_id} does not exist")
        return _session_of(row)

    def sessions(self, patient_id: int | None = None) -> list[SessionRecord]:
        """Sessions of one patient (every session if None), oldest first."""
        with self._lock:
            if patient_id is None:
                rows = self._db.execute("SELECT * FROM sessions ORDER BY started_s, id").fetchall()
            else:
                rows = self._db.execute(
                    "SELECT * FROM sessions WHERE patient_id = ? ORDER BY started_s, id",
                    (patient_id,),
                ).fetchall()
        return [_session_of(row) for row in rows]

    def metric_history(self, patient_id: int, metric: str) -> list[tuple[SessionRecord, float]]:
        """(session, value) for each closed session of a patient that has ``metric``, oldest first."""
        return [
            (s, float(s.metrics[metric]))
            for s in self.sessions(patient_id)
            if s.stopped_s is not None and metric in s.metrics
        ]


def _as_profile(profile: PatientProfile | Mapping[str, Any]) -> PatientProfile:
    if isinstance(profile, PatientProfile):
        return profile
    try:
        return PatientProfile.from_mapping(profile)
    except (PatientError, TypeError) as exc:
        raise ProfileStoreError(str(exc)) from None


def _patient_of(row: sqlite3.Row) -> StoredPatient:
    return StoredPatient(
        int(row["id"]),
        PatientProfile.from_mapping(json.loads(row["profile"])),
        float(row["created_s"]),
    )


def _session_of(row: sqlite3.Row) -> SessionRecord:
    return SessionRecord(
        id=int(row["id"]),
        patient_id=None if row["patient_id"] is None else int(row["patient_id"]),
        device=row["device"],
        mode=row["mode"],
        station=row["station"],
        exercise=json.loads(row["exercise"]),
        started_s=float(row["started_s"]),
        stopped_s=None if row["stopped_s"] is None else float(row["stopped_s"]),
        duration_s=None if row["duration_s"] is None else float(row["duration_s"]),
        metrics=json.loads(row["metrics"]) if row["metrics"] else {},
        mcap_path=row["mcap_path"],
        end_reason=row["end_reason"],
    )
