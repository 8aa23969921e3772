"""Inverse kinematics benchmark: success rate and time per solve.

Over ``--targets`` random reachable targets (FK of random joint vectors) the solver
starts from a seed within ``--seed-radius`` rad of the joint vector (uniform per
joint); every shape-position target must be solved exactly (from the shape search).
Baseline in the same run: plain damped least squares from the seed alone (no shape
search, no restarts). Prints a table and writes benchmarks/out/ik.json and docs/results/ik.md.

    python benchmarks/ik.py --targets 1000
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from roombots.model.ik import IKSettings, IKStatus, solve_ik
from roombots.model.kinematics import forward_kinematics
from roombots.model.shapes import shape_table


def random_targets(n: int, radius: float, connection: str, seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (n, 6))
    seeds = q + rng.uniform(-radius, radius, (n, 6))
    return q, seeds, forward_kinematics(q, connection).end_transform()


def run(targets: np.ndarray, seeds: np.ndarray | None, connection: str,
        settings: IKSettings) -> dict[str, float | int]:
    statuses: dict[str, int] = {s.value: 0 for s in IKStatus}
    times, pos, ori, iters, shapes = [], [], [], [], 0
    for i in range(len(targets)):
        res = solve_ik(targets[i], connection, None if seeds is None else seeds[i], settings)
        statuses[res.status.value] += 1
        times.append(res.elapsed_s)
        iters.append(res.iterations)
        shapes += res.from_shape
        if res.reached:
            pos.append(res.position_error)
            ori.append(res.orientation_error)
    n = len(targets)
    return {
        "targets": n,
        "reached": statuses["reached"],
        "success_rate": statuses["reached"] / n,
        "unreachable": statuses["unreachable"],
        "not_converged": statuses["not_converged"],
        "from_shape": shapes,
        "mean_ms": 1e3 * float(np.mean(times)),
        "median_ms": 1e3 * float(np.median(times)),
        "p99_ms": 1e3 * float(np.percentile(times, 99)),
        "mean_iterations": float(np.mean(iters)),
        "max_position_error_m": float(max(pos, default=0.0)),
        "max_orientation_error_rad": float(max(ori, default=0.0)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=1000)
    ap.add_argument("--seed-radius", type=float, default=0.3)
    ap.add_argument("--connection", default="SRS")
    ap.add_argument("--rng-seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "out" / "ik.json")
    ap.add_argument("--markdown", type=Path,
                    default=Path(__file__).parents[1] / "docs" / "results" / "ik.md")
    args = ap.parse_args()

    _, seeds, targets = random_targets(args.targets, args.seed_radius, args.connection,
                                       args.rng_seed)
    solve_ik(targets[0], args.connection, seeds[0])  # warm the shape cache
    ours = run(targets, seeds, args.connection, IKSettings())
    baseline = run(targets, seeds, args.connection, IKSettings(use_shapes=False, restarts=0))
    no_seed = run(targets[: max(1, args.targets // 5)], None, args.connection, IKSettings())

    table = shape_table(args.connection)
    shape_targets = forward_kinematics(table.q_rad, args.connection).end_transform()
    shapes = run(shape_targets, None, args.connection, IKSettings())
    exact = all(
        solve_ik(shape_targets[i], args.connection).from_shape for i in range(len(table))
    )

    report = {
        "connection": args.connection,
        "seed_radius_rad": args.seed_radius,
        "machine": platform.processor() or platform.machine(),
        "solver_from_seed": ours,
        "baseline_dls_seed_only": baseline,
        "solver_without_seed": no_seed,
        "shape_targets": {**shapes, "all_exact_from_shape_search": exact},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")

    lines = [
        f"# Inverse kinematics (connection {args.connection})",
        "",
        f"Random reachable targets (FK of random joint vectors), seed within "
        f"±{args.seed_radius} rad per joint; tolerances 5 mm and 0.01 rad. Written by "
        "`python benchmarks/ik.py`.",
        "",
        "| case | targets | reached | success | unreachable | not converged | mean ms "
        "| p99 ms | mean iterations |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in (("solver, from seed", ours), ("baseline: DLS from seed only", baseline),
                    ("solver, no seed", no_seed), ("shape-position targets", shapes)):
        lines.append(
            f"| {name} | {r['targets']} | {r['reached']} | {100 * r['success_rate']:.1f} % "
            f"| {r['unreachable']} | {r['not_converged']} | {r['mean_ms']:.2f} "
            f"| {r['p99_ms']:.2f} | {r['mean_iterations']:.1f} |"
        )
    lines += ["", f"All {len(table)} shape-position targets solved exactly by the shape "
              f"search: {'yes' if exact else 'NO'}.", ""]
    args.markdown.parent.mkdir(parents=True, exist_ok=True)
    args.markdown.write_text("\n".join(lines))
    print("\n".join(lines))
    print(f"wrote {args.out} and {args.markdown}")


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"total {time.perf_counter() - t0:.1f} s")
