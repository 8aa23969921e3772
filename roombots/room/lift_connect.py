"""Between a grip and the roadmap (issue 16, round 3): the departure after a leg and the
approach before the next one, planned instead of one direct servo move.

A grip pose is no milestone, so a robot that has put the plate down cannot start a walk from
it, and a walk cannot end on it. :func:`connect_grip` plans the connection, the docking
approach of report 2.3 reversed (``roombots.programs.docking``: the last centimetres along the
connector's normal):

1. **Retreat along the normal**: from the pose ``approach_height`` above the grip (where the
   lift's own departure ends and its approach begins) the end connector goes on straight up,
   the plate connector's normal, its frame kept (the lift's continuation: Newton on the grip
   frame moved up, 1 cm steps, no branch jump), to each height of ``heights``.
2. **To a milestone**: from each retreat pose, lowest first, one servo move to each of the
   ``n_milestones`` roadmap milestones nearest it in joint space (wrapped), nearest first.
3. **Checks** of every move (the retreat's and the one to the milestone, in the direction it
   is executed, under the motion law): its cloud (the kernel's) enters no solid box of the
   room and no box of ``solid`` (the other robot), it does not self-collide, the milestone's
   body takes no box of the lying plate (so that the walk can start or end there with the
   plate solid), and the **exact** clearance of the lying plate to every submodule (cube and
   ball, the motion between servo samples bounded and subdivided below ``clearance_step``) is
   positive: the plate is 1.6 mm thick and its boxes are the robot's working space near a
   grip, so a box test would refuse every pose above it.

The first connection that passes is returned (:class:`GripConnection`: the joint path, its
servo samples, its room cloud, the milestone, the retreat height), else why none did.
From the milestone, the walk (:func:`roombots.room.walk.plan_walk`, the milestone planner over
the roadmap in every foothold's root frame, with the lying plate and the other robot solid)
goes on; for an approach the walk ends at that milestone and the connection is executed
backwards (each move re-simulated in that direction and checked again).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from roombots import model
from roombots.clouds.api import compute_clouds
from roombots.model.constants import BOX, FloatArray, IntArray
from roombots.model.grid import U64
from roombots.model.motion import simulate_moves
from roombots.planning.lookup import default_index
from roombots.planning.planner import astar, free_edges, path_steps, valid_milestones
from roombots.planning.roadmap import Roadmap
from roombots.room.footholds import Foothold, cloud2world, cloud_q
from roombots.room.lift import _continue
from roombots.room.lift_chain import Arm, LiftSettings
from roombots.room.lift_checks import obb_gap
from roombots.room.lift_plate import LargePlate, grip2connector
from roombots.room.occupancy import foothold_occupancy
from roombots.room.room import Room

APPROACH = "approach"
DEPART = "depart"


@dataclass(frozen=True)
class ConnectSettings:
    """Parameters of :func:`connect_grip` (defaults beside them)."""

    heights: tuple[float, ...] = (0.0, 0.02, 0.04, 0.07, 0.10)
    """Retreat beyond the lift's own ``approach_height`` (m), tried lowest first."""
    retreat_step: float = 0.01
    """The retreat's waypoints this far apart along the normal (m)."""
    n_milestones: int = 24
    """Milestones nearest each retreat pose tried (one servo move each)."""
    clearance_step: float = 0.002
    """The plate's clearance is checked on servo samples subdivided until the joints turn
    by at most this much (rad, summed over the joints) between two checks (a submodule
    point then moves by at most ``4·BOX`` times that, the margin taken off the gap)."""

    def __post_init__(self) -> None:
        if not self.heights or any(not (math.isfinite(h) and 0 <= h <= 0.3)
                                   for h in self.heights):
            raise ValueError(f"heights: expected 1+ heights in [0, 0.3] m, got {self.heights}")
        if not 0 < self.retreat_step <= 0.05:
            raise ValueError(f"retreat_step: expected (0, 0.05] m, got {self.retreat_step}")
        if not 1 <= self.n_milestones <= 512:
            raise ValueError(f"n_milestones: expected 1..512, got {self.n_milestones}")
        if not 0 < self.clearance_step <= 0.05:
            raise ValueError(f"clearance_step: expected (0, 0.05] rad, got "
                             f"{self.clearance_step}")


