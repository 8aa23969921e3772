"""Path planning benchmark: milestone A* (and the report's greedy search) vs OMPL.

(a) In-process time per path query on the default database (``db/roombots.sqlite``,
through ``db/store.py``) with random obstacle sets of 10–60 boxes around the
metamodule: A* with lazy edge checks (the default), A* with every edge masked first
(one vectorised AND), scipy.sparse.csgraph Dijkstra over the masked CSR graph (the
baseline), and the report's greedy depth-first search (4.5.5).

(b) Side by side with OMPL (PRM and RRTConnect) on a subset of the same queries: the
same start, goal and occupancy; OMPL plans in joint space (six SO(2) joints, so it
wraps like our moves) with a validity checker on our geometry (the metamodule's rest
cloud at the pose, from the same cloud code as the edges, against the occupancy, and
self-collision at the pose) and its usual discrete motion check (the space's
default resolution). Each OMPL path is then swept under the servo law with
:func:`roombots.clouds.api.compute_cloud` (the exact cloud of what the robot would do,
waypoint to waypoint) and checked against the occupancy.

Prints the tables and writes benchmarks/out/planning.json and docs/results/planning.md.

    python benchmarks/planning.py                      # default: 1000 A* queries, 50 OMPL
    python benchmarks/planning.py --queries 200 --ompl-queries 5 --ompl-time 0.5  # a quick try

Without a database it builds a *proxy* roadmap (the same milestones and neighbour
relation, clouds approximated by the element boxes at 8 poses along each move) and says
so in its output: timings on it are indicative only.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core

import argparse  # noqa: E402
import itertools  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from roombots import model  # noqa: E402
from roombots.clouds.api import compute_cloud, compute_clouds  # noqa: E402
from roombots.model.constants import BOX, Connection  # noqa: E402
from roombots.model.grid import Grid  # noqa: E402
from roombots.model.kinematics import submodule_poses  # noqa: E402
from roombots.planning.planner import (  # noqa: E402
    PathResult,
    PlannerSettings,
    astar,
    dijkstra_csgraph,
    greedy_report,
    prepare,
)
from roombots.planning.roadmap import Roadmap  # noqa: E402

# --- the roadmap ---------------------------------------------------------------------


def load_roadmap(db_path: Path, connection: str) -> tuple[Roadmap, str]:
    """The database's roadmap, or a proxy one when there is no database."""
    if db_path.is_file():
        from db.store import open_store

        store = open_store(db_path)
        return store.roadmap(connection), f"database {db_path}"
    return proxy_roadmap(connection), "PROXY roadmap (no database: clouds approximated)"


def proxy_roadmap(connection: str, samples: int = 8) -> Roadmap:
    """Milestones and neighbour edges of the database, with cheap stand-in clouds: the
    element boxes at ``samples`` poses along each move (joint-linear), and the servo
    law's durations. Only for trying the benchmark without a database."""
    from roombots.model.motion import simulate_moves
    from roombots.model.shapes import shape_table
    from roombots.planning.milestones import milestone_ids, neighbour_pairs

    table = shape_table(connection)
    rows = milestone_ids(table)
    src_rows, dst_rows = neighbour_pairs(table)
    row_of = np.full(len(table), -1, dtype=np.int64)
    row_of[rows] = np.arange(len(rows))
    src, dst = row_of[src_rows], row_of[dst_rows]
    q = table.q_rad[rows]
    dq = model.wrap_angle(q[dst] - q[src])
    grid = Grid.centred((5, 5, 5))
    words = np.zeros((len(src), grid.n_words), dtype=np.uint64)
    durations = np.zeros(len(src))
    sizes = np.zeros(len(src), dtype=np.int64)
    f = np.linspace(0.0, 1.0, samples)
    for lo in range(0, len(src), 4000):
        sl = slice(lo, lo + 4000)
        n = len(src[sl])
        poses = q[src[sl]][:, None, :] + f[None, :, None] * dq[sl][:, None, :]
        _, centres = submodule_poses(poses.reshape(-1, 6), connection)
        boxes = np.rint(centres[:, ::2] / BOX).astype(np.int64).reshape(n, -1, 3)
        idx = grid.bit_index(boxes.reshape(-1, 3)).reshape(n, -1)
        for k in range(n):
            u = np.unique(idx[k])
            sizes[lo + k] = len(u)
            np.bitwise_or.at(words[lo + k], u // 64,
                             np.left_shift(np.uint64(1), (u % 64).astype(np.uint64)))
        durations[sl] = simulate_moves(q[src[sl]], q[src[sl]] + dq[sl]).durations
    return Roadmap(connection=Connection.parse(connection), grid=grid, q_rad=q,
                   end_position=table.end_position[rows],
                   element_boxes=table.element_boxes[rows], src=src, dst=dst,
                   duration=durations, cloud_size=sizes, words=words)


