"""Completeness of /v1/path's planner (issue 13): the roadmap alone, the roadmap + the fine
fallback, and an independent reference search, on cluttered queries.

Queries: ``benchmarks/planning.py``'s generator (random start and goal milestones, 10..60
obstacle boxes from the workspace), our seed. For each query:

1. today's planner: A* over the stored roadmap (``roombots.planning.planner.astar``);
2. the new planner: the same, then, when the roadmap proves ``no_path``, the fallback
   (``roombots.planning.fallback.fallback_search``) with the server's budget (default 200 ms):
   the lazy search with one fine-cloud cache shared by the run's queries (as the server keeps
   it), and with the stored fine level (``--fine-db``: a database built with
   ``--resolution fine``) both the lazy search over it (the first version, weight 2) and the
   indexed search (``roombots.planning.fine_search``, the server's default when a level is
   stored), side by side in the same run;
3. the reference (this file's own code, NOT the product's planner, lattice or cache): a
   best-first search over the joint lattice S every π/3, M every π/4 with every one- and
   two-joint move plus the roadmap's stored edges, expanding a node by computing the clouds
   of all its moves with the kernel (``compute_clouds``, batched, cached by the exact move)
   and keeping the free ones; a node is exhausted when all its moves are known; it stops at
   the goal (solved), when nothing is left (infeasible on the lattice) or at its cap
   (``--ref-cap`` s per query; undecided).

Every path found by either planner is swept again here with ``compute_clouds`` (all legs)
and must be free. Writes ``benchmarks/out/completeness.json`` and
``docs/results/completeness.md``.

    python benchmarks/completeness.py --queries 200 --ref-cap 10
"""

from __future__ import annotations

import argparse
import heapq
import json
import os
import resource
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from planning import make_queries  # noqa: E402

from db.store import open_store  # noqa: E402
from roombots import model  # noqa: E402
from roombots.clouds.api import compute_clouds  # noqa: E402
from roombots.model.kinematics import forward_kinematics  # noqa: E402
from roombots.planning.fallback import (  # noqa: E402
    INDEXED_WEIGHT,
    LAZY_WEIGHT,
    FallbackSettings,
    FineClouds,
    fallback_search,
    warm_up,
)
from roombots.planning.planner import PathStatus, astar, path_steps, prepare  # noqa: E402
from roombots.planning.roadmap import Roadmap  # noqa: E402

# --- the reference (independent of roombots.planning.fine / fallback) -----------------------

S_STEP, M_STEP = np.pi / 3, np.pi / 4
REF_STEP = np.array([S_STEP, M_STEP, S_STEP, S_STEP, M_STEP, S_STEP])
REF_PERIOD = np.array([6, 8, 6, 6, 8, 6])


def ref_moves() -> np.ndarray:
    out = []
    for a in range(6):
        for sa in (-1, 1):
            d = np.zeros(6, dtype=np.int64)
            d[a] = sa
            out.append(d)
            for b in range(a + 1, 6):
                for sb in (-1, 1):
                    e = d.copy()
                    e[b] = sb
                    out.append(e)
    return np.array(out)


REF_MOVES = ref_moves()  # (72, 6)
assert len(REF_MOVES) == 72


