"""Walk planning benchmark (issue 14): the presets, random start/goal pairs, the planner
against an independent baseline, every walk found executed by the program runner.

For each preset room (``wall-5x5x4``, ``bridge-8x6x4``, ``furniture-8x8x4``,
``furniture-10x10x10``, ``furniture-32x32x16``) and ``--pairs`` seeded random pairs (start: a
random site, roll and held end, and a random milestone that is valid there, i.e. whose
elements meet no solid box; goal: a random site, any roll, either end):

- the planner (:func:`roombots.room.walk.plan_walk`, default settings, the room prepared
  first: its relaxed foothold graph is built once per room, timed apart): status, wall time,
  walk duration, locks, states expanded, optimal or not;
- the baseline (:func:`roombots.room.walk_baseline.baseline_walk`: one plain Dijkstra over
  (foothold, milestone) states, same clouds, capped at ``--baseline-s``): status and least
  cost; a pair the baseline solves and the planner does not is a **mismatch**;
- every walk found: its program run by :func:`roombots.programs.runner.run_program` in the
  room (:func:`roombots.room.walk.run_walk_program`): issues, collisions, locks outside the
  docking tolerances.

Writes benchmarks/out/walk.json and docs/results/walk.md. Uses the full default database
(``db/roombots.sqlite``, SRS).

    python benchmarks/walk.py                           # 100 pairs per room
    python benchmarks/walk.py --pairs 10 --baseline-s 5 --rooms wall-5x5x4   # a quick try
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from db.store import open_store  # noqa: E402
from roombots import model  # noqa: E402
from roombots.planning.planner import valid_milestones  # noqa: E402
from roombots.room.builders import PRESETS, preset  # noqa: E402
from roombots.room.footholds import Fixed, Foothold, cloud_q  # noqa: E402
from roombots.room.occupancy import foothold_occupancy  # noqa: E402
from roombots.room.walk import (  # noqa: E402
    DEFAULT_WALK,
    FAST_WALK,
    MoveStep,
    WalkGoal,
    WalkSettings,
    WalkStart,
    clear_room_caches,
    plan_walk,
    prepare_room,
    run_walk_program,
)
from roombots.room.walk_baseline import BaselineResult, baseline_walk  # noqa: E402

PEER = {"wall-5x5x4": 15.2, "bridge-8x6x4": 560.0, "furniture-8x8x4": 297.0,
        "furniture-10x10x10": 1009.0}
"""The peer's published times (s) for 2 modules in rooms of these sizes (issue 14)."""


def pairs_for(room: Any, roadmap: Any, n: int, seed: int) -> list[tuple[WalkStart, WalkGoal]]:
    rng = np.random.default_rng(seed)
    sites = room.sites()
    out: list[tuple[WalkStart, WalkGoal]] = []
    tries = 0
    while len(out) < n:
        tries += 1
        if tries > 100 * n:
            raise RuntimeError(f"{room.name}: cannot find {n} valid starts")
        s = sites[rng.integers(len(sites))]
        fixed = Fixed.C0X if rng.random() < 0.5 else Fixed.C3X
        f = Foothold(fixed, (*s.tolist(), int(rng.integers(4))))  # type: ignore[arg-type]
        valid = np.nonzero(valid_milestones(roadmap, foothold_occupancy(room, f,
                                                                        roadmap.grid)))[0]
        if not len(valid):
            continue
        q = cloud_q(f, roadmap.q_rad[int(rng.choice(valid))])
        g = sites[rng.integers(len(sites))]
        out.append((WalkStart(fixed, f.site, q), WalkGoal(tuple(g.tolist()))))
    return out


