"""Approach movements: the docking angle, the virtual connector, the straight-line approach.

**Docking angle** (report 2.4): the largest angle between the moving connector's
outward normal and the goal's docking direction while the moving connector is
within ``close_distance`` (9 mm) of the goal, on the simulated motion (servo law,
16 ms steps, each step subdivided ``subsample`` times with the joints linear in
between, as the servos move). The goal is given as the frame the moving connector
must take to lock (``goal2root``, the ``reach`` target frame: x = the moving
connector's outward normal once locked, i.e. the goal connector's normal reversed),
so a perfect approach, a pure translation along the normal with the final
orientation, measures 0.

**Methods** (:class:`ApproachMethod`), all ending on the same final joint vector:

- ``DIRECT``: one move to the goal.
- ``VC``: the report's three steps (2.3.3): approach (move: ``q0 + 0.9·(qf - q0)``; reach:
  IK with a coarse tolerance, from the start), the virtual connector (the goal frame
  moved back ``vc_offset`` = 1 cm along its normal, FK -> offset -> IK seeded from the
  approach), the goal (the final joint vector).
- ``VC_RULE``: the rule of 2.4: ``DIRECT`` when its docking angle is under
  ``vc_threshold`` (0.05 rad = 2.9°), ``VC`` otherwise.
- ``LINE`` (improved): the last ``line_distances[0]`` (2 cm) on a straight line along
  the goal normal: waypoints on that line solved by IK from the goal outwards (each
  seeded from the previous one, so they stay on the final joint vector's branch),
  executed as consecutive moves after the report's approach step.
- ``ALIGNED`` (improved, the best): the docking angle only looks at the normal, and at
  shape positions the chain is singular, so a straight line along the normal can need
  large joint motions (or no IK solution near the goal). Instead the last
  ``aligned_distance`` (12 mm, beyond the 9 mm of the measure) follow a path that keeps
  the normal on the goal's: :func:`aligned_retreat` integrates it from the goal outwards
  in the null space of the normal's Jacobian, backing off the goal surface as fast as the
  joints allow; it is executed (after the report's approach step) through waypoints about
  3 mm apart.
- ``BEST`` (improved, with a rule): simulate ``DIRECT``, ``VC``, ``LINE`` and ``ALIGNED``
  and keep the one with the smallest docking angle (the supervisor simulates anyway).

Backing off while keeping the normal can slide the end element sideways into another
element (shape positions are singular: in a U shape the end element lies against the
root element), so ``LINE``, ``ALIGNED`` and ``BEST`` check their moves for
self-collision with the cloud kernel (``check_self_collision``) and do not use an approach
that self-collides (``LINE``/``ALIGNED`` fall back on the rule of 2.4).

A plate approach (report 2.5) is the same with the goal and every offset frame moved
back by the plate thickness (``extra_offset``).
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.clouds.api import CloudSettings, compute_clouds
from roombots.model.backward import backward_kinematics, solve_ik_backward
from roombots.model.constants import Connection, FloatArray
from roombots.model.ik import DEFAULT_IK, IKResult, IKSettings, IKStatus, solve_ik
from roombots.model.kinematics import as_joint_batch, forward_kinematics
from roombots.model.motion import DEFAULT_MOTION, MotionSettings, simulate_moves


class ApproachMethod(enum.StrEnum):
    """How a move approaches its goal (see the module docstring)."""

    DIRECT = "direct"
    VC = "vc"
    VC_RULE = "vc_rule"
    LINE = "line"
    ALIGNED = "aligned"
    BEST = "best"


@dataclass(frozen=True)
class DockingSettings:
    """Parameters of the approach methods and the docking angle (defaults from the report)."""

    close_distance: float = 0.009
    """The docking angle is measured while the connector is within this of the goal (m)."""
    subsample: int = 8
    """Sub-steps per motion time step for the measure (joints linear in between)."""
    vc_offset: float = 0.01
    """Virtual connector: the goal frame moved back this far along its normal (m)."""
    approach_fraction: float = 0.9
    """Move approach: ``q0 + fraction·(qf - q0)``."""
    coarse_tolerance: float = 0.03
    """Reach approach: IK position tolerance ("some centimetres") (m)."""
    coarse_orientation_tolerance: float = 0.3
    """... and orientation tolerance (rad)."""
    vc_threshold: float = 0.05
    """Rule of 2.4: go direct when the direct docking angle is under this (rad)."""
    line_distances: tuple[float, ...] = (0.02, 0.014, 0.009, 0.006, 0.003)
    """Straight-line approach: waypoints this far back along the goal normal (m)."""
    line_pre_approach: bool = True
    """Straight-line approach: first the report's approach step."""
    aligned_distance: float = 0.012
    """Aligned approach: the retreat path from the goal ends this far from it (m)."""
    aligned_step: float = 0.005
    """... integrated in joint steps of this length (rad) ..."""
    aligned_spacing: float = 0.003
    """... executed through waypoints about this far apart (m of end motion)."""
    aligned_max_steps: int = 400
    """... and abandoned after this many steps."""
    aligned_min_rate: float = 0.3
    """Each step goes straight back along the normal (least-squares joint motion) when that
    backs off at least this fraction of the fastest back-off rate, else the fastest."""
    ik: IKSettings = field(default_factory=lambda: DEFAULT_IK)
    """Fine IK (the goal of a reach, the virtual connector, the line waypoints)."""
    check_self_collision: bool = True
    """``LINE``, ``ALIGNED`` and ``BEST`` reject an approach whose moves self-collide (cloud
    kernel): ``LINE``/``ALIGNED`` then fall back on the rule of 2.4, ``BEST`` picks among
    the others (the report's ``VC`` and the rule are reproduced as they were)."""
    ik_same_solution: float = 1e-3
    """Two joint vectors closer than this (rad, max over joints) are the same solution."""

    def __post_init__(self) -> None:
        for name in ("close_distance", "vc_offset", "coarse_tolerance",
                     "coarse_orientation_tolerance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: expected a finite number > 0, got {value!r}")
        if self.subsample < 1:
            raise ValueError(f"subsample: expected >= 1, got {self.subsample}")
        if not 0 <= self.approach_fraction < 1:
            raise ValueError(f"approach_fraction: expected 0..1, got {self.approach_fraction}")
        if not self.vc_threshold >= 0:
            raise ValueError(f"vc_threshold: expected >= 0 rad, got {self.vc_threshold}")
        if not self.line_distances or any(d <= 0 for d in self.line_distances):
            raise ValueError(f"line_distances: expected positive distances, got "
                             f"{self.line_distances}")


