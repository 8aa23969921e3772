"""Walking a room: locomotion plans of moves, locks and unlocks over sites (issue 14).

A metamodule stands on a **foothold** (one end locked on a site, :mod:`roombots.room.footholds`)
at a milestone. A walk is a sequence of steps:

- ``move``: a collision-free path in the roadmap of the current foothold (the room mapped into
  the foothold's cloud frame, :func:`roombots.room.occupancy.foothold_occupancy`), ending, when
  a lock follows, with the free end's connector frame equal to a site frame; the last move
  before a lock is the docking approach of report 2.3 (``moveVC`` / ``movebwVC``: the rule of
  2.4, direct under 0.05 rad of docking angle, else the virtual connector), checked in the room
  too;
- ``lock``: the free end connector locks on the site it is on (any of its four rolls);
- ``unlock``: the fixed end unlocks while the other end is locked: the fixed end swaps, the new
  foothold is (the other connector, that site), the joints unchanged.

Cost = total time: each move under the motion law (the roadmap's edge durations) plus
``model.LOCK_S`` per lock and per unlock.

**Search** (:mod:`roombots.room.walk_search`). A* over states (foothold, arrival milestone).
Expanding a state runs *one* multi-goal Dijkstra (a compiled kernel) in the local roadmap
(edges masked by one pass of the foothold's occupancy over every edge cloud, once per
foothold) to every milestone; each reachable **docking milestone** (its free connector frame
on a site of the room, precomputed per roadmap as integer site keys in the cloud frame and
placed per foothold by the foothold's :class:`~roombots.room.placement.Placement`) gives a
successor: lock there, unlock the fixed end, stand on the new foothold at the same joints.
What does not depend on the goal is cached per room across queries (each foothold's mask,
valid and docking milestones; each (foothold, milestone)'s docking distances); extra solid
boxes for one query (``plan_walk(..., extra_solid=...)``: other robots, reservations) reuse
the base room's caches wherever a foothold's grid does not reach them.

**Bounds** (:mod:`roombots.room.walk_tables`): the largest of a relaxed foothold graph's
reversed Dijkstra (per room, cached) and a lock-and-travel bound from the distance of the
fixed connector to the goal site. Both are lower bounds (admissible; their maximum is not
consistent, so closed states are reopened). **Phases**: optimal A* for
``WalkSettings.phase_expansions[0]`` states (200; :data:`FAST_WALK`: 50), then weighted
A* (``g + 3h``: within 3x the least cost; 300 states) and ``g + 8h``, each phase going on
from where the one before stopped (its open states re-keyed: ARA*'s reuse), to the limits
(``max_expansions``, ``max_ms``: ``limit_reached``, never ``no_path``, when they stop it;
``max_cost_s``: only walks cheaper than it, ``cost_limit`` when there is none).
``optimal`` is true only when the first phase decided; a ``no_path`` from any phase is a
proof. The approach segments of the docking moves replace the last edge of those moves
after the search
(:mod:`roombots.room.walk_build`; ``duration_s`` is the executed time, ``cost_s`` the search
cost of the walk).

Every step is re-verified in the room before the result is returned
(:func:`~roombots.room.walk_program.verify_walk`):
each move's clouds mapped into room boxes vs the solid boxes (everything outside the room is
solid), each lock's connector frame vs its site frame within the docking tolerances (3 mm,
0.05 rad), each unlock only while the other end is locked.

**Program** (:mod:`roombots.room.walk_program`). The walk as a program of the instruction
language (:attr:`WalkResult.program`), runnable by :func:`roombots.programs.runner.run_program`
from the start joints with the room's solid boxes (and a shell of boxes around the room) as
its occupancy in the program frame: the start root frame (:func:`walk_occupancy`). The runner
always starts rooted at C0X: a walk that starts held at C3X begins with ``lock 1 C3X`` /
``unlock 0 C0X`` (no-ops for the robot, which is already held at C3X; they make the runner's
root C3X in the same frame).

This module is the planner's entry point (:func:`plan_walk`) and re-exports the public names
of its parts: :mod:`~roombots.room.walk_types` (values), :mod:`~roombots.room.walk_tables`,
:mod:`~roombots.room.walk_search`, :mod:`~roombots.room.walk_build`,
:mod:`~roombots.room.walk_program`.
"""


