"""The backward chain: the metamodule rooted at module 1's C3X (``movebw`` / ``reachbw``).

When the end connector C3X is locked and C0X is free, the metamodule is a chain
walked from module 1's sub3 back to module 0's sub0. This module walks it
directly (each joint turned by minus its angle, each element step taken along
-X), not by inverting the forward result.

**Backward root frame** (the report's "M3" referential, made like the forward
root): module 1's element B (submodules 6 and 7) is centred at the origin, in
box (0, 0, 0); C3X is locked facing -z (to whatever is in box (0, 0, -1)), and
its connector frame equals the forward root connector's: normal -z, reference +x,
third axis -y. So sub7's local axes map X -> -z, Y -> +x, Z -> -y
(:data:`BACKWARD_ELEMENT2ROOT`). In the zero pose the metamodule stands in boxes
(0,0,0)…(0,0,3) of this frame, with C0X on top at (0, 0, 0.385) facing +z.

**movebw arguments** (report 2.1.3: "the arguments of movebw are inverted"): the
argument order is the joint order walked from the fixed C3X, so ``arg0`` is the
servo next to C3X (module 1's S2, joint 5) and ``arg5`` module 0's S1 (joint 0):
``q[5 - i] = arg_i`` (same move units: the S/M pattern is a palindrome). The
angles are the servos' own positions (no sign change).

Identity (tested): the backward chain is the forward chain of the reversed joint
vector, turned by +π/2 about z, with every submodule frame composed with the
half turn :data:`FLIP` (X -> -X, n -> -n). :func:`solve_ik_backward` uses it to
solve ``reachbw`` with the forward solver.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.model.constants import BOX, HALF_CUBE, Connection, FloatArray
from roombots.model.ik import DEFAULT_IK, IKResult, IKSettings, solve_ik
from roombots.model.kinematics import (
    CONNECTOR2SUB,
    CONNECTOR_SUBMODULE,
    Kinematics,
    as_joint_batch,
    matrix_from_diagonal_angle,
    matrix_from_x_angle,
)

BACKWARD_ELEMENT2ROOT = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
"""Rotation of sub7's local axes in the backward root frame, shape (3, 3).

Columns: X -> (0,0,-1), Y -> (1,0,0), Z -> (0,-1,0)."""

FLIP = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]])
"""Half turn about (0,-1,1)/√2: X -> -X, Y -> -Z, Z -> -Y, n -> -n, shape (3, 3)."""

RZ90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
"""Rotation by +π/2 about the root frame z, shape (3, 3)."""

RX90 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""Rotation by +π/2 about local x, shape (3, 3)."""


def q_from_movebw(args_move: npt.ArrayLike) -> FloatArray:
    """Joint vector (rad), shape (..., 6), from ``movebw`` arguments in move units."""
    a = np.asarray(args_move, dtype=np.float64)
    model.check_joint_shape(a, "movebw")
    return model.rad_from_move(a[..., ::-1])


def movebw_from_q(q_rad: npt.ArrayLike) -> FloatArray:
    """``movebw`` arguments (move units), shape (..., 6), of a joint vector (rad)."""
    q = np.asarray(q_rad, dtype=np.float64)
    model.check_joint_shape(q, "q_rad")
    return model.move_from_rad(q)[..., ::-1]


def backward_submodule_poses(
    q: FloatArray, connection: Connection | str
) -> tuple[FloatArray, FloatArray]:
    """Rotations (N, 8, 3, 3) and centres (N, 8, 3) of the 8 submodules, backward frame.

    ``q`` has shape (N, 6) (rad, forward joint order); the walk starts at sub7.
    """
    conn = Connection.parse(connection)
    n = q.shape[0]
    rot = np.empty((n, 8, 3, 3))
    centre = np.empty((n, 8, 3))
    r = np.repeat(BACKWARD_ELEMENT2ROOT[None], n, axis=0)
    c = np.zeros((n, 3))
    unroll = matrix_from_x_angle(np.full(n, -conn.roll))
    for m in (1, 0):
        s1, mm, s2 = q[:, 3 * m], q[:, 3 * m + 1], q[:, 3 * m + 2]
        k = 4 * m
        rot[:, k + 3] = r
        centre[:, k + 3] = c
        r = r @ matrix_from_diagonal_angle(-s2)
        rot[:, k + 2] = r
        centre[:, k + 2] = c
        r = r @ matrix_from_x_angle(-mm)
        c = c - BOX * r[:, :, 0]
        rot[:, k + 1] = r
        centre[:, k + 1] = c
        r = r @ matrix_from_diagonal_angle(-s1)
        rot[:, k] = r
        centre[:, k] = c
        if m == 1:
            r = r @ unroll
            c = c - BOX * r[:, :, 0]
    return rot, centre


def backward_kinematics(q: npt.ArrayLike, connection: Connection | str) -> Kinematics:
    """Kinematics of joint vectors ``q`` (rad), (N, 6) or (6,), in the backward root frame.

    Same dataclass as :func:`roombots.model.kinematics.forward_kinematics`, same
    submodule and connector indices; only the frame differs. Its ``end_*``
    properties still name module 1's C3X (here the fixed root connector); the
    free connector is :func:`free_transform` (module 0's C0X).
    """
    qb = as_joint_batch(q)
    conn = Connection.parse(connection)
    rot, centre = backward_submodule_poses(qb, conn)
    conn_rot = rot[:, CONNECTOR_SUBMODULE] @ CONNECTOR2SUB[None]
    conn_pos = centre[:, CONNECTOR_SUBMODULE] + HALF_CUBE * conn_rot[:, :, :, 0]
    return Kinematics(
        q=qb,
        connection=conn,
        sub2root=rot,
        sub_centres_root=centre,
        connector2root=conn_rot,
        connector_positions_root=conn_pos,
    )


def free_transform(kin: Kinematics) -> FloatArray:
    """Pose of module 0's C0X (the free end of the backward chain), shape (N, 4, 4)."""
    i = model.ROOT_CONNECTOR_INDEX
    t = np.zeros((len(kin.q), 4, 4))
    t[:, :3, :3] = kin.connector2root[:, i]
    t[:, :3, 3] = kin.connector_positions_root[:, i]
    t[:, 3, 3] = 1.0
    return t


def solve_ik_backward(
    target2bw: npt.ArrayLike,
    connection: Connection | str = model.DEFAULT_CONNECTION,
    q_seed: npt.ArrayLike | None = None,
    settings: IKSettings = DEFAULT_IK,
) -> IKResult:
    """``reachbw``: joint vector (forward order) putting C0X on ``target2bw`` (4, 4).

    The target is given in the backward root frame (build it with
    :func:`roombots.model.ik.target_from_reach`). Solved by the forward solver on the
    reversed joints (see the module docstring); ``q`` of the result is in the
    forward joint order, and ``shape_index`` indexes the reversed vector.
    """
    t = np.asarray(target2bw, dtype=np.float64)
    if t.shape != (4, 4):
        raise ValueError(f"target2bw: expected shape (4, 4), got {t.shape}")
    fwd = np.eye(4)
    fwd[:3, :3] = RZ90.T @ t[:3, :3] @ RX90
    fwd[:3, 3] = RZ90.T @ t[:3, 3]
    seed = None if q_seed is None else np.asarray(q_seed, dtype=np.float64)[::-1]
    res = solve_ik(fwd, connection, seed, settings)
    return IKResult(
        res.status, res.q[::-1].copy(), res.position_error, res.orientation_error,
        res.iterations, res.from_shape, res.elapsed_s, res.shape_index, res.reason,
    )
