"""Checking and showing a walk (:mod:`roombots.room.walk`): :func:`verify_walk` (every step
re-verified in the room), running its program with the program runner in the room
(:func:`run_walk_program`), and its one JSON view (:func:`walk_view`)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from roombots import model
from roombots.clouds.api import DEFAULT_CLOUD, CloudSettings
from roombots.model.constants import Connection, FloatArray, IntArray
from roombots.planning.roadmap import Roadmap
from roombots.room.footholds import (
    Fixed,
    Foothold,
    cloud2world,
    connector2world,
    site2world,
)
from roombots.room.room import Room
from roombots.room.walk_types import (
    ANGLE_TOLERANCE,
    FREE_CONNECTOR,
    POSITION_TOLERANCE,
    LockStep,
    MoveStep,
    WalkResult,
)


def verify_walk(room: Room, result: WalkResult, roadmap: Roadmap) -> list[str]:
    """Re-check a walk in the room; the problems found (empty: it is sound).

    Each move: it starts where the last one ended, its fixed end is where the walk stands,
    its roadmap edges' clouds and its cloud (room boxes) meet no solid box (everything
    outside the room is solid), recomputed from the stored clouds through the foothold's
    placement. Each lock: the free connector's frame at the joints then vs the site frame
    within :data:`POSITION_TOLERANCE` and :data:`ANGLE_TOLERANCE`. Each unlock: the other
    end is locked."""
    problems: list[str] = []
    if result.start is None:
        return ["no start"]
    fixed, site = result.start.fixed, result.start.site
    q = result.start.q_rad
    locked = {fixed: site}
    conn = roadmap.connection
    for n, st in enumerate(result.steps):
        if isinstance(st, MoveStep):
            if st.fixed is not fixed or tuple(st.site) != tuple(site):
                problems.append(f"step {n}: moves held at {st.fixed.value} {st.site}, the "
                                f"walk stands at {fixed.value} {site}")
            if len(locked) != 1:
                problems.append(f"step {n}: moves with both ends locked")
            if np.abs(model.wrap_angle(st.q_path[0] - q)).max() > 1e-9:
                problems.append(f"step {n}: does not start at the current joints")
            f = Foothold(fixed, site)
            p = cloud2world(f)
            for e in st.edge_ids.tolist():
                boxes = p.apply(roadmap.grid.boxes_from_words(roadmap.words[e]))
                if room.is_solid(boxes).any():
                    problems.append(f"step {n}: edge {e} sweeps solid room boxes")
                if roadmap.self_collides is not None and roadmap.self_collides[e]:
                    problems.append(f"step {n}: edge {e} self-collides")
            if room.is_solid(st.cloud).any():
                problems.append(f"step {n}: the move's cloud meets solid room boxes "
                                f"{st.cloud[room.is_solid(st.cloud)][:3].tolist()}")
            q = st.q_path[-1]
        elif isinstance(st, LockStep):
            if st.connector is not fixed.other or st.connector in locked:
                problems.append(f"step {n}: locks {st.connector.value}, not the free end")
            if not room.is_site(st.site):
                problems.append(f"step {n}: {st.site} is not a site of the room")
            frame = connector2world(Foothold(fixed, site), q, conn, FREE_CONNECTOR[fixed])[0]
            target = site2world(st.site)
            pos = float(np.linalg.norm(frame[:3, 3] - target[:3, 3]))
            rel = frame[:3, :3].T @ target[:3, :3]
            ang = math.acos(max(-1.0, min(1.0, (float(np.trace(rel)) - 1) / 2)))
            if pos > POSITION_TOLERANCE or ang > ANGLE_TOLERANCE:
                problems.append(f"step {n}: lock {st.connector.value} on {st.site}: "
                                f"{pos * 1000:.2f} mm, {ang:.4f} rad from the site frame")
            locked[st.connector] = st.site
        else:
            if st.connector not in locked or len(locked) != 2:
                problems.append(f"step {n}: unlocks {st.connector.value} while the other end "
                                f"is not locked")
                continue
            del locked[st.connector]
            fixed = st.connector.other
            site = locked[fixed]
    return problems


# --- Running the program in the room ------------------------------------------------------


def shell_boxes(room: Room) -> IntArray:
    """The boxes just outside the room (every box at Chebyshev distance 1), shape (B, 3):
    a swept solid that leaves the room enters one of them."""
    nx, ny, nz = room.shape
    g = np.stack(np.meshgrid(np.arange(-1, nx + 1), np.arange(-1, ny + 1),
                             np.arange(-1, nz + 1), indexing="ij"), axis=-1).reshape(-1, 3)
    return g[~room.contains(g)]


def walk_occupancy(room: Room, result: WalkResult) -> IntArray:
    """The room's solid boxes and its shell (:func:`shell_boxes`) in the program frame,
    shape (M, 3): the occupancy to run :attr:`WalkResult.program` with."""
    if result.program2world is None:
        raise ValueError("result: expected a found walk")
    world = np.concatenate([room.solid_boxes(), shell_boxes(room)])
    return result.program2world.apply_inverse(world)


def run_walk_program(room: Room, result: WalkResult, connection: Connection | str,
                     cloud_settings: CloudSettings = DEFAULT_CLOUD) -> tuple[Any, list[str]]:
    """Run the walk's program with :func:`roombots.programs.runner.run_program` in the room
    (:func:`walk_occupancy`, from the start joints) and check it: no issue, no collision,
    and every lock of the walk within the docking tolerances of its site (the free connector
    at the lock's time, through the runner's root frame and :attr:`WalkResult.program2world`).
    Returns (the run's result, the problems found)."""
    from roombots.programs.instructions import parse_program
    from roombots.programs.plates import chain_kinematics
    from roombots.programs.runner import ProgramSettings, run_program

    if result.start is None or result.program2world is None:
        raise ValueError("result: expected a found walk")
    program = parse_program(result.program)
    settings = ProgramSettings(cloud=cloud_settings)
    q0 = result.q_start_rad if result.q_start_rad is not None else result.start.q_rad
    run = run_program(program, connection, settings, walk_occupancy(room, result), q0)
    problems = [f"line {i.line}: {i.kind}: {i.message}" for i in run.issues]
    problems += [f"line {m.line}: move not free" for m in run.moves if m.free is not True]
    locks = [e for e in run.locks if e.locked]
    if result.start.fixed is Fixed.C3X:
        locks = locks[1:]  # the prefix `lock 1 C3X`
    planned = [s for s in result.steps if isinstance(s, LockStep)]
    if len(locks) != len(planned):
        problems.append(f"the run locks {len(locks)} times, the walk {len(planned)}")
    p2w = result.program2world.matrix()
    for ev, st in zip(locks, planned, strict=False):
        k = round(ev.time_s / cloud_settings.motion.dt)
        q = run.q[min(k, len(run.q) - 1)]
        before = [m for m in run.moves if m.t_start <= ev.time_s + 1e-9]
        root2world = before[-1].root2world if before else np.eye(4)
        backward = bool(before[-1].root.backward) if before else False
        kin = chain_kinematics(q[None], connection, backward)
        idx = model.END_CONNECTOR_INDEX if ev.module == 1 else model.ROOT_CONNECTOR_INDEX
        c = np.eye(4)
        c[:3, :3] = kin.connector2root[0, idx]
        c[:3, 3] = kin.connector_positions_root[0, idx]
        frame = p2w @ root2world @ c
        target = site2world(st.site)
        pos = float(np.linalg.norm(frame[:3, 3] - target[:3, 3]))
        cosang = float(frame[:3, 0] @ target[:3, 0])
        ang = math.acos(max(-1.0, min(1.0, cosang)))
        if pos > POSITION_TOLERANCE or ang > ANGLE_TOLERANCE:
            problems.append(f"line {ev.line}: lock {ev.connector} {pos * 1000:.2f} mm, "
                            f"{ang:.4f} rad from site {st.site}")
    return run, problems


# --- The JSON view ---------------------------------------------------------------------------


def _joints(q_rad: FloatArray, units: str) -> list[Any]:
    q = model.move_from_rad(q_rad) if units == "move" else np.asarray(q_rad)
    out: list[Any] = (np.round(np.asarray(q, dtype=np.float64), 12) + 0.0).tolist()
    return out


def walk_view(result: WalkResult, units: str = "move") -> dict[str, Any]:
    """The one JSON view of a walk result (``POST /v1/walk`` answers it, ``roombots walk
    --json`` prints it); joint vectors in ``units`` (``move`` or ``rad``)."""
    if units not in ("move", "rad"):
        raise ValueError(f"units: expected 'move' or 'rad', got {units!r}")
    steps: list[dict[str, Any]] = []
    for s in result.steps:
        if isinstance(s, MoveStep):
            path = (np.round(s.q_move, 12) + 0.0).tolist() if units == "move" else _joints(
                s.q_path, units)
            steps.append({"kind": "move", "fixed": s.fixed.value, "site": list(s.site),
                          "path": path, "cloud": s.cloud.tolist(),
                          "duration_s": float(s.duration_s), "approach": s.approach})
        elif isinstance(s, LockStep):
            steps.append({"kind": "lock", "connector": s.connector.value,
                          "site": list(s.site)})
        else:
            steps.append({"kind": "unlock", "connector": s.connector.value})
    return {
        "status": result.status.value,
        "reason": result.reason,
        "steps": steps,
        "program": result.program,
        "duration_s": float(result.duration_s),
        "cost_s": float(result.cost_s) if math.isfinite(result.cost_s) else None,
        "locks": result.n_locks,
        "unlocks": result.n_unlocks,
        "footholds_expanded": int(result.footholds_expanded),
        "footholds_prepared": int(result.footholds_prepared),
        "clouds_checked": int(result.clouds_checked),
        "elapsed_ms": float(result.elapsed_ms),
        "optimal": bool(result.optimal),
        "verified": bool(result.verified),
        "final_q": None if result.final_q_rad is None else _joints(result.final_q_rad, units),
        "program_frame": None if result.program2world is None else {
            "rotation": result.program2world.rotation.tolist(),
            "shift": list(result.program2world.shift)},
        "units": units,
    }
