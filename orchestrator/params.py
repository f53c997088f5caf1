"""The parameter tree of a stack: every part's parameters in one typed, stored, handed-on object.

``StackParams`` has one section per part, each that part's own Struct::

    sim           plant.sim.config.SimConfig              (plant: physics, servos, noise)
    cpg           services.motion.cpg.CPGParams           (motion)
    capture_step  services.analytic.capture_step.CaptureStepParams  (analytic)
    estimator     services.estimation.estimator.EstimatorParams     (estimation)
    learner       services.learning.learner.LearnerParams (learning; gradient nested)

Resolution: the defaults, then a campaign file's ``[params.<section>]`` tables, then a
``--params`` value (a JSON object or a TOML/JSON file of the same shape). The resolved tree is
stored with every campaign and trial result, the in-process stack is built from it, and the
services get it as ``BIPED_PARAMS`` (``services.runtime.params``). `biped params` prints it.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import msgspec

from interfaces.params import Params
from orchestrator.arguments import UsageError
from plant.sim.config import SimConfig
from services.analytic.capture_step import CaptureStepParams
from services.estimation.estimator import EstimatorParams
from services.learning.learner import LearnerParams
from services.motion.cpg import CPGParams
from services.runtime.params import VARIABLE, ParamsError, convert, decode_tree


class StackParams(Params):
    """One value of every parameter of a stack (module docstring)."""

    sim: SimConfig = msgspec.field(default_factory=SimConfig)
    cpg: CPGParams = msgspec.field(default_factory=CPGParams)
    capture_step: CaptureStepParams = msgspec.field(default_factory=CaptureStepParams)
    estimator: EstimatorParams = msgspec.field(default_factory=EstimatorParams)
    learner: LearnerParams = msgspec.field(default_factory=LearnerParams)


def merged(base: dict, update: dict) -> dict:
    """``base`` with ``update`` laid over it, nested objects merged key by key."""
    out = dict(base)
    for key, value in update.items():
        out[key] = merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def resolve(*layers: dict, where: str = "params") -> StackParams:
    """The tree from partial trees (builtins), later layers winning; ParamsError names a bad field."""
    tree: dict = {}
    for layer in layers:
        tree = merged(tree, layer)
    return convert(tree, StackParams, where)


def overrides(value: str) -> dict:
    """A ``--params`` value: a JSON object, or the path of a .toml or .json file holding one."""
    text = value.strip()
    if text.startswith("{"):
        return decode_tree(text, "--params")
    path = Path(value)
    try:
        data = path.read_text()
    except OSError as exc:
        raise ParamsError(f"--params: {value}: not a JSON object and not a readable file ({exc.strerror})") from None
    if path.suffix == ".toml":
        try:
            return decode_tree(msgspec.json.encode(tomllib.loads(data)).decode(), str(path))
        except tomllib.TOMLDecodeError as exc:
            raise ParamsError(f"{path}: (syntax): {exc}") from None
    return decode_tree(data, str(path))


def to_builtins(params: StackParams) -> dict:
    """The tree as JSON values (what is stored with results: tuples become lists)."""
    return msgspec.json.decode(msgspec.json.encode(params))


def service_env(params: StackParams) -> dict[str, str]:
    """The environment that hands ``params`` to the services of a stack."""
    return {VARIABLE: msgspec.json.encode(params).decode()}


def add_params_argument(parser) -> None:
    """The ``--params`` option every command that builds a stack takes."""
    parser.add_argument("--params", default=None, metavar="JSON|FILE",
                        help="parameter overrides: a JSON object of sections (sim, cpg, capture_step, estimator, "
                             "learner) or a .toml/.json file of them; `biped params` prints every default")


def campaign_params(path: Path | None) -> dict:
    """The [params] tree of a campaign file as builtins ({} without one); a file that cannot be run is a
    UsageError (its one-line CampaignError)."""
    if path is None:
        return {}
    from orchestrator.campaign import CampaignError, load

    try:
        return to_builtins(load(Path(path))[0].params)
    except CampaignError as exc:
        raise UsageError(str(exc)) from None


def params_from_args(args, *layers: dict) -> StackParams:
    """The tree of ``layers`` plus ``args.params``; a bad value is a UsageError (one line naming it, exit 2)."""
    try:
        return resolve(*layers, overrides(args.params) if args.params else {})
    except ParamsError as exc:
        raise UsageError(str(exc)) from None
