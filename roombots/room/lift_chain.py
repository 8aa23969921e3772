"""One arm of a cooperative lift as a forward chain in the room, the lift's settings and
statuses, the Newton projection onto ``free connector = target`` and the servo law on a goal
stream (issue 16; the solver is :mod:`roombots.room.lift`, the kernels
:mod:`roombots.room.lift_kernel`)."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from roombots import model
from roombots.clouds.api import DEFAULT_CLOUD, CloudSettings
from roombots.model.constants import Connection, FloatArray, IntArray
from roombots.model.ik import jacobian
from roombots.model.kinematics import CONNECTOR2SUB, forward_kinematics, submodule_poses
from roombots.model.motion import DEFAULT_MOTION, MotionSettings
from roombots.room import lift_kernel
from roombots.room.footholds import Fixed, Foothold, cloud2world, connector2world

_K_NEWTON: Any = lift_kernel.newton_batch
_K_CONTINUE: Any = lift_kernel.continue_path
_K_TRACK: Any = lift_kernel.track_goals_kernel

GOAL_POSITION_ERROR: float = 0.001
"""Issue 16's goal for the constraint error at every servo step (m)."""
GOAL_ANGLE_ERROR: float = math.radians(0.5)
"""... and for the angle (rad)."""


class LiftStatus(enum.StrEnum):
    """Outcome of a lift."""

    OK = "ok"
    OUT_OF_REACH = "out_of_reach"
    """A plate pose puts a connector where a robot cannot reach (any grip roll)."""
    NO_CONSISTENT_IK = "no_consistent_ik"
    """Every pose is reachable, but no grip follows the whole path continuously."""
    COLLISION = "collision"
    """A cloud meets the room or the other robot, a self-collision, or the plate meets a
    body."""
    VIOLATION = "violation_over_tolerance"
    """The closed chain opens by more than the grip tolerance at some servo step."""


