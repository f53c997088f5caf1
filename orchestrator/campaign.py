"""Campaign files: what a push experiment does, validated before anything starts.

A campaign is a TOML file (see ``campaigns/quick.toml``)::

    name = "quick"                      # letters, digits, _ . - : the folder runs/<name>
    modes = ["open_loop", "analytic"]   # controller modes to compare
    seed = 0                            # seeds the push plan and the plant of every trial
    repeats = 1                         # independent repetitions of the whole plan (a learning
                                        # mode learns from zero in each: the paper's Fig. 6 seeds)
    workers = 1                         # parallel stacks (robots w0, w1, ...); also the blocks each
                                        # non-learning mode's trials are split into (--workers runs
                                        # them on more or fewer stacks and measures the same)
    record_steps = false                # one row per step in the database

    [walk]
    step_size = 0.0                     # commanded sagittal step size, m/step (0 = in place)
    startup = 6.0                       # s from Reset to the first push (CPG start-up ramp)

    [push]
    count = 20                          # pushes per mode
    impulse = { uniform = [0.5, 4.0] }  # N s (at most 100); or { values = [1.0, 2.0, 3.0] } (cycled)
    direction = [1.0, 0.0]              # world x, y; [1, 0] = from behind
    duration = 0.1                      # s
    window = 3.0                        # s without a fall after the push = survived
    settle = 3.5                        # s, minimum time between two pushes (>= window)
    jitter = 0.9                        # s (at most 60), uniform random extra delay: random gait phase

    [explore]                           # self-exploration before a learning run's first push:
    duration = 0.0                      # s walked without pushes, learning (0 = none); the learner
                                        # disturbs its own steps as [params.learner.explore] says
    trial = 60.0                        # s per exploration trial (a fall ends one sooner)
    learn_from_pushes = true            # false: the learner is frozen from the first measured push on,
                                        # so the pushes measure only what exploring (and training) taught it

    [train]                             # training pushes before a learning run's measured pushes:
    pushes = 0                          # pushes it learns from first (0 = none), drawn as [push] says but
                                        # from their own seeds and trials, stored apart (training_pushes)

    [params.learner]                    # any section of the parameter tree (orchestrator/params.py):
    eta = 0.15                          # sim, cpg, capture_step, estimator, learner; unset fields keep
    theta_source = "trunk"              # their defaults (`biped params` prints them all)

    [params.learner.gradient]
    lean_deadband = 0.03

At most ``MAX_PLANNED_PUSHES`` pushes ((modes x count + learning modes x
train.pushes) x repeats), checked before planning. A fall ends the trial: the
plant is reset and the campaign goes on with the next push after ``startup``. The impulses and delays are drawn once from
``seed`` and are the same for every mode (a paired comparison).
"""

from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import msgspec
import numpy as np

from interfaces import LEARNING_MODES, Mode
from orchestrator.params import StackParams

MAX_PLANNED_PUSHES = 200_000  # (modes x push.count + learning modes x train.pushes) x repeats, checked before planning
TRAIN_STREAM = 1_000_033  # seed-sequence word that sets training draws and trials apart from the measured ones
MAX_IMPULSE = 100.0  # N s: the Push message's limit (interfaces.experiment.Push.impulse)
MAX_JITTER = 60.0  # s
MAX_FILE_BYTES = 4 << 20  # a campaign file is read whole: 4 MiB at most
NAME_RE = re.compile(r"[A-Za-z0-9_.-]+")  # a campaign name is a folder name: runs/<name>
ImpulseNs = Annotated[float, msgspec.Meta(ge=0.0, le=MAX_IMPULSE)]  # N s


class CampaignError(ValueError):
    """A campaign file that cannot be run; the message is one line: file: key: reason."""


class Impulse(msgspec.Struct, forbid_unknown_fields=True):
    uniform: Annotated[list[ImpulseNs], msgspec.Meta(min_length=2, max_length=2)] | None = None
    values: Annotated[list[ImpulseNs], msgspec.Meta(min_length=1, max_length=100_000)] | None = None


