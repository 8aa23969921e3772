"""A walk search's answer made into steps and a program (:mod:`roombots.room.walk`): the
moves of each foothold, their docking approaches of report 2.3 (checked in the room), the
locks and unlocks, the program text, then :func:`~roombots.room.walk_program.verify_walk`."""

from __future__ import annotations

import time
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.clouds.api import CloudSettings, compute_clouds
from roombots.model.constants import Connection, FloatArray, IntArray
from roombots.programs.docking import (
    DEFAULT_DOCKING,
    ApproachMethod,
    ApproachStatus,
    Chain,
    Goal,
    docking_angle,
    plan_approach,
)
from roombots.room.footholds import (
    Fixed,
    Foothold,
    Site,
    c3x_root2world,
    site_placement,
)
from roombots.room.placement import Placement
from roombots.room.walk_program import (
    verify_walk,
)
from roombots.room.walk_search import (
    FIXED_OF,
    State,
    _Search,
)
from roombots.room.walk_types import (
    _MODULE_OF,
    LockStep,
    MoveStep,
    UnlockStep,
    WalkGoal,
    WalkResult,
    WalkSettings,
    WalkStart,
    WalkStatus,
    WalkStep,
)

# --- Turning the search into steps, a program, and checking it ---------------------------


_APPROACH_CACHE: dict[tuple[Any, ...], tuple[str, FloatArray, list[Any]]] = {}
_APPROACH_CACHE_MAX: Final = 4096


APPROACH_MARGIN_S: Final = 0.012
"""A build with a deadline plans a docking approach only with this much time left (s): a
direct one takes ~3 ms, a virtual-connector one 10 ms (p50) to 50 ms."""


class BuildPaused(Exception):
    """:func:`_build` reached its deadline before an approach not planned yet: nothing is
    lost (the approaches planned so far are cached); build again to go on."""


def _approach_known(conn: Connection, backward: bool, a_move: IntArray, b_move: IntArray,
                    cloud_settings: CloudSettings) -> bool:
    return (conn, backward, tuple(a_move.tolist()), tuple(b_move.tolist()),
            cloud_settings) in _APPROACH_CACHE


def clear_approach_cache() -> None:
    """Forget the docking approaches planned so far (benchmarks that start cold)."""
    _APPROACH_CACHE.clear()


def _approach(conn: Connection, backward: bool, a_move: IntArray, b_move: IntArray,
              cloud_settings: CloudSettings) -> tuple[str, FloatArray, list[Any]]:
    """The runner's ``moveVC`` / ``movebwVC`` from ``a`` to ``b`` (move units, forward
    order): (method used, waypoints (K, 6) rad with ``a`` first, clouds of the segments in
    the cloud frame of the foothold), or ("fallback", ...) when it cannot be planned.
    Computed exactly as the runner will (same inputs), cached."""
    key = (conn, backward, tuple(a_move.tolist()), tuple(b_move.tolist()),
           cloud_settings)
    hit = _APPROACH_CACHE.get(key)
    if hit is not None:
        return hit
    q0 = model.rad_from_move(a_move.astype(np.float64))
    qf = model.rad_from_move(b_move.astype(np.float64))
    chain = Chain(conn, backward)
    # The rule of 2.4 first, as plan_approach decides it (the direct move's docking angle onto
    # the final frame): under the threshold the runner goes direct, the roadmap's own edge.
    direct = docking_angle(np.stack([q0, qf]), chain.free_frames(qf)[0], chain,
                           DEFAULT_DOCKING, cloud_settings.motion)
    if direct.angle < DEFAULT_DOCKING.vc_threshold:
        out: tuple[str, FloatArray, list[Any]] = ("direct", np.stack([q0, qf]), [])
        _APPROACH_CACHE[key] = out
        return out
    plan = plan_approach(q0, Goal(q_final=qf), ApproachMethod.VC_RULE,
                         chain, DEFAULT_DOCKING, cloud_settings.motion, measure=False)
    if plan.status is not ApproachStatus.OK:
        out = ("fallback", plan.waypoints, [])
    else:
        wp = plan.waypoints
        cq = wp[:, ::-1].copy() if backward else wp
        clouds = compute_clouds(cq[:-1], cq[1:], conn, cloud_settings)
        out = (plan.used.value, wp, list(clouds))
    if len(_APPROACH_CACHE) >= _APPROACH_CACHE_MAX:
        _APPROACH_CACHE.clear()
    _APPROACH_CACHE[key] = out
    return out


