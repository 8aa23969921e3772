"""Running an instruction program: the timed trajectory, locks, clouds, plates.

:func:`run_program` executes a parsed :class:`~roombots.programs.instructions.Program` on a
simulated metamodule (the supervisor's view of it, report 2.1.1): every motion under
the servo law (16 ms steps), each move's collision cloud, whether it is free in an
optional occupancy, lock events with their times, plates placed, grabbed, carried
and released. Problems (an IK failure, a grab with no plate in front of the
connector, a self-collision) are values in the result (:class:`ProgramIssue`, with
the line), not exceptions; only a malformed argument raises ``ValueError``: a
:class:`~roombots.programs.instructions.ProgramError` naming the line and what was expected
for anything wrong with an instruction (a ``step`` longer than ``max_duration_s``, a move
the servos cannot end within the motion law's ``max_duration``), checked before the work
it bounds.

**Frames and the root.** The *world* frame is the root frame at the start of the
program (module 0's C0X locked, the forward root frame of ROOMBOTS_MODEL.md). The
occupancy and the ``plate`` boxes are given in it. The metamodule is held by its
*root* connector: module 0's C0X (root ``C0X``, the forward chain) or module 1's C3X
(root ``C3X``, the backward chain of :mod:`roombots.model.backward`). The root swaps when
the root connector is unlocked while the other end connector is locked (``lock 1 C3X``
then ``unlock 0 C0X``: C3X becomes the root; the reverse swaps back). Each move's
cloud, colliding boxes and plate boxes are in the **current root's frame** (the frame
the moving metamodule's occupancy grid is in, the frame the database's clouds are in),
and each move carries ``root2world`` (4, 4), the pose of that frame in the world
(a grid transform when the swap happens at a grid-aligned pose; otherwise occupancy
checks after it are not possible and the result says so).

**Instructions and chains.** ``move``/``reach`` and their suffixed forms move the
forward chain's free end (C3X) relative to C0X; the ``bw`` forms move C0X relative to
C3X (reversed joint order, targets in the backward frame). Either may run with either
root (the joints are the same servos; the root only decides what stays still); an
approach method (``VC``, ``Line``, ``Aligned``, ``Plate``) is only meaningful when the instruction's
chain is rooted at the current root, which the result notes otherwise.

**Plates.** ``plate x y z [roll]`` places a plate on the floor under box (x, y, z) of the
current root frame. A lying plate is an obstacle (its boxes, :func:`roombots.programs.plates.
plate_boxes`) in every move's free check, except for the moves of a plate approach that
docks onto it and for a move that starts or ends with the free end connector on it (within
``contact_distance`` = 2 cm, facing it): docking onto it and leaving it enter its boxes by
design (a plate lies in the bottom 1.6 mm of its boxes; the box grid cannot say more).
``grab`` locks the free end connector onto the plate connector in front of it (within
``grab_distance`` and ``grab_angle``) and snaps the plate onto it; while held, each move's
cloud includes the boxes the plate sweeps. ``release`` leaves it at its current pose.

The result's values (:class:`ProgramResult` and its records, :class:`Root`) and its one JSON
view (:func:`program_result_to_dict`) live in :mod:`roombots.programs.program_result`; they
are re-exported here.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.clouds.api import (
    DEFAULT_CLOUD,
    Attachment,
    Cloud,
    CloudSettings,
    SelfCollision,
    compute_clouds,
)
from roombots.model.backward import RZ90, q_from_movebw
from roombots.model.constants import BOX, Connection, FloatArray, IntArray
from roombots.model.grid import Grid
from roombots.model.ik import IKSettings, target_from_reach
from roombots.model.kinematics import Kinematics
from roombots.model.motion import simulate_moves
from roombots.programs.docking import (
    DEFAULT_DOCKING,
    ApproachMethod,
    ApproachStatus,
    Chain,
    DockingSettings,
    Goal,
    plan_approach,
)
from roombots.programs.instructions import (
    Approach,
    Grab,
    Lock,
    Move,
    PlacePlate,
    Program,
    ProgramError,
    Reach,
    Step,
    format_instruction,
)
from roombots.programs.plates import (
    DEFAULT_PLATES,
    PLATE_IK,
    PlateSettings,
    chain_kinematics,
    held_plate_pose,
    plate_boxes,
    plate_on_floor,
    swept_plate_boxes,
)
from roombots.programs.program_result import (
    ApproachRecord,
    LockEvent,
    MoveRecord,
    PlateEvent,
    PlateState,
    ProgramIssue,
    ProgramResult,
    Root,
    program_result_to_dict,
)


@dataclass(frozen=True)
class Occupancy:
    """Occupied boxes of the world frame, shape (M, 3)."""

    boxes: IntArray

    @classmethod
    def from_boxes(cls, boxes: npt.ArrayLike) -> Occupancy:
        b = np.asarray(boxes)
        if b.size == 0:
            return cls(np.zeros((0, 3), dtype=np.int64))
        if b.ndim != 2 or b.shape[1] != 3 or not np.all(np.isfinite(b)) or not np.all(
                b == np.round(b)):
            raise ValueError(f"occupancy: expected integer boxes of shape (M, 3), got "
                             f"shape {b.shape}")
        return cls(np.unique(b.astype(np.int64), axis=0))

    @classmethod
    def from_words(cls, grid: Grid, words: npt.ArrayLike) -> Occupancy:
        """The occupancy of a bitset over ``grid``."""
        return cls.from_boxes(grid.boxes_from_words(words))


@dataclass(frozen=True)
class ProgramSettings:
    """Parameters of a program run (defaults beside them)."""

    cloud: CloudSettings = field(default_factory=lambda: DEFAULT_CLOUD)
    """Clouds, and the motion law of every move (``cloud.motion``)."""
    docking: DockingSettings = field(default_factory=lambda: DEFAULT_DOCKING)
    plates: PlateSettings = field(default_factory=lambda: DEFAULT_PLATES)
    vc_method: ApproachMethod = ApproachMethod.VC_RULE
    """What the ``VC`` suffix does: the rule of 2.4 (``vc`` for always the virtual connector)."""
    line_method: ApproachMethod = ApproachMethod.LINE
    """What the ``Line`` suffix does."""
    aligned_method: ApproachMethod = ApproachMethod.ALIGNED
    """What the ``Aligned`` suffix does (``best`` for the best of all methods, simulated)."""
    plate_method: ApproachMethod = ApproachMethod.VC
    """What the ``Plate`` suffix does (report 2.5: the virtual connector)."""
    plate_ik: IKSettings = field(default_factory=lambda: PLATE_IK)
    """IK of the ``Plate`` approaches (fine: a plate lies flush on the floor)."""
    clouds: bool = True
    """Compute each move's cloud (a held plate included, as a kernel attachment)."""
    plate_boxes: bool = False
    """Also give the boxes a held plate sweeps on its own (:func:`roombots.programs.plates.
    swept_plate_boxes`, slower) in ``MoveRecord.plate_boxes``."""
    max_instructions: int = 2000
    max_duration_s: float = 1800.0
    """A program longer than this (simulated seconds) stops with an issue."""

    def __post_init__(self) -> None:
        if self.max_instructions < 1:
            raise ValueError(f"max_instructions: expected >= 1, got {self.max_instructions}")
        if not self.max_duration_s > 0:
            raise ValueError(f"max_duration_s: expected > 0, got {self.max_duration_s}")