class Walk(msgspec.Struct, forbid_unknown_fields=True):
    step_size: Annotated[float, msgspec.Meta(ge=-0.1, le=0.15)] = 0.0
    startup: Annotated[float, msgspec.Meta(ge=0.0, le=60.0)] = 6.0


class PushSchedule(msgspec.Struct, forbid_unknown_fields=True):
    count: Annotated[int, msgspec.Meta(ge=1, le=100_000)]
    impulse: Impulse
    direction: Annotated[list[float], msgspec.Meta(min_length=2, max_length=2)] = msgspec.field(
        default_factory=lambda: [1.0, 0.0])
    duration: Annotated[float, msgspec.Meta(gt=0.0, le=2.0)] = 0.1
    window: Annotated[float, msgspec.Meta(gt=0.0, le=30.0)] = 3.0
    settle: Annotated[float, msgspec.Meta(gt=0.0, le=60.0)] = 3.5
    jitter: Annotated[float, msgspec.Meta(ge=0.0, le=MAX_JITTER)] = 0.9


class Explore(msgspec.Struct, forbid_unknown_fields=True):
    duration: Annotated[float, msgspec.Meta(ge=0.0, le=36_000.0)] = 0.0  # s
    trial: Annotated[float, msgspec.Meta(gt=0.0, le=3600.0)] = 60.0  # s
    learn_from_pushes: bool = True


class Train(msgspec.Struct, forbid_unknown_fields=True):
    pushes: Annotated[int, msgspec.Meta(ge=0, le=MAX_PLANNED_PUSHES)] = 0


class Campaign(msgspec.Struct, forbid_unknown_fields=True):
    name: Annotated[str, msgspec.Meta(min_length=1, max_length=64)]
    modes: Annotated[list[Mode], msgspec.Meta(min_length=1)]
    push: PushSchedule
    seed: Annotated[int, msgspec.Meta(ge=0)] = 0
    repeats: Annotated[int, msgspec.Meta(ge=1, le=1000)] = 1
    workers: Annotated[int, msgspec.Meta(ge=1, le=16)] = 1
    record_steps: bool = False
    walk: Walk = msgspec.field(default_factory=Walk)
    explore: Explore = msgspec.field(default_factory=Explore)
    train: Train = msgspec.field(default_factory=Train)
    params: StackParams = msgspec.field(default_factory=StackParams)


@dataclass(frozen=True)
class PlannedPush:
    mode: str
    repeat: int  # 0.. repeats-1
    index: int  # 0.. count-1 within the mode and repeat
    impulse: float  # N s
    delay: float  # s after the earliest allowed time (startup or settle): the random phase


def learner_folder(models_dir: Path, mode: str, repeat: int) -> Path:
    """Where a learning run (mode, repeat) keeps its learner below a campaign's ``<out>/models``: the learning
    service's BIPED_LEARNING_DIR, and the folder the in-process backend saves to."""
    return models_dir / f"{mode}-r{repeat}"


