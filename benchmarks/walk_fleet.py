"""Fleet walk requests with the walk planner's caches (issues 14 and 15): the in-process part
of ``benchmarks/fleet.py`` (its ``run``: N robots in the 32 x 32 x 16 preset, a world
database, ``roombots.room.fleet.propose`` per walk request with the others' boxes and
reservations as extra solid boxes over the cached base room), with the walk planner's default
phases and with ``FAST_WALK`` (the fleet's default), the room's foothold graph prepared first
(timed apart). Prints planning time per walk request p50/p99 with the load average and writes
``benchmarks/out/walk_fleet.json``.

    python benchmarks/walk_fleet.py --robots 32
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))
sys.path.insert(0, str(REPO))

import fleet as fleet_bench  # noqa: E402  (benchmarks/fleet.py)

from db.store import open_store  # noqa: E402
from roombots.room import builders  # noqa: E402
from roombots.room.walk import FAST_WALK, WalkSettings, clear_room_caches, prepare_room  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[32])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--goal-dist", type=int, default=4)
    ap.add_argument("--max-ms", type=float, default=3000.0)
    ap.add_argument("--room", default="furniture-32x32x16")
    ap.add_argument("--phases", nargs="+", default=["fast", "default"],
                    choices=["fast", "default"])
    ap.add_argument("--request-ms", type=float, default=0.0,
                    help="planning time per walk request (0: each plans to the end, so that "
                    "the phases are compared on whole searches; the server's default is "
                    "bounded: benchmarks/fleet.py measures both)")
    ap.add_argument("--db", default=str(REPO / "db" / "roombots.sqlite"))
    ap.add_argument("--out", default=str(REPO / "benchmarks" / "out" / "walk_fleet.json"))
    args = ap.parse_args()
    rm = open_store(args.db).roadmap("SRS")
    rows: list[dict[str, Any]] = []
    # CPU time of each walk request as well as its wall time (the machine is shared)
    cpu_ms: list[float] = []
    request_walk = fleet_bench.World.request_walk

    def timed(self: Any, *a: Any, **k: Any) -> Any:
        t = time.process_time()
        try:
            return request_walk(self, *a, **k)
        finally:
            cpu_ms.append((time.process_time() - t) * 1e3)

    fleet_bench.World.request_walk = timed  # type: ignore[method-assign]
    for phases in args.phases:
        budget = FAST_WALK.phase_expansions if phases == "fast" else \
            WalkSettings().phase_expansions

        for n in args.robots:
            clear_room_caches()
            t = time.perf_counter()
            prepare_room(builders.preset(args.room), rm)
            prepare_ms = (time.perf_counter() - t) * 1e3
            load0 = os.getloadavg()
            cpu_ms.clear()
            r = fleet_bench.run(n, args.seed, rm, args.goal_dist, args.max_ms, args.room,
                                WalkSettings(max_ms=args.max_ms, phase_expansions=budget),
                                request_ms=args.request_ms or None)
            cpu = np.array(cpu_ms) if cpu_ms else np.zeros(1)
            row = {"phases": phases, "prepare_ms": prepare_ms, "load_start": load0,
                   "load_end": os.getloadavg(), "cpu_p50_ms": float(np.percentile(cpu, 50)),
                   "cpu_p99_ms": float(np.percentile(cpu, 99)), **r}
            rows.append(row)
            print(f"{phases}: {r['robots']} robots, {r['requests']} requests, plan p50 "
                  f"{r['p50_ms']:.1f} ms p99 {r['p99_ms']:.1f} ms (CPU p50 "
                  f"{row['cpu_p50_ms']:.1f} ms p99 {row['cpu_p99_ms']:.1f} ms), arrived "
                  f"{r['arrived']}, failed {r['failed']}, waits {r['waits']}, violations "
                  f"{r.get('violations')}"
                  f" (prepare {prepare_ms:.0f} ms; load {[round(v, 2) for v in load0]} -> "
                  f"{[round(v, 2) for v in os.getloadavg()]}; 2 cores shared with other "
                  f"engineers' jobs)", flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1, default=str) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
