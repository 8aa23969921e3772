"""A cooperative lift in legs with regrips (issue 16): when one stance cannot reach.

From fixed footholds a pair can lift a plate, carry it a few centimetres and turn it by
about ±8° (docs/lift.md, the measured envelope): each robot's chain reaches 3 boxes. A larger
task (lift 20 cm, carry 30 cm, turn 90°) is done the way Roombots would: in **legs**. Each leg
is one :func:`roombots.room.lift.plan_lift` (grip, lift, a part of the carry and of the turn,
put the plate down on the floor at an intermediate pose); between legs each robot releases
the plate and **walks** (:func:`plan_walk_near_plate`: the other robot solid, the lying
plate's slab checked exactly) to a new floor foothold from which the next leg is reachable,
and the pair grips again.

1. **Legs**: the task's carry and turn are split evenly into ``n`` legs, ``n`` the least
   number for which each leg carries at most ``max_carry_per_leg`` and turns at most
   ``max_turn_per_leg``; leg ``k`` lifts by the task's height (lower heights from
   ``heights`` are tried when a leg fails at it), carries and turns its share and puts the
   plate down where the next leg picks it up.
2. **Stances**: for each leg the floor sites around where the plate's connectors are (at
   the leg's pick-up and put-down poses) are searched: per robot, the sites whose box centre
   is ``reach_min``..``reach_max`` boxes horizontally from the connector, away from the
   plate, each of the 4 site rolls, kept if the arm alone follows the leg (grip and
   continuation, :func:`roombots.room.lift._candidates` / ``_continue``); then pairs, the
   robots' own sites and then the working set-up's 1.5 boxes first, are planned in full
   (clouds and collisions on) with both robots already holding, until ``max_ok_stances``
   are ``ok`` (``walk_filter``: pairs whose stances no walk reaches skipped first).
3. **Regrips**: after a leg, each robot in turn (robot 0 first, the other standing still)
   departs from its grip by a planned connection to a milestone
   (:func:`roombots.room.lift_connect.connect_grip`: a retreat up the normal, one servo move,
   the lying plate's slab checked exactly), walks to its next stance site (the end
   :func:`stance_end` names locks there; then the other end unlocks), goes by the milestone
   planner (:func:`roombots.room.lift_connect.roadmap_moves`; out of the walk's docking
   pose by :func:`_undock_link` when it finds no free edge) to the start of a planned
   approach and along it to 2 cm above its next grip; the next leg descends from there.
4. **Legs in order**: each leg takes the first plan that works (greedy); ``backtrack`` lets
   a leg with no plan send the search back to the earlier legs' next plans.

The result carries every leg (its :class:`~roombots.room.lift.LiftResult`: both
trajectories, plate poses, clouds, constraint errors), every walk (the walk's steps), the
largest constraint error over all legs and the program (the legs' lift programs with the
walks between them as comments).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from roombots import model
from roombots.clouds.api import compute_clouds
from roombots.model.constants import BOX, FloatArray, IntArray
from roombots.model.motion import simulate_moves
from roombots.planning.lookup import default_index
from roombots.planning.roadmap import Roadmap
from roombots.room import lift as L
from roombots.room.footholds import Fixed, Foothold, cloud2world, cloud_q
from roombots.room.lift import (
    DEFAULT_LIFT,
    LiftResult,
    LiftRobot,
    LiftSettings,
    LiftStatus,
    plan_lift,
)
from roombots.room.lift_connect import (
    APPROACH,
    DEFAULT_CONNECT,
    DEPART,
    ConnectSettings,
    GripConnection,
    _bad_boxes,
    _moves,
    _subdivided,
    connect_grips,
    move_samples,
    plate_gaps,
    roadmap_moves,
)
from roombots.room.lift_plate import LargePlate, turn_about_z
from roombots.room.lift_program import parse_lift_program
from roombots.room.room import Room
from roombots.room.walk import (
    DEFAULT_WALK,
    LockStep,
    MoveStep,
    WalkGoal,
    WalkResult,
    WalkSettings,
    WalkStart,
    plan_walk,
)


@dataclass(frozen=True)
class RegripSettings:
    """Parameters of a lift in legs (defaults beside them)."""

    max_turn_per_leg: float = math.radians(15.0)
    """Largest turn of one leg (rad)."""
    max_carry_per_leg: float = 0.05
    """Largest carry of one leg (m)."""
    max_legs: int = 16
    carry_step: float | None = None
    """When set (m, at most ``max_carry_per_leg``): carry legs of exactly this length, the
    remainder in the last one, instead of equal shares (e.g. ``BOX / 2``: every second leg
    starts with the plate a whole box further, where the stances of two legs before, shifted
    by a box, fit again)."""
    heights: tuple[float, ...] = (0.1, 0.05)
    """Lift heights tried (after the task's own) when a leg fails at the task's height."""
    reach_min: float = 1.0
    reach_max: float = 2.2
    """Sites searched: box centres this far (boxes, horizontally) from a plate connector."""
    max_stances: int = 8
    """Full plans (clouds on) tried per leg."""
    backtrack: int = 0
    """When a leg finds no plan, go back and take the earlier legs' next plans (other
    stances, or heights), at most this many times over the task (0: greedy, leg by leg)."""
    walk_filter: bool = False
    """Before a pair of stances is planned in full, ask whether a walk reaches each stance
    (from the I shape on the robot's foothold, the lying plate exact and the other robot
    solid, :func:`plan_walk_near_plate`; cached per leg) and skip the pair if not."""
    max_ok_stances: int = 3
    """The stance search stops at this many ``ok`` pairs; the regrip tries them in order
    (walks and approaches) until one is reached."""
    min_sites: int = 2
    """Per robot, sites are also tried with :func:`solve_ik` (slower) until this many
    follow the leg."""
    lift: LiftSettings = field(default_factory=lambda: DEFAULT_LIFT)
    walk: WalkSettings = field(default_factory=lambda: DEFAULT_WALK)
    connect: ConnectSettings = field(default_factory=lambda: DEFAULT_CONNECT)
    """The planned departure and approach between a grip and the roadmap."""
    approach_options: int = 6
    """Approach connections (to different milestones) planned per stance; the milestone
    planner goes from the walk's last milestone to the first it reaches."""
    exact_plate_walks: int = 8
    """When no walk exists with the lying plate's boxes solid, walks are planned with the
    plate checked exactly (:func:`plan_walk_near_plate`): up to this many walk queries, each
    adding the plate boxes the previous walk's elements met the slab in (0: boxes only)."""

    def __post_init__(self) -> None:
        if not (0 < self.max_turn_per_leg <= math.pi and 0 < self.max_carry_per_leg <= 1):
            raise ValueError("max_turn_per_leg / max_carry_per_leg: expected (0, π] rad and "
                             f"(0, 1] m, got {self.max_turn_per_leg}, {self.max_carry_per_leg}")
        if self.carry_step is not None and not (
                0 < self.carry_step <= self.max_carry_per_leg):
            raise ValueError(f"carry_step: expected (0, max_carry_per_leg = "
                             f"{self.max_carry_per_leg}] m, got {self.carry_step}")
        if not 1 <= self.max_legs <= 64:
            raise ValueError(f"max_legs: expected 1..64, got {self.max_legs}")
        if not 0 <= self.backtrack <= 64:
            raise ValueError(f"backtrack: expected 0..64, got {self.backtrack}")
        if not 1 <= self.max_ok_stances <= 64:
            raise ValueError(f"max_ok_stances: expected 1..64, got {self.max_ok_stances}")
        if not 0 <= self.exact_plate_walks <= 64:
            raise ValueError(f"exact_plate_walks: expected 0..64, got {self.exact_plate_walks}")