# --- queries -------------------------------------------------------------------------


@dataclass(frozen=True)
class Query:
    start: int
    goal: int
    boxes: np.ndarray  # (K, 3) occupied boxes
    words: np.ndarray  # (W,) uint64


def workspace_boxes(rm: Roadmap) -> np.ndarray:
    """Every box some edge's cloud touches (the space around the metamodule), (B, 3)."""
    union = np.bitwise_or.reduce(rm.words, axis=0)
    return rm.grid.boxes_from_words(union)


def make_queries(rm: Roadmap, n: int, lo: int, hi: int, seed: int) -> list[Query]:
    """Random start/goal milestones and lo..hi obstacle boxes from the workspace, never the
    root box nor a box of the start's or goal's elements (those queries are trivially
    blocked)."""
    rng = np.random.default_rng(seed)
    space = workspace_boxes(rm)
    space = space[np.abs(space).sum(axis=1) > 0]
    out = []
    for _ in range(n):
        s, g = (int(x) for x in rng.choice(rm.n_milestones, 2, replace=False))
        ends = {tuple(b) for b in np.concatenate([rm.element_boxes[s],
                                                  rm.element_boxes[g]]).tolist()}
        allowed = np.array([tuple(b) not in ends for b in space.tolist()])
        pool = space[allowed]
        k = int(rng.integers(lo, hi + 1))
        boxes = pool[rng.choice(len(pool), size=min(k, len(pool)), replace=False)]
        out.append(Query(s, g, boxes, rm.grid.words_from_boxes(boxes)))
    return out


def percentiles(ms: list[float]) -> dict[str, float]:
    a = np.asarray(ms)
    if not len(a):
        return {"p50_ms": math.nan, "p99_ms": math.nan, "mean_ms": math.nan, "max_ms": math.nan}
    return {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "mean_ms": float(a.mean()), "max_ms": float(a.max())}


Planner = Callable[..., PathResult]


def run_planner(rm: Roadmap, queries: list[Query], planner: Planner, cost: str,
                settings: PlannerSettings,
                repeats: int = 1) -> tuple[dict[str, Any], list[PathResult]]:
    """Each query once (the figures), and with ``repeats`` > 1 the per-query minimum over
    that many further runs (``min_repeat``: what the code costs without other jobs'
    preemptions on a shared machine)."""
    results = []
    times = []
    best = []
    for qu in queries:
        t0 = time.perf_counter()
        res = planner(rm, qu.start, qu.goal, qu.words, cost, settings)
        times.append((time.perf_counter() - t0) * 1e3)
        results.append(res)
        if repeats > 1:
            again = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                planner(rm, qu.start, qu.goal, qu.words, cost, settings)
                again.append((time.perf_counter() - t0) * 1e3)
            best.append(min(again))
    statuses: dict[str, int] = {}
    for r in results:
        statuses[r.status.value] = statuses.get(r.status.value, 0) + 1
    found = [r for r in results if r.found]
    summary = {
        **percentiles(times),
        "statuses": statuses,
        "mean_edges_checked": float(np.mean([r.edges_checked for r in results])),
        "mean_expanded": float(np.mean([r.expanded for r in results])),
        "mean_path_edges": float(np.mean([len(r.edge_ids) for r in found])) if found else 0.0,
        "found_free_ms": percentiles([t for t, r in zip(times, results, strict=True)
                                      if r.found and len(r.edge_ids) > 0]),
        "min_repeat": {**percentiles(best), "repeats": repeats} if best else None,
    }
    return summary, results


