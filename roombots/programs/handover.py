"""The plate hand-over of report 2.5: :func:`handover_program` synthesises it.

Metamodule A picks a plate up beside it, carries it and puts it down where metamodule B
finds it exactly where A found its own, so B runs the same program (see
:class:`HandoverSettings`, :class:`Handover`). The synthesiser finds the joint vectors by IK
from floor-facing shape positions, checks every move it plans with the cloud kernel and
has the program runner (:mod:`roombots.programs.runner`) verify its choice against the
floor. Plate geometry comes from :mod:`roombots.programs.plates`.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.clouds.api import Attachment, compute_clouds
from roombots.model.constants import BOX, Connection, FloatArray, IntArray
from roombots.model.ik import IKResult, IKSettings, target_from_reach
from roombots.model.ik import solve_ik as _solve_ik
from roombots.model.kinematics import forward_kinematics
from roombots.model.shapes import shape_table
from roombots.programs.docking import (
    DEFAULT_DOCKING,
    ApproachStatus,
    Goal,
    aligned_retreat,
    chain_of,
    plan_approach,
)
from roombots.programs.instructions import parse_program
from roombots.programs.plates import (
    PLATE_IK,
    PLATE_SIDE,
    PLATE_THICKNESS,
    plate_boxes,
    plate_on_floor,
)
from roombots.programs.runner import ProgramResult, ProgramSettings, run_program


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
            "# Plate hand-over (report 2.5), built by roombots.programs.handover.handover_program.",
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
        run = run_program(parse_program(text), conn,
                          ProgramSettings(plate_method=s.method),  # type: ignore[arg-type]
                          occupancy=floor)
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


__all__ = ["Handover", "HandoverSettings", "handover_program", "shifted_boxes"]