DEFAULT_REGRIP = RegripSettings()


@dataclass(frozen=True)
class RobotWalk:
    """One robot's regrip between two legs: the planned departure from its grip to a
    milestone (``return_q`` (K, 6) servo samples, rad, from the pose above the grip; its
    room cloud ``return_cloud``), the walk, the end it unlocks after the walk's last lock,
    the foothold it stands on then, the planned approach and the joints ``q`` it ends at
    (the pose above its next grip)."""

    robot: int
    return_q: FloatArray
    return_cloud: IntArray
    walk: WalkResult
    unlock: Fixed | None
    foothold: Foothold
    q: FloatArray
    approach_q: FloatArray = field(default_factory=lambda: np.zeros((0, 6)))
    """Servo samples (S, 6) of the planned approach from the walk's last milestone to the
    pose above the next grip (:func:`roombots.room.lift_connect.connect_grip`)."""
    approach_cloud: IntArray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64))
    retreats: tuple[float | None, float | None] = (None, None)
    """How far beyond the lift's approach height the departure and the approach went along
    the normal (m; ``None``: no departure, the robot stood at a milestone)."""


@dataclass(frozen=True)
class RegripLeg:
    """One leg: the plate where it lies at the start, the robots, the lift."""

    plate: LargePlate
    robots: tuple[LiftRobot, LiftRobot]
    program: str
    lift: LiftResult


@dataclass(frozen=True)
class RegripResult:
    """A lift in legs: status, legs, the regrips between them (one tuple of two robot
    walks after each leg but the last), the largest constraint error and the program."""

    status: LiftStatus
    reason: str
    legs: tuple[RegripLeg, ...]
    regrips: tuple[tuple[RobotWalk, ...], ...]
    max_position_error: float
    max_angle_error: float
    program: str
    solve_time_s: float

    @property
    def ok(self) -> bool:
        return self.status is LiftStatus.OK


# --- Legs ---------------------------------------------------------------------------------


def split_task(carry: tuple[float, float], turn: float, settings: RegripSettings
               ) -> list[tuple[FloatArray, float]]:
    """The legs' (carry (2,), turn) shares: first the turn in equal legs of at most
    ``max_turn_per_leg``, then the carry in equal legs of at most ``max_carry_per_leg`` (or
    legs of ``carry_step``, the remainder last) (a
    carry is done once the plate is turned, so that a carry across the robots' axis at the
    end stays across it; at least one leg)."""
    c = np.asarray(carry, dtype=np.float64)
    length = float(np.linalg.norm(c))
    step = settings.carry_step or settings.max_carry_per_leg
    n_t = math.ceil(abs(turn) / settings.max_turn_per_leg - 1e-9) if turn else 0
    n_c = math.ceil(length / step - 1e-9) if np.abs(c).max() > 0 else 0
    if n_t + n_c > settings.max_legs:
        raise ValueError(f"target: expected at most max_legs = {settings.max_legs} legs, the "
                         f"carry and turn need {n_t + n_c}")
    out: list[tuple[FloatArray, float]] = [(np.zeros(2), turn / n_t) for _ in range(n_t)]
    if settings.carry_step is None:
        out += [(c / n_c, 0.0) for _ in range(n_c)]
    else:
        unit = c / max(length, 1e-300)
        out += [(unit * min(step, length - k * step), 0.0) for k in range(n_c)]
    return out or [(np.zeros(2), 0.0)]


def leg_poses(rest: FloatArray, shares: list[tuple[FloatArray, float]]) -> list[FloatArray]:
    """The plate's lying poses (len(shares) + 1) × (4, 4) at the start of each leg and at
    the end: each leg turns about the plate's centre, then carries."""
    out = [rest]
    for dc, dt in shares:
        p = turn_about_z(out[-1], dt)
        p[:2, 3] += dc
        out.append(p)
    return out


