"""`biped learning reset|export|import`: manage a robot's learned models (see store.py)."""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from services.learning.learner import WalkLearner
from services.learning.learner import LearnerParams
from services.learning.service import model_dir
from services.runtime.params import section_from_env
from services.learning.store import ModelStore, ModelStoreError


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default="r0", help="robot whose models")
    parser.add_argument("--dir", type=Path, help="model folder (default BIPED_LEARNING_DIR/<robot>)")
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    sub.add_parser("reset", help="forget everything learned (the next start learns from zero)")
    sub.add_parser("show", help="print the current version's counts and parameters")
    exp = sub.add_parser("export", help="copy the current version to a folder")
    exp.add_argument("dest", type=Path, help="folder to export to")
    imp = sub.add_parser("import", help="make a previously exported folder the current version")
    imp.add_argument("src", type=Path, help="folder exported before")


def main(args: argparse.Namespace) -> int:
    store = ModelStore(args.dir or model_dir(args.robot))
    try:
        if args.action == "reset":
            store.reset()
            print(f"reset: {store.dir} is empty")
        elif args.action == "show":
            loaded = store.load()
            if loaded is None:
                print(f"{store.dir}: nothing learned yet")
            else:
                meta, models = loaded
                print(f"{store.current}: {meta['n_updates']} updates over {meta['n_steps']} steps; "
                      f"fields {', '.join(f'{k}={sum(m.n_rfs)}' for k, m in models.items())}; eta {meta['params']['eta']}")
        elif args.action == "export":
            if store.current is None:
                print(f"biped learning: {store.dir}: nothing to export", file=sys.stderr)
                return 2
            shutil.copytree(store.current, args.dest)
            print(f"exported {store.current} -> {args.dest}")
        else:
            loaded = store.load(args.src)
            if loaded is None:
                raise ModelStoreError(f"{args.src}: not a model folder")
            learner = WalkLearner(section_from_env("learner", LearnerParams))
            learner.restore(*loaded)
            print(f"imported {args.src} -> {store.save(learner)}")
    except ModelStoreError as exc:
        print(f"biped learning: {exc}", file=sys.stderr)
        return 2
    return 0