DEFAULT_PROGRAM = ProgramSettings()


# --- Helpers ------------------------------------------------------------------------

_NO_BOXES: IntArray = np.zeros((0, 3), dtype=np.int64)


def _homogeneous(rot: FloatArray, pos: FloatArray) -> FloatArray:
    t = np.eye(4)
    t[:3, :3] = rot
    t[:3, 3] = pos
    return t


def root_swap_transform(q: FloatArray, connection: Connection, to_backward: bool) -> FloatArray:
    """Pose (4, 4) of the new root's frame in the old root's frame at joint vector ``q``.

    The new root's submodule (sub7 for C3X, sub0 for C0X) has the same pose in both
    descriptions: ``new2old = sub2old · sub2new⁻¹``.
    """
    s = 7 if to_backward else 0
    old = chain_kinematics(q[None], connection, not to_backward)
    new = chain_kinematics(q[None], connection, to_backward)
    a = _homogeneous(old.sub2root[0, s], old.sub_centres_root[0, s])
    b = _homogeneous(new.sub2root[0, s], new.sub_centres_root[0, s])
    return a @ np.linalg.inv(b)


def snap_grid_transform(t: FloatArray, tol: float = 1e-6) -> FloatArray | None:
    """The transform with its rotation and its translation (in boxes) rounded to integers,
    or ``None`` if it is not a grid transform within ``tol``."""
    rot = np.round(t[:3, :3])
    shift = np.round(t[:3, 3] / BOX)
    if np.abs(rot - t[:3, :3]).max() > tol or np.abs(shift * BOX - t[:3, 3]).max() > tol * BOX:
        return None
    return _homogeneous(rot, shift * BOX)


