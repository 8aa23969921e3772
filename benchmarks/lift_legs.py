"""Lifts in legs on new sites (issue 16, round 4): the previous tree's ``lift_regrip.py``
against this one, on the same tasks, back to back.

Round 4 plans the walks between legs next to the lying plate with its 1.6 mm slab checked
exactly (:func:`roombots.room.lift_regrip.plan_walk_near_plate`) where the previous tree had
every plate box solid. Each task is ``plan_regrip_lift`` from the working set-up (plate
0.44 × 0.22 on a box centre, roots 3 boxes either side of it, robots holding the plate; the
database's SRS roadmap; legs of at most 15° / 5 cm; a leg that fails at the task's height
is retried at 10 and 5 cm; ``max_stances`` full plans per leg). The rooms: the tests'
13 × 7 (plate at box (6, 3, 1)) and, for the quarter turn whose robots go round the plate,
15 × 11 (plate at (7, 5, 1)). ``--tasks`` picks tasks by index (each run merges its rows
into the JSON, so that the slow tasks can run one at a time on the shared machine).

    python benchmarks/lift_legs.py                 # every task, both trees
    python benchmarks/lift_legs.py --tasks 4 --trees this

Writes ``benchmarks/out/lift_legs.json`` and ``docs/results/lift_legs.md``; prints the load
average beside the times (the machine is shared with other engineers' jobs).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from db.store import open_store  # noqa: E402
from roombots.room import builders  # noqa: E402
from roombots.room.footholds import Foothold  # noqa: E402
from roombots.room.lift import LiftRobot, LiftSettings, plan_lift  # noqa: E402
from roombots.room.lift_plate import LargePlate  # noqa: E402
from roombots.room.lift_regrip import (  # noqa: E402
    RegripSettings,
    plan_regrip_lift,
    walk_plate_gap,
)
from roombots.room.room import Room  # noqa: E402
from roombots.room.walk import LockStep  # noqa: E402

BEFORE = "574d898"
"""The previous round's last commit (its lift_regrip.py: walks with the plate's boxes solid)."""

TASKS: list[dict[str, Any]] = [
    {"room": [13, 7], "plate": [6, 3], "lift": 0.1, "turn_deg": 30},
    {"room": [13, 7], "plate": [6, 3], "lift": 0.1, "turn_deg": -30},
    {"room": [13, 7], "plate": [6, 3], "lift": 0.1, "turn_deg": 45},
    {"room": [13, 7], "plate": [6, 3], "lift": 0.1, "turn_deg": -45},
    {"room": [15, 11], "plate": [7, 5], "lift": 0.1, "turn_deg": 90},
    {"room": [15, 11], "plate": [7, 5], "lift": 0.1, "turn_deg": 90, "backtrack": 4},
    {"room": [15, 11], "plate": [7, 5], "yaw_deg": 90, "feet": [[7, 2, 1, 0, 0, -1, 3],
                                                                  [7, 8, 1, 0, 0, -1, 1]],
     "lift": 0.1, "carry": [0.3, 0.0], "carry_step": 0.055, "walk_filter": True},
    {"room": [15, 11], "plate": [7, 5], "lift": 0.1, "turn_deg": 90, "carry": [0.3, 0.0],
     "carry_step": 0.055, "walk_filter": True, "backtrack": 4},
]


def set_up(task: dict[str, Any]) -> tuple[Room, LargePlate, tuple[LiftRobot, LiftRobot]]:
    """The room, the plate and the robots holding it (grip found from the I shape)."""
    nx, ny = task["room"]
    cx, cy = task["plate"]
    room = builders.floor(Room.empty((nx, ny, 6)))
    plate = LargePlate((0.44, 0.22, 0.0016), (float(cx), cy, 1), 0,
                       math.radians(task.get("yaw_deg", 0.0)))
    sites = task.get("feet", [[cx - 3, cy, 1, 0, 0, -1, 1], [cx + 3, cy, 1, 0, 0, -1, 3]])
    feet = (Foothold.on(room, "C0X", tuple(sites[0])), Foothold.on(room, "C0X", tuple(sites[1])))
    r = plan_lift(room, plate, (LiftRobot(feet[0], (0.0,) * 6), LiftRobot(feet[1], (0.0,) * 6)),
                  "lift 0.2\nput\n", LiftSettings(clouds=False))
    lock = next(p for p in r.phases if p.name == "lock")
    return room, plate, (LiftRobot(feet[0], tuple(r.q[lock.start, 0])),
                         LiftRobot(feet[1], tuple(r.q[lock.start, 1])))


def _load_old(commit: str) -> Any:
    text = subprocess.run(["git", "-C", str(ROOT), "show",
                           f"{commit}:roombots/room/lift_regrip.py"],
                          check=True, capture_output=True, text=True).stdout
    path = ROOT / "benchmarks" / "out" / "_lift_regrip_round3.py"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("_lift_regrip_round3", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def name_of(task: dict[str, Any]) -> str:
    parts = [f"lift {task['lift']:g}"]
    if "carry" in task:
        parts.append(f"carry {task['carry']}")
    if "turn_deg" in task:
        parts.append(f"turn {task['turn_deg']:+g}°")
    nx, ny = task["room"]
    extra = [f"plate at {task['yaw_deg']:g}°"] if "yaw_deg" in task else []
    if "carry_step" in task:
        extra.append(f"carry legs {task['carry_step'] * 100:g} cm")
    if task.get("walk_filter"):
        extra.append("walk filter")
    if task.get("backtrack"):
        extra.append(f"backtrack {task['backtrack']}")
    return ", ".join(parts) + f" (room {nx}×{ny}{'; ' if extra else ''}{', '.join(extra)})"


def run(task: dict[str, Any], tree: str, roadmap: Any, max_stances: int) -> dict[str, Any]:
    room, plate, robots = set_up(task)
    mod = _load_old(BEFORE) if tree == "before" else None
    kw: dict[str, Any] = {"max_stances": max_stances}
    if "carry_step" in task:  # the previous tree: equal legs of at most that length
        kw["max_carry_per_leg"] = task["carry_step"]
        if mod is None:
            kw["carry_step"] = task["carry_step"]
    if mod is None and task.get("walk_filter"):
        kw["walk_filter"] = True
    if mod is None and task.get("backtrack"):
        kw["backtrack"] = task["backtrack"]
    settings = (mod.RegripSettings if mod else RegripSettings)(**kw)
    fn = mod.plan_regrip_lift if mod else plan_regrip_lift
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    r = fn(room, plate, robots, task["lift"], tuple(task.get("carry", (0.0, 0.0))),
           math.radians(task.get("turn_deg", 0.0)), roadmap, settings)
    seconds = time.perf_counter() - t0
    start_boxes = [robots[i].foothold.site[:3] for i in range(2)]
    new_site_legs = sum(any(lg.robots[i].foothold.site[:3] != start_boxes[i] for i in range(2))
                        for lg in r.legs)
    gaps = []
    offset = len(r.legs) - len(r.regrips)
    for k, g in enumerate(r.regrips):
        leg = r.legs[k + offset] if k + offset < len(r.legs) else None
        for w in g:
            if leg is not None and w.walk.steps:
                gaps.append(walk_plate_gap(w.walk, leg.plate, settings.lift)[0])
    return {"task": task, "name": name_of(task), "tree": tree, "status": r.status.value,
            "reason": r.reason[:300], "legs": len(r.legs),
            "programs": [lg.program.strip().replace("\n", " / ") for lg in r.legs],
            "sites": [[list(rb.foothold.site) for rb in lg.robots] for lg in r.legs],
            "legs_on_new_boxes": new_site_legs,
            "locks": [sum(isinstance(s, LockStep) for s in w.walk.steps)
                      for g in r.regrips for w in g],
            "min_walk_plate_gap_mm": min(gaps) * 1e3 if gaps else None,
            "max_position_mm": r.max_position_error * 1e3 if r.legs else None,
            "max_angle_deg": math.degrees(r.max_angle_error) if r.legs else None,
            "seconds": seconds, "load": load, "load_end": os.getloadavg()[0]}


def report(rows: list[dict[str, Any]], max_stances: int) -> str:
    lines = ["# Lifts in legs on new sites (issue 16, round 4)", "",
             f"`python benchmarks/lift_legs.py` (`max_stances` {max_stances}; the load average "
             "beside each time: the 2-core machine is shared with other engineers' jobs). "
             f"`before` is the previous round's `lift_regrip.py` (commit {BEFORE}: walks with "
             "the lying plate's boxes solid), `this tree` plans the walks next to the plate "
             "with its slab checked exactly. Robots start holding the plate in the working "
             "set-up; legs of at most 15° / 5 cm, a leg that fails at the task's height "
             "retried at 10 and 5 cm.", "",
             "| task | tree | status | legs (on new boxes) | locks per walk | slab gap of the "
             "walks (mm) | max error (mm / °) | s (load) | legs' programs or reason |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        err = (f"{r['max_position_mm']:.4f} / {r['max_angle_deg']:.4f}"
               if r["max_position_mm"] is not None and math.isfinite(r["max_position_mm"])
               else "–")
        gap = "–" if r["min_walk_plate_gap_mm"] is None else f"{r['min_walk_plate_gap_mm']:.1f}"
        what = (" / ".join(f"{p.replace(' / put', '')}" for p in r["programs"])
                if r["status"] == "ok" else r["reason"][:200])
        lines.append(f"| {r['name']} | {r['tree']} | {r['status']} | {r['legs']} "
                     f"({r['legs_on_new_boxes']}) | {r['locks']} | {gap} | {err} | "
                     f"{r['seconds']:.1f} ({r['load']:.1f}–{r['load_end']:.1f}) | {what} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tasks", type=int, nargs="*", default=None, help="task indices (all)")
    ap.add_argument("--trees", nargs="*", default=["before", "this"],
                    choices=["before", "this"])
    ap.add_argument("--max-stances", type=int, default=24)
    ap.add_argument("--db", default=str(ROOT / "db" / "roombots.sqlite"))
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "out" / "lift_legs.json"))
    ap.add_argument("--md", default=str(ROOT / "docs" / "results" / "lift_legs.md"))
    args = ap.parse_args()
    roadmap = open_store(args.db).roadmap("SRS")
    out = Path(args.out)
    rows: dict[str, dict[str, Any]] = {}
    if out.exists():
        for r in json.loads(out.read_text())["rows"]:
            rows[f"{json.dumps(r['task'], sort_keys=True)}|{r['tree']}"] = r
    for i in (range(len(TASKS)) if args.tasks is None else args.tasks):
        for tree in args.trees:
            row = run(TASKS[i], tree, roadmap, args.max_stances)
            rows[f"{json.dumps(TASKS[i], sort_keys=True)}|{tree}"] = row
            print(json.dumps({k: row[k] for k in ("name", "tree", "status", "legs",
                                                  "legs_on_new_boxes", "seconds", "load")},
                             default=float), flush=True)
    order = [f"{json.dumps(t, sort_keys=True)}|{tree}" for t in TASKS
             for tree in ("before", "this")]
    ordered = [rows[k] for k in order if k in rows]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"max_stances": args.max_stances, "rows": ordered}, indent=1,
                              default=float))
    Path(args.md).write_text(report(ordered, args.max_stances))
    print(report(ordered, args.max_stances))


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