from __future__ import annotations

import math
import time
from collections.abc import Iterable
from typing import Any

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.clouds.api import DEFAULT_CLOUD, CloudSettings
from roombots.planning.lookup import default_index
from roombots.planning.roadmap import Roadmap
from roombots.room.footholds import (
    Fixed,
    Foothold,
    cloud_q,
)
from roombots.room.room import Room
from roombots.room.walk_build import BuildPaused, _build
from roombots.room.walk_program import (
    run_walk_program,
    shell_boxes,
    verify_walk,
    walk_occupancy,
    walk_view,
)
from roombots.room.walk_search import (
    DIJKSTRA_CACHE,
    FOOTHOLD_CACHE,
    State,
    _astar,
    _result,
    _Search,
    _with_extra_solid,
    clear_room_caches,
    extra_solid_mask,
)
from roombots.room.walk_tables import (
    _site_position,
    frame_site_keys,
    heuristic_many,
    prepare_room,
    tables,
    walk_heuristic,
)
from roombots.room.walk_types import (
    ANGLE_TOLERANCE,
    DEFAULT_WALK,
    FAST_WALK,
    FREE_CONNECTOR,
    POSITION_TOLERANCE,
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


def plan_walk(
    room: Room,
    start: WalkStart,
    goal: WalkGoal,
    roadmap: Roadmap,
    settings: WalkSettings = DEFAULT_WALK,
    cloud_settings: CloudSettings = DEFAULT_CLOUD,
    extra_solid: npt.ArrayLike | Iterable[int] | None = None,
) -> WalkResult:
    """The cheapest walk (total time) from ``start`` to ``goal`` in ``room`` over the
    roadmap of one connection type (see the module docstring).

    ``cloud_settings`` are the database's (the approach clouds are computed with them).
    ``extra_solid``: boxes solid *as well* for this query (other robots, reservations,
    plates), as flat room keys ``(k*ny + j)*nx + i`` (K,) or boxes (K, 3): the same answer
    as planning in the room with those boxes solid (a site whose free box they take is no
    site then), but the base room's cached tables (its relaxed foothold graph) serve it.
    Returns a :class:`WalkResult`; raises ``ValueError`` only for malformed arguments.
    The same query in slices of time: :class:`WalkQuery`."""
    out = WalkQuery(room, start, goal, roadmap, settings, cloud_settings, extra_solid).run()
    assert out is not None
    return out


class WalkQuery:
    """One walk query that runs in **slices** of time: :meth:`run` with ``slice_ms`` plans
    for at most that long and returns ``None`` when the slice ends before the query is
    decided; the next :meth:`run` goes on where it stopped (the same search: its open and
    expanded states, its phase, what it prepared), so a supervisor can answer every request
    within a bound and plan a long walk over several requests. ``settings.max_ms`` and
    ``max_expansions`` bound the whole query, over all its slices (then
    ``limit_reached``). :meth:`run` without ``slice_ms`` is :func:`plan_walk`: one slice to
    the end. The answer, once decided, is kept (:attr:`result`) and the search state
    dropped. Not thread-safe: one :meth:`run` at a time."""

    def __init__(self, room: Room, start: WalkStart, goal: WalkGoal, roadmap: Roadmap,
                 settings: WalkSettings = DEFAULT_WALK,
                 cloud_settings: CloudSettings = DEFAULT_CLOUD,
                 extra_solid: npt.ArrayLike | Iterable[int] | None = None) -> None:
        t0 = time.perf_counter()
        self.settings = settings
        self.cloud_settings = cloud_settings
        self.start = start
        self.goal = goal
        self.result: WalkResult | None = None
        """The answer once decided, else ``None``."""
        self.slices = 0
        """How many :meth:`run` calls planned so far."""
        self.expanded = 0
        """States expanded so far (all slices)."""
        self._phase = 0
        self._phase_expanded = 0
        self._frontier: Any = None
        self._search: _Search | None = None
        self._decided: tuple[Any, float] | None = None  # the search's walk, to build
        self._s0: State | None = None
        self._h0 = 0.0
        self.result = self._setup(room, start, goal, roadmap, settings, extra_solid, t0)
        self._spent_s = time.perf_counter() - t0
        """Wall time planned so far (s), the set-up included."""

    @property
    def elapsed_ms(self) -> float:
        """Wall time this query has planned (ms, over all its slices)."""
        return self._spent_s * 1e3

    def _setup(self, room: Room, start: WalkStart, goal: WalkGoal, roadmap: Roadmap,
               settings: WalkSettings, extra_solid: npt.ArrayLike | Iterable[int] | None,
               t0: float) -> WalkResult | None:
        if not isinstance(room, Room):
            raise ValueError(f"room: expected a Room, got {type(room).__name__}")
        base = room
        room, removed = _with_extra_solid(base, extra_solid)
        if not room.is_site(start.site):
            try:
                Foothold.on(room, start.fixed, start.site)
                reason = "start.site: not a site of the room"
            except ValueError as exc:
                reason = str(exc).replace("site:", "start.site:", 1)
            return _result(WalkStatus.INVALID_START, t0, reason, start=start)
        if not room.is_site(goal.site):
            try:
                Foothold.on(room, Fixed.C0X, (*goal.site[:6], 0))
                reason = "goal.site: not a site of the room"
            except ValueError as exc:
                reason = str(exc).replace("site:", "goal.site:", 1)
            return _result(WalkStatus.INVALID_GOAL, t0, reason, start=start)
        index = default_index(roadmap)
        f0 = start.foothold
        row0 = index.row_of_q(cloud_q(f0, start.q_rad))
        if row0 is None:
            return _result(WalkStatus.INVALID_START, t0, f"start.q: the joint vector "
                           f"{np.round(model.move_from_rad(start.q_rad), 6).tolist()} (move) "
                           f"is not a milestone", start=start)
        goal_rows: dict[Fixed, int] = {}
        if goal.q_rad is not None:
            for fixed in (Fixed.C0X, Fixed.C3X):
                r = index.row_of_q(cloud_q(fixed, goal.q_rad))
                if r is None:
                    return _result(WalkStatus.INVALID_GOAL, t0, f"goal.q: the joint vector "
                                   f"{np.round(model.move_from_rad(goal.q_rad), 6).tolist()}"
                                   f" (move) is not a milestone", start=start)
                goal_rows[fixed] = r
        search = _Search(room, roadmap, goal, goal_rows, base, removed)
        t = search.t
        fd0 = search.prepare(f0)
        if not fd0.valid[row0]:
            boxes = fd0.placement.apply(roadmap.element_boxes[row0])
            bad = boxes[room.is_solid(boxes)]
            return _result(WalkStatus.INVALID_START, t0, f"start.q: the start pose meets "
                           f"solid room boxes {bad.tolist()}", 1, 1, search.clouds_checked,
                           start)
        h0 = max(walk_heuristic(_site_position(f0.site), search.free_position(f0, int(row0)),
                                search.goal_pos, t.reach, t.min_duration, t.end_speed, True),
                 float(search.graph_h[search.graph.fid(f0)]) - t.min_duration)
        if not math.isfinite(h0):
            return _result(WalkStatus.NO_PATH, t0, "no walk reaches the goal: no chain of "
                           "footholds joins the start to the goal site, even ignoring "
                           "collisions", 0, 1, search.clouds_checked, start)
        if h0 >= settings.max_cost_s:
            return _result(WalkStatus.COST_LIMIT, t0, f"{self._cap_reason()}: the lower "
                           f"bound from the start is {h0:.1f} s", 0, 1,
                           search.clouds_checked, start)
        self._search = search
        self._s0 = (f0.fixed.value, f0.site, int(row0))
        self._h0 = h0
        return None

    def _cap_reason(self) -> str:
        return (f"no walk costs less than max_cost_s={self.settings.max_cost_s:g} s (a "
                f"costlier one may exist)")

    def run(self, slice_ms: float | None = None) -> WalkResult | None:
        """Plan for at most ``slice_ms`` (ms; ``None``: to the end of the query's own
        budget): the :class:`WalkResult` once decided (the same one on every later call),
        ``None`` when this slice ended first (call again to go on)."""
        if slice_ms is not None and not (math.isfinite(slice_ms) and slice_ms > 0):
            raise ValueError(f"slice_ms: expected a finite number > 0 or None, got "
                             f"{slice_ms!r}")
        if self.result is not None:
            return self.result
        search, s0 = self._search, self._s0
        assert search is not None and s0 is not None
        settings = self.settings
        t_run = time.perf_counter()
        t0 = t_run - self._spent_s  # the query's clock: elapsed_ms counts every slice
        deadline = t0 + settings.max_ms / 1e3
        stop = deadline if slice_ms is None else min(deadline, t_run + slice_ms / 1e3)
        budget = settings.max_expansions
        self.slices += 1
        if self._decided is not None:  # the search has its walk: go on building it
            return self._end(search, *self._decided, t0, None if slice_ms is None else stop)
        out = None
        weight = settings.weights[0]
        while True:
            n = self._phase
            weight = settings.weights[n]
            last = n == len(settings.weights) - 1
            cap = budget if last else min(self.expanded + settings.phase_expansions[n]
                                          - self._phase_expanded, budget)
            resume = (self._frontier if settings.resume_phases or self._phase_expanded
                      else None)
            out = _astar(search, s0, self._h0, weight, cap - self.expanded, stop,
                         settings.max_cost_s, resume)
            self._frontier = out.frontier
            self.expanded += out.expanded
            self._phase_expanded += out.expanded
            now = time.perf_counter()
            if not out.limited or now > deadline or self.expanded >= budget:
                break
            if self.expanded < cap:  # stopped by the slice, not by the phase's budget
                self._spent_s = now - t0
                return None
            if last:
                break
            self._phase += 1
            self._phase_expanded = 0
        self._frontier = None
        return self._end(search, out, weight, t0, None if slice_ms is None else stop)

    def _end(self, search: _Search, out: Any, weight: float, t0: float,
             stop: float | None) -> WalkResult | None:
        """The search decided: its result (a found walk built, or ``None`` when the slice
        ended before its approaches were planned: the next slice goes on building)."""
        try:
            self.result = self._finish(search, out, weight, t0, stop)
        except BuildPaused:
            self._decided = (out, weight)
            self._spent_s = time.perf_counter() - t0
            return None
        self._search = None
        self._decided = None
        self._spent_s = time.perf_counter() - t0
        return self.result

    def _finish(self, search: _Search, out: Any, weight: float, t0: float,
                stop: float | None = None) -> WalkResult:
        settings = self.settings
        expanded = self.expanded
        prepared = len(search.cache)
        capped = math.isfinite(settings.max_cost_s)
        if out.limited or out.record is None:
            status = (WalkStatus.LIMIT_REACHED if out.limited else WalkStatus.COST_LIMIT
                      if capped else WalkStatus.NO_PATH)
            reason = (f"stopped after {expanded} states and "
                      f"{(time.perf_counter() - t0) * 1e3:.0f} ms (max_expansions="
                      f"{settings.max_expansions}, max_ms={settings.max_ms:g})"
                      if out.limited else self._cap_reason() if capped else
                      "no walk reaches the goal")
            return _result(status, t0, reason, expanded, prepared, search.clouds_checked,
                           self.start)
        return _build(search, self.start, self.goal, out.record, out.cost, out.parent,
                      settings, self.cloud_settings, t0, expanded, weight == 1.0, stop)


__all__ = [
    "ANGLE_TOLERANCE",
    "DEFAULT_WALK",
    "DIJKSTRA_CACHE",
    "FAST_WALK",
    "FOOTHOLD_CACHE",
    "FREE_CONNECTOR",
    "POSITION_TOLERANCE",
    "LockStep",
    "MoveStep",
    "UnlockStep",
    "WalkGoal",
    "WalkQuery",
    "WalkResult",
    "WalkSettings",
    "WalkStart",
    "WalkStatus",
    "WalkStep",
    "clear_room_caches",
    "extra_solid_mask",
    "frame_site_keys",
    "heuristic_many",
    "plan_walk",
    "prepare_room",
    "run_walk_program",
    "shell_boxes",
    "tables",
    "verify_walk",
    "walk_heuristic",
    "walk_occupancy",
    "walk_view",
]