DEFAULT_DOCKING = DockingSettings()


# --- Chains -------------------------------------------------------------------------


@dataclass(frozen=True)
class Chain:
    """The kinematic chain of an instruction: rooted at C0X (forward) or at module 1's C3X
    (``backward``); the free end connector is C3X or C0X."""

    connection: Connection
    backward: bool = False

    @property
    def free_connector(self) -> int:
        """Index (0..19) of the free end connector."""
        return model.ROOT_CONNECTOR_INDEX if self.backward else model.END_CONNECTOR_INDEX

    def free_frames(self, q: npt.ArrayLike) -> FloatArray:
        """Poses of the free end connector in the chain's root frame, shape (N, 4, 4)."""
        qb = as_joint_batch(q)
        kin = (backward_kinematics(qb, self.connection) if self.backward
               else forward_kinematics(qb, self.connection))
        i = self.free_connector
        t = np.zeros((len(qb), 4, 4))
        t[:, :3, :3] = kin.connector2root[:, i]
        t[:, :3, 3] = kin.connector_positions_root[:, i]
        t[:, 3, 3] = 1.0
        return t

    def solve(self, target: FloatArray, seed: FloatArray | None, settings: IKSettings
              ) -> IKResult:
        """IK of the free end connector onto ``target`` (4, 4) in the chain's root frame."""
        if self.backward:
            return solve_ik_backward(target, self.connection, seed, settings)
        return solve_ik(target, self.connection, seed, settings)


def chain_of(connection: Connection | str, backward: bool = False) -> Chain:
    """The chain of a connection type, forward or backward."""
    return Chain(Connection.parse(connection), backward)


