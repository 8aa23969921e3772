"""Cooperative lift benchmark (issue 16): two metamodules lift one large plate.

**Tasks** (seeded, ``numpy.random.default_rng(seed)``): the working set-up of docs/lift.md
(a 0.44 m plate centred on a box centre, the two robots' roots on C0X floor sites 1.5 boxes
beyond its connectors, holding it at the grip found from the I shape), drawn as

1. a **stance**: the set-up turned by 0 or 90° about the vertical (plate roll 0 or 1, the
   robots along x or along y) and moved by a whole number of boxes inside a floored room
   (15 × 15 × 6 boxes), the plate 0.44 × 0.22 or 0.44 × 0.44 m (1.6 mm thick);
2. a **height** ``h`` uniform in [0.03, 0.20] m;
3. with probability 1/2 a **carry** along the robots' axis uniform in ±0.5 cm and across it
   in ±3 cm; with probability 1/2 a **turn** uniform in ±6°; the program is
   ``lift h / carry / turn / put``.

The ranges are inside what the geometry allows from fixed footholds at h <= 0.2 m (measured
envelope in docs/lift.md), so every task is meant to be reachable: the success rate says how
often the solver finds and certifies it (status ``ok``, clouds on).

**Measured**: the largest constraint error at every 16 ms servo step and half-way between
steps (position and angle between each free end connector and its plate connector, goal
<= 1 mm and <= 0.5°), the solve time per lift waypoint (leg) p50/p99 (goal <= 50 ms), split
into the grip search (candidates + continuation) and the servo part (projection at every step,
servo law, check), and the clouds' time. **Baseline**, same tasks and the same timing: each arm
by independent IK (``solve_ik``, seeded by the previous waypoint's solution, same grip roll)
at the plate's waypoints only, interpolated in joint space on the same smoothstep; its
constraint error between waypoints.

Writes benchmarks/out/lift.json, docs/results/lift.md and docs/results/lift_error.png.

    python benchmarks/lift.py --n 60 --seed 0

**Before / after**: ``--before DIR`` first runs the same tasks with the benchmark and the
``roombots`` package of an older tree in DIR (e.g. ``git archive COMMIT roombots benchmarks
| tar -x -C DIR``), in a subprocess, and puts its times beside ours (same run, same machine,
load average of each part printed).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from roombots import model  # noqa: E402
from roombots.model.ik import IKSettings, solve_ik  # noqa: E402
from roombots.room import builders  # noqa: E402
from roombots.room.footholds import Foothold  # noqa: E402
from roombots.room.lift import (  # noqa: E402
    GOAL_ANGLE_ERROR,
    GOAL_POSITION_ERROR,
    Arm,
    LiftResult,
    LiftRobot,
    LiftSettings,
    frame_errors,
    plan_lift,
)
from roombots.room.lift_plate import LargePlate, grip2connector  # noqa: E402
from roombots.room.room import Room  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
ROOM = builders.floor(Room.empty((15, 15, 6)))
LEGS = ("lift", "carry", "turn", "put")


@dataclass(frozen=True)
class Stance:
    """Plate box, its roll, its size, and the two C0X sites (the set-up turned and moved)."""

    plate_at: tuple[float, float, float]
    roll: int
    size: tuple[float, float, float]
    sites: tuple[tuple[int, ...], tuple[int, ...]]


def stance(turned: bool, offset: tuple[int, int], square: bool) -> Stance:
    """The working set-up (plate at box (6, 3, 1), roots at (3, 3, 1) and (9, 3, 1)) turned
    by 90° (``turned``: robots along y) and moved by ``offset`` boxes."""
    ox, oy = offset
    size = (0.44, 0.44 if square else 0.22, 0.0016)
    if not turned:
        return Stance((6.0 + ox, 3.0 + oy, 1.0), 0, size,
                      ((3 + ox, 3 + oy, 1, 0, 0, -1, 1), (9 + ox, 3 + oy, 1, 0, 0, -1, 3)))
    return Stance((3.0 + ox, 6.0 + oy, 1.0), 1, size,
                  ((3 + ox, 3 + oy, 1, 0, 0, -1, 0), (3 + ox, 9 + oy, 1, 0, 0, -1, 2)))


_GRIPS: dict[Stance, tuple[LiftRobot, LiftRobot]] = {}


def holding(st: Stance, passive: bool = False) -> tuple[LiftRobot, LiftRobot]:
    """Both robots holding the plate (found once per stance from the I shape)."""
    if passive:
        key = Stance(st.plate_at, st.roll + 4, st.size, st.sites)  # its own cache entry
        if key not in _GRIPS:
            feet = [Foothold.on(ROOM, "C0X", s) for s in st.sites]
            plate = LargePlate(st.size, st.plate_at, st.roll, passive_roll=True)
            r = plan_lift(ROOM, plate, (LiftRobot(feet[0], (0.0,) * 6),
                                        LiftRobot(feet[1], (0.0,) * 6)),
                          "lift 0.2\nput\n", LiftSettings(clouds=False))
            if not r.ok:
                raise RuntimeError(f"stance {st}: no passive grip from the I shape "
                                   f"({r.reason})")
            lock = next(p for p in r.phases if p.name == "lock")
            _GRIPS[key] = (LiftRobot(feet[0], tuple(r.q[lock.start, 0])),
                           LiftRobot(feet[1], tuple(r.q[lock.start, 1])))
        return _GRIPS[key]
    if st not in _GRIPS:
        feet = [Foothold.on(ROOM, "C0X", s) for s in st.sites]
        plate = LargePlate(st.size, st.plate_at, st.roll)
        r = plan_lift(ROOM, plate, (LiftRobot(feet[0], (0.0,) * 6),
                                    LiftRobot(feet[1], (0.0,) * 6)),
                      "lift 0.2\nput\n", LiftSettings(clouds=False))
        if not r.ok:
            raise RuntimeError(f"stance {st}: no grip from the I shape ({r.reason})")
        lock = next(p for p in r.phases if p.name == "lock")
        _GRIPS[st] = (LiftRobot(feet[0], tuple(r.q[lock.start, 0])),
                      LiftRobot(feet[1], tuple(r.q[lock.start, 1])))
    return _GRIPS[st]


def draw_tasks(n: int, seed: int) -> list[dict[str, Any]]:
    rng = np.random.default_rng(seed)
    out: list[dict[str, Any]] = []
    for _ in range(n):
        turned = bool(rng.integers(2))
        offset = (int(rng.integers(0, 4)), int(rng.integers(0, 4)))
        square = bool(rng.integers(2))
        h = float(rng.uniform(0.03, 0.20))
        lines = [f"lift {h:.4f}"]
        if rng.random() < 0.5:
            along, across = float(rng.uniform(-0.005, 0.005)), float(rng.uniform(-0.03, 0.03))
            dx, dy = (along, across) if not turned else (across, along)
            lines.append(f"carry {dx:.4f} {dy:.4f}")
        if rng.random() < 0.5:
            lines.append(f"turn {float(rng.uniform(-6.0, 6.0)):.3f}")
        lines.append("put")
        out.append({"turned": turned, "offset": list(offset), "square": square,
                    "program": "\n".join(lines) + "\n"})
    return out


def baseline_error(st: Stance, robots: tuple[LiftRobot, LiftRobot], r: LiftResult
                   ) -> tuple[np.ndarray, np.ndarray, int]:
    """Constraint error (T, 2) position and angle of the baseline on ``r``'s timeline: each
    arm by independent IK at the plate's waypoints only, linear in joint space on the same
    smoothstep; 0 outside the plate legs. Also the number of waypoint IK failures."""
    plate = LargePlate(st.size, st.plate_at, st.roll)
    arms = [Arm(rb.foothold, model.DEFAULT_CONNECTION) for rb in robots]
    legs = [p for p in r.phases if p.name in LEGS]
    pe = np.zeros((len(r.times), 2))
    ae = np.zeros((len(r.times), 2))
    ik = IKSettings(position_tolerance=1e-7, orientation_tolerance=1e-7)
    failures = 0
    for i in range(2):
        arm = arms[i]
        grip = plate.connector2plate(r.connectors[i]) @ grip2connector(r.grip_rolls[i])
        # waypoint joints: the grip at the first, then IK seeded by the previous waypoint
        wq = [np.asarray(r.q[legs[0].start, i])]
        for ph in legs:
            target = r.plate_poses[ph.end] @ grip
            res = solve_ik(arm.target_root(target), model.DEFAULT_CONNECTION,
                           arm.chain_q(wq[-1]), ik)
            failures += int(not res.reached)
            q_new = arm.q_from_chain(res.q)
            wq.append(wq[-1] + model.wrap_angle(q_new - wq[-1]))
        for j, ph in enumerate(legs):
            k = np.arange(ph.start, ph.end + 1)
            tau = (k - ph.start) / max(1, ph.end - ph.start)
            s = tau * tau * (3.0 - 2.0 * tau)
            q = wq[j][None] + s[:, None] * (wq[j + 1] - wq[j])[None]
            frames = arm.frames(q)[0]
            p, a = frame_errors(frames, r.plate_poses[k] @ grip[None])
            pe[k, i], ae[k, i] = p, a
    return pe, ae, failures


def percentile(a: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(a), q)) if a else math.nan


def run(n: int, seed: int, passive: bool = False) -> dict[str, Any]:
    """The tasks, planned and measured (``passive``: plates with a passive roll joint under
    each connector, the error on the constrained components; no baseline)."""
    tasks = draw_tasks(n, seed)
    rows: list[dict[str, Any]] = []
    per_waypoint: list[float] = []
    grip_per_wp: list[float] = []
    servo_per_wp: list[float] = []
    cpu_per_wp: list[float] = []
    trace: dict[str, Any] | None = None
    for t_i, task in enumerate(tasks):
        st = stance(bool(task["turned"]), tuple(task["offset"]),
                    bool(task["square"]))
        robots = holding(st, passive)
        plate = LargePlate(st.size, st.plate_at, st.roll, passive_roll=passive)
        t0 = time.perf_counter()
        r = plan_lift(ROOM, plate, robots, str(task["program"]), LiftSettings())
        wall = time.perf_counter() - t0
        row: dict[str, Any] = {**task, "status": r.status.value, "reason": r.reason,
                                  "solve_s": r.solve_time_s, "wall_s": wall,
                                  "clouds_s": wall - r.solve_time_s,
                                  "grip_search_s": r.grip_search_s, "servo_s": r.servo_s,
                                  "waypoints": len(r.waypoint_times_s)}
        if len(r.q):
            nw = max(1, len(r.waypoint_times_s))
            per_waypoint += list(r.waypoint_times_s)
            grip_per_wp += [r.grip_search_s / nw] * nw
            servo_per_wp += [r.servo_s / nw] * nw
            bpe, bae, fails = ((np.zeros((1, 2)), np.zeros((1, 2)), 0) if passive
                               else baseline_error(st, robots, r))
            row.update({"max_position_error_m": r.max_position_error,
                        "max_angle_error_rad": r.max_angle_error,
                        "baseline_max_position_error_m": float(bpe.max()),
                        "baseline_max_angle_error_rad": float(bae.max()),
                        "baseline_ik_failures": fails,
                        "baseline_over_tolerance": bool(
                            bpe.max() > LiftSettings().grip_position_tolerance
                            or bae.max() > LiftSettings().grip_angle_tolerance),
                        "duration_s": float(r.times[-1])})
            if trace is None and r.ok and "carry" in str(task["program"]) \
                    and "turn" in str(task["program"]):
                trace = {"task": t_i, "program": task["program"],
                         "times": r.times.tolist(),
                         "ours_position_m": r.position_error.max(axis=1).tolist(),
                         "ours_angle_rad": r.angle_error.max(axis=1).tolist(),
                         "baseline_position_m": bpe.max(axis=1).tolist(),
                         "baseline_angle_rad": bae.max(axis=1).tolist(),
                         "phases": [[p.name, p.start, p.end] for p in r.phases]}
        # the same solve once more, clouds off, in process CPU time (what the load of other
        # jobs on the shared machine does not inflate)
        c0 = time.process_time()
        r_cpu = plan_lift(ROOM, plate, robots, str(task["program"]), LiftSettings(clouds=False))
        cpu = time.process_time() - c0
        if len(r_cpu.waypoint_times_s):
            cpu_per_wp += [cpu / len(r_cpu.waypoint_times_s)] * len(r_cpu.waypoint_times_s)
        row["solve_cpu_s"] = cpu
        rows.append(row)
        print(f"{t_i:3d} {r.status.value:24s} solve {r.solve_time_s * 1e3:6.0f} ms  "
              f"clouds {(wall - r.solve_time_s) * 1e3:6.0f} ms  "
              f"err {r.max_position_error * 1e3:.4f} mm  "
              f"baseline {row.get('baseline_max_position_error_m', math.nan) * 1e3:.2f} mm"
              f"  {task['program']!r}", flush=True)
    ok = [r for r in rows if r["status"] == "ok"]
    measured = [r for r in rows if "max_position_error_m" in r]

    def mx(key: str, rs: list[dict[str, Any]]) -> float:
        return max((float(r[key]) for r in rs), default=math.nan)

    summary = {
        "tasks": len(rows), "ok": len(ok), "success_rate": len(ok) / max(1, len(rows)),
        "statuses": {s: sum(1 for r in rows if r["status"] == s)
                     for s in sorted({str(r["status"]) for r in rows})},
        "max_position_error_m": mx("max_position_error_m", ok),
        "max_angle_error_rad": mx("max_angle_error_rad", ok),
        "within_goal": sum(1 for r in ok if float(r["max_position_error_m"]) <=
                           GOAL_POSITION_ERROR and float(r["max_angle_error_rad"])
                           <= GOAL_ANGLE_ERROR),
        "waypoint_ms_p50": percentile(per_waypoint, 50) * 1e3,
        "waypoint_ms_p99": percentile(per_waypoint, 99) * 1e3,
        "waypoint_cpu_ms_p50": percentile(cpu_per_wp, 50) * 1e3,
        "waypoint_cpu_ms_p99": percentile(cpu_per_wp, 99) * 1e3,
        "grip_search_ms_per_waypoint_p50": percentile(grip_per_wp, 50) * 1e3,
        "grip_search_ms_per_waypoint_p99": percentile(grip_per_wp, 99) * 1e3,
        "servo_ms_per_waypoint_p50": percentile(servo_per_wp, 50) * 1e3,
        "servo_ms_per_waypoint_p99": percentile(servo_per_wp, 99) * 1e3,
        "clouds_s_p50": percentile([float(r["clouds_s"]) for r in ok], 50),
        "lift_duration_s_p50": percentile([float(r["duration_s"]) for r in ok], 50),
        "baseline_max_position_error_m": mx("baseline_max_position_error_m", measured),
        "baseline_median_max_position_error_m": percentile(
            [float(r["baseline_max_position_error_m"]) for r in measured], 50),
        "baseline_max_angle_error_rad": mx("baseline_max_angle_error_rad", measured),
        "baseline_median_max_angle_error_rad": percentile(
            [float(r["baseline_max_angle_error_rad"]) for r in measured], 50),
        "baseline_over_tolerance": sum(1 for r in measured if r["baseline_over_tolerance"]),
        "baseline_over_goal": sum(
            1 for r in measured if float(r["baseline_max_position_error_m"])
            > GOAL_POSITION_ERROR or float(r["baseline_max_angle_error_rad"])
            > GOAL_ANGLE_ERROR),
        "baseline_ik_failures": sum(int(r["baseline_ik_failures"]) for r in measured),
        "measured": len(measured),
    }
    return {"seed": seed, "n": n, "summary": summary, "rows": rows, "trace": trace,
            "machine": {"python": platform.python_version(), "cpu": platform.processor(),
                        "load_average": list(os.getloadavg())}}


def plot(result: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = result["trace"]
    assert isinstance(tr, dict)
    t = np.asarray(tr["times"])
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    floor = 1e-9
    for ax, key, scale, unit, goal in ((axes[0], "position_m", 1e3, "mm", 1.0),
                                       (axes[1], "angle_rad", 180 / math.pi, "°", 0.5)):
        ours = np.asarray(tr[f"ours_{key}"]) * scale
        base = np.asarray(tr[f"baseline_{key}"]) * scale
        ax.semilogy(t, np.maximum(base, floor), label="baseline: IK at waypoints, joint interp.")
        ax.semilogy(t, np.maximum(ours, floor), label="ours: projected at every servo step")
        ax.axhline(goal, color="k", ls="--", lw=0.8, label=f"goal {goal} {unit}")
        ax.set_ylabel(f"constraint error ({unit})")
        for name, a, _b in tr["phases"]:
            if name in LEGS:
                ax.axvline(a * model.DT, color="0.8", lw=0.6)
    axes[0].legend(fontsize=8)
    axes[0].set_title(f"Cooperative lift, task {tr['task']}: "
                      + " / ".join(str(tr["program"]).strip().splitlines()), fontsize=9)
    axes[1].set_xlabel("time (s); grey lines: starts of the plate legs")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_markdown(result: dict[str, Any], path: Path) -> None:
    s = result["summary"]
    assert isinstance(s, dict)
    m = result["machine"]
    assert isinstance(m, dict)
    deg = math.degrees
    rows = [
        ("", "ours (synchronised, projected at every servo step)",
         "baseline (IK at waypoints, joint interpolation)"),
        ("---", "---", "---"),
        ("tasks / solved (`ok`)", f"{s['tasks']} / {s['ok']} ({100 * s['success_rate']:.0f} %)",
         "—"),
        ("statuses", ", ".join(f"{k}: {v}" for k, v in s["statuses"].items()), "—"),
        ("largest position error over all steps", f"{s['max_position_error_m'] * 1e3:.4f} mm",
         f"{s['baseline_max_position_error_m'] * 1e3:.2f} mm (median per task "
         f"{s['baseline_median_max_position_error_m'] * 1e3:.2f} mm)"),
        ("largest angle error over all steps", f"{deg(s['max_angle_error_rad']):.5f}°",
         f"{deg(s['baseline_max_angle_error_rad']):.3f}° (median per task "
         f"{deg(s['baseline_median_max_angle_error_rad']):.3f}°)"),
        ("tasks within the goal (≤ 1 mm, ≤ 0.5°) at every step",
         f"{s['within_goal']} / {s['ok']}",
         f"{s['measured'] - s['baseline_over_goal']} / {s['measured']}"),
        ("tasks over the grip tolerance (3 mm / 0.05 rad): refused", "0",
         f"{s['baseline_over_tolerance']} / {s['measured']}"),
        ("solve time per lift waypoint p50 / p99",
         f"{s['waypoint_ms_p50']:.1f} / {s['waypoint_ms_p99']:.1f} ms", "—"),
        ("solve CPU time per waypoint p50 / p99 (process time, clouds off)",
         f"{s['waypoint_cpu_ms_p50']:.1f} / {s['waypoint_cpu_ms_p99']:.1f} ms"
         if "waypoint_cpu_ms_p50" in s else "—", "—"),
        ("of which grip search (candidates + continuation) p50 / p99",
         f"{s['grip_search_ms_per_waypoint_p50']:.1f} / "
         f"{s['grip_search_ms_per_waypoint_p99']:.1f} ms", "—"),
        ("of which servo steps (projection, servo law, check) p50 / p99",
         f"{s['servo_ms_per_waypoint_p50']:.1f} / {s['servo_ms_per_waypoint_p99']:.1f} ms",
         "—"),
        ("clouds + collision checks per lift, p50", f"{s['clouds_s_p50'] * 1e3:.0f} ms", "—"),
        ("lift duration p50", f"{s['lift_duration_s_p50']:.2f} s", "—"),
    ]
    table = "\n".join("| " + " | ".join(r) + " |" for r in rows)
    before = result.get("before")
    speed = ""
    if isinstance(before, dict):
        b = before["summary"]
        srows = [
            ("", f"before ({before['label']}, load {before['machine']['load_average'][0]:.1f})",
             f"after (this code, load {m['load_average'][0]:.1f})"),
            ("---", "---", "---"),
            ("solve time per lift waypoint p50 / p99",
             f"{b['waypoint_ms_p50']:.1f} / {b['waypoint_ms_p99']:.1f} ms",
             f"{s['waypoint_ms_p50']:.1f} / {s['waypoint_ms_p99']:.1f} ms"),
            ("solve CPU time per waypoint p50 / p99 (process time, clouds off)",
             f"{b['waypoint_cpu_ms_p50']:.1f} / {b['waypoint_cpu_ms_p99']:.1f} ms"
             if "waypoint_cpu_ms_p50" in b else "— (not measured by the older script)",
             f"{s['waypoint_cpu_ms_p50']:.1f} / {s['waypoint_cpu_ms_p99']:.1f} ms"),
            ("grip search per waypoint p50 / p99",
             f"{b['grip_search_ms_per_waypoint_p50']:.1f} / "
             f"{b['grip_search_ms_per_waypoint_p99']:.1f} ms",
             f"{s['grip_search_ms_per_waypoint_p50']:.1f} / "
             f"{s['grip_search_ms_per_waypoint_p99']:.1f} ms"),
            ("servo steps per waypoint p50 / p99",
             f"{b['servo_ms_per_waypoint_p50']:.1f} / {b['servo_ms_per_waypoint_p99']:.1f} ms",
             f"{s['servo_ms_per_waypoint_p50']:.1f} / {s['servo_ms_per_waypoint_p99']:.1f} ms"),
            ("clouds + collision checks per lift, p50", f"{b['clouds_s_p50'] * 1e3:.0f} ms",
             f"{s['clouds_s_p50'] * 1e3:.0f} ms"),
            ("tasks `ok`", f"{b['ok']} / {b['tasks']}", f"{s['ok']} / {s['tasks']}"),
            ("largest position / angle error",
             f"{b['max_position_error_m'] * 1e3:.4f} mm / {deg(b['max_angle_error_rad']):.5f}°",
             f"{s['max_position_error_m'] * 1e3:.4f} mm / {deg(s['max_angle_error_rad']):.5f}°"),
        ]
        speed = ("\n## Speed: before and after the compiled kernels (same run)\n\n"
                 "The same tasks, first with the older tree (`--before`), then with this code, "
                 "one after the other on the same shared machine (load averages above: other "
                 "engineers' jobs ran at the same time, so both are upper bounds).\n\n"
                 + "\n".join("| " + " | ".join(r) + " |" for r in srows) + "\n")
    text = f"""# Cooperative lift (issue 16): results