def _fmt(v: float) -> str:
    return f"{v:g}" if v == round(v, 9) else repr(float(v))


def _move_line(keyword: str, q_move: npt.ArrayLike) -> str:
    return keyword + " " + " ".join(_fmt(float(v)) for v in np.asarray(q_move).tolist())


def _build(search: _Search, start: WalkStart, goal: WalkGoal,
           record: tuple[State, int, str], cost: float,
           parent: dict[State, tuple[State, int] | None], settings: WalkSettings,
           cloud_settings: CloudSettings, t0: float, expanded: int,
           optimal: bool, deadline: float | None = None) -> WalkResult:
    """The walk of the search's answer (``record``, ``parent``) as steps and a program,
    verified. ``deadline`` (``time.perf_counter()`` seconds): :class:`BuildPaused` when less
    than :data:`APPROACH_MARGIN_S` is left before a docking approach not planned yet, once
    this call has planned one (each planned one is cached: the next call goes on)."""
    rm, t, room = search.rm, search.t, search.room
    conn = rm.connection
    final_state, final_row, how = record
    # The chain of (state, docking row) segments from the start.
    segments: list[tuple[State, int, str]] = [(final_state, final_row, how)]
    s = final_state
    while parent[s] is not None:
        prev = parent[s]
        assert prev is not None
        segments.append((prev[0], prev[1], "swap"))
        s = prev[0]
    segments.reverse()
    # Joint vectors in move units, held (forward) order, exact integers.
    f0 = start.foothold
    row0 = segments[0][0][2]
    q_cur = np.rint(model.move_from_rad(start.q_rad)).astype(np.int64)
    if np.abs(model.rad_from_move(q_cur.astype(float)) - start.q_rad).max() > 1e-6:
        q_cur = t.move[row0] if f0.fixed is Fixed.C0X else t.move[row0][::-1].copy()
    q_start_move = q_cur.copy()
    steps: list[WalkStep] = []
    lines: list[str] = [
        f"# walk ({conn.value}): start {f0.fixed.value} on site "
        f"{' '.join(str(v) for v in f0.site)}; the program frame is the start root frame",
    ]
    if f0.fixed is Fixed.C3X:
        lines += ["# the robot is held at C3X: make the runner's root C3X (no-ops for it)",
                  "lock 1 C3X", "unlock 0 C0X"]
    duration = 0.0
    planned_here = False  # an approach planned by this call
    for state, row, kind in segments:
        fixed_name, site, m = state
        fixed = FIXED_OF[fixed_name]
        f = Foothold(fixed, site)
        fd = search.prepare(f)
        p = fd.placement
        if kind == "here":
            continue
        _, pred = search.local(fd, m)
        edges = search.edges_to(pred, m, row)
        lock_follows = kind in ("swap", "lock")
        backward = fixed is Fixed.C3X
        path = [q_cur.copy()]
        turns = model.wrap_angle(rm.q_rad[rm.dst[edges]] - rm.q_rad[rm.src[edges]])
        turns_move = np.rint(model.move_from_rad(turns)).astype(np.int64)
        for tm in turns_move:
            step = tm[::-1] if backward else tm
            path.append(path[-1] + step)
        q_path_move = np.array(path, dtype=np.float64)
        clouds: list[IntArray] = [p.apply(rm.grid.boxes_from_words(rm.words[e]))
                                  for e in edges.tolist()]
        dur = float(np.asarray(rm.duration)[edges].sum()) if len(edges) else 0.0
        approach = "none"
        move_lines = [_move_line("move", q) for q in q_path_move[1:]]
        if lock_follows and len(edges):
            approach = "direct_fallback"
            if settings.approach:
                a_move = np.rint(q_path_move[-2]).astype(np.int64)
                b_move = np.rint(q_path_move[-1]).astype(np.int64)
                known = _approach_known(conn, backward, a_move, b_move, cloud_settings)
                if deadline is not None and not known and planned_here and \
                        time.perf_counter() + APPROACH_MARGIN_S > deadline:
                    raise BuildPaused  # (one approach per build at least: it goes on)
                planned_here = planned_here or not known
                used, wp, acl = _approach(conn, backward, a_move, b_move, cloud_settings)
                search.clouds_checked += len(acl)
                if used == "direct":  # the rule goes direct: the roadmap's edge, checked
                    approach = used
                    b = q_path_move[-1]
                    move_lines[-1] = (_move_line("movebwVC", b[::-1]) if backward
                                      else _move_line("moveVC", b))
                elif used != "fallback":
                    boxes = [p.apply(c.boxes) for c in acl]
                    free = all(not room.is_solid(b).any() for b in boxes) and all(
                        c.self_collision is None for c in acl)
                    if free:
                        approach = used
                        clouds = clouds[:-1] + boxes
                        dur += sum(c.duration_s for c in acl) - float(
                            np.asarray(rm.duration)[edges[-1]])
                        mv = model.move_from_rad(wp[1:])
                        q_path_move = np.concatenate([q_path_move[:-1], mv])
                        q_path_move[-1] = np.rint(q_path_move[-1])
                        b = q_path_move[-1]
                        move_lines[-1] = (_move_line("movebwVC", b[::-1]) if backward
                                          else _move_line("moveVC", b))
        if len(edges):
            cloud = np.unique(np.concatenate(clouds), axis=0) if clouds else np.zeros(
                (0, 3), dtype=np.int64)
            q_path_rad = model.rad_from_move(q_path_move)
            steps.append(MoveStep(fixed, site, q_path_rad, q_path_move, cloud, dur,
                                  approach, edges))
            lines += move_lines
            duration += dur
        q_cur = np.rint(q_path_move[-1]).astype(np.int64)
        if lock_follows:
            fd_sites = {int(r): tuple(v) for r, v in zip(fd.dock_rows.tolist(),
                                                         fd.dock_sites.tolist(), strict=True)}
            new_site: Site = fd_sites[row]  # type: ignore[assignment]
            free_name = fixed.other
            steps.append(LockStep(free_name, new_site))
            lines.append(f"lock {_MODULE_OF[free_name]} {free_name.value}")
            duration += model.LOCK_S
            if kind == "swap":
                steps.append(UnlockStep(fixed))
                lines.append(f"unlock {_MODULE_OF[fixed]} {fixed.value}")
                duration += model.LOCK_S
    program2world = _program2world(start, conn)
    result = WalkResult(
        WalkStatus.FOUND, tuple(steps), "\n".join(lines) + "\n", duration, cost, expanded,
        len(search.cache), search.clouds_checked, 0.0, optimal, False, "", start,
        program2world, model.rad_from_move(q_cur.astype(np.float64)),
        model.rad_from_move(q_start_move.astype(np.float64)))
    if settings.verify:
        problems = verify_walk(room, result, rm)
        if problems:
            raise AssertionError("walk planner invariant broken: " + "; ".join(problems))
    return WalkResult(**{**result.__dict__, "verified": settings.verify,
                         "elapsed_ms": (time.perf_counter() - t0) * 1e3})


def _program2world(start: WalkStart, conn: Connection) -> Placement:
    """The program frame (the runner's world: the forward root frame at the start joints)
    placed in the room."""
    if start.fixed is Fixed.C0X:
        return site_placement(start.site)
    return Placement.from_matrix(c3x_root2world(start.site, start.q_rad, conn)[0], atol=1e-6)
