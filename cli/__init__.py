"""The ``roombots`` command: one subcommand per job, each in its own module.

This is the only package that imports every layer (``roombots``, ``db``,
``server``, ``viewer``); each subcommand imports its layer lazily so that
``roombots fk`` does not load the web stack.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from cli import model_cmds

Handler = Callable[[argparse.Namespace], int]

_MODULES = [model_cmds]


def _optional_modules() -> list[object]:
    """Subcommand modules of the other layers, registered when present."""
    found: list[object] = []
    for name in (
        "cli.cloud_cmds", "cli.db_cmds", "cli.server_cmds", "cli.viewer_cmds",
        "cli.program_cmds", "cli.room_cmds", "cli.lift_cmds", "cli.walk_cmds",
        "cli.relay_cmds",
    ):
        try:
            found.append(__import__(name, fromlist=["register"]))
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
    return found


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog="roombots",
        description="Roombots supervisor: model, collision clouds, database, HTTP API, viewer.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in [*_MODULES, *_optional_modules()]:
        module.register(sub)  # type: ignore[attr-defined]
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``roombots`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    handler: Handler = args.handler
    try:
        return handler(args)
    except ValueError as exc:
        print(f"roombots {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
