"""Swept-volume voxelisation kernel behind :func:`roombots.cloud.compute_clouds`.

(Interim implementation: conservative ball bound with a motion bound between
samples. To be replaced by the exact submodule kernel with the same interface.)
"""

from __future__ import annotations

import numpy as np

from roombots import model
from roombots.kinematics import submodule_poses
from roombots.model import BALL_RADIUS, BOX, Connection, FloatArray
from roombots.motion import simulate_moves

# Lever arm bound: element steps from the axis point of joint j to element of submodule k.
_JOINT_ELEMENT = np.array([0, 0, 1, 2, 2, 3])


def lever_arms() -> FloatArray:
    """Upper bound (m) on the distance of any point of submodule k from joint j's axis,
    shape (6, 8); 0 where joint j does not move submodule k."""
    out = np.zeros((6, 8))
    for j in range(6):
        first_moved = [1, 2, 3, 5, 6, 7][j]
        for k in range(8):
            if k >= first_moved:
                steps = abs(int(model.SUBMODULE_ELEMENT[k]) - int(_JOINT_ELEMENT[j]))
                out[j, k] = steps * BOX + BALL_RADIUS
    return out


LEVER = lever_arms()


def sweep_clouds(q_from: FloatArray, q_to: FloatArray, conn: Connection, settings):  # type: ignore[no-untyped-def]
    from roombots.cloud import Cloud

    traj = simulate_moves(q_from, q_to, settings.motion)
    out = []
    offs = np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij")).reshape(3, -1).T
    for i in range(len(q_from)):
        _, q = traj.single(i)
        dq = np.abs(np.diff(q, axis=0))
        delta = dq @ LEVER  # (T-1, 8) bound of motion per interval
        sub = np.maximum(1, np.ceil(delta.max(axis=1) / settings.accuracy)).astype(int)
        pts = [q[:1]]
        for t in range(len(dq)):
            f = (np.arange(1, sub[t] + 1) / sub[t])[:, None]
            pts.append(q[t] + f * (q[t + 1] - q[t]))
        qs = np.concatenate(pts)
        margin = settings.accuracy / 2
        _, centres = submodule_poses(qs, conn)
        c = centres.reshape(-1, 3)
        base = np.rint(c / BOX).astype(np.int64)
        cand = (base[:, None, :] + offs[None]).reshape(-1, 3)
        cc = np.repeat(c, len(offs), axis=0)
        gap = np.abs(cc - cand * BOX) - BOX / 2 + settings.tolerance
        d = np.linalg.norm(np.maximum(gap, 0), axis=1)
        hit = d < BALL_RADIUS + margin
        boxes = np.unique(cand[hit], axis=0)
        out.append(Cloud(boxes=boxes, duration_s=float(traj.durations[i])))
    return out
