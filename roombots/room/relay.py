"""The plate relay (report objective 3, issue 15): a plate carried across a room by a chain of
metamodules, each handing it on to the next. Pure: no I/O.

A **leg** is the hand-over of report 2.5 (:func:`roombots.programs.handover.handover_program`)
done by one metamodule standing on a floor site, held by C0X, at home (the I shape): it picks
the plate up where it lies (the ``pick`` spot of a :class:`LegVariant`, box units of its root
frame, like the ``plate`` instruction), carries it, puts it down at the ``put`` spot and goes
home. The next metamodule of the chain finds the plate at its own ``pick`` spot, and so on;
the last one puts it down at ``to``. So "hand-over" here is a put-down where the next one
reaches (not in the air).

- Each variant's program is synthesised once (IK, cloud kernel, verified by the program
  runner against the floor) and run once (:func:`~roombots.room.relay_legs.leg_template`,
  in :mod:`roombots.room.relay_legs`): its moves, their clouds
  (metamodule **and** held plate), the grab and the release, in the root frame. A robot on
  site ``s`` uses it through the whole-box placement ``root2world`` of its foothold
  (:func:`roombots.room.footholds.site_placement`), so every cloud maps box to box onto the
  room: exact clouds per step.
- The chain (:func:`plan_relay`): a search over plate spots (half-box coordinates), each
  leg an edge from a robot's pick spot to its put spot; fewest legs first, then fewest turns.
  An edge is only used if every cloud of the leg stays in the room, misses its solid boxes,
  every other robot's current boxes, the other lying plates and the other robots'
  reservations. Without a roadmap each robot relays once, at the roll it stands at; with one
  (``RelaySettings.turns``) a robot may turn on its own site between its legs (a walk of
  :func:`roombots.room.walk.plan_walk` to the same box with another roll, the plate and the
  others solid), so it can relay several times: both hand-overs turn the plate to the
  robot's left, and only a robot that turns between two of them moves it straight on.
- Outcome, a value (:class:`RelayPlan`): ``planned`` (the legs, each with its steps), or
  ``wait`` (a chain exists only through other robots' reservations: ``waiting_for``), or
  ``no_chain`` with ``why``: ``too_few_robots`` (no robot able to relay, or not enough of
  them to cover the distance), ``gap`` (the spots the robots reach do not join the plate to
  ``to``: the nearest reached spot and how far it is), ``collision`` (a chain exists but its
  clouds meet the room, a robot or a plate: which), or ``invalid`` (the request itself).

Steps are JSON objects the world database stores as a plan (``db.world``): ``kind`` ``move`` |
``grab`` | ``release``, the room ``boxes`` it sweeps (flat keys), ``after`` (the robot after
it: ``{fixed, site, q, boxes}``, its boxes the static cloud there, a held plate included) and,
for a grab or a release, ``plate`` (the plate's new state: ``carried`` or ``lying`` with its
boxes and pose) which the progress report applies in the same transaction.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.clouds.api import DEFAULT_CLOUD, CloudSettings
from roombots.model.constants import Connection, IntArray
from roombots.planning.roadmap import Roadmap
from roombots.programs.plates import plate_boxes, plate_on_floor
from roombots.room.fleet import walk_steps, with_solid
from roombots.room.footholds import Fixed, check_site, site_placement
from roombots.room.placement import Placement
from roombots.room.relay_legs import (
    DEFAULT_VARIANTS,
    LegTemplate,
    LegVariant,
    Spot,
    leg_template,
    synthesise_leg_template,
    template_from_json,
    template_key,
    template_store_source,
    template_to_json,
)
from roombots.room.reservations import box_keys
from roombots.room.room import Room
from roombots.room.walk import WalkGoal, WalkSettings, WalkStart, plan_walk


@dataclass(frozen=True)
class RelaySettings:
    """Parameters of the relay (defaults beside them)."""

    variants: tuple[LegVariant, ...] = DEFAULT_VARIANTS
    max_legs: int = 16
    """At most this many legs in a chain."""
    max_robots: int = 256
    """At most this many candidate robots are considered (checked before any work)."""
    turns: bool = True
    """With a roadmap, a robot may turn on its own site between two of its legs (a walk from
    its site to the same box with another roll, planned around the others and the plate), so
    it can do several legs: that is what makes a straight relay possible (docs/fleet.md)."""
    max_turn_plans: int = 8
    """Turn walks that fail before the search gives up on turning (each failure excludes that
    turn and searches again)."""
    turn_walk: WalkSettings = field(default_factory=lambda: WalkSettings(max_ms=5_000.0))
    """The walk planner's bounds for one turn."""
    max_states: int = 200_000
    """The chain search stops after expanding this many states (then: no chain found)."""
    plate_method: str = "vc"
    """The plate approach of the hand-over programs (``ProgramSettings.plate_method``)."""

    def __post_init__(self) -> None:
        if not self.variants:
            raise ValueError("variants: expected at least one leg variant, got none")
        if not 1 <= self.max_legs <= 256:
            raise ValueError(f"max_legs: expected 1..256, got {self.max_legs}")


