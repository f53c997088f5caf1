"""Reading a recording back with Rerun's own reader (rerun.chunk.RrdReader): per entity, what was logged
at which tick, and its value at any tick (latest-at, as the viewer shows it, with flat Clears)."""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

CLEAR = "Clear:is_recursive"


class RecordingError(ValueError):
    """A file that is not a readable recording of a robot."""


@dataclass
class Entity:
    """One entity path's static components and its rows on the ``tick`` timeline (sorted; None = cleared)."""

    static: dict[str, list] = field(default_factory=dict)
    ticks: list[int] = field(default_factory=list)
    times: list[float] = field(default_factory=list)  # s, the ``time`` timeline
    rows: list[dict | None] = field(default_factory=list)

    def at(self, tick: int, component: str):
        """The component's latest value at ``tick`` (a list, one item per instance), or None."""
        i = bisect.bisect_right(self.ticks, tick) - 1
        while i >= 0:
            row = self.rows[i]
            if row is None:
                return None
            if component in row:
                return row[component]
            i -= 1
        return self.static.get(component)


def _column(batch: pa.RecordBatch, name: str) -> list:
    col = batch.column(name)
    if pa.types.is_duration(col.type) or pa.types.is_timestamp(col.type):
        col = col.cast(pa.int64())
    return col.to_pylist()


def read_recording(path: Path) -> dict[str, Entity]:
    """Every entity of the first recording in the .rrd at ``path``, by entity path (no leading '/')."""
    try:
        store = RrdReader(str(path)).store()
        chunks = list(store.stream())
    except Exception as exc:  # the reader's own errors: not an .rrd, truncated header, ...
        raise RecordingError(f"{path}: not a readable Rerun recording ({exc})") from None
    loose: dict[str, list[tuple[int, float, dict | None]]] = {}
    entities: dict[str, Entity] = {}
    for chunk in chunks:
        path_ = chunk.entity_path.lstrip("/")
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if ":" in n]
        ent = entities.setdefault(path_, Entity())
        if chunk.is_static:
            for n in names:
                ent.static[n] = _column(batch, n)[-1]
            continue
        if "tick" not in batch.schema.names:
            continue
        ticks = _column(batch, "tick")
        times = _column(batch, "time") if "time" in batch.schema.names else [None] * len(ticks)
        values = {n: _column(batch, n) for n in names}
        for i, tick in enumerate(ticks):
            if tick is None:
                continue
            row = {n: v[i] for n, v in values.items() if v[i] is not None}
            loose.setdefault(path_, []).append((tick, None if CLEAR in row else row, times[i]))
    for path_, rows in loose.items():
        rows.sort(key=lambda r: r[0])
        ent = entities[path_]
        ent.ticks = [r[0] for r in rows]
        ent.rows = [r[1] for r in rows]
        ent.times = [None if r[2] is None else r[2] * 1e-9 for r in rows]
    return entities


def robot_frames(entities: dict[str, Entity]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(ticks (n,), times s (n,), box centres (n, boxes, 3) m, quaternions (n, boxes, 4) x y z w) of the robot."""
    robot = entities.get("world/robot")
    if robot is None or not robot.ticks:
        raise RecordingError("the recording holds no robot frames (entity world/robot)")
    keep = [i for i, r in enumerate(robot.rows) if r is not None and "Boxes3D:centers" in r]
    centres = np.array([robot.rows[i]["Boxes3D:centers"] for i in keep], dtype=float)
    quats = np.array([robot.rows[i]["Boxes3D:quaternions"] for i in keep], dtype=float)
    return (np.array([robot.ticks[i] for i in keep]), np.array([robot.times[i] for i in keep], dtype=float),
            centres, quats)
