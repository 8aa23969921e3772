"""``roombots lift FILE.json [--json]``: a cooperative lift (issue 16) from the request object
of ``POST /v1/lifts``; exit status 1 when the lift is refused (its status says why)."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from pathlib import Path

from cli.common import print_json
from roombots.model.constants import Connection
from roombots.planning.roadmap import Roadmap


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the lift subcommand."""
    p = sub.add_parser("lift", help="two metamodules lift one large plate (docs/lift.md)",
                       description="Plan, time and check a cooperative lift from a JSON file "
                       "holding the body of POST /v1/lifts ('-' reads standard input).")
    p.add_argument("file", help="request JSON file, or - for standard input")
    p.add_argument("--json", action="store_true", help="print the answer as one JSON object")
    p.add_argument("--db", default=None,
                   help="cloud database whose roadmap serves the walks of a lift in legs "
                   "(target.allow_regrip; default $ROOMBOTS_DB or the default database)")
    p.set_defaults(handler=run_lift)


def run_lift(args: argparse.Namespace) -> int:
    from roombots.room.lift_view import plan_lift_json

    text = sys.stdin.read() if args.file == "-" else Path(args.file).read_text()
    try:
        body = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{args.file}: expected a JSON object ({exc})") from None
    if not isinstance(body, dict):
        raise ValueError(f"{args.file}: expected a JSON object")
    with contextlib.ExitStack() as stack:

        def roadmap(conn: Connection) -> Roadmap:
            """The database's roadmap, opened only when a regrip's walks need it."""
            from db import DEFAULT_DB_PATH
            from db.store import open_store

            path = args.db or os.environ.get("ROOMBOTS_DB") or str(DEFAULT_DB_PATH)
            store = stack.enter_context(open_store(path))
            return store.roadmap(conn)

        out = plan_lift_json(body, roadmap=roadmap)
    if args.json:
        print_json(out)
    else:
        err = out["max_constraint_error"]
        assert isinstance(err, dict)
        print(f"{out['status']}: {out['reason']}")
        print(f"  max constraint error {err['position_m']} m, {err['angle_rad']} rad; "
              f"grip {out['grip']}")
    return 0 if out["status"] == "ok" else 1