DEFAULT_RELAY = RelaySettings()


class RobotLike(Protocol):
    """A robot of the room (``db.world.RobotRow`` has these fields): joints in move units,
    boxes as flat room keys."""

    @property
    def id(self) -> int: ...
    @property
    def connection(self) -> str: ...
    @property
    def fixed(self) -> str: ...
    @property
    def site(self) -> tuple[int, ...]: ...
    @property
    def q(self) -> tuple[float, ...]: ...
    @property
    def boxes(self) -> frozenset[int]: ...
    @property
    def state(self) -> str: ...


class ReservationLike(Protocol):
    @property
    def robot(self) -> int: ...
    @property
    def boxes(self) -> frozenset[int]: ...


# --- plate spots ----------------------------------------------------------------------------


def _skey(spot: Sequence[float]) -> tuple[int, int, int]:
    return (round(2 * spot[0]), round(2 * spot[1]), round(2 * spot[2]))


def check_spot(at: object, name: str = "to.at") -> Spot:
    """A plate spot ``[x, y, z]``: finite numbers, each a whole or half box."""
    arr = np.asarray(at, dtype=object)
    if arr.shape != (3,) or not all(isinstance(v, int | float) and not isinstance(v, bool)
                                    and math.isfinite(float(v)) for v in arr.tolist()):
        raise ValueError(f"{name}: expected 3 numbers [x, y, z] (box units), got {at!r}")
    v = [float(x) for x in arr.tolist()]
    if any(abs(x) > 1e6 for x in v):
        raise ValueError(f"{name}: expected boxes within 1e6 of the origin, got {at!r}")
    if any(abs(2 * x - round(2 * x)) > 1e-9 for x in v) or abs(v[2] - round(v[2])) > 1e-9:
        raise ValueError(f"{name}: expected whole or half boxes in x and y and a whole box in "
                         f"z, got {at!r}")
    return (v[0], v[1], v[2])


def spot_boxes(at: Spot, room: Room) -> IntArray:
    """The room boxes of a plate lying at ``at``, shape (P, 3)."""
    return plate_boxes(plate_on_floor(at))


def spot_from_boxes(boxes: npt.ArrayLike) -> Spot:
    """Where a plate lying flat lies, from its boxes (M, 3): one layer, a rectangle of 2 or 3
    boxes a side (a plate on a half box covers 2, on a whole box 3). ``ValueError`` else."""
    b = np.asarray(boxes, dtype=np.int64).reshape(-1, 3)
    if not len(b):
        raise ValueError("plate: expected the boxes of a lying plate, got none")
    lo, hi = b.min(axis=0), b.max(axis=0)
    span = hi - lo + 1
    if span[2] != 1 or not (2 <= span[0] <= 3 and 2 <= span[1] <= 3) or len(
            np.unique(b, axis=0)) != span[0] * span[1]:
        raise ValueError(f"plate: expected a flat plate's boxes (one layer, a 2..3 x 2..3 "
                         f"rectangle), got {len(b)} boxes spanning {span.tolist()}")
    x = (lo[0] + hi[0]) / 2
    y = (lo[1] + hi[1]) / 2
    spot = (float(x), float(y), float(lo[2]))
    if {tuple(r) for r in plate_boxes(plate_on_floor(spot)).tolist()} != {
            tuple(r) for r in b.tolist()}:
        raise ValueError(f"plate: its boxes are not those of a plate lying at {list(spot)}")
    return spot