def boxes_to_frame(boxes: IntArray, frame2world: FloatArray) -> IntArray:
    """World boxes (M, 3) expressed in a grid frame ``frame2world`` (4, 4), rounded."""
    if len(boxes) == 0:
        return _NO_BOXES
    inv = np.linalg.inv(frame2world)
    centres = boxes * BOX
    local = centres @ inv[:3, :3].T + inv[:3, 3]
    out = np.rint(local / BOX).astype(np.int64)
    return np.asarray(np.unique(out, axis=0), dtype=np.int64)


def _intersect(a: IntArray, b: IntArray) -> IntArray:
    if len(a) == 0 or len(b) == 0:
        return _NO_BOXES
    sb = {tuple(x) for x in b.tolist()}
    hit = [x for x in a.tolist() if tuple(x) in sb]
    return np.array(sorted(hit), dtype=np.int64).reshape(-1, 3)


def plate_attachment(connector: int, backward: bool,
                     settings: PlateSettings = DEFAULT_PLATES) -> Attachment:
    """The cloud kernel's attachment of a plate held by end connector ``connector`` (0 or
    17), for the forward chain of the root: in the backward root the clouds are computed
    on the reversed chain (:func:`leg_clouds`), where module 0's C0X is module 1's C3X."""
    if connector not in (model.ROOT_CONNECTOR_INDEX, model.END_CONNECTOR_INDEX):
        raise ValueError(f"connector: expected an end connector (0 or 17), got {connector}")
    if backward:
        connector = model.END_CONNECTOR_INDEX + model.ROOT_CONNECTOR_INDEX - connector
    t, a = settings.thickness, settings.side
    return Attachment(connector, (t / 2, a / 2, a / 2), (t / 2, 0.0, 0.0))


def leg_clouds(
    q_from: FloatArray, q_to: FloatArray, connection: Connection, backward: bool,
    settings: CloudSettings, attachments: tuple[Attachment, ...] = (),
) -> list[Cloud]:
    """Clouds (root frame) of moves (N, 6) -> (N, 6), forward or backward root.

    The backward chain is the forward chain of the reversed joint vector turned by
    +π/2 about z (:mod:`roombots.model.backward`), so its clouds are the forward clouds of
    the reversed vectors with every box turned: (i, j, k) -> (-j, i, k). ``attachments``
    are given for that forward chain (see :func:`plate_attachment`).
    """
    if not backward:
        return compute_clouds(q_from, q_to, connection, settings, attachments)
    clouds = compute_clouds(q_from[:, ::-1], q_to[:, ::-1], connection, settings,
                            attachments)
    rot = np.rint(RZ90).astype(np.int64)
    out = []
    for c in clouds:
        boxes = np.unique(c.boxes @ rot.T, axis=0) if c.size else c.boxes
        sc = c.self_collision
        if sc is not None:
            sc = SelfCollision((7 - sc.submodules[0], 7 - sc.submodules[1]), sc.time_s)
        out.append(Cloud(boxes=np.asarray(boxes, dtype=np.int64), duration_s=c.duration_s,
                         self_collision=sc))
    return out


