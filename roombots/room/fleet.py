"""Planning one metamodule around the others in a shared room (issue 15).

The walk planner of :mod:`roombots.room.walk` plans one metamodule in a room of solid boxes.
Here the room a robot plans in is the room **plus** every other robot's current boxes (the
four element boxes where it stands), every box reserved by another robot, and every lying
plate: all solid (:func:`with_solid`; a site whose free box is taken is no site then).

Outcome (:func:`propose`):

- ``found``: the walk, each step with the room boxes it sweeps (``boxes``, flat keys) and the
  robot after it (``after``: foothold, joints in move units, boxes);
- ``wait``: the walk goes through moving robots and no detour around them is worth it.
  Decided in two searches: first **around what does not move by itself** (plates, robots
  holding no reservation: ``no_path`` there is a proof, nothing the others do opens a walk);
  if that walk misses every moving robot (where it stands and what it has reserved) it is
  the answer (it avoids every extra box, so planning with them solid finds it as well);
  otherwise a second search with the moving robots solid too, for a walk cheaper than the
  first one plus ``FleetSettings.detour_s`` (``WalkSettings.max_cost_s``: the search stays
  near, even where a long detour exists; ``FleetSettings.detour_ms`` of search at most):
  found, the answer; else ``wait``, with ``waiting_for`` the moving robots the first walk
  meets;
- a goal site that is a site of the room but whose box another robot takes (stands in, or
  holds reserved) is never ``invalid_goal``: ``wait`` with ``waiting_for`` when every robot
  in the way holds a reservation (it is moving: ask again when it gives the box up),
  ``goal_occupied`` with ``waiting_for`` when a robot stands there holding none (it will
  not leave by itself); the robot's own boxes never block it (:func:`goal_blockers`);
- otherwise the walk planner's status of the first search (``no_path``,
  ``limit_reached``, ``invalid_start``, ``invalid_goal``) with its reason.

Pure: rooms, robots and reservations come in as values (:class:`FleetRobot`,
:class:`FleetReservation`, or the world database's snapshot rows, which have the same fields).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.clouds.api import DEFAULT_CLOUD, CloudSettings
from roombots.model.constants import Connection, IntArray
from roombots.planning.roadmap import Roadmap
from roombots.room.fleet_plans import FleetPlans
from roombots.room.footholds import Fixed, Foothold, check_site, element_boxes_world
from roombots.room.reservations import box_keys, boxes_of_keys
from roombots.room.room import Room
from roombots.room.walk import (
    FAST_WALK,
    LockStep,
    MoveStep,
    WalkGoal,
    WalkQuery,
    WalkResult,
    WalkSettings,
    WalkStart,
    WalkStatus,
    walk_view,
)


@dataclass(frozen=True)
class FleetSettings:
    """Parameters of planning in a shared room (defaults beside them)."""

    walk: WalkSettings = field(default_factory=lambda: WalkSettings(
        max_ms=5_000.0, phase_expansions=FAST_WALK.phase_expansions))
    """The walk planner's bounds for one request (its phases those of ``FAST_WALK``)."""
    decide_wait: bool = True
    """Tell ``wait`` from a detour (see the module docstring); ``False``: plan around the
    moving robots too, with no cost bound, and answer what that search says."""
    detour_s: float = 10.0
    """A walk around the moving robots is taken when it costs less than the walk through
    them plus this (s); else the robot waits for them."""
    detour_ms: float = 250.0
    """Time for the search of that detour (ms, within ``walk.max_ms``): not found by then,
    the robot waits (it asks again when they move; waiting is always safe)."""
    request_ms: float | None = None
    """Planning time one request may take (ms), with a :class:`FleetPlans` to keep what is
    not decided: the first search goes on at the robot's next request (status
    ``planning``, ask again after ``retry_after_ms``), the detour search has what is left
    of the request (else ``wait``). ``None``: each request plans to the end (at most
    ``walk.max_ms`` and ``detour_ms``)."""
    retry_after_ms: float = 50.0
    """When a ``planning`` robot should ask again (ms)."""
    min_slice_ms: float = 5.0
    """A bounded request plans at least this long (ms) in each search it runs, so that every
    request moves a long query on (the search expands at least one state, the build plans
    at least one approach), even when the request's time went on the rest."""

    def __post_init__(self) -> None:
        if self.request_ms is not None and not (
                isinstance(self.request_ms, int | float) and math.isfinite(self.request_ms)
                and self.request_ms > 0):
            raise ValueError(f"request_ms: expected a finite number > 0 or None, got "
                             f"{self.request_ms!r}")
        if not (math.isfinite(self.min_slice_ms) and self.min_slice_ms > 0):
            raise ValueError(f"min_slice_ms: expected a finite number > 0, got "
                             f"{self.min_slice_ms!r}")
        if not (math.isfinite(self.retry_after_ms) and self.retry_after_ms >= 0):
            raise ValueError(f"retry_after_ms: expected a finite number >= 0, got "
                             f"{self.retry_after_ms!r}")
        if not (math.isfinite(self.detour_s) and self.detour_s >= 0):
            raise ValueError(f"detour_s: expected a finite number >= 0, got "
                             f"{self.detour_s!r}")
        if not (math.isfinite(self.detour_ms) and self.detour_ms > 0):
            raise ValueError(f"detour_ms: expected a finite number > 0, got "
                             f"{self.detour_ms!r}")