@dataclass(frozen=True)
class LiftSettings:
    """Parameters of a cooperative lift (defaults beside them)."""

    connection: Connection = model.DEFAULT_CONNECTION
    grip_position_tolerance: float = 0.003
    """A lift whose constraint error exceeds this (m) is refused (the docking tolerance)."""
    grip_angle_tolerance: float = 0.05
    """... or this angle (rad)."""
    newton_tolerance: float = 1e-9
    """Newton stops when position (m) and angle (rad) residuals are below this."""
    newton_iterations: int = 12
    path_step: float = 0.01
    """Continuation step: largest motion of a plate point within 0.3 m of its centre (m)."""
    max_joint_jump: float = 0.35
    """A continuation step that turns a joint by more than this (rad) is a branch jump."""
    speed_fraction: float = 0.8
    """The fastest servo turns at this fraction of its maximum speed."""
    approach_height: float = 0.02
    """The approach comes down onto the plate connector from this height (m)."""
    motion: MotionSettings = field(default_factory=lambda: DEFAULT_MOTION)
    cloud: CloudSettings = field(default_factory=lambda: DEFAULT_CLOUD)
    clouds: bool = True
    """Compute the clouds and the collision checks (off: kinematics only)."""
    chunk_steps: int = 16
    """Servo steps per cloud chunk (the robots are checked against each other per chunk)."""
    max_duration_s: float = 120.0
    """A lift longer than this is a ``ValueError`` (checked before the servo steps)."""
    grab_position: float = 0.006
    """A robot whose free end is this close (m) to a grip pose already holds it (no
    approach)."""
    grab_angle: float = 0.1
    passive_follow: tuple[float | None, ...] = (None,)
    """With a passive-roll plate: the passive joints' profiles tried in order until one
    passes every check: ``None`` the 5-D minimum-norm projection (the joint turns as the
    arm's smallest motion wants); ``f`` the end connector keeps ``f`` of the plate's turn off
    its own roll (1: it does not turn about the vertical at all, the turntable takes the
    whole turn). Default: the minimum-norm one only (fixed profiles f = 0.25..1 were measured
    to fail wherever the minimum-norm one fails, docs/lift.md)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "connection", Connection.parse(self.connection))
        for name in ("grip_position_tolerance", "grip_angle_tolerance", "newton_tolerance",
                     "path_step", "max_joint_jump", "approach_height", "max_duration_s",
                     "grab_position", "grab_angle"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a finite number > 0, got {v!r}")
        if not 0 < self.speed_fraction <= 1:
            raise ValueError(f"speed_fraction: expected 0 < f <= 1, got {self.speed_fraction}")
        if not self.passive_follow or len(self.passive_follow) > 8 or not all(
                f is None or (math.isfinite(f) and -2 <= f <= 2) for f in self.passive_follow):
            raise ValueError(f"passive_follow: expected 1..8 profiles, each None or a number "
                             f"in [-2, 2], got {self.passive_follow!r}")
        if not 1 <= self.newton_iterations <= 100:
            raise ValueError(f"newton_iterations: expected 1..100, got {self.newton_iterations}")
        if not 1 <= self.chunk_steps <= 1000:
            raise ValueError(f"chunk_steps: expected 1..1000, got {self.chunk_steps}")


DEFAULT_LIFT = LiftSettings()


@dataclass(frozen=True)
class LiftRobot:
    """One metamodule of the pair: its foothold, its joints at the start (rad, forward
    order) and, optionally, the plate connector it grips (default: the nearest)."""

    foothold: Foothold
    q: tuple[float, ...]
    connector: str | None = None


# --- One arm as a forward chain in the room ------------------------------------------------


class Arm:
    """A robot's free end connector as the end of a forward chain placed in the room.

    With C0X held it is the forward chain in ``root2world``; with C3X held it is the
    forward chain of the reversed joints in ``cloud2world`` (docs/room.md), whose end
    connector is the held robot's C0X up to a constant rotation ``m``.
    """

    def __init__(self, foothold: Foothold, connection: Connection) -> None:
        self.foothold = foothold
        self.connection = connection
        self.reversed = foothold.fixed is Fixed.C3X
        self.base = cloud2world(foothold).matrix()
        self.free_connector = (model.ROOT_CONNECTOR_INDEX if self.reversed
                               else model.END_CONNECTOR_INDEX)
        self.m = np.eye(4)
        if self.reversed:
            q = np.array([[0.3, -0.7, 1.1, 0.2, 0.5, -0.4]])
            held = connector2world(foothold, q, connection, model.ROOT_CONNECTOR_INDEX)[0]
            mirror = self.base @ forward_kinematics(q[:, ::-1], connection).end_transform()[0]
            m = np.linalg.inv(mirror) @ held
            m[np.abs(m) < 1e-9] = 0.0
            assert np.abs(m[:3, 3]).max() < 1e-9 and np.abs(np.abs(m[:3, :3]).sum(0) - 1
                                                              ).max() < 1e-9
            self.m = np.round(m)

    def chain_q(self, q: FloatArray) -> FloatArray:
        return q[..., ::-1] if self.reversed else q

    def frames(self, q: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Free connector frames (N, 4, 4) in the room, and the chain's submodule poses."""
        qc = np.ascontiguousarray(self.chain_q(np.atleast_2d(q)))
        rot, centre = submodule_poses(qc, self.connection)
        r_end = rot[:, 7] @ CONNECTOR2SUB[model.END_CONNECTOR_INDEX]
        p_end = centre[:, 7] + model.HALF_CUBE * r_end[:, :, 0]
        t = np.zeros((len(qc), 4, 4))
        t[:, :3, :3] = r_end
        t[:, :3, 3] = p_end
        t[:, 3, 3] = 1.0
        return self.base[None] @ t @ self.m[None], rot, centre

    def jacobian_world(self, rot: FloatArray, centre: FloatArray, p_end_root: FloatArray
                       ) -> FloatArray:
        """Geometric Jacobian (N, 6, 6) in the room, columns in forward joint order."""
        j = jacobian(rot, centre, p_end_root)
        r = self.base[:3, :3]
        j = np.concatenate([r @ j[:, :3], r @ j[:, 3:]], axis=1)
        return j[:, :, ::-1] if self.reversed else j

    def target_root(self, target2world: FloatArray) -> FloatArray:
        """A free-connector target (4, 4) as an end-connector target of the chain's root."""
        out: FloatArray = np.linalg.inv(self.base) @ target2world @ np.linalg.inv(self.m)
        return out

    def q_from_chain(self, q: FloatArray) -> FloatArray:
        return q[::-1].copy() if self.reversed else q.copy()

    def kernel_args(self) -> tuple[Any, ...]:
        """The arm's constant arguments of the compiled kernels (:mod:`lift_kernel`)."""
        return (np.ascontiguousarray(self.base), np.ascontiguousarray(self.m),
                *lift_kernel.arm_constants(self.connection.roll))


