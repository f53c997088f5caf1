"""The campaign results store: one SQLite database per output folder.

Written push by push, one transaction each, as the pushes are measured: a
killed orchestrator loses at most the push in flight, and ``--resume`` skips
exactly the VALID pushes stored (``UNIQUE(mode, repeat, push_index)``) once it
has discarded the work blocks cut short (``campaign_cli.discard_cut_short``):
an invalid push is measured again, and its earlier row moves to
``invalid_attempts`` in the transaction that stores the new one, so every push
is once in ``pushes`` and nothing is lost. ``discard_run`` moves a (mode,
repeat), or some of its pushes, out of ``pushes`` (a work block cut short
replays from its first push). Several processes may write one database (the
in-process workers): SQLite's locks serialise them. Every fault (folder, file,
corrupt page, full disk) is a ``ResultStoreError`` with a one-line message.

Tables
======
campaign  one row: name, file, file_hash (sha256 of the TOML), code_version
          (git describe, or the package version), spec (the validated campaign
          as JSON), params (the resolved parameter tree the stacks ran with, JSON:
          orchestrator/params.py), backend ("services" | "in-process"), started
          (unix time), environment (JSON: Python, machine, numeric package
          versions, numpy's SIMD targets: orchestrator/provenance.py; the
          orchestrator's, which in process is the stacks' own)
trials    one row per episode (Reset .. fall or end of its pushes): worker,
          robot, mode, seed, started, walking_fall (1 if the robot fell walking,
          before the push; the push was retried in a new trial), failure (why the
          stack failed during this trial, or NULL), code_version (of the run that
          measured it: a --resume may run newer code than the campaign row's),
          environment (its one-line label, ``environment_label``)
pushes    one row per push: mode, repeat, push_index, trial_id, impulse (N s),
          direction_x/_y, duration (s), at_tick (plant tick of the push),
          phase (CPG gait phase at the push, rad), valid (0 if a service died
          and the push was aborted), fell, time_to_fall (s after the push),
          max_tilt (rad, trunk tilt from vertical within the outcome window),
          recovery_steps (steps within the window), step_sizes (JSON list of
          [x, y] measured step sizes of those steps, m), wall_time (unix time),
          invalid_reason (why an invalid push was not measured, else NULL)
steps     (only if the campaign asks) one row per StepEvent within a push's
          window: push row id, step_index, t_after_push (s), size_x, size_y (m),
          duration (s), commanded_x (m), theta_pitch_e, theta_roll_e (rad)
invalid_attempts  earlier invalid rows of pushes measured again: push_id (its
          id in pushes), the columns of pushes, replaced (unix time)
discarded_pushes  rows moved out by discard_run: push_id (its id in pushes),
          the columns of pushes, discard_reason, discarded (unix time)
moved_steps  the steps rows of moved pushes: from_table ("invalid_attempts" |
          "discarded_pushes"), from_id (row id there), the columns of steps
          but push_id
explorations  one row per self-exploration trial of a learning run (campaign
          ``[explore]``): mode, repeat, trial_id, walked (s from Reset to the
          fall or the trial's end), fell, wall_time (unix time), discarded (unix
          time when the run began exploring again, on --resume; else NULL)
training_pushes  one row per training push of a learning run (campaign
          ``[train]``): the columns of pushes (push_index numbers the run's
          training pushes), discarded (unix time when the run trained again, on
          --resume; else NULL)
"""

from __future__ import annotations

import json
import os
import sqlite3
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from orchestrator.provenance import code_version, environment, environment_label

PUSH_COLUMNS = ("mode, repeat, push_index, trial_id, impulse, direction_x, direction_y, duration, at_tick, phase, "
                "valid, fell, time_to_fall, max_tilt, recovery_steps, step_sizes, wall_time, invalid_reason")
STEP_COLUMNS = "step_index, t_after_push, size_x, size_y, duration, commanded_x, theta_pitch_e, theta_roll_e"
_PUSH_DEFS = """mode TEXT NOT NULL, repeat INTEGER NOT NULL DEFAULT 0,
    push_index INTEGER NOT NULL, trial_id INTEGER,
    impulse REAL, direction_x REAL, direction_y REAL, duration REAL, at_tick INTEGER, phase REAL,
    valid INTEGER, fell INTEGER, time_to_fall REAL, max_tilt REAL, recovery_steps INTEGER,
    step_sizes TEXT, wall_time REAL, invalid_reason TEXT"""