# --- the chain --------------------------------------------------------------------------------


@dataclass(frozen=True)
class RelayLeg:
    """One metamodule's part: the plate from ``pick`` to ``put`` (room spots) by ``steps``."""

    robot: int
    variant: int
    pick: Spot
    put: Spot
    steps: tuple[dict[str, Any], ...]
    duration_s: float
    turn_steps: int = 0
    """The first ``turn_steps`` steps are a walk turning the robot on its site."""
    roll: int = 0
    """The roll of the robot's site during the hand-over."""


@dataclass(frozen=True)
class RelayPlan:
    """What :func:`plan_relay` decides."""

    status: str
    """``planned`` | ``wait`` | ``no_chain``."""
    legs: tuple[RelayLeg, ...] = ()
    reason: str = ""
    why: str = ""
    """For ``no_chain``: ``too_few_robots`` | ``gap`` | ``collision`` | ``invalid``."""
    waiting_for: tuple[int, ...] = ()
    start: Spot | None = None
    to: Spot | None = None
    candidates: tuple[int, ...] = ()
    """The robots able to relay (standing at home, C0X held on a floor site)."""
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def chain(self) -> tuple[int, ...]:
        return tuple(leg.robot for leg in self.legs)


def _is_candidate(r: RobotLike) -> str:
    """Why a robot cannot relay ('' if it can)."""
    if r.fixed != "C0X":
        return "held by C3X (a relay leg starts with C0X on a floor site)"
    if tuple(r.site[3:6]) != (0, 0, -1):
        return f"not standing on a floor (site side {list(r.site[3:6])})"
    if r.state not in ("idle",):
        return f"state {r.state}"
    if np.abs(np.asarray(r.q, dtype=np.float64)).max() > 1e-6:
        return "not at home (the I shape, q = 0)"
    return ""


def _place_spot(p: Placement, spot: Spot) -> Spot:
    w = p.rotation @ np.asarray(spot, dtype=np.float64) + p.shift_array
    return (float(w[0]), float(w[1]), float(w[2]))


@dataclass(frozen=True)
class _Edge:
    robot: RobotLike
    variant: int
    pick: Spot
    put: Spot
    placement: Placement
    site: tuple[int, ...]
    """The robot's site for this leg: its own box, turned to ``roll``."""
    roll: int


def _leg_steps(edge: _Edge, tpl: LegTemplate, room: Room, plate: int,
               prefix: tuple[dict[str, Any], ...] = ()) -> tuple[dict[str, Any], ...]:
    p = edge.placement
    shape = room.shape
    site = [int(v) for v in edge.site]
    out: list[dict[str, Any]] = [*prefix]
    put_keys = sorted(box_keys(p.apply(tpl.put_boxes), shape))
    for st in tpl.steps:
        q_move = (np.round(model.move_from_rad(st.q_to), 12) + 0.0).tolist()
        after = {"fixed": "C0X", "site": site, "q": q_move,
                 "boxes": sorted(box_keys(p.apply(st.after), shape))}
        d: dict[str, Any] = {"kind": st.kind, "line": st.line, "instruction": st.instruction}
        if st.kind == "move":
            cloud = p.apply(st.cloud)
            d.update(phase=st.phase, path=[
                (np.round(model.move_from_rad(st.q_from), 12) + 0.0).tolist(), q_move],
                duration_s=st.duration_s, cloud=cloud.tolist(),
                boxes=sorted(box_keys(cloud, shape)))
        else:
            d["boxes"] = []
            if st.kind == "grab":
                d["plate"] = {"plate": plate, "state": "carried", "boxes": [],
                              "carrier": int(edge.robot.id), "pose": None}
            else:
                d["plate"] = {"plate": plate, "state": "lying", "boxes": put_keys,
                              "carrier": int(edge.robot.id),
                              "pose": {"at": list(edge.put), "roll": 0}}
        d["after"] = after
        out.append(d)
    return tuple(out)