def plate_at_pose(plate: LargePlate, pose: FloatArray) -> LargePlate:
    """The plate lying at ``pose`` (its centre and yaw; the thickness and size of ``plate``)."""
    centre = pose[:3, 3]
    at = (float(centre[0] / BOX), float(centre[1] / BOX), plate.at[2])
    rest = LargePlate(plate.size, at, 0)
    r0 = rest.rest2world()
    yaw = math.atan2(r0[0, 1] * pose[1, 1] - r0[1, 1] * pose[0, 1],
                     r0[0, 1] * pose[0, 1] + r0[1, 1] * pose[1, 1])
    return LargePlate(plate.size, at, 0, yaw, plate.passive_roll)


def leg_program(h: float, carry: FloatArray, turn: float) -> str:
    lines = [f"lift {h:.6g}"]
    if np.abs(carry).max() > 1e-12:
        lines.append(f"carry {carry[0]:.6g} {carry[1]:.6g}")
    if abs(turn) > 1e-12:
        lines.append(f"turn {math.degrees(turn):.6g}")
    lines.append("put")
    return "\n".join(lines) + "\n"


# --- Stances ------------------------------------------------------------------------------


def _arm_follows(plate: LargePlate, foothold: Foothold, connector: str, program: str,
                 seeds: Sequence[FloatArray], settings: LiftSettings, full: bool = False
                 ) -> tuple[int, FloatArray] | None:
    """A grip (roll, joints) from which this arm alone follows the leg, or ``None``: Newton
    from each seed (e.g. the grips of the previous leg, whose stance had the same shape
    relative to the plate), with ``full`` also :func:`solve_ik` from the seeds."""
    arm = L.Arm(foothold, settings.connection)
    rest = plate.rest2world()
    legs = L.program_segments(parse_lift_program(program), rest)
    dense = np.concatenate([g.poses(L._segment_samples(g, settings.path_step))
                            for _l, g in legs])
    for roll in range(4):
        tgt = L._grip_targets(plate, dense[:1], connector, roll)[0]
        for seed in seeds:
            cands, _why = L._candidates(arm, tgt, seed, settings, full, plate.passive_roll)
            for c in cands:
                path = L._continue(arm, L._grip_targets(plate, dense, connector, roll), c,
                                   settings, plate.passive_roll)
                if path is not None:
                    return roll, path[0]
    return None


def stance_candidates(room: Room, plate: LargePlate, end_pose: FloatArray, connector: str,
                      settings: RegripSettings, taken: set[tuple[int, int]]
                      ) -> list[tuple[float, tuple[int, ...]]]:
    """Floor sites (7) near the connector's place at the leg's start and end, scored by
    how far their distance is from the working set-up's 1.5 boxes (lowest first)."""
    c0 = plate.connectors_world()[connector][:3, 3]
    c1 = plate.connectors_world(end_pose)[connector][:3, 3]
    centre = 0.5 * (plate.rest2world()[:3, 3] + end_pose[:3, 3])
    mid = 0.5 * (c0 + c1) / BOX
    out_dir = (0.5 * (c0 + c1) - centre)[:2]
    out_dir = out_dir / max(float(np.linalg.norm(out_dir)), 1e-12)
    k = round(plate.at[2])
    lying = {tuple(b) for b in plate.boxes().tolist()} | {
        tuple(b) for b in plate.boxes(end_pose).tolist()}
    out: list[tuple[float, tuple[int, ...]]] = []
    r = math.ceil(settings.reach_max) + 1
    for i in range(round(mid[0]) - r, round(mid[0]) + r + 1):
        for j in range(round(mid[1]) - r, round(mid[1]) + r + 1):
            d = np.array([i - mid[0], j - mid[1]])
            dist = float(np.linalg.norm(d))
            if not settings.reach_min <= dist <= settings.reach_max:
                continue
            if float(d @ out_dir) < 0.3 * dist or (i, j, k) in lying or (i, j) in taken:
                continue
            for roll in range(4):
                site = (i, j, k, 0, 0, -1, roll)
                if room.contains(np.array(site[:3]))[0] and room.is_site(site):
                    out.append((abs(dist - 1.5), site))
    out.sort(key=lambda o: o[0])
    return out


def stance_end(fixed: Fixed, site: tuple[int, ...], target: tuple[int, ...]) -> Fixed:
    """Which end a robot held by ``fixed`` on floor ``site`` can have locked on the floor
    site ``target`` after a walk: every lock swaps the held end and a floor-to-floor step
    moves the lock by an odd number of boxes (the U shape: one box), so the same end on
    sites an even number of boxes away (Manhattan, on the floor), the other end otherwise."""
    if len(site) < 3:
        return Fixed.C0X
    odd = (abs(target[0] - site[0]) + abs(target[1] - site[1])
           + abs(target[2] - site[2])) % 2 == 1
    return fixed.other if odd else fixed


