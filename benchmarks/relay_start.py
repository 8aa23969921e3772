"""The first plate relay of a fresh process, before and after the stored leg templates.

Each run is a new Python process that imports the relay and plans the 3-metamodule chain of
docs/fleet.md (``plan_relay`` on a 14 x 13 x 6 floor, no turns); the clock covers the import
and the first plan. ``before``: the store emptied first, so the two hand-over programs are
synthesised and run (what every process did until now); ``after``: the stored templates
(``roombots/room/relay_templates.py``). Then a second plan in the same process (cached).

Usage: ``python benchmarks/relay_start.py [--runs N]``; writes
``benchmarks/out/relay_start.json`` and the table of ``docs/results/relay.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r'''
import json, sys, time
t0 = time.perf_counter()
from types import SimpleNamespace
import roombots.room.relay_templates as store
if sys.argv[1] == "before":
    store.TEMPLATES.clear()
from roombots.room.builders import floor
from roombots.room.fleet import robot_boxes
from roombots.room.relay import plan_relay, spot_boxes
from roombots.room.reservations import box_keys
from roombots.room.room import Room
ROOM = floor(Room.empty((14, 13, 6)))
def robot(rid, site):
    boxes = frozenset(box_keys(robot_boxes("C0X", site, [0] * 6, "SRS"), ROOM.shape))
    return SimpleNamespace(id=rid, site=site, connection="SRS", fixed="C0X", q=(0.0,) * 6,
                           state="idle", boxes=boxes)
robots = [robot(1, (4, 3, 1, 0, 0, -1, 0)), robot(2, (4, 8, 1, 0, 0, -1, 1)),
          robot(3, (9, 8, 1, 0, 0, -1, 2))]
plate = frozenset(box_keys(spot_boxes((6, 3, 1), ROOM), ROOM.shape))
t1 = time.perf_counter()
plan = plan_relay(ROOM, robots, [], {1: plate}, 1, (6.0, 3.0, 1.0), (9.0, 5.5, 1.0))
t2 = time.perf_counter()
assert plan.status == "planned", plan.reason
plan_relay(ROOM, robots, [], {1: plate}, 1, (6.0, 3.0, 1.0), (9.0, 5.5, 1.0))
t3 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "first_plan_s": t2 - t1, "total_s": t2 - t0,
                  "second_plan_s": t3 - t2, "legs": len(plan.legs)}))
'''


def run(mode: str) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", CHILD, mode], env=env, check=True,
                         capture_output=True, text=True, cwd=ROOT).stdout
    return json.loads(out.strip().splitlines()[-1])  # type: ignore[no-any-return]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    if not 1 <= args.runs <= 50:
        raise SystemExit(f"--runs: expected 1..50, got {args.runs}")
    load = os.getloadavg()
    res: dict[str, list[dict[str, float]]] = {"before": [], "after": []}
    for i in range(args.runs):
        for mode in ("before", "after"):
            r = run(mode)
            res[mode].append(r)
            print(f"run {i + 1} {mode:6s}: first plan {r['first_plan_s']:.2f} s, import + "
                  f"first plan {r['total_s']:.2f} s, second plan {r['second_plan_s']:.3f} s",
                  flush=True)
    load2 = os.getloadavg()
    summary = {m: {k: statistics.median(r[k] for r in rs) for k in rs[0]}
               for m, rs in res.items()}
    doc = {"runs": res, "median": summary, "loadavg_start": load, "loadavg_end": load2,
           "note": "machine shared by several engineers while measured"}
    out = ROOT / "benchmarks" / "out"
    out.mkdir(parents=True, exist_ok=True)
    (out / "relay_start.json").write_text(json.dumps(doc, indent=2))
    b, a = summary["before"], summary["after"]
    table = (
        "# The first plate relay of a process (`benchmarks/relay_start.py`)\n\n"
        f"Median of {args.runs} fresh processes each; load average {load[0]:.1f} at the start, "
        f"{load2[0]:.1f} at the end (2 cores shared by several engineers while measured).\n\n"
        "| | first `plan_relay` | import + first plan | second plan (same process) |\n"
        "|---|---|---|---|\n"
        f"| before (hand-overs synthesised) | {b['first_plan_s']:.2f} s | {b['total_s']:.2f} s "
        f"| {b['second_plan_s'] * 1000:.0f} ms |\n"
        f"| after (stored templates) | {a['first_plan_s']:.2f} s | {a['total_s']:.2f} s "
        f"| {a['second_plan_s'] * 1000:.0f} ms |\n")
    (ROOT / "docs" / "results" / "relay.md").write_text(table)
    print(table)


if __name__ == "__main__":
    main()
