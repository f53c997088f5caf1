"""The campaign results store: one SQLite database per output folder.

Written push by push, one transaction each, as the pushes are measured: a
killed orchestrator loses at most the push in flight, and ``--resume`` skips
exactly the pushes already stored (``UNIQUE(mode, repeat, push_index)``).
Several processes may write one database (the in-process workers): SQLite's
locks serialise them.

Tables
======
campaign  one row: name, file, file_hash (sha256 of the TOML), code_version
          (git describe, or the package version), spec (the validated campaign
          as JSON), params (the resolved parameter tree the stacks ran with, JSON:
          orchestrator/params.py), backend ("services" | "in-process"), started
          (unix time)
trials    one row per episode (Reset .. fall or end of its pushes): worker,
          robot, mode, seed, started, walking_fall (1 if the robot fell walking,
          before the push; the push was retried in a new trial), failure (why the
          stack failed during this trial, or NULL)
pushes    one row per push: mode, repeat, push_index, trial_id, impulse (N s),
          direction_x/_y, duration (s), at_tick (plant tick of the push),
          phase (CPG gait phase at the push, rad), valid (0 if a service died
          and the push was aborted), fell, time_to_fall (s after the push),
          max_tilt (rad, trunk tilt from vertical within the outcome window),
          recovery_steps (steps within the window), step_sizes (JSON list of
          [x, y] measured step sizes of those steps, m), wall_time (unix time)
steps     (only if the campaign asks) one row per StepEvent within a push's
          window: push row id, step_index, t_after_push (s), size_x, size_y (m),
          duration (s), commanded_x (m), theta_pitch_e, theta_roll_e (rad)
"""

from __future__ import annotations

import json
import sqlite3
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path

SCHEMA = """
CREATE TABLE IF NOT EXISTS campaign (
    id INTEGER PRIMARY KEY CHECK (id = 1), name TEXT, file TEXT, file_hash TEXT,
    code_version TEXT, spec TEXT, params TEXT, backend TEXT, started REAL);
CREATE TABLE IF NOT EXISTS trials (
    id INTEGER PRIMARY KEY, worker INTEGER, robot TEXT, mode TEXT, seed INTEGER, started REAL,
    walking_fall INTEGER NOT NULL DEFAULT 0, failure TEXT);
CREATE TABLE IF NOT EXISTS pushes (
    id INTEGER PRIMARY KEY, mode TEXT NOT NULL, repeat INTEGER NOT NULL DEFAULT 0,
    push_index INTEGER NOT NULL, trial_id INTEGER,
    impulse REAL, direction_x REAL, direction_y REAL, duration REAL, at_tick INTEGER, phase REAL,
    valid INTEGER, fell INTEGER, time_to_fall REAL, max_tilt REAL, recovery_steps INTEGER,
    step_sizes TEXT, wall_time REAL, UNIQUE (mode, repeat, push_index));
CREATE TABLE IF NOT EXISTS steps (
    id INTEGER PRIMARY KEY, push_id INTEGER REFERENCES pushes(id), step_index INTEGER,
    t_after_push REAL, size_x REAL, size_y REAL, duration REAL, commanded_x REAL,
    theta_pitch_e REAL, theta_roll_e REAL);
"""

DB_NAME = "results.sqlite"


def code_version() -> str:
    """``git describe --always --dirty`` of the code, or the package version outside a checkout."""
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=Path(__file__).parent,
                             capture_output=True, text=True, timeout=5)
        if out.returncode == 0:
            return out.stdout.strip()
    except OSError:
        pass
    from importlib.metadata import version

    return version("biped")


@dataclass(frozen=True)
class PushResult:
    mode: str
    push_index: int
    trial_id: int
    impulse: float
    direction: tuple[float, float]
    duration: float
    at_tick: int
    phase: float | None
    valid: bool
    fell: bool
    time_to_fall: float | None
    max_tilt: float
    step_sizes: list[list[float]]
    steps: list[dict]  # rows for the steps table (empty unless recorded)
    repeat: int = 0


