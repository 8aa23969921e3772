"""Fleet benchmark (issue 15): N metamodules in the 32 x 32 x 16 preset room, each sent to
random goal sites, executed in simulation: every step is reported done at its simulated time
(an accelerated clock). Three parts:

- ``inproc``: the supervisor's core in process (``roombots.room.fleet`` against a real world
  database, ``db.world``; the world's clock is the simulation's), 2 ... 32 robots, one goal
  each: planning time per walk request (p50/p99), makespan, waits, replans, the speed-up over
  moving the robots one at a time (the sum of their walk durations);
- ``http``: 32 clients (one thread per robot, each with its own token) against a real
  ``roombots serve --workers 2 --world <temporary file>`` on 127.0.0.1, each walking its robot
  to random goal sites for ``--duration`` s: throughput, latency p50/p99 per request kind,
  waits and replans (``benchmarks/fleet_http.py``);
- ``restart``: the same with the server SIGKILLed at a random moment under load and
  restarted on the same world file; the clients retry what was in flight and go on.

Every part replays the world's event log with an independent checker
(``roombots.room.reservations.replay_events``; the HTTP parts also count double grants,
acknowledged changes missing from the log, half-granted plans and robots not where their
clients believe): **the exit code is 1 when any of them finds something**.

    python benchmarks/fleet.py --robots 2 4 8 16 32 --http-robots 32 --duration 120
    python benchmarks/fleet.py --smoke        # a quick run of every part (8 x 8 x 4 room)

Interrupt with Ctrl-C: the figures so far are printed.
"""

from __future__ import annotations

import argparse
import gc
import heapq
import json
import os
import platform
import random
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fleet_http import http_run, step_time

from db import DEFAULT_DB_PATH
from db.store import open_store
from db.world import World
from roombots.model.constants import Connection
from roombots.room import builders
from roombots.room.fleet import (
    FleetSettings,
    RoomCache,
    parse_goal,
    robot_boxes,
    snapshot_planner,
)
from roombots.room.fleet_plans import DEFAULT_REQUEST_MS as REQUEST_MS
from roombots.room.fleet_plans import FleetPlans
from roombots.room.footholds import Fixed
from roombots.room.reservations import box_keys, replay_events
from roombots.room.room import Room
from roombots.room.walk import (
    WalkSettings,
    WalkStart,
    clear_room_caches,
    plan_walk,
    prepare_room,
)
from roombots.room.walk_build import clear_approach_cache

ROOT = Path(__file__).resolve().parents[1]
OUT_JSON = ROOT / "benchmarks" / "out" / "fleet.json"


class SimClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def floor_sites(room: Room) -> np.ndarray:
    """The room's floor sites (the free box above a solid one), shape (M, 6)."""
    sites = room.sites()
    out: np.ndarray = sites[(sites[:, 5] == -1)]
    return out


def can_walk(room: Room, rm: Any, site: tuple[int, ...], goal_dist: int,
             rng: random.Random, tries: int = 3) -> bool:
    """Whether the walk planner finds, alone in the room, a walk from the I shape on C0X at
    ``site`` to one of ``tries`` random floor sites within ``goal_dist`` (a robot standing
    too close to a wall or furniture cannot move at all: such a start tells nothing)."""
    s = site
    cand = [g for g in floor_sites(room).tolist()
            if 0 < abs(g[0] - s[0]) + abs(g[1] - s[1]) <= goal_dist]
    start = WalkStart(Fixed.C0X, tuple(site), np.zeros(6))  # type: ignore[arg-type]
    for g in rng.sample(cand, min(tries, len(cand))):
        if plan_walk(room, start, parse_goal({"site": g}), rm, WalkSettings(max_ms=1000.0)
                     ).found:
            return True
    return False


def place(room: Room, n: int, rng: random.Random, rm: Any = None, goal_dist: int = 4
          ) -> list[tuple[tuple[int, ...], frozenset[int]]]:
    """``n`` start sites (7 integers, roll 0) on the floor, I shape on C0X, a box apart from
    each other, and their boxes (flat keys); with a roadmap ``rm`` only sites from which a
    walk exists (:func:`can_walk`)."""
    floor = floor_sites(room)
    taken: set[int] = set()
    out: list[tuple[tuple[int, ...], frozenset[int]]] = []
    order = list(range(len(floor)))
    rng.shuffle(order)
    check = random.Random(rng.random())
    for idx in order:
        if len(out) == n:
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
        if rm is not None and not can_walk(room, rm, s, goal_dist, check):
            continue
        taken |= keys
        out.append((s, frozenset(keys)))
    return out