`python benchmarks/lift.py --n {result['n']} --seed {result['seed']}` (one core; load average
at the start {m['load_average'][0]:.1f} on a 2-core machine shared with other jobs, so the
times are upper bounds). Tasks: the working set-up of docs/lift.md turned by 0/90° and moved
inside a 15 × 15 × 6 floored room, 0.44 × 0.22 or 0.44 × 0.44 plate, lift 3–20 cm, carry
±0.5 cm along / ±3 cm across the robots' axis, turn ±6° (how they are drawn: the docstring of
`benchmarks/lift.py`). Clouds and collision checks on. Raw rows: `benchmarks/out/lift.json`.

{table}

The solve time per waypoint is the lift's solve time (everything but the clouds, wall clock)
divided over its plate legs (lift, carry, turn, put); the grip search's share is spread evenly
over the legs. The CPU time row solves each task once more with the clouds off and counts the
process's CPU time: on a machine shared by many jobs the wall-clock p99 mostly measures how
long the process waited for a core.
The baseline's waypoint IK failed {s['baseline_ik_failures']} times (each waypoint is reachable;
`solve_ik` from the previous waypoint's joints).

Why synchronised planning matters: at the waypoints the baseline is exact (its IK), but
between them the joint-space interpolation of each arm leaves the plate's path — both end
connectors follow arcs of their own, and the plate would have to stretch by the numbers
above. Ours keeps the closed chain to the Newton tolerance at every 16 ms step and half-way
between steps under the servo law.

