"""Docking angle benchmark (report 2.4, Table 1): direct, virtual connector, the rule, improved.

**Transitions** (seeded, documented rule, connection SRS by default): pairs (start, goal)
of shape positions such that

1. every element of both shapes is above the floor (box layer k >= 0; the floor is the
   layer k = -1 under the root, as in ROOMBOTS_MODEL.md);
2. the goal's end connector faces a *dock box* (its end element's box plus its normal)
   that is the floor (k = -1) or a box at k >= 0 beside the metamodule (a face of a
   neighbouring module or obstacle), and that box holds no element of the start shape;
3. the move is one shape-to-shape transition: each joint turns by at most one shape step
   (wrapped difference: S by 0 or ±2π/3, M by 0 or ±π/2), 1 to 3 joints turn, and the end
   connector's frame changes (its position by more than 1 cm or its normal);
4. the direct move is feasible: its collision cloud (``roombots.clouds.api``, default settings)
   contains no box below the floor, not the dock box, and no self-collision.

Candidates are drawn in a random order (``numpy.random.default_rng(seed)``), half with a
floor dock and half with a side dock, until ``n`` are accepted.

**Methods** (all end on the same final joint vector, checked): ``direct``; ``vc`` (always
the three-step virtual connector); ``vc_rule`` (the rule of 2.4: direct under 2.9°); the
improved ``line`` (the last 2 cm on a straight line along the normal, IK waypoints);
the improved ``aligned`` (the last 12 mm on a path that keeps the normal on the goal's);
``best`` (simulate all of them; keep the smallest docking angle). For each: mean
± std of the docking angle (servo law, 16 ms, each step subdivided 8 times), the max, the
mean duration of the approach, the number of IK fallbacks.

Prints a table, writes benchmarks/out/docking.json, docs/results/docking.md and
docs/results/docking_hist.png.

    python benchmarks/docking.py --n 40 --seed 0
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
from roombots.clouds.api import compute_clouds  # noqa: E402
from roombots.model.constants import Connection  # noqa: E402
from roombots.model.kinematics import forward_kinematics  # noqa: E402
from roombots.model.shapes import shape_table  # noqa: E402
from roombots.programs.docking import (  # noqa: E402
    DEFAULT_DOCKING,
    ApproachMethod,
    ApproachStatus,
    Goal,
    chain_of,
    plan_approach,
)

ROOT = Path(__file__).parents[1]
METHODS = (ApproachMethod.DIRECT, ApproachMethod.VC, ApproachMethod.VC_RULE,
           ApproachMethod.LINE, ApproachMethod.ALIGNED, ApproachMethod.BEST)
LABELS = {
    ApproachMethod.DIRECT: "without VC (direct)",
    ApproachMethod.VC: "with VC",
    ApproachMethod.VC_RULE: "with VC if DA ≥ 2.9° (rule of 2.4)",
    ApproachMethod.LINE: "improved: straight line on the normal (2 cm)",
    ApproachMethod.ALIGNED: "improved: normal kept aligned (12 mm)",
    ApproachMethod.BEST: "improved: best of direct, VC, line, aligned",
}
SAFE = "best_free"
SAFE_LABEL = "improved: best of direct, VC, line, aligned without self-collision"
REPORT = {ApproachMethod.DIRECT: (4.0, 2.5), ApproachMethod.VC: (2.4, 4.1),
          ApproachMethod.VC_RULE: (1.3, 1.3)}


def candidate_pairs(conn: Connection) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rule steps 1-3: (start index, goal index, wrapped goal q (rad), dock box) arrays."""
    table = shape_table(conn)
    fk = forward_kinematics(table.q_rad, conn)
    boxes = table.element_boxes
    normal = np.rint(fk.end_normal_root).astype(np.int64)
    dock = boxes[:, 3] + normal
    above = (boxes[..., 2] >= 0).all(axis=1) & ~table.overlapping
    good_goal = above & (dock[:, 2] >= -1)
    starts = np.nonzero(above)[0]
    goals = np.nonzero(good_goal)[0]
    s_idx, g_idx = np.meshgrid(starts, goals, indexing="ij")
    s_idx, g_idx = s_idx.ravel(), g_idx.ravel()
    dq = model.wrap_angle(table.q_rad[g_idx] - table.q_rad[s_idx])
    steps = np.rint(np.abs(dq) / model.MOVE_UNIT).astype(np.int64)
    one_step = (steps <= 1).all(axis=1) & np.allclose(np.abs(dq), steps * model.MOVE_UNIT)
    n_turn = (steps > 0).sum(axis=1)
    pos_change = np.linalg.norm(fk.end_position_root[g_idx] - fk.end_position_root[s_idx],
                                axis=1)
    nrm_change = np.abs(fk.end_normal_root[g_idx] - fk.end_normal_root[s_idx]).max(axis=1)
    moved = (pos_change > 0.01) | (nrm_change > 1e-6)
    occupied = (boxes[s_idx] == dock[g_idx][:, None, :]).all(axis=2).any(axis=1)
    keep = one_step & (n_turn >= 1) & (n_turn <= 3) & moved & ~occupied
    s_idx, g_idx = s_idx[keep], g_idx[keep]
    q_goal = table.q_rad[s_idx] + model.wrap_angle(table.q_rad[g_idx] - table.q_rad[s_idx])
    return s_idx, g_idx, q_goal, dock[g_idx]