DEFAULT_CONNECT = ConnectSettings()


@dataclass(frozen=True)
class GripConnection:
    """A planned connection between the pose above a grip and a milestone.

    ``path`` (K, 6): the waypoints (rad, forward order) in execution order (departure: from
    the pose above the grip to the milestone; approach: from the milestone to it);
    ``samples`` (S, 6): the servo samples of the moves through them; ``cloud`` (C, 3): the
    room boxes they sweep; ``milestone`` (6,); ``retreat`` (m): how far beyond the lift's
    approach height the end connector went up along the normal; ``tried``: moves checked."""

    direction: str
    path: FloatArray
    samples: FloatArray
    cloud: IntArray
    milestone: FloatArray
    retreat: float
    tried: int
    min_plate_gap: float


def grip_roll(plate: LargePlate, arm: Arm, q: FloatArray, connector: str,
              pose: FloatArray | None = None) -> int:
    """The grip roll (0..3) whose grip frame is nearest the arm's free connector at ``q``."""
    frame = arm.frames(np.asarray(q, dtype=np.float64)[None])[0][0]
    p = plate.rest2world() if pose is None else pose
    best, roll = math.inf, 0
    for r in range(4):
        tgt = p @ plate.connector2plate(connector) @ grip2connector(r)
        d = float(np.abs(tgt[:3, :3] - frame[:3, :3]).sum())
        if d < best:
            best, roll = d, r
    return roll


def retreat_path(plate: LargePlate, arm: Arm, q_grip: FloatArray, connector: str, roll: int,
                 up_to: float, settings: LiftSettings, step: float = 0.01,
                 start: float = 0.0) -> FloatArray:
    """Joint vectors (K, 6) from the grip ``q_grip`` (end connector on the lying plate's
    connector) with the end connector moved straight up along the normal, frame kept, to
    ``start``, ``start + step``, ... ``up_to`` m above it (K = 0 when the first fails; shorter
    when the chain cannot go on)."""
    rest = plate.rest2world()
    grip = rest @ plate.connector2plate(connector) @ grip2connector(roll)
    fine = np.arange(0.0025, up_to + 1e-9, 0.0025)
    targets = np.repeat(grip[None], len(fine), axis=0)
    targets[:, :3, 3] += fine[:, None] * rest[:3, 0][None]  # the plate's normal (its x)
    q0 = np.asarray(q_grip, dtype=np.float64)
    out: list[FloatArray] = []
    path = _continue(arm, targets, q0, settings, plate.passive_roll) if len(fine) else None
    if path is None:
        # the longest prefix that follows (halving)
        n = len(fine)
        while n > 1 and path is None:
            n //= 2
            path = _continue(arm, targets[:n], q0, settings, plate.passive_roll)
        if path is None:
            return np.zeros((0, 6))
        fine = fine[:n]
    want = np.arange(start, up_to + 1e-9, step)
    for h in want:
        k = int(np.argmin(np.abs(fine - h)))
        if abs(fine[k] - h) < 1e-6:
            out.append(path[k])
    return np.stack(out) if out else np.zeros((0, 6))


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