# --- OMPL ------------------------------------------------------------------------------


def pose_collides(q: np.ndarray, connection: str, grid: Grid, occupied: np.ndarray) -> bool:
    """Our geometry at one pose (6,): the metamodule's rest cloud (the boxes its 8
    submodule solids enter at this pose, from the same cloud code as the edges, exact up
    to its 2 mm accuracy) meets the occupancy bitset ``occupied`` (W,) over ``grid``, or
    the pose self-collides."""
    cloud = compute_clouds(q[None], q[None], connection)[0]
    if cloud.self_collision is not None:
        return True
    boxes = cloud.boxes[grid.contains(cloud.boxes)]  # a box outside the grid is free
    idx = grid.bit_index(boxes)
    bits = (occupied[idx // 64] >> (idx % 64).astype(np.uint64)) & np.uint64(1)
    return bool(bits.any())


def ompl_plan(planner_name: str, rm: Roadmap, qu: Query, time_limit: float,
              seed: int) -> dict[str, Any]:
    from ompl import base as ob
    from ompl import geometric as og

    conn = rm.connection.value
    space = ob.CompoundStateSpace()
    for _ in range(6):
        space.addSubspace(ob.SO2StateSpace(), 1.0)
    ss = og.SimpleSetup(space)
    checks = [0]

    def valid(state: Any) -> bool:
        checks[0] += 1
        q = np.array([state[i].value for i in range(6)])
        return not pose_collides(q, conn, rm.grid, qu.words)

    ss.setStateValidityChecker(valid)
    start, goal = space.allocState(), space.allocState()
    # OMPL's SO(2) bounds are [-π, π) (model.wrap_angle gives (-π, π]).
    qs = np.mod(rm.q_rad[qu.start] + math.pi, 2 * math.pi) - math.pi
    qg = np.mod(rm.q_rad[qu.goal] + math.pi, 2 * math.pi) - math.pi
    for i in range(6):
        start[i].value = float(qs[i])
        goal[i].value = float(qg[i])
    ss.setStartAndGoalStates(start, goal)
    si = ss.getSpaceInformation()
    planner = {"PRM": og.PRM, "RRTConnect": og.RRTConnect}[planner_name](si)
    ss.setPlanner(planner)
    try:  # stop at the first solution (PRM would otherwise use the whole time)
        obj = ob.PathLengthOptimizationObjective(si)
        obj.setCostThreshold(ob.Cost(math.inf))
        ss.setOptimizationObjective(obj)
    except (AttributeError, TypeError):
        pass
    t0 = time.perf_counter()
    ss.solve(time_limit)
    elapsed = time.perf_counter() - t0
    exact = bool(ss.haveExactSolutionPath())
    out: dict[str, Any] = {"elapsed_ms": elapsed * 1e3, "found": exact,
                           "validity_checks": checks[0],
                           "resolution": si.getStateValidityCheckingResolution()}
    if not exact:
        return out
    path = ss.getSolutionPath()
    pts = np.array([[path.getState(k)[i].value for i in range(6)]
                    for k in range(path.getStateCount())])
    # Unwrap: each leg turns every joint by the wrapped difference, as OMPL's SO(2) does.
    unwrapped = np.concatenate([pts[:1], pts[:1] + np.cumsum(
        model.wrap_angle(np.diff(pts, axis=0)), axis=0)])
    cloud = compute_cloud(unwrapped, conn)
    occ = {tuple(b) for b in qu.boxes.tolist()}
    hit = sorted(occ & {tuple(b) for b in cloud.boxes.tolist()})
    out.update({"waypoints": len(pts), "collides": bool(hit), "colliding_boxes": len(hit),
                "self_collides": cloud.self_collision is not None,
                "servo_duration_s": cloud.duration_s, "cloud_size": cloud.size})
    return out


def astar_path_recheck(rm: Roadmap, res: PathResult, qu: Query) -> bool:
    """Whether an A* path is free under clouds recomputed now with compute_cloud."""
    if not len(res.edge_ids):
        return True
    q0 = rm.q_rad[res.path[0]]
    steps = model.wrap_angle(np.diff(rm.q_rad[res.path], axis=0))
    pts = np.concatenate([q0[None], q0 + np.cumsum(steps, axis=0)])
    occ = {tuple(b) for b in qu.boxes.tolist()}
    for a, b in itertools.pairwise(pts):
        c = compute_cloud(np.stack([a, b]), rm.connection)
        if occ & {tuple(x) for x in c.boxes.tolist()} or c.self_collision is not None:
            return False
    return True


# --- report ----------------------------------------------------------------------------


def fmt(x: float) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3f}"


def markdown(report: dict[str, Any]) -> str:
    a = report["in_process"]
    lines = [
        "# Path planning: milestone A* vs the report's greedy search vs OMPL",
        "",
        f"Generated by `benchmarks/planning.py` on {report['machine']} ({report['date']}).",
        f"Roadmap: {report['roadmap']['source']}: {report['roadmap']['milestones']} milestones,"
        f" {report['roadmap']['edges']} directed edges, grid {report['roadmap']['grid']}"
        f" ({report['roadmap']['words']} words per bitset), connection"
        f" {report['roadmap']['connection']}.",
        f"Queries: {report['queries']} random start/goal milestone pairs, each with"
        f" {report['obstacles'][0]}–{report['obstacles'][1]} random occupied boxes drawn from"
        " the boxes any edge cloud touches (never the root box nor a box of the start's or"
        " goal's elements); cost = time.",
        "",
        *([("**Dry run on a proxy roadmap** (no database was built yet: clouds approximated by"
             " the element boxes at 8 poses per move). Timings show the method only;"
             " regenerate on the default database: `python benchmarks/planning.py`."), ""]
          if report["roadmap"]["source"].startswith("PROXY") else []),
        f"Machine load during the run: the process got {report['cpu_share']:.0%} of one core"
        " (CPU time / wall time); with other jobs running, the p99 figures include their"
        " preemptions.",
        "",
        "## In-process time per query",
        "",
        "| planner | p50 ms | p99 ms | mean ms | max ms | p50 ms (paths found) |"
        " min-of-repeats p50 / p99 ms | clouds tested / query | milestones expanded |"
        " statuses |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for name, s in a.items():
        st = ", ".join(f"{k} {v}" for k, v in sorted(s["statuses"].items()))
        mr = s.get("min_repeat")
        mrs = f"{fmt(mr['p50_ms'])} / {fmt(mr['p99_ms'])}" if mr else "–"
        lines.append(
            f"| {name} | {fmt(s['p50_ms'])} | {fmt(s['p99_ms'])} | {fmt(s['mean_ms'])} |"
            f" {fmt(s['max_ms'])} | {fmt(s['found_free_ms']['p50_ms'])} | {mrs} |"
            f" {s['mean_edges_checked']:.0f} | {s['mean_expanded']:.1f} | {st} |")
    lines += [
        "",
        f"Targets (issue 5): A* p50 <= 1 ms, p99 <= 5 ms. A* (lazy) p50"
        f" {fmt(a['astar_lazy']['p50_ms'])} ms, p99 {fmt(a['astar_lazy']['p99_ms'])} ms."
        f" All exact planners agree on every query's status and cost:"
        f" {report['agreement']['all_agree']} ({report['agreement']['compared']} queries)."
        f" Greedy paths cost on average {report['agreement']['greedy_cost_ratio']:.2f}× the"
        " optimum where both found one (report 4.5.5: 0.3 s free, 1.5 s with obstacles,"
        " 20–70 clouds, with clouds computed online; here they are looked up).",
        "",
        "p50/p99 ms: each query timed once, as a client sees it. Min-of-repeats: the same"
        " queries each run again `--repeats` times, keeping each query's fastest run (the"
        " code's own cost, without other processes' preemptions), then p50/p99 over the"
        " queries.",
        "",
        "- `astar_lazy`: A* (numba kernel) testing an edge's cloud bitset only when the search"
        " would relax it (the default).",
        "- `astar_mask`: A* after masking every edge with one vectorised AND"
        " (words (E, W) & occupancy (W,)).",
        "- `dijkstra_csgraph`: scipy.sparse.csgraph.dijkstra from the start over the masked"
        " CSR graph (blocked edges weighted ∞), the baseline.",
        "- `greedy_report`: the report's depth-first findPath (4.5.5), closest neighbour"
        " first by end-effector distance + 1e-3 × Σ|Δq|.",
        "",
    ]
    o = report.get("ompl")
    if o:
        lines += [
            "## Side by side with OMPL",
            "",
            f"{o['queries']} of the queries above, OMPL {o['version']} time limit"
            f" {o['time_limit_s']} s per query, joint space of six SO(2) joints, validity"
            " checker on our geometry: the metamodule's rest cloud at the pose (the boxes its"
            " submodule solids enter, from the cloud code, exact up to 2 mm) meets the"
            " occupancy, or the pose self-collides; motion check: OMPL's"
            f" discrete check at its default resolution ({o['resolution']} of the space's"
            " extent). Each OMPL path is swept under the servo law, waypoint to waypoint"
            " (`compute_cloud`), and checked against the occupancy. The rows \"no"
            " obstacles\" plan the same start and goal in an empty occupancy (a control: OMPL"
            " works, and what a query costs it without obstacles); the row with a longer time"
            " limit runs the first queries again with more time.",
            "",
            "| planner | success | p50 ms | p99 ms | mean ms | validity checks / query |"
            " paths colliding (exact cloud) | self-colliding | mean servo duration s |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for name, s in o["planners"].items():
            lines.append(
                f"| {name} | {s['found']}/{s.get('queries', o['queries'])} | {fmt(s['p50_ms'])} |"
                f" {fmt(s['p99_ms'])} | {fmt(s['mean_ms'])} | {s['mean_validity_checks']:.0f} |"
                f" {s['colliding']}/{s['found']} | {s['self_colliding']}/{s['found']} |"
                f" {fmt(s['mean_duration_s'])} |")
        lines += [
            "",
            f"A* on the same queries: found {o['astar_found']}/{o['queries']}; every A* path"
            f" re-swept with compute_cloud is free: {o['astar_recheck_free']}"
            f" ({o['astar_rechecked']} paths)"
            + (" (expected to fail on the proxy roadmap, whose edge clouds are stand-ins; on"
               " the database the edge clouds are these clouds)"
               if report["roadmap"]["source"].startswith("PROXY") else "")
            + f"; mean duration {fmt(o['astar_mean_duration_s'])} s."
            f" Queries where A* has no path over the milestones but OMPL found one free under"
            f" the exact cloud: {o['ompl_only_free']}.",
            "",
            "Narrow passages: of 50 random perturbations (σ = 0.05 rad per joint) of each"
            " query's start pose, a median"
            f" {fmt(float(np.median(o['start_neighbourhood_valid'])))} are valid; for"
            f" {sum(v == 0 for v in o['start_neighbourhood_valid'])}/{o['queries']} starts"
            " none is. At a shape position the elements fill their boxes exactly, so next to"
            " an occupied box almost every small motion enters it: the free space around the"
            " start is nearly lower-dimensional (moves that keep some joints on the grid),"
            " which the milestone edges follow by construction and random sampling rarely"
            " hits.",
            "",
            "Why OMPL's paths can collide: its validity checker samples poses (every"
            " resolution step along a straight joint-space segment), but the robot sweeps"
            " between the samples, and under the servo law it does not follow the straight"
            " segment (the joints arrive at different times); the cloud is exact up to 2 mm"
            " (a box the solid comes within 2 mm of counts).",
        ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--db", type=Path, default=ROOT / "db" / "roombots.sqlite")
    ap.add_argument("--connection", default="SRS")
    ap.add_argument("--queries", type=int, default=1000, help="in-process path queries")
    ap.add_argument("--min-obstacles", type=int, default=10)
    ap.add_argument("--max-obstacles", type=int, default=60)
    ap.add_argument("--ompl-queries", type=int, default=50, help="0 to skip OMPL")
    ap.add_argument("--ompl-time", type=float, default=1.0, help="OMPL time limit per query (s)")
    ap.add_argument("--ompl-long-queries", type=int, default=3,
                    help="also run RRTConnect with --ompl-long-time on this many queries")
    ap.add_argument("--ompl-long-time", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=3,
                    help="also time each query this many more times and keep the minimum "
                         "(exact planners; 1 to skip)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "planning.json")
    ap.add_argument("--md", type=Path, default=ROOT / "docs" / "results" / "planning.md")
    args = ap.parse_args(argv)

    wall0, cpu0 = time.perf_counter(), time.process_time()
    t0 = time.perf_counter()
    rm, source = load_roadmap(args.db, args.connection)
    load_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    prepare(rm)
    prepare_s = time.perf_counter() - t0
    print(f"{source}: {rm.n_milestones} milestones, {rm.n_edges} edges "
          f"(loaded in {load_s:.1f} s, prepared in {prepare_s:.2f} s)", flush=True)
    queries = make_queries(rm, args.queries, args.min_obstacles, args.max_obstacles, args.seed)
    # Warm up every planner on a few queries (JIT, caches) before timing.
    for qu in queries[:5]:
        for f in (astar, dijkstra_csgraph, greedy_report):
            f(rm, qu.start, qu.goal, qu.words, "time")
    lazy, mask = PlannerSettings(edge_check="lazy"), PlannerSettings(edge_check="mask")
    variants: dict[str, tuple[Planner, PlannerSettings]] = {
        "astar_lazy": (astar, lazy), "astar_mask": (astar, mask),
        "dijkstra_csgraph": (dijkstra_csgraph, lazy), "greedy_report": (greedy_report, lazy),
    }
    summaries: dict[str, Any] = {}
    results: dict[str, list[PathResult]] = {}
    for name, (f, st) in variants.items():
        reps = args.repeats if name != "greedy_report" else 1
        summaries[name], results[name] = run_planner(rm, queries, f, "time", st, reps)
        s = summaries[name]
        print(f"{name:18s} p50 {s['p50_ms']:8.3f} ms  p99 {s['p99_ms']:8.3f} ms  "
              f"mean {s['mean_ms']:8.3f} ms  clouds {s['mean_edges_checked']:8.0f}  "
              f"{s['statuses']}", flush=True)
    exact = ("astar_lazy", "astar_mask", "dijkstra_csgraph")
    agree = all(
        len({results[n][i].status for n in exact}) == 1
        and (not results[exact[0]][i].found
             or max(results[n][i].cost for n in exact) - min(results[n][i].cost for n in exact)
             <= 1e-9 * max(1.0, results[exact[0]][i].cost))
        for i in range(len(queries)))
    ratios = [results["greedy_report"][i].cost / results["astar_lazy"][i].cost
              for i in range(len(queries))
              if results["astar_lazy"][i].found and results["astar_lazy"][i].cost > 0
              and results["greedy_report"][i].found]
    g = rm.grid
    report: dict[str, Any] = {
        "machine": f"{platform.node()} {platform.processor() or platform.machine()}"
                   f" Python {platform.python_version()}",
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "roadmap": {"source": source, "milestones": rm.n_milestones, "edges": rm.n_edges,
                    "grid": f"{g.shape[0]}×{g.shape[1]}×{g.shape[2]} from {list(g.lo)}",
                    "words": g.n_words, "connection": rm.connection.value,
                    "load_s": load_s, "prepare_s": prepare_s},
        "queries": len(queries), "obstacles": [args.min_obstacles, args.max_obstacles],
        "seed": args.seed,
        "in_process": summaries,
        "agreement": {"all_agree": agree, "compared": len(queries),
                      "greedy_cost_ratio": float(np.mean(ratios)) if ratios else math.nan},
    }

    if args.ompl_queries > 0:
        from importlib.metadata import version

        from ompl import util as ou

        ou.setLogLevel(ou.LogLevel.LOG_ERROR)
        ou.RNG.setSeed(args.seed + 1)
        sub = queries[: args.ompl_queries]
        ompl_out: dict[str, Any] = {"queries": len(sub), "time_limit_s": args.ompl_time,
                                    "version": version("ompl"),
                                    "planners": {}}
        per_query: dict[str, list[dict[str, Any]]] = {}
        empty = np.zeros(rm.grid.n_words, dtype=np.uint64)
        no_obstacles = [Query(qu.start, qu.goal, np.zeros((0, 3), dtype=np.int64), empty)
                        for qu in sub]
        # Warm the cloud code's compilation outside the timed runs.
        pose_collides(rm.q_rad[0], rm.connection.value, rm.grid, empty)
        t1 = args.ompl_time
        runs_of = {"PRM": ("PRM", sub, t1), "RRTConnect": ("RRTConnect", sub, t1),
                   "PRM (no obstacles)": ("PRM", no_obstacles, t1),
                   "RRTConnect (no obstacles)": ("RRTConnect", no_obstacles, t1)}
        if args.ompl_long_queries > 0:
            runs_of[f"RRTConnect ({args.ompl_long_time:g} s)"] = (
                "RRTConnect", sub[: args.ompl_long_queries], args.ompl_long_time)
        for name, (planner_name, qset, limit) in runs_of.items():
            runs = []
            for k, qu in enumerate(qset):
                runs.append(ompl_plan(planner_name, rm, qu, limit, args.seed + k + 1))
            per_query[name] = runs
            found = [r for r in runs if r["found"]]
            ompl_out["resolution"] = runs[0]["resolution"] if runs else math.nan
            ompl_out["planners"][name] = {
                "queries": len(runs), "time_limit_s": limit,
                **percentiles([r["elapsed_ms"] for r in runs]),
                "found": len(found),
                "colliding": sum(r["collides"] for r in found),
                "self_colliding": sum(r["self_collides"] for r in found),
                "mean_duration_s": float(np.mean([r["servo_duration_s"] for r in found]))
                if found else math.nan,
                "mean_validity_checks": float(np.mean([r["validity_checks"] for r in runs])),
            }
            s = ompl_out["planners"][name]
            print(f"OMPL {name:26s} found {s['found']}/{len(runs)}  p50 {s['p50_ms']:8.1f} ms"
                  f"  colliding {s['colliding']}  self {s['self_colliding']}", flush=True)
        # How narrow the free space around the start is: valid fraction of 50 random
        # perturbations (σ = 0.05 rad per joint) of the start pose.
        prng = np.random.default_rng(args.seed)
        nbhd = [float(np.mean([not pose_collides(
            rm.q_rad[qu.start] + prng.normal(0.0, 0.05, 6), rm.connection.value, rm.grid,
            qu.words) for _ in range(50)])) for qu in sub]
        ompl_out["start_neighbourhood_valid"] = nbhd
        a_res = results["astar_lazy"][: len(sub)]
        a_found = [(r, qu) for r, qu in zip(a_res, sub, strict=True) if r.found]
        rechecked = [astar_path_recheck(rm, r, qu) for r, qu in a_found]
        ompl_out.update({
            "astar_found": len(a_found),
            "astar_rechecked": len(rechecked),
            "astar_recheck_free": all(rechecked),
            "astar_mean_duration_s": float(np.mean([r.cost for r, _ in a_found]))
            if a_found else math.nan,
            "ompl_only_free": sum(
                1 for i in range(len(sub)) if not a_res[i].found
                and any(per_query[n][i]["found"] and not per_query[n][i]["collides"]
                        for n in ("PRM", "RRTConnect"))),
            "per_query": per_query,
        })
        report["ompl"] = ompl_out

    report["cpu_share"] = (time.process_time() - cpu0) / (time.perf_counter() - wall0)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2, default=float) + "\n")
    args.md.parent.mkdir(parents=True, exist_ok=True)
    args.md.write_text(markdown(report))
    print(markdown(report))
    return report


if __name__ == "__main__":
    status = main()
    sys.exit(0 if status["agreement"]["all_agree"] else 1)