def _union(a: IntArray, b: IntArray) -> IntArray:
    if len(b) == 0:
        return a
    if len(a) == 0:
        return b
    return np.asarray(np.unique(np.concatenate([a, b]), axis=0), dtype=np.int64)


def _issue_kind(status: str) -> str:
    return "ik_unreachable" if status == "unreachable" else "ik_not_converged"


# --- The interpreter ----------------------------------------------------------------


@dataclass
class _Plate:
    line: int
    plate2world: FloatArray
    held_by: int | None = None


class _Run:
    """Mutable state of one run (owned by :func:`run_program`)."""

    def __init__(self, program: Program, conn: Connection, settings: ProgramSettings,
                 occupancy: Occupancy | None, q_start: FloatArray) -> None:
        self.program = program
        self.conn = conn
        self.s = settings
        self.occupancy = occupancy
        self.dt = settings.cloud.motion.dt
        self.q = q_start.copy()
        self.samples: list[FloatArray] = [q_start[None].copy()]
        self.sample_roots: list[int] = [0]
        self.root = Root.C0X
        self.root2world: FloatArray = np.eye(4)
        self.on_grid = True
        self.locked: set[tuple[int, str]] = {(0, "C0X")}
        self.locks: list[LockEvent] = []
        self.moves: list[MoveRecord] = []
        self.approaches: list[ApproachRecord] = []
        self.plate_events: list[PlateEvent] = []
        self.plates: list[_Plate] = []
        self.issues: list[ProgramIssue] = []
        self.stopped = False

    # -- time ------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return (len(self.sample_roots) - 1) * self.dt

    def _append(self, q: FloatArray) -> None:
        self.samples.append(q)
        self.sample_roots.extend([int(self.root.backward)] * len(q))
        if self.time > self.s.max_duration_s and not self.stopped:
            self.stopped = True
            self.issue(0, "too_long", f"the program runs past max_duration_s="
                       f"{self.s.max_duration_s} s; stopped")

    def issue(self, line: int, kind: str, message: str) -> None:
        self.issues.append(ProgramIssue(line, kind, message))

    # -- frames ----------------------------------------------------------------------
    def kinematics(self, q: FloatArray) -> Kinematics:
        return chain_kinematics(np.asarray(q, dtype=np.float64).reshape(-1, 6), self.conn,
                                self.root.backward)

    def free_connector(self) -> int:
        return model.ROOT_CONNECTOR_INDEX if self.root.backward else model.END_CONNECTOR_INDEX

    def held_plate(self) -> int | None:
        for i, p in enumerate(self.plates):
            if p.held_by is not None:
                return i
        return None

    def held_plate_world(self, i: int, q: FloatArray) -> FloatArray:
        connector = self.plates[i].held_by
        assert connector is not None
        result: FloatArray = self.root2world @ held_plate_pose(q, self.conn, connector,
                                                               self.root.backward)
        return result

    # -- instructions ------------------------------------------------------------------
    def step(self, ins: Step) -> None:
        if ins.n:
            self._append(np.repeat(self.q[None], ins.n, axis=0))

    def lock(self, ins: Lock) -> None:
        key = (ins.module, ins.connector)
        held = self.held_plate()
        if held is not None and ins.locked and ins.index == self.plates[held].held_by:
            self.issue(ins.line, "plate_held", f"lock {ins.module} {ins.connector}: the "
                       f"connector holds plate {held}; not locked")
            return
        if ins.locked:
            self.locked.add(key)
        else:
            self.locked.discard(key)
        root_key = (1, "C3X") if self.root.backward else (0, "C0X")
        other_key = (0, "C0X") if self.root.backward else (1, "C3X")
        if not ins.locked and key == root_key:
            if other_key in self.locked:
                self.swap_root(ins.line)
            else:
                self.issue(ins.line, "unsupported", f"unlock {ins.module} {ins.connector}: "
                           f"the root connector is unlocked and the other end connector "
                           f"is not locked; the metamodule is held by nothing (root kept)")
        self.locks.append(LockEvent(ins.line, self.time, ins.module, ins.connector,
                                    ins.locked, self.root))

    def swap_root(self, line: int) -> None:
        to_backward = not self.root.backward
        held = self.held_plate()
        if held is not None:
            self.issue(line, "plate_held", f"the root swaps while plate {held} is held")
        t: FloatArray = self.root2world @ root_swap_transform(self.q, self.conn, to_backward)
        snapped = snap_grid_transform(t)
        if snapped is None:
            if self.on_grid:
                self.issue(line, "off_grid", "the new root's frame is not a grid transform "
                           "of the world (the swap happened off the grid): no occupancy "
                           "check from here on")
            self.on_grid = False
        else:
            t = snapped
        self.root2world = t
        self.root = Root.C3X if to_backward else Root.C0X

    def place_plate(self, ins: PlacePlate) -> None:
        local = plate_on_floor(ins.box, ins.roll, self.s.plates)
        world = self.root2world @ local
        self.plates.append(_Plate(ins.line, world))
        self.plate_events.append(PlateEvent(ins.line, self.time, len(self.plates) - 1,
                                            "place", world))

    def grab(self, ins: Grab) -> None:
        held = self.held_plate()
        if not ins.hold:
            if held is None:
                self.issue(ins.line, "not_holding", "release: no plate is held")
                return
            pose = self.held_plate_world(held, self.q)
            connector = self.plates[held].held_by
            self.plates[held] = _Plate(self.plates[held].line, pose, None)
            self.plate_events.append(PlateEvent(ins.line, self.time, held, "release", pose,
                                                connector))
            return
        if held is not None:
            self.issue(ins.line, "plate_held", f"grab: plate {held} is already held")
            return
        connector = self.free_connector()
        kin = self.kinematics(self.q)
        c_rot = self.root2world[:3, :3] @ kin.connector2root[0, connector]
        c_pos = self.root2world[:3, :3] @ kin.connector_positions_root[0, connector] + \
            self.root2world[:3, 3]
        best: tuple[float, int] | None = None
        for i, p in enumerate(self.plates):
            dist = float(np.linalg.norm(p.plate2world[:3, 3] - c_pos))
            angle = math.acos(float(np.clip(-(p.plate2world[:3, 0] @ c_rot[:, 0]), -1, 1)))
            if angle <= self.s.plates.grab_angle and (best is None or dist < best[0]):
                best = (dist, i)
        if best is None or best[0] > self.s.plates.grab_distance:
            near = "no plate faces it" if best is None else (
                f"the nearest plate connector facing it is {best[0] * 1000:.1f} mm away")
            self.issue(ins.line, "no_plate", f"grab: no plate connector within "
                       f"{self.s.plates.grab_distance * 1000:g} mm of the free end connector "
                       f"({near})")
            return
        i = best[1]
        self.plates[i] = _Plate(self.plates[i].line, self.plates[i].plate2world, connector)
        pose = self.held_plate_world(i, self.q)
        self.plate_events.append(PlateEvent(ins.line, self.time, i, "grab", pose, connector))

    def motion(self, ins: Move | Reach) -> None:
        chain = Chain(self.conn, ins.backward)
        text = format_instruction(ins)
        extra = self.s.plates.thickness if ins.approach is Approach.PLATE else 0.0
        if isinstance(ins, Move):
            q_f = (q_from_movebw(ins.q_move) if ins.backward
                   else model.rad_from_move(ins.q_move))
            # The servos turn at most MAX_SPEED: a move that needs longer than the motion
            # law's max_duration is refused before it is simulated.
            limit = self.s.cloud.motion.max_duration
            least = float(np.max(np.abs(q_f - self.q) / model.MAX_SPEED))
            if least > limit:
                raise ProgramError(ins.line, f"{text}: expected a move the servos can end "
                                   f"within max_duration={limit:g} s, got one that needs at "
                                   f"least {least:.4g} s")
            goal = Goal(q_final=q_f, extra_offset=extra)
        else:
            goal = Goal(target2root=target_from_reach(ins.args), extra_offset=extra)
        method = {Approach.DIRECT: ApproachMethod.DIRECT, Approach.VC: self.s.vc_method,
                  Approach.LINE: self.s.line_method, Approach.ALIGNED: self.s.aligned_method,
                  Approach.PLATE: self.s.plate_method}[ins.approach]
        measured = ins.approach is not Approach.DIRECT
        docking = self.s.docking
        if ins.approach is Approach.PLATE:
            docking = replace(docking, ik=self.s.plate_ik)
        plan = plan_approach(self.q, goal, method, chain, docking,
                             self.s.cloud.motion, measure=measured)
        for what, res in plan.ik:
            if not res.reached and (what == "goal" or (plan.status is ApproachStatus.FALLBACK
                                    and what != "approach")):
                self.issue(ins.line, _issue_kind(res.status.value),
                           f"{text}: {what}: IK {res.status.value}, position error "
                           f"{res.position_error * 1000:.1f} mm, orientation error "
                           f"{math.degrees(res.orientation_error):.2f}° ({res.reason})")
        if plan.status is ApproachStatus.GOAL_UNREACHABLE:
            return
        if plan.status is ApproachStatus.FALLBACK:
            self.issue(ins.line, "approach_fallback",
                       f"{text}: {plan.message}; used {plan.used.value} instead")
        if measured:
            if ins.backward != self.root.backward:
                self.issue(ins.line, "chain_mismatch", f"{text}: the approach is planned for "
                           f"the {'backward' if ins.backward else 'forward'} chain but the "
                           f"root is {self.root.value}")
            self.approaches.append(ApproachRecord(
                ins.line, text, plan.method, plan.used, plan.status,
                None if plan.measure is None else plan.measure.angle,
                None if plan.direct_measure is None else plan.direct_measure.angle,
                plan.message))
        self.execute(ins.line, text, plan.waypoints, plan.phases, plan.goal2root,
                     ins.approach is Approach.PLATE)

    def execute(self, line: int, text: str, waypoints: FloatArray, phases: tuple[str, ...],
                goal2root: FloatArray, plate_approach: bool) -> None:
        a, b = waypoints[:-1], waypoints[1:]
        traj = simulate_moves(a, b, self.s.cloud.motion)
        backward = self.root.backward
        held = self.held_plate()
        attachments: tuple[Attachment, ...] = ()
        if held is not None:
            connector = self.plates[held].held_by
            assert connector is not None
            attachments = (plate_attachment(connector, backward, self.s.plates),)
        clouds: list[Cloud | None] = (
            list(leg_clouds(a, b, self.conn, backward, self.s.cloud, attachments))
            if self.s.clouds else [None] * len(a))
        ends = self.free_end_world(np.concatenate([a, b[-1:]]))
        target: set[int] = set()
        if plate_approach and held is None:
            target = self.plates_in_contact(self.root2world @ goal2root)
        cache: dict[frozenset[int], IntArray | None] = {}
        for i in range(len(a)):
            exempt = frozenset(target | self.plates_in_contact(ends[i]) |
                               self.plates_in_contact(ends[i + 1]))
            if exempt not in cache:
                cache[exempt] = self.obstacles_in_root(set(exempt))
            obstacles = cache[exempt]
            _, q = traj.single(i)
            t_start = self.time
            cloud = clouds[i]
            swept: IntArray = _NO_BOXES
            if held is not None and self.s.plate_boxes:
                connector = self.plates[held].held_by
                assert connector is not None
                swept = swept_plate_boxes(np.stack([a[i], b[i]]), self.conn, connector,
                                          backward, self.s.plates, self.s.cloud.motion)
            free: bool | None = None
            colliding: IntArray = _NO_BOXES
            if cloud is not None and obstacles is not None:
                colliding = _intersect(cloud.boxes, obstacles)
                free = len(colliding) == 0
                if not free:
                    self.issue(line, "collision", f"{text} ({phases[i]}): the move sweeps "
                               f"{len(colliding)} occupied boxes, e.g. "
                               f"{colliding[0].tolist()} (root frame)")
            if cloud is not None and cloud.self_collision is not None:
                sc = cloud.self_collision
                self.issue(line, "self_collision", f"{text} ({phases[i]}): submodules "
                           f"{sc.submodules[0]} and {sc.submodules[1]} collide at "
                           f"{sc.time_s:.3f} s")
            self.moves.append(MoveRecord(
                line, text, phases[i], a[i].copy(), b[i].copy(), t_start,
                (len(q) - 1) * self.dt, self.root, self.root2world.copy(), cloud, free,
                colliding, held, swept))
            self._append(q[1:])
            self.q = b[i].copy()
            if self.stopped:
                return

    def free_end_world(self, q: FloatArray) -> FloatArray:
        """World poses (K, 4, 4) of the free end connector at joint vectors ``q`` (K, 6)."""
        kin = self.kinematics(q)
        i = self.free_connector()
        t = np.zeros((len(q), 4, 4))
        t[:, :3, :3] = kin.connector2root[:, i]
        t[:, :3, 3] = kin.connector_positions_root[:, i]
        t[:, 3, 3] = 1.0
        result: FloatArray = self.root2world[None] @ t
        return result

    def plates_in_contact(self, end2root: FloatArray) -> set[int]:
        """Lying plates whose connector faces the free end within ``contact_distance``, the
        end not inside the plate: a move that starts or ends there docks on the plate or
        leaves it, by design."""
        out = set()
        for i, p in enumerate(self.plates):
            if p.held_by is not None:
                continue
            rel = end2root[:3, 3] - p.plate2world[:3, 3]
            cos = float(-(p.plate2world[:3, 0] @ end2root[:3, 0]))
            above = float(rel @ p.plate2world[:3, 0]) >= -self.s.plates.contact_margin
            if float(np.linalg.norm(rel)) <= self.s.plates.contact_distance and above and \
                    cos >= math.cos(self.s.plates.grab_angle):
                out.add(i)
        return out

    def obstacles_in_root(self, exempt: set[int]) -> IntArray | None:
        """Occupied boxes in the current root frame: the occupancy and lying plates."""
        parts: list[IntArray] = []
        checked = False
        if self.occupancy is not None and self.on_grid:
            parts.append(boxes_to_frame(self.occupancy.boxes, self.root2world))
            checked = True
        inv = np.linalg.inv(self.root2world)
        for i, p in enumerate(self.plates):
            if p.held_by is None and i not in exempt:
                parts.append(plate_boxes(inv @ p.plate2world, self.s.plates))
                checked = True
            elif p.held_by is None:
                checked = True
        if not checked:
            return None
        out: IntArray = _NO_BOXES
        for part in parts:
            out = _union(out, part)
        return out

    def result(self, t0: float) -> ProgramResult:
        q = np.concatenate(self.samples)
        times = np.arange(len(q)) * self.dt
        plates = []
        for i, p in enumerate(self.plates):
            pose = self.held_plate_world(i, self.q) if p.held_by is not None else p.plate2world
            plates.append(PlateState(i, p.line, pose, p.held_by))
        return ProgramResult(
            self.conn, times, q, np.array(self.sample_roots, dtype=np.int64),
            tuple(self.locks), tuple(self.moves), tuple(self.approaches),
            tuple(self.plate_events), tuple(plates), tuple(self.issues), self.root,
            self.root2world.copy(), time.perf_counter() - t0)