DEFAULT_FLEET = FleetSettings()


class RobotLike(Protocol):
    id: int
    connection: str
    fixed: str
    site: tuple[int, ...]
    q: tuple[float, ...]
    boxes: frozenset[int]


class ReservationLike(Protocol):
    robot: int
    boxes: frozenset[int]


@dataclass(frozen=True)
class FleetRobot:
    """A robot as :func:`propose` reads it (a :class:`RobotLike`): where it stands
    (``fixed`` end on ``site`` [7], joints ``q`` in move units) and its room boxes (flat
    keys); for scripts and tests (the world database's rows have the same fields)."""

    id: int
    connection: str
    fixed: str
    site: tuple[int, ...]
    q: tuple[float, ...]
    boxes: frozenset[int]
    state: str = "idle"


@dataclass(frozen=True)
class FleetReservation:
    """A reservation as :func:`propose` reads it (a :class:`ReservationLike`): the robot
    holding it and its room boxes (flat keys)."""

    robot: int
    boxes: frozenset[int]


def robot_boxes(fixed: Fixed | str, site: Sequence[int], q_move: npt.ArrayLike,
                connection: Connection | str) -> IntArray:
    """The room boxes of a robot's four elements standing at (fixed, site) with joints
    ``q_move`` (move units), shape (4, 3)."""
    f = Foothold(Fixed.parse(fixed), check_site(list(site)))  # type: ignore[arg-type]
    q = model.rad_from_move(np.asarray(q_move, dtype=np.float64).reshape(6))
    out: IntArray = element_boxes_world(f, q, connection)[0]
    return out


