"""Inverse kinematics of the end connector: the ``reach`` instruction (report 2.1.3).

A target is an end-connector frame ``target2root`` (4, 4) in the root
frame: rotation columns (outward normal x, reference y, z = x × y) and origin at
the face centre (ROOMBOTS_MODEL.md, "Connectors"). :func:`target_from_reach`
builds it from the seven ``reach`` arguments.

:func:`solve_ik` works in three stages and always says what it found:

1. **Exact search** over the 1296 shape positions: if the end frame of one of
   them equals the target (to ``shape_tolerance``), it is the answer
   (``from_shape=True``); among several, the one nearest the seed.
2. **Damped least squares** (Levenberg–Marquardt, analytic geometric Jacobian,
   error = position and rotation vector) from the seed; it stops as soon as
   the position error is within ``position_tolerance`` and the orientation error
   within ``orientation_tolerance`` (like the report's solver, so that a coarse
   tolerance stops early on the same path).
3. If that fails, the same from the ``restarts`` shape positions whose end frames
   are nearest the target (all at once, vectorised).

Status: ``REACHED`` (residuals within tolerance), ``UNREACHABLE`` (a necessary
geometric condition fails, so no joint vector comes within tolerance; or no
start came within ``unreachable_position`` / ``unreachable_orientation``), or
``NOT_CONVERGED`` (the best start came close but not within tolerance). The
returned ``q`` is always the best joint vector found, with its true residuals.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from roombots import model
from roombots.model.constants import BOX, HALF_CUBE, Connection, FloatArray
from roombots.model.kinematics import forward_kinematics, submodule_poses
from roombots.model.shapes import shape_table


class IKStatus(enum.StrEnum):
    """Outcome of an inverse kinematics query."""

    REACHED = "reached"
    UNREACHABLE = "unreachable"
    NOT_CONVERGED = "not_converged"


@dataclass(frozen=True)
class IKSettings:
    """Parameters of :func:`solve_ik` (defaults beside them)."""

    position_tolerance: float = 0.005
    """The end connector is at the target when within this distance (m)."""
    orientation_tolerance: float = 0.01
    """... and its frame within this rotation angle of the target's (rad)."""
    shape_tolerance: float = 1e-6
    """Exact search: a shape position matches within this (m and rad)."""
    max_iterations: int = 100
    """Damped least squares iterations per start."""
    restarts: int = 24
    """Extra starts (nearest shape positions) when the seed's start fails."""
    orientation_scale: float = 0.1
    """Metres per radian when position and orientation errors are weighed together."""
    initial_damping: float = 1e-3
    """Initial Levenberg–Marquardt damping λ (m)."""
    unreachable_position: float = 0.02
    """No start came within this distance (m) ... -> UNREACHABLE."""
    unreachable_orientation: float = 0.2
    """... or within this angle (rad) -> UNREACHABLE (else NOT_CONVERGED)."""
    use_shapes: bool = True
    """Run the exact search over shape positions first."""

    def __post_init__(self) -> None:
        for name in (
            "position_tolerance", "orientation_tolerance", "shape_tolerance",
            "orientation_scale", "initial_damping", "unreachable_position",
            "unreachable_orientation",
        ):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: expected a finite number > 0, got {value!r}")
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations: expected >= 1, got {self.max_iterations}")
        if self.restarts < 0:
            raise ValueError(f"restarts: expected >= 0, got {self.restarts}")


DEFAULT_IK = IKSettings()


@dataclass(frozen=True)
class IKResult:
    """Outcome of :func:`solve_ik`.

    Attributes:
        status: reached, unreachable or did not converge.
        q: best joint vector found (rad), shape (6,); meaningful for every status
            (its residuals are the two errors below).
        position_error: distance from the end connector to the target (m).
        orientation_error: rotation angle between the end frame and the target (rad).
        iterations: damped least squares iterations used, over all starts.
        from_shape: whether ``q`` is a shape position found by the exact search.
        elapsed_s: wall time of the solve (s).
        shape_index: index in :func:`roombots.model.shapes.shape_table` when ``from_shape``.
        reason: one sentence on why the status was chosen.
    """

    status: IKStatus
    q: FloatArray
    position_error: float
    orientation_error: float
    iterations: int
    from_shape: bool
    elapsed_s: float
    shape_index: int | None = None
    reason: str = ""

    @property
    def reached(self) -> bool:
        return self.status is IKStatus.REACHED