def frame_moved_back(goal2root: FloatArray, distance: float) -> FloatArray:
    """The goal frame (4, 4) moved ``distance`` back along its normal (away from the goal
    surface: ``-distance`` along its x axis)."""
    t = np.array(goal2root, dtype=np.float64)
    t[:3, 3] -= distance * t[:3, 0]
    return t


# --- The docking angle ----------------------------------------------------------------


@dataclass(frozen=True)
class DockingMeasure:
    """The docking angle of a motion.

    Attributes:
        angle: the docking angle (rad); 0 when the connector never comes within the
            close distance.
        min_distance: the smallest distance from the connector to the goal (m).
        n_close: number of (sub)samples within the close distance.
        duration_s: duration of the motion (s).
        max_lateral: see below.
    """

    angle: float
    min_distance: float
    n_close: int
    duration_s: float
    max_lateral: float = 0.0
    """The largest distance (m) of the connector from the goal's normal line while close
    (how far it slides sideways; the docking angle does not see it)."""

    @property
    def angle_deg(self) -> float:
        return math.degrees(self.angle)


def simulate_path(q_path: npt.ArrayLike, motion: MotionSettings = DEFAULT_MOTION
                  ) -> tuple[FloatArray, FloatArray]:
    """Times (T,) and joint vectors (T, 6) of consecutive moves through ``q_path`` (K, 6)."""
    path = as_joint_batch(q_path, "q_path")
    qs = [path[:1]]
    if len(path) >= 2:
        traj = simulate_moves(path[:-1], path[1:], motion)
        for i in range(len(path) - 1):
            qs.append(traj.single(i)[1][1:])
    q = np.concatenate(qs)
    return np.arange(len(q)) * motion.dt, q


def docking_angle(
    q_path: npt.ArrayLike,
    goal2root: npt.ArrayLike,
    chain: Chain,
    settings: DockingSettings = DEFAULT_DOCKING,
    motion: MotionSettings = DEFAULT_MOTION,
) -> DockingMeasure:
    """Docking angle of the moves through ``q_path`` (K, 6) (rad) onto ``goal2root`` (4, 4)."""
    goal = np.asarray(goal2root, dtype=np.float64)
    if goal.shape != (4, 4):
        raise ValueError(f"goal2root: expected shape (4, 4), got {goal.shape}")
    _, q = simulate_path(q_path, motion)
    duration = (len(q) - 1) * motion.dt
    if len(q) >= 2:
        k = settings.subsample
        f = (np.arange(k) / k)[None, :, None]
        fine = (q[:-1, None, :] + f * (q[1:] - q[:-1])[:, None, :]).reshape(-1, 6)
        q = np.concatenate([fine, q[-1:]])
    return docking_angle_of_frames(chain.free_frames(q), goal, settings.close_distance,
                                   duration)


def docking_angle_of_frames(
    frames: npt.ArrayLike, goal2root: npt.ArrayLike, close_distance: float = 0.009,
    duration_s: float = 0.0,
) -> DockingMeasure:
    """Docking angle of a sampled motion of the connector, ``frames`` (N, 4, 4), onto
    ``goal2root`` (4, 4): the largest angle between a frame's x axis (its outward normal)
    and the goal's x axis among the frames within ``close_distance`` of the goal."""
    f = np.asarray(frames, dtype=np.float64).reshape(-1, 4, 4)
    goal = np.asarray(goal2root, dtype=np.float64)
    dist = np.linalg.norm(f[:, :3, 3] - goal[:3, 3][None], axis=1)
    close = dist <= close_distance
    normals = f[:, :3, 0]
    angles = np.arctan2(np.linalg.norm(np.cross(normals, goal[:3, 0][None]), axis=1),
                        normals @ goal[:3, 0])
    angle = float(angles[close].max()) if close.any() else 0.0
    rel = f[:, :3, 3] - goal[:3, 3][None]
    lateral = np.linalg.norm(rel - (rel @ goal[:3, 0])[:, None] * goal[:3, 0][None], axis=1)
    max_lateral = float(lateral[close].max()) if close.any() else 0.0
    return DockingMeasure(angle, float(dist.min()), int(close.sum()), duration_s, max_lateral)