def select_transitions(conn: Connection, n: int, seed: int) -> list[dict[str, object]]:
    """The documented rule (module docstring): ``n`` transitions, half floor, half side."""
    table = shape_table(conn)
    s_idx, g_idx, q_goal, dock = candidate_pairs(conn)
    rng = np.random.default_rng(seed)
    floor = dock[:, 2] == -1
    quota = {True: n - n // 2, False: n // 2}
    chosen: list[dict[str, object]] = []
    for is_floor in (True, False):
        pool = rng.permutation(np.nonzero(floor == is_floor)[0])
        taken = 0
        for start in range(0, len(pool), 16):
            if taken >= quota[is_floor]:
                break
            batch = pool[start:start + 16]
            clouds = compute_clouds(table.q_rad[s_idx[batch]], q_goal[batch], conn)
            for k, cloud in zip(batch, clouds, strict=True):
                if taken >= quota[is_floor]:
                    break
                b = cloud.boxes
                if cloud.self_collision is not None or (b[:, 2] < 0).any() or \
                        (b == dock[k]).all(axis=1).any():
                    continue
                chosen.append({
                    "start": int(s_idx[k]), "goal": int(g_idx[k]),
                    "start_q_move": table.q_move[s_idx[k]].tolist(),
                    "goal_q_move": model.move_from_rad(q_goal[k]).round(9).tolist(),
                    "start_name": table.names[s_idx[k]], "goal_name": table.names[g_idx[k]],
                    "dock_box": dock[k].tolist(), "dock": "floor" if is_floor else "side",
                    "q_start": table.q_rad[s_idx[k]], "q_goal": q_goal[k],
                })
                taken += 1
    return chosen


def run(n: int, seed: int, conn: Connection) -> dict[str, object]:
    t0 = time.perf_counter()
    chosen = select_transitions(conn, n, seed)
    t_select = time.perf_counter() - t0
    chain = chain_of(conn)
    rows = []
    for tr in chosen:
        q0 = np.asarray(tr["q_start"])
        qf = np.asarray(tr["q_goal"])
        row: dict[str, object] = {k: v for k, v in tr.items() if k not in ("q_start", "q_goal")}
        for m in METHODS:
            t1 = time.perf_counter()
            plan = plan_approach(q0, Goal(q_final=qf), m, chain)
            assert plan.measure is not None
            if not np.array_equal(plan.q_final, qf):
                raise AssertionError(f"{m}: the final joint vector changed")
            legs = compute_clouds(plan.waypoints[:-1], plan.waypoints[1:], conn)
            row[m.value] = {
                "self_collision": any(c.self_collision is not None for c in legs),
                "angle_deg": plan.measure.angle_deg,
                "duration_s": plan.measure.duration_s,
                "used": plan.used.value,
                "fallback": plan.status is ApproachStatus.FALLBACK,
                "n_moves": len(plan.waypoints) - 1,
                "min_distance_mm": plan.measure.min_distance * 1000,
                "max_lateral_mm": plan.measure.max_lateral * 1000,
                "plan_ms": (time.perf_counter() - t1) * 1000,
            }
        # The supervisor can also reject self-colliding approaches: the best among the
        # self-collision-free ones (direct is free by the selection rule).
        cands = [m for m in (ApproachMethod.DIRECT, ApproachMethod.VC, ApproachMethod.LINE,
                             ApproachMethod.ALIGNED)
                 if not row[m.value]["self_collision"]]  # type: ignore[index]
        pick = min(cands, key=lambda m: row[m.value]["angle_deg"])  # type: ignore[index]
        row[SAFE] = dict(row[pick.value], used=pick.value)  # type: ignore[arg-type]
        rows.append(row)
    summary: dict[str, dict[str, float]] = {}
    for m in [*METHODS, SAFE]:
        key = str(m)
        a = np.array([r[key]["angle_deg"] for r in rows])  # type: ignore[index]
        d = np.array([r[key]["duration_s"] for r in rows])  # type: ignore[index]
        ms = np.array([r[key]["plan_ms"] for r in rows])  # type: ignore[index]
        fb = sum(bool(r[key]["fallback"]) for r in rows)  # type: ignore[index]
        lat = np.array([r[key]["max_lateral_mm"] for r in rows])  # type: ignore[index]
        sc = sum(bool(r[key]["self_collision"]) for r in rows)  # type: ignore[index]
        summary[key] = {
            "self_collisions": sc,
            "mean_deg": float(a.mean()), "std_deg": float(a.std(ddof=1)) if len(a) > 1 else 0.0,
            "median_deg": float(np.median(a)), "max_deg": float(a.max()),
            "mean_duration_s": float(d.mean()), "fallbacks": fb,
            "mean_plan_ms": float(ms.mean()), "mean_max_lateral_mm": float(lat.mean()),
        }
    return {
        "connection": conn.value, "n": len(rows), "seed": seed,
        "settings": {
            "close_distance_m": DEFAULT_DOCKING.close_distance,
            "subsample": DEFAULT_DOCKING.subsample, "vc_offset_m": DEFAULT_DOCKING.vc_offset,
            "approach_fraction": DEFAULT_DOCKING.approach_fraction,
            "vc_threshold_rad": DEFAULT_DOCKING.vc_threshold,
            "line_distances_m": list(DEFAULT_DOCKING.line_distances),
            "ik_position_tolerance_m": DEFAULT_DOCKING.ik.position_tolerance,
        },
        "report_table_1": {k.value: {"mean_deg": v[0], "std_deg": v[1]}
                           for k, v in REPORT.items()},
        "summary": summary, "transitions": rows,
        "select_s": t_select, "elapsed_s": time.perf_counter() - t0,
        "machine": {"python": platform.python_version(), "platform": platform.platform()},
    }


def table_markdown(result: dict[str, object]) -> str:
    summary = result["summary"]
    assert isinstance(summary, dict)
    lines = [
        "| method | ours: mean ± std (°) | median (°) | max (°) | report Table 1 (°) "
        "| mean duration (s) | lateral slide (mm) | fallbacks | self-collisions |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for m in [*METHODS, SAFE]:
        key = str(m)
        s = summary[key]
        rep = None if key == SAFE else REPORT.get(ApproachMethod(key))
        rep_txt = f"{rep[0]:.1f} ± {rep[1]:.1f}" if rep else "—"
        label = SAFE_LABEL if key == SAFE else LABELS[ApproachMethod(key)]
        lines.append(
            f"| {label} | {s['mean_deg']:.2f} ± {s['std_deg']:.2f} | {s['median_deg']:.2f} "
            f"| {s['max_deg']:.2f} | {rep_txt} | {s['mean_duration_s']:.2f} | "
            f"{s['mean_max_lateral_mm']:.2f} | {s['fallbacks']} | {s['self_collisions']} |")
    return "\n".join(lines)


def histogram(result: dict[str, object], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["transitions"]
    assert isinstance(rows, list)
    fig, axes = plt.subplots(len(METHODS), 1, figsize=(8, 1.45 * len(METHODS) + 0.8),
                             sharex=True)
    all_angles = [r[m.value]["angle_deg"] for r in rows for m in METHODS]
    top = max(1.0, float(np.max(all_angles)))
    bins = np.arange(0.0, top + 0.25, 0.25)
    for ax, m, colour in zip(axes, METHODS, plt.rcParams["axes.prop_cycle"].by_key()["color"],
                             strict=False):
        a = np.array([r[m.value]["angle_deg"] for r in rows])
        ax.hist(a, bins=bins, color=colour)
        ax.axvline(math.degrees(DEFAULT_DOCKING.vc_threshold), color="grey", linestyle=":")
        ax.text(0.99, 0.9, f"{LABELS[m]}: {a.mean():.2f}° ± {a.std(ddof=1):.2f}°",
                transform=ax.transAxes, ha="right", va="top", fontsize=8)
        ax.set_ylabel("n", fontsize=8)
    axes[-1].set_xlabel("docking angle (°)  (dotted: the 2.9° threshold of the rule)")
    axes[0].set_title(f"Docking angle on {result['n']} transitions ({result['connection']}, "
                      f"seed {result['seed']})")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_markdown(result: dict[str, object], path: Path) -> None:
    rows = result["transitions"]
    assert isinstance(rows, list)
    n_floor = sum(r["dock"] == "floor" for r in rows)
    s = result["settings"]
    assert isinstance(s, dict)
    text = f"""# Docking angle: direct, virtual connector, the rule of 2.4, improved

Produced by `python benchmarks/docking.py --n {result['n']} --seed {result['seed']}`
(connection {result['connection']}); raw figures in `benchmarks/out/docking.json`.

**Protocol** (report 2.4). The docking angle is the largest angle between the end
connector's normal and the goal's docking direction (the goal connector's normal
reversed) while the end connector is within {s['close_distance_m'] * 1000:g} mm of the goal, on
the simulated motion: servo law, 16 ms steps, each step subdivided {s['subsample']} times.
{result['n']} shape-to-shape transitions ({n_floor} onto the floor, {result['n'] - n_floor} onto
the face of a box beside the metamodule) chosen by the seeded rule in the docstring of
`benchmarks/docking.py`: both shapes above the floor, the goal's end connector facing a
dock box (floor or beside) that the start shape does not occupy, each joint turning by at
most one shape step (1 to 3 joints), and a direct move whose collision cloud stays above the
floor, out of the dock box and free of self-collision. Every method ends on the same
final joint vector (checked for each transition).

Methods: *direct*; *VC*, the report's three steps (approach `q0 + 0.9·(qf − q0)`, the
virtual connector {s['vc_offset_m'] * 100:g} cm back along the normal by IK seeded from the
approach, the goal); *the rule of 2.4* (direct when its docking angle is under 2.9°, VC
otherwise); *improved: straight line*, the report's approach step, then IK waypoints on
the goal normal at {', '.join(f'{d * 1000:g}' for d in s['line_distances_m'])} mm, each solved
from the goal outwards seeded from the previous one (so they stay on the final joint
vector's branch), executed as consecutive moves; *improved: normal kept aligned*, the
report's approach step, then the last 12 mm on a path that keeps the end normal on the
goal's (integrated from the goal outwards in the null space of the normal's Jacobian,
`roombots.programs.docking.aligned_retreat`), through waypoints about 3 mm apart; *improved: best*,
the supervisor simulates all of these and keeps the smallest docking angle.

Why the straight line is not enough: shape positions are singular configurations of the
chain (in the I shape the two diagonals of a module are parallel), so moving the end
connector 1 cm straight back along its normal can take large joint motions or be
impossible near the goal: that is what makes the report's VC worse on some transitions
(its large spread) and what makes our straight line fall back to the direct move (the IK
waypoints jump branch). Keeping only the *normal* fixed leaves 4 of the 6 joint
dimensions free, enough to back off from the goal on every transition we tried (on 3 of
the 40 it backs off into the module itself: see the self-collisions note).

{table_markdown(result)}

![histogram](docking_hist.png)

Notes.
- The report's figures come from Webots with the report's IK and its 40 transitions of
  Mayer's sequences; ours from our model (ROOMBOTS_MODEL.md) and the rule above, so the
  columns compare methods, not robots. The report's pattern — VC lowers the mean but can
  make single transitions worse, and the rule removes most of that — is what to compare.
- *Self-collisions*: transitions whose executed approach makes two non-adjacent
  submodules interpenetrate (cloud kernel). The selection rule keeps only direct moves
  without one; the report's VC creates some. Backing off while keeping the normal can too
  (shape positions are singular: in a U shape it slides the end element into the root
  element beside it), so the line, aligned and best methods check their moves with the
  cloud kernel and do not use a self-colliding approach (line and aligned then fall back on
  the rule of 2.4: these are most of their *fallbacks*, with the line's IK branch jumps).
  The last row recomputes "best without self-collision" in the benchmark as a cross-check.
  Goal of the issue: a mean below 1.3° with a spread below the report's 1.3°.
- *Lateral slide*: the mean over transitions of the largest distance of the end
  connector from the goal's normal line while within 9 mm (the docking angle does not
  see it; the report calls it "less harmful").
- The straight-line approach costs time (several short moves, each ending under the servo
  law's exponential arrival): see the duration column.
- Transition selection took {result['select_s']:.1f} s, the whole run {result['elapsed_s']:.1f} s on
  {result['machine']['platform']} (one core).
"""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--connection", default="SRS")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "docking.json")
    parser.add_argument("--docs", type=Path, default=ROOT / "docs" / "results")
    args = parser.parse_args()
    result = run(args.n, args.seed, Connection.parse(args.connection))
    print(table_markdown(result))
    print(f"{result['n']} transitions, {result['elapsed_s']:.1f} s")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    histogram(result, args.docs / "docking_hist.png")
    write_markdown(result, args.docs / "docking.md")
    print(f"wrote {args.out}, {args.docs / 'docking.md'}, {args.docs / 'docking_hist.png'}")


if __name__ == "__main__":
    main()
