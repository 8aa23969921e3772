"""The report's cloud-optimisation experiment (4.3) on our model, and the EETL correlation.

Seven shape positions of connection SRS (a seeded choice, documented in the output: one
random position of each basic kind I, L, S, 3dS, U, then two more random ones), all 49
(initial, final) pairs (i = j included, as in the report), and the settings of the
report's tables:

- table 2 (brute force): A all clouds, n_inter 1, n_angle 4; B EETL, n_inter 1, n_angle 4;
  C EETL, n_inter 1, n_angle 6; D EETL, n_inter 2, n_angle 3;
- table 3 (incremental from the U shape): A n_inter 2, n_angle 3, 30 iterations;
  B n_inter 2, n_angle 3, 50 iterations; C n_inter 1, n_angle 8, 50 iterations;
- table 4: A the direct cloud, B = table 2 D, C = table 3 C.

Every cloud is the product's exact cloud (tolerance 0, accuracy 2 mm) unless
``--table2a-cloud sphere_cube`` asks for our {sphere + cube} re-implementation in
column 2A, as in the report (much slower). Each method has its own leg caches (legs
repeat across pairs and iterations), one per chunk of pairs with the same initial
position; chunks run in ``--workers`` processes. Times are wall-clock totals over the
pairs.

Also: the correlation between EETL and cloud size on random moves (report 3.5 claims
> 0.97 on 100 clouds), for direct shape-to-shape moves and for brute-force candidate
paths. Writes docs/results/clouds.md, docs/results/clouds_sizes.png and
benchmarks/out/cloud_experiments.json.

    python benchmarks/cloud_experiments.py            # the full run, 2 worker processes
    python benchmarks/cloud_experiments.py --quick    # 3 positions, fewer iterations
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from roombots import model
from roombots.clouds.algebra import size as cloud_size
from roombots.clouds.api import Cloud, CloudSettings
from roombots.clouds.baselines import sphere_cube_clouds
from roombots.clouds.optimisers import (
    BruteForceSettings,
    IncrementalSettings,
    LegCache,
    SearchResult,
    brute_force,
    direct,
    grid_positions,
    incremental,
    unwrapped_path,
)
from roombots.model.shapes import SHAPE_KINDS, shape_table

ROOT = Path(__file__).resolve().parents[1]
OUT_JSON = ROOT / "benchmarks" / "out" / "cloud_experiments.json"
OUT_MD = ROOT / "docs" / "results" / "clouds.md"
OUT_PNG = ROOT / "docs" / "results" / "clouds_sizes.png"
SPEED_JSON = ROOT / "benchmarks" / "out" / "clouds.json"
REFERENCE_JSON = ROOT / "benchmarks" / "out" / "cloud_reference.json"

REPORT = {
    "2A": (54.1, 11.5, "516 s"), "2B": (46.0, 17.2, "45 s"), "2C": (42.9, 20.8, "210 s"),
    "2D": (40.8, 20.0, "1448 s"), "3A": (39.3, 10.6, "547 s"), "3B": (38.2, 10.9, "915 s"),
    "3C": (32.5, 14.1, "1653 s"), "4A": (38.4, 22.4, "2 s"), "4B": (40.8, 20.0, "1448 s"),
    "4C": (32.5, 14.1, "1653 s"),
}
LABELS = {
    "2A": "brute force, all clouds, nInter 1, nAngle 4",
    "2B": "brute force, EETL, nInter 1, nAngle 4",
    "2C": "brute force, EETL, nInter 1, nAngle 6",
    "2D": "brute force, EETL, nInter 2, nAngle 3",
    "3A": "incremental (U), nInter 2, nAngle 3, 30 iterations",
    "3B": "incremental (U), nInter 2, nAngle 3, 50 iterations",
    "3C": "incremental (U), nInter 1, nAngle 8, 50 iterations",
    "direct": "direct cloud",
}


def choose_positions(connection: str, n: int, seed: int) -> list[int]:
    """Seeded choice of ``n`` shape positions: one of each basic kind, then random ones."""
    t = shape_table(connection)
    rng = np.random.default_rng(seed)
    kinds = np.array(t.kinds)
    chosen: list[int] = []
    for kind in SHAPE_KINDS:
        idx = np.nonzero(kinds == kind)[0]
        if len(idx) and len(chosen) < n:
            chosen.append(int(rng.choice(idx)))
    valid = np.nonzero(~t.overlapping)[0]
    while len(chosen) < n:
        i = int(rng.choice(valid))
        if i not in chosen:
            chosen.append(i)
    return chosen


Method = Callable[[Any, Any, LegCache], SearchResult]


def methods(quick: bool, iter_scale: float) -> dict[str, Method]:
    """The columns of tables 2 and 3 and the direct cloud."""
    def it(n: int) -> int:
        return max(1, round(n * iter_scale))

    n4 = 3 if quick else 4
    n6 = 4 if quick else 6
    return {
        "direct": lambda a, b, c: direct(a, b, c),
        "2A": lambda a, b, c: brute_force(a, b, c, BruteForceSettings(1, n4, use_eetl=False))[0],
        "2B": lambda a, b, c: brute_force(a, b, c, BruteForceSettings(1, n4, use_eetl=True))[0],
        "2C": lambda a, b, c: brute_force(a, b, c, BruteForceSettings(1, n6, use_eetl=True))[0],
        "2D": lambda a, b, c: brute_force(a, b, c, BruteForceSettings(2, 3, use_eetl=True))[0],
        "3A": lambda a, b, c: incremental(a, b, c, IncrementalSettings(2, 3, it(30))),
        "3B": lambda a, b, c: incremental(a, b, c, IncrementalSettings(2, 3, it(50))),
        "3C": lambda a, b, c: incremental(a, b, c, IncrementalSettings(1, 8, it(50))),
    }


def sphere_cube_fn(a: np.ndarray, b: np.ndarray, conn: model.Connection) -> list[Cloud]:
    return sphere_cube_clouds(a, b, conn)


def correlation(connection: str, n: int, seed: int, positions: list[int]) -> dict[str, Any]:
    """Pearson correlation of EETL and cloud size on random moves and candidate paths."""
    from roombots.clouds.eetl import eetl

    t = shape_table(connection)
    rng = np.random.default_rng(seed)
    cache = LegCache(connection)
    i = rng.choice(np.nonzero(~t.overlapping)[0], (n, 2))
    i = i[i[:, 0] != i[:, 1]]
    a = t.q_rad[i[:, 0]]
    b = a + model.wrap_angle(t.q_rad[i[:, 1]] - a)
    lengths = eetl(a, b, connection)
    sizes = cloud_size(cache.words(a, b)).astype(float)
    r_direct = float(np.corrcoef(lengths, sizes)[0, 1])
    # candidate paths of the brute force (n_inter 1, n_angle 4) between experiment positions
    pos_i = rng.choice(positions, (n, 2))
    lengths2, sizes2 = [], []
    for p, q in pos_i:
        qa, qb = t.q_rad[p], t.q_rad[q]
        inter = grid_positions(4, float(qb[5]))[rng.integers(0, 4**5)]
        path = unwrapped_path(np.stack([qa, inter, qb]))
        lengths2.append(float(cache.eetl(path[:-1], path[1:]).sum()))
        sizes2.append(int(cloud_size(np.bitwise_or.reduce(cache.words(path[:-1], path[1:]),
                                                          axis=0))))
    r_paths = float(np.corrcoef(lengths2, sizes2)[0, 1])
    rank = float(np.corrcoef(np.argsort(np.argsort(lengths)), np.argsort(np.argsort(sizes)))[0, 1])
    return {"direct_moves": len(a), "pearson_direct": r_direct, "spearman_direct": rank,
            "candidate_paths": len(lengths2), "pearson_paths": r_paths,
            "eetl_m": [float(x) for x in lengths], "size": [int(x) for x in sizes]}


def run_chunk(name: str, chunk: list[tuple[int, int]], conn: str, quick: bool,
              iter_scale: float, table2a_cloud: str) -> dict[str, Any]:
    """One method on a chunk of pairs with its own leg cache (runs in a worker process)."""
    t = shape_table(conn)
    fn = methods(quick, iter_scale)[name]
    cloud_fn = sphere_cube_fn if (name == "2A" and table2a_cloud == "sphere_cube") else None
    cache = LegCache(conn, cloud_fn)
    out: dict[str, Any] = {"sizes": [], "seconds": [], "statuses": []}
    for i, j in chunk:
        r = fn(t.q_rad[i], t.q_rad[j], cache)
        out["sizes"].append(r.size)
        out["seconds"].append(r.elapsed_s)
        out["statuses"].append(r.status.value)
    out.update(clouds_computed=cache.clouds_computed, eetls_computed=cache.eetls_computed,
               cloud_s=cache.cloud_s, eetl_s=cache.eetl_s,
               cloud_function="sphere_cube" if cloud_fn else "product")
    return out


def run(args: argparse.Namespace, console: Console) -> dict[str, Any]:
    """All methods on all pairs (chunks of pairs with the same initial position, in
    ``args.workers`` processes), then the correlation."""
    from concurrent.futures import ProcessPoolExecutor

    conn = args.connection
    t = shape_table(conn)
    positions = choose_positions(conn, args.positions, args.seed)
    pairs = [(i, j) for i in positions for j in positions]
    chunks = [[p for p in pairs if p[0] == i] for i in positions]
    console.print(f"positions {positions}: " + ", ".join(t.kinds[i] for i in positions))
    results: dict[str, Any] = {}
    names = [n for n in methods(args.quick, args.iter_scale)
             if not args.only or n in args.only or n == "direct"]
    with Progress(TextColumn("{task.description:<8}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), console=console) as progress, \
            ProcessPoolExecutor(max_workers=args.workers) as pool:
        for name in names:
            task = progress.add_task(name, total=len(pairs))
            t0 = time.perf_counter()
            futures = [pool.submit(run_chunk, name, c, conn, args.quick, args.iter_scale,
                                   args.table2a_cloud) for c in chunks]
            parts = []
            for f in futures:
                parts.append(f.result())
                progress.advance(task, len(parts[-1]["sizes"]))
            sizes = [x for part in parts for x in part["sizes"]]
            statuses = [x for part in parts for x in part["statuses"]]
            results[name] = {
                "label": LABELS[name], "sizes": sizes, "mean": float(np.mean(sizes)),
                "std": float(np.std(sizes)), "total_s": time.perf_counter() - t0,
                "cpu_s": float(sum(sum(part["seconds"]) for part in parts)),
                "clouds_computed": sum(part["clouds_computed"] for part in parts),
                "eetls_computed": sum(part["eetls_computed"] for part in parts),
                "cloud_s": sum(part["cloud_s"] for part in parts),
                "eetl_s": sum(part["eetl_s"] for part in parts),
                "improved": statuses.count("improved"),
                "cloud_function": parts[0]["cloud_function"],
            }
    console.print("EETL vs cloud size correlation ...")
    corr = correlation(conn, args.correlation_moves, args.seed + 1, positions)
    return {
        "connection": conn, "seed": args.seed, "positions": positions,
        "position_kinds": [t.kinds[i] for i in positions],
        "position_q_move": [t.q_move[i].tolist() for i in positions],
        "pairs": len(pairs), "quick": bool(args.quick), "iter_scale": args.iter_scale,
        "workers": args.workers, "methods": results, "correlation": corr,
    }


def _fmt(res: dict[str, Any], key: str) -> tuple[str, str]:
    m = res["methods"].get(key)
    if m is None:
        return "—", "—"
    return f"{m['mean']:.1f} ± {m['std']:.1f}", f"{m['total_s']:.0f} s"


def _table(res: dict[str, Any], cols: list[tuple[str, str]], caption: str) -> list[str]:
    head = "| | " + " | ".join(c for c, _ in cols) + " |"
    lines = [head, "|---" * (len(cols) + 1) + "|"]
    ours = [_fmt(res, k) for _, k in cols]
    rep = [REPORT.get(f"{caption}{c}") for c, _ in cols]
    lines.append("| cloud size, ours | " + " | ".join(o[0] for o in ours) + " |")
    lines.append("| cloud size, report | " + " | ".join(
        f"{r[0]} ± {r[1]}" if r else "—" for r in rep) + " |")
    lines.append("| time, ours | " + " | ".join(o[1] for o in ours) + " |")
    lines.append("| time, report | " + " | ".join(r[2] if r else "—" for r in rep) + " |")
    return lines


def plot(res: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [k for k in ("direct", "2A", "2B", "2C", "2D", "3A", "3B", "3C") if k in res["methods"]]
    data = [res["methods"][k]["sizes"] for k in keys]
    fig, ax = plt.subplots(figsize=(9, 4.5))
    ax.boxplot(data, showmeans=True)
    ax.set_xticks(range(1, len(keys) + 1), keys)
    report = [REPORT["4A" if k == "direct" else k][0] for k in keys]
    ax.plot(range(1, len(keys) + 1), report, "rx", markersize=10, label="report's mean")
    ax.set_ylabel("cloud size (boxes)")
    ax.set_title(f"Cloud sizes over {res['pairs']} (initial, final) pairs, connection "
                 f"{res['connection']}" + (" (quick run)" if res["quick"] else ""))
    ax.legend()
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def markdown(res: dict[str, Any]) -> str:
    m = res["methods"]
    out = ["# Collision clouds: measured results", "",
           "Produced by `python benchmarks/cloud_experiments.py"
           + (" --quick" if res["quick"] else "") + "` (re-runnable; "
           "speed figures by `python benchmarks/clouds.py`, reference comparison by "
           "`pytest tests/roombots/clouds/test_cloud_reference.py`).", ""]
    if res["quick"]:
        out += ["**Quick run**: fewer positions, iterations scaled by "
                f"{res['iter_scale']}, n_angle 4 → 3 and 6 → 4 in table 2: not the report's "
                "settings. Run without `--quick` for the real tables.", ""]
    if SPEED_JSON.exists():
        import importlib.util

        spec = importlib.util.spec_from_file_location(
            "bench_clouds", Path(__file__).with_name("clouds.py"))
        assert spec is not None and spec.loader is not None
        bench = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(bench)
        s = json.loads(SPEED_JSON.read_text())
        out += ["## Speed (direct clouds of shape-to-shape moves)", "",
                f"`benchmarks/clouds.py`, connection {s['connection']}, accuracy 2 mm, batches "
                f"of {s['batch']}" + (" (quick run)" if s.get("quick") else "") + ":", "",
                bench.markdown(s), "",
                "Targets: product ≤ 2 ms per cloud, EETL ≤ 0.05 ms per move. In the same "
                f"run the product is {s['speedup_vs_sphere_cube']:.1f}× faster than our "
                "{sphere + cube} re-implementation and "
                f"{s['speedup_vs_mesh']:.0f}× faster than the mesh method.", ""]
    if REFERENCE_JSON.exists():
        f = json.loads(REFERENCE_JSON.read_text())
        out += ["## Product against the independent reference", "",
                f"{f['moves']} moves (every single-joint step from 20 shape positions, and "
                "random moves): boxes missing from the product's cloud that the reference "
                "finds entered by more than 1 mm: 0 (the test fails otherwise). "
                f"False-positive rate against the ideal cloud (boxes whose interior a sampled "
                f"point of the solid is in): {100 * f['false_positive_rate']:.1f}% "
                f"({f['false_positives']} of {f['product_boxes']} boxes); boxes beyond the "
                f"accuracy band (2 mm + sampling error {1e3 * f['sampling_error_m']:.1f} mm): "
                f"{f['beyond_accuracy_band']}."]
        shallow = f.get("ideal_boxes_not_in_product")
        if shallow is not None:
            deepest = max((x["depth_m"] for x in shallow), default=0.0)
            out += [f"Boxes of the ideal cloud that the product lacks: {len(shallow)}"
                    + (f", all entered by at most {1e6 * deepest:.0f} µm" if shallow else "")
                    + " (the product ignores contact shallower than its `contact_margin`, "
                    f"{1e3 * CloudSettings().contact_margin:.1f} mm: a face flush on a box face "
                    "is not in the box)."]
        out += [""]
    pos = ", ".join(f"{k} `{' '.join(map(str, q))}`" for k, q in
                    zip(res["position_kinds"], res["position_q_move"], strict=True))
    out += ["## The report's experiment (4.3)", "",
            f"Connection {res['connection']}; positions (seed {res['seed']}: one random "
            f"position of each kind, then random ones; move units): {pos}. All "
            f"{res['pairs']} (initial, final) pairs, i = j included. Cloud size mean ± std over "
            "the pairs (the std reflects the spread of the transitions more than the method), "
            "total wall time (with " + str(res.get("workers", 1)) + " worker processes; "
            "the per-pair times summed are in the JSON). Every leg turns each joint by the "
            "wrapped difference; the last servo of the intermediate positions stays at its "
            "final value. Our clouds are "
            "exact (the report's were approximate), so sizes differ in level; compare the "
            "ordering of the methods.", ""]
    if "2A" in m and m["2A"]["cloud_function"] == "product":
        out += ["Column 2A uses the product's exact clouds (the report used its "
                "{sphere + cube} model: `--table2a-cloud sphere_cube` reproduces that).", ""]
    out += ["### Table 2: brute force", ""]
    out += _table(res, [("A", "2A"), ("B", "2B"), ("C", "2C"), ("D", "2D")], "2")
    out += ["", "### Table 3: incremental, intermediate positions start at the U shape", ""]
    out += _table(res, [("A", "3A"), ("B", "3B"), ("C", "3C")], "3")
    out += ["", "### Table 4: best of each against the direct cloud", ""]
    t4 = {"direct": "4A", "2D": "4B", "3C": "4C"}
    cols = [("A (direct)", "direct"), ("B (= 2D)", "2D"), ("C (= 3C)", "3C")]
    out += ["| | " + " | ".join(c for c, _ in cols) + " |", "|---|---|---|---|"]
    out.append("| cloud size, ours | " + " | ".join(_fmt(res, k)[0] for _, k in cols) + " |")
    out.append("| cloud size, report | " + " | ".join(
        f"{REPORT[t4[k]][0]} ± {REPORT[t4[k]][1]}" for _, k in cols) + " |")
    out.append("| time, ours | " + " | ".join(_fmt(res, k)[1] for _, k in cols) + " |")
    out.append("| time, report | " + " | ".join(REPORT[t4[k]][2] for _, k in cols) + " |")
    if "direct" in m:
        d = np.array(m["direct"]["sizes"])
        notes = []
        for k in ("2D", "3C"):
            if k in m:
                diff = d - np.array(m[k]["sizes"])
                notes.append(f"direct − {k}: mean {diff.mean():+.1f}, std {diff.std():.1f}, "
                             f"{m[k]['improved']} of {len(d)} pairs smaller than direct")
        out += ["", "Differences per pair (report: std 13.57 for direct − brute force, 11.3 for "
                "direct − iterative): " + "; ".join(notes) + "."]
    out += ["", "Each worker process has its own leg cache per method, shared by the pairs of one "
            "initial position (a leg repeats across pairs and iterations)."]
    out += ["", "Counts (leg clouds / leg EETLs computed, with the per-method cache): " + ", ".join(
        f"{k} {v['clouds_computed']}/{v['eetls_computed']}" for k, v in m.items()) + ".", ""]
    c = res["correlation"]
    verdict = ("consistent with" if min(c["pearson_direct"], c["pearson_paths"]) > 0.97
               else "lower than")
    out += ["## EETL against cloud size", "",
            f"Pearson correlation on {c['direct_moves']} random direct shape-to-shape moves: "
            f"**{c['pearson_direct']:.3f}** (Spearman {c['spearman_direct']:.3f}); on "
            f"{c['candidate_paths']} random brute-force candidate paths (one intermediate on "
            f"the nAngle = 4 grid) between the experiment's positions: "
            f"**{c['pearson_paths']:.3f}**. This is {verdict} the report's claim (> 0.97 on "
            "100 clouds).", "",
            "![cloud sizes per method](clouds_sizes.png)", ""]
    return "\n".join(out)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--connection", default="SRS")
    p.add_argument("--positions", type=int, default=7)
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--seed", type=int, default=2011)
    p.add_argument("--iter-scale", type=float, default=1.0,
                   help="scale maxIteration of table 3 (1 = the report's)")
    p.add_argument("--correlation-moves", type=int, default=200)
    p.add_argument("--table2a-cloud", choices=["product", "sphere_cube"], default="product")
    p.add_argument("--only", nargs="*", default=None, help="run only these columns (e.g. 2B 3C)")
    p.add_argument("--quick", action="store_true",
                   help="3 positions, iterations / 5, smaller angle grids in table 2")
    p.add_argument("--from-json", action="store_true",
                   help="only rewrite the markdown and the plot from the last run's JSON")
    p.add_argument("--md", type=Path, default=OUT_MD)
    p.add_argument("--png", type=Path, default=OUT_PNG)
    args = p.parse_args()
    if args.quick:
        args.positions = min(args.positions, 3)
        args.iter_scale = min(args.iter_scale, 0.2)
        args.correlation_moves = min(args.correlation_moves, 120)
    console = Console()
    if args.from_json:
        res = json.loads(OUT_JSON.read_text())
        plot(res, args.png)
        args.md.write_text(markdown(res))
        console.print(f"rewrote {args.md} and {args.png} from {OUT_JSON}")
        return
    t0 = time.perf_counter()
    res = run(args, console)
    res["total_s"] = time.perf_counter() - t0
    OUT_JSON.parent.mkdir(parents=True, exist_ok=True)
    OUT_JSON.write_text(json.dumps(res, indent=1) + "\n")
    plot(res, args.png)
    args.md.parent.mkdir(parents=True, exist_ok=True)
    args.md.write_text(markdown(res))
    print(markdown(res))
    console.print(f"wrote {args.md}, {args.png}, {OUT_JSON} in {res['total_s']:.0f} s")


if __name__ == "__main__":
    main()

