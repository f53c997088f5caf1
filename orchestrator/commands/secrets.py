"""`biped secrets --out DIR`: fresh bus credentials for one stack (services/runtime/security.py).

Writes, each mode 0600: ``credentials.txt`` (the Zenoh usrpwd dictionary: the router's
``dictionary_file``, and BIPED_ZENOH_CREDENTIALS for host-side clients such as
``biped status``) and ``<role>.env`` per role (BIPED_ZENOH_USER / BIPED_ZENOH_PASSWORD, the
docker-compose ``env_file`` of that service). ``--acl`` prints the router's
``access_control`` block instead (JSON5; docker/router.json5 holds a copy).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from services.runtime import security


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", metavar="DIR", help="directory to write to (e.g. docker/secrets)")
    parser.add_argument("--acl", action="store_true", help="print the router's access_control JSON and exit")


def acl_text(indent: str = "  ") -> str:
    """The ``"access_control": {...}`` member for a router config, one rule, subject or policy a line."""
    acl = security.access_control()
    lines = [f'{indent}"access_control": {{']
    for name, value in acl.items():
        if isinstance(value, list):
            items = [f"{indent * 3}{json.dumps(v)}," for v in value]
            lines += [f'{indent * 2}"{name}": [', *items, f"{indent * 2}],"]
        else:
            lines.append(f'{indent * 2}"{name}": {json.dumps(value)},')
    return "\n".join([*lines, f"{indent}}}"])


def write_secrets(out: Path) -> list[Path]:
    """Generate credentials into ``out``: the dictionary and one env file per role (all 0600)."""
    creds = security.generate_credentials()
    written = [security.write_credentials(security.stack_credentials(out), creds)]
    written += [security.write_private(out / f"{user}.env", security.env_file(user, pw)) for user, pw in creds.items()]
    return written


def main(args: argparse.Namespace) -> int:
    if args.acl:
        print(acl_text())
        return 0
    if not args.out:
        print("biped secrets: give --out DIR (or --acl)", file=sys.stderr)
        return 2
    try:
        written = write_secrets(Path(args.out))
    except OSError as exc:
        print(f"biped secrets: cannot write to {args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    print(f"secrets: {', '.join(p.name for p in written)} in {args.out} (mode 0600; keep them out of git)")
    return 0