def run_program(
    program: Program,
    connection: Connection | str = model.DEFAULT_CONNECTION,
    settings: ProgramSettings = DEFAULT_PROGRAM,
    occupancy: Occupancy | npt.ArrayLike | None = None,
    q_start: npt.ArrayLike | None = None,
) -> ProgramResult:
    """Run ``program`` from joint vector ``q_start`` (6,) (rad; default the I shape) with
    module 0's C0X locked; ``occupancy``: occupied world boxes (M, 3) or an
    :class:`Occupancy`. See the module docstring."""
    t0 = time.perf_counter()
    if not isinstance(program, Program):
        raise ValueError(f"program: expected a parsed Program, got {type(program).__name__}")
    if len(program) > settings.max_instructions:
        raise ValueError(f"program: expected at most {settings.max_instructions} "
                         f"instructions, got {len(program)}")
    conn = Connection.parse(connection)
    q0 = np.zeros(6) if q_start is None else np.asarray(q_start, dtype=np.float64)
    if q0.shape != (6,):
        raise ValueError(f"q_start: expected shape (6,), got {q0.shape}")
    model.check_joint_shape(q0, "q_start")
    occ = occupancy if isinstance(occupancy, Occupancy) or occupancy is None else \
        Occupancy.from_boxes(occupancy)
    check_program_bounds(program, settings)
    run = _Run(program, conn, settings, occ, q0)
    for ins in program.instructions:
        if run.stopped:
            break
        try:
            if isinstance(ins, Step):
                run.step(ins)
            elif isinstance(ins, Lock):
                run.lock(ins)
            elif isinstance(ins, PlacePlate):
                run.place_plate(ins)
            elif isinstance(ins, Grab):
                run.grab(ins)
            else:
                run.motion(ins)
        except ProgramError:
            raise
        except ValueError as exc:  # a bound of the model the instruction ran into
            raise ProgramError(ins.line, f"{format_instruction(ins)}: {exc}") from exc
    return run.result(t0)


