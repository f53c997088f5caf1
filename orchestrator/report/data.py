"""Read a campaign folder's ``results.sqlite`` (schema in :mod:`orchestrator.results`) into plain rows and
arrays; the only module of the report that speaks SQL."""

from __future__ import annotations

import json
import math
import sqlite3
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from orchestrator.provenance import environment_label


@dataclass(frozen=True)
class Campaign:
    """The campaign row; every field "unknown" if the database has none."""

    name: str
    file: str
    file_hash: str  # sha256 of the campaign TOML
    code_version: str
    backend: str  # "services" | "in-process"
    params: dict | None  # the resolved parameter tree the stacks ran with (orchestrator/params.py)
    trial_code_versions: dict[str, int] = field(default_factory=dict)  # code version -> trials it measured
    environment: str = "not recorded"  # the numerical environment's label (orchestrator/provenance.py)
    trial_environments: dict[str, int] = field(default_factory=dict)  # environment label -> trials it measured
    exploration: dict[str, Exploration] = field(default_factory=dict)  # learning mode -> its self-exploration
    learn_from_pushes: bool = True  # False: the learners were frozen from their first measured push on
    training: dict[str, Training] = field(default_factory=dict)  # learning mode -> its training pushes


@dataclass(frozen=True)
class Training:
    """A learning mode's training pushes before its measured ones, over its runs (repeats)."""

    runs: int
    pushes: int  # valid training pushes
    invalid: int
    falls: int
    first_quarter: tuple[int, int]  # (falls, valid pushes) of the first quarter of each run's training pushes
    last_quarter: tuple[int, int]  # the same, last quarter


def _training(rows: list[tuple]) -> dict[str, Training]:
    """Per mode, the summary of its (mode, repeat, push_index, valid, fell) training rows."""
    out = {}
    for mode in dict.fromkeys(r[0] for r in rows):
        mine = [r for r in rows if r[0] == mode]
        valid = [r for r in mine if r[3] == 1]
        count = {rep: max(r[2] for r in mine if r[1] == rep) + 1 for rep in {r[1] for r in mine}}
        quarter = {rep: math.ceil(n / 4) for rep, n in count.items()}
        first_q = [r for r in valid if r[2] < quarter[r[1]]]
        last_q = [r for r in valid if r[2] >= count[r[1]] - quarter[r[1]]]
        out[mode] = Training(len(count), len(valid), len(mine) - len(valid), sum(r[4] for r in valid),
                             (sum(r[4] for r in first_q), len(first_q)), (sum(r[4] for r in last_q), len(last_q)))
    return out


@dataclass(frozen=True)
class Exploration:
    """A learning mode's self-exploration before its first push, over its runs (repeats)."""

    runs: int
    trials: int
    walked: float  # s, summed over the runs
    falls: int


@dataclass(frozen=True)
class ModePushes:
    """One mode's valid pushes in the order stored, and its number of invalid pushes."""

    keys: list[tuple[int, int]]  # (repeat, push_index): the same push in every mode
    impulse: np.ndarray  # N·s
    fell: np.ndarray  # bool
    recovery_steps: list[int | None]  # steps within the outcome window
    step_sizes: list[list[list[float]]]  # measured [x, y] of those steps (m)
    steps: dict[tuple[int, int], np.ndarray]  # (repeat, push_index) of each survived push with step rows ->
    # (steps, 2) array of [size_x - commanded_x (m), theta_pitch_e (rad)], ordered by time after the push
    invalid: int  # pushes with valid != 1
    walking_falls: int  # trials that ended in a fall before their push (the push was retried)
    follows_survived: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # bool per push: it came in
    # the trial of the repeat's previous push, which the robot survived (so it was still walking from that one)
    phase: np.ndarray = field(default_factory=lambda: np.zeros(0))  # CPG gait phase at the push (rad), NaN if unknown

    def fell_by_key(self) -> dict[tuple[int, int], bool]:
        """(repeat, push_index) -> fell."""
        return dict(zip(self.keys, self.fell.tolist()))

    def follows_by_key(self) -> dict[tuple[int, int], bool]:
        """(repeat, push_index) -> the push followed a survived push in the same trial."""
        return dict(zip(self.keys, self.follows_survived.tolist()))


