"""Cooperative lift (issue 16): two metamodules hold one large plate, a closed 12-DOF chain.

Method (docs/lift.md says why): the plate's pose is the task. Along the plate's path
(:mod:`roombots.room.lift_program`: lift, carry, turn, put) both free end connectors must stay
locked on their plate connectors, i.e. equal ``plate2world · connector2plate ·
grip2connector(roll)``. With the plate pose prescribed, the stacked 12-DOF residual of the
closed chain is block diagonal (each arm's 6 joints only move its own connector), so the
Newton/Levenberg–Marquardt projection onto the constraint manifold is solved per arm, batched:

1. **Grip**: for each robot and each of the 4 grip rolls, :func:`roombots.model.ik.solve_ik`
   (seeded by the robot's joints, then the shape restarts) gives candidate grip poses.
2. **Continuation**: from each candidate, damped Newton on the 6-DOF residual (analytic
   Jacobian) follows the plate's path in steps of ``path_step`` m (a predictor extrapolates
   the previous two solutions); a step that does not converge or jumps more than
   ``max_joint_jump`` is a failure of that candidate (no branch switching while gripping). The
   candidate nearest the robot's joints that follows the whole path is taken.
3. **Timing**: each leg runs on a smoothstep profile ``s(t) = 3τ² - 2τ³`` whose duration makes
   the fastest servo turn at ``speed_fraction`` of its maximum speed; the duration is a whole
   number of servo steps (``DT`` = 16 ms).
4. **Servo steps**: at every servo step the plate pose ``P(s(t_k))`` is projected exactly
   (Newton, all steps at once, seeded by the continuation); the servo goals are chosen so
   that the position-servo law (``v = P·(goal - q)``, clipped) lands on the next sample
   (:func:`servo_goals`), and :func:`track_goals` runs the law on them to check it.
5. **Check**: the constraint error (position and angle between each connector and its plate
   connector) is measured on the tracked trajectory at every servo step and half-way between
   steps; over ``grip_position_tolerance`` / ``grip_angle_tolerance`` the lift is refused.
6. **Clouds**: per chunk of servo steps, :func:`roombots.clouds.api.compute_clouds` on each
   robot's servo samples (robot 0 also with the plate as an :class:`Attachment`), mapped into
   the room; the lift is refused if they meet a solid box, if the two bodies meet in the same
   chunk, on a self-collision, or if the plate comes near another element than the gripping
   ones (exact slab-to-ball distance with the motion between samples bounded).

Statuses (:class:`LiftStatus`) say why a lift is impossible; bad input is a ``ValueError``.

Modules: :mod:`roombots.room.lift_chain` (the settings, statuses, one arm's chain, the Newton
projection, the servo law), :mod:`roombots.room.lift_kernel` (their compiled kernels),
:mod:`roombots.room.lift_checks` (the clouds and collision checks), this one (the solver, the
result and its JSON view; the names of the other two are re-exported here), and
:mod:`roombots.room.lift_regrip` (a lift in legs with walks between them).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.model.constants import BOX, FloatArray
from roombots.model.ik import IKSettings, IKStatus, solve_ik
from roombots.model.motion import simulate_moves
from roombots.room.lift_chain import (
    _K_CONTINUE,
    DEFAULT_LIFT,
    GOAL_ANGLE_ERROR,
    GOAL_POSITION_ERROR,
    Arm,
    CloudChunk,
    LiftRobot,
    LiftSettings,
    LiftStatus,
    PhaseRecord,
    frame_errors,
    newton,
    newton_reference,
    passive_errors,
    rotvec,
    servo_goals,
    track_goals,
    track_goals_reference,
)
from roombots.room.lift_checks import _clouds, _plate_clearance, obb_gap, plate_attachment
from roombots.room.lift_plate import LargePlate, PlateSegment, grip2connector
from roombots.room.lift_program import (
    LiftInstruction,
    parse_lift_program,
    program_segments,
)
from roombots.room.room import Room

__all__ = [
    "DEFAULT_LIFT", "GOAL_ANGLE_ERROR", "GOAL_POSITION_ERROR", "Arm", "CloudChunk", "LiftResult",
    "LiftRobot", "LiftSettings", "LiftStatus", "PhaseRecord", "continue_reference",
    "frame_errors", "lift_result_to_dict", "newton", "newton_reference", "obb_gap",
    "passive_errors",
    "plan_lift", "plate_attachment", "program_segments", "rotvec", "servo_goals",
    "track_goals", "track_goals_reference",
]

# --- Result ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class LiftResult:
    """A lift: status, the synchronised trajectory and what was checked.

    Arrays: ``times`` (T,), ``q`` (T, 2, 6) servo samples (rad; tracked by the servo law from
    ``goals`` (T, 2, 6)), ``plate_poses`` (T, 4, 4), ``position_error`` / ``angle_error``
    (T, 2) per robot (0 outside the grip), ``key_poses`` (W, 4, 4) the plate's waypoints.
    """

    status: LiftStatus
    reason: str
    times: FloatArray
    q: FloatArray
    goals: FloatArray
    plate_poses: FloatArray
    grip: tuple[float, float] | None
    phases: tuple[PhaseRecord, ...]
    position_error: FloatArray
    angle_error: FloatArray
    max_position_error: float
    max_angle_error: float
    key_poses: FloatArray
    connectors: tuple[str, str]
    grip_rolls: tuple[int, int]
    clouds: tuple[CloudChunk, ...]
    collisions: tuple[str, ...]
    program: str
    solve_time_s: float
    waypoint_times_s: tuple[float, ...]
    """Solve time per plate waypoint (leg): the grip search's share plus the leg's own."""
    grip_search_s: float = 0.0
    """Of ``solve_time_s``: the grip search (candidates and their continuation along the
    plate's path)."""
    servo_s: float = 0.0
    """Of ``solve_time_s``: timing, the projection at every servo step, the servo law and
    the constraint check (after the grip search)."""
    passive_follow: float | None = None
    """With ``plate.passive_roll``: the profile of the passive joints that was planned
    (``None``: the minimum-norm 5-D projection; ``f``: the end connector kept ``f`` of the
    plate's turn off its roll, :attr:`LiftSettings.passive_follow`)."""
    passive_angle: FloatArray | None = None
    """With ``plate.passive_roll``: each plate connector's passive joint angle (T, 2) (rad,
    the gripping end connector's roll about the plate connector's normal from the
    connector's roll-0 grip frame, unwrapped; held at the lock's value outside the grip);
    ``angle_error`` is then the angle between the normals. ``None`` for the rigid grip."""

    @property
    def ok(self) -> bool:
        return self.status is LiftStatus.OK


# --- The solver -------------------------------------------------------------------------


class _Refused(Exception):
    def __init__(self, status: LiftStatus, reason: str) -> None:
        super().__init__(reason)
        self.status = status
        self.reason = reason


def _nearest_connector(plate: LargePlate, arm: Arm, taken: set[str]) -> str:
    root = arm.base[:3, 3]
    best = min((n for n in plate.connector_names if n not in taken),
               key=lambda n: float(np.linalg.norm(plate.connectors_world()[n][:3, 3] - root)))
    return best


def _grip_targets(plate: LargePlate, poses: FloatArray, connector: str, roll: int
                  ) -> FloatArray:
    c: FloatArray = poses @ (plate.connector2plate(connector) @ grip2connector(roll))[None]
    return c


def _continue(arm: Arm, targets: FloatArray, q_start: FloatArray, settings: LiftSettings,
              passive: bool = False) -> FloatArray | None:
    """Continuation along targets (K, 4, 4) from ``q_start`` (6,): q (K, 6) or ``None``.

    One sample at a time (compiled, :func:`roombots.room.lift_kernel.continue_path`): the
    seed is the linear predictor from the previous two solutions; a sample that does not
    converge or a step that turns a joint by more than ``max_joint_jump`` fails the
    candidate (no branch switching while gripping)."""
    ok, out_c = _K_CONTINUE(
        np.ascontiguousarray(arm.chain_q(np.asarray(q_start, dtype=np.float64))),
        np.ascontiguousarray(targets, dtype=np.float64), *arm.kernel_args(),
        settings.newton_tolerance, settings.newton_iterations,
        1e3 * settings.newton_tolerance, settings.max_joint_jump, bool(passive))
    if not ok:
        return None
    return _no_overlap(arm, np.ascontiguousarray(arm.chain_q(out_c)))


def _no_overlap(arm: Arm, out: FloatArray) -> FloatArray | None:
    _t, _rot, centre = arm.frames(out)
    el = centre[:, ::2]
    for a, b in ((0, 2), (0, 3), (1, 3)):  # non-adjacent elements closer than a box overlap
        if np.linalg.norm(el[:, a] - el[:, b], axis=1).min() < BOX - 1e-6:
            return None
    return out


def continue_reference(arm: Arm, targets: FloatArray, q_start: FloatArray,
                       settings: LiftSettings) -> FloatArray | None:
    """:func:`_continue` in numpy, one sample at a time (the reference of the kernel)."""
    out = np.empty((len(targets), 6))
    q_prev = np.asarray(q_start, dtype=np.float64)
    q_prev2: FloatArray | None = None
    limit = 1e3 * settings.newton_tolerance
    for k in range(len(targets)):
        seed1 = q_prev if q_prev2 is None else 2 * q_prev - q_prev2
        q, pe, ae = newton_reference(arm, targets[k:k + 1], seed1[None], settings)
        if (pe[0] > limit or ae[0] > limit
                or np.abs(q[0] - q_prev).max() > settings.max_joint_jump):
            return None
        out[k] = q[0]
        q_prev2, q_prev = q_prev, q[0]
    return _no_overlap(arm, out)


def _candidates(arm: Arm, target: FloatArray, q_seed: FloatArray, settings: LiftSettings,
                full: bool = True, passive: bool = False
                ) -> tuple[list[FloatArray], str | None]:
    """Grip joint vectors for one grip frame (4, 4): Newton from the seed; with ``full``,
    also :func:`solve_ik` from the seed and from its shape restarts (``passive``: the 5-D
    constraint, the IK solutions at the rigid frame projected onto it)."""
    found: list[FloatArray] = []
    q, pe, ae = newton(arm, target[None], q_seed[None], settings, passive)
    if pe[0] <= 1e-7 and ae[0] <= 1e-7 and np.abs(q[0] - q_seed).max() < math.pi / 2:
        found.append(q[0])
    if not full:
        return found, None
    ik = IKSettings(position_tolerance=1e-7, orientation_tolerance=1e-7)
    t_root = arm.target_root(target)
    unreachable = None
    for s in (arm.chain_q(q_seed), None):
        r = solve_ik(t_root, arm.connection, s, ik)
        if r.status is IKStatus.UNREACHABLE and r.reason:
            unreachable = r.reason
        if r.reached:
            q, _pe, _ae = newton(arm, target[None], arm.q_from_chain(r.q)[None], settings,
                                 passive)
            if not any(np.abs(model.wrap_angle(q[0] - f)).max() < 1e-6 for f in found):
                found.append(q[0])
    return found, unreachable


def _why_unreachable(plate: LargePlate, arm: Arm, key: FloatArray, connector: str,
                     q_seed: FloatArray, settings: LiftSettings,
                     passive: bool = False) -> str | None:
    """Why some waypoint is out of reach at every grip roll, or ``None`` (each roll is
    reachable at every waypoint by itself)."""
    reasons = []
    for roll in range(4):
        for w, pose in enumerate(key):
            tgt = _grip_targets(plate, pose[None], connector, roll)[0]
            cands, why = _candidates(arm, tgt, q_seed, settings, True, passive)
            if not cands:
                reasons.append(f"roll {roll}: waypoint {w} ({why or 'no IK solution'})")
                break
        else:
            return None
    return "; ".join(reasons)


def _segment_samples(seg: PlateSegment, step: float) -> FloatArray:
    n = max(1, math.ceil(seg.extent(0.3) / step))
    return np.linspace(0.0, 1.0, n + 1)


def _smoothstep(tau: FloatArray) -> FloatArray:
    out: FloatArray = tau * tau * (3.0 - 2.0 * tau)
    return out


def plan_lift(
    room: Room,
    plate: LargePlate,
    robots: tuple[LiftRobot, LiftRobot],
    program: str | tuple[LiftInstruction, ...],
    settings: LiftSettings = DEFAULT_LIFT,
) -> LiftResult:
    """Plan, time, track and check a cooperative lift (see the module docstring).

    ``program`` is a lift program (text or parsed, :mod:`roombots.room.lift_program`).
    Bad input (a plate in solid boxes, a site not of the room, a malformed program, a lift
    over ``max_duration_s``) is a ``ValueError``; an impossible lift is a status.

    With ``plate.passive_roll`` the grip's roll about the connector's normal is free: the
    profiles of ``settings.passive_follow`` are tried in order (the redundant joint used to
    find a motion that passes every check) and the first ``ok`` one is returned (else the
    first profile's answer); ``passive_follow`` of the result says which.
    """
    if not plate.passive_roll:
        return _plan_lift(room, plate, robots, program, settings, None)
    t0 = time.perf_counter()
    first: LiftResult | None = None
    for follow in settings.passive_follow:
        r = _plan_lift(room, plate, robots, program, settings, follow)
        r = replace(r, passive_follow=follow, solve_time_s=time.perf_counter() - t0)
        if r.ok:
            return r
        first = first or r
    assert first is not None
    return first


def _plate_yaw(poses: FloatArray, rest: FloatArray) -> FloatArray:
    """Turn (N,) of plate poses (N, 4, 4) about the vertical from the lying pose (rad)."""
    rel = poses[:, :3, :3] @ rest[:3, :3].T
    out: FloatArray = np.arctan2(rel[:, 1, 0], rel[:, 0, 0])
    return out


def _plan_lift(
    room: Room,
    plate: LargePlate,
    robots: tuple[LiftRobot, LiftRobot],
    program: str | tuple[LiftInstruction, ...],
    settings: LiftSettings,
    follow: float | None,
) -> LiftResult:
    """:func:`plan_lift` with one passive-joint profile: ``None`` the 5-D minimum-norm
    projection; ``f`` the 6-D projection onto the grip frame turned about its normal by
    ``f`` times the plate's turn (the end connector keeps that share of the turn off its own
    roll; the turntable takes it). Ignored for a rigid plate."""
    t0 = time.perf_counter()
    instructions = parse_lift_program(program) if isinstance(program, str) else program
    text = "".join(i.text() + "\n" for i in instructions)
    if len(robots) != 2:
        raise ValueError(f"robots: expected 2 robots, got {len(robots)}")
    lying = plate.boxes()
    inside = room.contains(lying)
    if not inside.all() or room.is_solid(lying).any():
        bad = lying[~inside | room.is_solid(lying)][0].tolist()
        what = "outside the room" if not room.contains(np.array(bad))[0] else "solid"
        raise ValueError(f"plate: expected to lie in free boxes of the room, box {bad} is "
                         f"{what}")
    for i, r in enumerate(robots):
        model.check_joint_shape(np.asarray(r.q, dtype=np.float64), f"robots[{i}].q")
    conn = settings.connection
    passive = plate.passive_roll
    solve_5d = passive and follow is None
    arms = [Arm(r.foothold, conn) for r in robots]
    taken: set[str] = set()
    names: list[str] = []
    for i, (r, arm) in enumerate(zip(robots, arms, strict=True)):
        name = r.connector or _nearest_connector(plate, arm, taken)
        plate.connector2plate(name)
        if name in taken:
            raise ValueError(f"robots[{i}].connector: {name!r} is already gripped by the "
                             f"other robot")
        taken.add(name)
        names.append(name)
    rest = plate.rest2world()

    def gt(poses: FloatArray, name: str, roll: int) -> FloatArray:
        """Grip targets (N, 4, 4): the plate's, turned about the normal for a profile."""
        base = _grip_targets(plate, poses, name, roll)
        if not passive or follow is None:
            return base
        turn = follow * _plate_yaw(poses, rest)
        c, s_ = np.cos(turn), np.sin(turn)
        spin = np.zeros((len(poses), 4, 4))
        spin[:, 0, 0] = spin[:, 3, 3] = 1.0
        spin[:, 1, 1], spin[:, 1, 2], spin[:, 2, 1], spin[:, 2, 2] = c, -s_, s_, c
        out: FloatArray = base @ spin
        return out

    legs = program_segments(instructions, rest)
    key = np.stack([rest, *[g.b for _l, g in legs]])
    samples = [_segment_samples(g, settings.path_step) for _l, g in legs]
    dense = [np.concatenate([g.poses(s) for (_l, g), s in zip(legs, samples, strict=True)])]
    dense_poses = dense[0] if legs else rest[None]
    t_grip = time.perf_counter()

    def empty(status: LiftStatus, reason: str) -> LiftResult:
        z = np.zeros((0,))
        return LiftResult(status, reason, z, np.zeros((0, 2, 6)), np.zeros((0, 2, 6)),
                          np.zeros((0, 4, 4)), None, (), np.zeros((0, 2)), np.zeros((0, 2)),
                          math.inf, math.inf, key, (names[0], names[1]), (-1, -1), (), (),
                          text, time.perf_counter() - t0,
                          tuple((time.perf_counter() - t0) / max(1, len(legs))
                                for _ in legs))

    # 1.-2. Grip candidates and continuation, per arm (the residual is block diagonal).
    chosen: list[tuple[int, FloatArray]] = []
    for i, (r, arm) in enumerate(zip(robots, arms, strict=True)):
        q_seed = np.asarray(r.q, dtype=np.float64)
        found: tuple[int, FloatArray] | None = None
        n_tried = 0
        for full in (False, True):
            options: list[tuple[float, int, FloatArray]] = []
            for roll in range(4):
                tgt = gt(dense_poses[:1], names[i], roll)[0]
                cands, _why = _candidates(arm, tgt, q_seed, settings, full, solve_5d)
                cands = [q_seed + model.wrap_angle(c - q_seed) for c in cands]
                options += [(float(np.abs(c - q_seed).sum()), roll, c) for c in cands]
            options.sort(key=lambda o: o[0])
            for _cost, roll, q_grip in options:
                n_tried += 1
                targets = gt(dense_poses, names[i], roll)
                path = _continue(arm, targets, q_grip, settings, solve_5d)
                if path is not None:
                    found = (roll, path)
                    break
            if found is not None:
                break
        if found is None:
            why = _why_unreachable(plate, arm, key, names[i], q_seed, settings, passive)
            if why is not None:
                return empty(LiftStatus.OUT_OF_REACH,
                             f"robot {i} cannot reach plate connector {names[i]} with any grip "
                             f"roll: {why}")
            return empty(LiftStatus.NO_CONSISTENT_IK,
                         f"robot {i}: every waypoint is reachable but no grip follows the "
                         f"plate's path continuously ({n_tried} grips tried: branch "
                         f"jump or singular pose)")
        chosen.append(found)
    t_cont = time.perf_counter()

    # 3. Timing: each leg on a smoothstep whose fastest servo runs at speed_fraction.
    motion = settings.motion
    dt = motion.dt
    vmax = model.MAX_SPEED
    offsets = np.concatenate([[0], np.cumsum([len(s) for s in samples])])
    leg_steps: list[int] = []
    for j, s in enumerate(samples):
        a, b = int(offsets[j]), int(offsets[j + 1])
        rate = 0.0
        for _roll, path in chosen:
            dq = np.abs(np.diff(path[a:b], axis=0)) / np.diff(s)[:, None]
            rate = max(rate, float((dq / vmax).max()))
        duration = 1.5 * rate / settings.speed_fraction
        leg_steps.append(max(2, math.ceil(duration / dt - 1e-9)))
    total_lift = sum(leg_steps)
    if total_lift * dt > settings.max_duration_s:
        raise ValueError(f"lift: expected to last at most max_duration_s = "
                         f"{settings.max_duration_s} s, the plate's path needs "
                         f"{total_lift * dt:.1f} s")

    # 4. Servo steps: exact projection at every step, seeded by the continuation.
    lift_q = []
    lift_poses = []
    lift_s_leg = []
    for j, (_line, seg) in enumerate(legs):
        n = leg_steps[j]
        s_t = _smoothstep(np.arange(n + 1) / n)
        poses = seg.poses(s_t)
        a, b = int(offsets[j]), int(offsets[j + 1])
        qs = []
        for i, (roll, path) in enumerate(chosen):
            seed = np.stack([np.interp(s_t, samples[j], path[a:b, c]) for c in range(6)], 1)
            q, pe, ae = newton(arms[i], gt(poses, names[i], roll), seed, settings, solve_5d)
            if pe.max() > 1e-6 or ae.max() > 1e-6:
                return empty(LiftStatus.NO_CONSISTENT_IK,
                             f"robot {i}: the projection at a servo step of leg "
                             f"{seg.name} did not converge ({pe.max():.2e} m)")
            qs.append(q)
        lift_q.append(np.stack(qs, axis=1)[(1 if j else 0):])
        lift_poses.append(poses[(1 if j else 0):])
        lift_s_leg.append(n)
    if legs:
        q_lift = np.concatenate(lift_q)
        p_lift = np.concatenate(lift_poses)
    else:
        q_lift = np.stack([chosen[0][1][:1], chosen[1][1][:1]], axis=1)
        p_lift = rest[None]

    # Approach (to a point above the grip, then down), lock, lift, unlock, depart.
    q_start = np.stack([np.asarray(r.q, dtype=np.float64) for r in robots])
    grip_start, grip_end = q_lift[0], q_lift[-1]
    rolls = (chosen[0][0], chosen[1][0])

    def above(q_grip: FloatArray, pose: FloatArray) -> FloatArray:
        out = np.empty((2, 6))
        for i in range(2):
            up = pose.copy()
            path_t = []
            for f in np.linspace(0.25, 1.0, 4):
                up = pose.copy()
                up[2, 3] += f * settings.approach_height
                path_t.append(gt(up[None], names[i], rolls[i])[0])
            path = _continue(arms[i], np.stack(path_t), q_grip[i], settings, solve_5d)
            if path is None:
                raise _Refused(LiftStatus.NO_CONSISTENT_IK,
                               f"robot {i}: no IK {settings.approach_height} m above its "
                               f"grip (approach or departure)")
            out[i] = path[-1]
        return out

    try:
        pre_start = above(grip_start, p_lift[0])
        post_end = above(grip_end, p_lift[-1])
    except _Refused as exc:
        return empty(exc.status, exc.reason)
    start_frames = np.stack([arms[i].frames(q_start[i][None])[0][0] for i in range(2)])
    grip_frames = np.stack([_grip_targets(plate, p_lift[:1], names[i], rolls[i])[0]
                            for i in range(2)])
    pe0, ae0 = (passive_errors(start_frames, grip_frames)[:2] if passive
                else frame_errors(start_frames, grip_frames))
    holding = bool(((pe0 <= settings.grab_position) & (ae0 <= settings.grab_angle)).all())

    def servo_move(a: FloatArray, b: FloatArray) -> FloatArray:
        traj = simulate_moves(a, b, motion)
        n = int(traj.n_samples.max())
        return np.asarray(traj.q[:, :n].swapaxes(0, 1))  # (n, 2, 6), padded

    blocks: list[FloatArray] = []
    n_lock = math.ceil(model.LOCK_S / dt - 1e-9)
    if holding:
        blocks.append(grip_start[None])
    else:
        blocks.append(servo_move(q_start, pre_start))
        blocks.append(servo_move(pre_start, grip_start))
    blocks.append(np.repeat(grip_start[None], n_lock + 1, axis=0))
    pos = 0
    for j in range(len(legs)):
        n = lift_s_leg[j]
        blocks.append(q_lift[pos:pos + n + 1])
        pos += n
    blocks.append(np.repeat(grip_end[None], n_lock + 1, axis=0))
    blocks.append(servo_move(grip_end, post_end))
    q_plan = np.concatenate([blocks[0], *[b[1:] for b in blocks[1:]]])
    total = len(q_plan)
    phases: list[PhaseRecord] = []
    idx = 0
    for blk, (name, line) in zip(blocks, _phase_names(blocks, legs, holding), strict=True):
        phases.append(PhaseRecord(name, idx, idx + len(blk) - 1, line))
        idx += len(blk) - 1
    lock = next(ph for ph in phases if ph.name == "lock")
    unlock = next(ph for ph in phases if ph.name == "unlock")
    grip_from, grip_to = lock.start, unlock.end
    times = np.arange(total) * dt

    # Plate pose at every step: lying, then the leg poses while held, then where it is put.
    plate_poses = np.empty((total, 4, 4))
    plate_poses[: lock.end + 1] = p_lift[0]
    plate_poses[lock.end: lock.end + len(p_lift)] = p_lift
    plate_poses[lock.end + len(p_lift):] = p_lift[-1]

    # Servo goals and the servo law run on them.
    goals = servo_goals(q_plan, motion)
    # the approach/depart moves are servo moves to absolute goals: re-run them as such
    for ph in phases:
        if ph.name in ("approach", "descend", "depart"):
            goals[ph.start:ph.end] = q_plan[ph.end]
    q_exec = track_goals(q_plan[0], goals, motion)

    # 5. Constraint error at every servo step and half-way, while gripping.
    pos_err = np.zeros((total, 2))
    ang_err = np.zeros((total, 2))
    held = slice(grip_from, grip_to + 1)
    mid_q = 0.5 * (q_exec[held][1:] + q_exec[held][:-1])
    mid_p = _mid_poses(plate_poses[held])
    max_pe = max_ae = 0.0
    passive_angle = np.zeros((total, 2)) if passive else None
    for i in range(2):
        tg = _grip_targets(plate, plate_poses[held], names[i], rolls[i])
        frames_i = arms[i].frames(q_exec[held, i])[0]
        if passive_angle is not None:
            pe, ae, _rel = passive_errors(frames_i, tg)
            # the turntable's angle: the roll about the normal from the roll-0 grip frame
            t0_frames = _grip_targets(plate, plate_poses[held], names[i], 0)
            phi: FloatArray = np.unwrap(passive_errors(frames_i, t0_frames)[2])
            passive_angle[held, i] = phi
            passive_angle[:grip_from, i] = phi[0]
            passive_angle[grip_to + 1:, i] = phi[-1]
        else:
            pe, ae = frame_errors(frames_i, tg)
        pos_err[held, i], ang_err[held, i] = pe, ae
        max_pe, max_ae = max(max_pe, float(pe.max())), max(max_ae, float(ae.max()))
        if len(mid_q):
            tm = _grip_targets(plate, mid_p, names[i], rolls[i])
            fm = arms[i].frames(mid_q[:, i])[0]
            pm, am = (passive_errors(fm, tm)[:2] if passive else frame_errors(fm, tm))
            max_pe, max_ae = max(max_pe, float(pm.max())), max(max_ae, float(am.max()))
    t_track = time.perf_counter()
    solve_s = t_track - t0
    n_legs = max(1, len(legs))
    grip_share = (t_cont - t_grip) / n_legs
    per_leg = tuple(grip_share + (t_track - t_cont) * (leg_steps[j] / max(1, total_lift))
                    for j in range(len(legs)))

    status, reason = LiftStatus.OK, "both connectors stay on their plate connectors"
    if max_pe > settings.grip_position_tolerance or max_ae > settings.grip_angle_tolerance:
        status = LiftStatus.VIOLATION
        reason = (f"the closed chain opens by {max_pe * 1e3:.3f} mm / "
                  f"{math.degrees(max_ae):.3f}° under the motion law, over the grip tolerance "
                  f"{settings.grip_position_tolerance * 1e3:g} mm / "
                  f"{math.degrees(settings.grip_angle_tolerance):.3g}°: refused")

    # 6. Clouds and collisions.
    chunks: list[CloudChunk] = []
    collisions: list[str] = []
    if settings.clouds and status is LiftStatus.OK:
        chunks, collisions = _clouds(room, plate, robots, arms, q_exec, plate_poses, phases,
                                     (grip_from, grip_to), names, rolls, settings)
        collisions += _plate_clearance(plate, arms, q_exec, plate_poses, phases,
                                       (grip_from, grip_to))
        if collisions:
            status = LiftStatus.COLLISION
            reason = collisions[0]
    return LiftResult(
        status=status, reason=reason, times=times, q=q_exec, goals=goals,
        plate_poses=plate_poses, grip=(float(times[lock.end]), float(times[unlock.start])),
        phases=tuple(phases), position_error=pos_err, angle_error=ang_err,
        max_position_error=max_pe, max_angle_error=max_ae, key_poses=key,
        connectors=(names[0], names[1]), grip_rolls=rolls, clouds=tuple(chunks),
        collisions=tuple(collisions), program=text, solve_time_s=solve_s,
        waypoint_times_s=per_leg, grip_search_s=t_cont - t_grip, servo_s=t_track - t_cont,
        passive_angle=passive_angle)


def _phase_names(blocks: list[FloatArray], legs: list[tuple[int, PlateSegment]],
                 holding: bool) -> list[tuple[str, int | None]]:
    names: list[tuple[str, int | None]] = (
        [("grip", None)] if holding else [("approach", None), ("descend", None)])
    names.append(("lock", None))
    names += [(seg.name.split(" ")[0], line) for line, seg in legs]
    names += [("unlock", None), ("depart", None)]
    assert len(names) == len(blocks)
    return names


def _mid_poses(poses: FloatArray) -> FloatArray:
    """Poses (T-1, 4, 4) half-way between consecutive poses (T, 4, 4): the origin's midpoint
    and half the shortest rotation between the frames (as :meth:`PlateSegment.poses` at
    s = 1/2), vectorised."""
    if len(poses) < 2:
        return np.zeros((0, 4, 4))
    a, b = poses[:-1], poses[1:]
    rel = a[:, :3, :3].swapaxes(1, 2) @ b[:, :3, :3]
    half = 0.5 * rotvec(rel)
    angle = np.linalg.norm(half, axis=1)
    k = half / np.where(angle > 1e-300, angle, 1.0)[:, None]
    kx = np.zeros((len(k), 3, 3))
    kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    kx[:, 1, 0], kx[:, 2, 0], kx[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    r_half = np.eye(3)[None] + s * kx + (1.0 - c) * (kx @ kx)
    out = np.zeros((len(a), 4, 4))
    out[:, :3, :3] = a[:, :3, :3] @ r_half
    out[:, :3, 3] = 0.5 * (a[:, :3, 3] + b[:, :3, 3])
    out[:, 3, 3] = 1.0
    return out


# --- JSON view ----------------------------------------------------------------------------


def _r(a: npt.ArrayLike, digits: int = 9) -> object:
    return (np.round(np.asarray(a, dtype=np.float64), digits) + 0.0).tolist()


def lift_result_to_dict(result: LiftResult, units: str = "move",
                        include_clouds: bool = True) -> dict[str, object]:
    """The one JSON view of a lift (``POST /v1/lifts`` and ``roombots lift --json``)."""
    q = result.q
    q_out = model.move_from_rad(q) if units == "move" else q
    return {
        "status": result.status.value,
        "reason": result.reason,
        "units": units,
        "trajectory": {"times": _r(result.times, 6), "q": _r(q_out, 9)},
        "grip": None if result.grip is None else list(result.grip),
        "plate_poses": _r(result.plate_poses, 9),
        "key_poses": _r(result.key_poses, 9),
        "max_constraint_error": {
            "position_m": None if not math.isfinite(result.max_position_error)
            else result.max_position_error,
            "angle_rad": None if not math.isfinite(result.max_angle_error)
            else result.max_angle_error},
        "connectors": list(result.connectors),
        "grip_rolls": list(result.grip_rolls),
        "phases": [{"name": p.name, "t_start": round(float(p.start * model.DT), 6),
                    "t_end": round(float(p.end * model.DT), 6), "line": p.line}
                   for p in result.phases],
        "clouds": [{"t_start": round(c.start * model.DT, 6), "t_end": round(c.end * model.DT, 6),
                    "robots": [c.robots[0].tolist(), c.robots[1].tolist()],
                    "plate": c.plate.tolist()} for c in result.clouds] if include_clouds else [],
        "collisions": list(result.collisions),
        "program": result.program,
        "solve_time_s": result.solve_time_s,
        **({} if result.passive_angle is None else {"passive_roll": _passive_view(result)}),
    }


def _passive_view(result: LiftResult) -> dict[str, object]:
    """JSON of the passive joints: the angle of each plate connector's turntable at every
    servo step (rad, (T, 2)), its range per robot, and what the angle error measures."""
    a = result.passive_angle
    assert a is not None
    return {"angles_rad": _r(a, 9), "follow": result.passive_follow,
            "range_rad": [[float(a[:, i].min()), float(a[:, i].max())] for i in range(2)]
            if len(a) else [],
            "angle_error": "angle between the end connector's normal and the plate "
                           "connector's (the roll about it is the passive joint's)"}