def find_stances(room: Room, plate: LargePlate, end_pose: FloatArray, program: str,
                connectors: tuple[str, str], seeds: Sequence[FloatArray],
                settings: RegripSettings,
                avoid: tuple[set[tuple[int, int]], set[tuple[int, int]]] = (set(), set()),
                current_sites: tuple[tuple[int, ...], tuple[int, ...]] = ((), ()),
                current_fixed: tuple[Fixed, Fixed] = (Fixed.C0X, Fixed.C0X),
                reaches: Callable[[int, Foothold], bool] | None = None
                ) -> list[tuple[LiftRobot, LiftRobot]] | str:
    """Pairs of stances (robots holding the plate at the leg's start) whose full plan
    (clouds on) is ``ok`` (at most ``max_ok_stances``), or why none was found. Each stance
    holds the end :func:`stance_end` says (the one a walk from the robot's current foothold
    can lock there). With ``reaches`` (robot, foothold) -> whether a walk gets it there,
    pairs with a stance no walk reaches are skipped before their full plan (they do not
    count against ``max_stances``)."""
    per_arm: list[list[tuple[float, LiftRobot]]] = []
    for i in range(2):
        found: list[tuple[float, LiftRobot]] = []
        for score, site in stance_candidates(room, plate, end_pose, connectors[i], settings,
                                             avoid[i]):
            foot = Foothold.on(room, stance_end(current_fixed[i], current_sites[i], site),
                               site)
            grip = _arm_follows(plate, foot, connectors[i], program, seeds, settings.lift)
            if grip is None and len(found) < settings.min_sites:
                grip = _arm_follows(plate, foot, connectors[i], program, seeds, settings.lift,
                                    full=True)
            if grip is not None:
                found.append((score, LiftRobot(foot, tuple(grip[1]), connectors[i])))
        if not found:
            return f"robot {i}: no floor site from which connector {connectors[i]} follows " \
                   f"the leg"
        per_arm.append(found)
    def stay(r: LiftRobot, i: int) -> float:
        """Preference for a robot's current box (0.5) and for its very site (another 0.5:
        no walk then; turning on its own box is a walk that the plate may block)."""
        site, cur = tuple(r.foothold.site), tuple(current_sites[i])
        return 0.5 * (site[:3] == cur[:3]) + 0.5 * (site == cur)

    pairs = sorted(((a[0] + b[0] - stay(a[1], 0) - stay(b[1], 1), ia, ib)
                    for ia, a in enumerate(per_arm[0])
                    for ib, b in enumerate(per_arm[1])), key=lambda p: p[0])
    last = "no pair of stances tried"
    ok: list[tuple[LiftRobot, LiftRobot]] = []
    tried = skipped = 0
    for _s, ia, ib in pairs if reaches else pairs[:settings.max_stances]:
        ra, rb = per_arm[0][ia][1], per_arm[1][ib][1]
        if ra.foothold.site[:2] == rb.foothold.site[:2]:
            continue
        if reaches is not None:
            if tried >= settings.max_stances:
                break
            if not (reaches(0, ra.foothold) and reaches(1, rb.foothold)):
                skipped += 1
                continue
            tried += 1
        r = plan_lift(room, plate, (ra, rb), program, settings.lift)
        if r.ok:
            ok.append((ra, rb))
            if len(ok) >= settings.max_ok_stances:
                break
        else:
            last = f"{r.status.value}: {r.reason}"
    if ok:
        return ok
    if reaches is not None:
        return (f"no pair of stances works ({tried} tried, {skipped} skipped: a stance no "
                f"walk reaches; last: {last})")
    return f"no pair of stances works ({min(len(pairs), settings.max_stances)} tried; " \
           f"last: {last})"


# --- Walks between legs ---------------------------------------------------------------------


def body_boxes(foothold: Foothold, q: FloatArray, settings: LiftSettings) -> IntArray:
    """Room boxes (M, 3) a robot standing still at ``q`` takes."""
    qc = cloud_q(foothold, q)[None]
    c = compute_clouds(qc, qc, settings.connection, settings.cloud)[0]
    return cloud2world(foothold).apply(c.boxes)


def _no_walk() -> WalkResult:
    from roombots.room.walk import WalkStatus

    return WalkResult(WalkStatus.FOUND, (), "", 0.0, 0.0, 0, 0, 0, 0.0, True, True)


def walk_plate_gap(walk: WalkResult, plate: LargePlate, settings: LiftSettings,
                   connect: ConnectSettings = DEFAULT_CONNECT
                   ) -> tuple[float, set[tuple[int, int, int]]]:
    """The exact clearance (m) of the lying plate's slab to every submodule over every move
    of ``walk`` (servo samples subdivided below ``connect.clearance_step``, the motion bound
    taken off, as :func:`roombots.room.lift_connect.plate_gaps` on a grip's connection), and
    the room boxes of the element centres that meet it in the first move that does (empty
    when none does)."""
    worst = math.inf
    for st in walk.steps:
        if not isinstance(st, MoveStep):
            continue
        arm = L.Arm(Foothold(st.fixed, st.site), settings.connection)
        dense = _subdivided(move_samples(np.asarray(st.q_path), settings),
                            connect.clearance_step)
        gaps = plate_gaps(plate, arm, dense, per_submodule=True) \
            - 2 * BOX * connect.clearance_step
        worst = min(worst, float(gaps.min()))
        if worst <= 0:
            _t, _rot, centre = arm.frames(dense)
            cw = np.einsum("ab,tkb->tka", arm.base[:3, :3], centre) + arm.base[:3, 3]
            hit = cw[gaps <= 0] / BOX
            return worst, {(int(b[0]), int(b[1]), int(b[2])) for b in np.round(hit).tolist()}
    return worst, set()