def read_campaign(path: Path) -> tuple[Campaign, dict[str, ModePushes]]:
    """The campaign row and, per mode with at least one push row, its pushes."""
    if not path.exists():
        raise FileNotFoundError(path)
    db = sqlite3.connect(path)
    try:
        columns = {table: {r[1] for r in db.execute(f"PRAGMA table_info({table})")} for table in ("campaign", "trials")}
        environment = ", environment" if "environment" in columns["campaign"] else ", NULL"
        row = db.execute("SELECT name, file, file_hash, code_version, backend, params, spec" + environment +
                         " FROM campaign WHERE id = 1").fetchone()
        tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        explored = [] if "explorations" not in tables else db.execute(
            "SELECT mode, COUNT(DISTINCT repeat), COUNT(*), SUM(walked), SUM(fell) FROM explorations "
            "WHERE discarded IS NULL GROUP BY mode").fetchall()
        trained = [] if "training_pushes" not in tables else db.execute(
            "SELECT mode, repeat, push_index, valid, fell FROM training_pushes WHERE discarded IS NULL "
            "ORDER BY id").fetchall()
        walking = dict(db.execute("SELECT mode, SUM(walking_fall) FROM trials GROUP BY mode"))
        versions, environments = ({} if column not in columns["trials"] else dict(db.execute(
            f"SELECT {column}, COUNT(*) FROM trials WHERE {column} IS NOT NULL GROUP BY {column}"))
            for column in ("code_version", "environment"))
        invalid = dict(db.execute("SELECT mode, COUNT(*) FROM pushes WHERE valid != 1 OR valid IS NULL GROUP BY mode"))
        valid = db.execute("SELECT mode, repeat, push_index, impulse, fell, recovery_steps, step_sizes, phase, "
                           "trial_id FROM pushes WHERE valid = 1 ORDER BY id").fetchall()
        step_rows = db.execute(
            "SELECT p.mode, p.repeat, p.push_index, s.size_x, s.commanded_x, s.theta_pitch_e FROM steps s "
            "JOIN pushes p ON p.id = s.push_id WHERE p.valid = 1 AND p.fell = 0 "
            "ORDER BY s.push_id, s.t_after_push, s.step_index").fetchall()
    finally:
        db.close()
    pushes: dict[str, list[tuple]] = {m: [] for m in invalid}
    for mode, *push in valid:
        pushes.setdefault(mode, []).append(push)
    steps: dict[str, dict[tuple[int, int], list[tuple[float, float]]]] = {}
    for mode, repeat, index, sx, cx, pitch in step_rows:
        steps.setdefault(mode, {}).setdefault((repeat, index), []).append((sx - cx, pitch))
    spec = json.loads(row[6]) if row and row[6] else {}
    campaign = Campaign(*row[:5], json.loads(row[5]) if row[5] else None, versions,
                        environment_label(json.loads(row[7])) if row[7] else "not recorded", environments,
                        {m: Exploration(int(runs), int(n), float(walked), int(falls))
                         for m, runs, n, walked, falls in explored},
                        bool(spec.get("explore", {}).get("learn_from_pushes", True)), _training(trained)) if row else \
        Campaign("unknown", "unknown", "unknown", "unknown", "unknown", None)
    return campaign, {m: ModePushes(
        keys=[(repeat, index) for repeat, index, *_ in rows],
        impulse=np.array([r[2] for r in rows], dtype=float),
        fell=np.array([bool(r[3]) for r in rows], dtype=bool),
        recovery_steps=[r[4] for r in rows],
        step_sizes=[json.loads(r[5]) if r[5] else [] for r in rows],
        steps={key: np.array(v, dtype=float) for key, v in steps.get(m, {}).items()},
        invalid=int(invalid.get(m, 0)), walking_falls=int(walking.get(m) or 0),
        follows_survived=_follows_survived(rows),
        phase=np.array([np.nan if r[6] is None else r[6] for r in rows], dtype=float)) for m, rows in pushes.items()}


def _follows_survived(rows: list[tuple]) -> np.ndarray:
    """Per push row (repeat, push_index, ..., trial_id last): whether the repeat's previous push was in the same
    trial (a fall ends a trial, so that push was survived)."""
    last_trial: dict[int, int] = {}  # repeat -> trial_id of its latest push so far
    out = np.zeros(len(rows), dtype=bool)
    for i in sorted(range(len(rows)), key=lambda i: (rows[i][0], rows[i][1])):
        repeat, trial = rows[i][0], rows[i][-1]
        out[i] = trial is not None and last_trial.get(repeat) == trial
        last_trial[repeat] = trial
    return out
