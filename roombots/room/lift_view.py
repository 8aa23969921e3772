"""The JSON contract of a cooperative lift, shared by ``POST /v1/lifts`` and ``roombots lift``.

Request: ``{connection, units, room: {shape, solid, sites}, plate: {size: [lx, ly, t], at: [x,
y, z], roll?}, robots: [{fixed, site, q, connector?}, {...}], target: {lift: h, carry?: [dx,
dy], turn?: rad, allow_regrip?: bool} | {poses: [4x4, ...]} | {program: text}, clouds?: bool}``;
the answer is :func:`roombots.room.lift.lift_result_to_dict`. With ``allow_regrip: true`` a
task the robots' footholds cannot do is planned in legs with walks between them
(:func:`roombots.room.lift_regrip.plan_regrip_lift`; the answer is
:func:`regrip_result_to_dict`, ``regrip: true``); a task they can do is answered as without
it, with ``regrip: false``. Every field error is a ``ValueError`` naming it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from roombots import model
from roombots.clouds.api import DEFAULT_CLOUD, CloudSettings
from roombots.model.constants import Connection
from roombots.planning.roadmap import Roadmap
from roombots.programs.instructions import ProgramError
from roombots.room.footholds import Foothold
from roombots.room.lift import LiftRobot, LiftSettings, lift_result_to_dict, plan_lift
from roombots.room.lift_plate import LargePlate, check_pose
from roombots.room.lift_program import task_program
from roombots.room.lift_regrip import (
    DEFAULT_REGRIP,
    RegripResult,
    plan_regrip_lift,
)
from roombots.room.room import Room
from roombots.room.walk import walk_view

MAX_POSES = 64
"""Largest number of plate poses of a ``{poses}`` target."""


def _pose_program(poses: object, plate: LargePlate) -> str:
    if not isinstance(poses, list) or not 1 <= len(poses) <= MAX_POSES:
        raise ValueError(f"target.poses: expected 1..{MAX_POSES} 4x4 matrices, got "
                         f"{len(poses) if isinstance(poses, list) else type(poses).__name__}")
    lines = []
    prev = plate.rest2world()
    for i, p in enumerate(poses):
        t = check_pose(p, f"target.poses[{i}]")
        if abs(t[:3, 0] @ [0.0, 0.0, 1.0] - 1.0) > 1e-6:
            raise ValueError(f"target.poses[{i}]: expected the plate's normal (first column) "
                             f"to point up (a pose reachable by lift, carry and turn)")
        d = t[:3, 3] - prev[:3, 3]
        yaw = math.atan2(prev[0, 1] * t[1, 1] - prev[1, 1] * t[0, 1],
                         prev[0, 1] * t[0, 1] + prev[1, 1] * t[1, 1])
        if abs(d[2]) > 1e-12:
            lines.append(f"lift {d[2]:.12g}")
        if abs(d[0]) + abs(d[1]) > 1e-12:
            lines.append(f"carry {d[0]:.12g} {d[1]:.12g}")
        if abs(yaw) > 1e-12:
            lines.append(f"turn {math.degrees(yaw):.12g}")
        prev = t
    return "\n".join(lines) + "\n"


def _r(a: Any, digits: int = 9) -> Any:
    return (np.round(np.asarray(a, dtype=np.float64), digits) + 0.0).tolist()


def regrip_result_to_dict(result: RegripResult, units: str = "move",
                          include_clouds: bool = True) -> dict[str, object]:
    """The JSON view of a lift in legs: every leg (the single-lift view of
    :func:`roombots.room.lift.lift_result_to_dict` plus where the plate lay and the robots'
    footholds), every regrip between legs (per robot: the planned departure from its grip to a
    milestone, ``back``; the walk's view (:func:`roombots.room.walk.walk_view`: its steps);
    the end unlocked after it; the new foothold; the planned approach from the walk's last
    milestone to the pose above the next grip, ``approach``: servo samples, room cloud, and
    how far beyond the lift's approach height each went up along the normal), the largest
    constraint error over all legs and the program."""

    def q_out(q: Any) -> Any:
        q = np.asarray(q, dtype=np.float64)
        return _r(model.move_from_rad(q) if units == "move" else q)

    legs = []
    for leg in result.legs:
        view = lift_result_to_dict(leg.lift, units, include_clouds)
        view["plate"] = leg.plate.describe()
        view["robots"] = [{"fixed": r.foothold.fixed.value, "site": list(r.foothold.site),
                           "q": q_out(r.q), "connector": r.connector} for r in leg.robots]
        legs.append(view)
    regrips = []
    for k, walks in enumerate(result.regrips):
        regrips.append({"before_leg": k + 1 + (len(result.legs) - len(result.regrips)),
                        "robots": [{
                            "robot": w.robot,
                            "back": {"path": q_out(w.return_q),
                                     "cloud": np.asarray(w.return_cloud).tolist(),
                                     "retreat_m": w.retreats[0]},
                            "walk": walk_view(w.walk, units) if w.walk.steps else None,
                            "approach": {"path": q_out(w.approach_q),
                                         "cloud": np.asarray(w.approach_cloud).tolist(),
                                         "retreat_m": w.retreats[1]},
                            "unlock": None if w.unlock is None else w.unlock.value,
                            "foothold": {"fixed": w.foothold.fixed.value,
                                         "site": list(w.foothold.site)},
                            "q": q_out(w.q)} for w in walks]})
    finite = math.isfinite(result.max_position_error)
    return {
        "status": result.status.value,
        "reason": result.reason,
        "units": units,
        "regrip": True,
        "legs": legs,
        "regrips": regrips,
        "max_constraint_error": {
            "position_m": result.max_position_error if finite else None,
            "angle_rad": result.max_angle_error if finite else None},
        "program": result.program,
        "solve_time_s": result.solve_time_s,
    }


def plan_lift_json(body: dict[str, Any], cloud: CloudSettings = DEFAULT_CLOUD,
                   max_duration_s: float = 120.0,
                   roadmap: Callable[[Connection], Roadmap] | None = None
                   ) -> dict[str, object]:
    """Run a lift request (see the module docstring) and return its JSON view.
    ``roadmap``: gives the milestone roadmap of a connection (the walks of a regrip need
    it; without it a regrip is refused as ``out_of_reach``)."""
    units = body.get("units", "move")
    if units not in ("move", "rad"):
        raise ValueError(f"units: expected 'move' or 'rad', got {units!r}")
    conn = Connection.parse(body.get("connection", model.DEFAULT_CONNECTION.value))
    room = Room.from_json(body.get("room"))
    p = body.get("plate")
    if not isinstance(p, dict):
        raise ValueError("plate: expected an object {size, at, roll?, passive_roll?}")
    plate = LargePlate(tuple(p.get("size", (0.44, 0.22, 0.0016))), tuple(p.get("at", ())),
                       p.get("roll", 0), passive_roll=p.get("passive_roll", False))
    rs = body.get("robots")
    if not isinstance(rs, list) or len(rs) != 2:
        raise ValueError(f"robots: expected 2 robots, got "
                         f"{len(rs) if isinstance(rs, list) else type(rs).__name__}")
    robots = []
    for i, r in enumerate(rs):
        if not isinstance(r, dict):
            raise ValueError(f"robots[{i}]: expected an object {{fixed, site, q}}")
        try:
            foothold = Foothold.on(room, r.get("fixed", "C0X"), r.get("site"))
        except ValueError as exc:
            raise ValueError(f"robots[{i}].{exc}") from None
        q = np.asarray(r.get("q", [0.0] * 6), dtype=np.float64)
        if q.shape != (6,) or not np.isfinite(q).all() or np.abs(q).max() > 1e4:
            raise ValueError(f"robots[{i}].q: expected 6 finite joint values, got "
                             f"{np.asarray(r.get('q')).tolist()}")
        q_rad = model.rad_from_move(q) if units == "move" else q
        robots.append(LiftRobot(foothold, tuple(float(v) for v in q_rad), r.get("connector")))
    target = body.get("target")
    if not isinstance(target, dict):
        raise ValueError("target: expected {lift, carry?, turn?}, {poses} or {program}")
    regrip = bool(target.get("allow_regrip", False))
    if regrip and ("program" in target or "poses" in target):
        raise ValueError("target.allow_regrip: expected with {lift, carry?, turn?} only")
    options: dict[str, Any] = {}
    max_stances = target.get("max_stances")
    if max_stances is not None:
        if not regrip or isinstance(max_stances, bool) or not isinstance(max_stances, int) \
                or not 1 <= max_stances <= 64:
            raise ValueError(f"target.max_stances: expected 1..64 with allow_regrip: true, "
                             f"got {max_stances!r}")
        options["max_stances"] = max_stances
    carry_step = target.get("carry_step")
    if carry_step is not None:
        if not regrip or isinstance(carry_step, bool) or not isinstance(
                carry_step, int | float) or not 0 < carry_step <= 0.06:
            raise ValueError(f"target.carry_step: expected (0, 0.06] m with allow_regrip: "
                             f"true, got {carry_step!r}")
        options["carry_step"] = float(carry_step)
        options["max_carry_per_leg"] = max(DEFAULT_REGRIP.max_carry_per_leg, float(carry_step))
    walk_filter = target.get("walk_filter")
    if walk_filter is not None:
        if not regrip or not isinstance(walk_filter, bool):
            raise ValueError(f"target.walk_filter: expected true or false with allow_regrip: "
                             f"true, got {walk_filter!r}")
        options["walk_filter"] = walk_filter
    backtrack = target.get("backtrack")
    if backtrack is not None:
        if not regrip or isinstance(backtrack, bool) or not isinstance(backtrack, int) \
                or not 0 <= backtrack <= 16:
            raise ValueError(f"target.backtrack: expected 0..16 with allow_regrip: true, got "
                             f"{backtrack!r}")
        options["backtrack"] = backtrack
    h = carry = turn = None
    if "program" in target:
        program = str(target["program"])
    elif "poses" in target:
        program = _pose_program(target["poses"], plate)
    else:
        h = target.get("lift")
        if not isinstance(h, int | float) or not math.isfinite(h) or abs(h) > 10:
            raise ValueError(f"target.lift: expected a height in m (|h| <= 10), got {h!r}")
        carry = target.get("carry")
        turn = target.get("turn")
        program = task_program(float(h), None if carry is None else (float(carry[0]),
                                                                     float(carry[1])),
                               None if turn is None else float(turn))
    settings = LiftSettings(connection=conn, cloud=cloud, clouds=bool(body.get("clouds", True)),
                            max_duration_s=max_duration_s)
    try:
        result = plan_lift(room, plate, (robots[0], robots[1]), program, settings)
    except ProgramError as exc:
        raise ValueError(f"target.program: {exc}") from None
    if not regrip:
        return lift_result_to_dict(result, units)
    if result.ok:
        return {**lift_result_to_dict(result, units), "regrip": False}
    assert h is not None
    reg = plan_regrip_lift(
        room, plate, (robots[0], robots[1]), float(h),
        (0.0, 0.0) if carry is None else (float(carry[0]), float(carry[1])),
        0.0 if turn is None else float(turn),
        None if roadmap is None else roadmap(conn),
        replace(DEFAULT_REGRIP, lift=settings, **options))
    return regrip_result_to_dict(reg, units)