def plate_gaps(plate: LargePlate, arm: Arm, q: FloatArray, per_submodule: bool = False
               ) -> FloatArray:
    """Clearance (N,) of the lying plate to the nearest submodule of the arm at joint
    vectors (N, 6) (m; negative: they overlap), or to each submodule (N, 8) (the chain's
    order), each taken as its whole element's cube (in the submodule's frame) and ball, as
    the lift's own clearance check does (so a gripping element, whose other half is turned by
    S2, reads up to a few mm below zero on its grip)."""
    half = plate.half_extents
    pose = plate.rest2world()
    centre_pl = pose[:3, 3] - pose[:3, 0] * plate.thickness / 2
    _t, rot, centre = arm.frames(q)
    base = arm.base
    n = len(q)
    rot_w = base[:3, :3][None, None] @ rot
    cen_w = np.einsum("ab,tkb->tka", base[:3, :3], centre) + base[:3, 3]
    local = np.einsum("ji,tkj->tki", pose[:3, :3], cen_w - centre_pl[None, None, :])
    excess = np.maximum(np.abs(local) - half[None, None, :], 0.0)
    ball = np.linalg.norm(excess, axis=2) - model.BALL_RADIUS
    cube = obb_gap(cen_w.reshape(-1, 3), rot_w.reshape(-1, 3, 3),
                   np.full((n * 8, 3), model.HALF_CUBE), np.repeat(centre_pl[None], n * 8, 0),
                   np.repeat(pose[None, :3, :3], n * 8, 0), np.tile(half, (n * 8, 1))
                   ).reshape(n, 8)
    gaps: FloatArray = np.maximum(ball, cube)
    return gaps if per_submodule else np.asarray(gaps.min(axis=1))


def _subdivided(samples: FloatArray, step: float) -> FloatArray:
    """Servo samples (S, 6) with each step subdivided linearly (the joints move linearly
    within a servo step) until the joints turn by at most ``step`` (rad, summed)."""
    if len(samples) < 2:
        return samples
    d = np.abs(np.diff(samples, axis=0)).sum(axis=1)
    n = np.maximum(1, np.ceil(d / step).astype(np.int64))
    parts = [samples[:1]]
    for k in range(len(samples) - 1):
        f = (np.arange(1, n[k] + 1) / n[k])[:, None]
        parts.append(samples[k] + f * (samples[k + 1] - samples[k]))
    return np.concatenate(parts)


def _moves(foothold: Foothold, waypoints: FloatArray, settings: LiftSettings
           ) -> tuple[FloatArray, list[IntArray], list[bool]]:
    """Servo samples (S, 6) through ``waypoints`` (K, 6) (one move per pair), each move's
    room cloud and whether it is free of self-collision."""
    a, b = waypoints[:-1], waypoints[1:]
    traj = simulate_moves(a, b, settings.motion)
    samples = [waypoints[:1]]
    for i in range(len(a)):
        samples.append(np.asarray(traj.q[i, 1:int(traj.n_samples[i])]))
    cs = replace(settings.cloud, motion=settings.motion)
    clouds = compute_clouds(cloud_q(foothold, a), cloud_q(foothold, b), settings.connection,
                            cs)
    place = cloud2world(foothold)
    return (np.concatenate(samples), [place.apply(c.boxes) for c in clouds],
            [c.self_collision is None for c in clouds])


def _bad_boxes(room: Room, boxes: IntArray, taken: set[tuple[int, ...]]) -> list[int]:
    if len(boxes) == 0:
        return []
    bad = ~room.contains(boxes) | room.is_solid(boxes)
    hit = [b for b, x in zip(boxes.tolist(), bad, strict=True) if x or tuple(b) in taken]
    return hit[0] if hit else []


def connect_grip(room: Room, roadmap: Roadmap, foothold: Foothold, q_grip: FloatArray,
                 plate: LargePlate, connector: str, solid: IntArray, direction: str,
                 settings: LiftSettings, connect: ConnectSettings = DEFAULT_CONNECT,
                 roll: int | None = None) -> GripConnection | str:
    """The first connection :func:`connect_grips` finds, or why there is none."""
    out = connect_grips(room, roadmap, foothold, q_grip, plate, connector, solid, direction,
                        settings, connect, roll, 1)
    return out if isinstance(out, str) else out[0]