def run(n: int, seed: int, rm: Any, goal_dist: int, max_ms: float,
        preset: str = "furniture-32x32x16", walk: WalkSettings | None = None,
        request_ms: float | None = REQUEST_MS) -> dict[str, Any]:
    """The in-process part for ``n`` robots (one random goal each), planned as the server
    plans a walk request (``FleetSettings()`` with ``max_ms`` and ``request_ms`` (the
    server's ``ROOMBOTS_FLEET_REQUEST_MS``; ``None``: every request plans to the end), one
    ``FleetPlans`` like a server worker; ``walk``: other walk planner settings). A
    ``planning`` answer is asked again ``retry_after_ms`` of simulated time later; besides
    each request's time, ``decide_*`` is the planning a robot waited for per answer that
    decided (the requests of a run of ``planning`` answers and the one that ended it)."""
    rng = random.Random(seed)
    room = builders.preset(preset)
    clock = SimClock()
    tmp = Path(tempfile.mkdtemp()) / "world.sqlite"
    w = World(tmp, lease_s=60.0, clock=clock)
    w.put_room("bench", room.to_json(bits=True))
    floor = floor_sites(room)
    robots: list[tuple[int, tuple[int, ...]]] = []
    for s, keys in place(room, n, rng, rm, goal_dist):
        rid, _ = w.add_robot("bench", f"r{len(robots)}", "SRS", "C0X", s, [0] * 6, keys)
        robots.append((rid, s))
    goals: dict[int, list[int]] = {}
    for rid, s in robots:
        cand = [g for g in floor.tolist() if 0 < abs(g[0] - s[0]) + abs(g[1] - s[1]) <= goal_dist]
        goals[rid] = rng.choice(cand)
    cache = RoomCache()
    fleet = FleetSettings(walk=walk if walk is not None else
                          replace(FleetSettings().walk, max_ms=max_ms),
                          request_ms=request_ms)
    plans_kept = FleetPlans()
    plan_ms: list[float] = []
    decide_ms: list[float] = []
    pending: dict[int, float] = {}  # a robot's planning time over its 'planning' answers
    waits = replans = failed = planning = 0
    failed_by: Counter[str] = Counter()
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
                                       fleet, plans=plans_kept)
            t0 = time.perf_counter()
            ans = w.request_walk("bench", rid, {"site": goals[rid]}, planner)
            plan_ms.append((time.perf_counter() - t0) * 1e3)
            replans += ans.replans
            if ans.status == "planning":
                planning += 1
                attempts[rid] -= 1  # not a wait: the same request, going on
                pending[rid] = pending.get(rid, 0.0) + plan_ms[-1]
                counter += 1
                heapq.heappush(queue, (t + ans.extra["retry_after_ms"] / 1e3, counter, rid,
                                       "walk", 0))
                continue
            decide_ms.append(pending.pop(rid, 0.0) + plan_ms[-1])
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
                failed_by[ans.status if ans.status not in ("wait", "yield")
                          else "40 waits"] += 1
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
    dec = np.array(decide_ms) if decide_ms else np.zeros(1)
    makespan = max(finish.values(), default=0.0)
    return {"robots": len(robots), "arrived": len(finish), "failed": failed,
            "requests": len(plan_ms), "p50_ms": float(np.percentile(arr, 50)),
            "p99_ms": float(np.percentile(arr, 99)), "max_ms": float(arr.max()),
            "planning": planning, "request_ms": request_ms,
            "decide_p50_ms": float(np.percentile(dec, 50)),
            "decide_p99_ms": float(np.percentile(dec, 99)), "decide_max_ms": float(dec.max()),
            "failed_by": dict(failed_by), "waits": waits, "replans": replans,
            "makespan_s": makespan, "solo_s": solo_s,
            "speedup": solo_s / makespan if makespan > 0 else float("nan"),
            "events": len(events), "violations": len(problems)}


INPROC_HEAD = ("| request_ms | robots | arrived | failed | requests | request p50 / p99 / max "
               "ms | planning answers | per decision p50 / p99 / max ms | waits | replans | "
               "makespan s | one at a time s | speed-up | events | violations |")