class Reference:
    """The reference search with its own cloud cache (exact moves, no symmetry)."""

    def __init__(self, rm: Roadmap) -> None:
        self.rm = rm
        self.cache: dict[tuple[int, ...], tuple[frozenset[tuple[int, int, int]], bool]] = {}
        self.computed = 0
        self.node_of_row: dict[tuple[int, ...], int] = {}
        for r, q in enumerate(rm.q_rad):
            st = np.rint(q / REF_STEP).astype(np.int64) % REF_PERIOD
            self.node_of_row[tuple(st.tolist())] = r

    def clouds(self, starts: np.ndarray, incs: np.ndarray) -> list[tuple[frozenset, bool]]:
        keys = [tuple(s.tolist()) + tuple(d.tolist()) for s, d in zip(starts, incs, strict=True)]
        todo = [i for i, k in enumerate(keys) if k not in self.cache]
        if todo:
            qa = starts[todo] * REF_STEP
            got = compute_clouds(qa, qa + incs[todo] * REF_STEP, self.rm.connection)
            self.computed += len(todo)
            for i, c in zip(todo, got, strict=True):
                self.cache[keys[i]] = (frozenset(map(tuple, c.boxes.tolist())),
                                       c.self_collision is not None)
        return [self.cache[k] for k in keys]

    def search(self, start: int, goal: int, occupied: set[tuple[int, int, int]],
               occ_words: np.ndarray, cap_s: float) -> tuple[str, list[np.ndarray], float]:
        """(solved | infeasible | undecided, path of joint vectors (rad), servo time)."""
        rm = self.rm
        t0 = time.perf_counter()
        s = tuple((np.rint(rm.q_rad[start] / REF_STEP).astype(np.int64) % REF_PERIOD).tolist())
        g = tuple((np.rint(rm.q_rad[goal] / REF_STEP).astype(np.int64) % REF_PERIOD).tolist())
        gs = np.array(g)

        def h(n: tuple[int, ...]) -> float:
            d = np.abs((gs - np.array(n) + REF_PERIOD // 2) % REF_PERIOD - REF_PERIOD // 2)
            return float(d.sum())

        parent: dict[tuple[int, ...], tuple[tuple[int, ...] | None, np.ndarray, float]] = {
            s: (None, np.zeros(6), 0.0)}
        heap = [(h(s), 0, s)]
        tie = 0
        durations = {}
        while heap:
            if time.perf_counter() - t0 > cap_s:
                return "undecided", [], 0.0
            _, _, n = heapq.heappop(heap)
            if n == g:
                break
            here = np.array(n)
            succ = (here[None, :] + REF_MOVES) % REF_PERIOD
            # moves whose end pose puts an element centre in an occupied box are not free
            fk = forward_kinematics(succ * REF_STEP, rm.connection)
            eb = np.rint(fk.element_centres_root / model.BOX).astype(np.int64)
            ok = [i for i in range(72) if not any(tuple(b) in occupied for b in eb[i].tolist())
                  and tuple(succ[i].tolist()) not in parent]
            if ok:
                res = self.clouds(np.repeat(here[None], len(ok), 0), REF_MOVES[ok])
                for i, (boxes, sc) in zip(ok, res, strict=True):
                    if sc or boxes & occupied:
                        continue
                    m = tuple(succ[i].tolist())
                    if m in parent:
                        continue
                    dq = REF_MOVES[i] * REF_STEP
                    key = tuple(REF_MOVES[i].tolist())
                    if key not in durations:
                        durations[key] = compute_clouds(np.zeros((1, 6)), dq[None],
                                                        rm.connection)[0].duration_s
                    parent[m] = (n, dq, durations[key])
                    tie += 1
                    heapq.heappush(heap, (h(m), tie, m))
            row = self.node_of_row.get(n)
            if row is not None:  # the roadmap's stored edges out of a milestone
                lo, hi = int(rm.out_offsets[row]), int(rm.out_offsets[row + 1])
                for e in rm.out_edges[lo:hi].tolist():
                    if (rm.words[e] & occ_words).any():
                        continue
                    d = int(rm.dst[e])
                    m = tuple((np.rint(rm.q_rad[d] / REF_STEP).astype(np.int64)
                               % REF_PERIOD).tolist())
                    if m in parent:
                        continue
                    dq = model.wrap_angle(rm.q_rad[d] - rm.q_rad[row])
                    parent[m] = (n, dq, float(rm.duration[e]))
                    tie += 1
                    heapq.heappush(heap, (h(m), tie, m))
        else:
            return "infeasible", [], 0.0
        chain = []
        n2: tuple[int, ...] | None = g
        total = 0.0
        while n2 is not None and n2 != s:
            p, dq, dur = parent[n2]
            chain.append(dq)
            total += dur
            n2 = p
        q = [rm.q_rad[start].copy()]
        for dq in reversed(chain):
            q.append(q[-1] + dq)
        return "solved", q, total


def sweep_free(q_path: np.ndarray, connection: Any, occupied: set[tuple[int, int, int]]) -> bool:
    q = np.asarray(q_path)
    if len(q) < 2:
        return True
    for c in compute_clouds(q[:-1], q[1:], connection):
        if c.self_collision is not None or occupied & set(map(tuple, c.boxes.tolist())):
            return False
    return True


def pct(a: list[float], p: float) -> float | None:
    return float(np.percentile(a, p)) if a else None


def fmt(x: float | None, unit: str = "") -> str:
    return "–" if x is None else f"{x:.3g}{unit}"


def measure_server(fine_db: Path) -> dict[str, Any]:
    """Start-up of the server's state on ``fine_db`` in a fresh process
    (``server.state.Supervisor.open`` with preload: the roadmaps, the fine level, its index and
    the fallback's warm-up): wall time and resident memory before and after."""
    import subprocess

    code = (
        "import json, time, resource\n"
        "def rss():\n"
        "    for line in open('/proc/self/status'):\n"
        "        if line.startswith('VmRSS:'):\n"
        "            return int(line.split()[1]) * 1024\n"
        "from server.settings import ServerSettings\n"
        "from server.state import Supervisor\n"
        "r0 = rss(); t0 = time.perf_counter()\n"
        f"sup = Supervisor.open(ServerSettings(db={str(fine_db)!r}))\n"
        "t = time.perf_counter() - t0\n"
        "print(json.dumps({'open_s': t, 'rss_before_bytes': r0, 'rss_after_bytes': rss(),\n"
        "                  'max_rss_bytes': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss"
        " * 1024, 'info': sup.fine_info()}))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    res: dict[str, Any] = json.loads(out.stdout.strip().splitlines()[-1])
    res["load_average"] = os.getloadavg()
    return res


def measure_build(full_db: Path | None, limit: int, out: Path) -> dict[str, Any]:
    """The fine level's build: a fraction (``limit`` start classes of SRS) on the local pool
    (2 workers) and on a Dask ``LocalCluster`` (2 worker processes), and the figures of a full
    build read from ``full_db`` (its meta)."""
    import sqlite3
    import tempfile

    from dask.distributed import LocalCluster

    from db.build import build_database

    res: dict[str, Any] = {"limit": limit, "keys": 72 * limit}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        a = build_database(Path(tmp) / "pool.sqlite", ["SRS"], workers=2, limit=limit, fine=True)
        res["pool_s"] = time.perf_counter() - t0
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster:
            t0 = time.perf_counter()
            b = build_database(Path(tmp) / "dask.sqlite", ["SRS"], limit=limit, fine=True,
                               scheduler=cluster.scheduler_address)
            res["dask_s"] = time.perf_counter() - t0
        res["clouds"] = a.clouds_computed
        res["same_checksum"] = a.checksum == b.checksum
        con_a = sqlite3.connect(Path(tmp) / "pool.sqlite")
        con_b = sqlite3.connect(Path(tmp) / "dask.sqlite")
        q = "SELECT * FROM fine_clouds ORDER BY connection, key"
        res["same_fine_rows"] = con_a.execute(q).fetchall() == con_b.execute(q).fetchall()
        con_a.close()
        con_b.close()
    if full_db is not None and full_db.exists():
        con = sqlite3.connect(f"file:{full_db}?mode=ro", uri=True)
        meta = {k: json.loads(v) for k, v in con.execute("SELECT key, value FROM meta")}
        con.close()
        res["full"] = {"build": meta["build"], "fine": {k: v for k, v in meta["fine"].items()
                                                        if k != "frame"},
                       "file_bytes": full_db.stat().st_size}
    res["load_average"] = os.getloadavg()
    out.write_text(json.dumps(res, indent=1))
    return res


def build_markdown(b: dict[str, Any]) -> str:
    lines = ["", "## Building the fine level", ""]
    if "full" in b:
        f = b["full"]
        c = f["fine"]["counts"]["SRS"]
        lines += [
            f"Full SRS level (`roombots build-db --connection SRS --resolution fine --workers "
            f"{f['build']['workers']}`, 2 CPUs shared with other work): {c['keys']:,} clouds "
            f"({c['self_colliding']:,} self-colliding), built with the roadmap in "
            f"**{f['build']['duration_s']:.0f} s**, file {f['file_bytes'] / 1e6:.1f} MB.", ""]
    lines += [
        f"A fraction, {b['keys']:,} fine keys (`--limit {b['limit']}`) plus SRS's roadmap of "
        f"`--limit {b['limit']}` ({b['clouds']:,} clouds computed in all): process pool of 2 "
        f"workers {b['pool_s']:.1f} s; Dask `LocalCluster` of 2 worker processes "
        f"{b['dask_s']:.1f} s (same checksum: {b['same_checksum']}, same fine rows: "
        f"{b['same_fine_rows']}; load average {b['load_average'][0]:.1f}).", ""]
    if "full" in b:
        f = b["full"]
        per = f["build"]["workers"] * f["build"]["computed_s"] / (
            f["fine"]["counts"]["SRS"]["keys"] + 27_782)
        lines += [
            f"Extrapolation: the full build costs about {per * 1e3:.1f} ms of CPU per cloud on "
            "this (shared) machine; the four connection types are 4 × 663,552 = 2.65 M fine "
            f"clouds, about {4 * 663_552 * per / 3600:.1f} CPU-hours: on a Dask cluster of 64 "
            f"cores about {4 * 663_552 * per / 64 / 60:.0f} min of compute, plus the "
            "single-process finalise (tables written, vacuum: "
            f"{f['build']['duration_s'] - f['build']['computed_s']:.0f} s per SRS level here) "
            "and the transfer of the results (about 90 bytes per cloud). The chunks are "
            "independent, so the compute part scales with the workers until the scheduler's "
            "per-task overhead (a few ms per 256-move chunk) matters. The builder keeps every "
            "chunk's result in memory until it writes the tables (877 MB max RSS for the SRS "
            "level): four types at once want ~3.5 GB on the machine that runs `build-db`.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--db", type=Path, default=ROOT / "db" / "roombots.sqlite")
    ap.add_argument("--fine-db", type=Path, default=None,
                    help="a database with the fine level (build-db --resolution fine)")
    ap.add_argument("--connection", default="SRS")
    ap.add_argument("--queries", type=int, default=200)
    ap.add_argument("--min-obstacles", type=int, default=10)
    ap.add_argument("--max-obstacles", type=int, default=60)
    ap.add_argument("--seed", type=int, default=13)
    ap.add_argument("--budget-ms", type=float, default=200.0)
    ap.add_argument("--ref-cap", type=float, default=10.0, help="reference cap per query (s)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "completeness.json")
    ap.add_argument("--md", type=Path, default=ROOT / "docs" / "results" / "completeness.md")
    ap.add_argument("--measure-build", action="store_true",
                    help="only measure the fine level's build (pool vs Dask LocalCluster on "
                    "a fraction; the full build's figures from --fine-db) into --build-json")
    ap.add_argument("--build-limit", type=int, default=128)
    ap.add_argument("--build-json", type=Path,
                    default=ROOT / "benchmarks" / "out" / "fine_build.json")
    ap.add_argument("--weight", type=float, default=None,
                    help="the indexed search's weight (default the product's: 1, optimal A*)")
    ap.add_argument("--lazy-weight", type=float, default=None,
                    help="the lazy search's weight (default the product's: 2)")
    ap.add_argument("--skip-computed", action="store_true",
                    help="leave out the lazy search without a stored level")
    ap.add_argument("--reference-from", type=Path, default=None,
                    help="reuse the reference's outcomes of an earlier run of the same "
                    "queries (same seed, count and obstacles; the reference does not depend "
                    "on the product's code)")
    ap.add_argument("--compare-with", type=Path, default=None,
                    help="also show the planner rows of another run's JSON (e.g. weight 1)")
    ap.add_argument("--render", action="store_true",
                    help="only write --md again from --out (and --build-json)")
    args = ap.parse_args(argv)
    compare = (json.loads(args.compare_with.read_text())["summary"]
               if args.compare_with is not None else None)
    if args.render:
        summary = json.loads(args.out.read_text())["summary"]
        text = markdown(summary, compare)
        if args.build_json.exists():
            text += build_markdown(json.loads(args.build_json.read_text()))
        args.md.write_text(text)
        return summary
    if args.measure_build:
        args.build_json.parent.mkdir(parents=True, exist_ok=True)
        return measure_build(args.fine_db, args.build_limit, args.build_json)

    store = open_store(args.db)
    rm = store.roadmap(args.connection)
    prepare(rm)
    queries = make_queries(rm, args.queries, args.min_obstacles, args.max_obstacles, args.seed)
    budget_s = args.budget_ms / 1e3
    lazy = FallbackSettings(budget_s=budget_s, weight=args.lazy_weight, method="lazy")
    earlier: dict[int, dict[str, Any]] = {}
    if args.reference_from is not None:
        old = json.loads(args.reference_from.read_text())
        o = old["summary"]
        if (o["seed"], o["queries"]) != (args.seed, args.queries):
            raise SystemExit("--reference-from: another seed or number of queries")
        earlier = {r["query"]: r for r in old["rows"]}
    levels: dict[str, tuple[FineClouds, FallbackSettings]] = {}
    if not args.skip_computed:
        levels["computed"] = (FineClouds(args.connection, store.cloud_settings), lazy)
    fine_load: dict[str, Any] = {}
    if args.fine_db is not None:
        rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        t0 = time.perf_counter()
        fstore = open_store(args.fine_db)
        level = fstore.fine_level(args.connection)
        assert level is not None, f"{args.fine_db} has no fine level of {args.connection}"
        t_read = time.perf_counter() - t0
        fc = FineClouds(args.connection, fstore.cloud_settings)
        fc.load(*level)
        assert fc.index is not None
        fine_load = {"load_s": time.perf_counter() - t0, "read_s": t_read,
                     "index_s": time.perf_counter() - t0 - t_read, "keys": fc.stored,
                     "complete": fc.index.complete,
                     "array_bytes": int(sum(np.asarray(a).nbytes for a in level)),
                     "index_bytes": fc.index.nbytes,
                     "file_bytes": args.fine_db.stat().st_size,
                     "max_rss_growth_bytes": int(
                         (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0) * 1024)}
        del level
        fine_load["server"] = measure_server(args.fine_db)
        levels["stored_lazy"] = (fc, lazy)
        levels["stored"] = (fc, FallbackSettings(budget_s=budget_s, weight=args.weight))
    # warm-up (JIT, kernel; the server does the fallback's with warm_up when it loads a level)
    for qu in queries[:3]:
        astar(rm, qu.start, qu.goal, qu.words)
    for fc_, _ in levels.values():
        warm_up(rm, fc_)
    ref = Reference(rm)
    rows = []
    load_start = os.getloadavg()
    t_run = time.perf_counter()
    for k, qu in enumerate(queries):
        occupied = {tuple(b) for b in np.asarray(qu.boxes).tolist()}
        r = astar(rm, qu.start, qu.goal, qu.words)
        row: dict[str, Any] = {"query": k, "roadmap": r.status.value,
                               "roadmap_ms": r.elapsed_s * 1e3}
        if r.found:
            q = path_steps(rm, r.edge_ids, rm.q_rad[qu.start])
            assert sweep_free(q, rm.connection, occupied), f"query {k}: roadmap path collides"
        if r.status is PathStatus.NO_PATH:
            for name, (clouds, settings) in levels.items():
                c0 = time.thread_time()
                f = fallback_search(rm, qu.start, qu.goal, qu.words, clouds, "time", settings)
                row[f"fine_{name}_cpu_ms"] = (time.thread_time() - c0) * 1e3
                row[f"fine_{name}"] = f.status.value
                row[f"fine_{name}_ms"] = f.elapsed_s * 1e3
                row[f"fine_{name}_computed"] = f.clouds_computed
                if f.found:
                    assert sweep_free(f.q_path, rm.connection, occupied), (
                        f"query {k}: fallback path collides")
                    row[f"fine_{name}_duration"] = float(f.durations.sum())
            if earlier:
                old_row = earlier[k]
                assert old_row["roadmap"] == "no_path", f"query {k}: not the same queries"
                for key in ("reference", "reference_s", "reference_duration"):
                    if key in old_row:
                        row[key] = old_row[key]
            else:
                t0 = time.perf_counter()
                st, qpath, dur = ref.search(qu.start, qu.goal, occupied, qu.words, args.ref_cap)
                row["reference"] = st
                row["reference_s"] = time.perf_counter() - t0
                if st == "solved":
                    assert sweep_free(np.array(qpath), rm.connection, occupied), (
                        f"query {k}: reference path collides")
                    row["reference_duration"] = dur
        rows.append(row)
        print(json.dumps(row), flush=True)
    wall = time.perf_counter() - t_run

    no_path = [r for r in rows if r["roadmap"] == "no_path"]
    solvable = [r for r in no_path if r["reference"] == "solved"]
    summary: dict[str, Any] = {
        "queries": len(rows), "seed": args.seed, "budget_ms": args.budget_ms,
        "weight": args.weight if args.weight is not None else INDEXED_WEIGHT,
        "lazy_weight": args.lazy_weight if args.lazy_weight is not None else LAZY_WEIGHT,
        "reference_reused": args.reference_from is not None,
        "ref_cap_s": args.ref_cap, "wall_s": wall, "cpus": os.cpu_count(),
        "load_average": os.getloadavg(), "load_average_start": load_start,
        "roadmap": {s: sum(r["roadmap"] == s for r in rows) for s in
                    sorted({r["roadmap"] for r in rows})},
        "roadmap_ms_p50": pct([r["roadmap_ms"] for r in rows], 50),
        "roadmap_found_ms_p50": pct([r["roadmap_ms"] for r in rows if r["roadmap"] == "found"],
                                    50),
        "reference_on_no_path": {s: sum(r["reference"] == s for r in no_path) for s in
                                 ("solved", "infeasible", "undecided")},
        "fine_level": fine_load, "levels": {},
    }
    for name in levels:
        key = f"fine_{name}"
        sub = {s: sum(r[key] == s for r in no_path) for s in ("found", "no_path",
                                                              "limit_reached")}
        found_on_solvable = sum(r[key] == "found" for r in solvable)
        ratios = [r[f"{key}_duration"] / r["reference_duration"] for r in no_path
                  if r[key] == "found" and r["reference"] == "solved"
                  and r["reference_duration"] > 0]
        summary["levels"][name] = {
            "outcomes": sub,
            "found_of_reference_solved": found_on_solvable,
            "reference_solved": len(solvable),
            "found_not_solved_by_reference": sum(r[key] == "found" and r["reference"] != "solved"
                                                 for r in no_path),
            "no_path_where_reference_solved": sum(r[key] == "no_path" for r in solvable),
            "ms_p50": pct([r[f"{key}_ms"] for r in no_path], 50),
            "ms_p90": pct([r[f"{key}_ms"] for r in no_path], 90),
            "found_ms_p50": pct([r[f"{key}_ms"] for r in no_path if r[key] == "found"], 50),
            "no_path_ms_p50": pct([r[f"{key}_ms"] for r in no_path if r[key] == "no_path"], 50),
            "computed_p50": pct([r[f"{key}_computed"] for r in no_path], 50),
            "ms_max": max([r[f"{key}_ms"] for r in no_path], default=None),
            "cpu_ms_p50": pct([r[f"{key}_cpu_ms"] for r in no_path], 50),
            "cpu_ms_p90": pct([r[f"{key}_cpu_ms"] for r in no_path], 90),
            "duration_vs_reference_p50": pct(ratios, 50),
            "duration_vs_reference_max": max(ratios) if ratios else None,
        }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"summary": summary, "rows": rows}, indent=1))
    text = markdown(summary, compare)
    if args.build_json.exists():
        text += build_markdown(json.loads(args.build_json.read_text()))
    args.md.write_text(text)
    print(json.dumps(summary, indent=1))
    return summary


def markdown(s: dict[str, Any], compare: dict[str, Any] | None = None) -> str:
    rd = s["roadmap"]
    ref = s["reference_on_no_path"]
    n_np = rd.get("no_path", 0)
    lines = [
        "# Completeness of /v1/path (issue 13)",
        "",
        "`benchmarks/completeness.py` (written by it), "
        f"{s['queries']} cluttered queries of `benchmarks/planning.py`'s generator (SRS, "
        f"10..60 obstacle boxes, seed {s['seed']}), fallback budget {s['budget_ms']:.0f} ms, "
        f"indexed search weight {s.get('weight', 1.0):g}, lazy search weight "
        f"{s.get('lazy_weight', s.get('weight', 1.0)):g}, "
        f"reference cap {s['ref_cap_s']:.0f} s per query; {s['cpus']} CPUs shared with other "
        f"engineers' work (load average {s.get('load_average_start', [0.0])[0]:.1f} at the "
        f"start, {s['load_average'][0]:.1f} at the end); run took "
        f"{s['wall_s']:.0f} s. Every path of every planner was swept again with "
        "`compute_clouds` and found free (the run asserts it).",
        "",
        "Reproduce: `roombots build-db --out fine.sqlite --connection SRS --resolution fine` "
        "(11 min on 2 CPUs), then `python benchmarks/completeness.py --fine-db fine.sqlite` "
        "(about 15 min, most of it the reference; `--reference-from` reuses the reference's "
        "outcomes of an earlier run of the same queries, `--weight` / `--lazy-weight` set the "
        "searches' weights, `--compare-with` adds another run's rows, `--measure-build` the "
        "build figures below). Times are wall times of single queries, one at a time, on the "
        "shared machine.",
        "",
        "## The roadmap alone (today's planner)",
        "",
        "| outcome | queries |",
        "|---|---|",
        *[f"| {k} | {v} |" for k, v in rd.items()],
        "",
        f"p50 time {fmt(s['roadmap_ms_p50'], ' ms')} (found: "
        f"{fmt(s['roadmap_found_ms_p50'], ' ms')}).",
        "",
        f"## The {n_np} roadmap `no_path` answers",
        "",
        "Reference (independent best-first search over S every π/3, M every π/4, one- and "
        "two-joint moves plus the roadmap's edges, kernel clouds, cap "
        f"{s['ref_cap_s']:.0f} s): **{ref['solved']} solved**, {ref['infeasible']} proved "
        f"infeasible on that lattice, {ref['undecided']} undecided at the cap"
        + (" (its outcomes from the first run of the same queries, `--reference-from`)."
           if s.get("reference_reused") else "."),
        "",
        "| new planner (roadmap, then the fallback) | found | found / reference-solved | "
        "no_path (proved) | limit_reached | p50 ms | p90 ms | max ms | p50 ms found | "
        "p50 ms no_path | CPU ms p50, p90 | p50 clouds computed | "
        "servo time vs reference (p50, max) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    runs = [(s, name, v) for name, v in s["levels"].items()]
    if compare is not None:
        runs += [(compare, name, v) for name, v in compare["levels"].items()]
    for run, name, v in runs:
        o = v["outcomes"]
        lw = run.get("lazy_weight", run.get("weight", 1.0))
        label = {"computed": f"lazy A*, clouds computed online (shared cache), weight {lw:g}",
                 "stored_lazy": f"lazy A* over the stored fine level (before), weight {lw:g}",
                 "stored": "indexed search over the stored fine level (now), weight "
                           f"{run.get('weight', 1.0):g}"}[name]
        if run is compare:
            label += " (another run)"
        share = (f"{v['found_of_reference_solved']} / {v['reference_solved']}"
                 if v["reference_solved"] else "–")
        lines.append(
            f"| {label} | {o['found']} | {share} | {o['no_path']} | {o['limit_reached']} | "
            f"{fmt(v['ms_p50'])} | {fmt(v['ms_p90'])} | {fmt(v.get('ms_max'))} | "
            f"{fmt(v['found_ms_p50'])} | {fmt(v['no_path_ms_p50'])} | "
            f"{fmt(v.get('cpu_ms_p50'))}, {fmt(v.get('cpu_ms_p90'))} | "
            f"{fmt(v['computed_p50'])} | {fmt(v['duration_vs_reference_p50'])}, "
            f"{fmt(v['duration_vs_reference_max'])} |")
    if "stored" in s["levels"]:
        lines += [
            "",
            "*Before* is the first version of the fallback (issue 13's lazy weighted A*, a "
            "cloud looked up per edge when the edge reaches the top of the open list); *now* "
            "is the indexed search (`roombots/planning/fine_search.py`): at load time, per "
            "box of the canonical cloud cube, a bitset of the stored keys whose cloud holds "
            "it (self-colliding keys have no bit); per query, the OR of its occupied boxes' "
            "bitsets once per turn of joint 0 decides every stored move, then a compiled "
            "flood fill from the start either exhausts the start's component (`no_path`, "
            "proved for the lattice) or reaches the goal, and then A* (weight 1) finds the "
            "path of least servo time, which is swept again by the kernel before it is "
            "returned."]
    best_name = "stored" if "stored" in s["levels"] else "computed"
    best = s["levels"][best_name]
    solved = best["reference_solved"]
    share = best["found_of_reference_solved"] / solved if solved else float("nan")
    o = best["outcomes"]

    def met(ok: bool) -> str:
        return "met" if ok else "**not met**"

    lines += [
        "",
        "Against the issue's goals (the server's configuration: "
        + ("the indexed search over the stored fine level"
           if best_name == "stored" else "the lazy search, clouds computed") + "):",
        "",
        f"- found in {best['found_of_reference_solved']} of the {solved} queries the reference "
        f"solves ({100 * share:.0f} %; goal >= 95 %: {met(share >= 0.95)}); it also found "
        f"{best['found_not_solved_by_reference']} that the reference left undecided, and "
        f"answered `no_path` where the reference found a path "
        f"{best['no_path_where_reference_solved']} times.",
        f"- {o['found']} found, {o['no_path']} proved `no_path` (the lattice exhausted), "
        f"{o['limit_reached']} `limit_reached` of the {n_np} roadmap `no_path` queries.",
        f"- p50 of the fallback's answers {fmt(best['ms_p50'], ' ms')} (goal <= 50 ms: "
        f"{met(best['ms_p50'] is not None and best['ms_p50'] <= 50)}), p90 "
        f"{fmt(best['ms_p90'], ' ms')}, max {fmt(best.get('ms_max'), ' ms')}; p50 of its "
        f"`found` {fmt(best['found_ms_p50'], ' ms')} (the whole-path sweep by the kernel "
        f"included), of its `no_path` {fmt(best['no_path_ms_p50'], ' ms')}. These are wall "
        "times on a machine shared with other engineers' work (see the load averages); the "
        "CPU time of the query's thread, p50 "
        f"{fmt(best.get('cpu_ms_p50'), ' ms')}, p90 {fmt(best.get('cpu_ms_p90'), ' ms')}, is "
        "closer to what a quiet machine would show (wall time >= CPU time).",
        f"- roadmap answers p50 {fmt(s['roadmap_ms_p50'], ' ms')} (goal <= 1 ms: "
        f"{met(s['roadmap_ms_p50'] is not None and s['roadmap_ms_p50'] <= 1)}; "
        "`resolution=roadmap` and roadmap-solvable `auto` queries run the roadmap's A* only).",
        "- no path of any planner collides (every path swept again here; the fallback also "
        "sweeps every path itself before returning it).",
        "- servo time of the found paths against the reference's (the reference is a greedy "
        "best-first search, not optimal): see the last column; the indexed search with weight "
        "1 is A* with a consistent heuristic, so its paths are the least servo time over the "
        "lattice.",
    ]
    if s.get("fine_level"):
        f = s["fine_level"]
        lines += ["", f"Stored fine level: {f['keys']:,} clouds (complete: "
                  f"{f.get('complete', '?')}), file {f['file_bytes'] / 1e6:.1f} MB, read in "
                  f"{f.get('read_s', f['load_s']):.2f} s, {f['array_bytes'] / 1e6:.1f} MB of "
                  "arrays"
                  + (f"; its index built in {f['index_s']:.2f} s, {f['index_bytes'] / 1e6:.1f} "
                     "MB" if "index_s" in f else "")
                  + f" (this process's max RSS grew {f['max_rss_growth_bytes'] / 1e6:.0f} MB "
                  "while loading)."]
        if "server" in f:
            sv = f["server"]
            lines += ["", "Server start-up on that database (a fresh process, "
                      "`Supervisor.open` with preload: the roadmap, the fine level, its index, "
                      f"the fallback's warm-up): {sv['open_s']:.2f} s; resident memory "
                      f"{sv['rss_before_bytes'] / 1e6:.0f} MB before, "
                      f"{sv['rss_after_bytes'] / 1e6:.0f} MB after (peak "
                      f"{sv['max_rss_bytes'] / 1e6:.0f} MB; load average "
                      f"{sv['load_average'][0]:.1f})."]
    lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
