"""Departure and approach between a grip and the roadmap (issue 16, round 3): planned
(:mod:`roombots.room.lift_connect`) against the previous round's direct servo move, on the same
grips, and lifts in legs with regrips, the previous tree's regrip against this one.

**Grips.** ``--n`` single-stance lifts from the working set-up (plate 0.44 × 0.22 at box
(6, 3, 1), roots (3, 3) / (9, 3)), drawn as ``benchmarks/lift.py`` draws them (h 3–20 cm,
carry ±0.5 cm along and ±3 cm across the robots' axis, turn ±6°; seed ``--seed``), planned in
full (clouds on); every ``ok`` one leaves both robots 2 cm above their grips on the plate put
down. For each robot (the other standing where the lift left it):

- **direct** (the previous round, ``lift_regrip`` before this change): one servo move from the
  pose above the grip to one of the 8 milestones nearest it, then the I and the U shape, the
  first whose cloud meets no solid box of the room, no box of the other robot and no box of
  the lying plate, and does not self-collide;
- **planned** (:func:`roombots.room.lift_connect.connect_grip`, ``depart``): the retreat along
  the normal, a servo move to one of the 24 nearest milestones, the plate's slab checked
  exactly;
- **approach** (``approach``): the same grip approached from a milestone (the reverse).

**Legs** (``--legs``): a few tasks in legs (``plan_regrip_lift`` with the database's SRS
roadmap), with the tree of ``--before-commit`` (its ``lift_regrip.py`` loaded from git) and
with this one.

    python benchmarks/lift_connect.py --n 30 --legs

Writes ``benchmarks/out/lift_connect.json`` and ``docs/results/lift_connect.md``; prints the load
average beside the times (the machine is shared).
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
from roombots import model  # noqa: E402
from roombots.clouds.api import compute_clouds  # noqa: E402
from roombots.model.motion import simulate_moves  # noqa: E402
from roombots.room import builders  # noqa: E402
from roombots.room.footholds import Foothold, cloud2world, cloud_q  # noqa: E402
from roombots.room.lift import LiftRobot, LiftSettings, plan_lift  # noqa: E402
from roombots.room.lift_connect import APPROACH, DEPART, connect_grip  # noqa: E402
from roombots.room.lift_plate import LargePlate, turn_about_z  # noqa: E402
from roombots.room.lift_regrip import (  # noqa: E402
    RegripSettings,
    body_boxes,
    is_milestone,
    plan_regrip_lift,
    plate_at_pose,
)
from roombots.room.room import Room  # noqa: E402

ROOM = builders.floor(Room.empty((13, 7, 6)))
PLATE = LargePlate((0.44, 0.22, 0.0016), (6.0, 3, 1))
FEET = (Foothold.on(ROOM, "C0X", (3, 3, 1, 0, 0, -1, 1)),
        Foothold.on(ROOM, "C0X", (9, 3, 1, 0, 0, -1, 3)))
SETTINGS = LiftSettings()
LEG_TASKS: list[dict[str, Any]] = [
    {"lift": 0.1, "turn_deg": -16, "max_turn_deg": 8},
    {"lift": 0.1, "turn_deg": 20},
    {"lift": 0.1, "turn_deg": -24},
    {"lift": 0.1, "turn_deg": 30},
    {"lift": 0.05, "carry": [0.0, 0.06], "max_carry": 0.03},
]


def grip_q() -> tuple[np.ndarray, np.ndarray]:
    r = plan_lift(ROOM, PLATE, (LiftRobot(FEET[0], (0.0,) * 6), LiftRobot(FEET[1], (0.0,) * 6)),
                  "lift 0.2\nput\n", LiftSettings(clouds=False))
    lock = next(p for p in r.phases if p.name == "lock")
    return r.q[lock.start, 0], r.q[lock.start, 1]


def draw(rng: np.random.Generator) -> tuple[str, np.ndarray, float]:
    h = float(rng.uniform(0.03, 0.2))
    c = np.array([rng.uniform(-0.005, 0.005), rng.uniform(-0.03, 0.03)])
    t = float(rng.uniform(-6.0, 6.0))
    return f"lift {h:.4f}\ncarry {c[0]:.4f} {c[1]:.4f}\nturn {t:.3f}\nput\n", c, t


def direct_departure(roadmap: Any, foot: Foothold, q: np.ndarray, solid: np.ndarray) -> bool:
    """The previous round's move back: the 8 nearest milestones, then the I and U shapes,
    one direct servo move each, its cloud against the room, the plate's and the other robot's
    boxes, no self-collision."""
    qs = np.asarray(roadmap.q_rad)
    d = np.abs(model.wrap_angle(qs - cloud_q(foot, q)[None])).sum(axis=1)
    options = [q + model.wrap_angle(cloud_q(foot, qs[int(r)]) - q)
               for r in np.argsort(d, kind="stable")[:8]]
    for shape in ((0, 0, 0, 0, 0, 0), (0, 0, 1, 1, 0, 0)):
        m = q + model.wrap_angle(model.rad_from_move(np.array(shape, dtype=float)) - q)
        if is_milestone(roadmap, foot, m):
            options.append(m)
    taken = {tuple(b) for b in solid.tolist()}
    for m in options:
        simulate_moves(q[None], m[None], SETTINGS.motion)
        c = compute_clouds(cloud_q(foot, q)[None], cloud_q(foot, m)[None], SETTINGS.connection,
                           SETTINGS.cloud)[0]
        boxes = cloud2world(foot).apply(c.boxes)
        bad = ~ROOM.contains(boxes) | ROOM.is_solid(boxes)
        if c.self_collision is None and not bad.any() and not any(
                tuple(b) in taken for b in boxes.tolist()):
            return True
    return False


def run_grips(n: int, seed: int, roadmap: Any) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    a, b = grip_q()
    robots = (LiftRobot(FEET[0], tuple(a)), LiftRobot(FEET[1], tuple(b)))
    rows: list[dict[str, Any]] = []
    for k in range(n):
        program, carry, turn = draw(rng)
        r = plan_lift(ROOM, PLATE, robots, program, SETTINGS)
        if not r.ok:
            rows.append({"task": k, "lift": r.status.value})
            continue
        end = turn_about_z(PLATE.rest2world(), math.radians(turn))
        end[:2, 3] += carry
        plate = plate_at_pose(PLATE, end)
        unlock = next(p for p in r.phases if p.name == "unlock")
        row: dict[str, Any] = {"task": k, "lift": "ok", "robots": []}
        for i in range(2):
            other = body_boxes(FEET[1 - i], r.q[-1, 1 - i], SETTINGS)
            lying = plate.boxes()
            t0 = time.perf_counter()
            direct = direct_departure(roadmap, FEET[i], r.q[-1, i],
                                      np.concatenate([lying, other]))
            t1 = time.perf_counter()
            dep = connect_grip(ROOM, roadmap, FEET[i], r.q[unlock.start, i], plate,
                               r.connectors[i], other, DEPART, SETTINGS)
            t2 = time.perf_counter()
            app = connect_grip(ROOM, roadmap, FEET[i], r.q[unlock.start, i], plate,
                               r.connectors[i], other, APPROACH, SETTINGS)
            t3 = time.perf_counter()
            row["robots"].append({
                "direct": direct, "direct_s": t1 - t0,
                "planned": not isinstance(dep, str), "planned_s": t2 - t1,
                "retreat_m": None if isinstance(dep, str) else dep.retreat,
                "tried": None if isinstance(dep, str) else dep.tried,
                "gap_mm": None if isinstance(dep, str) else dep.min_plate_gap * 1e3,
                "why": dep if isinstance(dep, str) else "",
                "approach": not isinstance(app, str), "approach_s": t3 - t2})
        rows.append(row)
        print(json.dumps(row, default=float), flush=True)
    return {"rows": rows}


def _load_old(commit: str) -> Any:
    text = subprocess.run(["git", "-C", str(ROOT), "show",
                           f"{commit}:roombots/room/lift_regrip.py"],
                          check=True, capture_output=True, text=True).stdout
    path = ROOT / "benchmarks" / "out" / "_lift_regrip_before.py"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("_lift_regrip_before", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def run_legs(roadmap: Any, before: str | None) -> list[dict[str, Any]]:
    a, b = grip_q()
    robots = (LiftRobot(FEET[0], tuple(a)), LiftRobot(FEET[1], tuple(b)))
    impls: list[tuple[str, Any]] = []
    if before:
        impls.append((f"before ({before})", _load_old(before)))
    impls.append(("this tree", None))
    out = []
    for task in LEG_TASKS:
        for label, mod in impls:
            kw: dict[str, Any] = {}
            if "max_turn_deg" in task:
                kw["max_turn_per_leg"] = math.radians(task["max_turn_deg"])
            if "max_carry" in task:
                kw["max_carry_per_leg"] = task["max_carry"]
            settings = (mod.RegripSettings if mod else RegripSettings)(**kw)
            fn = mod.plan_regrip_lift if mod else plan_regrip_lift
            load = os.getloadavg()[0]
            t0 = time.perf_counter()
            r = fn(ROOM, PLATE, robots, task["lift"], tuple(task.get("carry", (0.0, 0.0))),
                   math.radians(task.get("turn_deg", 0.0)), roadmap, settings)
            row = {"task": task, "tree": label, "status": r.status.value,
                   "reason": r.reason[:240], "legs": len(r.legs),
                   "programs": [lg.program.strip().replace("\n", " / ") for lg in r.legs],
                   "walk_steps": [len(w.walk.steps) for g in r.regrips for w in g],
                   "max_position_mm": r.max_position_error * 1e3 if r.legs else None,
                   "seconds": time.perf_counter() - t0, "load": load}
            out.append(row)
            print(json.dumps(row, default=float), flush=True)
    return out


def _pct(v: list[float], p: float) -> float:
    return float(np.percentile(v, p)) * 1e3 if v else float("nan")


def report(result: dict[str, Any]) -> str:
    rows = [r for r in result["grips"]["rows"] if r.get("lift") == "ok"]
    arms = [a for r in rows for a in r["robots"]]
    n_tasks = len(result["grips"]["rows"])
    lines = ["# Departure and approach between a grip and the roadmap (issue 16, round 3)", "",
             f"`python benchmarks/lift_connect.py --n {result['args']['n']} --seed "
             f"{result['args']['seed']}{' --legs' if result['legs'] else ''}` (load average "
             f"{result['machine']['load_average'][0]:.1f} at the start, "
             f"{result['machine']['load_average_end'][0]:.1f} at the end; the 2-core machine is "
             f"shared with other engineers' jobs). Set-up: plate 0.44 × 0.22 at box (6, 3, 1), "
             f"roots (3, 3) / (9, 3); {len(rows)} of {n_tasks} drawn lifts `ok` (clouds on), "
             f"{len(arms)} robot departures after them.", "",
             "| method | connected | time p50 / p99 (ms) |", "|---|---|---|"]
    for key, name in (("direct", "direct servo move (previous round; plate as boxes)"),
                      ("planned", "planned departure (retreat + move, plate exact)"),
                      ("approach", "planned approach to the same grip")):
        ok = sum(bool(a[key]) for a in arms)
        ts = [a[f"{key}_s"] for a in arms]
        lines.append(f"| {name} | {ok} / {len(arms)} | {_pct(ts, 50):.0f} / {_pct(ts, 99):.0f} |")
    ret = [a["retreat_m"] for a in arms if a["retreat_m"] is not None]
    if ret:
        hist = {h: ret.count(h) for h in sorted(set(ret))}
        lines += ["", "Planned departures by retreat beyond the lift's 2 cm: " + ", ".join(
            f"{h * 100:g} cm: {c}" for h, c in hist.items()) + "; smallest exact plate gap "
            f"{min(a['gap_mm'] for a in arms if a['gap_mm'] is not None):.2f} mm."]
    if result["legs"]:
        lines += ["", "## Lifts in legs (`plan_regrip_lift`, the database's SRS roadmap)", "",
                  "| task | tree | status | legs | walk steps | s (load) | reason |",
                  "|---|---|---|---|---|---|---|"]
        for r in result["legs"]:
            t = r["task"]
            name = (f"lift {t['lift']}" + (f", turn {t['turn_deg']}°" if "turn_deg" in t else "")
                    + (f", carry {t['carry']}" if "carry" in t else "")
                    + (f" (legs ≤ {t['max_turn_deg']}°)" if "max_turn_deg" in t else "")
                    + (f" (legs ≤ {t['max_carry'] * 100:g} cm)" if "max_carry" in t else ""))
            reason = r["reason"].replace("|", "/") if r["status"] != "ok" else " / ".join(
                r["programs"])
            lines.append(f"| {name} | {r['tree']} | {r['status']} | {r['legs']} | "
                         f"{r['walk_steps']} | {r['seconds']:.1f} ({r['load']:.1f}) | {reason} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=30)
    ap.add_argument("--seed", type=int, default=16)
    ap.add_argument("--legs", action="store_true", help="also the lifts in legs")
    ap.add_argument("--before-commit", default=None,
                    help="the tree whose lift_regrip.py the legs are compared with")
    ap.add_argument("--db", default=str(ROOT / "db" / "roombots.sqlite"))
    args = ap.parse_args()
    if not 1 <= args.n <= 500:
        raise SystemExit(f"--n: expected 1..500, got {args.n}")
    roadmap = open_store(args.db).roadmap("SRS")
    load0 = os.getloadavg()
    print(f"load average {load0}", flush=True)
    result: dict[str, Any] = {"args": vars(args), "machine": {"load_average": load0}}
    result["grips"] = run_grips(args.n, args.seed, roadmap)
    result["legs"] = run_legs(roadmap, args.before_commit) if args.legs else []
    result["machine"]["load_average_end"] = os.getloadavg()
    out = ROOT / "benchmarks" / "out" / "lift_connect.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1, default=float))
    md = report(result)
    (ROOT / "docs" / "results" / "lift_connect.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
