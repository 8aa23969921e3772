"""Passive plates (report 2.5): their geometry, the boxes they occupy and sweep, the hand-over.

A plate is a square slab ``PLATE_SIZE`` = 0.22 × 0.22 × 0.0016 m with one connector at
the centre of its top face. **Plate frame** (``plate2world``, (4, 4)): origin at that
connector, x = the connector's outward normal (up for a plate lying on the floor),
y and z along the plate's edges; the slab is ``-t <= x <= 0``, ``|y|, |z| <= a/2``.

- A plate **lying** on the floor is an obstacle: :func:`plate_boxes` gives the boxes whose
  interior it enters by more than the tolerance (the exact separating-axis test of a
  box against a box).
- A plate **held** by a connector is part of the moving body: it is locked face to face
  with the connector, so its frame is the connector frame turned by π about the
  connector's third axis (:data:`PLATE2CONNECTOR`); the slab lies in front of the
  connector, ``0 <= x <= t`` in the connector frame. :func:`swept_plate_boxes` gives the
  boxes it sweeps during a move, conservatively (the motion between samples is
  bounded: every sample's slab is inflated by half the largest displacement of a plate
  point to the next sample, and the samples are subdivided until that is below the
  accuracy).
- :func:`handover_program` builds the instruction program of the hand-over of 2.5.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.model.backward import backward_kinematics
from roombots.model.constants import BOX, HALF_CUBE, Connection, FloatArray, IntArray
from roombots.model.ik import IKResult, IKSettings
from roombots.model.kinematics import Kinematics, as_joint_batch, forward_kinematics
from roombots.model.motion import DEFAULT_MOTION, MotionSettings, simulate_moves

if TYPE_CHECKING:
    from roombots.programs.runner import ProgramResult

PLATE_SIDE: float = model.PLATE_SIZE[0]
"""Side of the square plate (m)."""
PLATE_THICKNESS: float = model.PLATE_SIZE[2]
"""Thickness of the plate (m)."""

_DEBUG = False

PLATE_IK = IKSettings(position_tolerance=1e-5, orientation_tolerance=1e-5)
"""IK settings for plate poses: a plate lies flush on the floor, so the end connector must
sit on it to well under the cloud's contact margin (0.1 mm)."""

PLATE2CONNECTOR = np.diag([-1.0, -1.0, 1.0, 1.0])
"""Pose of a held plate's frame in the holding connector's frame, (4, 4): a half turn
about the connector's third axis (normals opposite, face to face)."""


@dataclass(frozen=True)
class PlateSettings:
    """Parameters of plate handling (defaults beside them)."""

    side: float = PLATE_SIDE
    thickness: float = PLATE_THICKNESS
    grab_distance: float = 0.006
    """``grab`` needs a plate connector within this distance of the free end (m)."""
    grab_angle: float = 0.1
    """... and the two normals opposite within this angle (rad)."""
    contact_distance: float = 0.02
    """A lying plate is not an obstacle for a move that starts or ends with the free end
    connector this close to its connector, facing it (docking onto it, leaving it) (m)."""
    tolerance: float = 0.0
    """A box counts when the plate enters it by more than this (m)."""
    accuracy: float = 0.002
    """Swept boxes: a box is only added if the plate comes within about this of it (m)."""
    contact_margin: float = 1e-4
    """Contact that enters a box by less than this (m) on top of ``tolerance`` does not count
    (a plate lying flush on the floor is not in the floor's boxes), as in
    :class:`roombots.clouds.api.CloudSettings`."""

    def __post_init__(self) -> None:
        for name in ("side", "thickness", "grab_distance", "grab_angle", "accuracy",
                     "contact_distance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: expected a finite number > 0, got {value!r}")
        if not self.tolerance >= 0:
            raise ValueError(f"tolerance: expected >= 0 m, got {self.tolerance}")
        if not 0 <= self.contact_margin <= self.accuracy / 2:
            raise ValueError(f"contact_margin: expected 0..accuracy/2 m, got "
                             f"{self.contact_margin}")

    @property
    def box_tolerance(self) -> float:
        """What a box is shrunk by before the overlap test (m)."""
        return self.tolerance + self.contact_margin

    @property
    def half_extents(self) -> FloatArray:
        """Half extents of the slab along the plate frame's axes, shape (3,)."""
        return np.array([self.thickness / 2, self.side / 2, self.side / 2])


DEFAULT_PLATES = PlateSettings()