def connect_grips(room: Room, roadmap: Roadmap, foothold: Foothold, q_grip: FloatArray,
                  plate: LargePlate, connector: str, solid: IntArray, direction: str,
                  settings: LiftSettings, connect: ConnectSettings = DEFAULT_CONNECT,
                  roll: int | None = None, max_options: int = 1, from_grip: bool = False
                  ) -> list[GripConnection] | str:
    """Plan the connection between the grip ``q_grip`` (rad; the end connector on
    ``connector`` of ``plate`` lying where it is) and a roadmap milestone (see the module
    docstring). ``solid`` (M, 3): room boxes taken besides the room's own (the other robot).
    ``direction``: ``"depart"`` (grip -> milestone) or ``"approach"`` (milestone -> grip).
    The path starts (departure) or ends (approach) ``settings.approach_height`` above the
    grip, where the lift's own moves take over; with ``from_grip`` it starts (ends) on the
    grip itself (a robot holding the plate before any lift: the gripping element may touch
    the plate while its connector is within ``approach_height`` of the grip). Up to
    ``max_options`` connections (to different milestones, lowest retreat then nearest
    milestone first), or why none."""
    if direction not in (APPROACH, DEPART):
        raise ValueError(f"direction: expected 'approach' or 'depart', got {direction!r}")
    arm = Arm(foothold, settings.connection)
    q_grip = np.asarray(q_grip, dtype=np.float64)
    if roll is None:
        roll = grip_roll(plate, arm, q_grip, connector)
    h0 = settings.approach_height
    step = connect.retreat_step
    k0 = round(h0 / step)
    if abs(k0 * step - h0) > 1e-9:
        raise ValueError(f"connect.retreat_step: expected a divisor of approach_height = {h0} "
                         f"m, got {step}")
    ladder = np.concatenate([q_grip[None], retreat_path(
        plate, arm, q_grip, connector, roll, h0 + max(connect.heights), settings, step, step)])
    if len(ladder) <= k0:
        return f"no IK {h0} m above the grip"
    grip_at = (plate.rest2world() @ plate.connector2plate(connector) @ grip2connector(roll)
               )[:3, 3]
    taken = {tuple(b) for b in np.asarray(solid).reshape(-1, 3).tolist()}
    lying = {tuple(b) for b in plate.boxes().tolist()}
    counts = {"room": 0, "self": 0, "plate": 0, "plate_box": 0}
    last = ""
    tried = 0
    found: list[GripConnection] = []
    seen: set[tuple[float, ...]] = set()
    for h in connect.heights:
        k = round(h / step)
        if k0 + k >= len(ladder) or abs(k * step - h) > 1e-9:
            continue
        up = ladder[(0 if from_grip else k0):k0 + k + 1]
        for m in nearest_milestones(roadmap, foothold, up[-1], connect.n_milestones):
            mk = tuple(np.round(model.wrap_angle(m), 6).tolist())
            if mk in seen:
                continue
            body = np.concatenate([up, m[None]])
            if direction == APPROACH:
                body = body[::-1].copy()
            tried += 1
            m_boxes = _static_boxes(foothold, m, settings)
            if any(tuple(b) in lying for b in m_boxes.tolist()):
                counts["plate_box"] += 1
                last = "the milestone's body takes a box of the lying plate"
                continue
            samples, clouds, clean = _moves(foothold, body, settings)
            if not all(clean):
                counts["self"] += 1
                last = "a move self-collides"
                continue
            cloud = np.unique(np.concatenate(clouds), axis=0)
            hit = _bad_boxes(room, cloud, taken)
            if hit:
                counts["room"] += 1
                last = f"a move meets box {hit}"
                continue
            dense = _subdivided(samples, connect.clearance_step)
            gaps = plate_gaps(plate, arm, dense, per_submodule=True)
            if from_grip:  # the gripping element on and just above its grip
                near = np.linalg.norm(arm.frames(dense)[0][:, :3, 3] - grip_at, axis=1)
                gaps[near < h0 + 1e-6, 6:] = np.inf
            gap = gaps.min(axis=1) - 2 * BOX * connect.clearance_step
            if gap.min() <= 0:
                counts["plate"] += 1
                last = f"a submodule meets the plate (gap {gap.min() * 1e3:.2f} mm)"
                continue
            seen.add(mk)
            found.append(GripConnection(direction, body, samples, cloud, m, h, tried,
                                        float(gap.min())))
            if len(found) >= max_options:
                return found
    if found:
        return found
    return (f"no connection to a milestone ({tried} moves tried from retreats up to "
            f"{max(connect.heights) + h0:g} m: {counts['room']} meet the room or the other "
            f"robot, {counts['self']} self-collide, {counts['plate']} meet the plate, "
            f"{counts['plate_box']} end on a plate box; the last: {last})")


