"""Saved learner models: one version folder per update batch, switched atomically.

``<dir>/current`` is a symlink to ``v<NNNNNNNN>/`` holding ``<instance>.lwpr``
(LWPR files, which carry their own parameters and format version) and
``learner.json`` (format name and version, the learner parameters, gradient
references, step and update counts, code version). A save writes a new folder
and then replaces the symlink with ``os.replace``: a crash at any point leaves
the previous complete version in place. The last ``KEEP`` versions are kept.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path

import numpy as np

from services.learning.learner import DIMENSIONS, WalkLearner
from services.learning.lwpr import LWPR, LWPRFileError

FORMAT_NAME = "biped-learner"
FORMAT_VERSION = 1
KEEP = 3


class ModelStoreError(Exception):
    """A model folder that cannot be read: names the path and the problem."""


def not_finite(models: dict[str, LWPR], state: dict) -> str | None:
    """Where a learner (its models and its state: references) holds NaN or inf, or None."""
    for axis, value in state.get("xi_ref", {}).items():
        if not math.isfinite(value):
            return f"reference {axis} = {value}"
    for name, model in models.items():
        for k, sub in enumerate(model.subs):
            for field, values in sub.export().items():
                if not np.isfinite(values).all():
                    return f"model {name}, output {k}, field {field}"
        for label, values in (("norm_in", model.norm_in), ("norm_out", model.norm_out)):
            if not np.isfinite(values).all():
                return f"model {name}, {label}"
    return None


class ModelStore:
    def __init__(self, directory: Path) -> None:
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)

    @property
    def current(self) -> Path | None:
        link = self.dir / "current"
        return link.resolve() if link.is_symlink() and link.resolve().is_dir() else None

    def save(self, learner: WalkLearner) -> Path:
        """Write a new version and make it current; return its folder. A model that is not finite is never
        saved (ModelStoreError)."""
        problem = not_finite(learner.models, learner.state())
        if problem:
            raise ModelStoreError(f"{self.dir}: refusing to save a learner that is not finite ({problem})")
        version = learner.n_updates
        final = self.dir / f"v{version:08d}"
        tmp = self.dir / f".tmp-v{version:08d}-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        for name, model in learner.models.items():
            model.save(tmp / f"{name}.lwpr")
        meta = {"format": FORMAT_NAME, "version": FORMAT_VERSION, **learner.state()}
        (tmp / "learner.json").write_text(json.dumps(meta, indent=1))
        shutil.rmtree(final, ignore_errors=True)
        os.replace(tmp, final)
        link_tmp = self.dir / f".current-{os.getpid()}"
        link_tmp.unlink(missing_ok=True)
        link_tmp.symlink_to(final.name)
        os.replace(link_tmp, self.dir / "current")
        for old in sorted(self.dir.glob("v*"))[:-KEEP]:
            shutil.rmtree(old, ignore_errors=True)
        return final

    def load(self, folder: Path | None = None) -> tuple[dict, dict[str, LWPR]] | None:
        """(meta, models) of ``folder`` (default: current), or None if nothing was saved yet."""
        folder = folder or self.current
        if folder is None:
            return None
        try:
            meta = json.loads((folder / "learner.json").read_text())
        except (OSError, ValueError) as exc:
            raise ModelStoreError(f"{folder}: unreadable learner.json ({exc})") from None
        if meta.get("format") != FORMAT_NAME or meta.get("version") != FORMAT_VERSION:
            raise ModelStoreError(f"{folder}: not a {FORMAT_NAME} v{FORMAT_VERSION} folder "
                                  f"(format {meta.get('format')!r}, version {meta.get('version')!r})")
        try:
            models = {name: LWPR.load(folder / f"{name}.lwpr") for name in DIMENSIONS}
        except LWPRFileError as exc:
            raise ModelStoreError(str(exc)) from None
        problem = not_finite(models, meta)
        if problem:
            raise ModelStoreError(f"{folder}: the saved learner is not finite ({problem}); not loaded")
        return meta, models

    def restore_into(self, learner: WalkLearner) -> bool:
        """Load the current version into ``learner``; False if there is none."""
        loaded = self.load()
        if loaded is None:
            return False
        learner.restore(*loaded)
        return True

    def reset(self) -> None:
        """Forget everything learned."""
        for p in list(self.dir.iterdir()):
            if p.is_symlink() or p.is_file():
                p.unlink()
            else:
                shutil.rmtree(p)