# --- Planning an approach ---------------------------------------------------------------


class ApproachStatus(enum.StrEnum):
    """Outcome of :func:`plan_approach`."""

    OK = "ok"
    FALLBACK = "fallback"
    """The method could not be planned (an IK failed) or its moves self-collide: the
    direct move is used (for ``LINE``/``ALIGNED``: the rule of 2.4's choice)."""
    GOAL_UNREACHABLE = "goal_unreachable"
    """The goal itself has no IK solution: nothing to execute."""


@dataclass(frozen=True)
class ApproachPlan:
    """The moves of an approach.

    Attributes:
        status: ok, fallback (planned the direct move instead) or goal unreachable.
        method: the method asked for; ``used``: the one planned (``direct``, ``vc`` or
            ``line``, ``aligned`` — the rules pick one).
        waypoints: joint vectors (rad) from the start to the final one, shape (K, 6).
        phases: name of each move (K - 1,): ``approach``, ``vc``, ``line``, ``aligned``,
            ``goal``, ``direct``.
        goal2root: the frame the free connector must reach (4, 4), chain root frame.
        measure: the docking angle of the planned motion (``None`` if not simulated).
        direct_measure: the direct move's docking angle when a rule computed it.
        ik: the IK results used, with what they were for.
        message: why a fallback happened.
        elapsed_s: planning time (s).
    """

    status: ApproachStatus
    method: ApproachMethod
    used: ApproachMethod
    waypoints: FloatArray
    phases: tuple[str, ...]
    goal2root: FloatArray
    measure: DockingMeasure | None = None
    direct_measure: DockingMeasure | None = None
    ik: tuple[tuple[str, IKResult], ...] = ()
    message: str = ""
    elapsed_s: float = 0.0

    @property
    def q_final(self) -> FloatArray:
        """Final joint vector (rad), shape (6,)."""
        return self.waypoints[-1]


@dataclass(frozen=True)
class Goal:
    """What an approach goes to: a joint vector (a move) or a frame (a reach).

    ``q_final`` (6,) for a move; ``target2root`` (4, 4) for a reach (its final joint vector
    is the fine IK solution seeded from the start, the same as without an approach
    method). ``extra_offset``: every frame, the goal included, moved back this far (m) —
    the plate thickness for a plate approach (report 2.5).
    """

    q_final: FloatArray | None = None
    target2root: FloatArray | None = None
    extra_offset: float = 0.0

    def __post_init__(self) -> None:
        if (self.q_final is None) == (self.target2root is None):
            raise ValueError("goal: expected exactly one of q_final and target2root")


def _same(a: FloatArray, b: FloatArray, tol: float) -> bool:
    return bool(np.abs(a - b).max() <= tol)


def _final(q_start: FloatArray, goal: Goal, chain: Chain, settings: DockingSettings
           ) -> tuple[FloatArray | None, FloatArray, list[tuple[str, IKResult]], str]:
    """Final joint vector, goal frame, IK results, and a message if the goal fails."""
    iks: list[tuple[str, IKResult]] = []
    if goal.q_final is not None and goal.extra_offset == 0:
        q_f = np.asarray(goal.q_final, dtype=np.float64)
        return q_f, chain.free_frames(q_f)[0], iks, ""
    if goal.q_final is not None:
        q_given = np.asarray(goal.q_final, dtype=np.float64)
        frame = frame_moved_back(chain.free_frames(q_given)[0], goal.extra_offset)
        res = chain.solve(frame, q_given, settings.ik)
    else:
        assert goal.target2root is not None
        frame = frame_moved_back(np.asarray(goal.target2root, dtype=np.float64),
                                 goal.extra_offset)
        res = chain.solve(frame, q_start, settings.ik)
    iks.append(("goal", res))
    if not res.reached:
        return None, frame, iks, f"goal: IK {res.status.value} ({res.reason})"
    return res.q, frame, iks, ""


