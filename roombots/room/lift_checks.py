"""The clouds and collision checks of a cooperative lift (issue 16): per chunk of servo steps,
each robot's swept room boxes (robot 0 also carrying the plate), the room, the two bodies, self-
collisions, and the exact clearance of the plate to every submodule but the gripping ones
(:func:`roombots.room.lift.plan_lift` calls them)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from roombots import model
from roombots.clouds.api import Attachment, compute_clouds
from roombots.model.constants import BOX, FloatArray, IntArray
from roombots.model.motion import MotionSettings
from roombots.room.footholds import cloud2world
from roombots.room.lift_chain import Arm, CloudChunk, LiftRobot, LiftSettings, PhaseRecord
from roombots.room.lift_plate import LargePlate, PlateSegment, grip2connector
from roombots.room.room import Room


def plate_attachment(plate: LargePlate, arm: Arm, connector: str, roll: int) -> Attachment:
    """The plate as a box carried by the chain's end connector (the kernel's connector 17 of
    the forward chain serving the arm), for :func:`compute_clouds`."""
    # plate frame in the gripping connector's frame, then in the chain's end frame
    plate2grip = np.linalg.inv(plate.connector2plate(connector) @ grip2connector(roll))
    plate2end = arm.m @ plate2grip
    r = plate2end[:3, :3]
    half = np.abs(r) @ plate.half_extents
    centre = plate2end[:3, 3] + r @ np.array([-plate.thickness / 2, 0.0, 0.0])
    return Attachment(model.END_CONNECTOR_INDEX, (float(half[0]), float(half[1]),
                                                  float(half[2])),
                      (float(centre[0]), float(centre[1]), float(centre[2])))


def _chunks(total: int, phases: tuple[PhaseRecord, ...] | list[PhaseRecord], size: int
            ) -> list[tuple[int, int]]:
    out = []
    for ph in phases:
        a = ph.start
        while a < ph.end:
            b = min(ph.end, a + size)
            out.append((a, b))
            a = b
    return out or [(0, max(0, total - 1))]


def _clouds(room: Room, plate: LargePlate, robots: tuple[LiftRobot, LiftRobot],
            arms: list[Arm], q: FloatArray, plate_poses: FloatArray,
            phases: list[PhaseRecord], grip: tuple[int, int], names: list[str],
            rolls: tuple[int, int], settings: LiftSettings
            ) -> tuple[list[CloudChunk], list[str]]:
    conn = settings.connection
    # Each leg is one servo step, during which every joint turns at a constant speed: the
    # law with P = 1/dt lands on the next sample in one step, linearly (as the servos do).
    step_law = MotionSettings(p_gain=1.0 / settings.motion.dt, dt=settings.motion.dt,
                              arrival_tolerance=1e-12)
    cloud_settings = replace(settings.cloud, motion=step_law)
    placements = [cloud2world(r.foothold) for r in robots]
    att = (plate_attachment(plate, arms[0], names[0], rolls[0]),)
    collisions: list[str] = []
    chunks: list[CloudChunk] = []
    lying_start = plate.boxes(plate_poses[0])
    lying_end = plate.boxes(plate_poses[-1])
    for a, b in _chunks(len(q), phases, settings.chunk_steps):
        bodies = []
        for i in range(2):
            qc = arms[i].chain_q(q[a:b + 1, i])
            legs = compute_clouds(qc[:-1], qc[1:], conn, cloud_settings)
            boxes = np.unique(np.concatenate([c.boxes for c in legs]), axis=0)
            for c in legs:
                if c.self_collision is not None:
                    collisions.append(f"robot {i} self-collides (submodules "
                                      f"{c.self_collision.submodules}) at step {a}")
                    break
            bodies.append(placements[i].apply(boxes))
        held = grip[0] <= a and b <= grip[1] and b > a
        if held and plate.passive_roll:
            # the plate turns on its connectors' passive joints relative to robot 0's end:
            # its boxes at every servo pose, each slab grown by half the largest motion of a
            # plate point between two samples (a conservative swept volume)
            with_plate = _swept_plate(plate, plate_poses[a:b + 1])
            plate_boxes = with_plate
        elif held:
            qc = arms[0].chain_q(q[a:b + 1, 0])
            legs = compute_clouds(qc[:-1], qc[1:], conn, cloud_settings, att)
            with_plate = placements[0].apply(np.unique(np.concatenate(
                [c.boxes for c in legs]), axis=0))
            plate_boxes = _minus(with_plate, bodies[0])
        else:
            plate_boxes = lying_start if a < grip[0] else lying_end
            with_plate = bodies[0]
        chunks.append(CloudChunk(a, b, (bodies[0], bodies[1]), plate_boxes))
        for name, boxes in (("robot 0", bodies[0]), ("robot 1", bodies[1]),
                            ("the plate", with_plate if held else np.zeros((0, 3), int))):
            hit = _solid_hits(room, boxes)
            if len(hit):
                collisions.append(f"{name} enters solid box {hit[0].tolist()} of the room "
                                  f"(steps {a}..{b})")
        common = _intersect(bodies[0], bodies[1])
        if len(common):
            collisions.append(f"the robots meet in box {common[0].tolist()} (steps {a}..{b})")
    return chunks, collisions


SWEEP_STEP: float = 1.6e-4
"""Largest motion of a plate point (m) between the poses at which a passive-roll plate's
swept boxes are taken (the slab grown by half of it, below the 0.1 mm box tolerance)."""


def _swept_plate(plate: LargePlate, poses: FloatArray) -> IntArray:
    """Room boxes (M, 3) the plate sweeps over poses (K, 4, 4): consecutive poses are
    subdivided (straight line for the origin, the shortest rotation between the frames) until
    no plate point moves more than :data:`SWEEP_STEP` between sub-poses, and the slab at each
    is grown by half of that, so that the motion between sub-poses is covered."""
    radius = float(np.linalg.norm(plate.half_extents))
    subs = [poses[:1]]
    for k in range(len(poses) - 1):
        a, b = poses[k], poses[k + 1]
        rel = a[:3, :3].T @ b[:3, :3]
        dth = float(np.arccos(np.clip((np.trace(rel) - 1) / 2, -1, 1)))
        move = float(np.linalg.norm(b[:3, 3] - a[:3, 3])) + dth * radius
        if move <= 1e-12:
            continue
        n = max(1, int(np.ceil(move / SWEEP_STEP)))
        subs.append(PlateSegment("sweep", a, b).poses(np.arange(1, n + 1) / n))
    dense = np.concatenate(subs)
    boxes = [plate.boxes(p, inflate=SWEEP_STEP / 2) for p in dense]
    out: IntArray = np.unique(np.concatenate(boxes), axis=0)
    return out


def _solid_hits(room: Room, boxes: IntArray) -> IntArray:
    if len(boxes) == 0:
        return boxes
    bad = ~room.contains(boxes) | room.is_solid(boxes)
    out: IntArray = boxes[bad]
    return out


def _intersect(a: IntArray, b: IntArray) -> IntArray:
    if len(a) == 0 or len(b) == 0:
        return np.zeros((0, 3), dtype=np.int64)
    sb = {tuple(x) for x in b.tolist()}
    return np.array([x for x in a.tolist() if tuple(x) in sb], dtype=np.int64).reshape(-1, 3)


def _minus(a: IntArray, b: IntArray) -> IntArray:
    sb = {tuple(x) for x in b.tolist()}
    return np.array([x for x in a.tolist() if tuple(x) not in sb], dtype=np.int64).reshape(-1, 3)


def obb_gap(c1: FloatArray, r1: FloatArray, h1: FloatArray, c2: FloatArray, r2: FloatArray,
            h2: FloatArray) -> FloatArray:
    """A lower bound on the distance between oriented boxes (separating-axis test over the
    15 axes; negative or 0 when they overlap): centres (N, 3), rotations (N, 3, 3) (columns =
    axes), half extents (N, 3). Returns (N,)."""
    a1 = r1.swapaxes(1, 2)
    a2 = r2.swapaxes(1, 2)
    cross = np.cross(a1[:, :, None, :], a2[:, None, :, :]).reshape(len(c1), 9, 3)
    axes = np.concatenate([a1, a2, cross], axis=1)
    norm = np.linalg.norm(axes, axis=2)
    valid = norm > 1e-9
    axes = axes / np.where(valid, norm, 1.0)[:, :, None]
    d = np.abs(np.einsum("nad,nd->na", axes, c2 - c1))
    e1 = np.einsum("nab,nb->na", np.abs(axes @ r1), h1)
    e2 = np.einsum("nab,nb->na", np.abs(axes @ r2), h2)
    gap = np.where(valid, d - e1 - e2, -np.inf)
    out: FloatArray = gap.max(axis=1)
    return out


def _plate_clearance(plate: LargePlate, arms: list[Arm], q: FloatArray,
                     plate_poses: FloatArray, phases: list[PhaseRecord],
                     grip: tuple[int, int]) -> list[str]:
    """Exact clearance of the plate to every submodule (each inside its cube and its ball)
    of both robots but a robot's gripping element from its descent to its departure, with
    the motion between samples bounded (a submodule point moves at most ``Σ|Δq|·4·BOX``, a
    plate point at most ``|Δp| + |Δθ|·r``)."""
    out: list[str] = []
    half = plate.half_extents
    radius = float(np.linalg.norm(half))
    contact_from = next((ph.start for ph in phases if ph.name in ("descend", "grip")), 0)
    t_n = len(q)
    dp = np.linalg.norm(np.diff(plate_poses[:, :3, 3], axis=0), axis=1)
    rel = np.einsum("tji,tjk->tik", plate_poses[:-1, :3, :3], plate_poses[1:, :3, :3])
    dth = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))
    centre_pl = plate_poses[:, :3, 3] - plate_poses[:, :3, 0] * plate.thickness / 2
    for i in range(2):
        _t, rot, centre = arms[i].frames(q[:, i])
        base = arms[i].base
        rot_w = base[:3, :3][None, None] @ rot  # (T, 8, 3, 3)
        cen_w = np.einsum("ab,tkb->tka", base[:3, :3], centre) + base[:3, 3]
        move = np.abs(np.diff(q[:, i], axis=0)).sum(axis=1) * 4 * BOX + dp + dth * radius
        margin = np.zeros(t_n)
        margin[:-1] = np.maximum(margin[:-1], move / 2)
        margin[1:] = np.maximum(margin[1:], move / 2)
        # ball gap
        local = np.einsum("tji,tkj->tki", plate_poses[:, :3, :3], cen_w - centre_pl[:, None, :])
        excess = np.maximum(np.abs(local) - half[None, None, :], 0.0)
        ball = np.linalg.norm(excess, axis=2) - model.BALL_RADIUS  # (T, 8)
        cube = obb_gap(cen_w.reshape(-1, 3), rot_w.reshape(-1, 3, 3),
                       np.full((t_n * 8, 3), model.HALF_CUBE),
                       np.repeat(centre_pl, 8, axis=0),
                       np.repeat(plate_poses[:, :3, :3], 8, axis=0),
                       np.tile(half, (t_n * 8, 1))).reshape(t_n, 8)
        gap = np.maximum(ball, cube) - margin[:, None]
        contact = np.zeros(gap.shape, dtype=bool)
        contact[contact_from:, 6:] = True  # the chain's last element holds the plate
        bad = (gap < 0) & ~contact
        if bad.any():
            t, k = np.argwhere(bad)[0]
            out.append(f"robot {i}'s submodule {k if not arms[i].reversed else 7 - k} meets "
                       f"the plate at step {t} (gap {gap[t, k] * 1e3:.2f} mm with the motion "
                       f"bound)")
    return out