def with_solid(room: Room, keys: Iterable[int]) -> Room:
    """``room`` with the boxes of flat ``keys`` solid as well (sites unchanged: a box made
    solid here carries none, and a site whose free box is taken disappears)."""
    k = np.fromiter(keys, dtype=np.int64)
    if not len(k):
        return room
    solid = room.solid.copy()
    nx, ny, _ = room.shape
    solid[k % nx, (k // nx) % ny, k // (nx * ny)] = True
    return Room(room.shape, solid, room.site_carrying, room.name)


def parse_goal(goal: Mapping[str, Any], units: str = "move") -> WalkGoal:
    """A walk goal from its JSON object ``{site: [6 or 7 integers], fixed?: C0X|C3X, q?:
    [6]}`` (``q`` in ``units``)."""
    if not isinstance(goal, Mapping):
        raise ValueError(f"goal: expected an object {{site, fixed?, q?}}, got {goal!r}")
    unknown = sorted(set(goal) - {"site", "fixed", "q"})
    if unknown:
        raise ValueError(f"goal: unknown fields {unknown}")
    if "site" not in goal:
        raise ValueError("goal.site: expected 6 or 7 integers, got nothing")
    q = goal.get("q")
    q_rad = None
    if q is not None:
        arr = np.asarray(q, dtype=np.float64)
        if arr.shape != (6,):
            raise ValueError(f"goal.q: expected 6 numbers, got {q!r}")
        q_rad = model.rad_from_move(arr) if units == "move" else arr
    return WalkGoal(tuple(goal["site"]), goal.get("fixed"), q_rad)


def walk_steps(result: WalkResult, connection: Connection | str, shape: Sequence[int]
               ) -> tuple[dict[str, Any], ...]:
    """The steps of a found walk as JSON objects (the walk view's, move units), each with
    ``boxes`` (the flat keys it sweeps) and ``after`` (``{fixed, site, q, boxes}``)."""
    view = walk_view(result, "move")["steps"]
    assert result.start is not None
    fixed = result.start.fixed
    site: tuple[int, ...] = tuple(result.start.site)
    q = np.rint(model.move_from_rad(result.start.q_rad)).astype(np.float64)
    locked: dict[Fixed, tuple[int, ...]] = {fixed: site}
    out: list[dict[str, Any]] = []
    for st, v in zip(result.steps, view, strict=True):
        if isinstance(st, MoveStep):
            q = np.asarray(st.q_move[-1], dtype=np.float64)
            swept = sorted(box_keys(st.cloud, shape))
        elif isinstance(st, LockStep):
            locked[st.connector] = tuple(st.site)
            swept = []
        else:
            del locked[st.connector]
            fixed = st.connector.other
            site = locked[fixed]
            swept = []
        boxes = robot_boxes(fixed, site, q, connection)
        qv = (np.round(q, 12) + 0.0).tolist()
        out.append({**v, "boxes": swept, "after": {
            "fixed": fixed.value, "site": list(site), "q": qv,
            "boxes": sorted(box_keys(boxes, shape))}})
    return tuple(out)


@dataclass(frozen=True)
class FleetProposal:
    """What :func:`propose` decides (the world database's ``Proposal`` has the same
    fields)."""

    status: str
    steps: tuple[dict[str, Any], ...] = ()
    waiting_for: tuple[int, ...] = ()
    reason: str = ""
    extra: dict[str, Any] = field(default_factory=dict)


def _result_limit(budget_ms: float) -> WalkResult:
    """A detour search out of its budget over several queries."""
    return WalkResult(WalkStatus.LIMIT_REACHED, (), "", 0.0, math.inf, 0, 0, 0, budget_ms,
                      False, False, f"stopped after {budget_ms:g} ms")


def _still_holds(r: WalkResult, then: Any, now: frozenset[int], shape: Sequence[int]
                 ) -> bool:
    """Whether ``r``, decided around the static boxes ``then``, is the answer around
    ``now`` as well: a found walk that meets none of the boxes added since (one around
    fewer boxes is still a walk; it may no longer be the cheapest); any other status only
    for the very same boxes."""
    if not r.found:
        return bool(then == now)
    added = now - then
    return not added or all(added.isdisjoint(box_keys(st.cloud, shape))
                            for st in r.steps if isinstance(st, MoveStep))


def goal_blockers(room: Room, goal: WalkGoal, me: RobotLike, others: Sequence[RobotLike],
                  reserved: Mapping[int, frozenset[int]], plate_keys: Iterable[int]
                  ) -> tuple[list[int], list[int], bool] | None:
    """Who takes the box of ``goal``'s site (its free box, where the robot's root element
    would stand), if the site is one of ``room`` at all: (robots standing in it, robots
    holding it reserved, whether a lying plate is in it); ``None`` when the site is not a
    site of the bare room (a real ``invalid_goal``) or nothing takes its box. The robot
    ``me`` itself never counts."""
    if not room.is_site(goal.site):
        return None
    i, j, k = (int(v) for v in goal.site[:3])
    nx, ny, _ = room.shape
    key = (k * ny + j) * nx + i
    if key in set(me.boxes):
        return None
    standing = sorted(int(r.id) for r in others if r.id != me.id and key in r.boxes)
    holding = sorted(int(rid) for rid, keys in reserved.items() if rid != me.id and key in keys)
    on_plate = key in set(plate_keys)
    if not standing and not holding and not on_plate:
        return None
    return standing, holding, on_plate


def propose(room: Room, me: RobotLike, others: Sequence[RobotLike],
            reservations: Sequence[ReservationLike], plates: Iterable[frozenset[int]],
            goal: WalkGoal, roadmap: Roadmap, settings: FleetSettings = DEFAULT_FLEET,
            cloud_settings: CloudSettings = DEFAULT_CLOUD, plans: FleetPlans | None = None
            ) -> FleetProposal:
    """Plan ``me`` to ``goal`` around ``others`` (their current boxes), the others'
    ``reservations`` and the lying ``plates`` (see the module docstring); with ``plans``
    and ``settings.request_ms``, within that planning time (``planning`` when the first
    search needs more: it goes on at the next request, :mod:`roombots.room.fleet_plans`)."""
    t0 = time.perf_counter()
    current: set[int] = set()
    for r in others:
        if r.id != me.id:
            current.update(r.boxes)
    # Moving: robots holding a reservation, and robots waiting to move (they will, once
    # those they wait for have passed). Parked: the others (idle, nothing reserved): their
    # boxes stay solid, they will not leave by themselves.
    reserving = {v.robot for v in reservations}
    reserving |= {r.id for r in others if getattr(r, "state", "idle") == "waiting"}
    parked: set[int] = set()
    for r in others:
        if r.id != me.id and r.id not in reserving:
            parked.update(r.boxes)
    reserved: dict[int, frozenset[int]] = {}
    for v in reservations:
        if v.robot != me.id:
            reserved[v.robot] = reserved.get(v.robot, frozenset()) | v.boxes
    plate_keys: set[int] = set()
    for p in plates:
        plate_keys.update(p)
    res_keys: set[int] = set().union(*reserved.values()) if reserved else set()
    res_keys -= set(me.boxes)  # cannot happen when the invariant holds; never block oneself
    start = WalkStart(Fixed.parse(me.fixed), tuple(me.site),  # type: ignore[arg-type]
                      model.rad_from_move(np.asarray(me.q, dtype=np.float64)))
    extra: dict[str, Any] = {"plans": 0, "walk_ms": 0.0}

    def done(p: FleetProposal) -> FleetProposal:
        p.extra.update(planning_ms=(time.perf_counter() - t0) * 1e3)
        return p

    bounded = plans is not None and settings.request_ms is not None
    end = t0 + (settings.request_ms or 0.0) / 1e3

    def plan(solid: set[int], walk: WalkSettings) -> WalkResult | None:
        """A search to its end (``None``: bounded, and the request's time ran out while
        the walk found was being built; the approaches planned so far are cached)."""
        q = WalkQuery(room, start, goal, roadmap, walk, cloud_settings,
                      extra_solid=sorted(solid - set(me.boxes)))
        left = (end - time.perf_counter()) * 1e3
        r = q.run(max(left, settings.min_slice_ms) if bounded else None)
        extra["plans"] += 1
        extra["walk_ms"] += q.elapsed_ms
        if r is None:
            extra.update(slices=q.slices, expanded=q.expanded)
        return r

    goal_key = (tuple(goal.site), goal.fixed,
                None if goal.q_rad is None else tuple(np.asarray(goal.q_rad).tolist()))

    def run_kept(kind: str, solid: set[int], walk: WalkSettings, budget_ms: float | None,
                 keep: bool) -> tuple[WalkResult | None, WalkQuery | None]:
        """A search as a kept query (:class:`FleetPlans`): its answer, or ``None`` when this
        request's time ran out first (the query goes on at the robot's next request for the
        same walk). Kept by the robot, its start, goal and settings, not by the boxes
        around: when they have changed since the query started (robots parked, left or
        moved on) it goes on all the same (a cache of work: a grant is checked against the
        state anyway), and its answer serves only if it still holds (a walk that meets none
        of the boxes added since); otherwise a new query with the boxes of now and what is
        left of ``budget_ms`` (``None``: each query has ``walk.max_ms``). Decided, it is
        kept for the same inputs if ``keep``, else dropped; out of its budget
        (``limit_reached``) it is dropped."""
        assert plans is not None
        keys = frozenset(solid - set(me.boxes))
        key = (kind, me.id, start.fixed, tuple(start.site), tuple(me.q), goal_key, walk,
               cloud_settings, id(roadmap))
        prefix = "" if kind == "static" else f"{kind}_"

        def make(left_ms: float | None) -> Callable[[], WalkQuery]:
            w = walk if left_ms is None else replace(
                walk, max_ms=max(left_ms, settings.min_slice_ms))
            return lambda: WalkQuery(room, start, goal, roadmap, w, cloud_settings,
                                     extra_solid=sorted(keys))

        job = plans.job(key, room, make(budget_ms), keys)
        for _ in range(2):  # the kept one, then (if it no longer holds) a new one
            held = job.lock
            if not held.acquire(blocking=False):
                return None, job.query  # another request is planning it right now
            try:
                q = job.query
                r = q.result
                if r is None:
                    before = q.elapsed_ms
                    r = q.run(slice_ms=max((end - time.perf_counter()) * 1e3,
                                           settings.min_slice_ms))
                    job.spent_ms += q.elapsed_ms - before
                    extra["walk_ms"] += q.elapsed_ms - before
                extra["plans"] += 1
                extra.update({f"{prefix}slices": q.slices, f"{prefix}expanded": q.expanded,
                              f"{prefix}spent_ms": job.spent_ms})
                if r is None:
                    return None, q
                if job.tag == keys or _still_holds(r, job.tag, keys, room.shape):
                    if not keep or r.status is WalkStatus.LIMIT_REACHED:
                        plans.drop(key)
                    return r, q
                left = None if budget_ms is None else budget_ms - job.spent_ms
                if left is not None and left <= 0:
                    plans.drop(key)
                    return _result_limit(budget_ms or 0.0), None
                spent = job.spent_ms
                job = plans.replace(key, room, make(left), keys)  # decided for before
                job.spent_ms = spent
            finally:
                held.release()
        return None, job.query

    def planning(q: WalkQuery | None) -> FleetProposal:
        extra.update(retry_after_ms=settings.retry_after_ms)
        what = (f"the walk ({q.expanded} states, {q.elapsed_ms:.0f} ms over {q.slices} "
                f"request(s) so far" if q is not None else
                "the docking approaches of a walk around the moving robots (those planned "
                "so far are kept")
        return done(FleetProposal(
            "planning", (), (), f"still planning {what}, request_ms="
            f"{settings.request_ms:g}); stay where you are and ask again (the same goal) "
            f"after retry_after_ms={settings.retry_after_ms:g}", extra))

    def granted(r: WalkResult) -> FleetProposal:
        extra.update(duration_s=r.duration_s)
        return done(FleetProposal("found", walk_steps(r, roadmap.connection, room.shape), (),
                                  "", extra))

    # The goal's box taken by another robot or a plate: wait / goal_occupied, no search.
    taken = goal_blockers(room, goal, me, others, reserved, plate_keys)
    if taken is not None:
        standing, holding, on_plate = taken
        box = [int(v) for v in goal.site[:3]]
        parked_there = [rid for rid in standing if rid not in reserving]
        who = sorted(set(standing) | set(holding))
        if on_plate:
            return done(FleetProposal("invalid_goal", (), (), f"goal.site: its box {box} is "
                                      "taken by a lying plate", extra))
        if parked_there:
            return done(FleetProposal(
                "goal_occupied", (), tuple(who), f"goal.site: its box {box} is taken by "
                f"robot(s) {parked_there} standing there with no reservation (they will not "
                "leave by themselves: move them, or choose another goal)", extra))
        return done(FleetProposal("wait", (), tuple(who), f"goal.site: its box {box} is taken "
                                  f"by robot(s) {who} (standing there or reserved while they "
                                  "move); ask again when they give it up", extra))
    # 1. Around what does not move by itself: plates, robots holding no reservation.
    static = parked | plate_keys
    got, q0 = run_kept("static", static, settings.walk, None, True) if bounded else (
        plan(static, settings.walk), None)
    if got is None:
        return planning(q0)
    r0 = got
    if not r0.found:  # nothing the moving robots do opens a walk: the planner's answer
        return done(FleetProposal(r0.status.value, (), (), r0.reason, extra))
    moving = dict(reserved)  # the moving robots' reservations and boxes
    for r in others:
        if r.id != me.id and r.id in reserving:
            moving[r.id] = moving.get(r.id, frozenset()) | frozenset(r.boxes)
    swept: set[int] = set()
    for st in r0.steps:
        if isinstance(st, MoveStep):
            swept.update(box_keys(st.cloud, room.shape))
    swept -= set(me.boxes)
    meets = tuple(sorted(rid for rid, keys in moving.items() if keys & swept))
    if not meets:  # that walk is free of the moving robots too: the same answer as planning
        return granted(r0)  # with them solid (it avoids every extra box), one search less
    # 2. Around the moving robots as well, but only a detour worth it: cheaper than the
    #    walk through them plus ``detour_s``; else wait for them.
    cap = r0.cost_s + settings.detour_s
    detour_ms = min(settings.walk.max_ms, settings.detour_ms)
    if bounded and settings.decide_wait:
        got, q1 = run_kept("detour", static | current | res_keys,
                           replace(settings.walk, max_cost_s=cap), detour_ms, False)
        if got is None:
            return planning(q1)
    else:
        got = plan(static | current | res_keys,
                   replace(settings.walk, max_cost_s=cap, max_ms=detour_ms)
                   if settings.decide_wait else settings.walk)
        assert got is not None
    r1 = got
    if r1.found:
        return granted(r1)
    if not settings.decide_wait:
        return done(FleetProposal(r1.status.value, (), (), r1.reason, extra))
    limits = f"detour_ms={settings.detour_ms:g}" + (
        " over the robot's requests" if bounded else "")
    why = (f"no walk around them was found in {detour_ms:g} ms ({limits})"
           if r1.status == WalkStatus.LIMIT_REACHED else
           f"no walk around them costs less than {cap:.1f} s (the walk through them: "
           f"{r0.cost_s:.1f} s, plus detour_s={settings.detour_s:g} s)")
    return done(FleetProposal("wait", (), meets, f"the walk found ({r0.cost_s:.1f} s) passes "
                              f"through boxes of moving robots {list(meets)} (where they "
                              f"stand or have reserved); {why}", extra))


@dataclass
class RoomCache:
    """Rooms parsed from their JSON, kept per (name, version) (a few)."""

    size: int = 16
    _data: dict[tuple[str, int], Room] = field(default_factory=dict)

    def get(self, name: str, version: int, room_json: Mapping[str, Any]) -> Room:
        key = (name, version)
        hit = self._data.get(key)
        if hit is None:
            if len(self._data) >= self.size:
                self._data.pop(next(iter(self._data)))
            hit = Room.from_json(dict(room_json))
            self._data[key] = hit
        return hit


class SnapshotLike(Protocol):
    room: str
    room_json: dict[str, Any]
    version: int

    @property
    def robots(self) -> Sequence[Any]: ...

    @property
    def reservations(self) -> Sequence[Any]: ...

    def lying_plates(self) -> dict[int, frozenset[int]]: ...


def snapshot_planner(goal: WalkGoal, roadmaps: Callable[[str], Roadmap],
                     rooms: RoomCache, settings: FleetSettings = DEFAULT_FLEET,
                     cloud_settings: CloudSettings = DEFAULT_CLOUD,
                     plans: FleetPlans | None = None
                     ) -> Callable[[Any, Any], FleetProposal]:
    """A planner for ``db.world.World.request_walk``: (snapshot, robot) -> proposal."""

    def plan(snap: SnapshotLike, me: RobotLike) -> FleetProposal:
        room = rooms.get(snap.room, snap.version, snap.room_json)
        return propose(room, me, list(snap.robots), list(snap.reservations),
                       snap.lying_plates().values(), goal, roadmaps(me.connection), settings,
                       cloud_settings, plans)

    return plan


def keys_to_boxes(keys: Iterable[int], shape: Sequence[int]) -> list[list[int]]:
    """Flat keys as box triples (JSON)."""
    out: list[list[int]] = boxes_of_keys(keys, shape).tolist()
    return out


__all__ = [
    "DEFAULT_FLEET",
    "FleetProposal",
    "FleetSettings",
    "RoomCache",
    "goal_blockers",
    "keys_to_boxes",
    "parse_goal",
    "propose",
    "robot_boxes",
    "snapshot_planner",
    "walk_steps",
    "with_solid",
]
