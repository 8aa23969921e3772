"""Speed of direct clouds of shape-to-shape moves: the product against the report's methods.

Measures, in one run on the same moves (seeded random pairs of shape positions, each
joint turning by the wrapped difference, default accuracy 2 mm):

- the product, :func:`roombots.clouds.api.compute_clouds`, batched: ms per cloud (median over
  batches), against
- our re-implementation of the report's {sphere + cube} method (report: 20 ms a cloud),
- our re-implementation of its mesh method (report: 0.48 s a cloud),
- the EETL, batched: ms per move (report: 1.37 ms).

Prints a table and writes ``benchmarks/out/clouds.json``. Targets: product median
<= 2 ms per cloud, EETL <= 0.05 ms per move.

    python benchmarks/clouds.py              # defaults
    python benchmarks/clouds.py --quick      # a few seconds, to check it works
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

from roombots import model
from roombots.clouds.api import compute_clouds
from roombots.clouds.baselines import mesh_clouds_timed, sphere_cube_clouds_timed
from roombots.clouds.eetl import eetl_timed
from roombots.model.shapes import shape_table

OUT = Path(__file__).resolve().parent / "out" / "clouds.json"


def shape_moves(n: int, connection: str, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` seeded shape-to-shape moves (rad), shape (n, 6) each; distinct shapes."""
    t = shape_table(connection)
    rng = np.random.default_rng(seed)
    i = rng.integers(0, len(t), n)
    j = (i + rng.integers(1, len(t), n)) % len(t)
    a = t.q_rad[i]
    return a, a + model.wrap_angle(t.q_rad[j] - a)


CPU_MS: dict[str, float] = {}
"""Median CPU ms per cloud of the last measurement of each method (process time: on a
loaded machine the wall time overstates the cost)."""


def _per_cloud_ms(fn: Any, a: np.ndarray, b: np.ndarray, batch: int,
                  name: str = "") -> tuple[list[float], int]:
    """Wall ms per cloud of each batch, and the mean cloud size."""
    per, cpu, sizes = [], [], []
    for s in range(0, len(a), batch):
        t0, c0 = time.perf_counter(), time.process_time()
        clouds = fn(a[s:s + batch], b[s:s + batch])
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        per.append(1e3 * dt / len(clouds))
        cpu.append(1e3 * dc / len(clouds))
        sizes += [c.size for c in clouds]
    CPU_MS[name] = statistics.median(cpu)
    return per, round(float(np.mean(sizes)))