def max_steps(settings: ProgramSettings = DEFAULT_PROGRAM) -> int:
    """The longest ``step`` a run accepts: ``max_duration_s`` in time steps of the motion law."""
    return math.floor(settings.max_duration_s / settings.cloud.motion.dt + 1e-9)


def check_program_bounds(program: Program, settings: ProgramSettings = DEFAULT_PROGRAM) -> None:
    """Raise :class:`~roombots.programs.instructions.ProgramError` for the first ``step``
    longer than the run may last (``max_duration_s``), before anything is allocated."""
    most = max_steps(settings)
    for ins in program.instructions:
        if isinstance(ins, Step) and ins.n > most:
            words = program.source_line(ins.line).split()
            got = words[1] if len(words) == 2 else str(ins.n)
            raise ProgramError(ins.line, f"step expects at most {most} time steps "
                               f"(max_duration_s={settings.max_duration_s:g} s of "
                               f"{settings.cloud.motion.dt * 1000:g} ms), got {got}")


__all__ = [
    "DEFAULT_PROGRAM",
    "ApproachRecord",
    "LockEvent",
    "MoveRecord",
    "Occupancy",
    "PlateEvent",
    "PlateState",
    "ProgramIssue",
    "ProgramResult",
    "ProgramSettings",
    "Root",
    "check_program_bounds",
    "leg_clouds",
    "max_steps",
    "plate_attachment",
    "program_result_to_dict",
    "root_swap_transform",
    "run_program",
]
