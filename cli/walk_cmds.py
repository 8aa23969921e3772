"""Walk subcommand: ``walk`` (plan a walk across a room: moves, locks and unlocks).

``roombots walk ROOM.json --start-site 1 2 1 0 0 -1 0 --start-q 0 0 1 1 0 0 --goal-site 6 2 1
0 0 -1 [--json]`` (or ``--preset NAME`` instead of a file) plans with the database's roadmap
(:func:`roombots.room.walk.plan_walk`) and prints the walk, or with ``--json`` the one JSON
view ``POST /v1/walk`` answers (:func:`roombots.room.walk.walk_view`). ``--program FILE``
writes the walk's program; ``--run`` also runs it with the program runner in the room and
checks it (no issue, no collision, every lock within the docking tolerances).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from cli.common import add_connection, add_units, joints_rad, print_json


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the walk subcommand."""
    from db import DEFAULT_DB_PATH
    from roombots.room.builders import PRESETS

    p = sub.add_parser(
        "walk",
        help="plan a walk across a room (moves, locks, unlocks)",
        description="Plan a walk from a start foothold (an end locked on a site, at a "
        "milestone) to a goal site on which an end ends locked. Exit status 0 when a walk is "
        "found, 1 otherwise (no_path, limit_reached, cost_limit, invalid_start, "
        "invalid_goal), 2 for a bad argument or room.",
    )
    p.add_argument("file", nargs="?", help="room JSON file (docs/room.md), or - for stdin")
    p.add_argument("--preset", choices=list(PRESETS), help="a benchmark room instead")
    p.add_argument("--start-fixed", default="C0X", type=str.upper, choices=["C0X", "C3X"],
                   help="the end locked at the start (default %(default)s)")
    p.add_argument("--start-site", nargs=7, type=int, required=True,
                   metavar=("I", "J", "K", "SX", "SY", "SZ", "R"),
                   help="the site the start end is locked on")
    p.add_argument("--start-q", nargs=6, type=float, required=True, metavar="Q",
                   help="start joints (a milestone, forward servo order, --units)")
    p.add_argument("--goal-site", nargs="+", type=int, required=True, metavar="N",
                   help="goal site: i j k sx sy sz (any roll) or i j k sx sy sz r")
    p.add_argument("--goal-fixed", type=str.upper, choices=["C0X", "C3X"],
                   help="which end must end locked on the goal site (default: either)")
    p.add_argument("--goal-q", nargs=6, type=float, metavar="Q",
                   help="final joints (default: any)")
    p.add_argument("--max-ms", type=float, default=10_000.0,
                   help="search time limit in ms (default %(default)g)")
    p.add_argument("--max-cost-s", type=float, default=float("inf"), metavar="S",
                   help="only walks cheaper than S seconds (search cost); none: cost_limit")
    p.add_argument("--db", default=os.environ.get("ROOMBOTS_DB") or str(DEFAULT_DB_PATH),
                   help="database file (default %(default)s: ROOMBOTS_DB or the package's)")
    p.add_argument("--program", metavar="FILE", help="write the walk's program to FILE")
    p.add_argument("--run", action="store_true",
                   help="run the program in the room and check it (adds 'run' to --json)")
    add_connection(p)
    add_units(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run_walk)


def _room(args: argparse.Namespace) -> Any:
    from roombots.room.builders import preset
    from roombots.room.room import Room

    if (args.file is None) == (args.preset is None):
        raise ValueError("expected a room FILE or --preset NAME (one of them)")
    if args.preset is not None:
        return preset(args.preset)
    try:
        text = sys.stdin.read() if args.file == "-" else Path(args.file).read_text()
    except OSError as exc:
        raise ValueError(f"{args.file}: cannot read ({exc.strerror})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{args.file}: not JSON ({exc})") from None
    try:
        return Room.from_json(data)
    except ValueError as exc:
        msg = str(exc)
        raise ValueError(msg if msg.startswith("room") else f"room.{msg}") from None


def walk_report(args: argparse.Namespace) -> tuple[dict[str, Any], Any]:
    """The JSON view of the walk (as ``POST /v1/walk``) and the core result."""
    from db.store import open_store
    from roombots.room.footholds import Fixed, check_site_in
    from roombots.room.walk import WalkGoal, WalkSettings, WalkStart, plan_walk, walk_view

    room = _room(args)
    start_site = check_site_in(room, args.start_site, "start.site")
    if len(args.goal_site) not in (6, 7):
        raise ValueError(f"goal.site: expected 6 or 7 integers, got {len(args.goal_site)}")
    goal_site = check_site_in(room, args.goal_site, "goal.site",
                              roll=len(args.goal_site) == 7)
    q0 = joints_rad(args.start_q, args.units, "start.q")
    qg = None if args.goal_q is None else joints_rad(args.goal_q, args.units, "goal.q")
    start = WalkStart(Fixed.parse(args.start_fixed), start_site, q0)  # type: ignore[arg-type]
    goal = WalkGoal(goal_site, None if args.goal_fixed is None else Fixed.parse(
        args.goal_fixed), qg)
    if not args.max_ms > 0:
        raise ValueError(f"max_ms: expected > 0, got {args.max_ms}")
    with open_store(args.db) as store:
        roadmap = store.roadmap(args.connection)
        res = plan_walk(room, start, goal, roadmap, WalkSettings(max_ms=args.max_ms,
                                                                  max_cost_s=args.max_cost_s),
                        store.cloud_settings)
        out = walk_view(res, args.units)
        out["connection"] = roadmap.connection.value
        if args.run and res.found:
            from roombots.room.walk import run_walk_program

            run, problems = run_walk_program(room, res, args.connection,
                                             store.cloud_settings)
            out["run"] = {"ok": bool(run.ok and not problems), "problems": problems,
                          "duration_s": float(run.duration_s), "moves": len(run.moves)}
    return out, res


def run_walk(args: argparse.Namespace) -> int:
    out, res = walk_report(args)
    if args.program and res.found:
        Path(args.program).write_text(res.program)
    if args.json:
        print_json(out)
    else:
        print(f"walk: {out['status']}" + (f" ({out['reason']})" if out["reason"] else ""))
        if res.found:
            print(f"  {out['duration_s']:.3f} s, {out['locks']} locks, {out['unlocks']} "
                  f"unlocks, {len(out['steps'])} steps; {out['footholds_expanded']} states, "
                  f"{out['elapsed_ms']:.0f} ms; optimal: {out['optimal']}, verified: "
                  f"{out['verified']}")
            for s in out["steps"]:
                if s["kind"] == "move":
                    print(f"  move held at {s['fixed']} on {s['site']}: {len(s['path']) - 1} "
                          f"segments, {s['duration_s']:.3f} s, approach {s['approach']}")
                elif s["kind"] == "lock":
                    print(f"  lock {s['connector']} on site {s['site']}")
                else:
                    print(f"  unlock {s['connector']}")
            if "run" in out:
                print(f"  run: {'ok' if out['run']['ok'] else 'PROBLEMS'} "
                      f"{out['run']['problems']}")
            if args.program:
                print(f"  program written to {args.program}")
    if "run" in out and not out["run"]["ok"]:
        return 1
    return 0 if res.found else 1