class ResultStore:
    """Thread-safe writer of one campaign's database."""

    def __init__(self, out_dir: Path) -> None:
        out_dir.mkdir(parents=True, exist_ok=True)
        self.path = out_dir / DB_NAME
        self._lock = threading.Lock()
        self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None, timeout=60.0)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.executescript(SCHEMA)

    def campaign_record(self) -> tuple[str, dict, str] | None:
        """(file hash, resolved parameters, backend) of the stored campaign, or None before the first run."""
        row = self._db.execute("SELECT file_hash, params, backend FROM campaign WHERE id = 1").fetchone()
        return (row[0], json.loads(row[1]), row[2]) if row else None

    def write_campaign(self, name: str, file: str, file_hash: str, code_version: str, spec: dict, params: dict,
                       backend: str) -> None:
        with self._lock:
            self._db.execute("INSERT OR REPLACE INTO campaign VALUES (1, ?, ?, ?, ?, ?, ?, ?, ?)",
                             (name, file, file_hash, code_version, json.dumps(spec), json.dumps(params), backend,
                              time.time()))

    def counts(self) -> tuple[int, int, int]:
        """(pushes stored, valid falls, invalid pushes)."""
        n, falls, invalid = self._db.execute(
            "SELECT count(*), coalesce(sum(fell AND valid), 0), coalesce(sum(NOT valid), 0) FROM pushes").fetchone()
        return int(n), int(falls), int(invalid)

    def done(self) -> set[tuple[str, int, int]]:
        """(mode, repeat, push_index) of every stored push."""
        return {(m, r, i) for m, r, i in self._db.execute("SELECT mode, repeat, push_index FROM pushes")}

    def new_trial(self, worker: int, robot: str, mode: str, seed: int) -> int:
        with self._lock:
            cur = self._db.execute("INSERT INTO trials (worker, robot, mode, seed, started) VALUES (?, ?, ?, ?, ?)",
                                   (worker, robot, mode, seed, time.time()))
            return int(cur.lastrowid)

    def mark_walking_fall(self, trial_id: int) -> None:
        """The trial ended in a fall while walking, before its push."""
        with self._lock:
            self._db.execute("UPDATE trials SET walking_fall = 1 WHERE id = ?", (trial_id,))

    def note_failure(self, trial_id: int, reason: str) -> None:
        """The stack failed during the trial (its push is stored as invalid)."""
        with self._lock:
            self._db.execute("UPDATE trials SET failure = ? WHERE id = ?", (reason, trial_id))

    def write_push(self, r: PushResult) -> None:
        """Store one push (and its steps) in one transaction."""
        with self._lock:
            db = self._db
            db.execute("BEGIN IMMEDIATE")
            try:
                cur = db.execute(
                    "INSERT INTO pushes (mode, repeat, push_index, trial_id, impulse, direction_x, direction_y, duration, "
                    "at_tick, phase, valid, fell, time_to_fall, max_tilt, recovery_steps, step_sizes, wall_time) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (r.mode, r.repeat, r.push_index, r.trial_id, r.impulse, r.direction[0], r.direction[1], r.duration,
                     r.at_tick, r.phase, int(r.valid), int(r.fell), r.time_to_fall, r.max_tilt,
                     len(r.step_sizes), json.dumps(r.step_sizes), time.time()))
                push_id = cur.lastrowid
                db.executemany(
                    "INSERT INTO steps (push_id, step_index, t_after_push, size_x, size_y, duration, commanded_x, "
                    "theta_pitch_e, theta_roll_e) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    [(push_id, s["step_index"], s["t_after_push"], s["size_x"], s["size_y"], s["duration"],
                      s["commanded_x"], s["theta_pitch_e"], s["theta_roll_e"]) for s in r.steps])
                db.execute("COMMIT")
            except BaseException:
                db.execute("ROLLBACK")
                raise

    def close(self) -> None:
        self._db.close()