def plan_relay(room: Room, robots: Sequence[RobotLike], reservations: Sequence[ReservationLike],
               plates: Mapping[int, frozenset[int]], plate: int, start: Spot, to: Spot,
               forced: Sequence[int] | None = None,
               settings: RelaySettings = DEFAULT_RELAY, roadmap: Roadmap | None = None,
               cloud_settings: CloudSettings = DEFAULT_CLOUD) -> RelayPlan:
    """Choose the chain and plan every leg (see the module docstring).

    ``robots``: every robot of the room (current boxes as flat keys); ``reservations``: the
    active ones; ``plates``: the lying plates (id -> flat keys), ``plate`` the one to relay,
    lying at ``start``; ``forced``: the robots of the chain, in order, one leg each (else
    chosen). With ``roadmap`` (and ``settings.turns``) a robot may turn on its site between
    its legs (a walk, planned with that roadmap)."""
    if len(robots) > settings.max_robots:
        raise ValueError(f"robots: expected at most {settings.max_robots} robots in the room, "
                         f"got {len(robots)}")
    if forced is not None and len(forced) > settings.max_legs:
        raise ValueError(f"robots: expected at most {settings.max_legs} robots in a chain, got "
                         f"{len(forced)}")
    to_boxes = spot_boxes(to, room)
    base = RelayPlan("no_chain", start=start, to=to)
    if not room.contains(to_boxes).all() or room.is_solid(to_boxes).any():
        return _with(base, reason=f"to.at: a plate at {list(to)} would be outside the room or "
                     "in solid boxes", why="invalid")
    below = to_boxes.copy()
    below[:, 2] -= 1
    if not (room.contains(below).all() and room.is_solid(below).all()):
        return _with(base, reason=f"to.at: nothing to lie on under a plate at {list(to)} (the "
                     "boxes below must be solid: a floor)", why="invalid")
    to_keys = box_keys(to_boxes, room.shape)
    for pid, pk in plates.items():
        if pid != plate and pk & to_keys:
            return _with(base, reason=f"to.at: plate {pid} lies there", why="collision")
    if _skey(start) == _skey(to):
        return RelayPlan("planned", (), "the plate already lies at to", "", (), start, to)
    by_id = {int(r.id): r for r in robots}
    excuses = {int(r.id): _is_candidate(r) for r in robots}
    if forced is not None:
        missing = [i for i in forced if i not in by_id]
        if missing:
            return _with(base, reason=f"robots: no robots {missing} in the room", why="invalid")
        turning_ok = settings.turns and roadmap is not None
        if len(set(forced)) != len(forced) and not turning_ok:
            return _with(base, reason=f"robots: a robot appears twice in {list(forced)}",
                         why="invalid")
        bad = {i: excuses[i] for i in forced if excuses[i]}
        if bad:
            return _with(base, reason="robots: " + "; ".join(
                f"robot {i} cannot relay: {w}" for i, w in bad.items()), why="invalid")
    cands = [r for r in robots if not excuses[int(r.id)]]
    cand_ids = tuple(int(r.id) for r in cands)
    base = _with(base, candidates=cand_ids)
    if not cands:
        return _with(base, why="too_few_robots", reason="no robot can relay: " + "; ".join(
            f"robot {i}: {w}" for i, w in excuses.items()) if excuses else
            "no robot can relay: the room has no robots")
    # Every possible leg, as an edge between spots.
    templates: list[LegTemplate | None] = []
    for v in settings.variants:
        try:
            templates.append(leg_template(v, Connection.SRS, settings.plate_method))
        except ValueError:
            templates.append(None)
    turning = settings.turns and roadmap is not None
    edges: list[_Edge] = []
    for r in cands:
        if r.connection != "SRS":
            continue
        here = check_site(list(r.site))
        for roll in (range(4) if turning else (here[6],)):
            site = (*here[:6], roll)
            p = site_placement(site)
            for vi, v in enumerate(settings.variants):
                if templates[vi] is None:
                    continue
                edges.append(_Edge(r, vi, _place_spot(p, v.pick), _place_spot(p, v.put), p,
                                   site, roll))
    current = {int(r.id): set(r.boxes) for r in robots}
    reserved: dict[int, set[int]] = {}
    for res in reservations:
        reserved.setdefault(int(res.robot), set()).update(res.boxes)
    solid = room.solid
    nx, ny, _ = room.shape
    other_plates = {pid: pk for pid, pk in plates.items() if pid != plate}

    def check(e: _Edge) -> tuple[str, set[int]]:
        """'' if the leg is free; else what it meets; and the robots whose reservations it
        meets (then the leg is free but for them)."""
        tpl = templates[e.variant]
        assert tpl is not None
        me = int(e.robot.id)
        waits: set[int] = set()
        for st in tpl.steps:
            boxes = np.concatenate([e.placement.apply(st.cloud), e.placement.apply(st.after)])
            if not room.contains(boxes).all():
                return f"robot {me}'s leg leaves the room (line {st.line})", waits
            if solid[boxes[:, 0], boxes[:, 1], boxes[:, 2]].any():
                hit = boxes[solid[boxes[:, 0], boxes[:, 1], boxes[:, 2]]][0].tolist()
                return f"robot {me}'s leg meets the room's solid box {hit} (line {st.line})", waits
            keys = set(((boxes[:, 2] * ny + boxes[:, 1]) * nx + boxes[:, 0]).tolist())
            for rid, cur in current.items():
                if rid != me and keys & cur:
                    return (f"robot {me}'s leg meets robot {rid} (box key "
                            f"{min(keys & cur)}, line {st.line})"), waits
            for pid, pk in other_plates.items():
                if keys & pk:
                    return f"robot {me}'s leg meets plate {pid} (line {st.line})", waits
            for rid, rk in reserved.items():
                if rid != me and keys & rk:
                    waits.add(rid)
        return "", waits

    verdict: dict[int, tuple[str, set[int]]] = {}

    def verdict_of(i: int) -> tuple[str, set[int]]:
        if i not in verdict:
            verdict[i] = check(edges[i])
        return verdict[i]

    order = {int(r.id): x for x, r in enumerate(cands)}
    by_pick: dict[tuple[int, int, int], list[int]] = {}
    for i, e in enumerate(edges):
        by_pick.setdefault(_skey(e.pick), []).append(i)
    start_rolls = tuple(int(check_site(list(r.site))[6]) for r in cands)
    bad_turns: set[tuple[int, int, int, tuple[int, int, int]]] = set()

    def search(mode: str) -> list[int] | None:
        """Fewest legs (then fewest turns) from start to to; mode 'free' (no collision, no
        reservation), 'wait' (reservations allowed), 'geometry' (anything)."""
        goal = _skey(to)
        heap: list[tuple[int, int, int, tuple[int, int, int], tuple[int, ...],
                         tuple[int, ...]]] = [(0, 0, 0, _skey(start), start_rolls, ())]
        seen: set[tuple[tuple[int, int, int], tuple[int, ...], frozenset[int]]] = set()
        tick = 0
        expanded = 0
        while heap:
            n_legs, n_turns, _, spot, rolls, path_t = heapq.heappop(heap)
            expanded += 1
            if expanded > settings.max_states:
                return None
            if spot == goal and (forced is None or len(path_t) == len(forced)):
                return list(path_t)
            used = frozenset(int(edges[i].robot.id) for i in path_t)
            key = (spot, rolls, used if not turning else frozenset())
            if key in seen:
                continue
            seen.add(key)
            if len(path_t) >= (settings.max_legs if forced is None else len(forced)):
                continue
            for i in by_pick.get(spot, ()):
                e = edges[i]
                rid = int(e.robot.id)
                if forced is not None and rid != forced[len(path_t)]:
                    continue
                if not turning and rid in used:
                    continue
                x = order[rid]
                turn = int(rolls[x] != e.roll)
                if turn and (rid, rolls[x], e.roll, spot) in bad_turns:
                    continue
                if not ok(i, mode):
                    continue
                tick += 1
                nr = (*rolls[:x], e.roll, *rolls[x + 1:])
                heapq.heappush(heap, (n_legs + 1, n_turns + turn, tick, _skey(e.put), nr,
                                      (*path_t, i)))
        return None

    def turn_walk(e: _Edge, site_from: tuple[int, ...], spot: Spot
                  ) -> tuple[tuple[dict[str, Any], ...], float] | None:
        """The walk turning ``e``'s robot from ``site_from`` to ``e.site`` (the plate lying
        at ``spot``, the other robots, plates and reservations solid) and its duration (s,
        locks included), or None."""
        assert roadmap is not None
        me = int(e.robot.id)
        blocked: set[int] = set(box_keys(spot_boxes(spot, room), room.shape))
        for rid, cur in current.items():
            if rid != me:
                blocked |= cur
        for pk in other_plates.values():
            blocked |= pk
        for rid, rk in reserved.items():
            if rid != me:
                blocked |= rk
        res = plan_walk(with_solid(room, blocked), WalkStart(Fixed.C0X, site_from,  # type: ignore[arg-type]
                                                             np.zeros(6)),
                        WalkGoal(tuple(e.site), Fixed.C0X, np.zeros(6)), roadmap,
                        settings.turn_walk, cloud_settings)
        if not res.found:
            return None
        return walk_steps(res, roadmap.connection, room.shape), float(res.duration_s)

    def ok(i: int, mode: str) -> bool:
        if mode == "geometry":
            return True
        what, waits = verdict_of(i)
        if what:
            return False
        return mode == "wait" or not waits

    found = search("free")
    turn_failures: list[str] = []
    while found is not None:
        legs = []
        sites = {int(r.id): tuple(check_site(list(r.site))) for r in cands}
        failed = False
        for i in found:
            e = edges[i]
            tpl = templates[e.variant]
            assert tpl is not None
            rid = int(e.robot.id)
            prefix: tuple[dict[str, Any], ...] = ()
            extra_s = 0.0
            if sites[rid] != tuple(e.site):
                walk = turn_walk(e, sites[rid], e.pick)
                if walk is None:
                    bad_turns.add((rid, sites[rid][6], e.roll, _skey(e.pick)))
                    turn_failures.append(f"robot {rid} cannot turn from roll {sites[rid][6]} "
                                         f"to {e.roll} with the plate at {list(e.pick)}")
                    failed = True
                    break
                prefix, extra_s = walk
            sites[rid] = tuple(e.site)
            legs.append(RelayLeg(rid, e.variant, e.pick, e.put,
                                 _leg_steps(e, tpl, room, plate, prefix),
                                 tpl.duration_s + extra_s, len(prefix), e.roll))
        if not failed:
            return RelayPlan("planned", tuple(legs), "", "", (), start, to, cand_ids,
                             {"legs_checked": len(verdict), "turns": sum(
                                 1 for leg in legs if leg.turn_steps)})
        if len(turn_failures) >= settings.max_turn_plans:
            return _with(base, why="collision", reason="chains need turns that cannot be "
                         "walked: " + "; ".join(turn_failures[:3]))
        found = search("free")
    via_res = search("wait")
    if via_res is not None:
        waiting = sorted(set().union(*(verdict_of(i)[1] for i in via_res)))
        return _with(base, status="wait", waiting_for=tuple(waiting),
                     reason=f"the only chains found pass through boxes reserved by robots "
                     f"{waiting}")
    geo = search("geometry")
    if geo is not None:
        hits = [verdict_of(i)[0] for i in geo if verdict_of(i)[0]]
        return _with(base, why="collision", reason="every chain meets something: "
                     + "; ".join(hits[:3]))
    # No chain even ignoring collisions: too few robots, or a gap.
    reach = max(math.dist(v.pick, v.put) for v in settings.variants)
    dist = math.dist(start[:2], to[:2])
    pool = list(forced) if forced is not None else list(cand_ids)
    if len(pool) * reach < dist:
        return _with(base, why="too_few_robots", reason=(
            f"{len(pool)} robots can relay (ids {pool}), each carrying the plate "
            f"at most {reach:.2f} boxes: {dist:.2f} boxes from {list(start)} to {list(to)} "
            f"need at least {math.ceil(dist / reach)}"))
    reached = _reached([e for e in edges if int(e.robot.id) in pool], start, settings.max_legs)
    near = min(reached, key=lambda s: (math.dist(s[:2], to[:2]), s))
    return _with(base, why="gap", reason=(
        f"no chain of the robots {pool} joins {list(start)} to {list(to)}: the "
        f"nearest spot they bring the plate to is {list(near)}, "
        f"{math.dist(near[:2], to[:2]):.2f} boxes from it (a robot picks the plate up "
        f"{', '.join(str(list(v.pick)) for v in settings.variants)} from its root)"))


