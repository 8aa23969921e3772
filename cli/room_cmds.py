"""Room subcommand: ``room`` (validate and describe a room file, or write a preset)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cli.common import print_json


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the room subcommand."""
    from roombots.room.builders import PRESETS

    p = sub.add_parser(
        "room",
        help="validate and describe a room file, or write a preset room",
        description="Read a room JSON file (docs/room.md), check it and describe it: shape, "
        "solid boxes, site-carrying boxes, sites. With --preset, describe a benchmark room "
        "instead, and write it with --out. Exit status 2 if the room is invalid.",
    )
    p.add_argument("file", nargs="?", help="room JSON file, or - for standard input")
    p.add_argument("--preset", choices=list(PRESETS), help="a benchmark room instead of a file")
    p.add_argument("--out", help="write the room (as read or as preset) to this JSON file")
    p.add_argument("--bits", action="store_true",
                   help="with --out: write solid and sites as hex bitsets, not box lists")
    p.add_argument("--sites", action="store_true",
                   help="list every site (i j k sx sy sz) as well")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run_room)


def run_room(args: argparse.Namespace) -> int:
    import sys

    from roombots.room.builders import preset
    from roombots.room.room import Room

    if (args.file is None) == (args.preset is None):
        raise ValueError("expected a room FILE or --preset NAME (one of them)")
    if args.preset is not None:
        room = preset(args.preset)
    else:
        text = sys.stdin.read() if args.file == "-" else _read(args.file)
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{args.file}: not JSON ({exc})") from None
        room = Room.from_json(data)
    if args.out:
        Path(args.out).write_text(json.dumps(room.to_json(bits=args.bits)) + "\n")
    summary = room.describe()
    if args.sites:
        summary["site_list"] = room.sites().tolist()
    if args.out:
        summary["written"] = args.out
    if args.json:
        print_json(summary)
    else:
        nx, ny, nz = room.shape
        name = f" {room.name!r}" if room.name else ""
        print(f"room{name}: {nx} × {ny} × {nz} = {summary['boxes']} boxes, "
              f"{summary['solid']} solid ({summary['site_carrying']} with sites), "
              f"{summary['free']} free, {summary['sites']} sites")
        if args.sites:
            for s in summary["site_list"]:
                print("  site " + " ".join(str(v) for v in s))
        if args.out:
            print(f"written to {args.out}")
    return 0


def _read(path: str) -> str:
    try:
        return Path(path).read_text()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read ({exc.strerror})") from None