_STEP_DEFS = """step_index INTEGER,
    t_after_push REAL, size_x REAL, size_y REAL, duration REAL, commanded_x REAL,
    theta_pitch_e REAL, theta_roll_e REAL"""
SCHEMA = f"""
CREATE TABLE IF NOT EXISTS campaign (
    id INTEGER PRIMARY KEY CHECK (id = 1), name TEXT, file TEXT, file_hash TEXT,
    code_version TEXT, spec TEXT, params TEXT, backend TEXT, started REAL, environment TEXT);
CREATE TABLE IF NOT EXISTS trials (
    id INTEGER PRIMARY KEY, worker INTEGER, robot TEXT, mode TEXT, seed INTEGER, started REAL,
    walking_fall INTEGER NOT NULL DEFAULT 0, failure TEXT, code_version TEXT, environment TEXT);
CREATE TABLE IF NOT EXISTS pushes (
    id INTEGER PRIMARY KEY, {_PUSH_DEFS}, UNIQUE (mode, repeat, push_index));
CREATE TABLE IF NOT EXISTS steps (
    id INTEGER PRIMARY KEY, push_id INTEGER REFERENCES pushes(id), {_STEP_DEFS});
CREATE TABLE IF NOT EXISTS invalid_attempts (
    id INTEGER PRIMARY KEY, push_id INTEGER, {_PUSH_DEFS}, replaced REAL);
CREATE TABLE IF NOT EXISTS discarded_pushes (
    id INTEGER PRIMARY KEY, push_id INTEGER, {_PUSH_DEFS}, discard_reason TEXT, discarded REAL);
CREATE TABLE IF NOT EXISTS moved_steps (
    id INTEGER PRIMARY KEY, from_table TEXT, from_id INTEGER, {_STEP_DEFS});
CREATE TABLE IF NOT EXISTS explorations (
    id INTEGER PRIMARY KEY, mode TEXT NOT NULL, repeat INTEGER NOT NULL, trial_id INTEGER, walked REAL,
    fell INTEGER, wall_time REAL, discarded REAL);
CREATE TABLE IF NOT EXISTS training_pushes (
    id INTEGER PRIMARY KEY, {_PUSH_DEFS}, discarded REAL);
"""

DB_NAME = "results.sqlite"
SQLITE_MAGIC = b"SQLite format 3\x00"


class ResultStoreError(Exception):
    """A campaign database that cannot be opened, checked or written; the message is one line."""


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
    reason: str | None = None  # why an invalid push was not measured (stored as invalid_reason)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _check_file(path: Path, writable: bool = True) -> None:
    """Refuse an existing database file that SQLite would misread: not a file, empty, foreign header."""
    if not path.is_file():
        raise ResultStoreError(f"{path}: not a file")
    if writable and not os.access(path, os.R_OK | os.W_OK):
        raise ResultStoreError(f"{path}: the database file is read-only")
    try:
        with path.open("rb") as f:
            head = f.read(len(SQLITE_MAGIC))
    except OSError as exc:
        raise ResultStoreError(f"{path}: cannot read: {exc.strerror}") from None
    if not head:
        raise ResultStoreError(f"{path}: the file is empty (0 bytes), not a campaign database; "
                               "remove it to start afresh")
    if head != SQLITE_MAGIC:
        raise ResultStoreError(f"{path}: not a SQLite database (its header is not 'SQLite format 3')")


def _integrity_check(db: sqlite3.Connection, path: Path) -> None:
    """ResultStoreError with the first problem ``PRAGMA integrity_check`` finds (unlike quick_check it also
    checks every index against its table: a damaged pushes row whose UNIQUE index disagrees)."""
    try:
        first = db.execute("PRAGMA integrity_check(1)").fetchone()
    except sqlite3.DatabaseError as exc:
        raise ResultStoreError(f"{path}: corrupt database: {_one_line(exc)}") from exc
    if first is None or first[0] != "ok":
        problem = _one_line(first[0].replace("*** in database main ***", "")) if first else "no answer"
        raise ResultStoreError(f"{path}: corrupt database (integrity_check: {problem})")