![constraint error over time](lift_error.png)

The plot shows the larger of the two robots' errors at every servo step (values under 1e-9
are drawn at 1e-9); the table's maxima also include the points half-way between servo steps,
where the joints are interpolated linearly between two exact samples (about 10 µm).
{speed}"""
    path.write_text(text)


def write_passive_markdown(both: dict[str, Any], n: int, seed: int, path: Path) -> None:
    """The rigid-versus-passive table of ``--passive``."""
    lines = [
        "# Cooperative lift: rigid grip versus a passive roll joint (issue 16)", "",
        f"`python benchmarks/lift.py --passive --n {n} --seed {seed}`: the same {n} tasks "
        "(docs/results/lift.md's draw) planned with the rigid grip, then with "
        "`LargePlate(passive_roll=True)` (the angle error is then the angle between the "
        "normals). Wall-clock times on a shared 2-core machine (other engineers' jobs "
        "running; load average beside each row); CPU time (clouds off) beside them.", "",
        "| grip | ok / tasks | statuses | max position error | max angle error | per waypoint "
        "p50 / p99 (wall) | per waypoint p50 / p99 (CPU, clouds off) | load average |",
        "|---|---|---|---|---|---|---|---|"]
    for name, res in both.items():
        s = res["summary"]
        st = ", ".join(f"{k} {v}" for k, v in s["statuses"].items())
        lines.append(
            f"| {name} | {s['ok']} / {s['tasks']} | {st} | "
            f"{s['max_position_error_m'] * 1e3:.4f} mm | "
            f"{math.degrees(s['max_angle_error_rad']):.4f}° | "
            f"{s['waypoint_ms_p50']:.1f} / {s['waypoint_ms_p99']:.1f} ms | "
            f"{s['waypoint_cpu_ms_p50']:.1f} / {s['waypoint_cpu_ms_p99']:.1f} ms | "
            f"{res['machine']['load_average'][0]:.1f} |")
    lines += ["", "What a passive joint reaches beyond these tasks (turns from fixed "
              "footholds, the issue's full task) is in docs/lift.md, \"Passive joints in "
              "the loop\" (`benchmarks/lift_stances.py`).", ""]
    path.write_text("\n".join(lines))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-docs", action="store_true", help="write only benchmarks/out/lift.json")
    ap.add_argument("--before", metavar="DIR", help="an older tree (roombots/ and "
                    "benchmarks/) to run first on the same tasks, for a before/after table")
    ap.add_argument("--before-label", default="older tree", help="its name in the table")
    ap.add_argument("--passive", action="store_true", help="the same tasks with the rigid "
                    "grip, then with a passive roll joint under each plate connector: writes "
                    "benchmarks/out/lift_passive.json and docs/results/lift_passive.md")
    args = ap.parse_args()
    if not 1 <= args.n <= 10_000:
        raise SystemExit(f"--n: expected 1..10000, got {args.n}")
    if args.passive:
        both = {}
        for name, flag in (("rigid", False), ("passive_roll", True)):
            print(f"{name}: load average {os.getloadavg()}", flush=True)
            res = run(args.n, args.seed, flag)
            both[name] = {"summary": res["summary"], "machine": res["machine"],
                          "statuses": [r["status"] for r in res["rows"]]}
        out = REPO / "benchmarks" / "out"
        out.mkdir(parents=True, exist_ok=True)
        (out / "lift_passive.json").write_text(json.dumps(both, indent=1))
        write_passive_markdown(both, args.n, args.seed,
                               REPO / "docs" / "results" / "lift_passive.md")
        return
    before = None
    if args.before:
        d = Path(args.before).resolve()
        print(f"before: {d}, load average {os.getloadavg()}", flush=True)
        subprocess.run([sys.executable, str(d / "benchmarks" / "lift.py"), "--n", str(args.n),
                        "--seed", str(args.seed), "--no-docs"], check=True,
                       env={**os.environ, "PYTHONPATH": str(d)}, cwd=d)
        old = json.loads((d / "benchmarks" / "out" / "lift.json").read_text())
        before = {"label": args.before_label, "summary": old["summary"],
                  "machine": old["machine"]}
    print(f"after: load average {os.getloadavg()}", flush=True)
    result = run(args.n, args.seed)
    if before is not None:
        result["before"] = before
    out = REPO / "benchmarks" / "out"
    out.mkdir(parents=True, exist_ok=True)
    (out / "lift.json").write_text(json.dumps(result, indent=1))
    print(json.dumps(result["summary"], indent=1))
    if not args.no_docs:
        if result["trace"] is not None:
            plot(result, REPO / "docs" / "results" / "lift_error.png")
        write_markdown(result, REPO / "docs" / "results" / "lift.md")


if __name__ == "__main__":
    main()