def _static_boxes(foothold: Foothold, q: FloatArray, settings: LiftSettings) -> IntArray:
    qc = cloud_q(foothold, q)[None]
    c = compute_clouds(qc, qc, settings.connection, settings.cloud)[0]
    return cloud2world(foothold).apply(c.boxes)


def body_boxes_many(footholds: Sequence[Foothold], qs: Sequence[FloatArray],
                    settings: LiftSettings) -> IntArray:
    """Room boxes (M, 3) robots standing still take (one per foothold and joints)."""
    parts = [_static_boxes(f, np.asarray(q, dtype=np.float64), settings)
             for f, q in zip(footholds, qs, strict=True)]
    return np.concatenate(parts) if parts else np.zeros((0, 3), dtype=np.int64)


def _occupancy(room: Room, roadmap: Roadmap, foothold: Foothold, solid: IntArray) -> U64:
    solid_b = np.asarray(solid, dtype=np.int64).reshape(-1, 3)
    grid = room.solid.copy()
    sb = solid_b[room.contains(solid_b)] if len(solid_b) else solid_b
    grid[sb[:, 0], sb[:, 1], sb[:, 2]] = True
    return foothold_occupancy(Room(room.shape, grid, room.site_carrying, room.name), foothold,
                              roadmap.grid)


def move_samples(steps: FloatArray, settings: LiftSettings) -> FloatArray:
    """Servo samples (S, 6) of the moves through the joint vectors ``steps`` (K, 6)."""
    if len(steps) < 2:
        return steps
    traj = simulate_moves(steps[:-1], steps[1:], settings.motion)
    return np.concatenate([steps[:1]] + [np.asarray(traj.q[i, 1:int(traj.n_samples[i])])
                                         for i in range(len(steps) - 1)])


