"""Relay subcommand: ``relay`` (plan a plate relay offline, docs/fleet.md "The plate relay").

``roombots relay (ROOM.json | --preset NAME | --floor NX NY NZ) --robot I J K SX SY SZ R
[--robot ...] --plate X Y Z --to X Y Z [--chain 1 2 ...] [--no-turns] [--json] [--steps]``:
the robots (ids 1, 2, ... in the order given) stand held by C0X at home on their sites, the
plate lies at ``--plate``; :func:`roombots.room.relay.plan_relay` chooses the chain and plans
every leg, with the database's SRS roadmap for the turns between legs (unless
``--no-turns``). Prints the legs, or with ``--json`` the one JSON view
``POST /v1/rooms/{room}/tasks/relay`` answers (:func:`roombots.room.relay.relay_view`).
Exit status 0 when planned, 1 otherwise (``no_chain``, ``wait``), 2 for a bad argument.
"""

from __future__ import annotations

import argparse
import os
from types import SimpleNamespace
from typing import Any

from cli.common import print_json


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the relay subcommand."""
    from db import DEFAULT_DB_PATH
    from roombots.room.builders import PRESETS

    p = sub.add_parser(
        "relay",
        help="plan a plate relay by standing metamodules (offline)",
        description="Plan the relay of a lying plate to a target by a chain of metamodules "
        "standing held by C0X at home on floor sites. Exit status 0 when planned, 1 "
        "otherwise (no_chain, wait), 2 for a bad argument or room.",
    )
    p.add_argument("file", nargs="?", help="room JSON file (docs/room.md), or - for stdin")
    p.add_argument("--preset", choices=list(PRESETS), help="a benchmark room instead")
    p.add_argument("--floor", nargs=3, type=int, metavar=("NX", "NY", "NZ"),
                   help="instead: an empty room of this shape with a floor of sites at k = 0")
    p.add_argument("--robot", nargs=7, type=int, action="append", required=True,
                   metavar=("I", "J", "K", "SX", "SY", "SZ", "R"),
                   help="a robot's site (held by C0X, at home); repeat for each robot, ids "
                   "1, 2, ... in this order")
    p.add_argument("--plate", nargs=3, type=float, required=True, metavar=("X", "Y", "Z"),
                   help="the box under which the plate lies (box units, x y whole or half)")
    p.add_argument("--to", nargs=3, type=float, required=True, metavar=("X", "Y", "Z"),
                   help="the box under which it must lie")
    p.add_argument("--chain", nargs="+", type=int, metavar="ID",
                   help="force the chain: these robot ids in order, one leg each")
    p.add_argument("--no-turns", action="store_true",
                   help="no turns between a robot's legs (no database needed)")
    p.add_argument("--max-ms", type=float, default=5_000.0,
                   help="one turn walk's time limit in ms (default %(default)g)")
    p.add_argument("--db", default=os.environ.get("ROOMBOTS_DB") or str(DEFAULT_DB_PATH),
                   help="database file for the turns (default %(default)s)")
    p.add_argument("--steps", action="store_true", help="include every leg's steps")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run_relay)


def _room(args: argparse.Namespace) -> Any:
    from cli.walk_cmds import _room as room_of
    from roombots.room.builders import floor
    from roombots.room.room import Room

    given = [args.file is not None, args.preset is not None, args.floor is not None]
    if sum(given) != 1:
        raise ValueError("expected one of a room FILE, --preset NAME or --floor NX NY NZ, got "
                         f"{sum(given)}")
    if args.floor is not None:
        if not all(2 <= n <= 256 for n in args.floor):
            raise ValueError(f"floor: expected 3 sizes in 2..256, got {args.floor}")
        return floor(Room.empty(tuple(args.floor)))
    return room_of(args)


def relay_report(args: argparse.Namespace) -> dict[str, Any]:
    """The JSON view of the relay plan (as HTTP ``relay_view``)."""
    from roombots.room.fleet import robot_boxes
    from roombots.room.footholds import check_site_in
    from roombots.room.relay import (
        RelaySettings,
        check_spot,
        plan_relay,
        relay_view,
        spot_boxes,
    )
    from roombots.room.reservations import box_keys
    from roombots.room.walk import WalkSettings

    room = _room(args)
    if len(args.robot) > 256:
        raise ValueError(f"robot: expected at most 256 robots, got {len(args.robot)}")
    plate_at = check_spot(args.plate, "plate")
    to = check_spot(args.to, "to")
    if not args.max_ms > 0:
        raise ValueError(f"max_ms: expected > 0, got {args.max_ms}")
    robots = []
    taken: dict[int, int] = {}
    for n, site in enumerate(args.robot, start=1):
        s = check_site_in(room, site, f"robot[{n - 1}]", roll=True)
        keys = frozenset(box_keys(robot_boxes("C0X", s, [0] * 6, "SRS"), room.shape))
        for k in keys:
            if k in taken:
                raise ValueError(f"robot[{n - 1}]: its boxes meet robot {taken[k]}'s")
            taken[k] = n
        robots.append(SimpleNamespace(id=n, site=tuple(s), connection="SRS", fixed="C0X",
                                      q=(0.0,) * 6, state="idle", boxes=keys))
    plate = frozenset(box_keys(spot_boxes(plate_at, room), room.shape))
    settings = RelaySettings(turn_walk=WalkSettings(max_ms=args.max_ms),
                             turns=not args.no_turns)
    if args.no_turns:
        plan = plan_relay(room, robots, [], {1: plate}, 1, plate_at, to, args.chain, settings)
        return relay_view(plan, args.steps)
    from db.store import open_store

    with open_store(args.db) as store:
        plan = plan_relay(room, robots, [], {1: plate}, 1, plate_at, to, args.chain, settings,
                          store.roadmap("SRS"), store.cloud_settings)
    return relay_view(plan, args.steps)


def run_relay(args: argparse.Namespace) -> int:
    out = relay_report(args)
    if args.json:
        print_json(out)
    else:
        print(f"relay: {out['status']}" + (f" ({out['reason']})" if out["reason"] else ""))
        if out["status"] == "planned":
            print(f"  chain {out['chain']}: {len(out['legs'])} legs, "
                  f"{sum(leg['n_steps'] for leg in out['legs'])} steps, "
                  f"{out['duration_s']:.1f} s, plate {out['start']} -> {out['to']}")
            for k, leg in enumerate(out["legs"]):
                turn = (f", first turning to roll {leg['roll']} ({leg['turn_steps']} steps)"
                        if leg["turn_steps"] else "")
                print(f"  leg {k}: robot {leg['robot']} picks at {leg['pick']}, puts at "
                      f"{leg['put']}: {leg['n_steps']} steps, {leg['duration_s']:.1f} s{turn}")
        elif out["waiting_for"]:
            print(f"  waiting for {out['waiting_for']}")
    return 0 if out["status"] == "planned" else 1