def plan_walk_near_plate(room: Room, start: WalkStart, goal: WalkGoal, roadmap: Roadmap,
                         plate: LargePlate, other: IntArray, settings: RegripSettings
                         ) -> tuple[WalkResult, int]:
    """A walk next to the lying plate, ``other`` (M, 3) (the other robot) solid, and the
    number of walk queries it took.

    First with every box of the plate solid (the walk's occupancy is boxes, so the 1.6 mm
    slab takes its whole bottom row: a step next to the plate, whose elements swing low
    over its boxes, is refused). If there is none (and ``settings.exact_plate_walks``), the
    walk is planned with only the plate boxes solid that a previous walk's elements met
    the slab in (none at first), its every move checked against the slab exactly
    (:func:`walk_plate_gap`), the boxes its first clash met added, and so on, up to
    ``exact_plate_walks`` queries: a walk returned is clear of the slab (gap > 0 with the
    motion bound) and of every solid box; when none is found the first query's answer is
    returned (its reason)."""
    lying = plate.boxes()
    other = np.asarray(other, dtype=np.int64).reshape(-1, 3)
    first = plan_walk(room, start, goal, roadmap, settings.walk, settings.lift.cloud,
                      extra_solid=np.concatenate([lying, other]))
    if first.found or not settings.exact_plate_walks:
        return first, 1
    plate_boxes = {(int(b[0]), int(b[1]), int(b[2])) for b in lying.tolist()}
    solid: set[tuple[int, int, int]] = set()
    for k in range(settings.exact_plate_walks):
        extra = np.concatenate([other, np.array(sorted(solid), dtype=np.int64).reshape(-1, 3)])
        walk = plan_walk(room, start, goal, roadmap, settings.walk, settings.lift.cloud,
                         extra_solid=extra)
        if not walk.found:
            return first, k + 2
        gap, met = walk_plate_gap(walk, plate, settings.lift, settings.connect)
        if gap > 0:
            return walk, k + 2
        new = (met & plate_boxes) - solid
        if not new:  # an element centred outside the plate's boxes meets the slab
            move = next(st for st in walk.steps if isinstance(st, MoveStep)
                        and walk_plate_gap(replace(walk, steps=(st,)), plate, settings.lift,
                                           settings.connect)[0] <= 0)
            new = {(int(b[0]), int(b[1]), int(b[2]))
                   for b in np.asarray(move.cloud).tolist()} & plate_boxes - solid
        if not new:
            break
        solid |= new
    return first, settings.exact_plate_walks + 1


def _walk_reach(room: Room, roadmap: Roadmap, plate: LargePlate,
                current: tuple[LiftRobot, LiftRobot], q_now: tuple[FloatArray, FloatArray],
                settings: RegripSettings) -> Callable[[int, Foothold], bool]:
    """Whether robot ``i`` can walk from its foothold (starting at the I shape) to a
    foothold, next to the lying plate with the other robot solid where it stands now
    (cached): the stance filter of :attr:`RegripSettings.walk_filter`."""
    cache: dict[tuple[int, Foothold], bool] = {}
    bodies = [body_boxes(current[i].foothold, q_now[i], settings.lift) for i in range(2)]

    def reaches(i: int, foot: Foothold) -> bool:
        here = current[i].foothold
        if foot == here:
            return True
        if (i, foot) not in cache:
            walk, _n = plan_walk_near_plate(
                room, WalkStart(here.fixed, here.site, np.zeros(6)),
                WalkGoal(tuple(foot.site), foot.fixed), roadmap, plate, bodies[1 - i],
                settings)
            cache[(i, foot)] = walk.found
        return cache[(i, foot)]

    return reaches


# --- The planner ----------------------------------------------------------------------------


def is_milestone(roadmap: Roadmap, foothold: Foothold, q: FloatArray) -> bool:
    return default_index(roadmap).row_of_q(
        np.ascontiguousarray(cloud_q(foothold, q), dtype=np.float64)) is not None


def _holds(plate: LargePlate, robot: LiftRobot, q: FloatArray, settings: LiftSettings
           ) -> bool:
    """Whether the robot's free end connector at ``q`` is on a grip frame of its plate
    connector (within the lift's grab tolerance)."""
    arm = L.Arm(robot.foothold, settings.connection)
    name = str(robot.connector)
    frame = arm.frames(np.asarray(q, dtype=np.float64)[None])[0]
    for roll in range(4):
        tgt = L._grip_targets(plate, plate.rest2world()[None], name, roll)
        pe, ae = L.frame_errors(frame, tgt)
        if pe[0] <= settings.grab_position and (plate.passive_roll or
                                                 ae[0] <= settings.grab_angle):
            return True
    return False


def _regrip_comment(w: RobotWalk) -> str:
    """The program's comment line for one robot's regrip."""
    dep = ("stands at a milestone" if w.retreats[0] is None
           else f"departs ({w.retreats[0] * 100:g} cm beyond the lift's retreat) to a milestone")
    walk = (f"walks {len(w.walk.steps)} steps to site {list(w.foothold.site)}" if w.walk.steps
            else f"stays on site {list(w.foothold.site)}")
    return (f"# robot {w.robot}: {dep}, {walk}, approaches its grip "
            f"({(w.retreats[1] or 0.0) * 100:g} cm beyond)\n")


def _first(out: list[GripConnection] | str) -> GripConnection | str:
    return out if isinstance(out, str) else out[0]


def _grip_of(result: LiftResult) -> tuple[FloatArray, FloatArray]:
    """Both robots' joints (6,) at the end of a lift's grip (the plate put down, locked)."""
    unlock = next(ph for ph in result.phases if ph.name == "unlock")
    return np.asarray(result.q[unlock.start, 0]), np.asarray(result.q[unlock.start, 1])


Regripped = tuple[tuple[RobotWalk, RobotWalk], tuple[LiftRobot, LiftRobot], LiftResult]


