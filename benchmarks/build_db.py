"""Database build benchmark: the full default build, the file, the store's load time.

Runs :func:`db.build.build_database` with the default parameters (all four connection
types, 120° / 18 cm neighbourhood) into a fresh file, then measures

- the build's wall time (target <= 5 min on the 2-core machine) and the file size;
- per connection type: milestones, neighbour moves, edges, self-colliding moves dropped,
  distinct clouds computed, the distribution of neighbour counts;
- the store: ``open_store`` time and ``Store.roadmap`` load time per type (target <= 2 s);
- the named baseline, in the same run: **naive** = one ``compute_clouds`` per edge (no
  symmetry), timed on a random sample of edges on one process and extrapolated to every
  edge over the same number of workers.

Prints a table, writes benchmarks/out/build_db.json and docs/results/build_db.md.

    python benchmarks/build_db.py                 # the full measurement (a few minutes)
    python benchmarks/build_db.py --quick         # check the script: SRS, 20 sources
                                                  # (writes benchmarks/out/build_db_quick.json)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from db.build import build_database, partial_path
from db.store import open_store
from roombots.clouds.api import compute_clouds
from roombots.model.constants import Connection
from roombots.model.shapes import shape_table
from roombots.planning.milestones import (
    DEFAULT_NEIGHBOURS,
    neighbour_counts,
    neighbour_pairs,
    wrapped_increments,
)

ROOT = Path(__file__).resolve().parents[1]


def _naive_seconds_per_cloud(connection: str, n: int, seed: int) -> float:
    """Wall time of one compute_clouds per edge (batched over ``n`` sampled edges), per cloud."""
    table = shape_table(connection)
    src, dst = neighbour_pairs(table)
    pick = np.random.default_rng(seed).choice(len(src), n, replace=False)
    qa = table.q_rad[src[pick]]
    qb = qa + wrapped_increments(qa, table.q_rad[dst[pick]])
    compute_clouds(qa[:2], qb[:2], connection)  # warm-up (JIT, caches)
    t0 = time.perf_counter()
    compute_clouds(qa, qb, connection)
    return (time.perf_counter() - t0) / n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--quick", action="store_true",
                        help="SRS only, 20 source milestones (checks that the script works)")
    parser.add_argument("--sample", type=int, default=256, help="edges timed for the baseline")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "out" / "bench.sqlite"))
    args = parser.parse_args()

    conns = ["SRS"] if args.quick else [c.value for c in Connection]
    limit = 20 if args.quick else None
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for p in (out, partial_path(out)):
        p.unlink(missing_ok=True)

    t0 = time.perf_counter()
    result = build_database(out, connections=conns, workers=args.workers, limit=limit)
    build_s = time.perf_counter() - t0

    t0 = time.perf_counter()
    store = open_store(out)
    open_s = time.perf_counter() - t0
    info = store.info()
    store.close()
    per: dict[str, Any] = {}
    for c in conns:
        s = open_store(out)
        t0 = time.perf_counter()
        rm = s.roadmap(c)
        load_s = time.perf_counter() - t0
        s.close()
        graph = csr_matrix((np.ones(rm.n_edges), (rm.src, rm.dst)),
                           shape=(rm.n_milestones, rm.n_milestones))
        n_comp, labels = connected_components(graph, directed=True, connection="strong")
        out_degree = np.bincount(rm.src, minlength=rm.n_milestones)
        counts = neighbour_counts(shape_table(c), DEFAULT_NEIGHBOURS)
        q = np.percentile(counts, [0, 25, 50, 75, 100]).tolist()
        per[c] = {**info["counts"][c], "load_s": load_s, "load_edges": rm.n_edges,
                  "strong_components": int(n_comp),
                  "largest_component": int(np.bincount(labels).max()),
                  "edge_out_degree_min_median_max": [int(out_degree.min()),
                                                     float(np.median(out_degree)),
                                                     int(out_degree.max())],
                  "neighbour_count_min_q1_median_q3_max": q,
                  "neighbour_count_mean": float(counts.mean())}

    naive_per_cloud = _naive_seconds_per_cloud(conns[0], args.sample, seed=0)
    n_edges_total = sum(v["neighbour_moves"] for v in per.values())
    naive_s = naive_per_cloud * n_edges_total / max(1, args.workers)
    figures = {
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                    "python": platform.python_version()},
        "workers": args.workers,
        "quick": args.quick,
        "build_s": build_s,
        "file_size_bytes": out.stat().st_size,
        "open_s": open_s,
        "grid": info["grid"],
        "per_connection": per,
        "clouds_computed": result.clouds_computed,
        "baseline_naive": {"seconds_per_cloud_one_process": naive_per_cloud,
                           "edges": n_edges_total, "estimated_build_s": naive_s},
    }
    name = "build_db_quick" if args.quick else "build_db"
    (ROOT / "benchmarks" / "out").mkdir(parents=True, exist_ok=True)
    (ROOT / "benchmarks" / "out" / f"{name}.json").write_text(json.dumps(figures, indent=1))

    lines = [
        "# Database build",
        "",
        f"Machine: {os.cpu_count()} CPUs, {platform.platform()}; {args.workers} workers"
        + (" (quick run: SRS, 20 sources)" if args.quick else "") + ".",
        "",
        "| | value |",
        "|---|---|",
        f"| build wall time | {build_s:.1f} s |",
        f"| naive baseline (one cloud per edge, estimated) | {naive_s:.1f} s |",
        f"| distinct clouds computed | {result.clouds_computed} |",
        f"| file size | {out.stat().st_size / 1e6:.1f} MB |",
        f"| grid | lo {info['grid']['lo']}, shape {info['grid']['shape']} |",
        f"| open_store | {open_s * 1000:.0f} ms |",
        "",
        "| connection | milestones | neighbour moves | edges | self-colliding dropped | "
        "distinct clouds | neighbours min/q1/median/q3/max | edges out min/median/max | "
        "strong components (largest) | roadmap load |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c, v in per.items():
        q = "/".join(f"{x:.0f}" for x in v["neighbour_count_min_q1_median_q3_max"])
        d = "/".join(f"{x:.0f}" for x in v["edge_out_degree_min_median_max"])
        lines.append(f"| {c} | {v['milestones']} | {v['neighbour_moves']} | {v['edges']} | "
                     f"{v['self_colliding_dropped']} | {v['distinct_clouds']} | {q} | {d} | "
                     f"{v['strong_components']} ({v['largest_component']}) | "
                     f"{v['load_s'] * 1000:.0f} ms |")
    text = "\n".join(lines) + "\n"
    if not args.quick:  # a quick run only checks the script; it does not replace the figures
        results = ROOT / "docs" / "results"
        results.mkdir(parents=True, exist_ok=True)
        (results / "build_db.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