def pct(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


SETTINGS = {"default": DEFAULT_WALK, "fast": FAST_WALK}
"""``--settings``: the planner's default (optimal A* for 200 states first) or ``FAST_WALK``
(50 states, then weighted A* w = 3; the fleet's)."""


def run_room(name: str, store: Any, n: int, seed: int, baseline_s: float,
             log: Any, settings: WalkSettings = DEFAULT_WALK, cold: bool = False
             ) -> dict[str, Any]:
    roadmap = store.roadmap("SRS")
    room = preset(name)
    t = time.perf_counter()
    footholds = prepare_room(room, roadmap)
    prepare_ms = (time.perf_counter() - t) * 1e3
    pairs = pairs_for(room, roadmap, n, seed)
    rows: list[dict[str, Any]] = []
    for k, (start, goal) in enumerate(pairs):
        if cold:  # nothing cached from the pairs before (the room's graph rebuilt, untimed)
            clear_room_caches()
            prepare_room(room, roadmap)
        c0 = time.process_time()
        res = plan_walk(room, start, goal, roadmap, settings, store.cloud_settings)
        cpu_ms = (time.process_time() - c0) * 1e3
        base = (baseline_walk(room, start, goal, roadmap, max_s=baseline_s) if baseline_s > 0
                else BaselineResult("skipped", math.inf, 0, 0.0))
        row: dict[str, Any] = {
            "start": {"fixed": start.fixed.value, "site": list(start.site),
                      "q_move": np.rint(model.move_from_rad(start.q_rad)).tolist()},
            "goal": list(goal.site), "status": res.status.value,
            "elapsed_ms": res.elapsed_ms, "cpu_ms": cpu_ms,
            "duration_s": res.duration_s if res.found else None,
            "cost_s": res.cost_s if res.found else None, "locks": res.n_locks,
            "unlocks": res.n_unlocks, "states": res.footholds_expanded,
            "footholds": res.footholds_prepared, "optimal": res.optimal,
            "baseline": base.status, "baseline_cost_s": base.cost_s if base.status == "found"
            else None, "baseline_s": base.elapsed_s, "baseline_states": base.states,
        }
        if res.found:
            _, problems = run_walk_program(room, res, "SRS", store.cloud_settings)
            row["run_problems"] = problems
            row["approaches"] = [s.approach for s in res.steps if isinstance(s, MoveStep)]
        rows.append(row)
        log(f"  {name} {k + 1}/{n}: {res.status.value} {res.elapsed_ms:.0f} ms "
            f"(CPU {cpu_ms:.0f} ms) "
            f"(baseline {base.status} {base.elapsed_s:.1f} s)")
    found = [r for r in rows if r["status"] == "found"]
    base_found = [r for r in rows if r["baseline"] == "found"]
    mismatches = [r for r in rows if r["baseline"] == "found" and r["status"] != "found"]
    both = [r for r in rows if r["baseline"] == "found" and r["status"] == "found"]
    ratios = [r["cost_s"] / r["baseline_cost_s"] for r in both if r["baseline_cost_s"] > 0]
    times = [r["elapsed_ms"] for r in rows]
    ftimes = [r["elapsed_ms"] for r in found]
    problems = [p for r in found for p in r["run_problems"]]
    approaches: dict[str, int] = {}
    for r in found:
        for a in r["approaches"]:
            approaches[a] = approaches.get(a, 0) + 1
    summary = {
        "room": name, "shape": list(room.shape), "sites": room.n_sites,
        "footholds": footholds, "prepare_ms": prepare_ms, "pairs": n,
        "found": len(found),
        "no_path": sum(r["status"] == "no_path" for r in rows),
        "limit_reached": sum(r["status"] == "limit_reached" for r in rows),
        "optimal": sum(bool(r["optimal"]) for r in found),
        "baseline_found": len(base_found),
        "baseline_no_path": sum(r["baseline"] == "no_path" for r in rows),
        "baseline_limit": sum(r["baseline"] == "limit_reached" for r in rows),
        "found_not_by_baseline": sum(r["status"] == "found" and r["baseline"] != "found"
                                     for r in rows),
        "mismatches": len(mismatches),
        "cost_ratio_max": max(ratios) if ratios else None,
        "cost_ratio_mean": float(np.mean(ratios)) if ratios else None,
        "cost_equal": sum(abs(x - 1) < 1e-9 for x in ratios),
        "time_ms_p50": pct(times, 50), "time_ms_p99": pct(times, 99),
        "time_ms_max": max(times) if times else None,
        "found_time_ms_p50": pct(ftimes, 50), "found_time_ms_p99": pct(ftimes, 99),
        "found_states_p50": pct([r["states"] for r in found], 50),
        "cpu_ms_p50": pct([r["cpu_ms"] for r in rows], 50),
        "cpu_ms_p99": pct([r["cpu_ms"] for r in rows], 99),
        "found_cpu_ms_p50": pct([r["cpu_ms"] for r in found], 50),
        "found_cpu_ms_p99": pct([r["cpu_ms"] for r in found], 99),
        "walk_s_p50": pct([r["duration_s"] for r in found], 50),
        "walk_s_max": max((r["duration_s"] for r in found), default=None),
        "locks_max": max((r["locks"] for r in found), default=None),
        "run_problems": len(problems), "run_problem_examples": problems[:5],
        "approaches": approaches,
        "peer_s": PEER.get(name),
    }
    return {"summary": summary, "queries": rows}


def _caps(out: dict[str, Any]) -> str:
    caps = out.get("baseline_caps")
    if not caps:
        return f"{out['baseline_s']:g} s"
    return ", ".join(f"{v:g} s ({k})" for k, v in caps.items())


def markdown(out: dict[str, Any]) -> str:
    lines = [
        "# Walk planning (issue 14)",
        "",
        "`python benchmarks/walk.py` (full default database `db/roombots.sqlite`, SRS; "
        f"{out['pairs']} seeded random pairs per room, seed {out['seed']}; baseline capped at "
        f"{_caps(out)} per pair). Machine: {out['machine']}, load average at the "
        f"start {out['load_start']}, at the end {out['load_end']} (2 cores shared with "
        "other jobs: wall times depend on the load; CPU times less so).",
        "",
        "Start: a random site, roll and held end, and a random milestone valid there (its "
        "elements meet no solid box; many such starts cannot move at all: `no_path` in "
        "a few ms). Goal: a random site, any roll, either end. The planner runs with the "
        f"settings `{out.get('settings', 'default')}` (default: optimal A* for "
        f"{DEFAULT_WALK.phase_expansions[0]} states, fast: for "
        f"{FAST_WALK.phase_expansions[0]}; then weighted A* w = 3 for "
        f"{DEFAULT_WALK.phase_expansions[1]:,}, then w = 8; `optimal` counts the "
        "walks proved optimal) and a 10 s limit"
        + (", every query cold (the per-room caches cleared before it)" if out.get("cold")
           else ", the per-room caches kept from pair to pair")
        + ". The baseline is a plain single-level Dijkstra over (foothold, milestone) states "
        "(`roombots/room/walk_baseline.py`).",
        "",
        "| room | footholds | prepare ms | found | optimal | no_path | limit | baseline "
        "found / no_path / capped | mismatches | cost / baseline (mean, max) | p50 ms | "
        "p99 ms | p50 ms (found) | p99 ms (found) | CPU p50 / p99 ms | CPU p50 / p99 ms "
        "(found) | walk s p50 / max | runs: problems | peer (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in out["rooms"]:
        s = r["summary"]

        def f(v: float | None, d: int = 0) -> str:
            return "–" if v is None else f"{v:.{d}f}"

        lines.append(
            f"| {s['room']} | {s['footholds']} | {s['prepare_ms']:.0f} | {s['found']} | "
            f"{s['optimal']} | {s['no_path']} | {s['limit_reached']} | "
            f"{s['baseline_found']} / {s['baseline_no_path']} / {s['baseline_limit']} | "
            f"{s['mismatches']} | {f(s['cost_ratio_mean'], 3)}, {f(s['cost_ratio_max'], 3)} | "
            f"{f(s['time_ms_p50'])} | {f(s['time_ms_p99'])} | {f(s['found_time_ms_p50'])} | "
            f"{f(s['found_time_ms_p99'])} | "
            f"{f(s.get('cpu_ms_p50'))} / {f(s.get('cpu_ms_p99'))} | "
            f"{f(s.get('found_cpu_ms_p50'))} / {f(s.get('found_cpu_ms_p99'))} | "
            f"{f(s['walk_s_p50'], 1)} / {f(s['walk_s_max'], 1)} | {s['run_problems']} | "
            f"{'–' if s['peer_s'] is None else s['peer_s']} |")
    rechecked = [r["summary"] for r in out["rooms"] if "recheck" in r["summary"]]
    if rechecked:
        lines += ["", "Re-check of the pairs the planner did not solve and the capped baseline "
                  "could not decide, with a larger cap (a baseline `found` there would be a "
                  "mismatch, and is counted in the table):", ""]
        for s in rechecked:
            c = s["recheck"]
            lines.append(f"- {s['room']}: {c['pairs']} pairs, baseline ({c['cap_s']:g} s): "
                         f"{c['found']} found, {c['no_path']} no_path, {c['limit_reached']} "
                         f"still capped")
    lines += [
        "",
        "- **mismatches**: pairs the baseline solved and the planner did not (the planner must "
        "find a walk whenever the baseline does).",
        "- **cost / baseline**: the planner's search cost over the baseline's least cost, "
        "where both found a walk (1.000: the same optimum).",
        "- **runs: problems**: every walk found, its program run with the program runner in "
        "the room (the room's solid boxes and a shell around it as occupancy, in the program "
        "frame): issues, collisions, locks off their site by more than 3 mm / 0.05 rad.",
        "- **prepare ms**: the room's relaxed foothold graph, built once per room (the first "
        "query of a room pays it; the timings above do not include it).",
        "",
        "Approaches of the moves of the walks found (`none`: no lock follows; `direct` / `vc`: "
        "the rule of 2.4; `direct_fallback`: the approach would sweep a solid box or could "
        "not be planned, so the roadmap's direct last edge docks):",
        "",
    ]
    for r in out["rooms"]:
        lines.append(f"- {r['summary']['room']}: {r['summary']['approaches']}")
    lines.append("")
    return "\n".join(lines)


def recheck(path: Path, db: str, cap: float) -> int:
    out = json.loads(path.read_text())
    store = open_store(db)
    roadmap = store.roadmap("SRS")
    for r in out["rooms"]:
        room = preset(r["summary"]["room"])
        counts = {"pairs": 0, "found": 0, "no_path": 0, "limit_reached": 0}
        for q in r["queries"]:
            if q["status"] == "found" or q["baseline"] != "limit_reached":
                continue
            start = WalkStart(Fixed(q["start"]["fixed"]), tuple(q["start"]["site"]),
                              model.rad_from_move(np.asarray(q["start"]["q_move"], float)))
            base = baseline_walk(room, start, WalkGoal(tuple(q["goal"])), roadmap, max_s=cap)
            q["baseline_recheck"] = {"status": base.status, "cap_s": cap,
                                     "elapsed_s": base.elapsed_s}
            counts["pairs"] += 1
            counts[base.status] = counts.get(base.status, 0) + 1
            print(f"  {room.name}: planner {q['status']}, baseline ({cap:g} s) {base.status}",
                  flush=True)
        r["summary"]["recheck"] = {"cap_s": cap, **counts}
        r["summary"]["mismatches"] += counts["found"]
    path.write_text(json.dumps(out, indent=1) + "\n")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=100)
    ap.add_argument("--seed", type=int, default=14)
    ap.add_argument("--baseline-s", type=float, default=20.0,
                    help="the baseline's time cap per pair (0: no baseline)")
    ap.add_argument("--rooms", nargs="+", default=list(PRESETS), choices=list(PRESETS))
    ap.add_argument("--settings", choices=list(SETTINGS), default="default",
                    help="the planner's phases: default (optimal A* for 200 states first) or "
                    "fast (FAST_WALK: 50)")
    ap.add_argument("--cold", action="store_true",
                    help="clear the per-room caches before every query (each query cold)")
    ap.add_argument("--db", default=str(REPO / "db" / "roombots.sqlite"))
    ap.add_argument("--out", default=str(REPO / "benchmarks" / "out" / "walk.json"))
    ap.add_argument("--md", default=str(REPO / "docs" / "results" / "walk.md"))
    ap.add_argument("--merge", nargs="+", metavar="JSON",
                    help="only merge the rooms of these outputs (runs split over processes) "
                    "into --out and --md")
    ap.add_argument("--recheck", metavar="JSON",
                    help="only re-run the baseline with --baseline-s on the pairs of this "
                    "output that the planner did not solve and the baseline was capped on "
                    "(are they mismatches?), and write the output back")
    args = ap.parse_args()
    if args.recheck:
        return recheck(Path(args.recheck), args.db, args.baseline_s)
    if args.merge:
        parts = [json.loads(Path(p).read_text()) for p in args.merge]
        merged = dict(parts[0])
        merged["rooms"] = [r for p in parts for r in p["rooms"]]
        merged["baseline_s"] = max(p["baseline_s"] for p in parts)
        merged["baseline_caps"] = {r["summary"]["room"]: p["baseline_s"] for p in parts
                                   for r in p["rooms"]}
        merged["load_end"] = parts[-1]["load_end"]
        Path(args.out).write_text(json.dumps(merged, indent=1) + "\n")
        Path(args.md).write_text(markdown(merged))
        print(markdown(merged))
        return 0

    def log(msg: str) -> None:
        print(msg, flush=True)

    store = open_store(args.db)
    roadmap = store.roadmap("SRS")
    # warm up: the compiled kernels and the per-roadmap tables (not timed)
    wr = preset("wall-5x5x4")
    plan_walk(wr, WalkStart(Fixed.C0X, (3, 2, 1, 0, 0, -1, 0), np.zeros(6)),
              WalkGoal((3, 2, 4, 0, 0, 1)), roadmap, SETTINGS[args.settings],
              store.cloud_settings)
    out: dict[str, Any] = {
        "pairs": args.pairs, "seed": args.seed, "baseline_s": args.baseline_s,
        "settings": args.settings, "cold": args.cold,
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs",
        "load_start": [round(v, 2) for v in os.getloadavg()], "rooms": [],
    }
    t0 = time.perf_counter()
    try:
        for name in args.rooms:
            log(f"{name} ...")
            r = run_room(name, store, args.pairs, args.seed, args.baseline_s, log,
                         SETTINGS[args.settings], args.cold)
            out["rooms"].append(r)
            log(json.dumps(r["summary"]))
    except KeyboardInterrupt:
        log("interrupted: writing what was measured")
    out["load_end"] = [round(v, 2) for v in os.getloadavg()]
    out["wall_s"] = time.perf_counter() - t0
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    Path(args.md).write_text(markdown(out))
    log(markdown(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