def _regrips(room: Room, roadmap: Roadmap, plate: LargePlate, program: str,
             current: tuple[LiftRobot, LiftRobot], q_now: tuple[FloatArray, FloatArray],
             grips: tuple[FloatArray | None, FloatArray | None],
             stances: list[tuple[LiftRobot, LiftRobot]], settings: RegripSettings,
             why: list[str]) -> Iterator[Regripped]:
    """Each robot in turn (robot 0 first, the other standing still): the planned departure
    from its grip (``grips[i]``; ``None``: it stands at a milestone already), the walk, the
    planned approach to the pose above its grip of the next leg; then the leg (its descent
    onto the grip included) from there, for each stance in order whose whole plan is ``ok``
    (lazily; ``why[0]`` says why the last one tried was not)."""
    last = "no stance"
    departures: dict[tuple[int, bytes], GripConnection | str] = {}
    for stance in stances:
        walks: list[RobotWalk] = []
        pose = list(q_now)
        where = [current[0].foothold, current[1].foothold]
        for i in range(2):
            o = 1 - i
            other = body_boxes(where[o], pose[o], settings.lift)
            key = (i, np.ascontiguousarray(np.sort(other.view(np.int64).ravel())).tobytes()
                   + where[o].site.__repr__().encode())
            if key not in departures:
                g = grips[i]
                at_grip = g is not None and bool(np.abs(g - pose[i]).max() < 1e-9)
                departures[key] = "" if g is None else _first(connect_grips(
                    room, roadmap, where[i], g, plate, str(current[i].connector), other,
                    DEPART, settings.lift, settings.connect, from_grip=at_grip))
            dep = departures[key]
            if isinstance(dep, str) and dep:
                last = f"robot {i}'s departure: {dep}"
                break
            start_q = pose[i] if isinstance(dep, str) else dep.milestone
            got = _arrive(room, roadmap, i, where[i], start_q, stance[i], plate, program,
                          other, settings)
            if isinstance(got, str):
                last = got
                break
            w, foot, samples, m_cloud, app = got
            back_q = np.zeros((0, 6)) if isinstance(dep, str) else dep.samples
            back_c = np.zeros((0, 3), dtype=np.int64) if isinstance(dep, str) else dep.cloud
            walks.append(replace(w, return_q=back_q, return_cloud=back_c,
                                 approach_q=np.concatenate([samples, app.samples[1:]]),
                                 approach_cloud=np.unique(np.concatenate(
                                     [m_cloud, app.cloud]), axis=0),
                                 q=np.asarray(app.path[-1]),
                                 retreats=(None if isinstance(dep, str) else dep.retreat,
                                           app.retreat)))
            where[i], pose[i] = foot, np.asarray(app.path[-1])
        if len(walks) < 2:
            continue
        robots = (LiftRobot(where[0], tuple(pose[0]), stance[0].connector),
                  LiftRobot(where[1], tuple(pose[1]), stance[1].connector))
        r = plan_lift(room, plate, robots, program, settings.lift)
        if r.ok:
            why[0] = last
            yield (walks[0], walks[1]), robots, r
            continue
        last = f"after the walks, {r.status.value}: {r.reason}"
    why[0] = last


def _arrive(room: Room, roadmap: Roadmap, i: int, foothold: Foothold, q: FloatArray,
            stance: LiftRobot, plate: LargePlate, program: str, other: IntArray,
            settings: RegripSettings
            ) -> tuple[RobotWalk, Foothold, FloatArray, IntArray, GripConnection] | str:
    """Robot ``i`` from (foothold, milestone q) to 2 cm above its grip of the next leg: the
    planned approaches at the stance, a walk to the stance's site ending at an approach's
    milestone when it can, then the milestone planner to an approach's start. When no walk
    reaches the stance's site at its roll, a walk to the same box with the same end at any
    roll, the grip found again there (:func:`_arm_follows`) and its approaches planned.
    Returns the walk, the foothold it ends on, the milestone planner's servo samples and
    cloud, and the approach taken; or why not."""
    connector = str(stance.connector)
    why = ""
    targets: list[tuple[Foothold, FloatArray]] = [(stance.foothold, np.asarray(stance.q))]
    tried_any_roll = False
    while targets:
        foot, q_grip = targets.pop(0)
        apps = connect_grips(room, roadmap, foot, q_grip, plate, connector, other, APPROACH,
                             settings.lift, settings.connect,
                             max_options=settings.approach_options)
        if isinstance(apps, str):
            why = f"robot {i}'s approach at site {list(foot.site)}: {apps}"
        else:
            w = _walk_to(room, roadmap, i, foothold, q, foot, [a.milestone for a in apps],
                         plate, other, settings)
            if isinstance(w, str):
                why = w
            else:
                link = roadmap_moves(room, roadmap, foot, w.q, [a.milestone for a in apps],
                                     other, settings.lift, plate, settings.connect)
                if isinstance(link, str) and settings.exact_plate_walks:
                    link = roadmap_moves(room, roadmap, foot, w.q,
                                         [a.milestone for a in apps], other, settings.lift,
                                         plate, settings.connect, exact_milestones=True)
                if isinstance(link, str) and settings.exact_plate_walks:
                    got = _undock_link(room, roadmap, foot, w.q, [a.milestone for a in apps],
                                       plate, other, settings)
                    if got is not None:
                        samples, m_cloud, j = got
                        return w, foot, samples, m_cloud, apps[j]
                if not isinstance(link, str):
                    moves, j = link
                    samples, m_cloud = _roadmap_samples(foot, moves, settings.lift)
                    return w, foot, samples, m_cloud, apps[j]
                why = f"robot {i} at site {list(foot.site)}: {link}"
        if tried_any_roll or foot == foothold:
            continue
        tried_any_roll = True
        # the same box and end at whatever roll a walk reaches, the grip found there again
        walk, _n = plan_walk_near_plate(
            room, WalkStart(foothold.fixed, foothold.site, q),
            WalkGoal(tuple(stance.foothold.site[:6]), stance.foothold.fixed), roadmap, plate,
            other, settings)
        locks = [st for st in walk.steps if isinstance(st, LockStep)]
        if not walk.found:
            why += (f"; no walk to box {list(stance.foothold.site[:3])} at any roll either "
                    f"({walk.status.value})")
            continue
        # no lock: the robot stands on that box already (its own roll)
        arrived = Foothold(stance.foothold.fixed, locks[-1].site) if locks else foothold
        if arrived == stance.foothold:
            continue
        grip = _arm_follows(plate, arrived, connector, program,
                            [np.asarray(stance.q), np.asarray(q)], settings.lift, full=True)
        if grip is None:
            why += f"; at site {list(arrived.site)} (the roll a walk reaches) no grip follows"
            continue
        targets.append((arrived, grip[1]))
    return why