def inproc_line(r: dict[str, Any]) -> str:
    rq = "none" if r.get("request_ms") is None else f"{r['request_ms']:g}"
    why = ", ".join(f"{k} {v}" for k, v in sorted(r.get("failed_by", {}).items()))
    failed = f"{r['failed']} ({why})" if why else f"{r['failed']}"
    return (f"| {rq} | {r['robots']} | {r['arrived']} | {failed} | {r['requests']} | "
            f"{r['p50_ms']:.1f} / {r['p99_ms']:.1f} / {r['max_ms']:.0f} | {r['planning']} | "
            f"{r['decide_p50_ms']:.1f} / {r['decide_p99_ms']:.1f} / {r['decide_max_ms']:.0f} | "
            f"{r['waits']} | {r['replans']} | "
            f"{r['makespan_s']:.1f} | {r['solo_s']:.1f} | {r['speedup']:.2f} | "
            f"{r['events']} | {r['violations']} |")


HTTP_HEAD = ("| run | robots | wall s | requests | req/s | walk p50/p99 ms | progress p50/p99 ms "
             "| server planning p50/p99 ms | planning answers | per decision p50/p99 ms "
             "| walks found | waits | replans | arrived | "
             "grants | double grants | replay violations | lost acks | half-granted | "
             "misplaced | 5xx/errors | load before -> after |")


def http_line(name: str, r: dict[str, Any]) -> str:
    lat = r["latency"]

    def pp(d: dict[str, Any]) -> str:
        return f"{d['p50_ms']:.0f} / {d['p99_ms']:.0f}" if d.get("n") else "-"

    five = sum(v for k, v in r["http_status"].items() if k.split()[-1].startswith("5"))
    return (f"| {name} | {r['robots']} | {r['wall_s']:.0f} | {r['requests']} | "
            f"{r['throughput_rps']:.1f} | {pp(lat.get('walk', {}))} | "
            f"{pp(lat.get('progress', {}))} | {pp(r['server_planning'])} | "
            f"{r['walk_status'].get('planning', 0)} | {pp(r.get('decide', {}))} | "
            f"{r['walk_status'].get('found', 0)} | {r['waits']} | {r['replans']} | "
            f"{r['arrived']} | {r['grants']} | {r['double_grants']} | "
            f"{len(r['replay_violations'])} | {len(r['lost_acknowledged'])} | "
            f"{len(r['half_granted'])} | {len(r['misplaced'])} | {five}/{r['n_errors']} | "
            f"{r['load_before']} -> {r['load_after']} |")


def http_starts(preset: str, n: int, seed: int, rm: Any, goal_dist: int
                ) -> tuple[list[tuple[str, list[int], list[float]]], Any]:
    room = builders.preset(preset)
    starts = [("C0X", list(s), [0.0] * 6)
              for s, _ in place(room, n, random.Random(seed), rm, goal_dist)]
    return starts, floor_sites(room)