def _reached(edges: Sequence[_Edge], start: Spot, max_legs: int) -> list[Spot]:
    spots = {_skey(start): start}
    frontier = [start]
    for _ in range(max_legs):
        nxt = []
        for s in frontier:
            for e in edges:
                if _skey(e.pick) == _skey(s) and _skey(e.put) not in spots:
                    spots[_skey(e.put)] = e.put
                    nxt.append(e.put)
        frontier = nxt
    return list(spots.values())


def _with(plan: RelayPlan, **kw: Any) -> RelayPlan:
    from dataclasses import replace

    return replace(plan, **kw)


def relay_view(plan: RelayPlan, steps: bool = True) -> dict[str, Any]:
    """The one JSON view of a relay plan (HTTP answers it, a CLI would print it): steps
    without their flat keys and ``after`` (the database keeps those)."""
    legs = []
    for leg in plan.legs:
        legs.append({"robot": leg.robot, "variant": leg.variant, "pick": list(leg.pick),
                     "put": list(leg.put), "duration_s": leg.duration_s,
                     "turn_steps": leg.turn_steps, "roll": leg.roll,
                     "steps": [{k: v for k, v in st.items() if k not in ("boxes", "after")}
                               for st in leg.steps] if steps else [],
                     "n_steps": len(leg.steps)})
    return {"status": plan.status, "reason": plan.reason, "why": plan.why or None,
            "chain": list(plan.chain), "legs": legs, "waiting_for": list(plan.waiting_for),
            "start": None if plan.start is None else list(plan.start),
            "to": None if plan.to is None else list(plan.to),
            "candidates": list(plan.candidates),
            "duration_s": float(sum(leg.duration_s for leg in plan.legs))}


def leg_boxes(steps: Iterable[Mapping[str, Any]]) -> set[int]:
    """Every room box (flat key) a leg's steps sweep or stand in."""
    out: set[int] = set()
    for st in steps:
        out.update(st["boxes"])
        out.update(st["after"]["boxes"])
    return out


__all__ = [
    "DEFAULT_RELAY",
    "DEFAULT_VARIANTS",
    "LegTemplate",
    "LegVariant",
    "RelayLeg",
    "RelayPlan",
    "RelaySettings",
    "check_spot",
    "leg_boxes",
    "leg_template",
    "plan_relay",
    "relay_view",
    "spot_boxes",
    "spot_from_boxes",
    "synthesise_leg_template",
    "template_from_json",
    "template_key",
    "template_store_source",
    "template_to_json",
]