def plate_on_floor(
    box: npt.ArrayLike, roll: float = 0.0, settings: PlateSettings = DEFAULT_PLATES
) -> FloatArray:
    """``plate2world`` (4, 4) of a plate lying on the floor under box ``(x, y, z)``.

    The floor under a box is its bottom side, at height ``(z - 1/2)·BOX``; the plate's
    connector is at the centre of its top face, ``thickness`` above it; ``roll`` (π/2
    units) turns the plate about +z.
    """
    b = np.asarray(box, dtype=np.float64)
    if b.shape != (3,) or not np.all(np.isfinite(b)):
        raise ValueError(f"box: expected 3 finite numbers, got {np.asarray(box).tolist()}")
    if not math.isfinite(roll):
        raise ValueError(f"roll: expected a finite number, got {roll}")
    r = roll * math.pi / 2
    c, s = math.cos(r), math.sin(r)
    t = np.eye(4)
    t[:3, :3] = np.array([[0.0, c, -s], [0.0, s, c], [1.0, 0.0, 0.0]])
    t[:3, 3] = [b[0] * BOX, b[1] * BOX, (b[2] - 0.5) * BOX + settings.thickness]
    return t


def slab_obb(plate2world: FloatArray, settings: PlateSettings = DEFAULT_PLATES
             ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Centres (K, 3), rotations (K, 3, 3) and half extents (3,) of plates (K, 4, 4) or (4, 4)."""
    t = np.asarray(plate2world, dtype=np.float64).reshape(-1, 4, 4)
    rot = t[:, :3, :3]
    centre = t[:, :3, 3] - rot[:, :, 0] * (settings.thickness / 2)
    return centre, rot, settings.half_extents


def obb_box_overlap(
    centre: FloatArray, rot: FloatArray, half: FloatArray, boxes: IntArray, tolerance: float
) -> npt.NDArray[np.bool_]:
    """Whether each oriented box enters grid box ``boxes`` by more than ``tolerance``.

    ``centre`` (K, 3), ``rot`` (K, 3, 3) (columns = the box's axes), ``half`` (K, 3),
    ``boxes`` (K, 3) integer grid boxes; exact separating-axis test (15 axes) of the
    oriented box against the grid box shrunk by ``tolerance``. Returns (K,).
    """
    e = BOX / 2 - tolerance
    d = centre - boxes * BOX
    axes_a = np.broadcast_to(np.eye(3), rot.shape)  # grid axes as rows
    axes_b = rot.swapaxes(1, 2)  # OBB axes as rows
    cross = np.cross(axes_a[:, :, None, :], axes_b[:, None, :, :]).reshape(len(d), 9, 3)
    axes = np.concatenate([axes_a, axes_b, cross], axis=1)  # (K, 15, 3)
    norm = np.linalg.norm(axes, axis=2)
    valid = norm > 1e-9
    axes = axes / np.where(valid, norm, 1.0)[:, :, None]
    dist = np.abs(np.einsum("kad,kd->ka", axes, d))
    r_grid = e * np.abs(axes).sum(axis=2)
    r_obb = np.einsum("kab,kb->ka", np.abs(axes @ rot), half)
    separated = valid & (dist >= r_grid + r_obb - 1e-12)
    return ~separated.any(axis=1)


_OFFSETS = np.array(np.meshgrid(*[np.arange(-3, 4)] * 3, indexing="ij")).reshape(3, -1).T


def obb_boxes(
    centre: FloatArray, rot: FloatArray, half: FloatArray, tolerance: float = 0.0
) -> IntArray:
    """Grid boxes entered (by more than ``tolerance``) by any of K oriented boxes.

    ``centre`` (K, 3), ``rot`` (K, 3, 3), ``half`` (K, 3) or (3,) (each half extent below
    ``1.5·BOX``). Returns the boxes (M, 3), sorted, without duplicates.
    """
    c = np.asarray(centre, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(rot, dtype=np.float64).reshape(-1, 3, 3)
    h = np.broadcast_to(np.asarray(half, dtype=np.float64), c.shape)
    if np.any(h >= 1.5 * BOX):
        raise ValueError(f"half: expected half extents below {1.5 * BOX} m, got {h.max()}")
    # Axis-aligned bounds first (cheap), then the exact test on what is left.
    reach = np.einsum("kij,kj->ki", np.abs(r), h)
    base = np.rint(c / BOX).astype(np.int64)
    cand = base[:, None, :] + _OFFSETS[None]
    lo = (c - reach)[:, None, :]
    hi = (c + reach)[:, None, :]
    e = BOX / 2 - tolerance
    aabb = ((cand * BOX + e > lo) & (cand * BOX - e < hi)).all(axis=2)
    k_idx, o_idx = np.nonzero(aabb)
    if len(k_idx) == 0:
        return np.zeros((0, 3), dtype=np.int64)
    boxes = cand[k_idx, o_idx]
    hit = obb_box_overlap(c[k_idx], r[k_idx], h[k_idx], boxes, tolerance)
    out = boxes[hit]
    if len(out) == 0:
        return np.zeros((0, 3), dtype=np.int64)
    return np.unique(out, axis=0)


def plate_boxes(plate2world: npt.ArrayLike, settings: PlateSettings = DEFAULT_PLATES) -> IntArray:
    """Boxes (M, 3) whose interior a plate at ``plate2world`` (4, 4) enters."""
    centre, rot, half = slab_obb(np.asarray(plate2world, dtype=np.float64), settings)
    return obb_boxes(centre, rot, half, settings.box_tolerance)


# --- Held plates ------------------------------------------------------------------


def chain_kinematics(q: FloatArray, connection: Connection | str, backward: bool) -> Kinematics:
    """Kinematics of ``q`` (N, 6) in the forward or the backward root frame."""
    return backward_kinematics(q, connection) if backward else forward_kinematics(q, connection)


def connector_transforms(kin: Kinematics, connector: int) -> FloatArray:
    """Poses ``connector2root`` (N, 4, 4) of connector ``connector`` (0..19)."""
    t = np.zeros((len(kin.q), 4, 4))
    t[:, :3, :3] = kin.connector2root[:, connector]
    t[:, :3, 3] = kin.connector_positions_root[:, connector]
    t[:, 3, 3] = 1.0
    return t


# Upper bound of the distance from joint j's axis to the free end connector: the
# axis passes through the centre of element _AXIS_ELEMENT[chain][j].
_AXIS_ELEMENT = {False: np.array([0, 1, 1, 2, 3, 3]), True: np.array([0, 0, 1, 2, 2, 3])}


def lever_arms(backward: bool, settings: PlateSettings = DEFAULT_PLATES) -> FloatArray:
    """Upper bound (m) on the distance of any point of a plate held by the free end
    connector from each joint's axis, shape (6,)."""
    free_element = 0 if backward else 3
    steps = np.abs(_AXIS_ELEMENT[backward] - free_element)
    radius = math.hypot(settings.side / 2 * math.sqrt(2.0), settings.thickness)
    return steps * BOX + HALF_CUBE + radius


def subdivide(q: FloatArray, lever: FloatArray, step: float) -> tuple[FloatArray, FloatArray]:
    """Joint samples (T, 6) subdivided linearly so that no point moves more than ``step``
    between consecutive samples; returns the samples (S, 6) and the bound of the
    displacement of each sample to its neighbours (S,)."""
    if len(q) < 2:
        return q.copy(), np.zeros(len(q))
    dq = np.abs(np.diff(q, axis=0))
    bound = dq @ lever
    n_sub = np.maximum(1, np.ceil(bound / step)).astype(np.int64)
    parts = [q[:1]]
    seg_bound = [np.zeros(1)]
    for t in range(len(dq)):
        f = (np.arange(1, n_sub[t] + 1) / n_sub[t])[:, None]
        parts.append(q[t] + f * (q[t + 1] - q[t]))
        seg_bound.append(np.full(n_sub[t], bound[t] / n_sub[t]))
    samples = np.concatenate(parts)
    d = np.concatenate(seg_bound)  # d[i]: bound on the interval (i-1, i)
    near = np.maximum(d, np.append(d[1:], 0.0))
    return samples, near


def swept_plate_boxes(
    q_path: npt.ArrayLike,
    connection: Connection | str,
    connector: int,
    backward: bool = False,
    settings: PlateSettings = DEFAULT_PLATES,
    motion: MotionSettings = DEFAULT_MOTION,
) -> IntArray:
    """Boxes (M, 3) a plate held by ``connector`` sweeps while the metamodule moves
    through the joint vectors ``q_path`` (rad), shape (K, 6), under the motion law.

    In the forward root frame, or the backward one when ``backward``; conservative
    (see the module docstring), tight to about ``settings.accuracy``.
    """
    path = as_joint_batch(q_path, "q_path")
    samples = [path[:1]]
    if len(path) >= 2:
        traj = simulate_moves(path[:-1], path[1:], motion)
        for i in range(len(path) - 1):
            samples.append(traj.single(i)[1][1:])
    q = np.concatenate(samples)
    q_fine, near = subdivide(q, lever_arms(backward, settings), settings.accuracy)
    kin = chain_kinematics(q_fine, connection, backward)
    plate2root = connector_transforms(kin, connector) @ PLATE2CONNECTOR
    centre, rot, half = slab_obb(plate2root, settings)
    inflated = half[None, :] + near[:, None] / 2
    return obb_boxes(centre, rot, inflated, settings.box_tolerance)


def held_plate_pose(
    q: npt.ArrayLike, connection: Connection | str, connector: int, backward: bool = False
) -> FloatArray:
    """``plate2root`` (4, 4) of a plate held by ``connector`` at joint vector ``q`` (6,)."""
    kin = chain_kinematics(as_joint_batch(q), connection, backward)
    result: FloatArray = connector_transforms(kin, connector)[0] @ PLATE2CONNECTOR
    return result


# --- The hand-over of report 2.5 ----------------------------------------------------


@dataclass(frozen=True)
class HandoverSettings:
    """Where the hand-over happens (box units of metamodule A's root frame) and how.

    A (root in box (0, 0, 0)) picks the plate up under box ``pick_box`` (2, 0, 0), lifts
    it one box, carries it and puts it down under the first feasible ``put_boxes`` spot,
    where B, whose root frame is A's moved by ``put - pick`` boxes (same orientation),
    finds it exactly where A found its own: B runs the same program (its pick-up part,
    ``Handover.pickup_program``, takes the plate over). While A works, B waits
    in the shape position nearest the I shape that A's clouds never enter (``joints
    ["b_wait"]``, an obstacle for A); while B works, A stands at home in the I shape.
    """

    pick_box: tuple[float, float, float] = (2.0, 0.0, 0.0)
    """Half a box of clearance between the plate's edge and the root box (flush contact
    would be within the clouds' accuracy)."""
    put_boxes: tuple[tuple[float, float, float], ...] = (
        (0.0, 2.5, 0.0), (0.0, -2.5, 0.0), (1.0, -2.5, 0.0), (1.0, 2.5, 0.0),
        (-1.0, -2.5, 0.0), (-1.0, 2.5, 0.0), (-2.5, 0.0, 0.0), (-2.5, 1.0, 0.0),
        (-2.5, -1.0, 0.0))
    """Candidate put-down spots, tried in order (the first feasible one is used). The plate
    must stay out of the boxes next to the root box (any turn of S1 sweeps them): its
    centre at least 2.5 boxes from the root along one axis."""
    max_solutions: int = 6
    """IK solutions tried per spot (from the floor-facing shapes nearest the I shape)."""
    max_seeds: int = 48
    """IK seeds: the floor-facing shape positions nearest the I shape."""
    max_verified: int = 6
    """Programs checked by the runner before the one with the fewest issues is taken."""
    max_via_candidates: int = 60
    """Going home: shape positions tried as a way point (nearest the lifted pose first) ..."""
    max_vias: int = 2
    """... and how many of the free ones are offered to the runner."""
    lift_boxes: float = 1.0
    """Height of the carry (boxes above the floor contact)."""
    put_up_extra: tuple[float, ...] = (0.0, 0.02, 0.05, 0.1, 0.25)
    """Above the put-down spot, the carry pose may be this much higher (boxes, tried in
    order): A comes back to it straight up after ``release``, so its body must be out of
    the boxes of the plate it has just put down (at ``lift_boxes`` the middle element of
    a stretched metamodule dips into them)."""
    floor_half_extent: int = 5
    """The floor in the check: boxes (i, j, -1) with |i|, |j| up to this."""
    connection: Connection = Connection.SRS
    ik: IKSettings = field(default_factory=lambda: PLATE_IK)
    """IK of the plate poses (fine: a plate lying on the floor is flush with it)."""
    method: str = "vc"
    """The plate approach the runner will use (``ProgramSettings.plate_method``): ``vc``
    (report 2.5) or ``aligned``; the builder checks the moves it plans."""

    def b_root_box(self, put_box: tuple[float, float, float]) -> tuple[float, float, float]:
        """B's root box in A's frame for a put-down spot: put - pick (same orientation)."""
        return (put_box[0] - self.pick_box[0], put_box[1] - self.pick_box[1],
                put_box[2] - self.pick_box[2])


@dataclass(frozen=True)
class Handover:
    """A hand-over: the program each metamodule runs, where B stands, the occupancies.

    Attributes:
        program: the instruction text, the same for A and B (B's plate line places the
            plate where A leaves it, in B's frame).
        b_root2world: B's root frame in A's (world) frame (4, 4).
        occupancy_a: boxes (M, 3) of A's frame that A must not sweep: the floor and B
            waiting. ``occupancy_b``: the same for B, in B's frame (the floor and A at home).
        joints: the named joint vectors (rad) of the program.
    """

    program: str
    b_root2world: FloatArray
    occupancy_a: IntArray
    occupancy_b: IntArray
    joints: dict[str, FloatArray]
    put_box: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """The put-down spot used (box units of A's frame)."""
    issues: tuple[str, ...] = ()
    """What the runner still finds wrong with A's program when no candidate was clean
    (the candidate with the fewest issues is returned); empty when it is clean."""
    pickup_program: str = ""
    """The pick-up part of ``program`` (the plate line, the ``movePlate`` onto it, ``grab``
    and the lift): what B runs to take the plate over with A's movement; B ends holding
    the plate, lifted."""


_CARRY_LINE = "# carry\n"
"""The comment line of the hand-over program that ends its pick-up part."""


def _floor_boxes(h: int) -> IntArray:
    i, j = np.meshgrid(np.arange(-h, h + 1), np.arange(-h, h + 1), indexing="ij")
    return np.stack([i.ravel(), j.ravel(), np.full(i.size, -1)], axis=1).astype(np.int64)


def shifted_boxes(boxes: IntArray, shift: npt.ArrayLike) -> IntArray:
    """The grid boxes that cubes of side BOX centred on ``boxes + shift`` (box units) enter:
    one box per cube for an integer shift, two (or more) along a half-integer axis."""
    sh = np.asarray(shift, dtype=np.float64)
    lo = np.floor(sh + 1e-9).astype(np.int64)
    frac = (sh - lo) > 1e-9
    options = [np.array([0, 1]) if f else np.array([0]) for f in frac]
    offs = np.array(np.meshgrid(*options, indexing="ij")).reshape(3, -1).T
    out = (np.asarray(boxes, dtype=np.int64)[:, None, :] + lo + offs[None]).reshape(-1, 3)
    return np.asarray(np.unique(out, axis=0), dtype=np.int64)


def _i_shape_boxes(root_box: tuple[float, float, float]) -> IntArray:
    return shifted_boxes(np.array([[0, 0, k] for k in range(4)]), root_box)


def _fmt(q: FloatArray) -> str:
    return " ".join(f"{v:.6f}" for v in model.move_from_rad(q))


def handover_program(settings: HandoverSettings | None = None) -> Handover:
    """The plate hand-over of report 2.5 as an instruction program (see :class:`Handover`).

    The joint vectors are found once by IK from the floor-facing shape positions (the
    nearest to the I shape whose moves, plate included, stay above the floor, out of B
    and free of self-collision, checked with the cloud kernel); the pick-up and put-down
    are ``movePlate`` instructions (a virtual connector above the plate connector, resp.
    above the floor, both offset by the plate thickness), the lift-off after each is the
    aligned retreat of :mod:`roombots.programs.docking` run backwards (the plate leaves parallel
    to the floor), then one move up to the carry pose. The carry pose above the put-down
    spot is out of the boxes of the plate lying there (``put_up_extra``), so A's way home
    after ``release`` misses the plate; ``Handover.issues`` is empty with the defaults.
    """
    return _handover(settings or HandoverSettings())


@lru_cache(maxsize=4)
def _handover(s: HandoverSettings) -> Handover:
    from roombots.clouds.api import Attachment, compute_clouds
    from roombots.model.ik import solve_ik as _solve_ik
    from roombots.model.ik import target_from_reach
    from roombots.model.shapes import shape_table
    from roombots.programs.docking import (
        DEFAULT_DOCKING,
        ApproachStatus,
        Goal,
        aligned_retreat,
        chain_of,
        plan_approach,
    )

    fine = s.ik

    def solve_ik(target2root: FloatArray, connection: Connection, seed: FloatArray
                 ) -> IKResult:
        return _solve_ik(target2root, connection, seed, fine)

    conn = s.connection
    chain = chain_of(conn)
    t = PLATE_THICKNESS
    floor = _floor_boxes(s.floor_half_extent)
    occupied: set[tuple[int, ...]] = set()
    half = (t / 2, PLATE_SIDE / 2, PLATE_SIDE / 2)
    plate = (Attachment(model.END_CONNECTOR_INDEX, half, (t / 2, 0.0, 0.0)),)
    table = shape_table(conn)
    fk = forward_kinematics(table.q_rad, conn)
    down = (np.rint(fk.end_normal_root[:, 2]) == -1) & (table.element_boxes[..., 2] >= 0).all(1)
    seeds = table.q_rad[down]
    seeds = seeds[np.argsort(np.abs(model.wrap_angle(seeds)).sum(axis=1),
                             kind="stable")][: s.max_seeds]

    def retreat(q: FloatArray) -> list[FloatArray]:
        path = aligned_retreat(q, chain.free_frames(q)[0], chain, DEFAULT_DOCKING)
        if path is None:
            return []
        pos = chain.free_frames(path)[:, :3, 3]
        keep = [0]
        for i in range(1, len(path)):
            if np.linalg.norm(pos[i] - pos[keep[-1]]) >= DEFAULT_DOCKING.aligned_spacing:
                keep.append(i)
        return [path[i] for i in keep[1:]]

    def floor_move(q_plate: FloatArray) -> FloatArray:
        """The joint vector whose end frame is on the floor (the thickness below), near it."""
        res = solve_ik(frame_offset(chain.free_frames(q_plate)[0], t), conn, q_plate)
        return res.q

    def frame_offset(frame: FloatArray, d: float) -> FloatArray:
        out = frame.copy()
        out[:3, 3] += d * out[:3, 0]
        return out

    def free(a: FloatArray, b: FloatArray, carry: bool) -> bool:
        return free_path(np.stack([a, b]), carry)

    def free_path(path: FloatArray, carry: bool) -> bool:
        clouds = compute_clouds(path[:-1], path[1:], conn, attachments=plate if carry else ())
        return all(c.self_collision is None and not any(tuple(x) in occupied
                                                        for x in c.boxes.tolist())
                   for c in clouds)

    docking = replace(DEFAULT_DOCKING, ik=fine)

    def approach(q_from: FloatArray, q_plate: FloatArray, carry: bool) -> FloatArray | None:
        """The plate approach ``movePlate`` runs from ``q_from`` to ``q_plate`` (the end on
        the plate), as the runner plans it; its final joint vector if every leg is free."""
        goal = Goal(q_final=floor_move(q_plate), extra_offset=t)
        plan = plan_approach(q_from, goal, s.method, chain, docking, measure=False)
        if plan.status is not ApproachStatus.OK or not free_path(plan.waypoints, carry):
            return None
        return plan.q_final

    def target(box: tuple[float, float, float], up: float, roll: int = 0) -> FloatArray:
        tr = target_from_reach([box[0], box[1], box[2] + up, 0, 0, -1, roll])
        tr[2, 3] += t
        return tr

    def above_floor(q: FloatArray) -> bool:
        return not (forward_kinematics(q, conn).element_centres_root[0, :, 2] < -1e-3).any()

    def floor_solutions(box: tuple[float, float, float], roll: int = 0) -> list[FloatArray]:
        out: list[FloatArray] = []
        for seed in seeds:
            res = solve_ik(target(box, 0.0, roll), conn, seed)
            if not res.reached:
                continue
            q = model.wrap_angle(res.q)
            if not above_floor(q):
                continue
            if all(np.abs(model.wrap_angle(q - o)).max() > 0.05 for o in out):
                out.append(q)
                if len(out) >= s.max_solutions:
                    break
        return out

    def make_text(q_pick: FloatArray, q_pick_up: FloatArray, q_put: FloatArray,
                  q_put_up: FloatArray, b_root: tuple[float, float, float],
                  via: FloatArray | None = None) -> str:
        px, py, pz = s.pick_box
        lines = [
            "# Plate hand-over (report 2.5), built by roombots.programs.plates.handover_program.",
            f"# Metamodule A (root box 0 0 0) and B (root box {b_root[0]:g} {b_root[1]:g} "
            f"{b_root[2]:g} of A's frame, same orientation) run this same program.",
            f"plate {px:g} {py:g} {pz:g}",
            "# pick up: a virtual connector above the plate connector (offset by its thickness)",
            f"movePlate {_fmt(floor_move(q_pick))}",
            "grab",
            "# lift parallel to the floor, then one box up",
            *[f"move {_fmt(q)}" for q in retreat(q_pick)],
            f"move {_fmt(q_pick_up)}",
            _CARRY_LINE.rstrip("\n"),
            f"move {_fmt(q_put_up)}",
            "# put down: a virtual connector above the floor, so the plate arrives parallel",
            f"movePlate {_fmt(floor_move(q_put))}",
            "release",
            "# back off along the normal, up to the carry pose (out of the plate's boxes), home",
            *[f"move {_fmt(q)}" for q in retreat(q_put)],
            f"move {_fmt(q_put_up)}",
            *([f"move {_fmt(via)}"] if via is not None else []),
            "move 0 0 0 0 0 0",
        ]
        return "\n".join(lines) + "\n"

    def home_vias(q_up: FloatArray, put_box: tuple[float, float, float]) -> list[FloatArray]:
        """Shape positions to go home through, nearest ``q_up`` first, whose two moves stay
        out of the floor and of the put-down plate's boxes (at most ``max_vias``)."""
        plate_occ = {tuple(b) for b in plate_boxes(plate_on_floor(put_box)).tolist()}
        occupied.update(plate_occ)
        try:
            order = np.argsort(np.abs(model.wrap_angle(table.q_rad - q_up)).sum(axis=1),
                               kind="stable")
            out: list[FloatArray] = []
            for i in order[: s.max_via_candidates]:
                if table.overlapping[i] or (table.element_boxes[i, :, 2] < 0).any():
                    continue
                via = q_up + model.wrap_angle(table.q_rad[i] - q_up)
                if free_path(np.stack([q_up, via, home]), False):
                    out.append(via)
                    if len(out) >= s.max_vias:
                        break
            return out
        finally:
            occupied.difference_update(plate_occ - {tuple(b) for b in floor.tolist()})

    def put_up_pose(put_box: tuple[float, float, float], roll: int, q_down: FloatArray
                    ) -> FloatArray | None:
        """The carry pose above the put-down spot: the end connector straight above the
        plate's spot, facing down, at ``lift`` or a little higher (``put_up_extra``, by IK
        continuation from ``q_down``: the same branch), the lowest whose body is out of the
        floor and of the boxes of the plate once it lies there. A comes back to it after
        ``release`` and goes home from it, so it must not touch those boxes."""
        plate_occ = {tuple(b) for b in plate_boxes(plate_on_floor(put_box)).tolist()}
        seed = q_down
        for k, extra in enumerate(s.put_up_extra):
            res = solve_ik(target(put_box, lift + extra, roll), conn, seed)
            step = model.wrap_angle(res.q - seed)
            if not res.reached or (k > 0 and np.abs(step).max() > 0.5):
                return None  # out of reach, or IK jumped to another branch
            seed = seed + step
            (pose,) = compute_clouds(seed[None], seed[None], conn)
            if pose.self_collision is None and not any(
                    tuple(b) in plate_occ or tuple(b) in occupied for b in pose.boxes.tolist()):
                return seed
        return None

    def vias_home(q_up: FloatArray, q_pick_up: FloatArray, put_box: tuple[float, float, float],
                  roll: int) -> Iterator[FloatArray | None]:
        """Ways home from ``q_up``, tried in order (lazily): direct, one box higher, the
        pick-up lift, then shape positions (:func:`home_vias`)."""
        yield None
        high = solve_ik(target(put_box, lift + 1, roll), conn, q_up)
        if high.reached:
            yield q_up + model.wrap_angle(high.q - q_up)
        yield q_pick_up
        yield from home_vias(q_up, put_box)

    verified = [0]
    runs: dict[str, ProgramResult] = {}
    best: list[tuple[int, tuple[FloatArray, FloatArray, FloatArray, FloatArray,
                                tuple[float, float, float], str], tuple[str, ...]]] = []

    def accepted(text: str, cand: tuple[FloatArray, FloatArray, FloatArray, FloatArray,
                                        tuple[float, float, float], str]) -> bool:
        """The runner's verdict on A's program: no issue, every move free of the floor and
        of the lying plate. Remembers the candidate with the fewest issues."""
        from roombots.programs.instructions import parse_program
        from roombots.programs.runner import ProgramSettings, run_program

        run = run_program(parse_program(text), conn,
                          ProgramSettings(plate_method=s.method),  # type: ignore[arg-type]
                          occupancy=floor)
        if _DEBUG:
            print([(i.line, i.kind, i.message[:90]) for i in run.issues])
        verified[0] += 1
        runs[text] = run
        notes = tuple(f"line {i.line}: {i.kind}: {i.message}" for i in run.issues)
        if not best or len(notes) < best[0][0]:
            best[:] = [(len(notes), cand, notes)]
        return run.ok

    home = np.zeros(6)
    lift = s.lift_boxes
    found: tuple[FloatArray, FloatArray, FloatArray, FloatArray,
                 tuple[float, float, float], str] | None = None
    picks = floor_solutions(s.pick_box)
    for put_box in s.put_boxes:
        if verified[0] >= s.max_verified:
            break
        b_root = s.b_root_box(put_box)
        occupied.clear()
        occupied.update(tuple(b) for b in floor.tolist())
        for q_pick0 in picks:
            q_pick_a = approach(home, q_pick0, False)
            if q_pick_a is None:
                continue
            q_pick = q_pick_a
            res = solve_ik(target(s.pick_box, lift), conn, q_pick)
            if not (res.reached and free_path(np.stack([q_pick, *retreat(q_pick), res.q]),
                                              True)):
                continue
            q_pick_up = res.q
            for roll in range(4):
                for q_put0 in floor_solutions(put_box, roll):
                    q_up = put_up_pose(put_box, roll, q_put0)
                    if q_up is None:
                        continue
                    q_put_up = q_pick_up + model.wrap_angle(q_up - q_pick_up)
                    q_near: FloatArray = q_put_up + model.wrap_angle(q_put0 - q_put_up)
                    if not free(q_pick_up, q_put_up, True):
                        continue
                    q_put_a = approach(q_put_up, q_near, True)
                    if q_put_a is None:
                        continue
                    for via in vias_home(q_put_up, q_pick_up, put_box, roll):
                        text = make_text(q_pick, q_pick_up, q_put_a, q_put_up, b_root, via)
                        cand = (q_pick, q_pick_up, q_put_a, q_put_up, put_box, text)
                        if accepted(text, cand):
                            found = cand
                            break
                    if found is not None:
                        break
                if found is not None:
                    break
            if found is not None:
                break
        if found is not None:
            break
    notes: tuple[str, ...] = ()
    if found is None and best:
        _, found, notes = best[0]
    if found is None:
        raise ValueError(f"put_boxes: expected a feasible hand-over among {s.put_boxes}, "
                         f"found none")
    q_pick, q_pick_up, q_put, q_put_up, put_box, text = found  # type: ignore[assignment]
    b_root = s.b_root_box(put_box)

    b2w = np.eye(4)
    b2w[:3, 3] = np.asarray(b_root) * BOX
    # B waits (in its own frame) in the shape position nearest the I shape whose boxes A's
    # clouds never enter; A ends at home, in the I shape, while B works.
    from roombots.programs.instructions import parse_program
    from roombots.programs.runner import ProgramSettings, run_program

    run_a = runs.get(text) or run_program(
        parse_program(text), conn, ProgramSettings(plate_method=s.method),  # type: ignore[arg-type]
        occupancy=floor)
    swept = {tuple(b) for m in run_a.moves if m.cloud is not None for b in m.cloud.boxes.tolist()}
    wait_ok = [
        i for i in np.argsort(np.abs(model.wrap_angle(table.q_rad)).sum(axis=1), kind="stable")
        if not table.overlapping[i] and (table.element_boxes[i, :, 2] >= 0).all()
        and not any(tuple(b) in swept
                    for b in shifted_boxes(table.element_boxes[i], b_root).tolist())
    ]
    if not wait_ok:
        raise ValueError(f"b_root: expected a shape position for B (root box {b_root}) out of "
                         f"A's clouds, found none (A sweeps B's root box: "
                         f"{any(tuple(b) in swept for b in _i_shape_boxes(b_root)[:1])})")
    b_wait = table.q_rad[wait_ok[0]]
    occ_a = np.concatenate([floor, shifted_boxes(table.element_boxes[wait_ok[0]], b_root)])
    occ_b = np.concatenate([floor, _i_shape_boxes((-b_root[0], -b_root[1], -b_root[2]))])
    joints = {"pick": q_pick, "pick_up": q_pick_up, "put_up": q_put_up, "put": q_put,
              "b_wait": b_wait}
    pickup = text[: text.index(_CARRY_LINE)]
    return Handover(text, b2w, occ_a, occ_b, joints, put_box, notes, pickup)
