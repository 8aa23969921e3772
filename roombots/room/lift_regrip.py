"""A cooperative lift in legs with regrips (issue 16): when one stance cannot reach.

From fixed footholds a pair can lift a plate, carry it a few centimetres and turn it by
about ±8° (docs/lift.md, the measured envelope): each robot's chain reaches 3 boxes. A larger
task (lift 20 cm, carry 30 cm, turn 90°) is done the way Roombots would: in **legs**. Each leg
is one :func:`roombots.room.lift.plan_lift` (grip, lift, a part of the carry and of the turn,
put the plate down on the floor at an intermediate pose); between legs each robot releases
the plate and **walks** (:func:`roombots.room.walk.plan_walk`, with the lying plate and the
other robot solid) to a new floor foothold from which the next leg is reachable, and the pair
grips again.

1. **Legs**: the task's carry and turn are split evenly into ``n`` legs, ``n`` the least
   number for which each leg carries at most ``max_carry_per_leg`` and turns at most
   ``max_turn_per_leg``; leg ``k`` lifts by the task's height (lower heights from
   ``heights`` are tried when a leg fails at it), carries and turns its share and puts the
   plate down where the next leg picks it up.
2. **Stances**: for each leg the floor sites around where the plate's connectors are (at
   the leg's pick-up and put-down poses) are searched: per robot, the sites whose box centre
   is ``reach_min``..``reach_max`` boxes horizontally from the connector, away from the
   plate, each of the 4 site rolls, kept if the arm alone follows the leg (grip and
   continuation, :func:`roombots.room.lift._candidates` / ``_continue``); then pairs, nearest
   the working set-up's 1.5 boxes first, are planned in full (clouds and collisions on) with
   both robots already holding, until one is ``ok``.
3. **Walks**: after a leg, each robot in turn goes back to the milestone it gripped from
   (the servo move from its departure pose, its cloud checked against the room, the lying
   plate and the other robot), walks to its next stance site (either end may lock there;
   then the other end unlocks), and the next leg is planned from there (its approach
   included). Robot 0 walks first, then robot 1, each with the other's body solid.

The result carries every leg (its :class:`~roombots.room.lift.LiftResult`: both
trajectories, plate poses, clouds, constraint errors), every walk (the walk's steps), the
largest constraint error over all legs and the program (the legs' lift programs with the
walks' programs between them).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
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
from roombots.room.lift_plate import LargePlate, turn_about_z
from roombots.room.lift_program import parse_lift_program
from roombots.room.room import Room
from roombots.room.walk import (
    DEFAULT_WALK,
    LockStep,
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
    heights: tuple[float, ...] = (0.1, 0.05)
    """Lift heights tried (after the task's own) when a leg fails at the task's height."""
    reach_min: float = 1.0
    reach_max: float = 2.2
    """Sites searched: box centres this far (boxes, horizontally) from a plate connector."""
    max_stances: int = 8
    """Full plans (clouds on) tried per leg."""
    min_sites: int = 2
    """Per robot, sites are also tried with :func:`solve_ik` (slower) until this many
    follow the leg."""
    lift: LiftSettings = field(default_factory=lambda: DEFAULT_LIFT)
    walk: WalkSettings = field(default_factory=lambda: DEFAULT_WALK)

    def __post_init__(self) -> None:
        if not (0 < self.max_turn_per_leg <= math.pi and 0 < self.max_carry_per_leg <= 1):
            raise ValueError("max_turn_per_leg / max_carry_per_leg: expected (0, π] rad and "
                             f"(0, 1] m, got {self.max_turn_per_leg}, {self.max_carry_per_leg}")
        if not 1 <= self.max_legs <= 64:
            raise ValueError(f"max_legs: expected 1..64, got {self.max_legs}")


DEFAULT_REGRIP = RegripSettings()


@dataclass(frozen=True)
class RobotWalk:
    """One robot's regrip between two legs: the servo move back to a milestone
    (``return_q`` (K, 6), rad, from its departure pose), the walk, the end it unlocks after
    the walk's last lock, and the foothold and joints it stands on then."""

    robot: int
    return_q: FloatArray
    return_cloud: IntArray
    walk: WalkResult
    unlock: Fixed | None
    foothold: Foothold
    q: FloatArray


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
    ``max_turn_per_leg``, then the carry in equal legs of at most ``max_carry_per_leg`` (a
    carry is done once the plate is turned, so that a carry across the robots' axis at the
    end stays across it; at least one leg)."""
    c = np.asarray(carry, dtype=np.float64)
    n_t = math.ceil(abs(turn) / settings.max_turn_per_leg - 1e-9) if turn else 0
    n_c = math.ceil(float(np.linalg.norm(c)) / settings.max_carry_per_leg - 1e-9) \
        if np.abs(c).max() > 0 else 0
    if n_t + n_c > settings.max_legs:
        raise ValueError(f"target: expected at most max_legs = {settings.max_legs} legs, the "
                         f"carry and turn need {n_t + n_c}")
    out: list[tuple[FloatArray, float]] = [(np.zeros(2), turn / n_t) for _ in range(n_t)]
    out += [(c / n_c, 0.0) for _ in range(n_c)]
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


def find_stances(room: Room, plate: LargePlate, end_pose: FloatArray, program: str,
                connectors: tuple[str, str], seeds: Sequence[FloatArray],
                settings: RegripSettings,
                avoid: tuple[set[tuple[int, int]], set[tuple[int, int]]] = (set(), set()),
                current_sites: tuple[tuple[int, ...], tuple[int, ...]] = ((), ())
                ) -> list[tuple[LiftRobot, LiftRobot]] | str:
    """Pairs of stances (robots holding the plate at the leg's start) whose full plan
    (clouds on) is ``ok`` (at most 3), or why none was found."""
    per_arm: list[list[tuple[float, LiftRobot]]] = []
    for i in range(2):
        found: list[tuple[float, LiftRobot]] = []
        for score, site in stance_candidates(room, plate, end_pose, connectors[i], settings,
                                             avoid[i]):
            foot = Foothold.on(room, Fixed.C0X, site)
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
    pairs = sorted(((a[0] + b[0] - 0.5 * (a[1].foothold.site[:3] == current_sites[0])
                     - 0.5 * (b[1].foothold.site[:3] == current_sites[1]), ia, ib)
                    for ia, a in enumerate(per_arm[0])
                    for ib, b in enumerate(per_arm[1])), key=lambda p: p[0])
    last = "no pair of stances tried"
    ok: list[tuple[LiftRobot, LiftRobot]] = []
    for _s, ia, ib in pairs[:settings.max_stances]:
        ra, rb = per_arm[0][ia][1], per_arm[1][ib][1]
        if ra.foothold.site[:2] == rb.foothold.site[:2]:
            continue
        r = plan_lift(room, plate, (ra, rb), program, settings.lift)
        if r.ok:
            ok.append((ra, rb))
            if len(ok) >= 3:
                break
        else:
            last = f"{r.status.value}: {r.reason}"
    if ok:
        return ok
    return f"no pair of stances works ({min(len(pairs), settings.max_stances)} tried; " \
           f"last: {last})"


# --- Walks between legs ---------------------------------------------------------------------


def body_boxes(foothold: Foothold, q: FloatArray, settings: LiftSettings) -> IntArray:
    """Room boxes (M, 3) a robot standing still at ``q`` takes."""
    qc = cloud_q(foothold, q)[None]
    c = compute_clouds(qc, qc, settings.connection, settings.cloud)[0]
    return cloud2world(foothold).apply(c.boxes)


def _servo_cloud(foothold: Foothold, qa: FloatArray, qb: FloatArray, settings: LiftSettings
                 ) -> tuple[FloatArray, IntArray, bool]:
    traj = simulate_moves(qa[None], qb[None], settings.motion)
    samples = np.asarray(traj.q[0, :int(traj.n_samples[0])])
    c = compute_clouds(cloud_q(foothold, qa)[None], cloud_q(foothold, qb)[None],
                       settings.connection, replace(settings.cloud, motion=settings.motion))[0]
    return samples, cloud2world(foothold).apply(c.boxes), c.self_collision is None


def _solid_or_taken(room: Room, boxes: IntArray, taken: set[tuple[int, ...]]) -> list[int]:
    if len(boxes) == 0:
        return []
    bad = ~room.contains(boxes) | room.is_solid(boxes)
    hit = [b for b, x in zip(boxes.tolist(), bad, strict=True) if x or tuple(b) in taken]
    return hit[0] if hit else []


def regrip_robot(room: Room, roadmap: Roadmap, robot: int, foothold: Foothold,
                 q_depart: FloatArray, q_milestone: FloatArray, goal_site: tuple[int, ...],
                 solid: IntArray, settings: RegripSettings) -> RobotWalk | str:
    """Robot ``robot``: back from its departure pose to ``q_milestone``, then a walk to
    ``goal_site`` (any end, any roll) with ``solid`` (the plate, the other robot) solid,
    then the other end unlocks. A :class:`RobotWalk` or why not."""
    taken = {tuple(b) for b in np.asarray(solid).reshape(-1, 3).tolist()}
    samples, cloud, clean = _servo_cloud(foothold, q_depart, q_milestone, settings.lift)
    if not clean:
        return f"robot {robot}: the move back to a milestone self-collides"
    hit = _solid_or_taken(room, cloud, taken)
    if hit:
        return f"robot {robot}: the move back to a milestone meets box {hit}"
    if tuple(foothold.site[:3]) == tuple(goal_site[:3]) and \
            tuple(foothold.site[3:6]) == tuple(goal_site[3:6]):
        return RobotWalk(robot, samples, cloud, _no_walk(), None, foothold, q_milestone)
    start = WalkStart(foothold.fixed, foothold.site, q_milestone)
    walk = plan_walk(room, start, WalkGoal(tuple(goal_site[:6])), roadmap, settings.walk,
                     settings.lift.cloud, extra_solid=np.asarray(solid).reshape(-1, 3))
    if not walk.found or walk.final_q_rad is None:
        return f"robot {robot}: no walk to site {list(goal_site[:6])} ({walk.status.value}" \
               f"{': ' + walk.reason if walk.reason else ''})"
    last_lock = next(s for s in reversed(walk.steps) if isinstance(s, LockStep))
    locked = last_lock.connector
    other = Fixed.C3X if locked is Fixed.C0X else Fixed.C0X
    return RobotWalk(robot, samples, cloud, walk, other, Foothold(locked, last_lock.site),
                     np.asarray(walk.final_q_rad, dtype=np.float64))


def _no_walk() -> WalkResult:
    from roombots.room.walk import WalkStatus

    return WalkResult(WalkStatus.FOUND, (), "", 0.0, 0.0, 0, 0, 0, 0.0, True, True)


def nearest_milestones(roadmap: Roadmap, foothold: Foothold, q: FloatArray, k: int
                       ) -> list[FloatArray]:
    """The ``k`` roadmap milestones (rad, forward order, each the equivalent nearest ``q``)
    nearest ``q`` in joint space (wrapped L1), nearest first."""
    qs = np.asarray(roadmap.q_rad)
    qc = cloud_q(foothold, q)
    d = np.abs(model.wrap_angle(qs - qc[None])).sum(axis=1)
    out: list[FloatArray] = []
    for row in np.argsort(d, kind="stable")[:k]:
        m = cloud_q(foothold, qs[int(row)])
        out.append(np.asarray(q + model.wrap_angle(m - q)))
    return out


def nearest_milestone(roadmap: Roadmap, foothold: Foothold, q: FloatArray) -> FloatArray:
    """The roadmap milestone (rad, forward order) nearest ``q`` in joint space (wrapped)."""
    qs = np.asarray(roadmap.q_rad)
    qc = cloud_q(foothold, q)
    d = np.abs(model.wrap_angle(qs - qc[None])).sum(axis=1)
    best = qs[int(np.argmin(d))]
    out = cloud_q(foothold, best)
    return np.asarray(q + model.wrap_angle(out - q))


# --- The planner ----------------------------------------------------------------------------


def is_milestone(roadmap: Roadmap, foothold: Foothold, q: FloatArray) -> bool:
    return default_index(roadmap).row_of_q(
        np.ascontiguousarray(cloud_q(foothold, q), dtype=np.float64)) is not None


def _regrip(room: Room, roadmap: Roadmap, plate: LargePlate, program: str,
            current: tuple[LiftRobot, LiftRobot], q_now: tuple[FloatArray, FloatArray],
            milestones: tuple[FloatArray, FloatArray], stances: list[tuple[LiftRobot, LiftRobot]],
            settings: RegripSettings
            ) -> tuple[tuple[RobotWalk, RobotWalk], tuple[LiftRobot, LiftRobot], LiftResult] | str:
    """Both robots back to a milestone, then walks to the first stance from which the leg
    (approach included) is ``ok``."""
    lying = plate.boxes()
    feet = (current[0].foothold, current[1].foothold)
    # back to the milestones, robot 0 first (robot 1 still at its pose), then robot 1
    backs: list[tuple[FloatArray, IntArray]] = []
    ms = list(milestones)
    for i in range(2):
        o = 1 - i
        q_other = ms[o] if i == 1 else q_now[o]
        solid = np.concatenate([lying, body_boxes(feet[o], q_other, settings.lift)])
        taken = {tuple(b) for b in solid.tolist()}
        why = ""
        options = [ms[i]] + [m for m in nearest_milestones(roadmap, feet[i], q_now[i], 8)
                             if np.abs(m - ms[i]).max() > 1e-9]
        # and the upright I shape, then the U shape (end back on the floor), if milestones
        for shape in ((0, 0, 0, 0, 0, 0), (0, 0, 1, 1, 0, 0)):
            m_s: FloatArray = np.asarray(q_now[i] + model.wrap_angle(
                model.rad_from_move(np.array(shape, dtype=float)) - q_now[i]))
            if is_milestone(roadmap, feet[i], m_s):
                options.append(m_s)
        for m in options:
            samples, cloud, clean = _servo_cloud(feet[i], q_now[i], m, settings.lift)
            hit = _solid_or_taken(room, cloud, taken)
            if clean and not hit:
                backs.append((samples, cloud))
                ms[i] = m
                break
            why = "self-collides" if not clean else f"meets box {hit}"
        else:
            return f"robot {i}: every move back to one of the {len(options)} nearest " \
                   f"milestones collides (the last {why})"
    milestones = (ms[0], ms[1])
    last = "no stance"
    for stance in stances:
        walks: list[RobotWalk] = []
        pose = list(milestones)
        where = list(feet)
        for i in range(2):
            o = 1 - i
            solid = np.concatenate([lying, body_boxes(where[o], pose[o], settings.lift)])
            target = stance[i].foothold
            w = _walk_to(room, roadmap, i, where[i], pose[i], target, np.asarray(stance[i].q),
                         solid, backs[i], settings)
            if isinstance(w, str):
                last = w
                break
            walks.append(w)
            where[i], pose[i] = w.foothold, w.q
        if len(walks) < 2:
            continue
        robots = (LiftRobot(where[0], tuple(pose[0]), stance[0].connector),
                  LiftRobot(where[1], tuple(pose[1]), stance[1].connector))
        r = plan_lift(room, plate, robots, program, settings.lift)
        if r.ok:
            return (walks[0], walks[1]), robots, r
        last = f"after the walks, {r.status.value}: {r.reason}"
    return last


def _walk_to(room: Room, roadmap: Roadmap, robot: int, foothold: Foothold, q: FloatArray,
             target: Foothold, q_grip: FloatArray, solid: IntArray,
             back: tuple[FloatArray, IntArray], settings: RegripSettings) -> RobotWalk | str:
    """A walk of ``robot`` from (foothold, milestone q) that ends with C0X locked on the
    target site (at the milestone nearest the grip when it can), then C3X unlocked."""
    if foothold == target:
        return RobotWalk(robot, back[0], back[1], _no_walk(), None, foothold, q)
    start = WalkStart(foothold.fixed, foothold.site, q)
    goal_q = nearest_milestone(roadmap, target, q_grip)
    why = ""
    for gq in (goal_q, None):
        walk = plan_walk(room, start, WalkGoal(tuple(target.site), Fixed.C0X, gq), roadmap,
                         settings.walk, settings.lift.cloud, extra_solid=solid)
        if walk.found and walk.final_q_rad is not None:
            return RobotWalk(robot, back[0], back[1], walk, Fixed.C3X, target,
                             np.asarray(walk.final_q_rad, dtype=np.float64))
        why = f"{walk.status.value}{': ' + walk.reason if walk.reason else ''}"
    return f"robot {robot}: no walk to site {list(target.site)} ({why})"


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
    milestones). After a leg, each robot goes back to the milestone it approached from (the
    nearest milestone to its grip when it started holding)."""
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
    milestones = q_now
    programs: list[str] = []

    def done(status: LiftStatus, reason: str) -> RegripResult:
        pe = max((lg.lift.max_position_error for lg in legs), default=math.inf)
        ae = max((lg.lift.max_angle_error for lg in legs), default=math.inf)
        return RegripResult(status, reason, tuple(legs), tuple(regrips), pe, ae,
                            "".join(programs), time.perf_counter() - t0)

    for k in range(n):
        leg_plate = plate if k == 0 else plate_at_pose(plate, poses[k])
        heights = [lift, *[h for h in settings.heights if h < lift]]
        result: LiftResult | None = None
        chosen: tuple[LiftRobot, LiftRobot] | None = None
        why = ""
        for h in heights:
            program = leg_program(h, shares[k][0], shares[k][1])
            if k == 0:
                r0 = plan_lift(room, leg_plate, current, program, settings.lift)
                if r0.ok:
                    result, chosen = r0, current
                    break
                why = f"leg 1 from the robots' footholds: {r0.status.value}: {r0.reason}"
            if roadmap is None:
                why = (why + "; " if why else "") + (
                    f"leg {k + 1}: needs a regrip (walks) and no roadmap was given")
                continue
            if k == 0 and not all(is_milestone(roadmap, r.foothold, q)
                                  for r, q in zip(current, q_now, strict=True)):
                why += "; leg 1: the robots' joints are not milestones (they cannot walk)"
                continue
            seeds = [np.asarray(r.q, dtype=np.float64) for r in current]
            found = find_stances(room, leg_plate, poses[k + 1], program, connectors, seeds,
                                 settings, current_sites=(current[0].foothold.site[:3],
                                                          current[1].foothold.site[:3]))
            if isinstance(found, str):
                why = f"leg {k + 1} (lift {h:g}): {found}"
                continue
            rg = _regrip(room, roadmap, leg_plate, program, current, q_now, milestones, found,
                         settings)
            if isinstance(rg, str):
                why = f"leg {k + 1} (lift {h:g}): {rg}"
                continue
            walks, chosen, result = rg
            regrips.append(walks)
            programs.append(f"# regrip before leg {k + 1}\n" + "".join(
                f"# robot {w.robot}: walk to site {list(w.foothold.site)}\n" for w in walks))
            break
        if result is None or chosen is None:
            return done(LiftStatus.OUT_OF_REACH, why)
        legs.append(RegripLeg(leg_plate, chosen, program, result))
        programs.append(f"# leg {k + 1}\n" + program)
        current = chosen
        q_now = (np.asarray(result.q[-1, 0]), np.asarray(result.q[-1, 1]))
        milestones = tuple(  # type: ignore[assignment]
            np.asarray(r.q, dtype=np.float64) if roadmap is not None and is_milestone(
                roadmap, r.foothold, np.asarray(r.q, dtype=np.float64))
            else (nearest_milestone(roadmap, r.foothold, np.asarray(r.q, dtype=np.float64))
                  if roadmap is not None else np.asarray(r.q, dtype=np.float64))
            for r in chosen)
    return done(LiftStatus.OK, f"{n} legs, both connectors on their plate connectors in "
                               f"every leg")