def _walk_to(room: Room, roadmap: Roadmap, robot: int, foothold: Foothold, q: FloatArray,
             target: Foothold, q_goals: list[FloatArray], plate: LargePlate, other: IntArray,
             settings: RegripSettings) -> RobotWalk | str:
    """A walk of ``robot`` from (foothold, milestone q) that ends with the target's held end
    locked on its site, then the other end unlocked (at the first of the milestones
    ``q_goals`` when it can; no walk when it stands there already), next to the lying plate
    (:func:`plan_walk_near_plate`) with the other robot's boxes ``other`` solid."""
    empty_q, empty_c = np.zeros((0, 6)), np.zeros((0, 3), dtype=np.int64)
    if foothold == target:
        return RobotWalk(robot, empty_q, empty_c, _no_walk(), None, foothold, q)
    start = WalkStart(foothold.fixed, foothold.site, q)
    why = ""
    for gq in (*q_goals[:1], None):
        walk, _n = plan_walk_near_plate(room, start, WalkGoal(tuple(target.site), target.fixed,
                                                              gq), roadmap, plate, other,
                                        settings)
        if walk.found and walk.final_q_rad is not None:
            return RobotWalk(robot, empty_q, empty_c, walk, target.fixed.other, target,
                             np.asarray(walk.final_q_rad, dtype=np.float64))
        why = f"{walk.status.value}{': ' + walk.reason if walk.reason else ''}"
    return f"robot {robot}: no walk to site {list(target.site)} ({why})"


def _undock_link(room: Room, roadmap: Roadmap, foot: Foothold, q_docked: FloatArray,
                 goals: list[FloatArray], plate: LargePlate, other: IntArray,
                 settings: RegripSettings) -> tuple[FloatArray, IntArray, int] | None:
    """When the milestone planner finds no free roadmap edge out of the walk's docking pose
    (the end just unlocked rests on its site, and every cloud of a move lifting it off takes
    the site's solid box: clouds are conservative by 2 mm, and the end is flush on it): the
    roadmap edges out of the docking milestone with that one box exempt, each checked
    against the rest of the room, the other robot, self-collision and the plate's slab
    exactly, then the milestone planner (milestones beside the plate checked exactly) from
    the edge's end to one of ``goals``. Returns the servo samples (S, 6) from the docking
    pose, their room cloud (without the released end's site box) and which goal, or
    ``None``."""
    index = default_index(roadmap)
    q0 = np.asarray(q_docked, dtype=np.float64)
    start = index.row_of_q(np.ascontiguousarray(cloud_q(foot, q0)))
    if start is None:
        return None
    arm = L.Arm(foot, settings.lift.connection)
    frame = arm.frames(q0[None])[0][0]
    site_box = tuple(np.round((frame[:3, 3] + frame[:3, 0] * BOX / 2) / BOX).astype(int))
    taken = {tuple(b) for b in np.asarray(other).reshape(-1, 3).tolist()}
    margin = 2 * BOX * settings.connect.clearance_step
    edges = np.nonzero(roadmap.src == start)[0]
    for e in edges[np.argsort(roadmap.duration[edges], kind="stable")]:
        q1 = q0 + model.wrap_angle(cloud_q(foot, roadmap.q_rad[int(roadmap.dst[e])]) - q0)
        samples, clouds, clean = _moves(foot, np.stack([q0, q1]), settings.lift)
        if not all(clean):
            continue
        cloud = np.unique(np.concatenate(clouds), axis=0)
        rest = np.array([b for b in cloud.tolist() if tuple(b) != site_box],
                        dtype=np.int64).reshape(-1, 3)
        if _bad_boxes(room, rest, taken):
            continue
        dense = _subdivided(samples, settings.connect.clearance_step)
        if (plate_gaps(plate, arm, dense) - margin).min() <= 0:
            continue
        link = roadmap_moves(room, roadmap, foot, q1, goals, other, settings.lift, plate,
                             settings.connect, exact_milestones=True)
        if isinstance(link, str):
            continue
        steps, j = link
        more, m_cloud = _roadmap_samples(foot, steps, settings.lift)
        return (np.concatenate([samples, more[1:]]),
                np.unique(np.concatenate([rest, m_cloud]), axis=0), j)
    return None


def _roadmap_samples(foothold: Foothold, path: FloatArray, settings: LiftSettings
                     ) -> tuple[FloatArray, IntArray]:
    """Servo samples (S, 6) of the moves through the milestones ``path`` (K, 6) and the room
    boxes they sweep."""
    if len(path) < 2:
        return path, np.zeros((0, 3), dtype=np.int64)
    traj = simulate_moves(path[:-1], path[1:], settings.motion)
    samples = [path[:1]] + [np.asarray(traj.q[i, 1:int(traj.n_samples[i])])
                            for i in range(len(path) - 1)]
    cs = replace(settings.cloud, motion=settings.motion)
    clouds = compute_clouds(cloud_q(foothold, path[:-1]), cloud_q(foothold, path[1:]),
                            settings.connection, cs)
    boxes = np.unique(np.concatenate([c.boxes for c in clouds]), axis=0)
    return np.concatenate(samples), cloud2world(foothold).apply(boxes)