def _vc_waypoints(q0: FloatArray, q_f: FloatArray, frame: FloatArray, goal: Goal, chain: Chain,
                  settings: DockingSettings, iks: list[tuple[str, IKResult]]
                  ) -> tuple[list[FloatArray], list[str], str]:
    """Waypoints after ``q0`` and phases of the three-step approach, or a failure message."""
    if goal.target2root is not None:
        coarse = replace(settings.ik, position_tolerance=settings.coarse_tolerance,
                         orientation_tolerance=settings.coarse_orientation_tolerance,
                         use_shapes=False, restarts=0)
        res = chain.solve(frame, q0, coarse)
        iks.append(("approach", res))
        q_app = res.q if res.status is IKStatus.REACHED else (
            q0 + settings.approach_fraction * (q_f - q0))
    else:
        q_app = q0 + settings.approach_fraction * (q_f - q0)
    vc = frame_moved_back(frame, settings.vc_offset)
    res = chain.solve(vc, q_app, settings.ik)
    iks.append(("vc", res))
    if not res.reached:
        return [], [], f"virtual connector: IK {res.status.value} ({res.reason})"
    return [q_app, res.q, q_f], ["approach", "vc", "goal"], ""


def _line_waypoints(q0: FloatArray, q_f: FloatArray, frame: FloatArray, chain: Chain,
                    settings: DockingSettings, iks: list[tuple[str, IKResult]]
                    ) -> tuple[list[FloatArray], list[str], str]:
    """Waypoints after ``q0`` of the straight-line approach, or a failure message."""
    seed = q_f
    line: list[FloatArray] = []
    for d in sorted(settings.line_distances):
        res = chain.solve(frame_moved_back(frame, d), seed, settings.ik)
        iks.append((f"line {d * 1000:g} mm", res))
        if not res.reached:
            return [], [], f"line waypoint {d * 1000:g} mm: IK {res.status.value}"
        if np.abs(res.q - seed).max() > 0.5:
            return [], [], f"line waypoint {d * 1000:g} mm: IK jumped to another branch"
        line.append(res.q)
        seed = res.q
    line.reverse()
    out: list[FloatArray] = []
    phases: list[str] = []
    if settings.line_pre_approach:
        out.append(q0 + settings.approach_fraction * (line[0] - q0))
        phases.append("approach")
    out.extend([*line, q_f])
    phases.extend(["line"] * len(line) + ["goal"])
    return out, phases, ""