def verify(out_dir: Path) -> Path:
    """Check the campaign database of ``out_dir`` read-only (folder, file, header, integrity_check) without
    changing it; its path, or ResultStoreError."""
    out_dir = Path(out_dir)
    path = out_dir / DB_NAME
    if not out_dir.exists():
        raise ResultStoreError(f"{out_dir}: no such folder")
    if not out_dir.is_dir():
        raise ResultStoreError(f"{out_dir}: not a folder")
    if not path.exists():
        raise ResultStoreError(f"{path}: no campaign database")
    _check_file(path, writable=False)
    try:
        db = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True, timeout=60.0)
    except sqlite3.Error as exc:
        raise ResultStoreError(f"{path}: cannot open: {_one_line(exc)}") from exc
    try:
        _integrity_check(db, path)
    finally:
        db.close()
    return path


class ResultStore:
    """Thread-safe writer of one campaign's database in ``out_dir``; ``check`` runs ``PRAGMA integrity_check``
    on an existing database first (resume, report). ResultStoreError on any fault."""

    def __init__(self, out_dir: Path, check: bool = False) -> None:
        out_dir = Path(out_dir)
        self.path = out_dir / DB_NAME
        self._lock = threading.Lock()
        self.code_version = code_version()  # recorded with every trial this store writes
        self.environment = environment()  # with the campaign row
        self.environment_label = environment_label(self.environment)  # with every trial
        if out_dir.exists() and not out_dir.is_dir():
            raise ResultStoreError(f"{out_dir}: not a folder")
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ResultStoreError(f"{out_dir}: cannot create the folder: {exc.strerror}") from None
        if not os.access(out_dir, os.W_OK | os.X_OK):
            raise ResultStoreError(f"{out_dir}: the folder is not writable (the database writes its journal there)")
        existed = self.path.exists()
        if existed:
            _check_file(self.path)
        try:
            self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None, timeout=60.0)
        except sqlite3.Error as exc:
            raise ResultStoreError(f"{self.path}: cannot open: {_one_line(exc)}") from exc
        try:
            if existed and check:
                _integrity_check(self._db, self.path)
            with self._guard("cannot open"):
                self._db.execute("SELECT count(*) FROM sqlite_master").fetchone()
                self._db.execute("PRAGMA journal_mode=WAL")
                self._db.execute("PRAGMA synchronous=FULL")
                self._db.executescript(SCHEMA)
                columns = {row[1] for row in self._db.execute("PRAGMA table_info(pushes)")}
                if "invalid_reason" not in columns:  # a database of an earlier version
                    self._db.execute("ALTER TABLE pushes ADD COLUMN invalid_reason TEXT")
                for table, column in (("trials", "code_version"), ("trials", "environment"),
                                      ("campaign", "environment")):  # columns later versions added
                    if column not in {row[1] for row in self._db.execute(f"PRAGMA table_info({table})")}:
                        self._db.execute(f"ALTER TABLE {table} ADD COLUMN {column} TEXT")
        except BaseException:
            self._db.close()
            raise

    @contextmanager
    def _guard(self, what: str):
        """Turn a SQLite error into a one-line ResultStoreError: '<database>: <what>: <SQLite error>'."""
        try:
            yield
        except sqlite3.Error as exc:
            raise ResultStoreError(f"{self.path}: {what}: {_one_line(exc)}") from exc

    @contextmanager
    def _transaction(self, what: str):
        """One write transaction under the lock; on an error the ROLLBACK (if SQLite has not rolled back
        already, as after a full disk) never hides the original error."""
        with self._lock, self._guard(what):
            db = self._db
            db.execute("BEGIN IMMEDIATE")
            try:
                yield db
                db.execute("COMMIT")
            except BaseException:
                if db.in_transaction:
                    try:
                        db.execute("ROLLBACK")
                    except sqlite3.Error:
                        pass  # the original error says more
                raise

    def campaign_record(self) -> tuple[str, dict, str] | None:
        """(file hash, resolved parameters, backend) of the stored campaign, or None before the first run."""
        with self._guard("cannot read the campaign"):
            row = self._db.execute("SELECT file_hash, params, backend FROM campaign WHERE id = 1").fetchone()
        return (row[0], json.loads(row[1]), row[2]) if row else None

    def write_campaign(self, name: str, file: str, file_hash: str, code_version: str, spec: dict, params: dict,
                       backend: str) -> None:
        with self._transaction("cannot store the campaign") as db:
            db.execute("INSERT OR REPLACE INTO campaign (id, name, file, file_hash, code_version, spec, params, "
                       "backend, started, environment) VALUES (1, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                       (name, file, file_hash, code_version, json.dumps(spec), json.dumps(params), backend,
                        time.time(), json.dumps(self.environment)))

    def counts(self) -> tuple[int, int, int]:
        """(pushes stored, valid falls, invalid pushes)."""
        with self._guard("cannot read the pushes"):
            n, falls, invalid = self._db.execute(
                "SELECT count(*), coalesce(sum(fell AND valid), 0), coalesce(sum(NOT valid), 0) FROM pushes"
            ).fetchone()
        return int(n), int(falls), int(invalid)

    def done(self) -> set[tuple[str, int, int]]:
        """(mode, repeat, push_index) of every stored VALID push (an invalid one is to be measured again)."""
        with self._guard("cannot read the pushes"):
            return {(m, r, i) for m, r, i in self._db.execute(
                "SELECT mode, repeat, push_index FROM pushes WHERE valid = 1")}

    def stored(self) -> dict[tuple[str, int, int], bool]:
        """(mode, repeat, push_index) -> valid, of every push stored in ``pushes``."""
        with self._guard("cannot read the pushes"):
            return {(m, int(r), int(i)): v == 1 for m, r, i, v in self._db.execute(
                "SELECT mode, repeat, push_index, valid FROM pushes")}

    def new_trial(self, worker: int, robot: str, mode: str, seed: int) -> int:
        with self._transaction("cannot store a trial") as db:
            cur = db.execute("INSERT INTO trials (worker, robot, mode, seed, started, code_version, environment) "
                             "VALUES (?, ?, ?, ?, ?, ?, ?)",
                             (worker, robot, mode, seed, time.time(), self.code_version, self.environment_label))
            return int(cur.lastrowid)

    def mark_walking_fall(self, trial_id: int) -> None:
        """The trial ended in a fall while walking, before its push."""
        with self._transaction(f"cannot update trial {trial_id}") as db:
            db.execute("UPDATE trials SET walking_fall = 1 WHERE id = ?", (trial_id,))

    def note_failure(self, trial_id: int, reason: str) -> None:
        """The stack failed during the trial (its push is stored as invalid)."""
        with self._transaction(f"cannot update trial {trial_id}") as db:
            db.execute("UPDATE trials SET failure = ? WHERE id = ?", (reason, trial_id))

    def _move_steps(self, db: sqlite3.Connection, push_id: int, table: str, to_id: int) -> None:
        db.execute(f"INSERT INTO moved_steps (from_table, from_id, {STEP_COLUMNS}) "
                   f"SELECT ?, ?, {STEP_COLUMNS} FROM steps WHERE push_id = ? ORDER BY id", (table, to_id, push_id))
        db.execute("DELETE FROM steps WHERE push_id = ?", (push_id,))

    def write_push(self, r: PushResult) -> None:
        """Store one push (and its steps) in one transaction; an invalid row stored earlier for the same
        (mode, repeat, push_index) moves to ``invalid_attempts`` in it. A valid row is never replaced."""
        with self._transaction(f"cannot store push {r.mode}/r{r.repeat}/{r.push_index}") as db:
            old = db.execute("SELECT id, valid FROM pushes WHERE mode = ? AND repeat = ? AND push_index = ?",
                             (r.mode, r.repeat, r.push_index)).fetchone()
            if old is not None and old[1] == 1:
                raise ResultStoreError(f"{self.path}: push {r.mode}/r{r.repeat}/{r.push_index} is already stored "
                                       "(valid)")
            if old is not None:
                cur = db.execute(f"INSERT INTO invalid_attempts (push_id, {PUSH_COLUMNS}, replaced) "
                                 f"SELECT id, {PUSH_COLUMNS}, ? FROM pushes WHERE id = ?", (time.time(), old[0]))
                self._move_steps(db, old[0], "invalid_attempts", int(cur.lastrowid))
                db.execute("DELETE FROM pushes WHERE id = ?", (old[0],))
            push_id = self._insert_push(db, "pushes", r)
            db.executemany(
                f"INSERT INTO steps (push_id, {STEP_COLUMNS}) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                [(push_id, s["step_index"], s["t_after_push"], s["size_x"], s["size_y"], s["duration"],
                  s["commanded_x"], s["theta_pitch_e"], s["theta_roll_e"]) for s in r.steps])

    @staticmethod
    def _insert_push(db: sqlite3.Connection, table: str, r: PushResult) -> int:
        """Insert the columns of push ``r`` into ``table``; its row id."""
        cur = db.execute(
            f"INSERT INTO {table} ({PUSH_COLUMNS}) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (r.mode, r.repeat, r.push_index, r.trial_id, r.impulse, r.direction[0], r.direction[1], r.duration,
             r.at_tick, r.phase, int(r.valid), int(r.fell), r.time_to_fall, r.max_tilt,
             len(r.step_sizes), json.dumps(r.step_sizes), time.time(), None if r.valid else r.reason))
        return int(cur.lastrowid)

    def write_training_push(self, r: PushResult) -> None:
        """Store one training push of run (r.mode, r.repeat), valid or not (its steps are not stored)."""
        with self._transaction(f"cannot store training push {r.mode}/r{r.repeat}/{r.push_index}") as db:
            self._insert_push(db, "training_pushes", r)

    def discard_training(self, mode: str, repeat: int) -> None:
        """Mark the stored training pushes of run (mode, repeat) discarded: the run trains again."""
        with self._transaction(f"cannot discard the training of {mode}/r{repeat}") as db:
            db.execute("UPDATE training_pushes SET discarded = ? WHERE mode = ? AND repeat = ? AND discarded IS NULL",
                       (time.time(), mode, repeat))

    def write_exploration(self, mode: str, repeat: int, trial_id: int, walked: float, fell: bool) -> None:
        """Store one self-exploration trial of run (mode, repeat): ``walked`` s, whether it ended in a fall."""
        with self._transaction(f"cannot store an exploration trial of {mode}/r{repeat}") as db:
            db.execute("INSERT INTO explorations (mode, repeat, trial_id, walked, fell, wall_time) "
                       "VALUES (?, ?, ?, ?, ?, ?)", (mode, repeat, trial_id, walked, int(fell), time.time()))

    def discard_explorations(self, mode: str, repeat: int) -> None:
        """Mark the stored exploration trials of run (mode, repeat) discarded: the run explores again."""
        with self._transaction(f"cannot discard the exploration of {mode}/r{repeat}") as db:
            db.execute("UPDATE explorations SET discarded = ? WHERE mode = ? AND repeat = ? AND discarded IS NULL",
                       (time.time(), mode, repeat))

    def discard_run(self, mode: str, repeat: int, reason: str, indexes: set[int] | None = None) -> int:
        """Move the rows of (mode, repeat) from ``pushes`` (and their steps) to ``discarded_pushes`` with
        ``reason`` and the time, in one transaction: all of them, or those of push ``indexes``; returns how
        many pushes moved."""
        with self._transaction(f"cannot discard {mode}/r{repeat}") as db:
            ids = [row[0] for row in db.execute("SELECT id, push_index FROM pushes WHERE mode = ? AND repeat = ? "
                                                "ORDER BY id", (mode, repeat))
                   if indexes is None or row[1] in indexes]
            now = time.time()
            for push_id in ids:
                cur = db.execute(f"INSERT INTO discarded_pushes (push_id, {PUSH_COLUMNS}, discard_reason, discarded) "
                                 f"SELECT id, {PUSH_COLUMNS}, ?, ? FROM pushes WHERE id = ?", (reason, now, push_id))
                self._move_steps(db, push_id, "discarded_pushes", int(cur.lastrowid))
                db.execute("DELETE FROM pushes WHERE id = ?", (push_id,))
        return len(ids)

    def close(self) -> None:
        self._db.close()