def plan_regrip_lift(
    room: Room,
    plate: LargePlate,
    robots: tuple[LiftRobot, LiftRobot],
    lift: float,
    carry: tuple[float, float] = (0.0, 0.0),
    turn: float = 0.0,
    roadmap: Roadmap | None = None,
    settings: RegripSettings = DEFAULT_REGRIP,
) -> RegripResult:
    """Lift by ``lift`` (m), carry by ``carry`` (m), turn by ``turn`` (rad), put down, in
    legs with regrips (see the module docstring). ``roadmap``: the milestone roadmap of the
    connection the walks use (without it, a task that needs more than the robots' own
    footholds is ``out_of_reach``). The first leg starts from ``robots`` when their footholds
    can do it, else the robots walk to found stances first (their joints must then be
    milestones, or a grip of the plate: they depart from it first). Between legs each robot
    departs from its grip, walks and approaches its next grip by the planned connections of
    :mod:`roombots.room.lift_connect`."""
    t0 = time.perf_counter()
    shares = split_task(carry, turn, settings)
    n = len(shares)
    rest = plate.rest2world()
    poses = leg_poses(rest, shares)
    conns = tuple(r.connector for r in robots)
    connectors: tuple[str, str] = ("y-", "y+") if None in conns else (str(conns[0]),
                                                                     str(conns[1]))
    legs: list[RegripLeg] = []
    regrips: list[tuple[RobotWalk, ...]] = []
    current = (replace(robots[0], connector=connectors[0]),
               replace(robots[1], connector=connectors[1]))
    q_now = (np.asarray(current[0].q, dtype=np.float64),
             np.asarray(current[1].q, dtype=np.float64))
    grips: tuple[FloatArray | bool | None, ...] = (None, None)
    programs: list[str] = []

    def done(status: LiftStatus, reason: str) -> RegripResult:
        pe = max((lg.lift.max_position_error for lg in legs), default=math.inf)
        ae = max((lg.lift.max_angle_error for lg in legs), default=math.inf)
        return RegripResult(status, reason, tuple(legs), tuple(regrips), pe, ae,
                            "".join(programs), time.perf_counter() - t0)

    Option = tuple[LiftResult, tuple[LiftRobot, LiftRobot], tuple[RobotWalk, ...] | None, str]
    failure = [""]
    deepest = [-1]

    def options(k: int, current: tuple[LiftRobot, LiftRobot],
                q_now: tuple[FloatArray, FloatArray],
                grips: tuple[FloatArray | bool | None, ...]) -> Iterator[Option]:
        """Leg ``k``'s plans in order (the first is the greedy choice), lazily; the reason
        the last failed attempt gave in ``failure[0]`` when ``k`` is the deepest leg yet."""
        leg_plate = plate if k == 0 else plate_at_pose(plate, poses[k])
        heights = [lift, *[h for h in settings.heights if h < lift]]
        why = ""

        def fail(text: str) -> None:
            if k >= deepest[0]:
                deepest[0], failure[0] = k, text

        for h in heights:
            program = leg_program(h, shares[k][0], shares[k][1])
            if k == 0:
                r0 = plan_lift(room, leg_plate, current, program, settings.lift)
                if r0.ok:
                    yield r0, current, None, program
                    if not settings.backtrack:
                        return
                else:
                    why = f"leg 1 from the robots' footholds: {r0.status.value}: {r0.reason}"
            if roadmap is None:
                why = (why + "; " if why else "") + (
                    f"leg {k + 1}: needs a regrip (walks) and no roadmap was given")
                fail(why)
                continue
            if k == 0:
                grips = tuple(None if is_milestone(roadmap, r.foothold, q) else (
                    q if _holds(leg_plate, r, q, settings.lift) else False)
                    for r, q in zip(current, q_now, strict=True))
                if any(g is False for g in grips):
                    why += ("; leg 1: the robots' joints are neither milestones nor a grip "
                            "of the plate (they cannot walk)")
                    fail(why)
                    continue
            seeds = [np.asarray(r.q, dtype=np.float64) for r in current]
            reach = (_walk_reach(room, roadmap, leg_plate, current, q_now, settings)
                     if settings.walk_filter else None)
            found = find_stances(room, leg_plate, poses[k + 1], program, connectors, seeds,
                                 settings, current_sites=(current[0].foothold.site,
                                                          current[1].foothold.site),
                                 current_fixed=(current[0].foothold.fixed,
                                                current[1].foothold.fixed), reaches=reach)
            if isinstance(found, str):
                fail(f"leg {k + 1} (lift {h:g}): {found}")
                continue
            reason = ["no stance"]
            any_ok = False
            for walks, chosen, result in _regrips(room, roadmap, leg_plate, program, current,
                                                  q_now, grips,  # type: ignore[arg-type]
                                                  found, settings, reason):
                any_ok = True
                yield result, chosen, walks, program
                if not settings.backtrack:
                    return
            if not any_ok:
                fail(f"leg {k + 1} (lift {h:g}): {reason[0]}")
            elif settings.backtrack:
                continue
            return

    budget = [settings.backtrack]

    def solve(k: int, current: tuple[LiftRobot, LiftRobot],
              q_now: tuple[FloatArray, FloatArray],
              grips: tuple[FloatArray | bool | None, ...]) -> bool:
        if k == n:
            return True
        first = True
        for result, chosen, walks, program in options(k, current, q_now, grips):
            if not first:
                if budget[0] <= 0:
                    return False
                budget[0] -= 1
            first = False
            leg_plate = plate if k == 0 else plate_at_pose(plate, poses[k])
            mark = (len(legs), len(regrips), len(programs))
            if walks is not None:
                regrips.append(walks)
                programs.append(f"# regrip before leg {k + 1}\n" + "".join(
                    _regrip_comment(w) for w in walks))
            legs.append(RegripLeg(leg_plate, chosen, program, result))
            programs.append(f"# leg {k + 1}\n" + program)
            if solve(k + 1, chosen, (np.asarray(result.q[-1, 0]), np.asarray(result.q[-1, 1])),
                     _grip_of(result)):
                return True
            if not settings.backtrack:
                return False
            del legs[mark[0]:], regrips[mark[1]:], programs[mark[2]:]
        return False

    if not solve(0, current, q_now, grips):
        return done(LiftStatus.OUT_OF_REACH, failure[0])
    return done(LiftStatus.OK, f"{n} legs, both connectors on their plate connectors in "
                               f"every leg")