def _differentials(q: FloatArray, chain: Chain, eps: float = 1e-6
                   ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Free-end frame (4, 4) at ``q`` and the derivatives of its position and normal with
    respect to the joints, (3, 6) each (central differences, one batched FK)."""
    steps = np.concatenate([q[None], q + eps * np.eye(6), q - eps * np.eye(6)])
    f = chain.free_frames(steps)
    dp = (f[1:7, :3, 3] - f[7:, :3, 3]).T / (2 * eps)
    dn = (f[1:7, :3, 0] - f[7:, :3, 0]).T / (2 * eps)
    return f[0], dp, dn


def aligned_retreat(q_final: FloatArray, goal2root: FloatArray, chain: Chain,
                    settings: DockingSettings = DEFAULT_DOCKING) -> FloatArray | None:
    """Joint path (K, 6) from ``q_final`` backing the free connector away from the goal
    while its normal stays on the goal's (``None`` if it cannot get ``aligned_distance``
    away within ``aligned_max_steps``).

    Each step moves in the null space of the normal's Jacobian (the joint motions that
    leave the normal unchanged to first order: 4 of the 6 dimensions): straight back along
    ``-x`` (the least-squares joint motion) when that backs off at least
    ``aligned_min_rate`` of the fastest rate, else along the direction that backs off
    fastest (or, where that rate vanishes, the fastest sideways motion that does not go
    into the goal surface); then a Newton step puts the normal back on the goal's.
    """
    x = goal2root[:3, 0]
    p_goal = goal2root[:3, 3]
    q = np.asarray(q_final, dtype=np.float64).copy()
    path = [q.copy()]
    for _ in range(settings.aligned_max_steps):
        f, dp, dn = _differentials(q, chain)
        if np.linalg.norm(f[:3, 3] - p_goal) >= settings.aligned_distance:
            return np.stack(path)
        _, sv, vt = np.linalg.svd(dn)
        rank = int((sv > 1e-6 * max(sv[0], 1e-12)).sum())
        null = vt[rank:].T  # (6, 6 - rank)
        lin = dp @ null  # linear velocity per null-space coordinate (3, k)
        grad = -(x @ lin)
        rate = float(np.linalg.norm(grad))  # fastest retreat (m/rad)
        z_ls = np.linalg.lstsq(lin, -x, rcond=1e-6)[0]
        z_ls = z_ls / max(float(np.linalg.norm(z_ls)), 1e-12)
        if rate > 1e-3 and -(x @ (lin @ z_ls)) >= settings.aligned_min_rate * rate:
            z = z_ls  # straight back, if the joints allow it at a fair rate
        elif rate > 1e-3:
            z = grad / rate  # fastest back-off (slides sideways where it must)
        else:
            _, _, lvt = np.linalg.svd(lin)
            z = lvt[0]
            if x @ (lin @ z) > 0:
                z = -z
        q = q + settings.aligned_step * (null @ z)
        f2, _, dn2 = _differentials(q, chain)
        err = f2[:3, 0] - x
        q = q - np.linalg.pinv(dn2, rcond=1e-6) @ err
        path.append(q.copy())
    return None


def _aligned_waypoints(q0: FloatArray, q_f: FloatArray, frame: FloatArray, chain: Chain,
                       settings: DockingSettings) -> tuple[list[FloatArray], list[str], str]:
    """Waypoints after ``q0`` of the aligned approach, or a failure message."""
    path = aligned_retreat(q_f, frame, chain, settings)
    if path is None:
        return [], [], (f"aligned approach: no retreat of {settings.aligned_distance * 1000:g} "
                        f"mm within {settings.aligned_max_steps} steps")
    pos = chain.free_frames(path)[:, :3, 3]
    keep = [len(path) - 1]
    for i in range(len(path) - 2, 0, -1):
        if np.linalg.norm(pos[i] - pos[keep[-1]]) >= settings.aligned_spacing:
            keep.append(i)
    line = [path[i] for i in keep]
    out: list[FloatArray] = []
    phases: list[str] = []
    if settings.line_pre_approach:
        out.append(q0 + settings.approach_fraction * (line[0] - q0))
        phases.append("approach")
    out.extend([*line, q_f])
    phases.extend(["aligned"] * len(line) + ["goal"])
    return out, phases, ""


def plan_approach(
    q_start: npt.ArrayLike,
    goal: Goal,
    method: ApproachMethod | str,
    chain: Chain,
    settings: DockingSettings = DEFAULT_DOCKING,
    motion: MotionSettings = DEFAULT_MOTION,
    measure: bool = True,
) -> ApproachPlan:
    """The moves of an approach from ``q_start`` (6,) (rad) to ``goal`` by ``method``.

    Never raises for an unreachable frame: the status says what happened (a failed
    virtual connector falls back to the direct move; a failed or self-colliding line or
    aligned approach to the rule of 2.4).
    """
    t0 = time.perf_counter()
    meth = ApproachMethod(method)
    q0 = np.asarray(q_start, dtype=np.float64).reshape(6)
    q_f, frame, iks, msg = _final(q0, goal, chain, settings)
    if q_f is None:
        return ApproachPlan(ApproachStatus.GOAL_UNREACHABLE, meth, ApproachMethod.DIRECT,
                            q0[None].copy(), (), frame, ik=tuple(iks), message=msg,
                            elapsed_s=time.perf_counter() - t0)

    def simulate(wp: list[FloatArray]) -> DockingMeasure:
        return docking_angle(np.stack(wp), frame, chain, settings, motion)

    direct_wp = [q0, q_f]
    plans: dict[ApproachMethod, tuple[list[FloatArray], list[str], str]] = {
        ApproachMethod.DIRECT: ([q_f], ["direct"], "")}
    if meth in (ApproachMethod.VC, ApproachMethod.VC_RULE, ApproachMethod.BEST):
        plans[ApproachMethod.VC] = _vc_waypoints(q0, q_f, frame, goal, chain, settings, iks)
    if meth in (ApproachMethod.LINE, ApproachMethod.BEST):
        plans[ApproachMethod.LINE] = _line_waypoints(q0, q_f, frame, chain, settings, iks)
    if meth in (ApproachMethod.ALIGNED, ApproachMethod.BEST):
        plans[ApproachMethod.ALIGNED] = _aligned_waypoints(q0, q_f, frame, chain, settings)
    needs_direct = meth in (ApproachMethod.VC_RULE, ApproachMethod.BEST) or (
        measure and meth is ApproachMethod.DIRECT)
    direct_measure = simulate(direct_wp) if needs_direct else None

    def self_collides(wp: list[FloatArray]) -> bool:
        """Whether the moves through ``wp`` make two submodules interpenetrate."""
        path = np.stack([q0, *wp])
        if chain.backward:  # the backward chain is the forward one of reversed joints
            path = path[:, ::-1].copy()
        clouds = compute_clouds(path[:-1], path[1:], chain.connection,
                                CloudSettings(motion=motion))
        return any(c.self_collision is not None for c in clouds)

    check = settings.check_self_collision
    if check and meth in (ApproachMethod.LINE, ApproachMethod.ALIGNED) and \
            not plans[meth][2] and self_collides(plans[meth][0]):
        plans[meth] = ([], [], f"{meth.value} approach: two submodules collide on the way")

    status = ApproachStatus.OK
    message = ""
    used = meth
    if meth in (ApproachMethod.LINE, ApproachMethod.ALIGNED) and plans[meth][2]:
        # Fall back on the rule of 2.4 (direct under the threshold, else the VC).
        status, message = ApproachStatus.FALLBACK, plans[meth][2]
        if direct_measure is None:
            direct_measure = simulate(direct_wp)
        if ApproachMethod.VC not in plans:
            plans[ApproachMethod.VC] = _vc_waypoints(q0, q_f, frame, goal, chain, settings, iks)
        vc_wp, _, vc_fail = plans[ApproachMethod.VC]
        use_vc = (direct_measure.angle >= settings.vc_threshold and not vc_fail
                  and not (check and self_collides(vc_wp)))
        used = ApproachMethod.VC if use_vc else ApproachMethod.DIRECT
    if meth is ApproachMethod.VC_RULE:
        assert direct_measure is not None
        used = (ApproachMethod.DIRECT if direct_measure.angle < settings.vc_threshold
                else ApproachMethod.VC)
    if meth is ApproachMethod.BEST:
        scores: dict[ApproachMethod, DockingMeasure] = {}
        assert direct_measure is not None
        scores[ApproachMethod.DIRECT] = direct_measure
        for m in (ApproachMethod.VC, ApproachMethod.LINE, ApproachMethod.ALIGNED):
            wp, _, fail = plans[m]
            if not fail and not (check and self_collides(wp)):
                scores[m] = simulate([q0, *wp])
        used = min(scores, key=lambda m: (scores[m].angle, m != ApproachMethod.DIRECT))
    wp, phases, fail = plans[used]
    if fail:
        status, message, used = ApproachStatus.FALLBACK, fail or message, ApproachMethod.DIRECT
        wp, phases, _ = plans[ApproachMethod.DIRECT]
    assert _same(wp[-1], q_f, 0.0)
    waypoints = np.stack([q0, *wp])
    planned: DockingMeasure | None
    if used is ApproachMethod.DIRECT and direct_measure is not None:
        planned = direct_measure
    else:
        planned = simulate([q0, *wp]) if measure else None
    return ApproachPlan(status, meth, used, waypoints, tuple(phases), frame, planned,
                        direct_measure, tuple(iks), message, time.perf_counter() - t0)


__all__ = [
    "DEFAULT_DOCKING",
    "ApproachMethod",
    "ApproachPlan",
    "ApproachStatus",
    "Chain",
    "DockingMeasure",
    "DockingSettings",
    "Goal",
    "aligned_retreat",
    "chain_of",
    "docking_angle",
    "docking_angle_of_frames",
    "frame_moved_back",
    "plan_approach",
    "simulate_path",
]