def roadmap_moves(room: Room, roadmap: Roadmap, foothold: Foothold, q_from: FloatArray,
                  goals: Sequence[FloatArray], solid: IntArray, settings: LiftSettings,
                  plate: LargePlate | None = None, connect: ConnectSettings = DEFAULT_CONNECT,
                  exact_milestones: bool = False) -> tuple[FloatArray, int] | str:
    """The milestone planner in one foothold: the quickest roadmap path (edge durations) from
    the milestone ``q_from`` to the nearest of ``goals`` (milestones), the room with
    ``solid`` (M, 3) solid as well, in the foothold's cloud frame.

    Without ``plate``: :func:`roombots.planning.planner.astar` to each goal in turn. With
    ``plate`` (lying; its boxes not in ``solid``): near a grip the plate's boxes are the
    robot's working space (the slab is 1.6 mm thick), so a lazy Dijkstra over the roadmap:
    milestones whose elements take a plate box are not entered (an element centred in a box of
    the bottom row lies in the slab), edges whose cloud misses the plate's boxes are taken as
    the bitsets say (:func:`~roombots.planning.planner.free_edges`), and the others are
    checked against the slab exactly when the search first relaxes them
    (:func:`plate_gaps` on the servo samples, subdivided, the motion bound taken off). With
    ``exact_milestones`` a milestone with an element in a plate box is entered too when its
    body clears the slab (:func:`plate_gaps` > 0; e.g. an element on the floor in a box the
    plate only partly covers, beside the plate).
    Returns the joint path (K, 6) (rad, from ``q_from``) and which goal, or why none."""
    index = default_index(roadmap)
    start = index.row_of_q(np.ascontiguousarray(cloud_q(foothold, q_from)))
    if start is None:
        return "the start is no milestone"
    rows = [index.row_of_q(np.ascontiguousarray(cloud_q(foothold, g))) for g in goals]
    if plate is None:
        occ = _occupancy(room, roadmap, foothold, solid)
        why = "no goal"
        for j, row in enumerate(rows):
            if row is None:
                continue
            r = astar(roadmap, start, row, occ, "time")
            if r.found:
                steps = path_steps(roadmap, r.edge_ids, cloud_q(foothold, q_from))
                return cloud_q(foothold, steps), j
            why = r.status.value
        return f"the milestone planner finds no path ({why})"
    lying = plate.boxes()
    occ_free = _occupancy(room, roadmap, foothold, solid)
    occ_plate = _occupancy(room, roadmap, foothold, np.concatenate(
        [np.asarray(solid, dtype=np.int64).reshape(-1, 3), lying]))
    usable = free_edges(roadmap, occ_free)
    clear = free_edges(roadmap, occ_plate)
    valid = valid_milestones(roadmap, occ_plate)
    valid_free = valid_milestones(roadmap, occ_free) if exact_milestones else valid
    milestone_clear: dict[int, bool] = {}
    goal_of = {int(r): j for j, r in enumerate(rows) if r is not None}
    if not goal_of:
        return "no goal is a milestone"
    arm = Arm(foothold, settings.connection)
    order = np.argsort(roadmap.src, kind="stable")
    src_sorted = roadmap.src[order]
    offsets = np.searchsorted(src_sorted, np.arange(roadmap.n_milestones + 1))
    dist = {int(start): 0.0}
    pred: dict[int, int] = {}
    heap = [(0.0, int(start))]
    done: set[int] = set()
    exact = 0
    while heap:
        d, u = heapq.heappop(heap)
        if u in done:
            continue
        done.add(u)
        if u in goal_of:
            j, edges = goal_of[u], []
            while u != start:
                edges.append(pred[u])
                u = int(roadmap.src[pred[u]])
            steps = path_steps(roadmap, np.array(edges[::-1], dtype=np.int64),
                               cloud_q(foothold, q_from))
            return cloud_q(foothold, steps), j
        for e in order[offsets[u]:offsets[u + 1]]:
            v = int(roadmap.dst[e])
            if v in done or not usable[e] or not valid_free[v]:
                continue
            if not valid[v]:
                if v not in milestone_clear:
                    qv = cloud_q(foothold, roadmap.q_rad[v])
                    milestone_clear[v] = bool(plate_gaps(plate, arm, qv[None])[0] > 0)
                if not milestone_clear[v]:
                    continue
            nd = d + float(roadmap.duration[e])
            if nd >= dist.get(v, math.inf):
                continue
            if not clear[e]:
                a = roadmap.q_rad[u]
                b = a + model.wrap_angle(roadmap.q_rad[v] - a)
                qa, qb = cloud_q(foothold, a), cloud_q(foothold, b)
                dense = _subdivided(move_samples(np.stack([qa, qb]), settings),
                                    connect.clearance_step)
                exact += 1
                if (plate_gaps(plate, arm, dense) - 2 * BOX * connect.clearance_step).min() <= 0:
                    continue
            dist[v] = nd
            pred[v] = int(e)
            heapq.heappush(heap, (nd, v))
    return (f"the milestone planner finds no path ({len(done)} milestones reached, {exact} "
            f"moves checked against the plate exactly)")
