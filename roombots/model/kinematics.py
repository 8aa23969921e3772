"""Forward kinematics of the metamodule, batched over many joint vectors.

The chain of ``ROOMBOTS_MODEL.md`` ("Frames"), evaluated for N joint vectors at
once with numpy. Example::

    >>> import numpy as np
    >>> from roombots.model.kinematics import forward_kinematics
    >>> fk = forward_kinematics(np.zeros((1, 6)), "SRS")
    >>> fk.element_centres_root[0, 3].round(3).tolist()
    [0.0, 0.0, 0.33]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.model.constants import BOX, HALF_CUBE, Connection, FloatArray, IntArray


def _diagonal_rotation_terms() -> tuple[FloatArray, FloatArray, FloatArray]:
    """I, K and K² of the diagonal axis, for Rodrigues' formula."""
    n = model.DIAGONAL
    k = np.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])
    return np.eye(3), k, k @ k


_I3, _KN, _KN2 = _diagonal_rotation_terms()


def matrix_from_diagonal_angle(theta: FloatArray) -> FloatArray:
    """Rotations about the element diagonal ``n`` by ``theta``, shape (N,) -> (N, 3, 3)."""
    s = np.sin(theta)[:, None, None]
    c = (1.0 - np.cos(theta))[:, None, None]
    return _I3 + s * _KN + c * _KN2


def matrix_from_x_angle(theta: FloatArray) -> FloatArray:
    """Rotations about the local X axis by ``theta``, shape (N,) -> (N, 3, 3)."""
    n = theta.shape[0]
    r = np.zeros((n, 3, 3))
    c, s = np.cos(theta), np.sin(theta)
    r[:, 0, 0] = 1.0
    r[:, 1, 1] = c
    r[:, 1, 2] = -s
    r[:, 2, 1] = s
    r[:, 2, 2] = c
    return r


def _connector2sub() -> tuple[FloatArray, IntArray, IntArray, FloatArray]:
    """Constant frames of the 20 connectors in their submodule's frame.

    Returns the rotations (20, 3, 3) (columns: outward normal, reference
    direction, their cross product), the submodule index (0..7) of each
    connector, and, since each connector frame is its submodule frame with
    permuted and signed columns, those column indices (20, 3) and signs (20, 3).
    """
    rot = np.zeros((20, 3, 3))
    sub = np.zeros(20, dtype=np.int64)
    cols = np.zeros((20, 3), dtype=np.int64)
    signs = np.zeros((20, 3))
    for module in range(2):
        for pos, name in enumerate(model.CONNECTOR_NAMES):
            s, axis, sign = model.CONNECTOR_FACES[name]
            i = module * 10 + pos
            normal = np.zeros(3)
            normal[axis] = sign
            ref = np.zeros(3)
            ref[(axis + 1) % 3] = 1.0
            rot[i] = np.column_stack([normal, ref, np.cross(normal, ref)])
            sub[i] = module * 4 + s
            cols[i] = (axis, (axis + 1) % 3, (axis + 2) % 3)
            signs[i] = (sign, 1.0, sign)
    return rot, sub, cols, signs


CONNECTOR2SUB, CONNECTOR_SUBMODULE, _CONNECTOR_COLUMNS, _CONNECTOR_SIGNS = _connector2sub()


