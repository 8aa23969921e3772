"""Stance search for the issue's full lift (issue 16): which floor stances reach
``lift 0.2 / carry 0.3 / turn 90° / put`` from one foothold per robot, rigid grip versus a
passive roll joint under each plate connector (``LargePlate(passive_roll=True)``).

For a task (height h, carry vector d, turn θ) the two connectors move by ``d + (R−I)a`` and
``d − (R−I)a`` (``a`` the connector's offset from the plate centre); a carry perpendicular to
``(R−I)a`` makes both displacements equal, ``sqrt(|d|² + |(R−I)a|²)``. For each robot the
script scans the C0X floor sites (4 rolls) whose root is within ``--max-reach`` boxes
horizontally of every point of its connector's path, keeps those from which that arm alone
follows the whole plate path (grip candidates from ``solve_ik`` at each grip roll, then the
continuation, clouds off), and then plans the best pairs in full (``plan_lift``, clouds on).

    python benchmarks/lift_stances.py            # the issue's task, both grips
    python benchmarks/lift_stances.py --turn 45 --carry 0.1

Writes benchmarks/out/lift_stances.json and prints a table (docs/lift.md keeps the findings).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from roombots.model.constants import BOX
from roombots.room import builders
from roombots.room import lift as L
from roombots.room.footholds import Fixed, Foothold
from roombots.room.lift import LiftRobot, LiftSettings, plan_lift
from roombots.room.lift_plate import LargePlate
from roombots.room.lift_program import parse_lift_program
from roombots.room.room import Room

OUT = Path(__file__).resolve().parent / "out" / "lift_stances.json"


def task_program(h: float, carry: tuple[float, float], turn_deg: float, together: bool
                 ) -> str:
    if together:  # not expressible in the language: the caller uses poses instead
        raise ValueError("together: use task_poses")
    lines = [f"lift {h:g}"]
    if any(abs(c) > 0 for c in carry):
        lines.append(f"carry {carry[0]:.6g} {carry[1]:.6g}")
    if turn_deg:
        lines.append(f"turn {turn_deg:.6g}")
    lines.append("put")
    return "\n".join(lines) + "\n"


def arm_follows(plate: LargePlate, foot: Foothold, connector: str, program: str,
                settings: LiftSettings) -> tuple[int, np.ndarray] | None:
    """A grip (roll, joints at the grip) from which this arm alone follows the program."""
    arm = L.Arm(foot, settings.connection)
    rest = plate.rest2world()
    legs = L.program_segments(parse_lift_program(program), rest)
    dense = np.concatenate([g.poses(L._segment_samples(g, settings.path_step))
                            for _l, g in legs])
    passive = plate.passive_roll
    for roll in range(4):
        tgt = L._grip_targets(plate, dense[:1], connector, roll)[0]
        cands, _why = L._candidates(arm, tgt, np.zeros(6), settings, True, passive)
        for c in cands:
            path = L._continue(arm, L._grip_targets(plate, dense, connector, roll), c,
                               settings, passive)
            if path is not None:
                return roll, path[0]
    return None


def connector_path(plate: LargePlate, program: str, connector: str) -> np.ndarray:
    rest = plate.rest2world()
    legs = L.program_segments(parse_lift_program(program), rest)
    dense = np.concatenate([g.poses(np.linspace(0, 1, 21)) for _l, g in legs])
    return np.stack([(p @ plate.connector2plate(connector))[:3, 3] for p in dense])


def search(room: Room, plate: LargePlate, program: str, max_reach: float,
           settings: LiftSettings, max_pairs: int) -> dict[str, Any]:
    t0 = time.perf_counter()
    lying = {tuple(b) for b in plate.boxes().tolist()}
    per: list[list[tuple[float, LiftRobot]]] = []
    scanned = [0, 0]
    for i, name in enumerate(("y-", "y+")):
        path = connector_path(plate, program, name)[:, :2] / BOX
        found: list[tuple[float, LiftRobot]] = []
        for ix in range(room.shape[0]):
            for iy in range(room.shape[1]):
                d = np.linalg.norm(path - [ix, iy], axis=1)
                if d.max() > max_reach or d.min() < 0.9 or (ix, iy, 1) in lying:
                    continue
                for roll in range(4):
                    site = (ix, iy, 1, 0, 0, -1, roll)
                    if not room.is_site(site):
                        continue
                    scanned[i] += 1
                    foot = Foothold.on(room, Fixed.C0X, site)
                    g = arm_follows(plate, foot, name, program, settings)
                    if g is not None:
                        found.append((float(d.max()), LiftRobot(foot, tuple(g[1]), name)))
        per.append(found)
    t_arms = time.perf_counter() - t0
    pairs = sorted(((a[0] + b[0], ia, ib) for ia, a in enumerate(per[0])
                    for ib, b in enumerate(per[1])), key=lambda p: p[0])
    tried = []
    ok = None
    for _s, ia, ib in pairs[:max_pairs]:
        ra, rb = per[0][ia][1], per[1][ib][1]
        if ra.foothold.site[:2] == rb.foothold.site[:2]:
            continue
        r = plan_lift(room, plate, (ra, rb), program, settings)
        tried.append({"sites": [list(ra.foothold.site), list(rb.foothold.site)],
                      "status": r.status.value, "reason": r.reason,
                      "max_position_mm": r.max_position_error * 1e3,
                      "max_angle_deg": math.degrees(r.max_angle_error)})
        if r.ok:
            ok = tried[-1]
            break
    return {"scanned_sites": scanned,
            "arm_sites": [[list(r.foothold.site) for _d, r in f] for f in per],
            "pairs": len(pairs), "tried": tried, "ok": ok,
            "arm_search_s": t_arms, "total_s": time.perf_counter() - t0}


def envelope(turns: list[float], heights: list[float]) -> dict[str, object]:
    """From the tests' working set-up (fixed footholds, robots holding the grip): which
    turns at which heights pass, rigid versus passive roll, clouds off (kinematics) and on."""
    room = builders.floor(Room.empty((13, 7, 6)))
    feet = (Foothold.on(room, "C0X", (3, 3, 1, 0, 0, -1, 1)),
            Foothold.on(room, "C0X", (9, 3, 1, 0, 0, -1, 3)))
    rows = []
    for grip in ("rigid", "passive"):
        plate = LargePlate((0.44, 0.22, 0.0016), (6.0, 3, 1), passive_roll=grip == "passive")
        r0 = plan_lift(room, plate, (LiftRobot(feet[0], (0.0,) * 6),
                                     LiftRobot(feet[1], (0.0,) * 6)),
                       "lift 0.2\nput\n", LiftSettings(clouds=False))
        lock = next(p for p in r0.phases if p.name == "lock")
        robots = (LiftRobot(feet[0], tuple(r0.q[lock.start, 0])),
                  LiftRobot(feet[1], tuple(r0.q[lock.start, 1])))
        for h in heights:
            for turn in turns:
                prog = f"lift {h:g}\nturn {turn:g}\nput\n"
                row: dict[str, object] = {"grip": grip, "h": h, "turn": turn}
                for clouds in (False, True):
                    r = plan_lift(room, plate, robots, prog, LiftSettings(clouds=clouds))
                    key = "clouds" if clouds else "kinematics"
                    row[key] = r.status.value
                    row[key + "_reason"] = r.reason
                    if r.ok or r.status.value in ("collision", "violation_over_tolerance"):
                        row[key + "_error"] = [r.max_position_error * 1e3,
                                               math.degrees(r.max_angle_error)]
                    if r.passive_angle is not None and len(r.passive_angle):
                        row["passive_range_deg"] = np.degrees(
                            [[r.passive_angle[:, i].min(), r.passive_angle[:, i].max()]
                             for i in range(2)]).round(1).tolist()
                    if not r.ok and not clouds:
                        row["clouds"] = "-"
                        break
                print(f"  {grip:8s} h {h:4.2f} turn {turn:+5.0f}°: kinematics "
                      f"{row['kinematics']:18s} clouds {row['clouds']:10s} "
                      f"{row.get('clouds_reason', row['kinematics_reason'])!s:.80}")
                rows.append(row)
    return {"rows": rows, "load": os.getloadavg()[0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--h", type=float, default=0.2)
    ap.add_argument("--carry", type=float, default=0.3, help="carry length (m)")
    ap.add_argument("--turn", type=float, default=90.0, help="turn (degrees)")
    ap.add_argument("--size", type=float, nargs=3, default=(0.44, 0.22, 0.0016))
    ap.add_argument("--max-reach", type=float, default=2.8)
    ap.add_argument("--max-pairs", type=int, default=12)
    ap.add_argument("--grips", default="rigid,passive")
    ap.add_argument("--direction", default="best",
                    help="carry direction: best (perpendicular to (R-I)a) or an angle (deg)")
    ap.add_argument("--envelope", action="store_true",
                    help="turns from the working set-up instead (rigid vs passive)")
    args = ap.parse_args()
    if args.envelope:
        print(f"load average {os.getloadavg()[0]:.1f} (shared 2-core machine)")
        env = envelope([10, 20, 30, 45, 60, 90, -10, -20, -30, -45], [0.05, 0.1, 0.2])
        OUT.parent.mkdir(parents=True, exist_ok=True)
        OUT.with_name("lift_envelope.json").write_text(json.dumps(env, indent=1))
        return
    th = math.radians(args.turn)
    a = np.array([CONNECTOR := 1.5 * BOX, 0.0])
    ra = np.array([[math.cos(th) - 1, -math.sin(th)], [math.sin(th), math.cos(th) - 1]]) @ a
    if args.direction == "best" and np.linalg.norm(ra) > 1e-12:
        u = np.array([-ra[1], ra[0]]) / np.linalg.norm(ra)
    else:
        ang = math.radians(0.0 if args.direction == "best" else float(args.direction))
        u = np.array([math.cos(ang), math.sin(ang)])
    carry = (float(args.carry * u[0]), float(args.carry * u[1]))
    disp = [float(np.linalg.norm(np.array(carry) + s * ra)) for s in (1, -1)]
    room = builders.floor(Room.empty((18, 16, 6)))
    program = task_program(args.h, carry, args.turn, False)
    print(f"task: {program.strip().replace(chr(10), ' / ')}; connector displacements "
          f"{disp[0] / BOX:.2f} / {disp[1] / BOX:.2f} boxes (|(R-I)a| = "
          f"{np.linalg.norm(ra) / BOX:.2f}, a = {CONNECTOR / BOX:.1f} boxes); load average "
          f"{os.getloadavg()[0]:.1f} (shared 2-core machine)")
    out: dict[str, object] = {"program": program, "carry": carry,
                              "displacements_m": disp, "load": os.getloadavg()[0]}
    for grip in args.grips.split(","):
        plate = LargePlate(tuple(args.size), (5.0, 5, 1), passive_roll=grip == "passive")
        res = search(room, plate, program, args.max_reach, LiftSettings(), args.max_pairs)
        out[grip] = res
        n = [len(s) for s in res["arm_sites"]]
        print(f"{grip:8s} sites scanned {res['scanned_sites']}, arm alone follows {n}, "
              f"pairs {res['pairs']}, planned {len(res['tried'])}: "
              f"{'OK ' + str(res['ok']['sites']) if res['ok'] else 'none ok'} "
              f"({res['total_s']:.1f} s)")
        for t in res["tried"][:6]:
            print(f"    {t['sites']}: {t['status']} {t['reason'][:100]}")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