# --- Targets -----------------------------------------------------------------


def target_from_reach(args: npt.ArrayLike) -> FloatArray:
    """Target frame ``target2root`` (4, 4) of a ``reach`` instruction's 7 arguments.

    ``args = (i, j, k, sx, sy, sz, r)``: the end element ends in box (i, j, k)
    (root-box units, root frame); its end connector sits on the box side with
    outward normal ``(sx, sy, sz)`` (one of them ±1), rolled by ``r·π/2`` about
    that normal. The frame: origin at the centre of that side, x = the normal,
    y = the root-frame axis after the normal's axis in x->y->z->x order, turned by
    ``r·π/2`` about x; z = x × y. Non-integer values are allowed (report 2.1.3):
    a non-axis side vector is normalised, its reference axis is the one after its
    largest component, made orthogonal to it.
    """
    a = np.asarray(args, dtype=np.float64)
    if a.shape != (7,):
        raise ValueError(f"reach: expected 7 arguments (i j k sx sy sz r), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"reach: expected finite numbers, got {a.tolist()}")
    side = a[3:6]
    length = float(np.linalg.norm(side))
    if length < 1e-9:
        raise ValueError(f"reach: expected a non-zero side (sx, sy, sz), got {side.tolist()}")
    x = side / length
    axis = int(np.argmax(np.abs(x)))
    ref = np.zeros(3)
    ref[(axis + 1) % 3] = 1.0
    ref = ref - (ref @ x) * x
    ref /= np.linalg.norm(ref)
    angle = a[6] * math.pi / 2.0
    y = math.cos(angle) * ref + math.sin(angle) * np.cross(x, ref)
    z = np.cross(x, y)
    t = np.eye(4)
    t[:3, :3] = np.column_stack([x, y, z])
    t[:3, 3] = a[:3] * BOX + HALF_CUBE * x
    return t


def check_target(target2root: npt.ArrayLike) -> FloatArray:
    """The target as a (4, 4) float array; raise ``ValueError`` if it is not a rigid frame."""
    t = np.asarray(target2root, dtype=np.float64)
    if t.shape != (4, 4):
        raise ValueError(f"target2root: expected shape (4, 4), got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("target2root: expected finite numbers")
    r = t[:3, :3]
    if np.abs(r.T @ r - np.eye(3)).max() > 1e-6 or np.linalg.det(r) < 0:
        raise ValueError(
            f"target2root: expected a rotation (orthonormal, det +1), got {r.round(6).tolist()}"
        )
    return t


# --- Residuals and Jacobian ----------------------------------------------------


def _end_frames(q: FloatArray, conn: Connection) -> tuple[FloatArray, FloatArray, FloatArray,
                                                           FloatArray]:
    """End positions (K, 3), end rotations (K, 3, 3) and all submodule poses."""
    rot, centre = submodule_poses(q, conn)
    r_end = rot[:, 7]
    p_end = centre[:, 7] + HALF_CUBE * r_end[:, :, 0]
    return p_end, r_end, rot, centre


def _errors(p: FloatArray, r: FloatArray, target: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Position error (K, 3) and rotation-vector error (K, 3), root frame."""
    e_pos = target[:3, 3][None] - p
    rel = target[:3, :3][None] @ r.swapaxes(1, 2)
    e_rot = Rotation.from_matrix(rel).as_rotvec()
    return e_pos, e_rot


def jacobian(rot: FloatArray, centre: FloatArray, p_end: FloatArray) -> FloatArray:
    """Geometric Jacobian of the end connector, shape (K, 6, 6).

    Rows: linear velocity (3) then angular velocity (3), root frame; columns:
    the six joints. ``rot`` (K, 8, 3, 3) and ``centre`` (K, 8, 3) are the
    submodule poses; ``p_end`` (K, 3) the end connector position.
    """
    n = model.DIAGONAL
    axes = np.stack(
        [rot[:, 0] @ n, rot[:, 1, :, 0], rot[:, 2] @ n,
         rot[:, 4] @ n, rot[:, 5, :, 0], rot[:, 6] @ n], axis=1
    )
    points = centre[:, [0, 2, 2, 4, 6, 6]]
    lin = np.cross(axes, p_end[:, None, :] - points)
    return np.concatenate([lin, axes], axis=2).swapaxes(1, 2)


@dataclass(frozen=True)
class _Run:
    q: FloatArray  # (K, 6)
    pos_err: FloatArray  # (K,)
    ori_err: FloatArray  # (K,)
    converged: np.ndarray  # (K,) bool
    iterations: int


def _dls(target: FloatArray, q0: FloatArray, conn: Connection, s: IKSettings) -> _Run:
    """Levenberg–Marquardt from K starts at once; each start stops when within tolerance."""
    q = q0.copy()
    k = len(q)
    w = np.array([1.0, 1.0, 1.0, s.orientation_scale, s.orientation_scale, s.orientation_scale])
    lam = np.full(k, s.initial_damping)
    p, r, rot, centre = _end_frames(q, conn)
    e_pos, e_rot = _errors(p, r, target)
    pos_err = np.linalg.norm(e_pos, axis=1)
    ori_err = np.linalg.norm(e_rot, axis=1)
    done = (pos_err <= s.position_tolerance) & (ori_err <= s.orientation_tolerance)
    iterations = 0
    eye = np.eye(6)
    for _ in range(s.max_iterations):
        active = np.nonzero(~done)[0]
        if len(active) == 0:
            break
        iterations += 1
        e = np.concatenate([e_pos[active], e_rot[active] * s.orientation_scale], axis=1)
        jac = jacobian(rot[active], centre[active], p[active]) * w[None, :, None]
        jjt = jac @ jac.swapaxes(1, 2) + (lam[active] ** 2)[:, None, None] * eye
        step = (jac.swapaxes(1, 2) @ np.linalg.solve(jjt, e[:, :, None]))[:, :, 0]
        q_try = q[active] + step
        p_t, r_t, rot_t, centre_t = _end_frames(q_try, conn)
        ep_t, er_t = _errors(p_t, r_t, target)
        cost_old = (e**2).sum(axis=1)
        e_new = np.concatenate([ep_t, er_t * s.orientation_scale], axis=1)
        better = (e_new**2).sum(axis=1) < cost_old
        idx = active[better]
        q[idx] = q_try[better]
        p[idx], r[idx], rot[idx], centre[idx] = p_t[better], r_t[better], rot_t[better], \
            centre_t[better]
        e_pos[idx], e_rot[idx] = ep_t[better], er_t[better]
        lam[idx] = np.maximum(lam[idx] * 0.3, 1e-7)
        lam[active[~better]] *= 4.0
        pos_err = np.linalg.norm(e_pos, axis=1)
        ori_err = np.linalg.norm(e_rot, axis=1)
        done = (pos_err <= s.position_tolerance) & (ori_err <= s.orientation_tolerance)
        done |= lam > 1e3  # stuck: steps no longer decrease the error
    converged = (pos_err <= s.position_tolerance) & (ori_err <= s.orientation_tolerance)
    return _Run(q, pos_err, ori_err, converged, iterations)


# --- Shape search and reachability --------------------------------------------------


@dataclass(frozen=True)
class _ShapeFrames:
    q_rad: FloatArray  # (1296, 6)
    position: FloatArray  # (1296, 3)
    rotation: FloatArray  # (1296, 3, 3)


@lru_cache(maxsize=8)
def _shape_frames(conn: Connection) -> _ShapeFrames:
    table = shape_table(conn)
    fk = forward_kinematics(table.q_rad, conn)
    return _ShapeFrames(table.q_rad, fk.end_position_root, fk.end2root)


def _rotation_angles(r_target: FloatArray, r: FloatArray) -> FloatArray:
    """Angles (K,) of the rotations between ``r_target`` (3, 3) and each ``r`` (K, 3, 3)."""
    cos = (np.einsum("ij,kij->k", r_target, r) - 1.0) / 2.0
    return np.arccos(np.clip(cos, -1.0, 1.0))


def _wrapped_distance(q: FloatArray, seed: FloatArray | None) -> FloatArray:
    if seed is None:  # no seed: prefer small joint values (the zero pose first)
        return np.abs(model.wrap_angle(q)).sum(axis=1)
    return np.abs(model.wrap_angle(q - seed[None])).sum(axis=1)


def _near_seed(q: FloatArray, seed: FloatArray | None) -> FloatArray:
    """The joint vector equivalent to ``q`` (mod 2π) nearest the seed (or wrapped to (-π, π])."""
    if seed is None:
        return model.wrap_angle(q)
    return seed + model.wrap_angle(q - seed)


def unreachable_reason(target: FloatArray, settings: IKSettings = DEFAULT_IK) -> str | None:
    """Why no joint vector can bring the end connector within tolerance, or ``None``.

    Necessary conditions on the element centres: the last element's centre
    ``c3 = p - HALF_CUBE·x`` is at most ``3·BOX`` from the root; the second one,
    ``c1``, lies on a circle about the root diagonal (|c1| = BOX, c1·n = BOX/√3),
    the third, ``c2``, on a circle about ``c3`` (``c3 - c2`` makes the angle
    acos(1/√3) with the end frame's diagonal), and ``|c2 - c1| = BOX``. Margins
    include both tolerances, so a "reason" is a proof.
    """
    x = target[:3, 0]
    c3 = target[:3, 3] - HALF_CUBE * x
    margin_c3 = settings.position_tolerance + HALF_CUBE * settings.orientation_tolerance
    dist = float(np.linalg.norm(c3))
    if dist > 3 * BOX + margin_c3 + 1e-9:
        return (f"the last element's centre would be {dist:.4f} m from the root, "
                f"the chain reaches {3 * BOX:.3f} m")
    # Sample circle 1, distance to circle 2 in closed form.
    cos_a = 1.0 / math.sqrt(3.0)
    sin_a = math.sqrt(2.0 / 3.0)
    n1 = model.ROOT_ELEMENT2ROOT @ model.DIAGONAL
    n2 = target[:3, :3] @ model.DIAGONAL
    o1, rho1 = BOX * cos_a * n1, BOX * sin_a
    o2, rho2 = c3 - BOX * cos_a * n2, BOX * sin_a
    u1 = np.cross(n1, [1.0, 0.0, 0.0])
    u1 /= np.linalg.norm(u1)
    v1 = np.cross(n1, u1)
    m = 720
    t = np.linspace(0.0, 2 * math.pi, m, endpoint=False)
    pts = o1 + rho1 * (np.cos(t)[:, None] * u1 + np.sin(t)[:, None] * v1)
    d = pts - o2
    h = d @ n2
    radial = np.linalg.norm(d - h[:, None] * n2, axis=1)
    near = np.sqrt(h**2 + (radial - rho2) ** 2).min()
    far = np.sqrt(h**2 + (radial + rho2) ** 2).max()
    sampling = rho1 * math.pi / m
    margin = margin_c3 + BOX * settings.orientation_tolerance + sampling + 1e-9
    if near > BOX + margin:
        return (f"the middle elements cannot be {BOX} m apart: their circles are at least "
                f"{near:.4f} m apart")
    if far < BOX - margin:
        return (f"the middle elements cannot be {BOX} m apart: their circles are at most "
                f"{far:.4f} m apart")
    return None


# --- The solver ----------------------------------------------------------------------


def solve_ik(
    target2root: npt.ArrayLike,
    connection: Connection | str = model.DEFAULT_CONNECTION,
    q_seed: npt.ArrayLike | None = None,
    settings: IKSettings = DEFAULT_IK,
) -> IKResult:
    """Joint vector that puts the end connector frame on ``target2root`` (4, 4).

    ``q_seed`` (6,) is the current joint vector (rad); without it the solver
    starts from the shape positions nearest the target. See the module
    docstring for the stages and the status.
    """
    t0 = time.perf_counter()
    target = check_target(target2root)
    conn = Connection.parse(connection)
    seed: FloatArray | None = None
    if q_seed is not None:
        seed = np.asarray(q_seed, dtype=np.float64)
        if seed.shape != (6,):
            raise ValueError(f"q_seed: expected shape (6,), got {seed.shape}")
        model.check_joint_shape(seed, "q_seed")

    def result(status: IKStatus, q: FloatArray, pe: float, oe: float, iters: int,
               reason: str, shape_index: int | None = None) -> IKResult:
        return IKResult(status, np.asarray(q, dtype=np.float64), float(pe), float(oe), iters,
                        shape_index is not None, time.perf_counter() - t0, shape_index, reason)

    frames = _shape_frames(conn)
    pos_d = np.linalg.norm(frames.position - target[:3, 3][None], axis=1)
    ang_d = _rotation_angles(target[:3, :3], frames.rotation)

    # 1. Exact search over the shape positions.
    if settings.use_shapes:
        hits = np.nonzero((pos_d <= settings.shape_tolerance)
                          & (ang_d <= settings.shape_tolerance))[0]
        if len(hits):
            best = int(hits[np.argmin(_wrapped_distance(frames.q_rad[hits], seed))])
            q = frames.q_rad[best] if seed is None else _near_seed(frames.q_rad[best], seed)
            return result(IKStatus.REACHED, q, pos_d[best], ang_d[best], 0,
                          f"shape position {best} has this end frame", best)

    reason = unreachable_reason(target, settings)
    if reason is not None:
        order = np.lexsort((ang_d, pos_d))
        q_best = frames.q_rad[order[0]] if seed is None else seed
        fk = forward_kinematics(q_best, conn)
        pe = float(np.linalg.norm(fk.end_position_root[0] - target[:3, 3]))
        oe = float(_rotation_angles(target[:3, :3], fk.end2root)[0])
        return result(IKStatus.UNREACHABLE, q_best, pe, oe, 0, reason)

    # 2. Damped least squares from the seed.
    iterations = 0
    best_q: FloatArray | None = None
    best_pe = best_oe = math.inf
    if seed is not None:
        run = _dls(target, seed[None], conn, settings)
        iterations += run.iterations
        if run.converged[0]:
            return result(IKStatus.REACHED, run.q[0], run.pos_err[0], run.ori_err[0],
                          iterations, "damped least squares from the seed")
        best_q, best_pe, best_oe = run.q[0], float(run.pos_err[0]), float(run.ori_err[0])

    # 3. Restarts from the nearest shape positions.
    if settings.restarts > 0 or seed is None:
        score = pos_d + settings.orientation_scale * ang_d
        count = max(settings.restarts, 1)
        starts = frames.q_rad[np.argsort(score, kind="stable")[:count]]
        run = _dls(target, starts, conn, settings)
        iterations += run.iterations
        ok = np.nonzero(run.converged)[0]
        if len(ok):
            pick = int(ok[np.argmin(_wrapped_distance(run.q[ok], seed))])
            return result(IKStatus.REACHED, _near_seed(run.q[pick], seed), run.pos_err[pick],
                          run.ori_err[pick], iterations,
                          "damped least squares from a shape position near the target")
        weighted = run.pos_err + settings.orientation_scale * run.ori_err
        pick = int(np.argmin(weighted))
        if best_q is None or weighted[pick] < best_pe + settings.orientation_scale * best_oe:
            best_q = _near_seed(run.q[pick], seed)
            best_pe, best_oe = float(run.pos_err[pick]), float(run.ori_err[pick])
    assert best_q is not None
    if best_pe > settings.unreachable_position or best_oe > settings.unreachable_orientation:
        return result(IKStatus.UNREACHABLE, best_q, best_pe, best_oe, iterations,
                      f"no start came within {settings.unreachable_position} m and "
                      f"{settings.unreachable_orientation} rad of the target")
    return result(IKStatus.NOT_CONVERGED, best_q, best_pe, best_oe, iterations,
                  "the best start came close but not within tolerance")