@dataclass(frozen=True)
class Kinematics:
    """Forward kinematics of N joint vectors, in the root frame.

    Attributes:
        q: joint vectors (rad), shape (N, 6).
        connection: the connection type.
        sub2root: rotation of each submodule's local frame, shape (N, 8, 3, 3).
        sub_centres_root: centre of each submodule's element, shape (N, 8, 3).
        connector2root: rotation of each connector frame (columns: normal,
            reference, cross), shape (N, 20, 3, 3); index = module*10 + position
            in :data:`roombots.model.constants.CONNECTOR_NAMES`.
        connector_positions_root: connector origins (face centres), shape (N, 20, 3).
    """

    q: FloatArray
    connection: Connection
    sub2root: FloatArray
    sub_centres_root: FloatArray
    connector2root: FloatArray
    connector_positions_root: FloatArray

    @property
    def element_centres_root(self) -> FloatArray:
        """Centres of the 4 elements, shape (N, 4, 3)."""
        return self.sub_centres_root[:, ::2]

    @property
    def element_boxes(self) -> IntArray:
        """Grid box of each element (nearest box centre), shape (N, 4, 3)."""
        return np.rint(self.element_centres_root / BOX).astype(np.int64)

    @property
    def end2root(self) -> FloatArray:
        """End connector (module 1's C3X) rotation, shape (N, 3, 3)."""
        return self.connector2root[:, model.END_CONNECTOR_INDEX]

    @property
    def end_position_root(self) -> FloatArray:
        """End connector origin, shape (N, 3)."""
        return self.connector_positions_root[:, model.END_CONNECTOR_INDEX]

    @property
    def end_normal_root(self) -> FloatArray:
        """End connector outward normal, shape (N, 3)."""
        return self.connector2root[:, model.END_CONNECTOR_INDEX, :, 0]

    def end_transform(self) -> FloatArray:
        """End connector pose as homogeneous transforms ``end2root``, shape (N, 4, 4)."""
        t = np.zeros((len(self.q), 4, 4))
        t[:, :3, :3] = self.end2root
        t[:, :3, 3] = self.end_position_root
        t[:, 3, 3] = 1.0
        return t


def as_joint_batch(q: npt.ArrayLike, name: str = "q") -> FloatArray:
    """Joint vectors as a float array of shape (N, 6); a single (6,) vector becomes (1, 6)."""
    arr = np.asarray(q, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2:
        raise ValueError(f"{name}: expected shape (6,) or (N, 6), got {arr.shape}")
    model.check_joint_shape(arr, name)
    return arr


def submodule_poses(
    q: FloatArray, connection: Connection | str
) -> tuple[FloatArray, FloatArray]:
    """Rotations (N, 8, 3, 3) and centres (N, 8, 3) of the 8 submodules.

    The inner loop of forward kinematics, without connectors; ``q`` must
    already have shape (N, 6) in radians.
    """
    conn = Connection.parse(connection)
    n = q.shape[0]
    rot = np.empty((n, 8, 3, 3))
    centre = np.empty((n, 8, 3))
    r = np.repeat(model.ROOT_ELEMENT2ROOT[None], n, axis=0)
    c = np.zeros((n, 3))
    roll = matrix_from_x_angle(np.full(n, conn.roll))
    for m in range(2):
        s1, mm, s2 = q[:, 3 * m], q[:, 3 * m + 1], q[:, 3 * m + 2]
        k = 4 * m
        rot[:, k] = r
        centre[:, k] = c
        r = r @ matrix_from_diagonal_angle(s1)
        rot[:, k + 1] = r
        centre[:, k + 1] = c
        c = c + BOX * r[:, :, 0]
        r = r @ matrix_from_x_angle(mm)
        rot[:, k + 2] = r
        centre[:, k + 2] = c
        r = r @ matrix_from_diagonal_angle(s2)
        rot[:, k + 3] = r
        centre[:, k + 3] = c
        if m == 0:
            c = c + BOX * r[:, :, 0]
            r = r @ roll
    return rot, centre


def forward_kinematics(q: npt.ArrayLike, connection: Connection | str) -> Kinematics:
    """Forward kinematics of joint vectors ``q`` (rad), shape (N, 6) or (6,)."""
    qb = as_joint_batch(q)
    conn = Connection.parse(connection)
    rot, centre = submodule_poses(qb, conn)
    # connector2root = sub2root @ CONNECTOR2SUB, i.e. permuted, signed columns.
    cols_first = rot.swapaxes(2, 3)
    conn_cols = cols_first[:, CONNECTOR_SUBMODULE[:, None], _CONNECTOR_COLUMNS]
    conn_cols *= _CONNECTOR_SIGNS[None, :, :, None]
    conn_rot = conn_cols.swapaxes(2, 3)
    conn_pos = centre[:, CONNECTOR_SUBMODULE] + HALF_CUBE * conn_cols[:, :, 0]
    return Kinematics(
        q=qb,
        connection=conn,
        sub2root=rot,
        sub_centres_root=centre,
        connector2root=conn_rot,
        connector_positions_root=conn_pos,
    )
