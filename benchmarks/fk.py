"""Forward kinematics benchmark: configurations per second on one core.

Times :func:`roombots.model.kinematics.forward_kinematics` (the full result: 8
submodule frames, 4 element centres, 20 connector frames, the end connector) on
batches of random joint vectors, against a naive baseline in the same run: one
configuration at a time through the same chain with 3×3 numpy products. Prints a
table and writes benchmarks/out/fk.json and docs/results/fk.md.

    python benchmarks/fk.py --batch 100000 --repeats 5
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from roombots import model  # noqa: E402
from roombots.model.constants import BOX, HALF_CUBE, Connection  # noqa: E402
from roombots.model.kinematics import CONNECTOR2SUB, CONNECTOR_SUBMODULE, forward_kinematics  # noqa: E402

ROOT = Path(__file__).parents[1]


def _rot(axis: np.ndarray, theta: float) -> np.ndarray:
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + math.sin(theta) * k + (1.0 - math.cos(theta)) * (k @ k)


def naive_fk(q: np.ndarray, connection: Connection) -> tuple[np.ndarray, ...]:
    """The same result for one joint vector (6,), the straightforward way."""
    x = model.LONG_AXIS
    n = model.DIAGONAL
    r = model.ROOT_ELEMENT2ROOT.copy()
    c = np.zeros(3)
    rots, centres = [], []
    for m in range(2):
        rots.append(r)
        centres.append(c)
        r = r @ _rot(n, q[3 * m])
        rots.append(r)
        centres.append(c)
        c = c + BOX * (r @ x)
        r = r @ _rot(x, q[3 * m + 1])
        rots.append(r)
        centres.append(c)
        r = r @ _rot(n, q[3 * m + 2])
        rots.append(r)
        centres.append(c)
        if m == 0:
            c = c + BOX * (r @ x)
            r = r @ _rot(x, connection.roll)
    conn_rot = [rots[s] @ CONNECTOR2SUB[i] for i, s in enumerate(CONNECTOR_SUBMODULE)]
    conn_pos = [centres[s] + HALF_CUBE * cr[:, 0]
                for s, cr in zip(CONNECTOR_SUBMODULE, conn_rot, strict=True)]
    return np.array(rots), np.array(centres), np.array(conn_rot), np.array(conn_pos)


def time_batched(q: np.ndarray, conn: Connection, repeats: int) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fk = forward_kinematics(q, conn)
        _ = fk.element_boxes, fk.end_transform()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--naive", type=int, default=2000, help="configurations for the baseline")
    ap.add_argument("--connection", default="SRS")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "fk.json")
    ap.add_argument("--markdown", type=Path, default=ROOT / "docs" / "results" / "fk.md")
    args = ap.parse_args()
    conn = Connection.parse(args.connection)
    rng = np.random.default_rng(0)

    rows = []
    for batch in sorted({1, 100, 1000, 10_000, args.batch}):
        q = rng.uniform(-math.pi, math.pi, (batch, 6))
        t = time_batched(q, conn, args.repeats)
        rows.append({"batch": batch, "seconds": t, "configs_per_s": batch / t})

    qn = rng.uniform(-math.pi, math.pi, (args.naive, 6))
    t0 = time.perf_counter()
    naive = [naive_fk(qi, conn) for qi in qn]
    t_naive = time.perf_counter() - t0
    fk = forward_kinematics(qn, conn)
    agree = float(max(np.abs(fk.connector_positions_root - np.array([r[3] for r in naive])).max(),
                      np.abs(fk.sub2root - np.array([r[0] for r in naive])).max()))

    best = max(r["configs_per_s"] for r in rows)
    report = {
        "connection": conn.value,
        "machine": platform.processor() or platform.machine(),
        "threads": 1,
        "batched": rows,
        "naive_loop": {"configs": args.naive, "seconds": t_naive,
                       "configs_per_s": args.naive / t_naive},
        "speedup_vs_naive": best / (args.naive / t_naive),
        "max_difference_vs_naive": agree,
        "target_configs_per_s": 200_000,
        "meets_target": best >= 200_000,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")

    lines = [
        f"# Forward kinematics speed (connection {conn.value}, one core)",
        "",
        "Full result (8 submodule frames, 20 connector frames, element boxes, end frame).",
        "Written by `python benchmarks/fk.py`.",
        "",
        "| method | batch | configurations / s |",
        "|---|---|---|",
        *(f"| batched numpy | {r['batch']} | {r['configs_per_s']:,.0f} |" for r in rows),
        f"| naive per-configuration loop (baseline) | 1 | "
        f"{report['naive_loop']['configs_per_s']:,.0f} |",
        "",
        f"Best batched / baseline: {report['speedup_vs_naive']:.0f}×; target 200,000/s "
        f"{'met' if report['meets_target'] else 'NOT met'}; max difference "
        f"{agree:.1e}.",
        "",
    ]
    args.markdown.parent.mkdir(parents=True, exist_ok=True)
    args.markdown.write_text("\n".join(lines))
    print("\n".join(lines))
    print(f"wrote {args.out} and {args.markdown}")


if __name__ == "__main__":
    main()