def run(args: argparse.Namespace) -> dict[str, Any]:
    conn = args.connection
    a, b = shape_moves(args.moves, conn, args.seed)
    # warm up the compiled kernels (not timed)
    compute_clouds(a[:2], b[:2], conn)
    eetl_timed(a[:2], b[:2], conn)
    rows: dict[str, Any] = {}
    per, mean_size = _per_cloud_ms(lambda x, y: compute_clouds(x, y, conn), a, b, args.batch,
                                   "product")
    rows["product"] = {"median_ms_per_cloud": statistics.median(per), "batches": len(per),
                       "moves": len(a), "mean_size": mean_size,
                       "median_cpu_ms_per_cloud": CPU_MS["product"]}
    print(f"product          {statistics.median(per):9.3f} ms/cloud  ({len(a)} moves)")
    nb = min(args.baseline_moves, len(a))
    per, mean_size = _per_cloud_ms(
        lambda x, y: sphere_cube_clouds_timed(x, y, conn).clouds, a[:nb], b[:nb], args.batch,
        "sphere_cube")
    rows["sphere_cube"] = {"median_ms_per_cloud": statistics.median(per), "batches": len(per),
                           "moves": nb, "mean_size": mean_size, "report_ms": 20.0,
                           "median_cpu_ms_per_cloud": CPU_MS["sphere_cube"]}
    print(f"sphere + cube    {statistics.median(per):9.3f} ms/cloud  ({nb} moves)")
    nm = min(args.mesh_moves, len(a))
    per, mean_size = _per_cloud_ms(
        lambda x, y: mesh_clouds_timed(x, y, conn).clouds, a[:nm], b[:nm], max(1, args.batch // 4),
        "mesh")
    rows["mesh"] = {"median_ms_per_cloud": statistics.median(per), "batches": len(per),
                    "moves": nm, "mean_size": mean_size, "report_ms": 480.0,
                    "median_cpu_ms_per_cloud": CPU_MS["mesh"]}
    print(f"mesh             {statistics.median(per):9.3f} ms/cloud  ({nm} moves)")
    ea, eb = shape_moves(args.eetl_moves, conn, args.seed + 1)
    reps, cpu = [], []
    for _ in range(3):
        c0 = time.process_time()
        reps.append(eetl_timed(ea, eb, conn).elapsed_s)
        cpu.append(time.process_time() - c0)
    eetl_ms = 1e3 * min(reps) / len(ea)
    rows["eetl"] = {"ms_per_move": eetl_ms, "moves": len(ea), "repeats": 3, "report_ms": 1.37,
                    "cpu_ms_per_move": 1e3 * min(cpu) / len(ea)}
    print(f"EETL             {eetl_ms:9.4f} ms/move   ({len(ea)} moves, best of 3)")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    result = {
        "load_average_1min": load,
        "benchmark": "direct clouds of shape-to-shape moves",
        "connection": conn, "seed": args.seed, "batch": args.batch, "accuracy_m": 0.002,
        "machine": {"python": platform.python_version(), "processor": platform.processor(),
                    "machine": platform.machine()},
        "targets": {"product_ms_per_cloud": 2.0, "eetl_ms_per_move": 0.05},
        "results": rows,
        "speedup_vs_sphere_cube": rows["sphere_cube"]["median_ms_per_cloud"]
        / rows["product"]["median_ms_per_cloud"],
        "speedup_vs_mesh": rows["mesh"]["median_ms_per_cloud"]
        / rows["product"]["median_ms_per_cloud"],
    }
    return result


def markdown(result: dict[str, Any]) -> str:
    """The speed table (wall and CPU medians) as markdown."""
    r = result["results"]
    lines = [
        "| method | ms per cloud (median, wall) | CPU ms | mean size | moves | report |",
        "|---|---|---|---|---|---|",
    ]
    for key, name, report in (("product", "product (exact, batched)", "—"),
                              ("sphere_cube", "{sphere + cube} (ours)", "20 ms"),
                              ("mesh", "mesh, ~1000 points (ours)", "480 ms")):
        row = r[key]
        lines.append(f"| {name} | {row['median_ms_per_cloud']:.2f} | "
                     f"{row['median_cpu_ms_per_cloud']:.2f} | {row['mean_size']} | "
                     f"{row['moves']} | {report} |")
    e = r["eetl"]
    lines.append(f"| EETL (ms per move, batched) | {e['ms_per_move']:.4f} | "
                 f"{e['cpu_ms_per_move']:.4f} | — | {e['moves']} | 1.37 ms |")
    load = result.get("load_average_1min")
    if load is not None:
        lines += ["", f"Machine load (1 min) during the run: {load:.1f}."]
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--connection", default="SRS")
    p.add_argument("--moves", type=int, default=400, help="moves for the product")
    p.add_argument("--baseline-moves", type=int, default=100, help="moves for {sphere + cube}")
    p.add_argument("--mesh-moves", type=int, default=20, help="moves for the mesh method")
    p.add_argument("--eetl-moves", type=int, default=20000, help="moves for the EETL")
    p.add_argument("--batch", type=int, default=50, help="moves per batched call")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--quick", action="store_true", help="tiny sizes, to check that it runs")
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args()
    if args.quick:
        args.moves, args.baseline_moves, args.mesh_moves, args.eetl_moves = 20, 10, 4, 2000
        args.batch = 10
    result = run(args)
    result["quick"] = bool(args.quick)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print()
    print(markdown(result))
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