def git_head() -> str:
    try:
        return subprocess.run(["git", "describe", "--always", "--dirty"], cwd=ROOT,
                              capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "?"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--parts", nargs="+", default=["inproc", "http", "restart"],
                    choices=["inproc", "http", "restart"])
    ap.add_argument("--robots", type=int, nargs="+", default=[2, 4, 8, 16, 32],
                    help="robot counts of the in-process part")
    ap.add_argument("--http-robots", type=int, default=32,
                    help="robots (= clients) of the HTTP parts")
    ap.add_argument("--duration", type=float, default=120.0,
                    help="real seconds the HTTP clients start new walks (they finish theirs)")
    ap.add_argument("--accel", type=float, default=20.0,
                    help="simulated seconds per real second of the HTTP clients")
    ap.add_argument("--kills", type=int, default=1, help="SIGKILLs of the restart part")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--room", default="furniture-32x32x16", help="the preset room")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--goal-dist", type=int, default=4,
                    help="goals within this many boxes (L1 on the floor) of the start")
    ap.add_argument("--max-ms", type=float, default=3000.0, help="walk planner budget")
    ap.add_argument("--request-ms", type=float, nargs="+", default=[REQUEST_MS, 0.0],
                    help="planning time per walk request (the server's "
                    "ROOMBOTS_FLEET_REQUEST_MS; 0: every request plans to the end, the "
                    "baseline); the in-process part runs once per value")
    ap.add_argument("--db", default=str(DEFAULT_DB_PATH))
    ap.add_argument("--json", default=str(OUT_JSON), help="write every figure here")
    ap.add_argument("--out", default=None, help="write the tables (markdown) here")
    ap.add_argument("--smoke", action="store_true",
                    help="a quick run of every part: furniture-8x8x4, 2 robots in process, 4 "
                    "over HTTP for 6 s, one SIGKILL (the JSON is not written)")
    a = ap.parse_args(argv)
    if a.smoke:
        a.room, a.robots, a.http_robots, a.duration, a.kills = "furniture-8x8x4", [2], 4, 6.0, 1
        a.goal_dist, a.json = 3, None
    db = Path(a.db)
    res: dict[str, Any] = {
        "commit": git_head(), "time_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, Python "
                   f"{platform.python_version()}; shared with other engineers' test runs",
        "db": str(db), "room": a.room, "seed": a.seed, "goal_dist": a.goal_dist,
        "walk_budget_ms": a.max_ms, "inproc": [], "http": None, "restart": None}
    bad: list[str] = []
    md: list[str] = []
    try:
        if "inproc" in a.parts:
            rm = open_store(db).roadmap(Connection.SRS)
            t = time.perf_counter()  # the room's foothold graph, built once (not per request)
            prepare_room(builders.preset(a.room), rm)
            res["inproc_prepare_s"] = round(time.perf_counter() - t, 2)
            print(f"in process (room prepared in {res['inproc_prepare_s']} s), load "
                  f"{os.getloadavg()}", file=sys.stderr)
            print(INPROC_HEAD, file=sys.stderr)
            for req in a.request_ms:
                for n in a.robots:
                    clear_room_caches()  # each run from the same cold start
                    clear_approach_cache()
                    prepare_room(builders.preset(a.room), rm)
                    gc.collect()  # as the server does once a room is prepared
                    gc.freeze()
                    r = run(n, a.seed, rm, a.goal_dist, a.max_ms, a.room,
                            request_ms=req or None)
                    r["load"] = [round(v, 2) for v in os.getloadavg()]
                    res["inproc"].append(r)
                    print(inproc_line(r), r["load"], file=sys.stderr, flush=True)
                    if r["violations"]:
                        bad.append(f"in process, {n} robots: {r['violations']} violations")
            md += [INPROC_HEAD, "|" + "---|" * 15, *map(inproc_line, res["inproc"]), ""]
        if {"http", "restart"} & set(a.parts):
            rm = open_store(db).roadmap(Connection.SRS)
            prepare_room(builders.preset(a.room), rm)
            starts, goals = http_starts(a.room, a.http_robots, a.seed, rm, a.goal_dist)
        runs = [(f"http, request_ms {req:g}" if len(a.request_ms) > 1 else "http", "http",
                 0, req) for req in a.request_ms] + [("restart", "restart", a.kills,
                                                      a.request_ms[0])]
        names: list[str] = []
        for name, part, kills, req in runs:
            if part not in a.parts:
                continue
            print(f"{name}: {len(starts)} clients, --workers {a.workers}, {a.duration} s, "
                  f"{kills} SIGKILL, ROOMBOTS_FLEET_REQUEST_MS={req:g}", file=sys.stderr,
                  flush=True)
            r = http_run(db, a.room, starts, goals, workers=a.workers, accel=a.accel,
                         duration_s=a.duration, kills=kills, seed=a.seed,
                         goal_dist=a.goal_dist, walk_ms=a.max_ms, request_ms=req)
            r["request_ms"] = req
            res[name] = r
            names.append(name)
            print(json.dumps({k: v for k, v in r.items() if k != "http_status"}),
                  file=sys.stderr, flush=True)
            if not r["ok"]:
                bad.append(f"{name}: the checkers found something (see the JSON)")
        rows = [http_line(p, res[p]) for p in names]
        if rows:
            md += [HTTP_HEAD, "|" + "---|" * 22, *rows, ""]
            print("\n".join([HTTP_HEAD, *rows]), file=sys.stderr)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        bad.append("interrupted")
    res["problems"] = bad
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps(res, indent=2) + "\n")
    if a.out:
        Path(a.out).write_text("\n".join(md))
    for b in bad:
        print(f"FAIL: {b}", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