def _validate(c: Campaign) -> tuple[str, str] | None:
    """Checks the types cannot express: (key, reason) or None."""
    if not NAME_RE.fullmatch(c.name) or c.name.startswith(".") or ".." in c.name:
        return "name", (f"{c.name!r}: only letters, digits, '_', '.' and '-', no leading '.' and no '..' "
                        "(it names the folder runs/<name>)")
    learners = len(set(c.modes) & set(LEARNING_MODES))
    planned = (len(c.modes) * c.push.count + learners * c.train.pushes) * c.repeats
    if planned > MAX_PLANNED_PUSHES:
        return "push.count", (f"(modes x count + learning modes x train.pushes) x repeats = ({len(c.modes)} x "
                              f"{c.push.count} + {learners} x {c.train.pushes}) x {c.repeats} = {planned} "
                              f"pushes planned, at most {MAX_PLANNED_PUSHES} allowed")
    imp = c.push.impulse
    if (imp.uniform is None) == (imp.values is None):
        return "push.impulse", "give exactly one of 'uniform = [lo, hi]' or 'values = [...]'"
    if imp.uniform is not None and not imp.uniform[0] < imp.uniform[1]:
        return "push.impulse.uniform", f"needs lo < hi, got {imp.uniform}"
    largest = imp.uniform[1] if imp.uniform is not None else max(imp.values)
    if largest > c.params.sim.max_push_impulse:
        return "push.impulse", (f"{largest} N s is above the plant's max_push_impulse "
                                f"({c.params.sim.max_push_impulse} N s; raise it in [params.sim])")
    if c.push.settle < c.push.window:
        return "push.settle", f"must be >= push.window ({c.push.window} s) so each outcome is decided first"
    if not all(math.isfinite(v) for v in c.push.direction):
        return "push.direction", f"must be finite, got {c.push.direction}"
    if math.hypot(*c.push.direction) == 0.0:
        return "push.direction", "must not be zero"
    if len(set(c.modes)) != len(c.modes):
        return "modes", f"duplicate modes in {c.modes}"
    if (c.explore.duration > 0 or not c.explore.learn_from_pushes) and not learners:
        return "explore", f"explores or freezes a learner, but none of {c.modes} learns"
    if c.train.pushes > 0 and not learners:
        return "train.pushes", f"trains a learner, but none of {c.modes} learns"
    if not c.explore.learn_from_pushes and c.explore.duration == 0 and c.train.pushes == 0:
        return "explore.learn_from_pushes", ("false needs explore.duration > 0 or train.pushes > 0 (a learner "
                                             "frozen at zero learns nothing)")
    return None


def load(path: Path) -> tuple[Campaign, str]:
    """Parse and validate a campaign file -> (campaign, sha256 of its bytes); CampaignError on any problem."""
    try:
        with Path(path).open("rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise CampaignError(f"{path}: cannot read: {exc.strerror}") from None
    if len(data) > MAX_FILE_BYTES:
        raise CampaignError(f"{path}: (file): larger than {MAX_FILE_BYTES} bytes, not a campaign file")
    try:
        campaign = msgspec.toml.decode(data, type=Campaign)
    except msgspec.ValidationError as exc:
        text = str(exc)
        reason, _, where = text.partition(" - at `$")
        key = where.rstrip("`").lstrip(".") or "(top level)"
        raise CampaignError(f"{path}: {key}: {reason}") from None
    except msgspec.DecodeError as exc:
        raise CampaignError(f"{path}: (syntax): {exc}") from None
    problem = _validate(campaign)
    if problem:
        raise CampaignError(f"{path}: {problem[0]}: {problem[1]}")
    return campaign, hashlib.sha256(data).hexdigest()


def plan_training(c: Campaign, mode: str, repeat: int) -> list[PlannedPush]:
    """The training pushes of learning run (``mode``, ``repeat``): ``train.pushes`` drawn as ``plan`` draws the
    measured ones, from their own stream (the same for every learning mode)."""
    impulses, delays = _draws(c, np.random.default_rng([c.seed, repeat, TRAIN_STREAM]), c.train.pushes)
    return [PlannedPush(mode, repeat, i, round(float(impulses[i]), 4), round(float(delays[i]), 3))
            for i in range(c.train.pushes)]


def _draws(c: Campaign, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` impulses (N s) and delays (s) as ``[push]`` says."""
    if c.push.impulse.uniform is not None:
        impulses = rng.uniform(*c.push.impulse.uniform, n)
    else:
        impulses = np.resize(np.array(c.push.impulse.values, dtype=float), n)
    delays = rng.uniform(0.0, c.push.jitter, n) if c.push.jitter > 0 else np.zeros(n)
    return impulses, delays


def plan(c: Campaign) -> list[PlannedPush]:
    """Every push of the campaign; each repeat has its own draws, the same for every mode."""
    n = c.push.count
    draws = [_draws(c, np.random.default_rng([c.seed, r]), n) for r in range(c.repeats)]
    return [PlannedPush(mode, r, i, round(float(imp[i]), 4), round(float(dl[i]), 3))
            for mode in c.modes for r, (imp, dl) in enumerate(draws) for i in range(n)]
