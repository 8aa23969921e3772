"""The sweep kernel's own kinematics (numba, :mod:`roombots.clouds.kernel_fk`) against the model's
:func:`roombots.model.kinematics.forward_kinematics`: the kernel computes the poses between the
samples itself, so a drift between the two chains would make clouds wrong between samples."""

from __future__ import annotations

import numpy as np
import pytest

from roombots.clouds.kernel_fk import _fk, _interp, _pose_body
from roombots.model.constants import Connection
from roombots.model.kinematics import forward_kinematics

CONNECTIONS = ["SRS", "PAR", "SRZ", "PER"]


def _kernel_fk(q: np.ndarray, conn: Connection) -> tuple[np.ndarray, np.ndarray]:
    """Submodule rotations (N, 8, 3, 3) and centres (N, 8, 3) from the kernel's ``_fk``."""
    rot = np.empty((len(q), 8, 3, 3))
    cen = np.empty((len(q), 8, 3))
    ws = np.empty((3, 3, 3))
    for i in range(len(q)):
        _fk(np.ascontiguousarray(q[i]), conn.roll, rot[i], cen[i], ws)
    return rot, cen


@pytest.mark.parametrize("connection", CONNECTIONS)
def test_kernel_fk_equals_model_fk(connection: str) -> None:
    conn = Connection.parse(connection)
    rng = np.random.default_rng(1000 + CONNECTIONS.index(connection))
    q = rng.uniform(-2 * np.pi, 2 * np.pi, (500, 6))
    # include the shape positions' exact quarter turns, where sin/cos are (near) 0 and ±1
    q[:100] = rng.integers(-4, 5, (100, 6)) * (np.pi / 2)
    rot, cen = _kernel_fk(q, conn)
    fk = forward_kinematics(q, conn)
    np.testing.assert_allclose(rot, fk.sub2root, rtol=0, atol=1e-12)
    np.testing.assert_allclose(cen, fk.sub_centres_root, rtol=0, atol=1e-12)
    # the kernel's result is a real pose chain, not a shared buffer: rotations are proper
    np.testing.assert_allclose(rot @ np.swapaxes(rot, -1, -2),
                               np.broadcast_to(np.eye(3), rot.shape), atol=1e-12)


@pytest.mark.parametrize("connection", CONNECTIONS)
def test_kernel_pose_between_samples_is_fk_of_the_interpolated_joints(connection: str) -> None:
    """``_pose_body`` at a fractional sample index: the FK of the linearly interpolated joint
    vector (the servo law inside a step); at an integer index: the cached sample pose."""
    conn = Connection.parse(connection)
    rng = np.random.default_rng(2000 + CONNECTIONS.index(connection))
    q = np.cumsum(rng.uniform(-0.05, 0.05, (12, 6)), axis=0)
    fk = forward_kinematics(q, conn)
    n_bodies = 8
    body_sub = np.arange(8, dtype=np.int64)
    body_rot = np.repeat(np.eye(3)[None], n_bodies, axis=0)
    body_off = np.zeros((n_bodies, 3))
    brot = np.ascontiguousarray(fk.sub2root)
    bcen = np.ascontiguousarray(fk.sub_centres_root)
    qtmp = np.empty(6)
    srot = np.empty((8, 3, 3))
    scen = np.empty((8, 3))
    ws = np.empty((3, 3, 3))
    rot_out = np.empty((n_bodies, 3, 3))
    cen_out = np.empty((n_bodies, 3))
    for tau in [0.0, 0.25, 3.5, 7.0, 10.9, 11.0]:
        _pose_body(q, tau, conn.roll, brot, bcen, body_sub, body_rot, body_off, qtmp, srot,
                   scen, ws, rot_out, cen_out)
        i = int(np.floor(tau))
        f = tau - i
        q_tau = q[i] if i == len(q) - 1 else q[i] + f * (q[i + 1] - q[i])
        _interp(q, tau, qtmp)
        np.testing.assert_allclose(qtmp, q_tau, rtol=0, atol=1e-15)
        ref = forward_kinematics(q_tau, conn)
        np.testing.assert_allclose(rot_out, ref.sub2root[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(cen_out, ref.sub_centres_root[0], rtol=0, atol=1e-12)
