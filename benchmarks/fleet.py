"""Fleet benchmark (issue 15): N metamodules in the 32 x 32 x 16 preset room, each sent to a
random goal site, planned by the supervisor's core (``roombots.room.fleet`` against a real
world database, ``db.world``) and executed in simulation: every step is reported done at its
simulated time (an accelerated clock: the world's clock is the simulation's). Reports the
planning time per walk request (p50/p99), the makespan, waits and replans, the speed-up over
moving the robots one at a time (the sum of their walk durations), and the result of an
independent checker that replays the event log for safety violations.

    python benchmarks/fleet.py --robots 2 4 8 16 32 --out docs/results/fleet.md

Interrupt with Ctrl-C: the figures so far are printed.
"""

from __future__ import annotations

import argparse
import heapq
import random
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from db import DEFAULT_DB_PATH
from db.store import open_store
from db.world import World
from roombots import model
from roombots.model.constants import Connection
from roombots.room import builders
from roombots.room.fleet import FleetSettings, RoomCache, parse_goal, robot_boxes, snapshot_planner
from roombots.room.reservations import box_keys, replay_events
from roombots.room.walk import WalkSettings


class SimClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def step_time(step: dict[str, Any]) -> float:
    return float(step["duration_s"]) if step["kind"] == "move" else model.LOCK_S


def run(n: int, seed: int, rm: Any, goal_dist: int, max_ms: float) -> dict[str, Any]:
    rng = random.Random(seed)
    room = builders.preset("furniture-32x32x16")
    clock = SimClock()
    tmp = Path(tempfile.mkdtemp()) / "world.sqlite"
    w = World(tmp, lease_s=60.0, clock=clock)
    w.put_room("bench", room.to_json(bits=True))
    sites = room.sites()
    floor = sites[(sites[:, 5] == -1)]
    taken: set[int] = set()
    robots: list[tuple[int, tuple[int, ...]]] = []
    order = list(range(len(floor)))
    rng.shuffle(order)
    for idx in order:
        if len(robots) == n:
            break
        s = (*floor[idx].tolist(), 0)
        b = robot_boxes("C0X", s, [0] * 6, "SRS")
        if not room.contains(b).all() or room.is_solid(b).any():
            continue
        keys = box_keys(b, room.shape)
        # keep robots a box apart so that every start is free
        near = {k + d for k in keys for d in (-1, 1, -room.shape[0], room.shape[0])}
        if keys & taken or near & taken:
            continue
        rid, _ = w.add_robot("bench", f"r{len(robots)}", "SRS", "C0X", s, [0] * 6, keys)
        taken |= keys
        robots.append((rid, s))
    goals: dict[int, list[int]] = {}
    for rid, s in robots:
        cand = [g for g in floor.tolist() if 0 < abs(g[0] - s[0]) + abs(g[1] - s[1]) <= goal_dist]
        goals[rid] = rng.choice(cand)
    cache = RoomCache()
    fleet = FleetSettings(walk=WalkSettings(max_ms=max_ms))
    plan_ms: list[float] = []
    waits = replans = failed = 0
    solo_s = 0.0
    finish: dict[int, float] = {}
    queue: list[tuple[float, int, int, str, int]] = [(0.0, i, rid, "walk", 0)
                                                    for i, (rid, _) in enumerate(robots)]
    heapq.heapify(queue)
    counter = len(queue)
    plans: dict[int, list[dict[str, Any]]] = {}
    attempts: dict[int, int] = {}
    while queue:
        t, _, rid, what, k = heapq.heappop(queue)
        clock.t = t
        if what == "walk":
            attempts[rid] = attempts.get(rid, 0) + 1
            planner = snapshot_planner(parse_goal({"site": goals[rid]}), lambda c: rm, cache,
                                       fleet)
            t0 = time.perf_counter()
            ans = w.request_walk("bench", rid, {"site": goals[rid]}, planner)
            plan_ms.append((time.perf_counter() - t0) * 1e3)
            replans += ans.replans
            if ans.status == "found" and ans.steps:
                plans[rid] = list(ans.steps)
                solo_s += sum(step_time(s) for s in ans.steps)
                counter += 1
                heapq.heappush(queue, (t + step_time(ans.steps[0]), counter, rid, "done", 0))
            elif ans.status == "found":
                finish[rid] = t
            elif ans.status in ("wait", "yield") and attempts[rid] < 40:
                waits += 1
                counter += 1
                heapq.heappush(queue, (t + 2.0, counter, rid, "walk", 0))
            else:
                failed += 1
        else:
            out = w.progress("bench", rid, k, "done")
            if out["reservation"] is None:
                finish[rid] = t
            else:
                counter += 1
                heapq.heappush(queue, (t + step_time(plans[rid][k + 1]), counter, rid, "done",
                                       k + 1))
    events = w.all_events()
    problems = replay_events(events)
    w.close()
    arr = np.array(plan_ms) if plan_ms else np.zeros(1)
    makespan = max(finish.values(), default=0.0)
    return {"robots": len(robots), "arrived": len(finish), "failed": failed,
            "requests": len(plan_ms), "p50_ms": float(np.percentile(arr, 50)),
            "p99_ms": float(np.percentile(arr, 99)), "waits": waits, "replans": replans,
            "makespan_s": makespan, "solo_s": solo_s,
            "speedup": solo_s / makespan if makespan > 0 else float("nan"),
            "events": len(events), "violations": len(problems)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[2, 4, 8, 16, 32])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--goal-dist", type=int, default=4,
                    help="goals within this many boxes (L1 on the floor) of the start")
    ap.add_argument("--max-ms", type=float, default=3000.0, help="walk planner budget")
    ap.add_argument("--db", default=str(DEFAULT_DB_PATH))
    ap.add_argument("--out", default=None, help="write the table (markdown) here")
    a = ap.parse_args(argv)
    rm = open_store(a.db).roadmap(Connection.SRS)
    rows = []
    head = ("| robots | arrived | failed | requests | plan p50 ms | plan p99 ms | waits | "
            "replans | makespan s | one at a time s | speed-up | events | violations |")
    print(head, file=sys.stderr)
    try:
        for n in a.robots:
            r = run(n, a.seed, rm, a.goal_dist, a.max_ms)
            line = (f"| {r['robots']} | {r['arrived']} | {r['failed']} | {r['requests']} | "
                    f"{r['p50_ms']:.1f} | {r['p99_ms']:.1f} | {r['waits']} | {r['replans']} | "
                    f"{r['makespan_s']:.1f} | {r['solo_s']:.1f} | {r['speedup']:.2f} | "
                    f"{r['events']} | {r['violations']} |")
            rows.append(line)
            print(line, file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
    if a.out:
        sep = "|" + "---|" * 13
        Path(a.out).write_text("\n".join([head, sep, *rows]) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