def passive_errors(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """For a passive-roll grip: position distances (N,), angles between the normals (x axes)
    (N,) and the passive joint's angle (N,) (the roll of ``a`` about ``b``'s x axis,
    ``atan2(a_y·b_z, a_y·b_y)``, rad) between frames (N, 4, 4)."""
    pos = np.linalg.norm(a[:, :3, 3] - b[:, :3, 3], axis=1)
    cos = np.einsum("ni,ni->n", a[:, :3, 0], b[:, :3, 0])
    sin = np.linalg.norm(np.cross(a[:, :3, 0], b[:, :3, 0]), axis=1)
    roll = np.arctan2(np.einsum("ni,ni->n", a[:, :3, 1], b[:, :3, 2]),
                      np.einsum("ni,ni->n", a[:, :3, 1], b[:, :3, 1]))
    return pos, np.arctan2(sin, cos), roll


def frame_errors(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Position distances (N,) and rotation angles (N,) between frames (N, 4, 4)."""
    pos = np.linalg.norm(a[:, :3, 3] - b[:, :3, 3], axis=1)
    rel = np.einsum("nji,njk->nik", a[:, :3, :3], b[:, :3, :3])
    cos = (np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0
    return pos, np.arccos(np.clip(cos, -1.0, 1.0))


def rotvec(r: FloatArray) -> FloatArray:
    """Rotation vectors (N, 3) of rotations (N, 3, 3) (angles below π; scipy near π)."""
    cos = np.clip((np.trace(r, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    axis = np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0],
                     r[:, 1, 0] - r[:, 0, 1]], axis=1)
    sin = np.sin(angle)
    out = np.empty_like(axis)
    small = angle < 1e-6
    out[small] = axis[small] / 2.0
    big = angle > math.pi - 1e-3
    mid = ~small & ~big
    out[mid] = axis[mid] * (angle[mid] / (2.0 * sin[mid]))[:, None]
    if big.any():
        out[big] = Rotation.from_matrix(r[big]).as_rotvec()
    return out


def newton(arm: Arm, targets: FloatArray, q0: FloatArray, settings: LiftSettings,
           passive: bool = False) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Project joint vectors (N, 6) onto ``free connector = target`` (N, 4, 4) by damped
    Newton; returns q (N, 6), position (N,) and angle (N,) residuals. Compiled
    (:func:`roombots.room.lift_kernel.newton_batch`), the arithmetic of
    :func:`newton_reference`. ``passive``: the grip's roll about the connector's normal is
    free (a passive joint in the plate): the 5-D constraint, position and normal, the angle
    residual the angle between the normals."""
    qc0 = np.ascontiguousarray(arm.chain_q(np.atleast_2d(np.asarray(q0, dtype=np.float64))))
    qc, pe, ae = _K_NEWTON(
        qc0, np.ascontiguousarray(targets, dtype=np.float64), *arm.kernel_args(),
        settings.newton_tolerance, settings.newton_iterations, bool(passive))
    return np.ascontiguousarray(arm.chain_q(qc)), pe, ae


def newton_reference(arm: Arm, targets: FloatArray, q0: FloatArray, settings: LiftSettings
                     ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`newton` in numpy, batched over the samples (the reference of the kernel)."""
    q = np.array(q0, dtype=np.float64, copy=True)
    eye = np.eye(6)
    pe = ae = np.full(len(q), np.inf)
    for _ in range(settings.newton_iterations + 1):
        t, rot, centre = arm.frames(q)
        e_pos = targets[:, :3, 3] - t[:, :3, 3]
        rel = targets[:, :3, :3] @ t[:, :3, :3].swapaxes(1, 2)
        e_rot = rotvec(rel)
        pe = np.linalg.norm(e_pos, axis=1)
        ae = np.linalg.norm(e_rot, axis=1)
        active = (pe > settings.newton_tolerance) | (ae > settings.newton_tolerance)
        if not active.any():
            break
        idx = np.nonzero(active)[0]
        p_end_root = centre[idx, 7] + model.HALF_CUBE * (rot[idx, 7] @ CONNECTOR2SUB[
            model.END_CONNECTOR_INDEX])[:, :, 0]
        jac = arm.jacobian_world(rot[idx], centre[idx], p_end_root)
        e = np.concatenate([e_pos[idx], e_rot[idx]], axis=1)
        jjt = jac @ jac.swapaxes(1, 2) + 1e-10 * eye
        step = (jac.swapaxes(1, 2) @ np.linalg.solve(jjt, e[:, :, None]))[:, :, 0]
        norm = np.abs(step).max(axis=1, keepdims=True)
        q[idx] += step * np.minimum(1.0, 0.5 / np.maximum(norm, 1e-300))
    return q, pe, ae


# --- Servo law on a goal stream -----------------------------------------------------------


def servo_goals(q: FloatArray, motion: MotionSettings = DEFAULT_MOTION) -> FloatArray:
    """Servo goals (T, ..., 6) that make the position-servo law land on the samples ``q``
    (T, ..., 6) one step later: ``g_k = q_k + (q_{k+1} - q_k) / (P·dt)``; a joint that moves
    less than the arrival tolerance gets its next sample as the goal (it snaps onto it).
    The last goal is the last sample."""
    g = q.copy()
    dq = np.diff(q, axis=0)
    ff = q[:-1] + dq / (motion.p_gain * motion.dt)
    small = np.abs(dq) < motion.arrival_tolerance
    g[:-1] = np.where(small, q[1:], ff)
    return g


def track_goals(q0: FloatArray, goals: FloatArray, motion: MotionSettings = DEFAULT_MOTION
                ) -> FloatArray:
    """The servo law run on a goal stream: samples (T, ..., 6) from ``q0`` (..., 6), one
    16 ms step per goal (each step ``v = P·(goal - q)`` clipped to the maximum speed, and
    to the acceleration limit if one is set; a servo within the arrival tolerance snaps onto
    its goal), as in :func:`roombots.model.motion.simulate_moves`. Compiled
    (:func:`roombots.room.lift_kernel.track_goals_kernel`); :func:`track_goals_reference` is
    the numpy form."""
    cur = np.asarray(q0, dtype=np.float64)
    g = np.ascontiguousarray(goals, dtype=np.float64).reshape(len(goals), -1, 6)
    out = _K_TRACK(
        np.ascontiguousarray(cur.reshape(-1, 6)), g,
        np.ascontiguousarray(np.broadcast_to(model.MAX_SPEED, (6,)), dtype=np.float64),
        float(motion.p_gain), float(motion.dt), float(motion.arrival_tolerance),
        -1.0 if motion.acceleration is None else float(motion.acceleration))
    return np.asarray(out.reshape(len(goals), *cur.shape))


def track_goals_reference(q0: FloatArray, goals: FloatArray, motion: MotionSettings = DEFAULT_MOTION
                ) -> FloatArray:
    """The servo law run on a goal stream: samples (T, ..., 6) from ``q0`` (..., 6), one
    16 ms step per goal (each step ``v = P·(goal - q)`` clipped to the maximum speed, and
    to the acceleration limit if one is set; a servo within the arrival tolerance snaps onto
    its goal), as in :func:`roombots.model.motion.simulate_moves` (numpy reference)."""
    vmax = model.MAX_SPEED
    cur = np.array(q0, dtype=np.float64, copy=True)
    v = np.zeros_like(cur)
    out = np.empty((len(goals), *cur.shape))
    out[0] = cur
    for k in range(len(goals) - 1):
        g = goals[k]
        arrived = np.abs(g - cur) < motion.arrival_tolerance
        v_new = np.clip(motion.p_gain * (g - cur), -vmax, vmax)
        if motion.acceleration is not None:
            dv = motion.acceleration * motion.dt
            v_new = np.clip(v_new, v - dv, v + dv)
        v = np.where(arrived, 0.0, v_new)
        cur = np.where(arrived, g, cur + v * motion.dt)
        near = np.abs(g - cur) < motion.arrival_tolerance
        if motion.acceleration is not None:
            near &= np.abs(v) <= motion.acceleration * motion.dt + 1e-12
        cur = np.where(near, g, cur)
        out[k + 1] = cur
    return out



@dataclass(frozen=True)
class PhaseRecord:
    """One phase of the lift: ``approach``, ``lock``, a plate leg, ``unlock``, ``depart``."""

    name: str
    start: int
    """First servo step index."""
    end: int
    """Last servo step index (inclusive)."""
    line: int | None = None


@dataclass(frozen=True)
class CloudChunk:
    """The clouds of servo steps ``start..end`` in the room: each robot's body (M, 3) and
    the plate's boxes (swept while held, lying otherwise)."""

    start: int
    end: int
    robots: tuple[IntArray, IntArray]
    plate: IntArray


